//! The engine's own stop path and the graph's Gaussian enhancement, on scenarios written to a
//! temporary directory and loaded with `Workspace::load`:
//!
//! - a heuristic request of many pairs given a `Stop` that has already fired (deadline past, or
//!   cancelled) fails with `Deadline` / `Cancelled` after 0 pairs and leaves the graph and the
//!   library as they were; the same request without a stop answers every pair;
//! - a deadline that passes while such a request runs stops it part-way (`Deadline { done,
//!   total }`, `done < total`), nothing changes after the call returned, the pairs answered
//!   before the stop are in the library with the answers an unstopped engine gives, and the
//!   pair it stopped in is not;
//! - queries that need it enhance (detours off, so every enhanced node comes from Gaussian
//!   enhancement): `GraphCounters::nodes_enhanced` moves, the graph holds valid nodes of origin
//!   `Enhanced`, and on a sparser graph a node is replaced (`nodes_replaced`); with
//!   `enhance_rounds = 0` (the only change) the same queries enhance and replace nothing;
//! - with `Durability::Acknowledged` a path and a heuristic request return only once their
//!   answers are on a store that tells written from flushed records (one flush for many pairs);
//!   with `Durability::Periodic` they return before, and the engine flushes nothing itself;
//! - under a node cap (`GraphLimits::max_nodes`) the graph never holds more nodes after a query,
//!   evicts only what queries added (a build node leaves only by repair) and still answers with
//!   collision-free paths, where the same questions without a cap take it past the cap; under a
//!   library cap the store never holds more paths, the path asked again and again stays and the
//!   oldest others go, where without a cap nothing is evicted.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Point3;
use reach_core::engine::{Durability, EngineError, EngineLimits, HeuristicAnswer};
use reach_core::graph::{GraphCounters, GraphLimits, NodeOrigin};
use reach_core::stop::Stop;
use reach_core::store::{MemoryStore, PathKey, Store, StoreError, StoredPath};
use reach_core::{Engine, Workspace};
use robots::FkState;
use robots::collision::in_collision;

/// Two tables with a wall between them (as the server's graph tests): the straight base motion
/// from one table to the other crosses the wall. `{robot}` and `{graph}` are filled in.
const WALLED: &str = r#"
robot = "{robot}"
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
seed = 3
{graph}
"#;

/// The walled scenario with extra `[graph]` lines, written to a file and loaded from it.
fn workspace(graph: &str) -> Arc<Workspace> {
    let dir = tempfile::tempdir().unwrap();
    let robot = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/pr2");
    let text = WALLED
        .replace("{robot}", &robot.display().to_string())
        .replace("{graph}", graph);
    let file = dir.path().join("walled.toml");
    std::fs::write(&file, text).unwrap();
    Arc::new(Workspace::load(&file).unwrap())
}

fn built_engine(ws: &Arc<Workspace>) -> Engine {
    let engine = Engine::open(Arc::clone(ws), Arc::new(MemoryStore::new())).unwrap();
    engine.build(&mut |_| {}).unwrap();
    engine
}

/// End-effector points on both tables, either side of the wall, behind it and beside it.
fn points() -> Vec<Point3<f64>> {
    vec![
        Point3::new(1.4, 0.8, 0.75),
        Point3::new(1.8, 1.2, 0.9),
        Point3::new(1.4, -0.8, 0.75),
        Point3::new(1.9, -1.3, 0.85),
        Point3::new(0.4, 0.5, 1.0),
        Point3::new(0.4, -1.5, 0.9),
        Point3::new(1.25, 0.1, 0.9),
        Point3::new(1.25, -0.1, 0.9),
    ]
}

/// Every pair of distinct points once (no pair is another turned round): 28 questions.
fn pairs() -> Vec<(Point3<f64>, Point3<f64>)> {
    let p = points();
    let mut out = Vec::new();
    for (i, a) in p.iter().enumerate() {
        for b in &p[i + 1..] {
            out.push((*a, *b));
        }
    }
    out
}

/// What the engine's graph and library hold, to see that nothing changed.
#[derive(Debug, PartialEq)]
struct Held {
    size: (usize, usize),
    counters: GraphCounters,
    paths: usize,
}

fn held(engine: &Engine) -> Held {
    let stats = engine.stats();
    Held {
        size: engine.graph_size(),
        counters: stats.graph,
        paths: engine
            .store()
            .path_count(engine.workspace().signature())
            .unwrap(),
    }
}

