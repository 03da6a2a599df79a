//! The gRPC service: [`ReachService`] implements `rlgp.reach.v1.Reachability` over an
//! [`Engine`], and [`serve_with`] runs it with health checking, optional reflection and the
//! connection limits of [`ServeOptions`].
//!
//! Every engine call is synchronous and may be heavy (a build takes seconds, an uncached query
//! milliseconds), so each runs on tokio's blocking pool; a panic there becomes INTERNAL and the
//! server keeps serving. Until the graph is built, queries are refused with FAILED_PRECONDITION
//! at once (they do not wait for a running build), and health reports NOT_SERVING.
//!
//! Deadlines and cancellation: QueryPath and QueryHeuristic hand the engine a [`Stop`] with the
//! call's deadline (set by [`crate::guard`] when the request arrived) and a cancellation flag
//! that a [`reach_core::stop::CancelOnDrop`] sets when the handler is dropped (the client reset the
//! call, or the guard answered DEADLINE_EXCEEDED), so the blocking work stops with the call.
//!
//! Health: both the overall status (service `""`) and `rlgp.reach.v1.Reachability` are
//! NOT_SERVING until the graph is built, SERVING after, and NOT_SERVING again once shutdown
//! starts (before in-flight requests are drained).

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use prost::Message as _;
use tokio::sync::{mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};
use tonic_health::ServingStatus;

use crate::auth::{AuthLayer, Tokens};
use tonic_health::pb::health_server::HealthServer;
use tonic_health::server::{HealthReporter, HealthService};

use crate::echo::echo;
use reach_api::proto::{self, reachability_server::Reachability};
use reach_core::engine::{Engine, EngineError};
use reach_core::graph::{BuildReport, GraphError, QueryError};
use reach_core::stop::{Stop, Stopped};
use reach_core::store::StoreError;

/// Most pairs one QueryHeuristic request may carry (larger requests are INVALID_ARGUMENT).
pub const MAX_HEURISTIC_PAIRS: usize = 100_000;

/// Largest request the server decodes, bytes (100000 pairs take about 6.5 MB).
pub const MAX_DECODING_MESSAGE_SIZE: usize = 16 * 1024 * 1024;

/// Largest response the server encodes, bytes (big graphs in GetGraph). A larger graph is
/// refused with RESOURCE_EXHAUSTED rather than failing inside the transport.
pub const MAX_ENCODING_MESSAGE_SIZE: usize = 64 * 1024 * 1024;

/// How long [`serve`] waits for in-flight requests after shutdown starts before it gives up
/// on them (long-lived streams such as health `Watch` never end on their own).
pub const DRAIN_TIMEOUT: Duration = Duration::from_secs(10);

/// The fully qualified gRPC service name (`rlgp.reach.v1.Reachability`).
pub const SERVICE_NAME: &str = proto::reachability_server::SERVICE_NAME;

/// Progress messages buffered per BuildGraph stream; when a client reads slower than the
/// build reports, intermediate messages are dropped (the final one never is).
const PROGRESS_BUFFER: usize = 64;

/// The Reachability service over one [`Engine`]. Cheap to clone (shared state).
#[derive(Debug, Clone)]
pub struct ReachService {
    engine: Arc<Engine>,
    health: HealthReporter,
    /// Whether the graph is built (queries are answered only then). Never goes back to false.
    ready: Arc<AtomicBool>,
    /// Serialises health transitions; true once shutdown started (then nothing sets SERVING).
    shutting_down: Arc<tokio::sync::Mutex<bool>>,
    /// False while the store fails its writes (health NOT_SERVING until it is back).
    storage_ok: Arc<AtomicBool>,
}

/// Why [`serve`] stopped with an error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServeError {
    /// The reflection service could not be built from the descriptor sets.
    #[error("cannot set up gRPC reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    /// The transport failed.
    #[error("gRPC transport: {0}")]
    Transport(#[from] tonic::transport::Error),
}

