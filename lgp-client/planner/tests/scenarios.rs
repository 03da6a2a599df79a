//! Every shipped scenario plans and verifies in `rlgp` mode (seed 1 of each in both modes, more
//! seeds for the paper's scenarios; in-process graph), the verifier called again on each plan
//! agrees, and on sorting instances whose blocks are out of reach from the near side the plan
//! drives round the middle table.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::sync::Arc;

use lgp::oracle::{InProcess, ReachOracle};
use lgp::plan::{Plan, PlanOptions, plan};
use lgp::task::Task;
use reach_core::Engine;
use reach_core::store::MemoryStore;

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../scenarios/{name}.toml"))
}

/// A freshly built in-process graph of `task`'s workspace (in memory).
fn fresh_graph(task: &Task) -> InProcess {
    let engine = Engine::open(Arc::clone(&task.workspace), Arc::new(MemoryStore::new())).unwrap();
    engine.build(&mut |_| {}).unwrap();
    InProcess::new(Arc::new(engine))
}

/// Plans seeds `seeds` of `name` with one in-process graph (built once, shared by the seeds as
/// a server's would be).
fn plan_seeds(name: &str, seeds: &[u64]) -> Vec<(Task, Plan)> {
    let first = Task::load(&scenario(name), seeds[0]).unwrap();
    let oracle = fresh_graph(&first);
    seeds
        .iter()
        .map(|&seed| {
            let task = Task::load(&scenario(name), seed).unwrap();
            let p = plan(
                &task,
                Some(&oracle as &dyn ReachOracle),
                &PlanOptions::default(),
            );
            (task, p)
        })
        .collect()
}

fn assert_verified(name: &str, plans: &[(Task, Plan)]) {
    for (task, p) in plans {
        assert!(
            p.success,
            "{name} seed {}: {:?}",
            task.seed,
            p.failure.as_ref().map(|f| (&f.level, &f.reason))
        );
        let report = p.report.as_ref().unwrap();
        assert!(report.ok && report.checked_states > 100, "{report:?}");
        let goal = task.problem.goal.positive.len();
        assert!(p.actions.len() >= 2 * goal, "{:?}", p.actions);
        assert!(p.metrics.heuristic_queries > 0, "rlgp asks the graph");
    }
}

/// Every scenario in `scenarios/`, each with a test of its own below (so they run side by side).
const SHIPPED: [&str; 13] = [
    "drawer_two",
    "on_tray",
    "pddlstream_blocked",
    "pddlstream_packed",
    "pick_place",
    "room",
    "room_walls",
    "sorting",
    "sorting_6",
    "sorting_hsr",
    "table_clearing",
    "table_clearing_two",
    "tables_with_walls",
];

#[test]
fn the_list_of_shipped_scenarios_is_the_scenarios_folder() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    let mut found: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let path = e.unwrap().path();
            (path.extension()? == "toml")
                .then(|| path.file_stem().unwrap().to_string_lossy().into_owned())
        })
        .collect();
    found.sort();
    assert_eq!(
        found, SHIPPED,
        "a scenario was added or removed: update SHIPPED and its test"
    );
}

/// Seed 1 of `name` in both modes. rlgp must give a verified plan; baseline a verified plan or
/// a typed failure without one (it fails room and room_walls, whose walls straight-line
/// distances do not see). Every plan said verified is verified again from the task, the
/// actions and the trajectory alone, and must pass.
fn both_modes_of_seed_one(name: &str) {
    use lgp::plan::PlanStatus;
    use lgp::search::Mode;
    use lgp::verify::verify_plan;

    assert!(SHIPPED.contains(&name), "{name} is not in SHIPPED");
    let rlgp = plan_seeds(name, &[1]);
    assert_verified(name, &rlgp);
    let task = Task::load(&scenario(name), 1).unwrap();
    let options = PlanOptions {
        mode: Mode::Baseline,
        ..PlanOptions::default()
    };
    let baseline = plan(&task, None, &options);
    if !baseline.success {
        assert!(
            matches!(
                baseline.status,
                PlanStatus::BudgetExhausted | PlanStatus::Infeasible
            ),
            "{name} baseline: {:?}",
            baseline.status
        );
        let failure = baseline.failure.as_ref().unwrap();
        assert!(
            !failure.reason.is_empty(),
            "{name} baseline: a failure says why"
        );
    }
    let planned = rlgp.iter().map(|(t, p)| (t, p)).chain([(&task, &baseline)]);
    for (task, p) in planned {
        if !p.success {
            continue;
        }
        let again = verify_plan(
            task,
            &p.actions,
            p.trajectory.as_ref().unwrap(),
            &PlanOptions::default().verify,
        );
        assert!(
            again.ok && again.goal_holds,
            "{name} {:?}: verified again: {:?}",
            p.mode,
            again.issues.first()
        );
    }
}

