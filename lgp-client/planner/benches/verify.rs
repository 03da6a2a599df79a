//! Criterion benchmark of the independent verifier: one plan per scenario, planned once in the
//! baseline mode (no graph needed) at setup, then checked again and again. The plan and the
//! verifier are deterministic, so every iteration does the same work. Run with
//! `cargo bench -p lgp-planner --bench verify`.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::Criterion;
use lgp::plan::{PlanOptions, plan};
use lgp::search::Mode;
use lgp::task::Task;
use lgp::verify::{VerifyOptions, verify_plan};

/// Scenario files (relative to the repository root) and the seed planned.
const CASES: &[(&str, u64)] = &[
    ("scenarios/pick_place.toml", 2),
    ("scenarios/table_clearing.toml", 1),
    ("scenarios/sorting.toml", 1),
];

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut c = Criterion::default()
        .configure_from_args()
        .sample_size(20)
        .measurement_time(Duration::from_secs(5));
    for &(file, seed) in CASES {
        let task = match Task::load(&root.join(file), seed) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("verify bench: cannot load {file}: {e}");
                std::process::exit(1);
            }
        };
        let options = PlanOptions {
            mode: Mode::Baseline,
            ..PlanOptions::default()
        };
        let planned = plan(&task, None, &options);
        let Some(traj) = planned.trajectory.filter(|_| planned.success) else {
            eprintln!("verify bench: {file} seed {seed} did not plan in the baseline mode");
            std::process::exit(1);
        };
        let verify = VerifyOptions::default();
        let report = verify_plan(&task, &planned.actions, &traj, &verify);
        eprintln!(
            "{} seed {seed}: {} points, {} states checked",
            task.name,
            traj.points.len(),
            report.checked_states
        );
        c.bench_function(&format!("verify/{}", task.name), |b| {
            b.iter(|| black_box(verify_plan(&task, &planned.actions, &traj, &verify)))
        });
    }
    c.final_summary();
}
