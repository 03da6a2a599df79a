//! What makes a path executable: continuous joint values, points close enough together that
//! linear interpolation between them is the motion, a time law along the path that respects
//! the robot's velocity and acceleration limits, and the gripper events.
//!
//! # Continuity
//! [`densify`] unwraps the base yaw (each point's yaw within pi of its predecessor's, so no
//! step between consecutive points wraps) and splits every segment so that no revolute joint
//! (yaw included) moves more than [`MAX_STEP_RAD`] and neither the base (xy) nor a prismatic
//! joint more than [`MAX_STEP_M`] between consecutive points. The path itself is unchanged:
//! the new points lie on the old segments.
//!
//! # Time parametrisation
//! [`parametrise`] is a time-optimal parametrisation along the path in the manner of TOPP-RA,
//! discretised at the path's points. The path parameter `s` advances by the segment's time at
//! full speed of its slowest component (`ds_k = max_c |d_kc| / v_c`, the base's xy speed as
//! one component), so `sdot <= 1` is the velocity limit. On segment `k` the path acceleration
//! `u_k = (x_{k+1} - x_k) / (2 ds_k)` (with `x = sdot^2`) moves component `c` at `tau_kc u_k`;
//! at a point the path turns, and the change of direction costs `kappa_kc x_k`, with `kappa`
//! the change of tangent over the mean segment length (TOPP-RA's `q'' sdot^2` term). Half of
//! each acceleration limit is reserved for turning (a cap on `x_k` at sharp points), the rest
//! bounds the tangential part; then a forward pass (as fast as the limits allow from rest) and
//! a backward pass (able to stop where it must) give the fastest profile under those bounds.
//! The robot stops at every phase boundary (the hand grasps or lets go there) and at the ends.
//! A last pass ([`tighten`]) shortens segment times one at a time while every velocity and
//! finite-difference acceleration still holds, which recovers what the reserve for turning and
//! the repair below leave at corners and on short phases.
//!
//! A controller that interpolates linearly in time between points sees piecewise-constant
//! velocities `d_k / t_k`, which the profile keeps within the limits (each is the mean of the
//! two point speeds, both within them), and finite-difference accelerations between segments;
//! where one of those exceeds its limit, that point's speed cap is lowered by the ratio and
//! the passes run again, until none does.

use std::collections::BTreeMap;

use robots::{JointKind, MotionLimits, RobotModel};
use serde::{Deserialize, Serialize};

use crate::actions::{Holding, Step};
use crate::trajectory::{EventKind, GripperEvent, Trajectory};

/// Largest step of a revolute joint (base yaw included) between consecutive points, radians.
pub const MAX_STEP_RAD: f64 = 0.1;
/// Largest step of the base (xy) or a prismatic joint between consecutive points, metres.
pub const MAX_STEP_M: f64 = 0.05;

/// Rounds of lowering speed caps where a finite-difference acceleration exceeds its limit.
const REPAIR_ROUNDS: usize = 60;

/// A speed cap is lowered a little past the ratio by which its acceleration exceeds its limit,
/// so the repair settles in a few rounds rather than creeping towards the limit.
const OVERSHOOT: f64 = 1.02;

/// Relative slack on the limits when checking the profile (floating point).
const SLACK: f64 = 1e-9;

/// The time law of a path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Seconds from the start, one per point: 0 first, strictly increasing.
    pub time_from_start: Vec<f64>,
    /// Joint velocities at each point (0 where the robot stops), one value per joint.
    pub velocities: Vec<Vec<f64>>,
}

/// Yaw unwrapped along `points` (each within pi of its predecessor).
pub fn unwrap_yaw(points: &mut [Vec<f64>]) {
    for i in 1..points.len() {
        let prev = points[i - 1][2];
        let d = robots::model::wrap_angle(points[i][2] - prev);
        points[i][2] = prev + d;
    }
}

/// How many pieces segment `a -> b` (yaw unwrapped) is cut into for the continuity bound.
fn pieces(model: &RobotModel, a: &[f64], b: &[f64]) -> usize {
    let limits = model.limits();
    let mut worst = (b[0] - a[0]).hypot(b[1] - a[1]) / MAX_STEP_M;
    for j in 2..a.len() {
        let step = match limits[j].kind {
            JointKind::Linear => MAX_STEP_M,
            JointKind::Angular | JointKind::Wrapping => MAX_STEP_RAD,
        };
        worst = worst.max((b[j] - a[j]).abs() / step);
    }
    // A hair under the bound, so that rounding never leaves a step just over it.
    ((worst * (1.0 + 1e-9)).ceil() as usize).max(1)
}

