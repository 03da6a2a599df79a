//! A scene's drawer as the planner sees it: an open box (a bottom and four walls) that slides
//! along its rail, its knob, where dropped objects land, and how objects inside move with it.
//!
//! The scene format (robots/SCENES.md) gives a drawer's outer box, its opening direction and
//! travel, and a knob fixed to it. For collisions the planner models the drawer as five thin
//! boxes ([`WALL`] thick), so that objects can lie inside it; while the robot pulls or pushes the
//! drawer, it carries the drawer's outer box instead (objects inside ride along within it).
//!
//! The drawer actions of the domain (`take_knob`, `open_drawer`, `close_drawer`, `drop`) use the
//! first drawer of the scene; a scene has at most one cabinet with a drawer that these actions
//! mean.

use nalgebra::{Point3, Vector3};
use robots::Shape;
use robots::scene::{Drawer, Scene};

use crate::trajectory::PlacedBody;

/// Thickness of the drawer's bottom and walls (the scene's [`robots::scene::DRAWER_WALL`]).
pub const WALL: f64 = robots::scene::DRAWER_WALL;

/// Height above the drawer's rim at which a dropped object is released (its bottom), metres.
pub const DROP_HEIGHT: f64 = 0.03;

/// Gap between a resting object and what it rests on (as on tables), metres.
pub const REST_GAP: f64 = 0.002;

/// Distance between drop slots along the drawer's longer interior side, metres.
const SLOT_STEP: f64 = 0.1;

/// The drawer the domain's drawer actions refer to: the first cabinet's.
pub fn scene_drawer(scene: &Scene) -> Option<&Drawer> {
    scene.cabinets.first().map(|c| &c.drawer)
}

/// Knob centre at `opening`.
pub fn knob(drawer: &Drawer, opening: f64) -> Point3<f64> {
    Point3::from(drawer.world_from_knob(opening).translation.vector)
}

/// The drawer at `opening` as placed bodies: its open box ([`Drawer::parts`]) and, with
/// `with_knob`, the knob.
pub fn parts(drawer: &Drawer, opening: f64, with_knob: bool) -> Vec<PlacedBody> {
    let placed = |b: robots::scene::StaticBody| PlacedBody {
        name: b.name,
        shape: b.shape,
        world_from_body: b.world_from_body,
    };
    let mut out: Vec<PlacedBody> = drawer.parts(opening).into_iter().map(placed).collect();
    if with_knob {
        out.push(placed(drawer.knob_body(opening)));
    }
    out
}

/// The drawer's outer box, for carrying it along its rail.
pub fn outer_shape(drawer: &Drawer) -> Shape {
    Shape::Box {
        half_extents: 0.5 * drawer.size,
    }
}

/// Inner height of the drawer (from the top of its bottom to its rim), metres.
pub fn inner_height(drawer: &Drawer) -> f64 {
    drawer.inner_height()
}

/// Where an object of half height `half_z` and footprint diagonal `diagonal` is released for
/// the `slot`-th drop into the drawer at `opening`: over the middle of the part of the interior
/// that has come out of the cabinet (the last `opening` metres towards the front), slots spread
/// across the drawer from its centre line [`SLOT_STEP`] apart (or the diagonal and 2 cm, for a
/// larger object, so that neighbours never overlap whatever their yaw), its bottom
/// [`DROP_HEIGHT`] above the rim.
///
/// # Errors
/// When the slot does not fit inside the drawer.
pub fn drop_point(
    drawer: &Drawer,
    opening: f64,
    slot: usize,
    half_z: f64,
    diagonal: f64,
) -> Result<Point3<f64>, String> {
    let step = SLOT_STEP.max(diagonal + 0.02);
    let h = 0.5 * drawer.size;
    // The opening direction in the drawer frame, and which horizontal axis it runs along.
    let axis = drawer.world_from_closed.rotation.inverse() * drawer.axis.into_inner();
    let along_x = axis.x.abs() >= axis.y.abs();
    let (half_along, half_across, sign) = if along_x {
        (h.x - WALL, h.y - WALL, axis.x.signum())
    } else {
        (h.y - WALL, h.x - WALL, axis.y.signum())
    };
    let exposed = drawer.clamp_opening(opening).min(2.0 * half_along);
    let along = sign * (half_along - 0.5 * exposed.max(0.0));
    let k = slot as f64;
    // 0, +1, -1, +2, -2 ... steps from the centre line.
    let across = if slot == 0 {
        0.0
    } else if slot % 2 == 1 {
        step * k.div_euclid(2.0) + step
    } else {
        -step * (k / 2.0)
    };
    if across.abs() > half_across - 0.03 || across.abs() + 0.5 * diagonal > half_across {
        return Err(format!(
            "no room for a {}th object in drawer '{}' ({:.2} m wide inside)",
            slot + 1,
            drawer.name,
            2.0 * half_across
        ));
    }
    let z = h.z + DROP_HEIGHT + half_z;
    let local = if along_x {
        Point3::new(along, across, z)
    } else {
        Point3::new(across, along, z)
    };
    Ok(drawer.world_from_drawer(opening) * local)
}

