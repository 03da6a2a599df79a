//! The planner: the paper's Algorithm 1 end to end. The symbolic search (level 1,
//! [`crate::search`]) hands out action sequences cheapest first; each is realised by the
//! geometric levels ([`realise`]: keyframes, then the full path, with restarts and stance
//! trials), made executable ([`crate::timing`]) and checked by the independent verifier
//! ([`crate::verify`]). The first verified plan wins (or, with [`PlanOptions::anytime`], the
//! cheapest verified one within the time given); an infeasible candidate hands over to the next.
//!
//! Files, one step each:
//! - `mod.rs`: the loop over candidates, the outcome ([`Plan`], [`PlanStatus`]);
//! - `realise.rs`: one candidate with restarts and fresh-stance trials against graph detours;
//! - `attempt.rs`: one attempt of a candidate, as named steps: IK guesses, keyframes (level 2),
//!   the phases' worlds and rail motions, the path (level 3) with graph detours, the checks;
//! - `walk.rs`: where things are as the planner walks through a candidate (its own bookkeeping;
//!   the verifier keeps its own);
//! - `stance.rs`: the IK guesses of keyframes and the stance travel that ranks near-ties;
//! - `guided.rs`: straight motions of the hand: the drawer along its rail, the final approach
//!   to a grasp, the retreat from a release;
//! - `waypoints.rs`: the graph's path for a phase (the paper's getWaypoints);
//! - `segments.rs`: the planner's dense check of a straight segment, for shortcutting.

mod attempt;
mod guided;
mod realise;
pub mod segments;
mod stance;
mod walk;
mod waypoints;

use std::time::{Duration, Instant};

use robots::FkState;
use serde::Serialize;

use crate::drive;
use crate::optim::OptimOptions;
use crate::oracle::ReachOracle;
use crate::search::{Candidate, Mode, Search, SearchError};
use crate::task::Task;
use crate::trajectory::Trajectory;
use crate::verify::{FinalObject, VerifyOptions, VerifyReport};

pub use crate::actions::PlanAction;
pub use stance::stance_travel;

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
    /// Verifier settings.
    pub verify: VerifyOptions,
    /// Anytime planning: keep trying further candidates until this much time has passed since
    /// the request (or `max_candidates` are tried), and return the verified plan of least path
    /// cost. `None` (the default): the first verified plan.
    pub anytime: Option<Duration>,
    /// The whole plan's time bound: past it the planner stops where it is and returns
    /// [`PlanStatus::Timeout`] (or the best verified plan found by then). `None` (the
    /// default): no bound.
    pub timeout: Option<Duration>,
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
            timeout: None,
        }
    }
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
    /// Full-path optimisations run (level 3): one per attempt that reached it, a candidate's
    /// first and each of its restarts and fresh stances.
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
    /// How long the returned trajectory takes to execute, seconds (0 without one).
    pub duration_s: f64,
    /// Candidates that verified (more than one only with `--anytime` or after a detour).
    pub verified_candidates: usize,
    /// Why the planner stopped trying candidates.
    pub stopped: Stopped,
}

/// Why the planner stopped trying candidates (plan.json `metrics.stopped`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stopped {
    /// The first verified plan is returned (without `--anytime`).
    #[default]
    FirstVerified,
    /// The first verified plan drove a graph detour, and the next action order was tried from
    /// straight lines.
    AfterDetour,
    /// The `--anytime` budget was spent.
    AnytimeBudget,
    /// `max_candidates` candidates were tried.
    MaxCandidates,
    /// The search had no further action sequence.
    NoMoreSequences,
    /// The `--timeout` bound ran out.
    Timeout,
    /// The request could not be planned as given.
    InvalidInput,
}

impl Stopped {
    /// As plan.json spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            Stopped::FirstVerified => "first_verified",
            Stopped::AfterDetour => "after_detour",
            Stopped::AnytimeBudget => "anytime_budget",
            Stopped::MaxCandidates => "max_candidates",
            Stopped::NoMoreSequences => "no_more_sequences",
            Stopped::Timeout => "timeout",
            Stopped::InvalidInput => "invalid_input",
        }
    }
}

