//! Collision primitives shared by robot links and scene bodies.
//!
//! Every shape is described in its own frame with the URDF convention: boxes are centred,
//! cylinders and capsules run along their local z axis. parry's cylinder runs along y, so
//! [`Shape::to_parry`] returns the rotation that maps one convention onto the other. Units are
//! metres.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose, Rot3, Vector};
use parry3d_f64::shape::SharedShape;

/// A collision primitive in its own frame (URDF axis conventions, metres).
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// Axis-aligned box centred on the frame origin.
    Box {
        /// Half of the edge lengths along x, y and z.
        half_extents: Vector3<f64>,
    },
    /// Cylinder along the local z axis, centred on the origin.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Half of the length along z.
        half_length: f64,
    },
    /// Sphere centred on the origin.
    Sphere {
        /// Radius.
        radius: f64,
    },
    /// Capsule along the local z axis: a cylinder of `2 * half_length` capped by half spheres.
    Capsule {
        /// Radius of the cylinder and the caps.
        radius: f64,
        /// Half of the length of the segment between the cap centres.
        half_length: f64,
    },
    /// Convex hull of a point cloud (used for meshes).
    Convex {
        /// Hull vertices in the shape frame.
        points: Vec<Point3<f64>>,
    },
}

impl Shape {
    /// Checks that every dimension is finite and positive; `what` names the owner in the error.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} must be a positive finite number, got {v}"))
            }
        };
        match self {
            Shape::Box { half_extents } => {
                for (axis, v) in ["x", "y", "z"].iter().zip(half_extents.iter()) {
                    positive(&format!("box size {axis}"), 2.0 * v)?;
                }
                Ok(())
            }
            Shape::Cylinder {
                radius,
                half_length,
            } => {
                positive("cylinder radius", *radius)?;
                positive("cylinder length", 2.0 * half_length)
            }
            Shape::Sphere { radius } => positive("sphere radius", *radius),
            Shape::Capsule {
                radius,
                half_length,
            } => {
                positive("capsule radius", *radius)?;
                if half_length.is_finite() && *half_length >= 0.0 {
                    Ok(())
                } else {
                    Err(format!(
                        "capsule length must be finite and >= 0, got {}",
                        2.0 * half_length
                    ))
                }
            }
            Shape::Convex { points } => {
                if points.len() < 4 {
                    return Err(format!(
                        "convex hull needs at least 4 points, got {}",
                        points.len()
                    ));
                }
                if points
                    .iter()
                    .any(|p| !p.coords.iter().all(|c| c.is_finite()))
                {
                    return Err("convex hull has a non-finite vertex".to_string());
                }
                Ok(())
            }
        }
    }

    /// The parry shape and the pose of the parry shape in this shape's frame (an extra rotation
    /// for z-axis cylinders). Returns `None` for a degenerate convex hull.
    pub fn to_parry(&self) -> Option<(SharedShape, Isometry3<f64>)> {
        let identity = Isometry3::identity();
        Some(match self {
            Shape::Box { half_extents } => (
                SharedShape::cuboid(half_extents.x, half_extents.y, half_extents.z),
                identity,
            ),
            Shape::Cylinder {
                radius,
                half_length,
            } => (
                SharedShape::cylinder(*half_length, *radius),
                // parry's cylinder axis is +y; rotate it onto +z.
                Isometry3::from_parts(
                    nalgebra::Translation3::identity(),
                    UnitQuaternion::from_axis_angle(
                        &Vector3::x_axis(),
                        std::f64::consts::FRAC_PI_2,
                    ),
                ),
            ),
            Shape::Sphere { radius } => (SharedShape::ball(*radius), identity),
            Shape::Capsule {
                radius,
                half_length,
            } => (SharedShape::capsule_z(*half_length, *radius), identity),
            Shape::Convex { points } => {
                let pts: Vec<Vector> = points.iter().map(|p| Vector::new(p.x, p.y, p.z)).collect();
                (SharedShape::convex_hull(&pts)?, identity)
            }
        })
    }

    /// Half extents of the shape's axis-aligned bounding box in its own frame, and its centre.
    pub fn local_aabb(&self) -> (Point3<f64>, Vector3<f64>) {
        match self {
            Shape::Box { half_extents } => (Point3::origin(), *half_extents),
            Shape::Cylinder {
                radius,
                half_length,
            } => (
                Point3::origin(),
                Vector3::new(*radius, *radius, *half_length),
            ),
            Shape::Sphere { radius } => (Point3::origin(), Vector3::repeat(*radius)),
            Shape::Capsule {
                radius,
                half_length,
            } => (
                Point3::origin(),
                Vector3::new(*radius, *radius, half_length + radius),
            ),
            Shape::Convex { points } => {
                let mut lo = Vector3::repeat(f64::INFINITY);
                let mut hi = Vector3::repeat(f64::NEG_INFINITY);
                for p in points {
                    lo = lo.inf(&p.coords);
                    hi = hi.sup(&p.coords);
                }
                (Point3::from((lo + hi) * 0.5), (hi - lo) * 0.5)
            }
        }
    }

    /// Feeds a canonical byte encoding of the shape into `hasher` (for workspace signatures).
    pub fn hash_into(&self, hasher: &mut blake3::Hasher) {
        let mut put = |tag: u8, vals: &[f64]| {
            hasher.update(&[tag]);
            for v in vals {
                hasher.update(&v.to_le_bytes());
            }
        };
        match self {
            Shape::Box { half_extents } => put(1, half_extents.as_slice()),
            Shape::Cylinder {
                radius,
                half_length,
            } => put(2, &[*radius, *half_length]),
            Shape::Sphere { radius } => put(3, &[*radius]),
            Shape::Capsule {
                radius,
                half_length,
            } => put(4, &[*radius, *half_length]),
            Shape::Convex { points } => {
                put(5, &[points.len() as f64]);
                for p in points {
                    put(0, p.coords.as_slice());
                }
            }
        }
    }
}

