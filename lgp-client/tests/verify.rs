//! Tests of the independent verifier and the plan picture, on the PR2.

use std::path::Path;

use lgp::svg::plan_svg;
use lgp::trajectory::{Attachment, PhaseGeometry, PlacedBody, Trajectory};
use lgp::verify::{IssueKind, VerifyOptions, VerifyReport, verify};
use nalgebra::{Isometry3, Vector3};
use robots::collision::in_collision;
use robots::{CollisionWorld, FkState, LoadOptions, RobotModel, Scene, Shape};

fn pr2() -> RobotModel {
    RobotModel::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../robots/pr2"),
        &LoadOptions::default(),
    )
    .expect("PR2 loads")
}

fn scene(text: &str) -> Scene {
    Scene::from_toml_str(text, "test scene").expect("scene parses")
}

/// The rest posture with the base at (x, y, yaw).
fn at(m: &RobotModel, x: f64, y: f64, yaw: f64) -> Vec<f64> {
    let mut q = m.rest().to_vec();
    q[0] = x;
    q[1] = y;
    q[2] = yaw;
    q
}

fn traj(m: &RobotModel, points: Vec<Vec<f64>>, phase_starts: Vec<usize>) -> Trajectory {
    Trajectory {
        joint_names: m.joint_names().to_vec(),
        points,
        phase_starts,
    }
}

fn empty_phase() -> PhaseGeometry {
    PhaseGeometry {
        placed: vec![],
        attached: None,
    }
}

fn free(m: &RobotModel, world: &CollisionWorld, q: &[f64]) -> bool {
    let mut s = FkState::new(m);
    s.update(m, q);
    !in_collision(m, &mut s, world)
}

fn describe(report: &VerifyReport) -> String {
    report
        .issues
        .iter()
        .map(|i| i.to_string())
        .collect::<Vec<_>>()
        .join("\n")
}

const TABLE: &str = r#"
name = "one_table"

[[box]]
name = "table_middle"
kind = "table"
size = [1.2, 1.6, 0.1]          # x 1.4..2.6
position = [2.0, 0.0, 0.6]
colour = "grey"

[[tray]]
name = "tray_red"
on = "table_middle"
size = [0.3, 0.3, 0.04]
position = [2.3, 0.5]
colour = "red"

[[object]]
name = "block_red"
on = "table_middle"
size = [0.05, 0.05, 0.1]
position = [1.6, 0.3]
colour = "red"

[[object]]
name = "block_<&>"
on = "table_middle"
size = [0.05, 0.05, 0.1]
position = [2.4, -0.2]
yaw = 0.5
colour = "green"
"#;

#[test]
fn standing_still_at_a_free_configuration_passes() {
    let m = pr2();
    let world = CollisionWorld::from_scene(&scene(TABLE));
    let q = at(&m, 0.0, 0.0, 0.0);
    assert!(free(&m, &world, &q));
    let t = traj(&m, vec![q.clone(), q.clone(), q], vec![0]);
    let r = verify(&m, &world, &t, &[empty_phase()], &VerifyOptions::default());
    assert!(r.ok, "{}", describe(&r));
    assert!(r.issues.is_empty());
    assert_eq!(r.checked_states, 3);
}

#[test]
fn a_single_point_trajectory_is_checked() {
    let m = pr2();
    let world = CollisionWorld::from_scene(&scene(TABLE));
    let t = traj(&m, vec![at(&m, 2.0, 0.0, 0.0)], vec![0]);
    let r = verify(&m, &world, &t, &[empty_phase()], &VerifyOptions::default());
    assert!(!r.ok);
    assert_eq!(r.checked_states, 1);
    assert_eq!(r.issues.len(), 1, "{}", describe(&r));
    assert_eq!(r.issues[0].kind, IssueKind::Collision);
}

