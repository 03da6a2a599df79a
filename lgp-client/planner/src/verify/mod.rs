//! The independent verifier of a plan. It takes only the task (robot, scene, the seed's
//! instance, the goal), the action sequence and the trajectory, and rebuilds each phase's world
//! itself ([`world`]): where every object rests, what the hand holds from which point on, where
//! a released object comes to rest. It shares no state and no collision code with the planner's
//! search or optimisers: its collision queries are its own ([`solids`], parry's intersection
//! test and contact depth on the robot's declared link shapes).
//!
//! # What is checked
//! - The input: joint names, one phase per action, phase starts, finite values; every action
//!   has a geometric meaning ([`crate::actions`]).
//! - Continuity: consecutive points differ by at most [`VerifyOptions::max_point_step_rad`] per
//!   revolute joint (yaw included, which is continuous: a step never wraps) and
//!   [`VerifyOptions::max_point_step_m`] for the base (xy) and prismatic joints.
//! - Timing: one `time_from_start` per point, 0 first, strictly increasing; every joint's speed
//!   between consecutive points (the base's in the plane) within its limit
//!   ([`robots::MotionLimits`]) plus [`VerifyOptions::velocity_tolerance`], and so are the
//!   accelerations between segments (the robot stopping at every phase boundary); the gripper
//!   events, when given, as the actions imply.
//! - What a controller executes: linear interpolation in joint space between consecutive
//!   points, checked at most [`VerifyOptions::max_step_m`] (base xy, prismatic joints, the end
//!   effector and anything it holds) and [`VerifyOptions::max_step_rad`] apart, for joint
//!   limits, self-collision, every link against every static body, the drawer and every object,
//!   and what the hand holds against everything but the hand.
//! - Allowed contacts: the hand links (robot.toml `[grasp] hand_links`) may touch what the
//!   phase's action grasps during its last [`VerifyOptions::touch_travel`] of end-effector
//!   travel, and what the previous action released during its first; while the hand holds the
//!   drawer they may touch the drawer. The held drawer slides in its own cabinet. Nothing else
//!   may touch.
//! - The switches: a grasp needs an empty hand within [`VerifyOptions::grasp_reach`] of the
//!   object's centre (or the knob's); a release needs the hand to hold it; a released object
//!   must be let go of within [`VerifyOptions::tilt_tolerance`] of upright, fall at most
//!   [`VerifyOptions::max_fall`], and come to rest with its centre over what it lands on; the
//!   held drawer must stay on its rail.
//! - The goal, read off the final world ([`goals`]).
//!
//! # Issues
//! Consecutive failing states with the same cause merge into one [`Issue`] spanning
//! `[point_index + t, until_point + until_t]`; a collision's message gives its deepest
//! penetration.

mod goals;
mod solids;
mod world;

use std::fmt;

use nalgebra::{Isometry3, Point3};
use robots::{FkState, JointKind, RobotModel};
use serde::{Deserialize, Serialize};

use crate::actions::{Holding, PlanAction, Step};
use crate::task::Task;
use crate::trajectory::{EventKind, GripperEvent, Trajectory};
use solids::{RobotSolids, Solid, penetration};
use world::{Held, World};

pub use goals::FinalObject;

/// Most checked states in one segment; past it the segment is malformed.
const MAX_STATES_PER_SEGMENT: usize = 1_000_000;

/// How densely and how strictly the verifier checks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VerifyOptions {
    /// Largest motion between checked states of the base (xy), a prismatic joint, the end
    /// effector and anything the hand holds, metres (default 0.005).
    pub max_step_m: f64,
    /// Largest motion between checked states of a revolute joint (base yaw included), radians
    /// (default 0.5 degree).
    pub max_step_rad: f64,
    /// End-effector travel over which the hand links may touch what they grasp (before the
    /// grasp) or let go of (after the release), metres (default 0.05).
    pub touch_travel: f64,
    /// Largest distance from the hand's point to the centre of what it grasps, metres
    /// (default 0.02).
    pub grasp_reach: f64,
    /// Largest angle from upright at which an object may be let go of, radians (default 10
    /// degrees).
    pub tilt_tolerance: f64,
    /// Largest fall of a released object onto what it lands on, metres (default 0.3).
    pub max_fall: f64,
    /// Largest distance of the held drawer from its rail, metres (default 0.005).
    pub rail_tolerance: f64,
    /// Largest turn of the held drawer away from its orientation, radians (default 2 degrees).
    pub rail_turn_tolerance: f64,
    /// Largest step of a revolute joint between consecutive points, radians (default 0.1).
    pub max_point_step_rad: f64,
    /// Largest step of the base (xy) or a prismatic joint between consecutive points, metres
    /// (default 0.05).
    pub max_point_step_m: f64,
    /// Relative excess over a velocity or acceleration limit still accepted (default 0.01).
    pub velocity_tolerance: f64,
}

impl Default for VerifyOptions {
    fn default() -> Self {
        VerifyOptions {
            max_step_m: 0.005,
            max_step_rad: 0.5f64.to_radians(),
            touch_travel: 0.05,
            grasp_reach: 0.02,
            tilt_tolerance: 10f64.to_radians(),
            max_fall: 0.3,
            rail_tolerance: 0.005,
            rail_turn_tolerance: 2f64.to_radians(),
            max_point_step_rad: crate::timing::MAX_STEP_RAD,
            max_point_step_m: crate::timing::MAX_STEP_M,
            velocity_tolerance: 0.01,
        }
    }
}

/// What kind of problem an [`Issue`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum IssueKind {
    /// Two things touch that may not: self-collision, a link and a body, what the hand holds
    /// and something else.
    Collision,
    /// A joint outside its limits.
    JointLimit,
    /// The input is not a well-formed plan (wrong lengths, non-finite values, phase mismatch,
    /// unknown actions, gripper events that disagree with the actions).
    Malformed,
    /// Consecutive points too far apart.
    Continuity,
    /// Missing or inconsistent timing, or a velocity over its limit.
    Timing,
    /// A grasp or release the world does not allow (hand not at the object, hand full or
    /// empty), or the held drawer off its rail.
    Switch,
    /// A released object does not come to rest as placed (tilted, falling far, tipping).
    Settle,
}

