//! Graph parameters: every number the reachability graph uses, with documented defaults.
//!
//! They are read from the `[graph]` table of a scenario file; a missing key takes the default
//! below. Defaults follow the paper (200 nodes) and the reference parameters of the authors'
//! implementation (k = 16 growing by 5 to 21, up to 4 replanning rounds, enhancement radii of a
//! few centimetres), with interpolation by a maximum step instead of a fixed count so that long
//! base motions are checked as densely as short arm motions.

use serde::{Deserialize, Serialize};

/// Default of [`GraphParams::max_edge_states`].
pub const DEFAULT_MAX_EDGE_STATES: usize = 20_000;

/// Default of [`GraphParams::ik_attempts`] (the IK solver's own default).
pub const DEFAULT_IK_ATTEMPTS: usize = 8;

/// Default of [`GraphParams::endpoint_ik_attempts`]. An endpoint the graph calls unreachable
/// is pruned by the planner's search, so a local IK's miss loses every plan through that
/// point: with 8 attempts, a block 1 cm from a reachable node was reported "reachable only in
/// collision" (room seed 48, sorting_6 seed 50). Attempts stop at the first success, so only
/// unreachable points pay for more.
pub const DEFAULT_ENDPOINT_IK_ATTEMPTS: usize = 32;

/// Most samples a build may draw, `n_nodes * max_sample_factor` (each is an IK solve of about a
/// millisecond: this bounds a build that cannot find its nodes to hours, not years).
pub const MAX_BUILD_SAMPLES: usize = 10_000_000;

/// Largest absolute coordinate of the sampling box, metres.
pub const MAX_COORDINATE: f64 = 1000.0;

/// Parameters of the reachability graph. `Default` gives the documented values; `bounds` has no
/// useful default and is derived from the scene when a scenario leaves it out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraphParams {
    /// Lower corner of the sampling box for end-effector positions, metres (world frame).
    pub bounds_min: [f64; 3],
    /// Upper corner of the sampling box, metres.
    pub bounds_max: [f64; 3],
    /// Number of sampled nodes the build stops at (`N_node`; default 200, as the paper).
    pub n_nodes: usize,
    /// Neighbours each node is connected to at build time (default 16).
    pub k: usize,
    /// Neighbours tried when a node cannot connect, growing by `k_step` (default 21).
    pub k_max: usize,
    /// Growth of k per retry (default 5).
    pub k_step: usize,
    /// Eq. 3 weight of the Cartesian distance (default 1.0, per metre).
    pub w_x: f64,
    /// Eq. 3 weight of the configuration distance (default 0.5, per rad or m).
    pub w_q: f64,
    /// Eq. 3 weight of the nodes' IK costs (default 1.0).
    pub w_c: f64,
    /// Largest change of any arm joint between interpolated states when checking an edge,
    /// radians or metres for prismatic joints (default 0.01).
    pub max_joint_step: f64,
    /// Largest base translation between interpolated states, metres (default 0.005).
    pub max_base_step: f64,
    /// Fewest interpolated states per edge, endpoints excluded (default 4).
    pub min_edge_steps: usize,
    /// Most interpolated states an edge check may take, endpoints excluded (default 20000:
    /// 100 m of base travel at the default step). A motion that would need more is refused
    /// (treated as not free) rather than checked more coarsely than the steps ask.
    pub max_edge_states: usize,
    /// A sampled node is kept only when its IK cost is at most this (default 1.0).
    pub ik_cost_threshold: f64,
    /// IK attempts (restarts from new seeds) for a sampled, enhancement or detour node
    /// (default 8).
    pub ik_attempts: usize,
    /// IK attempts for a query's endpoint that is not a node yet (default 32: an endpoint the
    /// graph calls unreachable fails a whole plan, so it gets more tries than a sample).
    pub endpoint_ik_attempts: usize,
    /// Replanning rounds after removing colliding edges before a query gives up (default 100).
    /// Every round removes at least one edge, so a query always ends; the reference value of 4
    /// is too few for a lazy graph in a cluttered world, where the first paths found often cut
    /// through a table.
    pub max_replans: usize,
    /// Gaussian enhancement: standard deviation of the first round at build time, metres
    /// (default 0.05).
    pub build_sigma: f64,
    /// Gaussian enhancement: standard deviation of the first round at query time, metres
    /// (default 0.08).
    pub query_sigma: f64,
    /// Factor the standard deviation is multiplied by each round (default 0.7).
    pub sigma_shrink: f64,
    /// Enhancement rounds (default 5).
    pub enhance_rounds: usize,
    /// Samples per enhancement round (default 6).
    pub enhance_samples: usize,
    /// Detour samples tried around a path edge found colliding, before it is simply removed
    /// (default 2; 0 gives the paper's behaviour of removal only).
    pub bridge_samples: usize,
    /// Samples the build may draw before it gives up, as a multiple of `n_nodes` (default 40).
    pub max_sample_factor: usize,
    /// Seed of every random choice (default 1).
    pub seed: u64,
}