#[test]
fn driving_through_a_table_is_one_coalesced_collision() {
    let m = pr2();
    let world = CollisionWorld::from_scene(&scene(TABLE));
    let (a, b) = (at(&m, 0.0, 0.0, 0.0), at(&m, 3.0, 0.0, 0.0));
    assert!(free(&m, &world, &a) && free(&m, &world, &b));
    // Three points so that the stretch spans a point.
    let mid = at(&m, 1.5, 0.0, 0.0);
    let t = traj(&m, vec![a, mid, b], vec![0]);
    let r = verify(&m, &world, &t, &[empty_phase()], &VerifyOptions::default());
    assert!(!r.ok);
    assert_eq!(r.issues.len(), 1, "{}", describe(&r));
    let issue = &r.issues[0];
    assert_eq!(issue.kind, IssueKind::Collision);
    assert!(
        issue.message.starts_with("collision between "),
        "{}",
        issue.message
    );
    assert!(issue.message.contains("table_middle"), "{}", issue.message);
    assert!(issue.message.contains("base_link"), "{}", issue.message);
    assert_eq!(issue.phase, 0);
    // The stretch starts in the first segment and ends in the second.
    assert_eq!((issue.point_index, issue.until_point), (0, 1));
    assert!(issue.t > 0.0 && issue.t < 1.0 && issue.until_t > 0.0);
    // It starts where the robot's front meets the table's near edge (x = 1.4).
    assert!(
        issue.base_xy[0] > 0.4 && issue.base_xy[0] < 1.4,
        "{:?}",
        issue.base_xy
    );
    // Dense: at most 1 cm of base motion between checked states.
    assert!(r.checked_states >= 300, "{}", r.checked_states);
    println!("{}", describe(&r));
}

#[test]
fn a_joint_beyond_its_limit_is_reported() {
    let m = pr2();
    let world = CollisionWorld::new();
    let elbow = m
        .joint_names()
        .iter()
        .position(|n| n == "r_elbow_flex_joint")
        .expect("elbow");
    let good = at(&m, 0.0, 0.0, 0.0);
    let mut bad = good.clone();
    bad[elbow] = -2.4;
    let t = traj(&m, vec![good.clone(), bad, good], vec![0]);
    let r = verify(&m, &world, &t, &[empty_phase()], &VerifyOptions::default());
    let limits: Vec<_> = r.issues_of(IssueKind::JointLimit).collect();
    assert_eq!(limits.len(), 1, "{}", describe(&r));
    assert_eq!(
        limits[0].message,
        "joint r_elbow_flex_joint = -2.40 beyond [-2.32, 0.00]"
    );
    // The violation starts in segment 0 and ends in segment 1, around point 1.
    assert_eq!((limits[0].point_index, limits[0].until_point), (0, 1));
    assert!(limits[0].t > 0.9 && limits[0].until_t < 0.1);
}

#[test]
fn a_carried_box_dragged_through_a_wall_names_the_object() {
    let m = pr2();
    let q0 = at(&m, 0.0, 0.0, 0.0);
    let q1 = at(&m, 0.3, 0.0, 0.0);
    let ee_from_object = Isometry3::translation(0.2, 0.0, 0.0);
    let mut s = FkState::new(&m);
    s.update(&m, &q0);
    let c0 = (s.ee_pose(&m) * ee_from_object).translation.vector;
    // A 2 cm wall across the object's way, 0.15 ahead of it.
    let wall = format!(
        r#"
name = "wall"
[[box]]
name = "thin_wall"
kind = "wall"
size = [0.02, 0.12, 0.12]
position = [{}, {}, {}]
"#,
        c0.x + 0.15,
        c0.y,
        c0.z
    );
    let world = CollisionWorld::from_scene(&scene(&wall));
    let t = traj(&m, vec![q0.clone(), q1.clone()], vec![0]);
    let carrying = PhaseGeometry {
        placed: vec![],
        attached: Some(Attachment {
            object: "block_red".into(),
            shape: Shape::Box {
                half_extents: Vector3::new(0.04, 0.04, 0.04),
            },
            ee_from_object,
        }),
    };
    let r = verify(
        &m,
        &world,
        &t,
        std::slice::from_ref(&carrying),
        &VerifyOptions::default(),
    );
    assert!(!r.ok);
    assert_eq!(r.issues.len(), 1, "{}", describe(&r));
    assert_eq!(r.issues[0].kind, IssueKind::Collision);
    assert_eq!(
        r.issues[0].message,
        "carried block_red collides with thin_wall"
    );
    // Without the object, the robot itself passes.
    let r = verify(&m, &world, &t, &[empty_phase()], &VerifyOptions::default());
    assert!(r.ok, "{}", describe(&r));
}

