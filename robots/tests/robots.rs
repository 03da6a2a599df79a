//! The project's robot descriptions and the real public URDFs load with the documented joint
//! layout and zero-configuration tool positions, and IK solves random reachable targets.

use std::path::{Path, PathBuf};

use nalgebra::Point3;
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use robots::collision::in_collision;
use robots::{CollisionWorld, FkState, IkOptions, IkSolver, LoadOptions, RobotModel};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn load(dir: &str) -> RobotModel {
    RobotModel::load(&root().join(dir), &LoadOptions::default())
        .unwrap_or_else(|e| panic!("{dir}: {e}"))
}

fn zero(model: &RobotModel) -> Vec<f64> {
    vec![0.0; model.dof()]
}

fn assert_close(a: Point3<f64>, b: [f64; 3], tol: f64) {
    let b = Point3::from(b);
    assert!((a - b).norm() < tol, "{a} vs {b}");
}

#[test]
fn pr2_layout_and_zero_pose() {
    let m = load("robots/pr2");
    assert_eq!(m.dof(), 11);
    assert_eq!(
        &m.joint_names()[..4],
        &["base_x", "base_y", "base_yaw", "torso_lift_joint"]
    );
    assert_eq!(m.joint_names()[10], "r_wrist_roll_joint");
    assert_eq!(m.ee_link_name(), "r_gripper_tool_frame");
    assert_close(m.ee_position(&zero(&m)), [0.951, -0.188, 0.790675], 1e-9);
}

#[test]
fn hsr_layout_and_zero_pose() {
    let m = load("robots/hsr");
    assert_eq!(m.dof(), 8);
    assert_eq!(
        &m.joint_names()[3..],
        &[
            "arm_lift_joint",
            "arm_flex_joint",
            "arm_roll_joint",
            "wrist_flex_joint",
            "wrist_roll_joint"
        ]
    );
    // The end effector is the grasp frame, 7.5 cm along the palm's z axis (up at q = 0) from
    // hand_palm_link, which FACTS.md puts at (0.158, 0.078, 0.8255).
    assert_eq!(m.ee_link_name(), "hand_grasp_frame");
    assert_close(m.ee_position(&zero(&m)), [0.158, 0.078, 0.9005], 1e-9);
    let palm = m.link_index("hand_palm_link").expect("palm link");
    let mut s = FkState::new(&m);
    s.update(&m, &zero(&m));
    assert_close(
        Point3::from(s.link_pose(&m, palm).translation.vector),
        [0.158, 0.078, 0.8255],
        1e-9,
    );
}

#[test]
fn hsr_torso_follows_the_arm_lift() {
    let m = load("robots/hsr");
    let torso = m.link_index("torso_lift_link").expect("torso link");
    let mut s = FkState::new(&m);
    s.update(&m, &zero(&m));
    let z0 = s.link_pose(&m, torso).translation.z;
    let mut q = zero(&m);
    q[3] = 0.4;
    s.update(&m, &q);
    let z1 = s.link_pose(&m, torso).translation.z;
    assert!((z1 - z0 - 0.2).abs() < 1e-12, "mimic x0.5: {z0} -> {z1}");
}

#[test]
fn rest_postures_are_collision_free() {
    for dir in ["robots/pr2", "robots/hsr"] {
        let m = load(dir);
        let mut s = FkState::new(&m);
        s.update(&m, m.rest());
        let w = CollisionWorld::new();
        assert!(
            !in_collision(&m, &mut s, &w),
            "{dir}: {:?}",
            robots::collision::first_collision(&m, &mut s, &w)
        );
        assert!(
            m.self_collision_pairs().len() > 10,
            "{dir}: self-collision is checked"
        );
    }
}

/// IK on targets made by FK of random collision-free in-limit configurations.
fn ik_success_rate(dir: &str, targets: usize) -> f64 {
    let m = load(dir);
    let w = CollisionWorld::new();
    let mut ik = IkSolver::new(&m, &w);
    let mut rng = SmallRng::seed_from_u64(7);
    let mut s = FkState::new(&m);
    let (mut ok, mut tried) = (0, 0);
    while tried < targets {
        let q: Vec<f64> = m
            .limits()
            .iter()
            .enumerate()
            .map(|(i, l)| {
                if i < 3 {
                    0.0
                } else {
                    l.lower + rng.random::<f64>() * (l.upper - l.lower)
                }
            })
            .collect();
        s.update(&m, &q);
        if in_collision(&m, &mut s, &w) {
            continue;
        }
        tried += 1;
        let t = s.ee_position(&m);
        if let Ok(sol) = ik.solve(&t, &IkOptions::default(), tried as u64) {
            assert!((m.ee_position(&sol.q) - t).norm() <= 1e-3);
            assert!(m.limit_violations(&sol.q).is_empty());
            ok += 1;
        }
    }
    ok as f64 / targets as f64
}

#[test]
fn pr2_ik_solves_random_reachable_targets() {
    let rate = ik_success_rate("robots/pr2", 200);
    assert!(rate >= 0.98, "success {rate}");
}

#[test]
fn hsr_ik_solves_random_reachable_targets() {
    let rate = ik_success_rate("robots/hsr", 200);
    assert!(rate >= 0.98, "success {rate}");
}

/// A real URDF from `../shared/robots/real`; `None` (with a note) when it is absent, and a
/// failed test instead when `RLGP_REQUIRE_SHARED` is set (CI sets it: there the folder is
/// beside the clone, so a missing file is a broken checkout, not a skip).
fn real(file: &str) -> Option<PathBuf> {
    let p = root().join("../shared/robots/real").join(file);
    if p.exists() {
        return Some(p);
    }
    assert!(
        std::env::var_os("RLGP_REQUIRE_SHARED").is_none(),
        "{} is missing and RLGP_REQUIRE_SHARED is set",
        p.display()
    );
    eprintln!("note: {} does not exist; skipped", p.display());
    None
}

