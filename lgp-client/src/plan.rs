//! The three levels end to end: symbolic search (level 1), keyframes (level 2), full path
//! (level 3), then the independent verifier and the goal check. The first verified plan wins;
//! an infeasible candidate hands over to the next cheapest one.

use std::time::Instant;

use nalgebra::{Isometry3, Point3, Translation3};
use robots::{FkState, IkOptions, IkSolver};
use serde::Serialize;

use crate::drawer;
use crate::drive::{self, DriveMap};
use crate::optim::{self, KeyframeProblem, KeyframeSpec, OptimOptions, PathPhase, PathProblem};
use crate::oracle::ReachOracle;
use crate::pddl::GroundAction;
use crate::search::{Candidate, Mode, Search};
use crate::task::Task;
use crate::trajectory::{Attachment, PhaseGeometry, PlacedBody, Trajectory};
use crate::verify::{self, SegmentChecker, VerifyOptions, VerifyReport};
use robots::ik::AxisAlignment;

/// Planner settings. `Default` gives the documented values.
#[derive(Debug, Clone)]
pub struct PlanOptions {
    /// Heuristic mode.
    pub mode: Mode,
    /// Candidates (action sequences) tried by the geometric levels before giving up (default 8).
    pub max_candidates: usize,
    /// Retries of a candidate whose keyframes or path fail, each with a fresh stance for the
    /// failing keyframe (default 3).
    pub keyframe_restarts: usize,
    /// Symbolic nodes expanded at most (default 20 000).
    pub max_expansions: usize,
    /// Accepted end-effector distance to an action's target, metres (default 0.003).
    pub target_tolerance: f64,
    /// Optimiser settings.
    pub optim: OptimOptions,
    /// Verifier settings (1 cm, 1 degree).
    pub verify: VerifyOptions,
    /// Anytime planning: keep trying further candidates until this much time has passed since
    /// the request (or `max_candidates` are tried), and return the verified plan of least path
    /// cost. `None` (the default): the first verified plan.
    pub anytime: Option<std::time::Duration>,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            mode: Mode::Rlgp,
            max_candidates: 8,
            keyframe_restarts: 3,
            max_expansions: 20_000,
            target_tolerance: 0.003,
            optim: OptimOptions::default(),
            verify: VerifyOptions::default(),
            anytime: None,
        }
    }
}

/// The grasp-axis constraint of action `a`'s keyframe, when the task has one: the task's
/// approach, or into the drawer at a knob action (within at most [`KNOB_TOLERANCE`]).
fn grasp_alignment(
    task: &Task,
    drawer: Option<&robots::scene::Drawer>,
    a: &GroundAction,
) -> Option<AxisAlignment> {
    let (axis, tolerance) = task.grasp?;
    let world_axis = if is_knob_action(&a.name) {
        // The knob is taken with the grasp axis pointing into the drawer.
        nalgebra::Unit::new_normalize(-drawer?.axis.into_inner())
    } else {
        task.approach
    };
    Some(AxisAlignment {
        ee_axis: nalgebra::Unit::new_normalize(axis),
        world_axis,
        tolerance: if is_knob_action(&a.name) {
            tolerance.min(KNOB_TOLERANCE)
        } else {
            tolerance
        },
    })
}

/// How far the base drives (xy, metres, round the static world as `map` sees it:
/// [`DriveMap::distance`]) through the stances of candidate `c`'s keyframes as the planner first
/// guesses them: IK seeded by the previous keyframe from `q0` on, and where that fails, the
/// fresh stances of its restarts; infinite when a keyframe has none. The planner ranks
/// near-ties in graph cost by it ([`crate::search::TIE_RELATIVE`]): a few IK solves per
/// keyframe, against the graph's costs, which do not see where the robot must stand. `map` is
/// [`drive::task_map`] of `task`.
pub fn stance_travel(
    task: &Task,
    c: &Candidate,
    q0: &[f64],
    options: &PlanOptions,
    map: &DriveMap,
) -> f64 {
    let model = task.workspace.model();
    let drawer = drawer::scene_drawer(&task.scene);
    let mut solver = IkSolver::new(model, task.workspace.world());
    let mut prev = q0.to_vec();
    let mut travel = 0.0;
    for (k, (t, a)) in c.targets.iter().zip(&c.actions).enumerate() {
        let mut opts = IkOptions {
            seed_configuration: Some(prev.clone()),
            alignment: grasp_alignment(task, drawer, a),
            min_clearance: options.optim.margin,
            ..IkOptions::default()
        };
        // As the planner would: the guess seeded by the previous keyframe, else the fresh
        // stances of its restarts.
        let mut found = solver.solve(t, &opts, k as u64).ok();
        opts.seed_configuration = None;
        for attempt in 1..=options.keyframe_restarts as u64 {
            if found.is_some() {
                break;
            }
            found = solver
                .solve(t, &opts, (k as u64) ^ attempt.wrapping_mul(0x9e37_79b9))
                .ok();
        }
        let Some(s) = found else {
            return f64::INFINITY;
        };
        travel += map.distance((prev[0], prev[1]), (s.q[0], s.q[1]));
        prev = s.q;
    }
    travel
}

/// One action of a plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanAction {
    /// Action name.
    pub name: String,
    /// Its arguments.
    pub args: Vec<String>,
}

/// Plan metrics (plan.json `metrics`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Metrics {
    /// Wall time from the request to the verified plan, seconds.
    pub planning_time_s: f64,
    /// xy length of the base path, metres.
    pub path_length_m: f64,
    /// Number of actions.
    pub steps: usize,
    /// Reachability pairs asked by the search.
    pub heuristic_queries: usize,
    /// Of which from the solution library.
    pub library_hits: usize,
    /// Candidates the geometric levels tried.
    pub candidates_tried: usize,
    /// Smoothness cost of the returned trajectory (`optim::path_cost`), 0 without one.
    pub cost: f64,
    /// Of which reached full-path optimisation (level 3); a retry from straight lines counts
    /// within the same candidate.
    pub path_optimisations: usize,
    /// Symbolic nodes expanded.
    pub expanded: usize,
    /// Candidate retries with a fresh stance for a failing keyframe, and fresh stances tried
    /// against a graph detour.
    pub restarts: usize,
    /// Waypoint paths asked of the graph (level 3: phases the optimiser could not make
    /// collision-free from a straight line).
    pub waypoint_queries: usize,
    /// Phases solved from the straight line between their keyframes.
    pub straight_phases: usize,
    /// Time in the symbolic search (including its reachability questions and, in rlgp mode,
    /// the ranking of near-ties by [`stance_travel`]), seconds.
    pub search_s: f64,
    /// Time in keyframe optimisation (with its initial IK), seconds.
    pub keyframes_s: f64,
    /// Time in full-path optimisation (with waypoint questions), seconds.
    pub path_s: f64,
    /// Time in the verifier, seconds.
    pub verify_s: f64,
}

