//! One attempt of a candidate, as named steps:
//!
//! 1. [`keyframe_guesses`]: an IK guess per keyframe (a [`Restart`] moves one);
//! 2. [`solve_keyframes`]: level 2, every keyframe at once, each against the world of the phase
//!    that ends there;
//! 3. [`phase_worlds`]: each phase's world from the solved keyframes (true grasps), with the
//!    guided motions solved: the drawer along its rail, the hand's straight final approach to
//!    what it grasps and its retreat from what it let go of;
//! 4. [`solve_path`]: level 3 from straight lines; in rlgp mode, for a phase that stays in
//!    collision, one fresh stance first, then the graph's detour;
//! 5. [`check`]: the independent verifier, the goal read off its world.

use std::time::Instant;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use robots::FkState;

use super::realise::{self, Ctx, GeometricStats, Rejected, Restart, Solved};
use super::segments::SegmentOptions;
use super::stance::{grasp_alignment, keyframe_guesses};
use super::walk::Walk;
use super::{Failure, FailureLevel, PlanAction, guided, waypoints};
use crate::actions::{self, Holding};
use crate::drawer;
use crate::optim::{self, KeyframeProblem, KeyframeSpec, PathPhase, PathProblem};
use crate::trajectory::{Attachment, PhaseGeometry, Touch, TouchAt, Trajectory};
use crate::verify;

/// One attempt. A [`Restart`] of keyframe `k` seeds its IK guess from a random heading (seeded
/// by its attempt) instead of from the previous keyframe. With an oracle and `first_trial`, a
/// phase whose straight line fails first gets one [`realise::fresh_stance`] (that attempt
/// number) for its keyframe, and the graph's detour only when the trial fails.
pub(crate) fn run(
    ctx: &Ctx<'_>,
    stats: &mut GeometricStats,
    restart: Option<Restart>,
    first_trial: Option<u64>,
) -> Result<Solved, Box<Rejected>> {
    let t_keyframes = Instant::now();
    let keyframes = guesses(ctx, restart).and_then(|g| solve_keyframes(ctx, g));
    stats.keyframes_s += t_keyframes.elapsed().as_secs_f64();
    let keyframes = keyframes?;
    ctx.check_deadline()?;
    let t_path = Instant::now();
    let worlds = phase_worlds(ctx, keyframes);
    stats.path_s += t_path.elapsed().as_secs_f64();
    let worlds = worlds?;
    let path = match solve_path(ctx, stats, &worlds, first_trial)? {
        PathOutcome::Replaced(solved) => return Ok(solved),
        PathOutcome::Solved(path) => path,
    };
    // Candidates are compared by the optimiser's own cost of its path; what is checked and
    // returned is that path made executable (continuous, timed, with its gripper events).
    let model = ctx.task.workspace.model();
    let cost = path.cost;
    let knob = ctx.drawer.map(|d| d.knob.name.as_str());
    let trajectory =
        crate::timing::executable(model, &path.trajectory, &ctx.steps, knob).map_err(|e| {
            fail(
                FailureLevel::Path,
                None,
                format!("time parametrisation: {e}"),
            )
        })?;
    let report = check(ctx, stats, &trajectory)?;
    Ok(Solved {
        trajectory,
        cost,
        report,
        detours: path.detours,
        stance_tried: path.stance_tried,
    })
}

fn fail(level: FailureLevel, idx: Option<usize>, reason: String) -> Box<Rejected> {
    Rejected::boxed(Failure::new(level, idx, reason))
}

/// Step 1: the IK guesses.
fn guesses(ctx: &Ctx<'_>, restart: Option<Restart>) -> Result<Vec<Vec<f64>>, Box<Rejected>> {
    let c = ctx.candidate;
    keyframe_guesses(ctx.task, c, &ctx.steps, ctx.q0, ctx.options, restart).map_err(|(k, e)| {
        let e = e.map_or_else(|| "no IK attempt".to_string(), |e| e.to_string());
        let t = c.targets[k];
        fail(
            FailureLevel::Keyframes,
            Some(k),
            format!(
                "{} at ({:.3}, {:.3}, {:.3}): {e}",
                c.actions[k], t.x, t.y, t.z
            ),
        )
    })
}

