//! `lgp graph`: the graph picture of a scenario before and after queries, and its errors.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn lgp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lgp"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("runs lgp")
}

#[test]
fn pick_place_graph_before_and_after() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sub").join("graph.svg");
    let o = lgp(&[
        "graph",
        "scenarios/pick_place.toml",
        "--queries",
        "5",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    assert!(
        stdout.starts_with("graph pick_place: before 200 nodes"),
        "{stdout}"
    );
    assert!(stdout.contains("after 5 queries"), "{stdout}");
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.starts_with("<svg") || svg.starts_with("<?xml"));
    assert!(svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains(">before<"));
    assert!(svg.contains(">after 5 queries<"));
    // The queries add at least their end points, drawn green.
    assert!(svg.contains(r#"class="added-node""#));
    assert!(svg.contains(lgp::graph_svg::ADDED_COLOUR));
    assert!(svg.contains("queries: "));
}

#[test]
fn bad_input_is_one_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("graph.svg");
    for args in [
        vec!["graph", "scenarios/pick_place.toml", "--queries", "0"],
        vec!["graph", "scenarios/no_such_scenario.toml"],
    ] {
        let mut args = args;
        args.extend(["--out", out.to_str().unwrap()]);
        let o = lgp(&args);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let stderr = String::from_utf8_lossy(&o.stderr);
        let errors: Vec<&str> = stderr
            .lines()
            .filter(|l| l.starts_with("error: "))
            .collect();
        assert_eq!(errors.len(), 1, "{args:?}: {stderr}");
        assert!(o.stdout.is_empty(), "{args:?}");
        assert!(!out.exists(), "{args:?}");
    }
}

#[test]
fn a_cabinet_scene_queries_its_steps() {
    // table_clearing has no tray and no free-standing table: the queries go to the cabinet's
    // steps.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("graph.svg");
    let o = lgp(&[
        "graph",
        "scenarios/table_clearing.toml",
        "--queries",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("after 3 queries"), "{stdout}");
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.contains(">after 3 queries<"));
}