/// Why planning failed (plan.json `failure`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Failure {
    /// `symbolic`, `keyframes`, `path`, `verify` or `goal`.
    pub level: String,
    /// The action concerned (0-based), when one is.
    pub action_index: Option<usize>,
    /// What to act on.
    pub reason: String,
}

/// A plan, verified or not.
#[derive(Debug, Clone, Serialize)]
pub struct Plan {
    /// Whether the plan is verified and reaches the goal.
    pub success: bool,
    /// Mode.
    pub mode: Mode,
    /// Scenario name.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Actions.
    pub actions: Vec<PlanAction>,
    /// The dense trajectory (absent when no level-3 result exists).
    pub trajectory: Option<Trajectory>,
    /// Metrics.
    pub metrics: Metrics,
    /// Why it failed, when it did (the last candidate's failure).
    pub failure: Option<Failure>,
    /// The verifier's report of the returned trajectory.
    #[serde(skip)]
    pub report: Option<VerifyReport>,
}

/// The start configuration (the scenario's `[start]`, by default the robot's rest posture with
/// the base at the origin).
pub fn start_configuration(task: &Task) -> Vec<f64> {
    task.start.clone()
}

/// Plans `task`. `oracle` is used in [`Mode::Rlgp`] for heuristic costs and waypoints.
pub fn plan(task: &Task, oracle: Option<&dyn ReachOracle>, options: &PlanOptions) -> Plan {
    let t0 = Instant::now();
    let model = task.workspace.model();
    let q0 = start_configuration(task);
    let mut state = FkState::new(model);
    state.update(model, &q0);
    let ee0 = state.ee_position(model);
    let mut out = Plan {
        success: false,
        mode: options.mode,
        scenario: task.name.clone(),
        seed: task.seed,
        actions: Vec::new(),
        trajectory: None,
        metrics: Metrics::default(),
        failure: None,
        report: None,
    };
    let oracle = if options.mode == Mode::Rlgp {
        oracle
    } else {
        None
    };
    let mut search = match Search::new(task, options.mode, oracle, ee0, options.max_expansions) {
        Ok(s) => s,
        Err(e) => {
            out.failure = Some(Failure {
                level: "symbolic".to_string(),
                action_index: None,
                reason: e.to_string(),
            });
            return finish(out, t0, None);
        }
    };
    let mut tried = 0;
    // The best verified plan so far: (path cost, actions, trajectory, report).
    let mut best: Option<(f64, Vec<PlanAction>, Trajectory, VerifyReport)> = None;
    let mut geo = GeometricStats::default();
    let mut search_s = 0.0;
    // rlgp, set once the first verified plan drives a graph detour: the next candidate is
    // realised as the baseline would (straight lines, restarts, no graph), and the cheaper of
    // the two in path cost is the plan. The detour was solved for the first order's stances;
    // in walled worlds the next order often needs none (ARCHITECTURE.md, "After a detour, the
    // next order").
    let mut after_detour = false;
    // Built on first use (rlgp only).
    let map = std::cell::OnceCell::new();
    let map = || map.get_or_init(|| drive::task_map(task));
    while tried < options.max_candidates {
        let t_search = Instant::now();
        // rlgp: near-ties in graph cost go by how far their first stances drive the base;
        // the baseline keeps the paper's plain distance order.
        let next = if options.mode == Mode::Rlgp {
            search.next_candidate_ranked(&mut |c| stance_travel(task, c, &q0, options, map()))
        } else {
            search.next_candidate()
        };
        search_s += t_search.elapsed().as_secs_f64();
        let candidate = match next {
            Ok(Some(c)) => c,
            Ok(None) => {
                if out.failure.is_none() {
                    let mut reason = "no action sequence reaches the goal".to_string();
                    if !search.pruned_reasons.is_empty() {
                        reason.push_str(&format!(
                            "; unreachable steps were pruned, e.g. {}",
                            search.pruned_reasons.join("; ")
                        ));
                    }
                    out.failure = Some(Failure {
                        level: "symbolic".to_string(),
                        action_index: None,
                        reason,
                    });
                }
                break;
            }
            Err(e) => {
                out.failure = Some(Failure {
                    level: "symbolic".to_string(),
                    action_index: None,
                    reason: e.to_string(),
                });
                break;
            }
        };
        tried += 1;
        let actions: Vec<PlanAction> = candidate
            .actions
            .iter()
            .map(|a| PlanAction {
                name: a.name.clone(),
                args: a.args.clone(),
            })
            .collect();
        tracing::debug!(
            candidate = tried,
            cost = candidate.cost,
            "realising {}",
            actions
                .iter()
                .map(|a| format!("({} {})", a.name, a.args.join(" ")))
                .collect::<Vec<_>>()
                .join(" ")
        );
        let realise_with = if after_detour { None } else { oracle };
        match geometric(task, &candidate, &q0, realise_with, options, &mut geo) {
            Ok((traj, report, detour)) => {
                let cost = optim::path_cost(model, &traj, &options.optim);
                let better = best.as_ref().is_none_or(|(c, ..)| cost < *c);
                tracing::info!(candidate = tried, cost, better, "candidate verified");
                if better {
                    best = Some((cost, actions, traj, report));
                }
                let within = options.anytime.is_some_and(|budget| t0.elapsed() < budget);
                if within {
                    continue;
                }
                if detour && !after_detour && options.anytime.is_none() {
                    after_detour = true;
                    tracing::info!(
                        candidate = tried,
                        "the plan drives a graph detour; trying the next action order with \
                         straight lines"
                    );
                    continue;
                }
                break;
            }
            Err(boxed) => {
                let (failure, traj, report) = *boxed;
                tracing::info!(
                    candidate = tried,
                    "candidate rejected: {} ({})",
                    failure.reason,
                    failure.level
                );
                if best.is_none() {
                    out.actions = actions;
                    out.failure = Some(failure);
                    out.trajectory = traj;
                    out.report = report;
                }
                if after_detour {
                    break;
                }
                if options
                    .anytime
                    .is_some_and(|budget| best.is_some() && t0.elapsed() >= budget)
                {
                    break;
                }
            }
        }
    }
    if let Some((cost, actions, traj, report)) = best {
        out.success = true;
        out.failure = None;
        out.actions = actions;
        out.trajectory = Some(traj);
        out.report = Some(report);
        out.metrics.cost = cost;
    }
    out.metrics.candidates_tried = tried;
    out.metrics.search_s = search_s;
    out.metrics.keyframes_s = geo.keyframes_s;
    out.metrics.path_s = geo.path_s;
    out.metrics.verify_s = geo.verify_s;
    out.metrics.waypoint_queries = geo.waypoint_queries;
    out.metrics.restarts = geo.restarts;
    out.metrics.straight_phases = geo.straight_phases;
    out.metrics.path_optimisations = geo.path_optimisations;
    out.metrics.expanded = search.stats.expanded;
    finish(out, t0, Some(search.stats))
}