#[test]
fn a_stop_that_has_fired_answers_no_pair_and_changes_nothing() {
    let ws = workspace("n_nodes = 200\n");
    let engine = built_engine(&ws);
    let pairs = pairs();
    let total = pairs.len();
    let before = held(&engine);
    assert_eq!(before.paths, 0);

    let past = Stop::at(Some(Instant::now() - Duration::from_millis(1)));
    let e = engine.heuristic_until(&pairs, &past).unwrap_err();
    assert!(
        matches!(e, EngineError::Deadline { done: 0, total: t } if t == total),
        "{e:?}"
    );
    assert!(
        e.to_string().contains(&format!("0 of {total} pairs")),
        "{e}"
    );
    // The plain deadline form takes the same path.
    let e = engine
        .heuristic(&pairs, Some(Instant::now() - Duration::from_secs(1)))
        .unwrap_err();
    assert!(matches!(e, EngineError::Deadline { done: 0, .. }), "{e:?}");
    let cancelled = Stop::at(Some(Instant::now() + Duration::from_secs(3600)));
    cancelled.cancel();
    let e = engine.heuristic_until(&pairs, &cancelled).unwrap_err();
    assert!(
        matches!(e, EngineError::Cancelled { done: 0, total: t } if t == total),
        "{e:?}"
    );
    assert_eq!(
        held(&engine),
        before,
        "a fired stop asked nothing of the graph"
    );
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(held(&engine), before, "and nothing happened after the call");
    assert_eq!(
        engine.stats().failures,
        0,
        "a stopped request is not a failure"
    );

    // The same request without a stop: every pair answered, finite or with a reason, and the
    // graph did work for it.
    let answers = engine.heuristic_until(&pairs, &Stop::never()).unwrap();
    assert_eq!(answers.len(), total);
    let answered = answers.iter().filter(|a| a.cost.is_finite()).count();
    assert!(answered >= total / 2, "{answered} of {total}: {answers:?}");
    for a in &answers {
        assert_eq!(a.cost.is_finite(), a.reason.is_empty(), "{a:?}");
        assert!(
            !a.from_library,
            "nothing was stored by the stopped requests: {a:?}"
        );
    }
    let after = held(&engine);
    assert_eq!(
        after.counters.queries,
        before.counters.queries + total as u64
    );
    assert_eq!(after.paths, answered);
}

#[test]
fn a_deadline_passing_mid_request_stops_it_and_keeps_what_was_answered() {
    // Edge checks ten times finer than the default, so that a request takes long enough to be
    // stopped in the middle.
    let fine = "n_nodes = 200\nmax_base_step = 0.0005\nmax_joint_step = 0.001\n";
    let ws = workspace(fine);
    let pairs = pairs();
    let total = pairs.len();

    // An unstopped engine's answers, and how long they took.
    let twin = built_engine(&ws);
    let t0 = Instant::now();
    let reference: Vec<HeuristicAnswer> = twin.heuristic_until(&pairs, &Stop::never()).unwrap();
    let took = t0.elapsed();
    assert_eq!(reference.len(), total);

    // The same request on a fresh engine (the same graph: builds are deterministic), with a
    // quarter of that time.
    let engine = built_engine(&ws);
    let stop = Stop::at(Some(Instant::now() + took / 4));
    let e = engine.heuristic_until(&pairs, &stop).unwrap_err();
    let EngineError::Deadline { done, total: t } = e else {
        panic!("expected Deadline, got {e:?} (the full request took {took:?})");
    };
    assert_eq!(t, total);
    assert!(done < total, "{done} of {total}");

    // Nothing goes on after the call returned.
    let after = held(&engine);
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(held(&engine), after);
    // At most the pairs answered before the stop are stored (unreachable ones are not).
    let answered_before = reference[..done]
        .iter()
        .filter(|a| a.cost.is_finite())
        .count();
    assert_eq!(after.paths, answered_before, "{done} pairs done");

    // Asked again without a stop: the pairs done come from the library with the unstopped
    // engine's answers; the pair it stopped in was not stored.
    let again = engine.heuristic_until(&pairs, &Stop::never()).unwrap();
    assert_eq!(again.len(), total);
    for (i, (a, r)) in again.iter().zip(&reference).enumerate().take(done) {
        if r.cost.is_finite() {
            assert!(a.from_library, "pair {i}: {a:?}");
            assert_eq!(a.cost, r.cost, "pair {i}");
        } else {
            assert!(!a.from_library, "pair {i}: {a:?}");
        }
    }
    assert!(
        !again[done].from_library,
        "the pair stopped in: {:?}",
        again[done]
    );
    eprintln!(
        "stopped after {done} of {total} pairs ({:?} of {took:?})",
        took / 4
    );
}

