//! Tests of the independent verifier on hand-built PR2 plans with known
//! contacts: each is rejected with the message that names what touched, and the clean plan
//! they are made from passes.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};

use lgp::actions::{PlanAction, Step};
use lgp::task::Task;
use lgp::trajectory::Trajectory;
use lgp::verify::{IssueKind, VerifyOptions, VerifyReport, verify_plan};
use nalgebra::{Point3, Vector3};
use robots::collision::{first_collision, proximities};
use robots::geometry::to_pose;
use robots::ik::AxisAlignment;
use robots::{CollisionWorld, FkState, IkOptions, IkSolver, RobotModel};

/// The repository root.
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A task from a scene body (boxes, trays, objects) with the PR2, the pick-and-place domain
/// and `goal`, written to a temporary scenario file.
struct Fixture {
    _dir: tempfile::TempDir,
    task: Task,
}

fn fixture(scene: &str, goal: &str, extra_task: &str) -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let root = root().canonicalize().unwrap();
    let text = format!(
        r#"robot = "{}"
name = "verifier_test"
{scene}
[task]
domain = "{}"
goal = ["{goal}"]
grasp_axis = [1.0, 0.0, 0.0]
{extra_task}

[graph]
bounds_min = [-1.0, -1.5, 0.6]
bounds_max = [2.0, 1.5, 1.2]
n_nodes = 50
seed = 1
"#,
        root.join("robots/pr2").display(),
        root.join("scenarios/domains/pick_place.pddl").display(),
    );
    let path = dir.path().join("scenario.toml");
    std::fs::write(&path, text).unwrap();
    let task = Task::load(&path, 1).unwrap_or_else(|e| panic!("{e}"));
    Fixture { _dir: dir, task }
}

/// A table (top at z = 0.7, x 0.8..1.4), a tray at its +y end, a block and `more`.
fn table_scene(block_size: [f64; 3], more: &str) -> String {
    format!(
        r#"
[[box]]
name = "table"
kind = "table"
size = [0.6, 1.4, 0.1]
position = [1.1, 0.0, 0.65]

[[tray]]
name = "tray"
on = "table"
size = [0.3, 0.4, 0.03]
position = [1.0, 0.45]

[[object]]
name = "block"
on = "table"
size = [{}, {}, {}]
position = [1.0, 0.0]
{more}
"#,
        block_size[0], block_size[1], block_size[2]
    )
}

fn actions(list: &[(&str, &[&str])]) -> Vec<PlanAction> {
    list.iter()
        .map(|(n, a)| PlanAction {
            name: n.to_string(),
            args: a.iter().map(|s| s.to_string()).collect(),
        })
        .collect()
}

/// Top-down IK to `target` seeded by `seed`, in the static world.
fn ik(task: &Task, target: Point3<f64>, seed: &[f64]) -> Vec<f64> {
    let model = task.workspace.model();
    let mut solver = IkSolver::new(model, task.workspace.world());
    let opts = IkOptions {
        seed_configuration: Some(seed.to_vec()),
        alignment: Some(AxisAlignment {
            ee_axis: Vector3::x_axis(),
            world_axis: -Vector3::z_axis(),
            tolerance: 0.05,
        }),
        attempts: 32,
        ..IkOptions::default()
    };
    solver
        .solve(&target, &opts, 7)
        .unwrap_or_else(|e| panic!("IK to {target:?}: {e}"))
        .q
}

/// `points` with `phase_starts`, made executable as the planner makes its paths (continuous,
/// timed, with gripper events).
fn timed(
    task: &Task,
    plan: &[PlanAction],
    points: Vec<Vec<f64>>,
    phase_starts: Vec<usize>,
) -> Trajectory {
    let model = task.workspace.model();
    let raw = Trajectory {
        joint_names: model.joint_names().to_vec(),
        points,
        phase_starts,
        ..Default::default()
    };
    let steps: Vec<Step<'_>> = plan
        .iter()
        .map(|a| Step::new(&a.name, &a.args).unwrap())
        .collect();
    lgp::timing::executable(model, &raw, &steps, None).unwrap()
}

/// A deterministic stream of numbers in [0, 1) (a linear congruential generator), for seeded
/// searches of postures.
fn uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed;
    move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Up to 20 000 postures from `from` with the arm's joints (from index `first`) drawn within
