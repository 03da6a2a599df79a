//! The solution library and graph store.
//!
//! Two kinds of record live here, both scoped by the workspace signature (a hex string that
//! names a robot + static world):
//!
//! - **Paths**: solved start -> goal end-effector motions, keyed by the two end points quantised
//!   to [`KEY_RESOLUTION`] and sorted ([`PathKey`]), so a question asked either way round finds the
//!   same record ([`StoredPath::reversed`] turns it around).
//! - **Graphs**: one encoded snapshot of the reachability graph per signature.
//!
//! Everything is behind the [`Store`] trait. This crate has the in-memory one ([`MemoryStore`]);
//! the sled one is `reach_store::SledStore`, the only code in the workspace that touches sled.
//! Both keep the very same encoded bytes ([`records`]), so both fail and succeed alike.
//!
//! # Record layout
//!
//! Every stored value is `magic (4 bytes) + FORMAT_VERSION (u32 LE) + postcard payload +
//! blake3(everything before)[..16]`. Decoding checks length, magic and checksum (a failure is
//! [`StoreError::Corrupt`]), then the version. A path record of another version is reported as
//! [`StoreError::Corrupt`] (paths are re-solved on demand); a graph record of another version, or
//! one whose embedded signature is not the requested one, is [`StoreError::Mismatch`].
//!

pub mod conformance;
pub mod records;

use std::collections::BTreeMap;
use std::sync::{Mutex, MutexGuard, PoisonError};

use nalgebra::Point3;

use records::{KEY_LEN, decode_entry, decode_graph, decode_path, encode_graph, encode_path};
use records::{belongs, path_db_key, path_prefix};

/// Quantisation step of library keys, metres (1 mm).
pub const KEY_RESOLUTION: f64 = 0.001;

/// Library key of a path: both end points quantised to millimetre integers, `a <= b`
/// lexicographically.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub struct PathKey {
    /// The smaller end point, millimetres.
    pub a: [i64; 3],
    /// The larger end point, millimetres.
    pub b: [i64; 3],
}

/// Quantises one coordinate (metres) to the nearest multiple of [`KEY_RESOLUTION`].
///
/// NaN maps to 0 and out-of-range values saturate (the semantics of `as i64`).
fn quantise(x: f64) -> i64 {
    (x / KEY_RESOLUTION).round() as i64
}

/// Quantises a point to millimetre integers.
fn quantise_point(p: &Point3<f64>) -> [i64; 3] {
    [quantise(p.x), quantise(p.y), quantise(p.z)]
}

/// De-quantises millimetre integers to a point in metres.
fn dequantise_point(q: &[i64; 3]) -> Point3<f64> {
    Point3::new(
        q[0] as f64 * KEY_RESOLUTION,
        q[1] as f64 * KEY_RESOLUTION,
        q[2] as f64 * KEY_RESOLUTION,
    )
}

/// Order-preserving encoding of an i64: flip the sign bit, big-endian.
fn i64_to_ordered(v: i64) -> [u8; 8] {
    ((v as u64) ^ (1 << 63)).to_be_bytes()
}

/// Inverse of [`i64_to_ordered`].
fn i64_from_ordered(b: [u8; 8]) -> i64 {
    (u64::from_be_bytes(b) ^ (1 << 63)) as i64
}

impl PathKey {
    /// Quantises both points (round to nearest mm) and sorts them. Returns the key and whether the
    /// question was asked backwards (start quantised > goal quantised), i.e. whether the stored
    /// path (which runs a -> b) must be reversed to answer start -> goal.
    ///
    /// Non-finite coordinates do not fail: NaN quantises to 0 and infinities saturate, so callers
    /// should reject them before asking.
    pub fn new(start: &Point3<f64>, goal: &Point3<f64>) -> (PathKey, bool) {
        let s = quantise_point(start);
        let g = quantise_point(goal);
        if s > g {
            (PathKey { a: g, b: s }, true)
        } else {
            (PathKey { a: s, b: g }, false)
        }
    }