/// The names of what `holding` means: an object, or the drawer's knob.
fn touched(ctx: &Ctx<'_>, holding: Option<Holding<'_>>) -> Option<String> {
    match holding? {
        Holding::Object(o) => Some(o.to_string()),
        Holding::Drawer => ctx.drawer.map(|d| d.knob.name.clone()),
    }
}

/// The end-effector travel over which the planner lets the hand touch what it grasps or lets
/// go of: four fifths of the verifier's window, since the optimiser measures travel on its
/// coarser points.
fn touch_travel(ctx: &Ctx<'_>) -> f64 {
    0.8 * verify::touch_travel(ctx.task, &ctx.options.verify)
}

/// What the hand may touch at keyframe `k`: what action `k` closes round (the object it picks,
/// the knob it takes or moves).
fn touch_at_keyframe(ctx: &Ctx<'_>, k: usize) -> Vec<Touch> {
    let Some(s) = ctx.steps.get(k) else {
        return Vec::new();
    };
    let mut names: Vec<String> = touched(ctx, s.grasps()).into_iter().collect();
    if s.at_knob()
        && let Some(d) = ctx.drawer
        && !names.contains(&d.knob.name)
    {
        names.push(d.knob.name.clone());
    }
    names
        .into_iter()
        .map(|body| Touch {
            body,
            at: TouchAt::End,
            travel: touch_travel(ctx),
        })
        .collect()
}

/// What the hand may touch in the phase that ends at action `k`: what it closes round at
/// keyframe `k` during the final approach, and what action `k - 1` let go of (the object, the
/// knob) during the retreat.
fn touch(ctx: &Ctx<'_>, k: usize) -> Vec<Touch> {
    let mut out = touch_at_keyframe(ctx, k);
    if let Some(prev) = k.checked_sub(1).and_then(|j| ctx.steps.get(j)) {
        let mut names: Vec<String> = touched(ctx, prev.releases()).into_iter().collect();
        if prev.at_knob()
            && let Some(d) = ctx.drawer
            && !names.contains(&d.knob.name)
        {
            names.push(d.knob.name.clone());
        }
        out.extend(names.into_iter().map(|body| Touch {
            body,
            at: TouchAt::Start,
            travel: touch_travel(ctx),
        }));
    }
    out
}

/// Step 2: level 2. Each keyframe is optimised against the world of the phase that ends there,
/// with the carried object approximated as held at the end effector.
fn solve_keyframes(ctx: &Ctx<'_>, guesses: Vec<Vec<f64>>) -> Result<Vec<Vec<f64>>, Box<Rejected>> {
    let (task, c) = (ctx.task, ctx.candidate);
    let mut specs = Vec::with_capacity(c.targets.len());
    let mut walk = Walk::start(task, ctx.drawer);
    for ((k, step), initial) in ctx.steps.iter().enumerate().zip(guesses) {
        // At the keyframe itself the hand touches only what it closes round: what the
        // previous action let go of is behind it by then.
        let touch = touch_at_keyframe(ctx, k);
        let geometry = match (step.rail(), ctx.drawer) {
            // At the keyframe the drawer has moved, with what lies in it, and the hand holds
            // its knob.
            (Some(end), Some(d)) => {
                let mut after = walk.clone();
                after.move_drawer(d, end.opening(d.travel));
                after.geometry(task, ctx.drawer, touch, false)
            }
            _ => walk.geometry(task, ctx.drawer, touch, false),
        };
        specs.push(KeyframeSpec {
            target: c.targets[k],
            tolerance: ctx.options.target_tolerance,
            approach: grasp_alignment(task, ctx.drawer, step),
            geometry,
            initial,
        });
        let hand = Isometry3::from_parts(
            Translation3::from(c.targets[k].coords),
            UnitQuaternion::identity(),
        );
        walk.step(task, ctx.drawer, step, &hand);
    }
    let problem = KeyframeProblem {
        model: task.workspace.model(),
        world: task.workspace.world(),
        start: ctx.q0.to_vec(),
        keyframes: specs,
        carries: actions::carries(&ctx.steps),
    };
    optim::optimise_keyframes(&problem, &ctx.options.optim)
        .map(|kf| kf.configurations)
        .map_err(|e| {
            let idx = match &e {
                optim::OptimFailure::Keyframe { keyframe, .. } => Some(*keyframe),
                _ => None,
            };
            let what = idx.map_or_else(String::new, |k| format!("{}: ", c.actions[k]));
            fail(FailureLevel::Keyframes, idx, format!("{what}{e}"))
        })
}