impl fmt::Display for IssueKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            IssueKind::Collision => "collision",
            IssueKind::JointLimit => "joint limit",
            IssueKind::Malformed => "malformed",
            IssueKind::Continuity => "continuity",
            IssueKind::Timing => "timing",
            IssueKind::Switch => "switch",
            IssueKind::Settle => "settle",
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
    /// Human-readable description, e.g. `collision between r_upper_arm_link and block_b
    /// (42.1 mm deep)`, `joint r_elbow_flex_joint = -2.40 beyond [-2.32, 0.00]`,
    /// `carried block_red collides with table_middle (3.0 mm deep)`.
    pub message: String,
    /// Base position (x, y) at the first failing state (`[0, 0]` when there is none usable).
    pub base_xy: [f64; 2],
    /// Deepest penetration along the stretch, metres (collisions only, else 0).
    #[serde(default)]
    pub depth: f64,
}

impl Issue {
    /// An issue found at one location `at` (segment start, fraction along it), ending there
    /// until a later state carries it on.
    fn starting(
        kind: IssueKind,
        phase: usize,
        at: (usize, f64),
        base_xy: [f64; 2],
        message: String,
        depth: f64,
    ) -> Self {
        Self {
            kind,
            phase,
            point_index: at.0,
            t: at.1,
            until_point: at.0,
            until_t: at.1,
            message,
            base_xy,
            depth,
        }
    }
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

/// The verdict on a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerifyReport {
    /// Whether no issue was found (the goal aside).
    pub ok: bool,
    /// Number of states checked (points and interpolated states).
    pub checked_states: usize,
    /// The problems found, ordered by where they start.
    pub issues: Vec<Issue>,
    /// Whether the goal holds in the final world ...
    pub goal_holds: bool,
    /// ... and if not, why.
    pub goal_reason: Option<String>,
    /// Where the objects ended.
    pub final_objects: Vec<FinalObject>,
}

impl VerifyReport {
    /// Issues of one kind.
    pub fn issues_of(&self, kind: IssueKind) -> impl Iterator<Item = &Issue> + '_ {
        self.issues.iter().filter(move |i| i.kind == kind)
    }

    /// Whether the plan is verified and reaches the goal.
    pub fn verified(&self) -> bool {
        self.ok && self.goal_holds
    }
}

/// The end-effector travel over which the hand may touch what it grasps or lets go of: the
/// scenario's `[task] touch_travel`, else `options`'.
pub fn touch_travel(task: &Task, options: &VerifyOptions) -> f64 {
    task.touch_travel.unwrap_or(options.touch_travel)
}

/// Verifies the plan `actions` with trajectory `traj` for `task`. Never panics on malformed
/// input: problems with the input are [`IssueKind::Malformed`] issues.
pub fn verify_plan(
    task: &Task,
    actions: &[PlanAction],
    traj: &Trajectory,
    options: &VerifyOptions,
) -> VerifyReport {
    let model = task.workspace.model();
    let mut rec = Recorder::default();
    let mut malformed = structural(model, actions, traj, options);
    let steps: Vec<Step<'_>> = actions
        .iter()
        .enumerate()
        .filter_map(|(i, a)| match Step::new(&a.name, &a.args) {
            Ok(s) => Some(s),
            Err(e) => {
                malformed.push(format!("action {i}: {e}"));
                None
            }
        })
        .collect();
    let world = match World::of_scene(&task.scene) {
        Ok(w) => Some(w),
        Err(e) => {
            malformed.push(format!("the scene: {e}"));
            None
        }
    };
    let (Some(mut world), true) = (world, malformed.is_empty()) else {
        for m in malformed {
            rec.issue(
                IssueKind::Malformed,
                0,
                (0, 0.0),
                base_of(traj.points.first()),
                m,
            );
        }
        return rec.finish(false, Some("the plan is malformed".to_string()), Vec::new());
    };
    executable(model, &steps, traj, task, options, &mut rec);
    let options = &VerifyOptions {
        touch_travel: touch_travel(task, options),
        ..*options
    };
    let mut walker = Walker::new(model, options);
    for (k, step) in steps.iter().enumerate() {
        let Some((start, end)) = traj.phase_range(k) else {
            continue;
        };
        walker.phase(&mut world, &mut rec, traj, k, (start, end), &steps);
        walker.switch(task, &mut world, &mut rec, traj, k, end, step);
    }
    let (goal_holds, reason) = match goals::check(task, &world) {
        Ok(()) => (true, None),
        Err(e) => (false, Some(e)),
    };
    rec.checked = walker.checked;
    rec.finish(goal_holds, reason, goals::final_objects(&world))
}

