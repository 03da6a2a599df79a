//! Level 3: the full path through the solved keyframes, phase by phase.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use robots::{ProximityOther, RobotModel};

use super::collide::{Collider, Contact, Need, PhaseScene, Relaxed, pieces};
use super::sqp::{self, Nlp, Objective, QuadCost, Rows};
use super::{
    OptimFailure, OptimOptions, PathProblem, check_options, check_q, trust_scale, unwrap_yaw,
    weights,
};
use crate::trajectory::Trajectory;

/// Optimises the full path of `problem` (see the [module docs](super)).
///
/// Each phase starts from its initial guess (the caller's waypoints resampled by arc length in
/// joint space, or a straight line), is solved by the SQP, then checked densely between its
/// points and refined when a segment collides. Phases are independent and run in parallel when
/// [`OptimOptions::parallel`] is set.
///
/// # Errors
/// [`OptimFailure::Phase`] naming the first failing phase (0-based) and the step and pair of its
/// worst remaining violation; [`OptimFailure::Invalid`] for malformed input.
pub fn optimise_path(
    problem: &PathProblem<'_>,
    options: &OptimOptions,
) -> Result<Trajectory, OptimFailure> {
    let all: Vec<usize> = (0..problem.phases.len()).collect();
    let mut phases = Vec::with_capacity(all.len());
    for r in optimise_phases(problem, options, &all)? {
        phases.push(r?);
    }
    Ok(assemble(problem.model, &problem.start, phases))
}

/// Optimises only the phases `only` of `problem` (each as [`optimise_path`] does), returning
/// each one's points or failure in the order asked. A caller that changes the initial guess of
/// a failed phase re-solves just that phase, then joins the phases with [`assemble_path`].
///
/// # Errors
/// [`OptimFailure::Invalid`] for malformed input or a phase index out of range.
pub fn optimise_phases(
    problem: &PathProblem<'_>,
    options: &OptimOptions,
    only: &[usize],
) -> Result<Vec<PhaseResult>, OptimFailure> {
    if let Some(&k) = only.iter().find(|&&k| k >= problem.phases.len()) {
        return Err(OptimFailure::Invalid(format!(
            "phase {k} asked, the problem has {}",
            problem.phases.len()
        )));
    }
    let setups = prepare(problem, options)?;
    let model = problem.model;
    let count = only.len();
    let results: Vec<Mutex<Option<PhaseResult>>> = (0..count).map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    let work = || {
        let mut collider = Collider::new(model);
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            if i >= count {
                break;
            }
            let k = only[i];
            let r = solve_phase(&mut collider, &setups[k], k, options);
            if let Ok(mut slot) = results[i].lock() {
                *slot = Some(r);
            }
        }
    };
    let threads = if options.parallel {
        std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(count)
    } else {
        1
    };
    if threads > 1 {
        std::thread::scope(|s| {
            for _ in 0..threads {
                s.spawn(work);
            }
        });
    } else {
        work();
    }
    Ok(results
        .into_iter()
        .zip(only)
        .map(|(slot, &k)| {
            slot.into_inner().ok().flatten().unwrap_or_else(|| {
                Err(OptimFailure::Phase {
                    phase: k,
                    step: 0,
                    reason: "the phase solver did not finish".into(),
                })
            })
        })
        .collect())
}

/// Joins solved phases (each from its start to its keyframe) into one trajectory, yaw wrapped.
pub fn assemble_path(model: &RobotModel, start: &[f64], phases: Vec<Vec<Vec<f64>>>) -> Trajectory {
    assemble(model, start, phases)
}

/// The initial guess [`optimise_path`] starts from, as a trajectory (the baseline: waypoints
/// resampled by arc length, or straight lines), with the initial number of steps per phase.
///
/// # Errors
/// [`OptimFailure::Invalid`] for malformed input.
pub fn initial_path(
    problem: &PathProblem<'_>,
    options: &OptimOptions,
) -> Result<Trajectory, OptimFailure> {
    let setups = prepare(problem, options)?;
    let phases = setups.into_iter().map(|s| s.initial).collect();
    Ok(assemble(problem.model, &problem.start, phases))
}

