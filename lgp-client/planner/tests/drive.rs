//! The base's drive estimate round the static worlds of the shipped scenarios
//! (`lgp::drive`), with the PR2's body as its URDF gives it.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};

use lgp::drive::{body_bands, task_map};
use lgp::task::Task;

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../scenarios/{name}.toml"))
}

#[test]
fn the_pr2_body_reaches_a_third_of_a_metre_at_its_base_and_little_at_its_torso() {
    let task = Task::load(&scenario("tables_with_walls"), 1).unwrap();
    let bands = body_bands(task.workspace.model(), &task.start);
    // The base box is 0.668 m square, 0.051 .. 0.281 m above the floor.
    let base = bands
        .iter()
        .find(|b| b.z0 < 0.1)
        .expect("a band at the base");
    assert!((base.reach - 0.334).abs() < 1e-9, "{base:?}");
    assert!((base.z1 - 0.281).abs() < 1e-9, "{base:?}");
    // The torso's front face is 0.062 m ahead of the base's centre: at table height the PR2 can
    // stand with its base under the top.
    let torso = bands
        .iter()
        .find(|b| b.z0 < 0.65 && b.z1 > 0.65)
        .expect("a band at table height");
    assert!(torso.reach < 0.1, "{torso:?}");
}

#[test]
fn tables_with_walls_drives_round_the_wall() {
    let task = Task::load(&scenario("tables_with_walls"), 1).unwrap();
    let map = task_map(&task);
    // The wall: x 1.1 .. 2.7 along y = 0; table1 y 0.3 .. 2.2, table2 y -2.2 .. -0.3, both x
    // 1.7 .. 2.7.
    assert!(!map.free(1.9, 0.0), "inside the wall");
    assert!(!map.free(2.2, 1.25), "under the middle of table1");
    assert!(map.free(1.3, 1.25), "west of table1");
    // Along table1's west side the way is clear: the straight line.
    assert!((map.distance((1.3, 0.5), (1.3, 2.0)) - 1.5).abs() < 1e-12);
    // West of each table, either side of the wall: 2.5 m straight through it. Round its west
    // end with the 0.334 m base clear of it (x <= 0.766): at least 2 * hypot(0.534, 1.25).
    assert!(!map.in_view((1.3, 1.25), (1.3, -1.25)));
    let d = map.distance((1.3, 1.25), (1.3, -1.25));
    let least = 2.0 * 0.534f64.hypot(1.25);
    assert!(
        d >= least && d < least + 0.3,
        "{d:.3} m (at least {least:.3})"
    );
}

#[test]
fn room_walls_drives_out_through_the_gap() {
    let task = Task::load(&scenario("room_walls"), 1).unwrap();
    let map = task_map(&task);
    // The divider: x 1.95 .. 2.05 from the south wall to y = 1.1; the gap above it reaches the
    // north wall at y = 2.5. West of table_a to east of table_b, 3.4 m apart in a straight
    // line: up and round the divider's end with the base clear of it (y >= 1.434).
    let (a, b) = ((0.5, -0.9), (3.9, -0.9));
    let d = map.distance(a, b);
    let least = 1.45f64.hypot(2.334) + 1.85f64.hypot(2.334);
    assert!(
        d >= least && d < least + 0.5,
        "{d:.3} m (at least {least:.3})"
    );
    // Through the gap itself, north of the divider's end, the way is straight.
    assert!((map.distance((1.0, 1.8), (3.0, 1.8)) - 2.0).abs() < 1e-12);
}