/// Problems that make the trajectory impossible to walk phase by phase.
fn structural(
    model: &RobotModel,
    actions: &[PlanAction],
    traj: &Trajectory,
    options: &VerifyOptions,
) -> Vec<String> {
    let mut out = Vec::new();
    for (what, v) in [
        ("max_step_m", options.max_step_m),
        ("max_step_rad", options.max_step_rad),
        ("max_point_step_m", options.max_point_step_m),
        ("max_point_step_rad", options.max_point_step_rad),
    ] {
        if !(v.is_finite() && v > 0.0) {
            out.push(format!("{what} must be positive and finite, got {v}"));
        }
    }
    for (what, v) in [
        ("touch_travel", options.touch_travel),
        ("grasp_reach", options.grasp_reach),
        ("tilt_tolerance", options.tilt_tolerance),
        ("max_fall", options.max_fall),
        ("rail_tolerance", options.rail_tolerance),
        ("rail_turn_tolerance", options.rail_turn_tolerance),
        ("velocity_tolerance", options.velocity_tolerance),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            out.push(format!("{what} must be finite and not negative, got {v}"));
        }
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
    if traj.phase_starts.len() != actions.len() {
        out.push(format!(
            "{} phases for {} actions (phase k is the motion that ends at action k)",
            traj.phase_starts.len(),
            actions.len()
        ));
    }
    if traj.phase_starts.first().is_some_and(|&s| s != 0) {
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
    for (i, q) in traj.points.iter().enumerate() {
        if let Err(e) = model.check_configuration(q) {
            out.push(format!("point {i}: {e}"));
            break;
        }
    }
    out
}

/// Continuity, timing and the gripper events of `traj`.
fn executable(
    model: &RobotModel,
    steps: &[Step<'_>],
    traj: &Trajectory,
    task: &Task,
    options: &VerifyOptions,
    rec: &mut Recorder,
) {
    continuity(model, traj, options, rec);
    timing(model, traj, options, rec);
    accelerations(model, traj, options, rec);
    gripper_events(steps, traj, task, rec);
}

/// The phase that point `i` of `traj` belongs to.
fn phase_of(traj: &Trajectory, i: usize) -> usize {
    traj.phase_starts.iter().rposition(|&s| s <= i).unwrap_or(0)
}

/// Consecutive points at most [`VerifyOptions::max_point_step_m`] of base or prismatic travel
/// and [`VerifyOptions::max_point_step_rad`] of any angle apart (a wrapped yaw named as such).
fn continuity(model: &RobotModel, traj: &Trajectory, options: &VerifyOptions, rec: &mut Recorder) {
    let limits = model.limits();
    let phase_of = |i: usize| phase_of(traj, i);
    for (i, w) in traj.points.windows(2).enumerate() {
        let base = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        let mut worst: Option<String> = None;
        if base > options.max_point_step_m + 1e-9 {
            worst = Some(format!(
                "the base moves {:.3} m between points {i} and {} (at most {:.3})",
                base,
                i + 1,
                options.max_point_step_m
            ));
        }
        for j in 2..w[0].len() {
            let (step, bound, unit) = match limits[j].kind {
                JointKind::Linear => (options.max_point_step_m, options.max_point_step_m, "m"),
                JointKind::Angular | JointKind::Wrapping => (
                    options.max_point_step_rad,
                    options.max_point_step_rad,
                    "rad",
                ),
            };
            let d = (w[1][j] - w[0][j]).abs();
            if d > step + 1e-9 && worst.is_none() {
                worst = Some(format!(
                    "{} moves {d:.3} {unit} between points {i} and {} (at most {bound:.3}){}",
                    model.joint_names()[j],
                    i + 1,
                    if j == 2 && d > std::f64::consts::PI {
                        ": the yaw wraps instead of turning"
                    } else {
                        ""
                    }
                ));
            }
        }
        if let Some(m) = worst {
            rec.issue(
                IssueKind::Continuity,
                phase_of(i),
                (i, 0.0),
                [w[0][0], w[0][1]],
                m,
            );
        }
    }
}

/// One time per point, from 0 and increasing, and every segment's velocities within the
/// limits plus [`VerifyOptions::velocity_tolerance`].
fn timing(model: &RobotModel, traj: &Trajectory, options: &VerifyOptions, rec: &mut Recorder) {
    let phase_of = |i: usize| phase_of(traj, i);
    let times = &traj.time_from_start;
    if times.len() != traj.points.len() {
        rec.issue(
            IssueKind::Timing,
            0,
            (0, 0.0),
            base_of(traj.points.first()),
            format!(
                "{} times for {} points: a trajectory is executed by its time_from_start",
                times.len(),
                traj.points.len()
            ),
        );
    } else {
        if times.first().is_some_and(|t| *t != 0.0) {
            rec.issue(
                IssueKind::Timing,
                0,
                (0, 0.0),
                base_of(traj.points.first()),
                format!("time_from_start begins at {}, not 0", times[0]),
            );
        }
        let motion = model.motion_limits();
        let tol = 1.0 + options.velocity_tolerance;
        for (i, w) in traj.points.windows(2).enumerate() {
            let dt = times[i + 1] - times[i];
            let at = base_of(traj.points.get(i));
            if !(dt.is_finite() && dt > 0.0) {
                rec.issue(
                    IssueKind::Timing,
                    phase_of(i),
                    (i, 0.0),
                    at,
                    format!(
                        "time_from_start does not increase from point {i} to {} ({} to {})",
                        i + 1,
                        times[i],
                        times[i + 1]
                    ),
                );
                continue;
            }
            let base = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) / dt;
            let mut over = None;
            if base > motion.base_speed() * tol {
                over = Some(format!(
                    "the base moves at {base:.3} m/s, over its limit {:.3}",
                    motion.base_speed()
                ));
            }
            for (j, (b, a)) in w[1].iter().zip(&w[0]).enumerate().skip(2) {
                let v = (b - a).abs() / dt;
                if v > motion.velocity[j] * tol && over.is_none() {
                    over = Some(format!(
                        "{} moves at {v:.3}, over its limit {:.3}",
                        model.joint_names()[j],
                        motion.velocity[j]
                    ));
                }
            }
            if let Some(m) = over {
                rec.stretch(
                    IssueKind::Timing,
                    phase_of(i),
                    (i, 0.0),
                    at,
                    &format!("timing/{i}"),
                    m,
                    0.0,
                );
            }
        }
    }
}

/// The trajectory's gripper events, when it gives them, are the ones its actions mean.
fn gripper_events(steps: &[Step<'_>], traj: &Trajectory, task: &Task, rec: &mut Recorder) {
    if !traj.events.is_empty() {
        let knob = task
            .scene
            .cabinets
            .first()
            .map(|c| c.drawer.knob.name.as_str());
        let expected = expected_events(traj, steps, knob);
        if traj.events != expected {
            let first = traj
                .events
                .iter()
                .zip(&expected)
                .position(|(a, b)| a != b)
                .unwrap_or(traj.events.len().min(expected.len()));
            let say = |e: Option<&GripperEvent>| {
                e.map_or_else(
                    || "nothing".to_string(),
                    |e| format!("{:?} {} at point {}", e.kind, e.object, e.point).to_lowercase(),
                )
            };
            rec.issue(
                IssueKind::Malformed,
                0,
                (0, 0.0),
                base_of(traj.points.first()),
                format!(
                    "gripper event {first} says {}; the actions mean {}",
                    say(traj.events.get(first)),
                    say(expected.get(first))
                ),
            );
        }
    }
}

/// Accelerations as a controller interpolating linearly in time sees them: between two
/// segments, the change of velocity over the mean of their durations; at a phase boundary (the
/// hand grasps or lets go there) the robot stops, so into it from the last segment's velocity
/// over half that segment, and out of it likewise. Each within its limit plus
/// [`VerifyOptions::velocity_tolerance`].
fn accelerations(
    model: &RobotModel,
    traj: &Trajectory,
    options: &VerifyOptions,
    rec: &mut Recorder,
) {
    let times = &traj.time_from_start;
    let n = traj.points.len();
    let increasing = times
        .windows(2)
        .all(|w| (w[1] - w[0]).is_finite() && w[1] > w[0]);
    if times.len() != n || n < 2 || !increasing {
        return; // reported by the timing checks
    }
    let limits = model.motion_limits();
    let tol = 1.0 + options.velocity_tolerance;
    let names = model.joint_names();
    let velocity = |k: usize| -> Vec<f64> {
        let dt = times[k + 1] - times[k];
        traj.points[k + 1]
            .iter()
            .zip(&traj.points[k])
            .map(|(b, a)| (b - a) / dt)
            .collect()
    };
    let zero = vec![0.0; model.dof()];
    let phase_of = |i: usize| traj.phase_starts.iter().rposition(|&s| s <= i).unwrap_or(0);
    let stop = |k: usize| k == 0 || k == n - 1 || traj.phase_starts.contains(&k);
    let check = |k: usize, from: &[f64], to: &[f64], dt: f64, rec: &mut Recorder| {
        let base = (to[0] - from[0]).hypot(to[1] - from[1]) / dt;
        let mut over = None;
        if base > limits.base_acceleration() * tol {
            over = Some(format!(
                "the base accelerates at {base:.3} m/s^2 at point {k}, over its limit {:.3}",
                limits.base_acceleration()
            ));
        }
        for j in 2..from.len() {
            let a = (to[j] - from[j]).abs() / dt;
            if a > limits.acceleration[j] * tol && over.is_none() {
                over = Some(format!(
                    "{} accelerates at {a:.3} at point {k}, over its limit {:.3}",
                    names[j], limits.acceleration[j]
                ));
            }
        }
        if let Some(m) = over {
            rec.stretch(
                IssueKind::Timing,
                phase_of(k),
                (k, 0.0),
                base_of(traj.points.get(k)),
                &format!("accel/{k}"),
                m,
                0.0,
            );
        }
    };
    for k in 0..n {
        if stop(k) {
            if k > 0 {
                check(
                    k,
                    &velocity(k - 1),
                    &zero,
                    0.5 * (times[k] - times[k - 1]),
                    rec,
                );
            }
            if k + 1 < n {
                check(k, &zero, &velocity(k), 0.5 * (times[k + 1] - times[k]), rec);
            }
        } else {
            let dt = 0.5 * (times[k + 1] - times[k - 1]);
            check(k, &velocity(k - 1), &velocity(k), dt, rec);
        }
    }
}

/// The gripper events the actions imply, in the verifier's own reading.
fn expected_events(traj: &Trajectory, steps: &[Step<'_>], knob: Option<&str>) -> Vec<GripperEvent> {
    let mut out = Vec::new();
    for (k, s) in steps.iter().enumerate() {
        let Some((_, end)) = traj.phase_range(k) else {
            continue;
        };
        let name = |h: Holding<'_>| match h {
            Holding::Object(o) => Some(o.to_string()),
            Holding::Drawer => knob.map(str::to_string),
        };
        for (kind, what) in [
            (EventKind::Grasp, s.grasps().and_then(name)),
            (EventKind::Release, s.releases().and_then(name)),
        ] {
            if let Some(object) = what {
                out.push(GripperEvent {
                    point: end,
                    kind,
                    object,
                });
            }
        }
    }
    out
}

/// The base xy of a point, or `[0, 0]` when it has none usable.
fn base_of(q: Option<&Vec<f64>>) -> [f64; 2] {
    match q.map(Vec::as_slice) {
        Some([x, y, ..]) if x.is_finite() && y.is_finite() => [*x, *y],
        _ => [0.0, 0.0],
    }
}

/// Why a state fails, before merging into issues.
#[derive(Debug, Clone, PartialEq)]
enum Cause {
    Limit {
        joint: String,
        value: f64,
        lower: f64,
        upper: f64,
    },
    /// A robot link touching a body, a drawer part or an object.
    World {
        link: String,
        body: String,
    },
    SelfCollision {
        a: String,
        b: String,
    },
    /// What the hand holds (an object, or an object riding in the held drawer) touching
    /// something.
    Carried {
        object: String,
        body: String,
    },
    /// The held drawer touching something.
    Drawer {
        part: String,
        body: String,
    },
}

impl Cause {
    fn kind(&self) -> IssueKind {
        match self {
            Cause::Limit { .. } => IssueKind::JointLimit,
            _ => IssueKind::Collision,
        }
    }

    /// States with the same key and consecutive in time merge into one issue; world
    /// collisions by body, so that one stretch names every link that touches it.
    fn key(&self) -> String {
        match self {
            Cause::Limit { joint, .. } => format!("limit/{joint}"),
            Cause::World { body, .. } => format!("world/{body}"),
            Cause::SelfCollision { a, b } => format!("self/{a}/{b}"),
            Cause::Carried { object, body } => format!("carried/{object}/{body}"),
            Cause::Drawer { body, .. } => format!("drawer/{body}"),
        }
    }

    fn message(&self, links: &[String], depth: f64, worst: f64) -> String {
        let deep = format!("{:.1} mm deep", 1e3 * depth);
        match self {
            Cause::Limit {
                joint,
                lower,
                upper,
                ..
            } => format_limit(joint, worst, *lower, *upper),
            Cause::World { link, body } => match links {
                [] => format!("collision between {link} and {body} ({deep})"),
                [first] => format!("collision between {first} and {body} ({deep})"),
                [first, rest @ ..] => format!(
                    "collision between {first} and {body} ({deep}; also {})",
                    rest.join(", ")
                ),
            },
            Cause::SelfCollision { a, b } => format!("self-collision between {a} and {b} ({deep})"),
            Cause::Carried { object, body } => {
                format!("carried {object} collides with {body} ({deep})")
            }
            Cause::Drawer { part, body } => {
                format!("the held drawer's {part} collides with {body} ({deep})")
            }
        }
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

/// An issue still being extended.
#[derive(Debug)]
struct Open {
    key: String,
    issue: Issue,
    last_seq: u64,
    /// Robot links involved (world collisions), in first-seen order.
    links: Vec<String>,
    /// For a limit, the worst value; else unused.
    worst: (f64, f64),
    cause: Option<Cause>,
}

/// Issues found so far, with stretches still open.
#[derive(Debug, Default)]
struct Recorder {
    /// Sequence number of the current checked state.
    seq: u64,
    open: Vec<Open>,
    out: Vec<Issue>,
    checked: usize,
}

impl Recorder {
    /// A one-off issue at one location.
    fn issue(
        &mut self,
        kind: IssueKind,
        phase: usize,
        at: (usize, f64),
        base_xy: [f64; 2],
        message: String,
    ) {
        self.out
            .push(Issue::starting(kind, phase, at, base_xy, message, 0.0));
    }

    /// The open stretch of `key` (a collision's when `of_cause` is false, a state failure's
    /// when it is true) that the previous state left open, carried on to `at` with `depth`.
    fn carry_on(
        &mut self,
        key: &str,
        of_cause: bool,
        at: (usize, f64),
        depth: f64,
    ) -> Option<&mut Open> {
        let seq = self.seq;
        let o = self
            .open
            .iter_mut()
            .find(|o| o.key == key && o.last_seq + 1 >= seq && o.cause.is_some() == of_cause)?;
        o.last_seq = seq;
        o.issue.until_point = at.0;
        o.issue.until_t = at.1;
        o.issue.depth = o.issue.depth.max(depth);
        Some(o)
    }

    /// An issue that merges with the same `key` at the previous state (or segment).
    #[allow(clippy::too_many_arguments)]
    fn stretch(
        &mut self,
        kind: IssueKind,
        phase: usize,
        at: (usize, f64),
        base_xy: [f64; 2],
        key: &str,
        message: String,
        depth: f64,
    ) {
        self.seq += 1;
        let seq = self.seq;
        let family = key.split('/').next().unwrap_or(key).to_string();
        if self.carry_on(&family, false, at, depth).is_some() {
            return;
        }
        self.open.push(Open {
            key: family,
            issue: Issue::starting(kind, phase, at, base_xy, message, depth),
            last_seq: seq,
            links: Vec::new(),
            worst: (0.0, 0.0),
            cause: None,
        });
    }

    /// The failures of one checked state (`seq` already advanced by [`Recorder::next_state`]).
    fn state(
        &mut self,
        phase: usize,
        at: (usize, f64),
        base_xy: [f64; 2],
        causes: Vec<(Cause, f64)>,
    ) {
        let seq = self.seq;
        for (cause, depth) in causes {
            let key = cause.key();
            let link = match &cause {
                Cause::World { link, .. } => Some(link.clone()),
                _ => None,
            };
            let excess = match &cause {
                Cause::Limit {
                    value,
                    lower,
                    upper,
                    ..
                } => (*value, (lower - value).max(value - upper)),
                _ => (0.0, 0.0),
            };
            if let Some(o) = self.carry_on(&key, true, at, depth) {
                if let Some(l) = link
                    && !o.links.contains(&l)
                {
                    o.links.push(l);
                }
                if excess.1 > o.worst.1 {
                    o.worst = excess;
                }
                continue;
            }
            self.open.push(Open {
                key,
                issue: Issue::starting(cause.kind(), phase, at, base_xy, String::new(), depth),
                last_seq: seq,
                links: link.into_iter().collect(),
                worst: excess,
                cause: Some(cause),
            });
        }
        self.close_stale();
    }

    /// Advances to the next checked state.
    fn next_state(&mut self) {
        self.seq += 1;
        self.checked += 1;
    }

    /// Closes the stretches the current state interrupted.
    fn close_stale(&mut self) {
        let seq = self.seq;
        let (keep, done): (Vec<Open>, Vec<Open>) =
            self.open.drain(..).partition(|o| o.last_seq == seq);
        self.open = keep;
        self.out.extend(done.into_iter().map(close));
    }

    fn finish(
        mut self,
        goal_holds: bool,
        goal_reason: Option<String>,
        final_objects: Vec<FinalObject>,
    ) -> VerifyReport {
        let open = std::mem::take(&mut self.open);
        self.out.extend(open.into_iter().map(close));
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
            goal_holds,
            goal_reason,
            final_objects,
        }
    }
}

fn close(mut o: Open) -> Issue {
    if let Some(c) = &o.cause {
        o.issue.message = c.message(&o.links, o.issue.depth, o.worst.0);
    }
    o.issue
}

/// Walks the phases: dense states, the contacts allowed at each, the switches.
struct Walker<'m> {
    model: &'m RobotModel,
    options: VerifyOptions,
    state: FkState,
    robot: RobotSolids,
    hand: Vec<bool>,
    checked: usize,
    scratch: Vec<(usize, f64)>,
    self_scratch: Vec<(usize, usize, f64)>,
}

/// What the hand links may touch at one state: what the phase's action grasps (`approach`,
/// when `near_end`), what the previous action let go of (`retreat`, when `near_start`), and the
/// drawer while the hand holds it.
fn allowed_at<'a>(
    approach: &'a [String],
    retreat: &'a [String],
    near_end: bool,
    near_start: bool,
    world: &World,
) -> Allowed<'a> {
    let mut names: Vec<&str> = Vec::new();
    if near_end {
        names.extend(approach.iter().map(String::as_str));
    }
    if near_start {
        names.extend(retreat.iter().map(String::as_str));
    }
    Allowed {
        names,
        drawer: matches!(world.held, Held::Drawer { .. }),
    }
}

