//! Level 2: joint optimisation of all switch keyframes.

use nalgebra::{Matrix3xX, Vector3};
use robots::ik::{AxisAlignment, damped_least_squares};
use robots::{FkState, IkOptions, IkSolver, RobotModel};

use super::collide::{Collider, Need, PhaseScene};
use super::sqp::{self, Nlp, Objective, QuadCost, Rows};
use super::{
    KeyframeProblem, KeyframeSolution, KeyframeSpec, LEVEL_TOLERANCE, OptimFailure, OptimOptions,
    check_options, check_q, trust_scale, unwrap_yaw, weights,
};

/// Optimises every keyframe of `problem` jointly (see the [module docs](super)).
///
/// Variables: the `K` keyframe configurations (the start is fixed). The initial guesses are the
/// warm start (clamped into the joint limits, yaw unwrapped along the sequence).
///
/// # Errors
/// [`OptimFailure::Keyframe`] with the first keyframe (0-based) whose end-effector target,
/// approach axis or clearance is still violated after the SQP; [`OptimFailure::Invalid`] for
/// malformed input.
pub fn optimise_keyframes(
    problem: &KeyframeProblem<'_>,
    options: &OptimOptions,
) -> Result<KeyframeSolution, OptimFailure> {
    check_options(options)?;
    let model = problem.model;
    let n = model.dof();
    check_q(model, &problem.start, "start configuration")?;
    let mut scenes = Vec::with_capacity(problem.keyframes.len());
    for (k, kf) in problem.keyframes.iter().enumerate() {
        check_keyframe(model, kf, k)?;
        scenes.push(
            PhaseScene::new(problem.world, &kf.geometry, model)
                .map_err(|m| OptimFailure::Invalid(format!("keyframe {k}: {m}")))?,
        );
    }
    let kfs = &problem.keyframes;
    for &(pick, place) in &problem.carries {
        if pick >= place || place >= kfs.len() {
            return Err(OptimFailure::Invalid(format!(
                "carry ({pick}, {place}): needs a pick keyframe before its place keyframe, of {}",
                kfs.len()
            )));
        }
    }
    if kfs.is_empty() {
        return Ok(KeyframeSolution {
            configurations: Vec::new(),
            cost: 0.0,
            errors: Vec::new(),
            clearances: Vec::new(),
            iterations: 0,
        });
    }
    // Warm start: clamped guesses, yaw unwrapped along the sequence.
    let mut x0 = Vec::with_capacity(kfs.len() * n);
    let mut prev_yaw = problem.start[2];
    for kf in kfs {
        let clamped: Vec<f64> = kf
            .initial
            .iter()
            .zip(model.limits())
            .map(|(v, l)| l.clamp(*v))
            .collect();
        let q = unwrap_yaw(&clamped, prev_yaw);
        prev_yaw = q[2];
        x0.extend_from_slice(&q);
    }
    let mut nlp = KeyframeNlp::new(problem, &scenes, options);
    let result = sqp::solve(&mut nlp, &x0, options);
    let mut configurations: Vec<Vec<f64>> = result.x.chunks(n).map(<[f64]>::to_vec).collect();
    for q in &mut configurations {
        q[2] = robots::model::wrap_angle(q[2]);
    }
    polish(problem, &mut configurations, options);
    // Final check, keyframe by keyframe. A keyframe the SQP left infeasible falls back to its
    // own initial guess (as given, or restored onto its target by IK) when that passes: the
    // keyframes are coupled only through the travel cost, so the others stay valid.
    let mut collider = Collider::new(model);
    let mut errors = Vec::with_capacity(kfs.len());
    let mut clearances = Vec::with_capacity(kfs.len());
    for (k, (kf, scene)) in kfs.iter().zip(&scenes).enumerate() {
        let verdict = match final_check(&mut collider, kf, scene, &configurations[k], options) {
            Ok(v) => v,
            Err(reason) => {
                let mut guess = kf.initial.clone();
                guess[2] = robots::model::wrap_angle(guess[2]);
                let mut restored = guess.clone();
                restore(problem, k, &mut restored, options);
                let fallback = [guess, restored].into_iter().find_map(|g| {
                    match final_check(&mut collider, kf, scene, &g, options) {
                        Ok(v) => Some((v, g)),
                        Err(why) => {
                            tracing::debug!(keyframe = k, %why, "fallback rejected");
                            None
                        }
                    }
                });
                let Some((v, q)) = fallback else {
                    return Err(OptimFailure::Keyframe {
                        keyframe: k,
                        reason,
                    });
                };
                tracing::debug!(keyframe = k, "keyframe falls back to its initial guess");
                configurations[k] = q;
                v
            }
        };
        errors.push(verdict.0);
        clearances.push(verdict.1);
    }
    for &(pick, place) in &problem.carries {
        let tilt = carried_tilt(&mut collider, &configurations[pick], &configurations[place]);
        if tilt > LEVEL_TOLERANCE + 1e-6 {
            return Err(OptimFailure::Keyframe {
                keyframe: place,
                reason: format!(
                    "the object picked at keyframe {pick} would stand {:.1} degrees off upright \
                     (tolerance {:.1})",
                    tilt.to_degrees(),
                    LEVEL_TOLERANCE.to_degrees()
                ),
            });
        }
    }
    let cost = keyframe_cost(model, &problem.start, &configurations, options);
    Ok(KeyframeSolution {
        configurations,
        cost,
        errors,
        clearances,
        iterations: result.iterations,
    })
}

