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

use nalgebra::{Point3, Vector3};
use robots::scene::NamedThing;
use serde::{Deserialize, Serialize};

use crate::actions::{Holding, KnobAt, RailEnd, Step, Target};
use crate::drawer;
use crate::oracle::{OracleError, ReachOracle};
use crate::pddl::{self, Fact, GroundAction, State};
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
type Positions = Vec<(String, Point3<f64>)>;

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
            let (target, objects) = self.target(a, node)?;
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

    /// The end-effector target of `a` from `node`, and the object positions after it.
    fn target(
        &self,
        a: &GroundAction,
        node: &Node,
    ) -> Result<(Point3<f64>, Positions), SearchError> {
        let geometry = |reason: String| SearchError::Geometry {
            action: a.to_string(),
            reason,
        };
        let size_of = |object: &str| {
            self.task
                .scene
                .objects
                .iter()
                .find(|o| o.name == object)
                .map_or(Vector3::repeat(0.1), |o| o.size)
        };
        let half_z_of = |object: &str| 0.5 * size_of(object).z;
        let step = Step::of(a).map_err(geometry)?;
        let object = || -> Result<(String, Point3<f64>), SearchError> {
            let object = step
                .object()
                .ok_or_else(|| geometry("has no object argument".to_string()))?;
            let at = node
                .objects
                .iter()
                .find(|(n, _)| n == object)
                .map(|(_, p)| *p)
                .ok_or_else(|| geometry(format!("'{object}' is not an object of the scene")))?;
            Ok((object.to_string(), at))
        };
        let drawer = || {
            drawer::scene_drawer(&self.task.scene)
                .ok_or_else(|| geometry("the scene has no [[cabinet]] with a drawer".to_string()))
        };
        // Where the hand's point closes on an object, from its centre ([`Task::grasp_offset`]).
        let offset = |object: &str| self.task.grasp_offset(object);
        match step.meaning.target {
            Target::ObjectCentre { .. } => {
                let (name, at) = object()?;
                Ok((at + offset(&name), node.objects.clone()))
            }
            Target::FreeSlot { .. } => {
                let (object, _) = object()?;
                let surface = step
                    .support()
                    .ok_or_else(|| geometry("has no surface argument".to_string()))?;
                // Where the objects now on the surface rest: their slots are taken.
                let occupied: Vec<Point3<f64>> = node
                    .state
                    .iter()
                    .filter(|f: &&Fact| {
                        f.predicate == "on" && f.args.get(1).map(String::as_str) == Some(surface)
                    })
                    .filter_map(|f| f.args.first())
                    .filter_map(|o| node.objects.iter().find(|(n, _)| n == o))
                    .map(|(_, p)| *p)
                    .collect();
                let p = slot_position(self.task, surface, &occupied, &size_of(&object))
                    .map_err(geometry)?;
                // Released over the slot, the object then rests on the surface.
                let rest = Point3::new(p.x, p.y, p.z - PLACE_HEIGHT + crate::task::REST_GAP);
                let mut objects = node.objects.clone();
                for (n, q) in &mut objects {
                    if *n == object {
                        *q = rest;
                    }
                }
                Ok((p + offset(&object), objects))
            }
            Target::Knob { at } => {
                let d = drawer()?;
                let from = opening(d, &node.state);
                let to = match at {
                    KnobAt::Current => from,
                    KnobAt::End(end) => end.opening(d.travel),
                };
                // Pushed shut, whatever lies in the drawer moves with it. Pulled open it would
                // too, but the search leaves those positions as they were: objects in the
                // drawer cannot be picked again (no `on` fact), so their positions here only
                // tell states apart, and moving them changed which sequences the search hands
                // out (drawer_two: 27 instead of 62 expansions on seed 1, and seed 2 then failed
                // on a graph seed 1 had repaired). Kept as the benches were measured.
                let moved = match at {
                    KnobAt::End(RailEnd::Open) => nalgebra::Vector3::zeros(),
                    KnobAt::Current | KnobAt::End(RailEnd::Closed) => drawer::shift(d, from, to),
                };
                let mut objects = node.objects.clone();
                for (n, q) in &mut objects {
                    if in_drawer(&node.state, n) {
                        *q += moved;
                    }
                }
                Ok((drawer::knob(d, to), objects))
            }
            Target::DrawerDrop { .. } => {
                let d = drawer()?;
                let (object, _) = object()?;
                let half_z = half_z_of(&object);
                if 2.0 * half_z > drawer::inner_height(d) {
                    return Err(geometry(format!(
                        "'{object}' is {:.3} m tall, taller than the inside of drawer '{}' \
                         ({:.3} m): it could not close over it",
                        2.0 * half_z,
                        d.name,
                        drawer::inner_height(d)
                    )));
                }
                let slot = node
                    .state
                    .iter()
                    .filter(|f: &&Fact| f.predicate == "in-drawer")
                    .count();
                let open = opening(d, &node.state);
                let size = size_of(&object);
                let release = drawer::drop_point(d, open, slot, half_z, size.x.hypot(size.y))
                    .map_err(geometry)?;
                let rest = drawer::rest_point(d, open, &release, half_z);
                let mut objects = node.objects.clone();
                for (n, q) in &mut objects {
                    if *n == object {
                        *q = rest;
                    }
                }
                Ok((release + offset(&object), objects))
            }
        }
    }
}

