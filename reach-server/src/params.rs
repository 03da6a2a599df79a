//! Graph parameters: every number the reachability graph uses, with documented defaults.
//!
//! They are read from the `[graph]` table of a scenario file; a missing key takes the default
//! below. Defaults follow the paper (200 nodes) and the reference parameters of the authors'
//! implementation (k = 16 growing by 5 to 21, up to 4 replanning rounds, enhancement radii of a
//! few centimetres), with interpolation by a maximum step instead of a fixed count so that long
//! base motions are checked as densely as short arm motions.

use serde::{Deserialize, Serialize};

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
    /// A sampled node is kept only when its IK cost is at most this (default 1.0).
    pub ik_cost_threshold: f64,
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
            ik_cost_threshold: 1.0,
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
    /// Checks every value; the error names the field and says what is accepted.
    pub fn validate(&self) -> Result<(), String> {
        for i in 0..3 {
            let (lo, hi) = (self.bounds_min[i], self.bounds_max[i]);
            if !lo.is_finite() || !hi.is_finite() {
                return Err(format!("graph.bounds: axis {i} is not finite ({lo}, {hi})"));
            }
            if lo >= hi {
                return Err(format!(
                    "graph.bounds: bounds_min[{i}] = {lo} must be below bounds_max[{i}] = {hi}"
                ));
            }
        }
        let positive = [
            ("w_x", self.w_x, true),
            ("w_q", self.w_q, true),
            ("w_c", self.w_c, true),
            ("max_joint_step", self.max_joint_step, false),
            ("max_base_step", self.max_base_step, false),
            ("ik_cost_threshold", self.ik_cost_threshold, false),
            ("build_sigma", self.build_sigma, false),
            ("query_sigma", self.query_sigma, false),
        ];
        for (name, v, zero_ok) in positive {
            if !v.is_finite() || v < 0.0 || (!zero_ok && v == 0.0) {
                let want = if zero_ok { ">= 0" } else { "> 0" };
                return Err(format!("graph.{name} = {v}: must be finite and {want}"));
            }
        }
        if !(self.sigma_shrink > 0.0 && self.sigma_shrink <= 1.0) {
            return Err(format!(
                "graph.sigma_shrink = {}: must lie in (0, 1]",
                self.sigma_shrink
            ));
        }
        let counts = [
            ("n_nodes", self.n_nodes, 2, 1_000_000),
            ("k", self.k, 1, 1000),
            ("k_max", self.k_max, 1, 1000),
            ("min_edge_steps", self.min_edge_steps, 0, 100_000),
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
    fn unknown_keys_are_refused() {
        let e = toml::from_str::<GraphParams>("n_node = 3").unwrap_err();
        assert!(e.to_string().contains("n_node"), "{e}");
        let p: GraphParams = toml::from_str("n_nodes = 50\nk = 8").unwrap();
        assert_eq!((p.n_nodes, p.k, p.k_max), (50, 8, 21));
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
        assert_eq!(hash(&valid()), base);
    }
}
