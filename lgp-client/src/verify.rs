//! An independent verifier of a planned trajectory: it knows nothing of the optimiser that
//! produced the plan and re-checks the geometry from scratch.
//!
//! [`verify`] walks every phase of a [`Trajectory`] and checks the points and densely
//! interpolated states between consecutive points for
//!
//! - joint limits ([`RobotModel::limit_violations`]),
//! - robot self-collision and robot vs the static world and the phase's placed bodies,
//! - the carried object (at `ee_pose * ee_from_object`) vs the static world and the placed bodies
//!   (never vs the robot: the object touches the gripper by design),
//! - well-formedness: one [`PhaseGeometry`] per phase, ascending phase starts, one finite value
//!   per joint in every point.
//!
//! # Interpolation
//! Consecutive points are joined by straight lines in joint space with base_yaw taken on the
//! circle ([`RobotModel::difference`]). A segment is first cut into equal steps so that no
//! angular joint moves more than [`VerifyOptions::max_step_rad`] and neither the base (xy) nor a
//! linear joint moves more than [`VerifyOptions::max_step_m`] between checked states. Every step
//! is then bisected further until the end-effector origin and, while an object is carried, the
//! corners of the object's bounding box move at most `max_step_m` between consecutive checked
//! states. A phase's switch configuration (its last point, the next phase's first) is checked
//! with the geometry of both phases.
//!
//! # Issues
//! Consecutive failing states with the same cause (same joint, same pair of bodies) are merged
//! into one [`Issue`] that spans `[point_index + t, until_point + until_t]`, so a long colliding
//! stretch is reported once. Goal conditions are the planner's business, not the verifier's.
//!
//! # Carried objects
//! The robots crate checks robot links, not free shapes, against a [`CollisionWorld`]. The
//! carried object is therefore wrapped in a tiny proxy robot (planar base, a vertical prismatic
//! joint, pitch and roll joints, one link holding the object's shape) whose configuration places
//! the link exactly at the object's pose; its collision queries are then the same parry queries
//! used for the robot. A convex-hull attachment is checked as its bounding box (conservative).

use std::fmt;

use nalgebra::{Isometry3, Point3};
use robots::collision::{first_collision, proximities};
use robots::{CollisionWorld, FkState, JointKind, ProximityOther, RobotModel, Shape};
use serde::{Deserialize, Serialize};

use crate::trajectory::{Attachment, PhaseGeometry, Trajectory};

/// Most checked states allowed in one segment before it is reported as malformed.
const MAX_STATES_PER_SEGMENT: usize = 1_000_000;
/// Deepest bisection of one step while bounding the end-effector motion.
const MAX_BISECTION_DEPTH: u32 = 20;

/// How densely the verifier interpolates between trajectory points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VerifyOptions {
    /// Largest motion between checked states of the base (xy), of a linear joint and of any
    /// point of the end effector (and carried object), metres. Default 0.01.
    pub max_step_m: f64,
    /// Largest motion between checked states of an angular joint (base yaw included), radians.
    /// Default 1 degree.
    pub max_step_rad: f64,
}

impl Default for VerifyOptions {
    fn default() -> Self {
        VerifyOptions {
            max_step_m: 0.01,
            max_step_rad: 1f64.to_radians(),
        }
    }
}

/// What kind of problem an [`Issue`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum IssueKind {
    /// Self-collision, robot vs world or placed bodies, or carried object vs world or placed
    /// bodies.
    Collision,
    /// A joint outside its limits.
    JointLimit,
    /// The input is not a well-formed plan (wrong lengths, non-finite values, phase mismatch).
    Malformed,
}

impl fmt::Display for IssueKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            IssueKind::Collision => "collision",
            IssueKind::JointLimit => "joint limit",
            IssueKind::Malformed => "malformed",
        })
    }
}

/// One problem found along the trajectory, possibly spanning many consecutive checked states.
///
/// A location along the trajectory is a point index `i` and a fraction `t` in `[0, 1)` of the
/// way from point `i` to point `i + 1` (`t = 0` is point `i` itself). The issue spans from
/// `(point_index, t)`, its first failing state, to `(until_point, until_t)`, its last.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Issue {
    /// What kind of problem.
    pub kind: IssueKind,
    /// Phase in which it was found.
    pub phase: usize,
    /// Start of the segment holding the first failing state.
    pub point_index: usize,
    /// Fraction along that segment of the first failing state.
    pub t: f64,
    /// Start of the segment holding the last failing state (`>= point_index`).
    pub until_point: usize,
    /// Fraction along that segment of the last failing state.
    pub until_t: f64,
    /// Human-readable description, e.g. `collision between r_forearm_link and table_2`,
    /// `joint r_elbow_flex_joint = -2.40 beyond [-2.32, 0.00]` or
    /// `carried block_red collides with table_middle`. When several links touch the same body
    /// along the stretch, the first is named and the others listed:
    /// `collision between base_link and table_middle (also torso_lift_link, r_forearm_link)`.
    pub message: String,
    /// Base position (x, y) at the first failing state; for a malformed input, that of the
    /// nearest usable point, or `[0, 0]` when there is none (always finite, so the report
    /// round-trips through JSON).
    pub base_xy: [f64; 2],
}