/// One piece of the path for the optimiser: an action's phase is split where the hand moves
/// along a guided line (the final approach to what it grasps, the retreat from what it let go
/// of), or is one guided motion (the drawer along its rail).
struct Piece {
    /// The action whose phase it is part of.
    action: usize,
    /// Its world, and for a guided piece its points.
    phase: PathPhase,
    /// Where it ends.
    end: Vec<f64>,
    /// Whether it ends at the action's keyframe.
    at_keyframe: bool,
}

impl Piece {
    /// A guided piece of `action`: it moves through `points` in `geometry`, ending at `end`.
    fn guided(
        action: usize,
        end: Vec<f64>,
        geometry: PhaseGeometry,
        points: Vec<Vec<f64>>,
        at_keyframe: bool,
    ) -> Self {
        Self {
            action,
            end,
            phase: PathPhase {
                geometry,
                waypoints: points,
                fixed: true,
            },
            at_keyframe,
        }
    }
}

/// The phases' worlds and the path problem, from the solved keyframes.
struct Worlds {
    /// In path order.
    pieces: Vec<Piece>,
}

/// The direction the grasp axis points at `q` (the task's `grasp_axis` in the world), when the
/// task has one.
fn grasp_axis(ctx: &Ctx<'_>, state: &mut FkState, q: &[f64]) -> Option<nalgebra::Vector3<f64>> {
    let (axis, _) = ctx.task.grasp?;
    let model = ctx.task.workspace.model();
    state.update(model, q);
    Some(state.ee_pose(model).rotation * axis)
}

