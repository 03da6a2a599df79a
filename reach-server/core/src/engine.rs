//! The engine: one workspace's graph, its solution library and statistics, shared by many
//! callers. The gRPC service is a thin layer over it; the planner uses it in-process when no
//! server is given.
//!
//! Concurrency: library lookups run concurrently and never wait for the graph. A question the
//! library cannot answer takes the graph's lock (queries repair the graph, so they are
//! serialised), looks in the library again (another caller may have just answered it), then asks
//! the graph and stores the answer. The graph is saved to the store after a build and by
//! [`Engine::flush`] when it has changed.
//!
//! Bounds ([`EngineLimits`]): a long-lived engine (a server's) caps the graph's nodes (query
//! endpoints leave, least recently used first) and the library's paths (least recently
//! answered first); [`Engine::open`] has no caps, as a planner's in-process graph lives for one
//! run.
//!
//! Durability ([`Durability`]): with [`Durability::Acknowledged`] an answer is returned only
//! once it is on disk, the answers written meanwhile sharing one flush ([`GroupCommit`]); with
//! [`Durability::Periodic`] (the default of [`Engine::open`]) the caller's own flushes make
//! them durable.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError, RwLock};
use std::time::Instant;

use nalgebra::Point3;

pub use crate::commit::Durability;
use crate::commit::{GroupCommit, Ticket};
use crate::graph::{
    self, BuildProgress, BuildReport, GraphCounters, GraphError, GraphLimits, GraphSnapshot,
    PathAnswer, QueryError, ReachGraph, Repairs,
};
use crate::recency::Recency;
use crate::stop::{Stop, Stopped};
use crate::store::{PathKey, Store, StoreError, StoredPath, lock};
use crate::workspace::Workspace;

/// The store while [`Engine::reopen_store`] replaces it: every call fails, saying so.
#[derive(Debug)]
struct Reopening;

impl Reopening {
    fn error() -> StoreError {
        StoreError::Backend {
            path: "(being reopened)".to_owned(),
            message: "the solution library failed a write and is being reopened; retry shortly"
                .to_owned(),
        }
    }
}

impl Store for Reopening {
    fn get_path(&self, _: &str, _: &PathKey) -> Result<Option<StoredPath>, StoreError> {
        Err(Reopening::error())
    }
    fn put_path(&self, _: &str, _: &PathKey, _: &StoredPath) -> Result<(), StoreError> {
        Err(Reopening::error())
    }
    fn remove_paths(&self, _: &str, _: &[PathKey]) -> Result<usize, StoreError> {
        Err(Reopening::error())
    }
    fn path_count(&self, _: &str) -> Result<usize, StoreError> {
        Err(Reopening::error())
    }
    fn paths(&self, _: &str) -> Result<Vec<(PathKey, StoredPath)>, StoreError> {
        Err(Reopening::error())
    }
    fn save_graph(&self, _: &str, _: &[u8]) -> Result<(), StoreError> {
        Err(Reopening::error())
    }
    fn load_graph(&self, _: &str) -> Result<Option<Vec<u8>>, StoreError> {
        Err(Reopening::error())
    }
    fn stored_graph_signatures(&self) -> Result<Vec<String>, StoreError> {
        Err(Reopening::error())
    }
    fn flush(&self) -> Result<(), StoreError> {
        Err(Reopening::error())
    }
}

/// Latencies kept for the summaries (the most recent ones).
const LATENCY_WINDOW: usize = 4096;

/// Why the engine could not answer.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// The question was bad or has no answer.
    #[error(transparent)]
    Query(#[from] QueryError),
    /// The graph could not be built or restored.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// The store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The caller's deadline passed.
    #[error("deadline exceeded after {done} of {total} pairs")]
    Deadline {
        /// Pairs answered.
        done: usize,
        /// Pairs asked.
        total: usize,
    },
    /// The caller cancelled.
    #[error("cancelled after {done} of {total} pairs")]
    Cancelled {
        /// Pairs answered.
        done: usize,
        /// Pairs asked.
        total: usize,
    },
}

impl EngineError {
    /// The error of a heuristic request stopped by `why` after `done` of `total` pairs.
    pub fn stopped(why: Stopped, done: usize, total: usize) -> EngineError {
        match why {
            Stopped::Cancelled => EngineError::Cancelled { done, total },
            Stopped::DeadlineExceeded => EngineError::Deadline { done, total },
        }
    }
}

