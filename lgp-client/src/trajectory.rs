//! What a plan's geometry is made of: a dense trajectory split into phases, and per phase the
//! world the robot moves in and the object it carries. The optimiser produces it; the verifier,
//! the picture and plan.json read it.

use nalgebra::Isometry3;
use robots::{CollisionWorld, Shape};
use serde::{Deserialize, Serialize};

/// A dense joint-space trajectory. `points[i]` has one value per joint of `joint_names`
/// (base_x, base_y, base_yaw first). Consecutive points are joined by straight lines in joint
/// space, with base_yaw taken on the circle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Joint names, base first.
    pub joint_names: Vec<String>,
    /// Configurations, one per step.
    pub points: Vec<Vec<f64>>,
    /// Index in `points` where each phase starts (ascending; the first is 0).
    pub phase_starts: Vec<usize>,
}

impl Trajectory {
    /// The point range `[start, end]` (inclusive) of phase `k`: a phase ends at the first point
    /// of the next phase, so consecutive phases share their switch configuration.
    pub fn phase_range(&self, k: usize) -> Option<(usize, usize)> {
        let start = *self.phase_starts.get(k)?;
        let end = self
            .phase_starts
            .get(k + 1)
            .copied()
            .unwrap_or(self.points.len().saturating_sub(1));
        Some((start, end))
    }

    /// xy length of the base path, metres (points too short to hold a base count as still).
    pub fn base_path_length(&self) -> f64 {
        self.points
            .windows(2)
            .map(|w| match (w[0].get(..2), w[1].get(..2)) {
                (Some(a), Some(b)) => (b[0] - a[0]).hypot(b[1] - a[1]),
                _ => 0.0,
            })
            .sum()
    }
}

/// An object held by the end effector during a phase.
#[derive(Debug, Clone, PartialEq)]
pub struct Attachment {
    /// Object name (from the scene).
    pub object: String,
    /// Its shape.
    pub shape: Shape,
    /// Pose of the object in the end-effector frame (constant while carried).
    pub ee_from_object: Isometry3<f64>,
}

/// A movable body at rest during a phase (an object on a table, or a drawer at its opening).
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedBody {
    /// Name (object or drawer part).
    pub name: String,
    /// Its shape.
    pub shape: Shape,
    /// World pose.
    pub world_from_body: Isometry3<f64>,
}

/// The geometric situation of one phase: what rests where and what is carried.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseGeometry {
    /// Movable bodies at rest during the phase (objects not carried, drawer parts), besides the
    /// static world.
    pub placed: Vec<PlacedBody>,
    /// The carried object, if any.
    pub attached: Option<Attachment>,
}

/// `world` plus the placed bodies (for IK and collision checks that take one world).
///
/// # Errors
/// The first placed body that the world refuses, named.
pub fn world_with(world: &CollisionWorld, placed: &[PlacedBody]) -> Result<CollisionWorld, String> {
    let mut w = world.clone();
    for b in placed {
        w.add(&b.name, b.shape.clone(), b.world_from_body)
            .map_err(|e| format!("placed body {}: {e}", b.name))?;
    }
    Ok(w)
}