/// Step 3: each phase's world with the true grasps (from the solved keyframes), split into
/// pieces: the drawer along its rail, the final approach to a grasp and the retreat from a
/// release are guided straight lines of the hand (along the grasp axis, over the travel in
/// which the hand may touch), solved here and kept as they are; the rest is optimised. Where a
/// line cannot be held (a joint limit, a collision), the optimiser takes that part too.
fn phase_worlds(ctx: &Ctx<'_>, mut keyframes: Vec<Vec<f64>>) -> Result<Worlds, Box<Rejected>> {
    let task = ctx.task;
    let model = task.workspace.model();
    let mut state = FkState::new(model);
    let mut pieces: Vec<Piece> = Vec::with_capacity(2 * ctx.steps.len());
    let mut walk = Walk::start(task, ctx.drawer);
    let reach = touch_travel(ctx);
    for (k, step) in ctx.steps.iter().enumerate() {
        let touch = touch(ctx, k);
        let from_q = if k == 0 {
            ctx.q0.to_vec()
        } else {
            keyframes[k - 1].clone()
        };
        if let (Some(end), Some(d)) = (step.rail(), ctx.drawer) {
            state.update(model, &from_q);
            let hand = state.ee_pose(model);
            let mut geometry = walk.geometry(task, Some(d), touch, true);
            geometry.attached = Some(Attachment {
                object: d.name.clone(),
                shape: drawer::outer_shape(d),
                ee_from_object: hand.inverse() * d.world_from_drawer(walk.opening),
            });
            let to = end.opening(d.travel);
            let points =
                guided::rail_motion(task, d, &from_q, (walk.opening, to), &geometry.placed)
                    .map_err(|e| {
                        fail(
                            FailureLevel::Path,
                            Some(k),
                            format!("{}: {e}", ctx.candidate.actions[k]),
                        )
                    })?;
            if let Some(last) = points.last() {
                keyframes[k] = last.clone();
            }
            pieces.push(Piece::guided(
                k,
                keyframes[k].clone(),
                geometry,
                points,
                true,
            ));
        } else {
            let geometry = walk.geometry(task, ctx.drawer, touch, false);
            let names: Vec<&str> = geometry.touch.iter().map(|t| t.body.as_str()).collect();
            let clear = guided::Clearance::new(task, &geometry.placed, &names)
                .map_err(|e| fail(FailureLevel::Path, Some(k), e))?;
            let line = |at: &[f64], state: &mut FkState| -> Option<Vec<Vec<f64>>> {
                let axis = grasp_axis(ctx, state, at)?;
                match guided::line(task, at, &(-axis), reach, &clear) {
                    Ok(points) => Some(points),
                    Err(e) => {
                        tracing::debug!(action = k, "no straight line of the hand: {e}");
                        None
                    }
                }
            };
            // The retreat from what the previous action let go of.
            let retreat = k
                .checked_sub(1)
                .filter(|&j| ctx.steps[j].releases().is_some())
                .and_then(|_| line(&from_q, &mut state));
            // The final approach to what this action grasps, backwards from its keyframe.
            let approach = step
                .grasps()
                .and_then(|_| line(&keyframes[k], &mut state))
                .map(|mut points| {
                    points.reverse();
                    points
                });
            // The optimised piece between: the hand touches nothing the lines cover.
            let mut free = geometry.clone();
            free.touch.retain(|t| match t.at {
                TouchAt::Start => retreat.is_none(),
                TouchAt::End => approach.is_none(),
            });
            if let Some(points) = retreat {
                let end = points[points.len() - 1].clone();
                pieces.push(Piece::guided(k, end, geometry.clone(), points, false));
            }
            let free_end = approach
                .as_ref()
                .map_or_else(|| keyframes[k].clone(), |p| p[0].clone());
            pieces.push(Piece {
                action: k,
                end: free_end,
                phase: PathPhase {
                    geometry: free,
                    waypoints: Vec::new(),
                    fixed: false,
                },
                at_keyframe: approach.is_none(),
            });
            if let Some(points) = approach {
                pieces.push(Piece::guided(
                    k,
                    keyframes[k].clone(),
                    geometry,
                    points,
                    true,
                ));
            }
        }
        state.update(model, &keyframes[k]);
        let ee = state.ee_pose(model);
        walk.step(task, ctx.drawer, step, &ee);
    }
    Ok(Worlds { pieces })
}

/// A solved path.
struct SolvedPath {
    trajectory: Trajectory,
    /// [`optim::path_cost`] over the optimiser's pieces.
    cost: f64,
    /// Actions whose phase was solved from the graph's waypoints.
    detours: Vec<usize>,
    /// The keyframe a fresh stance tried before the detours failed at.
    stance_tried: Option<usize>,
}

/// What [`solve_path`] ended with.
enum PathOutcome {
    /// The path of these keyframes.
    Solved(SolvedPath),
    /// A fresh stance, tried before a graph detour, verified instead.
    Replaced(Solved),
}