impl fmt::Display for Issue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} in phase {} at point {}",
            self.kind, self.phase, self.point_index
        )?;
        if self.t > 0.0 {
            write!(f, " + {:.2}", self.t)?;
        }
        if (self.until_point, self.until_t) != (self.point_index, self.t) {
            write!(f, " to point {}", self.until_point)?;
            if self.until_t > 0.0 {
                write!(f, " + {:.2}", self.until_t)?;
            }
        }
        if self.kind != IssueKind::Malformed {
            write!(
                f,
                " (base at {:.2}, {:.2})",
                self.base_xy[0], self.base_xy[1]
            )?;
        }
        write!(f, ": {}", self.message)
    }
}

/// The verdict on a trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerifyReport {
    /// Whether no issue was found.
    pub ok: bool,
    /// Number of states checked (points and interpolated states; a switch configuration counts
    /// once per phase it belongs to).
    pub checked_states: usize,
    /// The problems found, ordered by where they start.
    pub issues: Vec<Issue>,
}

impl VerifyReport {
    /// Issues of one kind.
    pub fn issues_of(&self, kind: IssueKind) -> impl Iterator<Item = &Issue> + '_ {
        self.issues.iter().filter(move |i| i.kind == kind)
    }
}

/// Verifies `traj` for `model` in the static `world`, with `phases[k]` describing what rests
/// where and what is carried during phase `k`. Never panics on malformed input: problems with
/// the input are [`IssueKind::Malformed`] issues.
pub fn verify(
    model: &RobotModel,
    world: &CollisionWorld,
    traj: &Trajectory,
    phases: &[PhaseGeometry],
    options: &VerifyOptions,
) -> VerifyReport {
    let mut v = Verifier::new(model, options);
    let structural = structural_problems(model, traj, phases, options);
    if !structural.is_empty() {
        for message in structural {
            v.out.push(Issue {
                kind: IssueKind::Malformed,
                phase: 0,
                point_index: 0,
                t: 0.0,
                until_point: 0,
                until_t: 0.0,
                message,
                base_xy: base_of(traj.points.first()),
            });
        }
        return v.finish();
    }

    let n = traj.points.len();
    let phase_of_point = |i: usize| traj.phase_starts.iter().rposition(|&s| s <= i).unwrap_or(0);

    // Per-point well-formedness; consecutive points with the same problem become one issue.
    let bad: Vec<Option<String>> = traj
        .points
        .iter()
        .map(|q| model.check_configuration(q).err())
        .collect();
    let mut i = 0;
    while i < n {
        let Some(msg) = &bad[i] else {
            i += 1;
            continue;
        };
        let mut j = i;
        while j + 1 < n && bad[j + 1].as_ref() == Some(msg) {
            j += 1;
        }
        let message = if i == j {
            format!("point {i}: {msg}")
        } else {
            format!("points {i} to {j}: {msg}")
        };
        let base_xy = base_of(traj.points.get(i));
        v.out.push(Issue {
            kind: IssueKind::Malformed,
            phase: phase_of_point(i),
            point_index: i,
            t: 0.0,
            until_point: j,
            until_t: 0.0,
            message,
            base_xy,
        });
        i = j + 1;
    }

    for (k, geometry) in phases.iter().enumerate() {
        let Some((start, end)) = traj.phase_range(k) else {
            continue;
        };
        let mut ctx = v.phase_context(world, geometry, k, start, base_of(traj.points.get(start)));
        if start == end {
            if bad[start].is_none() {
                v.check_state(&mut ctx, &traj.points[start], start, 0.0);
            }
            continue;
        }
        for seg in start..end {
            if bad[seg].is_some() || bad[seg + 1].is_some() {
                // Already reported; interrupt any open stretch.
                v.seq += 1;
                continue;
            }
            let a = &traj.points[seg];
            let b = &traj.points[seg + 1];
            let ts = match v.segment_samples(a, b, ctx.attached.as_ref()) {
                Ok(ts) => ts,
                Err(msg) => {
                    v.out.push(Issue {
                        kind: IssueKind::Malformed,
                        phase: k,
                        point_index: seg,
                        t: 0.0,
                        until_point: seg,
                        until_t: 0.0,
                        message: format!("segment {seg} to {}: {msg}", seg + 1),
                        base_xy: [a[0], a[1]],
                    });
                    v.seq += 1;
                    continue;
                }
            };
            let last_segment = seg + 1 == end;
            for &t in &ts {
                if t >= 1.0 && !last_segment {
                    continue;
                }
                if t >= 1.0 {
                    v.check_state(&mut ctx, b, seg + 1, 0.0);
                } else {
                    let q = v.interpolate(a, b, t);
                    v.check_state(&mut ctx, &q, seg, t);
                }
            }
        }
    }
    v.finish()
}

