//! The three levels end to end: symbolic search (level 1), keyframes (level 2), full path
//! (level 3), then the independent verifier and the goal check. The first verified plan wins;
//! an infeasible candidate hands over to the next cheapest one.

use std::time::Instant;

use nalgebra::{Isometry3, Point3, Translation3};
use robots::{FkState, IkOptions, IkSolver};
use serde::Serialize;

use crate::optim::{self, KeyframeProblem, KeyframeSpec, OptimOptions, PathPhase, PathProblem};
use crate::oracle::ReachOracle;
use crate::search::{Candidate, Mode, Search};
use crate::task::Task;
use crate::trajectory::{Attachment, PhaseGeometry, PlacedBody, Trajectory};
use crate::verify::{self, SegmentChecker, VerifyOptions, VerifyReport};

/// Planner settings. `Default` gives the documented values.
#[derive(Debug, Clone)]
pub struct PlanOptions {
    /// Heuristic mode.
    pub mode: Mode,
    /// Candidates (action sequences) tried by the geometric levels before giving up (default 8).
    pub max_candidates: usize,
    /// Symbolic nodes expanded at most (default 20 000).
    pub max_expansions: usize,
    /// Accepted end-effector distance to an action's target, metres (default 0.003).
    pub target_tolerance: f64,
    /// Optimiser settings.
    pub optim: OptimOptions,
    /// Verifier settings (1 cm, 1 degree).
    pub verify: VerifyOptions,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            mode: Mode::Rlgp,
            max_candidates: 8,
            max_expansions: 20_000,
            target_tolerance: 0.003,
            optim: OptimOptions::default(),
            verify: VerifyOptions::default(),
        }
    }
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
    /// Of which reached full-path optimisation (level 3); a retry from straight lines counts
    /// within the same candidate.
    pub path_optimisations: usize,
    /// Symbolic nodes expanded.
    pub expanded: usize,
    /// Waypoint paths asked of the graph (level 3, phases whose straight line collides).
    pub waypoint_queries: usize,
    /// Phases whose straight line between keyframes was already collision-free.
    pub straight_phases: usize,
    /// Time in the symbolic search (including its reachability questions), seconds.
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

