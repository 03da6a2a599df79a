//! A damaged solution library is loud: the real [`SledStore`] on temp dirs, and the real
//! `reach-server` binary. A healthy store reopens with every record; a new or empty directory
//! starts fresh; a flipped byte, a data file truncated to 0 or 1 byte or replaced by random
//! bytes, a removed `blobs/` folder (or its files), a missing data file and a damaged manifest
//! are each refused with [`StoreError::Damaged`] naming the problem and the directory (the
//! binary: one `error:` line, exit 1); `open_recovering` / `--recover` moves the store aside,
//! keeps what still checks and says how many records it kept. Every test is bounded in time.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use reach_core::store::{PathKey, Store, StoreError, StoredPath};
use reach_store::{MANIFEST_FILE, SledStore};

/// A workspace signature for the records written here.
const SIG: &str = "5151515151515151515151515151515151515151515151515151515151515151";

/// Path records written by [`populate`].
const N_PATHS: usize = 300;

/// Bound of one run of the binary.
const RUN_TIMEOUT: Duration = Duration::from_secs(60);

/// The PR2 description, absolute (the scenario's `robot` key resolves relative to its file).
const ROBOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../robots/pr2");

fn key(i: usize) -> PathKey {
    let x = i as f64 * 0.01;
    PathKey::new(
        &nalgebra::Point3::new(x, 0.0, 0.5),
        &nalgebra::Point3::new(x, 1.0, 0.5),
    )
    .0
}

fn path(i: usize) -> StoredPath {
    StoredPath {
        path: vec![vec![i as f64, 1.0], vec![i as f64, 2.0]],
        cost: i as f64,
        positions: vec![[0.0, 0.0, 0.5], [0.0, 1.0, 0.5]],
    }
}

/// A graph snapshot of `len` bytes that changes with `generation` (large ones go to `blobs/`).
fn graph(generation: u8, len: usize) -> Vec<u8> {
    (0..len)
        .map(|i| (i as u8).wrapping_mul(31) ^ generation)
        .collect()
}

/// Size of the stored graph: large enough for sled to keep it in `blobs/`.
const GRAPH_LEN: usize = 400_000;

/// A store in `db` with [`N_PATHS`] paths and a graph saved twice (an older one existed).
fn populate(db: &Path) {
    let store = SledStore::open(db).unwrap();
    store.save_graph(SIG, &graph(1, GRAPH_LEN)).unwrap();
    store.flush().unwrap();
    for i in 0..N_PATHS {
        store.put_path(SIG, &key(i), &path(i)).unwrap();
    }
    store.save_graph(SIG, &graph(2, GRAPH_LEN)).unwrap();
    store.flush().unwrap();
}

/// The damage problem of opening `db`, checked to name the directory.
fn refused(db: &Path) -> String {
    match SledStore::open(db) {
        Err(e @ StoreError::Damaged { .. }) => {
            let text = e.to_string();
            assert!(text.contains(&db.display().to_string()), "{text}");
            assert!(text.contains("--recover"), "{text}");
            assert!(!text.contains('\n'), "{text}");
            let StoreError::Damaged { problem, .. } = e else {
                unreachable!()
            };
            // Shown with --nocapture: the message of each case.
            eprintln!("refused: {problem}");
            problem
        }
        Err(other) => panic!("expected Damaged, got {other:?}"),
        Ok(store) => panic!(
            "a damaged store was opened ({} paths)",
            store.path_count(SIG).unwrap()
        ),
    }
}

