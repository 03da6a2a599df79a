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
//! Everything is behind the [`Store`] trait, with a sled implementation ([`SledStore`], the only
//! code in the workspace that touches sled) and an in-memory one ([`MemoryStore`]) that keeps the
//! very same encoded bytes, so both fail and succeed alike.
//!
//! # Record layout
//!
//! Every stored value is `magic (4 bytes) + FORMAT_VERSION (u32 LE) + postcard payload +
//! blake3(everything before)[..16]`. Decoding checks length, magic and checksum (a failure is
//! [`StoreError::Corrupt`]), then the version. A path record of another version is reported as
//! [`StoreError::Corrupt`] (paths are re-solved on demand); a graph record of another version, or
//! one whose embedded signature is not the requested one, is [`StoreError::Mismatch`].
//!
//! In sled the records live in two trees: `"paths"`, keyed by `signature + b'/' +
//! PathKey::to_bytes()` (so a prefix scan lists one signature's paths in key order), and
//! `"graphs"`, keyed by the signature. Each insert is atomic, so after a crash (even `kill -9`)
//! only whole records exist; [`Store::flush`] makes writes durable, and sled also flushes by itself
//! every [`SLED_FLUSH_EVERY_MS`] milliseconds.
//!
//! # Damage
//!
//! sled opens a damaged file without an error and hands back an older state (it reads its log
//! up to the first entry that does not check). So beside sled's files the directory holds a
//! manifest, [`MANIFEST_FILE`]: a lower bound on the path records and the checksums of the
//! graph records that may be current, replaced durably after each flush and before each graph
//! save. [`SledStore::open`] reads every record once and compares with it; a store that does
//! not match, or misses one of sled's parts, is [`StoreError::Damaged`], and
//! [`SledStore::open_recovering`] moves it aside and keeps what still checks.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard, PoisonError};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

/// Quantisation step of library keys, metres (1 mm).
pub const KEY_RESOLUTION: f64 = 0.001;

/// Version of the stored-entry encoding; bump when the layout changes.
pub const FORMAT_VERSION: u32 = 1;

/// Interval of sled's own background flush, milliseconds.
const SLED_FLUSH_EVERY_MS: u64 = 500;

/// Magic bytes of a path record.
const PATH_MAGIC: [u8; 4] = *b"RLPT";
/// Magic bytes of a graph record.
const GRAPH_MAGIC: [u8; 4] = *b"RLGR";
/// Bytes of the blake3 checksum kept at the end of every record.
const CHECKSUM_LEN: usize = 16;
/// Bytes of magic + version at the start of every record.
const HEADER_LEN: usize = 8;
/// Length of [`PathKey::to_bytes`].
const KEY_LEN: usize = 48;
/// Separator between the signature and the key bytes in a path's sled key.
const SEPARATOR: u8 = b'/';

/// Magic bytes of the manifest file.
const MANIFEST_MAGIC: [u8; 4] = *b"RLMF";
/// Name of the manifest file kept in the database directory, outside sled (see
/// [`SledStore::open`]).
pub const MANIFEST_FILE: &str = "rlgp-manifest";
/// Name of the manifest file while it is being replaced.
const MANIFEST_TMP: &str = "rlgp-manifest.tmp";
/// sled's data file in the database directory.
const SLED_DB_FILE: &str = "db";
/// sled's configuration file in the database directory.
const SLED_CONF_FILE: &str = "conf";
/// sled's folder of large values (a graph snapshot lives there) in the database directory.
const SLED_BLOBS_DIR: &str = "blobs";

/// Name of the sled tree of paths.
const PATHS_TREE: &str = "paths";
/// Name of the sled tree of graphs.
const GRAPHS_TREE: &str = "graphs";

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
#[non_exhaustive]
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
// Record encoding, shared by both stores.

/// The payload of a graph record: the signature travels inside the record. (postcard writes a
/// byte sequence as its length plus the raw bytes, so no `serde_bytes` is needed.)
#[derive(Serialize)]
struct GraphRecord<'a> {
    /// Workspace signature the graph was built for.
    signature: &'a str,
    /// The encoded graph snapshot.
    bytes: &'a [u8],
}

/// Owned form of [`GraphRecord`], for decoding.
#[derive(Deserialize)]
struct GraphRecordOwned {
    /// Workspace signature the graph was built for.
    signature: String,
    /// The encoded graph snapshot.
    bytes: Vec<u8>,
}

/// First [`CHECKSUM_LEN`] bytes of the blake3 hash of `data`.
fn checksum(data: &[u8]) -> [u8; CHECKSUM_LEN] {
    let hash = blake3::hash(data);
    let mut out = [0_u8; CHECKSUM_LEN];
    out.copy_from_slice(&hash.as_bytes()[..CHECKSUM_LEN]);
    out
}

/// Frames `payload` as `magic + version (u32 LE) + payload + checksum`.
fn frame(magic: [u8; 4], version: u32, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len() + CHECKSUM_LEN);
    out.extend_from_slice(&magic);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(payload);
    let sum = checksum(&out);
    out.extend_from_slice(&sum);
    out
}

/// Checks length, magic and checksum of a framed record. Returns the version and the payload,
/// or a description of what failed (for [`StoreError::Corrupt`]).
fn unframe(magic: [u8; 4], record: &[u8]) -> Result<(u32, &[u8]), String> {
    if record.len() < HEADER_LEN + CHECKSUM_LEN {
        return Err(format!(
            "record is {} bytes, shorter than the {} bytes of header and checksum",
            record.len(),
            HEADER_LEN + CHECKSUM_LEN
        ));
    }
    if record[..4] != magic {
        return Err(format!(
            "magic bytes are {}, expected {} ({:?})",
            hex::encode(&record[..4]),
            hex::encode(magic),
            String::from_utf8_lossy(&magic)
        ));
    }
    let (body, sum) = record.split_at(record.len() - CHECKSUM_LEN);
    if checksum(body) != sum {
        return Err(format!(
            "checksum mismatch (stored {}, computed {})",
            hex::encode(sum),
            hex::encode(checksum(body))
        ));
    }
    let mut version = [0_u8; 4];
    version.copy_from_slice(&body[4..HEADER_LEN]);
    Ok((u32::from_le_bytes(version), &body[HEADER_LEN..]))
}

