//! Keyframe and full-path optimisation on the PR2: targets over a table, an unreachable target,
//! a base path round a table (from waypoints and from a straight line), and a carried object
//! lifted over a low wall. Every returned path is checked densely (1 cm / 1 degree) here, with
//! `in_collision`, independently of the optimiser's own check.

use std::path::Path;
use std::time::Instant;

use lgp::optim::{
    KeyframeProblem, KeyframeSpec, OptimFailure, OptimOptions, PathPhase, PathProblem,
    initial_path, optimise_keyframes, optimise_path, path_cost,
};
use lgp::trajectory::{Attachment, PhaseGeometry, Trajectory};
use nalgebra::{Isometry3, Point3, Vector3};
use robots::collision::in_collision;
use robots::ik::AxisAlignment;
use robots::{CollisionWorld, FkState, IkOptions, IkSolver, LoadOptions, RobotModel, Scene, Shape};

fn pr2() -> RobotModel {
    RobotModel::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/pr2"),
        &LoadOptions::default(),
    )
    .expect("PR2 loads")
}

fn world(toml: &str) -> CollisionWorld {
    CollisionWorld::from_scene(&Scene::from_toml_str(toml, "test.toml").expect("valid scene"))
}

const TABLE: &str = r#"
name = "one_table"
[[box]]
name = "table"
kind = "table"
size = [0.8, 0.8, 0.1]
position = [1.5, 0.0, 0.6]
"#;

fn empty_geometry() -> PhaseGeometry {
    PhaseGeometry {
        placed: Vec::new(),
        attached: None,
        touch: Vec::new(),
    }
}

fn top_down() -> AxisAlignment {
    AxisAlignment {
        ee_axis: Vector3::x_axis(),
        world_axis: -Vector3::z_axis(),
        tolerance: 0.05,
    }
}

fn ik(
    m: &RobotModel,
    w: &CollisionWorld,
    target: Point3<f64>,
    alignment: Option<AxisAlignment>,
    seed: &[f64],
) -> Vec<f64> {
    let mut solver = IkSolver::new(m, w);
    let opts = IkOptions {
        alignment,
        seed_configuration: Some(seed.to_vec()),
        ..IkOptions::default()
    };
    solver
        .solve(&target, &opts, 7)
        .expect("IK reaches the target")
        .q
}

fn collides(m: &RobotModel, w: &CollisionWorld, q: &[f64]) -> bool {
    let mut s = FkState::new(m);
    s.update(m, q);
    in_collision(m, &mut s, w)
}

/// Every state on the straight lines between consecutive points, at most 1 cm of base xy or
/// prismatic travel and 1 degree of any angle apart (`robots::check_path`); `extra` is called
/// on each state too (e.g. the carried object). Returns the states checked, or the first
/// failing (segment, why).
fn dense_check(
    m: &RobotModel,
    w: &CollisionWorld,
    points: &[Vec<f64>],
    extra: impl FnMut(&[f64]) -> Option<String>,
) -> Result<usize, (usize, String)> {
    let density = robots::PathDensity {
        linear: 0.01,
        angular: 1f64.to_radians(),
    };
    robots::check_path(m, w, points, density, extra).map_err(|f| (f.segment, f.why))
}

fn within_limits(m: &RobotModel, q: &[f64]) -> bool {
    m.limit_violations(q).is_empty()
}

