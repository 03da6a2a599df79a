//! End-to-end tests of the `reach-server` binary over real TCP on 127.0.0.1: a path and its
//! reverse, restarts that answer from the solution library, a changed world that gets no stale
//! answer, `kill -9` in the middle of a stream of queries, sixteen concurrent clients, a dense
//! collision check of the returned paths, bad requests, a node cap that holds (`--max-nodes`)
//! and GetGraph in pages that hold the whole graph once, 32 clients on the load mix under the
//! node and library caps. Every test is bounded in time and
//! its children are killed even when an assertion fails.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use std::collections::{BTreeMap, HashSet};
use std::os::unix::process::ExitStatusExt as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use common::{Server, connect, health, p3, wait_serving};
use reach_api::proto::reachability_client::ReachabilityClient;
use reach_api::proto::{
    BuildGraphRequest, BuildProgress, Configuration, GetGraphRequest, GetStatsRequest,
    GetWorkspaceRequest, Graph, Point3, PointPair, QueryHeuristicRequest, QueryPathRequest,
    QueryPathResponse,
};
use reach_core::Workspace;
use reach_core::store::{PathKey, Store as _};
use reach_server::service::{MAX_HEURISTIC_PAIRS, SERVICE_NAME};
use reach_store::SledStore;
use robots::{CollisionWorld, FkState, LoadOptions, RobotModel};
use tonic::Code;
use tonic::transport::Channel;
use tonic_health::pb::health_check_response::ServingStatus;

type Client = ReachabilityClient<Channel>;

/// Bound of each test (they run in parallel; each takes a few seconds alone).
const TEST_TIMEOUT: Duration = Duration::from_secs(60);

/// The PR2 description, absolute (the scenario's `robot` key resolves relative to its file).
const ROBOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../robots/pr2");

/// Log filter of the children (info: no line per request).
const LOG: &str = "info";

/// End-effector points that are reachable around the table (start, goal candidates).
const CANDIDATES: [([f64; 3], [f64; 3]); 3] = [
    ([1.4, 0.4, 0.8], [1.4, -0.4, 0.8]),
    ([1.4, 0.4, 0.8], [0.6, 1.0, 0.9]),
    ([1.4, -0.4, 0.8], [0.6, 1.0, 0.9]),
];

/// Runs a test body under [`TEST_TIMEOUT`].
async fn bounded(what: &str, body: impl Future<Output = ()>) {
    tokio::time::timeout(TEST_TIMEOUT, body)
        .await
        .unwrap_or_else(|_| panic!("{what} did not finish within {TEST_TIMEOUT:?}"));
}

/// Writes a one-table scenario: the table (0.8 x 1.2 x 0.1 m) centred at `(table_x, 0, 0.6)`,
/// sampling box `[0.3, -1.5, z_min] .. [2.2, 1.5, 1.1]`, 120 nodes, seed 5.
fn scenario(dir: &Path, file: &str, table_x: f64, z_min: f64) -> PathBuf {
    let text = format!(
        "robot = {ROBOT:?}\nname = \"one_table\"\n\n\
         [[box]]\nname = \"table\"\nkind = \"table\"\nsize = [0.8, 1.2, 0.1]\n\
         position = [{table_x:?}, 0.0, 0.6]\n\n\
         [graph]\nbounds_min = [0.3, -1.5, {z_min:?}]\nbounds_max = [2.2, 1.5, 1.1]\n\
         n_nodes = 120\nseed = 5\n"
    );
    let path = dir.join(file);
    std::fs::write(&path, text).expect("write the scenario");
    path
}

/// The default scenario of these tests (table at x = 1.6, box from z = 0.7).
fn table_scenario(dir: &Path) -> PathBuf {
    scenario(dir, "one_table.toml", 1.6, 0.7)
}

/// BuildGraph, reading the stream until it ends; returns the last message (`done`).
async fn build(client: &mut Client) -> BuildProgress {
    let mut stream = client
        .build_graph(BuildGraphRequest::default())
        .await
        .expect("BuildGraph")
        .into_inner();
    let mut last = None;
    while let Some(m) = stream.message().await.expect("a progress message") {
        assert!(last.as_ref().is_none_or(|l: &BuildProgress| !l.done));
        last = Some(m);
    }
    let last = last.expect("at least one message");
    assert!(last.done && last.node_count > 0, "{last:?}");
    last
}

async fn signature(client: &mut Client) -> String {
    client
        .get_workspace(GetWorkspaceRequest {})
        .await
        .expect("GetWorkspace")
        .into_inner()
        .signature
}

async fn graph(client: &mut Client) -> Graph {
    client
        .get_graph(GetGraphRequest::default())
        .await
        .expect("GetGraph")
        .into_inner()
}

fn ask(start: Option<Point3>, goal: Option<Point3>) -> QueryPathRequest {
    QueryPathRequest {
        workspace_signature: String::new(),
        start,
        start_configuration: None,
        goal_configuration: None,
        goal,
    }
}

