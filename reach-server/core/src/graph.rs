//! The reachability graph (paper Section IV): `constructRG` and path queries with lazy repair.
//!
//! Nodes are end-effector positions `x` with a validated configuration `q` and its IK cost `c`
//! (Eq. 2). Edges join k nearest neighbours by position and cost Eq. 3,
//! `w_x |x1 - x2| + w_q |q1 - q2| + w_c (c1 + c2)`, with the base yaw difference taken on the
//! circle. Edges are added unchecked at build time and checked for collision only when a query
//! wants them ("lazy"): a checked edge is marked and never checked again, a colliding one is
//! removed for good, so every query leaves the graph better for the next.
//!
//! Edge check: q is interpolated linearly (yaw on the circle) between the two configurations in
//! `max(min_edge_steps + 1, ceil(max arm-joint or yaw change / max_joint_step),
//! ceil(base translation / max_base_step))` segments; every interior state is checked against
//! the world and for self-collision, in bisection order (midpoint first), which finds a collision
//! after a few states. A motion that would need more than `max_edge_states` interior states is
//! refused as not free (it is never checked more coarsely than the steps ask).
//!
//! Node ids are assigned once and never reused, so an id names the same node for the lifetime of
//! the graph (and across restarts, through snapshots).

use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::time::{Duration, Instant};

use kiddo::{KdTree, SquaredEuclidean};
use nalgebra::Point3;
use petgraph::stable_graph::{EdgeIndex, NodeIndex, StableUnGraph};
use petgraph::unionfind::UnionFind;
use petgraph::visit::{EdgeRef, IntoEdgeReferences, NodeIndexable};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use robots::collision::in_collision;
use robots::model::BASE_DOF;
use robots::{FkState, IkOptions, IkSolution, IkSolver};
use serde::{Deserialize, Serialize};

use crate::params::GraphParams;
use crate::recency::Recency;
use crate::stop::{Stop, Stopped};
use crate::workspace::Workspace;

/// States of a motion the coarse pass of a query checks (the first three bisection levels).
const COARSE_STATES: usize = 7;

/// Cross pairs tried when removals have split the graph in two.
const REJOIN_PAIRS: usize = 12;

/// Two positions closer than this (metres) are the same node: a query endpoint reuses it.
pub const SAME_NODE_DISTANCE: f64 = 1e-3;

/// How far (metres) an anchor configuration's end effector may be from its point.
pub const ANCHOR_TOLERANCE: f64 = 0.01;

/// How a node came into the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum NodeOrigin {
    /// Sampled uniformly in the box at build time.
    Sampled,
    /// Added by Gaussian enhancement around a node that could not connect.
    Enhanced,
    /// The start or goal of a query.
    Endpoint,
}

impl NodeOrigin {
    /// Lower-case name, as logs and tools print it.
    pub fn as_str(self) -> &'static str {
        match self {
            NodeOrigin::Sampled => "sampled",
            NodeOrigin::Enhanced => "enhanced",
            NodeOrigin::Endpoint => "endpoint",
        }
    }
}

/// Bounds on what queries leave behind in a graph that lives long (a server's, answering many
/// planners for days). The graph's build (its sampled nodes and the enhancement that joined
/// them) is never evicted; see [`ReachGraph::set_limits`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GraphLimits {
    /// Most nodes the graph keeps after a query. Beyond it, the nodes queries added (their
    /// endpoints, enhancement samples and bridges) leave, the least recently used first, with
    /// their edges; a node on an answered path counts as used. `None`: no cap, every endpoint stays (a
    /// planner's in-process graph, which lives for one run, learns from all of them).
    pub max_nodes: Option<usize>,
    /// Most removed edges remembered, oldest forgotten first (the `edges_removed` counter
    /// keeps the total).
    pub max_removed_log: usize,
}

impl Default for GraphLimits {
    fn default() -> GraphLimits {
        GraphLimits {
            max_nodes: None,
            max_removed_log: 100_000,
        }
    }
}

/// A node: end-effector position, configuration and IK cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Node {
    /// Stable id (never reused).
    pub id: u32,
    /// End-effector position, metres.
    pub position: [f64; 3],
    /// Configuration, base first.
    pub q: Vec<f64>,
    /// IK cost of `q` (Eq. 2).
    pub ik_cost: f64,
    /// How the node came.
    pub origin: NodeOrigin,
}

impl Node {
    fn point(&self) -> Point3<f64> {
        Point3::from(self.position)
    }
}

/// An edge's data.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Edge {
    /// Eq. 3 cost.
    pub cost: f64,
    /// Whether the edge has been checked collision-free.
    pub checked: bool,
}

/// An edge removed because its motion collides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RemovedEdge {
    /// One end (node id).
    pub from_id: u32,
    /// The other end (node id).
    pub to_id: u32,
    /// What it hit.
    pub reason: String,
}

/// Running counters of the work the graph has done (persisted with it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct GraphCounters {
    /// Path queries answered by the graph (library hits are not counted here).
    pub queries: u64,
    /// Edges collision-checked.
    pub edges_checked: u64,
    /// Edges removed because they collide.
    pub edges_removed: u64,
    /// Nodes added by enhancement.
    pub nodes_enhanced: u64,
    /// Nodes replaced by an enhanced sample after losing every edge.
    pub nodes_replaced: u64,
    /// Nodes removed (lost every edge and no replacement could connect).
    pub nodes_removed: u64,
    /// Query-added nodes evicted to keep the graph within its node cap (not persisted: a
    /// count since this process started).
    #[serde(skip)]
    pub nodes_evicted: u64,
}

/// Build progress, reported after every batch of IK validations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuildProgress {
    /// Nodes validated so far.
    pub validated: usize,
    /// Samples rejected so far (inside an obstacle, IK failed, or cost above the threshold).
    pub rejected: usize,
    /// Nodes wanted (`n_nodes`).
    pub target: usize,
    /// Time since the build started.
    pub elapsed: Duration,
    /// Whether the build is finished (nodes and edges).
    pub done: bool,
}

/// What a build did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuildReport {
    /// Nodes in the graph.
    pub nodes: usize,
    /// Edges in the graph.
    pub edges: usize,
    /// Samples drawn.
    pub samples: usize,
    /// Samples rejected.
    pub rejected: usize,
    /// Extra edges added to join separate pieces into one.
    pub bridges: usize,
    /// Wall time of the build.
    pub elapsed: Duration,
}

/// Repairs done while answering one query.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Repairs {
    /// Edges collision-checked.
    pub edges_checked: u32,
    /// Edges removed.
    pub edges_removed: u32,
    /// Nodes added by enhancement.
    pub nodes_enhanced: u32,
    /// Dijkstra runs after the first.
    pub replans: u32,
}

/// A path from the graph.
#[derive(Debug, Clone, PartialEq)]
pub struct PathAnswer {
    /// Configurations from start to goal (the first reaches the start, the last the goal).
    pub path: Vec<Vec<f64>>,
    /// End-effector position of each configuration.
    pub positions: Vec<[f64; 3]>,
    /// Node id of each configuration.
    pub node_ids: Vec<u32>,
    /// Sum of the Eq. 3 costs of the path's edges (0 when start and goal are one node).
    pub cost: f64,
    /// What the query repaired.
    pub repairs: Repairs,
}