    /// Fixed-width big-endian byte encoding used as the sled key (after the signature prefix);
    /// order-preserving: `k1 < k2` exactly when `k1.to_bytes() < k2.to_bytes()`.
    pub fn to_bytes(&self) -> [u8; 48] {
        let mut out = [0_u8; KEY_LEN];
        for (chunk, v) in out
            .chunks_exact_mut(8)
            .zip(self.a.iter().chain(self.b.iter()))
        {
            chunk.copy_from_slice(&i64_to_ordered(*v));
        }
        out
    }

    /// Decodes [`PathKey::to_bytes`]. `None` if `b` is not exactly 48 bytes or the decoded key
    /// breaks the `a <= b` invariant.
    pub fn from_bytes(b: &[u8]) -> Option<PathKey> {
        if b.len() != KEY_LEN {
            return None;
        }
        let mut vals = [0_i64; 6];
        for (v, chunk) in vals.iter_mut().zip(b.chunks_exact(8)) {
            let mut word = [0_u8; 8];
            word.copy_from_slice(chunk);
            *v = i64_from_ordered(word);
        }
        let key = PathKey {
            a: [vals[0], vals[1], vals[2]],
            b: [vals[3], vals[4], vals[5]],
        };
        (key.a <= key.b).then_some(key)
    }

    /// The de-quantised `a` end point, metres.
    pub fn start_point(&self) -> Point3<f64> {
        dequantise_point(&self.a)
    }

    /// The de-quantised `b` end point, metres.
    pub fn goal_point(&self) -> Point3<f64> {
        dequantise_point(&self.b)
    }

    /// Human-readable name of the key for error messages: hex bytes and the millimetre points.
    fn describe(&self) -> String {
        format!(
            "{} ({:?} -> {:?} mm)",
            hex::encode(self.to_bytes()),
            self.a,
            self.b
        )
    }
}

/// A solved path stored in the library.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StoredPath {
    /// Configurations from key.a's end to key.b's end.
    pub path: Vec<Vec<f64>>,
    /// Eq. 3 cost of the path.
    pub cost: f64,
    /// End-effector positions of each configuration (same length as path).
    pub positions: Vec<[f64; 3]>,
}

impl StoredPath {
    /// The same path run the other way (configs and positions reversed, same cost).
    pub fn reversed(&self) -> StoredPath {
        StoredPath {
            path: self.path.iter().rev().cloned().collect(),
            cost: self.cost,
            positions: self.positions.iter().rev().copied().collect(),
        }
    }
}

/// Why a store operation failed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// sled I/O or open failure: message says which directory and what to do (e.g. another
    /// process holds the lock).
    #[error("solution library at {path}: {message}")]
    Backend {
        /// The database directory.
        path: String,
        /// What went wrong and what to do about it.
        message: String,
    },
    /// Another process (or another open store in this one) holds the database's lock.
    #[error("solution library at {path}: {message}")]
    Locked {
        /// The database directory.
        path: String,
        /// What to do about it.
        message: String,
    },
    /// A stored record failed to decode or its checksum did not match (key named in hex).
    #[error(
        "corrupt {what} in the solution library: {message}; delete the record (or the database \
         directory): paths are re-solved and the graph rebuilt on demand"
    )]
    Corrupt {
        /// Which record (kind, signature and key in hex).
        what: String,
        /// What failed to check.
        message: String,
    },
    /// At open: the database exists but is damaged, empty or missing parts (a record that does
    /// not check, fewer records than the last save left, a graph older than the last saved one,
    /// a missing file). It is left in place; [`SledStore::open_recovering`] moves it aside and
    /// keeps what can be read.
    #[error(
        "solution library at {path} is damaged: {problem}; it was left in place: move it away, \
         or start reach-server with --recover (SledStore::open_recovering), which moves it \
         aside and keeps every record that still checks"
    )]
    Damaged {
        /// The database directory.
        path: String,
        /// What is wrong, naming the file or record.
        problem: String,
    },
    /// The stored graph belongs to another workspace signature or format version.
    #[error(
        "stored graph does not match: expected {expected}, found {found}; rebuild the graph for \
         this workspace, or point the server at the database directory that was built for it"
    )]
    Mismatch {
        /// What was asked for (`workspace signature ...` or `format version N`).
        expected: String,
        /// What the record holds.
        found: String,
    },
}