/// What the hand links may touch at one state.
struct Allowed<'a> {
    /// Names (objects, the knob) the hand may touch here.
    names: Vec<&'a str>,
    /// The hand holds the drawer: it may touch the drawer.
    drawer: bool,
}

impl<'m> Walker<'m> {
    fn new(model: &'m RobotModel, options: &VerifyOptions) -> Walker<'m> {
        let mut hand = vec![false; model.links().len()];
        for &l in model.hand_links() {
            hand[l] = true;
        }
        Walker {
            model,
            options: *options,
            state: FkState::new(model),
            robot: RobotSolids::new(model),
            hand,
            checked: 0,
            scratch: Vec::new(),
            self_scratch: Vec::new(),
        }
    }

    fn link(&self, l: usize) -> String {
        self.model.links()[l].name.clone()
    }

    fn ee_at(&mut self, q: &[f64]) -> Isometry3<f64> {
        self.state.update(self.model, q);
        self.state.ee_pose(self.model)
    }

    /// Checks phase `k` (points `start..=end`) of `traj` in `world`.
    fn phase(
        &mut self,
        world: &mut World,
        rec: &mut Recorder,
        traj: &Trajectory,
        k: usize,
        (start, end): (usize, usize),
        steps: &[Step<'_>],
    ) {
        let knob = world.drawer.as_ref().map(|d| d.knob.name.clone());
        let names = |h: Option<Holding<'_>>| -> Vec<String> {
            match h {
                Some(Holding::Object(o)) => vec![o.to_string()],
                Some(Holding::Drawer) => knob.iter().cloned().collect(),
                None => Vec::new(),
            }
        };
        let approach = names(steps[k].grasps());
        let retreat = names(k.checked_sub(1).and_then(|j| steps[j].releases()));
        // End-effector travel along the phase, at its points.
        let mut travel = vec![0.0];
        let mut prev = self.ee_at(&traj.points[start]).translation.vector;
        for i in start + 1..=end {
            let p = self.ee_at(&traj.points[i]).translation.vector;
            travel.push(travel[travel.len() - 1] + (p - prev).norm());
            prev = p;
        }
        let total = travel[travel.len() - 1];
        let window = self.options.touch_travel;
        let allowed = |from_start: f64, world: &World| {
            allowed_at(
                &approach,
                &retreat,
                total - from_start <= window,
                from_start <= window,
                world,
            )
        };
        if start == end {
            rec.next_state();
            let a = allowed(0.0, world);
            let q = &traj.points[start];
            let placed = self.place(q);
            let causes = self.check(world, q, placed, &a);
            rec.state(k, (start, 0.0), base_of(traj.points.get(start)), causes);
            return;
        }
        for seg in start..end {
            let (a, b) = (&traj.points[seg], &traj.points[seg + 1]);
            let ts = match self.samples(world, a, b) {
                Ok(ts) => self.certify(world, a, b, &ts),
                Err(m) => {
                    rec.issue(
                        IssueKind::Malformed,
                        k,
                        (seg, 0.0),
                        [a[0], a[1]],
                        format!("segment {seg} to {}: {m}", seg + 1),
                    );
                    continue;
                }
            };
            let last = seg + 1 == end;
            let chord = travel[seg + 1 - start] - travel[seg - start];
            for (t, placed) in ts {
                if t >= 1.0 && !last {
                    continue;
                }
                let q: Vec<f64> = a.iter().zip(b).map(|(x, y)| x + t * (y - x)).collect();
                let from_start = travel[seg - start] + t * chord;
                let (at, base) = if t >= 1.0 {
                    ((seg + 1, 0.0), [b[0], b[1]])
                } else {
                    ((seg, t), [q[0], q[1]])
                };
                rec.next_state();
                let al = allowed(from_start, world);
                let causes = self.check(world, &q, placed, &al);
                rec.state(k, at, base, causes);
            }
        }
    }

    /// Fractions in `[0, 1]` of the states to check along `a -> b`: the joint bounds, then
    /// every interval cut finer until the end effector and what it holds move at most
    /// `max_step_m`.
    fn samples(&mut self, world: &mut World, a: &[f64], b: &[f64]) -> Result<Vec<f64>, String> {
        let limits = self.model.limits();
        let (m, r) = (self.options.max_step_m, self.options.max_step_rad);
        let mut n = (b[0] - a[0]).hypot(b[1] - a[1]) / m;
        for j in 2..a.len() {
            let per = match limits[j].kind {
                JointKind::Linear => m,
                JointKind::Angular | JointKind::Wrapping => r,
            };
            n = n.max((b[j] - a[j]).abs() / per);
        }
        let n = n.ceil().max(1.0);
        if n > MAX_STATES_PER_SEGMENT as f64 {
            return Err(format!(
                "needs {n} states at the requested resolution (at most {MAX_STATES_PER_SEGMENT})"
            ));
        }
        let n = n as usize;
        let tracked = |w: &mut Walker<'_>, world: &mut World, t: f64| -> Vec<Point3<f64>> {
            let q: Vec<f64> = a.iter().zip(b).map(|(x, y)| x + t * (y - x)).collect();
            let hand = w.ee_at(&q);
            tracked_points(world, &hand)
        };
        let mut ts = vec![0.0];
        let mut prev = tracked(self, world, 0.0);
        for i in 1..=n {
            let t = i as f64 / n as f64;
            let cur = tracked(self, world, t);
            let moved = prev
                .iter()
                .zip(&cur)
                .map(|(p, q)| (p - q).norm())
                .fold(0.0, f64::max);
            // Points move nearly linearly over a small joint step: a little margin covers it.
            let pieces = ((1.25 * moved / m).ceil() as usize).max(1);
            let t0 = (i - 1) as f64 / n as f64;
            for p in 1..pieces {
                ts.push(t0 + (t - t0) * p as f64 / pieces as f64);
            }
            ts.push(t);
            if ts.len() > MAX_STATES_PER_SEGMENT {
                return Err(format!(
                    "needs more than {MAX_STATES_PER_SEGMENT} states to bound the hand's motion"
                ));
            }
            prev = cur;
        }
        // Leave what the hand holds where the segment starts.
        let hand = self.ee_at(a);
        let _ = world.follow(&hand);
        Ok(ts)
    }

