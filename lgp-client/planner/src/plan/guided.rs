//! Guided motions: the hand moved along a straight line while its orientation is held, solved
//! centimetre by centimetre by damped least squares, each step started from the previous
//! solution, so the arm moves smoothly. Three uses: the drawer pulled or pushed along its rail
//! (the hand on its knob), the final approach to what the hand grasps (along the grasp axis),
//! and the retreat from what it let go of (back along it). These are the motions during which
//! the hand may touch what it grasps or lets go of; everything else is optimised.

use nalgebra::{Isometry3, Translation3, Vector3};
use robots::collision::{ProximityOther, proximities};
use robots::ik::damped_least_squares;
use robots::{CollisionWorld, FkState};

use crate::drawer;
use crate::task::Task;
use crate::trajectory::PlacedBody;

/// Damped least-squares iterations per step.
const ITERATIONS: usize = 100;
/// A held pose is this close in position (metres) ...
const HOLD_POSITION: f64 = 5e-4;
/// ... and in rotation (radians).
const HOLD_ROTATION: f64 = 3e-3;
/// Spacing of the solutions along a line, metres.
const STEP: f64 = 0.01;
/// Largest joint change between consecutive solutions, radians or metres.
const MAX_JUMP: f64 = 0.3;

/// The world a guided motion keeps clear of: the static world and `placed`, of which the hand
/// links may touch those named in `touch`.
pub(super) struct Clearance<'a> {
    world: CollisionWorld,
    /// Indices in `world` of the bodies the hand may touch.
    touch: Vec<usize>,
    hand: Vec<bool>,
    model: &'a robots::RobotModel,
}

impl<'a> Clearance<'a> {
    /// # Errors
    /// A placed body the world refuses.
    pub(super) fn new(
        task: &'a Task,
        placed: &[PlacedBody],
        touch: &[&str],
    ) -> Result<Clearance<'a>, String> {
        let model = task.workspace.model();
        let world = crate::trajectory::world_with(task.workspace.world(), placed)?;
        let touch = world
            .bodies()
            .iter()
            .enumerate()
            .filter(|(_, b)| touch.contains(&b.name.as_str()))
            .map(|(i, _)| i)
            .collect();
        let mut hand = vec![false; model.links().len()];
        for &l in model.hand_links() {
            hand[l] = true;
        }
        Ok(Clearance {
            world,
            touch,
            hand,
            model,
        })
    }

    /// Whether at the configuration `state` holds the hand is clear of what it may touch.
    fn hand_clear(&self, state: &mut FkState, scratch: &mut Vec<robots::Proximity>) -> bool {
        proximities(self.model, state, &self.world, 0.0, scratch);
        !scratch.iter().any(|p| {
            p.distance <= 0.0
                && matches!(p.other, ProximityOther::World(b) if self.touch.contains(&b))
        })
    }

    /// The first pair that may not touch and does, at the configuration `state` holds.
    fn collision(
        &self,
        state: &mut FkState,
        scratch: &mut Vec<robots::Proximity>,
    ) -> Option<String> {
        if !robots::collision::in_collision(self.model, state, &self.world) {
            return None;
        }
        proximities(self.model, state, &self.world, 0.0, scratch);
        let links = self.model.links();
        scratch
            .iter()
            .filter(|p| p.distance <= 0.0)
            .find(|p| match p.other {
                ProximityOther::World(b) => !(self.hand[p.link] && self.touch.contains(&b)),
                ProximityOther::Robot { .. } => true,
            })
            .map(|p| match p.other {
                ProximityOther::World(b) => format!(
                    "collision between {} and {}",
                    links[p.link].name,
                    self.world.bodies()[b].name
                ),
                ProximityOther::Robot { link, .. } => format!(
                    "self-collision between {} and {}",
                    links[p.link].name, links[link].name
                ),
            })
    }
}

/// The hand moved from its pose at `from` through the poses `targets` (each held within 0.5 mm
/// and 0.17 degrees), clear of `clear`; the configurations, `from` first.
///
/// # Errors
/// Where along the way (`what` and the step's name from `label`) the pose could not be held,
/// or the robot would collide or jump.
fn through(
    task: &Task,
    from: &[f64],
    targets: &[Isometry3<f64>],
    clear: &Clearance<'_>,
    label: &dyn Fn(usize) -> String,
) -> Result<Vec<Vec<f64>>, String> {
    let model = task.workspace.model();
    let mut state = FkState::new(model);
    let mut points = vec![from.to_vec()];
    let mut diff = vec![0.0; model.dof()];
    let mut scratch = Vec::new();
    for (i, target) in targets.iter().enumerate() {
        let prev = points[points.len() - 1].clone();
        let mut q = prev.clone();
        hold_pose(model, &mut state, &mut q, target).map_err(|e| format!("{}: {e}", label(i)))?;
        model.difference(&prev, &q, &mut diff);
        let jump = diff.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        if jump > MAX_JUMP {
            return Err(format!("the arm would jump by {jump:.2} rad {}", label(i)));
        }
        state.update(model, &q);
        if let Some(c) = clear.collision(&mut state, &mut scratch) {
            return Err(format!("{}: {c}", label(i)));
        }
        points.push(q);
    }
    Ok(points)
}

