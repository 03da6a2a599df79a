//! Every shipped scenario plans and verifies in `rlgp` mode for several seeds (in-process graph),
//! and on sorting instances whose blocks are out of reach from the near side the plan drives
//! round the middle table.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::sync::Arc;

use lgp::oracle::{InProcess, ReachOracle};
use lgp::plan::{Plan, PlanOptions, plan};
use lgp::task::Task;
use reach_server::Engine;
use reach_server::store::MemoryStore;

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../scenarios/{name}.toml"))
}

/// Plans seeds `seeds` of `name` with one in-process graph (built once, shared by the seeds as
/// a server's would be).
fn plan_seeds(name: &str, seeds: &[u64]) -> Vec<(Task, Plan)> {
    let first = Task::load(&scenario(name), seeds[0]).unwrap();
    let engine = Engine::open(Arc::clone(&first.workspace), Arc::new(MemoryStore::new())).unwrap();
    engine.build(&mut |_| {}).unwrap();
    let oracle = InProcess::new(Arc::new(engine));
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

#[test]
fn pick_place_verifies_for_five_seeds() {
    assert_verified("pick_place", &plan_seeds("pick_place", &[1, 2, 3, 4, 5]));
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
