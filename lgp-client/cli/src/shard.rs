//! A bench in pieces: shards, a journal written as runs finish, resuming, and merging.
//!
//! A bench folder holds `bench.json` (what the bench is: scenario, workspace signature, modes,
//! seeds, its shard, whether each run starts from a fresh graph) and `runs.jsonl` (one row per
//! finished run, appended and made durable as each run finishes). An interrupted bench keeps
//! every run it finished; `--resume` runs only the rest. `--shard K/N` runs the seeds at
//! positions `K, K + N, K + 2N, ...` of the bench (0-based, like a Kubernetes Indexed Job's
//! `JOB_COMPLETION_INDEX`), and [`merge`] puts the `N` folders together into the folder the
//! one-process bench would have written.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::bench::{BenchError, Row};

/// The journal file of a bench folder.
pub const JOURNAL: &str = "runs.jsonl";
/// The manifest file of a bench folder.
pub const MANIFEST: &str = "bench.json";
/// The manifest's format version.
pub const FORMAT: u32 = 1;

/// Which share of a bench's seeds one process runs: positions `index, index + count, ...`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 0-based, below `count`.
    pub index: u64,
    /// How many shards the bench is cut into (at least 1).
    pub count: u64,
}

impl Shard {
    /// The whole bench: shard 0 of 1.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Parses `K/N` (0 <= K < N).
    ///
    /// # Errors
    /// [`BenchError::Input`] saying what is wrong with the text.
    pub fn parse(text: &str) -> Result<Shard, BenchError> {
        let bad = |why: &str| {
            BenchError::Input(format!(
                "--shard '{text}': {why} (expected K/N with 0 <= K < N, e.g. 0/4 .. 3/4)"
            ))
        };
        let (k, n) = text.split_once('/').ok_or_else(|| bad("no '/'"))?;
        let index: u64 = k
            .trim()
            .parse()
            .map_err(|_| bad("K is not a whole number"))?;
        let count: u64 = n
            .trim()
            .parse()
            .map_err(|_| bad("N is not a whole number"))?;
        if count == 0 {
            return Err(bad("N must be at least 1"));
        }
        if index >= count {
            return Err(bad(&format!(
                "K is 0-based, so it must be below N (the last shard of {count} is {}/{count})",
                count - 1
            )));
        }
        Ok(Shard { index, count })
    }

    /// Whether the run at `position` (0-based, in seed order) is this shard's.
    pub fn owns(&self, position: u64) -> bool {
        position % self.count == self.index
    }