/// Name of a path record, for errors.
fn path_what(signature: &str, key: &PathKey) -> String {
    format!("path record {signature}/{}", key.describe())
}

/// Name of a graph record, for errors.
fn graph_what(signature: &str) -> String {
    format!("graph record for workspace signature {signature}")
}

/// Encodes a path record.
fn encode_path(signature: &str, key: &PathKey, path: &StoredPath) -> Result<Vec<u8>, StoreError> {
    let payload = postcard::to_allocvec(path).map_err(|e| StoreError::Corrupt {
        what: path_what(signature, key),
        message: format!("cannot encode the path: {e}"),
    })?;
    Ok(frame(PATH_MAGIC, FORMAT_VERSION, &payload))
}

/// Decodes and verifies a path record.
fn decode_path(signature: &str, key: &PathKey, record: &[u8]) -> Result<StoredPath, StoreError> {
    let corrupt = |message: String| StoreError::Corrupt {
        what: path_what(signature, key),
        message,
    };
    let (version, payload) = unframe(PATH_MAGIC, record).map_err(corrupt)?;
    if version != FORMAT_VERSION {
        return Err(corrupt(format!(
            "record has format version {version}, this build reads format version \
             {FORMAT_VERSION}"
        )));
    }
    let path: StoredPath = postcard::from_bytes(payload)
        .map_err(|e| corrupt(format!("payload does not decode: {e}")))?;
    if path.positions.len() != path.path.len() {
        return Err(corrupt(format!(
            "{} configurations but {} end-effector positions",
            path.path.len(),
            path.positions.len()
        )));
    }
    Ok(path)
}

/// Encodes a graph record (embedding the signature).
fn encode_graph(signature: &str, bytes: &[u8]) -> Result<Vec<u8>, StoreError> {
    encode_graph_version(signature, bytes, FORMAT_VERSION)
}

/// Encodes a graph record with an explicit format version (tests write other versions).
fn encode_graph_version(
    signature: &str,
    bytes: &[u8],
    version: u32,
) -> Result<Vec<u8>, StoreError> {
    let payload = postcard::to_allocvec(&GraphRecord { signature, bytes }).map_err(|e| {
        StoreError::Corrupt {
            what: graph_what(signature),
            message: format!("cannot encode the graph record: {e}"),
        }
    })?;
    Ok(frame(GRAPH_MAGIC, version, &payload))
}

/// Decodes and verifies a graph record stored under `signature`.
fn decode_graph(signature: &str, record: &[u8]) -> Result<Vec<u8>, StoreError> {
    let corrupt = |message: String| StoreError::Corrupt {
        what: graph_what(signature),
        message,
    };
    let (version, payload) = unframe(GRAPH_MAGIC, record).map_err(corrupt)?;
    if version != FORMAT_VERSION {
        return Err(StoreError::Mismatch {
            expected: format!("format version {FORMAT_VERSION}"),
            found: format!("format version {version} (graph record for {signature})"),
        });
    }
    let rec: GraphRecordOwned = postcard::from_bytes(payload)
        .map_err(|e| corrupt(format!("payload does not decode: {e}")))?;
    if rec.signature != signature {
        return Err(StoreError::Mismatch {
            expected: format!("workspace signature {signature}"),
            found: format!("workspace signature {}", rec.signature),
        });
    }
    Ok(rec.bytes)
}

/// Prefix of every path key of `signature`: the signature bytes and the separator.
fn path_prefix(signature: &str) -> Vec<u8> {
    let mut out = Vec::with_capacity(signature.len() + 1);
    out.extend_from_slice(signature.as_bytes());
    out.push(SEPARATOR);
    out
}

/// Full key of a path record: `signature + b'/' + key.to_bytes()`.
fn path_db_key(signature: &str, key: &PathKey) -> Vec<u8> {
    let mut out = path_prefix(signature);
    out.extend_from_slice(&key.to_bytes());
    out
}

/// Whether a full key found by a prefix scan of `prefix` really belongs to that signature (and
/// not to a longer signature that happens to start with it and the separator).
fn belongs(prefix: &[u8], full: &[u8]) -> bool {
    full.len() == prefix.len() + KEY_LEN && full.starts_with(prefix)
}

/// Decodes one `(full key, value)` pair of a prefix scan.
fn decode_entry(
    signature: &str,
    prefix: &[u8],
    full: &[u8],
    value: &[u8],
) -> Result<(PathKey, StoredPath), StoreError> {
    let raw = &full[prefix.len()..];
    let key = PathKey::from_bytes(raw).ok_or_else(|| StoreError::Corrupt {
        what: format!("path record {signature}/{}", hex::encode(raw)),
        message: "key bytes do not decode to a sorted pair of points".to_owned(),
    })?;
    Ok((key, decode_path(signature, &key, value)?))
}

// ---------------------------------------------------------------------------------------------
// sled

/// [`Store`] backed by a sled database directory.
pub struct SledStore {
    /// The database directory (for error messages).
    dir: PathBuf,
    /// The open database (kept for flushing).
    db: sled::Db,
    /// Tree of path records.
    paths: sled::Tree,
    /// Tree of graph records.
    graphs: sled::Tree,
    /// Path records in the store (all signatures): checked at open, then one more per new key.
    path_total: AtomicU64,
    /// The manifest as last written, and each graph's latest record; the lock orders writes of
    /// [`MANIFEST_FILE`].
    manifest: Mutex<ManifestState>,
}

impl std::fmt::Debug for SledStore {
    // sled's own Debug prints every record; name the directory only.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SledStore")
            .field("dir", &self.dir)
            .finish_non_exhaustive()
    }
}

