//! `lgp scenario check`: every shipped scenario passes; a start posture or an object outside
//! the graph's box, and a file `lgp plan` would refuse, are each reported with what to change.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use common::{lgp, root, stderr};

#[test]
fn shipped_scenarios_pass() {
    for name in ["pick_place", "sorting_hsr", "table_clearing"] {
        let o = lgp(&[
            "scenario",
            "check",
            &format!("scenarios/{name}.toml"),
            "--seeds",
            "1-3",
        ]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(
            out.contains(&format!("scenario '{name}' is fine for seeds 1-3")),
            "{out}"
        );
    }
}

/// pick_place.toml with its `[graph]` box replaced (the file's paths are relative to it, so
/// the copy goes beside it under a unique name).
fn with_box(tag: &str, lo: &str, hi: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(root().join("scenarios/pick_place.toml")).unwrap();
    let text = text
        .replace(
            "bounds_min = [-0.6, -1.6, 0.72]",
            &format!("bounds_min = {lo}"),
        )
        .replace(
            "bounds_max = [2.2, 1.6, 1.15]",
            &format!("bounds_max = {hi}"),
        );
    assert!(
        text.contains(lo) && text.contains(hi),
        "the box lines moved"
    );
    let path = root().join(format!(
        "scenarios/.check-{tag}-{}.toml",
        std::process::id()
    ));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_start_or_objects_outside_the_graph_box_are_named() {
    // A box that starts beyond the robot's reach at rest: the start posture is outside.
    let path = with_box("start", "[0.9, -1.6, 0.72]", "[2.2, 1.6, 1.15]");
    let o = lgp(&[
        "scenario",
        "check",
        path.to_str().unwrap(),
        "--seeds",
        "1-2",
    ]);
    std::fs::remove_file(&path).unwrap();
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("the start posture's end effector"), "{e}");
    assert!(e.contains("widen [graph] bounds_min / bounds_max"), "{e}");
    assert!(
        e.trim().lines().last().unwrap().starts_with("error: "),
        "{e}"
    );
    // A box too low for the blocks on the table: every object, per seed.
    let path = with_box("low", "[-0.6, -1.6, 0.10]", "[2.2, 1.6, 0.30]");
    let o = lgp(&["scenario", "check", path.to_str().unwrap(), "--seeds", "4"]);
    std::fs::remove_file(&path).unwrap();
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("seed 4: object 'block_"), "{e}");
}

#[test]
fn a_file_plan_would_refuse_is_refused_with_its_key() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("bad.toml");
    std::fs::write(&f, "robot = 3\n").unwrap();
    let o = lgp(&["scenario", "check", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.starts_with("error: ") && e.contains("bad.toml"), "{e}");
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    // Bad seeds are bad input too.
    let o = lgp(&[
        "scenario",
        "check",
        "scenarios/pick_place.toml",
        "--seeds",
        "5-1",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--seeds 5-1"), "{}", stderr(&o));
}
