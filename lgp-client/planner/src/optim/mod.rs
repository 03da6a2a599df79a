//! The two nonlinear programs of LGP (the paper's levels 2 and 3), solved by sequential convex
//! programming with clarabel QPs.
//!
//! - [`optimise_keyframes`] (level 2): every switch configuration of a skeleton at once. The
//!   variables are the `K` keyframe configurations; the start `q0` is fixed. Constraints: end
//!   effector at its target (within a tolerance), an optional approach axis, joint limits, and a
//!   signed distance of at least [`OptimOptions::margin`] between the robot and the world plus the
//!   bodies placed during the phase that ends at the keyframe (and between robot links), and for
//!   each carry (a pick keyframe and the keyframe that places the same object) the placed
//!   object upright within [`LEVEL_TOLERANCE`], which couples the two keyframes. Cost:
//!   weighted travel `sum_k |q_k - q_{k-1}|^2_W` (base yaw on the circle) plus a small posture term
//!   `w_p |q_arm - q_rest|^2`.
//! - [`optimise_path`] (level 3): the dense motion through the solved keyframes. Each phase
//!   (`q0 -> kf_1`, `kf_1 -> kf_2`, ...) is `T` steps with fixed ends; the variables are its
//!   interior points. Cost: smoothness, the velocity and acceleration energy of a
//!   unit-duration phase, `T sum |x_{t+1} - x_t|^2_W  +  w_a T^3 sum |x_{t+1} - 2 x_t +
//!   x_{t-1}|^2_W` (so weights do not depend on `T`). Constraints: joint limits, robot clearance at every step, carried object
//!   clearance. Phases do not share variables (their ends are fixed keyframes), so they are solved
//!   independently, in parallel on scoped threads.
//!
//! # Method
//! Each NLP is solved by a trust-region SQP (`sqp.rs`): the cost is exactly quadratic, the
//! constraints are linearised with analytic Jacobians (end-effector position and rotation
//! Jacobians from [`robots::FkState`], and `d(dist)/dq = -n^T J(p_robot) (+ n^T J(p_other)` for
//! self pairs) from the witness points and normal of [`robots::collision::proximities`]). A
//! linearised row violated at the current iterate gets an L1 slack with weight
//! [`OptimOptions::penalty`] (rows satisfied there stay hard), so every QP is feasible and an
//! infeasible NLP ends at its least-violating point, which the final check then names. Only
//! pairs closer than `margin + band` become rows, and rows no step inside the trust box can
//! violate are left out of the QP (exactly: `sum |a_j| r w_j <= b`). Steps are accepted on the
//! L1 merit; keyframe steps get a Gauss-Newton correction back onto the end-effector and
//! approach constraints (second-order correction) before the merit is measured. The start is
//! the caller's initial guess (warm start). The QPs are sparse CSC problems (P upper
//! triangular) solved by clarabel.
//!
//! # Weights
//! `W` is diagonal: [`OptimOptions::base_weight`] on base x and y (moving the base is slower and
//! riskier than moving the arm), [`OptimOptions::yaw_weight`] on base yaw, and
//! [`OptimOptions::joint_weight`] on chain joints. The base yaw is optimised unwrapped (each
//! configuration's yaw is first moved by a multiple of 2 pi to within pi of its predecessor), so
//! differences are taken on the circle; results are wrapped into `(-pi, pi]`.
//!
//! # The carried object
//! A carried object is modelled by its own shape (a convex hull by its bounding box, as the
//! verifier checks it) rigidly attached to the end effector, kept clear of every body of the
//! phase's world (static world and placed bodies) by signed distances
//! ([`robots::CollisionWorld::shape_proximities`], parry's contact query: penetration depth when
//! they overlap), with the gradient `-n^T J` at the object's witness point (the analytic point
//! Jacobian of the end-effector frame). A bounding sphere could not see the object tilt
//! (ARCHITECTURE.md, "The carried object as its shape"). The object is not checked against the
//! robot itself. A keyframe fixes the object's position through its target, so keyframes get no
//! carried-object collision constraint, only the upright one of a carry.
//!
//! # Contact at the ends of a phase
//! A phase's fixed ends may touch things on purpose: the carried object stands on its support at
//! the pick and the place, and the phase after a place starts with the fingers round the object
//! just released (which is now a placed body). Every pair closer than `margin` at a fixed end
//! (carried object vs body, robot link vs body or link) has its requirement relaxed near that
//! end: it ramps linearly from the pair's distance at the end to `margin` over
//! [`OptimOptions::contact_ramp`] of the phase; elsewhere it is `margin`.
//! The keyframes themselves are taken as given (not re-checked).
//!
//! # Resolution of the output
//! The returned trajectory holds the optimised steps themselves (not an upsampled copy). After a
//! phase is solved, every segment between consecutive points is cut into pieces of at most
//! [`OptimOptions::check_linear`] (base xy and prismatic joints) and
//! [`OptimOptions::check_angular`] (angles), and every intermediate state is checked with
//! [`robots::collision::in_collision`] (robot vs world, placed bodies and self; relaxed pairs by
//! their signed distance) and the carried object (no penetration away from the ends). When a
//! state fails, the failing states (first, middle and last per segment) become checkpoints:
//! constraint rows on the interpolated configuration `(1 - f) x_t + f x_{t+1}`, whose Jacobian is
//! spread over the two points, and the phase is solved again from where it is, up to
//! [`OptimOptions::max_refinements`] times. So a verifier interpolating the output linearly at
//! 1 cm / 1 degree sees collision-free states. The number of steps of a phase is
//! [`OptimOptions::steps_per_phase`], raised (up to [`OptimOptions::max_steps_per_phase`]) when
//! the initial guess would move more than [`OptimOptions::max_step`] per step.
//!
//! # Failures
//! [`OptimFailure`] names the keyframe or the phase and step with the worst remaining violation:
//! `keyframe 2: end effector stays 0.312 m from its target (out of reach)`, `phase 1 step 7:
//! collision between base_link and table_middle (-0.080 m)`. Keyframe and phase indices are
//! 0-based (phase `k` ends at keyframe `k`); steps count points within the phase (0 = its start).