/// Smoothness cost of a trajectory, as the path optimiser defines it: per phase of `T` segments,
/// taken as unit duration, `T sum |dq|^2_W + w_a T^3 sum |ddq|^2_W` (differences with yaw on the
/// circle). A straight phase at constant speed costs its squared weighted length, whatever `T`.
pub fn path_cost(model: &RobotModel, trajectory: &Trajectory, options: &OptimOptions) -> f64 {
    let w = weights(model, options);
    let n = model.dof();
    let mut total = 0.0;
    for k in 0..trajectory.phase_starts.len() {
        let Some((a, b)) = trajectory.phase_range(k) else {
            continue;
        };
        if b <= a || b >= trajectory.points.len() {
            continue;
        }
        let t = (b - a) as f64;
        let mut prev: Option<Vec<f64>> = None;
        let mut diff = vec![0.0; n];
        for i in a..b {
            model.difference(&trajectory.points[i], &trajectory.points[i + 1], &mut diff);
            total += t * diff.iter().zip(&w).map(|(d, w)| w * d * d).sum::<f64>();
            if let Some(p) = &prev {
                total += options.acceleration_weight
                    * t.powi(3)
                    * diff
                        .iter()
                        .zip(p)
                        .zip(&w)
                        .map(|((d, p), w)| w * (d - p) * (d - p))
                        .sum::<f64>();
            }
            prev = Some(diff.clone());
        }
    }
    total
}

/// The points of one solved phase, or why it failed.
/// One phase's points (from its start to its keyframe), or why it failed.
pub type PhaseResult = Result<Vec<Vec<f64>>, OptimFailure>;

/// Everything one phase needs.
struct PhaseSetup {
    scene: PhaseScene,
    /// Kept as given (see [`super::PathPhase::fixed`]).
    fixed: bool,
    /// Initial guess: `T + 1` points, the ends fixed, yaw unwrapped along the phase.
    initial: Vec<Vec<f64>>,
}

fn prepare(
    problem: &PathProblem<'_>,
    options: &OptimOptions,
) -> Result<Vec<PhaseSetup>, OptimFailure> {
    check_options(options)?;
    let model = problem.model;
    check_q(model, &problem.start, "start configuration")?;
    if problem.phases.len() != problem.keyframes.len() {
        return Err(OptimFailure::Invalid(format!(
            "{} phases for {} keyframes (one phase ends at each keyframe)",
            problem.phases.len(),
            problem.keyframes.len()
        )));
    }
    let w = weights(model, options);
    let mut setups = Vec::with_capacity(problem.phases.len());
    for (k, (phase, kf)) in problem.phases.iter().zip(&problem.keyframes).enumerate() {
        check_q(model, kf, &format!("keyframe {k}"))?;
        for (i, wp) in phase.waypoints.iter().enumerate() {
            check_q(model, wp, &format!("phase {k} waypoint {i}"))?;
        }
        let scene = PhaseScene::new(problem.world, &phase.geometry, model)
            .map_err(|m| OptimFailure::Invalid(format!("phase {k}: {m}")))?;
        let a = if k == 0 {
            &problem.start
        } else {
            &problem.keyframes[k - 1]
        };
        if phase.fixed {
            let ok = |p: Option<&Vec<f64>>, q: &[f64]| {
                p.is_some_and(|p| {
                    let mut d = vec![0.0; q.len()];
                    model.difference(p, q, &mut d);
                    d.iter().all(|v| v.abs() <= 1e-9)
                })
            };
            if !ok(phase.waypoints.first(), a) || !ok(phase.waypoints.last(), kf) {
                return Err(OptimFailure::Invalid(format!(
                    "phase {k} is fixed, but its {} points do not run from its start to its \
                     keyframe",
                    phase.waypoints.len()
                )));
            }
            let mut initial: Vec<Vec<f64>> = Vec::with_capacity(phase.waypoints.len());
            for wp in &phase.waypoints {
                let prev = initial.last().map_or(a[2], |p: &Vec<f64>| p[2]);
                initial.push(unwrap_yaw(wp, prev));
            }
            setups.push(PhaseSetup {
                scene,
                fixed: true,
                initial,
            });
            continue;
        }
        // Polyline a -> waypoints -> b, yaw unwrapped along it; waypoints clamped into limits.
        let mut poly: Vec<Vec<f64>> = vec![a.clone()];
        for wp in phase.waypoints.iter().chain(std::iter::once(kf)) {
            let clamped: Vec<f64> = wp
                .iter()
                .zip(model.limits())
                .map(|(v, l)| l.clamp(*v))
                .collect();
            let prev = poly[poly.len() - 1][2];
            poly.push(unwrap_yaw(&clamped, prev));
        }
        // The fixed end is the keyframe itself (only its yaw unwrapped).
        let last = poly.len() - 1;
        let prev_yaw = poly[last][2];
        poly[last] = unwrap_yaw(kf, prev_yaw);
        let steps = initial_steps(&poly, options);
        let initial = resample(&poly, &w, steps);
        setups.push(PhaseSetup {
            scene,
            fixed: false,
            initial,
        });
    }
    Ok(setups)
}

