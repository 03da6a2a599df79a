//! The planner's view of the reachability graph: heuristic costs between end-effector positions
//! (level 1) and waypoint paths (level 3), behind one trait with two adapters.
//!
//! - [`InProcess`]: the reach-server engine (graph + solution library) inside the planner; the
//!   default, no socket.
//! - [`Grpc`]: a running `reach-server`, over its `rlgp.reach.v1.Reachability` API.
//!
//! Both answer the same questions the same way: the in-process adapter is the same code the
//! server runs.

use std::sync::Arc;
use std::time::Duration;

use nalgebra::Point3;
use reach_api::proto::reachability_client::ReachabilityClient;
use reach_api::proto::{self, PointPair};
use reach_core::engine::{Engine, EngineError};
use reach_core::stop::Stop;

/// A reachability cost: the graph's path cost (Eq. 3 summed along the path), or `+inf` with
/// the reason when no path exists; whether it came from the library, and whether both points
/// can be reached at all. The engine's own answer type, so in-process and gRPC answers are one.
pub use reach_core::engine::HeuristicAnswer as Reach;

/// A waypoint path between two end-effector positions.
#[derive(Debug, Clone, PartialEq)]
pub struct Waypoints {
    /// Configurations from start to goal (base first).
    pub configurations: Vec<Vec<f64>>,
    /// End-effector position of each.
    pub positions: Vec<[f64; 3]>,
    /// Path cost.
    pub cost: f64,
    /// Whether the answer came from the solution library.
    pub from_library: bool,
}

/// Why the oracle could not answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum OracleError {
    /// The question was malformed (NaN, outside the graph's box): a planner bug or bad scenario.
    #[error("bad reachability question: {0}")]
    BadQuestion(String),
    /// No collision-free path, or an unreachable point.
    #[error("{0}")]
    NoPath(String),
    /// The graph or the server is not usable (not built, unreachable, wrong workspace).
    #[error("reachability service: {0}")]
    Service(String),
}

/// Heuristic costs and waypoints from a reachability graph.
pub trait ReachOracle: std::fmt::Debug {
    /// Signature of the workspace the graph was built for.
    fn signature(&self) -> String;

    /// Costs of many pairs in one batch, in order.
    ///
    /// # Errors
    /// [`OracleError`] when the batch as a whole cannot be answered.
    fn heuristic(&self, pairs: &[(Point3<f64>, Point3<f64>)]) -> Result<Vec<Reach>, OracleError>;

    /// The graph's path from `start` to `goal`.
    ///
    /// # Errors
    /// [`OracleError::NoPath`] when there is none.
    fn waypoints(&self, start: &Point3<f64>, goal: &Point3<f64>) -> Result<Waypoints, OracleError>;

    /// The graph's path between two given configurations (solved keyframes) whose end
    /// effectors are at `start` and `goal`: the ends are joined to the graph as they are.
    ///
    /// # Errors
    /// [`OracleError::BadQuestion`] for an unusable configuration, [`OracleError::NoPath`].
    fn anchored_waypoints(
        &self,
        start: (&Point3<f64>, &[f64]),
        goal: (&Point3<f64>, &[f64]),
    ) -> Result<Waypoints, OracleError>;
}

/// The engine inside the planner.
#[derive(Debug, Clone)]
pub struct InProcess {
    engine: Arc<Engine>,
}

impl InProcess {
    /// Wraps an engine whose graph is built.
    pub fn new(engine: Arc<Engine>) -> InProcess {
        InProcess { engine }
    }

    /// The engine.
    pub fn engine(&self) -> &Arc<Engine> {
        &self.engine
    }
}

fn engine_error(e: EngineError) -> OracleError {
    match e {
        EngineError::Query(q) => match q {
            reach_core::graph::QueryError::NotFinite { .. }
            | reach_core::graph::QueryError::OutOfBounds { .. }
            | reach_core::graph::QueryError::BadConfiguration { .. } => {
                OracleError::BadQuestion(q.to_string())
            }
            reach_core::graph::QueryError::NotBuilt => OracleError::Service(q.to_string()),
            other => OracleError::NoPath(other.to_string()),
        },
        other => OracleError::Service(other.to_string()),
    }
}

/// The path's configurations, positions, cost and source (its repairs are the server's own).
impl From<reach_core::engine::PathResult> for Waypoints {
    fn from(r: reach_core::engine::PathResult) -> Waypoints {
        let reach_core::engine::PathResult {
            path,
            positions,
            cost,
            from_library,
            repairs: _,
        } = r;
        Waypoints {
            configurations: path,
            positions,
            cost,
            from_library,
        }
    }
}