/// Angle (radians) between the world's up axis and that of an object picked upright at `pick`
/// and held rigidly to `place`.
fn carried_tilt(collider: &mut Collider<'_>, pick: &[f64], place: &[f64]) -> f64 {
    let model = collider.model();
    let r_pick = collider.state_at(pick).ee_pose(model).rotation;
    let r_place = collider.state_at(place).ee_pose(model).rotation;
    let up = r_place * (r_pick.inverse() * Vector3::z());
    up.z.clamp(-1.0, 1.0).acos()
}

fn check_keyframe(model: &RobotModel, kf: &KeyframeSpec, k: usize) -> Result<(), OptimFailure> {
    check_q(model, &kf.initial, &format!("keyframe {k} initial guess"))?;
    if !kf.target.coords.iter().all(|v| v.is_finite()) {
        return Err(OptimFailure::Invalid(format!(
            "keyframe {k}: target {:?} is not finite",
            kf.target
        )));
    }
    if !(kf.tolerance.is_finite() && kf.tolerance > 0.0) {
        return Err(OptimFailure::Invalid(format!(
            "keyframe {k}: tolerance must be positive, got {}",
            kf.tolerance
        )));
    }
    if let Some(a) = kf.approach
        && !(a.tolerance.is_finite() && a.tolerance > 0.0)
    {
        return Err(OptimFailure::Invalid(format!(
            "keyframe {k}: approach tolerance must be positive, got {}",
            a.tolerance
        )));
    }
    Ok(())
}

