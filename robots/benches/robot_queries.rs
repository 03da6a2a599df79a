//! Criterion benchmarks of the robot queries the planner calls in its inner loops: forward
//! kinematics, end-effector Jacobians, inverse kinematics, and collision checks against a
//! 20-obstacle room, for the PR2 and the HSR.
//!
//! Everything is seeded and deterministic. Run with
//! `cargo bench -p robots --bench robot_queries`; the figures are summarised in BENCHMARKS.md at
//! the workspace root.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix3xX, Point3};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use robots::collision::{in_collision, proximities};
use robots::{
    CollisionWorld, FkState, IkOptions, IkSolver, LoadOptions, ProximityOther, RobotModel, Scene,
};

/// Targets the timed IK loop cycles through.
const IK_TIMED_TARGETS: usize = 256;
/// Targets the success rate is measured over.
const IK_RATE_TARGETS: usize = 1000;
/// Seed of the random target configurations.
const TARGET_SEED: u64 = 7;
/// Margin of the distance query, metres.
const PROXIMITY_MARGIN: f64 = 0.1;

/// A room of 8 x 8 m: 4 walls, 4 tables, 4 trays, 4 boxes and 4 cylinders (20 static bodies).
/// The robot stands at the origin between `table_front` (x 0.6..1.2, top at z = 0.7) and
/// `table_back` (x -1.2..-0.6).
const ROOM: &str = r#"
name = "bench_room"

[[box]]
name = "wall_north"
kind = "wall"
size = [8.0, 0.1, 2.0]
position = [0.0, 4.0, 1.0]

[[box]]
name = "wall_south"
kind = "wall"
size = [8.0, 0.1, 2.0]
position = [0.0, -4.0, 1.0]

[[box]]
name = "wall_east"
kind = "wall"
size = [0.1, 8.0, 2.0]
position = [4.0, 0.0, 1.0]

[[box]]
name = "wall_west"
kind = "wall"
size = [0.1, 8.0, 2.0]
position = [-4.0, 0.0, 1.0]

[[box]]
name = "table_front"
kind = "table"
size = [0.6, 1.2, 0.05]
position = [0.9, 0.0, 0.675]

[[box]]
name = "table_back"
kind = "table"
size = [0.6, 1.2, 0.05]
position = [-0.9, 0.0, 0.675]

[[box]]
name = "table_ne"
kind = "table"
size = [0.8, 0.8, 0.05]
position = [2.6, 2.6, 0.725]
yaw = 0.4

[[box]]
name = "table_sw"
kind = "table"
size = [1.2, 0.6, 0.05]
position = [-2.6, -2.6, 0.725]

[[box]]
name = "box_1"
size = [0.4, 0.4, 0.8]
position = [2.5, -2.2, 0.4]
yaw = 0.3

[[box]]
name = "box_2"
size = [0.5, 0.3, 1.2]
position = [-2.4, 2.1, 0.6]

[[box]]
name = "box_3"
size = [0.3, 0.3, 0.5]
position = [0.2, 2.8, 0.25]
yaw = -0.7

[[box]]
name = "box_4"
size = [0.6, 0.4, 0.4]
position = [-0.3, -2.9, 0.2]

[[cylinder]]
name = "cylinder_1"
radius = 0.15
height = 1.8
position = [1.8, 1.2, 0.9]

[[cylinder]]
name = "cylinder_2"
radius = 0.2
height = 1.0
position = [-1.9, -1.1, 0.5]

[[cylinder]]
name = "cylinder_3"
radius = 0.1
height = 2.0
position = [3.1, 0.4, 1.0]

[[cylinder]]
name = "cylinder_4"
radius = 0.25
height = 0.6
position = [-3.0, -0.3, 0.3]

[[tray]]
name = "tray_front"
on = "table_front"
size = [0.3, 0.4, 0.02]
position = [1.0, 0.35]

[[tray]]
name = "tray_back"
on = "table_back"
size = [0.3, 0.4, 0.02]
position = [-0.9, -0.3]

[[tray]]
name = "tray_ne"
on = "table_ne"
size = [0.3, 0.3, 0.02]
position = [2.6, 2.6]

[[tray]]
name = "tray_sw"
on = "table_sw"
size = [0.4, 0.3, 0.02]
position = [-2.5, -2.6]
"#;