    /// `ts` (fractions along `a -> b`) with more states wherever a link other than the hand could
    /// pass into a body that stays where it is between two of them unseen: the interval is
    /// halved, up to [`CERTIFY_LEVELS`] times, until the two ends' distances to every such body
    /// add up to at least how far the link moves in between (then nothing of it can have
    /// touched the body there), or the interval is a 2^-[`CERTIFY_LEVELS`] part of one step.
    /// Sampling alone missed a lift link passing 1.3 mm into a drawer wall's edge between two
    /// states 5 mm apart. The hand links are left to the sampling, which bounds the hand's
    /// motion, since they may touch what they grasp.
    fn certify(
        &mut self,
        world: &World,
        a: &[f64],
        b: &[f64],
        ts: &[f64],
    ) -> Vec<(f64, solids::Placement)> {
        let still = stationary(world);
        let mut out = Vec::with_capacity(ts.len());
        let mut placed = ts.iter().map(|&t| (t, self.placement(a, b, t)));
        let Some(mut prev) = placed.next() else {
            return out;
        };
        for mut next in placed.collect::<Vec<_>>() {
            if !still.is_empty() {
                self.split(a, b, (&mut prev, &mut next), &still, 0, &mut out);
            }
            out.push(std::mem::replace(&mut prev, next));
        }
        out.push(prev);
        out
    }

