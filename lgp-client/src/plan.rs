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
use crate::verify::{self, VerifyOptions, VerifyReport};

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
    while tried < options.max_candidates {
        let candidate = match search.next_candidate() {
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
        match geometric(task, &candidate, &q0, oracle, options) {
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
) -> Result<(Trajectory, VerifyReport), GeometricFailure> {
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
    // Level 3 is initialised from the graph's waypoints (rlgp): ask for them first, so that the
    // keyframe guesses are the graph's own configurations at the targets and the waypoints join
    // up with the keyframes.
    let mut state0 = FkState::new(model);
    state0.update(model, q0);
    let ee0 = state0.ee_position(model);
    let mut graph_paths: Vec<Vec<Vec<f64>>> = Vec::with_capacity(c.targets.len());
    for k in 0..c.targets.len() {
        let from = if k == 0 { ee0 } else { c.targets[k - 1] };
        let w = match oracle {
            Some(o) => o
                .waypoints(&from, &c.targets[k])
                .map(|w| w.configurations)
                .unwrap_or_default(),
            None => Vec::new(),
        };
        graph_paths.push(w);
    }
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
    })?;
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
        // The graph path's interior: its ends are the graph's own solutions at the two targets,
        // which the solved keyframes replace.
        let w = &graph_paths[k];
        let waypoints = if w.len() > 2 {
            w[1..w.len() - 1].to_vec()
        } else {
            Vec::new()
        };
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
    let mut solved = optim::optimise_path(&problem, &options.optim);
    if solved.is_err() && problem.phases.iter().any(|p| !p.waypoints.is_empty()) {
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
    })?;
    let report = verify::verify(model, world, &traj, &geometries, &options.verify);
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