/// A fast yes/no check of straight joint-space segments against one phase's geometry, at the
/// verifier's resolution (the same interpolation and end-effector bound as [`verify`]). States
/// are checked coarse to fine (bisection order) and the check stops at the first failure, so a
/// colliding segment is usually rejected after a few states. The planner uses it to choose
/// initial paths; success is still only what [`verify`] says of the final trajectory.
pub struct SegmentChecker<'m> {
    v: Verifier<'m>,
    ctx: PhaseContext,
}

impl fmt::Debug for SegmentChecker<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SegmentChecker")
            .field("phase", &self.ctx.phase)
            .field("checked", &self.v.checked)
            .finish()
    }
}

impl<'m> SegmentChecker<'m> {
    /// A checker for the static `world` plus `geometry` (placed bodies, carried object).
    pub fn new(
        model: &'m RobotModel,
        world: &CollisionWorld,
        geometry: &PhaseGeometry,
        options: &VerifyOptions,
    ) -> SegmentChecker<'m> {
        let mut v = Verifier::new(model, options);
        let ctx = v.phase_context(world, geometry, 0, 0, [0.0, 0.0]);
        SegmentChecker { v, ctx }
    }

    /// States checked so far.
    pub fn checked_states(&self) -> usize {
        self.v.checked
    }

    /// Whether every state along `a -> b` (ends included) is within the joint limits and free
    /// of collisions. Malformed input (wrong length, non-finite values) is not free.
    pub fn free(&mut self, a: &[f64], b: &[f64]) -> bool {
        let model = self.v.model;
        if model.check_configuration(a).is_err() || model.check_configuration(b).is_err() {
            return false;
        }
        let Ok(ts) = self.v.segment_samples(a, b, self.ctx.attached.as_ref()) else {
            return false;
        };
        // Bisection order over the sample indices: ends first, then midpoints of ever finer
        // intervals.
        let n = ts.len();
        let mut order = Vec::with_capacity(n);
        order.push(0);
        if n > 1 {
            order.push(n - 1);
        }
        let mut queue = std::collections::VecDeque::from([(0usize, n.saturating_sub(1))]);
        while let Some((lo, hi)) = queue.pop_front() {
            if hi <= lo + 1 {
                continue;
            }
            let mid = usize::midpoint(lo, hi);
            order.push(mid);
            queue.push_back((lo, mid));
            queue.push_back((mid, hi));
        }
        order.into_iter().all(|i| {
            let q = self.v.interpolate(a, b, ts[i]);
            self.state_free(&q)
        })
    }

    fn state_free(&mut self, q: &[f64]) -> bool {
        let v = &mut self.v;
        v.checked += 1;
        if !v.model.limit_violations(q).is_empty() {
            return false;
        }
        v.state.update(v.model, q);
        if first_collision(v.model, &mut v.state, &self.ctx.world).is_some() {
            return false;
        }
        if let (Some(proxy), Some(att)) = (&mut self.ctx.proxy, &self.ctx.attached) {
            let pose = v.state.ee_pose(v.model) * att.ee_from_object;
            if !proxy
                .colliding_bodies(&pose, &self.ctx.world, &mut v.scratch)
                .is_empty()
            {
                return false;
            }
        }
        true
    }
}

