//! The sequential convex core shared by both NLPs: an exactly quadratic cost, soft linearised
//! constraints with L1 slacks, box bounds, and a trust region; each step is one clarabel QP.
//!
//! At the iterate `x` the QP in the step `d` and the slacks `s` is
//!
//! ```text
//! min  1/2 d^T H d + (H x + c)^T d + mu * sum(s)
//! s.t. a_i^T d - s_i <= b_i          (every linearised constraint row, soft)
//!      s >= 0
//!      max(lower - x, -r w) <= d <= min(upper - x, r w)   (bounds and trust region, hard)
//! ```
//!
//! The step is accepted when the L1 merit `f + mu * violation` drops by at least 10 % of the
//! reduction the QP predicted; the trust radius `r` doubles after a good step that hit it and
//! shrinks after a poor or rejected one. Every QP solve counts as one iteration.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT::NonnegativeConeT,
};

use super::OptimOptions;

/// Linear constraint rows `sum_j a_j d_j <= rhs` (each softened by its own slack).
#[derive(Debug, Default, Clone)]
pub(crate) struct Rows {
    start: Vec<usize>,
    idx: Vec<usize>,
    val: Vec<f64>,
    rhs: Vec<f64>,
}

impl Rows {
    /// Removes every row.
    pub(crate) fn clear(&mut self) {
        self.start.clear();
        self.idx.clear();
        self.val.clear();
        self.rhs.clear();
    }

    /// Appends a row; zero coefficients are dropped.
    pub(crate) fn push(&mut self, coefs: impl IntoIterator<Item = (usize, f64)>, rhs: f64) {
        self.start.push(self.idx.len());
        for (j, v) in coefs {
            if v != 0.0 {
                self.idx.push(j);
                self.val.push(v);
            }
        }
        self.rhs.push(rhs);
    }

    /// Number of rows.
    pub(crate) fn len(&self) -> usize {
        self.rhs.len()
    }

    /// Row `i`: its column indices and coefficients.
    pub(crate) fn row(&self, i: usize) -> (&[usize], &[f64]) {
        let a = self.start[i];
        let b = self.start.get(i + 1).copied().unwrap_or(self.idx.len());
        (&self.idx[a..b], &self.val[a..b])
    }

    /// Right-hand side of row `i`.
    #[cfg(test)]
    pub(crate) fn rhs(&self, i: usize) -> f64 {
        self.rhs[i]
    }

    /// L1 violation at `d = 0`: `sum max(0, -rhs)`.
    pub(crate) fn violation(&self) -> f64 {
        self.rhs.iter().map(|b| (-b).max(0.0)).sum()
    }
}

/// `1/2 x^T H x + c^T x + k`, H given by its upper-triangular entries (duplicates add up).
#[derive(Debug, Clone)]
pub(crate) struct QuadCost {
    rows: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
    /// Linear term.
    pub(crate) c: Vec<f64>,
    /// Constant term.
    pub(crate) k: f64,
}

impl QuadCost {
    /// A zero cost over `n` variables.
    pub(crate) fn new(n: usize) -> QuadCost {
        QuadCost {
            rows: Vec::new(),
            cols: Vec::new(),
            vals: Vec::new(),
            c: vec![0.0; n],
            k: 0.0,
        }
    }

    /// Adds `weight * (sum_a alpha_a x_{i_a} + r)^2`: `terms` are (variable, alpha), `r` the
    /// contribution of fixed quantities.
    pub(crate) fn add_square(&mut self, terms: &[(usize, f64)], r: f64, weight: f64) {
        if weight == 0.0 {
            return;
        }
        for (a, &(i, ai)) in terms.iter().enumerate() {
            for (b, &(j, aj)) in terms.iter().enumerate().skip(a) {
                let (lo, hi) = if i <= j { (i, j) } else { (j, i) };
                // Full symmetric H gets 2 w ai aj at (i, j) and (j, i); stored once (upper).
                // Two distinct terms on the same variable add 2 * (2 w ai aj) on the diagonal.
                let v = if i == j && b != a {
                    4.0 * weight * ai * aj
                } else {
                    2.0 * weight * ai * aj
                };
                self.rows.push(lo);
                self.cols.push(hi);
                self.vals.push(v);
            }
            self.c[i] += 2.0 * weight * r * ai;
        }
        self.k += weight * r * r;
    }