/// The final check of one keyframe: its end-effector error and clearance, or why it fails.
fn final_check(
    collider: &mut Collider<'_>,
    kf: &KeyframeSpec,
    scene: &PhaseScene,
    q: &[f64],
    options: &OptimOptions,
) -> Result<(f64, f64), String> {
    let model = collider.model();
    let state = collider.state_at(q);
    let p = state.ee_position(model);
    let error = (p - kf.target).norm();
    if error > kf.tolerance {
        return Err(format!(
            "end effector stays {error:.3} m from its target (out of reach{})",
            limits_note(model, q)
        ));
    }
    if let Some(a) = kf.approach {
        let u = state.ee_pose(model).rotation * a.ee_axis.into_inner();
        let angle = u.dot(&a.world_axis).clamp(-1.0, 1.0).acos();
        if angle > a.tolerance + 1e-9 {
            return Err(format!(
                "end-effector axis stays {:.1} degrees from the approach direction \
                 (tolerance {:.1})",
                angle.to_degrees(),
                a.tolerance.to_degrees()
            ));
        }
    }
    if let Some((name, v, l)) = model.limit_violations(q).into_iter().next() {
        return Err(format!(
            "joint {name} = {v:.4} outside its limits [{:.4}, {:.4}]",
            l.lower, l.upper
        ));
    }
    // What the hand closes round here it may touch.
    let touching = scene.touching(f64::INFINITY, 0.0);
    if let Some(c) = collider.robot_collision(scene, q, &touching, 0.0) {
        return Err(format!("{} ({:.3} m)", c.pair, c.distance));
    }
    let within = options.margin + options.band;
    let worst = collider.worst_robot(scene, q, within, options.margin, &touching);
    if let Some(c) = &worst
        && c.distance < c.required - options.clearance_tolerance
    {
        return Err(format!(
            "{} ({:.3} m, below the margin of {:.3} m)",
            c.pair, c.distance, options.margin
        ));
    }
    Ok((error, worst.map_or(within, |c| c.distance)))
}

/// Feasibility restoration after the SQP: a keyframe whose end effector is still outside its
/// tolerance (the joint SQP can stop with a few millimetres left when neighbouring keyframes
/// pull on it through the travel cost) is moved onto its target by damped least-squares IK
/// started from the SQP's configuration, holding the approach axis and keeping clear of the
/// keyframe's world by the margin. A keyframe that cannot be restored keeps its SQP value
/// (and fails the final check).
fn polish(problem: &KeyframeProblem<'_>, configurations: &mut [Vec<f64>], options: &OptimOptions) {
    let model = problem.model;
    let mut state = FkState::new(model);
    for (k, (kf, q)) in problem
        .keyframes
        .iter()
        .zip(configurations.iter_mut())
        .enumerate()
    {
        state.update(model, q);
        if (state.ee_position(model) - kf.target).norm() <= kf.tolerance {
            continue;
        }
        restore(problem, k, q, options);
    }
}

/// Moves keyframe `k`'s configuration `q` onto its target by damped least-squares IK started
/// from `q`, holding the approach axis and keeping clear of the keyframe's world by the margin;
/// leaves `q` as it is when that fails.
fn restore(problem: &KeyframeProblem<'_>, k: usize, q: &mut Vec<f64>, options: &OptimOptions) {
    let model = problem.model;
    let kf = &problem.keyframes[k];
    // The hand may touch what it closes round: IK, which cannot tell links apart, leaves it
    // out (the final check holds every other link clear of it).
    let placed: Vec<_> = kf
        .geometry
        .placed
        .iter()
        .filter(|p| !kf.geometry.touch.iter().any(|t| t.body == p.name))
        .cloned()
        .collect();
    let Ok(world) = crate::trajectory::world_with(problem.world, &placed) else {
        return;
    };
    let opts = IkOptions {
        tolerance: 0.5 * kf.tolerance,
        attempts: 1,
        rest_gain: 0.0,
        clearance: options.margin,
        min_clearance: options.margin,
        alignment: kf.approach.map(|a| AxisAlignment {
            tolerance: 0.9 * a.tolerance,
            ..a
        }),
        seed_configuration: Some(q.clone()),
        ..IkOptions::default()
    };
    if let Ok(s) = IkSolver::new(model, &world).solve(&kf.target, &opts, k as u64) {
        tracing::debug!(keyframe = k, "keyframe restored onto its target by IK");
        *q = s.q;
    }
}

/// " ; at a joint limit: a, b" for the chain joints sitting on a limit, or "".
fn limits_note(model: &RobotModel, q: &[f64]) -> String {
    let at: Vec<&str> = q
        .iter()
        .zip(model.limits())
        .zip(model.joint_names())
        .skip(3)
        .filter(|((v, l), _)| (**v - l.lower).abs() < 1e-6 || (**v - l.upper).abs() < 1e-6)
        .map(|(_, n)| n.as_str())
        .collect();
    if at.is_empty() {
        String::new()
    } else {
        format!("; at a joint limit: {}", at.join(", "))
    }
}