    /// Where the robot's geometries are at `q`.
    fn place(&mut self, q: &[f64]) -> solids::Placement {
        self.state.update(self.model, q);
        self.robot
            .place(&self.state, self.state.ee_pose(self.model))
    }

    /// [`Walker::place`] at fraction `t` along `a -> b`.
    fn placement(&mut self, a: &[f64], b: &[f64], t: f64) -> solids::Placement {
        let q: Vec<f64> = a.iter().zip(b).map(|(x, y)| x + t * (y - x)).collect();
        self.place(&q)
    }

    /// [`Walker::certify`] on one interval: the states it needs strictly inside, in order.
    fn split(
        &mut self,
        a: &[f64],
        b: &[f64],
        (lo, hi): (&mut (f64, solids::Placement), &mut (f64, solids::Placement)),
        still: &[&Solid],
        level: usize,
        out: &mut Vec<(f64, solids::Placement)>,
    ) {
        if level >= CERTIFY_LEVELS
            || !self
                .robot
                .may_pass_into((&mut lo.1, &mut hi.1), still, &self.hand)
        {
            return;
        }
        let mid = 0.5 * (lo.0 + hi.0);
        let mut m = (mid, self.placement(a, b, mid));
        self.split(a, b, (lo, &mut m), still, level + 1, out);
        let mut upper = Vec::new();
        self.split(a, b, (&mut m, hi), still, level + 1, &mut upper);
        out.push(m);
        out.append(&mut upper);
    }