/// their limits, seeded.
fn arm_postures(model: &RobotModel, from: &[f64], first: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut next = uniform(seed);
    (0..20_000)
        .map(|_| {
            let mut q = from.to_vec();
            for (j, l) in model.limits().iter().enumerate().skip(first) {
                q[j] = l.lower + next() * (l.upper - l.lower);
            }
            q
        })
        .collect()
}

fn describe(report: &VerifyReport) -> String {
    report
        .issues
        .iter()
        .map(|i| i.to_string())
        .chain(report.goal_reason.clone())
        .collect::<Vec<_>>()
        .join("\n")
}

fn has(report: &VerifyReport, kind: IssueKind, words: &[&str]) -> bool {
    report
        .issues_of(kind)
        .any(|i| words.iter().all(|w| i.message.contains(w)))
}

/// The keyframes of a clean pick of `block` at (1.0, 0.0) and a place on the tray, with
/// hovers 0.15 m over each.
struct Clean {
    q0: Vec<f64>,
    hover: Vec<f64>,
    grasp: Vec<f64>,
    lift: Vec<f64>,
    over_tray: Vec<f64>,
    place: Vec<f64>,
}

fn clean(task: &Task, block_half_z: f64, place_at: Point3<f64>) -> Clean {
    let q0 = lgp::plan::start_configuration(task);
    let block = Point3::new(1.0, 0.0, 0.7 + 0.002 + block_half_z);
    let up = Vector3::new(0.0, 0.0, 0.15);
    let hover = ik(task, block + up, &q0);
    let grasp = ik(task, block, &hover);
    let lift = ik(task, block + up, &grasp);
    let over_tray = ik(task, place_at + up, &lift);
    let place = ik(task, place_at, &over_tray);
    Clean {
        q0,
        hover,
        grasp,
        lift,
        over_tray,
        place,
    }
}

/// The clean plan's place point: over the tray's centre, the block's bottom 3 cm over it.
fn tray_point(block_half_z: f64) -> Point3<f64> {
    Point3::new(1.0, 0.45, 0.73 + 0.03 + block_half_z)
}

fn pick_place() -> Vec<PlanAction> {
    actions(&[("pick", &["block", "table"]), ("place", &["block", "tray"])])
}

fn clean_trajectory(task: &Task, c: &Clean, plan: &[PlanAction]) -> Trajectory {
    timed(
        task,
        plan,
        vec![
            c.q0.clone(),
            c.hover.clone(),
            c.grasp.clone(),
            c.lift.clone(),
            c.over_tray.clone(),
            c.place.clone(),
        ],
        vec![0, 2],
    )
}

#[test]
fn a_clean_pick_and_place_verifies_and_its_goal_holds() {
    let f = fixture(&table_scene([0.05, 0.05, 0.1], ""), "(on block tray)", "");
    let c = clean(&f.task, 0.05, tray_point(0.05));
    let plan = pick_place();
    let t = clean_trajectory(&f.task, &c, &plan);
    let r = verify_plan(&f.task, &plan, &t, &VerifyOptions::default());
    assert!(r.ok, "{}", describe(&r));
    assert!(r.goal_holds, "{}", describe(&r));
    assert!(r.checked_states > 100, "{}", r.checked_states);
    // Where the block ended: on the tray, level, resting 2 mm over it (as objects rest).
    let b = &r.final_objects[0];
    assert_eq!(b.support.as_deref(), Some("tray"));
    assert!(
        (b.position[2] - (0.73 + 0.05 + 0.002)).abs() < 1e-6,
        "{:?}",
        b
    );
    assert!((b.position[0] - 1.0).abs() < 0.005 && (b.position[1] - 0.45).abs() < 0.005);
}

