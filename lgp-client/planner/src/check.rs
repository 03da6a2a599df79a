//! `lgp scenario check`: a scenario file validated without planning it. Everything
//! [`Task::load`] refuses (syntax, the robot, the scene, `[graph]`, `[task]`, `[start]`,
//! `[randomise]`, `[[instance]]`, the domain and the goal), for each seed asked about; then
//! what loads but cannot be planned in the reachability-guided mode: the start posture's end
//! effector, and every object, must lie inside the graph's sampling box (`[graph] bounds_min`,
//! `bounds_max`), since the planner asks the graph for paths from and to them.

use robots::FkState;

use crate::task::{Task, TaskError};

/// What was checked, and what is wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckReport {
    /// Scenario name (the scene's).
    pub name: String,
    /// Seeds checked.
    pub seeds: Vec<u64>,
    /// Objects in the scene.
    pub objects: usize,
    /// The graph's sampling box, `[min, max]`.
    pub bounds: [[f64; 3]; 2],
    /// One line per problem found, naming the key or the object and the seed.
    pub problems: Vec<String>,
}

/// Whether `p` lies in the box (with a hair of slack for rounding).
fn inside(p: [f64; 3], [lo, hi]: [[f64; 3]; 2]) -> bool {
    (0..3).all(|i| p[i] >= lo[i] - 1e-9 && p[i] <= hi[i] + 1e-9)
}

fn fmt3(p: [f64; 3]) -> String {
    format!("({:.3}, {:.3}, {:.3})", p[0], p[1], p[2])
}

/// Checks `path` for each of `seeds`.
///
/// # Errors
/// The first seed whose task does not load: that error, which names the file and the key.
pub fn check_scenario(path: &std::path::Path, seeds: &[u64]) -> Result<CheckReport, TaskError> {
    let mut report: Option<CheckReport> = None;
    for &seed in seeds {
        let task = Task::load(path, seed)?;
        let params = task.workspace.params();
        let bounds = [params.bounds_min, params.bounds_max];
        let r = report.get_or_insert_with(|| CheckReport {
            name: task.name.clone(),
            seeds: Vec::new(),
            objects: task.scene.objects.len(),
            bounds,
            problems: Vec::new(),
        });
        r.seeds.push(seed);
        let model = task.workspace.model();
        let mut state = FkState::new(model);
        state.update(model, &task.start);
        let ee = state.ee_position(model);
        let ee = [ee.x, ee.y, ee.z];
        let box_text = format!("[{}, {}]", fmt3(bounds[0]), fmt3(bounds[1]));
        let start_problem = format!(
            "the start posture's end effector {} (link {}) is outside the graph's box {box_text}: \
             widen [graph] bounds_min / bounds_max, or change the rest posture (robot.toml) or [start]",
            fmt3(ee),
            model.ee_link_name()
        );
        if !inside(ee, bounds) && !r.problems.contains(&start_problem) {
            r.problems.push(start_problem);
        }
        for o in &task.scene.objects {
            let p = o.world_from_object.translation.vector;
            let p = [p.x, p.y, p.z];
            if !inside(p, bounds) {
                r.problems.push(format!(
                    "seed {seed}: object '{}' at {} is outside the graph's box {box_text}: widen \
                     [graph] bounds_min / bounds_max, or move it ([randomise] or the scene)",
                    o.name,
                    fmt3(p)
                ));
            }
        }
    }
    report.ok_or_else(|| TaskError::Scenario("no seeds to check".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_box_test_includes_its_faces() {
        let b = [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]];
        assert!(inside([1.0, 0.0, 0.5], b));
        assert!(!inside([1.01, 0.0, 0.5], b));
        assert!(!inside([0.5, 0.5, -0.1], b));
    }
}