/// Runs every pair through a fresh engine; returns its counters and its graph's nodes.
fn enhance_run(ws: &Arc<Workspace>) -> (GraphCounters, Vec<reach_core::graph::Node>, usize) {
    let engine = built_engine(ws);
    let answers = engine.heuristic_until(&pairs(), &Stop::never()).unwrap();
    let stats = engine.stats();
    let snap = engine.snapshot();
    assert_eq!(stats.graph, snap.counters);
    // Every node left is valid, enhanced ones included: it reaches its point, collides with
    // nothing and is joined to the graph.
    let model = ws.model();
    let mut state = FkState::new(model);
    for n in &snap.nodes {
        state.update(model, &n.q);
        let reached = state.ee_position(model);
        assert!(
            (reached - Point3::from(n.position)).norm() < 1.5e-3,
            "{:?} node {} reaches {reached}, not {:?}",
            n.origin,
            n.id,
            n.position
        );
        assert!(
            !in_collision(model, &mut state, ws.world()),
            "{:?} node {} collides",
            n.origin,
            n.id
        );
        assert!(ws.params().contains(&Point3::from(n.position)));
        if n.origin == NodeOrigin::Enhanced {
            assert!(
                snap.edges.iter().any(|(a, b, _)| *a == n.id || *b == n.id),
                "enhanced node {} has no edge",
                n.id
            );
        }
    }
    let answered = answers.iter().filter(|a| a.cost.is_finite()).count();
    (stats.graph, snap.nodes, answered)
}

fn enhanced(nodes: &[reach_core::graph::Node]) -> usize {
    nodes
        .iter()
        .filter(|n| n.origin == NodeOrigin::Enhanced)
        .count()
}

#[test]
fn queries_enhance_and_replace_unless_enhancement_is_off() {
    // Detours round colliding edges off (bridge_samples = 0): every enhanced node then comes
    // from Gaussian enhancement around a node that could not connect.
    for (graph, replaces) in [
        // The default density (200 nodes, k = 16): some nodes round the wall cannot connect.
        ("n_nodes = 200\nbridge_samples = 0\n", false),
        // A sparser graph (100 nodes, k = 8): a node also loses every edge and is replaced.
        (
            "n_nodes = 100\nbridge_samples = 0\nk = 8\nk_max = 10\nk_step = 1\n",
            true,
        ),
    ] {
        let (on, nodes, answered) = enhance_run(&workspace(graph));
        eprintln!("{graph:?}: {on:?}, {} enhanced nodes", enhanced(&nodes));
        assert!(answered > 0, "{graph:?}");
        assert!(on.nodes_enhanced > 0, "{graph:?}: {on:?}");
        let left = enhanced(&nodes);
        assert!(left > 0, "{graph:?}: no node of origin Enhanced ({on:?})");
        assert!(left as u64 <= on.nodes_enhanced, "{left} vs {on:?}");
        // A replacement is an enhancement that takes the place of a removed node.
        assert!(on.nodes_replaced <= on.nodes_enhanced, "{on:?}");
        assert!(on.nodes_replaced <= on.nodes_removed, "{on:?}");
        if replaces {
            assert!(on.nodes_replaced > 0, "{graph:?}: {on:?}");
        }

        // The same workspace with enhancement off, and nothing else changed.
        let (off, nodes, _) = enhance_run(&workspace(&format!("{graph}enhance_rounds = 0\n")));
        eprintln!("{graph:?} with enhance_rounds = 0: {off:?}");
        assert_eq!(off.nodes_enhanced, 0, "{graph:?}: {off:?}");
        assert_eq!(off.nodes_replaced, 0, "{graph:?}: {off:?}");
        assert_eq!(enhanced(&nodes), 0, "{graph:?}");
        assert_eq!(off.queries, on.queries);
    }
}

/// A store that tells written records from durable ones, as a disk would: `flush` makes
/// everything written so far durable, and counts.
#[derive(Debug, Default)]
struct Disk {
    memory: MemoryStore,
    written: std::sync::Mutex<Vec<[u8; 48]>>,
    durable: std::sync::Mutex<std::collections::HashSet<[u8; 48]>>,
    flushes: std::sync::atomic::AtomicUsize,
}

impl Disk {
    fn is_durable(&self, a: &Point3<f64>, b: &Point3<f64>) -> bool {
        let (key, _) = PathKey::new(a, b);
        self.durable.lock().unwrap().contains(&key.to_bytes())
    }
}