/// Why a query could not be answered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QueryError {
    /// A coordinate is NaN or infinite.
    #[error("{field} = ({x}, {y}, {z}) is not finite", x = point[0], y = point[1], z = point[2])]
    NotFinite {
        /// `start` or `goal` (or `pairs[i].start` ...).
        field: String,
        /// The point as given.
        point: [f64; 3],
    },
    /// A point lies outside the graph's sampling box.
    #[error(
        "{field} = ({:.3}, {:.3}, {:.3}) is outside the workspace box [{:.3}, {:.3}, {:.3}] .. [{:.3}, {:.3}, {:.3}]",
        point[0], point[1], point[2], min[0], min[1], min[2], max[0], max[1], max[2]
    )]
    OutOfBounds {
        /// Which point.
        field: String,
        /// The point.
        point: [f64; 3],
        /// Box lower corner.
        min: [f64; 3],
        /// Box upper corner.
        max: [f64; 3],
    },
    /// The robot cannot reach a point (IK failed; the reason says why).
    #[error("{field} is unreachable: {reason}")]
    Unreachable {
        /// Which point.
        field: String,
        /// The IK failure.
        reason: String,
    },
    /// Both ends are reachable but no collision-free path joins them.
    #[error("no collision-free path: {reason}")]
    NoPath {
        /// Why.
        reason: String,
    },
    /// The graph has not been built yet.
    #[error("the reachability graph is not built yet: call BuildGraph first")]
    NotBuilt,
    /// The caller's [`Stop`] fired (cancelled, or its deadline passed) before the query
    /// finished; the graph keeps what the query did before that, which is whole nodes and
    /// edges.
    #[error("the query stopped before it finished: {0}")]
    Stopped(#[from] Stopped),
    /// A given end configuration cannot anchor the path.
    #[error("{field} cannot anchor the path: {reason}")]
    BadConfiguration {
        /// `start_configuration` or `goal_configuration`.
        field: String,
        /// Why.
        reason: String,
    },
}

/// Why a build or a snapshot restore failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// Too few samples validated.
    #[error(
        "only {validated} of {target} nodes validated after {samples} samples ({rejected} rejected): \
         the sampling box [{min:?} .. {max:?}] lies mostly out of the robot's reach or inside \
         obstacles; shrink graph.bounds_min/bounds_max or raise graph.max_sample_factor"
    )]
    TooFewNodes {
        /// Nodes validated.
        validated: usize,
        /// Nodes wanted.
        target: usize,
        /// Samples drawn.
        samples: usize,
        /// Samples rejected.
        rejected: usize,
        /// Box lower corner.
        min: [f64; 3],
        /// Box upper corner.
        max: [f64; 3],
    },
    /// A snapshot does not fit this workspace.
    #[error("stored graph does not fit this workspace: {0}")]
    Snapshot(String),
}

/// Everything needed to restore a graph exactly (serialisable).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraphSnapshot {
    /// Nodes, by ascending id.
    pub nodes: Vec<Node>,
    /// Edges as (from id, to id, data).
    pub edges: Vec<(u32, u32, Edge)>,
    /// Removed edges, oldest first.
    pub removed: Vec<RemovedEdge>,
    /// The next id to assign.
    pub next_id: u32,
    /// Whether the build finished.
    pub built: bool,
    /// Build wall time, seconds.
    pub build_seconds: f64,
    /// Counters.
    pub counters: GraphCounters,
}

impl GraphSnapshot {
    /// One page of this snapshot: the first `size` nodes (at least one) with ids after `after`
    /// (from the start without), and the edges and removed edges whose smaller node id lies
    /// among them, or after them when this is the last page, so that the pages of one snapshot
    /// hold every node and edge exactly once. Returns the page and, while more nodes follow,
    /// the last node id it holds (where the next page starts).
    pub fn page(self, after: Option<u32>, size: usize) -> (GraphSnapshot, Option<u32>) {
        let GraphSnapshot {
            nodes,
            edges,
            removed,
            next_id,
            built,
            build_seconds,
            counters,
        } = self;
        let rest: Vec<Node> = nodes
            .into_iter()
            .filter(|n| after.is_none_or(|a| n.id > a))
            .collect();
        let more = rest.len() > size.max(1);
        let nodes: Vec<Node> = rest.into_iter().take(size.max(1)).collect();
        let last = nodes.last().map(|n| n.id);
        let mine = |a: u32, b: u32| {
            let low = a.min(b);
            after.is_none_or(|x| low > x) && (!more || last.is_some_and(|l| low <= l))
        };
        let page = GraphSnapshot {
            nodes,
            edges: edges.into_iter().filter(|e| mine(e.0, e.1)).collect(),
            removed: removed
                .into_iter()
                .filter(|r| mine(r.from_id, r.to_id))
                .collect(),
            next_id,
            built,
            build_seconds,
            counters,
        };
        (page, if more { last } else { None })
    }
}

/// The reachability graph of one workspace. Queries repair it, so they take `&mut self`; wrap it
/// in a lock to share it.
#[derive(Debug)]
pub struct ReachGraph {
    ws: Arc<Workspace>,
    graph: StableUnGraph<Node, Edge>,
    index: HashMap<u32, NodeIndex>,
    tree: KdTree<f64, 3>,
    next_id: u32,
    removed: Vec<RemovedEdge>,
    built: bool,
    build_seconds: f64,
    counters: GraphCounters,
    state: FkState,
    limits: GraphLimits,
    /// Query-added nodes (by id) by last use, for [`GraphLimits::max_nodes`].
    recency: Recency<u32>,
}

/// A validated sample: end-effector position, configuration, IK cost.
type Sample = (Point3<f64>, Vec<f64>, f64);

/// Where an enhancement looks and what it must achieve.
#[derive(Debug, Clone, Copy)]
enum Enhance {
    /// Find a sample that connects to `node` and to the rest of the graph.
    Bridge,
    /// Find a sample that connects to the rest of the graph (it replaces `node`).
    Replace,
}

impl ReachGraph {
    /// An empty, unbuilt graph for `ws`.
    pub fn new(ws: Arc<Workspace>) -> ReachGraph {
        let state = FkState::new(ws.model());
        ReachGraph {
            ws,
            graph: StableUnGraph::default(),
            index: HashMap::new(),
            tree: KdTree::new(),
            next_id: 0,
            removed: Vec::new(),
            built: false,
            build_seconds: 0.0,
            counters: GraphCounters::default(),
            state,
            limits: GraphLimits::default(),
            recency: Recency::default(),
        }
    }

    /// Sets the bounds on what queries leave behind and applies them at once (nodes evicted,
    /// the removed-edge log trimmed). Of the nodes restored from a snapshot only endpoints
    /// may leave (the snapshot does not record which enhancement samples the build made); they
    /// count towards the cap all the same.
    pub fn set_limits(&mut self, limits: GraphLimits) {
        self.limits = limits;
        self.trim_removed_log();
        self.evict_over_cap(&[]);
    }

    /// The bounds in force.
    pub fn limits(&self) -> GraphLimits {
        self.limits
    }

    /// The workspace.
    pub fn workspace(&self) -> &Arc<Workspace> {
        &self.ws
    }

    /// Whether the build has finished.
    pub fn is_built(&self) -> bool {
        self.built
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.graph.node_count()
    }

    /// Number of edges.
    pub fn edge_count(&self) -> usize {
        self.graph.edge_count()
    }

    /// Build wall time in seconds (0 before the build).
    pub fn build_seconds(&self) -> f64 {
        self.build_seconds
    }

    /// Counters of the work done.
    pub fn counters(&self) -> GraphCounters {
        self.counters
    }

    /// The node with id `id`.
    pub fn node(&self, id: u32) -> Option<&Node> {
        self.index.get(&id).map(|&i| &self.graph[i])
    }

    /// Ids of a node's neighbours.
    pub fn neighbours(&self, id: u32) -> Vec<u32> {
        self.index.get(&id).map_or_else(Vec::new, |&i| {
            self.graph.neighbors(i).map(|n| self.graph[n].id).collect()
        })
    }

    /// The edge between two nodes, if any.
    pub fn edge(&self, a: u32, b: u32) -> Option<Edge> {
        let (ia, ib) = (*self.index.get(&a)?, *self.index.get(&b)?);
        self.graph.find_edge(ia, ib).map(|e| self.graph[e])
    }

