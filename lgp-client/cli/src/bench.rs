//! `lgp bench`: one scenario planned for many seeds in each mode, the graph shared by all runs,
//! with one row per run (`runs.csv`, `runs.json`), a summary per mode (`summary.md`) and a
//! picture of the spread (`bench.svg`, like the paper's Fig. 3 and 4).
//!
//! Runs of a mode share one reachability graph, repaired as it is queried: a later seed sees
//! the repairs (and library entries) that earlier seeds left, as a long-running server would.
//! With one job the seeds run in order, so a bench is repeatable. With `jobs > 1` the seeds of a
//! mode run on that many threads over the same graph, and rlgp results can depend on the order
//! in which the threads happened to repair it; planning times then also include waiting for the
//! graph's lock and sharing the cores.
//!
//! Statistics: planning time over all runs of a mode (failed ones included, runs whose task
//! could not be generated left out, since they never reached the planner), path length and
//! steps over its successful runs. Percentiles interpolate linearly between closest ranks (the
//! default of numpy and R's type 7). With two modes, the runs are also paired by seed
//! ([`Paired`]): per-seed path differences on the seeds both verified, with a bootstrap
//! interval of their mean, and the median time ratio.

use std::ops::Range;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use plotters::coord::ranged1d::SegmentValue;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use reach_core::Workspace;
use serde::{Deserialize, Serialize};

use std::collections::BTreeSet;

use lgp::oracle::ReachOracle;
use lgp::plan::{Plan, PlanOptions, plan};
use lgp::search::Mode;
use lgp::task::{Task, TaskError};

use crate::shard::Shard;

/// The columns of `runs.csv`, in order (the fields of [`Row`]).
pub const COLUMNS: [&str; 25] = [
    "scenario",
    "mode",
    "seed",
    "success",
    "planning_time_s",
    "path_length_m",
    "steps",
    "expanded",
    "candidates_tried",
    "path_optimisations",
    "restarts",
    "cost",
    "heuristic_queries",
    "library_hits",
    "waypoint_queries",
    "straight_phases",
    "search_s",
    "keyframes_s",
    "path_s",
    "verify_s",
    "failure_level",
    "failure_reason",
    "status",
    "duration_s",
    "min_duration_s",
];

/// `failure_level` of a run whose task could not be generated for its seed.
pub const TASK_FAILURE: &str = "task";

/// `failure_level` of a run whose planner panicked.
pub const PANIC_FAILURE: &str = "panic";

/// Why a bench could not run or be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BenchError {
    /// A bad option value (mode, runs, jobs).
    #[error("{0}")]
    Input(String),
    /// The scenario cannot be planned for any seed (unreadable, malformed, no task).
    #[error(transparent)]
    Scenario(#[from] TaskError),
    /// The reachability graph or server could not be reached.
    #[error("{0}")]
    Oracle(String),
    /// An output file could not be written.
    #[error("cannot write {path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Parses `--modes`: a comma-separated list of `rlgp` and `baseline`, each at most once.
///
/// # Errors
/// [`BenchError::Input`] naming the unknown, empty or repeated mode.
pub fn parse_modes(text: &str) -> Result<Vec<Mode>, BenchError> {
    let mut out = Vec::new();
    for part in text.split(',').map(str::trim) {
        let mode = match part {
            "rlgp" => Mode::Rlgp,
            "baseline" => Mode::Baseline,
            "" => {
                return Err(BenchError::Input(format!(
                    "--modes '{text}' has an empty entry: expected a comma-separated list of \
                     rlgp and baseline"
                )));
            }
            other => {
                return Err(BenchError::Input(format!(
                    "unknown mode '{other}' in --modes: expected rlgp or baseline"
                )));
            }
        };
        if out.contains(&mode) {
            return Err(BenchError::Input(format!(
                "mode '{part}' is given twice in --modes '{text}'"
            )));
        }
        out.push(mode);
    }
    Ok(out)
}

/// The seeds `first..first + runs`.
///
/// # Errors
/// [`BenchError::Input`] when `runs` is 0 or the last seed would overflow.
pub fn seeds(first: u64, runs: u64) -> Result<Range<u64>, BenchError> {
    if runs == 0 {
        return Err(BenchError::Input(
            "--runs must be at least 1 (got 0)".to_string(),
        ));
    }
    let end = first.checked_add(runs).ok_or_else(|| {
        BenchError::Input(format!(
            "--first-seed {first} with --runs {runs} goes past the largest seed {}",
            u64::MAX
        ))
    })?;
    Ok(first..end)
}

/// What a bench runs.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    /// Scenario file.
    pub scenario: PathBuf,
    /// Modes, in the order they run.
    pub modes: Vec<Mode>,
    /// The seeds of every mode.
    pub seeds: Range<u64>,
    /// Threads per mode (at least 1; at most one per seed is used).
    pub jobs: usize,
    /// Planner settings (the mode is set per run).
    pub plan: PlanOptions,
    /// This process's share of the seeds.
    pub shard: Shard,
    /// Whether every rlgp run gets an oracle of its own (a graph as built), rather than one
    /// per thread for the whole mode.
    pub fresh_graph: bool,
}

impl BenchConfig {
    /// The seeds of `mode` this process runs: its shard's, less those in `done`.
    pub fn todo(&self, mode: Mode, done: &BTreeSet<(String, u64)>) -> Vec<u64> {
        self.seeds
            .clone()
            .filter(|&seed| self.shard.owns(seed - self.seeds.start))
            .filter(|&seed| !done.contains(&(mode.as_str().to_string(), seed)))
            .collect()
    }
}

/// Checks that `scenario` can be planned at all and returns its workspace (robot + static
/// world + graph parameters), which every seed shares.
///
/// The task is generated for `first_seed` to find errors that no seed can get past (an
/// unreadable file, a missing `[task]`, bad PDDL); a seed whose objects cannot be placed is
/// not such an error (it becomes a failed run), and the workspace is then read on its own.
///
/// # Errors
/// [`BenchError::Scenario`] naming the file and the problem.
pub fn prepare(scenario: &Path, first_seed: u64) -> Result<Arc<Workspace>, BenchError> {
    match Task::load(scenario, first_seed) {
        Ok(task) => Ok(task.workspace),
        Err(TaskError::Placement { .. }) => Workspace::load(scenario)
            .map(Arc::new)
            .map_err(|e| BenchError::Scenario(TaskError::Scenario(e.to_string()))),
        Err(e) => Err(e.into()),
    }
}