/// The level at which a candidate, or the whole plan, failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FailureLevel {
    /// No action sequence (level 1).
    Symbolic,
    /// The keyframes (level 2).
    Keyframes,
    /// The full path (level 3), a rail motion included.
    Path,
    /// The verifier rejected the trajectory.
    Verify,
    /// The verified trajectory does not reach the goal in the verifier's world.
    Goal,
    /// The time bound ([`PlanOptions::timeout`]) ran out.
    Timeout,
    /// The request itself: the scenario, its domain or an action the planner cannot give a
    /// meaning.
    Input,
}

impl FailureLevel {
    /// As plan.json spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            FailureLevel::Symbolic => "symbolic",
            FailureLevel::Keyframes => "keyframes",
            FailureLevel::Path => "path",
            FailureLevel::Verify => "verify",
            FailureLevel::Goal => "goal",
            FailureLevel::Timeout => "timeout",
            FailureLevel::Input => "input",
        }
    }

    /// Whether a fresh stance for the failing keyframe may fix it: a local optimiser that
    /// started beside the wrong table edge, or a path the verifier rejected.
    pub fn retried(self) -> bool {
        match self {
            FailureLevel::Keyframes | FailureLevel::Path | FailureLevel::Verify => true,
            FailureLevel::Symbolic
            | FailureLevel::Goal
            | FailureLevel::Timeout
            | FailureLevel::Input => false,
        }
    }
}

impl std::fmt::Display for FailureLevel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Why planning failed (plan.json `failure`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Failure {
    /// The level.
    pub level: FailureLevel,
    /// The action concerned (0-based), when one is.
    pub action_index: Option<usize>,
    /// What to act on.
    pub reason: String,
}

impl Failure {
    /// A failure at `level`.
    pub fn new(level: FailureLevel, action_index: Option<usize>, reason: String) -> Failure {
        Failure {
            level,
            action_index,
            reason,
        }
    }
}

/// How a plan request ended (plan.json `status`), as a planner's outcome: what a caller
/// branches on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanStatus {
    /// A verified plan that reaches the goal.
    Solved,
    /// Proved: the symbolic search exhausted every action sequence and none reaches the goal
    /// (steps the robot cannot reach pruned; the failure names them).
    Infeasible,
    /// The search's expansion budget, or the candidates and their restarts, ran out without a
    /// verified plan: a plan may exist.
    BudgetExhausted,
    /// The time bound ran out first.
    Timeout,
    /// The request could not be planned as given (a malformed scenario, an action the planner
    /// does not know).
    InvalidInput,
}

impl PlanStatus {
    /// As plan.json spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            PlanStatus::Solved => "solved",
            PlanStatus::Infeasible => "infeasible",
            PlanStatus::BudgetExhausted => "budget_exhausted",
            PlanStatus::Timeout => "timeout",
            PlanStatus::InvalidInput => "invalid_input",
        }
    }
}

/// A plan, verified or not.
#[derive(Debug, Clone, Serialize)]
pub struct Plan {
    /// The outcome.
    pub status: PlanStatus,
    /// Whether the plan is verified and reaches the goal (`status == solved`; kept for
    /// readers of earlier plan.json files).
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
    /// Where every object starts: the scene's objects as this seed placed them (support as the
    /// scene says).
    pub initial_objects: Vec<FinalObject>,
    /// Where every object ends, in the verifier's world (empty when nothing was verified).
    pub final_objects: Vec<FinalObject>,
    /// The verifier's report of the returned trajectory.
    #[serde(skip)]
    pub report: Option<VerifyReport>,
}

/// The start configuration (the scenario's `[start]`, by default the robot's rest posture with
/// the base at the origin).
pub fn start_configuration(task: &Task) -> Vec<f64> {
    task.start.clone()
}

