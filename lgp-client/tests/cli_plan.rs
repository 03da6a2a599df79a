//! `lgp plan`: a scenario planned end to end in both modes, its files, and its errors.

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

fn plan(mode: &str, seed: &str, out: &Path) -> serde_json::Value {
    let o = lgp(&[
        "plan",
        "scenarios/pick_place.toml",
        "--seed",
        seed,
        "--mode",
        mode,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let text = std::fs::read_to_string(out.join("plan.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn pick_place_plans_and_verifies_in_both_modes() {
    let dir = tempfile::tempdir().unwrap();
    for mode in ["rlgp", "baseline"] {
        let out = dir.path().join(mode);
        let v = plan(mode, "2", &out);
        assert_eq!(v["success"], true, "{mode}: {}", v["failure"]);
        assert_eq!(v["mode"], mode);
        assert_eq!(v["scenario"], "pick_place");
        assert_eq!(v["seed"], 2);
        let actions = v["actions"].as_array().unwrap();
        assert_eq!(actions.len(), 6);
        assert_eq!(actions[0]["name"], "pick");
        let traj = &v["trajectory"];
        let names = traj["joint_names"].as_array().unwrap();
        assert_eq!(names[0], "base_x");
        assert_eq!(names[2], "base_yaw");
        let points = traj["points"].as_array().unwrap();
        assert!(points.len() > 6);
        assert!(
            points
                .iter()
                .all(|p| p.as_array().unwrap().len() == names.len())
        );
        assert_eq!(traj["phase_starts"].as_array().unwrap().len(), 6);
        let m = &v["metrics"];
        assert_eq!(m["steps"], 6);
        assert!(m["path_length_m"].as_f64().unwrap() > 0.0);
        assert!(m["planning_time_s"].as_f64().unwrap() > 0.0);
        if mode == "rlgp" {
            assert!(m["heuristic_queries"].as_u64().unwrap() > 0);
        } else {
            assert_eq!(m["heuristic_queries"], 0);
        }
        let svg = std::fs::read_to_string(out.join("plan.svg")).unwrap();
        assert!(svg.starts_with("<svg") || svg.starts_with("<?xml"));
        assert!(svg.contains("block_a") && svg.contains("verified"));
    }
}

#[test]
fn bad_scenarios_are_one_readable_line() {
    let o = lgp(&["plan", "scenarios/nope.toml"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("error:") && err.contains("nope.toml"), "{err}");
    // A scene without a task cannot be planned: the message says what to add.
    let o = lgp(&["plan", "robots/examples/scenes/example.toml"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("error:"), "{err}");
    let o = lgp(&["plan", "scenarios/pick_place.toml", "--mode", "fast"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn anytime_keeps_the_cheapest_verified_plan_and_checks_its_budget() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("anytime");
    let o = lgp(&[
        "plan",
        "scenarios/pick_place.toml",
        "--seed",
        "2",
        "--mode",
        "baseline",
        "--anytime",
        "1.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("plan.json")).unwrap()).unwrap();
    assert_eq!(v["success"], true, "{}", v["failure"]);
    let m = &v["metrics"];
    // It went on past the first verified candidate, and kept one no dearer than the first.
    assert!(m["candidates_tried"].as_u64().unwrap() >= 2, "{m}");
    assert!(m["cost"].as_f64().unwrap() > 0.0, "{m}");
    let first = plan("baseline", "2", &dir.path().join("first"));
    assert!(
        m["cost"].as_f64().unwrap() <= first["metrics"]["cost"].as_f64().unwrap() + 1e-9,
        "anytime {m} vs first {}",
        first["metrics"]
    );

    let bad = lgp(&[
        "plan",
        "scenarios/pick_place.toml",
        "--anytime",
        "0",
        "--out",
        dir.path().join("bad").to_str().unwrap(),
    ]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("--anytime must be a positive number"), "{err}");
}