/// `traj` with its yaw unwrapped, consecutive duplicate points dropped, and every segment
/// split for the continuity bound ([`MAX_STEP_RAD`], [`MAX_STEP_M`]); a phase of one segment
/// gets two, so the robot can move between two stops. Phase starts follow their points.
pub fn densify(model: &RobotModel, traj: &Trajectory) -> Trajectory {
    let mut src = traj.points.clone();
    unwrap_yaw(&mut src);
    let n = src.len();
    // Boundaries (phase starts and the end) are where the robot stops.
    let mut boundary = vec![false; n];
    for &s in &traj.phase_starts {
        if s < n {
            boundary[s] = true;
        }
    }
    if n > 0 {
        boundary[n - 1] = true;
    }
    let mut points: Vec<Vec<f64>> = Vec::with_capacity(2 * n);
    // Index in `points` of each source point.
    let mut at: Vec<usize> = Vec::with_capacity(n);
    for i in 0..n {
        if i == 0 {
            points.push(src[0].clone());
            at.push(0);
            continue;
        }
        let (a, b) = (&src[i - 1], &src[i]);
        if a == b {
            at.push(points.len() - 1);
            continue;
        }
        let mut m = pieces(model, a, b);
        // A segment running from one stop to the next gets a middle point to move through.
        let from_stop = boundary[i - 1];
        if m == 1 && from_stop && boundary[i] {
            m = 2;
        }
        for p in 1..=m {
            let f = p as f64 / m as f64;
            points.push(a.iter().zip(b).map(|(x, y)| x + f * (y - x)).collect());
        }
        at.push(points.len() - 1);
    }
    let phase_starts = traj
        .phase_starts
        .iter()
        .map(|&s| at.get(s).copied().unwrap_or(0))
        .collect();
    Trajectory {
        joint_names: traj.joint_names.clone(),
        points,
        phase_starts,
        ..Trajectory::default()
    }
}

/// Per segment: its parameter length `ds` and the magnitude of each component's tangent
/// (component 0: the base in the plane; then one per configuration variable from yaw on, at
/// index `j - 1` for variable `j`), with the component's velocity and acceleration limits.
struct Components {
    velocity: Vec<f64>,
    acceleration: Vec<f64>,
}

impl Components {
    fn of(limits: &MotionLimits) -> Components {
        // Component 0 is the base in the plane; component j - 1 is variable j >= 2.
        let mut velocity = vec![limits.base_speed()];
        let mut acceleration = vec![limits.base_acceleration()];
        velocity.extend_from_slice(&limits.velocity[2..]);
        acceleration.extend_from_slice(&limits.acceleration[2..]);
        Components {
            velocity,
            acceleration,
        }
    }

    /// Component displacements of `d` (a configuration difference): the base's xy distance,
    /// then the signed change of each variable from yaw on.
    fn split(d: &[f64]) -> Vec<f64> {
        let mut out = Vec::with_capacity(d.len() - 1);
        out.push(d[0].hypot(d[1]));
        out.extend_from_slice(&d[2..]);
        out
    }
}

/// The difference of two component vectors whose first entry is the base: the base entry is
/// the norm of the xy difference (from the raw vectors), the others plain.
fn component_change(raw_a: &[f64], raw_b: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(raw_a.len() - 1);
    out.push((raw_b[0] - raw_a[0]).hypot(raw_b[1] - raw_a[1]));
    for j in 2..raw_a.len() {
        out.push(raw_b[j] - raw_a[j]);
    }
    out
}

/// The fastest time law along `points` (yaw unwrapped, no duplicate consecutive points) that
/// stops at every index in `stops` (the first and last point always) and keeps within
/// `limits` (see the module docs).
///
/// # Errors
/// Malformed input: a point of the wrong length or with a non-finite value, a duplicate
/// consecutive point, or a limit that is not positive.
pub fn parametrise(
    model: &RobotModel,
    points: &[Vec<f64>],
    stops: &[usize],
    limits: &MotionLimits,
) -> Result<Timing, String> {
    let dof = model.dof();
    let n = points.len();
    check_input(points, dof, limits)?;
    if n < 2 {
        return Ok(Timing {
            time_from_start: vec![0.0; n],
            velocities: vec![vec![0.0; dof]; n],
        });
    }
    let comps = Components::of(limits);
    let path = Tangents::of(points, &comps)?;
    let stop = stop_flags(n, stops);
    let kappa = turning(&path, n, comps.velocity.len());
    let mut cap = speed_caps(&stop, &kappa, &comps);
    let segs = n - 1;
    let mut x = vec![0.0; n];
    let mut times = vec![0.0; segs];
    for _ in 0..REPAIR_ROUNDS {
        forward_backward(&path, &kappa, &cap, &comps, &mut x, &mut times);
        let (lowered, worst_excess) = lower_caps(points, &stop, &times, &x, &comps, &mut cap);
        if !lowered || worst_excess <= 1.0 + SLACK {
            break;
        }
    }
    tighten(points, &stop, &comps, &mut times);
    Ok(timing_of(points, &stop, &times))
}