impl ReachOracle for InProcess {
    fn signature(&self) -> String {
        self.engine.workspace().signature().to_string()
    }

    fn heuristic(&self, pairs: &[(Point3<f64>, Point3<f64>)]) -> Result<Vec<Reach>, OracleError> {
        self.engine.heuristic(pairs, None).map_err(engine_error)
    }

    fn waypoints(&self, start: &Point3<f64>, goal: &Point3<f64>) -> Result<Waypoints, OracleError> {
        let r = self.engine.query_path(start, goal).map_err(engine_error)?;
        Ok(Waypoints::from(r))
    }

    fn anchored_waypoints(
        &self,
        start: (&Point3<f64>, &[f64]),
        goal: (&Point3<f64>, &[f64]),
    ) -> Result<Waypoints, OracleError> {
        let r = self
            .engine
            .query_path_anchored(start.0, goal.0, Some(start.1), Some(goal.1), &Stop::never())
            .map_err(engine_error)?;
        Ok(Waypoints::from(r))
    }
}

/// A running reach-server. Holds its own single-threaded tokio runtime, so the planner stays
/// synchronous.
#[derive(Debug)]
pub struct Grpc {
    runtime: tokio::runtime::Runtime,
    client: ReachabilityClient<tonic::transport::Channel>,
    signature: String,
    timeout: Duration,
    /// `Bearer <token>`, sent with every call when the server wants a token.
    authorization: Option<tonic::metadata::MetadataValue<tonic::metadata::Ascii>>,
}

/// Environment variable with the token `lgp` sends to a reach-server.
pub const TOKEN_ENV: &str = "RLGP_TOKEN";
/// Environment variable naming a PEM file of the CA that signed a TLS server's certificate
/// (without it, `https://` trusts the system's roots).
pub const TLS_CA_ENV: &str = "RLGP_TLS_CA";

/// How to reach a server beyond its address: TLS trust and a token.
#[derive(Clone, Default)]
pub struct ConnectOptions {
    /// PEM of the CA that signed the server's certificate (`https://` only).
    pub tls_ca: Option<Vec<u8>>,
    /// The bearer token to send.
    pub token: Option<String>,
}

impl std::fmt::Debug for ConnectOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "ConnectOptions {{ tls_ca: {}, token: {} }}",
            if self.tls_ca.is_some() {
                "given"
            } else {
                "none"
            },
            if self.token.is_some() {
                "given"
            } else {
                "none"
            }
        )
    }
}

impl ConnectOptions {
    /// From [`TLS_CA_ENV`] and [`TOKEN_ENV`] (unset or empty: none).
    ///
    /// # Errors
    /// [`OracleError::Service`] when the CA file cannot be read.
    pub fn from_env() -> Result<ConnectOptions, OracleError> {
        let var = |name: &str| std::env::var(name).ok().filter(|v| !v.is_empty());
        let tls_ca = match var(TLS_CA_ENV) {
            Some(path) => Some(std::fs::read(&path).map_err(|e| {
                OracleError::Service(format!("cannot read {TLS_CA_ENV}={path}: {e}"))
            })?),
            None => None,
        };
        Ok(ConnectOptions {
            tls_ca,
            token: var(TOKEN_ENV),
        })
    }
}

impl Grpc {
    /// Connects to `url` (e.g. `127.0.0.1:50051`, `http://...` or `https://...`) with the TLS
    /// trust and token of the environment ([`ConnectOptions::from_env`]), checks that the
    /// server's graph is built and, when `expected_signature` is given, that it serves that
    /// workspace.
    ///
    /// # Errors
    /// [`OracleError::Service`] saying what went wrong and what to do.
    pub fn connect(url: &str, expected_signature: Option<&str>) -> Result<Grpc, OracleError> {
        Grpc::connect_with(url, expected_signature, &ConnectOptions::from_env()?)
    }