/// A path answer.
#[derive(Debug, Clone, PartialEq)]
pub struct PathResult {
    /// Configurations from start to goal, base first.
    pub path: Vec<Vec<f64>>,
    /// End-effector position of each configuration.
    pub positions: Vec<[f64; 3]>,
    /// Eq. 3 cost of the path.
    pub cost: f64,
    /// Whether the answer came from the library.
    pub from_library: bool,
    /// Repairs the graph made for it (zero for a library answer).
    pub repairs: Repairs,
}

impl From<PathAnswer> for PathResult {
    /// The graph's own answer (not the library's).
    fn from(answer: PathAnswer) -> Self {
        let PathAnswer {
            path,
            positions,
            node_ids: _,
            cost,
            repairs,
        } = answer;
        Self {
            path,
            positions,
            cost,
            from_library: false,
            repairs,
        }
    }
}

/// One pair's heuristic answer.
#[derive(Debug, Clone, PartialEq)]
pub struct HeuristicAnswer {
    /// The path cost, or `f64::INFINITY` when there is no path.
    pub cost: f64,
    /// Why there is no path (empty when there is one).
    pub reason: String,
    /// Whether the answer came from the library.
    pub from_library: bool,
    /// Whether both points can be reached (false only for an IK-unreachable point).
    pub reachable: bool,
}

/// Latency summary, microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LatencySummary {
    /// Samples summarised (the most recent ones).
    pub count: u64,
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Largest.
    pub max_us: f64,
}

/// Statistics of an engine since it started (graph counters persist across restarts).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EngineStats {
    /// Path questions asked (QueryPath and each heuristic pair).
    pub queries: u64,
    /// Answered from the library.
    pub library_hits: u64,
    /// Questions that failed (unreachable, no path).
    pub failures: u64,
    /// Graph counters (edges checked and removed, nodes enhanced ...).
    pub graph: GraphCounters,
    /// Build wall time, seconds.
    pub build_seconds: f64,
    /// Nodes now.
    pub nodes: usize,
    /// Edges now.
    pub edges: usize,
    /// Latency of library answers.
    pub library_latency: LatencySummary,
    /// Latency of graph answers.
    pub graph_latency: LatencySummary,
    /// Library paths evicted under [`EngineLimits::max_library_paths`] since the engine opened.
    pub library_evicted: u64,
}

/// What `stats` and `is_built` report about the graph, refreshed whenever the graph changes, so
/// they never wait behind a build or a long query.
#[derive(Debug, Clone, Copy, Default)]
struct GraphSummary {
    built: bool,
    counters: GraphCounters,
    build_seconds: f64,
    nodes: usize,
    edges: usize,
}

impl GraphSummary {
    fn of(g: &ReachGraph) -> GraphSummary {
        GraphSummary {
            built: g.is_built(),
            counters: g.counters(),
            build_seconds: g.build_seconds(),
            nodes: g.node_count(),
            edges: g.edge_count(),
        }
    }
}

#[derive(Debug, Default)]
struct Latencies {
    library: VecDeque<f64>,
    graph: VecDeque<f64>,
}

/// What a long-lived engine keeps (see the module docs): the graph's bounds and the library's
/// size. The default has no caps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EngineLimits {
    /// Bounds on the graph ([`GraphLimits`]).
    pub graph: GraphLimits,
    /// Most paths the library keeps for this workspace: beyond it the least recently answered
    /// tenth goes at once (so eviction is not paid on every write). `None`: no cap.
    pub max_library_paths: Option<usize>,
}

/// Graph + library + statistics of one workspace.
#[derive(Debug)]
pub struct Engine {
    ws: Arc<Workspace>,
    graph: Mutex<ReachGraph>,
    summary: Mutex<GraphSummary>,
    /// Replaced whole by [`Engine::reopen_store`]; every use takes a clone.
    store: RwLock<Arc<dyn Store>>,
    dirty: AtomicBool,
    queries: AtomicU64,
    hits: AtomicU64,
    failures: AtomicU64,
    latencies: Mutex<Latencies>,
    durability: Durability,
    commit: GroupCommit,
    /// Most library paths kept ([`EngineLimits::max_library_paths`]).
    max_library_paths: Option<usize>,
    /// The library's keys by last answer, tracked only under a cap.
    library: Mutex<Recency<[u8; 48]>>,
    /// Library paths evicted under the cap since the engine opened.
    evicted_paths: AtomicU64,
}