fn finish(mut out: Plan, t0: Instant, stats: Option<crate::search::SearchStats>) -> Plan {
    out.metrics.planning_time_s = t0.elapsed().as_secs_f64();
    out.metrics.steps = out.actions.len();
    out.metrics.path_length_m = out
        .trajectory
        .as_ref()
        .map_or(0.0, Trajectory::base_path_length);
    if let Some(s) = stats {
        out.metrics.heuristic_queries = s.heuristic_queries;
        out.metrics.library_hits = s.library_hits;
    }
    out
}

type GeometricFailure = Box<(Failure, Option<Trajectory>, Option<VerifyReport>)>;

/// Levels 2 and 3 for one candidate, then verification and the goal check. When the keyframes
/// or the path fail at action `f`, or the verifier rejects phase `f`, the candidate is retried up to
/// [`PlanOptions::keyframe_restarts`] times with a fresh stance for keyframe `f`: its IK guess
/// starts from a random heading round the target instead of from the previous keyframe (a
/// local optimiser that starts beside the wrong table edge stays there). With the solution,
/// whether it drives a graph detour ([`shorter_stance`] found no fresh stance cheaper).
fn geometric(
    task: &Task,
    c: &Candidate,
    q0: &[f64],
    oracle: Option<&dyn ReachOracle>,
    options: &PlanOptions,
    stats: &mut GeometricStats,
) -> Result<(Trajectory, VerifyReport, bool), GeometricFailure> {
    let mut restart = None;
    let mut attempt = 0;
    loop {
        let first_trial = Some(attempt as u64 + 1);
        let failure =
            match geometric_once(task, c, q0, oracle, options, stats, restart, first_trial) {
                Ok(done) => return Ok(shorter_stance(task, c, q0, options, stats, done, attempt)),
                Err(f) => f,
            };
        let level = failure.0.level.as_str();
        let retry =
            matches!(level, "keyframes" | "path" | "verify") && attempt < options.keyframe_restarts;
        if !retry {
            return Err(failure);
        }
        attempt += 1;
        stats.restarts += 1;
        let at = failure.0.action_index.unwrap_or(0);
        tracing::info!(
            attempt,
            keyframe = at,
            "{} failed ({}); retrying with a fresh stance for keyframe {at}",
            level,
            failure.0.reason
        );
        restart = Some(Restart {
            keyframe: at,
            attempt: attempt as u64,
            headings: 1,
        });
    }
}

/// A verified solution whose phase `p` needed the graph's detour (its straight line ran into
/// an obstacle) may have a shorter alternative: standing elsewhere at keyframe `p`, e.g. on the
/// near side of the table instead of driving round it to where the first guess stood. Tries
/// fresh stances with straight lines only, for keyframe `p` and then for whichever keyframe
/// the last trial failed at, up to the restarts left after `attempts`, and keeps the cheaper
/// of the first verified one and `done`, with whether that is `done` (a detour is driven). The
/// first trial was made before the detour
/// ([`geometric_once`]) when `done.stance_tried` says so; these continue from where it failed.
/// (Sorting, 100 seeds: without trials rlgp's base paths were 12 % longer than the
/// straight-line baseline's on the seeds both solved; with them, 0.4 %. The fresh stance was
/// the cheaper in 31 of the 33 comparisons that verified one.)
fn shorter_stance(
    task: &Task,
    c: &Candidate,
    q0: &[f64],
    options: &PlanOptions,
    stats: &mut GeometricStats,
    done: Solved,
    attempts: usize,
) -> (Trajectory, VerifyReport, bool) {
    let Some(&p) = done.detours.first() else {
        return (done.trajectory, done.report, false);
    };
    let model = task.workspace.model();
    // As in `geometric`, a failed trial moves the next one to the keyframe that failed; the
    // trial made before the detour counts as the first.
    let (mut keyframe, first) = match done.stance_tried {
        Some(k) => (k, attempts + 2),
        None => (p, attempts + 1),
    };
    for n in first..=STANCE_TRIALS * options.keyframe_restarts {
        let alt = match fresh_stance(task, c, q0, options, stats, keyframe, n as u64) {
            Ok(alt) => alt,
            Err(f) => {
                tracing::info!(
                    keyframe,
                    "a fresh stance failed: {} ({})",
                    f.0.reason,
                    f.0.level
                );
                keyframe = f.0.action_index.unwrap_or(keyframe);
                continue;
            }
        };
        let cost = optim::path_cost(model, &done.trajectory, &options.optim);
        let alt_cost = optim::path_cost(model, &alt.trajectory, &options.optim);
        tracing::info!(
            phase = p,
            won = alt_cost < cost,
            detour = cost,
            fresh_stance = alt_cost,
            "compared the graph's detour with a fresh stance"
        );
        if alt_cost < cost {
            return (alt.trajectory, alt.report, false);
        }
        break;
    }
    (done.trajectory, done.report, true)
}