/// A verified realisation of a candidate.
#[derive(Debug, Clone)]
pub(crate) struct Verified {
    /// Path cost ([`optim::path_cost`]).
    pub(crate) cost: f64,
    pub(crate) actions: Vec<PlanAction>,
    pub(crate) trajectory: Trajectory,
    pub(crate) report: VerifyReport,
}

/// Plans `task`. `oracle` is used in [`Mode::Rlgp`] for heuristic costs and waypoints.
pub fn plan(task: &Task, oracle: Option<&dyn ReachOracle>, options: &PlanOptions) -> Plan {
    let t0 = Instant::now();
    let deadline = options.timeout.map(|t| t0 + t);
    let bounded = with_deadline(options, deadline);
    let options = &bounded;
    let model = task.workspace.model();
    let q0 = start_configuration(task);
    let mut state = FkState::new(model);
    state.update(model, &q0);
    let ee0 = state.ee_position(model);
    let mut out = Plan {
        status: PlanStatus::BudgetExhausted,
        success: false,
        mode: options.mode,
        scenario: task.name.clone(),
        seed: task.seed,
        actions: Vec::new(),
        trajectory: None,
        metrics: Metrics::default(),
        failure: None,
        initial_objects: initial_objects(task),
        final_objects: Vec::new(),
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
            out.status = PlanStatus::InvalidInput;
            out.failure = Some(Failure::new(FailureLevel::Input, None, e.to_string()));
            return finish(out, t0, None);
        }
    };
    search.set_deadline(deadline);
    let mut tried = 0;
    let mut verified = 0;
    // What ends the loop when nothing else does.
    let mut stopped = Stopped::MaxCandidates;
    let mut best: Option<Verified> = None;
    let mut geo = realise::GeometricStats::default();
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
        if deadline.is_some_and(|d| Instant::now() >= d) {
            let timeout = Some(SearchError::Deadline);
            stopped = search_ended(&mut out, timeout, &search, options, best.is_some(), tried);
            break;
        }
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
            ended => {
                let error = ended.err();
                stopped = search_ended(&mut out, error, &search, options, best.is_some(), tried);
                break;
            }
        };
        tried += 1;
        let actions = plan_actions(&candidate);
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
        let ctx = realise::Ctx::new(task, &candidate, &q0, realise_with, options, deadline);
        let step = match ctx.and_then(|ctx| realise::candidate(&ctx, &mut geo)) {
            Ok(done) => {
                verified += 1;
                let detour = done.detour;
                let cost = done.cost;
                let better = best.as_ref().is_none_or(|b| cost < b.cost);
                tracing::info!(candidate = tried, cost, better, "candidate verified");
                if better {
                    best = Some(Verified {
                        cost,
                        actions,
                        trajectory: done.trajectory,
                        report: done.report,
                    });
                }
                after_verified(options, t0, detour, &mut after_detour, tried)
            }
            Err(boxed) => {
                let rejected = *boxed;
                tracing::info!(
                    candidate = tried,
                    "candidate rejected: {} ({})",
                    rejected.failure.reason,
                    rejected.failure.level
                );
                let stop = after_rejected(&rejected, options, t0, after_detour, best.is_some());
                if best.is_none() {
                    keep_rejected(&mut out, actions, rejected);
                }
                stop
            }
        };
        if let Some(why) = step {
            stopped = why;
            break;
        }
    }
    record_outcome(&mut out, best, options);
    let m = &mut out.metrics;
    m.candidates_tried = tried;
    m.verified_candidates = verified;
    m.stopped = stopped;
    m.search_s = search_s;
    m.keyframes_s = geo.keyframes_s;
    m.path_s = geo.path_s;
    m.verify_s = geo.verify_s;
    m.waypoint_queries = geo.waypoint_queries;
    m.restarts = geo.restarts;
    m.straight_phases = geo.straight_phases;
    m.path_optimisations = geo.path_optimisations;
    m.expanded = search.stats.expanded;
    finish(out, t0, Some(search.stats))
}