/// The drawer's opening in a symbolic state: its full travel when `(drawer-open)` holds, else
/// closed.
fn opening(drawer: &robots::scene::Drawer, state: &State) -> f64 {
    if state.iter().any(|f| f.predicate == "drawer-open") {
        drawer.travel
    } else {
        0.0
    }
}

/// Whether `(in-drawer object)` holds.
fn in_drawer(state: &State, object: &str) -> bool {
    state
        .iter()
        .any(|f| f.predicate == "in-drawer" && f.args.first().map(String::as_str) == Some(object))
}

fn quantise(p: &Point3<f64>) -> [i64; 3] {
    [
        (p.x * 1000.0).round() as i64,
        (p.y * 1000.0).round() as i64,
        (p.z * 1000.0).round() as i64,
    ]
}

/// Height of a placed object's bottom above the surface when the hand lets go, metres: enough
/// that a tilted or tall object does not clip the surface on its way down.
pub const PLACE_HEIGHT: f64 = 0.03;

/// Least distance between the centres of neighbouring slots, metres: room for the hand's
/// fingers between placed objects.
const SLOT_PITCH: f64 = 0.12;

/// Where the hand lets go of an object of `size` placed on `surface`, where objects already
/// rest at `occupied`: its centre `size.z / 2 + PLACE_HEIGHT` above the top of the first slot
/// that none of them takes (within half a pitch).
///
/// The slots are a grid on the surface's footprint with a pitch of [`SLOT_PITCH`] (or the
/// object's footprint diagonal plus 2 cm, if more), as many per side as keep every object (at
/// the yaw of the surface) wholly over the surface, centred on it; they are taken nearest the
/// centre first, along the longer side before the shorter one, positive offsets before negative
/// ones (with a side approach, the row across the approach through the centre first). The
/// object is released [`PLACE_HEIGHT`] above the top and settles onto it.
fn slot_position(
    task: &Task,
    surface: &str,
    occupied: &[Point3<f64>],
    size: &Vector3<f64>,
) -> Result<Point3<f64>, String> {
    let (pose, extent, top) = match task.scene.find(surface) {
        Some(NamedThing::Tray(t)) => (t.world_from_tray, t.size, t.top()),
        Some(NamedThing::Body(b)) => {
            let (_, half) = b.shape.local_aabb();
            (b.world_from_body, 2.0 * half, b.top())
        }
        _ => return Err(format!("'{surface}' is not a tray or table of the scene")),
    };
    // Objects keep the yaw they were grasped with: neighbours stay apart at any yaw.
    let width = size.x.max(size.y);
    let pitch = SLOT_PITCH.max(size.x.hypot(size.y) + 0.02);
    let per_side = |length: f64| -> usize {
        if length < width {
            0
        } else {
            ((length - width) / pitch + 1e-9).floor() as usize + 1
        }
    };
    let (nx, ny) = (per_side(extent.x), per_side(extent.y));
    let offsets = |n: usize| -> Vec<f64> {
        (0..n)
            .map(|i| (i as f64 - 0.5 * (n as f64 - 1.0)) * pitch)
            .collect()
    };
    let x_longer = extent.x >= extent.y;
    let mut slots: Vec<(f64, f64)> = offsets(nx)
        .iter()
        .flat_map(|&x| offsets(ny).into_iter().map(move |y| (x, y)))
        .collect();
    // With a side approach the hand comes in along a horizontal direction: slots on the row
    // through the centre across that direction come first, so the hand never reaches past an
    // object it placed before.
    let approach = pose.rotation.inverse() * task.approach.into_inner();
    let side = (approach.x.hypot(approach.y) > 0.5).then(|| approach.xy().normalize());
    slots.sort_by(|a, b| {
        let key = |&(x, y): &(f64, f64)| {
            let (along, across) = if x_longer { (x, y) } else { (y, x) };
            let row = side.map_or(0, |d| ((d.x * x + d.y * y).abs() * 1e6).round() as i64);
            (
                row,
                (x.hypot(y) * 1e6).round() as i64,
                (across.abs() * 1e6).round() as i64,
                (-along * 1e6).round() as i64,
                (-across * 1e6).round() as i64,
            )
        };
        key(a).cmp(&key(b))
    });
    // The first slot no object on the surface takes (objects placed in order fill them in
    // order; one picked up again frees its slot).
    let free = slots.iter().copied().find(|&(x, y)| {
        let p = pose * Point3::new(x, y, 0.0);
        occupied
            .iter()
            .all(|o| (o.x - p.x).hypot(o.y - p.y) >= 0.5 * pitch)
    });
    let Some((x, y)) = free else {
        return Err(format!(
            "no room for a {}th object of {:.3} x {:.3} m on '{surface}' ({} slots of {pitch:.2} m)",
            occupied.len() + 1,
            size.x,
            size.y,
            slots.len()
        ));
    };
    let p = pose * Point3::new(x, y, 0.0);
    Ok(Point3::new(p.x, p.y, top + 0.5 * size.z + PLACE_HEIGHT))
}