#[test]
fn an_arm_through_the_block_to_pick_is_a_collision() {
    // The block floats where the upper arm is when the robot stands at the start: the arm
    // starts inside it, far from the grasp.
    let probe = fixture(&table_scene([0.05, 0.05, 0.1], ""), "(on block tray)", "");
    let model = probe.task.workspace.model();
    let q0 = lgp::plan::start_configuration(&probe.task);
    let mut s = FkState::new(model);
    s.update(model, &q0);
    let upper = model.link_index("r_upper_arm_link").unwrap();
    let g = model.link_shapes().find(|g| g.link == upper).unwrap();
    let centre = s.frame(g.frame) * g.frame_from_geometry * Point3::origin();
    let scene = format!(
        r#"
[[box]]
name = "table"
kind = "table"
size = [0.6, 1.4, 0.1]
position = [1.1, 0.0, 0.65]

[[tray]]
name = "tray"
on = "table"
size = [0.3, 0.4, 0.03]
position = [1.0, 0.45]

[[object]]
name = "block"
size = [0.05, 0.05, 0.1]
position = [{}, {}, {}]
"#,
        centre.x, centre.y, centre.z
    );
    let f = fixture(&scene, "(on block tray)", "");
    let grasp = ik(&f.task, centre, &q0);
    let plan = pick_place();
    let t = timed(
        &f.task,
        &plan,
        vec![q0.clone(), grasp.clone(), q0],
        vec![0, 1],
    );
    let r = verify_plan(&f.task, &plan, &t, &VerifyOptions::default());
    assert!(!r.ok);
    let hit = r
        .issues_of(IssueKind::Collision)
        .find(|i| i.message.contains("r_upper_arm_link") && i.message.contains("block"))
        .unwrap_or_else(|| panic!("{}", describe(&r)));
    assert_eq!(hit.phase, 0);
    assert_eq!(hit.point_index, 0, "from the start: {hit}");
    assert!(hit.depth > 0.01, "{hit}");
    assert!(hit.message.contains("mm deep"), "{hit}");
}

#[test]
fn the_hand_may_touch_what_it_grasps_only_in_the_final_approach() {
    // A block wider than the open hand (0.12 m against 0.085): the fingers slide along its
    // sides for the last 6 cm of the straight descent (its top 5 cm over its centre, the
    // fingertips 1 cm past the hand's point).
    let scene = table_scene([0.12, 0.12, 0.1], "");
    let plan = pick_place();
    let strict = fixture(&scene, "(on block tray)", "");
    let c = clean(&strict.task, 0.05, tray_point(0.05));
    let t = clean_trajectory(&strict.task, &c, &plan);
    let r = verify_plan(&strict.task, &plan, &t, &VerifyOptions::default());
    assert!(
        has(&r, IssueKind::Collision, &["finger", "block"]),
        "{}",
        describe(&r)
    );
    // Only the fingers, and only near the grasp: nothing else touches the block.
    for i in r.issues_of(IssueKind::Collision) {
        assert!(i.message.contains("finger"), "{i}");
        assert_eq!(i.phase, 0, "{i}");
    }
    // With a window of 8 cm of travel (the scenario's touch_travel), the same plan passes.
    let wide = fixture(&scene, "(on block tray)", "touch_travel = 0.08");
    let r = verify_plan(&wide.task, &plan, &t, &VerifyOptions::default());
    assert!(r.ok, "{}", describe(&r));
}

#[test]
fn a_carried_block_through_the_torso_names_the_link() {
    let f = fixture(&table_scene([0.05, 0.05, 0.1], ""), "(on block tray)", "");
    let model = f.task.workspace.model();
    let c = clean(&f.task, 0.05, tray_point(0.05));
    // Search (seeded) for an arm posture from the lift that brings the hand's point into the
    // torso's box: the carried block goes with it.
    let torso = model.link_index("torso_lift_link").unwrap();
    let g = model.link_shapes().find(|g| g.link == torso).unwrap();
    let (parry, local) = g.shape.to_parry().unwrap();
    let mut s = FkState::new(model);
    let into_torso = arm_postures(model, &c.lift, 4, 1)
        .into_iter()
        .find(|q| {
            s.update(model, q);
            let hand = s.ee_position(model);
            let pose = to_pose(&(s.frame(g.frame) * g.frame_from_geometry * local));
            parry.contains_point(
                &pose,
                parry3d_f64::math::Vector::new(hand.x, hand.y, hand.z),
            )
        })
        .expect("an arm posture with the hand in the torso");
    let plan = pick_place();
    let t = timed(
        &f.task,
        &plan,
        vec![
            c.q0.clone(),
            c.hover.clone(),
            c.grasp.clone(),
            c.lift.clone(),
            into_torso,
            c.place.clone(),
        ],
        vec![0, 2],
    );
    let r = verify_plan(&f.task, &plan, &t, &VerifyOptions::default());
    assert!(
        has(
            &r,
            IssueKind::Collision,
            &["carried block", "torso_lift_link"]
        ),
        "{}",
        describe(&r)
    );
}

