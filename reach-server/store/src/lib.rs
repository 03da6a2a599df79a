//! The sled-backed [`Store`]: the solution library and graph store on disk.
//!
//! The records and their layout are `reach_core::store`'s (see its docs); this crate keeps them
//! in sled and guards them against damage.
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
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use reach_core::store::records::*;
use reach_core::store::{PathKey, Store, StoreError, StoredPath, lock};
use serde::{Deserialize, Serialize};

/// The longest [`Store::flush`] waits for sled's flush before it reports an error.
const FLUSH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// Bytes of sled's page cache (its default is 1 GiB, which a long-running server would grow
/// into as the library grows; the library's records are read by key, so a small cache does).
const SLED_CACHE_BYTES: u64 = 64 * 1024 * 1024;

/// Interval of sled's own background flush, milliseconds.
const SLED_FLUSH_EVERY_MS: u64 = 500;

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
    /// sled's flush, given at most [`FLUSH_TIMEOUT`]: after a failed write sled's flush can
    /// wait forever for the log to become stable (seen with a file-size limit), and a caller
    /// holding the manifest lock or waiting to acknowledge an answer must get an error instead.
    /// A flush that times out is left running on its own thread (it holds the database open, so
    /// reopening it then fails as locked until the process restarts).
    fn bounded_flush(&self) -> Result<(), StoreError> {
        let db = self.db.clone();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name("sled-flush".to_owned())
            .spawn(move || {
                let _ = tx.send(db.flush());
            })
            .map_err(|e| StoreError::Backend {
                path: self.dir.display().to_string(),
                message: format!("cannot start a flush thread: {e}"),
            })?;
        match rx.recv_timeout(FLUSH_TIMEOUT) {
            Ok(Ok(_bytes)) => Ok(()),
            Ok(Err(e)) => Err(self.backend("flushing to disk", e)),
            Err(_) => Err(StoreError::Backend {
                path: self.dir.display().to_string(),
                message: format!(
                    "flushing to disk did not finish within {} s (the disk is failing or full); \
                     a restart may be needed once it is back",
                    FLUSH_TIMEOUT.as_secs()
                ),
            }),
        }
    }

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

    fn remove_paths(&self, signature: &str, keys: &[PathKey]) -> Result<usize, StoreError> {
        // Under the manifest's lock, so that no flush counts records between the lowered bound
        // and the removals; the bound is lowered durably first, so a crash after any removal
        // (sled may have flushed it) still opens.
        let mut state = lock(&self.manifest);
        let mut present = Vec::with_capacity(keys.len());
        for k in keys {
            let key = path_db_key(signature, k);
            if self
                .paths
                .contains_key(&key)
                .map_err(|e| self.backend("reading a path", e))?
            {
                present.push(key);
            }
        }
        let n = present.len() as u64;
        let after = self.path_total.load(Ordering::Relaxed).saturating_sub(n);
        if after < state.written.paths {
            let mut next = state.written.clone();
            next.paths = after;
            save_manifest(&self.dir, &next)?;
            state.written = next;
        }
        let mut removed = 0;
        for key in present {
            if self
                .paths
                .remove(key)
                .map_err(|e| self.backend("removing a path", e))?
                .is_some()
            {
                let _before = self.path_total.fetch_sub(1, Ordering::Relaxed);
                removed += 1;
            }
        }
        Ok(removed)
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
        self.bounded_flush()?;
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
            .cache_capacity(SLED_CACHE_BYTES)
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use reach_core::store::conformance::*;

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
    fn sled_removal() {
        let (_dir, store) = tmp_store();
        check_removal(&store);
    }

    #[test]
    fn paths_removed_after_a_flush_still_open_without_a_flush_of_their_own() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("db");
        let keys: Vec<PathKey> = (0..6)
            .map(|i| PathKey::new(&p(0.1 * f64::from(i), 0.2, 0.3), &p(0.5, -0.2, 0.9)).0)
            .collect();
        {
            let store = SledStore::open(&db).unwrap();
            for k in &keys {
                store.put_path(SIG_A, k, &sample_path(3)).unwrap();
            }
            store.flush().unwrap();
            assert_eq!(store.remove_paths(SIG_A, &keys[..4]).unwrap(), 4);
            // Dropped without a flush: sled writes the removals on its own when it closes,
            // as it might have before a crash; the manifest still said six.
        }
        let store = SledStore::open(&db).expect("fewer paths after removals are not damage");
        assert_eq!(store.path_count(SIG_A).unwrap(), 2);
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
    fn the_sled_store_is_object_safe_and_shareable() {
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send_sync::<SledStore>();
        let (_dir, store) = tmp_store();
        let boxed: Box<dyn Store> = Box::new(store);
        assert!(format!("{boxed:?}").starts_with("SledStore"));
    }
}
