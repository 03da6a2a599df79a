//! Level 1 of LGP (the paper's Algorithm 1): best-first search over action sequences.
//!
//! A search node is a symbolic state plus where the end effector is and where each object rests.
//! Its cost is the sum of the transition costs so far; a transition's cost is the cost of moving
//! the end effector from the previous action's target to this action's target:
//!
//! - [`Mode::Rlgp`]: the reachability graph's path cost (`heuristicCost`), asked in one batch for
//!   all successors of a node; a target the robot cannot reach prunes the successor (and its
//!   reason is kept to explain a failure); two reachable points the graph cannot join as it
//!   stands cost three times their distance plus 2, so such steps come last but are not lost;
//! - [`Mode::Baseline`]: the straight-line distance (the RHH-LGP-style heuristic).
//!
//! Nodes come out cheapest first; every node that satisfies the goal is a candidate for the
//! geometric levels, in order, so an infeasible candidate is followed by the next cheapest one.
//! [`Search::next_candidate_ranked`] treats candidates whose costs lie within [`TIE_RELATIVE`]
//! of the cheapest left as near-ties and returns them in the order of a ranking the caller
//! gives (the planner's: how far the base drives between the candidate's first stances).
//!
//! Geometric meaning of the actions ([`crate::actions`], [`Target`]): a pick targets the object's
//! centre; a place a free slot on its support (a grid over the surface, see `slot_position`;
//! the object's centre at its half height above the top). To keep the branching small, a place
//! of `o` on `s` is only considered when the goal (one of the alternatives) asks for `(on o s)`,
//! or when it says nothing of where `o` goes (`o` may be in the way) and names `s` for another
//! object. With a drawer ([`crate::drawer`]): the knob where the drawer is, or at an end of its
//! rail (objects in the drawer move with it), and a drop point over the open drawer's interior
//! (the object then rests on its bottom).

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashSet, VecDeque};
use std::time::Instant;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::actions::{Holding, Step};
use crate::oracle::{OracleError, ReachOracle};
use crate::pddl::{self, GroundAction, State};
use crate::targets::{self, Positions};
use crate::task::Task;

/// Which transition cost guides the search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Reachability costs from the graph (R-LGP).
    Rlgp,
    /// Straight-line end-effector distance (the baseline).
    Baseline,
}

impl Mode {
    /// Name as the CLI spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Rlgp => "rlgp",
            Mode::Baseline => "baseline",
        }
    }
}

/// An action sequence that reaches the goal, with the end-effector target of each action.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// The actions, in order.
    pub actions: Vec<GroundAction>,
    /// End-effector target of each action.
    pub targets: Vec<Point3<f64>>,
    /// Sum of transition costs.
    pub cost: f64,
}

/// Counters of a search.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SearchStats {
    /// Nodes expanded.
    pub expanded: usize,
    /// Reachability pairs asked.
    pub heuristic_queries: usize,
    /// Of which answered from the solution library.
    pub library_hits: usize,
    /// Successors pruned as unreachable.
    pub pruned: usize,
    /// Transitions costed by an estimate because the graph had no path between two reachable
    /// points.
    pub estimated: usize,
}

/// A transition between two reachable points that the graph cannot join costs this many times
/// the straight-line distance ...
const NO_PATH_FACTOR: f64 = 3.0;
/// ... plus this.
const NO_PATH_OFFSET: f64 = 2.0;

/// Candidates whose costs exceed the cheapest left by at most this fraction of it are
/// near-ties for [`Search::next_candidate_ranked`]. Within a few per cent the graph's costs do
/// not rank orders by what they drive: its library answers both directions of a pair with one
/// cost, so two orders that visit the same places differ only in their first and last legs
/// (tables_with_walls seed 17: 39.346 against 39.347, driven 16.7 and 13.5 m), and at table-top
/// scale the configuration term of Eq. 3 is noise (a 0.4 m leg costs 3 to 8.4). Measured with
/// the planner's ranking in ARCHITECTURE.md ("Near-ties"): 2 % against 0.1-20 %.
pub const TIE_RELATIVE: f64 = 0.02;

