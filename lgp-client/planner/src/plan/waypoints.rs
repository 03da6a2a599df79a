//! The graph's path for one phase (the paper's getWaypoints): anchored at the phase's two
//! solved keyframes and shortcut greedily.

use std::time::Instant;

use nalgebra::Point3;

use super::realise::GeometricStats;
use super::segments::{SegmentChecker, SegmentOptions};
use crate::oracle::ReachOracle;
use crate::task::Task;
use crate::trajectory::PhaseGeometry;

/// The graph's path for one phase, from `q.0` to `q.1` (end-effector targets `ee`), anchored at
/// the two solved keyframes and shortcut greedily, so the path leaves each point for the
/// farthest later one it can reach in a straight line (`checker`'s resolution). Empty when the
/// graph has no path.
pub(super) fn graph_waypoints(
    task: &Task,
    oracle: Option<&dyn ReachOracle>,
    geometry: &PhaseGeometry,
    q: (&[f64], &[f64]),
    ee: (&Point3<f64>, &Point3<f64>),
    resolution: &SegmentOptions,
    stats: &mut GeometricStats,
) -> Vec<Vec<f64>> {
    let model = task.workspace.model();
    let mut checker = SegmentChecker::new(model, task.workspace.world(), geometry, resolution);
    let Some(oracle) = oracle else {
        return Vec::new();
    };
    stats.waypoint_queries += 1;
    let t = Instant::now();
    // Anchored at the solved keyframes (yaw wrapped into the graph's range).
    let wrap = |q: &[f64]| {
        let mut q = q.to_vec();
        q[2] = robots::model::wrap_angle(q[2]);
        q
    };
    let (qa, qb) = (wrap(q.0), wrap(q.1));
    let w = match oracle.anchored_waypoints((ee.0, &qa), (ee.1, &qb)) {
        Ok(w) => w.configurations,
        Err(e) => {
            tracing::info!("no graph waypoints for this phase ({e}); starting from a line");
            return Vec::new();
        }
    };
    if w.len() <= 2 {
        return Vec::new();
    }
    let mut nodes: Vec<Vec<f64>> = Vec::with_capacity(w.len());
    nodes.push(q.0.to_vec());
    nodes.extend_from_slice(&w[1..w.len() - 1]);
    nodes.push(q.1.to_vec());
    let last = nodes.len() - 1;
    let mut out = Vec::new();
    let mut i = 0;
    while i < last {
        let j = (i + 1..=last)
            .rev()
            .find(|&j| checker.free(&nodes[i], &nodes[j]))
            .unwrap_or(i + 1);
        if j < last {
            out.push(nodes[j].clone());
        }
        i = j;
    }
    tracing::debug!(
        graph = w.len(),
        kept = out.len(),
        checked = checker.checked_states(),
        seconds = t.elapsed().as_secs_f64(),
        "graph waypoints shortcut"
    );
    out
}
