//! The rlgp search returns the cheapest action order first, checked against every order
//! enumerated by brute force. The instance (written to a temporary directory): the PR2 sorts
//! three blocks onto three small trays along one table, each block to its own tray, so each
//! action's end-effector target is the same in every order and an order's cost (the search's
//! measure: the graph's `heuristicCost` of each leg, from the start's hand position) can be
//! summed independently of the search for all six orders. The best order is more than the
//! search's near-tie tolerance (`TIE_RELATIVE`, 2 %) cheaper than the second best, which the
//! test asserts first, so the ranking of near-ties cannot reorder it; then the first candidate
//! of the ranked search (as the planner asks it) must be that order at that cost, and the
//! planner's verified plan must follow it. The checker is shown to reject the second-best
//! order and a cost that leaves out the first leg. A second test, ignored because it fails
//! today, checks the search's documented promise that it goes on to offer every order,
//! cheapest first (it offers three of the six).

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use lgp::oracle::{InProcess, ReachOracle};
use lgp::pddl::GroundAction;
use lgp::plan::{PlanOptions, plan, stance_travel, start_configuration};
use lgp::search::{Candidate, Mode, Search, TIE_RELATIVE};
use lgp::task::Task;
use nalgebra::Point3;
use reach_core::Engine;
use reach_core::store::MemoryStore;

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../{name}"))
}

/// Three blocks and three trays along the table's near edge, alternating: block_a, tray_a,
/// block_b, tray_b, block_c, tray_c from -y to +y, 0.2 m apart.
const THREE_TRAYS: &str = r#"
robot = "{robot}"
name = "three_trays"

[[box]]
name = "table"
kind = "table"
size = [0.6, 1.6, 0.1]
position = [1.1, 0.0, 0.65]

[[tray]]
name = "tray_a"
on = "table"
size = [0.14, 0.14, 0.02]
position = [1.0, -0.4]

[[tray]]
name = "tray_b"
on = "table"
size = [0.14, 0.14, 0.02]
position = [1.0, 0.0]

[[tray]]
name = "tray_c"
on = "table"
size = [0.14, 0.14, 0.02]
position = [1.0, 0.4]

[[object]]
name = "block_a"
on = "table"
size = [0.05, 0.05, 0.1]
position = [1.0, -0.6]

[[object]]
name = "block_b"
on = "table"
size = [0.05, 0.05, 0.1]
position = [1.0, -0.2]

[[object]]
name = "block_c"
on = "table"
size = [0.05, 0.05, 0.1]
position = [1.0, 0.2]

[task]
domain = "{domain}"
goal = ["(on block_a tray_a)", "(on block_b tray_b)", "(on block_c tray_c)"]
grasp_axis = [1.0, 0.0, 0.0]

[graph]
bounds_min = [-0.6, -1.6, 0.72]
bounds_max = [2.2, 1.6, 1.15]
n_nodes = 200
seed = 1
"#;

const BLOCKS: [&str; 3] = ["block_a", "block_b", "block_c"];

fn load_task(dir: &Path) -> Task {
    let text = THREE_TRAYS
        .replace("{robot}", &shipped("robots/pr2").display().to_string())
        .replace(
            "{domain}",
            &shipped("scenarios/domains/pick_place.pddl")
                .display()
                .to_string(),
        );
    let file = dir.join("three_trays.toml");
    std::fs::write(&file, text).unwrap();
    Task::load(&file, 1).unwrap()
}

fn fresh_graph(task: &Task) -> InProcess {
    let engine = Engine::open(Arc::clone(&task.workspace), Arc::new(MemoryStore::new())).unwrap();
    engine.build(&mut |_| {}).unwrap();
    InProcess::new(Arc::new(engine))
}

fn hand_at_start(task: &Task) -> Point3<f64> {
    let model = task.workspace.model();
    let mut state = robots::FkState::new(model);
    state.update(model, &start_configuration(task));
    state.ee_position(model)
}

/// The objects in the order they are picked.
fn order(actions: &[GroundAction]) -> Vec<String> {
    actions
        .iter()
        .filter(|a| a.name == "pick")
        .map(|a| a.args[0].clone())
        .collect()
}

/// Every permutation of `items`.
fn permutations(items: &[&str]) -> Vec<Vec<String>> {
    if items.len() <= 1 {
        return vec![items.iter().map(|s| s.to_string()).collect()];
    }
    let mut out = Vec::new();
    for (i, first) in items.iter().enumerate() {
        let mut rest = items.to_vec();
        rest.remove(i);
        for mut tail in permutations(&rest) {
            tail.insert(0, first.to_string());
            out.push(tail);
        }
    }
    out
}