impl ReachService {
    /// A service over `engine`, with its own health reporter: NOT_SERVING unless the graph is
    /// already built (restored from the store). Waits for a build that is running elsewhere.
    pub async fn new(engine: Arc<Engine>) -> ReachService {
        let service = ReachService {
            engine: Arc::clone(&engine),
            health: HealthReporter::new(),
            ready: Arc::new(AtomicBool::new(false)),
            shutting_down: Arc::new(tokio::sync::Mutex::new(false)),
            storage_ok: Arc::new(AtomicBool::new(true)),
        };
        service.set_status(ServingStatus::NotServing).await;
        let built = blocking("startup", move || engine.is_built())
            .await
            .unwrap_or(false);
        if built {
            service.mark_ready().await;
        }
        service
    }

    /// The engine.
    pub fn engine(&self) -> &Arc<Engine> {
        &self.engine
    }

    /// The health reporter (statuses of `""` and [`SERVICE_NAME`]).
    pub fn health_reporter(&self) -> &HealthReporter {
        &self.health
    }

    /// The `grpc.health.v1.Health` service reporting this service's statuses.
    pub fn health_server(&self) -> HealthServer<HealthService> {
        HealthServer::new(HealthService::from_health_reporter(self.health.clone()))
    }

    /// Whether the graph is built and queries are answered.
    pub fn is_ready(&self) -> bool {
        self.ready.load(Ordering::Acquire)
    }

    /// This service as a tonic server, with the message size limits of this module.
    pub fn into_server(self) -> proto::reachability_server::ReachabilityServer<ReachService> {
        proto::reachability_server::ReachabilityServer::new(self)
            .max_decoding_message_size(MAX_DECODING_MESSAGE_SIZE)
            .max_encoding_message_size(MAX_ENCODING_MESSAGE_SIZE)
    }

    /// Builds the graph if it is not built (on the blocking pool), calling `progress` after
    /// every batch; on success the service becomes ready and health SERVING. Used by the
    /// BuildGraph RPC and by the binary's startup build; concurrent calls wait for one build.
    ///
    /// # Errors
    /// The [`Status`] the failure maps to (FAILED_PRECONDITION when too few nodes validate).
    pub async fn build(
        &self,
        mut progress: impl FnMut(&reach_core::graph::BuildProgress) + Send + 'static,
    ) -> Result<BuildReport, Status> {
        let engine = Arc::clone(&self.engine);
        let report = blocking("BuildGraph", move || engine.build(&mut |p| progress(&p)))
            .await?
            .map_err(|e| engine_status(&e))?;
        self.mark_ready().await;
        Ok(report)
    }

    /// Reports NOT_SERVING from now on (shutdown started); later builds do not change it.
    pub async fn set_not_serving(&self) {
        let mut down = self.shutting_down.lock().await;
        *down = true;
        self.set_status(ServingStatus::NotServing).await;
    }

    async fn mark_ready(&self) {
        let down = self.shutting_down.lock().await;
        self.ready.store(true, Ordering::Release);
        if !*down && self.storage_ok.load(Ordering::Acquire) {
            self.set_status(ServingStatus::Serving).await;
        }
    }

    /// Whether the store takes writes: health is NOT_SERVING while it does not (library answers
    /// are still given; new ones fail), SERVING again once it does (when built and not
    /// shutting down).
    pub async fn set_storage_ok(&self, ok: bool) {
        let down = self.shutting_down.lock().await;
        self.storage_ok.store(ok, Ordering::Release);
        let serving = ok && !*down && self.is_ready();
        self.set_status(if serving {
            ServingStatus::Serving
        } else {
            ServingStatus::NotServing
        })
        .await;
    }

    async fn set_status(&self, status: ServingStatus) {
        self.health.set_service_status("", status).await;
        self.health.set_service_status(SERVICE_NAME, status).await;
    }

    fn check_signature(&self, given: &str) -> Result<(), Status> {
        let ours = self.engine.workspace().signature();
        if given.is_empty() || given == ours {
            return Ok(());
        }
        Err(Status::failed_precondition(format!(
            "workspace signature mismatch: the request is for {}, this server serves {ours} \
             (send an empty workspace_signature to skip the check)",
            echo(given)
        )))
    }

    fn require_built(&self) -> Result<(), Status> {
        if self.is_ready() {
            Ok(())
        } else {
            Err(not_built())
        }
    }

