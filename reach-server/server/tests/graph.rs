//! The reachability graph as a library: build, queries with repair, snapshots, the engine with
//! its solution library (in memory and in sled), without a socket.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;
use std::sync::Arc;

use nalgebra::Point3;
use reach_core::engine::EngineError;
use reach_core::graph::{NodeOrigin, QueryError, ReachGraph};
use reach_core::stop::Stop;
use reach_core::store::{MemoryStore, PathKey, Store};
use reach_core::{Engine, Workspace};
use reach_store::SledStore;
use robots::collision::in_collision;
use robots::{FkState, RobotModel};

fn robots_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots")
}

/// Two tables with a wall between them: the straight base motion from one table to the other
/// crosses the wall, so queries must remove edges and go round.
const WALLED: &str = r#"
robot = "pr2"
name = "walled"
[[box]]
name = "table_a"
kind = "table"
size = [0.8, 1.0, 0.1]
position = [1.6, 1.0, 0.6]
[[box]]
name = "table_b"
kind = "table"
size = [0.8, 1.0, 0.1]
position = [1.6, -1.0, 0.6]
[[box]]
name = "wall"
kind = "wall"
size = [1.6, 0.1, 1.5]
position = [1.2, 0.0, 0.75]
[graph]
bounds_min = [0.2, -2.0, 0.7]
bounds_max = [2.4, 2.0, 1.1]
n_nodes = 200
seed = 3
"#;

fn workspace(text: &str) -> Arc<Workspace> {
    Arc::new(Workspace::from_toml_str(text, &robots_dir(), "test scenario").unwrap())
}

fn built(ws: &Arc<Workspace>) -> ReachGraph {
    let mut g = ReachGraph::new(Arc::clone(ws));
    let mut last = None;
    g.build(&mut |p| last = Some(p)).unwrap();
    let last = last.unwrap();
    assert!(last.done);
    assert_eq!(last.validated, ws.params().n_nodes);
    g
}

/// Dense check of a whole path (`robots::check_path`): states every 2.5 mrad / 1.25 mm (4 times
/// finer than the edge check), each collision-free and within limits.
fn dense_check(model: &RobotModel, ws: &Workspace, path: &[Vec<f64>]) -> Result<(), String> {
    let density = robots::PathDensity {
        linear: 0.00125,
        angular: 0.0025,
    };
    robots::check_path(model, ws.world(), path, density, |_| None)
        .map(|_| ())
        .map_err(|f| f.to_string())
}

fn ee(model: &RobotModel, q: &[f64]) -> Point3<f64> {
    let mut state = FkState::new(model);
    state.update(model, q);
    state.ee_position(model)
}

#[test]
fn build_validates_every_node_and_leaves_one_piece() {
    let ws = workspace(WALLED);
    let g = built(&ws);
    let model = ws.model();
    assert_eq!(g.node_count(), 200);
    assert_eq!(g.components(), 1);
    let snap = g.snapshot();
    let mut state = FkState::new(model);
    for n in &snap.nodes {
        assert_eq!(n.origin, NodeOrigin::Sampled);
        assert!(ws.params().contains(&Point3::from(n.position)));
        let reached = ee(model, &n.q);
        assert!(
            (reached - Point3::from(n.position)).norm() < 1.5e-3,
            "node {} reaches {reached:?}, not {:?}",
            n.id,
            n.position
        );
        state.update(model, &n.q);
        assert!(
            !in_collision(model, &mut state, ws.world()),
            "node {} collides",
            n.id
        );
        assert!(n.ik_cost <= ws.params().ik_cost_threshold);
        // Each node has at least its k nearest neighbours.
        assert!(g.neighbours(n.id).len() >= ws.params().k, "node {}", n.id);
    }
    // Edge costs follow Eq. 3, yaw on the circle; nothing is checked yet.
    let p = ws.params();
    for (a, b, e) in &snap.edges {
        let (na, nb) = (g.node(*a).unwrap(), g.node(*b).unwrap());
        let dx = (Point3::from(na.position) - Point3::from(nb.position)).norm();
        let dq = model.distance(&na.q, &nb.q);
        let expect = p.w_x * dx + p.w_q * dq + p.w_c * (na.ik_cost + nb.ik_cost);
        assert!((e.cost - expect).abs() < 1e-12);
        assert!(!e.checked);
    }
}