#[test]
fn real_pr2_urdf_loads_unchanged() {
    let Some(path) = real("pr2/pr2.urdf") else {
        return;
    };
    let m = RobotModel::load(
        &path,
        &LoadOptions {
            ee_link: Some("r_gripper_tool_frame".into()),
        },
    )
    .expect("loads");
    assert_eq!(m.dof(), 11, "{:?}", m.joint_names());
    assert_close(m.ee_position(&zero(&m)), [0.951, -0.188, 0.7907], 1e-3);
    assert!(
        m.warnings().iter().any(|w| w.contains("mesh")),
        "missing meshes are reported"
    );
    assert!(
        m.geometry_count() >= 5,
        "primitive collision elements are kept"
    );
}

#[test]
fn real_hsr_urdf_loads_unchanged() {
    let Some(path) = real("hsrb/hsrb4s.urdf") else {
        return;
    };
    let m = RobotModel::load(
        &path,
        &LoadOptions {
            ee_link: Some("hand_palm_link".into()),
        },
    )
    .expect("loads");
    assert_eq!(
        m.dof(),
        8,
        "the zero-range FT-sensor joint is fixed: {:?}",
        m.joint_names()
    );
    assert_close(m.ee_position(&zero(&m)), [0.158, 0.078, 0.8255], 1e-3);
}

#[test]
fn bare_urdf_without_ee_lists_candidates() {
    let err = RobotModel::load(&root().join("robots/pr2/pr2.urdf"), &LoadOptions::default())
        .expect_err("no ee");
    let msg = err.to_string();
    assert!(
        msg.contains("--ee") && msg.contains("r_gripper_tool_frame"),
        "{msg}"
    );
}

#[test]
fn meshes_resolve_relative_and_through_package_paths() {
    let dir = root().join("robots/tests/data");
    let urdf = dir.join("mesh_bot.urdf");
    let m = RobotModel::load(
        &urdf,
        &LoadOptions {
            ee_link: Some("tool".into()),
        },
    )
    .expect("loads");
    // Relative mesh (scaled to 0.2 m) resolves; the package:// one has no search path here.
    assert_eq!(m.geometry_count(), 1, "{:?}", m.warnings());
    assert!(
        m.warnings().iter().any(|w| w.contains("package://pkg_a")),
        "{:?}",
        m.warnings()
    );
    let m = RobotModel::load(&dir.join("mesh_bot.toml"), &LoadOptions::default()).expect("loads");
    assert_eq!(
        m.geometry_count(),
        2,
        "search path resolves package://: {:?}",
        m.warnings()
    );
    assert!(m.warnings().is_empty());
    // The scaled hull is a 0.2 m cube at the link origin: a wall 0.15 m away does not touch it,
    // a wall 0.05 m away does.
    let mut s = FkState::new(&m);
    s.update(&m, &zero(&m));
    for (x, hit) in [(0.25, false), (0.14, true)] {
        let mut w = CollisionWorld::new();
        w.add(
            "wall",
            robots::Shape::Box {
                half_extents: nalgebra::Vector3::new(0.05, 1.0, 1.0),
            },
            nalgebra::Isometry3::translation(x, 0.0, 0.0),
        )
        .expect("valid");
        assert_eq!(in_collision(&m, &mut s, &w), hit, "wall at {x}");
    }
}

/// Every IK solution holds the requested axis alignment, also one that had to be repaired out of
/// a collision: the HSR reaching top-down over a 0.8 m deep table, with a 1 cm clearance to keep
/// (its torso meets the table edge first).
#[test]
fn repaired_ik_solutions_keep_the_axis_alignment() {
    let m = load("robots/hsr");
    let mut w = CollisionWorld::new();
    w.add(
        "table",
        robots::Shape::Box {
            half_extents: nalgebra::Vector3::new(0.4, 0.8, 0.05),
        },
        nalgebra::Isometry3::translation(2.0, 0.0, 0.6),
    )
    .unwrap();
    let alignment = robots::ik::AxisAlignment {
        ee_axis: nalgebra::Vector3::z_axis(),
        world_axis: -nalgebra::Vector3::z_axis(),
        tolerance: 20f64.to_radians(),
    };
    let opts = IkOptions {
        alignment: Some(alignment),
        min_clearance: 0.01,
        ..IkOptions::default()
    };
    let mut ik = IkSolver::new(&m, &w);
    let mut st = FkState::new(&m);
    let mut rng = SmallRng::seed_from_u64(3);
    let mut solved = 0;
    for i in 0..60u64 {
        // Anywhere over the table, block height, up to 0.5 m in from an edge.
        let t = Point3::new(
            rng.random_range(1.65..2.35),
            rng.random_range(-0.75..0.75),
            0.702,
        );
        let Ok(s) = ik.solve(&t, &opts, i) else {
            continue;
        };
        solved += 1;
        st.update(&m, &s.q);
        let z = st.ee_pose(&m).rotation * nalgebra::Vector3::z();
        let angle = z.dot(&-nalgebra::Vector3::z()).clamp(-1.0, 1.0).acos();
        assert!(
            angle <= alignment.tolerance + 1e-9,
            "target {t}: the hand's axis is {:.1} degrees off",
            angle.to_degrees()
        );
        assert!(!in_collision(&m, &mut st, &w), "target {t}");
    }
    assert!(solved >= 10, "{solved} of 60 solved");
}
