//! Model-based property test of the [`Store`] trait, in sled's style: random sequences of
//! `put_path` / `get_path` / `path_count` / `paths` / `save_graph` / `load_graph` /
//! `stored_graph_signatures` / `flush` over three signatures (one a prefix of another) and a
//! small key space are run against both stores and against a `BTreeMap` model, every answer
//! compared with the model's. The sled store also gets random restarts (flush, drop, reopen on
//! the same directory), after which its whole contents must equal the model. The checker is
//! shown to reject deliberately wrong models (a put that does not replace, a restart that
//! loses the graphs, a count that ignores the signature), so a pass means something.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::collections::BTreeMap;
use std::path::PathBuf;

use proptest::prelude::*;
use proptest::test_runner::{RngAlgorithm, TestError, TestRng, TestRunner};
use reach_core::store::conformance::{SIG_A, SIG_B};
use reach_core::store::{MemoryStore, PathKey, Store, StoredPath};
use reach_store::SledStore;

/// The signatures: two full ones and a prefix of the first (scoping must keep them apart).
const SIGS: [&str; 3] = [SIG_A, SIG_B, "aaaa"];

/// The key space: equal ends, neighbours, negative and extreme coordinates (the byte encoding
/// must keep their order).
fn keys() -> [PathKey; 6] {
    [
        PathKey {
            a: [-5, 0, 3],
            b: [2, 2, 2],
        },
        PathKey {
            a: [0, 0, 0],
            b: [0, 0, 0],
        },
        PathKey {
            a: [0, 0, 0],
            b: [0, 0, 1],
        },
        PathKey {
            a: [1000, -1000, 5],
            b: [1000, 2, -7],
        },
        PathKey {
            a: [i64::MIN, 0, 0],
            b: [i64::MAX, -1, 0],
        },
        PathKey {
            a: [-1, -1, -1],
            b: [-1, -1, -1],
        },
    ]
}

/// One operation of a sequence.
#[derive(Debug, Clone)]
enum Op {
    Put(usize, usize, StoredPath),
    Get(usize, usize),
    Count(usize),
    Paths(usize),
    SaveGraph(usize, Vec<u8>),
    LoadGraph(usize),
    Signatures,
    Flush,
    /// Flush, drop the store, reopen it on the same directory (the sled store only).
    Restart,
}

/// A deliberately wrong model, to show the checker rejects it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Bug {
    /// A put under an existing key keeps the old path.
    PutKeepsFirst,
    /// A restart loses every graph.
    RestartForgetsGraphs,
    /// `path_count` counts the paths of every signature.
    CountIgnoresSignature,
}

/// What the store should hold.
#[derive(Debug, Default)]
struct Model {
    paths: BTreeMap<(usize, PathKey), StoredPath>,
    graphs: BTreeMap<String, Vec<u8>>,
    bug: Option<Bug>,
}

impl Model {
    fn put(&mut self, sig: usize, key: PathKey, path: StoredPath) {
        if self.bug == Some(Bug::PutKeepsFirst) && self.paths.contains_key(&(sig, key)) {
            return;
        }
        let _old = self.paths.insert((sig, key), path);
    }

    fn paths(&self, sig: usize) -> Vec<(PathKey, StoredPath)> {
        self.paths
            .iter()
            .filter(|((s, _), _)| *s == sig)
            .map(|((_, k), p)| (*k, p.clone()))
            .collect()
    }

    fn count(&self, sig: usize) -> usize {
        if self.bug == Some(Bug::CountIgnoresSignature) {
            return self.paths.len();
        }
        self.paths(sig).len()
    }

    fn restart(&mut self) {
        if self.bug == Some(Bug::RestartForgetsGraphs) {
            self.graphs.clear();
        }
    }
}

/// The store under test: in memory, or sled in a temporary directory that it can reopen.
enum Backend {
    Memory(MemoryStore),
    Sled {
        _dir: tempfile::TempDir,
        path: PathBuf,
        store: Option<SledStore>,
    },
}

impl Backend {
    fn memory() -> Backend {
        Backend::Memory(MemoryStore::new())
    }

    fn sled() -> Backend {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("db");
        let store = SledStore::open(&path).unwrap();
        Backend::Sled {
            _dir: dir,
            path,
            store: Some(store),
        }
    }

    fn store(&self) -> &dyn Store {
        match self {
            Backend::Memory(m) => m,
            Backend::Sled { store, .. } => store.as_ref().unwrap(),
        }
    }

    /// Flush, drop, reopen. Returns whether it restarted (the memory store cannot).
    fn restart(&mut self) -> Result<bool, String> {
        match self {
            Backend::Memory(_) => Ok(false),
            Backend::Sled { path, store, .. } => {
                let old = store.take().unwrap();
                old.flush()
                    .map_err(|e| format!("flush before restart: {e}"))?;
                drop(old);
                // SledStore::open waits up to 2 s for the lock the dropped store released.
                *store =
                    Some(SledStore::open(path).map_err(|e| format!("reopen after restart: {e}"))?);
                Ok(true)
            }
        }
    }
}