/// A robot under test with its benchmark configurations.
struct Subject {
    label: &'static str,
    model: RobotModel,
    /// Configuration in front of `table_front`, arm over it, close to but clear of it.
    near_table: Vec<f64>,
}

fn load(label: &'static str, near_table: Vec<f64>) -> Subject {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join(label);
    let model =
        RobotModel::load(&dir, &LoadOptions::default()).unwrap_or_else(|e| panic!("{label}: {e}"));
    assert_eq!(
        near_table.len(),
        model.dof(),
        "{label}: near-table configuration length"
    );
    assert!(
        model.limit_violations(&near_table).is_empty(),
        "{label}: near-table configuration out of limits"
    );
    Subject {
        label,
        model,
        near_table,
    }
}

fn subjects() -> Vec<Subject> {
    vec![
        // base x, y, yaw; torso_lift; r_shoulder_pan, r_shoulder_lift, r_upper_arm_roll,
        // r_elbow_flex, r_forearm_roll, r_wrist_flex, r_wrist_roll.
        load(
            "pr2",
            vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        // base x, y, yaw; arm_lift, arm_flex, arm_roll, wrist_flex, wrist_roll.
        load("hsr", vec![0.2, 0.0, 0.0, 0.42, -1.57, 0.0, 0.0, 0.0]),
    ]
}

/// A fixed in-limit configuration: base off the origin, every chain joint at 37 % of its range.
fn fk_configuration(model: &RobotModel) -> Vec<f64> {
    let mut q: Vec<f64> = model
        .limits()
        .iter()
        .map(|l| {
            if l.lower.is_finite() && l.upper.is_finite() {
                l.lower + 0.37 * (l.upper - l.lower)
            } else {
                0.0
            }
        })
        .collect();
    q[..3].copy_from_slice(&[0.5, -0.3, 0.4]);
    q
}

/// End-effector positions of random collision-free in-limit configurations, base at the origin.
fn reachable_targets(model: &RobotModel, count: usize) -> Vec<Point3<f64>> {
    let world = CollisionWorld::new();
    let mut rng = SmallRng::seed_from_u64(TARGET_SEED);
    let mut state = FkState::new(model);
    let mut targets = Vec::with_capacity(count);
    while targets.len() < count {
        let q: Vec<f64> = model
            .limits()
            .iter()
            .enumerate()
            .map(|(i, l)| {
                if i < 3 {
                    0.0
                } else {
                    l.lower + rng.random::<f64>() * (l.upper - l.lower)
                }
            })
            .collect();
        state.update(model, &q);
        if !in_collision(model, &mut state, &world) {
            targets.push(state.ee_position(model));
        }
    }
    targets
}

fn room() -> CollisionWorld {
    let scene = Scene::from_toml_str(ROOM, "bench_room").unwrap_or_else(|e| panic!("{e}"));
    let world = CollisionWorld::from_scene(&scene);
    assert_eq!(world.len(), 20, "the room has 20 static bodies");
    world
}

fn bench_fk(c: &mut Criterion, subjects: &[Subject]) {
    let mut group = c.benchmark_group("fk");
    for s in subjects {
        let q = fk_configuration(&s.model);
        assert!(s.model.limit_violations(&q).is_empty());
        let mut state = FkState::new(&s.model);
        group.bench_function(s.label, |b| {
            b.iter(|| {
                state.update(&s.model, black_box(&q));
                black_box(state.ee_position(&s.model))
            })
        });
    }
    group.finish();
}

fn bench_jacobian(c: &mut Criterion, subjects: &[Subject]) {
    let mut group = c.benchmark_group("ee_jacobian");
    for s in subjects {
        let mut state = FkState::new(&s.model);
        state.update(&s.model, &fk_configuration(&s.model));
        let mut jac = Matrix3xX::zeros(s.model.dof());
        group.bench_function(s.label, |b| {
            b.iter(|| {
                black_box(&state).ee_jacobian(&s.model, &mut jac);
                black_box(&jac);
            })
        });
    }
    group.finish();
}

fn bench_ik(c: &mut Criterion, subjects: &[Subject]) {
    let world = CollisionWorld::new();
    let options = IkOptions::default();
    let mut group = c.benchmark_group("ik");
    for s in subjects {
        let targets = reachable_targets(&s.model, IK_RATE_TARGETS);
        let mut ik = IkSolver::new(&s.model, &world);

        // Success rate and attempts, once, outside the timed loop.
        let started = std::time::Instant::now();
        let (mut solved, mut attempts) = (0usize, 0usize);
        for (i, t) in targets.iter().enumerate() {
            if let Ok(sol) = ik.solve(t, &options, i as u64) {
                let error = (s.model.ee_position(&sol.q) - t).norm();
                if error <= 1e-3 && s.model.limit_violations(&sol.q).is_empty() {
                    solved += 1;
                    attempts += sol.attempts;
                }
            }
        }
        let elapsed = started.elapsed();
        eprintln!(
            "ik/{}: {solved}/{} random reachable targets solved to 1 mm ({:.1} %), mean attempts {:.3} \
             (successes), mean {:.1} us per solve",
            s.label,
            targets.len(),
            100.0 * solved as f64 / targets.len() as f64,
            attempts as f64 / solved.max(1) as f64,
            elapsed.as_secs_f64() * 1e6 / targets.len() as f64,
        );

        let timed = &targets[..IK_TIMED_TARGETS];
        let mut next = 0usize;
        group.bench_function(s.label, |b| {
            b.iter(|| {
                let i = next % timed.len();
                next += 1;
                black_box(ik.solve(black_box(&timed[i]), &options, i as u64).is_ok())
            })
        });
    }
    group.finish();
}

fn bench_collision(c: &mut Criterion, subjects: &[Subject]) {
    let world = room();
    let id = |s: &Subject| format!("{}_20_obstacles", s.label);

    // Sanity: each configuration is clear of the room and of itself, but close to the table.
    for s in subjects {
        let mut state = FkState::new(&s.model);
        state.update(&s.model, &s.near_table);
        assert!(
            !in_collision(&s.model, &mut state, &world),
            "{}: {:?}",
            s.label,
            robots::collision::first_collision(&s.model, &mut state, &world)
        );
        let mut near = Vec::new();
        proximities(&s.model, &mut state, &world, PROXIMITY_MARGIN, &mut near);
        let closest = near
            .iter()
            .map(|p| p.distance)
            .fold(f64::INFINITY, f64::min);
        let world_pairs = near
            .iter()
            .filter(|p| matches!(p.other, ProximityOther::World(_)))
            .count();
        let ee = state.ee_position(&s.model);
        eprintln!(
            "collision/{}: end effector at ({:.3}, {:.3}, {:.3}); {} pairs within {PROXIMITY_MARGIN} m \
             ({world_pairs} with the world), closest {:.1} mm",
            id(s),
            ee.x,
            ee.y,
            ee.z,
            near.len(),
            closest * 1e3
        );
        assert!(
            world_pairs > 0 && closest > 0.0,
            "{}: near but not touching",
            s.label
        );
    }

    let mut group = c.benchmark_group("collision");
    for s in subjects {
        let mut state = FkState::new(&s.model);
        let q = &s.near_table;
        group.bench_function(id(s), |b| {
            b.iter(|| {
                state.update(&s.model, black_box(q));
                black_box(in_collision(&s.model, &mut state, &world))
            })
        });
    }
    group.finish();

    // The same check on a state whose geometry poses are already cached (no update in the loop).
    let mut group = c.benchmark_group("collision_cached");
    for s in subjects {
        let mut state = FkState::new(&s.model);
        state.update(&s.model, &s.near_table);
        group.bench_function(id(s), |b| {
            b.iter(|| black_box(in_collision(&s.model, &mut state, black_box(&world))))
        });
    }
    group.finish();

    let mut group = c.benchmark_group("collision_distances");
    for s in subjects {
        let mut state = FkState::new(&s.model);
        let q = &s.near_table;
        let mut out = Vec::new();
        group.bench_function(id(s), |b| {
            b.iter(|| {
                state.update(&s.model, black_box(q));
                proximities(&s.model, &mut state, &world, PROXIMITY_MARGIN, &mut out);
                black_box(out.len())
            })
        });
    }
    group.finish();
}

fn robot_queries(c: &mut Criterion) {
    let subjects = subjects();
    bench_fk(c, &subjects);
    bench_jacobian(c, &subjects);
    bench_ik(c, &subjects);
    bench_collision(c, &subjects);
}

fn config() -> Criterion {
    Criterion::default()
        .measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_secs(1))
        .sample_size(50)
}

criterion_group! {
    name = benches;
    config = config();
    targets = robot_queries
}
criterion_main!(benches);