    /// `H x` (symmetric product).
    pub(crate) fn hess_times(&self, x: &[f64], out: &mut [f64]) {
        out.iter_mut().for_each(|o| *o = 0.0);
        for ((&i, &j), &v) in self.rows.iter().zip(&self.cols).zip(&self.vals) {
            out[i] += v * x[j];
            if i != j {
                out[j] += v * x[i];
            }
        }
    }

    /// The cost at `x`.
    pub(crate) fn eval(&self, x: &[f64]) -> f64 {
        let mut quad = 0.0;
        for ((&i, &j), &v) in self.rows.iter().zip(&self.cols).zip(&self.vals) {
            quad += if i == j {
                0.5 * v * x[i] * x[i]
            } else {
                v * x[i] * x[j]
            };
        }
        quad + self.c.iter().zip(x).map(|(c, x)| c * x).sum::<f64>() + self.k
    }
}

/// A nonlinear program with an exactly quadratic cost and linearisable constraints.
pub(crate) trait Nlp {
    /// The cost, the variables' box and the trust region's scale.
    fn objective(&self) -> &Objective;
    /// Constraint rows linearised at `x` (in the step `d`), written into `rows`.
    fn constraints(&mut self, x: &[f64], rows: &mut Rows);
    /// Second-order correction of a trial point (e.g. a Gauss-Newton step back onto equality
    /// constraints the linearisation left by curvature). Default: none.
    fn correct(&mut self, _x: &mut [f64]) {}
}

/// The fixed part of an [`Nlp`]: its quadratic cost, the box the variables stay in and the
/// per-variable scale of the trust region.
#[derive(Debug, Clone)]
pub(crate) struct Objective {
    /// The cost.
    pub(crate) cost: QuadCost,
    /// Lower bounds of the variables (`-inf` allowed).
    pub(crate) lower: Vec<f64>,
    /// Upper bounds of the variables (`+inf` allowed).
    pub(crate) upper: Vec<f64>,
    /// Per-variable trust-region scale (the box is `radius * scale`).
    pub(crate) trust_scale: Vec<f64>,
}

/// What the SQP ended with.
#[derive(Debug, Clone)]
pub(crate) struct SqpResult {
    /// Final iterate.
    pub(crate) x: Vec<f64>,
    /// QP solves used.
    pub(crate) iterations: usize,
}