    /// Number of connected pieces (1 for a healthy graph, 0 when empty).
    pub fn components(&self) -> usize {
        let mut uf = UnionFind::<usize>::new(self.graph.node_bound());
        for e in self.graph.edge_references() {
            uf.union(e.source().index(), e.target().index());
        }
        let roots: HashSet<usize> = self
            .graph
            .node_indices()
            .map(|i| uf.find(i.index()))
            .collect();
        roots.len()
    }

    /// Eq. 3 cost of an edge between two nodes.
    pub fn edge_cost(&self, a: &Node, b: &Node) -> f64 {
        let p = self.ws.params();
        let dx = (a.point() - b.point()).norm();
        let dq = self.ws.model().distance(&a.q, &b.q);
        p.w_x * dx + p.w_q * dq + p.w_c * (a.ik_cost + b.ik_cost)
    }

    /// `constructRG`: samples and validates nodes (in parallel), then connects each to its k
    /// nearest neighbours without collision checks, then joins separate pieces with their
    /// closest pairs. Calls `progress` after every batch. Does nothing when already built.
    ///
    /// Deterministic for a given seed, whatever the number of threads.
    ///
    /// # Errors
    /// [`GraphError::TooFewNodes`] when the sample budget runs out.
    pub fn build(
        &mut self,
        progress: &mut dyn FnMut(BuildProgress),
    ) -> Result<BuildReport, GraphError> {
        let started = Instant::now();
        if self.built {
            progress(BuildProgress {
                validated: self.node_count(),
                rejected: 0,
                target: self.ws.params().n_nodes,
                elapsed: Duration::ZERO,
                done: true,
            });
            return Ok(BuildReport {
                nodes: self.node_count(),
                edges: self.edge_count(),
                samples: 0,
                rejected: 0,
                bridges: 0,
                elapsed: Duration::ZERO,
            });
        }
        self.clear();
        let ws = Arc::clone(&self.ws);
        let p = ws.params();
        let target = p.n_nodes;
        let budget = target.saturating_mul(p.max_sample_factor);
        let mut rng = SmallRng::seed_from_u64(p.seed);
        let options = IkOptions {
            attempts: p.ik_attempts,
            ..IkOptions::default()
        };
        let (mut samples, mut rejected) = (0usize, 0usize);
        let mut accepted: Vec<Sample> = Vec::with_capacity(target);
        while accepted.len() < target && samples < budget {
            let missing = target - accepted.len();
            let batch = (missing + missing / 2).clamp(16, budget - samples);
            let candidates: Vec<(u64, Point3<f64>)> = (0..batch)
                .map(|i| {
                    let x = Point3::new(
                        rng.random_range(p.bounds_min[0]..=p.bounds_max[0]),
                        rng.random_range(p.bounds_min[1]..=p.bounds_max[1]),
                        rng.random_range(p.bounds_min[2]..=p.bounds_max[2]),
                    );
                    (
                        p.seed ^ ((samples + i) as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                        x,
                    )
                })
                .collect();
            samples += batch;
            let solved: Vec<Option<Sample>> = candidates
                .par_iter()
                .map_init(
                    || IkSolver::new(ws.model(), ws.world()),
                    |solver, (seed, x)| {
                        if ws.world().body_containing(x, 0.0).is_some() {
                            return None;
                        }
                        match solver.solve(x, &options, *seed) {
                            Ok(s) if s.cost <= p.ik_cost_threshold => Some((*x, s.q, s.cost)),
                            _ => None,
                        }
                    },
                )
                .collect();
            for s in solved {
                match s {
                    Some(n) if accepted.len() < target => accepted.push(n),
                    Some(_) => {}
                    None => rejected += 1,
                }
            }
            progress(BuildProgress {
                validated: accepted.len(),
                rejected,
                target,
                elapsed: started.elapsed(),
                done: false,
            });
        }
        if accepted.len() < target {
            self.clear();
            return Err(GraphError::TooFewNodes {
                validated: accepted.len(),
                target,
                samples,
                rejected,
                min: p.bounds_min,
                max: p.bounds_max,
            });
        }
        let ids: Vec<NodeIndex> = accepted
            .into_iter()
            .map(|(x, q, c)| self.add_node(x, q, c, NodeOrigin::Sampled))
            .collect();
        for &i in &ids {
            let x = self.graph[i].position;
            let near = self.tree.nearest_n::<SquaredEuclidean>(&x, p.k + 1);
            for n in near {
                let j = self.index[&(n.item as u32)];
                if j != i && self.graph.find_edge(i, j).is_none() {
                    self.add_edge(i, j, false);
                }
            }
        }
        let bridges = self.join_components();
        self.built = true;
        self.build_seconds = started.elapsed().as_secs_f64();
        progress(BuildProgress {
            validated: self.node_count(),
            rejected,
            target,
            elapsed: started.elapsed(),
            done: true,
        });
        Ok(BuildReport {
            nodes: self.node_count(),
            edges: self.edge_count(),
            samples,
            rejected,
            bridges,
            elapsed: started.elapsed(),
        })
    }

    /// Checks that a point is finite and inside the sampling box.
    ///
    /// # Errors
    /// [`QueryError::NotFinite`] or [`QueryError::OutOfBounds`] naming `field`.
    pub fn check_point(&self, field: &str, p: &Point3<f64>) -> Result<(), QueryError> {
        check_point(self.ws.params(), field, p)
    }

    /// Cheapest collision-free path between two end-effector positions, repairing the graph on
    /// the way (see the module documentation). Start and goal become nodes of the graph.
    ///
    /// # Errors
    /// A [`QueryError`] saying which point is bad or unreachable, or why no path exists.
    pub fn query(
        &mut self,
        start: &Point3<f64>,
        goal: &Point3<f64>,
    ) -> Result<PathAnswer, QueryError> {
        self.query_anchored(start, goal, None, None, &Stop::never())
    }

    /// [`Self::query`] with the path's end configurations given (a planner's solved keyframes),
    /// stopping when `stop` fires. An anchored end is joined to the graph as it is, instead of
    /// by a fresh IK solution that may stand anywhere round the point; `None` ends are joined as
    /// [`Self::query`] joins them. An anchor must put the end effector within
    /// [`ANCHOR_TOLERANCE`] of its point, respect the joint limits and be collision-free.
    /// `stop` is checked between edge checks and between the states of each edge check, so the
    /// query ends within one state check (or one IK solve of an endpoint) of it.
    ///
    /// # Errors
    /// As [`Self::query`], [`QueryError::BadConfiguration`] for an unusable anchor, and
    /// [`QueryError::Stopped`].
    pub fn query_anchored(
        &mut self,
        start: &Point3<f64>,
        goal: &Point3<f64>,
        start_q: Option<&[f64]>,
        goal_q: Option<&[f64]>,
        stop: &Stop,
    ) -> Result<PathAnswer, QueryError> {
        self.check_point("start", start)?;
        self.check_point("goal", goal)?;
        if let Some(q) = start_q {
            self.check_anchor("start_configuration", start, q)?;
        }
        if let Some(q) = goal_q {
            self.check_anchor("goal_configuration", goal, q)?;
        }
        if !self.built {
            return Err(QueryError::NotBuilt);
        }
        stop.check()?;
        self.counters.queries += 1;
        let out = self.query_attached(start, goal, start_q, goal_q, stop);
        self.recency.advance();
        let keep: Vec<u32> = out
            .as_ref()
            .map(|a| {
                [a.node_ids.first(), a.node_ids.last()]
                    .into_iter()
                    .flatten()
                    .copied()
                    .collect()
            })
            .unwrap_or_default();
        self.evict_over_cap(&keep);
        out
    }

    /// [`Self::query_anchored`] once its input is checked: attach the ends, solve between
    /// them, let anchored ends go.
    fn query_attached(
        &mut self,
        start: &Point3<f64>,
        goal: &Point3<f64>,
        start_q: Option<&[f64]>,
        goal_q: Option<&[f64]>,
        stop: &Stop,
    ) -> Result<PathAnswer, QueryError> {
        let mut rng = SmallRng::seed_from_u64(query_seed(self.ws.params().seed, start, goal));
        let mut repairs = Repairs::default();
        let s = self.attach(start, start_q, "start", &mut rng, &mut repairs, stop)?;
        let g = match self.attach(goal, goal_q, "goal", &mut rng, &mut repairs, stop) {
            Ok(g) => g,
            Err(e) => {
                if start_q.is_some() {
                    self.remove_node(s, false);
                }
                return Err(e);
            }
        };
        let out = self.solve_between(s, g, &mut rng, repairs, stop);
        // Anchored ends are a caller's configurations, not graph knowledge: they leave with the
        // answer (kept, identical points would pile up query after query).
        for (i, anchored) in [(g, goal_q.is_some()), (s, start_q.is_some())] {
            if anchored && self.graph.contains_node(i) {
                self.remove_node(i, false);
            }
        }
        if let Ok(answer) = &out {
            for &id in &answer.node_ids {
                self.recency.refresh(id);
            }
        }
        out
    }

    /// Removes query-added nodes, least recently used first (never those in `keep`), until
    /// the graph is within [`GraphLimits::max_nodes`] or none is left to remove.
    fn evict_over_cap(&mut self, keep: &[u32]) {
        let Some(cap) = self.limits.max_nodes else {
            return;
        };
        while self.graph.node_count() > cap {
            let Some(id) = self.recency.oldest(keep) else {
                break;
            };
            match self.index.get(&id).copied() {
                Some(i) => {
                    self.remove_node(i, false);
                    self.counters.nodes_evicted += 1;
                }
                None => self.recency.forget(id),
            }
        }
    }

    /// Forgets the oldest removed edges beyond [`GraphLimits::max_removed_log`] (in chunks of
    /// a quarter of the log, so that trimming costs little per removal).
    fn trim_removed_log(&mut self) {
        let cap = self.limits.max_removed_log;
        if self.removed.len() > cap {
            let keep = cap - cap / 4;
            let drop = self.removed.len() - keep;
            self.removed.drain(..drop);
        }
    }

    /// The planning rounds of a query between attached nodes `s` and `g` (see [`Self::query`]).
    fn solve_between(
        &mut self,
        s: NodeIndex,
        g: NodeIndex,
        rng: &mut SmallRng,
        mut repairs: Repairs,
        stop: &Stop,
    ) -> Result<PathAnswer, QueryError> {
        let max_rounds = self.ws.params().max_replans + 1;
        for round in 0..max_rounds {
            if round > 0 {
                repairs.replans += 1;
            }
            stop.check()?;
            let Some((path, _)) = shortest_path(&self.graph, s, g) else {
                if self.rejoin(s, rng, &mut repairs, stop)? {
                    continue;
                }
                return Err(QueryError::NoPath {
                    reason: format!(
                        "start (node {}) and goal (node {}) lie in separate pieces of the graph \
                         after {} edge removals",
                        self.graph[s].id, self.graph[g].id, repairs.edges_removed
                    ),
                });
            };
            // Two passes over the path's unchecked edges. First a coarse one (the first
            // COARSE_STATES states of each motion in bisection order), which finds most
            // colliding edges at a fraction of the cost; only when none collides, the full
            // check, stopping at the first collision. Either way, replan after removals
            // instead of finishing checks on edges the next path may not use.
            let unchecked: Vec<(NodeIndex, NodeIndex)> = path
                .windows(2)
                .filter(|w| {
                    self.graph
                        .find_edge(w[0], w[1])
                        .is_some_and(|e| !self.graph[e].checked)
                })
                .map(|w| (w[0], w[1]))
                .collect();
            let mut lost: Vec<NodeIndex> = Vec::new();
            for &(a, b) in &unchecked {
                if let Some(reason) = self.check_edge_up_to(a, b, Some(COARSE_STATES), stop)? {
                    repairs.edges_checked += 1;
                    self.reject_edge(a, b, reason, rng, &mut repairs, stop)?;
                    lost.extend([a, b]);
                }
            }
            if lost.is_empty() {
                for &(a, b) in &unchecked {
                    repairs.edges_checked += 1;
                    match self.check_edge_up_to(a, b, None, stop)? {
                        None => {
                            if let Some(e) = self.graph.find_edge(a, b) {
                                self.graph[e].checked = true;
                            }
                        }
                        Some(reason) => {
                            self.reject_edge(a, b, reason, rng, &mut repairs, stop)?;
                            lost.extend([a, b]);
                            break;
                        }
                    }
                }
            }
            if lost.is_empty() {
                return Ok(self.answer(&path, repairs));
            }
            for n in lost {
                if self.graph.contains_node(n) && self.graph.neighbors(n).next().is_none() {
                    let keep = n == s || n == g;
                    self.repair_node(n, keep, rng, &mut repairs, stop)?;
                    if keep && self.graph.neighbors(n).next().is_none() {
                        let which = if n == s { "start" } else { "goal" };
                        return Err(QueryError::NoPath {
                            reason: format!(
                                "the {which} lost every edge to collisions and no sample around \
                                 it reconnects"
                            ),
                        });
                    }
                }
            }
        }
        Err(QueryError::NoPath {
            reason: format!(
                "every path found still collided after {} replanning rounds ({} edges removed); \
                 raise graph.max_replans or graph.n_nodes",
                max_rounds - 1,
                repairs.edges_removed
            ),
        })
    }

    /// A serialisable copy of the whole graph.
    pub fn snapshot(&self) -> GraphSnapshot {
        let mut nodes: Vec<Node> = self.graph.node_weights().cloned().collect();
        nodes.sort_by_key(|n| n.id);
        let mut edges: Vec<(u32, u32, Edge)> = self
            .graph
            .edge_references()
            .map(|e| {
                let (a, b) = (self.graph[e.source()].id, self.graph[e.target()].id);
                (a.min(b), a.max(b), *e.weight())
            })
            .collect();
        edges.sort_by_key(|e| (e.0, e.1));
        GraphSnapshot {
            nodes,
            edges,
            removed: self.removed.clone(),
            next_id: self.next_id,
            built: self.built,
            build_seconds: self.build_seconds,
            counters: self.counters,
        }
    }

    /// Removed edges, oldest first.
    pub fn removed_edges(&self) -> &[RemovedEdge] {
        &self.removed
    }

    /// Restores a graph from a snapshot taken for the same workspace.
    ///
    /// # Errors
    /// [`GraphError::Snapshot`] when the snapshot does not fit (wrong dof, unknown node ids,
    /// duplicate ids, non-finite values).
    pub fn from_snapshot(
        ws: Arc<Workspace>,
        snap: GraphSnapshot,
    ) -> Result<ReachGraph, GraphError> {
        let dof = ws.model().dof();
        let mut g = ReachGraph::new(ws);
        for n in snap.nodes {
            if n.q.len() != dof {
                return Err(GraphError::Snapshot(format!(
                    "node {} has {} joint values, the robot has {dof}",
                    n.id,
                    n.q.len()
                )));
            }
            if !n.q.iter().chain(&n.position).all(|v| v.is_finite()) || !n.ik_cost.is_finite() {
                return Err(GraphError::Snapshot(format!("node {} is not finite", n.id)));
            }
            if n.id >= snap.next_id || g.index.contains_key(&n.id) {
                return Err(GraphError::Snapshot(format!(
                    "node id {} is duplicated or not below next_id {}",
                    n.id, snap.next_id
                )));
            }
            let id = n.id;
            let pos = n.position;
            // Restored endpoints may leave again (oldest id first); restored enhancement
            // samples stay, since the snapshot does not say which of them the build made.
            if n.origin == NodeOrigin::Endpoint {
                g.recency.touch(id);
            }
            let i = g.graph.add_node(n);
            g.index.insert(id, i);
            g.tree.add(&pos, u64::from(id));
        }
        for (a, b, e) in snap.edges {
            let (Some(&ia), Some(&ib)) = (g.index.get(&a), g.index.get(&b)) else {
                return Err(GraphError::Snapshot(format!(
                    "edge {a} - {b} names a missing node"
                )));
            };
            if !e.cost.is_finite() || ia == ib {
                return Err(GraphError::Snapshot(format!("edge {a} - {b} is invalid")));
            }
            g.graph.add_edge(ia, ib, e);
        }
        g.next_id = snap.next_id;
        g.removed = snap.removed;
        g.built = snap.built;
        g.build_seconds = snap.build_seconds;
        g.counters = snap.counters;
        Ok(g)
    }

    /// Checks the straight motion between two configurations (yaw on the circle): `None` when
    /// free, otherwise what collides and where along the motion.
    pub fn check_motion(&mut self, qa: &[f64], qb: &[f64]) -> Option<String> {
        // A stop that never fires: the check always runs to its end.
        self.check_motion_up_to(qa, qb, None, &Stop::never())
            .unwrap_or_else(|why| Some(format!("the check {why}")))
    }

    /// [`Self::check_motion`] that stops after `limit` interior states (in bisection order) when
    /// a limit is given: a coarse check that can only prove a collision, never freedom. `stop`
    /// is checked before every state.
    fn check_motion_up_to(
        &mut self,
        qa: &[f64],
        qb: &[f64],
        limit: Option<usize>,
        stop: &Stop,
    ) -> Result<Option<String>, Stopped> {
        let model = self.ws.model();
        let p = self.ws.params();
        let mut diff = vec![0.0; qa.len()];
        model.difference(qa, qb, &mut diff);
        let base = diff[0].hypot(diff[1]);
        let joint = diff[BASE_DOF - 1..]
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        // In f64 first: a motion far longer than the cap must not overflow the count.
        let needed = (joint / p.max_joint_step)
            .ceil()
            .max((base / p.max_base_step).ceil())
            .max((p.min_edge_steps + 1) as f64);
        if needed - 1.0 > p.max_edge_states as f64 {
            return Ok(Some(format!(
                "the motion needs {:.0} interpolated states ({base:.3} m of base travel, \
                 {joint:.3} rad of joint change), over graph.max_edge_states = {}",
                needed - 1.0,
                p.max_edge_states
            )));
        }
        let segments = needed as usize;
        // Interior states in bisection order (midpoint first, then quarters ...): a colliding
        // motion is usually found after a few states instead of after half of them.
        let mut q = qa.to_vec();
        let mut intervals = std::collections::VecDeque::from([(0usize, segments)]);
        let mut visited = 0usize;
        while let Some((lo, hi)) = intervals.pop_front() {
            if hi - lo < 2 {
                continue;
            }
            if limit.is_some_and(|l| visited >= l) {
                return Ok(None);
            }
            stop.check()?;
            visited += 1;
            let mid = (lo + hi) / 2;
            intervals.push_back((lo, mid));
            intervals.push_back((mid, hi));
            let t = mid as f64 / segments as f64;
            for (k, v) in q.iter_mut().enumerate() {
                *v = qa[k] + t * diff[k];
            }
            self.state.update(model, &q);
            if in_collision(model, &mut self.state, self.ws.world()) {
                let what =
                    robots::collision::first_collision(model, &mut self.state, self.ws.world())
                        .map_or_else(|| "collision".to_string(), |c| c.to_string());
                return Ok(Some(format!("{what} at {:.0} % of the motion", 100.0 * t)));
            }
        }
        Ok(None)
    }

    // -----------------------------------------------------------------------------------------

    fn clear(&mut self) {
        self.graph.clear();
        self.index.clear();
        self.tree = KdTree::new();
        self.next_id = 0;
        self.removed.clear();
        self.recency = Recency::default();
        self.built = false;
    }

    fn add_node(
        &mut self,
        x: Point3<f64>,
        q: Vec<f64>,
        cost: f64,
        origin: NodeOrigin,
    ) -> NodeIndex {
        let id = self.next_id;
        self.next_id += 1;
        let position = [x.x, x.y, x.z];
        let i = self.graph.add_node(Node {
            id,
            position,
            q,
            ik_cost: cost,
            origin,
        });
        self.index.insert(id, i);
        self.tree.add(&position, u64::from(id));
        // What queries add (endpoints, enhancement, bridges) is a cache that may leave again
        // under a node cap (GraphLimits); the build's nodes stay.
        if self.built {
            self.recency.touch(id);
        }
        i
    }

    /// Removes a node; `counted` says whether it was a real node (counted as removed) or a
    /// candidate that was only tried.
    fn remove_node(&mut self, i: NodeIndex, counted: bool) {
        if let Some(n) = self.graph.remove_node(i) {
            self.index.remove(&n.id);
            self.recency.forget(n.id);
            self.tree.remove(&n.position, u64::from(n.id));
            if counted {
                self.counters.nodes_removed += 1;
            }
        }
    }

    fn add_edge(&mut self, a: NodeIndex, b: NodeIndex, checked: bool) -> EdgeIndex {
        let cost = self.edge_cost(&self.graph[a], &self.graph[b]);
        self.graph.add_edge(a, b, Edge { cost, checked })
    }

    fn remove_edge(&mut self, e: EdgeIndex, reason: String) {
        if let Some((a, b)) = self.graph.edge_endpoints(e) {
            let (from_id, to_id) = (self.graph[a].id, self.graph[b].id);
            self.graph.remove_edge(e);
            self.counters.edges_removed += 1;
            self.removed.push(RemovedEdge {
                from_id,
                to_id,
                reason,
            });
            self.trim_removed_log();
        }
    }

    fn check_edge(
        &mut self,
        a: NodeIndex,
        b: NodeIndex,
        stop: &Stop,
    ) -> Result<Option<String>, Stopped> {
        self.check_edge_up_to(a, b, None, stop)
    }

    fn check_edge_up_to(
        &mut self,
        a: NodeIndex,
        b: NodeIndex,
        limit: Option<usize>,
        stop: &Stop,
    ) -> Result<Option<String>, Stopped> {
        let (qa, qb) = (self.graph[a].q.clone(), self.graph[b].q.clone());
        let out = self.check_motion_up_to(&qa, &qb, limit, stop)?;
        if limit.is_none() || out.is_some() {
            self.counters.edges_checked += 1;
        }
        Ok(out)
    }

    /// Removes the colliding path edge `a - b` (after trying a detour around it).
    fn reject_edge(
        &mut self,
        a: NodeIndex,
        b: NodeIndex,
        reason: String,
        rng: &mut SmallRng,
        repairs: &mut Repairs,
        stop: &Stop,
    ) -> Result<(), Stopped> {
        if let Some(e) = self.graph.find_edge(a, b) {
            repairs.edges_removed += 1;
            self.remove_edge(e, reason);
            self.bridge_edge(a, b, rng, repairs, stop)?;
        }
        Ok(())
    }

    /// Nearest nodes to `x` (excluding `except`), up to `n`, sorted by Eq. 3 cost from `node`.
    fn candidates(&self, node: &Node, n: usize, except: &[NodeIndex]) -> Vec<(NodeIndex, f64)> {
        let near = self
            .tree
            .nearest_n::<SquaredEuclidean>(&node.position, n + except.len() + 1);
        let mut out: Vec<(NodeIndex, f64)> = near
            .into_iter()
            .filter_map(|m| self.index.get(&(m.item as u32)).copied())
            .filter(|j| !except.contains(j) && self.graph[*j].id != node.id)
            .take(n)
            .map(|j| (j, self.edge_cost(node, &self.graph[j])))
            .collect();
        out.sort_by(|a, b| a.1.total_cmp(&b.1));
        out
    }

    /// Connects node `i` to the graph: checks its nearest neighbours in order of cost, growing k
    /// from `k` by `k_step` to `k_max`, until one edge is free; that edge is added checked and the
    /// other near neighbours that were not found colliding are added unchecked (lazy). Returns
    /// whether it connected.
    fn connect(
        &mut self,
        i: NodeIndex,
        except: &[NodeIndex],
        repairs: &mut Repairs,
        stop: &Stop,
    ) -> Result<bool, Stopped> {
        let p = self.ws.params().clone();
        let node = self.graph[i].clone();
        let mut tried: HashSet<NodeIndex> = HashSet::new();
        let mut k = p.k;
        loop {
            let cands = self.candidates(&node, k, except);
            for &(j, _) in &cands {
                if !tried.insert(j) {
                    continue;
                }
                if self.graph.find_edge(i, j).is_some() {
                    continue;
                }
                repairs.edges_checked += 1;
                if self.check_edge(i, j, stop)?.is_none() {
                    self.add_edge(i, j, true);
                    for &(m, _) in cands.iter().take(p.k) {
                        if !tried.contains(&m) && self.graph.find_edge(i, m).is_none() {
                            self.add_edge(i, m, false);
                        }
                    }
                    return Ok(true);
                }
            }
            if k >= p.k_max || cands.len() < k {
                return Ok(false);
            }
            k = (k + p.k_step.max(1)).min(p.k_max);
        }
    }

    /// Adds the query endpoint at `x` (reusing a node within [`SAME_NODE_DISTANCE`]) and makes
    /// sure it connects to the graph, enhancing around it when it cannot.
    /// Whether `q` can anchor the end of a path at `x` (see [`Self::query_anchored`]).
    fn check_anchor(&mut self, field: &str, x: &Point3<f64>, q: &[f64]) -> Result<(), QueryError> {
        let model = self.ws.model();
        let bad = |reason: String| QueryError::BadConfiguration {
            field: field.to_string(),
            reason,
        };
        model.check_configuration(q).map_err(bad)?;
        if let Some((joint, value, limit)) = model.limit_violations(q).into_iter().next() {
            return Err(bad(format!(
                "joint {joint} = {value:.4} is outside its limits [{:.4}, {:.4}]",
                limit.lower, limit.upper
            )));
        }
        self.state.update(model, q);
        let ee = self.state.ee_position(model);
        let off = (ee - x).norm();
        if off > ANCHOR_TOLERANCE {
            return Err(bad(format!(
                "it puts the end effector at ({:.3}, {:.3}, {:.3}), {off:.3} m from the point \
                 (at most {ANCHOR_TOLERANCE} m)",
                ee.x, ee.y, ee.z
            )));
        }
        if let Some(c) = robots::collision::first_collision(model, &mut self.state, self.ws.world())
        {
            return Err(bad(format!("it is in collision: {c}")));
        }
        Ok(())
    }

    fn attach(
        &mut self,
        x: &Point3<f64>,
        anchor: Option<&[f64]>,
        field: &str,
        rng: &mut SmallRng,
        repairs: &mut Repairs,
        stop: &Stop,
    ) -> Result<NodeIndex, QueryError> {
        let nearest = self.tree.nearest_one::<SquaredEuclidean>(&[x.x, x.y, x.z]);
        let near = self.index.get(&(nearest.item as u32)).copied();
        if let Some(q) = anchor {
            let i = self.add_node(*x, q.to_vec(), 0.0, NodeOrigin::Endpoint);
            if self.join_endpoint(i, rng, repairs, stop)? {
                return Ok(i);
            }
            self.remove_node(i, false);
            return Err(QueryError::NoPath {
                reason: format!(
                    "every motion from the given {field} configuration to its {} nearest nodes \
                     collides and no enhancement sample around it connects",
                    self.ws.params().k_max
                ),
            });
        }
        if let Some(j) = near
            && nearest.distance.sqrt() <= SAME_NODE_DISTANCE
            && self.graph.neighbors(j).next().is_some()
        {
            self.recency.refresh(self.graph[j].id);
            return Ok(j);
        }
        let options = IkOptions {
            seed_configuration: near.map(|j| self.graph[j].q.clone()),
            attempts: self.ws.params().endpoint_ik_attempts,
            ..IkOptions::default()
        };
        let seed = rng.random::<u64>();
        let solution = IkSolver::new(self.ws.model(), self.ws.world())
            .solve(x, &options, seed)
            .map_err(|e| {
                // Say how far the point is from what the graph knows the robot can reach.
                let nearest = near.map(|j| self.graph[j].position).map_or_else(String::new, |p| {
                    let d = (Point3::from(p) - x).norm();
                    format!(
                        "; the nearest reachable node is {d:.2} m away, at ({:.3}, {:.3}, {:.3})",
                        p[0], p[1], p[2]
                    )
                });
                QueryError::Unreachable {
                    field: field.to_string(),
                    reason: format!("{e}{nearest}"),
                }
            })?;
        stop.check()?;
        let i = self.add_node(*x, solution.q, solution.cost, NodeOrigin::Endpoint);
        if self.join_endpoint(i, rng, repairs, stop)? {
            return Ok(i);
        }
        self.remove_node(i, false);
        Err(QueryError::NoPath {
            reason: format!(
                "the {field} ({:.3}, {:.3}, {:.3}) is reachable, but every motion from it to its \
                 {} nearest nodes collides and no enhancement sample around it connects",
                x.x,
                x.y,
                x.z,
                self.ws.params().k_max
            ),
        })
    }

    /// Connects the new endpoint node `i`, enhancing around it when it cannot; a stop removes
    /// it again (it was added for this query only).
    fn join_endpoint(
        &mut self,
        i: NodeIndex,
        rng: &mut SmallRng,
        repairs: &mut Repairs,
        stop: &Stop,
    ) -> Result<bool, Stopped> {
        let joined = match self.connect(i, &[], repairs, stop) {
            Ok(true) => Ok(true),
            Ok(false) => self.enhance(i, Enhance::Bridge, rng, repairs, stop),
            Err(e) => Err(e),
        };
        if joined.is_err() {
            self.remove_node(i, false);
        }
        joined
    }

    /// One Gaussian sample around `centre` (three draws from `normal`) and, when it lies in the
    /// workspace box and outside every body, its IK solution (one more draw for the IK seed):
    /// the sampling step the paper's node enhancement and the edge bridge share.
    fn gaussian_ik(
        &self,
        centre: &Point3<f64>,
        normal: &Normal<f64>,
        options: &IkOptions,
        rng: &mut SmallRng,
    ) -> Option<(Point3<f64>, IkSolution)> {
        let y = centre
            + nalgebra::Vector3::new(normal.sample(rng), normal.sample(rng), normal.sample(rng));
        if !self.ws.params().contains(&y) || self.ws.world().body_containing(&y, 0.0).is_some() {
            return None;
        }
        let seed = rng.random::<u64>();
        let sol = IkSolver::new(self.ws.model(), self.ws.world())
            .solve(&y, options, seed)
            .ok()?;
        Some((y, sol))
    }

    /// Whether the motion `qa -> qb` is collision-free, counted as one edge check of this
    /// repair and of the graph's life.
    fn counted_free(
        &mut self,
        qa: &[f64],
        qb: &[f64],
        repairs: &mut Repairs,
        stop: &Stop,
    ) -> Result<bool, Stopped> {
        repairs.edges_checked += 1;
        self.counters.edges_checked += 1;
        Ok(self.check_motion_up_to(qa, qb, None, stop)?.is_none())
    }

    /// After removing the colliding edge `a - b`, looks for a detour: Gaussian samples around the
    /// midpoint of the two end-effector positions, each solved by IK seeded with the midpoint of
    /// the two configurations, kept when the motions to both `a` and `b` are free;
    /// `bridge_samples` samples at `query_sigma`. This is the paper's node enhancement applied to
    /// an edge: it adds nodes where queries need them instead of only removing edges.
    fn bridge_edge(
        &mut self,
        a: NodeIndex,
        b: NodeIndex,
        rng: &mut SmallRng,
        repairs: &mut Repairs,
        stop: &Stop,
    ) -> Result<(), Stopped> {
        let p = self.ws.params().clone();
        let (na, nb) = (self.graph[a].clone(), self.graph[b].clone());
        let mut diff = vec![0.0; na.q.len()];
        self.ws.model().difference(&na.q, &nb.q, &mut diff);
        let mid_q: Vec<f64> = na.q.iter().zip(&diff).map(|(q, d)| q + 0.5 * d).collect();
        let centre = nalgebra::center(&na.point(), &nb.point());
        let Ok(normal) = Normal::new(0.0, p.query_sigma) else {
            return Ok(());
        };
        let options = IkOptions {
            seed_configuration: Some(mid_q),
            attempts: p.ik_attempts,
            ..IkOptions::default()
        };
        for _ in 0..p.bridge_samples {
            let Some((y, sol)) = self.gaussian_ik(&centre, &normal, &options, rng) else {
                continue;
            };
            if !self.counted_free(&na.q, &sol.q, repairs, stop)?
                || !self.counted_free(&sol.q, &nb.q, repairs, stop)?
            {
                continue;
            }
            let j = self.add_node(y, sol.q, sol.cost, NodeOrigin::Enhanced);
            self.add_edge(a, j, true);
            self.add_edge(j, b, true);
            self.counters.nodes_enhanced += 1;
            repairs.nodes_enhanced += 1;
            return Ok(());
        }
        Ok(())
    }

    /// Removals split the graph and `s` lies in one piece: joins that piece to the rest with a
    /// collision-free edge between the closest cross pairs (by end-effector distance, the
    /// `REJOIN_PAIRS` closest), or failing that a detour around one of them. Returns whether it
    /// joined them. This keeps the paper's promise of one connected graph when removals cut a
    /// whole cluster off, not just a single node.
    fn rejoin(
        &mut self,
        s: NodeIndex,
        rng: &mut SmallRng,
        repairs: &mut Repairs,
        stop: &Stop,
    ) -> Result<bool, Stopped> {
        let mut piece: HashSet<NodeIndex> = HashSet::new();
        let mut stack = vec![s];
        while let Some(n) = stack.pop() {
            if piece.insert(n) {
                stack.extend(self.graph.neighbors(n));
            }
        }
        let rest = self.graph.node_count() - piece.len();
        if rest == 0 {
            return Ok(false);
        }
        let inside_is_small = piece.len() <= rest;
        let mut pairs: Vec<(f64, NodeIndex, NodeIndex)> = Vec::new();
        for a in self.graph.node_indices() {
            if piece.contains(&a) != inside_is_small {
                continue;
            }
            let pa = self.graph[a].point();
            for b in self.graph.node_indices() {
                if piece.contains(&b) == piece.contains(&a) {
                    continue;
                }
                pairs.push(((self.graph[b].point() - pa).norm_squared(), a, b));
            }
        }
        pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
        pairs.truncate(REJOIN_PAIRS);
        for &(_, a, b) in &pairs {
            repairs.edges_checked += 1;
            if self.check_edge(a, b, stop)?.is_none() {
                self.add_edge(a, b, true);
                return Ok(true);
            }
        }
        let before = self.graph.edge_count();
        for &(_, a, b) in pairs.iter().take(3) {
            self.bridge_edge(a, b, rng, repairs, stop)?;
            if self.graph.edge_count() > before {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// A node that lost every edge: reconnect it, else bridge to it with an enhanced sample,
    /// else (when it need not be kept) replace it by the lowest-cost sample around it that
    /// connects, else remove it. Keeps the graph one piece.
    fn repair_node(
        &mut self,
        i: NodeIndex,
        keep: bool,
        rng: &mut SmallRng,
        repairs: &mut Repairs,
        stop: &Stop,
    ) -> Result<(), Stopped> {
        let repaired = self.try_repair_node(i, keep, rng, repairs, stop);
        // Stopped half-way: a node that need not be kept and is still cut off goes, as it would
        // have when no repair worked (the graph stays one piece).
        if repaired.is_err()
            && !keep
            && self.graph.contains_node(i)
            && self.graph.neighbors(i).next().is_none()
        {
            self.remove_node(i, true);
        }
        repaired
    }

    fn try_repair_node(
        &mut self,
        i: NodeIndex,
        keep: bool,
        rng: &mut SmallRng,
        repairs: &mut Repairs,
        stop: &Stop,
    ) -> Result<(), Stopped> {
        if self.connect(i, &[], repairs, stop)?
            || self.enhance(i, Enhance::Bridge, rng, repairs, stop)?
        {
            return Ok(());
        }
        if keep {
            return Ok(());
        }
        if self.enhance(i, Enhance::Replace, rng, repairs, stop)? {
            self.counters.nodes_replaced += 1;
        }
        self.remove_node(i, true);
        Ok(())
    }

    /// Gaussian enhancement around node `i`: rounds of samples whose standard deviation shrinks
    /// each round; the first sample that does what `mode` asks is added as an `Enhanced` node.
    /// In `Replace` mode every sample of the successful round is tried and the lowest IK cost
    /// wins.
    fn enhance(
        &mut self,
        i: NodeIndex,
        mode: Enhance,
        rng: &mut SmallRng,
        repairs: &mut Repairs,
        stop: &Stop,
    ) -> Result<bool, Stopped> {
        let p = self.ws.params().clone();
        let node = self.graph[i].clone();
        let mut sigma = if self.built {
            p.query_sigma
        } else {
            p.build_sigma
        };
        let options = IkOptions {
            seed_configuration: Some(node.q.clone()),
            attempts: p.ik_attempts,
            ..IkOptions::default()
        };
        for _round in 0..p.enhance_rounds {
            let Ok(normal) = Normal::new(0.0, sigma) else {
                return Ok(false);
            };
            let mut best: Option<(Point3<f64>, Vec<f64>, f64)> = None;
            for _ in 0..p.enhance_samples {
                let Some((y, sol)) = self.gaussian_ik(&node.point(), &normal, &options, rng) else {
                    continue;
                };
                match mode {
                    Enhance::Bridge => {
                        if !self.counted_free(&node.q, &sol.q, repairs, stop)? {
                            continue;
                        }
                        let j = self.add_node(y, sol.q, sol.cost, NodeOrigin::Enhanced);
                        if self.connect_trial(j, i, repairs, stop)? {
                            self.add_edge(i, j, true);
                            self.counters.nodes_enhanced += 1;
                            repairs.nodes_enhanced += 1;
                            return Ok(true);
                        }
                        self.remove_node(j, false);
                    }
                    Enhance::Replace => {
                        if best.as_ref().is_none_or(|b| sol.cost < b.2) {
                            // Only keep candidates that connect; test on a temporary node.
                            let j = self.add_node(y, sol.q.clone(), sol.cost, NodeOrigin::Enhanced);
                            let ok = self.connect_trial(j, i, repairs, stop)?;
                            self.remove_node(j, false);
                            if ok {
                                best = Some((y, sol.q, sol.cost));
                            }
                        }
                    }
                }
            }
            if let Some((y, q, c)) = best {
                let j = self.add_node(y, q, c, NodeOrigin::Enhanced);
                if self.connect_trial(j, i, repairs, stop)? {
                    self.counters.nodes_enhanced += 1;
                    repairs.nodes_enhanced += 1;
                    return Ok(true);
                }
                self.remove_node(j, false);
            }
            sigma *= p.sigma_shrink;
        }
        Ok(false)
    }

    /// Connects the enhancement sample `j` (excluding the node `i` it was drawn around); a
    /// stop removes the sample before it is passed on, so no half-tried node stays.
    fn connect_trial(
        &mut self,
        j: NodeIndex,
        i: NodeIndex,
        repairs: &mut Repairs,
        stop: &Stop,
    ) -> Result<bool, Stopped> {
        let joined = self.connect(j, &[i], repairs, stop);
        if joined.is_err() {
            self.remove_node(j, false);
        }
        joined
    }

    /// Joins separate pieces: repeatedly links the smallest piece to the closest node outside it
    /// (unchecked, like every build edge). Returns the number of bridges.
    fn join_components(&mut self) -> usize {
        let mut bridges = 0;
        loop {
            let mut uf = UnionFind::<usize>::new(self.graph.node_bound());
            for e in self.graph.edge_references() {
                uf.union(e.source().index(), e.target().index());
            }
            let mut pieces: HashMap<usize, Vec<NodeIndex>> = HashMap::new();
            for i in self.graph.node_indices() {
                pieces.entry(uf.find(i.index())).or_default().push(i);
            }
            if pieces.len() <= 1 {
                return bridges;
            }
            let Some(small) = pieces.values().min_by_key(|v| (v.len(), v[0])).cloned() else {
                return bridges;
            };
            let inside: HashSet<NodeIndex> = small.iter().copied().collect();
            let mut best: Option<(f64, NodeIndex, NodeIndex)> = None;
            for &a in &small {
                let pa = self.graph[a].point();
                for b in self.graph.node_indices() {
                    if inside.contains(&b) {
                        continue;
                    }
                    let d = (self.graph[b].point() - pa).norm_squared();
                    if best.is_none_or(|(bd, _, _)| d < bd) {
                        best = Some((d, a, b));
                    }
                }
            }
            let Some((_, a, b)) = best else {
                return bridges;
            };
            self.add_edge(a, b, false);
            bridges += 1;
        }
    }

    fn answer(&self, path: &[NodeIndex], repairs: Repairs) -> PathAnswer {
        let mut cost = 0.0;
        for w in path.windows(2) {
            if let Some(e) = self.graph.find_edge(w[0], w[1]) {
                cost += self.graph[e].cost;
            }
        }
        PathAnswer {
            path: path.iter().map(|&i| self.graph[i].q.clone()).collect(),
            positions: path.iter().map(|&i| self.graph[i].position).collect(),
            node_ids: path.iter().map(|&i| self.graph[i].id).collect(),
            cost,
            repairs,
        }
    }
}

/// Checks that a point is finite and inside the sampling box of `params`.
///
/// # Errors
/// [`QueryError::NotFinite`] or [`QueryError::OutOfBounds`] naming `field`.
pub fn check_point(params: &GraphParams, field: &str, p: &Point3<f64>) -> Result<(), QueryError> {
    let point = [p.x, p.y, p.z];
    if !point.iter().all(|v| v.is_finite()) {
        return Err(QueryError::NotFinite {
            field: field.to_string(),
            point,
        });
    }
    if !params.contains(p) {
        return Err(QueryError::OutOfBounds {
            field: field.to_string(),
            point,
            min: params.bounds_min,
            max: params.bounds_max,
        });
    }
    Ok(())
}

/// Per-question seed, so an answer does not depend on which questions came before it in the
/// random stream (it still depends on the repairs they made).
fn query_seed(seed: u64, a: &Point3<f64>, b: &Point3<f64>) -> u64 {
    let mut h = blake3::Hasher::new();
    h.update(&seed.to_le_bytes());
    for v in a.iter().chain(b.iter()) {
        h.update(&((v * 1000.0).round() as i64).to_le_bytes());
    }
    let bytes = h.finalize();
    let mut out = [0u8; 8];
    out.copy_from_slice(&bytes.as_bytes()[..8]);
    u64::from_le_bytes(out)
}

/// Cheapest path from `s` to `t` over edge costs (petgraph's A* with a zero heuristic, i.e.
/// Dijkstra stopping at `t`). Returns the node sequence and its cost, or `None` when `t` cannot
/// be reached.
pub fn shortest_path<N>(
    graph: &StableUnGraph<N, Edge>,
    s: NodeIndex,
    t: NodeIndex,
) -> Option<(Vec<NodeIndex>, f64)> {
    if s == t {
        return Some((vec![s], 0.0));
    }
    // A* with a zero heuristic is Dijkstra that also returns the path; unlike walking back
    // over Dijkstra's scores it copes with zero-cost edges (an anchored endpoint at the very
    // configuration of an existing node).
    petgraph::algo::astar(graph, s, |n| n == t, |e| e.weight().cost, |_| 0.0)
        .map(|(total, path)| (path, total))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute_force(n: usize, edges: &[(usize, usize, f64)], s: usize, t: usize) -> Option<f64> {
        let mut d = vec![vec![f64::INFINITY; n]; n];
        for (i, row) in d.iter_mut().enumerate() {
            row[i] = 0.0;
        }
        for &(a, b, c) in edges {
            if c < d[a][b] {
                d[a][b] = c;
                d[b][a] = c;
            }
        }
        for k in 0..n {
            for i in 0..n {
                for j in 0..n {
                    if d[i][k] + d[k][j] < d[i][j] {
                        d[i][j] = d[i][k] + d[k][j];
                    }
                }
            }
        }
        d[s][t].is_finite().then_some(d[s][t])
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        #[test]
        fn dijkstra_matches_brute_force(
            n in 2usize..12,
            // Zero costs included: an anchored endpoint at an existing node's configuration.
            raw in proptest::collection::vec(
                (0usize..12, 0usize..12, prop_oneof![Just(0.0), 0.01f64..10.0]),
                0..40,
            ),
            removals in proptest::collection::vec(0usize..12, 0..3),
            s in 0usize..12,
            t in 0usize..12,
        ) {
            let (s, t) = (s % n, t % n);
            let mut g: StableUnGraph<(), Edge> = StableUnGraph::default();
            let idx: Vec<NodeIndex> = (0..n).map(|_| g.add_node(())).collect();
            let mut edges = Vec::new();
            for (a, b, c) in raw {
                let (a, b) = (a % n, b % n);
                if a == b { continue; }
                g.add_edge(idx[a], idx[b], Edge { cost: c, checked: false });
                edges.push((a, b, c));
            }
            // Remove some nodes (other than s and t), as repairs do; ids of the rest stay valid.
            let mut gone = HashSet::new();
            for r in removals {
                let r = r % n;
                if r != s && r != t && gone.insert(r) {
                    g.remove_node(idx[r]);
                }
            }
            edges.retain(|(a, b, _)| !gone.contains(a) && !gone.contains(b));
            let expect = brute_force(n, &edges, s, t);
            let got = shortest_path(&g, idx[s], idx[t]);
            match (expect, got) {
                (None, None) => {}
                (Some(e), Some((path, c))) => {
                    prop_assert!((e - c).abs() < 1e-9, "cost {c} vs brute force {e}");
                    prop_assert_eq!(path[0], idx[s]);
                    prop_assert_eq!(*path.last().unwrap(), idx[t]);
                    // The path's own edges add up to the cost.
                    let mut sum = 0.0;
                    for w in path.windows(2) {
                        let best = g.edges_connecting(w[0], w[1]).map(|e| e.weight().cost)
                            .fold(f64::INFINITY, f64::min);
                        prop_assert!(best.is_finite(), "path uses a missing edge");
                        sum += best;
                    }
                    prop_assert!((sum - c).abs() < 1e-9);
                }
                (e, g) => prop_assert!(false, "brute force {e:?} vs dijkstra {g:?}"),
            }
        }
    }
}