    /// [`Grpc::connect`] with `options` instead of the environment's.
    ///
    /// # Errors
    /// As [`Grpc::connect`].
    pub fn connect_with(
        url: &str,
        expected_signature: Option<&str>,
        options: &ConnectOptions,
    ) -> Result<Grpc, OracleError> {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| OracleError::Service(format!("cannot start the gRPC runtime: {e}")))?;
        let uri = server_uri(url)?;
        let tls = uri.starts_with("https://");
        let mut endpoint = tonic::transport::Endpoint::from_shared(uri)
            .map_err(|e| OracleError::Service(format!("bad server address '{url}': {e}")))?
            .connect_timeout(Duration::from_secs(5));
        if tls {
            let mut config = tonic::transport::ClientTlsConfig::new();
            config = match &options.tls_ca {
                Some(ca) => config.ca_certificate(tonic::transport::Certificate::from_pem(ca)),
                None => config.with_enabled_roots(),
            };
            endpoint = endpoint
                .tls_config(config)
                .map_err(|e| OracleError::Service(format!("TLS settings for '{url}': {e}")))?;
        } else if options.tls_ca.is_some() {
            return Err(OracleError::Service(format!(
                "{TLS_CA_ENV} is set but '{url}' is not https://: write https://HOST:PORT"
            )));
        }
        let authorization = match &options.token {
            Some(t) => Some(
                format!("Bearer {t}")
                    .parse::<tonic::metadata::MetadataValue<_>>()
                    .map_err(|_| {
                        OracleError::Service(format!(
                            "{TOKEN_ENV} holds characters a header cannot carry"
                        ))
                    })?,
            ),
            None => None,
        };
        let channel = runtime.block_on(endpoint.connect()).map_err(|e| {
            OracleError::Service(format!(
                "cannot reach the reach-server at {url}: {e}; is it running (reach-server \
                 --scenario ... --listen ...)?"
            ))
        })?;
        let mut client = ReachabilityClient::new(channel)
            .max_decoding_message_size(64 << 20)
            .max_encoding_message_size(16 << 20);
        let mut request = tonic::Request::new(proto::GetWorkspaceRequest {});
        if let Some(a) = &authorization {
            request.metadata_mut().insert("authorization", a.clone());
        }
        let ws = runtime
            .block_on(client.get_workspace(request))
            .map_err(|s| {
                OracleError::Service(format!("GetWorkspace: {:?}: {}", s.code(), s.message()))
            })?
            .into_inner();
        if let Some(expected) = expected_signature
            && expected != ws.signature
        {
            return Err(OracleError::Service(format!(
                "the server at {url} serves workspace {} (scene '{}'), but this scenario's is \
                 {expected}: start the server with the same scenario file",
                ws.signature, ws.scene
            )));
        }
        if !ws.built {
            return Err(OracleError::Service(format!(
                "the server at {url} has not built its graph yet: wait for it or call BuildGraph"
            )));
        }
        Ok(Grpc {
            runtime,
            client,
            signature: ws.signature,
            timeout: Duration::from_secs(60),
            authorization,
        })
    }

    /// `message` as a call with this client's timeout and token.
    fn request<T>(&self, message: T) -> tonic::Request<T> {
        let mut request = tonic::Request::new(message);
        request.set_timeout(self.timeout);
        if let Some(a) = &self.authorization {
            request.metadata_mut().insert("authorization", a.clone());
        }
        request
    }
}

/// What a status from the server means to the planner: a bad question (ours to fix), no path
/// (an answer), or a service that cannot answer now (every other code, named).
fn status_error(s: &tonic::Status) -> OracleError {
    use tonic::Code;
    match s.code() {
        Code::InvalidArgument => OracleError::BadQuestion(s.message().to_string()),
        Code::NotFound => OracleError::NoPath(s.message().to_string()),
        Code::Ok
        | Code::Cancelled
        | Code::Unknown
        | Code::DeadlineExceeded
        | Code::AlreadyExists
        | Code::PermissionDenied
        | Code::ResourceExhausted
        | Code::OutOfRange
        | Code::FailedPrecondition
        | Code::Aborted
        | Code::Unimplemented
        | Code::Internal
        | Code::Unavailable
        | Code::DataLoss
        | Code::Unauthenticated => OracleError::Service(format!("{:?}: {}", s.code(), s.message())),
    }
}

/// The URI of a reach-server address as users write it: `HOST:PORT` (what the server prints
/// after `listening on`), `http://HOST:PORT`, or `https://HOST:PORT` for a server with TLS.
///
/// # Errors
/// An empty address, one with spaces, or another scheme, each with what to write instead.
pub fn server_uri(address: &str) -> Result<String, OracleError> {
    let a = address.trim();
    let bad = |why: &str| {
        OracleError::Service(format!(
            "bad server address '{address}': {why}; write HOST:PORT as the server prints it \
             (e.g. 127.0.0.1:50051), http://HOST:PORT or https://HOST:PORT"
        ))
    };
    if a.is_empty() {
        return Err(bad("it is empty"));
    }
    if a.chars().any(char::is_whitespace) {
        return Err(bad("it has a space in it"));
    }
    if a.starts_with("http://") || a.starts_with("https://") {
        return Ok(a.to_string());
    }
    if a.contains("://") {
        return Err(bad("the schemes are http:// and https:// (TLS)"));
    }
    Ok(format!("http://{a}"))
}