/// At most this many near-ties are ranked together.
const TIE_GROUP_MAX: usize = 16;

/// Why the search stopped without a candidate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SearchError {
    /// The oracle failed as a whole.
    #[error(transparent)]
    Oracle(#[from] OracleError),
    /// The time bound given by [`Search::set_deadline`] ran out.
    #[error("the time bound ran out during the symbolic search")]
    Deadline,
    /// An action's target could not be computed (the scene lacks what the action names).
    #[error("action {action}: {reason}")]
    Geometry {
        /// The action.
        action: String,
        /// Why.
        reason: String,
    },
}

/// Where each object rests (by name).

#[derive(Debug, Clone)]
struct Node {
    cost: f64,
    state: State,
    ee: Point3<f64>,
    objects: Vec<(String, Point3<f64>)>,
    actions: Vec<usize>,
    targets: Vec<Point3<f64>>,
}

#[derive(Debug)]
struct Queued(Node);

impl PartialEq for Queued {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Queued {}
impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Queued {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on cost; among equals, fewer actions first, then the action indices, so the
        // order is deterministic.
        other
            .0
            .cost
            .total_cmp(&self.0.cost)
            .then_with(|| other.0.actions.len().cmp(&self.0.actions.len()))
            .then_with(|| other.0.actions.cmp(&self.0.actions))
    }
}

/// The search, resumable: [`Search::next_candidate`] returns candidates cheapest first,
/// [`Search::next_candidate_ranked`] near-ties in the caller's order.
#[derive(Debug)]
pub struct Search<'a> {
    task: &'a Task,
    mode: Mode,
    oracle: Option<&'a dyn ReachOracle>,
    actions: Vec<GroundAction>,
    goal_on: HashSet<(String, String)>,
    open: BinaryHeap<Queued>,
    /// Expanded nodes: symbolic state, end-effector position and where every object rests (two
    /// orders that end in the same facts leave objects in different slots, and later costs
    /// differ).
    closed: HashSet<(State, [i64; 3], Vec<[i64; 3]>)>,
    max_expansions: usize,
    /// Reasons successors were pruned (the first few), to explain a failure.
    pub pruned_reasons: Vec<String>,
    /// Counters.
    pub stats: SearchStats,
    /// Near-ties found and ranked, not yet returned.
    ranked: VecDeque<Candidate>,
    /// Past it, the search stops with [`SearchError::Deadline`].
    deadline: Option<Instant>,
    /// Whether the expansion budget stopped the search.
    capped: bool,
}

