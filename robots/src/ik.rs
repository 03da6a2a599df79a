//! Inverse kinematics per the paper's Eq. 2.
//!
//! ```text
//! min_q  M * max(0, g_prec(x0)) + |f_kin(q) - x0|^2     s.t.  joint limits, collision-free
//! ```
//!
//! - The precondition `g_prec(x0) <= 0` is checked first: a target inside a world body is
//!   rejected before any optimisation ([`IkFailure::TargetInObstacle`]).
//! - Each attempt starts from a seed: the caller's seed configuration for the first attempt if
//!   given, otherwise the rest posture with the base placed so that the rest posture's end
//!   effector lands on the target's xy, facing a random direction. Later attempts draw a new base
//!   heading and perturb the arm around the rest posture (seeded random restarts).
//! - Each attempt runs damped least squares: `dq = J+ e + (I - J+ J) k W (q_rest - q)`, where
//!   `J+ = J^T (J J^T + mu I)^-1`. The null-space term keeps the arm near its rest posture
//!   without biasing the position. Joint limits are enforced by projection after each step.
//!   When the target is reached but the robot collides, a few repair steps push the colliding
//!   witness points apart along their normals while holding the target (signed-distance rows).
//! - The returned cost is `c = |f_kin(q) - x0|^2 + w_rest * |q_arm - q_rest|^2`: residual plus a
//!   posture-comfort term, so the graph's `w_c` term of Eq. 3 prefers relaxed nodes.
//! - Optionally an end-effector axis can be aligned with a world direction (a grasp approach).
//!
//! Failures say why: out of reach by how much and which joints sat at a limit, or in collision
//! with what.

use nalgebra::{Matrix3xX, Point3, SVector, Unit, Vector3};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};

use crate::collision::{self, CollisionPair, CollisionWorld, Proximity, ProximityOther};
use crate::kinematics::FkState;
use crate::model::{BASE_DOF, JointKind, RobotModel, wrap_angle};

/// Align an end-effector axis with a world direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisAlignment {
    /// Axis in the end-effector link frame.
    pub ee_axis: Unit<Vector3<f64>>,
    /// Desired world direction of that axis.
    pub world_axis: Unit<Vector3<f64>>,
    /// Accepted angle between the two (radians).
    pub tolerance: f64,
}

/// IK settings. `Default` gives the documented values.
#[derive(Debug, Clone, PartialEq)]
pub struct IkOptions {
    /// Position tolerance in metres (default 1 mm).
    pub tolerance: f64,
    /// Number of attempts from different seeds (default 8).
    pub attempts: usize,
    /// Damped least-squares iterations per attempt (default 60).
    pub max_iterations: usize,
    /// Weight of the posture term in the returned cost (default 0.01).
    pub rest_weight: f64,
    /// Null-space gain towards the rest posture per iteration (default 0.1).
    pub rest_gain: f64,
    /// Damping `mu` of the pseudo-inverse (default 1e-4).
    pub damping: f64,
    /// Check collisions against the world and self (default true).
    pub check_collision: bool,
    /// Required clearance when repairing a colliding solution, metres (default 0.005).
    pub clearance: f64,
    /// Collision repair iterations per attempt (default 15).
    pub repair_iterations: usize,
    /// Optional end-effector axis alignment.
    pub alignment: Option<AxisAlignment>,
    /// Seed configuration for the first attempt (length = dof), e.g. the current robot state.
    pub seed_configuration: Option<Vec<f64>>,
    /// Smallest distance to the world (and between links) a solution may have, metres (default
    /// 0: touching-free is enough). A solution closer than this is repaired like a colliding
    /// one, with at least this clearance. An optimiser that keeps a margin asks for it here, so
    /// its initial guesses already respect it.
    pub min_clearance: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        IkOptions {
            tolerance: 1e-3,
            attempts: 8,
            max_iterations: 60,
            rest_weight: 0.01,
            rest_gain: 0.1,
            damping: 1e-4,
            check_collision: true,
            clearance: 0.005,
            repair_iterations: 15,
            alignment: None,
            seed_configuration: None,
            min_clearance: 0.0,
        }
    }
}