/// Recovers `db`: the damaged store is moved aside (it still exists), the new one holds
/// exactly what the report says it kept, and opens cleanly afterwards.
fn recover(db: &Path) -> (usize, usize) {
    let (store, recovery) = SledStore::open_recovering(db).unwrap();
    let recovery = recovery.expect("the store was damaged");
    let text = recovery.to_string();
    eprintln!("{text}");
    assert!(
        text.contains(&format!("kept {} path records", recovery.paths_kept)),
        "{text}"
    );
    assert!(recovery.moved_to.is_dir(), "{text}");
    let name = recovery.moved_to.file_name().unwrap().to_string_lossy();
    assert!(name.starts_with("db.damaged-"), "{name}");
    let parent = db.parent().unwrap();
    let building: Vec<_> = std::fs::read_dir(parent)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("recovering"))
        .collect();
    assert!(
        building.is_empty(),
        "the new store was moved into place: {building:?}"
    );
    assert_eq!(store.path_count(SIG).unwrap(), recovery.paths_kept);
    for (k, p) in store.paths(SIG).unwrap() {
        let i = (k.a[0] as f64 / 10.0).round() as usize;
        assert_eq!(p, path(i), "a kept path is the one stored");
    }
    drop(store);
    let store = SledStore::open(db).unwrap();
    assert_eq!(store.path_count(SIG).unwrap(), recovery.paths_kept);
    (recovery.paths_kept, recovery.graphs_kept)
}

fn data_file(db: &Path) -> PathBuf {
    db.join("db")
}

#[test]
fn a_healthy_store_reopens_with_every_record_and_is_not_recovered() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    populate(&db);
    assert!(
        db.join("blobs").read_dir().unwrap().next().is_some(),
        "graph in blobs/"
    );
    for _ in 0..2 {
        let store = SledStore::open(&db).unwrap();
        assert_eq!(store.path_count(SIG).unwrap(), N_PATHS);
        assert_eq!(store.get_path(SIG, &key(7)).unwrap(), Some(path(7)));
        assert_eq!(store.load_graph(SIG).unwrap(), Some(graph(2, GRAPH_LEN)));
    }
    let (store, recovery) = SledStore::open_recovering(&db).unwrap();
    assert!(recovery.is_none());
    assert_eq!(store.path_count(SIG).unwrap(), N_PATHS);
    drop(store);
    let siblings: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(siblings.len(), 1, "nothing moved aside");
}

#[test]
fn a_new_or_empty_directory_starts_fresh() {
    let dir = tempfile::tempdir().unwrap();
    let new = dir.path().join("never-created");
    let store = SledStore::open(&new).unwrap();
    assert_eq!(store.path_count(SIG).unwrap(), 0);
    drop(store);
    assert!(new.join(MANIFEST_FILE).is_file());
    // Reopened, the fresh (empty) store is not taken for an emptied one.
    let _store = SledStore::open(&new).unwrap();

    // A new store stopped after its manifest, before sled's first files: still new.
    let stopped = dir.path().join("stopped");
    std::fs::create_dir(&stopped).unwrap();
    std::fs::copy(new.join(MANIFEST_FILE), stopped.join(MANIFEST_FILE)).unwrap();
    let store = SledStore::open(&stopped).unwrap();
    assert_eq!(store.path_count(SIG).unwrap(), 0);
    drop(store);
    // But a manifest that lists records, alone: the data file is missing.
    let lone = dir.path().join("lone");
    populate(&lone);
    let lone_manifest = dir.path().join("lone-manifest");
    std::fs::copy(lone.join(MANIFEST_FILE), &lone_manifest).unwrap();
    std::fs::remove_dir_all(&lone).unwrap();
    std::fs::create_dir(&lone).unwrap();
    std::fs::copy(&lone_manifest, lone.join(MANIFEST_FILE)).unwrap();
    let problem = refused(&lone);
    assert!(problem.contains("data file"), "{problem}");

    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let store = SledStore::open(&empty).unwrap();
    assert_eq!(store.path_count(SIG).unwrap(), 0);
}