/// Converts a nalgebra isometry into a parry pose.
#[inline]
pub fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x, t.y, t.z),
        Rot3::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

/// Converts a parry vector into a nalgebra point.
#[inline]
pub fn to_point(v: Vector) -> Point3<f64> {
    Point3::new(v.x, v.y, v.z)
}

/// Feeds an isometry into a hasher with a fixed encoding.
pub fn hash_isometry(hasher: &mut blake3::Hasher, iso: &Isometry3<f64>) {
    for v in iso.translation.vector.iter() {
        hasher.update(&v.to_le_bytes());
    }
    let q = iso.rotation.quaternion();
    for v in [q.w, q.i, q.j, q.k] {
        hasher.update(&v.to_le_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d_f64::query;

    #[test]
    fn box_box_distance_is_exact_in_both_orders() {
        // Regression for a wrong box-box distance in older parry releases (1.299 for 1.25).
        let a = Shape::Box {
            half_extents: Vector3::new(0.5, 0.5, 0.5),
        };
        let b = Shape::Box {
            half_extents: Vector3::new(0.25, 1.0, 0.5),
        };
        let (sa, _) = a.to_parry().expect("box");
        let (sb, _) = b.to_parry().expect("box");
        let pa = to_pose(&Isometry3::identity());
        let pb = to_pose(&Isometry3::translation(2.0, 0.0, 0.0));
        let d1 = query::distance(&pa, &*sa, &pb, &*sb)
            .expect("supported")
            .distance;
        let d2 = query::distance(&pb, &*sb, &pa, &*sa)
            .expect("supported")
            .distance;
        assert!((d1 - 1.25).abs() < 1e-9, "{d1}");
        assert!((d2 - 1.25).abs() < 1e-9, "{d2}");
    }

    #[test]
    fn cylinder_runs_along_z() {
        let c = Shape::Cylinder {
            radius: 0.1,
            half_length: 1.0,
        };
        let (shape, local) = c.to_parry().expect("cylinder");
        let aabb = shape.compute_aabb(&to_pose(&local));
        assert!((aabb.maxs.z - 1.0).abs() < 1e-9);
        assert!((aabb.maxs.y - 0.1).abs() < 1e-9);
    }
}
