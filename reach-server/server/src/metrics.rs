//! Prometheus metrics on a port of their own (`--metrics-listen`): what the server did, in
//! counts and latencies, never what it was asked.
//!
//! The values are recorded through the `metrics` facade wherever they happen (a no-op until
//! [`install`] sets the Prometheus recorder): [`MetricsLayer`] round every RPC (latency by RPC
//! and status code, calls in flight), the service (QueryPath latency by where the answer came
//! from), the connection cap and the guard (refusals by limit); [`record_engine`] copies the
//! engine's counters and sizes once a second. [`serve_metrics`] answers every HTTP GET with the
//! text exposition format.
//!
//! | metric | kind | labels |
//! |---|---|---|
//! | `rlgp_rpc_duration_seconds` | histogram | `rpc`, `code` (gRPC status name) |
//! | `rlgp_rpc_in_flight` | gauge | `rpc` |
//! | `rlgp_query_path_duration_seconds` | histogram | `answer` (`library`, `graph`) |
//! | `rlgp_refused_total` | counter | `limit` (`connections`, `message_size`, `deadline`) |
//! | `rlgp_queries_total`, `rlgp_library_hits_total`, `rlgp_query_failures_total` | counter | |
//! | `rlgp_library_paths`, `rlgp_graph_nodes`, `rlgp_graph_edges` | gauge | |
//! | `rlgp_graph_edges_checked_total`, `rlgp_graph_edges_removed_total` (repairs), `rlgp_graph_nodes_enhanced_total`, `rlgp_graph_nodes_evicted_total`, `rlgp_library_paths_evicted_total` | counter | |
//! | `rlgp_serving` | gauge | 1 when health is SERVING |

use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Instant;

use bytes::Bytes;
use http_body_util::Full;
use metrics_exporter_prometheus::{PrometheusBuilder, PrometheusHandle};
use reach_core::engine::EngineStats;
use tonic::codegen::http;

/// Histogram buckets, seconds: 50 us (a library answer) to 30 s (a large heuristic batch).
const BUCKETS: [f64; 16] = [
    5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3, 2.5e-3, 5e-3, 1e-2, 2.5e-2, 5e-2, 0.1, 0.25, 0.5, 1.0, 5.0,
    30.0,
];

/// Why metrics cannot be served.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MetricsError {
    /// The recorder could not be set up (another one is installed).
    #[error("cannot set up metrics: {0}")]
    Recorder(String),
}

/// Installs the Prometheus recorder for this process and returns the handle that renders it.
///
/// # Errors
/// [`MetricsError::Recorder`] when a recorder is already installed.
pub fn install() -> Result<PrometheusHandle, MetricsError> {
    PrometheusBuilder::new()
        .set_buckets(&BUCKETS)
        .map_err(|e| MetricsError::Recorder(e.to_string()))?
        .install_recorder()
        .map_err(|e| MetricsError::Recorder(e.to_string()))
}

/// Serves `handle`'s text exposition on `listener` (any path; HTTP/1.1) until `shutdown`.
pub async fn serve_metrics(
    listener: tokio::net::TcpListener,
    handle: PrometheusHandle,
    shutdown: impl Future<Output = ()> + Send,
) {
    tokio::pin!(shutdown);
    loop {
        let accepted = tokio::select! {
            () = &mut shutdown => return,
            a = listener.accept() => a,
        };
        let stream = match accepted {
            Ok((stream, _)) => stream,
            Err(e) => {
                tracing::debug!("metrics: accept failed: {e}");
                continue;
            }
        };
        let handle = handle.clone();
        tokio::spawn(async move {
            let service = hyper::service::service_fn(move |req: http::Request<_>| {
                let handle = handle.clone();
                async move { Ok::<_, std::convert::Infallible>(answer(&req, &handle)) }
            });
            let io = hyper_util::rt::TokioIo::new(stream);
            if let Err(e) = hyper::server::conn::http1::Builder::new()
                .serve_connection(io, service)
                .await
            {
                tracing::debug!("metrics: connection failed: {e}");
            }
        });
    }
}