/// Points of `dof` finite values and positive, finite limits.
fn check_input(points: &[Vec<f64>], dof: usize, limits: &MotionLimits) -> Result<(), String> {
    if let Some((i, _)) = points
        .iter()
        .enumerate()
        .find(|(_, q)| q.len() != dof || q.iter().any(|v| !v.is_finite()))
    {
        return Err(format!("point {i} is not {dof} finite values"));
    }
    if limits
        .velocity
        .iter()
        .chain(&limits.acceleration)
        .any(|v| !(v.is_finite() && *v > 0.0))
    {
        return Err("every velocity and acceleration limit must be positive and finite".into());
    }
    Ok(())
}

/// The path parametrised by `s`, the time at full speed: per segment its length `ds`, the
/// limited components' tangent magnitudes `tau` and the raw configuration tangent.
struct Tangents {
    ds: Vec<f64>,
    tau: Vec<Vec<f64>>,
    raw_tau: Vec<Vec<f64>>,
}

impl Tangents {
    /// Segment tangents: raw configuration differences over ds. Two equal consecutive points
    /// are an error.
    fn of(points: &[Vec<f64>], comps: &Components) -> Result<Tangents, String> {
        let segs = points.len() - 1;
        let mut ds = vec![0.0; segs];
        let mut tau: Vec<Vec<f64>> = Vec::with_capacity(segs);
        let mut raw_tau: Vec<Vec<f64>> = Vec::with_capacity(segs);
        for k in 0..segs {
            let d: Vec<f64> = points[k + 1]
                .iter()
                .zip(&points[k])
                .map(|(b, a)| b - a)
                .collect();
            let c = Components::split(&d);
            let s = c
                .iter()
                .zip(&comps.velocity)
                .map(|(x, v)| x.abs() / v)
                .fold(0.0, f64::max);
            if s <= 0.0 {
                return Err(format!("points {k} and {} are the same", k + 1));
            }
            ds[k] = s;
            tau.push(c.iter().map(|x| x.abs() / s).collect());
            raw_tau.push(d.iter().map(|x| x / s).collect());
        }
        Ok(Tangents { ds, tau, raw_tau })
    }
}

/// Which of `n` points the motion stops at: the first, the last and `stops`.
fn stop_flags(n: usize, stops: &[usize]) -> Vec<bool> {
    let mut stop = vec![false; n];
    stop[0] = true;
    stop[n - 1] = true;
    for &s in stops {
        if s < n {
            stop[s] = true;
        }
    }
    stop
}

/// Turning at each interior point: change of tangent per unit of s, per component.
fn turning(path: &Tangents, n: usize, m: usize) -> Vec<Vec<f64>> {
    let mut kappa = vec![vec![0.0; m]; n];
    for (k, row) in kappa.iter_mut().enumerate().take(n - 1).skip(1) {
        let mean = 0.5 * (path.ds[k - 1] + path.ds[k]);
        let change = component_change(&path.raw_tau[k - 1], &path.raw_tau[k]);
        for (c, v) in change.iter().enumerate() {
            row[c] = v.abs() / mean;
        }
    }
    kappa
}

/// Speed caps (of sdot squared): 1 (the velocity limits), half of each acceleration for
/// turning, 0 at a stop.
fn speed_caps(stop: &[bool], kappa: &[Vec<f64>], comps: &Components) -> Vec<f64> {
    let mut cap = vec![1.0_f64; stop.len()];
    for k in 0..stop.len() {
        if stop[k] {
            cap[k] = 0.0;
            continue;
        }
        for (turn, a) in kappa[k].iter().zip(&comps.acceleration) {
            if *turn > 0.0 {
                cap[k] = cap[k].min(0.5 * a / turn);
            }
        }
    }
    cap
}