/// Each block's pick and place, with their end-effector targets.
type Steps = BTreeMap<String, [(GroundAction, Point3<f64>); 2]>;

/// The pick and place of each block and their targets, read off a candidate.
fn steps_of(c: &Candidate) -> Steps {
    let mut out = Steps::new();
    for (i, a) in c.actions.iter().enumerate().step_by(2) {
        let place = &c.actions[i + 1];
        assert_eq!((a.name.as_str(), place.name.as_str()), ("pick", "place"));
        assert_eq!(a.args[0], place.args[0]);
        let _none = out.insert(
            a.args[0].clone(),
            [(a.clone(), c.targets[i]), (place.clone(), c.targets[i + 1])],
        );
    }
    out
}

/// The candidate of one order, its cost summed from the graph's leg costs (from `ee0`).
fn costed(
    oracle: &InProcess,
    ee0: Point3<f64>,
    steps: &Steps,
    order: &[String],
) -> (Candidate, Vec<bool>) {
    let mut actions = Vec::new();
    let mut targets = Vec::new();
    for o in order {
        for (a, t) in &steps[o] {
            actions.push(a.clone());
            targets.push(*t);
        }
    }
    let mut legs = Vec::new();
    let mut at = ee0;
    for t in &targets {
        legs.push((at, *t));
        at = *t;
    }
    let answers = oracle.heuristic(&legs).unwrap();
    for (a, leg) in answers.iter().zip(&legs) {
        assert!(a.cost.is_finite(), "leg {leg:?}: {}", a.reason);
    }
    let cost = answers.iter().map(|a| a.cost).sum();
    let from_library = answers.iter().map(|a| a.from_library).collect();
    (
        Candidate {
            actions,
            targets,
            cost,
        },
        from_library,
    )
}

/// Whether `first` is the cheapest of `all` (by order and cost).
fn is_cheapest(first: (&[String], f64), all: &[Candidate]) -> Result<(), String> {
    let best = all
        .iter()
        .min_by(|a, b| a.cost.total_cmp(&b.cost))
        .ok_or("no orders")?;
    if order(&best.actions) != first.0 {
        return Err(format!(
            "the first order {:?} ({:.4}) is not the cheapest {:?} ({:.4})",
            first.0,
            first.1,
            order(&best.actions),
            best.cost
        ));
    }
    if (best.cost - first.1).abs() > 1e-9 {
        return Err(format!(
            "the first order costs {:.6}, the same order summed leg by leg {:.6}",
            first.1, best.cost
        ));
    }
    Ok(())
}