    /// How many of `runs` positions are this shard's.
    pub fn share(&self, runs: u64) -> u64 {
        runs / self.count + u64::from(runs % self.count > self.index)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What a bench folder holds (`bench.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`FORMAT`].
    pub format: u32,
    /// The scenario file as given.
    pub scenario_file: String,
    /// The scenario's name.
    pub scenario: String,
    /// The workspace signature (robot, static world, graph parameters).
    pub signature: String,
    /// Modes, in the order they run.
    pub modes: Vec<String>,
    /// First seed of the whole bench.
    pub first_seed: u64,
    /// Runs per mode of the whole bench.
    pub runs: u64,
    /// This folder's share.
    pub shard: Shard,
    /// Whether every rlgp run started from the graph as built.
    pub fresh_graph: bool,
    /// Threads per mode.
    pub jobs: usize,
    /// Where the graph came from.
    pub reachability: String,
}

impl Manifest {
    /// The (mode, seed) runs this folder's bench is made of.
    pub fn planned(&self) -> BTreeSet<(String, u64)> {
        let mut out = BTreeSet::new();
        for mode in &self.modes {
            for position in 0..self.runs {
                if self.shard.owns(position) {
                    out.insert((mode.clone(), self.first_seed + position));
                }
            }
        }
        out
    }

    /// What differs between this bench and `other`, apart from the shard and how it ran
    /// (jobs, where the graph came from); empty when they are the same bench.
    pub fn differences(&self, other: &Manifest) -> Vec<String> {
        let mut out = Vec::new();
        if self.signature != other.signature {
            out.push(format!(
                "workspace {} against {} (scenario {} against {})",
                self.signature, other.signature, self.scenario_file, other.scenario_file
            ));
        }
        if self.modes != other.modes {
            out.push(format!(
                "modes {} against {}",
                self.modes.join(","),
                other.modes.join(",")
            ));
        }
        if (self.first_seed, self.runs) != (other.first_seed, other.runs) {
            out.push(format!(
                "seeds {}..={} against {}..={}",
                self.first_seed,
                self.first_seed + self.runs.saturating_sub(1),
                other.first_seed,
                other.first_seed + other.runs.saturating_sub(1)
            ));
        }
        if self.shard.count != other.shard.count {
            out.push(format!(
                "{} shards against {}",
                self.shard.count, other.shard.count
            ));
        }
        if self.fresh_graph != other.fresh_graph {
            out.push(format!(
                "--fresh-graph {} against {}",
                on_off(self.fresh_graph),
                on_off(other.fresh_graph)
            ));
        }
        out
    }
}

fn on_off(b: bool) -> &'static str {
    if b { "on" } else { "off" }
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> BenchError {
    BenchError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Reads `dir/bench.json`; `None` when there is none.
///
/// # Errors
/// [`BenchError::Input`] when it cannot be read or is not a manifest.
pub fn read_manifest(dir: &Path) -> Result<Option<Manifest>, BenchError> {
    let path = dir.join(MANIFEST);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(BenchError::Input(format!(
                "cannot read {}: {e}",
                path.display()
            )));
        }
    };
    let manifest: Manifest = serde_json::from_str(&text).map_err(|e| {
        BenchError::Input(format!(
            "{}: not a bench manifest ({e}); the folder was not written by lgp bench, or was damaged",
            path.display()
        ))
    })?;
    if manifest.format != FORMAT {
        return Err(BenchError::Input(format!(
            "{}: format {} is not the {FORMAT} this lgp reads",
            path.display(),
            manifest.format
        )));
    }
    Ok(Some(manifest))
}

/// Writes `dir/bench.json` (through a temporary file, so a crash leaves the old one or the new).
///
/// # Errors
/// [`BenchError::Write`].
pub fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<(), BenchError> {
    let path = dir.join(MANIFEST);
    let partial = dir.join(format!("{MANIFEST}.partial"));
    let mut text = serde_json::to_string_pretty(manifest).map_err(|e| io_error(&path, e))?;
    text.push('\n');
    let mut f = File::create(&partial).map_err(|e| io_error(&partial, e))?;
    f.write_all(text.as_bytes())
        .and_then(|()| f.sync_all())
        .map_err(|e| io_error(&partial, e))?;
    std::fs::rename(&partial, &path).map_err(|e| io_error(&path, e))
}

/// The runs a journal holds, and whether its last line was cut short (a run being written
/// when the bench was stopped), which is then left out.
#[derive(Debug, Clone, PartialEq)]
pub struct Journal {
    /// The finished runs, in the order they were written.
    pub rows: Vec<Row>,
    /// Bytes of whole lines (a cut-short last line starts here).
    pub whole_bytes: u64,
    /// Whether a cut-short last line was left out.
    pub torn: bool,
}

/// Reads `dir/runs.jsonl` (an empty journal when there is none).
///
/// # Errors
/// [`BenchError::Input`] when a line other than the last does not read as a run: the file
/// was damaged, and nothing is guessed.
pub fn read_journal(dir: &Path) -> Result<Journal, BenchError> {
    let path = dir.join(JOURNAL);
    let file = match File::open(&path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Ok(Journal {
                rows: Vec::new(),
                whole_bytes: 0,
                torn: false,
            });
        }
        Err(e) => {
            return Err(BenchError::Input(format!(
                "cannot read {}: {e}",
                path.display()
            )));
        }
    };
    let mut reader = BufReader::new(file);
    let mut rows = Vec::new();
    let mut whole_bytes = 0u64;
    let mut torn = false;
    let mut line = Vec::new();
    let mut number = 0usize;
    loop {
        line.clear();
        let n = reader
            .read_until(b'\n', &mut line)
            .map_err(|e| BenchError::Input(format!("cannot read {}: {e}", path.display())))?;
        if n == 0 {
            break;
        }
        number += 1;
        let ended = line.last() == Some(&b'\n');
        match serde_json::from_slice::<Row>(&line) {
            Ok(row) if ended => {
                rows.push(row);
                whole_bytes += n as u64;
            }
            // A line without its newline was being written when the bench stopped.
            Ok(_) => torn = true,
            Err(_) if !ended => torn = true,
            Err(e) => {
                return Err(BenchError::Input(format!(
                    "{}:{number}: not a run ({e}); the journal is damaged: remove that line to \
                     run the seed again",
                    path.display()
                )));
            }
        }
    }
    Ok(Journal {
        rows,
        whole_bytes,
        torn,
    })
}

/// Appends runs to a journal, each made durable before the next.
#[derive(Debug)]
pub struct JournalWriter {
    path: PathBuf,
    file: File,
}

impl JournalWriter {
    /// Opens `dir/runs.jsonl`: emptied when `keep` is 0, else cut to its first `keep` bytes
    /// (the whole lines of a journal being resumed).
    ///
    /// # Errors
    /// [`BenchError::Write`].
    pub fn open(dir: &Path, keep: u64) -> Result<JournalWriter, BenchError> {
        use std::io::{Seek, SeekFrom};
        let path = dir.join(JOURNAL);
        let mut file = OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| io_error(&path, e))?;
        file.set_len(keep)
            .and_then(|()| file.seek(SeekFrom::End(0)))
            .and_then(|_| file.sync_all())
            .map_err(|e| io_error(&path, e))?;
        Ok(JournalWriter { path, file })
    }

    /// Appends `row` as one line and makes it durable.
    ///
    /// # Errors
    /// [`BenchError::Write`].
    pub fn append(&mut self, row: &Row) -> Result<(), BenchError> {
        let mut line = serde_json::to_vec(row).map_err(|e| io_error(&self.path, e))?;
        line.push(b'\n');
        self.file
            .write_all(&line)
            .and_then(|()| self.file.sync_data())
            .map_err(|e| io_error(&self.path, e))
    }
}

/// What a resumed bench starts from: the runs already done, and the journal's length to keep.
#[derive(Debug, Clone, PartialEq)]
pub struct Resumed {
    /// Runs of this bench already finished.
    pub rows: Vec<Row>,
    /// Bytes of the journal to keep.
    pub keep: u64,
    /// Whether a cut-short last line was dropped.
    pub torn: bool,
}

/// Decides how a bench starts in `dir` given what is there.
///
/// With `resume`, a folder that holds a bench must hold the same one (its manifest equal to
/// `manifest` but for how it ran): its finished runs are kept; an empty folder starts anew. Without, a folder that holds an unfinished bench
/// is refused (the finished runs would be lost), and a finished one is overwritten.
///
/// # Errors
/// [`BenchError::Input`] saying what differs or what would be lost.
pub fn start(dir: &Path, manifest: &Manifest, resume: bool) -> Result<Resumed, BenchError> {
    let found = read_manifest(dir)?;
    let fresh = Resumed {
        rows: Vec::new(),
        keep: 0,
        torn: false,
    };
    // Nothing there yet: `--resume` starts the bench, so that a job retried from scratch and
    // one retried part-way can run the same command.
    let Some(found) = found else {
        return Ok(fresh);
    };
    let journal = read_journal(dir)?;
    let planned = found.planned();
    let done: BTreeSet<(String, u64)> = journal
        .rows
        .iter()
        .map(|r| (r.mode.clone(), r.seed))
        .filter(|k| planned.contains(k))
        .collect();
    if !resume {
        if done.len() < planned.len() && !done.is_empty() {
            return Err(BenchError::Input(format!(
                "{} holds an unfinished bench ({} of {} runs done); --resume continues it, or \
                 remove {} to start again",
                dir.display(),
                done.len(),
                planned.len(),
                dir.join(JOURNAL).display()
            )));
        }
        return Ok(fresh);
    }
    let mut differences = found.differences(manifest);
    if found.shard != manifest.shard && found.shard.count == manifest.shard.count {
        differences.push(format!("shard {} against {}", found.shard, manifest.shard));
    }
    if !differences.is_empty() {
        return Err(BenchError::Input(format!(
            "--resume: {} holds another bench: {}",
            dir.display(),
            differences.join("; ")
        )));
    }
    let mut seen = BTreeSet::new();
    let rows = journal
        .rows
        .into_iter()
        .filter(|r| planned.contains(&(r.mode.clone(), r.seed)))
        .filter(|r| seen.insert((r.mode.clone(), r.seed)))
        .collect();
    Ok(Resumed {
        rows,
        keep: journal.whole_bytes,
        torn: journal.torn,
    })
}

/// Sorts rows by mode (in `modes` order) and then by seed.
pub fn sort_rows(rows: &mut [Row], modes: &[String]) {
    let rank = |m: &str| modes.iter().position(|x| x == m).unwrap_or(usize::MAX);
    rows.sort_by_key(|r| (rank(&r.mode), r.seed));
}

/// A merged bench: the manifest of the whole bench and all its runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Merged {
    /// The whole bench (shard 0/1), as the shards described it.
    pub manifest: Manifest,
    /// Every run, by mode and then seed.
    pub rows: Vec<Row>,
}

/// Puts the shard folders `dirs` of one bench together.
///
/// Every folder must hold a finished shard of the same bench, each shard once, all of them
/// there.
///
/// # Errors
/// [`BenchError::Input`] naming the folder and what is wrong (another bench, a shard twice or
/// missing, an unfinished shard).
pub fn merge(dirs: &[PathBuf]) -> Result<Merged, BenchError> {
    let Some(first_dir) = dirs.first() else {
        return Err(BenchError::Input(
            "bench merge needs at least one bench folder".to_string(),
        ));
    };
    let mut by_index: BTreeMap<u64, (PathBuf, Manifest, Vec<Row>)> = BTreeMap::new();
    let mut reference: Option<(PathBuf, Manifest)> = None;
    for dir in dirs {
        let manifest = read_manifest(dir)?.ok_or_else(|| {
            BenchError::Input(format!(
                "{}: no {MANIFEST}; not a folder written by lgp bench",
                dir.display()
            ))
        })?;
        if let Some((ref_dir, ref_manifest)) = &reference {
            let differences = ref_manifest.differences(&manifest);
            if !differences.is_empty() {
                return Err(BenchError::Input(format!(
                    "{} and {} are shards of different benches: {}",
                    ref_dir.display(),
                    dir.display(),
                    differences.join("; ")
                )));
            }
        } else {
            reference = Some((dir.clone(), manifest.clone()));
        }
        let journal = read_journal(dir)?;
        let planned = manifest.planned();
        let mut rows = Vec::new();
        let mut seen = BTreeSet::new();
        for row in journal.rows {
            let key = (row.mode.clone(), row.seed);
            if planned.contains(&key) && seen.insert(key) {
                rows.push(row);
            }
        }
        if seen.len() < planned.len() {
            let missing: Vec<String> = planned
                .difference(&seen)
                .take(5)
                .map(|(m, s)| format!("{m} seed {s}"))
                .collect();
            return Err(BenchError::Input(format!(
                "{}: shard {} is unfinished ({} of {} runs; missing {}{}); `lgp bench ... \
                 --shard {} --resume` finishes it",
                dir.display(),
                manifest.shard,
                seen.len(),
                planned.len(),
                missing.join(", "),
                if planned.len() - seen.len() > missing.len() {
                    ", ..."
                } else {
                    ""
                },
                manifest.shard
            )));
        }
        if let Some((other, _, _)) = by_index.get(&manifest.shard.index) {
            return Err(BenchError::Input(format!(
                "shard {} is given twice: {} and {}",
                manifest.shard,
                other.display(),
                dir.display()
            )));
        }
        by_index.insert(manifest.shard.index, (dir.clone(), manifest, rows));
    }
    let (_, reference) = reference
        .ok_or_else(|| BenchError::Input(format!("{}: nothing to merge", first_dir.display())))?;
    let count = reference.shard.count;
    let missing: Vec<String> = (0..count)
        .filter(|k| !by_index.contains_key(k))
        .map(|k| format!("{k}/{count}"))
        .collect();
    if !missing.is_empty() {
        return Err(BenchError::Input(format!(
            "shard(s) {} of the bench are not among the folders given",
            missing.join(", ")
        )));
    }
    let mut reachability: Vec<String> = Vec::new();
    let mut rows = Vec::new();
    for (_, manifest, shard_rows) in by_index.into_values() {
        if !reachability.contains(&manifest.reachability) {
            reachability.push(manifest.reachability.clone());
        }
        rows.extend(shard_rows);
    }
    sort_rows(&mut rows, &reference.modes);
    let manifest = Manifest {
        shard: Shard::WHOLE,
        reachability: format!("{count} shard(s) merged; {}", reachability.join("; ")),
        ..reference
    };
    Ok(Merged { manifest, rows })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a failed unwrap is a failed test
mod tests {
    use super::*;
    use lgp::search::Mode;

    fn manifest(shard: Shard) -> Manifest {
        Manifest {
            format: FORMAT,
            scenario_file: "scenarios/pick_place.toml".to_string(),
            scenario: "pick_place".to_string(),
            signature: "abc".to_string(),
            modes: vec!["rlgp".to_string(), "baseline".to_string()],
            first_seed: 3,
            runs: 5,
            shard,
            fresh_graph: true,
            jobs: 1,
            reachability: "in-process".to_string(),
        }
    }

    fn row(mode: Mode, seed: u64) -> Row {
        let mut r = Row::failed("pick_place", mode, seed, "task", String::new());
        r.success = seed.is_multiple_of(2);
        r.path_length_m = seed as f64 * 0.1;
        r
    }

    fn write_shard(dir: &Path, m: &Manifest, skip: Option<(&str, u64)>) {
        std::fs::create_dir_all(dir).unwrap();
        write_manifest(dir, m).unwrap();
        let mut w = JournalWriter::open(dir, 0).unwrap();
        for (mode, seed) in m.planned() {
            if skip == Some((mode.as_str(), seed)) {
                continue;
            }
            let mode = if mode == "rlgp" {
                Mode::Rlgp
            } else {
                Mode::Baseline
            };
            w.append(&row(mode, seed)).unwrap();
        }
    }

    #[test]
    fn shards_parse_and_bad_ones_are_named() {
        assert_eq!(Shard::parse("0/4").unwrap(), Shard { index: 0, count: 4 });
        assert_eq!(Shard::parse("3/4").unwrap(), Shard { index: 3, count: 4 });
        for (bad, why) in [
            ("4/4", "0-based"),
            ("1/0", "at least 1"),
            ("x/4", "K is not"),
            ("1-4", "no '/'"),
            ("1/-4", "N is not"),
        ] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.contains(why) && e.contains(bad), "{bad}: {e}");
        }
    }

    #[test]
    fn shards_cover_every_position_once() {
        for count in 1..7u64 {
            for runs in 0..20u64 {
                let mut total = 0;
                for position in 0..runs {
                    let owners = (0..count)
                        .filter(|&index| Shard { index, count }.owns(position))
                        .count();
                    assert_eq!(owners, 1);
                }
                for index in 0..count {
                    let s = Shard { index, count };
                    let owned = (0..runs).filter(|&p| s.owns(p)).count() as u64;
                    assert_eq!(s.share(runs), owned, "{s} of {runs}");
                    total += owned;
                }
                assert_eq!(total, runs);
            }
        }
    }

    #[test]
    fn a_journal_keeps_whole_lines_and_drops_a_torn_last_one() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = JournalWriter::open(dir.path(), 0).unwrap();
        w.append(&row(Mode::Rlgp, 3)).unwrap();
        w.append(&row(Mode::Rlgp, 4)).unwrap();
        drop(w);
        let whole = read_journal(dir.path()).unwrap();
        assert_eq!(whole.rows, vec![row(Mode::Rlgp, 3), row(Mode::Rlgp, 4)]);
        assert!(!whole.torn);
        // A run cut short while it was being written.
        let path = dir.path().join(JOURNAL);
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(b"{\"scenario\":\"pick_pl").unwrap();
        drop(f);
        let torn = read_journal(dir.path()).unwrap();
        assert_eq!(torn.rows.len(), 2);
        assert!(torn.torn);
        assert_eq!(torn.whole_bytes, whole.whole_bytes);
        // Resuming cuts it off and appends after the whole lines.
        let mut w = JournalWriter::open(dir.path(), torn.whole_bytes).unwrap();
        w.append(&row(Mode::Rlgp, 5)).unwrap();
        drop(w);
        let again = read_journal(dir.path()).unwrap();
        assert_eq!(again.rows.len(), 3);
        assert!(!again.torn);
        // A damaged line in the middle is refused, with its line number.
        let text = std::fs::read_to_string(&path).unwrap();
        let damaged = text.replacen("\"seed\":4", "\"seed\":\"four\"", 1);
        std::fs::write(&path, damaged).unwrap();
        let e = read_journal(dir.path()).unwrap_err().to_string();
        assert!(e.contains("runs.jsonl:2") && e.contains("damaged"), "{e}");
    }

    #[test]
    fn start_resumes_the_same_bench_and_refuses_to_lose_runs() {
        let dir = tempfile::tempdir().unwrap();
        let m = manifest(Shard { index: 1, count: 2 });
        // Nothing there: a fresh start, with or without --resume.
        assert!(start(dir.path(), &m, false).unwrap().rows.is_empty());
        assert!(start(dir.path(), &m, true).unwrap().rows.is_empty());
        // An unfinished shard (one run missing).
        write_shard(dir.path(), &m, Some(("baseline", 4)));
        let resumed = start(dir.path(), &m, true).unwrap();
        assert_eq!(resumed.rows.len(), m.planned().len() - 1);
        let e = start(dir.path(), &m, false).unwrap_err().to_string();
        assert!(e.contains("unfinished") && e.contains("--resume"), "{e}");
        // Another bench in the folder is not resumed.
        let other = Manifest {
            runs: 6,
            ..m.clone()
        };
        let e = start(dir.path(), &other, true).unwrap_err().to_string();
        assert!(e.contains("another bench") && e.contains("seeds"), "{e}");
        let other = Manifest {
            shard: Shard { index: 0, count: 2 },
            ..m.clone()
        };
        let e = start(dir.path(), &other, true).unwrap_err().to_string();
        assert!(e.contains("shard 1/2 against 0/2"), "{e}");
        // A finished bench is overwritten by a new one.
        write_shard(dir.path(), &m, None);
        assert!(start(dir.path(), &m, false).unwrap().rows.is_empty());
    }

    #[test]
    fn merge_puts_shards_together_and_refuses_what_does_not_fit() {
        let root = tempfile::tempdir().unwrap();
        let dirs: Vec<PathBuf> = (0..3).map(|k| root.path().join(format!("s{k}"))).collect();
        for (k, dir) in dirs.iter().enumerate() {
            write_shard(
                dir,
                &manifest(Shard {
                    index: k as u64,
                    count: 3,
                }),
                None,
            );
        }
        let whole = root.path().join("whole");
        write_shard(&whole, &manifest(Shard::WHOLE), None);
        let merged = merge(&[dirs[2].clone(), dirs[0].clone(), dirs[1].clone()]).unwrap();
        let mut expected = read_journal(&whole).unwrap().rows;
        sort_rows(&mut expected, &manifest(Shard::WHOLE).modes);
        assert_eq!(merged.rows, expected);
        assert_eq!(merged.manifest.shard, Shard::WHOLE);
        assert!(
            merged
                .manifest
                .differences(&manifest(Shard::WHOLE))
                .is_empty()
        );

        let e = merge(&dirs[..2]).unwrap_err().to_string();
        assert!(e.contains("2/3") && e.contains("not among"), "{e}");
        let e = merge(&[dirs[0].clone(), dirs[0].clone()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("given twice"), "{e}");
        let e = merge(&[dirs[0].clone(), whole.clone()])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("different benches") && e.contains("shards"),
            "{e}"
        );
        write_shard(
            &dirs[1],
            &manifest(Shard { index: 1, count: 3 }),
            Some(("rlgp", 4)),
        );
        let e = merge(&dirs).unwrap_err().to_string();
        assert!(
            e.contains("unfinished") && e.contains("rlgp seed 4") && e.contains("--resume"),
            "{e}"
        );
        let e = merge(&[root.path().join("nothing")])
            .unwrap_err()
            .to_string();
        assert!(e.contains("no bench.json"), "{e}");
        assert!(merge(&[]).is_err());
    }
}