#[test]
fn build_is_deterministic_and_idempotent() {
    let ws = workspace(WALLED);
    let mut a = built(&ws);
    let b = built(&ws);
    let same_but_time = |mut s: reach_core::graph::GraphSnapshot| {
        s.build_seconds = 0.0;
        s
    };
    assert_eq!(same_but_time(a.snapshot()), same_but_time(b.snapshot()));
    let before = a.snapshot();
    let report = a.build(&mut |_| {}).unwrap();
    assert_eq!(report.samples, 0, "a built graph does not sample again");
    assert_eq!(a.snapshot(), before);
}

#[test]
fn query_goes_round_the_wall_and_repairs_persist() {
    let ws = workspace(WALLED);
    let mut g = built(&ws);
    let model = ws.model();
    let (start, goal) = (Point3::new(1.5, 1.0, 0.8), Point3::new(1.5, -1.0, 0.8));
    let ids_before: Vec<(u32, [f64; 3])> = g
        .snapshot()
        .nodes
        .iter()
        .map(|n| (n.id, n.position))
        .collect();
    let a = g.query(&start, &goal).unwrap();
    assert!((ee(model, &a.path[0]) - start).norm() < 1.5e-3);
    assert!((ee(model, a.path.last().unwrap()) - goal).norm() < 1.5e-3);
    assert_eq!(a.path.len(), a.positions.len());
    dense_check(model, &ws, &a.path).unwrap();
    assert!(a.repairs.edges_checked > 0);
    // Every edge of the answer is now checked, so asking again repairs nothing and costs the same.
    for w in a.node_ids.windows(2) {
        assert!(g.edge(w[0], w[1]).unwrap().checked);
    }
    let again = g.query(&start, &goal).unwrap();
    assert_eq!(again.repairs.edges_checked, 0);
    assert_eq!(again.repairs.edges_removed, 0);
    assert!((again.cost - a.cost).abs() < 1e-12);
    // Removed edges stay removed.
    for r in g.removed_edges() {
        assert!(g.edge(r.from_id, r.to_id).is_none(), "{r:?} came back");
        assert!(!r.reason.is_empty());
    }
    // Ids survive removals: every surviving original node keeps its id and position.
    for (id, pos) in ids_before {
        if let Some(n) = g.node(id) {
            assert_eq!(n.position, pos);
        }
    }
    assert_eq!(g.components(), 1, "repairs keep the graph one piece");
    // The graph answered the query through removals when the base had to go round the wall.
    let c = g.counters();
    assert_eq!(c.queries, 2);
    assert!(c.edges_checked >= u64::from(a.repairs.edges_checked));
}

#[test]
fn many_queries_all_pass_the_dense_check() {
    let ws = workspace(WALLED);
    let mut g = built(&ws);
    let model = ws.model();
    let points = [
        Point3::new(1.4, 0.8, 0.75),
        Point3::new(1.8, 1.2, 0.9),
        Point3::new(1.4, -0.8, 0.75),
        Point3::new(1.9, -1.3, 0.85),
        Point3::new(0.4, 0.5, 1.0),
        Point3::new(0.4, -1.5, 0.9),
    ];
    let mut answered = 0;
    for (i, s) in points.iter().enumerate() {
        for t in &points[i + 1..] {
            match g.query(s, t) {
                Ok(a) => {
                    dense_check(model, &ws, &a.path).unwrap_or_else(|e| panic!("{s} -> {t}: {e}"));
                    answered += 1;
                }
                Err(e) => panic!("{s} -> {t}: {e}"),
            }
        }
    }
    assert_eq!(answered, 15);
    assert_eq!(g.components(), 1);
    // Some straight motions through the wall or tables were found and removed on the way.
    assert!(g.counters().edges_removed > 0, "{:?}", g.counters());
}

#[test]
fn bad_points_say_what_is_wrong() {
    let ws = workspace(WALLED);
    let mut g = built(&ws);
    let ok = Point3::new(1.5, 1.0, 0.8);
    let e = g.query(&Point3::new(f64::NAN, 0.0, 0.8), &ok).unwrap_err();
    assert!(
        matches!(&e, QueryError::NotFinite { field, .. } if field == "start"),
        "{e}"
    );
    let e = g.query(&ok, &Point3::new(9.0, 0.0, 0.8)).unwrap_err();
    assert!(
        matches!(&e, QueryError::OutOfBounds { field, .. } if field == "goal"),
        "{e}"
    );
    assert!(e.to_string().contains("outside the workspace box"), "{e}");
    // Inside the wall: unreachable, and the reason names the wall.
    let e = g.query(&ok, &Point3::new(1.2, 0.0, 0.9)).unwrap_err();
    assert!(matches!(e, QueryError::Unreachable { .. }), "{e}");
    assert!(e.to_string().contains("wall"), "{e}");
    // ... and how far it is from what the robot is known to reach.
    assert!(
        e.to_string().contains("the nearest reachable node is"),
        "{e}"
    );
    // A failed query leaves no stray endpoint behind.
    assert_eq!(g.components(), 1);
    // An unbuilt graph says so.
    let mut empty = ReachGraph::new(Arc::clone(&ws));
    assert_eq!(empty.query(&ok, &ok).unwrap_err(), QueryError::NotBuilt);
}