macro_rules! seed_one_in_both_modes {
    ($($test:ident: $name:literal,)*) => {$(
        #[test]
        fn $test() {
            both_modes_of_seed_one($name);
        }
    )*};
}

seed_one_in_both_modes! {
    drawer_two_seed_one_in_both_modes: "drawer_two",
    on_tray_seed_one_in_both_modes: "on_tray",
    pddlstream_blocked_seed_one_in_both_modes: "pddlstream_blocked",
    pddlstream_packed_seed_one_in_both_modes: "pddlstream_packed",
    pick_place_seed_one_in_both_modes: "pick_place",
    room_seed_one_in_both_modes: "room",
    room_walls_seed_one_in_both_modes: "room_walls",
    sorting_seed_one_in_both_modes: "sorting",
    sorting_6_seed_one_in_both_modes: "sorting_6",
    sorting_hsr_seed_one_in_both_modes: "sorting_hsr",
    table_clearing_seed_one_in_both_modes: "table_clearing",
    table_clearing_two_seed_one_in_both_modes: "table_clearing_two",
    tables_with_walls_seed_one_in_both_modes: "tables_with_walls",
}

#[test]
fn pick_place_verifies_for_five_seeds() {
    assert_verified("pick_place", &plan_seeds("pick_place", &[1, 2, 3, 4, 5]));
}

#[test]
fn table_clearing_verifies_for_five_seeds() {
    let plans = plan_seeds("table_clearing", &[1, 2, 3, 4, 5]);
    assert_verified("table_clearing", &plans);
    for (task, p) in &plans {
        let names: Vec<&str> = p.actions.iter().map(|a| a.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "take_knob",
                "open_drawer",
                "pick",
                "drop",
                "take_knob",
                "close_drawer"
            ],
            "seed {}: the paper's sequence",
            task.seed
        );
        // The drawer phases are guided along the rail: the hand moves by the drawer's travel.
        let traj = p.trajectory.as_ref().unwrap();
        let (a, b) = traj.phase_range(1).unwrap();
        let model = task.workspace.model();
        let mut state = robots::FkState::new(model);
        state.update(model, &traj.points[a]);
        let start = state.ee_position(model);
        state.update(model, &traj.points[b]);
        let pulled = state.ee_position(model) - start;
        assert!(
            (pulled.x + 0.25).abs() < 0.01 && pulled.y.abs() < 0.01 && pulled.z.abs() < 0.01,
            "seed {}: the hand moved {pulled:?} while opening",
            task.seed
        );
    }
}

#[test]
fn sorting_hsr_verifies_for_five_seeds() {
    assert_verified("sorting_hsr", &plan_seeds("sorting_hsr", &[1, 2, 3, 4, 5]));
}

#[test]
fn sorting_verifies_for_five_seeds_and_drives_round_when_it_must() {
    let plans = plan_seeds("sorting", &[1, 2, 3, 4, 5]);
    assert_verified("sorting", &plans);
    // The middle table spans x 1.4 .. 2.6. A block more than 0.8 m past its near edge cannot be
    // reached from the near side (the PR2 reaches about 1 m from its base centre, which stays
    // 0.33 m back from the edge), so the base must pass the table's far half.
    let mut far_seeds = 0;
    for (task, p) in &plans {
        let far = task
            .scene
            .objects
            .iter()
            .any(|o| o.world_from_object.translation.vector.x > 2.2);
        if !far {
            continue;
        }
        far_seeds += 1;
        let traj = p.trajectory.as_ref().unwrap();
        let max_x = traj.points.iter().map(|q| q[0]).fold(f64::MIN, f64::max);
        assert!(
            max_x > 2.0,
            "seed {}: a far block, but the base never passed x = 2.0 (max {max_x:.2})",
            task.seed
        );
    }
    assert!(
        far_seeds >= 2,
        "only {far_seeds} of the seeds need the drive round"
    );
}