    /// Every failure at configuration `q`.
    fn check(
        &mut self,
        world: &mut World,
        q: &[f64],
        placed: solids::Placement,
        allowed: &Allowed<'_>,
    ) -> Vec<(Cause, f64)> {
        let model = self.model;
        let mut causes: Vec<(Cause, f64)> = Vec::new();
        for (joint, value, limit) in model.limit_violations(q) {
            causes.push((
                Cause::Limit {
                    joint,
                    value,
                    lower: limit.lower,
                    upper: limit.upper,
                },
                0.0,
            ));
        }
        let hand = placed.hand;
        self.robot.set(placed);
        if let Err(e) = world.follow(&hand) {
            causes.push((
                Cause::World {
                    link: model.ee_link_name().to_string(),
                    body: format!("what it holds ({e})"),
                },
                0.0,
            ));
        }
        let push = |causes: &mut Vec<(Cause, f64)>, c: Cause, d: f64| {
            if let Some(e) = causes.iter_mut().find(|(x, _)| *x == c) {
                e.1 = e.1.max(d);
            } else {
                causes.push((c, d));
            }
        };
        // The robot against the static world.
        for s in &world.statics {
            self.robot.touching(s, &mut self.scratch);
            for &(l, d) in &self.scratch {
                push(
                    &mut causes,
                    Cause::World {
                        link: self.link(l),
                        body: s.name.clone(),
                    },
                    d,
                );
            }
        }
        // The robot against the drawer.
        if let Some(dr) = &world.drawer {
            for s in dr.parts.iter().chain(std::iter::once(&dr.knob)) {
                let may = allowed.drawer || allowed.names.contains(&s.name.as_str());
                self.robot.touching(s, &mut self.scratch);
                for &(l, d) in &self.scratch {
                    if may && self.hand[l] {
                        continue;
                    }
                    push(
                        &mut causes,
                        Cause::World {
                            link: self.link(l),
                            body: s.name.clone(),
                        },
                        d,
                    );
                }
            }
        }
        // The robot against the objects; what the hand holds against all but the hand.
        for (i, o) in world.objects.iter().enumerate() {
            let held = world.holds_object(i);
            let may = held || allowed.names.contains(&o.solid.name.as_str());
            self.robot.touching(&o.solid, &mut self.scratch);
            for &(l, d) in &self.scratch {
                if may && self.hand[l] {
                    continue;
                }
                let c = if held {
                    Cause::Carried {
                        object: o.solid.name.clone(),
                        body: self.link(l),
                    }
                } else {
                    Cause::World {
                        link: self.link(l),
                        body: o.solid.name.clone(),
                    }
                };
                push(&mut causes, c, d);
            }
        }
        // Self-collision.
        self.robot.self_contacts(&mut self.self_scratch);
        for &(a, b, d) in &self.self_scratch {
            push(
                &mut causes,
                Cause::SelfCollision {
                    a: self.link(a),
                    b: self.link(b),
                },
                d,
            );
        }
        // What moves with the hand against what stays.
        for (moving, against) in held_pairs(world) {
            if let Some(d) = penetration(moving.1, against) {
                let c = match moving.0 {
                    Moving::Object => Cause::Carried {
                        object: moving.1.name.clone(),
                        body: against.name.clone(),
                    },
                    Moving::DrawerPart => Cause::Drawer {
                        part: moving.1.name.clone(),
                        body: against.name.clone(),
                    },
                };
                push(&mut causes, c, d);
            }
        }
        self.checked += 1;
        causes
    }