/// Problems that make the trajectory impossible to walk phase by phase.
fn structural_problems(
    model: &RobotModel,
    traj: &Trajectory,
    phases: &[PhaseGeometry],
    options: &VerifyOptions,
) -> Vec<String> {
    let mut out = Vec::new();
    if !(options.max_step_m.is_finite() && options.max_step_m > 0.0) {
        out.push(format!(
            "max_step_m must be positive and finite, got {}",
            options.max_step_m
        ));
    }
    if !(options.max_step_rad.is_finite() && options.max_step_rad > 0.0) {
        out.push(format!(
            "max_step_rad must be positive and finite, got {}",
            options.max_step_rad
        ));
    }
    if traj.points.is_empty() {
        out.push("trajectory has no points".into());
    }
    if traj.joint_names.as_slice() != model.joint_names() {
        out.push(format!(
            "trajectory joints [{}] differ from the robot's [{}]",
            traj.joint_names.join(", "),
            model.joint_names().join(", ")
        ));
    }
    if traj.phase_starts.is_empty() {
        out.push("trajectory has no phases".into());
    } else {
        if traj.phase_starts[0] != 0 {
            out.push(format!(
                "first phase starts at point {}, not 0",
                traj.phase_starts[0]
            ));
        }
        if traj.phase_starts.windows(2).any(|w| w[1] < w[0]) {
            out.push(format!(
                "phase starts {:?} are not ascending",
                traj.phase_starts
            ));
        }
        if let Some(&s) = traj
            .phase_starts
            .iter()
            .find(|&&s| s >= traj.points.len() && !traj.points.is_empty())
        {
            out.push(format!(
                "a phase starts at point {s}, past the last point {}",
                traj.points.len() - 1
            ));
        }
    }
    if phases.len() != traj.phase_starts.len() {
        out.push(format!(
            "{} phase geometries for {} phases",
            phases.len(),
            traj.phase_starts.len()
        ));
    }
    out
}

/// What one phase's states are checked against.
struct PhaseContext {
    phase: usize,
    world: CollisionWorld,
    attached: Option<Attachment>,
    proxy: Option<CarriedProxy>,
}

/// Why a state fails, before merging into issues.
#[derive(Debug, Clone, PartialEq)]
enum Cause {
    /// A joint outside its limits.
    Limit {
        joint: String,
        value: f64,
        lower: f64,
        upper: f64,
    },
    /// A robot link touching a world or placed body.
    World { link: String, body: String },
    /// Two robot links touching.
    SelfCollision { a: String, b: String },
    /// The carried object touching a world or placed body.
    Carried { object: String, body: String },
}

impl Cause {
    fn kind(&self) -> IssueKind {
        match self {
            Cause::Limit { .. } => IssueKind::JointLimit,
            _ => IssueKind::Collision,
        }
    }

    /// States with the same key and consecutive in time merge into one issue.
    fn key(&self) -> String {
        match self {
            Cause::Limit { joint, .. } => format!("limit/{joint}"),
            Cause::World { body, .. } => format!("world/{body}"),
            Cause::SelfCollision { a, b } => format!("self/{a}/{b}"),
            Cause::Carried { object, body } => format!("carried/{object}/{body}"),
        }
    }
}

/// An issue still being extended.
struct Open {
    key: String,
    issue: Issue,
    /// Sequence number of the last state that failed with this key.
    last_seq: u64,
    /// Robot links involved (world collisions), in first-seen order.
    links: Vec<String>,
    /// The worst limit violation so far: (value, excess).
    worst: Option<(f64, f64)>,
    cause: Cause,
}

impl Open {
    fn close(mut self) -> Issue {
        self.issue.message = match &self.cause {
            Cause::Limit {
                joint,
                value,
                lower,
                upper,
            } => {
                let v = self.worst.map_or(*value, |w| w.0);
                format_limit(joint, v, *lower, *upper)
            }
            Cause::World { link, body } => match self.links.as_slice() {
                [] => format!("collision between {link} and {body}"),
                [first] => format!("collision between {first} and {body}"),
                [first, rest @ ..] => format!(
                    "collision between {first} and {body} (also {})",
                    rest.join(", ")
                ),
            },
            Cause::SelfCollision { a, b } => format!("self-collision between {a} and {b}"),
            Cause::Carried { object, body } => format!("carried {object} collides with {body}"),
        };
        self.issue
    }
}

fn format_limit(joint: &str, value: f64, lower: f64, upper: f64) -> String {
    let at = |p: usize| {
        (
            format!("{value:.p$}"),
            format!("{lower:.p$}"),
            format!("{upper:.p$}"),
        )
    };
    let (mut v, mut lo, mut hi) = at(2);
    if v == lo || v == hi {
        (v, lo, hi) = at(4);
    }
    format!("joint {joint} = {v} beyond [{lo}, {hi}]")
}

struct Verifier<'m> {
    model: &'m RobotModel,
    options: VerifyOptions,
    state: FkState,
    /// Sequence number of the current checked state (consecutive states differ by one).
    seq: u64,
    checked: usize,
    open: Vec<Open>,
    out: Vec<Issue>,
    scratch: Vec<robots::Proximity>,
    diff: Vec<f64>,
}