impl Default for GraphParams {
    fn default() -> Self {
        GraphParams {
            bounds_min: [0.0; 3],
            bounds_max: [0.0; 3],
            n_nodes: 200,
            k: 16,
            k_max: 21,
            k_step: 5,
            w_x: 1.0,
            w_q: 0.5,
            w_c: 1.0,
            max_joint_step: 0.01,
            max_base_step: 0.005,
            min_edge_steps: 4,
            max_edge_states: DEFAULT_MAX_EDGE_STATES,
            ik_cost_threshold: 1.0,
            ik_attempts: DEFAULT_IK_ATTEMPTS,
            endpoint_ik_attempts: DEFAULT_ENDPOINT_IK_ATTEMPTS,
            max_replans: 100,
            build_sigma: 0.05,
            query_sigma: 0.08,
            sigma_shrink: 0.7,
            enhance_rounds: 5,
            enhance_samples: 6,
            bridge_samples: 2,
            max_sample_factor: 40,
            seed: 1,
        }
    }
}

impl GraphParams {
    /// Checks every value against a range that keeps every operation finite and physical;
    /// the error names the field, its value and the accepted range. The steps have floors
    /// (1e-4 m and 1e-4 rad: `max_base_step = 1e-300` would ask an edge check for more states
    /// than it could ever visit), each edge check is capped by `max_edge_states`, and a build
    /// by [`MAX_BUILD_SAMPLES`]. `seed` takes any value.
    ///
    /// # Errors
    /// A message such as `graph.max_base_step = 1e-300: must lie in [0.0001, 1.0] (metres)`.
    pub fn validate(&self) -> Result<(), String> {
        for i in 0..3 {
            let (lo, hi) = (self.bounds_min[i], self.bounds_max[i]);
            for (name, v) in [("bounds_min", lo), ("bounds_max", hi)] {
                if !(v.is_finite() && v.abs() <= MAX_COORDINATE) {
                    return Err(format!(
                        "graph.{name}[{i}] = {v:?}: must lie in [-{MAX_COORDINATE:?}, \
                         {MAX_COORDINATE:?}] (metres)"
                    ));
                }
            }
            if lo >= hi {
                return Err(format!(
                    "graph.bounds: bounds_min[{i}] = {lo} must be below bounds_max[{i}] = {hi}"
                ));
            }
        }
        // Name, value, lowest, highest, unit; every range is closed.
        let reals = [
            ("w_x", self.w_x, 0.0, 1e6, "per metre"),
            ("w_q", self.w_q, 0.0, 1e6, "per radian or metre"),
            ("w_c", self.w_c, 0.0, 1e6, "per unit of IK cost"),
            ("max_joint_step", self.max_joint_step, 1e-4, 1.0, "radians"),
            ("max_base_step", self.max_base_step, 1e-4, 1.0, "metres"),
            (
                "ik_cost_threshold",
                self.ik_cost_threshold,
                1e-9,
                1e6,
                "IK cost",
            ),
            ("build_sigma", self.build_sigma, 1e-6, 10.0, "metres"),
            ("query_sigma", self.query_sigma, 1e-6, 10.0, "metres"),
            ("sigma_shrink", self.sigma_shrink, 1e-3, 1.0, "factor"),
        ];
        for (name, v, lo, hi, unit) in reals {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err(format!(
                    "graph.{name} = {v:?}: must lie in [{lo:?}, {hi:?}] ({unit})"
                ));
            }
        }
        let counts = [
            ("n_nodes", self.n_nodes, 2, 1_000_000),
            ("k", self.k, 1, 1000),
            ("k_max", self.k_max, 1, 1000),
            ("k_step", self.k_step, 1, 1000),
            ("min_edge_steps", self.min_edge_steps, 0, 100_000),
            ("max_edge_states", self.max_edge_states, 1, 1_000_000),
            ("ik_attempts", self.ik_attempts, 1, 1000),
            ("endpoint_ik_attempts", self.endpoint_ik_attempts, 1, 1000),
            ("max_replans", self.max_replans, 0, 10_000),
            ("enhance_rounds", self.enhance_rounds, 0, 100),
            ("enhance_samples", self.enhance_samples, 1, 10_000),
            ("bridge_samples", self.bridge_samples, 0, 10_000),
            ("max_sample_factor", self.max_sample_factor, 1, 100_000),
        ];
        for (name, v, lo, hi) in counts {
            if v < lo || v > hi {
                return Err(format!("graph.{name} = {v}: must lie in [{lo}, {hi}]"));
            }
        }
        if self.k_max < self.k {
            return Err(format!(
                "graph.k_max = {} must be at least graph.k = {}",
                self.k_max, self.k
            ));
        }
        if self.max_edge_states < self.min_edge_steps {
            return Err(format!(
                "graph.max_edge_states = {} must be at least graph.min_edge_steps = {}",
                self.max_edge_states, self.min_edge_steps
            ));
        }
        let samples = self.n_nodes.saturating_mul(self.max_sample_factor);
        if samples > MAX_BUILD_SAMPLES {
            return Err(format!(
                "graph.n_nodes * graph.max_sample_factor = {} * {} = {samples}: must be at most \
                 {MAX_BUILD_SAMPLES} (the build's sample budget)",
                self.n_nodes, self.max_sample_factor
            ));
        }
        Ok(())
    }

    /// Hashes every parameter (part of the workspace signature).
    pub fn hash_into(&self, hasher: &mut blake3::Hasher) {
        hasher.update(b"graph-params-v1");
        for v in self.bounds_min.iter().chain(&self.bounds_max) {
            hasher.update(&v.to_le_bytes());
        }
        for v in [
            self.n_nodes,
            self.k,
            self.k_max,
            self.k_step,
            self.min_edge_steps,
            self.max_replans,
            self.enhance_rounds,
            self.enhance_samples,
            self.bridge_samples,
            self.max_sample_factor,
        ] {
            hasher.update(&(v as u64).to_le_bytes());
        }
        for v in [
            self.w_x,
            self.w_q,
            self.w_c,
            self.max_joint_step,
            self.max_base_step,
            self.ik_cost_threshold,
            self.build_sigma,
            self.query_sigma,
            self.sigma_shrink,
        ] {
            hasher.update(&v.to_le_bytes());
        }
        hasher.update(&self.seed.to_le_bytes());
        // Parameters added after v1 are hashed only when they differ from their default, so
        // that the signatures of existing workspaces (and their stored graphs and libraries)
        // stay as they were. The default cap lies far beyond the edges of the project's
        // scenarios (a few thousand states at most), so with it the graph behaves as before.
        let later = [
            (
                "max_edge_states",
                self.max_edge_states,
                DEFAULT_MAX_EDGE_STATES,
            ),
            ("ik_attempts", self.ik_attempts, DEFAULT_IK_ATTEMPTS),
            (
                "endpoint_ik_attempts",
                self.endpoint_ik_attempts,
                DEFAULT_ENDPOINT_IK_ATTEMPTS,
            ),
        ];
        for (name, value, default) in later {
            if value != default {
                hasher.update(name.as_bytes());
                hasher.update(&(value as u64).to_le_bytes());
            }
        }
    }

    /// Whether `p` lies in the sampling box (inclusive).
    pub fn contains(&self, p: &nalgebra::Point3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.bounds_min[i] && p[i] <= self.bounds_max[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn valid() -> GraphParams {
        GraphParams {
            bounds_min: [0.0, 0.0, 0.5],
            bounds_max: [1.0, 1.0, 1.0],
            ..GraphParams::default()
        }
    }

    #[test]
    fn defaults_with_bounds_validate() {
        assert_eq!(valid().validate(), Ok(()));
    }

    #[test]
    fn bad_values_name_the_field() {
        let mut p = valid();
        p.bounds_max[2] = 0.2;
        assert!(p.validate().unwrap_err().contains("bounds_min[2]"));
        let mut p = valid();
        p.w_q = f64::NAN;
        assert!(p.validate().unwrap_err().contains("graph.w_q"));
        let mut p = valid();
        p.k_max = 3;
        assert!(p.validate().unwrap_err().contains("k_max"));
        let mut p = valid();
        p.n_nodes = 0;
        assert!(p.validate().unwrap_err().contains("n_nodes"));
    }

    #[test]
    fn steps_that_would_hang_are_refused_with_the_range() {
        for (field, set) in [
            (
                "max_base_step",
                (|p, v| p.max_base_step = v) as fn(&mut GraphParams, f64),
            ),
            ("max_joint_step", |p, v| p.max_joint_step = v),
        ] {
            for bad in [1e-300, 0.0, -0.01, 9.9e-5, f64::NAN, f64::INFINITY, 1.5] {
                let mut p = valid();
                set(&mut p, bad);
                let e = p.validate().expect_err("refused");
                assert!(e.starts_with(&format!("graph.{field} = ")), "{e}");
                assert!(e.contains("must lie in [0.0001, 1.0] ("), "{e}");
            }
            for good in [1e-4, 0.003, 1.0] {
                let mut p = valid();
                set(&mut p, good);
                assert_eq!(p.validate(), Ok(()), "{field} = {good}");
            }
        }
        let e = toml::from_str::<GraphParams>("max_base_step = 1e-300")
            .map(|p| GraphParams {
                bounds_max: [1.0; 3],
                ..p
            })
            .expect("parses")
            .validate()
            .expect_err("refused");
        assert!(e.contains("graph.max_base_step = 1e-300"), "{e}");
    }

    #[test]
    fn every_number_has_a_range() {
        type Set = fn(&mut GraphParams);
        let bad: [(&str, Set); 29] = [
            ("bounds_min[0]", |p| p.bounds_min[0] = -1e4),
            ("bounds_max[1]", |p| p.bounds_max[1] = f64::INFINITY),
            ("w_x", |p| p.w_x = -1.0),
            ("w_q", |p| p.w_q = 1e7),
            ("w_c", |p| p.w_c = f64::NAN),
            ("ik_cost_threshold", |p| p.ik_cost_threshold = 0.0),
            ("build_sigma", |p| p.build_sigma = 0.0),
            ("query_sigma", |p| p.query_sigma = 11.0),
            ("sigma_shrink", |p| p.sigma_shrink = 0.0),
            ("sigma_shrink", |p| p.sigma_shrink = 1.5),
            ("n_nodes", |p| p.n_nodes = 1),
            ("k", |p| p.k = 0),
            ("k_max", |p| p.k_max = 1001),
            ("k_step", |p| p.k_step = 0),
            ("min_edge_steps", |p| p.min_edge_steps = 100_001),
            ("max_edge_states", |p| p.max_edge_states = 0),
            ("ik_attempts", |p| p.ik_attempts = 0),
            ("endpoint_ik_attempts", |p| p.endpoint_ik_attempts = 1001),
            ("max_edge_states", |p| p.max_edge_states = 1_000_001),
            ("max_edge_states", |p| p.max_edge_states = 3),
            ("max_replans", |p| p.max_replans = 10_001),
            ("enhance_rounds", |p| p.enhance_rounds = usize::MAX),
            ("enhance_samples", |p| p.enhance_samples = 0),
            ("bridge_samples", |p| p.bridge_samples = 10_001),
            ("max_sample_factor", |p| p.max_sample_factor = 0),
            ("max_sample_factor", |p| p.max_sample_factor = 100_000),
            ("k_max", |p| p.k_max = 3),
            ("bounds", |p| p.bounds_min[2] = 2.0),
            ("n_nodes * graph.max_sample_factor", |p| {
                p.n_nodes = 1_000_000;
                p.max_sample_factor = 11;
            }),
        ];
        for (field, set) in bad {
            let mut p = valid();
            set(&mut p);
            let e = p.validate().expect_err(field);
            assert!(e.contains(&format!("graph.{field}")), "{field}: {e}");
            assert!(
                e.contains("must"),
                "{field}: the accepted values are named: {e}"
            );
        }
        // The edges of every range are accepted.
        let mut p = valid();
        p.w_x = 0.0;
        p.w_q = 1e6;
        p.k_step = 1000;
        p.max_edge_states = p.min_edge_steps;
        p.max_replans = 10_000;
        p.enhance_rounds = 0;
        p.sigma_shrink = 1.0;
        p.bounds_min[0] = -1000.0;
        p.n_nodes = 250_000;
        p.max_sample_factor = 40;
        assert_eq!(p.validate(), Ok(()));
    }

    #[test]
    fn unknown_keys_are_refused() {
        let e = toml::from_str::<GraphParams>("n_node = 3").unwrap_err();
        assert!(e.to_string().contains("n_node"), "{e}");
        let p: GraphParams = toml::from_str("n_nodes = 50\nk = 8").unwrap();
        assert_eq!((p.n_nodes, p.k, p.k_max), (50, 8, 21));
    }

    #[test]
    fn parameters_added_later_keep_the_old_hash_at_their_default() {
        // The hash of these parameters before `max_edge_states` existed: stored graphs and
        // libraries of existing workspaces keep their signature.
        let mut h = blake3::Hasher::new();
        valid().hash_into(&mut h);
        assert_eq!(
            h.finalize().to_hex().as_str(),
            "f1a1a882d43ede31472148027de903fb73176747f6d8e92bcec13d2d92483eac"
        );
    }

    #[test]
    fn the_default_ik_attempts_are_the_solvers_own() {
        // The build used the solver's default before the parameter existed: same graphs.
        assert_eq!(DEFAULT_IK_ATTEMPTS, robots::IkOptions::default().attempts);
    }

    #[test]
    fn every_parameter_changes_the_hash() {
        let hash = |p: &GraphParams| {
            let mut h = blake3::Hasher::new();
            p.hash_into(&mut h);
            h.finalize()
        };
        let base = hash(&valid());
        let mut p = valid();
        p.seed = 2;
        assert_ne!(hash(&p), base);
        let mut p = valid();
        p.w_c = 1.5;
        assert_ne!(hash(&p), base);
        let mut p = valid();
        p.max_edge_states = 5000;
        assert_ne!(hash(&p), base);
        let mut p = valid();
        p.ik_attempts = 9;
        assert_ne!(hash(&p), base);
        let mut p = valid();
        p.endpoint_ik_attempts = 16;
        assert_ne!(hash(&p), base);
        assert_eq!(hash(&valid()), base);
    }
}