/// Travel (on the circle) plus posture cost of a keyframe sequence.
fn keyframe_cost(
    model: &RobotModel,
    start: &[f64],
    configurations: &[Vec<f64>],
    options: &OptimOptions,
) -> f64 {
    let w = weights(model, options);
    let rest = model.rest();
    let mut diff = vec![0.0; model.dof()];
    let mut cost = 0.0;
    let mut prev = start;
    for q in configurations {
        model.difference(prev, q, &mut diff);
        cost += diff.iter().zip(&w).map(|(d, w)| w * d * d).sum::<f64>();
        cost +=
            options.posture_weight * (3..q.len()).map(|i| (q[i] - rest[i]).powi(2)).sum::<f64>();
        prev = q;
    }
    cost
}

/// The keyframe NLP: variables `[q_1; ...; q_K]`.
struct KeyframeNlp<'a> {
    keyframes: &'a [KeyframeSpec],
    carries: &'a [(usize, usize)],
    scenes: &'a [PhaseScene],
    model: &'a RobotModel,
    collider: Collider<'a>,
    state: FkState,
    jac: Matrix3xX<f64>,
    rjac: Matrix3xX<f64>,
    objective: Objective,
    margin: f64,
    band: f64,
}

impl<'a> KeyframeNlp<'a> {
    fn new(
        problem: &'a KeyframeProblem<'a>,
        scenes: &'a [PhaseScene],
        options: &OptimOptions,
    ) -> KeyframeNlp<'a> {
        let model = problem.model;
        let n = model.dof();
        let k_count = problem.keyframes.len();
        let w = weights(model, options);
        let rest = model.rest();
        let mut cost = QuadCost::new(n * k_count);
        for k in 0..k_count {
            for j in 0..n {
                if k == 0 {
                    cost.add_square(&[(j, 1.0)], -problem.start[j], w[j]);
                } else {
                    cost.add_square(&[(k * n + j, 1.0), ((k - 1) * n + j, -1.0)], 0.0, w[j]);
                }
                if j >= 3 {
                    cost.add_square(&[(k * n + j, 1.0)], -rest[j], options.posture_weight);
                }
            }
        }
        let lower: Vec<f64> = (0..k_count)
            .flat_map(|_| model.limits().iter().map(|l| l.lower))
            .collect();
        let upper: Vec<f64> = (0..k_count)
            .flat_map(|_| model.limits().iter().map(|l| l.upper))
            .collect();
        let one = trust_scale(model);
        let scale = (0..k_count).flat_map(|_| one.iter().copied()).collect();
        KeyframeNlp {
            keyframes: &problem.keyframes,
            carries: &problem.carries,
            scenes,
            model,
            collider: Collider::new(model),
            state: FkState::new(model),
            jac: Matrix3xX::zeros(n),
            rjac: Matrix3xX::zeros(n),
            objective: Objective {
                cost,
                lower,
                upper,
                trust_scale: scale,
            },
            margin: options.margin,
            band: options.band,
        }
    }
}

/// Two unit vectors that with `w` (a unit vector) make a right-handed orthonormal frame: the
/// axes across which an approach cone about `w` is measured.
fn cone_basis(w: &Vector3<f64>) -> [Vector3<f64>; 2] {
    let helper = if w.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = w.cross(&helper).normalize();
    let e2 = w.cross(&e1);
    [e1, e2]
}

/// The bound on each of the two components of the end-effector axis across the cone axis that
/// keeps it within `angle` of the axis (a square inscribed in the cone's circle; `angle` capped
/// at a right angle).
fn cone_half_width(angle: f64) -> f64 {
    angle.min(std::f64::consts::FRAC_PI_2).sin() / 2f64.sqrt()
}