/// One run: a seed planned in a mode (a row of `runs.csv`, a line of `runs.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Scenario name (the scene's).
    pub scenario: String,
    /// `rlgp` or `baseline`.
    pub mode: String,
    /// Seed of the scenario's randomisation.
    pub seed: u64,
    /// Whether the plan is verified and reaches the goal.
    pub success: bool,
    /// Wall time of the planner (until it failed, when it did), seconds; absent when the task
    /// could not be generated.
    pub planning_time_s: Option<f64>,
    /// xy length of the base path, metres (of the last candidate's path when it failed).
    pub path_length_m: f64,
    /// Actions of the plan (of the last candidate when it failed).
    pub steps: usize,
    /// Symbolic nodes expanded.
    pub expanded: usize,
    /// Candidates the geometric levels tried: keyframe optimisations.
    pub candidates_tried: usize,
    /// Full-path optimisations run (level 3), one per attempt that reached it (restarts and
    /// fresh stances count again).
    pub path_optimisations: usize,
    /// Candidate retries with a fresh stance for a failing keyframe.
    pub restarts: usize,
    /// Smoothness cost of the returned trajectory (0 when it failed).
    pub cost: f64,
    /// Reachability pairs asked by the search.
    pub heuristic_queries: usize,
    /// Of which from the solution library.
    pub library_hits: usize,
    /// Waypoint paths asked of the graph.
    pub waypoint_queries: usize,
    /// Phases solved from the straight line between their keyframes.
    pub straight_phases: usize,
    /// Time in the symbolic search, seconds.
    pub search_s: f64,
    /// Time in keyframe optimisation, seconds.
    pub keyframes_s: f64,
    /// Time in full-path optimisation, seconds.
    pub path_s: f64,
    /// Time in the verifier, seconds.
    pub verify_s: f64,
    /// Empty on success; else the planner's level (`symbolic`, `keyframes`, `path`, `verify`,
    /// `goal`), [`TASK_FAILURE`] or [`PANIC_FAILURE`].
    pub failure_level: String,
    /// Why it failed (empty on success).
    pub failure_reason: String,
    /// The plan's outcome (plan.json `status`): `solved`, `infeasible`, `budget_exhausted`,
    /// `timeout`, `invalid_input`; empty for a run without a plan.
    pub status: String,
    /// How long the returned trajectory takes to execute, seconds (0 without one).
    pub duration_s: f64,
    /// Its lower bound: the sum over its segments of the slowest joint's time at its velocity
    /// limit, seconds ([`lgp::timing::min_duration`]; 0 without a trajectory).
    pub min_duration_s: f64,
}

impl Row {
    /// The row of a plan.
    pub fn from_plan(scenario: &str, p: &Plan) -> Row {
        let m = &p.metrics;
        Row {
            scenario: scenario.to_string(),
            mode: p.mode.as_str().to_string(),
            seed: p.seed,
            success: p.success,
            planning_time_s: Some(m.planning_time_s),
            path_length_m: m.path_length_m,
            steps: m.steps,
            expanded: m.expanded,
            candidates_tried: m.candidates_tried,
            path_optimisations: m.path_optimisations,
            restarts: m.restarts,
            cost: m.cost,
            heuristic_queries: m.heuristic_queries,
            library_hits: m.library_hits,
            waypoint_queries: m.waypoint_queries,
            straight_phases: m.straight_phases,
            search_s: m.search_s,
            keyframes_s: m.keyframes_s,
            path_s: m.path_s,
            verify_s: m.verify_s,
            failure_level: p
                .failure
                .as_ref()
                .map(|f| f.level.to_string())
                .unwrap_or_default(),
            failure_reason: p
                .failure
                .as_ref()
                .map(|f| f.reason.clone())
                .unwrap_or_default(),
            status: p.status.as_str().to_string(),
            duration_s: m.duration_s,
            min_duration_s: p
                .trajectory
                .as_ref()
                .filter(|_| p.success)
                .map_or(0.0, lgp::timing::min_duration),
        }
    }

    /// The row of a run without a plan (`level` says why: [`TASK_FAILURE`], [`PANIC_FAILURE`]),
    /// with no planning time and zero counters.
    pub fn failed(scenario: &str, mode: Mode, seed: u64, level: &str, reason: String) -> Row {
        Row {
            scenario: scenario.to_string(),
            mode: mode.as_str().to_string(),
            seed,
            success: false,
            planning_time_s: None,
            path_length_m: 0.0,
            steps: 0,
            expanded: 0,
            candidates_tried: 0,
            path_optimisations: 0,
            restarts: 0,
            cost: 0.0,
            heuristic_queries: 0,
            library_hits: 0,
            waypoint_queries: 0,
            straight_phases: 0,
            search_s: 0.0,
            keyframes_s: 0.0,
            path_s: 0.0,
            verify_s: 0.0,
            failure_level: level.to_string(),
            failure_reason: reason,
            status: String::new(),
            duration_s: 0.0,
            min_duration_s: 0.0,
        }
    }
}

/// Generates the task of `seed` and plans it in `mode`. A task that cannot be generated, or a
/// planner that panics, gives a failed row rather than an error.
pub fn run_one(
    scenario: &Path,
    name: &str,
    mode: Mode,
    seed: u64,
    oracle: Option<&dyn ReachOracle>,
    options: &PlanOptions,
) -> Row {
    let task = match Task::load(scenario, seed) {
        Ok(t) => t,
        Err(e) => return Row::failed(name, mode, seed, TASK_FAILURE, e.to_string()),
    };
    let options = PlanOptions {
        mode,
        ..options.clone()
    };
    let started = std::time::Instant::now();
    match catch_unwind(AssertUnwindSafe(|| plan(&task, oracle, &options))) {
        Ok(p) => Row::from_plan(name, &p),
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "no message".to_string());
            let mut row = Row::failed(
                name,
                mode,
                seed,
                PANIC_FAILURE,
                format!("the planner panicked: {what}"),
            );
            // A failed run like any other: the time it took to fail.
            row.planning_time_s = Some(started.elapsed().as_secs_f64());
            row
        }
    }
}

/// Progress of a mode, reported after each run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// The mode running.
    pub mode: Mode,
    /// Runs finished.
    pub done: u64,
    /// Runs of this mode.
    pub total: u64,
    /// Of which successful.
    pub ok: u64,
}

/// Makes one oracle for a thread: a clone of the in-process engine's handle, or a new
/// connection to a server.
pub type OracleFactory<'a> = dyn Fn() -> Result<Box<dyn ReachOracle + Send>, String> + Sync + 'a;