/// The search handed out no candidate: `error` is why (`None`: no sequence is left). Unless a
/// plan is already in hand (or, for an exhausted search, a failure already stands), the
/// outcome says so. Returns what ended the loop.
fn search_ended(
    out: &mut Plan,
    error: Option<SearchError>,
    search: &Search<'_>,
    options: &PlanOptions,
    have_plan: bool,
    tried: usize,
) -> Stopped {
    match error {
        None => {
            if out.failure.is_none() {
                out.status = if search.exhausted_budget() {
                    PlanStatus::BudgetExhausted
                } else {
                    PlanStatus::Infeasible
                };
                out.failure = Some(no_sequence(search, options));
            }
            Stopped::NoMoreSequences
        }
        Some(SearchError::Deadline) => {
            if !have_plan {
                out.status = PlanStatus::Timeout;
                out.failure = Some(timed_out(options, tried));
            }
            Stopped::Timeout
        }
        Some(e) => {
            if !have_plan {
                out.status = PlanStatus::InvalidInput;
                out.failure = Some(Failure::new(FailureLevel::Input, None, e.to_string()));
            }
            Stopped::InvalidInput
        }
    }
}

/// Where the scene's objects stand before the plan.
fn initial_objects(task: &Task) -> Vec<FinalObject> {
    task.scene
        .objects
        .iter()
        .map(|o| {
            let p = o.world_from_object.translation.vector;
            let x = o.world_from_object.rotation * nalgebra::Vector3::x();
            FinalObject {
                name: o.name.clone(),
                position: [p.x, p.y, p.z],
                yaw: x.y.atan2(x.x),
                support: o.on.clone(),
                in_drawer: false,
            }
        })
        .collect()
}

/// After candidate `tried` verified: whether the loop stops, and why (`None`: on to the next
/// candidate). With `--anytime` it goes on while the budget lasts; a plan that drives a graph
/// detour is followed by one more order realised from straight lines (`after_detour`).
fn after_verified(
    options: &PlanOptions,
    t0: Instant,
    detour: bool,
    after_detour: &mut bool,
    tried: usize,
) -> Option<Stopped> {
    let within = options.anytime.is_some_and(|budget| t0.elapsed() < budget);
    if within {
        return None;
    }
    if options.anytime.is_some() {
        return Some(Stopped::AnytimeBudget);
    }
    if detour && !*after_detour {
        *after_detour = true;
        tracing::info!(
            candidate = tried,
            "the plan drives a graph detour; trying the next action order with straight lines"
        );
        return None;
    }
    Some(if *after_detour {
        Stopped::AfterDetour
    } else {
        Stopped::FirstVerified
    })
}

/// After a candidate was rejected: whether the loop stops, and why (`None`: on to the next).
fn after_rejected(
    rejected: &realise::Rejected,
    options: &PlanOptions,
    t0: Instant,
    after_detour: bool,
    have_plan: bool,
) -> Option<Stopped> {
    if rejected.failure.level == FailureLevel::Timeout {
        return Some(Stopped::Timeout);
    }
    if after_detour {
        return Some(Stopped::AfterDetour);
    }
    let spent = options
        .anytime
        .is_some_and(|budget| have_plan && t0.elapsed() >= budget);
    spent.then_some(Stopped::AnytimeBudget)
}

/// With no verified plan yet, the rejected candidate is what plan.json shows: its
/// actions, failure, trajectory and report.
fn keep_rejected(out: &mut Plan, actions: Vec<PlanAction>, rejected: realise::Rejected) {
    out.status = if rejected.failure.level == FailureLevel::Timeout {
        PlanStatus::Timeout
    } else {
        PlanStatus::BudgetExhausted
    };
    out.actions = actions;
    out.failure = Some(rejected.failure);
    out.trajectory = rejected.trajectory;
    out.report = rejected.report;
}