/// The drawer pulled or pushed along its rail from `opening.0` to `opening.1`, starting with
/// the hand on the knob at `from`: every centimetre along the rail, the hand's whole pose (its
/// grasp on the knob, moved along the rail) is held, so the knob is never turned. The robot is
/// kept clear of the static world and `placed`.
///
/// # Errors
/// Where along the rail the pose could not be held, or where the robot would collide or jump.
pub(super) fn rail_motion(
    task: &Task,
    d: &robots::scene::Drawer,
    from: &[f64],
    opening: (f64, f64),
    placed: &[PlacedBody],
) -> Result<Vec<Vec<f64>>, String> {
    let model = task.workspace.model();
    let clear = Clearance::new(task, placed, &[])?;
    let mut state = FkState::new(model);
    state.update(model, from);
    let hand0 = state.ee_pose(model);
    let length = (opening.1 - opening.0).abs();
    let n = (length / STEP).ceil().max(1.0) as usize;
    let along = |i: usize| opening.0 + (opening.1 - opening.0) * (i + 1) as f64 / n as f64;
    let targets: Vec<Isometry3<f64>> = (0..n)
        .map(|i| {
            Isometry3::from_parts(
                Translation3::from(
                    hand0.translation.vector + drawer::shift(d, opening.0, along(i)),
                ),
                hand0.rotation,
            )
        })
        .collect();
    through(task, from, &targets, &clear, &|i| {
        format!(
            "{:.0} cm along the rail",
            100.0 * (along(i) - opening.0).abs()
        )
    })
}

/// A straight line of the hand, `distance` metres along `axis` (a unit vector in the world),
/// from its pose at `at`, its orientation held; the configurations, `at` first. The final
/// approach to a grasp is this line backwards from the grasp; the retreat after a release is
/// this line forwards from it.
///
/// # Errors
/// Where along the line the pose could not be held, or the robot would collide or jump.
pub(super) fn line(
    task: &Task,
    at: &[f64],
    axis: &Vector3<f64>,
    distance: f64,
    clear: &Clearance<'_>,
) -> Result<Vec<Vec<f64>>, String> {
    let model = task.workspace.model();
    let mut state = FkState::new(model);
    state.update(model, at);
    let hand0 = state.ee_pose(model);
    let n = (distance / STEP).ceil().max(1.0) as usize;
    let targets: Vec<Isometry3<f64>> = (1..=n)
        .map(|i| {
            let s = distance * i as f64 / n as f64;
            Isometry3::from_parts(
                Translation3::from(hand0.translation.vector + s * axis),
                hand0.rotation,
            )
        })
        .collect();
    let points = through(task, at, &targets, clear, &|i| {
        format!(
            "{:.0} cm along the line",
            100.0 * distance * (i + 1) as f64 / n as f64
        )
    })?;
    // Where the line hands over to the optimiser the hand touches nothing.
    if let Some(far) = points.last() {
        state.update(model, far);
        if !clear.hand_clear(&mut state, &mut Vec::new()) {
            return Err(format!(
                "{:.0} cm along the line the hand still touches what it grasps or let go of",
                100.0 * distance
            ));
        }
    }
    Ok(points)
}

/// Moves `q` so that the end effector takes the pose `target` (within [`HOLD_POSITION`] and
/// [`HOLD_ROTATION`]): damped least squares on the stacked position and rotation Jacobians,
/// joints clamped into their limits.
fn hold_pose(
    model: &robots::RobotModel,
    state: &mut FkState,
    q: &mut [f64],
    target: &Isometry3<f64>,
) -> Result<(), String> {
    let n = model.dof();
    let mut jp = nalgebra::Matrix3xX::zeros(n);
    let mut jr = nalgebra::Matrix3xX::zeros(n);
    let mut last = (f64::INFINITY, f64::INFINITY);
    for _ in 0..ITERATIONS {
        state.update(model, q);
        let pose = state.ee_pose(model);
        let ep = target.translation.vector - pose.translation.vector;
        let er = (target.rotation * pose.rotation.inverse()).scaled_axis();
        last = (ep.norm(), er.norm());
        if last.0 <= HOLD_POSITION && last.1 <= HOLD_ROTATION {
            return Ok(());
        }
        state.ee_jacobian(model, &mut jp);
        state.ee_rotation_jacobian(model, &mut jr);
        // The stacked 6 x n Jacobian, row-major: position rows, then rotation rows.
        let mut rows = Vec::with_capacity(6 * n);
        for jac in [&jp, &jr] {
            for r in 0..3 {
                rows.extend((0..n).map(|c| jac[(r, c)]));
            }
        }
        let e: Vec<f64> = ep.iter().chain(er.iter()).copied().collect();
        let Some(dq) = damped_least_squares(&rows, &e, &vec![0.0; n], 1e-6) else {
            return Err("singular arm".to_string());
        };
        for ((v, l), d) in q.iter_mut().zip(model.limits()).zip(dq.iter()) {
            *v = l.clamp(*v + d);
        }
    }
    Err(format!(
        "the hand's pose cannot be held (still {:.1} mm and {:.2} degrees off; a joint limit?)",
        1e3 * last.0,
        last.1.to_degrees()
    ))
}