impl Nlp for KeyframeNlp<'_> {
    fn objective(&self) -> &Objective {
        &self.objective
    }

    fn constraints(&mut self, x: &[f64], rows: &mut Rows) {
        rows.clear();
        let model = self.model;
        let n = model.dof();
        for (k, (kf, scene)) in self.keyframes.iter().zip(self.scenes).enumerate() {
            let touching = scene.touching(f64::INFINITY, 0.0);
            let need = Need {
                margin: self.margin,
                band: self.band,
                relax: &touching,
            };
            let q = &x[k * n..(k + 1) * n];
            let col0 = k * n;
            self.state.update(model, q);
            // End-effector position inside a box inscribed in the tolerance ball (90 %).
            let e = self.state.ee_position(model) - kf.target;
            self.state.ee_jacobian(model, &mut self.jac);
            let tol = 0.9 * kf.tolerance / 3f64.sqrt();
            for a in 0..3 {
                let jac = &self.jac;
                rows.push((0..n).map(|c| (col0 + c, jac[(a, c)])), tol - e[a]);
                rows.push((0..n).map(|c| (col0 + c, -jac[(a, c)])), tol + e[a]);
            }
            if let Some(al) = kf.approach {
                // The two components of u across w stay within sin(tol); u . w stays >= 0.
                // d(e . u) = e . (omega x u) = (u x e) . omega, omega = J_rot dq.
                let u = self.state.ee_pose(model).rotation * al.ee_axis.into_inner();
                let w = al.world_axis.into_inner();
                self.state.ee_rotation_jacobian(model, &mut self.rjac);
                let [e1, e2] = cone_basis(&w);
                let s = cone_half_width(0.9 * al.tolerance);
                let rjac = &self.rjac;
                let grad = |v: Vector3<f64>| -> Vec<f64> {
                    (0..n)
                        .map(|c| v.x * rjac[(0, c)] + v.y * rjac[(1, c)] + v.z * rjac[(2, c)])
                        .collect()
                };
                for axis in [e1, e2] {
                    let val = axis.dot(&u);
                    let g = grad(u.cross(&axis));
                    rows.push(g.iter().enumerate().map(|(c, g)| (col0 + c, *g)), s - val);
                    rows.push(g.iter().enumerate().map(|(c, g)| (col0 + c, -g)), s + val);
                }
                let g = grad(u.cross(&w));
                rows.push(g.iter().enumerate().map(|(c, g)| (col0 + c, -g)), u.dot(&w));
            }
            self.collider
                .robot_rows(scene, q, &[(col0, 1.0)], need, rows);
        }
        // Carried objects stand upright where they are placed: the object's up axis at the
        // place, u = R_place R_pick^T z, keeps its two horizontal components within
        // sin(tol / 2) / sqrt(2) (the aim is half the tolerance).
        // d(e . u) = (u x e) . w_place - (z x m) . w_pick with m = R_pick R_place^T e
        // (w: the rotation steps, J_rot dq).
        let s = (0.5 * LEVEL_TOLERANCE).sin() / 2f64.sqrt();
        let z = Vector3::z();
        for &(pick, place) in self.carries {
            self.state.update(model, &x[pick * n..(pick + 1) * n]);
            let r_pick = self.state.ee_pose(model).rotation;
            self.state.ee_rotation_jacobian(model, &mut self.rjac);
            let jac_pick = self.rjac.clone();
            self.state.update(model, &x[place * n..(place + 1) * n]);
            let r_place = self.state.ee_pose(model).rotation;
            self.state.ee_rotation_jacobian(model, &mut self.rjac);
            let u = r_place * (r_pick.inverse() * z);
            for e in [Vector3::x(), Vector3::y()] {
                let val = e.dot(&u);
                let g_place = u.cross(&e);
                let g_pick = -z.cross(&(r_pick * (r_place.inverse() * e)));
                let coefs: Vec<(usize, f64)> = (0..n)
                    .map(|c| (place * n + c, g_place.dot(&self.rjac.column(c))))
                    .chain((0..n).map(|c| (pick * n + c, g_pick.dot(&jac_pick.column(c)))))
                    .collect();
                rows.push(coefs.iter().copied(), s - val);
                rows.push(coefs.iter().map(|&(c, v)| (c, -v)), s + val);
            }
        }
    }

    /// Gauss-Newton steps (damped least squares, two at most) that bring each keyframe's end
    /// effector back into its tolerance box and its approach axis back into its cone, undoing
    /// the curvature error of the linearised step.
    fn correct(&mut self, x: &mut [f64]) {
        let model = self.model;
        let n = model.dof();
        for (k, kf) in self.keyframes.iter().enumerate() {
            let q = &mut x[k * n..(k + 1) * n];
            for _ in 0..2 {
                self.state.update(model, q);
                let e = self.state.ee_position(model) - kf.target;
                let tol = 0.8 * kf.tolerance / 3f64.sqrt();
                // Residuals (the part outside the box) and their Jacobian rows.
                let mut r: Vec<f64> = e.iter().map(|v| v.clamp(-tol, tol) - v).collect();
                self.state.ee_jacobian(model, &mut self.jac);
                let mut jrows: Vec<Vec<f64>> = (0..3)
                    .map(|a| (0..n).map(|c| self.jac[(a, c)]).collect())
                    .collect();
                if let Some(al) = kf.approach {
                    let u = self.state.ee_pose(model).rotation * al.ee_axis.into_inner();
                    let w = al.world_axis.into_inner();
                    self.state.ee_rotation_jacobian(model, &mut self.rjac);
                    let [e1, e2] = cone_basis(&w);
                    let s = cone_half_width(0.8 * al.tolerance);
                    for axis in [e1, e2] {
                        let val = axis.dot(&u);
                        let v = u.cross(&axis);
                        r.push(val.clamp(-s, s) - val);
                        let rjac = &self.rjac;
                        jrows.push(
                            (0..n)
                                .map(|c| {
                                    v.x * rjac[(0, c)] + v.y * rjac[(1, c)] + v.z * rjac[(2, c)]
                                })
                                .collect(),
                        );
                    }
                }
                if r.iter().all(|v| v.abs() < 1e-9) {
                    break;
                }
                let flat: Vec<f64> = jrows.concat();
                let Some(dq) = damped_least_squares(&flat, &r, &vec![0.0; n], 1e-6) else {
                    break;
                };
                for (c, qc) in q.iter_mut().enumerate() {
                    let l = model.limits()[c];
                    *qc = (*qc + dq[c]).clamp(l.lower, l.upper);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::trajectory::PhaseGeometry;
    use nalgebra::Point3;
    use robots::{CollisionWorld, LoadOptions};

    fn pr2() -> RobotModel {
        RobotModel::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/pr2"),
            &LoadOptions::default(),
        )
        .unwrap()
    }

    fn keyframe(q: Vec<f64>, target: Point3<f64>, approach: AxisAlignment) -> KeyframeSpec {
        KeyframeSpec {
            target,
            tolerance: 0.01,
            approach: Some(approach),
            geometry: PhaseGeometry::default(),
            initial: q,
        }
    }

    /// Every row `coefs . dq <= rhs(q)` linearises `rhs(q) = b - f(q)`: `coefs` must be the
    /// gradient of `f`, so a step `h` along joint `c` changes `rhs` by `-coefs_c h`. Checked by
    /// central differences for the position box, the approach cone (two across rows and the
    /// facing row) and the carry's upright rows, at configurations where each row is smooth.
    #[test]
    fn approach_cone_and_carry_rows_match_finite_differences() {
        let m = pr2();
        let world = CollisionWorld::new();
        let n = m.dof();
        let mut q1 = m.rest().to_vec();
        q1[3] = 0.1;
        q1[4] = -0.3;
        q1[5] = 0.6;
        q1[6] = -0.4;
        q1[7] = -1.2;
        let mut q2 = q1.clone();
        q2[0] = 0.3;
        q2[2] = 0.4;
        q2[8] = 0.5;
        // Off-axis on purpose: the across rows are away from zero and the cone is not tight.
        let cone = AxisAlignment {
            ee_axis: nalgebra::Vector3::x_axis(),
            world_axis: nalgebra::Unit::new_normalize(nalgebra::Vector3::new(0.3, -0.2, -1.0)),
            tolerance: 0.3,
        };
        let problem = KeyframeProblem {
            model: &m,
            world: &world,
            start: m.rest().to_vec(),
            keyframes: vec![
                keyframe(q1.clone(), Point3::new(0.6, -0.2, 0.8), cone),
                keyframe(q2.clone(), Point3::new(0.9, 0.1, 0.9), cone),
            ],
            carries: vec![(0, 1)],
        };
        let scenes: Vec<PhaseScene> = problem
            .keyframes
            .iter()
            .map(|k| PhaseScene::new(&world, &k.geometry, &m).unwrap())
            .collect();
        let mut nlp = KeyframeNlp::new(&problem, &scenes, &OptimOptions::default());
        let x: Vec<f64> = q1.iter().chain(&q2).copied().collect();
        let mut rows = Rows::default();
        nlp.constraints(&x, &mut rows);
        // Per keyframe: 6 box rows, 4 across rows and 1 facing row, then its self-collision
        // rows (pairs within the band); after both keyframes, 4 carry rows.
        assert!(rows.len() >= 2 * (6 + 5) + 4, "{}", rows.len());
        // Where the second keyframe's rows start: after the first's 11 and its collision rows
        // (those have their own finite-difference tests in collide.rs).
        let first_only = KeyframeProblem {
            keyframes: problem.keyframes[..1].to_vec(),
            carries: Vec::new(),
            ..problem.clone()
        };
        let mut one = KeyframeNlp::new(&first_only, &scenes[..1], &OptimOptions::default());
        let mut first_rows = Rows::default();
        one.constraints(&x[..n], &mut first_rows);
        let second = first_rows.len();
        let checked: Vec<usize> = (0..11)
            .chain(second..second + 11)
            .chain(rows.len() - 4..rows.len())
            .collect();
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        let mut plus = Rows::default();
        let mut minus = Rows::default();
        for col in 0..2 * n {
            let mut xp = x.clone();
            let mut xm = x.clone();
            xp[col] += h;
            xm[col] -= h;
            nlp.constraints(&xp, &mut plus);
            nlp.constraints(&xm, &mut minus);
            assert_eq!(plus.len(), rows.len());
            for &i in &checked {
                let (cols, coefs) = rows.row(i);
                let analytic = cols
                    .iter()
                    .zip(coefs)
                    .filter(|(c, _)| **c == col)
                    .map(|(_, v)| *v)
                    .sum::<f64>();
                let numeric = -(plus.rhs(i) - minus.rhs(i)) / (2.0 * h);
                let err = (analytic - numeric).abs();
                assert!(
                    err < 1e-5 * (1.0 + numeric.abs()),
                    "row {i}, column {col}: analytic {analytic} vs numeric {numeric}"
                );
                worst = worst.max(err);
            }
        }
        assert!(worst < 1e-5, "{worst}");
        // The check rejects a wrong row: the facing row's gradient with its sign flipped.
        let (cols, coefs) = rows.row(10);
        let col = cols[coefs.iter().position(|v| v.abs() > 1e-3).unwrap()];
        let mut xp = x.clone();
        let mut xm = x.clone();
        xp[col] += h;
        xm[col] -= h;
        nlp.constraints(&xp, &mut plus);
        nlp.constraints(&xm, &mut minus);
        let numeric = -(plus.rhs(10) - minus.rhs(10)) / (2.0 * h);
        let flipped: f64 = -cols
            .iter()
            .zip(coefs)
            .filter(|(c, _)| **c == col)
            .map(|(_, v)| *v)
            .sum::<f64>();
        assert!((flipped - numeric).abs() > 1e-4, "{flipped} vs {numeric}");
    }
}