/// Runs every mode over this process's seeds (its shard's, less those `done` holds) and returns the new
/// rows, by mode (in `config.modes` order) and then by seed.
///
/// `oracle` makes the oracles of rlgp runs (baseline runs use none): one per thread for the
/// whole mode, or one per run with [`BenchConfig::fresh_graph`]. `record` is called with each
/// row as its run finishes (under a lock, one row at a time); `progress` after it, from the
/// thread that ran it. The first error of either stops the bench once the runs under way end.
///
/// # Errors
/// [`BenchError::Oracle`] when rlgp is asked without an oracle or one cannot be made; what
/// `record` returned.
pub fn run(
    config: &BenchConfig,
    name: &str,
    oracle: Option<&OracleFactory<'_>>,
    done: &[Row],
    record: &(dyn Fn(&Row) -> Result<(), BenchError> + Sync),
    progress: &(dyn Fn(&Progress) + Sync),
) -> Result<Vec<Row>, BenchError> {
    let share = config.shard.share(config.seeds.end - config.seeds.start);
    let done_keys: BTreeSet<(String, u64)> =
        done.iter().map(|r| (r.mode.clone(), r.seed)).collect();
    let mut rows = Vec::new();
    for &mode in &config.modes {
        let todo = config.todo(mode, &done_keys);
        let done_ok = done
            .iter()
            .filter(|r| r.mode == mode.as_str() && r.success)
            .count();
        let threads = todo.len().min(config.jobs.max(1));
        let make = || -> Result<Option<Box<dyn ReachOracle + Send>>, BenchError> {
            match (mode, oracle) {
                (Mode::Baseline, _) => Ok(None),
                (Mode::Rlgp, Some(make)) => make().map(Some).map_err(BenchError::Oracle),
                (Mode::Rlgp, None) => Err(BenchError::Oracle(
                    "rlgp runs need the reachability graph, and none was opened".to_string(),
                )),
            }
        };
        let mut oracles: Vec<Option<Box<dyn ReachOracle + Send>>> = Vec::with_capacity(threads);
        for _ in 0..threads {
            oracles.push(if config.fresh_graph { None } else { make()? });
        }
        let next = AtomicU64::new(0);
        let finished = AtomicU64::new(share - todo.len() as u64);
        let ok = AtomicU64::new(done_ok as u64);
        // Rows of this mode, and the first error (which stops the threads).
        let results: Mutex<(Vec<Row>, Option<BenchError>)> = Mutex::new((Vec::new(), None));
        let lock = || {
            results
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
        };
        std::thread::scope(|s| {
            for own in oracles {
                let (next, finished, ok, todo, make, lock) =
                    (&next, &finished, &ok, &todo, &make, &lock);
                s.spawn(move || {
                    loop {
                        let i = usize::try_from(next.fetch_add(1, Ordering::Relaxed))
                            .unwrap_or(usize::MAX);
                        let Some(&seed) = todo.get(i) else { break };
                        if lock().1.is_some() {
                            break;
                        }
                        let fresh = if config.fresh_graph {
                            match make() {
                                Ok(o) => o,
                                Err(e) => {
                                    lock().1.get_or_insert(e);
                                    break;
                                }
                            }
                        } else {
                            None
                        };
                        let oracle: Option<&dyn ReachOracle> = match &fresh {
                            Some(o) => Some(o.as_ref() as _),
                            None => own.as_deref().map(|o| o as _),
                        };
                        let row = run_one(&config.scenario, name, mode, seed, oracle, &config.plan);
                        let ok_now = if row.success {
                            ok.fetch_add(1, Ordering::Relaxed) + 1
                        } else {
                            ok.load(Ordering::Relaxed)
                        };
                        {
                            let mut guard = lock();
                            if let Err(e) = record(&row) {
                                guard.1.get_or_insert(e);
                                break;
                            }
                            guard.0.push(row);
                        }
                        let done_now = finished.fetch_add(1, Ordering::Relaxed) + 1;
                        progress(&Progress {
                            mode,
                            done: done_now,
                            total: share,
                            ok: ok_now,
                        });
                    }
                });
            }
        });
        let (mut mode_rows, error) = results
            .into_inner()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(e) = error {
            return Err(e);
        }
        mode_rows.sort_by_key(|r| r.seed);
        rows.extend(mode_rows);
    }
    Ok(rows)
}

/// The `q`-quantile (`0 <= q <= 1`) of ascending `sorted` values, interpolating linearly
/// between closest ranks; `None` for no values.
pub fn percentile(sorted: &[f64], q: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let h = last as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(last);
    Some(sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo]))
}

/// The spread of some values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// How many values.
    pub n: usize,
    /// Smallest.
    pub min: f64,
    /// 25th percentile.
    pub p25: f64,
    /// Median.
    pub median: f64,
    /// Mean.
    pub mean: f64,
    /// 75th percentile.
    pub p75: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Largest.
    pub max: f64,
}

/// The spread of the finite `values`; `None` when there are none.
pub fn spread(values: &[f64]) -> Option<Spread> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let q = |p: f64| percentile(&v, p);
    Some(Spread {
        n: v.len(),
        min: *v.first()?,
        p25: q(0.25)?,
        median: q(0.5)?,
        mean: v.iter().sum::<f64>() / v.len() as f64,
        p75: q(0.75)?,
        p95: q(0.95)?,
        max: *v.last()?,
    })
}

/// Wilson score interval (95 %) of a success rate; `None` for no trials.
pub fn wilson_interval(successes: usize, n: usize) -> Option<(f64, f64)> {
    if n == 0 {
        return None;
    }
    const Z: f64 = 1.959_963_984_540_054;
    let n = n as f64;
    let p = successes as f64 / n;
    let z2 = Z * Z;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    Some(((centre - half).max(0.0), (centre + half).min(1.0)))
}

/// The summary of one mode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModeSummary {
    /// `rlgp` or `baseline`.
    pub mode: String,
    /// Runs.
    pub runs: usize,
    /// Successful runs.
    pub successes: usize,
    /// Success rate, 0 to 1.
    pub success_rate: f64,
    /// Wilson 95 % interval of the success rate.
    pub success_interval: Option<(f64, f64)>,
    /// Planning time over all runs that reached the planner, successful or not, seconds.
    pub planning_time_s: Option<Spread>,
    /// Base path length over successful runs, metres.
    pub path_length_m: Option<Spread>,
    /// Mean number of actions over successful runs.
    pub steps_mean: Option<f64>,
}

/// One summary per mode, in `modes` order.
pub fn summarise(rows: &[Row], modes: &[Mode]) -> Vec<ModeSummary> {
    modes
        .iter()
        .map(|mode| {
            let of: Vec<&Row> = rows.iter().filter(|r| r.mode == mode.as_str()).collect();
            let ok: Vec<&Row> = of.iter().copied().filter(|r| r.success).collect();
            let times: Vec<f64> = of.iter().filter_map(|r| r.planning_time_s).collect();
            let lengths: Vec<f64> = ok.iter().map(|r| r.path_length_m).collect();
            ModeSummary {
                mode: mode.as_str().to_string(),
                runs: of.len(),
                successes: ok.len(),
                success_rate: if of.is_empty() {
                    0.0
                } else {
                    ok.len() as f64 / of.len() as f64
                },
                success_interval: wilson_interval(ok.len(), of.len()),
                planning_time_s: spread(&times),
                path_length_m: spread(&lengths),
                steps_mean: (!ok.is_empty())
                    .then(|| ok.iter().map(|r| r.steps as f64).sum::<f64>() / ok.len() as f64),
            }
        })
        .collect()
}

/// Two paths closer in length than this (metres) count as equally long in [`Paired`].
pub const EQUAL_PATH_M: f64 = 1e-3;