/// One time law under the caps: per segment the tangential acceleration that turning at its
/// two ends leaves of each limit, forward from rest and backward to stop over `x` (sdot
/// squared at each point), then each segment's time.
fn forward_backward(
    path: &Tangents,
    kappa: &[Vec<f64>],
    cap: &[f64],
    comps: &Components,
    x: &mut [f64],
    times: &mut [f64],
) {
    let segs = times.len();
    let m = comps.velocity.len();
    let (ds, tau) = (&path.ds, &path.tau);
    let bound: Vec<f64> = (0..segs)
        .map(|k| {
            (0..m)
                .filter(|&c| tau[k][c] > 0.0)
                .map(|c| {
                    let turning = (kappa[k][c] * cap[k]).max(kappa[k + 1][c] * cap[k + 1]);
                    (comps.acceleration[c] - turning).max(0.5 * comps.acceleration[c]) / tau[k][c]
                })
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    x[0] = 0.0;
    for k in 0..segs {
        x[k + 1] = cap[k + 1].min(x[k] + 2.0 * ds[k] * bound[k]);
    }
    for k in (0..segs).rev() {
        x[k] = x[k].min(x[k + 1] + 2.0 * ds[k] * bound[k]);
    }
    for k in 0..segs {
        let v = x[k].sqrt() + x[k + 1].sqrt();
        times[k] = if v > 0.0 {
            2.0 * ds[k] / v
        } else {
            // Rest to rest within one segment (densify avoids it): accelerate half way.
            2.0 * (ds[k] / bound[k]).sqrt()
        };
    }
}

/// The finite-difference accelerations a linear-in-time controller sees under `times`; where
/// one is over its limit the caps at and round that point come down. Returns whether any cap
/// came down and the worst excess (1 = at the limit).
fn lower_caps(
    points: &[Vec<f64>],
    stop: &[bool],
    times: &[f64],
    x: &[f64],
    comps: &Components,
    cap: &mut [f64],
) -> (bool, f64) {
    let n = points.len();
    let segs = n - 1;
    let dof = points[0].len();
    let mut worst_excess = 1.0_f64;
    let vel = |k: usize| -> Vec<f64> {
        let d: Vec<f64> = points[k + 1]
            .iter()
            .zip(&points[k])
            .map(|(b, a)| (b - a) / times[k])
            .collect();
        d
    };
    let mut lowered = false;
    for k in 0..n {
        // Velocities before and after point k (zero at a stop's outer side).
        let before = if k > 0 && !stop[k] {
            Some(vel(k - 1))
        } else {
            None
        };
        let after = if k < segs && !stop[k] {
            Some(vel(k))
        } else {
            None
        };
        let excess = match (before, after) {
            (Some(a), Some(b)) => {
                let dt = 0.5 * (times[k - 1] + times[k]);
                accel_excess(&component_change(&a, &b), dt, &comps.acceleration)
            }
            _ => 0.0,
        };
        // Into and out of a stop: from the segment's velocity to rest over half of it.
        let mut stop_excess: f64 = 0.0;
        if stop[k] {
            if k > 0 {
                let v = vel(k - 1);
                let zero = vec![0.0; dof];
                stop_excess = stop_excess.max(accel_excess(
                    &component_change(&v, &zero),
                    0.5 * times[k - 1],
                    &comps.acceleration,
                ));
                if stop_excess > 1.0 + SLACK {
                    cap[k - 1] = cap[k - 1].min(x[k - 1] / (OVERSHOOT * stop_excess));
                    lowered = true;
                }
            }
            if k < segs {
                let v = vel(k);
                let zero = vec![0.0; dof];
                let e = accel_excess(
                    &component_change(&zero, &v),
                    0.5 * times[k],
                    &comps.acceleration,
                );
                if e > 1.0 + SLACK {
                    cap[k + 1] = cap[k + 1].min(x[k + 1] / (OVERSHOOT * e));
                    lowered = true;
                }
                stop_excess = stop_excess.max(e);
            }
        }
        if excess > 1.0 + SLACK {
            // The jump between the two segments depends on the speeds at both of their
            // ends: all three come down together.
            for i in k.saturating_sub(1)..=(k + 1).min(n - 1) {
                cap[i] = cap[i].min(x[i] / (OVERSHOOT * excess));
            }
            lowered = true;
        }
        worst_excess = worst_excess.max(excess).max(stop_excess);
    }
    (lowered, worst_excess)
}

/// The timing of `points` under segment `times`: time from start, and central-difference
/// velocities (zero at stops).
fn timing_of(points: &[Vec<f64>], stop: &[bool], times: &[f64]) -> Timing {
    let n = points.len();
    let dof = points[0].len();
    let mut time_from_start = Vec::with_capacity(n);
    let mut t = 0.0;
    time_from_start.push(0.0);
    for dt in times {
        t += dt;
        time_from_start.push(t);
    }
    let velocities = (0..n)
        .map(|k| {
            if stop[k] {
                vec![0.0; dof]
            } else {
                let span = times[k - 1] + times[k];
                points[k + 1]
                    .iter()
                    .zip(&points[k - 1])
                    .map(|(b, a)| (b - a) / span)
                    .collect()
            }
        })
        .collect();
    Timing {
        time_from_start,
        velocities,
    }
}

/// Sweeps of [`tighten`] at most.
const TIGHTEN_SWEEPS: usize = 24;

/// [`tighten`] stops once a sweep saves less than this fraction of the duration.
const TIGHTEN_GAIN: f64 = 1e-4;

/// Halvings of the interval in which [`tighten`] looks for a segment's shortest time.
const TIGHTEN_HALVINGS: usize = 40;

/// Shortens segment times one at a time, the others held, while every limit a controller sees
/// still holds: each segment's velocities, the finite-difference accelerations at its two ends
/// (to rest at a stop). Sweeps run forwards and backwards in turn. The profile of the passes
/// above keeps half of each acceleration for turning and lowers speed caps by whole ratios; at a
/// corner where the path turns sharply, or on a short phase between two stops, that leaves time
/// the limits do not ask for (a 0.2 m drive between two grasps on the HSR took 7 % longer).
/// Every step keeps the profile within the limits, so the result is too.
fn tighten(points: &[Vec<f64>], stop: &[bool], comps: &Components, times: &mut [f64]) {
    let segs = times.len();
    let diff: Vec<Vec<f64>> = (0..segs)
        .map(|k| {
            points[k + 1]
                .iter()
                .zip(&points[k])
                .map(|(b, a)| b - a)
                .collect()
        })
        .collect();
    let fastest: Vec<f64> = diff
        .iter()
        .map(|d| {
            Components::split(d)
                .iter()
                .zip(&comps.velocity)
                .map(|(x, v)| x.abs() / v)
                .fold(0.0, f64::max)
        })
        .collect();
    let acc = &comps.acceleration;
    // Whether the accelerations at point `k` hold under `times` (as `accel_excess` of the
    // `component_change` of the velocities either side, computed in place: this runs for
    // every halving of every segment of every sweep).
    let point_holds = |k: usize, times: &[f64]| -> bool {
        let before = (k > 0).then(|| (&diff[k - 1], times[k - 1]));
        let after = (k < segs).then(|| (&diff[k], times[k]));
        if stop[k] {
            let into = before.is_none_or(|b| within_accel(Some(b), None, 0.5 * b.1, acc));
            let out = after.is_none_or(|a| within_accel(None, Some(a), 0.5 * a.1, acc));
            into && out
        } else {
            within_accel(before, after, 0.5 * (times[k - 1] + times[k]), acc)
        }
    };
    let holds = |k: usize, times: &[f64]| point_holds(k, times) && point_holds(k + 1, times);
    let mut total: f64 = times.iter().sum();
    for sweep in 0..TIGHTEN_SWEEPS {
        let order: Vec<usize> = if sweep % 2 == 0 {
            (0..segs).collect()
        } else {
            (0..segs).rev().collect()
        };
        for k in order {
            let now = times[k];
            let lo = fastest[k] * (1.0 + SLACK);
            if lo >= now {
                continue;
            }
            times[k] = lo;
            if holds(k, times) {
                continue;
            }
            // The shortest time that holds, between one that does not and one that does.
            let (mut fails, mut ok) = (lo, now);
            for _ in 0..TIGHTEN_HALVINGS {
                let mid = 0.5 * (fails + ok);
                times[k] = mid;
                if holds(k, times) {
                    ok = mid;
                } else {
                    fails = mid;
                }
            }
            times[k] = ok;
        }
        let next: f64 = times.iter().sum();
        let gain = total - next;
        total = next;
        if gain <= TIGHTEN_GAIN * total {
            break;
        }
    }
}

/// Whether the change of velocity from `before` to `after` (each a segment's displacement
/// and time; `None` is rest) over `dt` keeps every component within its acceleration limit:
/// `accel_excess(component_change(v_before, v_after), dt) <= 1`, without allocating, and
/// with the same arithmetic, so the two always agree.
fn within_accel(
    before: Option<(&Vec<f64>, f64)>,
    after: Option<(&Vec<f64>, f64)>,
    dt: f64,
    acceleration: &[f64],
) -> bool {
    if dt <= 0.0 {
        return false;
    }
    let vel = |side: Option<(&Vec<f64>, f64)>, j: usize| side.map_or(0.0, |(d, t)| d[j] / t);
    let n = before.or(after).map_or(0, |(d, _)| d.len());
    if n < 2 {
        return true;
    }
    let base = (vel(after, 0) - vel(before, 0)).hypot(vel(after, 1) - vel(before, 1));
    // `> 1.0` as `accel_excess`'s fold with `f64::max` (which passes over a NaN) reads it.
    if base.abs() / dt / acceleration[0] > 1.0 {
        return false;
    }
    (2..n).all(|j| {
        let change = vel(after, j) - vel(before, j);
        change.abs() / dt / acceleration[j - 1] <= 1.0 || change.is_nan()
    })
}

/// The largest ratio of a component's acceleration `change / dt` to its limit.
fn accel_excess(change: &[f64], dt: f64, acceleration: &[f64]) -> f64 {
    if dt <= 0.0 {
        return f64::INFINITY;
    }
    change
        .iter()
        .zip(acceleration)
        .map(|(c, a)| c.abs() / dt / a)
        .fold(0.0, f64::max)
}

/// The lower bound the duration is compared with: the sum over segments of the slowest
/// component's time at its velocity limit.
pub fn duration_lower_bound(points: &[Vec<f64>], limits: &MotionLimits) -> f64 {
    let comps = Components::of(limits);
    points
        .windows(2)
        .map(|w| {
            let d: Vec<f64> = w[1].iter().zip(&w[0]).map(|(b, a)| b - a).collect();
            Components::split(&d)
                .iter()
                .zip(&comps.velocity)
                .map(|(x, v)| x.abs() / v)
                .fold(0.0, f64::max)
        })
        .sum()
}

/// [`duration_lower_bound`] of a timed trajectory, from the velocity limits it records (`0`
/// when it records none).
pub fn min_duration(traj: &Trajectory) -> f64 {
    let l = &traj.velocity_limits;
    let Some(&base) = l.get("base_x") else {
        return 0.0;
    };
    let limits: Vec<f64> = traj
        .joint_names
        .iter()
        .map(|n| l.get(n).copied().unwrap_or(f64::INFINITY))
        .collect();
    traj.points
        .windows(2)
        .map(|w| {
            let mut t = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) / base;
            for (j, (b, a)) in w[1].iter().zip(&w[0]).enumerate().skip(2) {
                t = t.max((b - a).abs() / limits[j]);
            }
            t
        })
        .sum()
}

/// `traj` as CSV for simulators and scripts: a header `time_from_start` then one column per
/// joint, one row per point.
///
/// # Errors
/// When the trajectory is not timed.
pub fn to_csv(traj: &Trajectory) -> Result<String, String> {
    if traj.time_from_start.len() != traj.points.len() {
        return Err("the trajectory has no time law".to_string());
    }
    let mut w = csv::Writer::from_writer(Vec::new());
    let header: Vec<&str> = std::iter::once("time_from_start")
        .chain(traj.joint_names.iter().map(String::as_str))
        .collect();
    w.write_record(&header).map_err(|e| e.to_string())?;
    for (t, q) in traj.time_from_start.iter().zip(&traj.points) {
        let row: Vec<String> = std::iter::once(*t)
            .chain(q.iter().copied())
            .map(|v| format!("{v}"))
            .collect();
        w.write_record(&row).map_err(|e| e.to_string())?;
    }
    let bytes = w.into_inner().map_err(|e| e.to_string())?;
    String::from_utf8(bytes).map_err(|e| e.to_string())
}

/// The gripper events of a plan whose phase `k` ends at action `k`'s keyframe: at the point
/// where each phase ends, the hand closes round (`grasp`) or lets go of (`release`) what the
/// action says; the drawer by its knob.
pub fn gripper_events(
    traj: &Trajectory,
    steps: &[Step<'_>],
    knob: Option<&str>,
) -> Vec<GripperEvent> {
    let mut out = Vec::new();
    for (k, step) in steps.iter().enumerate() {
        let point = traj
            .phase_starts
            .get(k + 1)
            .copied()
            .unwrap_or(traj.points.len().saturating_sub(1));
        let name = |h: Holding<'_>| match h {
            Holding::Object(o) => Some(o.to_string()),
            Holding::Drawer => knob.map(str::to_string),
        };
        if let Some(object) = step.grasps().and_then(name) {
            out.push(GripperEvent {
                point,
                kind: EventKind::Grasp,
                object,
            });
        }
        if let Some(object) = step.releases().and_then(name) {
            out.push(GripperEvent {
                point,
                kind: EventKind::Release,
                object,
            });
        }
    }
    out
}

/// `traj` made executable: densified ([`densify`]), timed ([`parametrise`], stopping at every
/// phase boundary), with the limits used and the gripper events of `steps`.
///
/// # Errors
/// When the time law cannot be computed (malformed points).
pub fn executable(
    model: &RobotModel,
    traj: &Trajectory,
    steps: &[Step<'_>],
    knob: Option<&str>,
) -> Result<Trajectory, String> {
    let mut out = densify(model, traj);
    let limits = model.motion_limits();
    let timing = parametrise(model, &out.points, &out.phase_starts, limits)?;
    out.time_from_start = timing.time_from_start;
    out.velocities = timing.velocities;
    out.velocity_limits = named(model, &limits.velocity);
    out.acceleration_limits = named(model, &limits.acceleration);
    out.events = gripper_events(&out, steps, knob);
    Ok(out)
}

fn named(model: &RobotModel, values: &[f64]) -> BTreeMap<String, f64> {
    model
        .joint_names()
        .iter()
        .cloned()
        .zip(values.iter().copied())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use robots::LoadOptions;

    fn pr2() -> RobotModel {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/pr2");
        RobotModel::load(&dir, &LoadOptions::default()).unwrap()
    }

    fn check_limits(model: &RobotModel, points: &[Vec<f64>], timing: &Timing) -> (f64, f64) {
        let l = model.motion_limits();
        let mut worst_v: f64 = 0.0;
        for (k, w) in points.windows(2).enumerate() {
            let dt = timing.time_from_start[k + 1] - timing.time_from_start[k];
            assert!(dt > 0.0);
            let base = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) / dt;
            worst_v = worst_v.max(base / l.base_speed());
            for (j, (b, a)) in w[1].iter().zip(&w[0]).enumerate().skip(2) {
                worst_v = worst_v.max((b - a).abs() / dt / l.velocity[j]);
            }
        }
        let total = *timing.time_from_start.last().unwrap();
        (worst_v, total / duration_lower_bound(points, l))
    }

    #[test]
    fn a_straight_motion_cruises_at_the_slowest_joints_limit() {
        let m = pr2();
        let mut a = m.rest().to_vec();
        a[0] = 0.0;
        let mut b = a.clone();
        b[0] = 3.0; // 3 m of base travel: 6 s at 0.5 m/s
        let traj = Trajectory {
            joint_names: m.joint_names().to_vec(),
            points: vec![a, b],
            phase_starts: vec![0],
            ..Trajectory::default()
        };
        let d = densify(&m, &traj);
        assert!(d.points.len() >= 61, "{}", d.points.len());
        let t = parametrise(&m, &d.points, &d.phase_starts, m.motion_limits()).unwrap();
        let (v, ratio) = check_limits(&m, &d.points, &t);
        assert!(v <= 1.0 + 1e-9, "{v}");
        // 6 s at full speed, plus 1 s to reach 0.5 m/s at 0.5 m/s^2 (0.5 s lost each way).
        let total = *t.time_from_start.last().unwrap();
        assert!((total - 7.0).abs() < 0.15, "{total}");
        assert!(ratio < 1.2, "{ratio}");
    }

    #[test]
    fn the_profile_stops_at_phase_boundaries() {
        let m = pr2();
        let a = m.rest().to_vec();
        let mut b = a.clone();
        b[0] = 1.0;
        let mut c = b.clone();
        c[1] = 1.0;
        let traj = Trajectory {
            joint_names: m.joint_names().to_vec(),
            points: vec![a, b, c],
            phase_starts: vec![0, 1],
            ..Trajectory::default()
        };
        let d = densify(&m, &traj);
        let t = parametrise(&m, &d.points, &d.phase_starts, m.motion_limits()).unwrap();
        let corner = d.phase_starts[1];
        assert!(t.velocities[corner].iter().all(|v| *v == 0.0));
        assert!(t.velocities[corner - 1][0] > 0.0);
        let (v, _) = check_limits(&m, &d.points, &t);
        assert!(v <= 1.0 + 1e-9);
    }

    /// The largest finite-difference acceleration over its limit, as a controller that
    /// interpolates linearly in time sees it (to and from rest at the stops).
    fn worst_acceleration(
        model: &RobotModel,
        points: &[Vec<f64>],
        stops: &[usize],
        t: &Timing,
    ) -> f64 {
        let l = model.motion_limits();
        let comps = Components::of(l);
        let n = points.len();
        let ts = &t.time_from_start;
        let vel = |k: usize| -> Vec<f64> {
            let dt = ts[k + 1] - ts[k];
            points[k + 1]
                .iter()
                .zip(&points[k])
                .map(|(b, a)| (b - a) / dt)
                .collect()
        };
        let zero = vec![0.0; model.dof()];
        let mut worst: f64 = 0.0;
        for k in 0..n {
            if k == 0 || k == n - 1 || stops.contains(&k) {
                if k > 0 {
                    let dt = 0.5 * (ts[k] - ts[k - 1]);
                    worst = worst.max(accel_excess(
                        &component_change(&vel(k - 1), &zero),
                        dt,
                        &comps.acceleration,
                    ));
                }
                if k + 1 < n {
                    let dt = 0.5 * (ts[k + 1] - ts[k]);
                    worst = worst.max(accel_excess(
                        &component_change(&zero, &vel(k)),
                        dt,
                        &comps.acceleration,
                    ));
                }
            } else {
                let dt = 0.5 * (ts[k + 1] - ts[k - 1]);
                worst = worst.max(accel_excess(
                    &component_change(&vel(k - 1), &vel(k)),
                    dt,
                    &comps.acceleration,
                ));
            }
        }
        worst
    }

    #[test]
    fn a_short_drive_between_stops_is_near_the_fastest_rest_to_rest_motion() {
        // 0.2 m of base travel from rest to rest at 0.5 m/s^2 takes at least
        // 2 sqrt(0.2 / 0.5) = 1.265 s (it never reaches 0.5 m/s); then 0.3 rad of yaw after
        // a corner, the base stopping while the yaw starts.
        let m = pr2();
        let a = m.rest().to_vec();
        let mut b = a.clone();
        b[0] = 0.2;
        let mut c = b.clone();
        c[2] = 0.3;
        let straight = Trajectory {
            joint_names: m.joint_names().to_vec(),
            points: vec![a.clone(), b.clone()],
            phase_starts: vec![0],
            ..Trajectory::default()
        };
        let d = densify(&m, &straight);
        let t = parametrise(&m, &d.points, &d.phase_starts, m.motion_limits()).unwrap();
        let total = *t.time_from_start.last().unwrap();
        // A controller sees piecewise-constant velocities: each segment's mean, a hair faster
        // at the ends than the continuous motion allows.
        assert!((0.98 * 1.265..1.05 * 1.265).contains(&total), "{total}");
        assert!(worst_acceleration(&m, &d.points, &d.phase_starts, &t) <= 1.0 + 1e-9);
        let corner = Trajectory {
            points: vec![a, b, c],
            ..straight
        };
        let d = densify(&m, &corner);
        let t = parametrise(&m, &d.points, &d.phase_starts, m.motion_limits()).unwrap();
        let (v, _) = check_limits(&m, &d.points, &t);
        assert!(v <= 1.0 + 1e-9, "{v}");
        assert!(worst_acceleration(&m, &d.points, &d.phase_starts, &t) <= 1.0 + 1e-9);
        // The base to rest, the yaw from rest at 1 rad/s^2 over 0.3 rad (1.095 s): the corner
        // costs the two motions, not much more.
        let total = *t.time_from_start.last().unwrap();
        assert!(total < 1.1 * (1.265 + 1.095), "{total}");
    }

    #[test]
    fn yaw_is_unwrapped_and_steps_stay_small() {
        let m = pr2();
        let mut a = m.rest().to_vec();
        a[2] = 3.0;
        let mut b = a.clone();
        b[2] = -3.0; // 0.28 rad the short way round, across the wrap
        let traj = Trajectory {
            joint_names: m.joint_names().to_vec(),
            points: vec![a, b],
            phase_starts: vec![0],
            ..Trajectory::default()
        };
        let d = densify(&m, &traj);
        let last = d.points.last().unwrap()[2];
        assert!(
            (last - (2.0 * std::f64::consts::PI - 3.0)).abs() < 1e-9,
            "{last}"
        );
        for w in d.points.windows(2) {
            assert!((w[1][2] - w[0][2]).abs() <= MAX_STEP_RAD + 1e-12);
        }
    }

    #[test]
    fn bad_points_are_errors() {
        let m = pr2();
        let a = m.rest().to_vec();
        let mut b = a.clone();
        b[3] = f64::NAN;
        let e = parametrise(&m, &[a.clone(), b], &[], m.motion_limits()).unwrap_err();
        assert!(e.contains("point 1"), "{e}");
        let e = parametrise(&m, &[a.clone(), a], &[], m.motion_limits()).unwrap_err();
        assert!(e.contains("the same"), "{e}");
    }
}