/// Steps for a polyline: `steps_per_phase`, more when a step would move more than `max_step`.
fn initial_steps(poly: &[Vec<f64>], options: &OptimOptions) -> usize {
    let mut length = 0.0;
    for seg in poly.windows(2) {
        let d: Vec<f64> = seg[1].iter().zip(&seg[0]).map(|(b, a)| b - a).collect();
        let mut m: f64 = d[0].hypot(d[1]);
        for v in &d[2..] {
            m = m.max(v.abs());
        }
        length += m;
    }
    let need = (length / options.max_step).ceil() as usize;
    need.max(options.steps_per_phase)
        .min(options.max_steps_per_phase.max(options.steps_per_phase))
}

/// `steps + 1` points evenly spaced by weighted arc length along the polyline.
fn resample(poly: &[Vec<f64>], w: &[f64], steps: usize) -> Vec<Vec<f64>> {
    let seg_len: Vec<f64> = poly
        .windows(2)
        .map(|s| {
            s[1].iter()
                .zip(&s[0])
                .zip(w)
                .map(|((b, a), w)| w.max(1e-6) * (b - a) * (b - a))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    let total: f64 = seg_len.iter().sum();
    let first = &poly[0];
    let last = &poly[poly.len() - 1];
    if total <= 1e-12 {
        return (0..=steps)
            .map(|t| lerp(first, last, t as f64 / steps as f64))
            .collect();
    }
    let mut out = Vec::with_capacity(steps + 1);
    let mut seg = 0;
    let mut before = 0.0;
    for t in 0..=steps {
        if t == 0 {
            out.push(first.clone());
            continue;
        }
        if t == steps {
            out.push(last.clone());
            continue;
        }
        let target = total * t as f64 / steps as f64;
        while seg + 1 < seg_len.len() && before + seg_len[seg] < target {
            before += seg_len[seg];
            seg += 1;
        }
        let f = if seg_len[seg] > 0.0 {
            ((target - before) / seg_len[seg]).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(lerp(&poly[seg], &poly[seg + 1], f));
    }
    out
}

fn lerp(a: &[f64], b: &[f64], f: f64) -> Vec<f64> {
    a.iter().zip(b).map(|(a, b)| a + f * (b - a)).collect()
}

/// Concatenates phases (sharing their switch points) into a trajectory, yaw wrapped.
fn assemble(model: &RobotModel, start: &[f64], phases: Vec<Vec<Vec<f64>>>) -> Trajectory {
    let mut points: Vec<Vec<f64>> = Vec::new();
    let mut phase_starts = Vec::with_capacity(phases.len());
    if phases.is_empty() {
        points.push(start.to_vec());
    }
    for (k, phase) in phases.into_iter().enumerate() {
        if k == 0 {
            phase_starts.push(0);
            points.extend(phase);
        } else {
            phase_starts.push(points.len() - 1);
            points.extend(phase.into_iter().skip(1));
        }
    }
    for p in &mut points {
        p[2] = robots::model::wrap_angle(p[2]);
    }
    Trajectory {
        joint_names: model.joint_names().to_vec(),
        points,
        phase_starts,
        ..Default::default()
    }
}

/// What the fixed ends of a phase already touch.
#[derive(Debug, Default)]
struct Ends {
    /// Carried-object clearance to each body at the start and at the end (`INFINITY` beyond
    /// `margin`).
    object: (Vec<f64>, Vec<f64>),
    /// Robot pairs closer than the margin at either end: (link, other, at start, at end), with
    /// `+inf` at an end where the pair is not that close.
    contacts: Vec<(usize, ProximityOther, f64, f64)>,
}

/// The requirement of a pair at distance `d` at an end, at phase distance `u` from that end:
/// `d` ramping up to `margin` over `rho` of the phase (`+inf` once past it, or when `d` already
/// meets the margin).
fn ramp(d: f64, u: f64, margin: f64, rho: f64) -> f64 {
    if d >= margin || (u >= rho && u > 0.0) {
        f64::INFINITY
    } else if rho <= 0.0 {
        d
    } else {
        d + (margin - d) * u / rho
    }
}

/// Required clearance of the carried object to each body at phase fraction `s`.
fn object_bounds(ends: &Ends, s: f64, margin: f64, rho: f64) -> Vec<f64> {
    ends.object
        .0
        .iter()
        .zip(&ends.object.1)
        .map(|(&da, &db)| {
            margin
                .min(ramp(da, s, margin, rho))
                .min(ramp(db, 1.0 - s, margin, rho))
        })
        .collect()
}

/// Relaxed robot pairs at phase fraction `s` (those touching at an end, near that end).
fn relax_at(ends: &Ends, s: f64, margin: f64, rho: f64) -> Vec<Relaxed> {
    ends.contacts
        .iter()
        .filter_map(|&(link, other, da, db)| {
            let required = ramp(da, s, margin, rho).min(ramp(db, 1.0 - s, margin, rho));
            (required < margin).then_some(Relaxed {
                link,
                other,
                required,
            })
        })
        .collect()
}

/// End-effector travel along a phase's points, for where the hand may touch what it grasps or
/// lets go of ([`PhaseScene::touching`]).
struct Travel {
    /// Cumulative travel at each point, metres.
    cum: Vec<f64>,
}

impl Travel {
    fn of(collider: &mut Collider<'_>, points: &[Vec<f64>]) -> Travel {
        let model = collider.model();
        let mut cum = Vec::with_capacity(points.len());
        let mut prev: Option<nalgebra::Point3<f64>> = None;
        let mut total = 0.0;
        for q in points {
            let p = collider.state_at(q).ee_position(model);
            if let Some(a) = prev {
                total += (p - a).norm();
            }
            cum.push(total);
            prev = Some(p);
        }
        Travel { cum }
    }

    /// The touching pairs of `scene` at fraction `f` of segment `t`.
    fn touching(&self, scene: &PhaseScene, t: usize, f: f64) -> Vec<Relaxed> {
        let total = self.cum.last().copied().unwrap_or(0.0);
        let a = self.cum.get(t).copied().unwrap_or(total);
        let b = self.cum.get(t + 1).copied().unwrap_or(a);
        let at = a + f * (b - a);
        scene.touching(at, total - at)
    }
}

/// Measures what the phase's ends touch.
fn measure_ends(
    collider: &mut Collider<'_>,
    scene: &PhaseScene,
    points: &[Vec<f64>],
    margin: f64,
) -> Ends {
    let (first, last) = (&points[0], &points[points.len() - 1]);
    let mut ends = Ends::default();
    if scene.carried.is_some() {
        collider.object_clearances(scene, first, margin, &mut ends.object.0);
        collider.object_clearances(scene, last, margin, &mut ends.object.1);
    }
    // The hand's contacts with what it grasps or lets go of are allowed where the geometry
    // says ([`Travel`]), not ramped from the ends.
    for (link, other, d) in collider.contacts(scene, first, margin) {
        if !scene.may_touch(link, other) {
            ends.contacts.push((link, other, d, f64::INFINITY));
        }
    }
    for (link, other, d) in collider
        .contacts(scene, last, margin)
        .into_iter()
        .filter(|(link, other, _)| !scene.may_touch(*link, *other))
    {
        match ends
            .contacts
            .iter_mut()
            .find(|c| c.0 == link && c.1 == other)
        {
            Some(c) => c.3 = d,
            None => ends.contacts.push((link, other, f64::INFINITY, d)),
        }
    }
    ends
}

/// Solves one phase with refinement; returns its points (yaw unwrapped).
///
/// After each solve the phase is checked densely; the states between points that collide become
/// checkpoints (constraint rows on the interpolated configuration, spread over the two points
/// around it) and the phase is solved again from where it is, up to `max_refinements` times.
fn solve_phase(
    collider: &mut Collider<'_>,
    setup: &PhaseSetup,
    phase: usize,
    options: &OptimOptions,
) -> Result<Vec<Vec<f64>>, OptimFailure> {
    if setup.fixed {
        return Ok(setup.initial.clone());
    }
    let model = collider.model();
    let scene = &setup.scene;
    let mut points = setup.initial.clone();
    let steps = points.len() - 1;
    let ends = measure_ends(collider, scene, &points, options.margin);
    let mut checkpoints: Vec<(usize, f64)> = Vec::new();
    let mut round = 0;
    let mut previous = None;
    loop {
        let travel = Travel::of(collider, &points);
        if steps >= 2 {
            let mut nlp = PhaseNlp::new(
                model,
                collider.clone(),
                scene,
                &points,
                (&ends, &travel),
                &checkpoints,
                options,
            );
            let x0: Vec<f64> = points[1..steps].concat();
            let result = sqp::solve(&mut nlp, &x0, options);
            tracing::debug!(
                phase,
                round,
                steps,
                qps = result.iterations,
                checkpoints = checkpoints.len(),
                "path phase solved"
            );
            let n = model.dof();
            for (t, q) in result.x.chunks(n).enumerate() {
                points[t + 1].copy_from_slice(q);
            }
        }
        let travel = Travel::of(collider, &points);
        let check = check_phase(collider, scene, &points, (&ends, &travel), options);
        tracing::debug!(
            phase,
            round,
            worst = ?check.worst,
            colliding = check.colliding.len(),
            "path phase checked"
        );
        let Some((step, contact)) = check.worst else {
            return Ok(points);
        };
        // A deep collision the last solve did not reduce is a local minimum (the straight
        // line through a table): more rounds of checkpoints do not get out of it.
        let stalled = previous.is_some_and(|p: f64| {
            contact.deficit() > STALLED_DEPTH && contact.deficit() > STALLED_RATIO * p
        });
        let late = options
            .deadline
            .is_some_and(|d| std::time::Instant::now() >= d);
        if round >= options.max_refinements || steps < 2 || stalled || late {
            let reason = if contact.required > 0.0 && contact.distance >= 0.0 {
                format!(
                    "{} ({:.3} m, below the margin of {:.3} m)",
                    contact.pair, contact.distance, contact.required
                )
            } else {
                format!("{} ({:.3} m)", contact.pair, contact.distance)
            };
            return Err(OptimFailure::Phase {
                phase,
                step,
                reason,
            });
        }
        round += 1;
        previous = Some(contact.deficit());
        for c in check.colliding {
            if !checkpoints
                .iter()
                .any(|(t, f)| *t == c.0 && (f - c.1).abs() < 1e-9)
            {
                checkpoints.push(c);
            }
        }
    }
}

/// [`solve_phase`] gives up on a phase whose worst collision is deeper than this (metres) ...
const STALLED_DEPTH: f64 = 0.1;
/// ... and more than this fraction of what it was before the last round. Sorting, 30 seeds: the
/// phases that failed in the end used a third of all QP solves; this rule stopped 38 of 277
/// phase solves early and saved 13 % of the QP solves, and one of the 38 would have succeeded
/// a round later (its straight line then goes to the graph's detour in rlgp mode).
const STALLED_RATIO: f64 = 0.8;

/// Result of the dense check of a phase.
struct PhaseCheck {
    /// The worst violation: point index and contact.
    worst: Option<(usize, Contact)>,
    /// Failing states between points, as (segment, fraction): at most a few per segment.
    colliding: Vec<(usize, f64)>,
}

/// The slack a contact gets below its requirement: `slack`, but never so much that a pair
/// required to stay clear (required distance 0 or more) may overlap. Only a pair that already
/// overlaps at a fixed end of the phase (required below 0) may go `slack` deeper. With the
/// whole slack, a pair that came within the margin at an end (a finger 2 mm from the block it
/// is about to grasp, at the start of the straight approach) was accepted 1 mm deep at a point
/// or between points, which the verifier rejects: pick_place seed 98 then tried fresh stances
/// and drove 5.6 m instead of 1.2 m.
fn contact_slack(c: &Contact, slack: f64) -> f64 {
    if c.required < 0.0 {
        slack
    } else {
        slack.min(c.required)
    }
}

/// Checks a solved phase: clearance at its points (`margin`), intersection and carried-object
/// penetration at the states between them (dense).
fn check_phase(
    collider: &mut Collider<'_>,
    scene: &PhaseScene,
    points: &[Vec<f64>],
    (ends, travel): (&Ends, &Travel),
    options: &OptimOptions,
) -> PhaseCheck {
    let model = collider.model();
    let steps = points.len() - 1;
    let tol = options.clearance_tolerance;
    let margin = options.margin;
    let mut worst: Option<(usize, Contact)> = None;
    let mut consider = |step: usize, c: Contact, slack: f64| -> bool {
        if c.deficit() <= contact_slack(&c, slack) {
            return false;
        }
        if worst
            .as_ref()
            .is_none_or(|(_, w)| c.deficit() > w.deficit())
        {
            worst = Some((step, c));
        }
        true
    };
    let mut scratch = Vec::new();
    for (t, q) in points.iter().enumerate().take(steps).skip(1) {
        let mut relax = relax_at(ends, t as f64 / steps as f64, margin, options.contact_ramp);
        relax.extend(travel.touching(scene, t, 0.0));
        if let Some(c) = collider.worst_robot(scene, q, margin, margin, &relax) {
            consider(t, c, tol);
        }
        if scene.carried.is_some() {
            let bounds = object_bounds(ends, t as f64 / steps as f64, margin, options.contact_ramp);
            if let Some(c) = collider.worst_object(scene, q, &bounds, &mut scratch) {
                consider(t, c, tol);
            }
        }
    }
    let mut colliding = Vec::new();
    let mut failing = Vec::new();
    let mut diff = vec![0.0; model.dof()];
    for (t, seg) in points.windows(2).enumerate() {
        for ((d, b), a) in diff.iter_mut().zip(&seg[1]).zip(&seg[0]) {
            *d = b - a;
        }
        let m = pieces(model, &diff, options.check_linear, options.check_angular);
        let m = bound_hand_motion(collider, seg, m, options.check_linear);
        failing.clear();
        for i in 1..m {
            let f = i as f64 / m as f64;
            let q = lerp(&seg[0], &seg[1], f);
            let step = if 2 * i < m { t } else { t + 1 };
            let s = (t as f64 + f) / steps as f64;
            let mut relax = relax_at(ends, s, margin, options.contact_ramp);
            relax.extend(travel.touching(scene, t, f));
            let mut bad = false;
            if let Some(c) = collider.robot_collision(scene, &q, &relax, tol) {
                bad |= consider(step, c, 0.0);
            }
            if !bad && options.dense_clearance > 0.0 {
                let clear = options.dense_clearance;
                let near: Vec<Relaxed> = relax
                    .iter()
                    .map(|r| Relaxed {
                        required: r.required.min(clear),
                        ..*r
                    })
                    .collect();
                if let Some(c) = collider.worst_robot(scene, &q, clear, clear, &near) {
                    bad |= consider(step, c, 0.0);
                }
            }
            if scene.carried.is_some() {
                let bounds: Vec<f64> = object_bounds(ends, s, margin, options.contact_ramp)
                    .into_iter()
                    .map(|b| b.min(0.0))
                    .collect();
                // No slack: the verifier rejects any overlap of the carried object.
                if let Some(c) = collider.worst_object(scene, &q, &bounds, &mut scratch) {
                    bad |= consider(step, c, 0.0);
                }
            }
            if bad {
                failing.push(f);
            }
        }
        // Checkpoints: the first, middle and last failing state of the segment.
        if let (Some(first), Some(last)) = (failing.first(), failing.last()) {
            colliding.push((t, *first));
            let mid = failing[failing.len() / 2];
            if mid != *first && mid != *last {
                colliding.push((t, mid));
            }
            if last != first {
                colliding.push((t, *last));
            }
        }
    }
    PhaseCheck { worst, colliding }
}

/// Raises `m`, the number of pieces segment `seg` is checked in, so that the end effector moves
/// at most about `linear` between checked states, as the verifier bounds it: a joint step of
/// one degree at the shoulder moves the fingertips by more than a centimetre, enough to pass
/// over the corner of a neighbouring block.
fn bound_hand_motion(
    collider: &mut Collider<'_>,
    seg: &[Vec<f64>],
    m: usize,
    linear: f64,
) -> usize {
    let model = collider.model();
    let mut prev = collider.state_at(&seg[0]).ee_position(model);
    let mut longest: f64 = 0.0;
    for i in 1..=m {
        let q = lerp(&seg[0], &seg[1], i as f64 / m as f64);
        let p = collider.state_at(&q).ee_position(model);
        longest = longest.max((p - prev).norm());
        prev = p;
    }
    if longest <= linear {
        m
    } else {
        m * (longest / linear).ceil() as usize
    }
}

/// One phase's NLP: variables are the interior points `x_1 .. x_{T-1}`.
struct PhaseNlp<'a> {
    collider: Collider<'a>,
    scene: &'a PhaseScene,
    n: usize,
    steps: usize,
    /// The fixed ends.
    first: Vec<f64>,
    last: Vec<f64>,
    objective: Objective,
    margin: f64,
    band: f64,
    /// Carried-object bounds per interior step (empty when nothing is carried).
    object: Vec<Vec<f64>>,
    /// Relaxed robot pairs per interior step.
    relax: Vec<Vec<Relaxed>>,
    /// Interpolated states with constraints: (segment, fraction, carried-object bounds, relaxed
    /// pairs).
    checkpoints: Vec<(usize, f64, Vec<f64>, Vec<Relaxed>)>,
    /// Scratch for an interpolated state.
    q: Vec<f64>,
}

impl<'a> PhaseNlp<'a> {
    fn new(
        model: &'a RobotModel,
        collider: Collider<'a>,
        scene: &'a PhaseScene,
        points: &[Vec<f64>],
        (ends, travel): (&Ends, &Travel),
        checkpoints: &[(usize, f64)],
        options: &OptimOptions,
    ) -> PhaseNlp<'a> {
        let n = model.dof();
        let steps = points.len() - 1;
        let interior = steps - 1;
        let w = weights(model, options);
        let tf = steps as f64;
        let mut cost = QuadCost::new(n * interior);
        let var = |t: usize, j: usize| -> Option<usize> {
            (t >= 1 && t < steps).then(|| (t - 1) * n + j)
        };
        let mut terms = Vec::with_capacity(3);
        let mut add = |cost: &mut QuadCost, taps: &[(usize, f64)], j: usize, weight: f64| {
            terms.clear();
            let mut r = 0.0;
            for &(t, alpha) in taps {
                match var(t, j) {
                    Some(v) => terms.push((v, alpha)),
                    None => r += alpha * points[t][j],
                }
            }
            cost.add_square(&terms, r, weight);
        };
        for (j, &wj) in w.iter().enumerate() {
            for t in 0..steps {
                add(&mut cost, &[(t + 1, 1.0), (t, -1.0)], j, tf * wj);
            }
            let wa = options.acceleration_weight * tf.powi(3) * wj;
            for t in 1..steps {
                add(&mut cost, &[(t + 1, 1.0), (t, -2.0), (t - 1, 1.0)], j, wa);
            }
        }
        let lower = (0..interior)
            .flat_map(|_| model.limits().iter().map(|l| l.lower))
            .collect();
        let upper = (0..interior)
            .flat_map(|_| model.limits().iter().map(|l| l.upper))
            .collect();
        let one = trust_scale(model);
        let scale = (0..interior).flat_map(|_| one.iter().copied()).collect();
        let carried = scene.carried.is_some();
        let bounds_at = |s: f64| {
            if carried {
                object_bounds(ends, s, options.margin, options.contact_ramp)
            } else {
                Vec::new()
            }
        };
        let object = if carried {
            (1..steps).map(|t| bounds_at(t as f64 / tf)).collect()
        } else {
            Vec::new()
        };
        let relax_of = |t: usize, f: f64| {
            let mut r = relax_at(
                ends,
                (t as f64 + f) / tf,
                options.margin,
                options.contact_ramp,
            );
            r.extend(travel.touching(scene, t, f));
            r
        };
        let relax = (1..steps).map(|t| relax_of(t, 0.0)).collect();
        let checkpoints = checkpoints
            .iter()
            .map(|&(t, f)| {
                let s = (t as f64 + f) / tf;
                (t, f, bounds_at(s), relax_of(t, f))
            })
            .collect();
        PhaseNlp {
            collider,
            scene,
            n,
            steps,
            first: points[0].clone(),
            last: points[steps].clone(),
            objective: Objective {
                cost,
                lower,
                upper,
                trust_scale: scale,
            },
            margin: options.margin,
            band: options.band,
            object,
            relax,
            checkpoints,
            q: vec![0.0; n],
        }
    }
}

impl PhaseNlp<'_> {
    fn need<'r>(&self, relax: &'r [Relaxed]) -> Need<'r> {
        Need {
            margin: self.margin,
            band: self.band,
            relax,
        }
    }
}