/// Storage of solved paths and of the graph, scoped by workspace signature (a hex string).
///
/// Signatures are expected to be lowercase 64-character hex; any string without interior
/// meaning works, and scoping is exact (one signature never sees another's records).
pub trait Store: Send + Sync + std::fmt::Debug {
    /// The path stored under `key` for `signature`, if any. It runs `key.a -> key.b`.
    fn get_path(&self, signature: &str, key: &PathKey) -> Result<Option<StoredPath>, StoreError>;
    /// Stores (or replaces) the path under `key` for `signature`; it must run `key.a -> key.b`.
    fn put_path(&self, signature: &str, key: &PathKey, path: &StoredPath)
    -> Result<(), StoreError>;
    /// Removes the paths stored under `keys` for `signature` (absent ones are skipped) and
    /// returns how many it removed: the library's eviction under a size cap. A crash part-way
    /// leaves some of them removed and the others whole, never a store that fails to open.
    fn remove_paths(&self, signature: &str, keys: &[PathKey]) -> Result<usize, StoreError>;
    /// Number of stored paths for this signature.
    fn path_count(&self, signature: &str) -> Result<usize, StoreError>;
    /// Every stored path of this signature, decoded (a corrupt record is an Err item, not a
    /// panic). Sorted by key. The first corrupt record makes the whole call an `Err`.
    fn paths(&self, signature: &str) -> Result<Vec<(PathKey, StoredPath)>, StoreError>;
    /// Saves an encoded graph snapshot for `signature` (replaces the previous one, atomically).
    fn save_graph(&self, signature: &str, bytes: &[u8]) -> Result<(), StoreError>;
    /// Loads the graph saved for `signature`: Ok(None) if none. If the store holds a graph for a
    /// DIFFERENT signature only, still Ok(None) but the caller can learn that via
    /// `stored_graph_signatures`.
    fn load_graph(&self, signature: &str) -> Result<Option<Vec<u8>>, StoreError>;
    /// Signatures of every graph stored (for log messages like "db holds graphs for other
    /// workspaces: ..."), sorted.
    fn stored_graph_signatures(&self) -> Result<Vec<String>, StoreError>;
    /// Makes everything written so far durable.
    fn flush(&self) -> Result<(), StoreError>;
}

// ---------------------------------------------------------------------------------------------
// Memory

/// [`Store`] held in memory (tests, `--no-db` runs). It keeps the same encoded records as
/// `reach_store::SledStore`, so decoding, checksums and scoping behave identically; nothing survives the
/// process.
#[derive(Debug, Default)]
pub struct MemoryStore {
    /// Path records by full key (`signature + b'/' + key bytes`).
    paths: Mutex<BTreeMap<Vec<u8>, Vec<u8>>>,
    /// Graph records by signature.
    graphs: Mutex<BTreeMap<String, Vec<u8>>>,
}

/// Locks a mutex, ignoring poisoning: every write is a single map insert, so the map is
/// consistent even if a holder panicked.
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl MemoryStore {
    /// An empty store.
    pub fn new() -> MemoryStore {
        MemoryStore::default()
    }

    /// Writes a raw path record, bypassing encoding (tests corrupt records with it).
    #[cfg(test)]
    fn put_raw_path(&self, signature: &str, key: &PathKey, value: &[u8]) {
        let _previous = lock(&self.paths).insert(path_db_key(signature, key), value.to_vec());
    }
}

impl Store for MemoryStore {
    fn get_path(&self, signature: &str, key: &PathKey) -> Result<Option<StoredPath>, StoreError> {
        let map = lock(&self.paths);
        map.get(&path_db_key(signature, key))
            .map(|v| decode_path(signature, key, v))
            .transpose()
    }

