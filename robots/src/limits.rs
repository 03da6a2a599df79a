//! How fast the planning joints may move: velocity limits (the URDF's `<limit velocity>`,
//! scaled by robot.toml's `velocity_scale`), acceleration limits, and the virtual base's speed,
//! turn rate and their accelerations (robot.toml `[limits]`, which the URDF cannot say: the
//! base is virtual). A time parametrisation of a path reads them; nothing geometric does, so
//! they are not part of the model's signature.
//!
//! ```toml
//! [limits]
//! velocity_scale = 1.0             # fraction of the URDF's velocity limits planned with, (0, 1]
//! acceleration = 2.0               # every chain joint, rad/s^2 (m/s^2 for prismatic joints)
//! joint_acceleration = { torso_lift_joint = 0.05 }   # per joint, replacing `acceleration`
//! joint_velocity = { r_wrist_roll_joint = 3.6 }      # where the URDF gives none (before scaling)
//! base_speed = 0.5                 # m/s, the base's speed in the plane
//! base_acceleration = 0.5          # m/s^2
//! base_turn_rate = 1.0             # rad/s
//! base_turn_acceleration = 1.0     # rad/s^2
//! ```

use std::collections::HashMap;

use serde::Deserialize;

use crate::BASE_DOF;

/// Used where a joint has no velocity limit anywhere (the URDF gives 0 and robot.toml none),
/// rad/s or m/s, with a load warning.
pub const FALLBACK_VELOCITY: f64 = 1.0;

/// robot.toml `[limits]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct LimitsToml {
    #[serde(default = "one")]
    velocity_scale: f64,
    #[serde(default = "default_acceleration")]
    acceleration: f64,
    #[serde(default)]
    joint_acceleration: HashMap<String, f64>,
    #[serde(default)]
    joint_velocity: HashMap<String, f64>,
    #[serde(default = "default_base_speed")]
    base_speed: f64,
    #[serde(default = "default_base_speed")]
    base_acceleration: f64,
    #[serde(default = "one")]
    base_turn_rate: f64,
    #[serde(default = "one")]
    base_turn_acceleration: f64,
}

fn one() -> f64 {
    1.0
}
fn default_acceleration() -> f64 {
    2.0
}
fn default_base_speed() -> f64 {
    0.5
}

impl Default for LimitsToml {
    fn default() -> Self {
        LimitsToml {
            velocity_scale: one(),
            acceleration: default_acceleration(),
            joint_acceleration: HashMap::new(),
            joint_velocity: HashMap::new(),
            base_speed: default_base_speed(),
            base_acceleration: default_base_speed(),
            base_turn_rate: one(),
            base_turn_acceleration: one(),
        }
    }
}

/// The motion limits of every configuration variable.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionLimits {
    /// Per configuration variable, the largest speed (rad/s or m/s). `base_x` and `base_y` both
    /// hold the base's speed in the plane, which bounds the norm of their velocities
    /// ([`MotionLimits::base_speed`]).
    pub velocity: Vec<f64>,
    /// Per configuration variable, the largest acceleration (rad/s^2 or m/s^2); `base_x` and
    /// `base_y` as for `velocity`.
    pub acceleration: Vec<f64>,
    /// The factor applied to the URDF's velocity limits.
    pub velocity_scale: f64,
}

impl MotionLimits {
    /// The base's speed in the plane, m/s.
    pub fn base_speed(&self) -> f64 {
        self.velocity[0]
    }

    /// The base's acceleration in the plane, m/s^2.
    pub fn base_acceleration(&self) -> f64 {
        self.acceleration[0]
    }
}

/// One URDF joint that moves with a configuration variable: its name, the variable, the
/// multiplier (1 for the joint itself, the mimic multiplier for a mimic), and the URDF's
/// velocity limit (0 when it gives none).
pub(crate) struct Driven<'a> {
    pub(crate) name: &'a str,
    pub(crate) var: usize,
    pub(crate) scale: f64,
    pub(crate) urdf_velocity: f64,
}

impl LimitsToml {
    /// The limits of `joint_names` (base first), from the URDF joints that move with them:
    /// a variable's velocity is the least over the joints it drives of their limit over their
    /// multiplier, so a mimic (the HSR's torso) bounds its leader too.
    ///
    /// # Errors
    /// A value that is not positive and finite, a scale outside (0, 1], or a joint named in
    /// `joint_acceleration` / `joint_velocity` that is not a planning joint.
    pub(crate) fn resolve(
        &self,
        joint_names: &[String],
        driven: &[Driven<'_>],
        warnings: &mut Vec<String>,
    ) -> Result<MotionLimits, String> {
        let positive = |what: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(format!(
                    "[limits] {what} must be positive and finite, got {v}"
                ))
            }
        };
        let scale = self.velocity_scale;
        if !(scale.is_finite() && scale > 0.0 && scale <= 1.0) {
            return Err(format!(
                "[limits] velocity_scale must lie in (0, 1] (a fraction of the URDF's limits), \
                 got {scale}"
            ));
        }
        for (what, v) in [
            ("acceleration", self.acceleration),
            ("base_speed", self.base_speed),
            ("base_acceleration", self.base_acceleration),
            ("base_turn_rate", self.base_turn_rate),
            ("base_turn_acceleration", self.base_turn_acceleration),
        ] {
            positive(what, v)?;
        }
        for (table, map) in [
            ("joint_acceleration", &self.joint_acceleration),
            ("joint_velocity", &self.joint_velocity),
        ] {
            let mut names: Vec<&String> = map.keys().collect();
            names.sort();
            for name in names {
                if !joint_names[BASE_DOF..].contains(name) {
                    return Err(format!(
                        "[limits] {table} names '{name}', which is not a planning joint (they \
                         are {})",
                        joint_names[BASE_DOF..].join(", ")
                    ));
                }
                positive(&format!("{table}.{name}"), map[name])?;
            }
        }
        let n = joint_names.len();
        let mut velocity = vec![f64::INFINITY; n];
        for d in driven {
            let own = if d.urdf_velocity > 0.0 && d.urdf_velocity.is_finite() {
                Some(d.urdf_velocity)
            } else {
                self.joint_velocity.get(d.name).copied()
            };
            match own {
                Some(v) if d.scale != 0.0 => {
                    velocity[d.var] = velocity[d.var].min(v / d.scale.abs());
                }
                Some(_) => {}
                None => {
                    if d.scale == 1.0 {
                        warnings.push(format!(
                            "joint '{}' has no velocity limit (URDF <limit velocity> or robot.toml \
                             [limits] joint_velocity): {FALLBACK_VELOCITY} is used",
                            d.name
                        ));
                    }
                }
            }
        }
        for (j, v) in velocity.iter_mut().enumerate().skip(BASE_DOF) {
            if !v.is_finite() {
                *v = self
                    .joint_velocity
                    .get(&joint_names[j])
                    .copied()
                    .unwrap_or(FALLBACK_VELOCITY);
            }
            *v *= scale;
        }
        velocity[0] = self.base_speed;
        velocity[1] = self.base_speed;
        velocity[2] = self.base_turn_rate;
        let mut acceleration = vec![self.acceleration; n];
        acceleration[0] = self.base_acceleration;
        acceleration[1] = self.base_acceleration;
        acceleration[2] = self.base_turn_acceleration;
        for (j, a) in acceleration.iter_mut().enumerate().skip(BASE_DOF) {
            if let Some(v) = self.joint_acceleration.get(&joint_names[j]) {
                *a = *v;
            }
        }
        Ok(MotionLimits {
            velocity,
            acceleration,
            velocity_scale: scale,
        })
    }
}