#[test]
fn keyframes_over_a_table_are_found() {
    let m = pr2();
    let w = world(TABLE);
    let start = m.rest().to_vec();
    let targets = [
        (Point3::new(1.25, -0.2, 0.80), Some(top_down())),
        (Point3::new(1.35, 0.2, 0.85), None),
    ];
    let options = OptimOptions::default();
    // 1. Initial guesses from IK (each seeded with the previous configuration).
    let mut seed = start.clone();
    let mut guesses = Vec::new();
    for (t, a) in &targets {
        let q = ik(&m, &w, *t, *a, &seed);
        seed = q.clone();
        guesses.push(q);
    }
    // 2. Perturbed guesses: base 15 cm off, arm joints 0.15 rad off, so that every keyframe
    //    starts outside its tolerance and the SQP has to repair it.
    let perturbed: Vec<Vec<f64>> = guesses
        .iter()
        .map(|q| {
            let mut p = q.clone();
            p[0] -= 0.15;
            p[1] += 0.15;
            for v in &mut p[4..] {
                *v += 0.15;
            }
            p
        })
        .collect();
    for (label, initial) in [("IK guesses", guesses), ("perturbed guesses", perturbed)] {
        let problem = KeyframeProblem {
            model: &m,
            world: &w,
            start: start.clone(),
            keyframes: targets
                .iter()
                .zip(initial)
                .map(|((t, a), q)| KeyframeSpec {
                    target: *t,
                    tolerance: 0.005,
                    approach: *a,
                    geometry: empty_geometry(),
                    initial: q,
                })
                .collect(),
            carries: Vec::new(),
        };
        let t0 = Instant::now();
        let sol = optimise_keyframes(&problem, &options)
            .unwrap_or_else(|e| panic!("{label}: keyframes found: {e}"));
        eprintln!(
            "keyframes ({label}): {:?}, {} QP solves, cost {:.3}, errors {:?}, clearances {:?}",
            t0.elapsed(),
            sol.iterations,
            sol.cost,
            sol.errors,
            sol.clearances
        );
        assert_eq!(sol.configurations.len(), 2);
        let mut s = FkState::new(&m);
        for (q, (t, a)) in sol.configurations.iter().zip(&targets) {
            s.update(&m, q);
            let e = (s.ee_position(&m) - t).norm();
            assert!(e <= 0.005, "{label}: end effector {e} m from {t}");
            if let Some(a) = a {
                let x = s.ee_pose(&m).rotation * a.ee_axis.into_inner();
                assert!(
                    x.dot(&a.world_axis).acos() <= a.tolerance + 1e-9,
                    "{label}: approach axis {x}"
                );
            }
            assert!(!collides(&m, &w, q), "{label}: keyframe collides");
            assert!(within_limits(&m, q), "{label}: {:?}", m.limit_violations(q));
            assert!(q[2] > -std::f64::consts::PI && q[2] <= std::f64::consts::PI);
        }
        for c in &sol.clearances {
            assert!(*c >= options.margin - options.clearance_tolerance, "{c}");
        }
    }
}

/// Angle between the world's up axis and that of an object picked upright at `pick` and held
/// rigidly to `place`.
fn tilt_after_carry(m: &RobotModel, pick: &[f64], place: &[f64]) -> f64 {
    let mut fk = FkState::new(m);
    fk.update(m, pick);
    let at_pick = fk.ee_pose(m).rotation;
    fk.update(m, place);
    let up = fk.ee_pose(m).rotation * (at_pick.inverse() * Vector3::z());
    up.z.clamp(-1.0, 1.0).acos()
}

#[test]
fn a_carried_object_is_placed_upright() {
    let m = pr2();
    let w = world(TABLE);
    let start = m.rest().to_vec();
    let (pick, place) = (Point3::new(1.25, -0.2, 0.80), Point3::new(1.25, 0.2, 0.80));
    // The grasp axis is held within 3 degrees of leaning 15 degrees one way at the pick and
    // the other way at the place: held as it was picked, the block would be let go of 30
    // degrees off upright. It stands upright only if the hand turns half a turn about the
    // vertical between the two (the wrist roll), which nothing but the carry asks for.
    let leaning = |angle: f64, tolerance: f64| AxisAlignment {
        ee_axis: Vector3::x_axis(),
        world_axis: nalgebra::Unit::new_normalize(Vector3::new(angle.sin(), 0.0, -angle.cos())),
        tolerance,
    };
    let q_pick = ik(&m, &w, pick, Some(leaning(0.26, 0.02)), &start);
    let q_place = ik(&m, &w, place, Some(leaning(-0.26, 0.02)), &q_pick);
    let spec = |target, initial, lean| KeyframeSpec {
        target,
        tolerance: 0.005,
        approach: Some(leaning(lean, 3f64.to_radians())),
        geometry: empty_geometry(),
        initial,
    };
    let problem = |carries| KeyframeProblem {
        model: &m,
        world: &w,
        start: start.clone(),
        keyframes: vec![
            spec(pick, q_pick.clone(), 0.26),
            spec(place, q_place.clone(), -0.26),
        ],
        carries,
    };
    let options = OptimOptions::default();
    let free = optimise_keyframes(&problem(Vec::new()), &options).unwrap_or_else(|e| panic!("{e}"));
    let free_tilt = tilt_after_carry(&m, &free.configurations[0], &free.configurations[1]);
    eprintln!("free tilt {:.1} degrees", free_tilt.to_degrees());
    assert!(
        free_tilt > lgp::optim::LEVEL_TOLERANCE,
        "without the carry the block already stands upright ({:.1} degrees)",
        free_tilt.to_degrees()
    );
    let level =
        optimise_keyframes(&problem(vec![(0, 1)]), &options).unwrap_or_else(|e| panic!("{e}"));
    let tilt = tilt_after_carry(&m, &level.configurations[0], &level.configurations[1]);
    assert!(
        tilt <= lgp::optim::LEVEL_TOLERANCE + 1e-6,
        "placed {:.1} degrees off upright",
        tilt.to_degrees()
    );
    // A carry must run from an earlier keyframe to a later one.
    let err = optimise_keyframes(&problem(vec![(1, 0)]), &options).expect_err("invalid carry");
    assert!(err.to_string().contains("carry (1, 0)"), "{err}");
}