    /// Applies action `k`'s switch at point `end`.
    #[allow(clippy::too_many_arguments)]
    fn switch(
        &mut self,
        task: &Task,
        world: &mut World,
        rec: &mut Recorder,
        traj: &Trajectory,
        k: usize,
        end: usize,
        step: &Step<'_>,
    ) {
        let q = &traj.points[end];
        let hand = self.ee_at(q);
        let at = (end, 0.0);
        let base = [q[0], q[1]];
        let what = format!(
            "action {k} ({}{}{})",
            step.name,
            if step.args.is_empty() { "" } else { " " },
            step.args.join(" ")
        );
        let _ = world.follow(&hand);
        // The held drawer stays on its rail (checked where the hand lets go).
        if let (Held::Drawer { .. }, Some(d)) = (&world.held, &world.drawer) {
            let (off, turn, s) = d.rail_error();
            let travel = d.drawer.travel;
            if off > self.options.rail_tolerance
                || turn > self.options.rail_turn_tolerance
                || s < -self.options.rail_tolerance
                || s > travel + self.options.rail_tolerance
            {
                rec.issue(
                    IssueKind::Switch,
                    k,
                    at,
                    base,
                    format!(
                        "{what}: the drawer is {:.1} mm off its rail and turned {:.1} degrees, \
                         {s:.3} m along it (travel {travel:.3})",
                        1e3 * off,
                        turn.to_degrees()
                    ),
                );
            }
        }
        let reach = self.options.grasp_reach;
        let result = match (step.grasps(), step.releases()) {
            (Some(Holding::Object(o)), _) => world
                .grasp_object(o, &hand, &task.grasp_offset(o), reach)
                .map(|()| None),
            (Some(Holding::Drawer), _) => world.grasp_drawer(&hand, reach).map(|()| None),
            (_, Some(Holding::Object(o))) => world.release_object(o).map(Some),
            (_, Some(Holding::Drawer)) => world.release_drawer().map(|()| None),
            (None, None) => Ok(None),
        };
        match result {
            Err(e) => rec.issue(IssueKind::Switch, k, at, base, format!("{what}: {e}")),
            Ok(Some(settled)) => {
                let o = step.object().unwrap_or("?");
                if settled.tilt > self.options.tilt_tolerance {
                    rec.issue(
                        IssueKind::Settle,
                        k,
                        at,
                        base,
                        format!(
                            "{what}: '{o}' is let go of {:.1} degrees from upright (at most {:.1})",
                            settled.tilt.to_degrees(),
                            self.options.tilt_tolerance.to_degrees()
                        ),
                    );
                }
                if settled.fall > self.options.max_fall {
                    rec.issue(
                        IssueKind::Settle,
                        k,
                        at,
                        base,
                        format!(
                            "{what}: '{o}' falls {:.3} m onto '{}' (at most {:.3})",
                            settled.fall, settled.support, self.options.max_fall
                        ),
                    );
                }
                for p in settled.problems {
                    rec.issue(IssueKind::Settle, k, at, base, format!("{what}: {p}"));
                }
            }
            Ok(None) => {}
        }
    }
}

/// Halvings [`Walker::certify`] gives an interval between two sampled states at most.
const CERTIFY_LEVELS: usize = 8;

/// What stays where it is while the hand moves: the static bodies, the drawer unless it is
/// held, and the objects neither held nor riding in the held drawer.
fn stationary(world: &World) -> Vec<&Solid> {
    let drawer_held = matches!(world.held, Held::Drawer { .. });
    let mut out: Vec<&Solid> = world.statics.iter().collect();
    if let Some(d) = &world.drawer
        && !drawer_held
    {
        out.extend(d.parts.iter().chain(std::iter::once(&d.knob)));
    }
    for (i, o) in world.objects.iter().enumerate() {
        let moves = world.holds_object(i) || (drawer_held && o.in_drawer);
        if !moves {
            out.push(&o.solid);
        }
    }
    out
}

/// What moves with the hand.
#[derive(Debug, Clone, Copy)]
enum Moving {
    /// The held object, or an object riding in the held drawer.
    Object,
    /// A part of the held drawer (or its knob).
    DrawerPart,
}

/// Every pair of something that moves with the hand and something that stays, that may not
/// touch: the held object against every static body, drawer part and other object; the held
/// drawer's parts against the static world but its own cabinet (its rail) and the objects
/// outside it; the objects riding in it against the static world and the objects outside it.
fn held_pairs(world: &World) -> Vec<((Moving, &Solid), &Solid)> {
    let mut out = Vec::new();
    match &world.held {
        Held::Nothing => {}
        Held::Object { index, .. } => {
            let m = &world.objects[*index].solid;
            for s in &world.statics {
                out.push(((Moving::Object, m), s));
            }
            if let Some(d) = &world.drawer {
                for p in d.parts.iter().chain(std::iter::once(&d.knob)) {
                    out.push(((Moving::Object, m), p));
                }
            }
            for (j, o) in world.objects.iter().enumerate() {
                if j != *index {
                    out.push(((Moving::Object, m), &o.solid));
                }
            }
        }
        Held::Drawer { .. } => {
            let Some(d) = &world.drawer else {
                return out;
            };
            let outside: Vec<&Solid> = world
                .objects
                .iter()
                .filter(|o| !o.in_drawer)
                .map(|o| &o.solid)
                .collect();
            for p in d.parts.iter().chain(std::iter::once(&d.knob)) {
                for s in world
                    .statics
                    .iter()
                    .filter(|s| !d.cabinet_parts.contains(&s.name))
                {
                    out.push(((Moving::DrawerPart, p), s));
                }
                for s in &outside {
                    out.push(((Moving::DrawerPart, p), *s));
                }
            }
            for o in world.objects.iter().filter(|o| o.in_drawer) {
                for s in &world.statics {
                    out.push(((Moving::Object, &o.solid), s));
                }
                for s in &outside {
                    out.push(((Moving::Object, &o.solid), *s));
                }
            }
        }
    }
    out
}

/// Points whose motion bounds the sampling: the hand's point and the corners of what it holds.
fn tracked_points(world: &mut World, hand: &Isometry3<f64>) -> Vec<Point3<f64>> {
    let mut out = vec![Point3::from(hand.translation.vector)];
    let _ = world.follow(hand);
    let corners = |s: &Solid, out: &mut Vec<Point3<f64>>| {
        let (c, h) = s.shape.local_aabb();
        for i in 0..8 {
            let sign = |bit: usize| if i & bit == 0 { -1.0 } else { 1.0 };
            out.push(
                s.pose
                    * Point3::new(
                        c.x + sign(1) * h.x,
                        c.y + sign(2) * h.y,
                        c.z + sign(4) * h.z,
                    ),
            );
        }
    };
    match &world.held {
        Held::Nothing => {}
        Held::Object { index, .. } => corners(&world.objects[*index].solid, &mut out),
        Held::Drawer { .. } => {
            if let Some(d) = &world.drawer {
                for p in &d.parts {
                    corners(p, &mut out);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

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