/// The answer to one metrics request: the exposition for a GET, 405 otherwise.
fn answer<B>(req: &http::Request<B>, handle: &PrometheusHandle) -> http::Response<Full<Bytes>> {
    let mut response = if req.method() == http::Method::GET {
        handle.run_upkeep();
        http::Response::new(Full::new(Bytes::from(handle.render())))
    } else {
        let mut r = http::Response::new(Full::new(Bytes::from_static(b"GET only\n")));
        *r.status_mut() = http::StatusCode::METHOD_NOT_ALLOWED;
        r
    };
    response.headers_mut().insert(
        http::header::CONTENT_TYPE,
        http::HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
    );
    response
}

/// Copies the engine's counters and sizes (and whether health is SERVING) into the metrics.
pub fn record_engine(stats: &EngineStats, library_paths: Option<usize>, serving: bool) {
    metrics::counter!("rlgp_queries_total").absolute(stats.queries);
    metrics::counter!("rlgp_library_hits_total").absolute(stats.library_hits);
    metrics::counter!("rlgp_query_failures_total").absolute(stats.failures);
    metrics::counter!("rlgp_graph_edges_checked_total").absolute(stats.graph.edges_checked);
    metrics::counter!("rlgp_graph_edges_removed_total").absolute(stats.graph.edges_removed);
    metrics::counter!("rlgp_graph_nodes_enhanced_total").absolute(stats.graph.nodes_enhanced);
    metrics::counter!("rlgp_graph_nodes_evicted_total").absolute(stats.graph.nodes_evicted);
    metrics::counter!("rlgp_library_paths_evicted_total").absolute(stats.library_evicted);
    metrics::gauge!("rlgp_graph_nodes").set(stats.nodes as f64);
    metrics::gauge!("rlgp_graph_edges").set(stats.edges as f64);
    if let Some(n) = library_paths {
        metrics::gauge!("rlgp_library_paths").set(n as f64);
    }
    metrics::gauge!("rlgp_serving").set(if serving { 1.0 } else { 0.0 });
}

/// Counts a request refused by a limit (`connections`, `message_size`, `deadline`).
pub fn refused(limit: &'static str) {
    metrics::counter!("rlgp_refused_total", "limit" => limit).increment(1);
}

/// Records how long a QueryPath took, by where its answer came from (`library`, `graph`).
pub fn query_path_answered(answer: &'static str, started: Instant) {
    metrics::histogram!("rlgp_query_path_duration_seconds", "answer" => answer)
        .record(started.elapsed().as_secs_f64());
}

/// The RPC's short name from its path (`/rlgp.reach.v1.Reachability/QueryPath` ->
/// `QueryPath`); `other` for a path that is not a method of a known service, so that a
/// client cannot mint labels.
fn rpc_name(path: &str) -> &'static str {
    const KNOWN: [&str; 10] = [
        "GetWorkspace",
        "BuildGraph",
        "QueryPath",
        "QueryHeuristic",
        "GetGraph",
        "GetStats",
        "Check",
        "Watch",
        "ServerReflectionInfo",
        "List",
    ];
    let method = path.rsplit('/').next().unwrap_or_default();
    KNOWN
        .iter()
        .find(|k| **k == method)
        .copied()
        .unwrap_or("other")
}