/// A solved IK problem.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// The configuration (base first); yaw wrapped into `(-pi, pi]`.
    pub q: Vec<f64>,
    /// End-effector position reached.
    pub reached: Point3<f64>,
    /// Cost `c` (see the module docs).
    pub cost: f64,
    /// Position error in metres.
    pub error: f64,
    /// Attempts used (1 = first seed).
    pub attempts: usize,
}

/// Why IK failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IkFailure {
    /// The target is NaN, infinite, or the seed has the wrong length.
    #[error("invalid IK request: {0}")]
    Invalid(String),
    /// The target lies inside a world body (the precondition of Eq. 2).
    #[error("target ({x:.3}, {y:.3}, {z:.3}) is inside obstacle '{body}'", x = target.x, y = target.y, z = target.z)]
    TargetInObstacle {
        /// The target.
        target: Point3<f64>,
        /// The body containing it.
        body: String,
    },
    /// No attempt reached the target.
    #[error(
        "target out of reach: the closest attempt stopped {distance:.3} m away{}",
        limits_note(at_limits)
    )]
    OutOfReach {
        /// Smallest remaining distance over all attempts (metres).
        distance: f64,
        /// Joints at a limit in that attempt.
        at_limits: Vec<String>,
    },
    /// The target was reached, but only in collision.
    #[error("target reachable only in collision: {pair}")]
    InCollision {
        /// The colliding pair of the best attempt.
        pair: CollisionPair,
    },
    /// The target was reached free of collisions, but not with the requested clearance.
    #[error("target reachable only {distance:.3} m from {what} (at least {required:.3} m asked)")]
    TooClose {
        /// The closest pair of the best attempt, e.g. "tool and table".
        what: String,
        /// Its distance, metres.
        distance: f64,
        /// [`IkOptions::min_clearance`].
        required: f64,
    },
    /// The target was reached but the axis alignment could not be met.
    #[error(
        "orientation not met: the end-effector axis stays {angle_deg:.1} degrees from the requested direction"
    )]
    Orientation {
        /// Remaining angle in degrees.
        angle_deg: f64,
    },
}

fn limits_note(at: &[String]) -> String {
    if at.is_empty() {
        String::new()
    } else {
        format!(" (at a joint limit: {})", at.join(", "))
    }
}

const ROWS: usize = 6;

/// Reusable IK solver for one robot and world (holds scratch; not shared between threads).
#[derive(Debug)]
pub struct IkSolver<'a> {
    model: &'a RobotModel,
    world: &'a CollisionWorld,
    state: FkState,
    jac: Matrix3xX<f64>,
    rjac: Matrix3xX<f64>,
    rows: Vec<f64>,
    proximities: Vec<Proximity>,
    rest_ee: Point3<f64>,
}

#[derive(Debug, Default)]
struct Outcome {
    error: f64,
    angle: f64,
}