/// Resamples of the bootstrap interval in [`Paired`] (seeded, so a summary is repeatable).
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// One mode against another seed by seed: the runs of a seed in both modes were planned for the
/// same task, so their difference says more than two means over different sets of seeds.
/// Lengths are compared on the seeds both modes verified, which selects the seeds the weaker
/// mode could solve: a mode that fails where the other succeeds is not charged for it here
/// (the success rates say that).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Paired {
    /// The mode compared (`rlgp`).
    pub mode: String,
    /// The mode it is compared against (`baseline`).
    pub against: String,
    /// Seeds both verified.
    pub both: usize,
    /// Seeds only `mode` verified.
    pub only_mode: usize,
    /// Seeds only `against` verified.
    pub only_against: usize,
    /// Of the seeds both verified, those where `mode`'s base path is shorter by more than
    /// [`EQUAL_PATH_M`] ...
    pub shorter: usize,
    /// ... within it ...
    pub equal: usize,
    /// ... and longer by more than it.
    pub longer: usize,
    /// `mode`'s base path length minus `against`'s, per seed both verified, metres.
    pub path_difference_m: Option<Spread>,
    /// 95 % percentile-bootstrap interval of the mean of `path_difference_m`.
    pub mean_interval_m: Option<(f64, f64)>,
    /// Median over the seeds both verified of `mode`'s planning time over `against`'s.
    pub time_ratio_median: Option<f64>,
}

/// `mode` against `against`, seed by seed (see [`Paired`]); `None` when either has no runs.
pub fn paired(rows: &[Row], mode: Mode, against: Mode) -> Option<Paired> {
    let runs = |m: Mode| -> std::collections::BTreeMap<u64, &Row> {
        rows.iter()
            .filter(|r| r.mode == m.as_str())
            .map(|r| (r.seed, r))
            .collect()
    };
    let (a, b) = (runs(mode), runs(against));
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let verified = |m: &std::collections::BTreeMap<u64, &Row>, seed: &u64| {
        m.get(seed).is_some_and(|r| r.success)
    };
    let mut diffs = Vec::new();
    let mut ratios = Vec::new();
    let (mut only_mode, mut only_against) = (0, 0);
    let seeds: std::collections::BTreeSet<u64> = a.keys().chain(b.keys()).copied().collect();
    for seed in &seeds {
        match (verified(&a, seed), verified(&b, seed)) {
            (true, true) => {
                let (ra, rb) = (a[seed], b[seed]);
                diffs.push(ra.path_length_m - rb.path_length_m);
                if let (Some(ta), Some(tb)) = (ra.planning_time_s, rb.planning_time_s)
                    && tb > 0.0
                {
                    ratios.push(ta / tb);
                }
            }
            (true, false) => only_mode += 1,
            (false, true) => only_against += 1,
            (false, false) => {}
        }
    }
    ratios.sort_by(f64::total_cmp);
    Some(Paired {
        mode: mode.as_str().to_string(),
        against: against.as_str().to_string(),
        both: diffs.len(),
        only_mode,
        only_against,
        shorter: diffs.iter().filter(|d| **d < -EQUAL_PATH_M).count(),
        equal: diffs.iter().filter(|d| d.abs() <= EQUAL_PATH_M).count(),
        longer: diffs.iter().filter(|d| **d > EQUAL_PATH_M).count(),
        path_difference_m: spread(&diffs),
        mean_interval_m: bootstrap_mean_interval(&diffs),
        time_ratio_median: percentile(&ratios, 0.5),
    })
}

/// 95 % percentile-bootstrap interval of the mean of `values` ([`BOOTSTRAP_RESAMPLES`]
/// resamples from a fixed seed); `None` for no values.
pub fn bootstrap_mean_interval(values: &[f64]) -> Option<(f64, f64)> {
    use rand::rngs::SmallRng;
    use rand::{RngExt, SeedableRng};
    if values.is_empty() {
        return None;
    }
    let n = values.len();
    let mut rng = SmallRng::seed_from_u64(0x5eed);
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| (0..n).map(|_| values[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    Some((percentile(&means, 0.025)?, percentile(&means, 0.975)?))
}

/// [`Paired`] in one line (what `lgp bench` prints).
pub fn paired_line(p: &Paired) -> String {
    let Some(d) = p.path_difference_m.as_ref() else {
        return format!(
            "{} against {}: no seed verified in both modes ({} only {}, {} only {})",
            p.mode, p.against, p.only_mode, p.mode, p.only_against, p.against
        );
    };
    let interval = p.mean_interval_m.map_or_else(String::new, |(lo, hi)| {
        format!(" (95 % interval {lo:+.3} to {hi:+.3})")
    });
    format!(
        "{} against {}, seed by seed on the {} both verified: base path shorter on {}, equal on \
         {}, longer on {}; difference median {:+.3} m, mean {:+.3} m{interval}; time ratio \
         median {}",
        p.mode,
        p.against,
        p.both,
        p.shorter,
        p.equal,
        p.longer,
        d.median,
        d.mean,
        or_dash(p.time_ratio_median, 2)
    )
}

/// [`Paired`] as a markdown table with a line on how to read it.
pub fn paired_markdown(p: &Paired) -> String {
    let d = p.path_difference_m.as_ref();
    let interval = p.mean_interval_m.map_or_else(
        || "-".to_string(),
        |(lo, hi)| format!("{lo:+.3} to {hi:+.3}"),
    );
    let signed = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |x| format!("{x:+.3}"));
    format!(
        "| {m} against {a} | seeds both verified | only {m} | only {a} | shorter / equal / \
         longer | path difference median (m) | mean (m) | mean, 95 % interval (m) | time \
         ratio median |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|\n\
         | seed by seed | {both} | {om} | {oa} | {s} / {e} / {l} | {med} | {mean} | {interval} \
         | {ratio} |\n\n\
         Each seed's {m} run minus its {a} run, on the seeds both verified (equal: within \
         {eq} mm). The interval is a percentile bootstrap of the mean difference; when it \
         holds 0, the means do not differ beyond chance. The time ratio is {m}'s planning \
         time over {a}'s, per seed.\n",
        m = p.mode,
        a = p.against,
        both = p.both,
        om = p.only_mode,
        oa = p.only_against,
        s = p.shorter,
        e = p.equal,
        l = p.longer,
        med = signed(d.map(|d| d.median)),
        mean = signed(d.map(|d| d.mean)),
        ratio = or_dash(p.time_ratio_median, 2),
        eq = EQUAL_PATH_M * 1000.0,
    )
}

fn or_dash(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.decimals$}"))
}

/// The summary as a markdown table (also what `lgp bench` prints).
pub fn summary_table(summaries: &[ModeSummary]) -> String {
    let mut out = String::from(
        "| mode | runs | success | time median (s) | time mean (s) | time p95 (s) | \
         path length mean (m) | steps mean |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for s in summaries {
        let t = s.planning_time_s.as_ref();
        out.push_str(&format!(
            "| {} | {} | {:.1} % ({}/{}) | {} | {} | {} | {} | {} |\n",
            s.mode,
            s.runs,
            100.0 * s.success_rate,
            s.successes,
            s.runs,
            or_dash(t.map(|t| t.median), 3),
            or_dash(t.map(|t| t.mean), 3),
            or_dash(t.map(|t| t.p95), 3),
            or_dash(s.path_length_m.map(|p| p.mean), 2),
            or_dash(s.steps_mean, 1),
        ));
    }
    out
}