/// The start configuration: the robot's rest posture with the base at the origin.
pub fn start_configuration(task: &Task) -> Vec<f64> {
    let mut q = task.workspace.model().rest().to_vec();
    for v in q.iter_mut().take(3) {
        *v = 0.0;
    }
    q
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
    let mut geo = GeometricStats::default();
    let mut search_s = 0.0;
    while tried < options.max_candidates {
        let t_search = Instant::now();
        let next = search.next_candidate();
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
        out.actions = candidate
            .actions
            .iter()
            .map(|a| PlanAction {
                name: a.name.clone(),
                args: a.args.clone(),
            })
            .collect();
        match geometric(task, &candidate, &q0, oracle, options, &mut geo) {
            Ok((traj, report)) => {
                out.success = true;
                out.failure = None;
                out.trajectory = Some(traj);
                out.report = Some(report);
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
                out.failure = Some(failure);
                out.trajectory = traj;
                out.report = report;
            }
        }
    }
    out.metrics.candidates_tried = tried;
    out.metrics.search_s = search_s;
    out.metrics.keyframes_s = geo.keyframes_s;
    out.metrics.path_s = geo.path_s;
    out.metrics.verify_s = geo.verify_s;
    out.metrics.waypoint_queries = geo.waypoint_queries;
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

/// Levels 2 and 3 for one candidate, then verification and the goal check.
fn geometric(
    task: &Task,
    c: &Candidate,
    q0: &[f64],
    oracle: Option<&dyn ReachOracle>,
    options: &PlanOptions,
    stats: &mut GeometricStats,
) -> Result<(Trajectory, VerifyReport), GeometricFailure> {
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
    // Initial guesses: IK (with the grasp axis) seeded by the previous guess, so consecutive
    // keyframes stand on the same side of a table unless the target demands otherwise. (Seeding
    // from the graph's configuration at the target was tried: the graph's endpoint solutions
    // may stand anywhere round the target and then pull the keyframes apart.)
    let mut guesses: Vec<Vec<f64>> = Vec::with_capacity(c.targets.len());
    let mut prev = q0.to_vec();
    let mut solver = IkSolver::new(model, world);
    for (k, t) in c.targets.iter().enumerate() {
        let opts = IkOptions {
            seed_configuration: Some(prev.clone()),
            alignment: task
                .grasp
                .map(|(axis, tolerance)| robots::ik::AxisAlignment {
                    ee_axis: nalgebra::Unit::new_normalize(axis),
                    world_axis: -nalgebra::Vector3::z_axis(),
                    tolerance,
                }),
            ..IkOptions::default()
        };
        match solver.solve(t, &opts, k as u64) {
            Ok(s) => {
                prev = s.q.clone();
                guesses.push(s.q);
            }
            Err(e) => {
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
    let mut objects: Vec<(String, Isometry3<f64>)> = task
        .scene
        .objects
        .iter()
        .map(|o| (o.name.clone(), o.world_from_object))
        .collect();
    // Collision exemptions: the object about to be picked during the approach (the gripper
    // closes round it at the keyframe), and the object just placed during the move away from it
    // (the gripper opens round it at the start of the phase); both count again afterwards.
    let geometry_for = |objects: &[(String, Isometry3<f64>)],
                        carried: Option<&Attachment>,
                        skip: &[&str]|
     -> PhaseGeometry {
        PhaseGeometry {
            placed: objects
                .iter()
                .filter(|(n, _)| Some(n.as_str()) != carried.map(|a| a.object.as_str()))
                .filter(|(n, _)| !skip.contains(&n.as_str()))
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
                .collect(),
            attached: carried.cloned(),
        }
    };
    let mut carried: Option<Attachment> = None;
    let mut specs = Vec::with_capacity(c.targets.len());
    {
        let mut objs = objects.clone();
        for (k, a) in c.actions.iter().enumerate() {
            let object = a.args.first().cloned().unwrap_or_default();
            let skip = exempt(c, k);
            let skip: Vec<&str> = skip.iter().map(String::as_str).collect();
            specs.push(KeyframeSpec {
                target: c.targets[k],
                tolerance: options.target_tolerance,
                approach: task
                    .grasp
                    .map(|(axis, tolerance)| robots::ik::AxisAlignment {
                        ee_axis: nalgebra::Unit::new_normalize(axis),
                        world_axis: -nalgebra::Vector3::z_axis(),
                        tolerance,
                    }),
                geometry: geometry_for(&objs, carried.as_ref(), &skip),
                initial: guesses[k].clone(),
            });
            if a.name == "pick" {
                carried = task
                    .scene
                    .objects
                    .iter()
                    .find(|o| o.name == object)
                    .map(|o| Attachment {
                        object: object.clone(),
                        shape: o.shape(),
                        ee_from_object: Isometry3::identity(),
                    });
            } else if a.name == "place" {
                for (n, pose) in &mut objs {
                    if *n == object {
                        *pose = Isometry3::from_parts(
                            Translation3::from(c.targets[k].coords),
                            pose.rotation,
                        );
                    }
                }
                carried = None;
            }
        }
    }
    let kf = optim::optimise_keyframes(
        &KeyframeProblem {
            model,
            world,
            start: q0.to_vec(),
            keyframes: specs,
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
    let kf = kf?;
    let t_path = Instant::now();
    // Phase geometry with the true grasps (from the solved pick keyframes).
    let mut state = FkState::new(model);
    let mut phases: Vec<PathPhase> = Vec::with_capacity(c.actions.len());
    let mut geometries: Vec<PhaseGeometry> = Vec::with_capacity(c.actions.len() + 1);
    let mut carried: Option<Attachment> = None;
    for (k, a) in c.actions.iter().enumerate() {
        let object = a.args.first().cloned().unwrap_or_default();
        let skip = exempt(c, k);
        let skip: Vec<&str> = skip.iter().map(String::as_str).collect();
        let geometry = geometry_for(&objects, carried.as_ref(), &skip);
        let from_q = if k == 0 {
            q0
        } else {
            &kf.configurations[k - 1]
        };
        let from_ee = if k == 0 { ee0 } else { c.targets[k - 1] };
        let waypoints = initial_waypoints(
            task,
            oracle,
            &geometry,
            (from_q, &kf.configurations[k]),
            (&from_ee, &c.targets[k]),
            &options.verify,
            stats,
        );
        phases.push(PathPhase {
            geometry: geometry.clone(),
            waypoints,
        });
        geometries.push(geometry);
        state.update(model, &kf.configurations[k]);
        let ee = state.ee_pose(model);
        if a.name == "pick" {
            if let Some((_, pose)) = objects.iter().find(|(n, _)| *n == object)
                && let Some(o) = task.scene.objects.iter().find(|o| o.name == object)
            {
                carried = Some(Attachment {
                    object: object.clone(),
                    shape: o.shape(),
                    ee_from_object: ee.inverse() * pose,
                });
            }
        } else if a.name == "place" {
            if let Some(att) = &carried {
                let placed = ee * att.ee_from_object;
                for (n, pose) in &mut objects {
                    if *n == object {
                        *pose = placed;
                    }
                }
            }
            carried = None;
        }
    }
    // The verifier checks one geometry per trajectory phase; the optimiser's phases end at the
    // keyframes, so the last geometry (after the last action) is not needed.
    let mut problem = PathProblem {
        model,
        world,
        start: q0.to_vec(),
        keyframes: kf.configurations.clone(),
        phases,
    };
    stats.path_optimisations += 1;
    let mut solved = optim::optimise_path(&problem, &options.optim);
    let graph_initialised = problem.phases.iter().any(|p| !p.waypoints.is_empty());
    if solved.is_err() && graph_initialised {
        // The graph's waypoints join the keyframes only approximately; when the path cannot be
        // made collision-free from them, try straight lines before giving up the candidate.
        tracing::info!("path from the graph's waypoints failed; retrying from straight lines");
        for p in &mut problem.phases {
            p.waypoints.clear();
        }
        solved = optim::optimise_path(&problem, &options.optim);
    }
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
    if let Err(reason) = goal_holds(task, &objects) {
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
    Ok((traj, report))
}

/// Counters and timings of the geometric levels (plan.json `metrics`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct GeometricStats {
    waypoint_queries: usize,
    path_optimisations: usize,
    straight_phases: usize,
    keyframes_s: f64,
    path_s: f64,
    verify_s: f64,
}

/// The initial path of one phase, from `q.0` to `q.1` (end-effector targets `ee`): nothing (a
/// straight line) when the straight line is already collision-free; otherwise, in rlgp mode,
/// the graph's waypoints between the two targets, shortcut greedily so the path leaves each
/// point for the farthest later one it can reach in a straight line. The shortcut also joins
/// the solved keyframes to the graph path where they can see it, instead of at the graph's own
/// endpoint solutions, which may stand on another side of a table.
fn initial_waypoints(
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
    if checker.free(q.0, q.1) {
        stats.straight_phases += 1;
        return Vec::new();
    }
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

/// Objects exempt from collisions in the phase that ends at action `k`: the object action `k`
/// picks, and the object action `k - 1` placed.
fn exempt(c: &Candidate, k: usize) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(a) = c.actions.get(k)
        && a.name == "pick"
        && let Some(o) = a.args.first()
    {
        out.push(o.clone());
    }
    if k > 0
        && let Some(a) = c.actions.get(k - 1)
        && a.name == "place"
        && let Some(o) = a.args.first()
    {
        out.push(o.clone());
    }
    out
}

/// Checks the goal's `(on o s)` facts against where the objects ended: the object's centre
/// over the support's footprint and its bottom within 2 cm of the support's top.
fn goal_holds(task: &Task, objects: &[(String, Isometry3<f64>)]) -> Result<(), String> {
    for f in &task.problem.goal.positive {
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