/// Sorting seed 16: the first IK guess for a block stands where the straight line there runs
/// through the table, so its phase stays in collision. One fresh stance, tried before the graph
/// is asked, verifies (about 5.5 m of base path), so no detour is solved.
#[test]
fn a_fresh_stance_is_tried_before_the_graphs_detour() {
    let plans = plan_seeds("sorting", &[16]);
    assert_verified("sorting", &plans);
    let p = &plans[0].1;
    assert!(p.metrics.restarts > 0, "no fresh stance was tried");
    assert_eq!(
        p.metrics.waypoint_queries, 0,
        "the graph was asked for a detour the fresh stance made unneeded"
    );
    assert!(
        p.metrics.path_length_m < 7.0,
        "base path {:.2} m: the detour was kept",
        p.metrics.path_length_m
    );
}

/// on_tray seed 10 (its own graph): the first action order verifies only by driving a graph
/// detour (its path cost about 960). The plan then tries the next order as the baseline would,
/// from straight lines; it verifies and costs far less (about 180), so it is the plan.
#[test]
fn after_a_detour_the_next_order_is_tried_from_straight_lines() {
    use lgp::plan::{realise, stance_travel, start_configuration};

    let task = Task::load(&scenario("on_tray"), 10).unwrap();
    let oracle = fresh_graph(&task);
    let options = PlanOptions::default();
    // The first candidate on the fresh graph, realised alone (before the plan repairs the graph).
    let q0 = start_configuration(&task);
    let map = lgp::drive::task_map(&task);
    let first = rlgp_search(&task, &oracle)
        .next_candidate_ranked(&mut |c| stance_travel(&task, c, &q0, &options, &map))
        .unwrap()
        .expect("a candidate");
    let detour = realise(&task, &first, Some(&oracle as &dyn ReachOracle), &options)
        .expect("the first order verifies with its detour");

    let oracle = fresh_graph(&task);
    let p = plan(&task, Some(&oracle as &dyn ReachOracle), &options);
    assert!(p.success, "{:?}", p.failure);
    assert_eq!(p.metrics.candidates_tried, 2, "{:?}", p.metrics);
    assert!(
        p.metrics.waypoint_queries > 0,
        "the first order drove a detour"
    );
    assert_ne!(
        order_of(&p),
        order(&first.actions),
        "the first order was kept"
    );
    assert!(
        p.metrics.cost < 0.5 * detour.cost,
        "the next order is the plan because it is cheaper: {} against {}",
        p.metrics.cost,
        detour.cost
    );
}

/// An rlgp search of `task` over `oracle`'s graph from the robot's start.
fn rlgp_search<'a>(task: &'a Task, oracle: &'a InProcess) -> lgp::search::Search<'a> {
    let model = task.workspace.model();
    let mut state = robots::FkState::new(model);
    state.update(model, &lgp::plan::start_configuration(task));
    lgp::search::Search::new(
        task,
        lgp::search::Mode::Rlgp,
        Some(oracle as &dyn ReachOracle),
        state.ee_position(model),
        100_000,
    )
    .unwrap()
}

/// The object order of a candidate: the objects in the order they are picked.
fn order(actions: &[lgp::pddl::GroundAction]) -> Vec<String> {
    actions
        .iter()
        .filter(|a| a.name == "pick")
        .map(|a| a.args[0].clone())
        .collect()
}

/// The planned cost of pick_place `seed` over the cheapest of the six orders of its three
/// objects, each realised in full (keyframes, path, verifier), with the mean order's ratio (what
/// a uniformly random choice of order costs on average).
fn planned_over_best_order(seed: u64) -> (f64, f64) {
    use lgp::plan::realise;

    let task = Task::load(&scenario("pick_place"), seed).unwrap();
    assert_eq!(task.problem.goal.positive.len(), 3);
    let oracle = fresh_graph(&task);
    let options = PlanOptions::default();
    let planned = plan(&task, Some(&oracle as &dyn ReachOracle), &options);
    assert!(planned.success, "seed {seed}: {:?}", planned.failure);
    let planned_cost = planned.metrics.cost;
    let mut search = rlgp_search(&task, &oracle);
    let mut seen: Vec<Vec<String>> = Vec::new();
    let mut costs = Vec::new();
    while seen.len() < 6 {
        let c = search
            .next_candidate()
            .unwrap()
            .expect("the search yields all six orders");
        let o = order(&c.actions);
        // One pick and one place per object (the search also offers re-grasping sequences).
        let distinct = o.iter().collect::<std::collections::HashSet<_>>().len();
        if c.actions.len() != 6 || distinct != 3 || seen.contains(&o) {
            continue;
        }
        seen.push(o.clone());
        match realise(&task, &c, Some(&oracle as &dyn ReachOracle), &options) {
            Ok(r) => costs.push((r.cost, o)),
            Err(f) => eprintln!("order {o:?} not realised: {} ({})", f.reason, f.level),
        }
    }
    let best = costs.iter().map(|(c, _)| *c).fold(f64::INFINITY, f64::min);
    let mean = costs.iter().map(|(c, _)| *c).sum::<f64>() / costs.len() as f64;
    assert!(best.is_finite(), "seed {seed}: no order realised");
    eprintln!(
        "seed {seed}: planned {planned_cost:.4} {:?}; orders: {costs:?}",
        order_of(&planned)
    );
    (planned_cost / best, mean / best)
}

