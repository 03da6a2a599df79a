//! `lgp graph`: the graph picture of a scenario before and after queries, and its errors.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use common::{lgp, root};

use std::process::Output;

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
    assert!(svg.contains(lgp_tools::graph_svg::ADDED_COLOUR));
    assert!(svg.contains("queries: "));
}

/// The `error: ` lines of a run's stderr.
fn error_lines(o: &Output) -> Vec<String> {
    String::from_utf8_lossy(&o.stderr)
        .lines()
        .filter(|l| l.starts_with("error: "))
        .map(str::to_string)
        .collect()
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
        let errors = error_lines(&o);
        assert_eq!(errors.len(), 1, "{args:?}: {errors:?}");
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

#[test]
fn a_served_graph_is_drawn_and_repaired_by_the_queries() {
    use std::sync::Arc;

    let task = lgp::task::Task::load(&root().join("scenarios/pick_place.toml"), 3).unwrap();
    let engine = Arc::new(
        reach_core::Engine::open(
            Arc::clone(&task.workspace),
            Arc::new(reach_core::store::MemoryStore::new()),
        )
        .unwrap(),
    );
    engine.build(&mut |_| {}).unwrap();
    let nodes_before = engine.snapshot().nodes.len();
    let served = Arc::clone(&engine);
    let server = reach_server::background::Background::start(served).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("graph.svg");
    // The address as the server prints it (`listening on HOST:PORT`), no scheme.
    let url = server.url.trim_start_matches("http://").to_string();
    let o = lgp(&[
        "graph",
        "scenarios/pick_place.toml",
        "--queries",
        "5",
        "--seed",
        "3",
        "--server",
        &url,
        "--out",
        out.to_str().unwrap(),
    ]);
    let nodes_after = engine.snapshot().nodes.len();
    drop(server);
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.starts_with(&format!("graph pick_place: before {nodes_before} nodes")),
        "{stdout}"
    );
    assert!(stdout.contains("after 5 queries (5 answered"), "{stdout}");
    // The queries went to the server and repaired its graph (their end points at least).
    assert!(
        nodes_after > nodes_before,
        "{nodes_before} -> {nodes_after}"
    );
    assert!(
        stdout.contains(&format!("{nodes_after} nodes")),
        "the picture's after-graph is the server's: {stdout}"
    );
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.contains(">after 5 queries<"));
    assert!(svg.contains(r#"class="added-node""#));
}

#[test]
fn no_server_there_is_one_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("graph.svg");
    // Port 9 (discard) on loopback: nothing of ours listens there.
    let o = lgp(&[
        "graph",
        "scenarios/pick_place.toml",
        "--server",
        "http://127.0.0.1:9",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let errors = error_lines(&o);
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(
        errors[0].contains("cannot reach the reach-server"),
        "{errors:?}"
    );
    assert!(!out.exists());
}
