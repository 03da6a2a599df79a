//! Scenario tasks: seeded randomisation, generated problems.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};

use lgp::task::Task;

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios")
        .join(name)
}

/// A shipped scenario's text with its robot and domain paths made absolute, so that variants
/// written elsewhere still load.
fn relocatable(name: &str) -> String {
    std::fs::read_to_string(scenario(name))
        .unwrap()
        .replace(
            "\"../robots/pr2\"",
            &format!("{:?}", scenario("../robots/pr2")),
        )
        .replace(
            "domains/pick_place.pddl",
            &scenario("domains/pick_place.pddl").display().to_string(),
        )
}

/// Writes `text` as `dir/name` and returns the error loading it gives (seed 1).
fn load_error(dir: &Path, name: &str, text: String) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    Task::load(&p, 1).unwrap_err().to_string()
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
    let text = relocatable("pick_place.toml");
    let e = load_error(
        dir.path(),
        "goal.toml",
        text.replace("(on block_a tray)", "(on block_z tray)"),
    );
    assert!(e.contains("block_z"), "{e}");
    let e = load_error(
        dir.path(),
        "region.toml",
        text.replace("region = \"blocks_area\"", "region = \"nowhere\""),
    );
    assert!(e.contains("nowhere"), "{e}");
    let e = load_error(
        dir.path(),
        "tight.toml",
        text.replace("min_gap = 0.05", "min_gap = 0.5"),
    );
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

/// PDDLStream's listed initial poses of `packed` (x, y, yaw of blocks A, B, C) for seeds 1-5.
const PACKED: [[[f64; 3]; 3]; 5] = [
    [
        [0.1111, -0.5521, -0.5214],
        [-0.1806, -0.4530, -1.2420],
        [-0.1514, 0.3313, -2.2595],
    ],
    [
        [-0.2409, 0.0550, -0.4022],
        [0.0068, -0.3475, -2.2960],
        [0.2379, 0.0000, 1.2614],
    ],
    [
        [0.1065, -0.2324, 0.3192],
        [0.2065, 0.4460, 0.0680],
        [-0.1467, -0.4938, -2.3525],
    ],
    [
        [0.0244, 0.5280, 2.9344],
        [0.1021, -0.3169, 1.3497],
        [-0.2569, -0.2768, 2.9925],
    ],
    [
        [0.1923, -0.3281, -1.7468],
        [0.0096, -0.2283, 1.6707],
        [-0.2132, 0.2643, -1.9621],
    ],
];

#[test]
fn fixed_instances_reproduce_the_listed_poses_and_start() {
    for (i, expected) in PACKED.iter().enumerate() {
        let seed = i as u64 + 1;
        let task = Task::load(&scenario("pddlstream_packed.toml"), seed).unwrap();
        for (name, [x, y, yaw]) in ["block_a", "block_b", "block_c"].iter().zip(expected) {
            let o = task.scene.objects.iter().find(|o| &o.name == name).unwrap();
            let t = o.world_from_object.translation.vector;
            let (_, _, got_yaw) = o.world_from_object.rotation.euler_angles();
            assert!(
                (t.x - x).abs() < 1e-9 && (t.y - y).abs() < 1e-9,
                "{seed} {name} {t}"
            );
            assert!((got_yaw - yaw).abs() < 1e-9, "{seed} {name} {got_yaw}");
            // Resting on the 0.73 m table top, 2 mm above it.
            assert!(
                (t.z - (0.73 + 0.05 + lgp::task::REST_GAP)).abs() < 1e-9,
                "{t}"
            );
            assert_eq!(o.on.as_deref(), Some("table"));
        }
        // The robot starts where PDDLStream's does, torso at 0.20.
        assert_eq!(&task.start[..3], &[-1.0, 0.0, 0.0]);
        let torso = task
            .workspace
            .model()
            .joint_names()
            .iter()
            .position(|n| n == "torso_lift_joint")
            .unwrap();
        assert!((task.start[torso] - 0.2).abs() < 1e-12);
        assert_eq!(lgp::plan::start_configuration(&task), task.start);
    }
    // Other seeds sample: different from every listed instance.
    let other = Task::load(&scenario("pddlstream_packed.toml"), 6).unwrap();
    let a = other.scene.objects[0].world_from_object.translation.vector;
    assert!(PACKED.iter().all(|inst| (a.x - inst[0][0]).abs() > 1e-6));
}