/// What `summary.md` says besides the table.
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryContext {
    /// The scenario file as given.
    pub scenario_file: String,
    /// The scenario's name.
    pub scenario: String,
    /// When the bench ran (e.g. `2026-01-31 12:00 UTC`).
    pub date: String,
    /// Processors available (what `nproc` reports).
    pub nproc: usize,
    /// Processor model, when known.
    pub cpu: Option<String>,
    /// Where the graph came from (in-process, a database, a server).
    pub reachability: String,
    /// The seeds.
    pub seeds: Range<u64>,
    /// Threads per mode.
    pub jobs: usize,
    /// This folder's share of the seeds ([`Shard::WHOLE`] for a whole or merged bench).
    pub shard: Shard,
    /// Whether every rlgp run started from the graph as built.
    pub fresh_graph: bool,
    /// The command line that regenerates the bench.
    pub command: String,
    /// The folder it ran in.
    pub cwd: String,
}

/// `summary.md`: the scenario, date, machine, command line, the table and how to read it.
pub fn summary_markdown(
    ctx: &SummaryContext,
    summaries: &[ModeSummary],
    paired: Option<&Paired>,
) -> String {
    let seeds = &ctx.seeds;
    let mut out = format!("# lgp bench: {}\n\n", ctx.scenario);
    out.push_str(&format!(
        "- scenario: `{}` ({})\n",
        ctx.scenario_file, ctx.scenario
    ));
    out.push_str(&format!("- date: {}\n", ctx.date));
    out.push_str(&format!(
        "- machine: nproc {}{}\n",
        ctx.nproc,
        ctx.cpu
            .as_ref()
            .map_or_else(String::new, |c| format!(", {c}"))
    ));
    if ctx.shard == Shard::WHOLE {
        out.push_str(&format!(
            "- runs: {} per mode, seeds {}..={}, jobs {}\n",
            seeds.end - seeds.start,
            seeds.start,
            seeds.end.saturating_sub(1),
            ctx.jobs
        ));
    } else {
        out.push_str(&format!(
            "- runs: shard {} (every {}th seed from position {}): {} of the {} per mode of \
             seeds {}..={}, jobs {}\n",
            ctx.shard,
            ctx.shard.count,
            ctx.shard.index,
            ctx.shard.share(seeds.end - seeds.start),
            seeds.end - seeds.start,
            seeds.start,
            seeds.end.saturating_sub(1),
            ctx.jobs
        ));
    }
    out.push_str(&format!("- reachability graph: {}\n", ctx.reachability));
    out.push_str(&format!(
        "- regenerate (in `{}`): `{}`\n\n",
        ctx.cwd, ctx.command
    ));
    out.push_str(&summary_table(summaries));
    out.push_str(
        "\nPlanning time is the planner's wall time over all runs of a mode, failed ones \
         included (task generation excluded; a run whose task could not be generated has no \
         time). Path length (the base's xy path) and steps are means over successful runs. \
         p95 interpolates linearly between closest ranks.",
    );
    if ctx.fresh_graph {
        out.push_str(
            " Every rlgp run started from the graph as built, with an empty library: runs do \
             not depend on each other, so their order, jobs and shards do not change them",
        );
    } else {
        out.push_str(
            " The graph is shared by all runs and repaired as they query it, so later seeds \
             benefit from earlier ones",
        );
    }
    if ctx.jobs > 1 && !ctx.fresh_graph {
        out.push_str(
            "; with more than one job, rlgp results can depend on the order in which the \
             threads repaired the shared graph, and times include contention for it and for \
             the cores",
        );
    }
    out.push_str(".\n");
    if let Some(p) = paired {
        out.push_str(&format!(
            "\n## {} against {}, seed by seed\n\n",
            p.mode, p.against
        ));
        out.push_str(&paired_markdown(p));
    }
    out.push_str("\nPer-run figures: `runs.csv` / `runs.json`; picture: `bench.svg`.\n");
    out
}

/// The bars of one panel: per mode, the bar's height and its whisker (low, high), or `None`
/// when the mode has no value.
type Bars = Vec<Option<(f64, f64, f64)>>;

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    unit: &str,
    modes: &[String],
    bars: &Bars,
    fixed_top: Option<f64>,
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("{title}: {e}");
    const COLOURS: [RGBColor; 4] = [
        RGBColor(0x2b, 0x6c, 0xb0),
        RGBColor(0xc0, 0x55, 0x2b),
        RGBColor(0x3c, 0x9a, 0x5f),
        RGBColor(0x7a, 0x5c, 0xa8),
    ];
    let highest = bars
        .iter()
        .flatten()
        .map(|&(v, _, hi)| v.max(hi))
        .fold(0.0_f64, f64::max);
    let top = fixed_top.unwrap_or(if highest > 0.0 { highest * 1.2 } else { 1.0 });
    let n = modes.len().max(1);
    // Integer ranges are inclusive in plotters: segments 0..=n-1, one per mode.
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d((0..n - 1).into_segmented(), 0.0..top)
        .map_err(err)?;
    let label = |v: &SegmentValue<usize>| match v {
        SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => {
            modes.get(*i).cloned().unwrap_or_default()
        }
        SegmentValue::Last => String::new(),
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n)
        .x_label_formatter(&label)
        .y_label_formatter(&|y: &f64| format_value(*y))
        .y_desc(unit)
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 13))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(err)?;
    let above =
        TextStyle::from(("sans-serif", 13).into_font()).pos(Pos::new(HPos::Center, VPos::Bottom));
    for (i, bar) in bars.iter().enumerate() {
        // A mode keeps its colour whatever the order of --modes.
        let colour = match modes.get(i).map(String::as_str) {
            Some("rlgp") => COLOURS[0],
            Some("baseline") => COLOURS[1],
            _ => COLOURS[(i + 2) % COLOURS.len()],
        };
        let Some((v, lo, hi)) = *bar else {
            chart
                .draw_series(std::iter::once(Text::new(
                    "no value",
                    (SegmentValue::CenterOf(i), 0.05 * top),
                    above.clone(),
                )))
                .map_err(err)?;
            continue;
        };
        let mut rect = Rectangle::new(
            [
                (SegmentValue::Exact(i), 0.0),
                (SegmentValue::Exact(i + 1), v),
            ],
            colour.mix(0.75).filled(),
        );
        rect.set_margin(0, 0, 18, 18);
        chart.draw_series(std::iter::once(rect)).map_err(err)?;
        let x = SegmentValue::CenterOf(i);
        let line = BLACK.stroke_width(2);
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(x.clone(), lo), (x.clone(), hi)],
                line,
            )))
            .map_err(err)?;
        for y in [lo, hi] {
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at((x.clone(), y))
                        + PathElement::new(vec![(-8, 0), (8, 0)], line),
                ))
                .map_err(err)?;
        }
        chart
            .draw_series(std::iter::once(Text::new(
                format_value(v),
                (x.clone(), hi.max(v) + 0.02 * top),
                above.clone(),
            )))
            .map_err(err)?;
    }
    Ok(())
}