/// Runs the trust-region SQP from `x0` (clamped into the bounds).
pub(crate) fn solve(nlp: &mut dyn Nlp, x0: &[f64], options: &OptimOptions) -> SqpResult {
    let n = x0.len();
    let mu = options.penalty;
    let mut x: Vec<f64> = x0
        .iter()
        .zip(nlp.objective().lower.iter().zip(&nlp.objective().upper))
        .map(|(v, (lo, hi))| v.clamp(*lo, *hi))
        .collect();
    let mut rows = Rows::default();
    nlp.constraints(&x, &mut rows);
    let mut merit = nlp.objective().cost.eval(&x) + mu * rows.violation();
    let mut radius = options.trust_radius;
    let mut trial_rows = Rows::default();
    let mut grad = vec![0.0; n];
    let mut x_new = vec![0.0; n];
    let mut iterations = 0;
    while iterations < options.max_iterations && radius >= options.min_trust_radius {
        // Past the caller's deadline the SQP stops where it is (the caller's check then
        // rejects what is not yet feasible).
        if options
            .deadline
            .is_some_and(|d| std::time::Instant::now() >= d)
        {
            break;
        }
        iterations += 1;
        nlp.objective().cost.hess_times(&x, &mut grad);
        for (g, c) in grad.iter_mut().zip(&nlp.objective().cost.c) {
            *g += c;
        }
        let Some((d, slack_sum)) = solve_qp(nlp, &x, &grad, &rows, radius, mu) else {
            radius *= 0.25;
            continue;
        };
        let clamp = |x: &mut [f64], lower: &[f64], upper: &[f64]| {
            for ((v, lo), hi) in x.iter_mut().zip(lower).zip(upper) {
                *v = v.clamp(*lo, *hi);
            }
        };
        for ((xn, xi), di) in x_new.iter_mut().zip(&x).zip(&d) {
            *xn = xi + di;
        }
        clamp(&mut x_new, &nlp.objective().lower, &nlp.objective().upper);
        let f_model = nlp.objective().cost.eval(&x_new);
        nlp.correct(&mut x_new);
        clamp(&mut x_new, &nlp.objective().lower, &nlp.objective().upper);
        let predicted = merit - (f_model + mu * slack_sum);
        let step = d
            .iter()
            .zip(&nlp.objective().trust_scale)
            .map(|(d, w)| (d / w).abs())
            .fold(0.0, f64::max);
        if predicted <= 1e-12 * (1.0 + merit.abs()) || step < 1e-12 {
            break;
        }
        nlp.constraints(&x_new, &mut trial_rows);
        let merit_new = nlp.objective().cost.eval(&x_new) + mu * trial_rows.violation();
        let ratio = (merit - merit_new) / predicted;
        tracing::trace!(
            iterations,
            rows = rows.len(),
            radius,
            merit,
            merit_new,
            predicted,
            ratio,
            step,
            "sqp step"
        );
        if ratio >= 0.1 {
            std::mem::swap(&mut x, &mut x_new);
            std::mem::swap(&mut rows, &mut trial_rows);
            let improvement = merit - merit_new;
            merit = merit_new;
            if ratio > 0.75 && step >= 0.9 * radius {
                radius = (radius * 2.0).min(options.max_trust_radius);
            } else if ratio < 0.25 {
                radius *= 0.5;
            }
            if step < options.step_tolerance
                || improvement <= options.cost_tolerance * (1.0 + merit.abs())
            {
                break;
            }
        } else {
            radius *= 0.3;
            // At a feasible point whose model keeps promising small gains that curvature takes
            // back, further steps are not worth their QPs.
            if rows.violation() <= 1e-9 && predicted <= 0.01 * (1.0 + merit.abs()) {
                break;
            }
        }
    }
    SqpResult { x, iterations }
}

