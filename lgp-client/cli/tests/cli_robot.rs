//! `lgp robot inspect|ik`: the JSON contract scripts rely on, exit codes, and readable errors.

mod common;

use common::lgp;
use std::process::Output;

fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

#[test]
fn inspect_pr2_json() {
    let v = json(&lgp(&["robot", "inspect", "robots/pr2", "--json"]));
    assert_eq!(v["dof"], 11);
    assert_eq!(v["ee_link"], "r_gripper_tool_frame");
    let joints = v["joints"].as_array().expect("joints");
    assert_eq!(joints.len(), 11);
    assert_eq!(joints[0]["name"], "base_x");
    assert_eq!(joints[3]["name"], "torso_lift_joint");
    assert_eq!(joints[3]["upper"], 0.33);
    let ee: Vec<f64> = serde_json::from_value(v["ee_at_zero"].clone()).expect("xyz");
    assert!(
        (ee[0] - 0.951).abs() < 1e-6
            && (ee[1] + 0.188).abs() < 1e-6
            && (ee[2] - 0.790675).abs() < 1e-6,
        "{ee:?}"
    );
}

#[test]
fn inspect_text_mentions_the_end_effector() {
    let out = lgp(&["robot", "inspect", "robots/hsr"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("hand_grasp_frame") && text.contains("dof 8"),
        "{text}"
    );
}

#[test]
fn ik_reaches_a_target_and_reports_q() {
    let v = json(&lgp(&[
        "robot",
        "ik",
        "robots/pr2",
        "--target",
        "1.0,0.5,0.8",
        "--seed",
        "3",
        "--json",
    ]));
    assert_eq!(v["success"], true, "{v}");
    let q = v["q"].as_array().expect("q");
    assert_eq!(q.len(), 11);
    let r: Vec<f64> = serde_json::from_value(v["reached"].clone()).expect("xyz");
    let d = ((r[0] - 1.0).powi(2) + (r[1] - 0.5).powi(2) + (r[2] - 0.8).powi(2)).sqrt();
    assert!(d <= 1e-3, "{d}");
    assert!(v["cost"].as_f64().is_some());
}

#[test]
fn ik_failure_is_an_answer_with_a_reason() {
    let out = lgp(&["robot", "ik", "robots/hsr", "--target", "0,0,3.5", "--json"]);
    let v = json(&out);
    assert_eq!(v["success"], false);
    let reason = v["reason"].as_str().expect("reason");
    assert!(reason.contains("out of reach"), "{reason}");
}

#[test]
fn ik_against_a_scene_rejects_a_target_inside_a_table() {
    let v = json(&lgp(&[
        "robot",
        "ik",
        "robots/pr2",
        "--target",
        "2.0,0.0,0.6",
        "--scene",
        "lgp-client/cli/tests/data/one_table.toml",
        "--json",
    ]));
    assert_eq!(v["success"], false);
    assert!(
        v["reason"].as_str().expect("reason").contains("table_1"),
        "{v}"
    );
}

#[test]
fn bad_input_exits_non_zero_with_a_readable_line() {
    let cases: [&[&str]; 5] = [
        &["robot", "inspect", "robots/nowhere"],
        &["robot", "ik", "robots/pr2", "--target", "1,nan,0"],
        &["robot", "ik", "robots/pr2", "--target", "1,2"],
        &["robot", "inspect", "robots/pr2", "--ee", "no_such_link"],
        &[
            "robot",
            "ik",
            "robots/pr2",
            "--target",
            "1,0,1",
            "--scene",
            "lgp-client/cli/tests/data/bad_scene.toml",
        ],
    ];
    for args in cases {
        let out = lgp(args);
        assert!(!out.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.lines().any(|l| l.starts_with("error")),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn xacro_like_empty_urdf_is_refused() {
    let dir = std::env::temp_dir().join(format!("lgp-empty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let f = dir.join("robot.urdf.xacro");
    std::fs::write(&f, r#"<robot name="r" xmlns:xacro="http://ros.org/wiki/xacro"><xacro:include filename="x.xacro"/></robot>"#)
        .expect("write");
    let out = lgp(&[
        "robot",
        "inspect",
        f.to_str().expect("utf8"),
        "--ee",
        "tool",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("xacro"));
    let _ = std::fs::remove_dir_all(&dir);
}