/// A bar's value or an axis tick: three significant digits at most, no trailing zeros.
fn format_value(v: f64) -> String {
    let text = if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    };
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

/// `bench.svg`: per mode, planning time and path length (bar: median; whisker: 25th to 75th
/// percentile) and success rate (whisker: Wilson 95 % interval). Text uses the generic
/// `sans-serif` family, so any SVG renderer can draw it without particular fonts.
///
/// # Errors
/// What failed while drawing.
pub fn bench_svg(summaries: &[ModeSummary], title: &str) -> Result<String, String> {
    let modes: Vec<String> = summaries.iter().map(|s| s.mode.clone()).collect();
    let quartiles = |s: Option<&Spread>| s.map(|s| (s.median, s.p25, s.p75));
    let time: Bars = summaries
        .iter()
        .map(|s| quartiles(s.planning_time_s.as_ref()))
        .collect();
    let length: Bars = summaries
        .iter()
        .map(|s| quartiles(s.path_length_m.as_ref()))
        .collect();
    let success: Bars = summaries
        .iter()
        .map(|s| {
            s.success_interval
                .map(|(lo, hi)| (100.0 * s.success_rate, 100.0 * lo, 100.0 * hi))
        })
        .collect();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (960, 400)).into_drawing_area();
        let err = |e: DrawingAreaErrorKind<std::io::Error>| e.to_string();
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(title, ("sans-serif", 20)).map_err(err)?;
        let (body, foot) = root.split_vertically(360 - 30);
        let panels = body.split_evenly((1, 3));
        draw_panel(
            &panels[0],
            "planning time (all runs)",
            "seconds",
            &modes,
            &time,
            None,
        )?;
        draw_panel(
            &panels[1],
            "path length (successful runs)",
            "metres",
            &modes,
            &length,
            None,
        )?;
        draw_panel(
            &panels[2],
            "success rate",
            "percent",
            &modes,
            &success,
            Some(115.0),
        )?;
        foot.draw(&Text::new(
            "bars: median (success: rate); whiskers: 25th-75th percentile (success: Wilson 95 % interval)",
            (12, 8),
            ("sans-serif", 13).into_font(),
        ))
        .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Quotes a command-line argument for a POSIX shell when it needs quoting.
pub fn shell_quote(arg: &str) -> String {
    let plain = !arg.is_empty()
        && arg
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-./,:=@%+".contains(c));
    if plain {
        arg.to_string()
    } else {
        format!("'{}'", arg.replace('\'', "'\\''"))
    }
}

/// A command line from its arguments, quoted for a POSIX shell.
pub fn command_line<S: AsRef<str>>(args: &[S]) -> String {
    args.iter()
        .map(|a| shell_quote(a.as_ref()))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `YYYY-MM-DD HH:MM UTC` of seconds since the Unix epoch.
pub fn utc_timestamp(unix_seconds: u64) -> String {
    let days = (unix_seconds / 86_400) as i64;
    let rest = unix_seconds % 86_400;
    // Days to the civil date (proleptic Gregorian), after H. Hinnant's `civil_from_days`.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02} UTC",
        rest / 3600,
        rest % 3600 / 60
    )
}

/// The files a bench wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Written {
    /// `runs.csv`.
    pub csv: PathBuf,
    /// `runs.json`.
    pub json: PathBuf,
    /// `summary.md`.
    pub summary: PathBuf,
    /// `bench.svg`.
    pub svg: PathBuf,
}

/// `runs.csv` as text: a header of [`COLUMNS`], one row per run, quoted where needed.
///
/// # Errors
/// What the CSV writer reported.
pub fn runs_csv(rows: &[Row]) -> Result<String, String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    if rows.is_empty() {
        w.write_record(COLUMNS).map_err(|e| e.to_string())?;
    }
    for r in rows {
        w.serialize(r)
            .map_err(|e| format!("seed {}: {e}", r.seed))?;
    }
    let bytes = w.into_inner().map_err(|e| e.to_string())?;
    String::from_utf8(bytes).map_err(|e| e.to_string())
}