impl SledStore {
    /// Opens (creating) the store in `dir`: a missing or empty directory is a new, empty store.
    /// An existing one is checked first (every record read once, and compared with the manifest
    /// of the last save, [`MANIFEST_FILE`]) and refused as [`StoreError::Damaged`] when it is
    /// damaged, empty or missing parts; a store written before the manifest existed is accepted
    /// and given one. Clear errors if the dir is locked by another process or is a file.
    ///
    /// # Errors
    /// [`StoreError::Damaged`], [`StoreError::Locked`], [`StoreError::Backend`].
    pub fn open(dir: &Path) -> Result<SledStore, StoreError> {
        let damaged = |problem: String| StoreError::Damaged {
            path: dir.display().to_string(),
            problem,
        };
        if dir.exists() && !dir.is_dir() {
            return Err(StoreError::Backend {
                path: dir.display().to_string(),
                message: "this is a file, not a database directory; pass a directory path (it \
                          is created if missing)"
                    .to_owned(),
            });
        }
        let existing = survey(dir).map_err(damaged)?;
        let manifest = if existing {
            read_manifest(dir).map_err(damaged)?
        } else {
            // The manifest of a new store comes before sled's files, so that a store stopped
            // at any point of its creation is never taken for an emptied one.
            std::fs::create_dir_all(dir)
                .and_then(|()| write_manifest(dir, &Manifest::default()))
                .map_err(|e| StoreError::Backend {
                    path: dir.display().to_string(),
                    message: format!(
                        "cannot create the database directory and its manifest file \
                         {MANIFEST_FILE}: {e}; check permissions of the parent directory"
                    ),
                })?;
            None
        };
        let db = open_sled(dir, existing)?;
        let (paths, graphs) = open_trees(dir, &db)?;
        let t0 = Instant::now();
        let found = check_records(dir, &paths, &graphs, manifest.as_ref(), existing);
        // On refusal the handles are dropped here, releasing the lock.
        let found = found.map_err(damaged)?;
        tracing::debug!(
            dir = %dir.display(),
            paths = found.paths,
            graphs = found.graphs.len(),
            checked_ms = t0.elapsed().as_millis() as u64,
            "opened solution library"
        );
        let fresh = Manifest {
            paths: found.paths,
            graphs: found
                .graphs
                .iter()
                .map(|(sig, sum)| (sig.clone(), vec![*sum]))
                .collect(),
        };
        if manifest.is_none() && existing {
            tracing::info!(
                dir = %dir.display(),
                "the solution library has no manifest (written before manifests existed): {} \
                 path records and {} graphs checked, writing one",
                found.paths,
                found.graphs.len()
            );
            // Everything counted is already on disk: it was read from it.
            save_manifest(dir, &fresh)?;
        }
        Ok(SledStore {
            dir: dir.to_path_buf(),
            db,
            paths,
            graphs,
            path_total: AtomicU64::new(found.paths),
            manifest: Mutex::new(ManifestState {
                written: manifest.unwrap_or_else(|| fresh.clone()),
                latest: found.graphs,
            }),
        })
    }

    /// [`SledStore::open`], but a damaged store is not refused: its directory is renamed to
    /// `<dir>.damaged-<unix seconds>` (never deleted) and replaced by a new store, built beside it
    /// in `<dir>.recovering-<unix seconds>`, holding every record of the damaged one that still
    /// checks (checksum, magic, key); the returned [`Recovery`] says what was kept and where the
    /// damaged store went.
    ///
    /// # Errors
    /// As [`SledStore::open`] apart from [`StoreError::Damaged`]; [`StoreError::Backend`] when
    /// the directory cannot be moved aside or the new store written.
    pub fn open_recovering(dir: &Path) -> Result<(SledStore, Option<Recovery>), StoreError> {
        let problem = match SledStore::open(dir) {
            Ok(store) => return Ok((store, None)),
            Err(StoreError::Damaged { problem, .. }) => problem,
            Err(e) => return Err(e),
        };
        let backend = |message: String| StoreError::Backend {
            path: dir.display().to_string(),
            message,
        };
        // The new store is filled beside the damaged one and put in its place by two renames,
        // so that a crash during recovery leaves the damaged store where it was.
        let moved_to = aside_name(dir, "damaged");
        let building = aside_name(dir, "recovering");
        let (kept, dropped, unreadable) = match salvage(dir) {
            Ok((kept, dropped)) => (kept, dropped, None),
            Err(why) => (Vec::new(), 0, Some(why)),
        };
        // The damaged store's manifest, if it still reads, tells an older graph from the last.
        let last_saved = read_manifest(dir).ok().flatten();
        let mut graphs_kept = 0;
        let mut older_graphs = 0;
        {
            let store = SledStore::open(&building)?;
            for (tree, key, value) in &kept {
                if *tree == GRAPHS_TREE {
                    let sig = String::from_utf8_lossy(key).into_owned();
                    if let Some(m) = &last_saved
                        && !m
                            .graphs
                            .get(&sig)
                            .is_some_and(|accepted| accepted.contains(&record_sum(value)))
                    {
                        older_graphs += 1;
                    }
                    store.save_graph_record(&sig, value.clone())?;
                    graphs_kept += 1;
                } else if store
                    .paths
                    .insert(key.as_slice(), value.as_slice())
                    .map_err(|e| store.backend("writing a kept path", e))?
                    .is_none()
                {
                    let _before = store.path_total.fetch_add(1, Ordering::Relaxed);
                }
            }
            store.flush()?;
        }
        std::fs::rename(dir, &moved_to).map_err(|e| {
            backend(format!(
                "cannot move the damaged store aside to {}: {e} (what could be kept is in {})",
                moved_to.display(),
                building.display()
            ))
        })?;
        std::fs::rename(&building, dir).map_err(|e| {
            backend(format!(
                "cannot move the recovered store from {} into place: {e}",
                building.display()
            ))
        })?;
        let store = SledStore::open(dir)?;
        let recovery = Recovery {
            problem,
            moved_to,
            paths_kept: kept.len() - graphs_kept,
            graphs_kept,
            older_graphs,
            dropped,
            unreadable,
        };
        tracing::warn!("{recovery}");
        Ok((store, Some(recovery)))
    }