impl<'m> Verifier<'m> {
    fn new(model: &'m RobotModel, options: &VerifyOptions) -> Self {
        Verifier {
            model,
            options: *options,
            state: FkState::new(model),
            seq: 0,
            checked: 0,
            open: Vec::new(),
            out: Vec::new(),
            scratch: Vec::new(),
            diff: vec![0.0; model.dof()],
        }
    }

    /// The static world plus the phase's placed bodies, and the carried object's proxy.
    fn phase_context(
        &mut self,
        world: &CollisionWorld,
        geometry: &PhaseGeometry,
        phase: usize,
        start: usize,
        base_xy: [f64; 2],
    ) -> PhaseContext {
        let mut w = world.clone();
        let mut malformed = Vec::new();
        for body in &geometry.placed {
            if let Err(e) = w.add(&body.name, body.shape.clone(), body.world_from_body) {
                malformed.push(format!("placed body: {e}"));
            }
        }
        let mut proxy = None;
        if let Some(a) = &geometry.attached {
            match CarriedProxy::new(a) {
                Ok(p) => proxy = Some(p),
                Err(e) => malformed.push(format!("carried {}: {e}", a.object)),
            }
        }
        for message in malformed {
            self.out.push(Issue {
                kind: IssueKind::Malformed,
                phase,
                point_index: start,
                t: 0.0,
                until_point: start,
                until_t: 0.0,
                message,
                base_xy,
            });
        }
        PhaseContext {
            phase,
            world: w,
            attached: if proxy.is_some() {
                geometry.attached.clone()
            } else {
                None
            },
            proxy,
        }
    }

    /// `a + t * (b - a)`, the base yaw on the circle.
    fn interpolate(&mut self, a: &[f64], b: &[f64], t: f64) -> Vec<f64> {
        self.model.difference(a, b, &mut self.diff);
        a.iter().zip(&self.diff).map(|(x, d)| x + t * d).collect()
    }

    /// Ascending fractions in `[0, 1]` (from 0 to 1 inclusive) of the states to check along
    /// segment `a -> b`.
    fn segment_samples(
        &mut self,
        a: &[f64],
        b: &[f64],
        attached: Option<&Attachment>,
    ) -> Result<Vec<f64>, String> {
        self.model.difference(a, b, &mut self.diff);
        let limits = self.model.limits();
        let (m, r) = (self.options.max_step_m, self.options.max_step_rad);
        let mut steps = self.diff[0].hypot(self.diff[1]) / m;
        for (j, d) in self.diff.iter().enumerate().skip(2) {
            let per = match limits[j].kind {
                JointKind::Linear => m,
                JointKind::Angular | JointKind::Wrapping => r,
            };
            steps = steps.max(d.abs() / per);
        }
        let steps = steps.ceil().max(1.0);
        if steps > MAX_STATES_PER_SEGMENT as f64 {
            return Err(format!(
                "needs {steps} states at the requested resolution (at most \
                 {MAX_STATES_PER_SEGMENT})"
            ));
        }
        let steps = steps as usize;
        let mut ts = Vec::with_capacity(steps + 1);
        ts.push(0.0);
        let mut prev = self.tracked_points(a, b, 0.0, attached);
        for k in 1..=steps {
            let t = k as f64 / steps as f64;
            let cur = self.tracked_points(a, b, t, attached);
            let t0 = (k - 1) as f64 / steps as f64;
            self.refine(a, b, attached, (t0, &prev), (t, &cur), 0, &mut ts);
            ts.push(t);
            if ts.len() > MAX_STATES_PER_SEGMENT {
                return Err(format!(
                    "needs more than {MAX_STATES_PER_SEGMENT} states to bound the \
                     end-effector motion"
                ));
            }
            prev = cur;
        }
        Ok(ts)
    }

    /// Pushes the fractions strictly between `lo` and `hi` needed so that tracked points move at
    /// most `max_step_m` between consecutive states.
    #[allow(clippy::too_many_arguments)]
    fn refine(
        &mut self,
        a: &[f64],
        b: &[f64],
        attached: Option<&Attachment>,
        lo: (f64, &[Point3<f64>]),
        hi: (f64, &[Point3<f64>]),
        depth: u32,
        out: &mut Vec<f64>,
    ) {
        let moved =
            lo.1.iter()
                .zip(hi.1)
                .map(|(p, q)| (p - q).norm())
                .fold(0.0, f64::max);
        if moved <= self.options.max_step_m || depth >= MAX_BISECTION_DEPTH {
            return;
        }
        let tm = 0.5 * (lo.0 + hi.0);
        let mid = self.tracked_points(a, b, tm, attached);
        self.refine(a, b, attached, lo, (tm, &mid), depth + 1, out);
        out.push(tm);
        self.refine(a, b, attached, (tm, &mid), hi, depth + 1, out);
    }