#[test]
fn snapshot_round_trip_keeps_ids_and_answers() {
    let ws = workspace(WALLED);
    let mut g = built(&ws);
    let (s, t) = (Point3::new(1.4, 0.8, 0.75), Point3::new(1.4, -0.8, 0.75));
    let a = g.query(&s, &t).unwrap();
    let snap = g.snapshot();
    let mut restored = ReachGraph::from_snapshot(Arc::clone(&ws), snap.clone()).unwrap();
    assert_eq!(restored.snapshot(), snap);
    let b = restored.query(&s, &t).unwrap();
    assert_eq!(a.node_ids, b.node_ids);
    assert_eq!(b.repairs.edges_checked, 0);
    // A snapshot for another robot layout is refused.
    let mut bad = snap;
    bad.nodes[0].q.pop();
    let e = ReachGraph::from_snapshot(ws, bad).unwrap_err();
    assert!(e.to_string().contains("joint values"), "{e}");
}

#[test]
fn engine_answers_backwards_from_the_library() {
    let ws = workspace(WALLED);
    let engine = Engine::open(Arc::clone(&ws), Arc::new(MemoryStore::new())).unwrap();
    engine.build(&mut |_| {}).unwrap();
    let (s, t) = (Point3::new(1.4, 0.8, 0.75), Point3::new(0.4, -1.5, 0.9));
    let forward = engine.query_path(&s, &t).unwrap();
    assert!(!forward.from_library);
    let back = engine.query_path(&t, &s).unwrap();
    assert!(back.from_library);
    assert!((back.cost - forward.cost).abs() < 1e-12);
    let mut reversed = forward.path.clone();
    reversed.reverse();
    assert_eq!(back.path, reversed);
    let again = engine.query_path(&s, &t).unwrap();
    assert!(again.from_library);
    assert_eq!(again.path, forward.path);
    let stats = engine.stats();
    assert_eq!((stats.queries, stats.library_hits), (3, 2));
    // Heuristic: one bad pair (inside the wall) gets +inf and a reason; the others a cost.
    let h = engine
        .heuristic(&[(s, t), (s, Point3::new(1.2, 0.0, 0.9)), (t, s)], None)
        .unwrap();
    assert!((h[0].cost - forward.cost).abs() < 1e-12 && h[0].reason.is_empty());
    assert!(
        h[1].cost.is_infinite() && h[1].reason.contains("wall"),
        "{h:?}"
    );
    assert!(h[2].from_library);
    // A bad point fails the whole request and names the pair.
    let e = engine
        .heuristic(&[(s, t), (s, Point3::new(0.0, 0.0, f64::INFINITY))], None)
        .unwrap_err();
    assert!(matches!(e, EngineError::Query(_)));
    assert!(e.to_string().contains("pairs[1].goal"), "{e}");
}

#[test]
fn engine_restart_restores_graph_and_library() {
    let dir = tempfile::tempdir().unwrap();
    let ws = workspace(WALLED);
    let (s, t) = (Point3::new(1.4, 0.8, 0.75), Point3::new(1.4, -0.8, 0.75));
    let first = {
        let store: Arc<dyn Store> = Arc::new(SledStore::open(dir.path()).unwrap());
        let engine = Engine::open(Arc::clone(&ws), store).unwrap();
        engine.build(&mut |_| {}).unwrap();
        let a = engine.query_path(&s, &t).unwrap();
        engine.flush().unwrap();
        (a, engine.snapshot())
    };
    let store: Arc<dyn Store> = Arc::new(SledStore::open(dir.path()).unwrap());
    let engine = Engine::open(Arc::clone(&ws), Arc::clone(&store)).unwrap();
    assert!(
        engine.is_built(),
        "the stored graph is restored, no rebuild"
    );
    assert_eq!(engine.snapshot(), first.1);
    let b = engine.query_path(&t, &s).unwrap();
    assert!(b.from_library);
    assert!((b.cost - first.0.cost).abs() < 1e-12);
    drop(engine);
    // Another world: new signature, no stale path, no stale graph.
    let moved = WALLED.replace(
        "position = [1.2, 0.0, 0.75]",
        "position = [1.25, 0.0, 0.75]",
    );
    let ws2 = workspace(&moved);
    assert_ne!(ws2.signature(), ws.signature());
    let engine2 = Engine::open(Arc::clone(&ws2), Arc::clone(&store)).unwrap();
    assert!(!engine2.is_built());
    let (key, _) = PathKey::new(&s, &t);
    assert!(store.get_path(ws2.signature(), &key).unwrap().is_none());
    assert!(store.get_path(ws.signature(), &key).unwrap().is_some());
}