impl Engine {
    /// An engine for `ws` over `store`; restores the graph saved for this workspace's signature
    /// when there is one (a stored graph that does not decode or fit is logged and ignored).
    ///
    /// # Errors
    /// [`EngineError::Store`] when the store cannot be read.
    pub fn open(ws: Arc<Workspace>, store: Arc<dyn Store>) -> Result<Engine, EngineError> {
        let graph = match store.load_graph(ws.signature()) {
            Ok(Some(bytes)) => match decode_graph(&ws, &bytes) {
                Ok(g) => {
                    tracing::info!(
                        nodes = g.node_count(),
                        edges = g.edge_count(),
                        signature = ws.signature(),
                        "restored the stored graph"
                    );
                    g
                }
                Err(e) => {
                    tracing::warn!("ignoring the stored graph: {e}; it will be rebuilt");
                    ReachGraph::new(Arc::clone(&ws))
                }
            },
            Ok(None) => {
                let others = store.stored_graph_signatures()?;
                if !others.is_empty() {
                    tracing::info!(
                        "the store holds graphs for {} other workspace(s), not this one ({}); \
                         a new graph will be built",
                        others.len(),
                        ws.signature()
                    );
                }
                ReachGraph::new(Arc::clone(&ws))
            }
            Err(StoreError::Mismatch { expected, found }) => {
                tracing::warn!(
                    "the stored graph was written for {found}, this workspace is {expected}: \
                     refusing it; a new graph will be built"
                );
                ReachGraph::new(Arc::clone(&ws))
            }
            Err(e) => return Err(e.into()),
        };
        Ok(Engine {
            ws,
            summary: Mutex::new(GraphSummary::of(&graph)),
            graph: Mutex::new(graph),
            store: RwLock::new(store),
            dirty: AtomicBool::new(false),
            queries: AtomicU64::new(0),
            hits: AtomicU64::new(0),
            failures: AtomicU64::new(0),
            latencies: Mutex::new(Latencies::default()),
            durability: Durability::default(),
            commit: GroupCommit::new(),
            max_library_paths: None,
            library: Mutex::new(Recency::default()),
            evicted_paths: AtomicU64::new(0),
        })
    }

    /// This engine with `limits`, applied at once: a graph or library over its cap is cut
    /// down now (the library's stored paths count as used least recently, in key order).
    ///
    /// # Errors
    /// [`EngineError::Store`] when the library cannot be listed or cut down.
    pub fn with_limits(mut self, limits: EngineLimits) -> Result<Engine, EngineError> {
        {
            let mut g = self.lock_graph();
            g.set_limits(limits.graph);
            self.refresh(&g);
        }
        self.max_library_paths = limits.max_library_paths;
        if limits.max_library_paths.is_some() {
            let stored = self.store().paths(self.ws.signature())?;
            let mut library = lock(&self.library);
            for (key, _) in stored {
                library.touch(key.to_bytes());
            }
            library.advance();
            drop(library);
            self.evict_library()?;
        }
        Ok(self)
    }

    /// The limits in force.
    pub fn limits(&self) -> EngineLimits {
        EngineLimits {
            graph: self.lock_graph().limits(),
            max_library_paths: self.max_library_paths,
        }
    }

    /// Notes a library answer or write of `key` (under a cap only).
    fn used(&self, key: &PathKey) {
        if self.max_library_paths.is_some() {
            let mut library = lock(&self.library);
            library.touch(key.to_bytes());
            library.advance();
        }
    }

    /// Removes the least recently answered paths while the library is over its cap: down to
    /// nine tenths of it, in one removal.
    fn evict_library(&self) -> Result<(), EngineError> {
        let Some(cap) = self.max_library_paths else {
            return Ok(());
        };
        let victims = {
            let mut library = lock(&self.library);
            if library.len() <= cap {
                return Ok(());
            }
            let n = library.len() - (cap - cap / 10);
            library.pop_oldest(n)
        };
        let keys: Vec<PathKey> = victims
            .iter()
            .filter_map(|b| PathKey::from_bytes(b))
            .collect();
        let removed = self.store().remove_paths(self.ws.signature(), &keys)?;
        self.evicted_paths
            .fetch_add(removed as u64, Ordering::Relaxed);
        tracing::debug!(
            removed,
            cap,
            "library over its cap: least recently answered paths evicted"
        );
        Ok(())
    }