/// On pick_place the six orders of three blocks, each realised with its straight approaches and
/// retreats and every link kept off every block, differ by 0-30 % in cost (seeds 1-8; the mean
/// order is 15 % above the best, from 2 to 23 % by seed): the graph's order (the first that
/// verifies) is on average within 15 % of the best (11 % measured), never more than 30 %
/// above it (29 % on seed 7), and better than a random order by at least 2 % of the best on
/// average (3.5 % measured), which a random choice of order would not be.
#[test]
fn three_objects_planned_cost_is_near_the_best_order_and_better_than_chance() {
    let ratios: Vec<(f64, f64)> = (1..=8).map(planned_over_best_order).collect();
    let n = ratios.len() as f64;
    let planned = ratios.iter().map(|r| r.0).sum::<f64>() / n;
    let random = ratios.iter().map(|r| r.1).sum::<f64>() / n;
    eprintln!(
        "planned / best, mean order / best per seed: {ratios:?}; {planned:.4} vs {random:.4}"
    );
    assert!(
        planned <= 1.15,
        "mean planned / best {planned:.4}: {ratios:?}"
    );
    assert!(
        ratios.iter().all(|r| r.0 <= 1.30),
        "an order more than 30 % above the best: {ratios:?}"
    );
    assert!(
        planned + 0.02 <= random,
        "no better than a random order: {planned:.4} against {random:.4}"
    );
}

/// Ranked search: candidates whose graph costs lie within `TIE_RELATIVE` of the cheapest come
/// out least base travel between their first stances first (`stance_travel`, the planner's
/// ranking), and none comes before one cheaper beyond that window. On on_tray (three blocks
/// onto one tray) several orders cost nearly the same, so some candidate must come out ahead of
/// a cheaper one; the plain search keeps cost order.
#[test]
fn near_ties_in_graph_cost_come_out_least_stance_travel_first() {
    use lgp::plan::{stance_travel, start_configuration};
    use lgp::search::TIE_RELATIVE;

    let first = Task::load(&scenario("on_tray"), 1).unwrap();
    let oracle = fresh_graph(&first);
    let options = PlanOptions::default();
    let mut ahead_of_cheaper = 0;
    for seed in 1..=3 {
        let task = Task::load(&scenario("on_tray"), seed).unwrap();
        let q0 = start_configuration(&task);
        let map = lgp::drive::task_map(&task);
        let search = |ranked: bool| {
            let mut s = rlgp_search(&task, &oracle);
            let mut travel =
                |c: &lgp::search::Candidate| stance_travel(&task, c, &q0, &options, &map);
            (0..6)
                .map_while(|_| {
                    if ranked {
                        s.next_candidate_ranked(&mut travel).unwrap()
                    } else {
                        s.next_candidate().unwrap()
                    }
                })
                .collect::<Vec<_>>()
        };
        let plain = search(false);
        assert!(
            plain.windows(2).all(|w| w[0].cost <= w[1].cost),
            "seed {seed}: the plain search left cost order"
        );
        let candidates = search(true);
        assert!(
            candidates.len() >= 2,
            "seed {seed}: {} candidates",
            candidates.len()
        );
        for (i, a) in candidates.iter().enumerate() {
            for b in &candidates[i + 1..] {
                assert!(
                    a.cost <= b.cost * (1.0 + TIE_RELATIVE) + 1e-9,
                    "seed {seed}: cost {} came out before {}",
                    a.cost,
                    b.cost
                );
                if b.cost < a.cost {
                    let ta = stance_travel(&task, a, &q0, &options, &map);
                    let tb = stance_travel(&task, b, &q0, &options, &map);
                    assert!(
                        ta <= tb,
                        "seed {seed}: a near-tie driving {ta:.3} m came out before one of {tb:.3} m"
                    );
                    ahead_of_cheaper += 1;
                }
            }
        }
    }
    assert!(
        ahead_of_cheaper > 0,
        "no near-tie was reordered by its stance travel on on_tray seeds 1-3"
    );
}