#[test]
fn unreachable_target_names_the_keyframe() {
    let m = pr2();
    let w = world(TABLE);
    let start = m.rest().to_vec();
    let reachable = Point3::new(1.25, -0.2, 0.80);
    let q1 = ik(&m, &w, reachable, None, &start);
    let problem = KeyframeProblem {
        model: &m,
        world: &w,
        start: start.clone(),
        keyframes: vec![
            KeyframeSpec {
                target: reachable,
                tolerance: 0.005,
                approach: None,
                geometry: empty_geometry(),
                initial: q1.clone(),
            },
            KeyframeSpec {
                target: Point3::new(0.5, 0.0, 3.0),
                tolerance: 0.005,
                approach: None,
                geometry: empty_geometry(),
                initial: q1,
            },
        ],
        carries: Vec::new(),
    };
    let t0 = Instant::now();
    let err = optimise_keyframes(&problem, &OptimOptions::default()).expect_err("3 m is too high");
    eprintln!("unreachable: {:?}: {err}", t0.elapsed());
    match &err {
        OptimFailure::Keyframe { keyframe, reason } => {
            assert_eq!(*keyframe, 1, "{err}");
            assert!(reason.contains("out of reach"), "{reason}");
        }
        other => panic!("unexpected {other:?}"),
    }
    assert!(
        err.to_string()
            .starts_with("keyframe 1: end effector stays"),
        "{err}"
    );
}

/// Base poses on both sides of the table, arm at rest.
fn round_the_table(m: &RobotModel) -> (Vec<f64>, Vec<f64>, Vec<Vec<f64>>) {
    let with_base = |x: f64, y: f64, yaw: f64| {
        let mut q = m.rest().to_vec();
        q[0] = x;
        q[1] = y;
        q[2] = yaw;
        q
    };
    let start = with_base(0.3, 0.0, 0.0);
    let goal = with_base(2.9, 0.0, std::f64::consts::PI);
    // Round the +y side of the table (y edge at 0.4; the base half width is 0.334).
    let waypoints = vec![
        with_base(0.5, 1.0, 0.6),
        with_base(1.5, 1.15, 1.5),
        with_base(2.5, 1.0, 2.5),
    ];
    (start, goal, waypoints)
}