#[test]
fn interpolation_catches_a_thin_obstacle_between_free_points() {
    let m = pr2();
    // A 2 cm thick, 10 cm high kerb across the way at x = 0.5: only the base box crosses it.
    let kerb = r#"
name = "kerb"
[[box]]
name = "kerb"
kind = "obstacle"
size = [0.02, 0.4, 0.1]
position = [0.5, 0.0, 0.05]
"#;
    let world = CollisionWorld::from_scene(&scene(kerb));
    let (a, b) = (at(&m, 0.0, 0.0, 0.0), at(&m, 1.0, 0.0, 0.0));
    assert!(free(&m, &world, &a) && free(&m, &world, &b));
    let t = traj(&m, vec![a, b], vec![0]);
    let r = verify(&m, &world, &t, &[empty_phase()], &VerifyOptions::default());
    assert_eq!(r.issues.len(), 1, "{}", describe(&r));
    assert_eq!(r.issues[0].message, "collision between base_link and kerb");
    assert_eq!((r.issues[0].point_index, r.issues[0].until_point), (0, 0));
    assert!(r.issues[0].t > 0.1 && r.issues[0].until_t < 0.9);
    // Checking only the points would miss it.
    let coarse = VerifyOptions {
        max_step_m: 10.0,
        max_step_rad: 10.0,
    };
    let r = verify(&m, &world, &t, &[empty_phase()], &coarse);
    assert!(r.ok, "{}", describe(&r));
    assert_eq!(r.checked_states, 2);
}

#[test]
fn end_effector_motion_is_bounded_during_rotation() {
    let m = pr2();
    let world = CollisionWorld::new();
    // Turning the base by 1 rad: 58 one-degree steps; the hand, about 0.8 m from the axis,
    // moves 1.4 cm per degree, so every step is halved.
    let t = traj(
        &m,
        vec![at(&m, 0.0, 0.0, 0.0), at(&m, 0.0, 0.0, 1.0)],
        vec![0],
    );
    let r = verify(&m, &world, &t, &[empty_phase()], &VerifyOptions::default());
    assert!(r.ok, "{}", describe(&r));
    assert_eq!(r.checked_states, 2 * 58 + 1);
    let loose = VerifyOptions {
        max_step_m: 1.0,
        ..VerifyOptions::default()
    };
    let r = verify(&m, &world, &t, &[empty_phase()], &loose);
    assert_eq!(r.checked_states, 58 + 1);
}

#[test]
fn base_yaw_is_interpolated_the_short_way_round() {
    let m = pr2();
    let world = CollisionWorld::new();
    let t = traj(
        &m,
        vec![at(&m, 0.0, 0.0, 3.1), at(&m, 0.0, 0.0, -3.1)],
        vec![0],
    );
    let r = verify(&m, &world, &t, &[empty_phase()], &VerifyOptions::default());
    assert!(r.ok, "{}", describe(&r));
    assert!(r.checked_states < 20, "{}", r.checked_states);
}

#[test]
fn placed_bodies_belong_to_their_phase() {
    let m = pr2();
    let world = CollisionWorld::new();
    let q = at(&m, 0.0, 0.0, 0.0);
    // Points 0..=2 are phase 0, points 2..=4 phase 1; a box overlaps the base in phase 1 only.
    let t = traj(&m, vec![q.clone(); 5], vec![0, 2]);
    let blocker = PhaseGeometry {
        placed: vec![PlacedBody {
            name: "drawer_1".into(),
            shape: Shape::Box {
                half_extents: Vector3::new(0.1, 0.1, 0.1),
            },
            world_from_body: Isometry3::translation(0.2, 0.0, 0.1),
        }],
        attached: None,
    };
    let r = verify(
        &m,
        &world,
        &t,
        &[empty_phase(), blocker],
        &VerifyOptions::default(),
    );
    assert_eq!(r.issues.len(), 1, "{}", describe(&r));
    let i = &r.issues[0];
    assert_eq!(i.message, "collision between base_link and drawer_1");
    assert_eq!((i.phase, i.point_index, i.until_point), (1, 2, 4));
    // Phase 0 checks points 0, 1, 2; phase 1 checks 2, 3, 4.
    assert_eq!(r.checked_states, 6);
}