    /// Validates a required point (present, finite, inside the box); `field` names it in the
    /// error (built only on failure, so big requests do not format a name per point).
    fn point(
        &self,
        p: Option<&proto::Point3>,
        field: impl Fn() -> String,
    ) -> Result<nalgebra::Point3<f64>, Status> {
        let p = p
            .ok_or_else(|| Status::invalid_argument(format!("{} is required", field())))?
            .to_point();
        let params = self.engine.workspace().params();
        if !(p.iter().all(|v| v.is_finite()) && params.contains(&p)) {
            reach_core::graph::check_point(params, &field(), &p)
                .map_err(|e| engine_status(&EngineError::Query(e)))?;
        }
        Ok(p)
    }
}

/// The graph is not built yet.
fn not_built() -> Status {
    Status::failed_precondition("graph not built: call BuildGraph")
}

/// Maps an engine failure to the status clients see.
pub fn engine_status(e: &EngineError) -> Status {
    match e {
        EngineError::Query(q) => match q {
            QueryError::NotFinite { .. }
            | QueryError::OutOfBounds { .. }
            | QueryError::BadConfiguration { .. } => Status::invalid_argument(q.to_string()),
            QueryError::Unreachable { .. } | QueryError::NoPath { .. } => {
                Status::not_found(q.to_string())
            }
            QueryError::NotBuilt => not_built(),
            QueryError::Stopped(why) => match why {
                Stopped::Cancelled => Status::cancelled(q.to_string()),
                Stopped::DeadlineExceeded => Status::deadline_exceeded(q.to_string()),
            },
        },
        EngineError::Graph(g) => match g {
            GraphError::TooFewNodes { .. } => {
                Status::failed_precondition(format!("cannot build the graph: {g}"))
            }
            GraphError::Snapshot(_) => Status::internal(g.to_string()),
        },
        EngineError::Store(s) => match s {
            // Another server holds the database: try again once it has stopped.
            StoreError::Locked { .. } => Status::unavailable(s.to_string()),
            StoreError::Backend { .. }
            | StoreError::Damaged { .. }
            | StoreError::Corrupt { .. }
            | StoreError::Mismatch { .. } => Status::internal(s.to_string()),
        },
        EngineError::Deadline { .. } => Status::deadline_exceeded(e.to_string()),
        EngineError::Cancelled { .. } => Status::cancelled(e.to_string()),
    }
}

/// Runs `f` on the blocking pool; a panic becomes INTERNAL (logged), and the server goes on.
async fn blocking<T: Send + 'static>(
    method: &'static str,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, Status> {
    tokio::task::spawn_blocking(f).await.map_err(|e| {
        let what = if e.is_panic() {
            let payload = e.into_panic();
            let text = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            format!("panicked: {text}")
        } else {
            "was cancelled".to_string()
        };
        tracing::error!(method, "request handler {what}");
        Status::internal(format!(
            "{method}: internal error: the handler {what}; the server keeps serving"
        ))
    })
}

/// The stop condition of a call: its deadline as the guard layer set it
/// ([`crate::guard::CallDeadline`]: slightly before the client's, counted from the request's
/// arrival), or, for a service run without the layer, from the `grpc-timeout` header counted
/// from now.
fn call_stop<T>(request: &Request<T>) -> Stop {
    let deadline = request
        .extensions()
        .get::<crate::guard::CallDeadline>()
        .map(|d| d.0)
        .or_else(|| {
            let value = request.metadata().get("grpc-timeout")?.to_str().ok()?;
            let timeout = parse_grpc_timeout(value)?;
            Some(crate::guard::answer_by(Instant::now(), timeout))
        });
    Stop::at(deadline)
}

/// Parses a `grpc-timeout` value: at most 8 ASCII digits and a unit (`H` hours, `M` minutes,
/// `S` seconds, `m` milliseconds, `u` microseconds, `n` nanoseconds), e.g. `100m`, `5S`.
pub fn parse_grpc_timeout(value: &str) -> Option<Duration> {
    let unit = value.chars().last()?;
    let digits = &value[..value.len() - unit.len_utf8()];
    if digits.is_empty() || digits.len() > 8 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let n: u64 = digits.parse().ok()?;
    Some(match unit {
        'H' => Duration::from_secs(n * 3600),
        'M' => Duration::from_secs(n * 60),
        'S' => Duration::from_secs(n),
        'm' => Duration::from_millis(n),
        'u' => Duration::from_micros(n),
        'n' => Duration::from_nanos(n),
        _ => return None,
    })
}

