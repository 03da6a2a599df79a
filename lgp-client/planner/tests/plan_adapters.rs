//! The same plan whether the reachability graph runs in-process or behind a real reach-server
//! (its service on 127.0.0.1:0, over gRPC).

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;
use std::sync::Arc;

use lgp::oracle::{Grpc, InProcess, ReachOracle};
use lgp::plan::{PlanOptions, plan};
use lgp::task::Task;
use reach_core::Engine;
use reach_core::store::MemoryStore;

fn engine(task: &Task) -> Arc<Engine> {
    let engine = Engine::open(Arc::clone(&task.workspace), Arc::new(MemoryStore::new())).unwrap();
    engine.build(&mut |_| {}).unwrap();
    Arc::new(engine)
}

#[test]
fn in_process_and_grpc_give_the_same_plan() {
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/pick_place.toml");
    let task = Task::load(&scenario, 4).unwrap();

    let local = InProcess::new(engine(&task));
    let a = plan(
        &task,
        Some(&local as &dyn ReachOracle),
        &PlanOptions::default(),
    );

    let served = engine(&task);
    let server = reach_server::background::Background::start(served).unwrap();
    let remote = Grpc::connect(&server.url, Some(task.workspace.signature())).unwrap();
    let b = plan(
        &task,
        Some(&remote as &dyn ReachOracle),
        &PlanOptions::default(),
    );
    drop(remote);
    drop(server);

    assert!(a.success, "{:?}", a.failure);
    assert!(b.success, "{:?}", b.failure);
    assert_eq!(a.actions, b.actions);
    assert_eq!(a.metrics.heuristic_queries, b.metrics.heuristic_queries);
    assert_eq!(a.metrics.library_hits, b.metrics.library_hits);
    let (ta, tb) = (a.trajectory.unwrap(), b.trajectory.unwrap());
    assert_eq!(ta.phase_starts, tb.phase_starts);
    assert_eq!(ta.points.len(), tb.points.len());
    for (p, q) in ta.points.iter().zip(&tb.points) {
        for (x, y) in p.iter().zip(q) {
            assert!((x - y).abs() < 1e-9, "{x} vs {y}");
        }
    }
}