    /// World positions of the end-effector origin and, when carrying, the corners of the
    /// object's bounding box.
    fn tracked_points(
        &mut self,
        a: &[f64],
        b: &[f64],
        t: f64,
        attached: Option<&Attachment>,
    ) -> Vec<Point3<f64>> {
        let q = self.interpolate(a, b, t);
        self.state.update(self.model, &q);
        let mut pts = vec![self.state.ee_position(self.model)];
        if let Some(att) = attached {
            let pose = self.state.ee_pose(self.model) * att.ee_from_object;
            let (c, h) = att.shape.local_aabb();
            for i in 0..8 {
                let s = |bit: usize| if i & bit == 0 { -1.0 } else { 1.0 };
                let corner = Point3::new(c.x + s(1) * h.x, c.y + s(2) * h.y, c.z + s(4) * h.z);
                pts.push(pose * corner);
            }
        }
        pts
    }

    /// Checks one state and merges its failures into the open issues.
    fn check_state(&mut self, ctx: &mut PhaseContext, q: &[f64], point: usize, t: f64) {
        self.seq += 1;
        self.checked += 1;
        let mut causes = Vec::new();
        for (joint, value, limit) in self.model.limit_violations(q) {
            causes.push(Cause::Limit {
                joint,
                value,
                lower: limit.lower,
                upper: limit.upper,
            });
        }
        self.state.update(self.model, q);
        if let Some(first) = first_collision(self.model, &mut self.state, &ctx.world) {
            // Name every touching pair, not only the first, so that stretches merge by body.
            proximities(
                self.model,
                &mut self.state,
                &ctx.world,
                0.0,
                &mut self.scratch,
            );
            let links = self.model.links();
            let mut found = Vec::new();
            for p in self.scratch.iter().filter(|p| p.distance <= 0.0) {
                let link = links[p.link].name.clone();
                found.push(match p.other {
                    ProximityOther::World(b) => Cause::World {
                        link,
                        body: ctx.world.bodies()[b].name.clone(),
                    },
                    ProximityOther::Robot { link: l, .. } => {
                        self_cause(link, links[l].name.clone())
                    }
                });
            }
            let first = if first.self_collision {
                self_cause(first.link, first.other)
            } else {
                Cause::World {
                    link: first.link,
                    body: first.other,
                }
            };
            if !found.contains(&first) {
                found.insert(0, first);
            }
            for c in found {
                if !causes.contains(&c) {
                    causes.push(c);
                }
            }
        }
        if let (Some(proxy), Some(att)) = (&mut ctx.proxy, &ctx.attached) {
            let pose = self.state.ee_pose(self.model) * att.ee_from_object;
            for body in proxy.colliding_bodies(&pose, &ctx.world, &mut self.scratch) {
                let c = Cause::Carried {
                    object: att.object.clone(),
                    body,
                };
                if !causes.contains(&c) {
                    causes.push(c);
                }
            }
        }
        let base_xy = [q[0], q[1]];
        for cause in causes {
            self.record(ctx.phase, point, t, base_xy, cause);
        }
        // Close the stretches this state interrupted.
        let seq = self.seq;
        let (keep, done): (Vec<Open>, Vec<Open>) =
            self.open.drain(..).partition(|o| o.last_seq == seq);
        self.open = keep;
        self.out.extend(done.into_iter().map(Open::close));
    }

    fn record(&mut self, phase: usize, point: usize, t: f64, base_xy: [f64; 2], cause: Cause) {
        let key = cause.key();
        let seq = self.seq;
        let excess = match &cause {
            Cause::Limit {
                value,
                lower,
                upper,
                ..
            } => Some((*value, (lower - value).max(value - upper))),
            _ => None,
        };
        let link = match &cause {
            Cause::World { link, .. } => Some(link.clone()),
            _ => None,
        };
        if let Some(open) = self
            .open
            .iter_mut()
            .find(|o| o.key == key && o.last_seq + 1 >= seq)
        {
            open.last_seq = seq;
            open.issue.until_point = point;
            open.issue.until_t = t;
            if let Some(l) = link
                && !open.links.contains(&l)
            {
                open.links.push(l);
            }
            if let (Some(e), Some(w)) = (excess, open.worst)
                && e.1 > w.1
            {
                open.worst = Some(e);
            }
            return;
        }
        self.open.push(Open {
            key,
            issue: Issue {
                kind: cause.kind(),
                phase,
                point_index: point,
                t,
                until_point: point,
                until_t: t,
                message: String::new(),
                base_xy,
            },
            last_seq: seq,
            links: link.into_iter().collect(),
            worst: excess,
            cause,
        });
    }