mod collide;
mod keyframes;
mod path;
mod sqp;

use nalgebra::Point3;
use robots::ik::AxisAlignment;
use robots::{CollisionWorld, RobotModel};

use crate::trajectory::PhaseGeometry;

pub use keyframes::optimise_keyframes;
pub use path::{
    PhaseResult, assemble_path, initial_path, optimise_path, optimise_phases, path_cost,
};

/// Settings of both optimisers. `Default` gives the documented values.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimOptions {
    /// Required signed distance between the robot (and the carried object) and everything else,
    /// metres (default 0.01).
    pub margin: f64,
    /// Pairs closer than `margin + band` become constraint rows, metres (default 0.1).
    pub band: f64,
    /// A solution is accepted when every distance is at least `margin - clearance_tolerance`
    /// (default 0.003 m) and nothing intersects.
    pub clearance_tolerance: f64,
    /// QP solves per SQP run (default 15).
    pub max_iterations: usize,
    /// Initial trust radius: the step box is `radius` metres or radians per variable (0.3 of
    /// that for prismatic chain joints) (default 0.3).
    pub trust_radius: f64,
    /// Smallest trust radius before the SQP stops (default 1e-4).
    pub min_trust_radius: f64,
    /// Largest trust radius (default 1.0).
    pub max_trust_radius: f64,
    /// The SQP stops after an accepted step smaller than this, in trust-region units
    /// (default 1e-3).
    pub step_tolerance: f64,
    /// ... or after an accepted step improving the merit by less than this, relative
    /// (default 1e-2).
    pub cost_tolerance: f64,
    /// Weight of the L1 constraint violation in the merit, per metre or radian (default 1e4).
    pub penalty: f64,
    /// Steps per phase of the path (default 20).
    pub steps_per_phase: usize,
    /// Upper bound on the steps of one phase (default 160).
    pub max_steps_per_phase: usize,
    /// Largest motion per step of the initial guess (base xy metres, joint metres or radians);
    /// a phase gets more steps when needed (default 0.15).
    pub max_step: f64,
    /// Rounds of checkpoints (re-solves) a phase gets when states between its points fail
    /// (default 3).
    pub max_refinements: usize,
    /// Dense check resolution for base xy and prismatic joints, metres (default 0.01).
    pub check_linear: f64,
    /// Dense check resolution for angles, radians (default 1 degree).
    pub check_angular: f64,
    /// Clearance every densely checked state between the points must keep, metres (default 0:
    /// not intersecting is enough). With it above half of how far a link moves between two
    /// checked states, nothing can pass into a body between them unseen; the planner's retry
    /// after a verifier's graze sets it.
    pub dense_clearance: f64,
    /// Weight of base x and y in `W`, per m^2 (default 4).
    pub base_weight: f64,
    /// Weight of base yaw in `W`, per rad^2 (default 2).
    pub yaw_weight: f64,
    /// Weight of chain joints in `W` (default 1).
    pub joint_weight: f64,
    /// Keyframes: weight of `|q_arm - q_rest|^2` (default 0.01).
    pub posture_weight: f64,
    /// Path: weight of the acceleration term relative to velocity (default 0.01).
    pub acceleration_weight: f64,
    /// Path: fraction of a phase over which the requirement of a pair that already touches at
    /// a fixed end (the carried object on its support, fingers round an object just released)
    /// ramps from its value at that end to `margin` (default 0.25).
    pub contact_ramp: f64,
    /// Path: solve phases on parallel threads (default true).
    pub parallel: bool,
    /// Both: past this instant every SQP stops where it is (the plan's time bound; default
    /// none).
    pub deadline: Option<std::time::Instant>,
}

