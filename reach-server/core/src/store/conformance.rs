//! Behaviour every [`Store`] implementation must show, as checks that panic on the first
//! difference: the in-memory and the sled store's tests both run them.

#![allow(clippy::unwrap_used)]

use nalgebra::Point3;

use super::{PathKey, Store, StoredPath};

/// A workspace signature.
pub const SIG_A: &str = "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa";
/// Another workspace signature.
pub const SIG_B: &str = "bbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbb";

/// A point, metres.
pub fn p(x: f64, y: f64, z: f64) -> Point3<f64> {
    Point3::new(x, y, z)
}

/// A stored path of `n` states.
pub fn sample_path(n: usize) -> StoredPath {
    StoredPath {
        path: (0..n)
            .map(|i| vec![i as f64, 0.5 * i as f64, -1.0])
            .collect(),
        cost: 1.25 * n as f64,
        positions: (0..n).map(|i| [i as f64 * 0.1, 0.2, 0.3]).collect(),
    }
}

/// A library key.
pub fn sample_key() -> PathKey {
    PathKey::new(&p(0.1, 0.2, 0.3), &p(0.5, -0.2, 0.9)).0
}

/// Paths: absent, stored, replaced, listed in key order.
pub fn check_round_trip(store: &dyn Store) {
    let key = sample_key();
    assert_eq!(store.get_path(SIG_A, &key).unwrap(), None);
    assert_eq!(store.path_count(SIG_A).unwrap(), 0);
    let sp = sample_path(4);
    store.put_path(SIG_A, &key, &sp).unwrap();
    assert_eq!(store.get_path(SIG_A, &key).unwrap(), Some(sp.clone()));
    assert_eq!(store.path_count(SIG_A).unwrap(), 1);
    // Replacing keeps one record.
    let sp2 = sample_path(7);
    store.put_path(SIG_A, &key, &sp2).unwrap();
    assert_eq!(store.get_path(SIG_A, &key).unwrap(), Some(sp2.clone()));
    assert_eq!(store.path_count(SIG_A).unwrap(), 1);
    // An empty path survives too.
    let (k_empty, _) = PathKey::new(&p(-1.0, 0.0, 0.0), &p(-1.0, 0.0, 0.0));
    let empty = StoredPath {
        path: vec![],
        cost: 0.0,
        positions: vec![],
    };
    store.put_path(SIG_A, &k_empty, &empty).unwrap();
    let all = store.paths(SIG_A).unwrap();
    assert_eq!(all, vec![(k_empty, empty), (key, sp2)], "sorted by key");
    store.flush().unwrap();
}

/// One signature never sees another's records, prefixes and separators included.
pub fn check_signature_scoping(store: &dyn Store) {
    let key = sample_key();
    store.put_path(SIG_A, &key, &sample_path(3)).unwrap();
    assert_eq!(store.get_path(SIG_B, &key).unwrap(), None);
    assert_eq!(store.path_count(SIG_B).unwrap(), 0);
    assert!(store.paths(SIG_B).unwrap().is_empty());
    // A signature that is a prefix of another, and one that contains the separator, stay
    // apart.
    store.put_path("ab", &key, &sample_path(2)).unwrap();
    store.put_path("a", &key, &sample_path(1)).unwrap();
    store.put_path("a/b", &key, &sample_path(5)).unwrap();
    assert_eq!(store.path_count("a").unwrap(), 1);
    assert_eq!(store.paths("a").unwrap()[0].1, sample_path(1));
    assert_eq!(store.get_path("a", &key).unwrap(), Some(sample_path(1)));
    assert_eq!(store.path_count(SIG_A).unwrap(), 1);
    assert_eq!(store.path_count(SIG_B).unwrap(), 0);
}

/// Graphs: absent, saved, replaced, listed by signature; an empty snapshot is one.
pub fn check_graphs(store: &dyn Store) {
    assert_eq!(store.load_graph(SIG_A).unwrap(), None);
    assert!(store.stored_graph_signatures().unwrap().is_empty());
    store.save_graph(SIG_A, b"graph one").unwrap();
    store.save_graph(SIG_A, b"graph two").unwrap();
    assert_eq!(
        store.load_graph(SIG_A).unwrap().as_deref(),
        Some(&b"graph two"[..])
    );
    assert_eq!(store.load_graph(SIG_B).unwrap(), None);
    assert_eq!(
        store.stored_graph_signatures().unwrap(),
        vec![SIG_A.to_owned()]
    );
    // An empty snapshot is a snapshot, not "none".
    store.save_graph(SIG_B, b"").unwrap();
    assert_eq!(store.load_graph(SIG_B).unwrap(), Some(vec![]));
    assert_eq!(
        store.stored_graph_signatures().unwrap(),
        vec![SIG_A.to_owned(), SIG_B.to_owned()]
    );
}

/// Removal: only the named keys of the named signature go; absent keys are skipped and not
/// counted.
pub fn check_removal(store: &dyn Store) {
    let keys: Vec<PathKey> = (0..4)
        .map(|i| PathKey::new(&p(0.1 * f64::from(i), 0.2, 0.3), &p(0.5, -0.2, 0.9)).0)
        .collect();
    for k in &keys {
        store.put_path(SIG_A, k, &sample_path(3)).unwrap();
        store.put_path(SIG_B, k, &sample_path(2)).unwrap();
    }
    let absent = PathKey::new(&p(-1.0, -1.0, 0.5), &p(1.0, 1.0, 0.5)).0;
    let removed = store
        .remove_paths(SIG_A, &[keys[1], keys[3], absent])
        .unwrap();
    assert_eq!(removed, 2, "the two present keys, not the absent one");
    assert_eq!(store.path_count(SIG_A).unwrap(), 2);
    assert_eq!(store.get_path(SIG_A, &keys[1]).unwrap(), None);
    assert_eq!(
        store.get_path(SIG_A, &keys[0]).unwrap(),
        Some(sample_path(3))
    );
    assert_eq!(
        store.path_count(SIG_B).unwrap(),
        4,
        "another signature keeps its paths"
    );
    assert_eq!(store.remove_paths(SIG_A, &[keys[1]]).unwrap(), 0);
    store.flush().unwrap();
}