/// Step 4: level 3. Every free piece starts from the straight line between its ends (the
/// shortest there is). In rlgp mode a piece the optimiser cannot make collision-free from there
/// first gets one fresh stance for its action's keyframe (a verified one replaces this
/// attempt), then is solved again, alone, from the graph's path between its two ends (anchored,
/// shortcut).
fn solve_path(
    ctx: &Ctx<'_>,
    stats: &mut GeometricStats,
    worlds: &Worlds,
    first_trial: Option<u64>,
) -> Result<PathOutcome, Box<Rejected>> {
    let task = ctx.task;
    let c = ctx.candidate;
    let model = task.workspace.model();
    let pieces = &worlds.pieces;
    let mut t_path = Instant::now();
    let mut problem = PathProblem {
        model,
        world: task.workspace.world(),
        start: ctx.q0.to_vec(),
        keyframes: pieces.iter().map(|p| p.end.clone()).collect(),
        phases: pieces.iter().map(|p| p.phase.clone()).collect(),
    };
    stats.path_optimisations += 1;
    let all: Vec<usize> = (0..problem.phases.len()).collect();
    let mut solved = optim::optimise_phases(&problem, &ctx.options.optim, &all);
    let mut detours = Vec::new();
    let mut stance_tried = None;
    let stuck = solved.as_ref().ok().and_then(|results| {
        (0..results.len()).find(|&p| results[p].is_err() && !problem.phases[p].fixed)
    });
    if let (Some(p), Some(n), Some(_)) = (stuck, first_trial, ctx.oracle) {
        let k = pieces[p].action;
        stats.path_s += t_path.elapsed().as_secs_f64();
        match realise::fresh_stance(ctx, stats, k, n) {
            Ok(done) => {
                tracing::info!(
                    phase = k,
                    "a fresh stance for keyframe {k} made the graph's detour unneeded"
                );
                return Ok(PathOutcome::Replaced(done));
            }
            Err(f) => {
                tracing::info!(
                    keyframe = k,
                    "a fresh stance failed: {} ({}); taking the graph's detour",
                    f.failure.reason,
                    f.failure.level
                );
                stance_tried = Some(f.failure.action_index.unwrap_or(k));
            }
        }
        ctx.check_deadline()?;
        t_path = Instant::now();
    }
    if let (Ok(results), Some(_)) = (&mut solved, ctx.oracle) {
        let failed: Vec<bool> = results.iter().map(Result::is_err).collect();
        let detour_pieces =
            detour_waypoints(ctx, stats, pieces, &mut problem, &failed, &mut detours);
        if !detour_pieces.is_empty() {
            tracing::info!(
                ?detours,
                "phases failed from straight lines; retrying from the graph"
            );
            match optim::optimise_phases(&problem, &ctx.options.optim, &detour_pieces) {
                Ok(again) => {
                    for (p, r) in detour_pieces.iter().zip(again) {
                        results[*p] = r;
                    }
                }
                Err(e) => solved = Err(e),
            }
        }
    }
    stats.straight_phases += problem
        .phases
        .iter()
        .filter(|p| !p.fixed && p.waypoints.is_empty())
        .count();
    let solved = solved.and_then(|results| {
        let mut phases = Vec::with_capacity(results.len());
        for r in results {
            phases.push(r?);
        }
        Ok(optim::assemble_path(model, &problem.start, phases))
    });
    stats.path_s += t_path.elapsed().as_secs_f64();
    let trajectory = solved.map_err(|e| match &e {
        // The optimiser counts pieces; say which action's phase.
        optim::OptimFailure::Phase {
            phase,
            step,
            reason,
        } if *phase < pieces.len() => {
            let k = pieces[*phase].action;
            fail(
                FailureLevel::Path,
                Some(k),
                format!(
                    "moving to {}: phase {k} step {step}: {reason}",
                    c.actions[k]
                ),
            )
        }
        _ => fail(FailureLevel::Path, None, e.to_string()),
    })?;
    // The optimiser's cost of its path, piece by piece (each piece is one of its phases).
    let cost = optim::path_cost(model, &trajectory, &ctx.options.optim);
    let trajectory = phases_per_action(trajectory, pieces, ctx.steps.len());
    Ok(PathOutcome::Solved(SolvedPath {
        trajectory,
        cost,
        detours,
        stance_tried,
    }))
}