/// Distance from a point to an axis-aligned rectangle (0 inside).
fn distance_to_rect(p: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> f64 {
    let dx = (lo[0] - p[0]).max(p[0] - hi[0]).max(0.0);
    let dy = (lo[1] - p[1]).max(p[1] - hi[1]).max(0.0);
    dx.hypot(dy)
}

#[test]
fn sampled_footprints_keep_their_gap_from_objects_and_trays() {
    for seed in 6..30 {
        let task = Task::load(&scenario("pddlstream_packed.toml"), seed).unwrap();
        let centres: Vec<[f64; 2]> = task
            .scene
            .objects
            .iter()
            .map(|o| {
                let t = o.world_from_object.translation.vector;
                [t.x, t.y]
            })
            .collect();
        for c in &centres {
            // A 0.07 m block contains the disc of radius 0.035 round its centre: were its centre
            // nearer than 0.035 + 0.05 to the plate, its footprint would be within the gap.
            let d = distance_to_rect(*c, [-0.135, -0.135], [0.135, 0.135]);
            assert!(
                d >= 0.085 - 1e-9,
                "seed {seed}: a block {d:.3} m from the plate"
            );
        }
        for (i, a) in centres.iter().enumerate() {
            for b in &centres[i + 1..] {
                let d = (a[0] - b[0]).hypot(a[1] - b[1]);
                assert!(
                    d >= 0.07 + 0.05 - 1e-9,
                    "seed {seed}: blocks {d:.3} m apart"
                );
            }
        }
    }
    // With no gap (the authors' rejection of overlapping samples only), 0.1 m boxes never
    // overlap: two squares of side 0.1 whose centres are nearer than 0.1 always do.
    for seed in 1..20 {
        let task = Task::load(&scenario("on_tray.toml"), seed).unwrap();
        let objects = &task.scene.objects;
        for (i, a) in objects.iter().enumerate() {
            for b in &objects[i + 1..] {
                let d = (a.world_from_object.translation.vector
                    - b.world_from_object.translation.vector)
                    .xy()
                    .norm();
                assert!(
                    d >= 0.1 - 1e-9,
                    "seed {seed}: {} and {} {d:.3} apart",
                    a.name,
                    b.name
                );
            }
        }
        assert!((task.start[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}

#[test]
fn bad_start_and_instances_say_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let text = relocatable("pddlstream_packed.toml");
    let load = |name: &str, t: String| load_error(dir.path(), name, t);
    let e = load(
        "joint.toml",
        text.replace("torso_lift_joint = 0.2", "torso_lfit_joint = 0.2"),
    );
    assert!(
        e.contains("torso_lfit_joint") && e.contains("[start]"),
        "{e}"
    );
    let e = load(
        "limit.toml",
        text.replace("torso_lift_joint = 0.2", "torso_lift_joint = 2.0"),
    );
    assert!(e.contains("outside the joint's limits"), "{e}");
    let e = load(
        "inside.toml",
        text.replace("base = [-1.0, 0.0, 0.0]", "base = [0.0, 0.0, 0.0]"),
    );
    assert!(
        e.contains("start configuration") && e.contains("collides"),
        "{e}"
    );
    let e = load(
        "instance.toml",
        text.replace(
            "seed = 1\nposes = { block_a",
            "seed = 1\nposes = { block_z = [0.0, 0.0, 0.0], block_a",
        ),
    );
    assert!(e.contains("block_z") && e.contains("[[instance]]"), "{e}");
}

#[test]
fn alternative_goals_and_approach_are_read_and_checked() {
    let task = Task::load(&scenario("pddlstream_blocked.toml"), 1).unwrap();
    assert_eq!(task.goals.len(), 2);
    assert_eq!(task.goals[1].positive[0].to_string(), "(on green2 plate)");
    assert_eq!(task.problem.goal, task.goals[0]);
    assert!((task.approach.x - 1.0).abs() < 1e-12);
    // PDDLStream's green2 for seed 1; resting objects sit REST_GAP above their support.
    let green2 = task
        .scene
        .objects
        .iter()
        .find(|o| o.name == "green2")
        .unwrap();
    let t = green2.world_from_object.translation.vector;
    assert!(
        (t.x + 4.3889).abs() < 1e-9 && (t.y + 0.5521).abs() < 1e-9,
        "{t}"
    );
    let red = task.scene.objects.iter().find(|o| o.name == "red").unwrap();
    let z = red.world_from_object.translation.vector.z;
    assert!(
        (z - (0.73 + 0.07 + lgp::task::REST_GAP)).abs() < 1e-9,
        "{z}"
    );

    let dir = tempfile::tempdir().unwrap();
    let text = relocatable("pddlstream_blocked.toml");
    let load = |name: &str, t: String| load_error(dir.path(), name, t);
    let e = load(
        "both.toml",
        text.replace("goal_any =", "goal = [\"(on red plate)\"]\ngoal_any ="),
    );
    assert!(e.contains("both `goal` and `goal_any`"), "{e}");
    let e = load(
        "empty.toml",
        text.replace("[[\"(on green1 plate)\"], [\"(on green2 plate)\"]]", "[[]]"),
    );
    assert!(e.contains("needs a goal"), "{e}");
    let e = load(
        "approach.toml",
        text.replace("approach = [1.0, 0.0, 0.0]", "approach = [0.0, 0.0, 0.0]"),
    );
    assert!(e.contains("approach"), "{e}");
    let e = load(
        "unknown.toml",
        text.replace("(on green2 plate)", "(on green3 plate)"),
    );
    assert!(e.contains("green3"), "{e}");
}