#[test]
fn malformed_input_gives_issues_not_panics() {
    let m = pr2();
    let world = CollisionWorld::new();
    let good = at(&m, 0.0, 0.0, 0.0);
    let options = VerifyOptions::default();

    // A point with a joint missing, and one with a NaN.
    let mut nan = good.clone();
    nan[5] = f64::NAN;
    let t = traj(
        &m,
        vec![
            good.clone(),
            good[..5].to_vec(),
            good.clone(),
            nan,
            good.clone(),
        ],
        vec![0],
    );
    let r = verify(&m, &world, &t, &[empty_phase()], &options);
    assert!(!r.ok);
    let bad: Vec<_> = r.issues_of(IssueKind::Malformed).collect();
    assert_eq!(bad.len(), 2, "{}", describe(&r));
    assert_eq!(bad[0].point_index, 1);
    assert!(bad[0].message.contains("5 values"), "{}", bad[0].message);
    assert_eq!(bad[1].point_index, 3);
    assert!(
        bad[1].message.contains("r_shoulder_lift_joint"),
        "{}",
        bad[1].message
    );
    assert_eq!(r.issues.len(), 2, "{}", describe(&r));
    // The report round-trips through JSON (no NaN in it).
    let json = serde_json::to_string(&r).unwrap();
    let back: VerifyReport = serde_json::from_str(&json).unwrap();
    assert_eq!(back, r);

    // Phase count mismatch.
    let t = traj(&m, vec![good.clone(), good.clone()], vec![0, 1]);
    let r = verify(&m, &world, &t, &[empty_phase()], &options);
    assert!(!r.ok);
    assert_eq!(r.issues.len(), 1, "{}", describe(&r));
    assert_eq!(r.issues[0].kind, IssueKind::Malformed);
    assert!(
        r.issues[0]
            .message
            .contains("1 phase geometries for 2 phases")
    );

    // No points, no phases, phases out of range, wrong joint names, bad options.
    let cases = [
        traj(&m, vec![], vec![0]),
        traj(&m, vec![good.clone()], vec![]),
        traj(&m, vec![good.clone()], vec![3]),
        Trajectory {
            joint_names: vec!["a".into()],
            points: vec![good.clone()],
            phase_starts: vec![0],
        },
    ];
    for t in &cases {
        let phases = vec![empty_phase(); t.phase_starts.len()];
        let r = verify(&m, &world, t, &phases, &options);
        assert!(!r.ok, "{t:?}");
        assert!(
            r.issues.iter().all(|i| i.kind == IssueKind::Malformed),
            "{}",
            describe(&r)
        );
    }
    let zero = VerifyOptions {
        max_step_m: 0.0,
        max_step_rad: f64::NAN,
    };
    let t = traj(&m, vec![good.clone()], vec![0]);
    let r = verify(&m, &world, &t, &[empty_phase()], &zero);
    assert_eq!(r.issues.len(), 2, "{}", describe(&r));

    // An invalid placed body or attachment.
    let broken = PhaseGeometry {
        placed: vec![PlacedBody {
            name: "flat".into(),
            shape: Shape::Box {
                half_extents: Vector3::new(0.1, 0.0, 0.1),
            },
            world_from_body: Isometry3::identity(),
        }],
        attached: Some(Attachment {
            object: "ghost".into(),
            shape: Shape::Sphere { radius: -1.0 },
            ee_from_object: Isometry3::identity(),
        }),
    };
    let r = verify(&m, &world, &t, &[broken], &options);
    assert_eq!(r.issues.len(), 2, "{}", describe(&r));
    assert!(r.issues.iter().all(|i| i.kind == IssueKind::Malformed));
}

// -------------------------------------------------------------------------------------------
// Picture
// -------------------------------------------------------------------------------------------

/// Minimal well-formedness check: every tag is closed in order, attributes are quoted.
fn check_balanced(svg: &str) {
    let mut stack: Vec<String> = Vec::new();
    let mut rest = svg;
    while let Some(open) = rest.find('<') {
        let after = &rest[open + 1..];
        let close = after.find('>').expect("unterminated tag");
        let tag = &after[..close];
        rest = &after[close + 1..];
        if tag.starts_with('?') || tag.starts_with('!') {
            continue;
        }
        assert_eq!(
            tag.matches('"').count() % 2,
            0,
            "unbalanced quotes in <{tag}>"
        );
        if let Some(name) = tag.strip_prefix('/') {
            let top = stack.pop().expect("closing tag without opening");
            assert_eq!(top, name.trim(), "mismatched </{name}>");
        } else if !tag.ends_with('/') {
            let name = tag.split_whitespace().next().expect("tag name");
            stack.push(name.to_string());
        }
        // Text between tags must not hold a raw '&' that is not an entity, nor a '>'.
        let text = &rest[..rest.find('<').unwrap_or(rest.len())];
        for (i, _) in text.match_indices('&') {
            let ent = &text[i..];
            assert!(
                ["&amp;", "&lt;", "&gt;", "&quot;", "&apos;"]
                    .iter()
                    .any(|e| ent.starts_with(e)),
                "raw & in text: {ent}"
            );
        }
    }
    assert!(stack.is_empty(), "unclosed tags {stack:?}");
}

/// Everything else the picture draws: a cabinet with a drawer, a rotated wall, a cylinder and a
/// tilted box.
const EXTRAS: &str = r##"
[[box]]
name = "wall_west"
kind = "wall"
size = [0.1, 2.0, 1.0]
position = [-1.5, 0.0, 0.5]
yaw = 0.3
colour = "brown"

[[box]]
name = "ramp"
size = [0.6, 0.4, 0.1]
position = [-1.0, 2.0, 0.3]
rpy = [0.4, 0.2, 0.5]
colour = "#336699"