fn arr(p: Option<Point3>) -> [f64; 3] {
    let p = p.expect("a point");
    [p.x, p.y, p.z]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Candidate questions: [`CANDIDATES`] first, then pairs of graph nodes (far apart in id).
async fn candidate_pairs(client: &mut Client) -> Vec<(Option<Point3>, Option<Point3>)> {
    let g = graph(client).await;
    let n = g.nodes.len();
    let mut out: Vec<_> = CANDIDATES.iter().map(|(a, b)| (p3(*a), p3(*b))).collect();
    for i in 0..n / 2 {
        out.push((g.nodes[i].position, g.nodes[n - 1 - i].position));
    }
    out
}

/// Asks the candidate questions in order and returns the first `count` that have a path (a
/// few NOT_FOUND are allowed: the graph repairs itself lazily).
async fn paths_found(
    client: &mut Client,
    count: usize,
) -> Vec<(QueryPathRequest, QueryPathResponse)> {
    let mut found = Vec::new();
    let mut not_found = 0;
    for (start, goal) in candidate_pairs(client).await {
        let q = ask(start, goal);
        match client.query_path(q.clone()).await {
            Ok(r) => {
                found.push((q, r.into_inner()));
                if found.len() == count {
                    return found;
                }
            }
            Err(e) if e.code() == Code::NotFound && not_found < 10 => {
                eprintln!("skipping a pair without a path: {}", e.message());
                not_found += 1;
            }
            Err(e) => panic!("QueryPath: {e:?}"),
        }
    }
    panic!("only {} pairs with a path, wanted {count}", found.len());
}

/// One question with a path, answered by the graph.
async fn one_path(client: &mut Client) -> (QueryPathRequest, QueryPathResponse) {
    let (q, r) = paths_found(client, 1).await.remove(0);
    assert!(!r.from_library, "a fresh database has no library answer");
    (q, r)
}

fn configs(r: &QueryPathResponse) -> Vec<Vec<f64>> {
    r.path.iter().map(|c| c.q.clone()).collect()
}

fn positions(r: &QueryPathResponse) -> Vec<[f64; 3]> {
    r.positions.iter().map(|p| [p.x, p.y, p.z]).collect()
}

/// A small deterministic generator (splitmix64) for the seeded random points.
struct SplitMix(u64);

impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi)`.
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1_u64 << 53) as f64)
    }
}

/// Distinct points a few centimetres from graph nodes (new questions the graph can answer),
/// inside the workspace box, never the same millimetre point twice.
struct NearNodes {
    nodes: Vec<[f64; 3]>,
    bounds: ([f64; 3], [f64; 3]),
    rng: SplitMix,
    seen: HashSet<[i64; 3]>,
}

impl NearNodes {
    fn new(nodes: Vec<[f64; 3]>, bounds: ([f64; 3], [f64; 3]), seed: u64) -> NearNodes {
        assert!(!nodes.is_empty(), "a graph with nodes");
        NearNodes {
            nodes,
            bounds,
            rng: SplitMix(seed),
            seen: HashSet::new(),
        }
    }

    fn next(&mut self) -> [f64; 3] {
        let (lo, hi) = self.bounds;
        loop {
            let n = self.nodes[(self.rng.next_u64() % self.nodes.len() as u64) as usize];
            let p: [f64; 3] = std::array::from_fn(|k| {
                (n[k] + self.rng.uniform(-0.03, 0.03)).clamp(lo[k] + 0.002, hi[k] - 0.002)
            });
            if self.seen.insert(p.map(|v| (v * 1000.0).round() as i64)) {
                return p;
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn path_and_its_reverse() {
    bounded("path_and_its_reverse", async {
        let dir = tempfile::tempdir().expect("a temp dir");
        let scenario = table_scenario(dir.path());
        let server = Server::start_logged(&scenario, &dir.path().join("db"), &["--no-build"], LOG);
        let mut client = ReachabilityClient::new(server.channel().await);
        let done = build(&mut client).await;
        assert_eq!(done.node_count, 120);

        let (forward_q, forward) = one_path(&mut client).await;
        assert!(forward.path.len() >= 2, "{forward:?}");
        assert_eq!(forward.path.len(), forward.positions.len());
        assert!(forward.cost.is_finite() && forward.cost > 0.0);

        let backward = client
            .query_path(ask(forward_q.goal, forward_q.start))
            .await
            .expect("QueryPath B -> A")
            .into_inner();
        assert!(backward.from_library, "B -> A is the stored A -> B");
        let mut reversed = configs(&forward);
        reversed.reverse();
        assert_eq!(
            configs(&backward),
            reversed,
            "exactly the reversed configurations"
        );
        let mut reversed = positions(&forward);
        reversed.reverse();
        assert_eq!(positions(&backward), reversed, "positions reversed");
        assert!(
            (backward.cost - forward.cost).abs() <= 1e-12,
            "{} vs {}",
            backward.cost,
            forward.cost
        );
        assert_eq!(backward.repairs.map(|r| r.edges_checked), Some(0));

        // And the first question again: the library, the same way round as asked.
        let again = client
            .query_path(forward_q.clone())
            .await
            .expect("QueryPath A -> B again")
            .into_inner();
        assert!(again.from_library);
        assert_eq!(configs(&again), configs(&forward));
        assert_eq!(positions(&again), positions(&forward));
        assert_eq!(again.cost, forward.cost);
        // The path starts at A and ends at B (a reused node lies within 1 mm).
        let first = positions(&forward)[0];
        let last = *positions(&forward).last().unwrap();
        assert!(dist(first, arr(forward_q.start)) <= 1e-3 + 1e-9);
        assert!(dist(last, arr(forward_q.goal)) <= 1e-3 + 1e-9);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restart_answers_from_the_library_without_rebuilding() {
    bounded(
        "restart_answers_from_the_library_without_rebuilding",
        async {
            let dir = tempfile::tempdir().expect("a temp dir");
            let scenario = table_scenario(dir.path());
            let db = dir.path().join("db");

            let mut server = Server::start_logged(&scenario, &db, &["--no-build"], LOG);
            let channel = server.channel().await;
            let mut client = ReachabilityClient::new(channel.clone());
            build(&mut client).await;
            let (q, first) = one_path(&mut client).await;
            let before = client
                .get_stats(GetStatsRequest {})
                .await
                .expect("GetStats")
                .into_inner();
            assert!(before.build_time_s > 0.0, "{before:?}");
            let graph_before = graph(&mut client).await;
            drop(client);
            drop(channel);
            let status = server.terminate();
            assert_eq!(status.code(), Some(0), "exit status {status:?}");

            // Restart without --no-build: the graph comes from the database, not from a build.
            let t0 = Instant::now();
            let server = Server::start_logged(&scenario, &db, &[], LOG);
            let channel = server.channel().await;
            assert_eq!(
                health(&channel, SERVICE_NAME).await,
                ServingStatus::Serving,
                "SERVING at once: the graph is restored before the server answers"
            );
            assert_eq!(health(&channel, "").await, ServingStatus::Serving);
            assert!(t0.elapsed() < Duration::from_secs(10), "{:?}", t0.elapsed());
            let mut client = ReachabilityClient::new(channel);
            let ws = client
                .get_workspace(GetWorkspaceRequest {})
                .await
                .expect("GetWorkspace")
                .into_inner();
            assert!(ws.built);
            let after = client
                .get_stats(GetStatsRequest {})
                .await
                .expect("GetStats")
                .into_inner();
            assert_eq!(
                after.build_time_s, before.build_time_s,
                "the stored build time, not a new build"
            );
            assert_eq!((after.queries, after.library_hits), (0, 0));
            let graph_after = graph(&mut client).await;
            assert!(graph_after.built);
            assert_eq!(graph_after.nodes, graph_before.nodes, "the same nodes");
            assert_eq!(graph_after.edges, graph_before.edges, "the same edges");
            assert_eq!(graph_after.removed_edges, graph_before.removed_edges);

            let again = client
                .query_path(q)
                .await
                .expect("QueryPath after restart")
                .into_inner();
            assert!(again.from_library);
            assert_eq!(again.cost, first.cost);
            assert_eq!(configs(&again), configs(&first));
            let stats = client
                .get_stats(GetStatsRequest {})
                .await
                .expect("GetStats")
                .into_inner();
            assert_eq!((stats.queries, stats.library_hits), (1, 1));
        },
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn changed_world_gets_no_stale_hit() {
    bounded("changed_world_gets_no_stale_hit", async {
        let dir = tempfile::tempdir().expect("a temp dir");
        let s1 = table_scenario(dir.path());
        // The same world with the table moved by 5 cm.
        let s2 = scenario(dir.path(), "moved.toml", 1.65, 0.7);
        let db = dir.path().join("db");

        let mut server = Server::start_logged(&s1, &db, &["--no-build"], LOG);
        let mut client = ReachabilityClient::new(server.channel().await);
        let sig1 = signature(&mut client).await;
        build(&mut client).await;
        let (q, _) = one_path(&mut client).await;
        drop(client);
        assert!(server.terminate().success());
        drop(server);

        let mut server = Server::start_logged(&s2, &db, &["--no-build"], LOG);
        let mut client = ReachabilityClient::new(server.channel().await);
        let sig2 = signature(&mut client).await;
        assert_ne!(sig1, sig2, "moving the table changes the signature");
        build(&mut client).await;
        let answer = client
            .query_path(q.clone())
            .await
            .expect("QueryPath in the moved world")
            .into_inner();
        assert!(
            !answer.from_library,
            "the answer stored for the old world must not be served"
        );
        let stale = client
            .query_path(QueryPathRequest {
                workspace_signature: sig1.clone(),
                ..q.clone()
            })
            .await
            .expect_err("a request for the old world");
        assert_eq!(stale.code(), Code::FailedPrecondition, "{stale:?}");
        assert!(
            stale.message().contains(&sig1) && stale.message().contains(&sig2),
            "{}",
            stale.message()
        );
        drop(client);
        assert!(server.terminate().success());
        drop(server);

        // Both libraries live side by side in the database, each under its own signature.
        let store = SledStore::open(&db).expect("open the db");
        assert_eq!(store.paths(&sig1).expect("S1 paths").len(), 1);
        assert_eq!(store.paths(&sig2).expect("S2 paths").len(), 1);
        assert_eq!(
            store.stored_graph_signatures().expect("graph signatures"),
            {
                let mut v = vec![sig1.clone(), sig2.clone()];
                v.sort();
                v
            }
        );
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_during_queries_leaves_only_whole_entries_and_every_acknowledged_answer() {
    bounded("kill_9_during_queries_leaves_whole_entries", async {
        let dir = tempfile::tempdir().expect("a temp dir");
        let scenario = table_scenario(dir.path());
        let db = dir.path().join("db");
        let ws = Workspace::load(&scenario).expect("the scenario loads");
        let dof = ws.model().dof();
        let (lo, hi) = (ws.params().bounds_min, ws.params().bounds_max);

        let mut server = Server::start_logged(&scenario, &db, &["--no-build"], LOG);
        let mut client = ReachabilityClient::new(server.channel().await);
        let sig = signature(&mut client).await;
        assert_eq!(sig, ws.signature());
        build(&mut client).await;
        let nodes: Vec<[f64; 3]> = graph(&mut client)
            .await
            .nodes
            .iter()
            .map(|n| arr(n.position))
            .collect();

        // A stream of distinct questions near graph nodes (a few cm away), until told to stop
        // or until the server is gone.
        let stop = Arc::new(AtomicBool::new(false));
        let answered = Arc::new(AtomicUsize::new(0));
        // Every pair the server answered with a path (the default durability: OK means on disk).
        let acknowledged = Arc::new(std::sync::Mutex::new(
            Vec::<([f64; 3], [f64; 3], f64)>::new(),
        ));
        let task = {
            let acknowledged = Arc::clone(&acknowledged);
            let (stop, answered) = (Arc::clone(&stop), Arc::clone(&answered));
            let mut client = client.clone();
            tokio::spawn(async move {
                let mut near = NearNodes::new(nodes, (lo, hi), 0x5eed);
                let mut i = 0_u64;
                while !stop.load(Ordering::Relaxed) {
                    i += 1;
                    let result = if i.is_multiple_of(2) {
                        let (a, b) = (near.next(), near.next());
                        match client.query_path(ask(p3(a), p3(b))).await {
                            Ok(r) => {
                                acknowledged
                                    .lock()
                                    .unwrap()
                                    .push((a, b, r.into_inner().cost));
                                Ok(1)
                            }
                            Err(e) if e.code() == Code::NotFound => Ok(0),
                            Err(e) => Err(e),
                        }
                    } else {
                        let asked: Vec<([f64; 3], [f64; 3])> =
                            (0..3).map(|_| (near.next(), near.next())).collect();
                        let pairs = asked
                            .iter()
                            .map(|&(a, b)| PointPair {
                                start: p3(a),
                                goal: p3(b),
                            })
                            .collect();
                        client
                            .query_heuristic(QueryHeuristicRequest {
                                workspace_signature: String::new(),
                                pairs,
                            })
                            .await
                            .map(|r| {
                                let costs = r.into_inner().costs;
                                let mut heard = acknowledged.lock().unwrap();
                                let solved =
                                    asked.iter().zip(&costs).filter(|(_, c)| c.is_finite());
                                heard.extend(solved.clone().map(|(&(a, b), &c)| (a, b, c)));
                                solved.count()
                            })
                    };
                    match result {
                        Ok(n) => {
                            answered.fetch_add(n, Ordering::Relaxed);
                        }
                        // The server was killed under us.
                        Err(e) => return (i, Some(e)),
                    }
                }
                (i, None)
            })
        };

        // Let the stream run: a few answers, then about a second more.
        let t0 = Instant::now();
        while answered.load(Ordering::Relaxed) < 3 {
            assert!(t0.elapsed() < Duration::from_secs(30), "no answers in 30 s");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
        let pid = server.pid();
        let status = server.signal("KILL");
        assert_eq!(status.signal(), Some(9), "killed by SIGKILL: {status:?}");
        stop.store(true, Ordering::Relaxed);
        let answered = answered.load(Ordering::Relaxed);
        let (requests, last_error) = tokio::time::timeout(Duration::from_secs(20), task)
            .await
            .expect("the client stream stops once the server is gone")
            .expect("the client task does not panic");
        eprintln!(
            "killed {pid} after {requests} requests ({answered} paths answered); last error: \
             {last_error:?}"
        );
        drop(client);
        drop(server);

        // Only whole entries: every record decodes and describes a sound path for its key.
        let entries = {
            let store = SledStore::open(&db).expect("the killed server's db opens");
            let entries = store.paths(&sig).expect("every stored path decodes");
            assert_eq!(store.path_count(&sig).expect("path_count"), entries.len());
            entries
        };
        eprintln!(
            "{} whole entries in the killed server's library",
            entries.len()
        );
        // Durable acknowledgements: every answer a client heard is in the library.
        let acknowledged = acknowledged.lock().unwrap().clone();
        // And unchanged: the stored path costs what the client was told.
        let stored: BTreeMap<[u8; 48], f64> = entries
            .iter()
            .map(|(k, p)| (k.to_bytes(), p.cost))
            .collect();
        let (mut lost, mut changed) = (Vec::new(), Vec::new());
        for (a, b, cost) in &acknowledged {
            let (key, _) = PathKey::new(&nalgebra::Point3::from(*a), &nalgebra::Point3::from(*b));
            match stored.get(&key.to_bytes()) {
                None => lost.push((a, b)),
                Some(c) if (c - cost).abs() > 1e-9 * cost.abs().max(1.0) => {
                    changed.push((a, b, *cost, *c));
                }
                Some(_) => {}
            }
        }
        eprintln!(
            "{} acknowledged answers, {} of them lost, {} changed",
            acknowledged.len(),
            lost.len(),
            changed.len()
        );
        assert!(
            changed.is_empty(),
            "stored costs differ from the answers: {changed:?}"
        );
        assert!(
            lost.is_empty(),
            "{} of {} acknowledged answers are not in the library after kill -9, e.g. {:?}",
            lost.len(),
            acknowledged.len(),
            lost.first()
        );
        assert!(
            !entries.is_empty(),
            "answers given ~1 s before the kill were flushed ({answered} answered)"
        );
        for (key, path) in &entries {
            assert!(!path.path.is_empty(), "{key:?}: empty path");
            assert_eq!(path.positions.len(), path.path.len(), "{key:?}");
            assert!(path.path.iter().all(|q| q.len() == dof), "{key:?}: dof");
            assert!(
                path.path.iter().flatten().all(|v| v.is_finite()),
                "{key:?}: non-finite joint value"
            );
            assert!(path.cost.is_finite() && path.cost >= 0.0, "{key:?}: cost");
            let a = key.start_point();
            let b = key.goal_point();
            let first = path.positions[0];
            let last = path.positions[path.positions.len() - 1];
            assert!(
                dist(first, [a.x, a.y, a.z]) <= 1.5e-3,
                "{key:?}: the path starts at {first:?}"
            );
            assert!(
                dist(last, [b.x, b.y, b.z]) <= 1.5e-3,
                "{key:?}: the path ends at {last:?}"
            );
        }

        // The server comes back on that database and answers a stored pair from the library.
        let server = Server::start_logged(&scenario, &db, &[], LOG);
        let channel = server.channel().await;
        wait_serving(&channel, SERVICE_NAME, Duration::from_secs(30)).await;
        let mut client = ReachabilityClient::new(channel);
        let (key, stored) = &entries[entries.len() / 2];
        let r = client
            .query_path(ask(
                Some(Point3::from(key.start_point())),
                Some(Point3::from(key.goal_point())),
            ))
            .await
            .expect("a stored pair after the restart")
            .into_inner();
        assert!(r.from_library, "{key:?}");
        assert_eq!(r.cost, stored.cost);
        assert_eq!(configs(&r), stored.path);
    })
    .await;
}

/// One answer of one client: the pair, whether it was asked backwards, and the answer.
type Answer = (usize, bool, Result<QueryPathResponse, tonic::Status>);

/// A pair's first answer turned forwards: cost, configurations, positions.
type Forward = (f64, Vec<Vec<f64>>, Vec<[f64; 3]>);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sixteen_clients_agree() {
    const CLIENTS: usize = 16;
    const PAIRS: usize = 8;
    bounded("sixteen_clients_agree", async {
        let dir = tempfile::tempdir().expect("a temp dir");
        let scenario = table_scenario(dir.path());
        let server = Server::start_logged(&scenario, &dir.path().join("db"), &["--no-build"], LOG);
        let mut client = ReachabilityClient::new(server.channel().await);
        build(&mut client).await;
        // Eight pairs of sampled nodes (IK-validated, collision-free), none asked yet.
        let g = graph(&mut client).await;
        let n = g.nodes.len();
        let pairs: Arc<Vec<(Option<Point3>, Option<Point3>)>> = Arc::new(
            (0..PAIRS)
                .map(|i| (g.nodes[3 * i].position, g.nodes[n - 1 - 5 * i].position))
                .collect(),
        );

        let barrier = Arc::new(tokio::sync::Barrier::new(CLIENTS));
        let mut tasks = Vec::new();
        for c in 0..CLIENTS {
            let (addr, pairs, barrier) = (
                server.addr.clone(),
                Arc::clone(&pairs),
                Arc::clone(&barrier),
            );
            tasks.push(tokio::spawn(async move {
                let mut client = ReachabilityClient::new(connect(&addr).await);
                // Client c starts at pair c mod 8, odd clients go through the list backwards,
                // and a pair is asked backwards when c + p is odd.
                let mut order: Vec<usize> = (0..PAIRS).map(|k| (c + k) % PAIRS).collect();
                if c % 2 == 1 {
                    order.reverse();
                }
                barrier.wait().await;
                let mut answers: Vec<Answer> = Vec::new();
                for p in order {
                    let backwards = (c + p) % 2 == 1;
                    let (s, g) = pairs[p];
                    let q = if backwards { ask(g, s) } else { ask(s, g) };
                    let r = client.query_path(q).await.map(|r| r.into_inner());
                    if let Err(e) = &r {
                        assert_eq!(e.code(), Code::NotFound, "client {c}, pair {p}: {e:?}");
                    }
                    answers.push((p, backwards, r));
                }
                let h = client
                    .query_heuristic(QueryHeuristicRequest {
                        workspace_signature: String::new(),
                        pairs: pairs
                            .iter()
                            .map(|&(start, goal)| PointPair { start, goal })
                            .collect(),
                    })
                    .await
                    .expect("QueryHeuristic")
                    .into_inner();
                (answers, h)
            }));
        }
        let mut answers = Vec::new();
        let mut heuristics = Vec::new();
        for t in tasks {
            let (a, h) = t.await.expect("a client task");
            answers.extend(a);
            heuristics.push(h);
        }

        // Per pair (unordered): every answer has the same cost and, turned forwards, the same
        // path; exactly one of them was computed by the graph.
        let mut forward: BTreeMap<usize, Forward> = BTreeMap::new();
        let mut computed: BTreeMap<usize, usize> = BTreeMap::new();
        for (p, backwards, r) in &answers {
            let Ok(r) = r else { continue };
            let (mut path, mut pos) = (configs(r), positions(r));
            if *backwards {
                path.reverse();
                pos.reverse();
            }
            if !r.from_library {
                *computed.entry(*p).or_default() += 1;
            }
            let first = forward
                .entry(*p)
                .or_insert_with(|| (r.cost, path.clone(), pos.clone()));
            assert!(
                (r.cost - first.0).abs() <= 1e-9,
                "pair {p}: cost {} vs {} (asked backwards: {backwards})",
                r.cost,
                first.0
            );
            assert_eq!(
                path, first.1,
                "pair {p}: forwards and backwards paths differ"
            );
            assert_eq!(pos, first.2, "pair {p}: positions differ");
        }
        for h in &heuristics {
            assert_eq!(h.costs.len(), PAIRS);
            for (p, cost) in h.costs.iter().enumerate() {
                match forward.get(&p) {
                    Some((c, _, _)) if cost.is_finite() => assert!(
                        (cost - c).abs() <= 1e-9,
                        "pair {p}: heuristic {cost} vs path {c}"
                    ),
                    _ => {}
                }
                if cost.is_finite() && !h.from_library[p] {
                    *computed.entry(p).or_default() += 1;
                }
                if cost.is_finite() && !forward.contains_key(&p) {
                    forward.insert(p, (*cost, Vec::new(), Vec::new()));
                }
            }
        }
        assert!(
            forward.len() >= PAIRS - 2,
            "only {} of {PAIRS} pairs have a path",
            forward.len()
        );
        let stats = client
            .get_stats(GetStatsRequest {})
            .await
            .expect("GetStats")
            .into_inner();
        let asked = (CLIENTS * PAIRS * 2) as u64;
        assert_eq!(stats.queries, asked, "{stats:?}");
        assert!(stats.queries >= (CLIENTS * PAIRS) as u64);
        let graph_answered = stats.queries - stats.library_hits - stats.failures;
        eprintln!(
            "{} pairs with a path; answers computed by the graph per pair: {computed:?}; \
             stats: queries {}, library hits {}, failures {}, graph queries {}",
            forward.len(),
            stats.queries,
            stats.library_hits,
            stats.failures,
            stats.graph_queries
        );
        assert!(
            computed.values().all(|&k| k == 1),
            "each pair is computed by the graph exactly once (the engine looks in the library \
             again under the graph lock): {computed:?}"
        );
        assert_eq!(
            graph_answered,
            forward.len() as u64,
            "graph answers = distinct pairs with a path: {stats:?}"
        );
        assert!(stats.library_hits >= (CLIENTS * PAIRS - PAIRS * 2) as u64);
    })
    .await;
}

/// Dense check of a returned path (`robots::check_path`): 2.5 mrad per joint, yaw included, and
/// 1.25 mm of base or prismatic travel between checked states.
fn dense_check(
    model: &RobotModel,
    world: &CollisionWorld,
    path: &[Vec<f64>],
) -> Result<(), String> {
    let density = robots::PathDensity {
        linear: 0.00125,
        angular: 0.0025,
    };
    robots::check_path(model, world, path, density, |_| None)
        .map(|_| ())
        .map_err(|f| f.to_string())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn returned_paths_pass_a_dense_check() {
    bounded("returned_paths_pass_a_dense_check", async {
        let dir = tempfile::tempdir().expect("a temp dir");
        let scenario = table_scenario(dir.path());
        let ws = Workspace::load(&scenario).expect("the scenario loads");
        let model =
            RobotModel::load(Path::new(ROBOT), &LoadOptions::default()).expect("the robot loads");
        assert_eq!(model.dof(), ws.model().dof());
        assert_eq!(model.joint_names(), ws.model().joint_names());
        let world = CollisionWorld::from_scene(ws.scene());
        assert_eq!(world.len(), 1);

        let server = Server::start_logged(&scenario, &dir.path().join("db"), &["--no-build"], LOG);
        let mut client = ReachabilityClient::new(server.channel().await);
        build(&mut client).await;
        let found = paths_found(&mut client, 10).await;
        let mut failures = Vec::new();
        let mut state = FkState::new(&model);
        for (i, (q, r)) in found.iter().enumerate() {
            let path = configs(r);
            assert!(!path.is_empty() && path.len() == r.positions.len());
            assert!(path.iter().all(|c| c.len() == model.dof()));
            // Each configuration puts the end effector at its position (IK tolerance 1 mm).
            for (c, p) in path.iter().zip(positions(r)) {
                state.update(&model, c);
                let x = state.ee_position(&model);
                assert!(
                    dist([x.x, x.y, x.z], p) <= 1.5e-3,
                    "pair {i}: FK {x:?} vs position {p:?}"
                );
            }
            assert!(dist(positions(r)[0], arr(q.start)) <= 1e-3 + 1e-9);
            assert!(dist(*positions(r).last().unwrap(), arr(q.goal)) <= 1e-3 + 1e-9);
            if let Err(e) = dense_check(&model, &world, &path) {
                failures.push(format!(
                    "pair {i} ({:?} -> {:?}, {} configurations): {e}",
                    arr(q.start),
                    arr(q.goal),
                    path.len()
                ));
            }
        }
        // Anchored questions: the path runs between exactly the given configurations (here the
        // second and last-but-one of an earlier answer) and passes the same dense check. Later
        // repairs may have cut an earlier answer's nodes off, so each anchored question follows
        // a plain one between the same points that shows they are still connected.
        let mut anchored_answers = 0;
        for (i, (_, r)) in found
            .iter()
            .enumerate()
            .filter(|(_, (_, r))| r.path.len() >= 4)
        {
            let path = configs(r);
            let pos = positions(r);
            let (a, b) = (1, path.len() - 2);
            if client
                .query_path(ask(p3(pos[a]), p3(pos[b])))
                .await
                .is_err()
            {
                continue;
            }
            anchored_answers += 1;
            let anchored = client
                .query_path(QueryPathRequest {
                    workspace_signature: String::new(),
                    start: p3(pos[a]),
                    goal: p3(pos[b]),
                    start_configuration: Some(Configuration { q: path[a].clone() }),
                    goal_configuration: Some(Configuration { q: path[b].clone() }),
                })
                .await
                .expect("anchored QueryPath")
                .into_inner();
            assert!(
                !anchored.from_library,
                "anchored questions bypass the library"
            );
            let got = configs(&anchored);
            assert_eq!(
                got.first(),
                Some(&path[a]),
                "pair {i}: starts at the anchor"
            );
            assert_eq!(got.last(), Some(&path[b]), "pair {i}: ends at the anchor");
            if let Err(e) = dense_check(&model, &world, &got) {
                failures.push(format!("anchored pair {i}: {e}"));
            }
            // An anchor that misses its point is refused, naming the field.
            let mut off = path[a].clone();
            off[0] += 0.3;
            let refused = client
                .query_path(QueryPathRequest {
                    workspace_signature: String::new(),
                    start: p3(pos[a]),
                    goal: p3(pos[b]),
                    start_configuration: Some(Configuration { q: off }),
                    goal_configuration: None,
                })
                .await
                .expect_err("an anchor 0.3 m off its point");
            assert_eq!(refused.code(), Code::InvalidArgument, "{refused:?}");
            assert!(
                refused.message().contains("start_configuration"),
                "{refused:?}"
            );
        }
        assert!(
            anchored_answers >= 3,
            "only {anchored_answers} anchored questions ran"
        );
        assert!(
            failures.is_empty(),
            "returned paths fail the dense check:\n{}",
            failures.join("\n")
        );
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_requests_do_not_stop_the_server() {
    bounded("bad_requests_do_not_stop_the_server", async {
        let dir = tempfile::tempdir().expect("a temp dir");
        // The box reaches down to z = 0.5 here, so that a point inside the table (z 0.55 to
        // 0.65) is a valid question.
        let scenario = scenario(dir.path(), "low_box.toml", 1.6, 0.5);
        let server = Server::start_logged(&scenario, &dir.path().join("db"), &["--no-build"], LOG);
        let channel = server.channel().await;
        let mut client = ReachabilityClient::new(channel.clone());
        build(&mut client).await;
        let (good, first) = one_path(&mut client).await;
        let a = good.start;

        let outside = client
            .query_path(ask(a, p3([2.5, 0.0, 0.8])))
            .await
            .expect_err("goal outside the box");
        assert_eq!(outside.code(), Code::InvalidArgument, "{outside:?}");
        assert!(
            outside.message().starts_with("goal") && outside.message().contains("outside"),
            "{}",
            outside.message()
        );

        let inf = client
            .query_path(ask(a, p3([1.0, f64::INFINITY, 0.8])))
            .await
            .expect_err("infinite goal");
        assert_eq!(inf.code(), Code::InvalidArgument, "{inf:?}");
        assert!(inf.message().contains("goal"), "{}", inf.message());
        let neg_inf = client
            .query_path(ask(p3([f64::NEG_INFINITY, 0.0, 0.8]), a))
            .await
            .expect_err("infinite start");
        assert_eq!(neg_inf.code(), Code::InvalidArgument, "{neg_inf:?}");
        assert!(
            neg_inf.message().starts_with("start"),
            "{}",
            neg_inf.message()
        );

        let inside = client
            .query_path(ask(a, p3([1.6, 0.0, 0.6])))
            .await
            .expect_err("goal inside the table");
        assert_eq!(inside.code(), Code::NotFound, "{inside:?}");
        assert!(
            inside.message().contains("goal")
                && inside.message().contains("inside")
                && inside.message().contains("table"),
            "the message says what the goal is inside: {}",
            inside.message()
        );

        // 100001 pairs (about 6 MB, under the server's 16 MiB decoding limit).
        let pair = PointPair {
            start: a,
            goal: good.goal,
        };
        let too_many = client
            .query_heuristic(QueryHeuristicRequest {
                workspace_signature: String::new(),
                pairs: vec![pair; MAX_HEURISTIC_PAIRS + 1],
            })
            .await
            .expect_err("too many pairs");
        assert_eq!(too_many.code(), Code::InvalidArgument, "{too_many:?}");
        assert!(
            too_many.message().contains("100001"),
            "{}",
            too_many.message()
        );

        let empty = client
            .query_heuristic(QueryHeuristicRequest::default())
            .await
            .expect("an empty QueryHeuristic is fine")
            .into_inner();
        assert!(
            empty.costs.is_empty() && empty.reasons.is_empty() && empty.from_library.is_empty(),
            "{empty:?}"
        );

        // Still serving, and still answering.
        let again = client
            .query_path(good.clone())
            .await
            .expect("a good QueryPath after the bad ones")
            .into_inner();
        assert!(again.from_library && again.cost == first.cost);
        let fresh = client
            .query_path(ask(good.goal, p3([0.6, -1.0, 0.9])))
            .await;
        match fresh {
            Ok(r) => assert!(!r.into_inner().path.is_empty()),
            Err(e) => assert_eq!(e.code(), Code::NotFound, "{e:?}"),
        }
        assert_eq!(health(&channel, SERVICE_NAME).await, ServingStatus::Serving);
        assert_eq!(health(&channel, "").await, ServingStatus::Serving);
        let stats = client
            .get_stats(GetStatsRequest {})
            .await
            .expect("GetStats")
            .into_inner();
        assert!(stats.failures >= 1, "{stats:?}");
    })
    .await;
}

/// Sets the soft file-size limit of process `pid` (`prlimit`, util-linux; the hard limit is
/// left alone, so no privilege is needed to raise it back): `1` makes every write of the server
/// beyond its files' first byte fail with EFBIG, as a full disk fails it with ENOSPC.
fn file_size_limit(pid: u32, limit: &str) {
    let out = std::process::Command::new("prlimit")
        .args(["--pid", &pid.to_string(), &format!("--fsize={limit}:")])
        .output()
        .expect("prlimit (util-linux) runs");
    assert!(out.status.success(), "prlimit: {out:?}");
}

/// Polls health until it is `want`; panics after `timeout`.
async fn wait_health(channel: &Channel, want: ServingStatus, timeout: Duration) {
    let t0 = Instant::now();
    while health(channel, SERVICE_NAME).await != want {
        assert!(
            t0.elapsed() < timeout,
            "health not {want:?} within {timeout:?}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn failed_writes_turn_health_not_serving_and_the_server_recovers_without_a_restart() {
    bounded("failed_writes_recover", async {
        let dir = tempfile::tempdir().expect("a temp dir");
        let scenario = table_scenario(dir.path());
        let db = dir.path().join("db");
        let ws = Workspace::load(&scenario).expect("the scenario loads");
        let bounds = (ws.params().bounds_min, ws.params().bounds_max);
        // The log to /dev/null: the test's stderr may be a file (as in CI), and under the
        // file-size limit below every log line written to a file fails too, which makes sled's
        // failed write (and the flush after it) take another, slower path than a full disk does.
        let mut server = Server::start_quiet(&scenario, &db, &[]);
        let channel = server.channel().await;
        wait_serving(&channel, SERVICE_NAME, Duration::from_secs(60)).await;
        let mut client = ReachabilityClient::new(channel.clone());
        let nodes = graph(&mut client)
            .await
            .nodes
            .iter()
            .map(|n| arr(n.position))
            .collect();
        let mut near = NearNodes::new(nodes, bounds, 0xfa17);
        // Every answer heard (acknowledged: on disk when it came), with its cost.
        let mut heard: Vec<([f64; 3], [f64; 3], f64)> = Vec::new();
        let mut answer_new = async |client: &mut Client, heard: &mut Vec<_>, want: usize| {
            let mut failures = Vec::new();
            for _ in 0..200 {
                if heard.len() >= want || failures.len() >= 3 {
                    break;
                }
                let (a, b) = (near.next(), near.next());
                match client.query_path(ask(p3(a), p3(b))).await {
                    Ok(r) => heard.push((a, b, r.into_inner().cost)),
                    Err(e) if e.code() == Code::NotFound => {}
                    Err(e) => failures.push(e),
                }
            }
            failures
        };
        let failures = answer_new(&mut client, &mut heard, 5).await;
        assert!(failures.is_empty(), "before the fault: {failures:?}");
        assert_eq!(heard.len(), 5);

        // Writes fail: new answers are errors (the process is not killed by SIGXFSZ), health
        // goes NOT_SERVING, library answers are still given.
        file_size_limit(server.pid(), "1");
        let failures = answer_new(&mut client, &mut heard, usize::MAX).await;
        assert_eq!(
            heard.len(),
            5,
            "an answer acknowledged while no write could succeed"
        );
        assert_eq!(failures.len(), 3);
        for e in &failures {
            assert_eq!(e.code(), Code::Internal, "{e:?}");
            assert!(e.message().contains("solution library"), "{e:?}");
        }
        wait_health(&channel, ServingStatus::NotServing, Duration::from_secs(10)).await;
        let (a, b, cost) = heard[0];
        let again = client
            .query_path(ask(p3(a), p3(b)))
            .await
            .unwrap()
            .into_inner();
        assert!(again.from_library && again.cost == cost, "{again:?}");

        // Writes succeed again: SERVING without a restart, and new answers are acknowledged.
        file_size_limit(server.pid(), "unlimited");
        wait_health(&channel, ServingStatus::Serving, Duration::from_secs(20)).await;
        let failures = answer_new(&mut client, &mut heard, 10).await;
        assert!(failures.is_empty(), "after the fault: {failures:?}");
        assert_eq!(heard.len(), 10);

        // Nothing acknowledged is lost, before or after the fault, even by kill -9.
        let status = server.signal("KILL");
        assert_eq!(status.signal(), Some(9), "{status:?}");
        drop(client);
        drop(server);
        let store = SledStore::open(&db).expect("the db opens after the fault and the kill");
        let sig = ws.signature();
        for (a, b, cost) in &heard {
            let (key, _) = PathKey::new(&nalgebra::Point3::from(*a), &nalgebra::Point3::from(*b));
            let stored = store.get_path(sig, &key).unwrap();
            let stored = stored.unwrap_or_else(|| panic!("acknowledged {a:?} -> {b:?} lost"));
            assert!(
                (stored.cost - cost).abs() <= 1e-9 * cost.max(1.0),
                "{a:?} -> {b:?}"
            );
        }
    })
    .await;
}

/// Asks `n` new questions near graph nodes; returns how many had a path.
async fn new_questions(client: &mut Client, bounds: ([f64; 3], [f64; 3]), n: usize) -> usize {
    let nodes = graph(client)
        .await
        .nodes
        .iter()
        .map(|x| arr(x.position))
        .collect();
    let mut near = NearNodes::new(nodes, bounds, 0xca95);
    let mut answered = 0;
    for _ in 0..n {
        match client
            .query_path(ask(p3(near.next()), p3(near.next())))
            .await
        {
            Ok(_) => answered += 1,
            Err(e) if e.code() == Code::NotFound => {}
            Err(e) => panic!("QueryPath: {e:?}"),
        }
    }
    answered
}

async fn node_count(client: &mut Client) -> u64 {
    client
        .get_stats(GetStatsRequest {})
        .await
        .expect("GetStats")
        .into_inner()
        .node_count
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_cap_holds_and_graph_pages_hold_the_whole_graph_once() {
    bounded(
        "a_node_cap_holds_and_graph_pages_hold_the_whole_graph_once",
        async {
            let dir = tempfile::tempdir().expect("a temp dir");
            let scenario = table_scenario(dir.path());
            let ws = Workspace::load(&scenario).expect("the scenario loads");
            let bounds = (ws.params().bounds_min, ws.params().bounds_max);
            // Without --max-nodes (default 4 x n_nodes, at least n_nodes + 2000) the endpoints stay.
            let free = Server::start(&scenario, &dir.path().join("free"), &[]);
            let mut client = ReachabilityClient::new(free.channel().await);
            build(&mut client).await;
            assert!(new_questions(&mut client, bounds, 30).await > 10);
            let uncapped = node_count(&mut client).await;
            assert!(
                uncapped > 150,
                "uncapped, 30 questions left {uncapped} nodes"
            );
            drop(free);

            let capped = Server::start(
                &scenario,
                &dir.path().join("capped"),
                &["--max-nodes", "130"],
            );
            let mut client = ReachabilityClient::new(capped.channel().await);
            build(&mut client).await;
            assert!(new_questions(&mut client, bounds, 30).await > 10);
            let stats = client
                .get_stats(GetStatsRequest {})
                .await
                .expect("GetStats")
                .into_inner();
            assert!(
                stats.node_count <= 130,
                "{} nodes over the cap of 130",
                stats.node_count
            );
            assert!(stats.nodes_evicted > 0, "{stats:?}");

            // Pages of 25 nodes: every node and edge of the whole graph exactly once.
            let whole = graph(&mut client).await;
            assert!(whole.next_page_token.is_empty(), "no page size, no pages");
            let (mut nodes, mut edges, mut removed, mut token, mut pages) =
                (Vec::new(), Vec::new(), 0, String::new(), 0);
            loop {
                let page = client
                    .get_graph(GetGraphRequest {
                        page_size: 25,
                        page_token: token.clone(),
                        ..GetGraphRequest::default()
                    })
                    .await
                    .expect("a page")
                    .into_inner();
                assert!(page.nodes.len() <= 25);
                nodes.extend(page.nodes.iter().map(|n| n.id));
                edges.extend(page.edges.iter().map(|e| (e.from_id, e.to_id)));
                removed += page.removed_edges.len();
                pages += 1;
                if page.next_page_token.is_empty() {
                    break;
                }
                token = page.next_page_token;
            }
            assert_eq!(pages, whole.nodes.len().div_ceil(25));
            let want: Vec<u32> = whole.nodes.iter().map(|n| n.id).collect();
            assert_eq!(nodes, want, "every node once, by id");
            let mut want_edges: Vec<(u32, u32)> =
                whole.edges.iter().map(|e| (e.from_id, e.to_id)).collect();
            want_edges.sort_unstable();
            edges.sort_unstable();
            assert_eq!(edges, want_edges, "every edge once");
            assert_eq!(removed, whole.removed_edges.len());

            // A token the server did not give.
            let bad = client
                .get_graph(GetGraphRequest {
                    page_size: 25,
                    page_token: "page two please".to_owned(),
                    ..GetGraphRequest::default()
                })
                .await
                .expect_err("a made-up token");
            assert_eq!(bad.code(), Code::InvalidArgument, "{bad:?}");
            assert!(
                bad.message().contains("next_page_token"),
                "{}",
                bad.message()
            );
        },
    )
    .await;
}

/// 32 clients for a few seconds on the load mix (half library answers, 30 % new questions,
/// 20 % heuristic requests of 8 new pairs) against caps of 140 nodes and 40 library paths:
/// no error, and the caps hold when they are read during the load and after it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn thirty_two_clients_under_the_caps() {
    const CLIENTS: u64 = 32;
    const LOAD: Duration = Duration::from_secs(6);
    bounded("thirty_two_clients_under_the_caps", async {
        let dir = tempfile::tempdir().expect("a temp dir");
        let scenario = table_scenario(dir.path());
        let ws = Workspace::load(&scenario).expect("the scenario loads");
        let bounds = (ws.params().bounds_min, ws.params().bounds_max);
        let db = dir.path().join("db");
        let caps = ["--max-nodes", "140", "--max-library-paths", "40"];
        let server = Server::start_logged(&scenario, &db, &caps, LOG);
        let channel = server.channel().await;
        wait_serving(&channel, SERVICE_NAME, Duration::from_secs(30)).await;
        let mut client = ReachabilityClient::new(channel.clone());
        let nodes: Vec<[f64; 3]> = graph(&mut client)
            .await
            .nodes
            .iter()
            .map(|n| arr(n.position))
            .collect();
        let until = Instant::now() + LOAD;
        let mut tasks = Vec::new();
        for c in 0..CLIENTS {
            let (addr, nodes) = (server.addr.clone(), nodes.clone());
            tasks.push(tokio::spawn(async move {
                let mut client = ReachabilityClient::new(connect(&addr).await);
                let mut near = NearNodes::new(nodes, bounds, 0x10ad + c);
                let mut asked: Vec<QueryPathRequest> = Vec::new();
                let (mut ops, mut errors) = (0_usize, Vec::new());
                while Instant::now() < until {
                    let r = near.rng.uniform(0.0, 1.0);
                    let outcome = if r < 0.5 && !asked.is_empty() {
                        let q = asked[(near.rng.next_u64() % asked.len() as u64) as usize].clone();
                        client.query_path(q).await.map(|_| ())
                    } else if r < 0.8 {
                        let q = ask(p3(near.next()), p3(near.next()));
                        asked.push(q.clone());
                        client.query_path(q).await.map(|_| ())
                    } else {
                        let pairs = (0..8)
                            .map(|_| PointPair {
                                start: p3(near.next()),
                                goal: p3(near.next()),
                            })
                            .collect();
                        client
                            .query_heuristic(QueryHeuristicRequest {
                                workspace_signature: String::new(),
                                pairs,
                            })
                            .await
                            .map(|_| ())
                    };
                    match outcome {
                        Ok(()) => {}
                        Err(e) if e.code() == Code::NotFound => {}
                        Err(e) => errors.push(format!("{:?}: {}", e.code(), e.message())),
                    }
                    ops += 1;
                }
                (ops, errors)
            }));
        }
        // Read the counts while the load runs.
        let mut most = 0;
        while Instant::now() < until {
            most = most.max(node_count(&mut client).await);
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        let (mut ops, mut errors) = (0, Vec::new());
        for t in tasks {
            let (o, e) = t.await.expect("a client task");
            ops += o;
            errors.extend(e);
        }
        assert!(
            errors.is_empty(),
            "{} errors, first: {:?}",
            errors.len(),
            errors.first()
        );
        let stats = client
            .get_stats(GetStatsRequest {})
            .await
            .expect("GetStats")
            .into_inner();
        most = most.max(stats.node_count);
        assert!(ops > 100, "only {ops} operations in {LOAD:?}");
        assert!(most <= 140, "the graph held {most} nodes, cap 140");
        assert!(
            stats.nodes_evicted > 0,
            "the load never reached the node cap: {stats:?}"
        );
        assert!(
            stats.library_paths_evicted > 0,
            "nor the library's: {stats:?}"
        );
        drop(client);
        drop(channel);
        drop(server);
        let store = SledStore::open(&db).expect("the db opens after the load");
        let paths = store.path_count(ws.signature()).expect("paths counted");
        assert!(paths <= 40, "{paths} library paths, cap 40");
    })
    .await;
}