impl Store for Disk {
    fn get_path(&self, sig: &str, key: &PathKey) -> Result<Option<StoredPath>, StoreError> {
        self.memory.get_path(sig, key)
    }
    fn put_path(&self, sig: &str, key: &PathKey, path: &StoredPath) -> Result<(), StoreError> {
        self.memory.put_path(sig, key, path)?;
        self.written.lock().unwrap().push(key.to_bytes());
        Ok(())
    }
    fn remove_paths(&self, sig: &str, keys: &[PathKey]) -> Result<usize, StoreError> {
        self.memory.remove_paths(sig, keys)
    }
    fn path_count(&self, sig: &str) -> Result<usize, StoreError> {
        self.memory.path_count(sig)
    }
    fn paths(&self, sig: &str) -> Result<Vec<(PathKey, StoredPath)>, StoreError> {
        self.memory.paths(sig)
    }
    fn save_graph(&self, sig: &str, bytes: &[u8]) -> Result<(), StoreError> {
        self.memory.save_graph(sig, bytes)
    }
    fn load_graph(&self, sig: &str) -> Result<Option<Vec<u8>>, StoreError> {
        self.memory.load_graph(sig)
    }
    fn stored_graph_signatures(&self) -> Result<Vec<String>, StoreError> {
        self.memory.stored_graph_signatures()
    }
    fn flush(&self) -> Result<(), StoreError> {
        let written = std::mem::take(&mut *self.written.lock().unwrap());
        self.durable.lock().unwrap().extend(written);
        self.flushes
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        Ok(())
    }
}

#[test]
fn acknowledged_answers_are_durable_when_returned_and_periodic_ones_are_not() {
    let ws = workspace("");
    for durability in [Durability::Acknowledged, Durability::Periodic] {
        let disk = Arc::new(Disk::default());
        let engine = Engine::open(Arc::clone(&ws), Arc::clone(&disk) as Arc<dyn Store>)
            .unwrap()
            .with_durability(durability);
        engine.build(&mut |_| {}).unwrap();
        let flushes = || disk.flushes.load(std::sync::atomic::Ordering::SeqCst);
        let before = flushes();
        let p = points();
        let answered = engine.query_path(&p[0], &p[1]).is_ok();
        assert!(answered, "{durability:?}: a path across one table");
        let durable = disk.is_durable(&p[0], &p[1]);
        // Asked again: a library answer, durable already, so no further flush.
        let again = engine.query_path(&p[0], &p[1]).unwrap();
        assert!(again.from_library);
        // Many pairs: one flush when they are answered, not one a pair.
        let heuristic = engine.heuristic(&pairs(), None).unwrap();
        let solved: Vec<_> = pairs()
            .into_iter()
            .zip(&heuristic)
            .filter(|(_, h)| h.cost.is_finite())
            .map(|(pair, _)| pair)
            .collect();
        assert!(solved.len() > 3, "{durability:?}: {heuristic:?}");
        let all_durable = solved.iter().all(|(a, b)| disk.is_durable(a, b));
        match durability {
            Durability::Acknowledged => {
                assert!(durable, "a path was returned before it was on disk");
                assert!(
                    all_durable,
                    "heuristic answers returned before they were on disk"
                );
                // One for the path, at most one more for the heuristic's new answers.
                assert!(flushes() - before <= 2, "{} flushes", flushes() - before);
            }
            Durability::Periodic => {
                // The caller flushes: nothing is durable yet, and nothing flushed.
                assert!(!durable && !all_durable);
                assert_eq!(flushes(), before);
            }
        }
    }
}

/// Points on the two tables, on a grid, each a new question's end: `n` pairs, none asked twice.
fn many_pairs(n: usize) -> Vec<(Point3<f64>, Point3<f64>)> {
    let grid: Vec<Point3<f64>> = (0..6)
        .flat_map(|i| {
            (0..5).map(move |j| {
                let y = if j % 2 == 0 { 0.7 } else { -0.7 };
                Point3::new(
                    1.3 + 0.1 * f64::from(i),
                    y + 0.12 * f64::from(j) - 0.24,
                    0.8,
                )
            })
        })
        .collect();
    (0..n)
        .map(|k| (grid[k % grid.len()], grid[(7 * k + 3) % grid.len()]))
        .filter(|(a, b)| a != b)
        .collect()
}