    fn finish(mut self) -> VerifyReport {
        let open = std::mem::take(&mut self.open);
        self.out.extend(open.into_iter().map(Open::close));
        let mut issues = self.out;
        issues.sort_by(|a, b| {
            (a.point_index, a.t)
                .partial_cmp(&(b.point_index, b.t))
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        VerifyReport {
            ok: issues.is_empty(),
            checked_states: self.checked,
            issues,
        }
    }
}

/// The base xy of a point, or `[0, 0]` when it has none usable.
fn base_of(q: Option<&Vec<f64>>) -> [f64; 2] {
    match q.map(Vec::as_slice) {
        Some([x, y, ..]) if x.is_finite() && y.is_finite() => [*x, *y],
        _ => [0.0, 0.0],
    }
}

fn self_cause(a: String, b: String) -> Cause {
    if a <= b {
        Cause::SelfCollision { a, b }
    } else {
        Cause::SelfCollision { a: b, b: a }
    }
}

/// The carried object as a one-link robot: base (x, y, yaw), then a vertical prismatic joint,
/// a pitch joint and a roll joint, so `world_from_object = T(x, y, z) Rz(yaw) Ry(pitch) Rx(roll)`
/// covers every pose.
struct CarriedProxy {
    model: RobotModel,
    /// Index in the proxy's q of z, pitch and roll.
    vars: [usize; 3],
    state: FkState,
}

impl CarriedProxy {
    fn new(att: &Attachment) -> Result<CarriedProxy, String> {
        att.shape.validate()?;
        let t = att.ee_from_object.translation.vector;
        let r = att.ee_from_object.rotation.coords;
        if !t.iter().chain(r.iter()).all(|v| v.is_finite()) {
            return Err("ee_from_object is not finite".into());
        }
        let (origin, geometry) = match &att.shape {
            Shape::Box { half_extents: h } => (
                Point3::origin(),
                format!(r#"<box size="{} {} {}"/>"#, 2.0 * h.x, 2.0 * h.y, 2.0 * h.z),
            ),
            Shape::Cylinder {
                radius,
                half_length,
            } => (
                Point3::origin(),
                format!(
                    r#"<cylinder radius="{radius}" length="{}"/>"#,
                    2.0 * half_length
                ),
            ),
            Shape::Sphere { radius } => {
                (Point3::origin(), format!(r#"<sphere radius="{radius}"/>"#))
            }
            Shape::Capsule {
                radius,
                half_length,
            } => (
                Point3::origin(),
                format!(
                    r#"<capsule radius="{radius}" length="{}"/>"#,
                    2.0 * half_length
                ),
            ),
            Shape::Convex { .. } => {
                let (c, h) = att.shape.local_aabb();
                (
                    c,
                    format!(
                        r#"<box size="{} {} {}"/>"#,
                        (2.0 * h.x).max(1e-6),
                        (2.0 * h.y).max(1e-6),
                        (2.0 * h.z).max(1e-6)
                    ),
                )
            }
        };
        let urdf = format!(
            r#"<robot name="carried_object">
  <link name="carried_root"/>
  <link name="carried_z_link"/>
  <link name="carried_pitch_link"/>
  <link name="carried_object">
    <collision><origin xyz="{} {} {}"/><geometry>{geometry}</geometry></collision>
  </link>
  <joint name="carried_z" type="prismatic"><parent link="carried_root"/><child link="carried_z_link"/>
    <axis xyz="0 0 1"/><limit lower="-1000" upper="1000" effort="1" velocity="1"/></joint>
  <joint name="carried_pitch" type="continuous"><parent link="carried_z_link"/><child link="carried_pitch_link"/>
    <axis xyz="0 1 0"/></joint>
  <joint name="carried_roll" type="continuous"><parent link="carried_pitch_link"/><child link="carried_object"/>
    <axis xyz="1 0 0"/></joint>
</robot>"#,
            origin.x, origin.y, origin.z
        );
        let model = RobotModel::from_urdf_str(&urdf, "carried_object")
            .map_err(|e| format!("cannot build its collision proxy: {e}"))?;
        let var = |name: &str| {
            model
                .joint_names()
                .iter()
                .position(|n| n == name)
                .ok_or_else(|| format!("collision proxy lacks joint {name}"))
        };
        let vars = [
            var("carried_z")?,
            var("carried_pitch")?,
            var("carried_roll")?,
        ];
        if model.dof() != 6 {
            return Err(format!("collision proxy has {} joints, not 6", model.dof()));
        }
        let state = FkState::new(&model);
        Ok(CarriedProxy { model, vars, state })
    }

    /// The proxy configuration placing the object link at `world_from_object`.
    fn configuration(&self, world_from_object: &Isometry3<f64>) -> Vec<f64> {
        let p = world_from_object.translation.vector;
        let (roll, pitch, yaw) = world_from_object.rotation.euler_angles();
        let mut q = vec![0.0; 6];
        q[0] = p.x;
        q[1] = p.y;
        q[2] = yaw;
        q[self.vars[0]] = p.z;
        q[self.vars[1]] = pitch;
        q[self.vars[2]] = roll;
        q
    }

    /// Names of the world bodies the object touches at `world_from_object`.
    fn colliding_bodies(
        &mut self,
        world_from_object: &Isometry3<f64>,
        world: &CollisionWorld,
        scratch: &mut Vec<robots::Proximity>,
    ) -> Vec<String> {
        let q = self.configuration(world_from_object);
        let state = &mut self.state;
        state.update(&self.model, &q);
        let Some(first) = first_collision(&self.model, state, world) else {
            return Vec::new();
        };
        proximities(&self.model, state, world, 0.0, scratch);
        let mut names: Vec<String> = Vec::new();
        for p in scratch.iter().filter(|p| p.distance <= 0.0) {
            if let ProximityOther::World(b) = p.other {
                let name = &world.bodies()[b].name;
                if !names.contains(name) {
                    names.push(name.clone());
                }
            }
        }
        if !names.contains(&first.other) {
            names.insert(0, first.other);
        }
        names
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn proxy_places_the_object_exactly() {
        let att = Attachment {
            object: "o".into(),
            shape: Shape::Box {
                half_extents: Vector3::new(0.1, 0.2, 0.3),
            },
            ee_from_object: Isometry3::identity(),
        };
        let proxy = CarriedProxy::new(&att).unwrap();
        for (rpy, t) in [
            ([0.3, -1.2, 2.5], [1.0, -2.0, 0.7]),
            ([-2.9, 1.5, -0.4], [0.0, 0.5, 1.3]),
            ([0.0, 0.0, 0.0], [3.0, 3.0, 0.0]),
        ] {
            let pose = Isometry3::from_parts(
                Translation3::new(t[0], t[1], t[2]),
                UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
            );
            let q = proxy.configuration(&pose);
            let mut s = FkState::new(&proxy.model);
            s.update(&proxy.model, &q);
            let got = s.ee_pose(&proxy.model);
            assert!((got.translation.vector - pose.translation.vector).norm() < 1e-9);
            assert!(got.rotation.angle_to(&pose.rotation) < 1e-9);
        }
    }

    #[test]
    fn proxy_detects_overlap_with_a_body() {
        let att = Attachment {
            object: "o".into(),
            shape: Shape::Cylinder {
                radius: 0.05,
                half_length: 0.1,
            },
            ee_from_object: Isometry3::identity(),
        };
        let mut proxy = CarriedProxy::new(&att).unwrap();
        let mut world = CollisionWorld::new();
        world
            .add(
                "slab",
                Shape::Box {
                    half_extents: Vector3::new(1.0, 1.0, 0.01),
                },
                Isometry3::translation(0.0, 0.0, 1.0),
            )
            .unwrap();
        let mut scratch = Vec::new();
        // Upright, centre 0.12 below the slab: the top end (0.1) stays clear.
        let clear = Isometry3::translation(0.3, 0.2, 0.88);
        assert!(
            proxy
                .colliding_bodies(&clear, &world, &mut scratch)
                .is_empty()
        );
        // Tilted 90 degrees about x: now it is only 0.05 high and clears even more.
        let tilted = Isometry3::from_parts(
            Translation3::new(0.3, 0.2, 0.93),
            UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.0),
        );
        assert!(
            proxy
                .colliding_bodies(&tilted, &world, &mut scratch)
                .is_empty()
        );
        // Upright at 0.93: the top end pokes into the slab.
        let hit = Isometry3::translation(0.3, 0.2, 0.93);
        assert_eq!(
            proxy.colliding_bodies(&hit, &world, &mut scratch),
            vec!["slab".to_string()]
        );
    }

    #[test]
    fn limit_messages_show_enough_digits() {
        assert_eq!(
            format_limit("j", -2.4, -2.32, 0.0),
            "joint j = -2.40 beyond [-2.32, 0.00]"
        );
        assert_eq!(
            format_limit("j", 0.001, -1.0, 0.0),
            "joint j = 0.0010 beyond [-1.0000, 0.0000]"
        );
    }
}