#[test]
fn a_store_without_a_manifest_is_accepted_and_given_one() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    populate(&db);
    // As written before manifests existed.
    std::fs::remove_file(db.join(MANIFEST_FILE)).unwrap();
    let store = SledStore::open(&db).unwrap();
    assert_eq!(store.path_count(SIG).unwrap(), N_PATHS);
    drop(store);
    assert!(db.join(MANIFEST_FILE).is_file());
    // From now on its damage is seen.
    std::fs::write(data_file(&db), b"").unwrap();
    let problem = refused(&db);
    assert!(
        problem.contains("the last save left at least 300") || problem.contains("sled cannot"),
        "{problem}"
    );
}

#[test]
fn an_existing_store_with_neither_records_nor_a_manifest_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    drop(SledStore::open(&db).unwrap());
    std::fs::remove_file(db.join(MANIFEST_FILE)).unwrap();
    let problem = refused(&db);
    assert!(problem.contains("holds no records"), "{problem}");
    assert!(problem.contains(MANIFEST_FILE), "{problem}");
    assert_eq!(recover(&db), (0, 0));
}

#[test]
fn a_flipped_byte_in_the_data_file_is_refused_then_recovered() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    populate(&db);
    let mut bytes = std::fs::read(data_file(&db)).unwrap();
    // A byte inside the payload of a path record (after its magic and version).
    let at = bytes
        .windows(4)
        .position(|w| w == b"RLPT")
        .expect("a path record in the data file")
        + 12;
    bytes[at] ^= 0x40;
    std::fs::write(data_file(&db), &bytes).unwrap();
    let problem = refused(&db);
    // sled either hands back the damaged record, or silently drops what follows it (often
    // the newest graph, leaving an older one): each is seen.
    assert!(
        problem.contains("does not check")
            || problem.contains("records were lost")
            || problem.contains("rolled back"),
        "{problem}"
    );
    let (store, recovery) = SledStore::open_recovering(&db).unwrap();
    let recovery = recovery.unwrap();
    eprintln!("{recovery}");
    assert!(recovery.paths_kept < N_PATHS, "{recovery}");
    assert_eq!(store.path_count(SIG).unwrap(), recovery.paths_kept);
    // A graph kept that is not the last saved one is said to be older.
    if let Some(g) = store.load_graph(SIG).unwrap() {
        assert_eq!(recovery.graphs_kept, 1);
        let older = usize::from(g != graph(2, GRAPH_LEN));
        assert_eq!(recovery.older_graphs, older, "{recovery}");
        if older == 1 {
            assert!(
                recovery
                    .to_string()
                    .contains("older than the last one saved")
            );
        }
    }
}

#[test]
fn a_flipped_byte_anywhere_never_opens_a_store_with_less() {
    // Byte flips spread over the whole data file: each is refused, or (a byte sled never reads
    // again, such as the unused tail of a segment) the store opens with every record.
    let dir = tempfile::tempdir().unwrap();
    let pristine = dir.path().join("pristine");
    populate(&pristine);
    let original = std::fs::read(data_file(&pristine)).unwrap();
    let spots = 16;
    let mut refused_count = 0;
    for n in 0..spots {
        let db = dir.path().join(format!("db-{n}"));
        std::fs::create_dir_all(db.join("blobs")).unwrap();
        for entry in std::fs::read_dir(&pristine).unwrap() {
            let entry = entry.unwrap();
            if entry.file_type().unwrap().is_file() {
                std::fs::copy(entry.path(), db.join(entry.file_name())).unwrap();
            }
        }
        for entry in std::fs::read_dir(pristine.join("blobs")).unwrap() {
            let entry = entry.unwrap();
            std::fs::copy(entry.path(), db.join("blobs").join(entry.file_name())).unwrap();
        }
        let mut bytes = original.clone();
        let at = (bytes.len() - 1) * n / (spots - 1);
        bytes[at] ^= 0x10;
        std::fs::write(data_file(&db), &bytes).unwrap();
        match SledStore::open(&db) {
            Err(StoreError::Damaged { problem, .. }) => {
                assert!(problem.contains(&db.display().to_string()), "{problem}");
                refused_count += 1;
            }
            Err(other) => panic!("offset {at}: expected Damaged, got {other:?}"),
            Ok(store) => {
                assert_eq!(store.path_count(SIG).unwrap(), N_PATHS, "offset {at}");
                assert_eq!(
                    store.load_graph(SIG).unwrap(),
                    Some(graph(2, GRAPH_LEN)),
                    "offset {at}"
                );
                for i in 0..N_PATHS {
                    assert_eq!(store.get_path(SIG, &key(i)).unwrap(), Some(path(i)));
                }
            }
        }
    }
    eprintln!(
        "{refused_count} of {spots} flips over {} bytes refused, the rest harmless",
        original.len()
    );
    assert!(refused_count > 0);
}