    fn put_path(
        &self,
        signature: &str,
        key: &PathKey,
        path: &StoredPath,
    ) -> Result<(), StoreError> {
        let record = encode_path(signature, key, path)?;
        let _previous = lock(&self.paths).insert(path_db_key(signature, key), record);
        Ok(())
    }

    fn remove_paths(&self, signature: &str, keys: &[PathKey]) -> Result<usize, StoreError> {
        let mut map = lock(&self.paths);
        Ok(keys
            .iter()
            .filter(|k| map.remove(&path_db_key(signature, k)).is_some())
            .count())
    }

    fn path_count(&self, signature: &str) -> Result<usize, StoreError> {
        let prefix = path_prefix(signature);
        let map = lock(&self.paths);
        Ok(map
            .range(prefix.clone()..)
            .take_while(|(k, _)| k.starts_with(&prefix))
            .filter(|(k, _)| belongs(&prefix, k))
            .count())
    }

    fn paths(&self, signature: &str) -> Result<Vec<(PathKey, StoredPath)>, StoreError> {
        let prefix = path_prefix(signature);
        let map = lock(&self.paths);
        map.range(prefix.clone()..)
            .take_while(|(k, _)| k.starts_with(&prefix))
            .filter(|(k, _)| belongs(&prefix, k))
            .map(|(k, v)| decode_entry(signature, &prefix, k, v))
            .collect()
    }

    fn save_graph(&self, signature: &str, bytes: &[u8]) -> Result<(), StoreError> {
        let record = encode_graph(signature, bytes)?;
        let _previous = lock(&self.graphs).insert(signature.to_owned(), record);
        Ok(())
    }

    fn load_graph(&self, signature: &str) -> Result<Option<Vec<u8>>, StoreError> {
        let map = lock(&self.graphs);
        map.get(signature)
            .map(|v| decode_graph(signature, v))
            .transpose()
    }

    fn stored_graph_signatures(&self) -> Result<Vec<String>, StoreError> {
        Ok(lock(&self.graphs).keys().cloned().collect())
    }

    fn flush(&self) -> Result<(), StoreError> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::conformance::*;
    use super::*;
    use proptest::prelude::*;

    // --- keys -------------------------------------------------------------------------------

    #[test]
    fn key_is_the_same_both_ways_and_flags_reversal() {
        let s = p(0.5, 0.1, 0.9);
        let g = p(0.2, 0.7, 0.3);
        let (k1, r1) = PathKey::new(&s, &g);
        let (k2, r2) = PathKey::new(&g, &s);
        assert_eq!(k1, k2);
        assert_ne!(r1, r2);
        // a <= b, and the flag says start > goal.
        assert!(k1.a <= k1.b);
        assert!(r1, "start x 500 > goal x 200, so asked backwards");
        assert_eq!(k1.a, [200, 700, 300]);
        assert_eq!(k1.b, [500, 100, 900]);
        // Same point both ends: not reversed.
        let (k3, r3) = PathKey::new(&s, &s);
        assert!(!r3);
        assert_eq!(k3.a, k3.b);
    }

    #[test]
    fn key_quantises_to_millimetres() {
        let g = p(0.0, 0.0, 0.0);
        let (k0, _) = PathKey::new(&p(1.0, 0.5, 0.25), &g);
        let (k4, _) = PathKey::new(&p(1.0004, 0.5004, 0.2504), &g);
        let (k6, _) = PathKey::new(&p(1.0006, 0.5, 0.25), &g);
        assert_eq!(k0, k4, "0.4 mm apart: same key");
        assert_ne!(k0, k6, "0.6 mm apart: different key");
        assert_eq!(k0.b, [1000, 500, 250]);
        assert_eq!(k6.b, [1001, 500, 250]);
        // Negative coordinates round to nearest too.
        let (kn, _) = PathKey::new(&p(-0.0014, -0.0016, 0.0), &p(1.0, 1.0, 1.0));
        assert_eq!(kn.a, [-1, -2, 0]);
    }