impl<'a> Search<'a> {
    /// A search for `task` from the end-effector position `ee0`. `oracle` is required in
    /// [`Mode::Rlgp`].
    ///
    /// # Errors
    /// [`SearchError::Geometry`] when grounding fails.
    pub fn new(
        task: &'a Task,
        mode: Mode,
        oracle: Option<&'a dyn ReachOracle>,
        ee0: Point3<f64>,
        max_expansions: usize,
    ) -> Result<Search<'a>, SearchError> {
        let actions =
            pddl::ground(&task.domain, &task.problem).map_err(|e| SearchError::Geometry {
                action: "grounding".to_string(),
                reason: e.to_string(),
            })?;
        let goal_on = task
            .goals
            .iter()
            .flat_map(|g| &g.positive)
            .filter(|f| f.predicate == "on" && f.args.len() == 2)
            .map(|f| (f.args[0].clone(), f.args[1].clone()))
            .collect();
        let objects = task
            .scene
            .objects
            .iter()
            .map(|o| {
                (
                    o.name.clone(),
                    Point3::from(o.world_from_object.translation.vector),
                )
            })
            .collect();
        let mut open = BinaryHeap::new();
        open.push(Queued(Node {
            cost: 0.0,
            state: task.problem.init.clone(),
            ee: ee0,
            objects,
            actions: Vec::new(),
            targets: Vec::new(),
        }));
        Ok(Search {
            task,
            mode,
            oracle,
            actions,
            goal_on,
            open,
            closed: HashSet::new(),
            max_expansions,
            pruned_reasons: Vec::new(),
            stats: SearchStats::default(),
            ranked: VecDeque::new(),
            deadline: None,
            capped: false,
        })
    }

    /// Stops the search with [`SearchError::Deadline`] once `deadline` has passed (checked at
    /// every expansion).
    pub fn set_deadline(&mut self, deadline: Option<Instant>) {
        self.deadline = deadline;
    }

    /// Whether the search stopped because it reached its expansion budget (rather than because
    /// it had tried every action sequence).
    pub fn exhausted_budget(&self) -> bool {
        self.capped
    }

    /// The next cheapest goal-reaching sequence, or `None` when the search space (or the
    /// expansion budget) is exhausted. (Near-ties already ranked by
    /// [`Search::next_candidate_ranked`] come first.)
    ///
    /// # Errors
    /// [`SearchError`] when the oracle fails as a whole or a target cannot be computed.
    pub fn next_candidate(&mut self) -> Result<Option<Candidate>, SearchError> {
        if let Some(c) = self.ranked.pop_front() {
            return Ok(Some(c));
        }
        self.cheapest_within(f64::INFINITY)
    }

    /// The next goal-reaching sequence among the near-ties of the cheapest left: every
    /// candidate costing at most [`TIE_RELATIVE`] more than it (up to 16) is found, and they
    /// come out in the order of `rank` (least first; equal ranks cheapest first), one per call.
    /// `rank` is only called when there are two or more. `None` when the search space (or the
    /// expansion budget) is exhausted.
    ///
    /// # Errors
    /// [`SearchError`] when the oracle fails as a whole or a target cannot be computed.
    pub fn next_candidate_ranked(
        &mut self,
        rank: &mut dyn FnMut(&Candidate) -> f64,
    ) -> Result<Option<Candidate>, SearchError> {
        if let Some(c) = self.ranked.pop_front() {
            return Ok(Some(c));
        }
        let Some(first) = self.cheapest_within(f64::INFINITY)? else {
            return Ok(None);
        };
        let limit = first.cost + TIE_RELATIVE * first.cost.abs();
        let mut group = vec![first];
        while group.len() < TIE_GROUP_MAX {
            match self.cheapest_within(limit)? {
                Some(c) => group.push(c),
                None => break,
            }
        }
        if group.len() > 1 {
            let mut keyed: Vec<(f64, Candidate)> =
                group.into_iter().map(|c| (rank(&c), c)).collect();
            // Stable: equal ranks keep their cost order.
            keyed.sort_by(|a, b| a.0.total_cmp(&b.0));
            self.ranked.extend(keyed.into_iter().map(|(_, c)| c));
        } else {
            self.ranked.extend(group);
        }
        Ok(self.ranked.pop_front())
    }

    /// The cheapest goal-reaching sequence left if it costs at most `limit`; `None` once every
    /// queued node costs more (they stay queued) or the search space (or the expansion budget)
    /// is exhausted.
    fn cheapest_within(&mut self, limit: f64) -> Result<Option<Candidate>, SearchError> {
        while self.open.peek().is_some_and(|q| q.0.cost <= limit) {
            let Some(Queued(node)) = self.open.pop() else {
                break;
            };
            if self
                .task
                .goals
                .iter()
                .any(|g| pddl::satisfies(&node.state, g))
            {
                return Ok(Some(Candidate {
                    actions: node
                        .actions
                        .iter()
                        .map(|&i| self.actions[i].clone())
                        .collect(),
                    targets: node.targets.clone(),
                    cost: node.cost,
                }));
            }
            let key = (
                node.state.clone(),
                quantise(&node.ee),
                node.objects.iter().map(|(_, p)| quantise(p)).collect(),
            );
            if !self.closed.insert(key) {
                continue;
            }
            if self.stats.expanded >= self.max_expansions {
                self.capped = true;
                return Ok(None);
            }
            if self.deadline.is_some_and(|d| Instant::now() >= d) {
                return Err(SearchError::Deadline);
            }
            self.stats.expanded += 1;
            self.expand(&node)?;
        }
        Ok(None)
    }

    /// Whether `place(object, surface)` is worth expanding: the goal puts `object` on
    /// `surface`, or the goal says nothing of where `object` goes (it may be in the way) and
    /// names `surface` for some other object.
    fn may_place(&self, object: &str, surface: &str) -> bool {
        let mut object_named = false;
        let mut surface_named = false;
        for (o, s) in &self.goal_on {
            if o == object && s == surface {
                return true;
            }
            object_named |= o == object;
            surface_named |= s == surface;
        }
        !object_named && surface_named
    }

    fn expand(&mut self, node: &Node) -> Result<(), SearchError> {
        let mut succ: Vec<(usize, Point3<f64>, Positions)> = Vec::new();
        for (i, a) in self.actions.iter().enumerate() {
            if !pddl::applicable(a, &node.state) {
                continue;
            }
            // A place is only worth expanding where the goal may want it (`may_place`).
            if let Ok(step) = Step::of(a)
                && let (Some(Holding::Object(o)), Some(s)) = (step.releases(), step.support())
                && !self.may_place(o, s)
            {
                continue;
            }
            let (target, objects) = targets::after(self.task, a, &node.state, &node.objects)
                .map_err(|reason| SearchError::Geometry {
                    action: a.to_string(),
                    reason,
                })?;
            succ.push((i, target, objects));
        }
        if succ.is_empty() {
            return Ok(());
        }
        let costs: Vec<(f64, String)> = match (self.mode, self.oracle) {
            (Mode::Rlgp, Some(oracle)) => {
                let pairs: Vec<_> = succ.iter().map(|(_, t, _)| (node.ee, *t)).collect();
                self.stats.heuristic_queries += pairs.len();
                let answers = oracle.heuristic(&pairs)?;
                self.stats.library_hits += answers.iter().filter(|a| a.from_library).count();
                answers
                    .into_iter()
                    .zip(&pairs)
                    .map(|(a, (s, t))| {
                        if a.cost.is_finite() || !a.reachable {
                            return (a.cost, a.reason);
                        }
                        // Both ends reachable, but the graph as it stands has no path (its
                        // repairs cut the neighbourhood off): an estimate well above what a
                        // graph path would cost, so such steps come last but are not lost.
                        self.stats.estimated += 1;
                        (NO_PATH_FACTOR * (t - s).norm() + NO_PATH_OFFSET, a.reason)
                    })
                    .collect()
            }
            _ => succ
                .iter()
                .map(|(_, t, _)| ((t - node.ee).norm(), String::new()))
                .collect(),
        };
        for ((i, target, objects), (cost, reason)) in succ.into_iter().zip(costs) {
            if !cost.is_finite() {
                self.stats.pruned += 1;
                if self.pruned_reasons.len() < 8 {
                    self.pruned_reasons
                        .push(format!("{}: {reason}", self.actions[i]));
                }
                continue;
            }
            let a = &self.actions[i];
            let mut actions = node.actions.clone();
            actions.push(i);
            let mut targets = node.targets.clone();
            targets.push(target);
            self.open.push(Queued(Node {
                cost: node.cost + cost,
                state: pddl::apply(a, &node.state),
                ee: target,
                objects,
                actions,
                targets,
            }));
        }
        Ok(())
    }
}

fn quantise(p: &Point3<f64>) -> [i64; 3] {
    [
        (p.x * 1000.0).round() as i64,
        (p.y * 1000.0).round() as i64,
        (p.z * 1000.0).round() as i64,
    ]
}
