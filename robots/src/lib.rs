//! Robot models for R-LGP.
//!
//! This crate turns a URDF plus a small `robot.toml` into an immutable [`RobotModel`] that the
//! reachability graph and the planner share (`Arc<RobotModel>`), and provides the geometric
//! queries they need:
//!
//! - forward kinematics of every link and end-effector Jacobians ([`kinematics`]),
//! - a collision model made of parry3d shapes, checked against itself and a static world
//!   ([`collision`]),
//! - scenes: the static world, movable objects and randomisation regions ([`scene`]),
//! - inverse kinematics per the paper's Eq. 2 ([`ik`]),
//! - xy footprints of shapes for top-down pictures and base sweeps ([`footprint`]).
//!
//! # Configuration
//! The planning configuration is `q = [base_x, base_y, base_yaw, chain joints...]`: a holonomic
//! virtual base (two prismatic joints and a yaw joint that wraps) followed by the movable joints
//! on the URDF chain from the root link to the end-effector link, root first. Every other joint
//! is held at a fixed value (see [`model`]).
//!
//! # Frames and units
//! World frame: z up, the floor at z = 0. Metres, radians. The URDF root link sits at the base
//! frame `world_from_base = Translation(base_x, base_y, 0) * Rz(base_yaw)`.
//!
//! # What this crate is not
//! It has no transport, no storage and no planner: it is plain synchronous Rust.

/// Number of virtual base joints at the front of `q`.
pub const BASE_DOF: usize = 3;
/// Names of the virtual base joints.
pub const BASE_JOINT_NAMES: [&str; BASE_DOF] = ["base_x", "base_y", "base_yaw"];

pub mod collision;
pub mod error;
pub mod footprint;
pub mod geometry;
pub mod ik;
pub mod kinematics;
pub mod limits;
pub mod links;
mod load;
pub mod model;
pub mod scene;

pub use collision::{
    CollisionWorld, FreeShape, PathDensity, PathFault, Proximity, ProximityOther, ShapeProximity,
    check_path,
};
pub use error::RobotError;
pub use geometry::Shape;
pub use ik::{IkFailure, IkOptions, IkSolution, IkSolver};
pub use kinematics::FkState;
pub use limits::MotionLimits;
pub use model::{JointKind, JointLimit, LinkShape, LoadOptions, RobotModel};
pub use scene::Scene;
