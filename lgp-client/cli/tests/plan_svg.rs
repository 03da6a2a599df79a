//! The plan picture: a verified plan drawn clean, the same plan with the base driven into the
//! table drawn with its colliding stretch in red, and degenerate input that still draws.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use common::root;
use lgp::task::Task;
use lgp::trajectory::Trajectory;
use lgp::verify::{VerifyOptions, verify_plan};
use lgp_tools::svg::{plan_svg, write_plan_svg};
use robots::Scene;

const COLLISION: &str = r#"class="collision""#;

#[test]
fn a_colliding_stretch_is_drawn_in_red_and_only_with_the_report() {
    let task = Task::load(&root().join("scenarios/pick_place.toml"), 2).unwrap();
    let p = lgp::plan::plan(
        &task,
        None,
        &lgp::plan::PlanOptions {
            mode: lgp::search::Mode::Baseline,
            ..Default::default()
        },
    );
    assert!(p.success, "{:?}", p.failure);
    let good = p.trajectory.unwrap();
    let r = verify_plan(&task, &p.actions, &good, &VerifyOptions::default());
    assert!(r.ok, "{:?}", r.issues);
    let svg = plan_svg(&task.scene, &good, Some(&r), "clean");
    check_balanced(&svg);
    assert!(!svg.contains(COLLISION));

    // The base driven to the block, under the table it stands on, halfway through.
    let block = task.scene.objects[0].world_from_object.translation.vector;
    let mut bad = good.clone();
    let mid = bad.points.len() / 2;
    bad.points[mid][0] = block.x;
    bad.points[mid][1] = block.y;
    let r = verify_plan(&task, &p.actions, &bad, &VerifyOptions::default());
    assert!(!r.ok);
    let svg = plan_svg(&task.scene, &bad, Some(&r), "into the table");
    check_balanced(&svg);
    assert!(svg.contains(COLLISION), "{svg}");
    let plain = plan_svg(&task.scene, &bad, None, "into the table");
    assert!(!plain.contains(COLLISION));
}

#[test]
fn degenerate_input_still_draws() {
    let sc = Scene::from_toml_str("name = \"empty\"\n", "test").unwrap();
    let t = Trajectory {
        joint_names: vec![],
        points: vec![vec![], vec![f64::NAN, 1.0, 0.0]],
        phase_starts: vec![0],
        ..Default::default()
    };
    let svg = plan_svg(&sc, &t, None, "");
    assert!(svg.starts_with("<svg"));
    check_balanced(&svg);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plan.svg");
    write_plan_svg(&path, &sc, &t, None, "empty").unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with("<svg"));
}

/// Every opened element is closed, in order.
fn check_balanced(svg: &str) {
    let mut stack: Vec<String> = Vec::new();
    let mut rest = svg;
    while let Some(i) = rest.find('<') {
        rest = &rest[i + 1..];
        let end = rest.find('>').expect("a tag ends");
        let tag = &rest[..end];
        rest = &rest[end + 1..];
        if tag.starts_with('?') || tag.starts_with('!') {
            continue;
        }
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(stack.pop().as_deref(), Some(name.trim()), "{svg}");
        } else if !tag.ends_with('/') {
            let name = tag.split_whitespace().next().unwrap_or("").to_string();
            stack.push(name);
        }
    }
    assert!(stack.is_empty(), "unclosed: {stack:?}");
}
