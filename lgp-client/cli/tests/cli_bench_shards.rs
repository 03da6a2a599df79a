//! `lgp bench` in pieces: four shards merged into the one-process bench, run for run; a bench
//! killed part-way kept what it finished and `--resume` finished it; and what is refused (a
//! shard that would repair a graph of its own, an unfinished folder overwritten, a merge with
//! a shard missing or of another bench).

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use std::collections::HashMap;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{lgp, read_csv, root, stderr};

/// The columns a run's outcome is judged by (times vary from run to run; these must not).
const OUTCOME: [&str; 10] = [
    "mode",
    "seed",
    "success",
    "status",
    "path_length_m",
    "steps",
    "expanded",
    "cost",
    "library_hits",
    "duration_s",
];

fn runs(dir: &Path) -> Vec<HashMap<String, String>> {
    read_csv(&dir.join("runs.csv")).1
}

fn outcomes(dir: &Path) -> Vec<Vec<String>> {
    runs(dir)
        .iter()
        .map(|r| OUTCOME.iter().map(|c| r[*c].clone()).collect())
        .collect()
}

fn ok(o: &Output) {
    assert!(o.status.success(), "stderr: {}", stderr(o));
}

fn one_error_line(o: &Output) -> String {
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let err = stderr(o);
    assert!(err.starts_with("error: "), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    err
}

fn bench(extra: &[&str], out: &Path) -> Output {
    let mut args = vec![
        "bench",
        "--scenario",
        "scenarios/pick_place.toml",
        "-q",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    lgp(&args)
}

#[test]
fn four_shards_merge_into_the_one_process_bench() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    let common = [
        "--modes",
        "rlgp",
        "--runs",
        "4",
        "--first-seed",
        "3",
        "--fresh-graph",
    ];
    ok(&bench(&common, &whole));
    let mut shards = Vec::new();
    for k in 0..4 {
        let out = dir.path().join(format!("shard{k}"));
        let shard = format!("{k}/4");
        let mut args = common.to_vec();
        args.extend(["--shard", shard.as_str()]);
        ok(&bench(&args, &out));
        // Each shard ran its own seed: position k of 3..=6.
        let rows = runs(&out);
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0]["seed"], (3 + k).to_string());
        let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
        assert!(summary.contains(&format!("shard {k}/4")), "{summary}");
        shards.push(out);
    }
    let merged = dir.path().join("merged");
    let mut args = vec!["bench", "merge"];
    // In any order.
    for s in shards.iter().rev() {
        args.push(s.to_str().unwrap());
    }
    args.extend(["--out", merged.to_str().unwrap()]);
    let o = lgp(&args);
    ok(&o);
    let expected = outcomes(&whole);
    assert_eq!(expected.len(), 4);
    assert!(
        runs(&whole).iter().any(|r| r["success"] == "true"),
        "no run of the bench succeeded: {expected:?}"
    );
    assert_eq!(outcomes(&merged), expected);
    for file in [
        "runs.json",
        "summary.md",
        "bench.svg",
        "bench.json",
        "runs.jsonl",
    ] {
        assert!(merged.join(file).is_file(), "{file} missing");
    }
    let summary = std::fs::read_to_string(merged.join("summary.md")).unwrap();
    assert!(summary.contains("4 shard(s) merged"), "{summary}");
    assert!(summary.contains("seeds 3..=6"), "{summary}");
    // The merged folder is a whole bench: resuming it runs nothing and changes nothing.
    let o = bench(&[&common[..], &["--resume"]].concat(), &merged);
    ok(&o);
    assert_eq!(outcomes(&merged), expected);

    // A shard left out, or given twice, is refused.
    let o = lgp(&[
        "bench",
        "merge",
        shards[0].to_str().unwrap(),
        shards[1].to_str().unwrap(),
        shards[1].to_str().unwrap(),
        "--out",
        dir.path().join("m2").to_str().unwrap(),
    ]);
    assert!(one_error_line(&o).contains("given twice"));
    let o = lgp(&[
        "bench",
        "merge",
        shards[0].to_str().unwrap(),
        shards[1].to_str().unwrap(),
        shards[3].to_str().unwrap(),
        "--out",
        dir.path().join("m3").to_str().unwrap(),
    ]);
    let err = one_error_line(&o);
    assert!(err.contains("2/4") && err.contains("not among"), "{err}");
    // A whole bench is not a shard of the sharded one.
    let o = lgp(&[
        "bench",
        "merge",
        shards[0].to_str().unwrap(),
        whole.to_str().unwrap(),
        "--out",
        dir.path().join("m4").to_str().unwrap(),
    ]);
    assert!(one_error_line(&o).contains("different benches"));
}

/// Lines in `dir/runs.jsonl` (0 when it is not there yet).
fn journal_lines(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("runs.jsonl")).map_or(0, |t| t.lines().count())
}

#[test]
fn an_interrupted_bench_keeps_its_runs_and_resume_finishes_it() {
    let dir = tempfile::tempdir().unwrap();
    let common = ["--modes", "baseline", "--runs", "6"];
    let whole = dir.path().join("whole");
    ok(&bench(&common, &whole));

    // The same bench, killed once two runs are written.
    let cut = dir.path().join("cut");
    let mut child = Command::new(env!("CARGO_BIN_EXE_lgp"))
        .args(["bench", "--scenario", "scenarios/pick_place.toml", "-q"])
        .args(common)
        .args(["--out", cut.to_str().unwrap()])
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while journal_lines(&cut) < 2 && started.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    let status = child.wait().unwrap();
    let kept = journal_lines(&cut);
    assert!(!status.success(), "the bench finished before it was killed");
    assert!((2..6).contains(&kept), "{kept} runs kept");
    assert!(!cut.join("runs.csv").exists());
    // A run cut short while being written, as a kill can leave it.
    let mut text = std::fs::read_to_string(cut.join("runs.jsonl")).unwrap();
    text.push_str("{\"scenario\":\"pick_pla");
    std::fs::write(cut.join("runs.jsonl"), text).unwrap();

    // Starting again without --resume would lose the finished runs: refused.
    let err = one_error_line(&bench(&common, &cut));
    assert!(
        err.contains("unfinished") && err.contains("--resume"),
        "{err}"
    );
    // Another bench is not resumed into it.
    let err = one_error_line(&bench(
        &["--modes", "baseline", "--runs", "7", "--resume"],
        &cut,
    ));
    assert!(
        err.contains("another bench") && err.contains("seeds"),
        "{err}"
    );

    let o = bench(&[&common[..], &["--resume"]].concat(), &cut);
    ok(&o);
    assert_eq!(journal_lines(&cut), 6);
    assert_eq!(outcomes(&cut), outcomes(&whole));
}

#[test]
fn a_shard_that_would_repair_its_own_graph_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let err = one_error_line(&bench(&["--shard", "1/4"], &out));
    assert!(err.contains("--fresh-graph"), "{err}");
    let err = one_error_line(&bench(&["--shard", "4/4", "--fresh-graph"], &out));
    assert!(err.contains("0-based"), "{err}");
    // --fresh-graph is the in-process graph's: not with a server or a library.
    let o = bench(&["--fresh-graph", "--server", "127.0.0.1:1"], &out);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    assert!(stderr(&o).contains("--fresh-graph"), "{}", stderr(&o));
    assert!(!out.join("bench.json").exists());
}