/// Where an object released at `released` (centre, world) comes to rest in the drawer at
/// `opening`: straight down onto the drawer's bottom.
pub fn rest_point(
    drawer: &Drawer,
    opening: f64,
    released: &Point3<f64>,
    half_z: f64,
) -> Point3<f64> {
    let pose = drawer.world_from_drawer(opening);
    let mut local = pose.inverse() * released;
    local.z = -0.5 * drawer.size.z + WALL + REST_GAP + half_z;
    pose * local
}

/// How far everything inside the drawer moves when it goes from opening `from` to `to`.
pub fn shift(drawer: &Drawer, from: f64, to: f64) -> Vector3<f64> {
    (drawer.clamp_opening(to) - drawer.clamp_opening(from)) * drawer.axis.into_inner()
}

/// Whether the point lies over the drawer's interior (drawer at `opening`), within `slack`.
pub fn inside(drawer: &Drawer, opening: f64, p: &Point3<f64>, slack: f64) -> bool {
    let local = drawer.world_from_drawer(opening).inverse() * p;
    let h = 0.5 * drawer.size;
    local.x.abs() <= h.x - WALL + slack
        && local.y.abs() <= h.y - WALL + slack
        && local.z >= -h.z - slack
        && local.z <= h.z + slack
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drawer() -> Drawer {
        let text = r#"
name = "drawer test"
[[cabinet]]
name = "cab"
[[cabinet.part]]
name = "top"
kind = "table"
size = [0.5, 0.6, 0.04]
position = [1.0, 0.0, 0.5]
[cabinet.drawer]
name = "drawer"
size = [0.4, 0.5, 0.2]
position = [1.0, 0.0, 0.3]
open_direction = [-1, 0, 0]
travel = 0.3
[cabinet.drawer.knob]
name = "knob"
size = [0.03, 0.1, 0.03]
offset = [-0.215, 0.0, 0.0]
"#;
        let scene = Scene::from_toml_str(text, "test").unwrap();
        scene.cabinets[0].drawer.clone()
    }

    #[test]
    fn parts_enclose_an_empty_interior_and_move_with_the_opening() {
        let d = drawer();
        let closed = parts(&d, 0.0, true);
        assert_eq!(closed.len(), 6);
        let open = parts(&d, 0.3, true);
        for (a, b) in closed.iter().zip(&open) {
            let moved = b.world_from_body.translation.vector - a.world_from_body.translation.vector;
            assert!(
                (moved - Vector3::new(-0.3, 0.0, 0.0)).norm() < 1e-12,
                "{}",
                a.name
            );
        }
        // The interior centre is inside no part.
        let centre = Point3::new(1.0, 0.0, 0.3);
        for p in &closed {
            let local = p.world_from_body.inverse() * centre;
            let Shape::Box { half_extents: h } = &p.shape else {
                panic!("boxes only")
            };
            assert!(
                local.x.abs() > h.x || local.y.abs() > h.y || local.z.abs() > h.z,
                "{} contains the interior centre",
                p.name
            );
        }
        assert!((knob(&d, 0.3) - Point3::new(0.485, 0.0, 0.3)).norm() < 1e-12);
    }

    #[test]
    fn dropped_objects_land_inside_on_the_bottom() {
        let d = drawer();
        // Open by 0.3 m towards -x: the drop goes over the middle of the 0.3 m that came out,
        // 0.15 m behind the front wall's inner face (at x = 0.7 - 0.185).
        let p0 = drop_point(&d, 0.3, 0, 0.025, 0.07).unwrap();
        let expect = Point3::new(0.7 - 0.185 + 0.15, 0.0, 0.3 + 0.1 + DROP_HEIGHT + 0.025);
        assert!((p0 - expect).norm() < 1e-12, "{p0}");
        let p1 = drop_point(&d, 0.3, 1, 0.025, 0.07).unwrap();
        assert!((p1.y - 0.1).abs() < 1e-12, "{p1}");
        assert!(drop_point(&d, 0.3, 5, 0.025, 0.07).is_err());
        let rest = rest_point(&d, 0.3, &p1, 0.025);
        assert!(
            (rest.z - (0.2 + WALL + REST_GAP + 0.025)).abs() < 1e-12,
            "{rest}"
        );
        assert!(inside(&d, 0.3, &rest, 0.0));
        assert!(
            !inside(&d, 0.0, &rest, 0.0),
            "closed, the drawer has moved away"
        );
        let back = rest + shift(&d, 0.3, 0.0);
        assert!(inside(&d, 0.0, &back, 0.0));
    }
}
