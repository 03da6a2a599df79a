//! Where the robot first stands at each keyframe: IK guesses seeded by the previous keyframe
//! (or, for a fresh stance, from a random heading), the grasp-axis constraint of an action, and
//! the stance travel that ranks near-ties of the search.

use robots::ik::AxisAlignment;
use robots::{IkFailure, IkOptions, IkSolution, IkSolver};

use super::PlanOptions;
use super::realise::Restart;
use crate::actions::Step;
use crate::drive::DriveMap;
use crate::search::Candidate;
use crate::task::Task;

/// Largest angle between the grasp axis and the drawer's rail when taking the knob, radians
/// (the hand pulls along the rail).
const KNOB_TOLERANCE: f64 = 0.1;

/// The grasp-axis constraint of `step`'s keyframe, when the task has one: the task's approach,
/// or into the drawer at the knob (within at most [`KNOB_TOLERANCE`]).
pub(crate) fn grasp_alignment(
    task: &Task,
    drawer: Option<&robots::scene::Drawer>,
    step: &Step<'_>,
) -> Option<AxisAlignment> {
    let (axis, tolerance) = task.grasp?;
    let (world_axis, tolerance) = if step.at_knob() {
        // The knob is taken with the grasp axis pointing into the drawer.
        (
            nalgebra::Unit::new_normalize(-drawer?.axis.into_inner()),
            tolerance.min(KNOB_TOLERANCE),
        )
    } else {
        (task.approach, tolerance)
    };
    Some(AxisAlignment {
        ee_axis: nalgebra::Unit::new_normalize(axis),
        world_axis,
        tolerance,
    })
}

/// The IK seed of keyframe `k` for attempt number `n` (0 for the first guess). The planner's
/// guesses and the stance travel draw their headings from the same numbers.
fn ik_seed(k: usize, n: u64) -> u64 {
    (k as u64) ^ n.wrapping_mul(0x9e37_79b9)
}

/// The IK guesses of every keyframe of `c` in turn, each seeded by the previous one from `q0`
/// on, so consecutive keyframes stand on the same side of a table unless the target demands
/// otherwise. A [`Restart`] of keyframe `k` seeds that keyframe's IK from random headings
/// instead (up to its `headings`, seeded by its attempt). (Seeding from the graph's
/// configuration at the target was tried: the graph's endpoint solutions may stand anywhere
/// round the target and then pull the keyframes apart.)
///
/// # Errors
/// The first keyframe IK finds no stance for, with the last failure.
pub(crate) fn keyframe_guesses(
    task: &Task,
    c: &Candidate,
    steps: &[Step<'_>],
    q0: &[f64],
    options: &PlanOptions,
    restart: Option<Restart>,
) -> Result<Vec<Vec<f64>>, (usize, Option<IkFailure>)> {
    let model = task.workspace.model();
    let drawer = crate::drawer::scene_drawer(&task.scene);
    let mut solver = IkSolver::new(model, task.workspace.world());
    let mut guesses: Vec<Vec<f64>> = Vec::with_capacity(c.targets.len());
    let mut prev = q0.to_vec();
    for (k, (t, step)) in c.targets.iter().zip(steps).enumerate() {
        let fresh = restart.filter(|r| r.keyframe == k);
        let opts = IkOptions {
            seed_configuration: fresh.is_none().then(|| prev.clone()),
            alignment: grasp_alignment(task, drawer, step),
            // The keyframe optimiser keeps this margin: start it from guesses that do.
            min_clearance: options.optim.margin,
            ..IkOptions::default()
        };
        let tries = fresh.map_or(1, |r| r.headings.max(1));
        let mut last_error = None;
        let mut found: Option<IkSolution> = None;
        for i in 0..tries {
            // The first heading is a plain restart's; the others are new.
            let n = restart.map_or(0, |r| {
                if i == 0 {
                    r.attempt
                } else {
                    (r.attempt << 8) | i
                }
            });
            match solver.solve(t, &opts, ik_seed(k, n)) {
                Ok(s) => {
                    found = Some(s);
                    break;
                }
                Err(e) => last_error = Some(e),
            }
        }
        let Some(s) = found else {
            return Err((k, last_error));
        };
        prev = s.q.clone();
        guesses.push(s.q);
    }
    Ok(guesses)
}

/// How far the base drives (xy, metres, round the static world as `map` sees it:
/// [`DriveMap::distance`]) through the stances of candidate `c`'s keyframes as the planner first
/// guesses them: IK seeded by the previous keyframe from `q0` on, and where that fails, the
/// fresh stances of its restarts; infinite when a keyframe has none. The planner ranks
/// near-ties in graph cost by it ([`crate::search::TIE_RELATIVE`]): a few IK solves per
/// keyframe, against the graph's costs, which do not see where the robot must stand. `map` is
/// [`crate::drive::task_map`] of `task`.
pub fn stance_travel(
    task: &Task,
    c: &Candidate,
    q0: &[f64],
    options: &PlanOptions,
    map: &DriveMap,
) -> f64 {
    let Ok(steps) = crate::actions::steps(&c.actions) else {
        return f64::INFINITY;
    };
    let model = task.workspace.model();
    let drawer = crate::drawer::scene_drawer(&task.scene);
    let mut solver = IkSolver::new(model, task.workspace.world());
    let mut prev = q0.to_vec();
    let mut travel = 0.0;
    for (k, (t, step)) in c.targets.iter().zip(&steps).enumerate() {
        let mut opts = IkOptions {
            seed_configuration: Some(prev.clone()),
            alignment: grasp_alignment(task, drawer, step),
            min_clearance: options.optim.margin,
            ..IkOptions::default()
        };
        // As the planner would: the guess seeded by the previous keyframe, else the fresh
        // stances of its restarts.
        let mut found = solver.solve(t, &opts, ik_seed(k, 0)).ok();
        opts.seed_configuration = None;
        for attempt in 1..=options.keyframe_restarts as u64 {
            if found.is_some() {
                break;
            }
            found = solver.solve(t, &opts, ik_seed(k, attempt)).ok();
        }
        let Some(s) = found else {
            return f64::INFINITY;
        };
        travel += map.distance((prev[0], prev[1]), (s.q[0], s.q[1]));
        prev = s.q;
    }
    travel
}