/// Runs `pairs` on an engine with `limits`; returns the engine, the ids of the build's nodes,
/// the largest node count seen after any query, and the answered paths.
fn capped_run(
    ws: &Arc<Workspace>,
    limits: EngineLimits,
    pairs: &[(Point3<f64>, Point3<f64>)],
) -> (Engine, Vec<u32>, usize, Vec<Vec<Vec<f64>>>) {
    let engine = built_engine(ws).with_limits(limits).unwrap();
    let build_ids: Vec<u32> = engine.snapshot().nodes.iter().map(|n| n.id).collect();
    let mut most = 0;
    let mut paths = Vec::new();
    for (a, b) in pairs {
        if let Ok(r) = engine.query_path(a, b) {
            paths.push(r.path);
        }
        most = most.max(engine.graph_size().0);
    }
    (engine, build_ids, most, paths)
}

#[test]
fn a_node_cap_bounds_the_graph_evicting_only_what_queries_added() {
    let ws = workspace("n_nodes = 120");
    let built = built_engine(&ws).graph_size().0;
    let cap = built + 12;
    let pairs = many_pairs(40);
    // Without a cap every endpoint stays: the same questions take the graph past the cap.
    let (free, _, free_most, _) = capped_run(&ws, EngineLimits::default(), &pairs);
    assert!(
        free_most > cap + 20,
        "uncapped, the graph grew only to {free_most} nodes (cap {cap}): the test asks too little"
    );
    assert_eq!(free.stats().graph.nodes_evicted, 0);

    let limits = EngineLimits {
        graph: GraphLimits {
            max_nodes: Some(cap),
            ..GraphLimits::default()
        },
        max_library_paths: None,
    };
    let (engine, build_ids, most, paths) = capped_run(&ws, limits, &pairs);
    assert!(
        most <= cap,
        "the graph reached {most} nodes over its cap of {cap}"
    );
    let stats = engine.stats();
    assert!(stats.graph.nodes_evicted > 20, "{:?}", stats.graph);
    // A build node leaves only by repair (counted as removed or replaced), never by eviction.
    let now: std::collections::HashSet<u32> =
        engine.snapshot().nodes.iter().map(|n| n.id).collect();
    let gone = build_ids.iter().filter(|id| !now.contains(id)).count() as u64;
    assert!(
        gone <= stats.graph.nodes_removed,
        "{gone} build nodes gone, {} removed by repair",
        stats.graph.nodes_removed
    );
    // Answers under the cap are still whole, collision-free paths.
    assert!(
        paths.len() > pairs.len() / 2,
        "{} of {} answered",
        paths.len(),
        pairs.len()
    );
    let density = robots::PathDensity {
        linear: 0.005,
        angular: 0.01,
    };
    for p in &paths {
        robots::check_path(ws.model(), ws.world(), p, density, |_| None).unwrap();
    }
}

#[test]
fn a_library_cap_keeps_the_most_recently_answered_paths() {
    let ws = workspace("n_nodes = 120");
    let cap = 10;
    let limits = EngineLimits {
        graph: GraphLimits::default(),
        max_library_paths: Some(cap),
    };
    let engine = built_engine(&ws).with_limits(limits).unwrap();
    let sig = ws.signature().to_owned();
    let pairs = many_pairs(30);
    let mut answered = Vec::new();
    for (a, b) in &pairs {
        if engine.query_path(a, b).is_ok() {
            answered.push((*a, *b));
            // A library answer counts as a use: the first pair stays the freshest.
            let first = answered[0];
            assert!(engine.query_path(&first.0, &first.1).unwrap().from_library);
        }
        let n = engine.store().path_count(&sig).unwrap();
        assert!(n <= cap, "{n} paths stored, cap {cap}");
    }
    assert!(answered.len() > 2 * cap, "{} answered", answered.len());
    let stats = engine.stats();
    assert!(stats.library_evicted as usize >= answered.len() - cap);
    // The pair asked again and again stayed; the oldest others went (asked again, the graph
    // answers them).
    let stored = |(a, b): (Point3<f64>, Point3<f64>)| {
        let (key, _) = PathKey::new(&a, &b);
        engine.store().get_path(&sig, &key).unwrap().is_some()
    };
    assert!(stored(answered[0]));
    assert!(!stored(answered[1]));
    assert!(stored(*answered.last().unwrap()));
    // Without a cap, nothing is evicted.
    let free = built_engine(&ws);
    // (Distinct questions: a pair and the same pair turned round share one record.)
    let solved = answered
        .iter()
        .filter(|(a, b)| free.query_path(a, b).is_ok())
        .map(|(a, b)| PathKey::new(a, b).0.to_bytes())
        .collect::<std::collections::HashSet<_>>()
        .len();
    assert!(solved > cap, "{solved} answered without a cap");
    assert_eq!(free.store().path_count(&sig).unwrap(), solved);
    assert_eq!(free.stats().library_evicted, 0);
}
