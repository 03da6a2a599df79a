//! `lgp bench`: a short bench of the pick-and-place scenario in both modes, its files, a seed
//! whose task cannot be generated, and bad options.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use common::{lgp, read_csv, root};
use std::path::Path;
use std::process::Output;

const REQUIRED: [&str; 20] = [
    "scenario",
    "mode",
    "seed",
    "success",
    "planning_time_s",
    "path_length_m",
    "steps",
    "expanded",
    "candidates_tried",
    "path_optimisations",
    "heuristic_queries",
    "library_hits",
    "waypoint_queries",
    "straight_phases",
    "search_s",
    "keyframes_s",
    "path_s",
    "verify_s",
    "failure_level",
    "failure_reason",
];

#[test]
fn pick_place_bench_writes_rows_summary_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench");
    let o = lgp(&[
        "bench",
        "--scenario",
        "scenarios/pick_place.toml",
        "--runs",
        "2",
        "--modes",
        "rlgp,baseline",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );

    let (header, rows) = read_csv(&out.join("runs.csv"));
    for c in REQUIRED {
        assert!(
            header.iter().any(|h| h == c),
            "column {c} missing: {header:?}"
        );
    }
    assert_eq!(rows.len(), 4);
    let keys: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| (r["mode"].as_str(), r["seed"].as_str()))
        .collect();
    assert_eq!(
        keys,
        [
            ("rlgp", "1"),
            ("rlgp", "2"),
            ("baseline", "1"),
            ("baseline", "2")
        ]
    );
    for r in &rows {
        assert_eq!(r["scenario"], "pick_place");
        let success: bool = r["success"].parse().unwrap();
        let time: f64 = r["planning_time_s"].parse().unwrap();
        assert!(time > 0.0);
        let tried: usize = r["candidates_tried"].parse().unwrap();
        let optimised: usize = r["path_optimisations"].parse().unwrap();
        let restarts: usize = r["restarts"].parse().unwrap();
        // One path optimisation per attempt that reached level 3: a candidate's first, and
        // each restart or fresh stance.
        assert!(optimised <= tried + restarts, "{r:?}");
        if success {
            assert!(r["failure_level"].is_empty() && r["failure_reason"].is_empty());
            assert!(optimised >= 1);
            assert_eq!(r["steps"], "6");
            assert!(r["path_length_m"].parse::<f64>().unwrap() > 0.0);
        } else {
            assert!(!r["failure_level"].is_empty(), "{r:?}");
        }
        let queries: usize = r["heuristic_queries"].parse().unwrap();
        if r["mode"] == "baseline" {
            assert_eq!(queries, 0);
        } else {
            assert!(queries > 0);
        }
    }

    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("runs.json")).unwrap()).unwrap();
    let runs = json.as_array().unwrap();
    assert_eq!(runs.len(), 4);
    for (j, c) in runs.iter().zip(&rows) {
        assert_eq!(j["mode"], c["mode"].as_str());
        assert_eq!(j["seed"].as_u64().unwrap().to_string(), c["seed"]);
        assert_eq!(j["success"].as_bool().unwrap().to_string(), c["success"]);
    }

    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains("scenarios/pick_place.toml"), "{summary}");
    assert!(summary.contains("nproc "), "{summary}");
    assert!(summary.contains("--runs 2"), "{summary}");
    // The graph the runs shared, and what building it took.
    let graph = summary
        .lines()
        .find(|l| l.starts_with("- reachability graph: in-process, in memory ("))
        .unwrap_or_else(|| panic!("no graph line: {summary}"));
    assert!(
        graph.contains(" nodes, ") && graph.contains(" edges, built in "),
        "{graph}"
    );
    assert!(summary.contains("| rlgp | 2 |") && summary.contains("| baseline | 2 |"));
    // The same table is printed.
    assert!(
        stdout.contains("| rlgp | 2 |") && stdout.contains("| baseline | 2 |"),
        "{stdout}"
    );

    // Seed by seed: the counts agree with the rows.
    let verified = |mode: &str, seed: &str| {
        rows.iter()
            .find(|r| r["mode"] == mode && r["seed"] == seed)
            .map(|r| (r["success"] == "true").then(|| r["path_length_m"].parse::<f64>().unwrap()))
            .unwrap()
    };
    let (mut both, mut only_rlgp, mut only_baseline) = (0, 0, 0);
    let (mut shorter, mut equal, mut longer) = (0, 0, 0);
    for seed in ["1", "2"] {
        match (verified("rlgp", seed), verified("baseline", seed)) {
            (Some(a), Some(b)) => {
                both += 1;
                let d = a - b;
                if d < -1e-3 {
                    shorter += 1;
                } else if d > 1e-3 {
                    longer += 1;
                } else {
                    equal += 1;
                }
            }
            (Some(_), None) => only_rlgp += 1,
            (None, Some(_)) => only_baseline += 1,
            (None, None) => {}
        }
    }
    assert!(
        summary.contains("## rlgp against baseline, seed by seed"),
        "{summary}"
    );
    let row = format!(
        "| seed by seed | {both} | {only_rlgp} | {only_baseline} | {shorter} / {equal} / {longer} |"
    );
    assert!(summary.contains(&row), "{row} not in {summary}");
    let line = format!(
        "rlgp against baseline, seed by seed on the {both} both verified: base path shorter on \
         {shorter}, equal on {equal}, longer on {longer}"
    );
    assert!(stdout.contains(&line), "{line} not in {stdout}");

    let svg = std::fs::read_to_string(out.join("bench.svg")).unwrap();
    assert!(svg.starts_with("<svg") || svg.starts_with("<?xml"));
    assert!(svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains("rlgp") && svg.contains("baseline"));
}