#[test]
fn a_data_file_truncated_to_0_or_1_byte_is_refused() {
    for len in [0_usize, 1] {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("db");
        populate(&db);
        let bytes = std::fs::read(data_file(&db)).unwrap();
        std::fs::write(data_file(&db), &bytes[..len]).unwrap();
        let problem = refused(&db);
        assert!(
            problem.contains("the last save left") || problem.contains("sled cannot read"),
            "{len} bytes: {problem}"
        );
        assert_eq!(recover(&db), (0, 0), "{len} bytes: nothing left to keep");
    }
}

#[test]
fn a_data_file_replaced_by_random_bytes_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    populate(&db);
    let len = std::fs::metadata(data_file(&db)).unwrap().len() as usize;
    let mut random = vec![0_u8; len];
    std::fs::File::open("/dev/urandom")
        .unwrap()
        .read_exact(&mut random)
        .unwrap();
    std::fs::write(data_file(&db), &random).unwrap();
    let problem = refused(&db);
    assert!(
        problem.contains("the last save left") || problem.contains("sled cannot read"),
        "{problem}"
    );
    let _kept = recover(&db);
}

#[test]
fn a_removed_blobs_folder_or_its_files_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    populate(&db);
    std::fs::remove_dir_all(db.join("blobs")).unwrap();
    let problem = refused(&db);
    assert!(problem.contains("blobs"), "{problem}");
    assert!(problem.contains("is missing"), "{problem}");
    // What can be read is kept: every path (the graph was in blobs/).
    let (paths, graphs) = recover(&db);
    assert_eq!((paths, graphs), (N_PATHS, 0));

    // The folder there but emptied: the graph is gone or an older one.
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    populate(&db);
    for f in std::fs::read_dir(db.join("blobs")).unwrap() {
        std::fs::remove_file(f.unwrap().path()).unwrap();
    }
    let problem = refused(&db);
    assert!(problem.contains("graph"), "{problem}");
    assert_eq!(recover(&db).0, N_PATHS);
}

#[test]
fn a_missing_data_file_or_a_damaged_manifest_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    populate(&db);
    std::fs::remove_file(data_file(&db)).unwrap();
    let problem = refused(&db);
    assert!(problem.contains("data file"), "{problem}");
    assert!(
        problem.contains(&data_file(&db).display().to_string()),
        "{problem}"
    );
    assert_eq!(recover(&db).0, 0);

    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    populate(&db);
    let manifest = db.join(MANIFEST_FILE);
    let mut bytes = std::fs::read(&manifest).unwrap();
    bytes[9] ^= 0x01;
    std::fs::write(&manifest, &bytes).unwrap();
    let problem = refused(&db);
    assert!(problem.contains(MANIFEST_FILE), "{problem}");
    assert!(problem.contains("checksum"), "{problem}");
    // Every record checks: all are kept.
    assert_eq!(recover(&db), (N_PATHS, 1));
}

// --- the binary ------------------------------------------------------------------------------