#[test]
fn a_block_let_go_of_past_the_trays_edge_does_not_reach_the_goal() {
    // The tray spans x 0.85..1.15. Let go of with its centre 3 cm past the +x edge, the 5 cm
    // block (turned as the hand holds it) still lands on the tray's rim and tips off it.
    let f = fixture(&table_scene([0.05, 0.05, 0.1], ""), "(on block tray)", "");
    let plan = pick_place();
    let edge = Point3::new(1.18, 0.45, 0.73 + 0.03 + 0.05);
    let c = clean(&f.task, 0.05, edge);
    let t = clean_trajectory(&f.task, &c, &plan);
    let r = verify_plan(&f.task, &plan, &t, &VerifyOptions::default());
    assert!(
        has(&r, IssueKind::Settle, &["tip off 'tray'", "past the edge"]),
        "{}",
        describe(&r)
    );
    assert!(!r.goal_holds);
    // 6 cm past the edge it misses the tray (its half diagonal is 3.5 cm) and lands on the
    // table: the motion is fine, the goal does not hold.
    let off = Point3::new(1.21, 0.45, 0.73 + 0.03 + 0.05);
    let c = clean(&f.task, 0.05, off);
    let t = clean_trajectory(&f.task, &c, &plan);
    let r = verify_plan(&f.task, &plan, &t, &VerifyOptions::default());
    assert!(r.ok, "the motion itself is fine: {}", describe(&r));
    assert!(!r.goal_holds);
    let why = r.goal_reason.clone().unwrap();
    assert!(
        why.contains("(on block tray)") && why.contains("rests on 'table'"),
        "{why}"
    );
    assert_eq!(r.final_objects[0].support.as_deref(), Some("table"));
}

#[test]
fn a_block_let_go_of_tilted_is_refused() {
    let f = fixture(&table_scene([0.05, 0.05, 0.1], ""), "(on block tray)", "");
    let model = f.task.workspace.model();
    let plan = pick_place();
    let mut c = clean(&f.task, 0.05, tray_point(0.05));
    let wrist = model
        .joint_names()
        .iter()
        .position(|n| n == "r_wrist_flex_joint")
        .unwrap();
    c.place[wrist] += 0.5;
    let t = clean_trajectory(&f.task, &c, &plan);
    let r = verify_plan(&f.task, &plan, &t, &VerifyOptions::default());
    assert!(
        has(&r, IssueKind::Settle, &["degrees from upright"]),
        "{}",
        describe(&r)
    );
}

#[test]
fn a_yaw_that_wraps_between_points_is_a_continuity_issue() {
    let f = fixture(&table_scene([0.05, 0.05, 0.1], ""), "(on block tray)", "");
    let plan = pick_place();
    let c = clean(&f.task, 0.05, tray_point(0.05));
    let mut t = clean_trajectory(&f.task, &c, &plan);
    let cut = t.points.len() / 2;
    for p in &mut t.points[cut..] {
        p[2] += 2.0 * std::f64::consts::PI;
    }
    let r = verify_plan(&f.task, &plan, &t, &VerifyOptions::default());
    let issue = r
        .issues_of(IssueKind::Continuity)
        .next()
        .unwrap_or_else(|| panic!("{}", describe(&r)));
    assert!(issue.message.contains("the yaw wraps"), "{issue}");
    assert_eq!(issue.point_index, cut - 1);
}

#[test]
fn timing_over_the_limits_or_missing_is_refused() {
    let f = fixture(&table_scene([0.05, 0.05, 0.1], ""), "(on block tray)", "");
    let plan = pick_place();
    let c = clean(&f.task, 0.05, tray_point(0.05));
    let t = clean_trajectory(&f.task, &c, &plan);
    let mut fast = t.clone();
    for x in &mut fast.time_from_start {
        *x *= 0.5;
    }
    let r = verify_plan(&f.task, &plan, &fast, &VerifyOptions::default());
    assert!(
        has(&r, IssueKind::Timing, &["moves at", "over its limit"]),
        "{}",
        describe(&r)
    );
    assert!(
        has(&r, IssueKind::Timing, &["accelerates at", "over its limit"]),
        "{}",
        describe(&r)
    );
    let mut untimed = t.clone();
    untimed.time_from_start.clear();
    let r = verify_plan(&f.task, &plan, &untimed, &VerifyOptions::default());
    assert!(
        has(&r, IssueKind::Timing, &["times for"]),
        "{}",
        describe(&r)
    );
    let mut late = t.clone();
    late.events[0].point += 1;
    let r = verify_plan(&f.task, &plan, &late, &VerifyOptions::default());
    assert!(
        has(&r, IssueKind::Malformed, &["gripper event 0"]),
        "{}",
        describe(&r)
    );
}