/// The graph's waypoints for each free piece that `failed` from its straight line: between its
/// two ends (where they are keyframes, their targets; else where the hand is), checked as the
/// optimiser checks its own paths. Pieces with waypoints get them in `problem`; their actions
/// are added to `detours`. Returns the pieces to solve again.
fn detour_waypoints(
    ctx: &Ctx<'_>,
    stats: &mut GeometricStats,
    pieces: &[Piece],
    problem: &mut PathProblem<'_>,
    failed: &[bool],
    detours: &mut Vec<usize>,
) -> Vec<usize> {
    let task = ctx.task;
    let c = ctx.candidate;
    let model = task.workspace.model();
    let mut state = FkState::new(model);
    let mut ee_at = |q: &[f64]| {
        state.update(model, q);
        state.ee_position(model)
    };
    let mut detour_pieces = Vec::new();
    for (p, &failed) in failed.iter().enumerate() {
        if !failed || problem.phases[p].fixed {
            continue;
        }
        let k = pieces[p].action;
        let from_q = if p == 0 {
            ctx.q0.to_vec()
        } else {
            problem.keyframes[p - 1].clone()
        };
        let from_ee = match p.checked_sub(1) {
            None => ctx.ee0,
            Some(j) if pieces[j].at_keyframe => c.targets[pieces[j].action],
            Some(_) => ee_at(&from_q),
        };
        let to_ee = if pieces[p].at_keyframe {
            c.targets[k]
        } else {
            ee_at(&problem.keyframes[p])
        };
        let waypoints = waypoints::graph_waypoints(
            task,
            ctx.oracle,
            &problem.phases[p].geometry,
            (&from_q, &problem.keyframes[p]),
            (&from_ee, &to_ee),
            &SegmentOptions {
                max_step_m: ctx.options.optim.check_linear,
                max_step_rad: ctx.options.optim.check_angular,
            },
            stats,
        );
        if !waypoints.is_empty() {
            problem.phases[p].waypoints = waypoints;
            detour_pieces.push(p);
            if !detours.contains(&k) {
                detours.push(k);
            }
        }
    }
    detour_pieces
}

/// `trajectory`'s phases, one per piece, as one per action: where each action's first piece
/// starts.
fn phases_per_action(mut trajectory: Trajectory, pieces: &[Piece], actions: usize) -> Trajectory {
    let starts = trajectory.phase_starts.clone();
    trajectory.phase_starts = (0..actions)
        .map(|k| {
            pieces
                .iter()
                .position(|p| p.action == k)
                .and_then(|p| starts.get(p).copied())
                .unwrap_or(0)
        })
        .collect();
    trajectory
}

/// Step 5: the independent verifier, which rebuilds the worlds from the task, the actions and
/// the trajectory alone, then reads the goal off its final world.
fn check(
    ctx: &Ctx<'_>,
    stats: &mut GeometricStats,
    traj: &Trajectory,
) -> Result<verify::VerifyReport, Box<Rejected>> {
    let actions: Vec<PlanAction> = ctx
        .candidate
        .actions
        .iter()
        .map(|a| PlanAction {
            name: a.name.clone(),
            args: a.args.clone(),
        })
        .collect();
    let t_verify = Instant::now();
    let report = verify::verify_plan(ctx.task, &actions, traj, &ctx.options.verify);
    stats.verify_s += t_verify.elapsed().as_secs_f64();
    if !report.ok {
        let first = report
            .issues
            .first()
            .map_or_else(|| "verification failed".to_string(), ToString::to_string);
        let idx = report.issues.first().map(|i| i.phase);
        return Err(Box::new(Rejected {
            failure: Failure::new(FailureLevel::Verify, idx, first),
            trajectory: Some(traj.clone()),
            report: Some(report),
        }));
    }
    if let Some(reason) = report.goal_reason.clone() {
        return Err(Box::new(Rejected {
            failure: Failure::new(FailureLevel::Goal, None, reason),
            trajectory: Some(traj.clone()),
            report: Some(report),
        }));
    }
    Ok(report)
}
