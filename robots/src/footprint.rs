//! Footprints: the xy outline of a shape at a pose, for top-down pictures and for the base's
//! swept area over a drive. Units are metres.

use nalgebra::{Isometry3, Point3};

use crate::Shape;

/// The xy outline of a shape.
#[derive(Debug, Clone, PartialEq)]
pub enum Footprint {
    /// A rectangle rotated by `yaw` about its centre.
    Rect {
        /// Centre x.
        cx: f64,
        /// Centre y.
        cy: f64,
        /// Width along the rectangle's own x axis.
        w: f64,
        /// Height along the rectangle's own y axis.
        h: f64,
        /// Rotation about z.
        yaw: f64,
    },
    /// A circle.
    Circle {
        /// Centre x.
        cx: f64,
        /// Centre y.
        cy: f64,
        /// Radius.
        r: f64,
    },
    /// A convex polygon (counter-clockwise).
    Polygon(Vec<(f64, f64)>),
}

impl Footprint {
    /// Points whose bounding box is the footprint's.
    pub fn outline(&self) -> Vec<(f64, f64)> {
        match self {
            Footprint::Rect { cx, cy, w, h, yaw } => rect_corners(*cx, *cy, *w, *h, *yaw),
            Footprint::Circle { cx, cy, r } => {
                vec![(cx - r, cy - r), (cx + r, cy + r)]
            }
            Footprint::Polygon(p) => p.clone(),
        }
    }
}

fn rect_corners(cx: f64, cy: f64, w: f64, h: f64, yaw: f64) -> Vec<(f64, f64)> {
    let (c, s) = (yaw.cos(), yaw.sin());
    [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .iter()
        .map(|(sx, sy)| {
            let (lx, ly) = (sx * 0.5 * w, sy * 0.5 * h);
            (cx + c * lx - s * ly, cy + s * lx + c * ly)
        })
        .collect()
}

/// The footprint of `shape` at `pose`: exact for upright boxes, cylinders, capsules and spheres,
/// the convex hull of the projected outline otherwise.
pub fn footprint(shape: &Shape, pose: &Isometry3<f64>) -> Footprint {
    let r = pose.rotation.to_rotation_matrix();
    let upright = r[(2, 2)].abs() > 1.0 - 1e-9;
    let t = pose.translation.vector;
    let project = |pts: &[Point3<f64>]| -> Footprint {
        let xy: Vec<(f64, f64)> = pts
            .iter()
            .map(|p| {
                let w = pose * p;
                (w.x, w.y)
            })
            .collect();
        Footprint::Polygon(convex_hull(xy))
    };
    let circle_points = |r: f64, z: f64| -> Vec<Point3<f64>> {
        (0..32)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 32.0;
                Point3::new(r * a.cos(), r * a.sin(), z)
            })
            .collect()
    };
    let disc = |r: f64| Footprint::Circle {
        cx: t.x,
        cy: t.y,
        r,
    };
    match shape {
        Shape::Box { half_extents: h } => {
            if upright {
                Footprint::Rect {
                    cx: t.x,
                    cy: t.y,
                    w: 2.0 * h.x,
                    h: 2.0 * h.y,
                    yaw: r[(1, 0)].atan2(r[(0, 0)]),
                }
            } else {
                let mut corners = Vec::with_capacity(8);
                for i in 0..8 {
                    let s = |bit: usize| if i & bit == 0 { -1.0 } else { 1.0 };
                    corners.push(Point3::new(s(1) * h.x, s(2) * h.y, s(4) * h.z));
                }
                project(&corners)
            }
        }
        // A sphere, and an upright cylinder or capsule, cast a disc of their radius.
        Shape::Sphere { radius } => disc(*radius),
        Shape::Cylinder { radius, .. } | Shape::Capsule { radius, .. } if upright => disc(*radius),
        Shape::Cylinder {
            radius,
            half_length,
        } => {
            let mut pts = circle_points(*radius, -half_length);
            pts.extend(circle_points(*radius, *half_length));
            project(&pts)
        }
        Shape::Capsule {
            radius,
            half_length,
        } => {
            // The projection of a capsule is the hull of its two end discs' shadows.
            let axis = pose.rotation * nalgebra::Vector3::z();
            let mut xy = Vec::with_capacity(64);
            for end in [-half_length, *half_length] {
                let c = t + axis * end;
                for i in 0..32 {
                    let a = i as f64 * std::f64::consts::TAU / 32.0;
                    xy.push((c.x + radius * a.cos(), c.y + radius * a.sin()));
                }
            }
            Footprint::Polygon(convex_hull(xy))
        }
        Shape::Convex { points } => project(points),
    }
}

/// The footprint of `shape` at `pose` as a convex polygon, counter-clockwise (a circle as a
/// 32-gon round it).
pub fn footprint_polygon(shape: &Shape, pose: &Isometry3<f64>) -> Vec<(f64, f64)> {
    match footprint(shape, pose) {
        Footprint::Rect { cx, cy, w, h, yaw } => rect_corners(cx, cy, w, h, yaw),
        Footprint::Circle { cx, cy, r } => {
            // Circumscribed, so no point of the circle lies outside.
            let r = r / (std::f64::consts::PI / 32.0).cos();
            (0..32)
                .map(|i| {
                    let a = i as f64 * std::f64::consts::TAU / 32.0;
                    (cx + r * a.cos(), cy + r * a.sin())
                })
                .collect()
        }
        Footprint::Polygon(p) => p,
    }
}

/// Andrew's monotone chain; drops non-finite points.
pub fn convex_hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.retain(|p| p.0.is_finite() && p.1.is_finite());
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_a_square_with_an_inner_point() {
        let h = convex_hull(vec![
            (0.0, 0.0),
            (1.0, 0.0),
            (1.0, 1.0),
            (0.0, 1.0),
            (0.5, 0.5),
        ]);
        assert_eq!(h.len(), 4);
        assert!(!h.contains(&(0.5, 0.5)));
    }

    #[test]
    fn upright_box_is_a_rotated_rectangle() {
        let pose = Isometry3::from_parts(
            nalgebra::Translation3::new(1.0, 2.0, 0.5),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7),
        );
        let shape = Shape::Box {
            half_extents: nalgebra::Vector3::new(0.5, 0.25, 0.1),
        };
        match footprint(&shape, &pose) {
            Footprint::Rect { cx, cy, w, h, yaw } => {
                assert_eq!((cx, cy, w, h), (1.0, 2.0, 1.0, 0.5));
                assert!((yaw - 0.7).abs() < 1e-12);
            }
            _ => panic!("expected a rectangle"),
        }
        // Tilted: the hull of the projected corners, wider than the top face.
        let tilted = Isometry3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, 0.0),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.5, 0.0),
        );
        match footprint(&shape, &tilted) {
            Footprint::Polygon(p) => assert!(p.len() >= 4),
            _ => panic!("expected a polygon"),
        }
    }
}