/// Compares every observable of the store with the model.
fn check_everything(model: &Model, store: &dyn Store, when: &str) -> Result<(), String> {
    let keys = keys();
    for (s, sig) in SIGS.iter().enumerate() {
        let listed = store
            .paths(sig)
            .map_err(|e| format!("{when}: paths: {e}"))?;
        let expect = model.paths(s);
        if listed != expect {
            return Err(format!(
                "{when}: paths({sig}) = {listed:?}, model {expect:?}"
            ));
        }
        let n = store.path_count(sig).map_err(|e| e.to_string())?;
        if n != model.count(s) {
            return Err(format!(
                "{when}: path_count({sig}) = {n}, model {}",
                model.count(s)
            ));
        }
        for key in &keys {
            let got = store.get_path(sig, key).map_err(|e| e.to_string())?;
            let want = model.paths.get(&(s, *key)).cloned();
            if got != want {
                return Err(format!(
                    "{when}: get_path({sig}, {key:?}) = {got:?}, model {want:?}"
                ));
            }
        }
        let graph = store.load_graph(sig).map_err(|e| e.to_string())?;
        if graph.as_ref() != model.graphs.get(*sig) {
            return Err(format!(
                "{when}: load_graph({sig}) = {:?} bytes, model {:?} bytes",
                graph.map(|g| g.len()),
                model.graphs.get(*sig).map(Vec::len)
            ));
        }
    }
    let sigs = store.stored_graph_signatures().map_err(|e| e.to_string())?;
    let expect: Vec<String> = model.graphs.keys().cloned().collect();
    if sigs != expect {
        return Err(format!(
            "{when}: stored_graph_signatures = {sigs:?}, model {expect:?}"
        ));
    }
    Ok(())
}

/// Runs `ops` on the backend and the model, comparing each answer; then compares everything.
/// `Err` names the first step where the store and the model disagree.
fn run(ops: &[Op], backend: &mut Backend, bug: Option<Bug>) -> Result<(), String> {
    let keys = keys();
    let mut model = Model {
        bug,
        ..Model::default()
    };
    for (step, op) in ops.iter().enumerate() {
        let store = backend.store();
        let at = format!("step {step} ({op:?})");
        let fail = |e: reach_core::store::StoreError| format!("{at}: {e}");
        match op {
            Op::Put(s, k, p) => {
                store.put_path(SIGS[*s], &keys[*k], p).map_err(fail)?;
                model.put(*s, keys[*k], p.clone());
            }
            Op::Get(s, k) => {
                let got = store.get_path(SIGS[*s], &keys[*k]).map_err(fail)?;
                let want = model.paths.get(&(*s, keys[*k]));
                if got.as_ref() != want {
                    return Err(format!("{at}: got {got:?}, model {want:?}"));
                }
            }
            Op::Count(s) => {
                let got = store.path_count(SIGS[*s]).map_err(fail)?;
                if got != model.count(*s) {
                    return Err(format!("{at}: got {got}, model {}", model.count(*s)));
                }
            }
            Op::Paths(s) => {
                let got = store.paths(SIGS[*s]).map_err(fail)?;
                let want = model.paths(*s);
                if got != want {
                    return Err(format!("{at}: got {got:?}, model {want:?}"));
                }
            }
            Op::SaveGraph(s, bytes) => {
                store.save_graph(SIGS[*s], bytes).map_err(fail)?;
                let _old = model.graphs.insert(SIGS[*s].to_owned(), bytes.clone());
            }
            Op::LoadGraph(s) => {
                let got = store.load_graph(SIGS[*s]).map_err(fail)?;
                let want = model.graphs.get(SIGS[*s]);
                if got.as_ref() != want {
                    return Err(format!(
                        "{at}: got {:?} bytes, model {:?} bytes",
                        got.map(|g| g.len()),
                        want.map(Vec::len)
                    ));
                }
            }
            Op::Signatures => {
                let got = store.stored_graph_signatures().map_err(fail)?;
                let want: Vec<String> = model.graphs.keys().cloned().collect();
                if got != want {
                    return Err(format!("{at}: got {got:?}, model {want:?}"));
                }
            }
            Op::Flush => store.flush().map_err(fail)?,
            Op::Restart => {
                if backend.restart().map_err(|e| format!("{at}: {e}"))? {
                    model.restart();
                    // Everything flushed before the restart is there, and nothing else.
                    check_everything(&model, backend.store(), &format!("after {at}"))?;
                }
            }
        }
    }
    check_everything(&model, backend.store(), "at the end")
}

/// A stored path from a few generated numbers (no NaN: paths compare by `==`).
fn stored_path() -> impl Strategy<Value = StoredPath> {
    (0usize..5, -1000i32..1000, 0u16..5000).prop_map(|(n, seed, cost)| StoredPath {
        path: (0..n)
            .map(|i| {
                (0..4)
                    .map(|j| f64::from(seed) * 1e-3 + (i * 4 + j) as f64 * 0.25)
                    .collect()
            })
            .collect(),
        cost: f64::from(cost) * 0.01,
        positions: (0..n)
            .map(|i| [i as f64 * 0.1, f64::from(seed) * 1e-3, -0.5])
            .collect(),
    })
}

