//! Scenario tasks: seeded randomisation, generated problems.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};

use lgp::task::Task;

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name)
}

#[test]
fn a_seed_gives_one_instance_always_the_same() {
    let a = Task::load(&scenario("pick_place.toml"), 3).unwrap();
    let b = Task::load(&scenario("pick_place.toml"), 3).unwrap();
    let c = Task::load(&scenario("pick_place.toml"), 4).unwrap();
    let poses = |t: &Task| {
        t.scene
            .objects
            .iter()
            .map(|o| o.world_from_object.translation.vector)
            .collect::<Vec<_>>()
    };
    assert_eq!(poses(&a), poses(&b));
    assert_ne!(poses(&a), poses(&c));
    // Every block rests on the table inside the region, apart from the others.
    let region = a
        .scene
        .regions
        .iter()
        .find(|r| r.name == "blocks_area")
        .unwrap();
    for o in &a.scene.objects {
        let p = o.world_from_object.translation.vector;
        assert!(
            p.x >= region.min.x
                && p.x <= region.max.x
                && p.y >= region.min.y
                && p.y <= region.max.y
        );
        assert!(
            (p.z - (0.7 + 0.05 + lgp::task::REST_GAP)).abs() < 1e-9,
            "{p}"
        );
    }
    // The workspace (graph) does not depend on the seed: objects are not part of it.
    assert_eq!(a.workspace.signature(), c.workspace.signature());
    // The generated problem has the blocks on the table and the goal on the tray.
    assert_eq!(a.problem.goal.positive.len(), 3);
    assert!(
        a.problem
            .init
            .iter()
            .any(|f| f.to_string() == "(on block_a table)")
    );
    assert!(
        a.problem
            .init
            .iter()
            .any(|f| f.to_string() == "(handempty)")
    );
}

#[test]
fn bad_tasks_say_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(scenario("pick_place.toml"))
        .unwrap()
        .replace(
            "\"../robots/pr2\"",
            &format!("{:?}", scenario("../robots/pr2")),
        )
        .replace(
            "domains/pick_place.pddl",
            &scenario("domains/pick_place.pddl").display().to_string(),
        );
    let write = |name: &str, t: String| {
        let p = dir.path().join(name);
        std::fs::write(&p, t).unwrap();
        p
    };
    let p = write(
        "goal.toml",
        text.replace("(on block_a tray)", "(on block_z tray)"),
    );
    let e = Task::load(&p, 1).unwrap_err().to_string();
    assert!(e.contains("block_z"), "{e}");
    let p = write(
        "region.toml",
        text.replace("region = \"blocks_area\"", "region = \"nowhere\""),
    );
    let e = Task::load(&p, 1).unwrap_err().to_string();
    assert!(e.contains("nowhere"), "{e}");
    let p = write(
        "tight.toml",
        text.replace("min_gap = 0.05", "min_gap = 0.5"),
    );
    let e = Task::load(&p, 1).unwrap_err().to_string();
    assert!(e.contains("could not place"), "{e}");
}

#[test]
fn search_finds_the_cheapest_sequences_first() {
    use lgp::search::{Mode, Search};
    let task = Task::load(&scenario("pick_place.toml"), 3).unwrap();
    let ee0 = nalgebra::Point3::new(0.95, -0.19, 0.79);
    let mut search = Search::new(&task, Mode::Baseline, None, ee0, 10_000).unwrap();
    let first = search.next_candidate().unwrap().unwrap();
    assert_eq!(first.actions.len(), 6, "{:?}", first.actions);
    assert_eq!(first.targets.len(), 6);
    let second = search.next_candidate().unwrap().unwrap();
    assert!(second.cost >= first.cost);
    assert_ne!(second.actions, first.actions);
    // The baseline cost is the straight-line travel of the end effector.
    let mut travel = 0.0;
    let mut at = ee0;
    for t in &first.targets {
        travel += (t - at).norm();
        at = *t;
    }
    assert!((travel - first.cost).abs() < 1e-9);
    // Three places onto one tray use three different slots.
    let places: Vec<_> = first
        .actions
        .iter()
        .zip(&first.targets)
        .filter(|(a, _)| a.name == "place")
        .map(|(_, t)| *t)
        .collect();
    assert_eq!(places.len(), 3);
    assert!((places[0] - places[1]).norm() > 0.05 && (places[1] - places[2]).norm() > 0.05);
}
