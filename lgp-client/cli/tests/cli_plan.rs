//! `lgp plan`: a scenario planned end to end in both modes, its files, and its errors.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use common::lgp;
use std::path::Path;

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
    // A usage error is bad input too: exit 1, one line that names the value.
    let o = lgp(&["plan", "scenarios/pick_place.toml", "--mode", "fast"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.starts_with("error: ") && err.contains("fast"), "{err}");
    // Two sources of the graph at once are refused, not one silently ignored.
    let o = lgp(&[
        "plan",
        "scenarios/pick_place.toml",
        "--db",
        "x",
        "--server",
        "http://127.0.0.1:1",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--db") && err.contains("--server"), "{err}");
    // Help is not an error.
    let o = lgp(&["plan", "--help"]);
    assert_eq!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stdout).contains("Usage"));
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
    // It says why it stopped and how many candidates it realised.
    let verified = m["verified_candidates"].as_u64().unwrap();
    assert!(
        (1..=m["candidates_tried"].as_u64().unwrap()).contains(&verified),
        "{m}"
    );
    let stopped = m["stopped"].as_str().unwrap();
    assert!(
        ["anytime_budget", "max_candidates", "no_more_sequences"].contains(&stopped),
        "{m}"
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains(&format!("the cheapest of {verified} verified of ")),
        "{stdout}"
    );
    let first = plan("baseline", "2", &dir.path().join("first"));
    assert_eq!(first["metrics"]["stopped"], "first_verified");
    assert_eq!(first["metrics"]["verified_candidates"], 1);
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

#[test]
fn the_plan_is_executable_timed_continuous_and_says_its_outcome() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("timed");
    let v = plan("rlgp", "3", &out);
    assert_eq!(v["status"], "solved");
    let traj = &v["trajectory"];
    let names: Vec<&str> = traj["joint_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    let points: Vec<Vec<f64>> = serde_json::from_value(traj["points"].clone()).unwrap();
    let times: Vec<f64> = serde_json::from_value(traj["time_from_start"].clone()).unwrap();
    assert_eq!(times.len(), points.len());
    assert_eq!(times[0], 0.0);
    let limits = &traj["velocity_limits"];
    let mut lower_bound = 0.0;
    for (k, w) in points.windows(2).enumerate() {
        let dt = times[k + 1] - times[k];
        assert!(dt > 0.0, "time does not increase at point {k}");
        let base = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        assert!(base <= 0.05 + 1e-9, "the base steps {base} m at point {k}");
        let mut slowest = base / limits["base_x"].as_f64().unwrap();
        assert!(base / dt <= 1.01 * limits["base_x"].as_f64().unwrap());
        for j in 2..names.len() {
            let d = (w[1][j] - w[0][j]).abs();
            // Yaw included: it is unwrapped, so no step wraps.
            assert!(d <= 0.1 + 1e-9, "{} steps {d} at point {k}", names[j]);
            let limit = limits[names[j]].as_f64().unwrap();
            assert!(d / dt <= 1.01 * limit, "{} over its limit", names[j]);
            slowest = slowest.max(d / limit);
        }
        lower_bound += slowest;
    }
    let duration = v["metrics"]["duration_s"].as_f64().unwrap();
    assert!((duration - times[times.len() - 1]).abs() < 1e-9);
    assert!(
        duration <= 2.0 * lower_bound,
        "{duration} s against a bound of {lower_bound} s"
    );
    // Gripper events: a grasp then a release per block, at phase boundaries.
    let events = traj["events"].as_array().unwrap();
    assert_eq!(events.len(), 6);
    assert_eq!(events[0]["kind"], "grasp");
    assert_eq!(events[1]["kind"], "release");
    let starts: Vec<u64> = serde_json::from_value(traj["phase_starts"].clone()).unwrap();
    assert_eq!(events[0]["point"].as_u64().unwrap(), starts[1]);
    // Where the blocks ended, on the tray.
    let finals = v["final_objects"].as_array().unwrap();
    assert_eq!(finals.len(), 3);
    assert!(finals.iter().all(|o| o["support"] == "tray"), "{finals:?}");
    // trajectory.csv: time, then one column per joint, one row per point.
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header[0], "time_from_start");
    assert_eq!(&header[1..], names.as_slice());
    assert_eq!(lines.count(), points.len());
}

#[test]
fn a_timeout_or_a_bad_scenario_says_so_in_plan_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("late");
    let o = lgp(&[
        "plan",
        "scenarios/room_walls.toml",
        "--timeout",
        "0.001",
        "--out",
        out.to_str().unwrap(),
    ]);
    // No plan is an answer, told apart from a plan (0) and from bad input (1).
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let err = String::from_utf8_lossy(&o.stderr);
    let last = err.trim().lines().last().unwrap_or_default();
    assert!(last.starts_with("no verified plan (timeout)"), "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("plan.json")).unwrap()).unwrap();
    assert_eq!(v["status"], "timeout", "{v}");
    assert_eq!(v["success"], false);
    assert_eq!(v["failure"]["level"], "timeout");
    assert!(!out.join("trajectory.csv").exists());
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("no verified plan (timeout)"), "{stdout}");
    // A bad value is refused before planning.
    let bad = lgp(&["plan", "scenarios/pick_place.toml", "--timeout", "0"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--timeout must be a positive"));
    // A scenario that cannot be loaded: one error line, and plan.json says invalid_input.
    let broken = dir.path().join("broken.toml");
    std::fs::write(&broken, "robot = 3\n").unwrap();
    let out = dir.path().join("broken");
    let o = lgp(&[
        "plan",
        broken.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("plan.json")).unwrap()).unwrap();
    assert_eq!(v["status"], "invalid_input");
    assert_eq!(v["failure"]["level"], "input");
}