impl Nlp for PhaseNlp<'_> {
    fn objective(&self) -> &Objective {
        &self.objective
    }

    fn constraints(&mut self, x: &[f64], rows: &mut Rows) {
        rows.clear();
        let n = self.n;
        for (i, q) in x.chunks(n).enumerate() {
            let block = [(i * n, 1.0)];
            let relax = self.relax.get(i).map_or(&[][..], Vec::as_slice);
            self.collider
                .robot_rows(self.scene, q, &block, self.need(relax), rows);
            if let Some(bounds) = self.object.get(i) {
                self.collider
                    .object_rows(self.scene, q, &block, bounds, self.band, rows);
            }
        }
        let steps = self.steps;
        for (t, f, bounds, relax) in &self.checkpoints {
            let (t, f) = (*t, *f);
            let point = |k: usize| -> &[f64] {
                if k == 0 {
                    &self.first
                } else if k == steps {
                    &self.last
                } else {
                    &x[(k - 1) * n..k * n]
                }
            };
            let (qa, qb) = (point(t), point(t + 1));
            for ((q, a), b) in self.q.iter_mut().zip(qa).zip(qb) {
                *q = a + f * (b - a);
            }
            let mut blocks = Vec::with_capacity(2);
            if t >= 1 {
                blocks.push(((t - 1) * n, 1.0 - f));
            }
            if t + 1 < steps {
                blocks.push((t * n, f));
            }
            let need = Need {
                margin: self.margin,
                band: self.band,
                relax,
            };
            self.collider
                .robot_rows(self.scene, &self.q, &blocks, need, rows);
            if self.scene.carried.is_some() {
                self.collider
                    .object_rows(self.scene, &self.q, &blocks, bounds, self.band, rows);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_slack_never_lets_a_pair_that_must_stay_clear_overlap() {
        let contact = |distance: f64, required: f64| Contact {
            distance,
            required,
            pair: "finger | block".into(),
        };
        let accepted = |c: &Contact| c.deficit() <= contact_slack(c, 0.003);
        // Required to keep 1 cm: 8 mm passes (within the 3 mm slack), 6 mm does not.
        assert!(accepted(&contact(0.008, 0.01)));
        assert!(!accepted(&contact(0.006, 0.01)));
        // Came within 2 mm at a fixed end: the slack stops at touching, never below.
        assert!(accepted(&contact(0.0, 0.002)));
        assert!(!accepted(&contact(-0.001, 0.002)));
        assert!(!accepted(&contact(-0.0005, 0.0)));
        // Overlapping 1 mm at a fixed end already (fingers round what was let go of): 3 mm
        // deeper is accepted on the way, not more.
        assert!(accepted(&contact(-0.0035, -0.001)));
        assert!(!accepted(&contact(-0.0045, -0.001)));
    }

    #[test]
    fn resampling_is_even_along_the_polyline() {
        let poly = vec![vec![0.0, 0.0], vec![1.0, 0.0], vec![1.0, 3.0]];
        let pts = resample(&poly, &[1.0, 1.0], 4);
        assert_eq!(pts.len(), 5);
        let expect = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 2.0], [1.0, 3.0]];
        for (p, e) in pts.iter().zip(expect) {
            assert!(
                (p[0] - e[0]).abs() < 1e-12 && (p[1] - e[1]).abs() < 1e-12,
                "{p:?}"
            );
        }
    }

    #[test]
    fn dense_checks_bound_the_hand_motion_as_the_verifier_does() {
        let model = robots::RobotModel::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/pr2"),
            &robots::LoadOptions::default(),
        )
        .expect("PR2 loads");
        let pan = model
            .joint_names()
            .iter()
            .position(|n| n == "r_shoulder_pan_joint")
            .expect("PR2 has r_shoulder_pan_joint");
        let a = model.rest().to_vec();
        let mut b = a.clone();
        b[pan] += 0.3;
        let seg = [a, b];
        let diff: Vec<f64> = seg[1].iter().zip(&seg[0]).map(|(x, y)| x - y).collect();
        let by_joints = pieces(&model, &diff, 0.01, 1f64.to_radians());
        let mut collider = Collider::new(&model);
        let m = bound_hand_motion(&mut collider, &seg, by_joints, 0.01);
        // One degree per piece leaves the hand moving more than a centimetre: more pieces.
        assert!(m > by_joints, "{m} pieces, {by_joints} by joint steps");
        let mut longest: f64 = 0.0;
        let mut prev = collider.state_at(&seg[0]).ee_position(&model);
        for i in 1..=m {
            let p = collider
                .state_at(&lerp(&seg[0], &seg[1], i as f64 / m as f64))
                .ee_position(&model);
            longest = longest.max((p - prev).norm());
            prev = p;
        }
        assert!(
            longest <= 0.0105,
            "the hand moves {longest} m between checks"
        );
    }

    #[test]
    fn object_bounds_ramp_from_the_ends() {
        let ends = Ends {
            object: (vec![-0.02, 0.5], vec![0.5, 0.0]),
            contacts: Vec::new(),
        };
        let b0 = object_bounds(&ends, 0.0, 0.01, 0.25);
        assert!((b0[0] + 0.02).abs() < 1e-12 && (b0[1] - 0.01).abs() < 1e-12);
        let mid = object_bounds(&ends, 0.5, 0.01, 0.25);
        assert!(mid.iter().all(|b| (b - 0.01).abs() < 1e-12), "{mid:?}");
        let end = object_bounds(&ends, 1.0, 0.01, 0.25);
        assert!((end[1]).abs() < 1e-12);
    }
}