[[cylinder]]
name = "bin"
radius = 0.2
height = 0.5
position = [1.0, 2.0, 0.25]
colour = [0.2, 0.6, 0.2]

[[cabinet]]
name = "cabinet"
[[cabinet.part]]
name = "cabinet_top"
kind = "table"
size = [0.5, 0.6, 0.04]
position = [0.0, -2.5, 0.78]
[cabinet.drawer]
name = "drawer"
size = [0.46, 0.54, 0.3]
position = [0.02, -2.5, 0.6]
open_direction = [1, 0, 0]
travel = 0.35
opening = 0.2
colour = "orange"
[cabinet.drawer.knob]
name = "drawer_knob"
size = [0.03, 0.1, 0.03]
offset = [0.245, 0.0, 0.0]
"##;

#[test]
fn picture_is_well_formed_and_shows_the_scene() {
    let m = pr2();
    let sc = scene(&format!("{TABLE}\n{EXTRAS}"));
    let world = CollisionWorld::from_scene(&sc);
    let t = traj(
        &m,
        vec![
            at(&m, 0.0, 0.0, 0.3),
            at(&m, 0.0, 1.0, 0.0),
            at(&m, 1.0, 1.2, 0.0),
            at(&m, 0.5, -1.0, 0.0),
        ],
        vec![0, 2],
    );
    let r = verify(
        &m,
        &world,
        &t,
        &[empty_phase(), empty_phase()],
        &VerifyOptions::default(),
    );
    let svg = plan_svg(&sc, &t, Some(&r), "plan <one & only>");
    assert!(svg.starts_with("<svg"), "{}", &svg[..40.min(svg.len())]);
    assert!(svg.trim_end().ends_with("</svg>"));
    check_balanced(&svg);
    assert!(svg.contains("block_red"));
    assert!(svg.contains("block_&lt;&amp;&gt;"));
    assert!(svg.contains("plan &lt;one &amp; only&gt;"));
    assert!(svg.contains("tray_red") || svg.contains("rgb(255,0,0)"));
    assert!(svg.contains("<polyline"), "the base path");
    // Footprints: rotated rectangles for upright boxes, a circle for the cylinder, a polygon
    // for the tilted box; the drawer and its knob in their colours.
    assert!(svg.contains("<title>wall_west</title>"));
    assert!(svg.contains(r#"class="wall""#) && svg.contains("rotate("));
    assert!(svg.contains("<circle class=\"obstacle\""), "the cylinder");
    assert!(
        svg.contains("<polygon class=\"obstacle\""),
        "the tilted box"
    );
    assert!(svg.contains("<title>drawer_knob</title>"));
    assert!(svg.contains("rgb(255,165,0)"), "the orange drawer");
    assert!(svg.contains("1 m"), "the scale bar");
    assert!(svg.contains("Legend"));
    // A free path has no red stretch.
    assert!(r.ok, "{}", describe(&r));
    assert!(!svg.contains(r#"class="collision""#));
}

#[test]
fn picture_marks_a_colliding_stretch_in_red() {
    let m = pr2();
    let sc = scene(TABLE);
    let world = CollisionWorld::from_scene(&sc);
    let t = traj(
        &m,
        vec![at(&m, 0.0, 0.0, 0.0), at(&m, 3.0, 0.0, 0.0)],
        vec![0],
    );
    let r = verify(&m, &world, &t, &[empty_phase()], &VerifyOptions::default());
    assert!(!r.ok);
    let svg = plan_svg(&sc, &t, Some(&r), "through the table");
    check_balanced(&svg);
    let red = svg
        .lines()
        .filter(|l| l.contains("<polyline") && l.contains(r#"class="collision""#))
        .count();
    assert_eq!(red, 1, "{svg}");
    // Without a report there is no red.
    let plain = plan_svg(&sc, &t, None, "through the table");
    check_balanced(&plain);
    assert!(!plain.contains(r#"class="collision""#));
}

#[test]
fn picture_survives_degenerate_input() {
    let sc = scene("name = \"empty\"\n");
    let t = Trajectory {
        joint_names: vec![],
        points: vec![vec![], vec![f64::NAN, 1.0, 0.0]],
        phase_starts: vec![0],
    };
    let svg = plan_svg(&sc, &t, None, "");
    assert!(svg.starts_with("<svg"));
    check_balanced(&svg);
    let dir = std::env::temp_dir().join(format!("lgp-svg-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("plan.svg");
    lgp::svg::write_plan_svg(&path, &sc, &t, None, "empty").unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with("<svg"));
    std::fs::remove_dir_all(&dir).unwrap();
}