/// Writes `runs.csv`, `runs.json`, `summary.md` and `bench.svg` into `dir` (created if
/// missing).
///
/// # Errors
/// [`BenchError::Write`] naming the file.
pub fn write_outputs(
    dir: &Path,
    rows: &[Row],
    summaries: &[ModeSummary],
    paired: Option<&Paired>,
    ctx: &SummaryContext,
) -> Result<Written, BenchError> {
    let fail = |path: &Path, message: String| BenchError::Write {
        path: path.to_path_buf(),
        message,
    };
    std::fs::create_dir_all(dir).map_err(|e| fail(dir, e.to_string()))?;
    let written = Written {
        csv: dir.join("runs.csv"),
        json: dir.join("runs.json"),
        summary: dir.join("summary.md"),
        svg: dir.join("bench.svg"),
    };
    let write = |path: &Path, text: Result<String, String>| {
        let text = text.map_err(|m| fail(path, m))?;
        std::fs::write(path, text).map_err(|e| fail(path, e.to_string()))
    };
    write(&written.csv, runs_csv(rows))?;
    write(
        &written.json,
        serde_json::to_string_pretty(rows)
            .map(|mut s| {
                s.push('\n');
                s
            })
            .map_err(|e| e.to_string()),
    )?;
    write(
        &written.summary,
        Ok(summary_markdown(ctx, summaries, paired)),
    )?;
    let title = format!(
        "{}: {} runs per mode (seeds {}..={})",
        ctx.scenario,
        ctx.seeds.end - ctx.seeds.start,
        ctx.seeds.start,
        ctx.seeds.end.saturating_sub(1)
    );
    write(&written.svg, bench_svg(summaries, &title))?;
    Ok(written)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a failed unwrap is a failed test
mod tests {
    use super::*;

    fn row(mode: Mode, seed: u64, success: bool, time: f64, length: f64) -> Row {
        let mut r = Row::failed("s", mode, seed, "path", "no path".to_string());
        r.success = success;
        r.planning_time_s = Some(time);
        r.path_length_m = length;
        r.steps = if success { 6 } else { 2 };
        if success {
            r.failure_level.clear();
            r.failure_reason.clear();
        }
        r
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn percentiles_of_known_lists() {
        assert_eq!(percentile(&[], 0.5), None);
        assert_eq!(percentile(&[4.0], 0.95), Some(4.0));
        assert_eq!(percentile(&[1.0, 2.0, 3.0], 0.5), Some(2.0));
        assert_eq!(percentile(&[1.0, 2.0, 3.0, 4.0], 0.5), Some(2.5));
        let twenty: Vec<f64> = (1..=20).map(f64::from).collect();
        assert!(close(percentile(&twenty, 0.95).unwrap(), 19.05));
        assert!(close(percentile(&twenty, 0.25).unwrap(), 5.75));
        assert_eq!(percentile(&twenty, 0.0), Some(1.0));
        assert_eq!(percentile(&twenty, 1.0), Some(20.0));
        let hundred: Vec<f64> = (1..=100).map(f64::from).collect();
        assert!(close(percentile(&hundred, 0.95).unwrap(), 95.05));
    }

    #[test]
    fn spread_sorts_and_skips_non_finite_values() {
        let s = spread(&[5.0, 1.0, f64::NAN, 3.0, 2.0, 4.0]).unwrap();
        assert_eq!(s.n, 5);
        assert_eq!((s.min, s.median, s.max), (1.0, 3.0, 5.0));
        assert!(close(s.mean, 3.0));
        assert!(close(s.p25, 2.0) && close(s.p75, 4.0));
        assert!(close(s.p95, 4.8));
        assert_eq!(spread(&[]), None);
        assert_eq!(spread(&[f64::INFINITY]), None);
    }

    #[test]
    fn wilson_interval_of_known_rates() {
        assert_eq!(wilson_interval(0, 0), None);
        let (lo, hi) = wilson_interval(5, 10).unwrap();
        assert!(
            (lo - 0.2366).abs() < 1e-4 && (hi - 0.7634).abs() < 1e-4,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson_interval(10, 10).unwrap();
        assert!((lo - 0.7225).abs() < 1e-4 && close(hi, 1.0), "{lo} {hi}");
        let (lo, hi) = wilson_interval(0, 20).unwrap();
        assert!(close(lo, 0.0) && hi > 0.1 && hi < 0.2, "{lo} {hi}");
    }

    #[test]
    fn modes_parse_and_bad_ones_are_named() {
        assert_eq!(
            parse_modes("rlgp,baseline").unwrap(),
            vec![Mode::Rlgp, Mode::Baseline]
        );
        assert_eq!(parse_modes(" baseline ").unwrap(), vec![Mode::Baseline]);
        let e = parse_modes("rlgp,fast").unwrap_err().to_string();
        assert!(
            e.contains("'fast'") && e.contains("rlgp or baseline"),
            "{e}"
        );
        let e = parse_modes("rlgp,,baseline").unwrap_err().to_string();
        assert!(e.contains("empty entry"), "{e}");
        let e = parse_modes("rlgp,rlgp").unwrap_err().to_string();
        assert!(e.contains("'rlgp'") && e.contains("twice"), "{e}");
    }

    #[test]
    fn seeds_are_checked() {
        assert_eq!(seeds(1, 100).unwrap(), 1..101);
        assert!(seeds(1, 0).unwrap_err().to_string().contains("--runs"));
        assert!(seeds(u64::MAX, 1).is_err());
    }

    #[test]
    fn summary_over_all_runs_and_successful_ones() {
        let rows = vec![
            row(Mode::Rlgp, 1, true, 1.0, 2.0),
            row(Mode::Rlgp, 2, true, 3.0, 4.0),
            row(Mode::Rlgp, 3, false, 8.0, 9.0),
            Row::failed("s", Mode::Rlgp, 4, TASK_FAILURE, "no placement".to_string()),
            row(Mode::Baseline, 1, false, 2.0, 0.0),
        ];
        let s = summarise(&rows, &[Mode::Rlgp, Mode::Baseline]);
        assert_eq!(s.len(), 2);
        let r = &s[0];
        assert_eq!((r.mode.as_str(), r.runs, r.successes), ("rlgp", 4, 2));
        assert!(close(r.success_rate, 0.5));
        // Time over the three runs that planned (failed one included), not the task failure.
        let t = r.planning_time_s.unwrap();
        assert_eq!((t.n, t.median), (3, 3.0));
        assert!(close(t.mean, 4.0));
        // Path length and steps over the successful runs only.
        let p = r.path_length_m.unwrap();
        assert_eq!(p.n, 2);
        assert!(close(p.mean, 3.0));
        assert_eq!(r.steps_mean, Some(6.0));
        let b = &s[1];
        assert_eq!(
            (b.runs, b.successes, b.path_length_m, b.steps_mean),
            (1, 0, None, None)
        );
        let table = summary_table(&s);
        assert!(
            table.contains("| rlgp | 4 | 50.0 % (2/4) | 3.000 | 4.000 |"),
            "{table}"
        );
        assert!(
            table.contains("| baseline | 1 | 0.0 % (0/1) | 2.000 |"),
            "{table}"
        );
        assert!(table.trim_end().ends_with("| - | - |"), "{table}");
    }

    #[test]
    fn csv_has_the_columns_and_quotes_reasons() {
        let mut r = row(Mode::Baseline, 7, false, 1.5, 0.25);
        r.failure_reason = "pick(a, table): \"out of reach\",\nby 3 cm".to_string();
        let t = Row::failed(
            "s",
            Mode::Rlgp,
            8,
            TASK_FAILURE,
            "seed 8: no room".to_string(),
        );
        let text = runs_csv(&[r.clone(), t]).unwrap();
        let mut reader = csv::Reader::from_reader(text.as_bytes());
        let header: Vec<String> = reader
            .headers()
            .unwrap()
            .iter()
            .map(str::to_string)
            .collect();
        assert_eq!(header, COLUMNS);
        let records: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
        assert_eq!(records.len(), 2);
        assert_eq!(&records[0][2], "7");
        assert_eq!(&records[0][3], "false");
        assert_eq!(&records[0][21], r.failure_reason.as_str());
        // No planning time for a task that could not be generated.
        assert_eq!(&records[1][4], "");
        assert_eq!(&records[1][20], TASK_FAILURE);
        let empty = runs_csv(&[]).unwrap();
        assert_eq!(empty.trim_end(), COLUMNS.join(","));
    }

    #[test]
    fn shell_quoting_and_dates() {
        assert_eq!(shell_quote("--runs"), "--runs");
        assert_eq!(
            shell_quote("scenarios/pick_place.toml"),
            "scenarios/pick_place.toml"
        );
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
        assert_eq!(
            command_line(&["lgp", "bench", "--out", "my dir"]),
            "lgp bench --out 'my dir'"
        );
        assert_eq!(utc_timestamp(0), "1970-01-01 00:00 UTC");
        assert_eq!(
            utc_timestamp(951_782_400 + 3_600 + 120),
            "2000-02-29 01:02 UTC"
        );
        assert_eq!(utc_timestamp(1_767_225_599), "2025-12-31 23:59 UTC");
    }

    #[test]
    fn svg_and_summary_have_every_mode() {
        let rows = vec![
            row(Mode::Rlgp, 1, true, 1.0, 2.0),
            row(Mode::Rlgp, 2, true, 3.0, 4.0),
            row(Mode::Baseline, 1, false, 2.0, 0.0),
        ];
        let s = summarise(&rows, &[Mode::Rlgp, Mode::Baseline]);
        let svg = bench_svg(&s, "test").unwrap();
        assert!(
            svg.starts_with("<svg") || svg.starts_with("<?xml"),
            "{}",
            &svg[..40]
        );
        assert!(svg.trim_end().ends_with("</svg>"));
        for word in [
            "rlgp",
            "baseline",
            "planning time",
            "success rate",
            "no value",
        ] {
            assert!(svg.contains(word), "{word} missing");
        }
        let ctx = SummaryContext {
            scenario_file: "scenarios/x.toml".to_string(),
            scenario: "x".to_string(),
            date: utc_timestamp(0),
            nproc: 2,
            cpu: None,
            reachability: "in-process".to_string(),
            seeds: 1..3,
            jobs: 2,
            shard: Shard::WHOLE,
            fresh_graph: false,
            command: "lgp bench --scenario scenarios/x.toml --runs 2 --out o".to_string(),
            cwd: "/repo".to_string(),
        };
        let md = summary_markdown(&ctx, &s, None);
        assert!(md.contains("seeds 1..=2, jobs 2"), "{md}");
        assert!(!md.contains("seed by seed"), "{md}");
        let p = paired(&rows, Mode::Rlgp, Mode::Baseline).unwrap();
        let md = summary_markdown(&ctx, &s, Some(&p));
        assert!(
            md.contains("## rlgp against baseline, seed by seed"),
            "{md}"
        );
        assert!(md.contains(&paired_markdown(&p)), "{md}");
        assert!(md.contains("nproc 2"));
        assert!(md.contains("`lgp bench --scenario scenarios/x.toml --runs 2 --out o`"));
        assert!(md.contains("order in which the threads repaired"));
        assert!(md.contains("shared by all runs"));
        assert!(md.contains(&summary_table(&s)));
        // A shard of a bench whose runs each start from the graph as built.
        let shard = SummaryContext {
            shard: Shard { index: 1, count: 2 },
            fresh_graph: true,
            ..ctx
        };
        let md = summary_markdown(&shard, &s, None);
        assert!(
            md.contains("shard 1/2") && md.contains("1 of the 2 per mode"),
            "{md}"
        );
        assert!(md.contains("started from the graph as built"), "{md}");
        assert!(
            !md.contains("shared by all runs") && !md.contains("order in which"),
            "{md}"
        );
    }

    #[test]
    fn modes_are_compared_seed_by_seed() {
        let rows = vec![
            row(Mode::Rlgp, 1, true, 1.0, 1.0),
            row(Mode::Baseline, 1, true, 2.0, 1.5),
            // Within a millimetre: equal.
            row(Mode::Rlgp, 2, true, 3.0, 2.0),
            row(Mode::Baseline, 2, true, 1.0, 2.0005),
            row(Mode::Rlgp, 3, true, 1.0, 3.0),
            row(Mode::Baseline, 3, true, 4.0, 2.0),
            // Verified by one mode only: counted, not compared.
            row(Mode::Rlgp, 4, true, 1.0, 9.0),
            row(Mode::Baseline, 4, false, 1.0, 0.1),
            row(Mode::Rlgp, 5, false, 1.0, 0.1),
            row(Mode::Baseline, 5, true, 1.0, 9.0),
            row(Mode::Rlgp, 6, false, 1.0, 0.1),
            row(Mode::Baseline, 6, false, 1.0, 0.1),
        ];
        let p = paired(&rows, Mode::Rlgp, Mode::Baseline).unwrap();
        assert_eq!((p.mode.as_str(), p.against.as_str()), ("rlgp", "baseline"));
        assert_eq!((p.both, p.only_mode, p.only_against), (3, 1, 1));
        assert_eq!((p.shorter, p.equal, p.longer), (1, 1, 1));
        let d = p.path_difference_m.unwrap();
        assert_eq!(d.n, 3);
        assert!(close(d.median, -0.0005), "{d:?}");
        assert!(close(d.mean, (-0.5 - 0.0005 + 1.0) / 3.0), "{d:?}");
        let (lo, hi) = p.mean_interval_m.unwrap();
        assert!(lo <= d.mean && d.mean <= hi, "{lo} {hi}");
        assert!(lo >= d.min && hi <= d.max && lo < hi, "{lo} {hi}");
        // Time ratios 0.5, 3 and 0.25: median 0.5.
        assert!(close(p.time_ratio_median.unwrap(), 0.5));
        // The other way round, every sign turns.
        let q = paired(&rows, Mode::Baseline, Mode::Rlgp).unwrap();
        assert_eq!((q.shorter, q.equal, q.longer), (1, 1, 1));
        assert!(close(q.path_difference_m.unwrap().mean, -d.mean));
        let line = paired_line(&p);
        assert!(
            line.contains(
                "on the 3 both verified: base path shorter on 1, equal on 1, longer on 1"
            ),
            "{line}"
        );
        let md = paired_markdown(&p);
        assert!(
            md.contains("| seed by seed | 3 | 1 | 1 | 1 / 1 / 1 | -0.001 | +0.166 |"),
            "{md}"
        );
        // A mode without runs has nothing to compare.
        let only: Vec<Row> = rows.iter().filter(|r| r.mode == "rlgp").cloned().collect();
        assert_eq!(paired(&only, Mode::Rlgp, Mode::Baseline), None);
        // No seed verified in both: counts but no difference.
        let apart = vec![
            row(Mode::Rlgp, 1, true, 1.0, 1.0),
            row(Mode::Baseline, 1, false, 1.0, 0.0),
        ];
        let p = paired(&apart, Mode::Rlgp, Mode::Baseline).unwrap();
        assert_eq!(
            (p.both, p.only_mode, p.path_difference_m, p.mean_interval_m),
            (0, 1, None, None)
        );
        assert!(
            paired_line(&p).contains("no seed verified in both modes"),
            "{}",
            paired_line(&p)
        );
    }

    #[test]
    fn bootstrap_interval_is_repeatable_and_narrows() {
        assert_eq!(bootstrap_mean_interval(&[]), None);
        assert_eq!(bootstrap_mean_interval(&[0.25; 7]), Some((0.25, 0.25)));
        let v: Vec<f64> = (0..40).map(|i| f64::from(i % 5) - 2.0).collect();
        let a = bootstrap_mean_interval(&v).unwrap();
        assert_eq!(Some(a), bootstrap_mean_interval(&v));
        // Mean 0, standard error about 0.22: the interval holds 0 and is about +-0.44 wide.
        assert!(a.0 < 0.0 && a.1 > 0.0 && a.0 > -0.7 && a.1 < 0.7, "{a:?}");
        let many: Vec<f64> = v.iter().cycle().take(400).copied().collect();
        let b = bootstrap_mean_interval(&many).unwrap();
        assert!(b.1 - b.0 < 0.5 * (a.1 - a.0), "{a:?} {b:?}");
    }

    #[test]
    fn one_mode_draws_and_values_are_short() {
        let s = summarise(&[row(Mode::Baseline, 3, true, 0.5, 1.0)], &[Mode::Baseline]);
        let svg = bench_svg(&s, "one").unwrap();
        assert!(svg.contains("baseline") && !svg.contains("rlgp"));
        assert_eq!(format_value(100.0), "100");
        assert_eq!(format_value(80.0), "80");
        assert_eq!(format_value(2.5), "2.5");
        assert_eq!(format_value(1.094), "1.09");
        assert_eq!(format_value(0.0), "0");
        assert_eq!(format_value(12.34), "12.3");
    }
}