#[test]
fn a_seed_without_a_task_is_a_failed_run() {
    // Three blocks in a region of one point: no seed can place them 5 cm apart.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("scenarios/pick_place.toml")).unwrap();
    let scenarios = root().join("scenarios").canonicalize().unwrap();
    let text = text
        .replace(
            "robot = \"../robots/pr2\"",
            &format!(
                "robot = {:?}",
                scenarios.join("../robots/pr2").display().to_string()
            ),
        )
        .replace(
            "domain = \"domains/pick_place.pddl\"",
            &format!(
                "domain = {:?}",
                scenarios
                    .join("domains/pick_place.pddl")
                    .display()
                    .to_string()
            ),
        )
        .replace("min = [0.88, -0.6]", "min = [1.0, -0.3]")
        .replace("max = [1.12, 0.15]", "max = [1.0, -0.3]");
    let scenario = dir.path().join("crowded.toml");
    std::fs::write(&scenario, text).unwrap();
    let out = dir.path().join("out");
    let o = lgp(&[
        "bench",
        "--scenario",
        scenario.to_str().unwrap(),
        "--runs",
        "2",
        "--first-seed",
        "5",
        "--modes",
        "baseline",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let (_, rows) = read_csv(&out.join("runs.csv"));
    assert_eq!(rows.len(), 2);
    for (r, seed) in rows.iter().zip(["5", "6"]) {
        assert_eq!(r["seed"], seed);
        assert_eq!(r["success"], "false");
        assert_eq!(r["failure_level"], "task");
        assert!(r["failure_reason"].contains("could not place"), "{r:?}");
        assert_eq!(r["planning_time_s"], "");
    }
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        summary.contains("| baseline | 2 | 0.0 % (0/2) | - |"),
        "{summary}"
    );
    // One mode: nothing to compare seed by seed.
    assert!(!summary.contains("seed by seed"), "{summary}");
    assert!(out.join("bench.svg").exists());
}

fn one_error_line(o: &Output) -> String {
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(err.starts_with("error: "), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    err
}

#[test]
fn bad_options_are_one_readable_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();
    let base = [
        "bench",
        "--scenario",
        "scenarios/pick_place.toml",
        "--out",
        out,
    ];
    let with = |extra: &[&str]| {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        lgp(&args)
    };
    let err = one_error_line(&with(&["--modes", "rlgp,fast"]));
    assert!(err.contains("'fast'"), "{err}");
    let err = one_error_line(&with(&["--runs", "0"]));
    assert!(err.contains("--runs"), "{err}");
    let err = one_error_line(&with(&["--jobs", "0"]));
    assert!(err.contains("--jobs"), "{err}");
    let err = one_error_line(&lgp(&[
        "bench",
        "--scenario",
        "scenarios/nope.toml",
        "--out",
        out,
    ]));
    assert!(err.contains("nope.toml"), "{err}");
    // Nothing was written for a bench that did not run.
    assert!(!Path::new(out).exists());
}