/// The best verified plan, if any, becomes the outcome; otherwise the failure stands, or, when
/// the loop ran out of candidates without one, says so.
fn record_outcome(out: &mut Plan, best: Option<Verified>, options: &PlanOptions) {
    if let Some(b) = best {
        out.status = PlanStatus::Solved;
        out.success = true;
        out.failure = None;
        out.actions = b.actions;
        out.trajectory = Some(b.trajectory);
        out.report = Some(b.report);
        out.metrics.cost = b.cost;
    } else if out.failure.is_none() {
        // Every candidate allowed was tried (none left unsolved by the loop above).
        out.status = PlanStatus::BudgetExhausted;
        out.failure = Some(Failure::new(
            FailureLevel::Symbolic,
            None,
            format!(
                "no candidate within max_candidates = {}",
                options.max_candidates
            ),
        ));
    }
}

/// `options` with the optimisers bounded by `deadline` too.
fn with_deadline(options: &PlanOptions, deadline: Option<Instant>) -> PlanOptions {
    let mut out = options.clone();
    out.optim.deadline = deadline.or(options.optim.deadline);
    out
}

/// The actions of a candidate as plan.json lists them.
fn plan_actions(c: &Candidate) -> Vec<PlanAction> {
    c.actions
        .iter()
        .map(|a| PlanAction {
            name: a.name.clone(),
            args: a.args.clone(),
        })
        .collect()
}

/// Why the search handed out no (further) sequence.
fn no_sequence(search: &Search<'_>, options: &PlanOptions) -> Failure {
    let mut reason = if search.exhausted_budget() {
        format!(
            "no action sequence reaches the goal within {} expansions (max_expansions)",
            options.max_expansions
        )
    } else {
        "no action sequence reaches the goal".to_string()
    };
    if !search.pruned_reasons.is_empty() {
        reason.push_str(&format!(
            "; unreachable steps were pruned, e.g. {}",
            search.pruned_reasons.join("; ")
        ));
    }
    Failure::new(FailureLevel::Symbolic, None, reason)
}

/// The failure of a plan stopped by its time bound.
fn timed_out(options: &PlanOptions, tried: usize) -> Failure {
    Failure::new(
        FailureLevel::Timeout,
        None,
        format!(
            "the time bound of {:.3} s ran out after {tried} candidate(s)",
            options.timeout.map_or(0.0, |t| t.as_secs_f64())
        ),
    )
}

fn finish(mut out: Plan, t0: Instant, stats: Option<crate::search::SearchStats>) -> Plan {
    out.metrics.planning_time_s = t0.elapsed().as_secs_f64();
    out.metrics.steps = out.actions.len();
    out.metrics.path_length_m = out
        .trajectory
        .as_ref()
        .map_or(0.0, Trajectory::base_path_length);
    out.metrics.duration_s = out.trajectory.as_ref().map_or(0.0, Trajectory::duration);
    out.final_objects = out
        .report
        .as_ref()
        .map(|r| r.final_objects.clone())
        .unwrap_or_default();
    if let Some(s) = stats {
        out.metrics.heuristic_queries = s.heuristic_queries;
        out.metrics.library_hits = s.library_hits;
    }
    out
}

/// A candidate realised by [`realise`].
#[derive(Debug, Clone)]
pub struct Realised {
    /// The executable trajectory.
    pub trajectory: Trajectory,
    /// The optimiser's cost of its path ([`crate::optim::path_cost`] before the trajectory was made
    /// executable), by which the planner compares candidates (plan.json `metrics.cost`).
    pub cost: f64,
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
) -> Result<Realised, Failure> {
    let q0 = start_configuration(task);
    let oracle = if options.mode == Mode::Rlgp {
        oracle
    } else {
        None
    };
    let deadline = options.timeout.map(|t| Instant::now() + t);
    let options = &with_deadline(options, deadline);
    let mut stats = realise::GeometricStats::default();
    realise::Ctx::new(task, candidate, &q0, oracle, options, deadline)
        .and_then(|ctx| realise::candidate(&ctx, &mut stats))
        .map(|done| Realised {
            trajectory: done.trajectory,
            cost: done.cost,
        })
        .map_err(|b| b.failure)
}