    /// The database directory this store was opened in.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Maps a sled error during normal operation to [`StoreError::Backend`].
    fn backend(&self, doing: &str, e: sled::Error) -> StoreError {
        StoreError::Backend {
            path: self.dir.display().to_string(),
            message: format!(
                "{doing} failed: {e}; check disk space and permissions of the directory"
            ),
        }
    }

    /// Stores a framed graph record under `signature`. The manifest first lists the record as
    /// acceptable (next to the durable one), durably, so a crash at any point leaves a graph
    /// the manifest accepts; [`Store::flush`] then narrows it to this one.
    fn save_graph_record(&self, signature: &str, record: Vec<u8>) -> Result<(), StoreError> {
        let sum = record_sum(&record);
        let mut state = lock(&self.manifest);
        let accepted = state
            .written
            .graphs
            .entry(signature.to_owned())
            .or_default();
        if !accepted.contains(&sum) {
            accepted.push(sum);
            let next = state.written.clone();
            save_manifest(&self.dir, &next)?;
        }
        let _previous = self
            .graphs
            .insert(signature.as_bytes(), record)
            .map_err(|e| self.backend("writing the graph", e))?;
        let _previous = state.latest.insert(signature.to_owned(), sum);
        Ok(())
    }

    /// Writes raw bytes into a tree, bypassing encoding (tests corrupt records with it).
    #[cfg(test)]
    fn put_raw(&self, tree: &str, key: &[u8], value: &[u8]) -> Result<(), StoreError> {
        let t = if tree == GRAPHS_TREE {
            &self.graphs
        } else {
            &self.paths
        };
        t.insert(key, value)
            .map_err(|e| self.backend("raw insert", e))?;
        Ok(())
    }
}

/// Whether sled could not take the database's lock (it says so only in its message).
fn is_lock_error(e: &sled::Error) -> bool {
    matches!(e, sled::Error::Io(_)) && e.to_string().contains("could not acquire lock")
}

/// Explains a sled open failure with what to do about it.
fn describe_open_error(e: &sled::Error) -> String {
    let text = e.to_string();
    match e {
        sled::Error::Io(_) if is_lock_error(e) => format!(
            "the database is locked by another process (or another open store in this process); \
             stop the other reach-server or pass a different database directory ({text})"
        ),
        sled::Error::Io(io) if io.kind() == std::io::ErrorKind::PermissionDenied => format!(
            "permission denied; make the directory readable and writable by this user ({text})"
        ),
        sled::Error::Io(_) => format!("cannot open the database: {text}"),
        sled::Error::Corruption { .. } | sled::Error::Unsupported(_) => format!(
            "this is not a readable sled database (not a solution library, another sled \
             version, or damaged); pass an empty or new directory, or move this one away \
             ({text})"
        ),
        _ => format!("cannot open the database: {text}"),
    }
}

impl Store for SledStore {
    fn get_path(&self, signature: &str, key: &PathKey) -> Result<Option<StoredPath>, StoreError> {
        let got = self
            .paths
            .get(path_db_key(signature, key))
            .map_err(|e| self.backend("reading a path", e))?;
        got.map(|v| decode_path(signature, key, &v)).transpose()
    }

    fn put_path(
        &self,
        signature: &str,
        key: &PathKey,
        path: &StoredPath,
    ) -> Result<(), StoreError> {
        let record = encode_path(signature, key, path)?;
        let previous = self
            .paths
            .insert(path_db_key(signature, key), record)
            .map_err(|e| self.backend("writing a path", e))?;
        if previous.is_none() {
            let _before = self.path_total.fetch_add(1, Ordering::Relaxed);
        }
        Ok(())
    }

    fn path_count(&self, signature: &str) -> Result<usize, StoreError> {
        let prefix = path_prefix(signature);
        let mut n = 0;
        for k in self.paths.scan_prefix(&prefix).keys() {
            let k = k.map_err(|e| self.backend("counting paths", e))?;
            if belongs(&prefix, &k) {
                n += 1;
            }
        }
        Ok(n)
    }

    fn paths(&self, signature: &str) -> Result<Vec<(PathKey, StoredPath)>, StoreError> {
        let prefix = path_prefix(signature);
        let mut out = Vec::new();
        for item in self.paths.scan_prefix(&prefix) {
            let (k, v) = item.map_err(|e| self.backend("listing paths", e))?;
            if belongs(&prefix, &k) {
                out.push(decode_entry(signature, &prefix, &k, &v)?);
            }
        }
        Ok(out)
    }

    fn save_graph(&self, signature: &str, bytes: &[u8]) -> Result<(), StoreError> {
        let record = encode_graph(signature, bytes)?;
        self.save_graph_record(signature, record)
    }

    fn load_graph(&self, signature: &str) -> Result<Option<Vec<u8>>, StoreError> {
        let got = self
            .graphs
            .get(signature.as_bytes())
            .map_err(|e| self.backend("reading the graph", e))?;
        got.map(|v| decode_graph(signature, &v)).transpose()
    }

    fn stored_graph_signatures(&self) -> Result<Vec<String>, StoreError> {
        let mut out = Vec::new();
        for k in self.graphs.iter().keys() {
            let k = k.map_err(|e| self.backend("listing graphs", e))?;
            out.push(
                String::from_utf8(k.to_vec()).map_err(|_| StoreError::Corrupt {
                    what: format!("graph key {}", hex::encode(&k)),
                    message: "the key is not a UTF-8 workspace signature".to_owned(),
                })?,
            );
        }
        Ok(out)
    }