/// Logs a failed request at info and passes the status on.
fn failed(method: &'static str, peer: Option<SocketAddr>, status: Status) -> Status {
    tracing::info!(
        method,
        peer = ?peer,
        code = ?status.code(),
        "request failed: {}",
        status.message()
    );
    status
}

impl ReachService {
    async fn get_workspace_inner(&self) -> Result<proto::Workspace, Status> {
        let ws = self.engine.workspace();
        if !self.is_ready() {
            // Answer at once during a build (the graph's lock is held by it).
            return Ok(proto::Workspace::describe(ws, false, 0, 0));
        }
        let (nodes, edges) = self.engine.graph_size();
        Ok(proto::Workspace::describe(ws, true, nodes, edges))
    }

    async fn query_path_inner(
        &self,
        req: proto::QueryPathRequest,
        stop: &Stop,
    ) -> Result<proto::QueryPathResponse, Status> {
        self.check_signature(&req.workspace_signature)?;
        let start = self.point(req.start.as_ref(), || "start".to_string())?;
        let goal = self.point(req.goal.as_ref(), || "goal".to_string())?;
        self.require_built()?;
        if stop.check().is_err() {
            return Err(Status::deadline_exceeded(
                "deadline exceeded before the query started",
            ));
        }
        let started = Instant::now();
        let anchor = |c: Option<proto::Configuration>| c.map(|c| c.q).filter(|q| !q.is_empty());
        let start_q = anchor(req.start_configuration);
        let goal_q = anchor(req.goal_configuration);
        if start_q.is_some() || goal_q.is_some() {
            let engine = Arc::clone(&self.engine);
            let stop = stop.clone();
            let result = blocking("QueryPath", move || {
                engine.query_path_anchored(
                    &start,
                    &goal,
                    start_q.as_deref(),
                    goal_q.as_deref(),
                    &stop,
                )
            })
            .await?
            .map_err(|e| engine_status(&e))?;
            crate::metrics::query_path_answered("graph", started);
            return Ok(result.into());
        }
        // A library hit is a few microseconds: answer it here. A miss needs the graph (IK and
        // collision checks, milliseconds) and goes to the blocking pool.
        if let Some(hit) = self
            .engine
            .lookup(&start, &goal)
            .map_err(|e| engine_status(&e))?
        {
            crate::metrics::query_path_answered("library", started);
            return Ok(hit.into());
        }
        let engine = Arc::clone(&self.engine);
        let stop = stop.clone();
        let result = blocking("QueryPath", move || {
            engine.query_path_until(&start, &goal, &stop)
        })
        .await?
        .map_err(|e| engine_status(&e))?;
        crate::metrics::query_path_answered("graph", started);
        Ok(result.into())
    }

    async fn query_heuristic_inner(
        &self,
        req: proto::QueryHeuristicRequest,
        stop: &Stop,
    ) -> Result<proto::QueryHeuristicResponse, Status> {
        self.check_signature(&req.workspace_signature)?;
        let n = req.pairs.len();
        if n > MAX_HEURISTIC_PAIRS {
            return Err(Status::invalid_argument(format!(
                "at most {MAX_HEURISTIC_PAIRS} pairs per request, got {n}: split the request"
            )));
        }
        // Bad points before "not built"; the engine validates them again (same messages).
        let pairs = req
            .pairs
            .iter()
            .enumerate()
            .map(|(i, pair)| {
                let start = self.point(pair.start.as_ref(), || format!("pairs[{i}].start"))?;
                let goal = self.point(pair.goal.as_ref(), || format!("pairs[{i}].goal"))?;
                Ok((start, goal))
            })
            .collect::<Result<Vec<_>, Status>>()?;
        self.require_built()?;
        if pairs.is_empty() {
            return Ok(proto::QueryHeuristicResponse::default());
        }
        if let Err(why) = stop.check() {
            return Err(engine_status(&EngineError::stopped(why, 0, n)));
        }
        let engine = Arc::clone(&self.engine);
        let stop = stop.clone();
        let answers = blocking("QueryHeuristic", move || {
            engine.heuristic_until(&pairs, &stop)
        })
        .await?
        .map_err(|e| engine_status(&e))?;
        Ok(answers.into_iter().collect())
    }