#[test]
fn anchored_query_runs_between_the_given_configurations() {
    let ws = workspace(WALLED);
    let mut g = built(&ws);
    let model = ws.model();
    let (a, b) = (Point3::new(1.4, 0.8, 0.75), Point3::new(1.4, -0.8, 0.75));
    let plain = g.query(&a, &b).unwrap();
    assert!(plain.path.len() >= 4, "{} configurations", plain.path.len());
    // Anchor at interior configurations of that answer, at their exact node positions: far
    // apart, and neighbours.
    let at = |k: usize| Point3::from(plain.positions[k]);
    for (i, j) in [(1, plain.path.len() - 2), (1, 2)] {
        let anchored = g
            .query_anchored(
                &at(i),
                &at(j),
                Some(&plain.path[i]),
                Some(&plain.path[j]),
                &Stop::never(),
            )
            .unwrap_or_else(|e| panic!("{i} -> {j}: {e}"));
        assert_eq!(anchored.path.first(), Some(&plain.path[i]));
        assert_eq!(anchored.path.last(), Some(&plain.path[j]));
        dense_check(model, &ws, &anchored.path).unwrap();
    }
    let (i, j) = (1, plain.path.len() - 2);
    let (pa, pb) = (at(i), at(j));
    // Anchors that cannot be used say which and why.
    let mut off = plain.path[i].clone();
    off[0] += 0.3;
    let e = g
        .query_anchored(&pa, &pb, Some(&off), None, &Stop::never())
        .unwrap_err();
    assert!(
        matches!(&e, QueryError::BadConfiguration { field, reason }
            if field == "start_configuration" && reason.contains("from the point")),
        "{e}"
    );
    let short = vec![0.0; 3];
    let e = g
        .query_anchored(&pa, &pb, None, Some(&short), &Stop::never())
        .unwrap_err();
    assert!(e.to_string().contains("goal_configuration"), "{e}");
    let mut wild = plain.path[j].clone();
    wild[5] = 1e3;
    let e = g
        .query_anchored(&pa, &pb, None, Some(&wild), &Stop::never())
        .unwrap_err();
    assert!(e.to_string().contains("limits"), "{e}");
}

#[test]
fn anchored_ends_do_not_pile_up_in_the_graph() {
    let ws = workspace(WALLED);
    let mut g = built(&ws);
    let model = ws.model();
    let (a, b) = (Point3::new(1.4, 0.8, 0.75), Point3::new(1.4, -0.8, 0.75));
    let plain = g.query(&a, &b).unwrap();
    let (i, j) = (1, plain.path.len() - 2);
    let (pa, pb) = (ee(model, &plain.path[i]), ee(model, &plain.path[j]));
    let before = g.node_count();
    // The same anchored question many times (a planner asking for the same keyframes on every
    // seed): each answer runs between the anchors, and the graph does not grow by them.
    for _ in 0..40 {
        let r = g
            .query_anchored(
                &pa,
                &pb,
                Some(&plain.path[i]),
                Some(&plain.path[j]),
                &Stop::never(),
            )
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.path.first(), Some(&plain.path[i]));
        assert_eq!(r.path.last(), Some(&plain.path[j]));
    }
    assert!(
        g.node_count() <= before + 5,
        "{} nodes before, {} after",
        before,
        g.node_count()
    );
}

/// An empty world (no bodies): every motion within the joint limits is free.
fn open_world(extra: &str) -> Arc<Workspace> {
    workspace(&format!(
        "robot = \"pr2\"\nname = \"open\"\n[graph]\nbounds_min = [0.2, -2.0, 0.7]\n\
         bounds_max = [2.4, 2.0, 1.1]\nn_nodes = 20\nseed = 3\n{extra}"
    ))
}

