//! `lgp verify`: a planned plan.json checked again from the scenario file alone, and what it
//! rejects (a moved point, another seed: exit 3; the wrong scenario, a file that is not a
//! plan: exit 1).

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use common::{lgp, stderr};
use std::path::Path;

fn planned(out: &Path) -> serde_json::Value {
    let o = lgp(&[
        "plan",
        "scenarios/pick_place.toml",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    serde_json::from_str(&std::fs::read_to_string(out.join("plan.json")).unwrap()).unwrap()
}

fn verify(plan: &Path, scenario: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["verify", plan.to_str().unwrap(), "--scenario", scenario];
    args.extend_from_slice(extra);
    lgp(&args)
}

#[test]
fn a_planned_plan_verifies_and_a_tampered_one_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let mut v = planned(dir.path());
    assert_eq!(v["status"], "solved");
    let good = dir.path().join("plan.json");
    let o = verify(&good, "scenarios/pick_place.toml", &[]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    assert!(stderr(&o).starts_with("verified: "), "{}", stderr(&o));

    // The report as JSON: no issues, the goal holds, states were checked.
    let o = verify(&good, "scenarios/pick_place.toml", &["--json"]);
    assert!(o.status.success());
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["ok"], true);
    assert_eq!(report["goal_holds"], true);
    assert!(report["checked_states"].as_u64().unwrap() > 100);

    // One point of the middle moved 30 cm sideways: a jump, too fast, and through whatever
    // stands there; exit 1 with the issues on stdout.
    let points = v["trajectory"]["points"].as_array_mut().unwrap();
    let i = points.len() / 2;
    let y = points[i][1].as_f64().unwrap();
    points[i][1] = serde_json::json!(y + 0.3);
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, serde_json::to_string(&v).unwrap()).unwrap();
    let o = verify(&bad, "scenarios/pick_place.toml", &[]);
    assert_eq!(o.status.code(), Some(3));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(out.contains("continuity in phase"), "{out}");
    assert!(out.contains("timing in phase"), "{out}");
    assert!(stderr(&o).starts_with("not verified: "), "{}", stderr(&o));

    // Another seed places the objects elsewhere: the goal no longer holds, or the grasps fail.
    let o = verify(&good, "scenarios/pick_place.toml", &["--seed", "4"]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));

    // Another scenario is refused before anything is checked.
    let o = verify(&good, "scenarios/sorting.toml", &[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("was planned for scenario 'pick_place'"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_file_that_is_not_a_plan_is_refused_with_its_place() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("plan.json");
    std::fs::write(&f, "{\"actions\": [1, 2]}").unwrap();
    let o = verify(&f, "scenarios/pick_place.toml", &[]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("plan.json:1:") && e.contains("not a plan"),
        "{e}"
    );
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    // No trajectory: nothing to verify, said so.
    std::fs::write(&f, "{\"seed\": 1, \"actions\": []}").unwrap();
    let o = verify(&f, "scenarios/pick_place.toml", &[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("has no trajectory"), "{}", stderr(&o));
}