    /// This engine with `durability`: whether an answer is returned only once it is on disk.
    #[must_use]
    pub fn with_durability(mut self, durability: Durability) -> Engine {
        self.durability = durability;
        self
    }

    /// When an answer counts as stored.
    pub fn durability(&self) -> Durability {
        self.durability
    }

    /// The write a library answer for `key` must wait for: the newest write of that record
    /// not yet on disk, where answers are [`Durability::Acknowledged`].
    fn pending(&self, key: &PathKey) -> Option<Ticket> {
        match self.durability {
            Durability::Acknowledged => self.commit.pending(&key.to_bytes()),
            Durability::Periodic => None,
        }
    }

    /// Returns once the write of `ticket` is on disk when answers are
    /// [`Durability::Acknowledged`]; at once otherwise, or without a ticket.
    fn acknowledge(&self, ticket: Option<Ticket>) -> Result<(), EngineError> {
        match (self.durability, ticket) {
            (Durability::Acknowledged, Some(t)) => {
                self.commit.wait(t, || self.store().flush())?;
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// The workspace.
    pub fn workspace(&self) -> &Arc<Workspace> {
        &self.ws
    }

    /// The store (as it is now: [`Engine::reopen_store`] may replace it).
    pub fn store(&self) -> Arc<dyn Store> {
        Arc::clone(&self.store.read().unwrap_or_else(PoisonError::into_inner))
    }

    /// Replaces the store by the one `reopen` opens, after a write failure left it unusable
    /// (sled fails every later write once one failed, e.g. for lack of space). The old store is
    /// released first (a store's directory lock goes with it; `reopen` should wait briefly for
    /// the last in-flight call to let go of it); meanwhile, and if `reopen` fails, calls get
    /// an error saying the library is being reopened. The graph is marked changed, so the next
    /// [`Engine::flush`] saves it to the new store. Answers that were written but never flushed
    /// may be gone; none was acknowledged where answers are [`Durability::Acknowledged`].
    ///
    /// # Errors
    /// What `reopen` returned.
    pub fn reopen_store(
        &self,
        reopen: impl FnOnce() -> Result<Arc<dyn Store>, StoreError>,
    ) -> Result<(), EngineError> {
        let old = std::mem::replace(
            &mut *self.store.write().unwrap_or_else(PoisonError::into_inner),
            Arc::new(Reopening),
        );
        drop(old);
        // What was written to the old store and not yet flushed went with it.
        self.commit.lose_pending();
        let new = reopen()?;
        *self.store.write().unwrap_or_else(PoisonError::into_inner) = new;
        self.dirty.store(true, Ordering::Relaxed);
        Ok(())
    }

    /// Whether the graph is built (does not wait for a build or query in progress).
    pub fn is_built(&self) -> bool {
        self.summary().built
    }

    /// Builds the graph if it is not built (idempotent), then saves it.
    ///
    /// # Errors
    /// [`EngineError::Graph`] when too few nodes validate, [`EngineError::Store`] when saving
    /// fails.
    pub fn build(
        &self,
        progress: &mut dyn FnMut(BuildProgress),
    ) -> Result<BuildReport, EngineError> {
        let mut g = self.lock_graph();
        let was_built = g.is_built();
        let report = g.build(progress);
        self.refresh(&g);
        let report = report?;
        if !was_built {
            self.save_graph(&g)?;
        }
        Ok(report)
    }

    /// Cheapest collision-free path from `start` to `goal`: from the library when it holds the
    /// pair (either way round), else from the graph (then stored).
    ///
    /// # Errors
    /// [`EngineError::Query`] for a bad point, an unreachable one or no path;
    /// [`EngineError::Store`] when the library fails.
    pub fn query_path(
        &self,
        start: &Point3<f64>,
        goal: &Point3<f64>,
    ) -> Result<PathResult, EngineError> {
        self.query_path_until(start, goal, &Stop::never())
    }

    /// [`Engine::query_path`] that stops when `stop` fires (also while it waits for the graph,
    /// and checked again once it has the graph): [`QueryError::Stopped`], and then nothing is
    /// stored, not even an answer the graph finished just as `stop` fired.
    ///
    /// # Errors
    /// As [`Engine::query_path`], and [`EngineError::Query`] with [`QueryError::Stopped`].
    pub fn query_path_until(
        &self,
        start: &Point3<f64>,
        goal: &Point3<f64>,
        stop: &Stop,
    ) -> Result<PathResult, EngineError> {
        let (answer, ticket) = self.query_path_unacknowledged(start, goal, stop)?;
        self.acknowledge(ticket)?;
        Ok(answer)
    }

    /// [`Engine::query_path_until`] without waiting for the answer to be durable: the answer
    /// and the ticket of the record it wrote or read, for [`Engine::acknowledge`].
    fn query_path_unacknowledged(
        &self,
        start: &Point3<f64>,
        goal: &Point3<f64>,
        stop: &Stop,
    ) -> Result<(PathResult, Option<Ticket>), EngineError> {
        let params = self.ws.params();
        graph::check_point(params, "start", start)?;
        graph::check_point(params, "goal", goal)?;
        let t0 = Instant::now();
        self.queries.fetch_add(1, Ordering::Relaxed);
        let (key, reversed) = PathKey::new(start, goal);
        let sig = self.ws.signature();
        let store = self.store();
        if let Some(hit) = store.get_path(sig, &key)? {
            let pending = self.pending(&key);
            self.used(&key);
            return Ok((self.library_answer(hit, reversed, t0), pending));
        }
        let mut g = self.lock_graph();
        if let Some(hit) = store.get_path(sig, &key)? {
            drop(g);
            let pending = self.pending(&key);
            self.used(&key);
            return Ok((self.library_answer(hit, reversed, t0), pending));
        }
        stop.check().map_err(QueryError::from)?;
        let answer = g.query_anchored(start, goal, None, None, stop);
        self.refresh(&g);
        let answer = self.settle(answer)?;
        stop.check().map_err(QueryError::from)?;
        let stored = StoredPath {
            path: answer.path.clone(),
            cost: answer.cost,
            positions: answer.positions.clone(),
        };
        let canonical = if reversed { stored.reversed() } else { stored };
        // Store before releasing the graph: a caller waiting for the lock with the same question
        // must find the answer when it looks again, not compute it a second time.
        // The store as it is when the write starts (its ticket issued): a write to a store that
        // is then replaced is lost, and its ticket with it (`GroupCommit::lose_pending`).
        let put = || self.store().put_path(sig, &key, &canonical);
        // Only acknowledged answers are tracked (and waited for).
        let (saved, ticket) = match self.durability {
            Durability::Acknowledged => {
                let (saved, ticket) = self.commit.write(key.to_bytes(), put);
                (saved, Some(ticket))
            }
            Durability::Periodic => (put(), None),
        };
        drop(g);
        saved?;
        self.used(&key);
        if let Err(e) = self.evict_library() {
            // The answer stands; the library stays over its cap until a removal succeeds.
            tracing::warn!("cannot evict library paths over the cap: {e}");
        }
        self.record(t0, false);
        Ok((PathResult::from(answer), ticket))
    }

    /// A path between two given end configurations (a planner's keyframes) through the graph:
    /// [`ReachGraph::query_anchored`], stopping when `stop` fires (see
    /// [`Engine::query_path_until`]). The library is neither asked nor written: its entries
    /// are keyed by positions and their ends are the graph's own solutions, not these.
    ///
    /// # Errors
    /// As [`Engine::query_path`], [`QueryError::BadConfiguration`] for an unusable anchor, and
    /// [`QueryError::Stopped`].
    ///
    /// [`QueryError::BadConfiguration`]: crate::graph::QueryError::BadConfiguration
    pub fn query_path_anchored(
        &self,
        start: &Point3<f64>,
        goal: &Point3<f64>,
        start_q: Option<&[f64]>,
        goal_q: Option<&[f64]>,
        stop: &Stop,
    ) -> Result<PathResult, EngineError> {
        let params = self.ws.params();
        graph::check_point(params, "start", start)?;
        graph::check_point(params, "goal", goal)?;
        let t0 = Instant::now();
        self.queries.fetch_add(1, Ordering::Relaxed);
        let mut g = self.lock_graph();
        stop.check().map_err(QueryError::from)?;
        let answer = g.query_anchored(start, goal, start_q, goal_q, stop);
        self.refresh(&g);
        drop(g);
        let answer = self.settle(answer)?;
        self.record(t0, false);
        Ok(PathResult::from(answer))
    }

    /// The end of a graph query: the graph may have changed (a query adds its end nodes and
    /// repairs even when it fails, or stops), and a failure that is not a stop is counted.
    fn settle(&self, answer: Result<PathAnswer, QueryError>) -> Result<PathAnswer, QueryError> {
        self.dirty.store(true, Ordering::Relaxed);
        if matches!(&answer, Err(e) if !matches!(e, QueryError::Stopped(_))) {
            self.failures.fetch_add(1, Ordering::Relaxed);
        }
        answer
    }

    /// The library's answer to `start -> goal`, if it holds one: validation and one store
    /// lookup, never the graph, so it is cheap enough to call on an async thread before handing
    /// a miss to [`Engine::query_path`] on a blocking thread. Counts as a query when it hits.
    ///
    /// # Errors
    /// [`EngineError::Query`] for a bad point; [`EngineError::Store`].
    pub fn lookup(
        &self,
        start: &Point3<f64>,
        goal: &Point3<f64>,
    ) -> Result<Option<PathResult>, EngineError> {
        let params = self.ws.params();
        graph::check_point(params, "start", start)?;
        graph::check_point(params, "goal", goal)?;
        let t0 = Instant::now();
        let (key, reversed) = PathKey::new(start, goal);
        match self.store().get_path(self.ws.signature(), &key)? {
            // Not yet on disk where answers are acknowledged: the blocking path waits for it.
            Some(_) if self.pending(&key).is_some() => Ok(None),
            Some(hit) => {
                self.queries.fetch_add(1, Ordering::Relaxed);
                self.used(&key);
                Ok(Some(self.library_answer(hit, reversed, t0)))
            }
            None => Ok(None),
        }
    }

    /// Nodes and edges of the graph as of the last finished operation (never waits).
    pub fn graph_size(&self) -> (usize, usize) {
        let s = self.summary();
        (s.nodes, s.edges)
    }

    /// Heuristic costs of many pairs, in order. Every point is validated first (a bad one fails
    /// the whole request, naming `pairs[i].start` or `pairs[i].goal`); an unreachable pair gets
    /// `f64::INFINITY` and its reason. Stops with [`EngineError::Deadline`] once `deadline`
    /// passes.
    ///
    /// # Errors
    /// [`EngineError::Query`] for a bad point, [`EngineError::Deadline`], or
    /// [`EngineError::Store`].
    pub fn heuristic(
        &self,
        pairs: &[(Point3<f64>, Point3<f64>)],
        deadline: Option<Instant>,
    ) -> Result<Vec<HeuristicAnswer>, EngineError> {
        self.heuristic_until(pairs, &Stop::at(deadline))
    }

    /// [`Engine::heuristic`] that stops when `stop` fires: checked between pairs and inside
    /// each pair's graph query ([`Engine::query_path_until`]); the pair it stopped in is not
    /// stored.
    ///
    /// # Errors
    /// As [`Engine::heuristic`], and [`EngineError::Cancelled`] when `stop` is cancelled.
    pub fn heuristic_until(
        &self,
        pairs: &[(Point3<f64>, Point3<f64>)],
        stop: &Stop,
    ) -> Result<Vec<HeuristicAnswer>, EngineError> {
        let params = self.ws.params();
        for (i, (s, g)) in pairs.iter().enumerate() {
            graph::check_point(params, &format!("pairs[{i}].start"), s)?;
            graph::check_point(params, &format!("pairs[{i}].goal"), g)?;
        }
        let mut out = Vec::with_capacity(pairs.len());
        // The newest record answered from: one wait for all of them at the end.
        let mut newest = None;
        for (i, (s, g)) in pairs.iter().enumerate() {
            if let Err(why) = stop.check() {
                return Err(EngineError::stopped(why, i, pairs.len()));
            }
            match self.query_path_unacknowledged(s, g, stop) {
                Ok((r, ticket)) => {
                    newest = newest.max(ticket);
                    out.push(HeuristicAnswer {
                        cost: r.cost,
                        reason: String::new(),
                        from_library: r.from_library,
                        reachable: true,
                    });
                }
                Err(EngineError::Query(QueryError::Stopped(why))) => {
                    return Err(EngineError::stopped(why, i, pairs.len()));
                }
                Err(EngineError::Query(e)) => out.push(HeuristicAnswer {
                    cost: f64::INFINITY,
                    reachable: !matches!(e, crate::graph::QueryError::Unreachable { .. }),
                    reason: e.to_string(),
                    from_library: false,
                }),
                Err(e) => return Err(e),
            }
        }
        self.acknowledge(newest)?;
        Ok(out)
    }

    /// A copy of the whole graph.
    pub fn snapshot(&self) -> GraphSnapshot {
        self.lock_graph().snapshot()
    }

    /// Runs `f` on the graph under its lock (for tools and tests that inspect it).
    pub fn with_graph<R>(&self, f: impl FnOnce(&mut ReachGraph) -> R) -> R {
        let mut g = self.lock_graph();
        let out = f(&mut g);
        self.refresh(&g);
        out
    }

    /// Statistics (does not wait for a build or query in progress: the graph figures are those
    /// of the last one finished).
    pub fn stats(&self) -> EngineStats {
        let GraphSummary {
            counters: graph,
            build_seconds,
            nodes,
            edges,
            ..
        } = self.summary();
        let lat = self
            .latencies
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        EngineStats {
            queries: self.queries.load(Ordering::Relaxed),
            library_hits: self.hits.load(Ordering::Relaxed),
            failures: self.failures.load(Ordering::Relaxed),
            graph,
            build_seconds,
            nodes,
            edges,
            library_latency: summarise(&lat.library),
            graph_latency: summarise(&lat.graph),
            library_evicted: self.evicted_paths.load(Ordering::Relaxed),
        }
    }

    /// Paths the library holds for this workspace, when the engine keeps count of them (it
    /// does under a [`EngineLimits::max_library_paths`] cap); `None` without a cap.
    pub fn library_paths(&self) -> Option<usize> {
        self.max_library_paths.map(|_| lock(&self.library).len())
    }

    /// Saves the graph if queries changed it, then makes the store durable.
    ///
    /// # Errors
    /// [`EngineError::Store`].
    pub fn flush(&self) -> Result<(), EngineError> {
        if self.dirty.swap(false, Ordering::Relaxed) {
            let g = self.lock_graph();
            if let Err(e) = self.save_graph(&g) {
                self.dirty.store(true, Ordering::Relaxed);
                return Err(e);
            }
        }
        self.store().flush()?;
        Ok(())
    }

    fn save_graph(&self, g: &ReachGraph) -> Result<(), EngineError> {
        let bytes = postcard::to_allocvec(&g.snapshot()).map_err(|e| StoreError::Corrupt {
            what: "graph snapshot".to_string(),
            message: format!("cannot encode: {e}"),
        })?;
        self.store().save_graph(self.ws.signature(), &bytes)?;
        Ok(())
    }

    fn summary(&self) -> GraphSummary {
        *self
            .summary
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn refresh(&self, g: &ReachGraph) {
        *self
            .summary
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = GraphSummary::of(g);
    }

    fn lock_graph(&self) -> MutexGuard<'_, ReachGraph> {
        // A panic while holding the lock cannot leave the graph half-edited in a way that breaks
        // later queries (every edit is a whole node or edge), so keep serving.
        self.graph
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn library_answer(&self, hit: StoredPath, reversed: bool, t0: Instant) -> PathResult {
        self.hits.fetch_add(1, Ordering::Relaxed);
        let p = if reversed { hit.reversed() } else { hit };
        self.record(t0, true);
        PathResult {
            path: p.path,
            positions: p.positions,
            cost: p.cost,
            from_library: true,
            repairs: Repairs::default(),
        }
    }

    fn record(&self, t0: Instant, library: bool) {
        let us = t0.elapsed().as_secs_f64() * 1e6;
        let mut lat = self
            .latencies
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let q = if library {
            &mut lat.library
        } else {
            &mut lat.graph
        };
        if q.len() == LATENCY_WINDOW {
            q.pop_front();
        }
        q.push_back(us);
    }
}

fn decode_graph(ws: &Arc<Workspace>, bytes: &[u8]) -> Result<ReachGraph, EngineError> {
    let snap: GraphSnapshot = postcard::from_bytes(bytes).map_err(|e| StoreError::Corrupt {
        what: "graph snapshot".to_string(),
        message: e.to_string(),
    })?;
    Ok(ReachGraph::from_snapshot(Arc::clone(ws), snap)?)
}

fn summarise(v: &VecDeque<f64>) -> LatencySummary {
    if v.is_empty() {
        return LatencySummary::default();
    }
    let mut s: Vec<f64> = v.iter().copied().collect();
    s.sort_by(f64::total_cmp);
    let at = |q: f64| s[((s.len() - 1) as f64 * q).round() as usize];
    LatencySummary {
        count: s.len() as u64,
        p50_us: at(0.5),
        p99_us: at(0.99),
        max_us: s[s.len() - 1],
    }
}