/// A graph snapshot's bytes: mostly small, sometimes empty, now and then large (sled keeps
/// large values apart).
fn graph_bytes() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        8 => proptest::collection::vec(any::<u8>(), 0..48),
        1 => (any::<u8>(), 1usize..4).prop_map(|(b, k)| vec![b; k * 50_000]),
    ]
}

/// One operation; `restarts` says whether restarts are drawn.
fn op(restarts: bool) -> impl Strategy<Value = Op> {
    let s = 0..SIGS.len();
    let k = 0..keys().len();
    prop_oneof![
        6 => (s.clone(), k.clone(), stored_path()).prop_map(|(s, k, p)| Op::Put(s, k, p)),
        3 => (s.clone(), k).prop_map(|(s, k)| Op::Get(s, k)),
        2 => s.clone().prop_map(Op::Count),
        2 => s.clone().prop_map(Op::Paths),
        3 => (s.clone(), graph_bytes()).prop_map(|(s, b)| Op::SaveGraph(s, b)),
        2 => s.prop_map(Op::LoadGraph),
        1 => Just(Op::Signatures),
        1 => Just(Op::Flush),
        (if restarts { 2 } else { 0 }) => Just(Op::Restart),
    ]
}

fn ops(restarts: bool, len: std::ops::Range<usize>) -> impl Strategy<Value = Vec<Op>> {
    proptest::collection::vec(op(restarts), len)
}

/// `cases` cases, no regression files (a failure prints its shrunk sequence).
fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config(200))]

    #[test]
    fn the_memory_store_behaves_as_the_model(ops in ops(false, 1..60)) {
        let result = run(&ops, &mut Backend::memory(), None);
        prop_assert!(result.is_ok(), "{}", result.unwrap_err());
    }
}

proptest! {
    #![proptest_config(config(100))]

    #[test]
    fn the_sled_store_behaves_as_the_model_across_restarts(ops in ops(true, 1..50)) {
        let result = run(&ops, &mut Backend::sled(), None);
        prop_assert!(result.is_ok(), "{}", result.unwrap_err());
    }
}

/// Searches for a sequence on which the store and a wrong model disagree, with a fixed seed.
fn search_finds_the_bug(bug: Bug, sled: bool) -> String {
    let config = ProptestConfig {
        max_shrink_iters: 32,
        ..config(if sled { 40 } else { 200 })
    };
    let rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let mut runner = TestRunner::new_with_rng(config, rng);
    let result = runner.run(&ops(sled, 1..40), |ops| {
        let mut backend = if sled {
            Backend::sled()
        } else {
            Backend::memory()
        };
        run(&ops, &mut backend, Some(bug)).map_err(TestCaseError::fail)
    });
    match result {
        Err(TestError::Fail(why, ops)) => format!("{why} on {} operations", ops.len()),
        other => panic!("a model with {bug:?} was not rejected: {other:?}"),
    }
}

#[test]
fn the_checker_rejects_wrong_models() {
    // Hand-written sequences, one per bug: the store is right, the model wrong.
    let p = |n| StoredPath {
        path: vec![vec![f64::from(n); 4]],
        cost: f64::from(n),
        positions: vec![[0.0; 3]],
    };
    let replace = [Op::Put(0, 0, p(1)), Op::Put(0, 0, p(2)), Op::Get(0, 0)];
    let e = run(&replace, &mut Backend::memory(), Some(Bug::PutKeepsFirst)).unwrap_err();
    assert!(e.contains("step 2"), "{e}");
    let count = [Op::Put(0, 1, p(1)), Op::Put(2, 1, p(1)), Op::Count(2)];
    let e = run(
        &count,
        &mut Backend::memory(),
        Some(Bug::CountIgnoresSignature),
    )
    .unwrap_err();
    assert!(e.contains("step 2"), "{e}");
    let restart = [Op::SaveGraph(1, b"snapshot".to_vec()), Op::Restart];
    let e = run(
        &restart,
        &mut Backend::sled(),
        Some(Bug::RestartForgetsGraphs),
    )
    .unwrap_err();
    assert!(e.contains("after step 1"), "{e}");
    // The right model passes the same sequences.
    for ops in [&replace[..], &count[..]] {
        run(ops, &mut Backend::memory(), None).unwrap();
    }
    run(&restart, &mut Backend::sled(), None).unwrap();

    // And the random search reaches each bug by itself.
    for (bug, sled) in [
        (Bug::PutKeepsFirst, false),
        (Bug::CountIgnoresSignature, false),
        (Bug::RestartForgetsGraphs, true),
    ] {
        let found = search_finds_the_bug(bug, sled);
        eprintln!("{bug:?} rejected: {found}");
    }
}