#[test]
fn a_grasp_away_from_the_block_is_a_switch_issue() {
    let f = fixture(&table_scene([0.05, 0.05, 0.1], ""), "(on block tray)", "");
    let plan = pick_place();
    let c = clean(&f.task, 0.05, tray_point(0.05));
    // The hand closes at the hover, 0.15 m over the block.
    let t = timed(
        &f.task,
        &plan,
        vec![
            c.q0.clone(),
            c.hover.clone(),
            c.over_tray.clone(),
            c.place.clone(),
        ],
        vec![0, 1],
    );
    let r = verify_plan(&f.task, &plan, &t, &VerifyOptions::default());
    assert!(
        has(
            &r,
            IssueKind::Switch,
            &["action 0 (pick block table)", "0.15"]
        ),
        "{}",
        describe(&r)
    );
    // The release then finds an empty hand.
    assert!(
        has(&r, IssueKind::Switch, &["does not hold 'block'"]),
        "{}",
        describe(&r)
    );
}

#[test]
fn a_self_collision_is_found() {
    let f = fixture(&table_scene([0.05, 0.05, 0.1], ""), "(on block tray)", "");
    let model = f.task.workspace.model();
    let c = clean(&f.task, 0.05, tray_point(0.05));
    // A seeded search of arm postures that the robot model (the planner's own checker) calls
    // a self-collision; the verifier must find it too.
    let empty = CollisionWorld::new();
    let mut s = FkState::new(model);
    let folded = arm_postures(model, &c.q0, 4, 7)
        .into_iter()
        .find(|q| {
            s.update(model, q);
            first_collision(model, &mut s, &empty).is_some_and(|p| p.self_collision)
        })
        .expect("a self-colliding posture");
    let plan = pick_place();
    let t = timed(
        &f.task,
        &plan,
        vec![
            c.q0.clone(),
            folded,
            c.hover.clone(),
            c.grasp.clone(),
            c.place.clone(),
        ],
        vec![0, 3],
    );
    let r = verify_plan(&f.task, &plan, &t, &VerifyOptions::default());
    assert!(
        has(&r, IssueKind::Collision, &["self-collision between"]),
        "{}",
        describe(&r)
    );
}

/// Random short motions through a cluttered corner of the table, compared with a brute-force
/// check by the robot model's own collision code at a tenth of the verifier's spacing: a state
/// the brute force finds more than 6 mm deep in collision lies within one verifier step (5 mm
/// of motion) of a state the verifier checks, so the verifier must report it; a collision the
/// verifier reports more than 1 mm deep must be one the brute force sees.
#[test]
fn the_verifier_agrees_with_a_brute_force_dense_check() {
    let f = fixture(
        &table_scene(
            [0.05, 0.05, 0.1],
            r#"
[[box]]
name = "post"
kind = "obstacle"
size = [0.08, 0.08, 0.5]
position = [0.9, -0.35, 0.95]
"#,
        ),
        "(on block tray)",
        "",
    );
    let task = &f.task;
    let model = task.workspace.model();
    // The brute force's world: the static bodies and the block where it rests.
    let mut world = CollisionWorld::from_scene(&task.scene);
    let block = &task.scene.objects[0];
    world
        .add(&block.name, block.shape(), block.world_from_object)
        .unwrap();
    let hand: Vec<usize> = model.hand_links().to_vec();
    let mut s = FkState::new(model);
    let mut prox = Vec::new();
    let mut deepest = |q: &[f64]| -> f64 {
        s.update(model, q);
        proximities(model, &mut s, &world, 0.0, &mut prox);
        prox.iter()
            .filter(|p| matches!(p.other, robots::ProximityOther::World(_)))
            .filter(|p| !hand.contains(&p.link))
            .map(|p| -p.distance)
            .fold(0.0, f64::max)
    };
    let base = lgp::plan::start_configuration(task);
    let mut next = uniform(11);
    // One action whose target is far away, so that no contact is allowed (its switch fails,
    // which is not what is compared).
    let plan = actions(&[("pick", &["block", "table"])]);
    let mut flagged = 0;
    let mut clean = 0;
    for _ in 0..30 {
        let mut a = base.clone();
        let mut b = base.clone();
        for q in [&mut a, &mut b] {
            q[0] = 0.1 + 0.3 * next();
            q[1] = -0.4 + 0.5 * next();
            q[2] = -0.4 + 0.8 * next();
            for (j, l) in model.limits().iter().enumerate().skip(3) {
                q[j] = l.lower + next() * (l.upper - l.lower);
            }
        }
        let t = timed(task, &plan, vec![a, b], vec![0]);
        let r = verify_plan(task, &plan, &t, &VerifyOptions::default());
        // Brute force along the same points, 10 times finer than the verifier.
        let mut worst: f64 = 0.0;
        for w in t.points.windows(2) {
            let steps = 400;
            for i in 0..=steps {
                let f = i as f64 / steps as f64;
                let q: Vec<f64> = w[0]
                    .iter()
                    .zip(&w[1])
                    .map(|(x, y)| x + f * (y - x))
                    .collect();
                worst = worst.max(deepest(&q));
            }
        }
        let reported = r
            .issues_of(IssueKind::Collision)
            .filter(|i| !i.message.contains("self-collision"))
            .map(|i| i.depth)
            .fold(0.0, f64::max);
        if worst > 0.006 {
            assert!(
                reported > 0.0,
                "brute force {worst} m deep, verifier silent"
            );
        }
        if reported > 0.001 {
            assert!(worst > 0.0, "verifier {reported} m deep, brute force free");
        }
        if reported > 0.0 {
            flagged += 1;
        } else {
            clean += 1;
        }
    }
    // Both kinds of motion were compared.
    assert!(flagged > 3 && clean > 3, "{flagged} flagged, {clean} clean");
}