    fn flush(&self) -> Result<(), StoreError> {
        // Held across sled's flush, so that no graph save slips between it and the manifest.
        let mut state = lock(&self.manifest);
        // Counted before the flush: every record counted is durable once it returns.
        let paths = self.path_total.load(Ordering::Relaxed);
        let _bytes = self
            .db
            .flush()
            .map_err(|e| self.backend("flushing to disk", e))?;
        let next = Manifest {
            paths,
            graphs: state
                .latest
                .iter()
                .map(|(sig, sum)| (sig.clone(), vec![*sum]))
                .collect(),
        };
        if next != state.written {
            save_manifest(&self.dir, &next)?;
            state.written = next;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Damage: the manifest, the checks at open, recovery

/// What the last save left, kept in [`MANIFEST_FILE`] (a framed record like the others, written
/// to a temporary file, synced and renamed over the old one): at least this many path records,
/// and for each graph the checksums of the records that may be the current one.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct Manifest {
    /// Path records (all signatures) durable at the last flush; the store holds at least these.
    paths: u64,
    /// Per signature, the trailing checksums of acceptable graph records: the durable one, and
    /// while a save is on its way to disk also the new one.
    graphs: BTreeMap<String, Vec<[u8; CHECKSUM_LEN]>>,
}

/// The manifest as written, and each graph's latest record (what the next flush will list).
#[derive(Debug)]
struct ManifestState {
    /// As last written to [`MANIFEST_FILE`].
    written: Manifest,
    /// Trailing checksum of each signature's latest graph record.
    latest: BTreeMap<String, [u8; CHECKSUM_LEN]>,
}

/// The records found at open.
#[derive(Debug)]
struct Found {
    /// Path records (all signatures), each checked.
    paths: u64,
    /// Trailing checksum of each signature's graph record, each checked.
    graphs: BTreeMap<String, [u8; CHECKSUM_LEN]>,
}

/// What [`SledStore::open_recovering`] did with a damaged store.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub struct Recovery {
    /// What was wrong (as [`StoreError::Damaged`] said).
    pub problem: String,
    /// Where the damaged store now is.
    pub moved_to: PathBuf,
    /// Path records copied into the new store.
    pub paths_kept: usize,
    /// Graph records copied into the new store.
    pub graphs_kept: usize,
    /// Of those, graphs that are not the last one saved (older ones sled fell back to).
    pub older_graphs: usize,
    /// Records read that did not check (left behind in the damaged store).
    pub dropped: usize,
    /// Why nothing could be read from the damaged store, if so.
    pub unreadable: Option<String>,
}

impl std::fmt::Display for Recovery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "recovered a damaged solution library ({}): moved it to {}; kept {} path records \
             and {} graphs",
            self.problem,
            self.moved_to.display(),
            self.paths_kept,
            self.graphs_kept,
        )?;
        if self.older_graphs > 0 {
            write!(
                f,
                " ({} of them older than the last one saved)",
                self.older_graphs
            )?;
        }
        write!(f, ", dropped {} records that did not check", self.dropped)?;
        if let Some(why) = &self.unreadable {
            write!(f, " (nothing could be read: {why})")?;
        }
        Ok(())
    }
}

/// The trailing checksum of a framed record (the whole record if it is shorter).
fn record_sum(record: &[u8]) -> [u8; CHECKSUM_LEN] {
    let mut out = [0_u8; CHECKSUM_LEN];
    let tail = &record[record.len().saturating_sub(CHECKSUM_LEN)..];
    out[..tail.len()].copy_from_slice(tail);
    out
}

/// Whether `dir` holds a store already (`true`), or is new: missing or an empty directory.
/// A directory with anything in it must hold sled's parts: an error names the one missing.
fn survey(dir: &Path) -> Result<bool, String> {
    let mut entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        // Let sled report permissions and the like.
        Err(_) => return Ok(true),
    };
    let only_manifest = entries
        .all(|e| e.is_ok_and(|e| e.file_name() == MANIFEST_FILE || e.file_name() == MANIFEST_TMP));
    if only_manifest {
        // Empty, or a new store stopped between its manifest and sled's first files.
        match read_manifest(dir)? {
            None => return Ok(false),
            Some(m) if m == Manifest::default() => return Ok(false),
            Some(_) => {}
        }
    }
    let db = dir.join(SLED_DB_FILE);
    if !db.is_file() {
        return Err(format!("its data file {} is missing", db.display()));
    }
    let conf = dir.join(SLED_CONF_FILE);
    if !conf.is_file() {
        return Err(format!(
            "its configuration file {} is missing",
            conf.display()
        ));
    }
    let blobs = dir.join(SLED_BLOBS_DIR);
    if !blobs.is_dir() {
        return Err(format!(
            "its folder {} is missing (large records such as the graph live there)",
            blobs.display()
        ));
    }
    Ok(true)
}

/// Reads [`MANIFEST_FILE`]: `None` if there is none.
fn read_manifest(dir: &Path) -> Result<Option<Manifest>, String> {
    let file = dir.join(MANIFEST_FILE);
    let bytes = match std::fs::read(&file) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(format!(
                "cannot read the manifest file {}: {e}",
                file.display()
            ));
        }
    };
    let bad = |why: String| format!("the manifest file {} does not check: {why}", file.display());
    let (version, payload) = unframe(MANIFEST_MAGIC, &bytes).map_err(bad)?;
    if version != FORMAT_VERSION {
        return Err(bad(format!(
            "format version {version}, this build reads format version {FORMAT_VERSION}"
        )));
    }
    postcard::from_bytes(payload)
        .map(Some)
        .map_err(|e| bad(format!("payload does not decode: {e}")))
}

/// [`write_manifest`], its failure as the store's error.
fn save_manifest(dir: &Path, manifest: &Manifest) -> Result<(), StoreError> {
    write_manifest(dir, manifest).map_err(|e| StoreError::Backend {
        path: dir.display().to_string(),
        message: format!(
            "cannot write the manifest file {MANIFEST_FILE}: {e}; check disk space and \
             permissions of the directory"
        ),
    })
}