impl<'a> IkSolver<'a> {
    /// A solver for `model` against `world`.
    pub fn new(model: &'a RobotModel, world: &'a CollisionWorld) -> IkSolver<'a> {
        let n = model.dof();
        let mut state = FkState::new(model);
        state.update(model, model.rest());
        let rest_ee = state.ee_position(model);
        IkSolver {
            model,
            world,
            state,
            jac: Matrix3xX::zeros(n),
            rjac: Matrix3xX::zeros(n),
            rows: vec![0.0; ROWS * n],
            proximities: Vec::new(),
            rest_ee,
        }
    }

    /// The model.
    pub fn model(&self) -> &RobotModel {
        self.model
    }

    /// Solves for an end-effector position. Deterministic for a given `seed`.
    ///
    /// # Errors
    /// [`IkFailure`] with the reason.
    pub fn solve(
        &mut self,
        target: &Point3<f64>,
        options: &IkOptions,
        seed: u64,
    ) -> Result<IkSolution, IkFailure> {
        if !target.coords.iter().all(|v| v.is_finite()) {
            return Err(IkFailure::Invalid(format!(
                "target {target:?} is not finite"
            )));
        }
        let n = self.model.dof();
        if let Some(s) = &options.seed_configuration {
            self.model
                .check_configuration(s)
                .map_err(IkFailure::Invalid)?;
        }
        if let Some(body) = self.world.body_containing(target, 0.0) {
            return Err(IkFailure::TargetInObstacle {
                target: *target,
                body: body.name.clone(),
            });
        }
        let mut rng = SmallRng::seed_from_u64(seed);
        let mut best_miss: Option<(f64, Vec<String>)> = None;
        let mut best_collision: Option<CollisionPair> = None;
        let mut best_angle: Option<f64> = None;
        let mut best_close: Option<(f64, String)> = None;
        let mut q = vec![0.0; n];
        for attempt in 0..options.attempts.max(1) {
            self.seed(&mut q, target, options, attempt, &mut rng);
            let out = self.descend(&mut q, target, options, options.max_iterations, false);
            if out.error > options.tolerance {
                let at = self.at_limits(&q);
                if best_miss.as_ref().is_none_or(|(d, _)| out.error < *d) {
                    best_miss = Some((out.error, at));
                }
                continue;
            }
            if let Some(a) = options.alignment
                && out.angle > a.tolerance
            {
                best_angle = Some(best_angle.map_or(out.angle, |b: f64| b.min(out.angle)));
                continue;
            }
            if options.check_collision {
                self.state.update(self.model, &q);
                if collision::in_collision(self.model, &mut self.state, self.world)
                    || self.too_close(options.min_clearance)
                {
                    let repaired = self.repair(&mut q, target, options);
                    // The repair moves the hand clear without holding its axis: a repaired
                    // solution that lost the alignment is no solution.
                    if repaired
                        && let Some(a) = options.alignment
                        && let angle = self.axis_angle(&q, &a)
                        && angle > a.tolerance
                    {
                        best_angle = Some(best_angle.map_or(angle, |b: f64| b.min(angle)));
                        continue;
                    }
                    if !repaired {
                        self.state.update(self.model, &q);
                        if best_collision.is_none() {
                            best_collision =
                                collision::first_collision(self.model, &mut self.state, self.world);
                        }
                        if best_collision.is_none() && self.too_close(options.min_clearance) {
                            let closest = self
                                .proximities
                                .iter()
                                .min_by(|a, b| a.distance.total_cmp(&b.distance));
                            if let Some(p) = closest
                                && best_close.as_ref().is_none_or(|(d, _)| p.distance > *d)
                            {
                                let links = &self.model.links;
                                let other = match p.other {
                                    ProximityOther::World(b) => self.world.bodies()[b].name.clone(),
                                    ProximityOther::Robot { link, .. } => links[link].name.clone(),
                                };
                                best_close = Some((
                                    p.distance,
                                    format!("{} and {other}", links[p.link].name),
                                ));
                            }
                        }
                        continue;
                    }
                }
            }
            return Ok(self.finish(q, target, options, attempt + 1));
        }
        if let Some(pair) = best_collision {
            return Err(IkFailure::InCollision { pair });
        }
        if let Some((distance, what)) = best_close {
            return Err(IkFailure::TooClose {
                what,
                distance,
                required: options.min_clearance,
            });
        }
        if let Some(angle) = best_angle {
            return Err(IkFailure::Orientation {
                angle_deg: angle.to_degrees(),
            });
        }
        let (distance, at_limits) = best_miss.unwrap_or((f64::INFINITY, Vec::new()));
        Err(IkFailure::OutOfReach {
            distance,
            at_limits,
        })
    }

    /// Angle between the end-effector axis and its desired world direction at `q`.
    fn axis_angle(&mut self, q: &[f64], a: &AxisAlignment) -> f64 {
        self.state.update(self.model, q);
        let u = self.state.ee_pose(self.model).rotation * a.ee_axis.into_inner();
        u.dot(&a.world_axis).clamp(-1.0, 1.0).acos()
    }

    fn finish(
        &mut self,
        mut q: Vec<f64>,
        target: &Point3<f64>,
        options: &IkOptions,
        attempts: usize,
    ) -> IkSolution {
        q[2] = wrap_angle(q[2]);
        self.state.update(self.model, &q);
        let reached = self.state.ee_position(self.model);
        let error = (reached - target).norm();
        let rest = self.model.rest();
        let posture: f64 = (BASE_DOF..q.len()).map(|i| (q[i] - rest[i]).powi(2)).sum();
        IkSolution {
            q,
            reached,
            cost: error * error + options.rest_weight * posture,
            error,
            attempts,
        }
    }

    fn seed(
        &self,
        q: &mut [f64],
        target: &Point3<f64>,
        options: &IkOptions,
        attempt: usize,
        rng: &mut SmallRng,
    ) {
        let model = self.model;
        if attempt == 0
            && let Some(s) = &options.seed_configuration
        {
            q.copy_from_slice(s);
            return;
        }
        let rest = model.rest();
        q.copy_from_slice(rest);
        if attempt > 0 {
            for (qi, l) in q.iter_mut().zip(&model.limits).skip(BASE_DOF) {
                let span = if l.kind == JointKind::Linear {
                    0.1
                } else {
                    0.6
                };
                *qi = l.clamp(*qi + span * (rng.random::<f64>() * 2.0 - 1.0));
            }
        }
        // Place the base so the rest end effector lands on the target's xy, heading random.
        let yaw = rng.random::<f64>() * std::f64::consts::TAU - std::f64::consts::PI;
        let (s, c) = yaw.sin_cos();
        let (rx, ry) = (self.rest_ee.x, self.rest_ee.y);
        q[0] = model.limits[0].clamp(target.x - (c * rx - s * ry));
        q[1] = model.limits[1].clamp(target.y - (s * rx + c * ry));
        q[2] = yaw;
    }

    fn at_limits(&self, q: &[f64]) -> Vec<String> {
        let model = self.model;
        (BASE_DOF..q.len())
            .filter(|&i| {
                let l = model.limits[i];
                (q[i] - l.lower).abs() < 1e-6 || (q[i] - l.upper).abs() < 1e-6
            })
            .map(|i| model.joint_names[i].clone())
            .collect()
    }

    /// Damped least-squares descent on the position (and alignment) error.
    fn descend(
        &mut self,
        q: &mut [f64],
        target: &Point3<f64>,
        options: &IkOptions,
        iterations: usize,
        _repair: bool,
    ) -> Outcome {
        let model = self.model;
        let n = q.len();
        let mut out = Outcome::default();
        let mut err = SVector::<f64, ROWS>::zeros();
        for it in 0..=iterations {
            self.state.update(model, q);
            let p = self.state.ee_position(model);
            let e = target - p;
            out.error = e.norm();
            let mut m = 3;
            err.fixed_rows_mut::<3>(0).copy_from(&e);
            if let Some(a) = options.alignment {
                let rot = self.state.ee_pose(model).rotation;
                let u = rot * a.ee_axis.into_inner();
                let w = u.cross(&a.world_axis);
                out.angle = u.dot(&a.world_axis).clamp(-1.0, 1.0).acos();
                // Rotate u towards the world axis; the angle-scaled axis is the desired rotation.
                let omega = if w.norm() > 1e-12 {
                    w.normalize() * out.angle
                } else if out.angle > 1.0 {
                    // Antiparallel: any perpendicular axis.
                    u.cross(&Vector3::x())
                        .try_normalize(1e-9)
                        .unwrap_or(Vector3::y())
                        * out.angle
                } else {
                    Vector3::zeros()
                };
                err.fixed_rows_mut::<3>(3).copy_from(&omega);
                m = 6;
                self.state.ee_rotation_jacobian(model, &mut self.rjac);
                // Only the two components that tilt u matter: project out rotation about u.
                for c in 0..n {
                    let col = self.rjac.column(c).into_owned();
                    let proj = col - u * u.dot(&col);
                    for r in 0..3 {
                        self.rows[(3 + r) * n + c] = proj[r];
                    }
                }
            }
            let aligned = options
                .alignment
                .is_none_or(|a| out.angle <= a.tolerance * 0.5);
            if (out.error <= options.tolerance * 0.5 && aligned) || it == iterations {
                break;
            }
            self.state.ee_jacobian(model, &mut self.jac);
            for r in 0..3 {
                for c in 0..n {
                    self.rows[r * n + c] = self.jac[(r, c)];
                }
            }
            let rest = model.rest();
            let mut z = vec![0.0; n];
            for i in BASE_DOF..n {
                z[i] = options.rest_gain * (rest[i] - q[i]);
            }
            let dq = self.constrained_step(q, m, &err, &mut z, options.damping);
            self.apply(q, &dq);
        }
        out
    }

    /// A damped step that drops the joints a plain step would push past their limits (active
    /// set), so a joint resting on a limit does not stall the others.
    fn constrained_step(
        &mut self,
        q: &[f64],
        m: usize,
        err: &SVector<f64, ROWS>,
        z: &mut [f64],
        damping: f64,
    ) -> Vec<f64> {
        let n = q.len();
        let mut dq = self.damped_step(m, err, z, damping);
        for _ in 0..3 {
            let mut changed = false;
            for i in 0..n {
                let l = self.model.limits[i];
                let pushes_out = (q[i] <= l.lower + 1e-9 && dq[i] < 0.0)
                    || (q[i] >= l.upper - 1e-9 && dq[i] > 0.0);
                if pushes_out && self.rows[i..].iter().step_by(n).take(m).any(|v| *v != 0.0) {
                    for r in 0..m {
                        self.rows[r * n + i] = 0.0;
                    }
                    z[i] = 0.0;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
            dq = self.damped_step(m, err, z, damping);
        }
        dq
    }

    /// `dq = J+ e + (z - J+ J z)` for the first `m` rows; a singular system gives `z`.
    fn damped_step(&self, m: usize, e: &SVector<f64, ROWS>, z: &[f64], damping: f64) -> Vec<f64> {
        let rows = &self.rows[..m * z.len()];
        damped_least_squares(rows, &e.as_slice()[..m], z, damping).unwrap_or_else(|| z.to_vec())
    }

    fn apply(&self, q: &mut [f64], dq: &[f64]) {
        // Limit the step so the linearisation holds: 0.3 m / 0.5 rad at most per iteration.
        let mut scale: f64 = 1.0;
        for (i, d) in dq.iter().enumerate() {
            let cap = if self.model.limits[i].kind == JointKind::Linear {
                0.3
            } else {
                0.5
            };
            if d.abs() > cap {
                scale = scale.min(cap / d.abs());
            }
        }
        for i in 0..q.len() {
            q[i] = self.model.limits[i].clamp(q[i] + scale * dq[i]);
        }
    }

    /// Pushes a colliding configuration out of collision while holding the target.
    /// Whether the state last updated is closer than `min` to anything (`min > 0`).
    fn too_close(&mut self, min: f64) -> bool {
        if min <= 0.0 {
            return false;
        }
        collision::proximities(
            self.model,
            &mut self.state,
            self.world,
            min,
            &mut self.proximities,
        );
        self.proximities.iter().any(|p| p.distance < min)
    }

    fn repair(&mut self, q: &mut [f64], target: &Point3<f64>, options: &IkOptions) -> bool {
        let model = self.model;
        let n = q.len();
        let need = options.min_clearance.max(0.0);
        let margin = options.clearance.max(1e-3).max(need + 2e-3);
        let mut pj = Matrix3xX::zeros(n);
        let mut pj2 = Matrix3xX::zeros(n);
        for _ in 0..options.repair_iterations {
            self.state.update(model, q);
            collision::proximities(
                model,
                &mut self.state,
                self.world,
                margin,
                &mut self.proximities,
            );
            if self
                .proximities
                .iter()
                .all(|p| p.distance > 0.0 && p.distance >= need)
                && !collision::in_collision(model, &mut self.state, self.world)
            {
                let p = self.state.ee_position(model);
                if (p - target).norm() <= options.tolerance {
                    return true;
                }
            }
            // Rows: 3 position rows, then the deepest 3 collision rows (6 rows in all).
            let p = self.state.ee_position(model);
            let e = target - p;
            self.state.ee_jacobian(model, &mut self.jac);
            let mut err = SVector::<f64, ROWS>::zeros();
            for r in 0..3 {
                err[r] = e[r];
                for c in 0..n {
                    self.rows[r * n + c] = self.jac[(r, c)];
                }
            }
            self.proximities
                .sort_by(|a, b| a.distance.total_cmp(&b.distance));
            let mut m = 3;
            for prox in self.proximities.iter().take(ROWS - 3) {
                // d(distance)/dq = -n^T J_robot (+ n^T J_other for self pairs).
                self.state
                    .point_jacobian(model, prox.frame, &prox.point_robot, &mut pj);
                let other = match prox.other {
                    ProximityOther::Robot { frame, .. } => {
                        self.state
                            .point_jacobian(model, frame, &prox.point_other, &mut pj2);
                        true
                    }
                    ProximityOther::World(_) => false,
                };
                for c in 0..n {
                    let mut g = -(prox.normal.x * pj[(0, c)]
                        + prox.normal.y * pj[(1, c)]
                        + prox.normal.z * pj[(2, c)]);
                    if other {
                        g += prox.normal.x * pj2[(0, c)]
                            + prox.normal.y * pj2[(1, c)]
                            + prox.normal.z * pj2[(2, c)];
                    }
                    self.rows[m * n + c] = g;
                }
                err[m] = margin + 0.005 - prox.distance;
                m += 1;
            }
            let mut z = vec![0.0; n];
            let dq = self.constrained_step(q, m, &err, &mut z, 1e-3);
            self.apply(q, &dq);
        }
        self.state.update(model, q);
        let p = self.state.ee_position(model);
        (p - target).norm() <= options.tolerance
            && !collision::in_collision(model, &mut self.state, self.world)
            && !self.too_close(need)
    }
}

/// One damped least-squares step, the one routine for it in the workspace: for the `m x n`
/// Jacobian `rows` (row-major, `m = e.len()`, `n = z.len()`), the error `e` and a joint-space
/// step `z` to follow in the null space,
///
/// `dq = J^T (J J^T + damping I)^-1 (e - J z) + z`,
///
/// which is `J+ e + (I - J+ J) z` with the damped pseudo-inverse `J+`. `None` when
/// `J J^T + damping I` is not positive definite (a zero `damping` and a singular `J`), or the
/// sizes do not match.
pub fn damped_least_squares(rows: &[f64], e: &[f64], z: &[f64], damping: f64) -> Option<Vec<f64>> {
    let (m, n) = (e.len(), z.len());
    if rows.len() != m * n {
        return None;
    }
    let row = |i: usize| &rows[i * n..(i + 1) * n];
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).fold(0.0, |s, (x, y)| s + x * y);
    let mut a = nalgebra::DMatrix::<f64>::zeros(m, m);
    for i in 0..m {
        for j in 0..=i {
            let s = dot(row(i), row(j));
            a[(i, j)] = s;
            a[(j, i)] = s;
        }
        a[(i, i)] += damping;
    }
    let rhs = nalgebra::DVector::from_iterator(m, (0..m).map(|i| e[i] - dot(row(i), z)));
    let y = a.cholesky()?.solve(&rhs);
    let mut dq = z.to_vec();
    for (c, d) in dq.iter_mut().enumerate() {
        for i in 0..m {
            *d += rows[i * n + c] * y[i];
        }
    }
    Some(dq)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Shape;
    use nalgebra::Isometry3;

    const ARM: &str = r#"<robot name="arm">
      <link name="base"><collision><origin xyz="0 0 0.15"/><geometry><box size="0.4 0.4 0.3"/></geometry></collision></link>
      <link name="l1"/><link name="l2"><collision><origin xyz="0.2 0 0"/><geometry><box size="0.4 0.06 0.06"/></geometry></collision></link>
      <link name="l3"><collision><origin xyz="0.15 0 0"/><geometry><box size="0.3 0.05 0.05"/></geometry></collision></link>
      <link name="tool"/>
      <joint name="lift" type="prismatic"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.5"/><axis xyz="0 0 1"/>
        <limit lower="0" upper="0.4" effort="1" velocity="1"/></joint>
      <joint name="shoulder" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.2 0 0"/><axis xyz="0 1 0"/>
        <limit lower="-1.5" upper="1.5" effort="1" velocity="1"/></joint>
      <joint name="elbow" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0.4 0 0"/><axis xyz="0 1 0"/>
        <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
      <joint name="tj" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0.3 0 0"/></joint>
    </robot>"#;

    #[test]
    fn damped_least_squares_is_the_damped_pseudo_inverse_with_a_null_space_step() {
        // A 2 x 3 Jacobian, full rank: with a tiny damping the step solves J dq = e exactly and
        // its null-space part is the projection of z.
        let rows = [1.0, 2.0, 0.0, 0.0, 1.0, -1.0];
        let j = nalgebra::DMatrix::from_row_slice(2, 3, &rows);
        let e = [0.3, -0.2];
        let z = [0.1, 0.0, 0.5];
        let dq = damped_least_squares(&rows, &e, &z, 1e-12).unwrap();
        let dq = nalgebra::DVector::from_vec(dq);
        let pinv = j.clone().pseudo_inverse(1e-12).unwrap();
        let zv = nalgebra::DVector::from_row_slice(&z);
        let expected = &pinv * nalgebra::DVector::from_row_slice(&e)
            + (nalgebra::DMatrix::identity(3, 3) - &pinv * &j) * &zv;
        assert!((&dq - &expected).norm() < 1e-9, "{dq} vs {expected}");
        assert!((&j * &dq - nalgebra::DVector::from_row_slice(&e)).norm() < 1e-9);
        // Damping shortens the step.
        let damped = damped_least_squares(&rows, &e, &[0.0; 3], 1.0).unwrap();
        let plain = damped_least_squares(&rows, &e, &[0.0; 3], 1e-12).unwrap();
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(norm(&damped) < norm(&plain));
    }

    #[test]
    fn damped_least_squares_refuses_a_singular_undamped_system_and_bad_sizes() {
        // Two equal rows, no damping: J J^T is singular.
        let rows = [1.0, 0.0, 1.0, 0.0];
        assert_eq!(
            damped_least_squares(&rows, &[1.0, 1.0], &[0.0, 0.0], 0.0),
            None
        );
        assert!(damped_least_squares(&rows, &[1.0, 1.0], &[0.0, 0.0], 1e-6).is_some());
        assert_eq!(damped_least_squares(&rows, &[1.0], &[0.0, 0.0], 1e-6), None);
    }

    #[test]
    fn reaches_a_target_to_a_millimetre() {
        let m = RobotModel::from_urdf_str(ARM, "tool").expect("loads");
        let w = CollisionWorld::new();
        let mut ik = IkSolver::new(&m, &w);
        let t = Point3::new(1.5, -0.7, 0.8);
        let s = ik.solve(&t, &IkOptions::default(), 1).expect("reachable");
        assert!(s.error <= 1e-3, "{}", s.error);
        assert!((m.ee_position(&s.q) - t).norm() <= 1e-3);
        assert!(m.limit_violations(&s.q).is_empty());
        // Deterministic.
        let again = ik.solve(&t, &IkOptions::default(), 1).expect("reachable");
        assert_eq!(s.q, again.q);
    }

    #[test]
    fn out_of_reach_says_by_how_much() {
        let m = RobotModel::from_urdf_str(ARM, "tool").expect("loads");
        let w = CollisionWorld::new();
        let mut ik = IkSolver::new(&m, &w);
        // Highest tool point: 0.5 + 0.4 + 0.7 = 1.6 m.
        let err = ik
            .solve(&Point3::new(0.0, 0.0, 2.6), &IkOptions::default(), 3)
            .expect_err("too high");
        match &err {
            IkFailure::OutOfReach {
                distance,
                at_limits,
            } => {
                assert!((distance - 1.0).abs() < 0.05, "{distance}");
                assert!(at_limits.iter().any(|j| j == "lift"), "{at_limits:?}");
            }
            other => panic!("unexpected {other:?}"),
        }
        assert!(err.to_string().contains("out of reach"));
    }

    #[test]
    fn target_inside_obstacle_is_rejected_first() {
        let m = RobotModel::from_urdf_str(ARM, "tool").expect("loads");
        let mut w = CollisionWorld::new();
        w.add(
            "table",
            Shape::Box {
                half_extents: Vector3::new(0.4, 0.4, 0.05),
            },
            Isometry3::translation(2.0, 0.0, 0.6),
        )
        .expect("valid");
        let mut ik = IkSolver::new(&m, &w);
        let err = ik
            .solve(&Point3::new(2.0, 0.1, 0.62), &IkOptions::default(), 0)
            .expect_err("inside");
        assert!(
            matches!(err, IkFailure::TargetInObstacle { ref body, .. } if body == "table"),
            "{err}"
        );
        assert!(
            ik.solve(&Point3::new(f64::NAN, 0.0, 1.0), &IkOptions::default(), 0)
                .is_err()
        );
    }

    #[test]
    fn solution_is_collision_free_next_to_a_table() {
        let m = RobotModel::from_urdf_str(ARM, "tool").expect("loads");
        let mut w = CollisionWorld::new();
        w.add(
            "table",
            Shape::Box {
                half_extents: Vector3::new(0.4, 0.4, 0.05),
            },
            Isometry3::translation(2.0, 0.0, 0.6),
        )
        .expect("valid");
        let mut ik = IkSolver::new(&m, &w);
        for (i, t) in [
            Point3::new(2.0, 0.0, 0.75),
            Point3::new(1.8, 0.3, 0.7),
            Point3::new(2.3, -0.2, 0.9),
        ]
        .iter()
        .enumerate()
        {
            let s = ik
                .solve(t, &IkOptions::default(), i as u64)
                .expect("reachable over the table");
            let mut st = FkState::new(&m);
            st.update(&m, &s.q);
            assert!(!collision::in_collision(&m, &mut st, &w), "target {t}");
            assert!(s.error <= 1e-3);
        }
    }

    #[test]
    fn min_clearance_keeps_solutions_away_from_the_table() {
        let m = RobotModel::from_urdf_str(ARM, "tool").expect("loads");
        let mut w = CollisionWorld::new();
        w.add(
            "table",
            Shape::Box {
                half_extents: Vector3::new(0.4, 0.4, 0.05),
            },
            Isometry3::translation(2.0, 0.0, 0.6),
        )
        .expect("valid");
        let mut ik = IkSolver::new(&m, &w);
        let opts = IkOptions {
            min_clearance: 0.03,
            ..IkOptions::default()
        };
        let mut st = FkState::new(&m);
        let mut near = Vec::new();
        for (i, t) in [Point3::new(2.0, 0.0, 0.75), Point3::new(1.8, 0.3, 0.76)]
            .iter()
            .enumerate()
        {
            let s = ik.solve(t, &opts, i as u64).expect("reachable with room");
            st.update(&m, &s.q);
            collision::proximities(&m, &mut st, &w, 0.03, &mut near);
            let closest = near
                .iter()
                .map(|p| p.distance)
                .fold(f64::INFINITY, f64::min);
            assert!(closest >= 0.03 - 1e-9, "target {t}: {closest} m: {near:?}");
            assert!(s.error <= 1e-3);
        }
        // 8 mm over the table the tool cannot keep 3 cm: refused, saying so; fine without.
        let low = Point3::new(1.8, 0.3, 0.658);
        let err = ik.solve(&low, &opts, 0).expect_err("too close");
        assert!(
            matches!(&err, IkFailure::TooClose { what, .. } if what.contains("table")),
            "{err}"
        );
        assert!(ik.solve(&low, &IkOptions::default(), 0).is_ok());
    }

    #[test]
    fn axis_alignment_is_met() {
        let m = RobotModel::from_urdf_str(ARM, "tool").expect("loads");
        let w = CollisionWorld::new();
        let mut ik = IkSolver::new(&m, &w);
        let opts = IkOptions {
            alignment: Some(AxisAlignment {
                ee_axis: Vector3::x_axis(),
                world_axis: -Vector3::z_axis(),
                tolerance: 0.02,
            }),
            ..IkOptions::default()
        };
        let s = ik
            .solve(&Point3::new(1.0, 0.5, 0.6), &opts, 5)
            .expect("top-down reach");
        let mut st = FkState::new(&m);
        st.update(&m, &s.q);
        let x = st.ee_pose(&m).rotation * Vector3::x();
        assert!(x.z < -0.99, "{x}");
    }
}