#[test]
fn a_motion_over_the_state_cap_is_refused_not_coarsened() {
    let ws = open_world("");
    let model = ws.model();
    let mut g = ReachGraph::new(Arc::clone(&ws));
    // 2 m of base travel: 400 segments at the default 5 mm step, far under the default cap.
    let qa = model.rest().to_vec();
    let mut qb = qa.clone();
    qb[0] += 2.0;
    assert_eq!(
        g.check_motion(&qa, &qb),
        None,
        "a free motion under the cap"
    );

    // The same motion with a cap of 100 states is refused, and the reason names the cap.
    let capped = open_world("max_edge_states = 100\n");
    let mut g = ReachGraph::new(Arc::clone(&capped));
    let why = g.check_motion(&qa, &qb).expect("refused");
    assert!(
        why.contains("399 interpolated states") && why.contains("graph.max_edge_states = 100"),
        "{why}"
    );
    // A short motion still passes under that cap.
    let mut qc = qa.clone();
    qc[0] += 0.1;
    assert_eq!(g.check_motion(&qa, &qc), None);
    assert_ne!(
        ws.signature(),
        capped.signature(),
        "the cap is part of the signature"
    );
}

#[test]
fn a_stopped_query_says_why_and_stores_nothing() {
    use reach_core::stop::Stopped;
    let ws = workspace(WALLED);
    let engine = Engine::open(Arc::clone(&ws), Arc::new(MemoryStore::new())).unwrap();
    engine.build(&mut |_| {}).unwrap();
    let (s, t) = (Point3::new(1.4, 0.8, 0.75), Point3::new(0.4, -1.5, 0.9));
    let size = engine.graph_size();
    // Already cancelled, or past its deadline: nothing is asked of the graph.
    let cancelled = Stop::never();
    cancelled.cancel();
    let e = engine.query_path_until(&s, &t, &cancelled).unwrap_err();
    assert!(
        matches!(
            e,
            EngineError::Query(QueryError::Stopped(Stopped::Cancelled))
        ),
        "{e:?}"
    );
    let expired = Stop::at(Some(std::time::Instant::now()));
    let e = engine
        .heuristic_until(&[(s, t), (t, s)], &expired)
        .unwrap_err();
    assert!(
        matches!(e, EngineError::Deadline { done: 0, total: 2 }),
        "{e:?}"
    );
    let e = engine.heuristic_until(&[(s, t)], &cancelled).unwrap_err();
    assert!(
        matches!(e, EngineError::Cancelled { done: 0, total: 1 }),
        "{e:?}"
    );
    assert_eq!(engine.graph_size(), size, "nothing was added");
    assert_eq!(
        engine.stats().failures,
        0,
        "a stopped query is not a failure"
    );
    // A stop that does not fire: answered, then stored.
    let answered = engine.query_path_until(&s, &t, &Stop::never()).unwrap();
    assert!(!answered.from_library, "the stopped queries stored nothing");
    assert!(engine.query_path(&s, &t).unwrap().from_library);
}

#[test]
fn a_query_cancelled_while_it_runs_stops() {
    use reach_core::stop::Stopped;
    // Edge checks at 0.1 mm / 0.1 mrad: the query runs long enough to be cancelled in the middle.
    let ws = workspace(&WALLED.replace(
        "seed = 3\n",
        "seed = 3\nmax_base_step = 0.0001\nmax_joint_step = 0.0001\nmax_edge_states = 1000000\n",
    ));
    let engine = Arc::new(Engine::open(Arc::clone(&ws), Arc::new(MemoryStore::new())).unwrap());
    engine.build(&mut |_| {}).unwrap();
    let (s, t) = (Point3::new(1.4, 0.8, 0.75), Point3::new(0.4, -1.5, 0.9));
    let stop = Stop::never();
    let canceller = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(100));
            stop.cancel();
        })
    };
    let r = engine.query_path_until(&s, &t, &stop);
    canceller.join().unwrap();
    assert!(
        matches!(
            r,
            Err(EngineError::Query(QueryError::Stopped(Stopped::Cancelled)))
        ),
        "{r:?}"
    );
    // The graph is whole (every node reachable from the others is still one piece or the
    // endpoints') and the library holds nothing.
    let key = PathKey::new(&s, &t).0;
    assert!(
        engine
            .store()
            .get_path(ws.signature(), &key)
            .unwrap()
            .is_none()
    );
    engine.with_graph(|g| {
        assert!(g.components() <= 3, "{} pieces", g.components());
    });
}