    async fn get_graph_inner(&self, req: proto::GetGraphRequest) -> Result<proto::Graph, Status> {
        self.check_signature(&req.workspace_signature)?;
        let after = page_start(&req.page_token)?;
        let size = req.page_size as usize;
        let engine = Arc::clone(&self.engine);
        let graph = blocking("GetGraph", move || {
            let signature = engine.workspace().signature().to_string();
            let snapshot = engine.snapshot();
            let (snapshot, next) = if size == 0 {
                (snapshot, None)
            } else {
                snapshot.page(after, size)
            };
            let mut graph = proto::Graph::from_snapshot(snapshot, &signature);
            graph.next_page_token = next.map(page_token).unwrap_or_default();
            let len = graph.encoded_len();
            (graph, len)
        })
        .await?;
        let (graph, len) = graph;
        if len > MAX_ENCODING_MESSAGE_SIZE {
            return Err(Status::resource_exhausted(format!(
                "the graph encodes to {len} bytes ({} nodes, {} edges), over the server's \
                 {MAX_ENCODING_MESSAGE_SIZE}-byte message limit: ask in pages (page_size)",
                graph.nodes.len(),
                graph.edges.len()
            )));
        }
        Ok(graph)
    }

    async fn get_stats_inner(&self) -> Result<proto::Stats, Status> {
        let engine = Arc::clone(&self.engine);
        let stats = blocking("GetStats", move || engine.stats()).await?;
        Ok(stats.into())
    }
}

/// The token of the GetGraph page that starts after node `last`.
fn page_token(last: u32) -> String {
    format!("after-node-{last}")
}

/// Where the GetGraph page of `token` starts: `None` for the first page.
///
/// # Errors
/// INVALID_ARGUMENT for a token this server does not give.
fn page_start(token: &str) -> Result<Option<u32>, Status> {
    if token.is_empty() {
        return Ok(None);
    }
    token
        .strip_prefix("after-node-")
        .and_then(|n| n.parse::<u32>().ok())
        .map(Some)
        .ok_or_else(|| {
            Status::invalid_argument(format!(
                "page_token '{}' is not one this server gives: send the next_page_token of the \
                 page before, or an empty token for the first page",
                crate::echo::echo(token)
            ))
        })
}

#[tonic::async_trait]
impl Reachability for ReachService {
    type BuildGraphStream = ReceiverStream<Result<proto::BuildProgress, Status>>;

    async fn get_workspace(
        &self,
        request: Request<proto::GetWorkspaceRequest>,
    ) -> Result<Response<proto::Workspace>, Status> {
        let peer = request.remote_addr();
        tracing::debug!(method = "GetWorkspace", peer = ?peer, "request");
        self.get_workspace_inner()
            .await
            .map(Response::new)
            .map_err(|s| failed("GetWorkspace", peer, s))
    }