/// One fresh-stance trial, before a graph detour ([`geometric_once`]) or against one
/// ([`shorter_stance`]): the candidate again with straight lines only, keyframe `keyframe`'s IK
/// guess from up to [`STANCE_HEADINGS`] random headings.
fn fresh_stance(
    task: &Task,
    c: &Candidate,
    q0: &[f64],
    options: &PlanOptions,
    stats: &mut GeometricStats,
    keyframe: usize,
    attempt: u64,
) -> Result<Solved, GeometricFailure> {
    stats.restarts += 1;
    let fresh = Restart {
        keyframe,
        attempt,
        headings: STANCE_HEADINGS,
    };
    geometric_once(task, c, q0, None, options, stats, Some(fresh), None)
}

/// A verified attempt of [`geometric_once`].
struct Solved {
    trajectory: Trajectory,
    report: VerifyReport,
    /// Phases solved from the graph's waypoints because their straight lines failed.
    detours: Vec<usize>,
    /// When a fresh stance was tried before the detours and failed: the keyframe it failed at.
    stance_tried: Option<usize>,
}

/// A fresh stance for one keyframe ([`geometric_once`]).
#[derive(Debug, Clone, Copy)]
struct Restart {
    /// The keyframe whose IK guess starts from a random heading instead of the previous guess.
    keyframe: usize,
    /// Attempt number (seeds the heading).
    attempt: u64,
    /// Headings to try, in turn, until IK finds a stance (1 for a plain restart).
    headings: u64,
}

/// [`shorter_stance`] may try this many times [`PlanOptions::keyframe_restarts`] fresh stances
/// (drawer_two, 100 seeds: with one times, the trials ran out on 11 seeds whose detour was 5-6 m
/// longer than the baseline's plan).
const STANCE_TRIALS: usize = 2;

/// Headings [`shorter_stance`] tries for IK at the keyframe it moves: at a block deep on a
/// table, IK from a random heading often ends with the base in the table.
const STANCE_HEADINGS: u64 = 8;