/// Replaces [`MANIFEST_FILE`] durably: a temporary file, synced, renamed, the directory synced.
fn write_manifest(dir: &Path, manifest: &Manifest) -> std::io::Result<()> {
    use std::io::Write as _;
    let payload = postcard::to_allocvec(manifest).map_err(std::io::Error::other)?;
    let bytes = frame(MANIFEST_MAGIC, FORMAT_VERSION, &payload);
    let tmp = dir.join(MANIFEST_TMP);
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, dir.join(MANIFEST_FILE))?;
    std::fs::File::open(dir)?.sync_all()
}

/// How long [`open_sled`] waits for a lock that a store just dropped in this process may still
/// hold: sled's background threads release the file a few milliseconds after the last handle.
const LOCK_WAIT: std::time::Duration = std::time::Duration::from_secs(2);

/// Opens sled in `dir`. A file sled cannot read in a store that `existing` is damage. A held
/// lock is retried for [`LOCK_WAIT`] before it is reported as [`StoreError::Locked`].
fn open_sled(dir: &Path, existing: bool) -> Result<sled::Db, StoreError> {
    let started = std::time::Instant::now();
    let opened = loop {
        let attempt = sled::Config::new()
            .path(dir)
            .flush_every_ms(Some(SLED_FLUSH_EVERY_MS))
            .open();
        match attempt {
            Err(e) if is_lock_error(&e) && started.elapsed() < LOCK_WAIT => {
                std::thread::sleep(std::time::Duration::from_millis(25));
            }
            other => break other,
        }
    };
    opened.map_err(|e| {
        let message = describe_open_error(&e);
        let path = dir.display().to_string();
        if is_lock_error(&e) {
            StoreError::Locked { path, message }
        } else if existing
            && matches!(
                e,
                sled::Error::Corruption { .. } | sled::Error::Unsupported(_)
            )
        {
            StoreError::Damaged {
                path,
                problem: format!(
                    "sled cannot read its data file {}: {e}",
                    dir.join(SLED_DB_FILE).display()
                ),
            }
        } else {
            StoreError::Backend { path, message }
        }
    })
}

/// Opens the two trees of a store.
fn open_trees(dir: &Path, db: &sled::Db) -> Result<(sled::Tree, sled::Tree), StoreError> {
    let backend = |message: String| StoreError::Backend {
        path: dir.display().to_string(),
        message,
    };
    let paths = db
        .open_tree(PATHS_TREE)
        .map_err(|e| backend(format!("cannot open the {PATHS_TREE:?} tree: {e}")))?;
    let graphs = db
        .open_tree(GRAPHS_TREE)
        .map_err(|e| backend(format!("cannot open the {GRAPHS_TREE:?} tree: {e}")))?;
    Ok((paths, graphs))
}

/// The signature and key of a path record's sled key, if it has the right shape.
fn split_path_key(full: &[u8]) -> Option<(String, PathKey)> {
    let sep = full.len().checked_sub(KEY_LEN + 1)?;
    if full[sep] != SEPARATOR {
        return None;
    }
    let key = PathKey::from_bytes(&full[sep + 1..])?;
    Some((String::from_utf8_lossy(&full[..sep]).into_owned(), key))
}

/// Reads every record once and compares with the manifest (`None`: there is none). The error
/// names what is wrong and where.
fn check_records(
    dir: &Path,
    paths: &sled::Tree,
    graphs: &sled::Tree,
    manifest: Option<&Manifest>,
    existing: bool,
) -> Result<Found, String> {
    let data = dir.join(SLED_DB_FILE);
    let data = data.display();
    let mut found = Found {
        paths: 0,
        graphs: BTreeMap::new(),
    };
    for item in paths.iter() {
        let (k, v) = item.map_err(|e| format!("reading the path records of {data} failed: {e}"))?;
        let Some((sig, key)) = split_path_key(&k) else {
            return Err(format!(
                "{data} holds a path record whose key {} is not a signature and a sorted pair \
                 of points",
                hex::encode(&k)
            ));
        };
        unframe(PATH_MAGIC, &v)
            .map_err(|why| format!("{} in {data} does not check: {why}", path_what(&sig, &key)))?;
        found.paths += 1;
    }
    for item in graphs.iter() {
        let (k, v) =
            item.map_err(|e| format!("reading the graph records of {data} failed: {e}"))?;
        let Ok(sig) = String::from_utf8(k.to_vec()) else {
            return Err(format!(
                "{data} holds a graph record whose key {} is not a workspace signature",
                hex::encode(&k)
            ));
        };
        unframe(GRAPH_MAGIC, &v)
            .map_err(|why| format!("{} in {data} does not check: {why}", graph_what(&sig)))?;
        let sum = record_sum(&v);
        if let Some(m) = manifest {
            match m.graphs.get(&sig) {
                Some(accepted) if accepted.contains(&sum) => {}
                Some(accepted) => {
                    return Err(format!(
                        "the {} in {data} is not the one last saved (checksum {}, the manifest \
                         lists {}): the graph was rolled back or replaced",
                        graph_what(&sig),
                        hex::encode(sum),
                        accepted
                            .iter()
                            .map(hex::encode)
                            .collect::<Vec<_>>()
                            .join(" or ")
                    ));
                }
                None => {
                    return Err(format!(
                        "{data} holds a {} that the manifest of the last save does not list",
                        graph_what(&sig)
                    ));
                }
            }
        }
        let _none = found.graphs.insert(sig, sum);
    }
    let Some(m) = manifest else {
        if existing && found.paths == 0 && found.graphs.is_empty() {
            return Err(format!(
                "{data} holds no records and the manifest file {} is missing: the data file \
                 was emptied or replaced, or this is not a solution library",
                dir.join(MANIFEST_FILE).display()
            ));
        }
        return Ok(found);
    };
    let mut problems: Vec<String> = m
        .graphs
        .keys()
        .filter(|sig| !found.graphs.contains_key(*sig))
        .map(|sig| {
            format!(
                "the {} is missing from {data} (the last save left one): the data file or the \
                 {SLED_BLOBS_DIR}/ folder lost it",
                graph_what(sig)
            )
        })
        .collect();
    if found.paths < m.paths {
        problems.push(format!(
            "{data} holds {} path records, the last save left at least {}: records were lost \
             (the data file was truncated, replaced or damaged)",
            found.paths, m.paths
        ));
    }
    if problems.is_empty() {
        Ok(found)
    } else {
        Err(problems.join("; and "))
    }
}

