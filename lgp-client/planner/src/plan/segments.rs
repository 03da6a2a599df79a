//! The planner's dense check of straight joint-space segments against one phase's world (its
//! [`PhaseGeometry`]): the graph's waypoints are shortcut with it. It is the planner's own
//! tool; the independent verifier ([`crate::verify`]) shares nothing with it.
//!
//! Consecutive states are at most [`SegmentOptions::max_step_m`] apart (base xy, prismatic
//! joints, and any point of the end effector and the carried object's box) and
//! [`SegmentOptions::max_step_rad`] (angles, yaw on the circle). The carried object is wrapped in
//! a tiny proxy robot (planar base, a vertical prismatic joint, pitch and roll joints, one link
//! holding the object's shape) so its queries are the robot collision queries.

use std::fmt;

use nalgebra::{Isometry3, Point3};
use robots::collision::{first_collision, proximities};
use robots::{CollisionWorld, FkState, JointKind, ProximityOther, RobotModel, Shape};

use crate::trajectory::{Attachment, PhaseGeometry};

/// Most checked states allowed in one segment before it counts as not free.
const MAX_STATES_PER_SEGMENT: usize = 1_000_000;
/// Deepest bisection of one step while bounding the end-effector motion.
const MAX_BISECTION_DEPTH: u32 = 20;

/// How densely [`SegmentChecker`] interpolates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentOptions {
    /// Largest motion between checked states of the base (xy), a prismatic joint and any point
    /// of the end effector (and carried object), metres.
    pub max_step_m: f64,
    /// Largest motion between checked states of an angle (base yaw included), radians.
    pub max_step_rad: f64,
}

/// A fast yes/no check of straight joint-space segments against one phase's geometry, at the
/// verifier's resolution (the same interpolation and end-effector bound as [`verify`]). States
/// are checked coarse to fine (bisection order) and the check stops at the first failure, so a
/// colliding segment is usually rejected after a few states. The planner uses it to choose
/// initial paths (the graph's waypoints shortcut); success is only what the independent
/// verifier ([`crate::verify`]) says of the final trajectory.
pub struct SegmentChecker<'m> {
    v: Verifier<'m>,
    ctx: PhaseContext,
}

impl fmt::Debug for SegmentChecker<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SegmentChecker")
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
        options: &SegmentOptions,
    ) -> SegmentChecker<'m> {
        let mut v = Verifier::new(model, options);
        let ctx = v.phase_context(world, geometry);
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

/// What one phase's states are checked against.
struct PhaseContext {
    world: CollisionWorld,
    attached: Option<Attachment>,
    proxy: Option<CarriedProxy>,
}

struct Verifier<'m> {
    model: &'m RobotModel,
    options: SegmentOptions,
    state: FkState,
    checked: usize,
    scratch: Vec<robots::Proximity>,
    diff: Vec<f64>,
}

impl<'m> Verifier<'m> {
    fn new(model: &'m RobotModel, options: &SegmentOptions) -> Self {
        Verifier {
            model,
            options: *options,
            state: FkState::new(model),
            checked: 0,
            scratch: Vec::new(),
            diff: vec![0.0; model.dof()],
        }
    }

    /// The static world plus the phase's placed bodies, and the carried object's proxy; a
    /// body or attachment the world refuses is left out (its check then says nothing of it).
    fn phase_context(&mut self, world: &CollisionWorld, geometry: &PhaseGeometry) -> PhaseContext {
        let mut w = world.clone();
        // What the hand may touch is no obstacle for a shortcut (the optimiser then keeps the
        // other links clear of it).
        for body in geometry
            .placed
            .iter()
            .filter(|b| !geometry.touch.iter().any(|t| t.body == b.name))
        {
            if let Err(e) = w.add(&body.name, body.shape.clone(), body.world_from_body) {
                tracing::warn!("placed body {} left out of a segment check: {e}", body.name);
            }
        }
        let proxy = geometry
            .attached
            .as_ref()
            .and_then(|a| match CarriedProxy::new(a) {
                Ok(p) => Some(p),
                Err(e) => {
                    tracing::warn!("carried {} left out of a segment check: {e}", a.object);
                    None
                }
            });
        PhaseContext {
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
}