/// A one-table scenario with a small graph, written into `dir`.
fn scenario(dir: &Path) -> PathBuf {
    let text = format!(
        "robot = {ROBOT:?}\nname = \"damage\"\n\n\
         [[box]]\nname = \"table\"\nkind = \"table\"\nsize = [0.8, 1.2, 0.1]\n\
         position = [1.6, 0.0, 0.6]\n\n\
         [graph]\nbounds_min = [0.3, -1.5, 0.7]\nbounds_max = [2.2, 1.5, 1.1]\n\
         n_nodes = 30\nseed = 5\n"
    );
    let path = dir.join("damage.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Runs the binary until it exits (bounded): its exit code and stderr.
fn run_to_exit(scenario: &Path, db: &Path, extra: &[&str]) -> (Option<i32>, String) {
    let err_file = db.with_extension("stderr");
    let mut child = common::server_command(scenario, db, extra, "info")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&err_file).unwrap())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > RUN_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the server did not exit within {RUN_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    (status.code(), std::fs::read_to_string(&err_file).unwrap())
}

#[test]
fn the_binary_refuses_a_damaged_db_with_one_line_and_recovers_with_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = scenario(dir.path());
    let db = dir.path().join("db");
    populate(&db);
    // Healthy: it starts, restores nothing for its own workspace but keeps the library.
    {
        let mut server = common::Server::start(&scenario, &db, &["--no-build"]);
        assert!(server.terminate().success());
    }
    assert_eq!(
        SledStore::open(&db).unwrap().path_count(SIG).unwrap(),
        N_PATHS
    );

    // One path record scribbled over with plain sled: refused, naming it and the directory.
    let victim = {
        let raw = sled::Config::new().path(&db).open().unwrap();
        let tree = raw.open_tree("paths").unwrap();
        let (k, _) = tree.iter().nth(10).unwrap().unwrap();
        tree.insert(&k, &b"scribbled"[..]).unwrap();
        raw.flush().unwrap();
        hex::encode(&k[k.len() - 48..])
    };
    let (code, stderr) = run_to_exit(&scenario, &db, &["--no-build"]);
    assert_eq!(code, Some(1), "{stderr}");
    let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(errors.len(), 1, "{stderr}");
    let line = errors[0];
    assert!(line.contains("is damaged"), "{line}");
    assert!(line.contains(&db.display().to_string()), "{line}");
    assert!(line.contains(&victim), "{line}");
    assert!(line.contains("--recover"), "{line}");
    assert_eq!(
        stderr.lines().last(),
        Some(line),
        "the error is the last line"
    );
    assert!(
        !dir.path().read_dir().unwrap().any(|e| e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .contains("damaged"))
    );

    // With --recover: moved aside, the count said, serving.
    let log = dir.path().join("recover.log");
    let mut server =
        common::Server::start_log_to(&scenario, &db, &["--no-build", "--recover"], "info", &log);
    assert!(server.terminate().success());
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(
        text.contains(&format!(
            "kept {} path records and 1 graphs, dropped 1 records",
            N_PATHS - 1
        )),
        "{text}"
    );
    let aside: Vec<_> = dir
        .path()
        .read_dir()
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("db.damaged-"))
        .collect();
    assert_eq!(aside.len(), 1, "{aside:?}");
    assert!(text.contains(&aside[0]), "{text}");
    assert_eq!(
        SledStore::open(&db).unwrap().path_count(SIG).unwrap(),
        N_PATHS - 1
    );

    // A truncated data file: refused too, and --recover on a healthy db changes nothing.
    std::fs::write(data_file(&db), b"x").unwrap();
    let (code, stderr) = run_to_exit(&scenario, &db, &["--no-build"]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("is damaged"), "{stderr}");
    let fresh = dir.path().join("fresh");
    let mut server = common::Server::start(&scenario, &fresh, &["--no-build", "--recover"]);
    assert!(server.terminate().success());
    assert!(!dir.path().join("fresh.damaged").exists());
    assert_eq!(
        dir.path()
            .read_dir()
            .unwrap()
            .filter(|e| e
                .as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("fresh"))
            .count(),
        1
    );
}