impl Default for OptimOptions {
    fn default() -> Self {
        OptimOptions {
            margin: 0.01,
            band: 0.1,
            clearance_tolerance: 0.003,
            max_iterations: 15,
            trust_radius: 0.3,
            min_trust_radius: 1e-4,
            max_trust_radius: 1.0,
            step_tolerance: 1e-3,
            cost_tolerance: 1e-2,
            penalty: 1e4,
            steps_per_phase: 20,
            max_steps_per_phase: 160,
            max_step: 0.15,
            max_refinements: 3,
            check_linear: 0.01,
            check_angular: 1f64.to_radians(),
            dense_clearance: 0.0,
            base_weight: 4.0,
            yaw_weight: 2.0,
            joint_weight: 1.0,
            posture_weight: 0.01,
            acceleration_weight: 0.01,
            contact_ramp: 0.25,
            parallel: true,
            deadline: None,
        }
    }
}

/// One switch keyframe of a skeleton.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframeSpec {
    /// End-effector target (grasp point of the object to pick, or the place point).
    pub target: Point3<f64>,
    /// Accepted end-effector distance to the target, metres.
    pub tolerance: f64,
    /// Optional approach: an end-effector axis aligned with a world direction (e.g. top-down
    /// grasp: ee x axis to -z), within its angular tolerance.
    pub approach: Option<AxisAlignment>,
    /// The geometry of the phase that ends at this keyframe: its `placed` bodies are obstacles
    /// (for a pick keyframe the caller leaves the object being grasped out of them). The
    /// attached object adds no keyframe constraint (the target fixes where it is).
    pub geometry: PhaseGeometry,
    /// Initial guess (length = dof), e.g. from IK or a reachability-graph waypoint.
    pub initial: Vec<f64>,
}

/// Level 2: all switch configurations of a skeleton.
#[derive(Debug, Clone)]
pub struct KeyframeProblem<'a> {
    /// The robot.
    pub model: &'a RobotModel,
    /// The static world.
    pub world: &'a CollisionWorld,
    /// Start configuration `q0` (fixed).
    pub start: Vec<f64>,
    /// The keyframes, in plan order.
    pub keyframes: Vec<KeyframeSpec>,
    /// Pairs `(pick, place)` of keyframes between which the hand holds one object: at `place`
    /// the object stands as it stood at `pick` (its up axis within [`LEVEL_TOLERANCE`] of the
    /// world's), so that what the hand lets go of stands upright.
    pub carries: Vec<(usize, usize)>,
}

/// How far from upright (radians) a carried object may stand at the keyframe that places it
/// ([`KeyframeProblem::carries`]): 10 degrees. The keyframe NLP aims at half of it, so that a
/// keyframe the SQP leaves a little short of its aim still passes (sorting_6 seed 4 ended at 7.6
/// degrees against an aim of 5 and failed when 5 was also the limit). Without the constraint a
/// top grasp's own tolerance (20 degrees at the pick and again at the place) left boxes placed a
/// median 20 degrees off upright, and a 0.2 m box so tilted reached into its neighbour on the
/// tray.
pub const LEVEL_TOLERANCE: f64 = 0.174_532_925_199_432_95;

/// Solved keyframes.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframeSolution {
    /// One configuration per keyframe (yaw wrapped into `(-pi, pi]`).
    pub configurations: Vec<Vec<f64>>,
    /// Travel plus posture cost (see the module docs).
    pub cost: f64,
    /// End-effector distance to the target per keyframe, metres.
    pub errors: Vec<f64>,
    /// Smallest robot clearance per keyframe (within `margin + band`; `band + margin` when
    /// nothing is that close), metres.
    pub clearances: Vec<f64>,
    /// QP solves used.
    pub iterations: usize,
}

/// One phase of the path: its geometry and the caller's initial waypoints.
#[derive(Debug, Clone, PartialEq)]
pub struct PathPhase {
    /// What rests where and what is carried during the phase.
    pub geometry: PhaseGeometry,
    /// Configurations the initial path runs through, in order, between the phase's ends (e.g. a
    /// reachability-graph path; repeating an end is harmless). Empty: a straight line.
    pub waypoints: Vec<Vec<f64>>,
    /// The waypoints are the phase itself, ends included, and are kept as given (a guided
    /// motion such as pulling a drawer along its rail, which the caller computes by IK along
    /// the rail). They must start at the phase's start and end at its keyframe.
    pub fixed: bool,
}