    #[test]
    fn key_points_dequantise() {
        let (k, _) = PathKey::new(&p(0.1234, -0.5, 1.0), &p(2.0, 0.0, 0.0));
        let a = k.start_point();
        let b = k.goal_point();
        assert!((a - p(0.123, -0.5, 1.0)).norm() < 1e-12);
        assert!((b - p(2.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn from_bytes_rejects_bad_input() {
        assert_eq!(PathKey::from_bytes(&[0; 47]), None);
        assert_eq!(PathKey::from_bytes(&[0; 49]), None);
        let unsorted = PathKey {
            a: [5, 0, 0],
            b: [1, 0, 0],
        };
        assert_eq!(PathKey::from_bytes(&unsorted.to_bytes()), None);
    }

    fn arb_key() -> impl Strategy<Value = PathKey> {
        (any::<[i64; 3]>(), any::<[i64; 3]>()).prop_map(|(x, y)| {
            if x <= y {
                PathKey { a: x, b: y }
            } else {
                PathKey { a: y, b: x }
            }
        })
    }

    proptest! {
        #[test]
        fn key_bytes_round_trip(k in arb_key()) {
            prop_assert_eq!(PathKey::from_bytes(&k.to_bytes()), Some(k));
        }

        #[test]
        fn key_bytes_preserve_order(k1 in arb_key(), k2 in arb_key()) {
            prop_assert_eq!(k1.cmp(&k2), k1.to_bytes().cmp(&k2.to_bytes()));
        }

        #[test]
        fn key_bytes_preserve_order_small(
            a in proptest::array::uniform3(-3_i64..3),
            b in proptest::array::uniform3(-3_i64..3),
            c in proptest::array::uniform3(-3_i64..3),
            d in proptest::array::uniform3(-3_i64..3),
        ) {
            // Small ranges hit ties and sign changes often.
            let k1 = PathKey { a: a.min(b), b: a.max(b) };
            let k2 = PathKey { a: c.min(d), b: c.max(d) };
            prop_assert_eq!(k1.cmp(&k2), k1.to_bytes().cmp(&k2.to_bytes()));
        }

        #[test]
        fn new_is_symmetric(
            s in proptest::array::uniform3(-5.0_f64..5.0),
            g in proptest::array::uniform3(-5.0_f64..5.0),
        ) {
            let s = p(s[0], s[1], s[2]);
            let g = p(g[0], g[1], g[2]);
            let (k1, r1) = PathKey::new(&s, &g);
            let (k2, r2) = PathKey::new(&g, &s);
            prop_assert_eq!(k1, k2);
            prop_assert!(k1.a <= k1.b);
            if k1.a != k1.b { prop_assert_ne!(r1, r2); } else { prop_assert!(!r1 && !r2); }
        }
    }

    #[test]
    fn reversed_twice_is_identity() {
        let sp = sample_path(5);
        let r = sp.reversed();
        assert_eq!(r.path[0], sp.path[4]);
        assert_eq!(r.positions[0], sp.positions[4]);
        assert_eq!(r.cost, sp.cost);
        assert_eq!(r.reversed(), sp);
    }

    #[test]
    fn memory_round_trip() {
        check_round_trip(&MemoryStore::new());
    }

    #[test]
    fn memory_signature_scoping() {
        check_signature_scoping(&MemoryStore::new());
    }

    #[test]
    fn memory_graphs() {
        check_graphs(&MemoryStore::new());
    }

    #[test]
    fn memory_removal() {
        check_removal(&MemoryStore::new());
    }

    #[test]
    fn memory_corrupt_record_is_an_error() {
        let store = MemoryStore::new();
        let key = sample_key();
        store.put_raw_path(SIG_A, &key, b"garbage");
        let e = store.get_path(SIG_A, &key).unwrap_err();
        assert!(matches!(e, StoreError::Corrupt { .. }), "{e}");
        assert!(matches!(
            store.paths(SIG_A),
            Err(StoreError::Corrupt { .. })
        ));
    }

    #[test]
    fn the_memory_store_is_object_safe_and_shareable() {
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send_sync::<MemoryStore>();
        let boxed: Box<dyn Store> = Box::new(MemoryStore::new());
        assert_eq!(boxed.path_count(SIG_A).unwrap(), 0);
    }
}