    async fn build_graph(
        &self,
        request: Request<proto::BuildGraphRequest>,
    ) -> Result<Response<Self::BuildGraphStream>, Status> {
        let peer = request.remote_addr();
        tracing::debug!(method = "BuildGraph", peer = ?peer, "request");
        let req = request.into_inner();
        self.check_signature(&req.workspace_signature)
            .map_err(|s| failed("BuildGraph", peer, s))?;
        let (tx, rx) = mpsc::channel(PROGRESS_BUFFER);
        let service = self.clone();
        let target = self.engine.workspace().params().n_nodes;
        tokio::spawn(async move {
            let progress_tx = tx.clone();
            // The engine's own `done` report comes before the graph is saved: send ours after
            // the build returns, so `done = true` is never followed by an error.
            let result = service
                .build(move |p| {
                    if !p.done {
                        // Lossy on purpose: a slow reader must not hold up the build.
                        let _ = progress_tx.try_send(Ok(proto::BuildProgress::from_progress(p)));
                    }
                })
                .await;
            let last = match result {
                Ok(report) => Ok(proto::BuildProgress::finished(&report, target)),
                Err(status) => Err(failed("BuildGraph", peer, status)),
            };
            // The client may have gone; the build finished anyway.
            let _ = tx.send(last).await;
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    async fn query_path(
        &self,
        request: Request<proto::QueryPathRequest>,
    ) -> Result<Response<proto::QueryPathResponse>, Status> {
        let stop = call_stop(&request);
        // Dropped with this future (the client cancelled, or the deadline passed and the guard
        // layer answered): the blocking work sees the cancellation and stops.
        let _cancel = stop.cancel_on_drop();
        let peer = request.remote_addr();
        let req = request.into_inner();
        tracing::debug!(
            method = "QueryPath",
            peer = ?peer,
            start = ?req.start,
            goal = ?req.goal,
            "request"
        );
        self.query_path_inner(req, &stop)
            .await
            .map(Response::new)
            .map_err(|s| failed("QueryPath", peer, s))
    }

    async fn query_heuristic(
        &self,
        request: Request<proto::QueryHeuristicRequest>,
    ) -> Result<Response<proto::QueryHeuristicResponse>, Status> {
        let stop = call_stop(&request);
        // See `query_path`: dropping this future cancels the blocking work.
        let _cancel = stop.cancel_on_drop();
        let peer = request.remote_addr();
        let req = request.into_inner();
        tracing::debug!(
            method = "QueryHeuristic",
            peer = ?peer,
            pairs = req.pairs.len(),
            budget_ms = stop
                .deadline()
                .map(|d| d.saturating_duration_since(Instant::now()).as_millis()),
            "request"
        );
        self.query_heuristic_inner(req, &stop)
            .await
            .map(Response::new)
            .map_err(|s| failed("QueryHeuristic", peer, s))
    }

    async fn get_graph(
        &self,
        request: Request<proto::GetGraphRequest>,
    ) -> Result<Response<proto::Graph>, Status> {
        let peer = request.remote_addr();
        tracing::debug!(method = "GetGraph", peer = ?peer, "request");
        self.get_graph_inner(request.into_inner())
            .await
            .map(Response::new)
            .map_err(|s| failed("GetGraph", peer, s))
    }

    async fn get_stats(
        &self,
        request: Request<proto::GetStatsRequest>,
    ) -> Result<Response<proto::Stats>, Status> {
        let peer = request.remote_addr();
        tracing::debug!(method = "GetStats", peer = ?peer, "request");
        self.get_stats_inner()
            .await
            .map(Response::new)
            .map_err(|s| failed("GetStats", peer, s))
    }
}

/// How [`serve_with`] treats connections, and whether it offers reflection. `Default` gives the
/// documented defaults, which the `reach-server` flags of the same names override.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeOptions {
    /// Most connections open at once; one accepted beyond it is closed at once and logged at
    /// WARN (default 256).
    pub max_connections: usize,
    /// Most concurrent streams (calls) per HTTP/2 connection, `SETTINGS_MAX_CONCURRENT_STREAMS`;
    /// a client queues calls beyond it (default 64).
    pub max_concurrent_streams: u32,
    /// HTTP/2 keepalive: the server pings a connection this often (`None`: never; default
    /// 60 s) ...
    pub http2_keepalive_interval: Option<Duration>,
    /// ... and closes it when a ping is not answered within this (default 20 s).
    pub http2_keepalive_timeout: Duration,
    /// TCP keepalive: idle time before the kernel probes a connection (`None`: off; default
    /// 60 s), so that a peer that vanished without a FIN is noticed.
    pub tcp_keepalive: Option<Duration>,
    /// Serve gRPC reflection (v1 and v1alpha); off by default.
    pub reflection: bool,
    /// TLS: the server's certificate chain and key; `None` serves plaintext (default).
    pub tls: Option<TlsIdentity>,
    /// Bearer tokens every call but health must show ([`crate::auth`]); none by default.
    pub tokens: Tokens,
}

/// A server certificate chain and its private key, PEM (what `--tls-cert` and `--tls-key`
/// name). Its `Debug` never shows the key.
#[derive(Clone, PartialEq, Eq)]
pub struct TlsIdentity {
    /// The certificate chain, PEM, the server's own certificate first.
    pub cert_pem: Vec<u8>,
    /// The private key, PEM.
    pub key_pem: Vec<u8>,
}

impl std::fmt::Debug for TlsIdentity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "TlsIdentity {{ cert_pem: {} bytes, key_pem: .. }}",
            self.cert_pem.len()
        )
    }
}