#[test]
fn path_round_a_table_is_collision_free_and_smoother_than_its_waypoints() {
    let m = pr2();
    let w = world(TABLE);
    let (start, goal, waypoints) = round_the_table(&m);
    assert!(!collides(&m, &w, &start) && !collides(&m, &w, &goal));
    for q in &waypoints {
        assert!(!collides(&m, &w, q), "waypoint {q:?} collides");
    }
    let problem = PathProblem {
        model: &m,
        world: &w,
        start: start.clone(),
        keyframes: vec![goal.clone()],
        phases: vec![PathPhase {
            geometry: empty_geometry(),
            waypoints: waypoints.clone(),
            fixed: false,
        }],
    };
    let options = OptimOptions::default();
    let t0 = Instant::now();
    let traj = optimise_path(&problem, &options).unwrap_or_else(|e| panic!("path found: {e}"));
    let elapsed = t0.elapsed();
    check_shape(&m, &traj, &start, std::slice::from_ref(&goal));
    let states = dense_check(&m, &w, &traj.points, |_| None)
        .unwrap_or_else(|(i, why)| panic!("segment {i}: {why}"));
    // The optimiser's initial guess (waypoints resampled) and the raw waypoint polyline.
    let initial = initial_path(&problem, &options).expect("valid");
    let mut raw = vec![start.clone()];
    raw.extend(waypoints.iter().cloned());
    raw.push(goal.clone());
    let raw = Trajectory {
        joint_names: m.joint_names().to_vec(),
        points: raw,
        phase_starts: vec![0],
        ..Default::default()
    };
    let (c_opt, c_init, c_raw) = (
        path_cost(&m, &traj, &options),
        path_cost(&m, &initial, &options),
        path_cost(&m, &raw, &options),
    );
    eprintln!(
        "round the table: {elapsed:?}, {} points, {states} dense states checked, cost {c_opt:.3} \
         (initial {c_init:.3}, waypoint polyline {c_raw:.3}), base path {:.2} m (initial {:.2} m)",
        traj.points.len(),
        traj.base_path_length(),
        initial.base_path_length()
    );
    assert!(c_opt < c_init, "{c_opt} vs {c_init}");
    assert!(c_opt < c_raw, "{c_opt} vs {c_raw}");
}

#[test]
fn straight_line_through_the_table_fails_or_is_pushed_round() {
    let m = pr2();
    let w = world(TABLE);
    let (start, goal, _) = round_the_table(&m);
    let problem = PathProblem {
        model: &m,
        world: &w,
        start: start.clone(),
        keyframes: vec![goal.clone()],
        phases: vec![PathPhase {
            geometry: empty_geometry(),
            waypoints: Vec::new(),
            fixed: false,
        }],
    };
    let options = OptimOptions::default();
    // The baseline itself goes through the table.
    let initial = initial_path(&problem, &options).expect("valid");
    assert!(dense_check(&m, &w, &initial.points, |_| None).is_err());
    let t0 = Instant::now();
    let result = optimise_path(&problem, &options);
    let elapsed = t0.elapsed();
    match result {
        Err(e) => {
            eprintln!("straight line: {elapsed:?}: fails: {e}");
            match &e {
                OptimFailure::Phase { phase, reason, .. } => {
                    assert_eq!(*phase, 0);
                    assert!(reason.contains("collision between"), "{reason}");
                    assert!(e.to_string().starts_with("phase 0 step "), "{e}");
                }
                other => panic!("unexpected {other:?}"),
            }
        }
        Ok(traj) => {
            eprintln!(
                "straight line: {elapsed:?}: pushed round the table ({} points)",
                traj.points.len()
            );
            check_shape(&m, &traj, &start, &[goal]);
            dense_check(&m, &w, &traj.points, |_| None)
                .unwrap_or_else(|(i, why)| panic!("segment {i}: {why}"));
        }
    }
}

#[test]
fn path_through_an_endless_wall_fails_naming_the_collision() {
    let m = pr2();
    // A wall from y = -10 to 10 (the base limits): there is no way round it.
    let w = world(
        r#"
name = "wall"
[[box]]
name = "wall"
kind = "wall"
size = [0.1, 20.4, 2.5]
position = [1.5, 0.0, 1.25]
"#,
    );
    let (start, goal, _) = round_the_table(&m);
    let problem = PathProblem {
        model: &m,
        world: &w,
        start,
        keyframes: vec![goal],
        phases: vec![PathPhase {
            geometry: empty_geometry(),
            waypoints: Vec::new(),
            fixed: false,
        }],
    };
    let t0 = Instant::now();
    let err = optimise_path(&problem, &OptimOptions::default()).expect_err("no way through");
    eprintln!("endless wall: {:?}: {err}", t0.elapsed());
    match &err {
        OptimFailure::Phase {
            phase,
            step,
            reason,
        } => {
            assert_eq!(*phase, 0);
            assert!(*step > 0 && *step < 40, "{err}");
            assert!(reason.contains("and wall ("), "{reason}");
        }
        other => panic!("unexpected {other:?}"),
    }
}