/// The gRPC status name of a response's headers (`OK` when it carries none: the status then
/// comes in the trailers of a successful call).
fn code_name(headers: &http::HeaderMap) -> &'static str {
    let code = headers.get("grpc-status").map_or(tonic::Code::Ok, |v| {
        v.to_str()
            .ok()
            .and_then(|v| v.parse::<i32>().ok())
            .map_or(tonic::Code::Unknown, tonic::Code::from_i32)
    });
    match code {
        tonic::Code::Ok => "OK",
        tonic::Code::Cancelled => "CANCELLED",
        tonic::Code::Unknown => "UNKNOWN",
        tonic::Code::InvalidArgument => "INVALID_ARGUMENT",
        tonic::Code::DeadlineExceeded => "DEADLINE_EXCEEDED",
        tonic::Code::NotFound => "NOT_FOUND",
        tonic::Code::AlreadyExists => "ALREADY_EXISTS",
        tonic::Code::PermissionDenied => "PERMISSION_DENIED",
        tonic::Code::ResourceExhausted => "RESOURCE_EXHAUSTED",
        tonic::Code::FailedPrecondition => "FAILED_PRECONDITION",
        tonic::Code::Aborted => "ABORTED",
        tonic::Code::OutOfRange => "OUT_OF_RANGE",
        tonic::Code::Unimplemented => "UNIMPLEMENTED",
        tonic::Code::Internal => "INTERNAL",
        tonic::Code::Unavailable => "UNAVAILABLE",
        tonic::Code::DataLoss => "DATA_LOSS",
        tonic::Code::Unauthenticated => "UNAUTHENTICATED",
    }
}

/// The layer: [`Metered`] round a service.
#[derive(Debug, Clone, Copy, Default)]
pub struct MetricsLayer;

impl<S> tower::Layer<S> for MetricsLayer {
    type Service = Metered<S>;

    fn layer(&self, inner: S) -> Metered<S> {
        Metered { inner }
    }
}

/// Records every call's latency (by RPC and status code) and the calls in flight.
#[derive(Debug, Clone)]
pub struct Metered<S> {
    inner: S,
}

/// Lowers the in-flight gauge when the call ends, however it ends (answered, dropped).
struct InFlight(&'static str);

impl InFlight {
    fn start(rpc: &'static str) -> InFlight {
        metrics::gauge!("rlgp_rpc_in_flight", "rpc" => rpc).increment(1.0);
        InFlight(rpc)
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        metrics::gauge!("rlgp_rpc_in_flight", "rpc" => self.0).decrement(1.0);
    }
}

impl<S, ReqBody, ResBody> tower::Service<http::Request<ReqBody>> for Metered<S>
where
    S: tower::Service<http::Request<ReqBody>, Response = http::Response<ResBody>>,
    S::Future: Send + 'static,
    S::Error: Send + 'static,
    ResBody: Send + 'static,
{
    type Response = http::Response<ResBody>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: http::Request<ReqBody>) -> Self::Future {
        let rpc = rpc_name(request.uri().path());
        let started = Instant::now();
        let in_flight = InFlight::start(rpc);
        let answer = self.inner.call(request);
        Box::pin(async move {
            let answered = answer.await;
            let code = match &answered {
                Ok(response) => code_name(response.headers()),
                Err(_) => "UNKNOWN",
            };
            metrics::histogram!("rlgp_rpc_duration_seconds", "rpc" => rpc, "code" => code)
                .record(started.elapsed().as_secs_f64());
            drop(in_flight);
            answered
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rpc_names_are_the_known_methods_only() {
        assert_eq!(
            rpc_name("/rlgp.reach.v1.Reachability/QueryPath"),
            "QueryPath"
        );
        assert_eq!(rpc_name("/grpc.health.v1.Health/Check"), "Check");
        assert_eq!(rpc_name("/x.Y/MadeUpByAClient"), "other");
        assert_eq!(rpc_name(""), "other");
    }

    #[test]
    fn codes_come_from_the_headers() {
        let mut h = http::HeaderMap::new();
        assert_eq!(code_name(&h), "OK");
        h.insert("grpc-status", http::HeaderValue::from_static("16"));
        assert_eq!(code_name(&h), "UNAUTHENTICATED");
        h.insert("grpc-status", http::HeaderValue::from_static("8"));
        assert_eq!(code_name(&h), "RESOURCE_EXHAUSTED");
        h.insert("grpc-status", http::HeaderValue::from_static("junk"));
        assert_eq!(code_name(&h), "UNKNOWN");
    }
}