#[test]
fn the_search_returns_the_cheapest_order_first() {
    let dir = tempfile::tempdir().unwrap();
    let task = load_task(dir.path());
    let oracle = fresh_graph(&task);
    let ee0 = hand_at_start(&task);

    // The targets of each pick and place, from one candidate of a plain search; each block's
    // targets do not depend on the order (its own empty tray, its own place on the table).
    let mut plain = Search::new(
        &task,
        Mode::Rlgp,
        Some(&oracle as &dyn ReachOracle),
        ee0,
        100_000,
    )
    .unwrap();
    let some = plain.next_candidate().unwrap().unwrap();
    let steps = steps_of(&some);
    assert_eq!(steps.len(), 3);
    for (o, [(_, pick), _]) in &steps {
        let object = task.scene.objects.iter().find(|x| &x.name == o).unwrap();
        let centre = Point3::from(object.world_from_object.translation.vector);
        assert!(
            (pick - (centre + task.grasp_offset(o))).norm() < 1e-12,
            "{o}"
        );
    }
    while let Some(c) = plain.next_candidate().unwrap() {
        if c.actions.len() == 6 {
            assert_eq!(steps_of(&c), steps, "targets depend on the order");
        }
    }

    // Every order, costed leg by leg by the graph (and asked twice: the second answers come
    // from the library, so the costs below are fixed whatever the search asks later).
    let orders = permutations(&BLOCKS);
    assert_eq!(orders.len(), 6);
    let all: Vec<Candidate> = orders
        .iter()
        .map(|o| costed(&oracle, ee0, &steps, o).0)
        .collect();
    for (o, c) in orders.iter().zip(&all) {
        let (again, from_library) = costed(&oracle, ee0, &steps, o);
        assert!(from_library.iter().all(|&l| l), "{o:?}");
        assert_eq!(again.cost, c.cost, "{o:?}");
    }
    let mut by_cost: Vec<&Candidate> = all.iter().collect();
    by_cost.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    let table: Vec<(Vec<String>, f64)> = by_cost
        .iter()
        .map(|c| (order(&c.actions), c.cost))
        .collect();
    eprintln!("orders by graph cost: {table:?}");
    // The precondition: no near-tie at the top.
    let (best, second) = (by_cost[0].cost, by_cost[1].cost);
    assert!(
        second > best * (1.0 + TIE_RELATIVE),
        "the best order is not {} % cheaper than the second: {table:?}",
        100.0 * TIE_RELATIVE
    );

    // The ranked search, as the planner asks it.
    let options = PlanOptions::default();
    let q0 = start_configuration(&task);
    let map = lgp::drive::task_map(&task);
    let mut ranked = Search::new(
        &task,
        Mode::Rlgp,
        Some(&oracle as &dyn ReachOracle),
        ee0,
        100_000,
    )
    .unwrap();
    let first = ranked
        .next_candidate_ranked(&mut |c| stance_travel(&task, c, &q0, &options, &map))
        .unwrap()
        .unwrap();
    assert_eq!(first.actions.len(), 6, "{:?}", first.actions);
    assert_eq!(steps_of(&first), steps);
    let first_order = order(&first.actions);
    is_cheapest((&first_order, first.cost), &all).unwrap();

    // The checker is not a formality: it rejects the second-best order, and the right order
    // at a cost that leaves out the first leg from the start.
    let second_order = order(&by_cost[1].actions);
    assert!(is_cheapest((&second_order, by_cost[1].cost), &all).is_err());
    let first_leg = oracle.heuristic(&[(ee0, first.targets[0])]).unwrap()[0].cost;
    assert!(first_leg > 1e-6, "{first_leg}");
    assert!(is_cheapest((&first_order, first.cost - first_leg), &all).is_err());

    // Planned in rlgp mode: the first candidate verifies and is the plan.
    let planned = plan(&task, Some(&oracle as &dyn ReachOracle), &options);
    assert!(planned.success, "{:?}", planned.failure);
    assert!(planned.report.as_ref().unwrap().ok);
    assert_eq!(planned.metrics.candidates_tried, 1, "{:?}", planned.metrics);
    let planned_order: Vec<String> = planned
        .actions
        .iter()
        .filter(|a| a.name == "pick")
        .map(|a| a.args[0].clone())
        .collect();
    assert_eq!(planned_order, first_order);
}

/// The search's module documentation: "every node that satisfies the goal is a candidate for
/// the geometric levels, in order, so an infeasible candidate is followed by the next cheapest
/// one". On this instance the plain search offers only three of the six orders and then says
/// there are no more: two orders that have placed the same two blocks and go on to pick the
/// third reach the same symbolic state, hand position and object positions, so the search's
/// closed set keeps the cheaper and drops the other with every sequence through it
/// (block_a, block_b, block_c at 15.83 is never offered, while block_b, block_c, block_a at
/// 17.02 is).
#[test]
#[ignore = "fails today: the search's closed set drops orders that merge (reported, not fixed)"]
fn the_search_offers_every_order_cheapest_first() {
    let dir = tempfile::tempdir().unwrap();
    let task = load_task(dir.path());
    let oracle = fresh_graph(&task);
    let ee0 = hand_at_start(&task);
    let mut search = Search::new(
        &task,
        Mode::Rlgp,
        Some(&oracle as &dyn ReachOracle),
        ee0,
        100_000,
    )
    .unwrap();
    let mut offered: Vec<(Vec<String>, f64)> = Vec::new();
    let mut steps = None;
    while let Some(c) = search.next_candidate().unwrap() {
        if c.actions.len() == 6 {
            steps.get_or_insert_with(|| steps_of(&c));
            offered.push((order(&c.actions), c.cost));
        }
    }
    let steps = steps.unwrap();
    let mut expected: Vec<(Vec<String>, f64)> = permutations(&BLOCKS)
        .into_iter()
        .map(|o| {
            let cost = costed(&oracle, ee0, &steps, &o).0.cost;
            (o, cost)
        })
        .collect();
    expected.sort_by(|a, b| a.1.total_cmp(&b.1));
    assert!(
        offered.windows(2).all(|w| w[0].1 <= w[1].1),
        "out of cost order: {offered:?}"
    );
    let orders: Vec<&Vec<String>> = offered.iter().map(|(o, _)| o).collect();
    let missing: Vec<&(Vec<String>, f64)> = expected
        .iter()
        .filter(|(o, _)| !orders.contains(&o))
        .collect();
    assert!(
        missing.is_empty(),
        "never offered: {missing:?}; offered: {offered:?}"
    );
}