fn check_shape(m: &RobotModel, traj: &Trajectory, start: &[f64], keyframes: &[Vec<f64>]) {
    assert_eq!(traj.joint_names, m.joint_names());
    assert_eq!(traj.phase_starts.len(), keyframes.len());
    assert_eq!(traj.phase_starts[0], 0);
    let close = |a: &[f64], b: &[f64]| m.distance(a, b) < 1e-9;
    assert!(close(&traj.points[0], start));
    for (k, kf) in keyframes.iter().enumerate() {
        let (_, end) = traj.phase_range(k).expect("phase");
        assert!(
            close(&traj.points[end], kf),
            "phase {k} ends at its keyframe"
        );
    }
    for q in &traj.points {
        assert!(within_limits(m, q), "{:?}", m.limit_violations(q));
    }
}

const LOW_WALL: &str = r#"
name = "low_wall"
[[box]]
name = "table"
kind = "table"
size = [0.6, 1.2, 0.1]
position = [0.95, 0.0, 0.6]
[[box]]
name = "low_wall"
kind = "wall"
size = [0.4, 0.02, 0.1]
position = [0.9, -0.15, 0.7]
"#;

#[test]
fn carried_object_clears_a_low_wall() {
    let m = pr2();
    let w = world(LOW_WALL);
    let start = m.rest().to_vec();
    let block = Shape::Box {
        half_extents: Vector3::new(0.025, 0.025, 0.05),
    };
    // The block stands on the table (top 0.65) on one side of the wall; it goes to the other.
    let pick = Point3::new(0.85, -0.35, 0.70);
    let place = Point3::new(0.85, 0.05, 0.70);
    let q_pick = ik(&m, &w, pick, Some(top_down()), &start);
    let q_place = ik(&m, &w, place, Some(top_down()), &q_pick);
    let options = OptimOptions::default();
    // Keyframes first (pick: nothing attached, the block left out of `placed`).
    let mut s = FkState::new(&m);
    let kf_problem = KeyframeProblem {
        model: &m,
        world: &w,
        start: start.clone(),
        keyframes: vec![
            KeyframeSpec {
                target: pick,
                tolerance: 0.005,
                approach: Some(top_down()),
                geometry: empty_geometry(),
                initial: q_pick,
            },
            KeyframeSpec {
                target: place,
                tolerance: 0.005,
                approach: Some(top_down()),
                geometry: empty_geometry(),
                initial: q_place,
            },
        ],
        carries: vec![(0, 1)],
    };
    let t0 = Instant::now();
    let kfs = optimise_keyframes(&kf_problem, &options).unwrap_or_else(|e| panic!("{e}"));
    let t_kf = t0.elapsed();
    // The grasp: the block's pose in the end-effector frame at the pick keyframe.
    s.update(&m, &kfs.configurations[0]);
    let ee_from_object = s.ee_pose(&m).inverse() * Isometry3::translation(pick.x, pick.y, pick.z);
    let carrying = PhaseGeometry {
        placed: Vec::new(),
        attached: Some(Attachment {
            object: "block".into(),
            shape: block.clone(),
            ee_from_object,
        }),
        touch: Vec::new(),
    };
    let problem = PathProblem {
        model: &m,
        world: &w,
        start: start.clone(),
        keyframes: kfs.configurations.clone(),
        phases: vec![
            PathPhase {
                geometry: empty_geometry(),
                waypoints: Vec::new(),
                fixed: false,
            },
            PathPhase {
                geometry: carrying,
                waypoints: Vec::new(),
                fixed: false,
            },
        ],
    };
    // The block (its box, as the verifier checks it) against the wall alone: the table is its
    // support at the ends.
    let mut wall_only = CollisionWorld::new();
    for b in w.bodies().iter().filter(|b| b.name == "low_wall") {
        wall_only
            .add(&b.name, b.shape.clone(), b.world_from_body)
            .expect("valid");
    }
    let block_shape = robots::FreeShape::new(&block).expect("valid");
    let mut fk = FkState::new(&m);
    let mut near = Vec::new();
    let mut object_clear = |q: &[f64]| -> Option<String> {
        fk.update(&m, q);
        let pose = fk.ee_pose(&m) * ee_from_object;
        wall_only.shape_proximities(&block_shape, &pose, 0.0, &mut near);
        near.first()
            .map(|p| format!("block {:.3} m into the wall", -p.distance))
    };
    // The straight carrying motion (the baseline) drags the block through the wall.
    let initial = initial_path(&problem, &options).expect("valid");
    let (a, b) = initial.phase_range(1).expect("phase 1");
    assert!(
        initial.points[a..=b]
            .iter()
            .any(|q| object_clear(q).is_some()),
        "the baseline should hit the wall"
    );
    let t1 = Instant::now();
    let traj = optimise_path(&problem, &options).unwrap_or_else(|e| panic!("{e}"));
    let t_path = t1.elapsed();
    check_shape(&m, &traj, &start, &kfs.configurations);
    let (a, b) = traj.phase_range(1).expect("phase 1");
    dense_check(&m, &w, &traj.points[..=a], |_| None)
        .unwrap_or_else(|(i, why)| panic!("phase 0 segment {i}: {why}"));
    let states = dense_check(&m, &w, &traj.points[a..=b], &mut object_clear)
        .unwrap_or_else(|(i, why)| panic!("phase 1 segment {i}: {why}"));
    let lift = traj.points[a..=b]
        .iter()
        .map(|q| {
            fk.update(&m, q);
            (fk.ee_pose(&m) * ee_from_object * Point3::origin()).z
        })
        .fold(f64::NEG_INFINITY, f64::max);
    eprintln!(
        "low wall: keyframes {t_kf:?} ({} QP solves), path {t_path:?}, {} points, {states} dense \
         states in the carrying phase, block lifted to z = {lift:.3}",
        kfs.iterations,
        traj.points.len()
    );
    // The wall's top is at 0.75 m and the block is 0.1 m tall.
    assert!(
        lift > 0.75 + 0.05,
        "the block must pass above the wall ({lift})"
    );
}

