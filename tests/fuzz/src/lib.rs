//! What the fuzzers feed: each input parser and wire check of the project behind one function
//! of bytes. Each function must return, whatever the bytes; a panic, an overflow or a hang is
//! the bug a fuzzer finds. Where an input is refused, the error must say something (a message
//! that is not empty), since every refusal reaches a user as text.
//!
//! `cargo test -p rlgp-fuzz-targets` replays the committed corpus (`corpus/<target>/`) through
//! these functions on stable; `cargo +nightly fuzz run <target>` in `fuzz/` explores further.

use std::fmt::Display;

/// A fuzz target: any bytes in, nothing out; it panics only on a bug.
pub type Target = fn(&[u8]);

/// The targets, by the corpus folder and fuzz target name each uses.
pub const TARGETS: [(&str, Target); 7] = [
    ("scene", scene),
    ("urdf", urdf),
    ("pddl", pddl),
    ("rai", rai),
    ("graph_params", graph_params),
    ("wire", wire),
    ("requests", requests),
];

/// An error that reaches a user must say what is wrong.
fn said(e: impl Display) {
    assert!(
        !e.to_string().trim().is_empty(),
        "an error without a message"
    );
}

/// The bytes as text: the parsers take UTF-8 (files that are not are refused before them).
fn text(data: &[u8]) -> Option<&str> {
    std::str::from_utf8(data).ok()
}

/// A scenario or scene file (`robots::Scene::from_toml_str`).
pub fn scene(data: &[u8]) {
    if let Some(t) = text(data)
        && let Err(e) = robots::Scene::from_toml_str(t, "fuzz.toml")
    {
        said(e);
    }
}

/// A URDF robot description (`RobotModel::from_urdf_str`; the end effector named by the first
/// line when it starts with `#ee `, else `hand`).
pub fn urdf(data: &[u8]) {
    let Some(t) = text(data) else { return };
    let (ee, body) = match t.strip_prefix("#ee ").and_then(|r| r.split_once('\n')) {
        Some((ee, body)) => (ee.trim(), body),
        None => ("hand", t),
    };
    if let Err(e) = robots::RobotModel::from_urdf_str(body, ee) {
        said(e);
    }
}

/// A PDDL domain, then a problem over it: the input holds both, split at the first line that is
/// `;; problem` (a domain alone when there is none).
pub fn pddl(data: &[u8]) {
    let Some(t) = text(data) else { return };
    let (domain, problem) = match t.split_once("\n;; problem\n") {
        Some((d, p)) => (d, Some(p)),
        None => (t, None),
    };
    match lgp::pddl::parse_domain(domain, "fuzz-domain.pddl") {
        Err(e) => said(e),
        Ok(d) => {
            if let Some(p) = problem {
                match lgp::pddl::parse_problem(p, "fuzz-problem.pddl", &d) {
                    Err(e) => said(e),
                    Ok(p) => {
                        if let Err(e) = lgp::pddl::ground(&d, &p) {
                            said(e);
                        }
                    }
                }
            }
        }
    }
}

/// A rai `.g` file, imported into a scenario (`lgp_rai::import_str`).
pub fn rai(data: &[u8]) {
    if let Some(t) = text(data)
        && let Err(e) = lgp_rai::import_str(t, "fuzz.g", &lgp_rai::ImportOptions::new("fuzz"))
    {
        said(e);
    }
}

/// A scenario's `[graph]` table: parsed, then validated (a range for every number, so that no
/// value can hang a build or a query).
pub fn graph_params(data: &[u8]) {
    let Some(t) = text(data) else { return };
    match toml::from_str::<reach_core::GraphParams>(t) {
        Err(e) => said(e),
        Ok(p) => {
            if let Err(e) = p.validate() {
                said(e);
            }
        }
    }
}

/// What arrives over the wire: a `Graph` message (GetGraph's answer, which tools read back)
/// decoded and converted to a graph snapshot with every field checked, and a `grpc-timeout`
/// header value parsed (the first line of the input).
pub fn wire(data: &[u8]) {
    use prost::Message as _;
    if let Some(line) = text(data).and_then(|t| t.lines().next()) {
        // Any value: a bound duration or none, never a panic or an overflow.
        let _ = reach_server::service::parse_grpc_timeout(line);
    }
    if let Ok(graph) = reach_api::proto::Graph::decode(data)
        && let Err(e) = reach_core::graph::GraphSnapshot::try_from(graph)
    {
        said(e);
    }
}

/// The service's request validation: the first byte picks the call (QueryPath,
/// QueryHeuristic, GetGraph), the rest is decoded as its request message and handed to the
/// real `ReachService` over an engine whose graph is not built, so that every check runs
/// (signature, points present, finite and in the box, pair count, page token) and a valid
/// request ends at "graph not built" without graph work. Whatever the bytes, the answer is a
/// status a client can act on: never INTERNAL or UNKNOWN, never an empty message.
pub fn requests(data: &[u8]) {
    if let Some(Err(status)) = request_answer(data) {
        assert!(
            !matches!(status.code(), tonic::Code::Internal | tonic::Code::Unknown),
            "{status:?}"
        );
        said(status.message());
    }
}

/// The service's answer to the call `data` encodes (see [`requests`]); `None` for bytes that
/// are no request (empty), and `Ok` also for bytes that do not decode as the picked message
/// (the codec refuses those before the service sees them).
pub fn request_answer(data: &[u8]) -> Option<Result<(), tonic::Status>> {
    use prost::Message as _;
    use reach_api::proto::reachability_server::Reachability as _;
    let (&pick, body) = data.split_first()?;
    let (service, runtime) = service();
    let answer: Result<(), tonic::Status> = runtime.block_on(async {
        match pick % 3 {
            0 => match reach_api::proto::QueryPathRequest::decode(body) {
                Ok(r) => service.query_path(tonic::Request::new(r)).await.map(drop),
                Err(_) => Ok(()),
            },
            1 => match reach_api::proto::QueryHeuristicRequest::decode(body) {
                Ok(r) => service
                    .query_heuristic(tonic::Request::new(r))
                    .await
                    .map(drop),
                Err(_) => Ok(()),
            },
            _ => match reach_api::proto::GetGraphRequest::decode(body) {
                Ok(r) => service.get_graph(tonic::Request::new(r)).await.map(drop),
                Err(_) => Ok(()),
            },
        }
    });
    Some(answer)
}

/// One service (PR2 beside a table, graph not built) and a runtime, made once per process.
fn service() -> &'static (reach_server::service::ReachService, tokio::runtime::Runtime) {
    static SERVICE: std::sync::OnceLock<(
        reach_server::service::ReachService,
        tokio::runtime::Runtime,
    )> = std::sync::OnceLock::new();
    SERVICE.get_or_init(|| {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("a runtime");
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots");
        let text = "robot = \"pr2\"\nname = \"fuzz\"\n[[box]]\nname = \"table\"\nkind = \"table\"\n\
                    size = [0.8, 1.0, 0.1]\nposition = [1.4, 0.0, 0.6]\n";
        let ws = reach_core::Workspace::from_toml_str(text, &robots, "fuzz.toml")
            .expect("the fuzz workspace loads");
        let engine = reach_core::Engine::open(
            std::sync::Arc::new(ws),
            std::sync::Arc::new(reach_core::store::MemoryStore::new()),
        )
        .expect("an engine");
        let service = runtime.block_on(reach_server::service::ReachService::new(
            std::sync::Arc::new(engine),
        ));
        (service, runtime)
    })
}