fn order_of(p: &Plan) -> Vec<String> {
    p.actions
        .iter()
        .filter(|a| a.name == "pick")
        .map(|a| a.args[0].clone())
        .collect()
}

#[test]
fn pddlstream_packed_verifies_its_five_instances_with_short_drives() {
    let plans = plan_seeds("pddlstream_packed", &[1, 2, 3, 4, 5]);
    assert_verified("pddlstream_packed", &plans);
    // PDDLStream drives a median 11.8 m on these instances; the issue asks for at most 1.5 m.
    let mut lengths: Vec<f64> = plans.iter().map(|(_, p)| p.metrics.path_length_m).collect();
    lengths.sort_by(f64::total_cmp);
    assert!(
        lengths[2] <= 1.5,
        "median base path {:.2} m: {lengths:?}",
        lengths[2]
    );
}

#[test]
fn pddlstream_blocked_moves_the_blocker_and_takes_the_near_block() {
    let plans = plan_seeds("pddlstream_blocked", &[1, 2, 3]);
    for (task, p) in &plans {
        assert!(p.success, "seed {}: {:?}", task.seed, p.failure);
        assert!(p.report.as_ref().unwrap().ok);
        // The short branch: the red blocker out of the way onto the plate, then green1.
        let order: Vec<String> = p
            .actions
            .iter()
            .map(|a| format!("({} {})", a.name, a.args.join(" ")))
            .collect();
        assert_eq!(
            order,
            [
                "(pick red table1)",
                "(place red plate)",
                "(pick green1 table1)",
                "(place green1 plate)"
            ],
            "seed {}",
            task.seed
        );
        // PDDLStream drives 15.7 m to fetch green2; the issue asks for at most 2 m.
        assert!(
            p.metrics.path_length_m <= 2.0,
            "{}",
            p.metrics.path_length_m
        );
    }
}

/// Where the base crosses the line `y = y0` (linearly between consecutive points): its x there.
fn base_crossings(p: &Plan, y0: f64) -> Vec<f64> {
    let points = &p.trajectory.as_ref().unwrap().points;
    points
        .windows(2)
        .filter(|w| (w[0][1] - y0) * (w[1][1] - y0) < 0.0)
        .map(|w| {
            let t = (y0 - w[0][1]) / (w[1][1] - w[0][1]);
            w[0][0] + t * (w[1][0] - w[0][0])
        })
        .collect()
}

#[test]
fn the_authors_worlds_verify_and_go_round_their_walls() {
    assert_verified("on_tray", &plan_seeds("on_tray", &[1, 2]));
    assert_verified("drawer_two", &plan_seeds("drawer_two", &[1, 2]));
    // tables_with_walls: the wall runs along y = 0 from x = 1.1 to the tables' far end at
    // x = 2.7 (open beyond, no perimeter walls), so every crossing of y = 0 is round one of
    // its ends.
    let plans = plan_seeds("tables_with_walls", &[1, 2]);
    assert_verified("tables_with_walls", &plans);
    for (task, p) in &plans {
        let xs = base_crossings(p, 0.0);
        assert!(!xs.is_empty(), "seed {}: never changes sides", task.seed);
        assert!(
            xs.iter().all(|&x| !(1.1..=2.7).contains(&x)),
            "seed {}: {xs:?}",
            task.seed
        );
    }
    // room: the divider runs along y = -1 from x = 1.05 to 2.55, 0.125 m from the east wall.
    let plans = plan_seeds("room", &[1, 2]);
    assert_verified("room", &plans);
    for (task, p) in &plans {
        let xs = base_crossings(p, -1.0);
        assert!(!xs.is_empty(), "seed {}: never changes sides", task.seed);
        assert!(xs.iter().all(|&x| x < 1.05), "seed {}: {xs:?}", task.seed);
    }
}