/// Builds and solves the QP of one step; returns the step and the sum of the slacks.
fn solve_qp(
    nlp: &dyn Nlp,
    x: &[f64],
    grad: &[f64],
    rows: &Rows,
    radius: f64,
    mu: f64,
) -> Option<(Vec<f64>, f64)> {
    let n = x.len();
    let Objective {
        cost,
        lower,
        upper,
        trust_scale: scale,
    } = nlp.objective();
    let half: Vec<f64> = (0..n).map(|j| radius * scale[j]).collect();
    // A row that no step inside the trust box can violate (sum |a_j| r w_j <= rhs) is
    // redundant: it is left out, which does not change the QP's solution.
    let keep: Vec<usize> = (0..rows.len())
        .filter(|&r| {
            let (idx, val) = rows.row(r);
            let reach: f64 = idx.iter().zip(val).map(|(&j, v)| v.abs() * half[j]).sum();
            reach > rows.rhs[r]
        })
        .collect();
    let m = keep.len();
    // Only rows violated at d = 0 get a slack: with the others hard, d = 0 plus those slacks is
    // feasible, so the QP always is.
    let soft: Vec<usize> = (0..m).filter(|&r| rows.rhs[keep[r]] < 0.0).collect();
    let ms = soft.len();
    let nv = n + ms;
    // Objective.
    let p = CscMatrix::new_from_triplets(nv, nv, cost.rows.clone(), cost.cols.clone(), {
        cost.vals.clone()
    });
    let mut q = Vec::with_capacity(nv);
    q.extend_from_slice(grad);
    q.extend(std::iter::repeat_n(mu, ms));
    // Constraints: linearised rows, slack signs, variable boxes.
    let total = m + ms + 2 * n;
    let nnz = rows.idx.len() + 2 * ms + 2 * n;
    let (mut ai, mut aj, mut av) = (
        Vec::with_capacity(nnz),
        Vec::with_capacity(nnz),
        Vec::with_capacity(nnz),
    );
    let mut b = Vec::with_capacity(total);
    for (r, &row) in keep.iter().enumerate() {
        let (idx, val) = rows.row(row);
        for (&j, &v) in idx.iter().zip(val) {
            ai.push(r);
            aj.push(j);
            av.push(v);
        }
        b.push(rows.rhs[row]);
    }
    for (k, &r) in soft.iter().enumerate() {
        ai.push(r);
        aj.push(n + k);
        av.push(-1.0);
        ai.push(m + k);
        aj.push(n + k);
        av.push(-1.0);
        b.push(0.0);
    }
    let base = m + ms;
    for j in 0..n {
        let box_half = half[j];
        let up = (upper[j] - x[j]).min(box_half).max(0.0);
        let down = (x[j] - lower[j]).min(box_half).max(0.0);
        ai.push(base + 2 * j);
        aj.push(j);
        av.push(1.0);
        b.push(up);
        ai.push(base + 2 * j + 1);
        aj.push(j);
        av.push(-1.0);
        b.push(down);
    }
    let a = CscMatrix::new_from_triplets(total, nv, ai, aj, av);
    let cones = [NonnegativeConeT(total)];
    let settings = DefaultSettings::<f64> {
        verbose: false,
        max_iter: 100,
        presolve_enable: false,
        tol_gap_abs: 1e-6,
        tol_gap_rel: 1e-6,
        tol_feas: 1e-6,
        tol_ktratio: 1e-5,
        // Refining each KKT solve to 1e-7 in at most 3 rounds instead of clarabel's 1e-13 in 10
        // left every sorting plan as it was (30 seeds) and took 15 % less CPU time.
        iterative_refinement_reltol: 1e-7,
        iterative_refinement_abstol: 1e-7,
        iterative_refinement_max_iter: 3,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).ok()?;
    solver.solve();
    let sol = &solver.solution;
    if !matches!(
        sol.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    ) {
        return None;
    }
    if !sol.x.iter().all(|v| v.is_finite()) {
        return None;
    }
    let d = sol.x[..n].to_vec();
    let slack_sum = sol.x[n..].iter().map(|s| s.max(0.0)).sum();
    Some((d, slack_sum))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min (x0 - 2)^2 + (x1 - 1)^2  s.t.  x0 + x1 <= 1 (linear, so one SQP step suffices).
    struct Toy {
        objective: Objective,
    }

    impl Nlp for Toy {
        fn objective(&self) -> &Objective {
            &self.objective
        }
        fn constraints(&mut self, x: &[f64], rows: &mut Rows) {
            rows.clear();
            rows.push([(0, 1.0), (1, 1.0)], 1.0 - x[0] - x[1]);
        }
    }

    #[test]
    fn quad_cost_matches_its_definition() {
        let mut c = QuadCost::new(2);
        c.add_square(&[(0, 1.0), (1, -2.0)], 0.5, 3.0);
        let x = [0.3, -0.7];
        let direct = 3.0 * (0.3 + 1.4 + 0.5f64).powi(2);
        assert!((c.eval(&x) - direct).abs() < 1e-12);
        let mut hx = [0.0; 2];
        c.hess_times(&x, &mut hx);
        // Gradient = H x + c must match finite differences.
        for i in 0..2 {
            let mut xp = x;
            xp[i] += 1e-6;
            let fd = (c.eval(&xp) - c.eval(&x)) / 1e-6;
            assert!(
                (fd - (hx[i] + c.c[i])).abs() < 1e-4,
                "{fd} vs {}",
                hx[i] + c.c[i]
            );
        }
    }

    #[test]
    fn sqp_solves_a_linearly_constrained_qp() {
        let mut cost = QuadCost::new(2);
        cost.add_square(&[(0, 1.0)], -2.0, 1.0);
        cost.add_square(&[(1, 1.0)], -1.0, 1.0);
        let mut toy = Toy {
            objective: Objective {
                cost,
                lower: vec![-10.0; 2],
                upper: vec![10.0; 2],
                trust_scale: vec![1.0; 2],
            },
        };
        let opts = OptimOptions {
            trust_radius: 5.0,
            max_trust_radius: 10.0,
            ..OptimOptions::default()
        };
        let r = solve(&mut toy, &[0.0, 0.0], &opts);
        // Projection of (2, 1) onto x0 + x1 <= 1: (1, 0).
        assert!(
            (r.x[0] - 1.0).abs() < 1e-4 && r.x[1].abs() < 1e-4,
            "{:?}",
            r.x
        );
    }
}