impl ReachOracle for Grpc {
    fn signature(&self) -> String {
        self.signature.clone()
    }

    fn heuristic(&self, pairs: &[(Point3<f64>, Point3<f64>)]) -> Result<Vec<Reach>, OracleError> {
        let request = self.request(proto::QueryHeuristicRequest {
            workspace_signature: self.signature.clone(),
            pairs: pairs
                .iter()
                .map(|(s, g)| PointPair {
                    start: Some((*s).into()),
                    goal: Some((*g).into()),
                })
                .collect(),
        });
        let mut client = self.client.clone();
        let r = self
            .runtime
            .block_on(client.query_heuristic(request))
            .map_err(|s| status_error(&s))?
            .into_inner();
        r.answers(pairs.len())
            .map_err(|e| OracleError::Service(e.to_string()))
    }

    fn waypoints(&self, start: &Point3<f64>, goal: &Point3<f64>) -> Result<Waypoints, OracleError> {
        self.path(proto::QueryPathRequest {
            workspace_signature: self.signature.clone(),
            start: Some((*start).into()),
            goal: Some((*goal).into()),
            start_configuration: None,
            goal_configuration: None,
        })
    }

    fn anchored_waypoints(
        &self,
        start: (&Point3<f64>, &[f64]),
        goal: (&Point3<f64>, &[f64]),
    ) -> Result<Waypoints, OracleError> {
        self.path(proto::QueryPathRequest {
            workspace_signature: self.signature.clone(),
            start: Some((*start.0).into()),
            goal: Some((*goal.0).into()),
            start_configuration: Some(proto::Configuration {
                q: start.1.to_vec(),
            }),
            goal_configuration: Some(proto::Configuration { q: goal.1.to_vec() }),
        })
    }
}

/// Nodes per GetGraph page (with their edges about 1 MiB, a quarter of a client's default
/// message limit).
const GRAPH_PAGE_NODES: u32 = 2_000;

impl Grpc {
    /// The server's whole graph (GetGraph, page by page), as a snapshot.
    ///
    /// # Errors
    /// The RPC's failure, or [`OracleError::Service`] naming what is malformed in the reply.
    pub fn graph(&self) -> Result<reach_core::graph::GraphSnapshot, OracleError> {
        let mut whole = proto::Graph::default();
        let mut token = String::new();
        loop {
            let request = self.request(proto::GetGraphRequest {
                workspace_signature: self.signature.clone(),
                page_size: GRAPH_PAGE_NODES,
                page_token: std::mem::take(&mut token),
            });
            let mut client = self.client.clone();
            let page = self
                .runtime
                .block_on(client.get_graph(request))
                .map_err(|s| status_error(&s))?
                .into_inner();
            whole.nodes.extend(page.nodes);
            whole.edges.extend(page.edges);
            whole.removed_edges.extend(page.removed_edges);
            whole.workspace_signature = page.workspace_signature;
            whole.built = page.built;
            if page.next_page_token.is_empty() {
                break;
            }
            token = page.next_page_token;
        }
        reach_core::graph::GraphSnapshot::try_from(whole)
            .map_err(|e| OracleError::Service(format!("GetGraph: {e}")))
    }

    fn path(&self, req: proto::QueryPathRequest) -> Result<Waypoints, OracleError> {
        let request = self.request(req);
        let mut client = self.client.clone();
        let r = self
            .runtime
            .block_on(client.query_path(request))
            .map_err(|s| status_error(&s))?
            .into_inner();
        let r = reach_core::engine::PathResult::try_from(r)
            .map_err(|e| OracleError::Service(e.to_string()))?;
        Ok(Waypoints::from(r))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn server_addresses_take_the_printed_and_the_url_form() {
        assert_eq!(
            server_uri("127.0.0.1:50051").unwrap(),
            "http://127.0.0.1:50051"
        );
        assert_eq!(
            server_uri(" http://localhost:7 ").unwrap(),
            "http://localhost:7"
        );
        assert_eq!(
            server_uri("https://reach.lab:443").unwrap(),
            "https://reach.lab:443"
        );
        for (bad, why) in [
            ("", "empty"),
            ("127.0.0.1: 5", "space"),
            ("grpc://127.0.0.1:5", "scheme"),
        ] {
            let e = server_uri(bad).unwrap_err().to_string();
            assert!(e.contains(why) && e.contains("HOST:PORT"), "{bad}: {e}");
        }
    }
}