/// One attempt of [`geometric`]; a [`Restart`] of keyframe `k` seeds its IK guess from a
/// random heading (seeded by its attempt) instead of from the previous keyframe. With an
/// oracle and `first_trial`, a phase whose straight line fails first gets one
/// [`fresh_stance`] (that attempt number) for its keyframe, and the graph's detour only when
/// the trial fails.
#[allow(clippy::too_many_arguments)]
fn geometric_once(
    task: &Task,
    c: &Candidate,
    q0: &[f64],
    oracle: Option<&dyn ReachOracle>,
    options: &PlanOptions,
    stats: &mut GeometricStats,
    restart: Option<Restart>,
    first_trial: Option<u64>,
) -> Result<Solved, GeometricFailure> {
    let t_keyframes = Instant::now();
    let model = task.workspace.model();
    let world = task.workspace.world();
    let fail = |level: &str, idx: Option<usize>, reason: String| -> GeometricFailure {
        Box::new((
            Failure {
                level: level.to_string(),
                action_index: idx,
                reason,
            },
            None,
            None,
        ))
    };
    let mut state0 = FkState::new(model);
    state0.update(model, q0);
    let ee0 = state0.ee_position(model);
    let drawer = drawer::scene_drawer(&task.scene);
    let knob_name = drawer.map(|d| d.knob.name.clone());
    let alignment = |a: &GroundAction| grasp_alignment(task, drawer, a);
    // Initial guesses: IK (with the grasp axis) seeded by the previous guess, so consecutive
    // keyframes stand on the same side of a table unless the target demands otherwise. (Seeding
    // from the graph's configuration at the target was tried: the graph's endpoint solutions
    // may stand anywhere round the target and then pull the keyframes apart.)
    let mut guesses: Vec<Vec<f64>> = Vec::with_capacity(c.targets.len());
    let mut prev = q0.to_vec();
    let mut solver = IkSolver::new(model, world);
    for (k, t) in c.targets.iter().enumerate() {
        let fresh = restart.filter(|r| r.keyframe == k);
        let opts = IkOptions {
            seed_configuration: fresh.is_none().then(|| prev.clone()),
            alignment: alignment(&c.actions[k]),
            // The keyframe optimiser keeps this margin: start it from guesses that do.
            min_clearance: options.optim.margin,
            ..IkOptions::default()
        };
        let tries = fresh.map_or(1, |r| r.headings.max(1));
        let mut found = None;
        let mut last_error = None;
        for i in 0..tries {
            // The first heading is a plain restart's; the others are new.
            let n = restart.map_or(0, |r| {
                if i == 0 {
                    r.attempt
                } else {
                    (r.attempt << 8) | i
                }
            });
            let ik_seed = (k as u64) ^ n.wrapping_mul(0x9e37_79b9);
            match solver.solve(t, &opts, ik_seed) {
                Ok(s) => {
                    found = Some(s.q);
                    break;
                }
                Err(e) => last_error = Some(e),
            }
        }
        match (found, last_error) {
            (Some(q), _) => {
                prev = q.clone();
                guesses.push(q);
            }
            (None, e) => {
                let e = e.map_or_else(|| "no IK attempt".to_string(), |e| e.to_string());
                return Err(fail(
                    "keyframes",
                    Some(k),
                    format!(
                        "{} at ({:.3}, {:.3}, {:.3}): {e}",
                        c.actions[k], t.x, t.y, t.z
                    ),
                ));
            }
        }
    }
    // Keyframes, with the carried object approximated as held at the end effector.
    let start_walk = Walk {
        objects: task
            .scene
            .objects
            .iter()
            .map(|o| (o.name.clone(), o.world_from_object))
            .collect(),
        carried: None,
        opening: drawer.map_or(0.0, |d| d.clamp_opening(d.opening)),
        in_drawer: Vec::new(),
    };
    let mut specs = Vec::with_capacity(c.targets.len());
    {
        let mut walk = start_walk.clone();
        for (k, a) in c.actions.iter().enumerate() {
            // At the keyframe itself only what the hand closes round is exempt: what the
            // previous action let go of is behind it by then.
            let skip = exempt_at_keyframe(c, k, knob_name.as_deref());
            let geometry = if is_rail(&a.name) {
                // At the keyframe the drawer has moved, with what lies in it, and the hand
                // holds its knob.
                let mut after = walk.clone();
                if let Some(d) = drawer {
                    after.move_drawer(d, rail_end(Some(d), &a.name));
                }
                after.geometry(task, drawer, &skip, false)
            } else {
                walk.geometry(task, drawer, &skip, false)
            };
            specs.push(KeyframeSpec {
                target: c.targets[k],
                tolerance: options.target_tolerance,
                approach: alignment(a),
                geometry,
                initial: guesses[k].clone(),
            });
            walk.step(
                task,
                drawer,
                a,
                &Isometry3::from_parts(
                    Translation3::from(c.targets[k].coords),
                    nalgebra::UnitQuaternion::identity(),
                ),
            );
        }
    }
    let kf = optim::optimise_keyframes(
        &KeyframeProblem {
            model,
            world,
            start: q0.to_vec(),
            keyframes: specs,
            carries: carries(&c.actions),
        },
        &options.optim,
    )
    .map_err(|e| {
        let idx = match &e {
            optim::OptimFailure::Keyframe { keyframe, .. } => Some(*keyframe),
            _ => None,
        };
        let what = idx.map_or_else(String::new, |k| format!("{}: ", c.actions[k]));
        fail("keyframes", idx, format!("{what}{e}"))
    });
    stats.keyframes_s += t_keyframes.elapsed().as_secs_f64();
    let mut keyframes = kf?.configurations;
    let mut t_path = Instant::now();
    // Phase geometry with the true grasps (from the solved keyframes); guided motions (the
    // drawer along its rail) are solved here by IK along the rail and kept as they are.
    let mut state = FkState::new(model);
    let mut phases: Vec<PathPhase> = Vec::with_capacity(c.actions.len());
    let mut geometries: Vec<PhaseGeometry> = Vec::with_capacity(c.actions.len() + 1);
    let mut walk = start_walk;
    for (k, a) in c.actions.iter().enumerate() {
        let skip = exempt(c, k, knob_name.as_deref());
        let from_q = if k == 0 {
            q0.to_vec()
        } else {
            keyframes[k - 1].clone()
        };
        let phase = match (is_rail(&a.name), drawer) {
            (true, Some(d)) => {
                state.update(model, &from_q);
                let hand = state.ee_pose(model);
                let mut geometry = walk.geometry(task, Some(d), &skip, true);
                geometry.attached = Some(Attachment {
                    object: d.name.clone(),
                    shape: drawer::outer_shape(d),
                    ee_from_object: hand.inverse() * d.world_from_drawer(walk.opening),
                });
                let to = rail_end(Some(d), &a.name);
                let points = rail_motion(task, d, &from_q, (walk.opening, to), &geometry.placed)
                    .map_err(|e| fail("path", Some(k), format!("{a}: {e}")))?;
                if let Some(last) = points.last() {
                    keyframes[k] = last.clone();
                }
                PathPhase {
                    geometry,
                    waypoints: points,
                    fixed: true,
                }
            }
            _ => {
                let geometry = walk.geometry(task, drawer, &skip, false);
                PathPhase {
                    geometry,
                    waypoints: Vec::new(),
                    fixed: false,
                }
            }
        };
        geometries.push(phase.geometry.clone());
        phases.push(phase);
        state.update(model, &keyframes[k]);
        let ee = state.ee_pose(model);
        walk.step(task, drawer, a, &ee);
    }
    let objects = walk.objects.clone();
    // The verifier checks one geometry per trajectory phase; the optimiser's phases end at the
    // keyframes, so the last geometry (after the last action) is not needed.
    let mut problem = PathProblem {
        model,
        world,
        start: q0.to_vec(),
        keyframes,
        phases,
    };
    stats.path_optimisations += 1;
    // Every free phase starts from the straight line between its keyframes (the shortest there
    // is). In rlgp mode the phases the optimiser cannot make collision-free from there are
    // solved again, alone, from the graph's path between their two keyframes (anchored,
    // shortcut).
    let all: Vec<usize> = (0..problem.phases.len()).collect();
    let mut solved = optim::optimise_phases(&problem, &options.optim, &all);
    let mut detours = Vec::new();
    let mut stance_tried = None;
    let stuck = solved.as_ref().ok().and_then(|results| {
        (0..results.len()).find(|&p| results[p].is_err() && !problem.phases[p].fixed)
    });
    if let (Some(p), Some(n), Some(_)) = (stuck, first_trial, oracle) {
        stats.path_s += t_path.elapsed().as_secs_f64();
        match fresh_stance(task, c, q0, options, stats, p, n) {
            Ok(done) => {
                tracing::info!(
                    phase = p,
                    "a fresh stance for keyframe {p} made the graph's detour unneeded"
                );
                return Ok(done);
            }
            Err(f) => {
                tracing::info!(
                    keyframe = p,
                    "a fresh stance failed: {} ({}); taking the graph's detour",
                    f.0.reason,
                    f.0.level
                );
                stance_tried = Some(f.0.action_index.unwrap_or(p));
            }
        }
        t_path = Instant::now();
    }
    if let (Ok(results), Some(_)) = (&mut solved, oracle) {
        for (p, r) in results.iter().enumerate() {
            if r.is_ok() || problem.phases[p].fixed {
                continue;
            }
            let from_q = if p == 0 {
                q0.to_vec()
            } else {
                problem.keyframes[p - 1].clone()
            };
            let from_ee = if p == 0 { ee0 } else { c.targets[p - 1] };
            let waypoints = graph_waypoints(
                task,
                oracle,
                &problem.phases[p].geometry,
                (&from_q, &problem.keyframes[p]),
                (&from_ee, &c.targets[p]),
                &options.verify,
                stats,
            );
            if !waypoints.is_empty() {
                problem.phases[p].waypoints = waypoints;
                detours.push(p);
            }
        }
        if !detours.is_empty() {
            tracing::info!(
                ?detours,
                "phases failed from straight lines; retrying from the graph"
            );
            match optim::optimise_phases(&problem, &options.optim, &detours) {
                Ok(again) => {
                    for (p, r) in detours.iter().zip(again) {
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
    let traj = solved.map_err(|e| {
        let idx = match &e {
            optim::OptimFailure::Phase { phase, .. } => Some(*phase),
            _ => None,
        };
        let what = idx.map_or_else(String::new, |k| format!("moving to {}: ", c.actions[k]));
        fail("path", idx, format!("{what}{e}"))
    });
    stats.path_s += t_path.elapsed().as_secs_f64();
    let traj = traj?;
    let t_verify = Instant::now();
    let report = verify::verify(model, world, &traj, &geometries, &options.verify);
    stats.verify_s += t_verify.elapsed().as_secs_f64();
    if !report.ok {
        let first = report
            .issues
            .first()
            .map_or_else(|| "verification failed".to_string(), ToString::to_string);
        let idx = report.issues.first().map(|i| i.phase);
        return Err(Box::new((
            Failure {
                level: "verify".to_string(),
                action_index: idx,
                reason: first,
            },
            Some(traj),
            Some(report),
        )));
    }
    if let Err(reason) = goal_holds(task, &objects, drawer.map(|d| (d, walk.opening))) {
        return Err(Box::new((
            Failure {
                level: "goal".to_string(),
                action_index: None,
                reason,
            },
            Some(traj),
            Some(report),
        )));
    }
    Ok(Solved {
        trajectory: traj,
        report,
        detours,
        stance_tried,
    })
}

/// Levels 2 and 3, the verifier and the goal check for one given candidate (an action sequence
/// with its targets, e.g. from [`Search::next_candidate`]), as [`plan`] runs them, restarts
/// included. For tools and tests that compare action orders.
///
/// # Errors
/// The [`Failure`] of the last attempt.
pub fn realise(
    task: &Task,
    candidate: &Candidate,
    oracle: Option<&dyn ReachOracle>,
    options: &PlanOptions,
) -> Result<Trajectory, Failure> {
    let q0 = start_configuration(task);
    let oracle = if options.mode == Mode::Rlgp {
        oracle
    } else {
        None
    };
    let mut stats = GeometricStats::default();
    geometric(task, candidate, &q0, oracle, options, &mut stats)
        .map(|(traj, ..)| traj)
        .map_err(|b| b.0)
}

/// Counters and timings of the geometric levels (plan.json `metrics`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct GeometricStats {
    restarts: usize,
    waypoint_queries: usize,
    path_optimisations: usize,
    straight_phases: usize,
    keyframes_s: f64,
    path_s: f64,
    verify_s: f64,
}

/// The graph's path for one phase, from `q.0` to `q.1` (end-effector targets `ee`), anchored at
/// the two solved keyframes and shortcut greedily, so the path leaves each point for the
/// farthest later one it can reach in a straight line (`checker`'s resolution). Empty when the
/// graph has no path.
fn graph_waypoints(
    task: &Task,
    oracle: Option<&dyn ReachOracle>,
    geometry: &PhaseGeometry,
    q: (&[f64], &[f64]),
    ee: (&Point3<f64>, &Point3<f64>),
    verify: &VerifyOptions,
    stats: &mut GeometricStats,
) -> Vec<Vec<f64>> {
    let model = task.workspace.model();
    let mut checker = SegmentChecker::new(model, task.workspace.world(), geometry, verify);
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

/// `(pick, place)` keyframe pairs of the objects the hand carries from a pick to a place or a
/// drop ([`KeyframeProblem::carries`]).
fn carries(actions: &[GroundAction]) -> Vec<(usize, usize)> {
    let mut picked: Option<(usize, &str)> = None;
    let mut out = Vec::new();
    for (k, a) in actions.iter().enumerate() {
        let object = a.args.first().map(String::as_str);
        match a.name.as_str() {
            "pick" => picked = object.map(|o| (k, o)),
            "place" | "drop" => {
                if let (Some((j, held)), Some(o)) = (picked.take(), object)
                    && held == o
                {
                    out.push((j, k));
                }
            }
            _ => {}
        }
    }
    out
}

/// Things exempt from collisions in the phase that ends at action `k`: the object action `k`
/// picks and the knob that action `k` takes or moves (the hand closes round them), and the
/// object action `k - 1` placed or dropped and the knob it let go of (the hand opens round them).
fn exempt(c: &Candidate, k: usize, knob: Option<&str>) -> Vec<String> {
    let mut out = exempt_at_keyframe(c, k, knob);
    if k > 0
        && let Some(a) = c.actions.get(k - 1)
    {
        if matches!(a.name.as_str(), "place" | "drop")
            && let Some(o) = a.args.first()
        {
            out.push(o.clone());
        }
        if is_knob_action(&a.name)
            && let Some(n) = knob
            && !out.iter().any(|x| x == n)
        {
            out.push(n.to_string());
        }
    }
    out
}

/// What action `k`'s hand closes round at its keyframe: the object it picks, the knob it takes
/// or moves.
fn exempt_at_keyframe(c: &Candidate, k: usize, knob: Option<&str>) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(a) = c.actions.get(k) {
        if a.name == "pick"
            && let Some(o) = a.args.first()
        {
            out.push(o.clone());
        }
        if is_knob_action(&a.name)
            && let Some(n) = knob
        {
            out.push(n.to_string());
        }
    }
    out
}

/// Actions whose target is the drawer's knob.
fn is_knob_action(name: &str) -> bool {
    matches!(name, "take_knob" | "open_drawer" | "close_drawer")
}

/// Actions that move the drawer along its rail.
fn is_rail(name: &str) -> bool {
    matches!(name, "open_drawer" | "close_drawer")
}

/// The drawer's opening after a rail action.
fn rail_end(drawer: Option<&robots::scene::Drawer>, action: &str) -> f64 {
    match (drawer, action) {
        (Some(d), "open_drawer") => d.travel,
        _ => 0.0,
    }
}

/// Where things are while the geometric levels walk through a candidate.
#[derive(Debug, Clone)]
struct Walk {
    /// Every object's pose.
    objects: Vec<(String, Isometry3<f64>)>,
    /// The object in the hand.
    carried: Option<Attachment>,
    /// The drawer's opening.
    opening: f64,
    /// Objects lying in the drawer.
    in_drawer: Vec<String>,
}

impl Walk {
    /// The drawer moved to `to`, with whatever lies in it.
    fn move_drawer(&mut self, d: &robots::scene::Drawer, to: f64) {
        let moved = drawer::shift(d, self.opening, to);
        for (n, pose) in &mut self.objects {
            if self.in_drawer.contains(n) {
                pose.translation.vector += moved;
            }
        }
        self.opening = to;
    }

    /// What the robot must avoid in the next phase: the objects (not the carried one, not
    /// those in `skip`) and the drawer at its opening. During a `rail` phase the drawer is in
    /// the hand (the caller attaches it) and the objects inside it ride along, so neither is
    /// placed.
    fn geometry(
        &self,
        task: &Task,
        drawer: Option<&robots::scene::Drawer>,
        skip: &[String],
        rail: bool,
    ) -> PhaseGeometry {
        let carried = self.carried.as_ref().map(|a| a.object.as_str());
        let mut placed: Vec<PlacedBody> = self
            .objects
            .iter()
            .filter(|(n, _)| Some(n.as_str()) != carried)
            .filter(|(n, _)| !skip.contains(n))
            .filter(|(n, _)| !(rail && self.in_drawer.contains(n)))
            .filter_map(|(n, pose)| {
                task.scene
                    .objects
                    .iter()
                    .find(|o| &o.name == n)
                    .map(|o| PlacedBody {
                        name: n.clone(),
                        shape: o.shape(),
                        world_from_body: *pose,
                    })
            })
            .collect();
        if let Some(d) = drawer
            && !rail
        {
            let with_knob = !skip.contains(&d.knob.name);
            placed.extend(drawer::parts(d, self.opening, with_knob));
        }
        PhaseGeometry {
            placed,
            attached: if rail { None } else { self.carried.clone() },
        }
    }

    /// Applies action `a`, done with the hand at `hand`.
    fn step(
        &mut self,
        task: &Task,
        drawer: Option<&robots::scene::Drawer>,
        a: &GroundAction,
        hand: &Isometry3<f64>,
    ) {
        let object = a.args.first().cloned().unwrap_or_default();
        match a.name.as_str() {
            "pick" => {
                let pose = self
                    .objects
                    .iter()
                    .find(|(n, _)| *n == object)
                    .map(|(_, p)| *p);
                self.carried = pose
                    .zip(task.scene.objects.iter().find(|o| o.name == object))
                    .map(|(pose, o)| Attachment {
                        object: object.clone(),
                        shape: o.shape(),
                        ee_from_object: hand.inverse() * pose,
                    });
            }
            "place" => {
                if let Some(att) = self.carried.take() {
                    // Released a little over its slot, the object settles level on the
                    // support, keeping its yaw.
                    let released = hand * att.ee_from_object;
                    let (_, _, yaw) = released.rotation.euler_angles();
                    let half_z = task
                        .scene
                        .objects
                        .iter()
                        .find(|o| o.name == object)
                        .map_or(0.0, |o| 0.5 * o.size.z);
                    let z = a
                        .args
                        .get(1)
                        .and_then(|s| task.scene.support_top(s))
                        .map_or(released.translation.vector.z, |top| {
                            top + half_z + crate::task::REST_GAP
                        });
                    let v = released.translation.vector;
                    let placed = Isometry3::from_parts(
                        Translation3::new(v.x, v.y, z),
                        nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
                    );
                    for (n, pose) in &mut self.objects {
                        if *n == object {
                            *pose = placed;
                        }
                    }
                }
            }
            "drop" => {
                if let (Some(att), Some(d)) = (self.carried.take(), drawer) {
                    let released = hand * att.ee_from_object;
                    let half_z = task
                        .scene
                        .objects
                        .iter()
                        .find(|o| o.name == object)
                        .map_or(0.0, |o| 0.5 * o.size.z);
                    let at = Point3::from(released.translation.vector);
                    let rest = drawer::rest_point(d, self.opening, &at, half_z);
                    // It falls onto the drawer's bottom and settles upright.
                    let (_, _, yaw) = released.rotation.euler_angles();
                    for (n, pose) in &mut self.objects {
                        if *n == object {
                            *pose = Isometry3::from_parts(
                                Translation3::from(rest.coords),
                                nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
                            );
                        }
                    }
                    self.in_drawer.push(object);
                }
            }
            "open_drawer" | "close_drawer" => {
                if let Some(d) = drawer {
                    self.move_drawer(d, rail_end(Some(d), &a.name));
                }
            }
            _ => {}
        }
    }
}

/// The drawer pulled or pushed along its rail from `opening.0` to `opening.1`, starting with
/// the hand on the knob at `from`: every centimetre along the rail, the hand's whole pose (its
/// grasp on the knob, moved along the rail) is held by damped least squares on the position
/// and rotation Jacobians, each step started from the previous solution, so the arm moves
/// smoothly and the knob is never turned. The robot is kept clear of the static world and
/// `placed`.
///
/// # Errors
/// Where along the rail the pose could not be held, or where the robot would collide or jump.
fn rail_motion(
    task: &Task,
    d: &robots::scene::Drawer,
    from: &[f64],
    opening: (f64, f64),
    placed: &[PlacedBody],
) -> Result<Vec<Vec<f64>>, String> {
    let model = task.workspace.model();
    let world = crate::trajectory::world_with(task.workspace.world(), placed)?;
    let mut state = FkState::new(model);
    state.update(model, from);
    let hand0 = state.ee_pose(model);
    let length = (opening.1 - opening.0).abs();
    let n = (length / RAIL_STEP).ceil().max(1.0) as usize;
    let mut points = vec![from.to_vec()];
    let mut diff = vec![0.0; model.dof()];
    for i in 1..=n {
        let s = opening.0 + (opening.1 - opening.0) * i as f64 / n as f64;
        let along = 100.0 * (s - opening.0).abs();
        let target = Isometry3::from_parts(
            Translation3::from(hand0.translation.vector + drawer::shift(d, opening.0, s)),
            hand0.rotation,
        );
        let prev = points[points.len() - 1].clone();
        let mut q = prev.clone();
        hold_pose(model, &mut state, &mut q, &target)
            .map_err(|e| format!("{along:.0} cm along the rail: {e}"))?;
        model.difference(&prev, &q, &mut diff);
        let jump = diff.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        if jump > RAIL_MAX_JUMP {
            return Err(format!(
                "the arm would jump by {jump:.2} rad {along:.0} cm along the rail"
            ));
        }
        state.update(model, &q);
        if let Some(c) = robots::collision::first_collision(model, &mut state, &world) {
            return Err(format!("{along:.0} cm along the rail: {c}"));
        }
        points.push(q);
    }
    Ok(points)
}

/// Moves `q` so that the end effector takes the pose `target` (position within 0.2 mm, rotation
/// within 0.06 degrees): damped least squares on the stacked position and rotation Jacobians,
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
    for _ in 0..RAIL_ITERATIONS {
        state.update(model, q);
        let pose = state.ee_pose(model);
        let ep = target.translation.vector - pose.translation.vector;
        let er = (target.rotation * pose.rotation.inverse()).scaled_axis();
        last = (ep.norm(), er.norm());
        if last.0 <= 2e-4 && last.1 <= 1e-3 {
            return Ok(());
        }
        state.ee_jacobian(model, &mut jp);
        state.ee_rotation_jacobian(model, &mut jr);
        let mut j = nalgebra::DMatrix::<f64>::zeros(6, n);
        j.view_mut((0, 0), (3, n)).copy_from(&jp);
        j.view_mut((3, 0), (3, n)).copy_from(&jr);
        let e = nalgebra::DVector::from_iterator(6, ep.iter().chain(er.iter()).copied());
        let jjt = &j * j.transpose() + nalgebra::DMatrix::<f64>::identity(6, 6) * 1e-6;
        let Some(y) = jjt.lu().solve(&e) else {
            return Err("singular arm".to_string());
        };
        let dq = j.transpose() * y;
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

/// Largest angle between the grasp axis and the drawer's rail when taking the knob, radians
/// (the hand pulls along the rail).
const KNOB_TOLERANCE: f64 = 0.1;
/// Damped least-squares iterations per rail step.
const RAIL_ITERATIONS: usize = 50;

/// Spacing of the solutions along a drawer's rail, metres.
const RAIL_STEP: f64 = 0.01;
/// Largest joint change between consecutive rail solutions, radians or metres.
const RAIL_MAX_JUMP: f64 = 0.3;

/// Checks the goal's drawer facts against where things ended: `(in-drawer o)` (the object's
/// centre inside the drawer at its final opening) and `(drawer-open)` / `(not (drawer-open))`.
fn drawer_goal_holds(
    goal: &crate::pddl::Goal,
    objects: &[(String, Isometry3<f64>)],
    drawer: Option<(&robots::scene::Drawer, f64)>,
) -> Result<(), String> {
    let mentions = goal
        .positive
        .iter()
        .chain(&goal.negative)
        .any(|f| matches!(f.predicate.as_str(), "in-drawer" | "drawer-open"));
    if !mentions {
        return Ok(());
    }
    let Some((d, opening)) = drawer else {
        return Err("the goal names the drawer, but the scene has none".to_string());
    };
    for f in goal.positive.iter().filter(|f| f.predicate == "in-drawer") {
        let Some(o) = f.args.first() else { continue };
        let Some((_, pose)) = objects.iter().find(|(n, _)| n == o) else {
            return Err(format!("goal {f}: no object '{o}'"));
        };
        let c = Point3::from(pose.translation.vector);
        if !drawer::inside(d, opening, &c, 1e-6) {
            return Err(format!(
                "goal {f} does not hold: '{o}' ends at ({:.3}, {:.3}, {:.3}), outside drawer '{}'",
                c.x, c.y, c.z, d.name
            ));
        }
    }
    let open = opening > 1e-9;
    if goal.positive.iter().any(|f| f.predicate == "drawer-open") && !open {
        return Err(format!(
            "goal (drawer-open) does not hold: '{}' ends closed",
            d.name
        ));
    }
    if goal.negative.iter().any(|f| f.predicate == "drawer-open") && open {
        return Err(format!(
            "goal (not (drawer-open)) does not hold: '{}' ends {opening:.3} m open",
            d.name
        ));
    }
    Ok(())
}

/// Checks the goal's `(on o s)` facts against where the objects ended: the object's centre
/// over the support's footprint and its bottom within 2 cm of the support's top.
fn goal_holds(
    task: &Task,
    objects: &[(String, Isometry3<f64>)],
    drawer: Option<(&robots::scene::Drawer, f64)>,
) -> Result<(), String> {
    // Any one of the task's alternative goals will do; the first one's reason is reported.
    let mut first = None;
    for goal in &task.goals {
        match one_goal_holds(task, goal, objects, drawer) {
            Ok(()) => return Ok(()),
            Err(e) => {
                first.get_or_insert(e);
            }
        }
    }
    first.map_or(Ok(()), Err)
}

/// [`goal_holds`] for one goal.
fn one_goal_holds(
    task: &Task,
    goal: &crate::pddl::Goal,
    objects: &[(String, Isometry3<f64>)],
    drawer: Option<(&robots::scene::Drawer, f64)>,
) -> Result<(), String> {
    drawer_goal_holds(goal, objects, drawer)?;
    for f in &goal.positive {
        if f.predicate != "on" || f.args.len() != 2 {
            continue;
        }
        let (o, s) = (&f.args[0], &f.args[1]);
        let Some((_, pose)) = objects.iter().find(|(n, _)| n == o) else {
            return Err(format!("goal {f}: no object '{o}'"));
        };
        let Some(top) = task.scene.support_top(s) else {
            return Err(format!("goal {f}: '{s}' is not a support"));
        };
        let half_z = task
            .scene
            .objects
            .iter()
            .find(|x| &x.name == o)
            .map_or(0.0, |x| 0.5 * x.size.z);
        let c = pose.translation.vector;
        let footprint_ok = match task.scene.find(s) {
            Some(robots::scene::NamedThing::Tray(t)) => {
                let local = t.world_from_tray.inverse() * Point3::from(c);
                local.x.abs() <= 0.5 * t.size.x && local.y.abs() <= 0.5 * t.size.y
            }
            Some(robots::scene::NamedThing::Body(b)) => {
                let (_, half) = b.shape.local_aabb();
                let local = b.world_from_body.inverse() * Point3::from(c);
                local.x.abs() <= half.x && local.y.abs() <= half.y
            }
            _ => false,
        };
        let height = c.z - half_z - top;
        if !footprint_ok || !(-0.02..=0.02).contains(&height) {
            return Err(format!(
                "goal {f} does not hold: '{o}' ends at ({:.3}, {:.3}, {:.3}), {:.3} m above the \
                 top of '{s}'{}",
                c.x,
                c.y,
                c.z,
                height,
                if footprint_ok {
                    ""
                } else {
                    " and outside its footprint"
                }
            ));
        }
    }
    Ok(())
}