impl Default for ServeOptions {
    fn default() -> Self {
        ServeOptions {
            max_connections: 256,
            max_concurrent_streams: 64,
            http2_keepalive_interval: Some(Duration::from_secs(60)),
            http2_keepalive_timeout: Duration::from_secs(20),
            tcp_keepalive: Some(Duration::from_secs(60)),
            reflection: false,
            tls: None,
            tokens: Tokens::new(),
        }
    }
}

/// Serves `engine` on `listener` until `shutdown` completes: the Reachability service and
/// health (`grpc.health.v1.Health`), with the default [`ServeOptions`] (no reflection). See
/// [`serve_with`].
///
/// # Errors
/// [`ServeError`] when the transport fails.
pub async fn serve(
    engine: Arc<Engine>,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    let service = ReachService::new(engine).await;
    serve_with(service, listener, &ServeOptions::default(), shutdown).await
}

/// Serves `service` on `listener` with `options` until `shutdown` completes. Then health turns
/// NOT_SERVING, the listener closes, and in-flight requests are drained (for at most
/// [`DRAIN_TIMEOUT`]; connections still open after that are left to the runtime's shutdown).
///
/// # Errors
/// [`ServeError`] when reflection cannot be set up or the transport fails.
pub async fn serve_with(
    service: ReachService,
    listener: tokio::net::TcpListener,
    options: &ServeOptions,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    let (reflection_v1, reflection_v1alpha) = if options.reflection {
        (
            Some(
                tonic_reflection::server::Builder::configure()
                    .register_encoded_file_descriptor_set(proto::FILE_DESCRIPTOR_SET)
                    .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
                    .build_v1()?,
            ),
            Some(
                tonic_reflection::server::Builder::configure()
                    .register_encoded_file_descriptor_set(proto::FILE_DESCRIPTOR_SET)
                    .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
                    .build_v1alpha()?,
            ),
        )
    } else {
        (None, None)
    };
    let local = listener.local_addr().ok();
    // Small request/response pairs: do not let Nagle hold them back.
    let incoming = tonic::transport::server::TcpIncoming::from(listener)
        .with_nodelay(Some(true))
        .with_keepalive(options.tcp_keepalive);
    let incoming = crate::connections::limit_connections(incoming, options.max_connections);

    let (draining_tx, mut draining_rx) = watch::channel(false);
    let health = service.clone();
    let signal = async move {
        shutdown.await;
        health.set_not_serving().await;
        tracing::info!("shutting down: health NOT_SERVING, draining in-flight requests");
        let _ = draining_tx.send(true);
    };

    tracing::debug!(
        addr = ?local,
        ?options,
        "serving {SERVICE_NAME} and health{}",
        if options.reflection { " and reflection" } else { "" }
    );
    let mut builder = tonic::transport::Server::builder();
    if let Some(tls) = &options.tls {
        let identity = tonic::transport::Identity::from_pem(&tls.cert_pem, &tls.key_pem);
        builder =
            builder.tls_config(tonic::transport::ServerTlsConfig::new().identity(identity))?;
    }
    let server = builder
        .max_concurrent_streams(options.max_concurrent_streams)
        .http2_keepalive_interval(options.http2_keepalive_interval)
        .http2_keepalive_timeout(Some(options.http2_keepalive_timeout))
        .layer(crate::metrics::MetricsLayer)
        .layer(AuthLayer::new(options.tokens.clone()))
        .layer(crate::guard::GuardLayer)
        .add_service(service.health_server())
        .add_optional_service(reflection_v1)
        .add_optional_service(reflection_v1alpha)
        .add_service(service.into_server())
        .serve_with_incoming_shutdown(incoming, signal);
    tokio::pin!(server);
    let drain_expired = async move {
        if draining_rx.wait_for(|d| *d).await.is_err() {
            std::future::pending::<()>().await;
        }
        tokio::time::sleep(DRAIN_TIMEOUT).await;
    };
    tokio::select! {
        result = &mut server => result?,
        () = drain_expired => tracing::warn!(
            "requests still in flight {} s after shutdown started (streams such as health \
             Watch never end on their own); closing anyway",
            DRAIN_TIMEOUT.as_secs()
        ),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grpc_timeout_values_parse() {
        assert_eq!(parse_grpc_timeout("100m"), Some(Duration::from_millis(100)));
        assert_eq!(parse_grpc_timeout("5S"), Some(Duration::from_secs(5)));
        assert_eq!(parse_grpc_timeout("2M"), Some(Duration::from_secs(120)));
        assert_eq!(parse_grpc_timeout("1H"), Some(Duration::from_secs(3600)));
        assert_eq!(parse_grpc_timeout("250u"), Some(Duration::from_micros(250)));
        assert_eq!(
            parse_grpc_timeout("99999999n"),
            Some(Duration::from_nanos(99_999_999))
        );
        for bad in [
            "",
            "m",
            "100",
            "123456789m",
            "10x",
            "-1S",
            "1.5S",
            "1 S",
            "10é",
        ] {
            assert_eq!(parse_grpc_timeout(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn errors_map_to_codes() {
        let code = |e: EngineError| engine_status(&e).code();
        let nan = QueryError::NotFinite {
            field: "pairs[3].goal".into(),
            point: [f64::NAN, 0.0, 0.0],
        };
        let s = engine_status(&EngineError::Query(nan));
        assert_eq!(s.code(), tonic::Code::InvalidArgument);
        assert!(s.message().contains("pairs[3].goal"), "{}", s.message());
        assert_eq!(
            code(EngineError::Query(QueryError::NoPath {
                reason: "x".into()
            })),
            tonic::Code::NotFound
        );
        assert_eq!(
            code(EngineError::Query(QueryError::Unreachable {
                field: "start".into(),
                reason: "too far".into()
            })),
            tonic::Code::NotFound
        );
        let s = engine_status(&EngineError::Query(QueryError::NotBuilt));
        assert_eq!(s.code(), tonic::Code::FailedPrecondition);
        assert_eq!(s.message(), "graph not built: call BuildGraph");
        assert_eq!(
            code(EngineError::Deadline { done: 1, total: 2 }),
            tonic::Code::DeadlineExceeded
        );
        assert_eq!(
            code(EngineError::Cancelled { done: 1, total: 2 }),
            tonic::Code::Cancelled
        );
        for (why, want) in [
            (Stopped::Cancelled, tonic::Code::Cancelled),
            (Stopped::DeadlineExceeded, tonic::Code::DeadlineExceeded),
        ] {
            let s = engine_status(&EngineError::Query(QueryError::Stopped(why)));
            assert_eq!(s.code(), want, "{why:?}");
            assert!(s.message().contains(&why.to_string()), "{}", s.message());
        }
        let locked = reach_core::store::StoreError::Locked {
            path: "/db".into(),
            message: "the database is locked by another process".into(),
        };
        assert_eq!(code(EngineError::Store(locked)), tonic::Code::Unavailable);
        let other = reach_core::store::StoreError::Backend {
            path: "/db".into(),
            message: "disk full".into(),
        };
        assert_eq!(code(EngineError::Store(other)), tonic::Code::Internal);
        // A message that mentions a lock does not make a backend failure UNAVAILABLE.
        let worded = reach_core::store::StoreError::Backend {
            path: "/db".into(),
            message: "write failed: the file is locked read-only".into(),
        };
        assert_eq!(code(EngineError::Store(worded)), tonic::Code::Internal);
    }

    #[tokio::test]
    async fn a_panicking_handler_is_internal() {
        let r: Result<(), Status> = blocking("Test", || panic!("boom")).await;
        let s = r.expect_err("a panic is an error");
        assert_eq!(s.code(), tonic::Code::Internal);
        assert!(s.message().contains("boom"), "{}", s.message());
    }
}