/// Level 3: the full path through solved keyframes.
#[derive(Debug, Clone)]
pub struct PathProblem<'a> {
    /// The robot.
    pub model: &'a RobotModel,
    /// The static world.
    pub world: &'a CollisionWorld,
    /// Start configuration `q0`.
    pub start: Vec<f64>,
    /// Solved keyframes; phase `k` runs from keyframe `k - 1` (or `start`) to keyframe `k`.
    pub keyframes: Vec<Vec<f64>>,
    /// One entry per keyframe.
    pub phases: Vec<PathPhase>,
}

/// Why an optimisation failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum OptimFailure {
    /// The problem is malformed (wrong lengths, non-finite values, invalid shapes).
    #[error("invalid optimisation problem: {0}")]
    Invalid(String),
    /// A keyframe violates a constraint after optimisation.
    #[error("keyframe {keyframe}: {reason}")]
    Keyframe {
        /// Keyframe index (0-based).
        keyframe: usize,
        /// The violated constraint, e.g. "end effector stays 0.31 m from its target (out of
        /// reach)" or "collision between r_forearm_link and table_2 (-0.012 m)".
        reason: String,
    },
    /// A phase of the path still violates a constraint.
    #[error("phase {phase} step {step}: {reason}")]
    Phase {
        /// Phase index (0-based; phase `k` ends at keyframe `k`).
        phase: usize,
        /// Point index within the phase where the worst violation is (0 = the phase start).
        step: usize,
        /// The worst violation, e.g. "collision between base_link and table_middle (-0.080 m)".
        reason: String,
    },
}

/// The diagonal of `W`.
fn weights(model: &RobotModel, options: &OptimOptions) -> Vec<f64> {
    (0..model.dof())
        .map(|i| match i {
            0 | 1 => options.base_weight,
            2 => options.yaw_weight,
            _ => options.joint_weight,
        })
        .collect()
}

/// Trust-region scale per variable: 1 (metre or radian), 0.3 for prismatic chain joints.
fn trust_scale(model: &RobotModel) -> Vec<f64> {
    model
        .limits()
        .iter()
        .enumerate()
        .map(|(i, l)| {
            if i >= 3 && l.kind == robots::JointKind::Linear {
                0.3
            } else {
                1.0
            }
        })
        .collect()
}

/// Checks a configuration's length and finiteness, naming `what`.
fn check_q(model: &RobotModel, q: &[f64], what: &str) -> Result<(), OptimFailure> {
    model
        .check_configuration(q)
        .map_err(|m| OptimFailure::Invalid(format!("{what}: {m}")))
}

/// `q` with its yaw moved by a multiple of 2 pi to within pi of `reference`.
fn unwrap_yaw(q: &[f64], reference: f64) -> Vec<f64> {
    let mut out = q.to_vec();
    out[2] = reference + robots::model::wrap_angle(q[2] - reference);
    out
}

/// Options with the numbers checked.
fn check_options(options: &OptimOptions) -> Result<(), OptimFailure> {
    let positive = [
        ("band", options.band),
        ("trust_radius", options.trust_radius),
        ("max_trust_radius", options.max_trust_radius),
        ("penalty", options.penalty),
        ("max_step", options.max_step),
        ("check_linear", options.check_linear),
        ("check_angular", options.check_angular),
    ];
    for (name, v) in positive {
        if !(v.is_finite() && v > 0.0) {
            return Err(OptimFailure::Invalid(format!(
                "option {name} must be positive and finite, got {v}"
            )));
        }
    }
    let non_negative = [
        ("margin", options.margin),
        ("clearance_tolerance", options.clearance_tolerance),
        ("dense_clearance", options.dense_clearance),
        ("base_weight", options.base_weight),
        ("yaw_weight", options.yaw_weight),
        ("joint_weight", options.joint_weight),
        ("posture_weight", options.posture_weight),
        ("acceleration_weight", options.acceleration_weight),
        ("contact_ramp", options.contact_ramp),
    ];
    for (name, v) in non_negative {
        if !(v.is_finite() && v >= 0.0) {
            return Err(OptimFailure::Invalid(format!(
                "option {name} must be non-negative and finite, got {v}"
            )));
        }
    }
    if options.steps_per_phase < 2 {
        return Err(OptimFailure::Invalid(
            "option steps_per_phase must be at least 2".into(),
        ));
    }
    Ok(())
}