const SORTING: &str = r#"
name = "sorting"
[[box]]
name = "table_middle"
kind = "table"
size = [1.2, 1.6, 0.1]
position = [2.0, 0.0, 0.6]
[[box]]
name = "table_north"
kind = "table"
size = [1.6, 0.8, 0.1]
position = [0.0, 2.0, 0.6]
[[box]]
name = "table_south"
kind = "table"
size = [1.6, 0.8, 0.1]
position = [0.0, -2.0, 0.6]
[[tray]]
name = "tray_north"
on = "table_north"
size = [0.4, 0.3, 0.04]
position = [0.0, 1.8]
[[tray]]
name = "tray_south"
on = "table_south"
size = [0.4, 0.3, 0.04]
position = [0.0, -1.8]
"#;

/// A whole pick-and-place plan: three blocks from the middle table to trays on two side tables
/// (6 keyframes, 6 phases), keyframes from IK guesses, paths from straight lines.
#[test]
fn three_object_pick_and_place_plan() {
    let m = pr2();
    let w = world(SORTING);
    let start = m.rest().to_vec();
    let half = Vector3::new(0.025, 0.025, 0.05);
    let block = Shape::Box { half_extents: half };
    let blocks = [
        (
            "block_a",
            Point3::new(1.6, 0.3, 0.70),
            Point3::new(-0.1, 1.8, 0.74),
        ),
        (
            "block_b",
            Point3::new(1.6, -0.3, 0.70),
            Point3::new(-0.1, -1.8, 0.74),
        ),
        (
            "block_c",
            Point3::new(1.55, 0.0, 0.70),
            Point3::new(0.1, 1.8, 0.74),
        ),
    ];
    // Where each block rests before keyframe k (k = 2 i is its pick, 2 i + 1 its place).
    let resting = |k: usize| -> Vec<lgp::trajectory::PlacedBody> {
        blocks
            .iter()
            .enumerate()
            .filter(|(i, _)| k != 2 * i && k != 2 * i + 1)
            .map(|(i, (name, from, to))| lgp::trajectory::PlacedBody {
                name: (*name).into(),
                shape: block.clone(),
                world_from_body: if k > 2 * i + 1 {
                    Isometry3::translation(to.x, to.y, to.z)
                } else {
                    Isometry3::translation(from.x, from.y, from.z)
                },
            })
            .collect()
    };
    let options = OptimOptions::default();
    let mut seed = start.clone();
    let mut specs = Vec::new();
    let t_ik = Instant::now();
    for (k, target) in blocks.iter().flat_map(|(_, a, b)| [*a, *b]).enumerate() {
        let guess = ik(&m, &w, target, Some(top_down()), &seed);
        seed = guess.clone();
        specs.push(KeyframeSpec {
            target,
            tolerance: 0.005,
            approach: Some(top_down()),
            geometry: PhaseGeometry {
                placed: resting(k),
                attached: None,
                touch: Vec::new(),
            },
            initial: guess,
        });
    }
    let t_ik = t_ik.elapsed();
    let problem = KeyframeProblem {
        model: &m,
        world: &w,
        start: start.clone(),
        keyframes: specs,
        carries: (0..blocks.len()).map(|i| (2 * i, 2 * i + 1)).collect(),
    };
    let t0 = Instant::now();
    let kfs = optimise_keyframes(&problem, &options).unwrap_or_else(|e| panic!("{e}"));
    let t_kf = t0.elapsed();
    // Each block stands upright where it is let go of (picked upright, held rigidly).
    for i in 0..blocks.len() {
        let tilt = tilt_after_carry(
            &m,
            &kfs.configurations[2 * i],
            &kfs.configurations[2 * i + 1],
        );
        assert!(
            tilt <= lgp::optim::LEVEL_TOLERANCE + 1e-6,
            "block {i} placed {:.1} degrees off upright",
            tilt.to_degrees()
        );
    }
    // Phases: to pick i nothing is carried; to place i block i is, grasped as at its pick.
    let mut fk = FkState::new(&m);
    let mut phases = Vec::new();
    let mut grasps = Vec::new();
    for (i, (name, from, _)) in blocks.iter().enumerate() {
        phases.push(PathPhase {
            geometry: PhaseGeometry {
                placed: resting(2 * i),
                attached: None,
                touch: Vec::new(),
            },
            waypoints: Vec::new(),
            fixed: false,
        });
        fk.update(&m, &kfs.configurations[2 * i]);
        let ee_from_object =
            fk.ee_pose(&m).inverse() * Isometry3::translation(from.x, from.y, from.z);
        grasps.push(ee_from_object);
        phases.push(PathPhase {
            geometry: PhaseGeometry {
                placed: resting(2 * i + 1),
                attached: Some(Attachment {
                    object: (*name).into(),
                    shape: block.clone(),
                    ee_from_object,
                }),
                touch: Vec::new(),
            },
            waypoints: Vec::new(),
            fixed: false,
        });
    }
    let path_problem = PathProblem {
        model: &m,
        world: &w,
        start: start.clone(),
        keyframes: kfs.configurations.clone(),
        phases,
    };
    let t1 = Instant::now();
    let traj = optimise_path(&path_problem, &options).unwrap_or_else(|e| panic!("{e}"));
    let t_path = t1.elapsed();
    check_shape(&m, &traj, &start, &kfs.configurations);
    let mut states = 0;
    for k in 0..6 {
        let (a, b) = traj.phase_range(k).expect("phase");
        // The phase's world: static plus the resting blocks. A phase after a place starts with
        // the fingers round the block just released: that block is left out for the first
        // quarter of the phase (the optimiser's contact ramp), and included after it.
        let released = (k % 2 == 0 && k > 0).then(|| blocks[k / 2 - 1].0);
        let mut all = w.clone();
        let mut others = w.clone();
        for p in &path_problem.phases[k].geometry.placed {
            all.add(&p.name, p.shape.clone(), p.world_from_body)
                .expect("valid");
            if Some(p.name.as_str()) != released {
                others
                    .add(&p.name, p.shape.clone(), p.world_from_body)
                    .expect("valid");
            }
        }
        let quarter = a + (b - a).div_ceil(4);
        states += dense_check(&m, &others, &traj.points[a..=b], |_| None)
            .unwrap_or_else(|(i, why)| panic!("phase {k} segment {i}: {why}"));
        states += dense_check(&m, &all, &traj.points[quarter..=b], |_| None)
            .unwrap_or_else(|(i, why)| panic!("phase {k} segment {}: {why}", i + quarter - a));
    }
    eprintln!(
        "three objects: IK guesses {t_ik:?}, keyframes {t_kf:?} ({} QP solves), path {t_path:?} \
         ({} points, {states} dense states checked), total optimisation {:?}",
        kfs.iterations,
        traj.points.len(),
        t_kf + t_path
    );
}