#[test]
fn malformed_plans_give_issues_not_panics() {
    let f = fixture(&table_scene([0.05, 0.05, 0.1], ""), "(on block tray)", "");
    let plan = pick_place();
    let c = clean(&f.task, 0.05, tray_point(0.05));
    let good = clean_trajectory(&f.task, &c, &plan);
    let options = VerifyOptions::default();
    let mut cases: Vec<(Trajectory, Vec<PlanAction>, &str)> = Vec::new();
    let mut t = good.clone();
    t.joint_names[3] = "elbow".into();
    cases.push((t, plan.clone(), "differ from the robot's"));
    let mut t = good.clone();
    t.points[3][4] = f64::NAN;
    cases.push((t, plan.clone(), "point 3"));
    cases.push((good.clone(), plan[..1].to_vec(), "2 phases for 1 actions"));
    let mut t = good.clone();
    t.phase_starts = vec![0, 100_000];
    cases.push((t, plan.clone(), "past the last point"));
    cases.push((
        good.clone(),
        actions(&[("pick", &["block", "table"]), ("stack", &["block", "tray"])]),
        "'stack'",
    ));
    let mut t = good.clone();
    t.points.clear();
    cases.push((t, plan.clone(), "no points"));
    for (t, plan, words) in &cases {
        let r = verify_plan(&f.task, plan, t, &options);
        assert!(!r.ok && !r.goal_holds);
        assert!(
            has(&r, IssueKind::Malformed, &[words]),
            "{words}: {}",
            describe(&r)
        );
    }
    let bad = VerifyOptions {
        max_step_m: 0.0,
        ..options
    };
    let r = verify_plan(&f.task, &plan, &good, &bad);
    assert!(
        has(&r, IssueKind::Malformed, &["max_step_m"]),
        "{}",
        describe(&r)
    );
}

#[test]
fn a_real_plan_the_planner_verified_still_passes_here() {
    // The planner's own output for the paper's scenario, checked again through the public
    // entry point: what plan.json says was verified is what this verifier accepts.
    let task = Task::load(&root().join("scenarios/pick_place.toml"), 2).unwrap();
    let p = lgp::plan::plan(
        &task,
        None,
        &lgp::plan::PlanOptions {
            mode: lgp::search::Mode::Baseline,
            ..Default::default()
        },
    );
    assert!(p.success, "{:?}", p.failure);
    let t = p.trajectory.as_ref().unwrap();
    let r = verify_plan(&task, &p.actions, t, &VerifyOptions::default());
    assert!(r.ok && r.goal_holds, "{}", describe(&r));
    assert_eq!(r.final_objects, p.final_objects);
}
