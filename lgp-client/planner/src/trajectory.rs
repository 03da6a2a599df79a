//! What a plan's geometry is made of: a dense trajectory split into phases, and per phase the
//! world the robot moves in and the object it carries. The optimiser produces it; the verifier,
//! the picture and plan.json read it.

use std::collections::BTreeMap;

use nalgebra::Isometry3;
use robots::{CollisionWorld, Shape};
use serde::{Deserialize, Serialize};

/// A dense joint-space trajectory. `points[i]` has one value per joint of `joint_names`
/// (base_x, base_y, base_yaw first). Consecutive points are joined by straight lines in joint
/// space; in a planned trajectory the yaw is continuous (unwrapped), so that is also a plain
/// difference. A planned trajectory is executable: [`crate::timing`] gives it its time law and
/// gripper events.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Joint names, base first.
    pub joint_names: Vec<String>,
    /// Configurations, one per step.
    pub points: Vec<Vec<f64>>,
    /// Index in `points` where each phase starts (ascending; the first is 0).
    pub phase_starts: Vec<usize>,
    /// Seconds from the start, one per point: 0 first, strictly increasing (empty when the
    /// trajectory is not timed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub time_from_start: Vec<f64>,
    /// Joint velocities at each point, one value per joint (0 where the robot stops: at every
    /// phase boundary and the ends).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub velocities: Vec<Vec<f64>>,
    /// The velocity limits the time law respects, per joint name (rad/s or m/s; `base_x` and
    /// `base_y` both give the base's speed in the plane, a bound on the norm of the two).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub velocity_limits: BTreeMap<String, f64>,
    /// The acceleration limits it respects, per joint name (as `velocity_limits`).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub acceleration_limits: BTreeMap<String, f64>,
    /// When the hand closes and opens, in order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<GripperEvent>,
}

/// What the hand does at a point of the trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EventKind {
    /// The hand closes round the object.
    Grasp,
    /// The hand opens.
    Release,
}

/// A gripper event: at `point` the hand grasps or releases `object` (an object of the scene,
/// or the drawer's knob).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct GripperEvent {
    /// Index into the trajectory's points.
    pub point: usize,
    /// Grasp or release.
    pub kind: EventKind,
    /// What the hand closes round or lets go of.
    pub object: String,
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

    /// The duration, seconds (0 when not timed).
    pub fn duration(&self) -> f64 {
        self.time_from_start.last().copied().unwrap_or(0.0)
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
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PhaseGeometry {
    /// Movable bodies at rest during the phase (objects not carried, drawer parts), besides the
    /// static world.
    pub placed: Vec<PlacedBody>,
    /// The carried object, if any.
    pub attached: Option<Attachment>,
    /// Placed bodies the robot's hand links may touch, and where along the phase: what the
    /// phase's action grasps, near its end; what the previous action let go of, near its start.
    /// Every other link, and the hand elsewhere, keeps clear of them.
    pub touch: Vec<Touch>,
}

/// Where the hand links may touch a placed body ([`PhaseGeometry::touch`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Touch {
    /// The placed body's name.
    pub body: String,
    /// Near which end of the phase.
    pub at: TouchAt,
    /// Over how much end-effector travel from that end, metres.
    pub travel: f64,
}

/// Which end of a phase a [`Touch`] counts from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TouchAt {
    /// The final approach: the last `travel` before the phase's keyframe.
    End,
    /// The retreat: the first `travel` after the phase starts.
    Start,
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