/// `<dir>.<what>-<unix seconds>`, with `-2`, `-3` ... if that exists already.
fn aside_name(dir: &Path, what: &str) -> PathBuf {
    let base: PathBuf = dir.components().collect();
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let mut n = 1;
    loop {
        let mut name = base.clone().into_os_string();
        name.push(format!(".{what}-{secs}"));
        if n > 1 {
            name.push(format!("-{n}"));
        }
        let candidate = PathBuf::from(name);
        if !candidate.exists() {
            return candidate;
        }
        n += 1;
    }
}

/// A record kept by [`salvage`]: its tree, its sled key and its value.
type Kept = (&'static str, Vec<u8>, Vec<u8>);

/// Every record of the store in `dir` that checks (key shape, magic, checksum), and how many did
/// not; `Err` when sled cannot open it at all.
fn salvage(dir: &Path) -> Result<(Vec<Kept>, usize), String> {
    let db = sled::Config::new()
        .path(dir)
        .open()
        .map_err(|e| e.to_string())?;
    let mut kept = Vec::new();
    let mut dropped = 0;
    for (name, magic) in [(PATHS_TREE, PATH_MAGIC), (GRAPHS_TREE, GRAPH_MAGIC)] {
        let tree = db.open_tree(name).map_err(|e| e.to_string())?;
        for item in tree.iter() {
            // A read that fails ends this tree: what follows cannot be reached.
            let Ok((k, v)) = item else {
                dropped += 1;
                break;
            };
            let key_ok = if name == PATHS_TREE {
                split_path_key(&k).is_some()
            } else {
                std::str::from_utf8(&k).is_ok()
            };
            if key_ok && unframe(magic, &v).is_ok() {
                kept.push((name, k.to_vec(), v.to_vec()));
            } else {
                dropped += 1;
            }
        }
    }
    Ok((kept, dropped))
}

// ---------------------------------------------------------------------------------------------
// Memory

/// [`Store`] held in memory (tests, `--no-db` runs). It keeps the same encoded records as
/// [`SledStore`], so decoding, checksums and scoping behave identically; nothing survives the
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
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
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

    use super::*;
    use proptest::prelude::*;

    const SIG_A: &str = "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa";
    const SIG_B: &str = "bbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbb";

    fn p(x: f64, y: f64, z: f64) -> Point3<f64> {
        Point3::new(x, y, z)
    }

    fn sample_path(n: usize) -> StoredPath {
        StoredPath {
            path: (0..n)
                .map(|i| vec![i as f64, 0.5 * i as f64, -1.0])
                .collect(),
            cost: 1.25 * n as f64,
            positions: (0..n).map(|i| [i as f64 * 0.1, 0.2, 0.3]).collect(),
        }
    }

    fn sample_key() -> PathKey {
        PathKey::new(&p(0.1, 0.2, 0.3), &p(0.5, -0.2, 0.9)).0
    }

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

    // --- shared store behaviour --------------------------------------------------------------

    fn check_round_trip(store: &dyn Store) {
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

    fn check_signature_scoping(store: &dyn Store) {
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

    fn check_graphs(store: &dyn Store) {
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

    fn tmp_store() -> (tempfile::TempDir, SledStore) {
        let dir = tempfile::tempdir().unwrap();
        let store = SledStore::open(&dir.path().join("db")).unwrap();
        (dir, store)
    }

    #[test]
    fn sled_round_trip() {
        let (_dir, store) = tmp_store();
        check_round_trip(&store);
    }

    #[test]
    fn sled_signature_scoping() {
        let (_dir, store) = tmp_store();
        check_signature_scoping(&store);
    }

    #[test]
    fn sled_graphs() {
        let (_dir, store) = tmp_store();
        check_graphs(&store);
    }

    #[test]
    fn sled_reopen_finds_paths_and_graph() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("db");
        let key = sample_key();
        {
            let store = SledStore::open(&db).unwrap();
            store.put_path(SIG_A, &key, &sample_path(6)).unwrap();
            store.save_graph(SIG_A, b"snapshot").unwrap();
            store.flush().unwrap();
        }
        let store = SledStore::open(&db).unwrap();
        assert_eq!(store.get_path(SIG_A, &key).unwrap(), Some(sample_path(6)));
        assert_eq!(store.path_count(SIG_A).unwrap(), 1);
        assert_eq!(
            store.load_graph(SIG_A).unwrap().as_deref(),
            Some(&b"snapshot"[..])
        );
        assert_eq!(
            store.stored_graph_signatures().unwrap(),
            vec![SIG_A.to_owned()]
        );
    }

    #[test]
    fn sled_garbage_written_by_raw_sled_is_refused_at_open_then_recovered() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("db");
        let key = sample_key();
        let (k2, _) = PathKey::new(&p(1.0, 1.0, 1.0), &p(2.0, 2.0, 2.0));
        {
            let store = SledStore::open(&db).unwrap();
            store.put_path(SIG_A, &key, &sample_path(3)).unwrap();
            store.put_path(SIG_A, &k2, &sample_path(4)).unwrap();
            store.save_graph(SIG_A, b"snapshot").unwrap();
            store.flush().unwrap();
        }
        {
            // Scribble over one path record with plain sled.
            let raw = sled::Config::new().path(&db).open().unwrap();
            let paths = raw.open_tree(PATHS_TREE).unwrap();
            paths
                .insert(path_db_key(SIG_A, &key), &b"not a record at all"[..])
                .unwrap();
            raw.flush().unwrap();
        }
        match SledStore::open(&db).unwrap_err() {
            StoreError::Damaged { path, problem } => {
                assert_eq!(path, db.display().to_string());
                assert!(problem.contains(&hex::encode(key.to_bytes())), "{problem}");
                assert!(problem.contains("does not check"), "{problem}");
            }
            other => panic!("expected Damaged, got {other:?}"),
        }
        // Refused again: nothing was moved.
        assert!(matches!(
            SledStore::open(&db),
            Err(StoreError::Damaged { .. })
        ));
        let (store, recovery) = SledStore::open_recovering(&db).unwrap();
        let recovery = recovery.unwrap();
        assert_eq!(
            (recovery.paths_kept, recovery.graphs_kept, recovery.dropped),
            (1, 1, 1),
            "{recovery}"
        );
        assert!(recovery.moved_to.join(SLED_DB_FILE).is_file());
        assert_eq!(store.get_path(SIG_A, &k2).unwrap(), Some(sample_path(4)));
        assert_eq!(store.get_path(SIG_A, &key).unwrap(), None);
        assert_eq!(
            store.load_graph(SIG_A).unwrap().as_deref(),
            Some(&b"snapshot"[..])
        );
        drop(store);
        // The recovered store is healthy.
        let (store, again) = SledStore::open_recovering(&db).unwrap();
        assert!(again.is_none());
        assert_eq!(store.path_count(SIG_A).unwrap(), 1);
    }

    #[test]
    fn sled_flipped_bit_fails_checksum() {
        let (_dir, store) = tmp_store();
        let key = sample_key();
        let mut record = encode_path(SIG_A, &key, &sample_path(3)).unwrap();
        record[HEADER_LEN + 2] ^= 0x01;
        store
            .put_raw(PATHS_TREE, &path_db_key(SIG_A, &key), &record)
            .unwrap();
        match store.get_path(SIG_A, &key) {
            Err(StoreError::Corrupt { message, .. }) => assert!(message.contains("checksum")),
            other => panic!("expected Corrupt, got {other:?}"),
        }
        // Truncated record.
        let record = encode_path(SIG_A, &key, &sample_path(3)).unwrap();
        store
            .put_raw(PATHS_TREE, &path_db_key(SIG_A, &key), &record[..10])
            .unwrap();
        assert!(matches!(
            store.get_path(SIG_A, &key),
            Err(StoreError::Corrupt { .. })
        ));
        // A graph record where a path record belongs: wrong magic.
        let graph = encode_graph(SIG_A, b"x").unwrap();
        store
            .put_raw(PATHS_TREE, &path_db_key(SIG_A, &key), &graph)
            .unwrap();
        match store.get_path(SIG_A, &key) {
            Err(StoreError::Corrupt { message, .. }) => assert!(message.contains("magic")),
            other => panic!("expected Corrupt, got {other:?}"),
        }
    }

    #[test]
    fn graph_under_wrong_signature_or_version_is_mismatch() {
        let (_dir, store) = tmp_store();
        // A's record copied under B's key.
        let rec = encode_graph(SIG_A, b"graph").unwrap();
        store.put_raw(GRAPHS_TREE, SIG_B.as_bytes(), &rec).unwrap();
        match store.load_graph(SIG_B) {
            Err(StoreError::Mismatch { expected, found }) => {
                assert!(expected.contains(SIG_B), "{expected}");
                assert!(found.contains(SIG_A), "{found}");
            }
            other => panic!("expected Mismatch, got {other:?}"),
        }
        // A record of a future format version.
        let rec = encode_graph_version(SIG_A, b"graph", FORMAT_VERSION + 1).unwrap();
        store.put_raw(GRAPHS_TREE, SIG_A.as_bytes(), &rec).unwrap();
        match store.load_graph(SIG_A) {
            Err(e @ StoreError::Mismatch { .. }) => {
                let text = e.to_string();
                assert!(
                    text.contains(&format!("format version {}", FORMAT_VERSION + 1)),
                    "{text}"
                );
                assert!(
                    text.contains(&format!("format version {FORMAT_VERSION}")),
                    "{text}"
                );
            }
            other => panic!("expected Mismatch, got {other:?}"),
        }
    }

    #[test]
    fn sled_locked_dir_is_a_locked_error_naming_dir() {
        let (dir, store) = tmp_store();
        let db = dir.path().join("db");
        let e = SledStore::open(&db).unwrap_err();
        match &e {
            StoreError::Locked { path, message } => {
                assert_eq!(path, &db.display().to_string());
                assert!(message.contains("locked"), "{message}");
            }
            other => panic!("expected Locked, got {other:?}"),
        }
        assert!(e.to_string().contains(&db.display().to_string()), "{e}");
        drop(store);
        // Released on drop.
        let _again = SledStore::open(&db).unwrap();
    }

    #[test]
    fn sled_open_on_a_file_is_backend_error_and_on_garbage_damaged() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("plain-file");
        std::fs::write(&file, b"hello").unwrap();
        assert!(matches!(
            SledStore::open(&file),
            Err(StoreError::Backend { .. })
        ));

        let junk = dir.path().join("junk");
        std::fs::create_dir_all(junk.join(SLED_BLOBS_DIR)).unwrap();
        std::fs::write(junk.join("conf"), vec![0x5a_u8; 64]).unwrap();
        std::fs::write(junk.join("db"), vec![0xa5_u8; 4096]).unwrap();
        match SledStore::open(&junk) {
            Err(StoreError::Damaged { path, problem }) => {
                assert_eq!(path, junk.display().to_string());
                assert!(
                    problem.contains("sled cannot read its data file"),
                    "{problem}"
                );
            }
            other => panic!("expected Damaged, got {other:?}"),
        }
    }

    #[test]
    fn stores_are_object_safe_and_shareable() {
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send_sync::<SledStore>();
        assert_send_sync::<MemoryStore>();
        let boxed: Box<dyn Store> = Box::new(MemoryStore::new());
        assert_eq!(boxed.path_count(SIG_A).unwrap(), 0);
        let (_dir, store) = tmp_store();
        assert!(format!("{store:?}").starts_with("SledStore"));
    }
}
