//! Criterion benchmarks of the reachability server on the PR2 sorting scenario
//! (`scenarios/sorting.toml`): graph build, uncached graph queries on a warmed graph, and
//! cached answers over gRPC (one QueryPath, a 100-pair QueryHeuristic), with latency
//! percentiles, a trivial-RPC baseline and a 16-client throughput run printed to stderr.
//!
//! Everything is seeded and deterministic (the graph build, the warm-up queries and every query
//! pair). The server runs in-process on a tokio multi-thread runtime, on 127.0.0.1:0, and is
//! called over loopback with the generated client. Run with
//! `cargo bench -p reach-server --bench reach`.

use std::hint::black_box;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{BatchSize, Criterion, SamplingMode};
use nalgebra::Point3;
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use reach_api::proto::reachability_client::ReachabilityClient;
use reach_api::proto::{
    GetWorkspaceRequest, PointPair, QueryHeuristicRequest, QueryHeuristicResponse, QueryPathRequest,
};
use reach_core::graph::{GraphSnapshot, Repairs};
use reach_core::store::MemoryStore;
use reach_core::{Engine, ReachGraph, Workspace};
use reach_server::service::ServeError;
use tokio::runtime::Runtime;
use tokio::task::JoinHandle;
use tonic::transport::{Channel, Endpoint};
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_client::HealthClient;

/// Warm-up queries answered before the uncached-query snapshot is taken.
const WARMUP_QUERIES: usize = 30;
/// Most warm-up pairs drawn (failures are skipped).
const WARMUP_ATTEMPTS: usize = 300;
/// Pairs the uncached-query benchmark cycles through.
const UNCACHED_PAIRS: usize = 50;
/// Pairs of a QueryHeuristic request.
const HEURISTIC_PAIRS: usize = 100;
/// Sequential calls the percentiles are computed over.
const PERCENTILE_CALLS: usize = 10_000;
/// Concurrent clients of the throughput run.
const CLIENTS: usize = 16;
/// Length of each throughput run.
const THROUGHPUT_TIME: Duration = Duration::from_secs(2);

const WARMUP_SEED: u64 = 11;
const UNCACHED_SEED: u64 = 12;
const HEURISTIC_SEED: u64 = 13;

/// Regions query points are drawn from, `([x_min, x_max], [y_min, y_max])`, 5 cm inside the
/// table edges: the three tables, then the two trays. z is drawn in [`Z_RANGE`].
const REGIONS: [([f64; 2], [f64; 2]); 5] = [
    ([1.45, 2.55], [-0.75, 0.75]), // table_middle: x 1.4..2.6, y -0.8..0.8
    ([-0.75, 0.75], [1.65, 2.35]), // table_north: x -0.8..0.8, y 1.6..2.4
    ([-0.75, 0.75], [-2.35, -1.65]), // table_south: x -0.8..0.8, y -2.4..-1.6
    ([-0.15, 0.15], [1.75, 2.05]), // tray_red on table_north, centre (0, 1.9)
    ([-0.15, 0.15], [-2.05, -1.75]), // tray_green on table_south, centre (0, -1.9)
];
/// Heights of query points: 10 to 30 cm above the table tops (z = 0.65).
const Z_RANGE: [f64; 2] = [0.75, 0.95];

/// The pair the cached QueryPath benchmarks ask: the red block to the red tray.
const CACHED_START: [f64; 3] = [1.6, 0.3, 0.75];
const CACHED_GOAL: [f64; 3] = [0.0, 1.9, 0.8];

type Pair = (Point3<f64>, Point3<f64>);

/// The PR2 sorting world with the paper's 200 nodes (the scenario file itself asks for more,
/// for planning), so the figures compare with the paper's graph and with earlier runs.
fn workspace() -> Arc<Workspace> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/sorting.toml");
    let ws = Workspace::load(&path).expect("the PR2 sorting scenario loads");
    let mut params = ws.params().clone();
    params.n_nodes = 200;
    Arc::new(Workspace::new(ws.model_arc(), ws.scene().clone(), params).expect("valid parameters"))
}

fn random_point(rng: &mut SmallRng) -> Point3<f64> {
    let (x, y) = REGIONS[rng.random_range(0..REGIONS.len())];
    Point3::new(
        rng.random_range(x[0]..=x[1]),
        rng.random_range(y[0]..=y[1]),
        rng.random_range(Z_RANGE[0]..=Z_RANGE[1]),
    )
}

/// A start and a goal at least 5 cm apart.
fn random_pair(rng: &mut SmallRng) -> Pair {
    loop {
        let (s, g) = (random_point(rng), random_point(rng));
        if (s - g).norm() >= 0.05 {
            return (s, g);
        }
    }
}

fn random_pairs(seed: u64, n: usize) -> Vec<Pair> {
    let mut rng = SmallRng::seed_from_u64(seed);
    (0..n).map(|_| random_pair(&mut rng)).collect()
}

fn built_graph(ws: &Arc<Workspace>) -> ReachGraph {
    let mut g = ReachGraph::new(Arc::clone(ws));
    let _report = g.build(&mut |_| {}).expect("the graph builds");
    g
}

fn restore(ws: &Arc<Workspace>, snap: &GraphSnapshot) -> ReachGraph {
    ReachGraph::from_snapshot(Arc::clone(ws), snap.clone()).expect("the snapshot restores")
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

/// The value at quantile `q` of sorted `v` (nearest rank).
fn quantile<T: Copy>(sorted: &[T], q: f64) -> T {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn median_u32(mut v: Vec<u32>) -> u32 {
    v.sort_unstable();
    quantile(&v, 0.5)
}

/// `build/sorting_200`: a fresh 200-node graph each iteration.
fn bench_build(c: &mut Criterion, ws: &Arc<Workspace>) {
    let probe = built_graph(ws);
    eprintln!(
        "build/sorting_200: {} nodes, {} edges, {} components",
        probe.node_count(),
        probe.edge_count(),
        probe.components()
    );
    let mut group = c.benchmark_group("build");
    group.sampling_mode(SamplingMode::Flat).sample_size(20);
    group.bench_function("sorting_200", |b| {
        b.iter_batched(
            || ReachGraph::new(Arc::clone(ws)),
            |mut g| {
                let report = g.build(&mut |_| {}).expect("the graph builds");
                black_box(report);
                g
            },
            BatchSize::SmallInput,
        );
    });
    group.finish();
}

/// A built graph after [`WARMUP_QUERIES`] answered random queries (failures skipped).
fn warmed_snapshot(ws: &Arc<Workspace>) -> GraphSnapshot {
    let mut g = built_graph(ws);
    let mut rng = SmallRng::seed_from_u64(WARMUP_SEED);
    let (mut answered, mut tried) = (0usize, 0usize);
    let t = Instant::now();
    while answered < WARMUP_QUERIES && tried < WARMUP_ATTEMPTS {
        tried += 1;
        let (s, goal) = random_pair(&mut rng);
        if g.query(&s, &goal).is_ok() {
            answered += 1;
        }
    }
    assert_eq!(
        answered, WARMUP_QUERIES,
        "too few warm-up queries answered ({answered} of {tried})"
    );
    let counters = g.counters();
    eprintln!(
        "query/uncached: warm-up answered {answered} of {tried} pairs in {:.0} ms; graph now {} \
         nodes, {} edges ({} edges checked, {} removed, {} nodes enhanced so far)",
        ms(t.elapsed()),
        g.node_count(),
        g.edge_count(),
        counters.edges_checked,
        counters.edges_removed,
        counters.nodes_enhanced
    );
    g.snapshot()
}

/// `query/uncached`: a pair the warmed graph has never seen, on a graph restored from the
/// warmed snapshot each iteration (restoring is not timed).
fn bench_query_uncached(c: &mut Criterion, ws: &Arc<Workspace>, snap: &GraphSnapshot) {
    let pairs = random_pairs(UNCACHED_SEED, UNCACHED_PAIRS);

    // One pass over the pairs, each on its own restored graph: success rate and repairs.
    let mut times = Vec::with_capacity(pairs.len());
    let mut repairs: Vec<Repairs> = Vec::new();
    let mut failures: Vec<String> = Vec::new();
    for (s, goal) in &pairs {
        let mut g = restore(ws, snap);
        let t = Instant::now();
        let r = g.query(s, goal);
        times.push(t.elapsed());
        match r {
            Ok(a) => repairs.push(a.repairs),
            Err(e) => failures.push(e.to_string()),
        }
    }
    times.sort_unstable();
    let mean = times.iter().sum::<Duration>() / times.len() as u32;
    eprintln!(
        "query/uncached: {} of {} pairs answered ({:.0} %); one pass, each on a fresh restore: \
         mean {:.2} ms, median {:.2} ms, p90 {:.2} ms, max {:.2} ms",
        repairs.len(),
        pairs.len(),
        100.0 * repairs.len() as f64 / pairs.len() as f64,
        ms(mean),
        ms(quantile(&times, 0.5)),
        ms(quantile(&times, 0.9)),
        ms(quantile(&times, 1.0))
    );
    if !repairs.is_empty() {
        eprintln!(
            "query/uncached: median repairs of answered pairs: edges_checked {}, edges_removed \
             {}, nodes_enhanced {}, replans {}",
            median_u32(repairs.iter().map(|r| r.edges_checked).collect()),
            median_u32(repairs.iter().map(|r| r.edges_removed).collect()),
            median_u32(repairs.iter().map(|r| r.nodes_enhanced).collect()),
            median_u32(repairs.iter().map(|r| r.replans).collect())
        );
    }
    for f in &failures {
        eprintln!("query/uncached: failed pair: {f}");
    }

    let mut group = c.benchmark_group("query");
    group.sampling_mode(SamplingMode::Flat).sample_size(20);
    group.bench_function("uncached", |b| {
        let mut next = 0usize;
        b.iter_batched(
            || {
                let pair = pairs[next % pairs.len()];
                next += 1;
                (restore(ws, snap), pair)
            },
            |(mut g, (s, goal))| {
                let r = g.query(&s, &goal);
                (g, r)
            },
            BatchSize::SmallInput,
        );
    });
    group.finish();
}

/// An in-process server on 127.0.0.1:0.
struct Server {
    addr: SocketAddr,
    shutdown: tokio::sync::oneshot::Sender<()>,
    handle: JoinHandle<Result<(), ServeError>>,
}

impl Server {
    async fn start(engine: Arc<Engine>) -> Server {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("a loopback port");
        let addr = listener.local_addr().expect("the bound address");
        let (shutdown, rx) = tokio::sync::oneshot::channel::<()>();
        let handle = tokio::spawn(reach_server::serve(engine, listener, async move {
            let _ = rx.await;
        }));
        Server {
            addr,
            shutdown,
            handle,
        }
    }

    async fn stop(self) {
        let _ = self.shutdown.send(());
        match tokio::time::timeout(Duration::from_secs(5), self.handle).await {
            Ok(Ok(Ok(()))) => {}
            Ok(Ok(Err(e))) => eprintln!("server on {} stopped with an error: {e}", self.addr),
            Ok(Err(e)) => eprintln!("server on {} panicked: {e}", self.addr),
            Err(_) => eprintln!("server on {} did not stop within 5 s", self.addr),
        }
    }
}

async fn connect(addr: SocketAddr) -> Channel {
    Endpoint::from_shared(format!("http://{addr}"))
        .expect("a valid URI")
        .connect_timeout(Duration::from_secs(5))
        .timeout(Duration::from_secs(120))
        .tcp_nodelay(true)
        .connect()
        .await
        .expect("the in-process server accepts")
}

fn path_request(s: &Point3<f64>, g: &Point3<f64>) -> QueryPathRequest {
    QueryPathRequest {
        workspace_signature: String::new(),
        start: Some((*s).into()),
        goal: Some((*g).into()),
        ..Default::default()
    }
}

fn heuristic_request(pairs: &[Pair]) -> QueryHeuristicRequest {
    QueryHeuristicRequest {
        workspace_signature: String::new(),
        pairs: pairs
            .iter()
            .map(|(s, g)| PointPair {
                start: Some((*s).into()),
                goal: Some((*g).into()),
            })
            .collect(),
    }
}

/// Latencies of `n` sequential calls of `call` (after `n / 20` unrecorded ones), sorted.
async fn latencies<F, Fut>(n: usize, mut call: F) -> Vec<Duration>
where
    F: FnMut() -> Fut,
    Fut: Future<Output = ()>,
{
    for _ in 0..n / 20 {
        call().await;
    }
    let mut v = Vec::with_capacity(n);
    for _ in 0..n {
        let t = Instant::now();
        call().await;
        v.push(t.elapsed());
    }
    v.sort_unstable();
    v
}

/// p50 and p99 of sorted latencies, printed under `label`.
fn report_latencies(label: &str, sorted: &[Duration]) -> (f64, f64) {
    let (p50, p99) = (us(quantile(sorted, 0.5)), us(quantile(sorted, 0.99)));
    eprintln!(
        "{label}: p50 {p50:.1} us, p99 {p99:.1} us, max {:.1} us over {} sequential calls",
        us(quantile(sorted, 1.0)),
        sorted.len()
    );
    (p50, p99)
}

/// Trivial-RPC baselines over the same loopback: health Check (no engine work) and
/// GetWorkspace (which computes the engine's statistics). Returns the two p50s, microseconds.
fn baselines(rt: &Runtime, channel: &Channel, n: usize, when: &str) -> (f64, f64) {
    rt.block_on(async {
        let health = HealthClient::new(channel.clone());
        let v = latencies(n, || {
            let mut h = health.clone();
            async move {
                let r = h
                    .check(HealthCheckRequest {
                        service: String::new(),
                    })
                    .await
                    .expect("health check");
                black_box(r);
            }
        })
        .await;
        let (health_p50, _) = report_latencies(&format!("baseline/health_check ({when})"), &v);
        let client = ReachabilityClient::new(channel.clone());
        let v = latencies(n, || {
            let mut c = client.clone();
            async move {
                let r = c
                    .get_workspace(GetWorkspaceRequest {})
                    .await
                    .expect("GetWorkspace");
                black_box(r);
            }
        })
        .await;
        let (ws_p50, _) = report_latencies(&format!("baseline/get_workspace ({when})"), &v);
        (health_p50, ws_p50)
    })
}

/// `throughput/16_clients`: cached QueryPath calls from [`CLIENTS`] tasks for `duration`, each
/// task on its own channel, then all on one shared channel.
fn throughput(rt: &Runtime, addr: SocketAddr, req: &QueryPathRequest, duration: Duration) {
    for (label, shared) in [
        ("throughput/16_clients", false),
        ("throughput/16_clients_shared_channel", true),
    ] {
        let (calls, elapsed) = rt.block_on(async {
            let channels: Vec<Channel> = if shared {
                let ch = connect(addr).await;
                (0..CLIENTS).map(|_| ch.clone()).collect()
            } else {
                let mut v = Vec::with_capacity(CLIENTS);
                for _ in 0..CLIENTS {
                    v.push(connect(addr).await);
                }
                v
            };
            // One call per client first, so that connection set-up is not counted.
            let mut clients = Vec::with_capacity(CLIENTS);
            for ch in channels {
                let mut c = ReachabilityClient::new(ch);
                let r = c.query_path(req.clone()).await.expect("QueryPath");
                assert!(r.into_inner().from_library, "the pair is cached");
                clients.push(c);
            }
            let start = Instant::now();
            let end = start + duration;
            let tasks: Vec<JoinHandle<u64>> = clients
                .into_iter()
                .map(|mut c| {
                    let req = req.clone();
                    tokio::spawn(async move {
                        let mut n = 0u64;
                        while Instant::now() < end {
                            let r = c.query_path(req.clone()).await.expect("QueryPath");
                            black_box(r);
                            n += 1;
                        }
                        n
                    })
                })
                .collect();
            let mut calls = 0u64;
            for t in tasks {
                calls += t.await.expect("a client task");
            }
            (calls, start.elapsed())
        });
        let secs = elapsed.as_secs_f64();
        eprintln!(
            "{label}: {:.0} calls/s ({calls} calls in {secs:.2} s)",
            calls as f64 / secs
        );
    }
}

/// Times one QueryHeuristic request; returns the response and the time.
fn timed_heuristic(
    rt: &Runtime,
    client: &mut ReachabilityClient<Channel>,
    pairs: &[Pair],
) -> (QueryHeuristicResponse, Duration) {
    let req = heuristic_request(pairs);
    rt.block_on(async {
        let t = Instant::now();
        let r = client
            .query_heuristic(req)
            .await
            .expect("QueryHeuristic")
            .into_inner();
        (r, t.elapsed())
    })
}

/// The gRPC benchmarks, baselines and throughput runs. One function of numbered steps (about
/// 180 lines): the steps share one runtime, server, channel and the library the earlier steps
/// filled, and each reads as a paragraph of the report BENCHMARKS.md quotes.
fn bench_grpc(c: &mut Criterion, ws: &Arc<Workspace>, snap: &GraphSnapshot, quick: bool) {
    let n_calls = if quick { 200 } else { PERCENTILE_CALLS };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("a tokio runtime");
    eprintln!(
        "grpc: in-process server and clients on one tokio multi-thread runtime ({} workers)",
        rt.metrics().num_workers()
    );
    let engine = Arc::new(
        Engine::open(Arc::clone(ws), Arc::new(MemoryStore::new())).expect("an engine opens"),
    );
    let _report = engine.build(&mut |_| {}).expect("the graph builds");
    let server = rt.block_on(Server::start(Arc::clone(&engine)));
    let channel = rt.block_on(connect(server.addr));
    let mut client = ReachabilityClient::new(channel.clone());

    let (health_p50, ws_p50) = baselines(&rt, &channel, n_calls, "start");

    // 3. One pair, asked once to fill the library, then cached round trips.
    let (s, g) = (Point3::from(CACHED_START), Point3::from(CACHED_GOAL));
    let req = path_request(&s, &g);
    let first = rt.block_on(async {
        let t = Instant::now();
        let r = client
            .query_path(req.clone())
            .await
            .expect("the cached pair has a path")
            .into_inner();
        (r, t.elapsed())
    });
    assert!(!first.0.from_library, "the library starts empty");
    eprintln!(
        "grpc/query_path: first (uncached) call on the freshly built graph: {:.2} ms, {} \
         waypoints",
        ms(first.1),
        first.0.path.len()
    );
    let second = rt
        .block_on(client.query_path(req.clone()))
        .expect("QueryPath")
        .into_inner();
    assert!(
        second.from_library,
        "the second answer comes from the library"
    );

    let mut group = c.benchmark_group("grpc");
    group.bench_function("query_path_cached", |b| {
        b.iter(|| {
            let r = rt
                .block_on(client.query_path(req.clone()))
                .expect("QueryPath");
            black_box(r)
        });
    });

    let v = rt.block_on(latencies(n_calls, || {
        let mut c = client.clone();
        let req = req.clone();
        async move {
            let r = c.query_path(req).await.expect("QueryPath");
            black_box(r);
        }
    }));
    let (path_p50, _) = report_latencies("grpc/query_path_cached", &v);
    eprintln!(
        "grpc/query_path_cached: p50 = {:.2} x health Check p50, {:.2} x GetWorkspace p50 \
         (baselines taken at start)",
        path_p50 / health_p50,
        path_p50 / ws_p50
    );

    // 4. 100 pairs with paths, all put in the library by a first request.
    let mut rng = SmallRng::seed_from_u64(HEURISTIC_SEED);
    let mut cached: Vec<Pair> = Vec::with_capacity(HEURISTIC_PAIRS);
    let (mut drawn, mut fill_time, mut requests) = (0usize, Duration::ZERO, 0usize);
    while cached.len() < HEURISTIC_PAIRS && drawn < 10 * HEURISTIC_PAIRS {
        let batch: Vec<Pair> = (cached.len()..HEURISTIC_PAIRS)
            .map(|_| random_pair(&mut rng))
            .collect();
        drawn += batch.len();
        let (r, t) = timed_heuristic(&rt, &mut client, &batch);
        if requests == 0 {
            eprintln!(
                "grpc/query_heuristic_100: first request ({} new pairs) on the freshly built \
                 graph: {:.1} ms, {} with a path",
                batch.len(),
                ms(t),
                r.costs.iter().filter(|c| c.is_finite()).count()
            );
        }
        requests += 1;
        fill_time += t;
        cached.extend(
            batch
                .iter()
                .zip(&r.costs)
                .filter(|(_, c)| c.is_finite())
                .map(|(p, _)| *p),
        );
    }
    assert_eq!(cached.len(), HEURISTIC_PAIRS, "too few pairs with a path");
    eprintln!(
        "grpc/query_heuristic_100: {HEURISTIC_PAIRS} pairs with a path found among {drawn} \
         drawn, in {requests} requests, {:.1} ms",
        ms(fill_time)
    );
    let (check, _) = timed_heuristic(&rt, &mut client, &cached);
    assert!(
        check.from_library.iter().all(|&b| b) && check.costs.iter().all(|c| c.is_finite()),
        "every pair is answered from the library"
    );

    // The same 100 pairs, uncached, on a fresh copy of the warmed graph behind its own server.
    let fresh = Arc::new(
        Engine::open(Arc::clone(ws), Arc::new(MemoryStore::new())).expect("an engine opens"),
    );
    fresh.with_graph(|g| *g = restore(ws, snap));
    let fresh_server = rt.block_on(Server::start(fresh));
    let mut fresh_client = ReachabilityClient::new(rt.block_on(connect(fresh_server.addr)));
    let (r, t) = timed_heuristic(&rt, &mut fresh_client, &cached);
    eprintln!(
        "grpc/query_heuristic_100: first, uncached request on a fresh warmed graph: {:.1} ms \
         ({:.2} ms per pair), {} of {} with a path, {} from the library",
        ms(t),
        ms(t) / cached.len() as f64,
        r.costs.iter().filter(|c| c.is_finite()).count(),
        cached.len(),
        r.from_library.iter().filter(|&&b| b).count()
    );
    for reason in r.reasons.iter().filter(|s| !s.is_empty()) {
        eprintln!("grpc/query_heuristic_100: no path on the fresh warmed graph: {reason}");
    }
    drop(fresh_client);
    rt.block_on(fresh_server.stop());

    let hreq = heuristic_request(&cached);
    // About 0.6 ms a request: 50 samples fit the 3 s measurement time.
    group.sample_size(50);
    group.bench_function("query_heuristic_100", |b| {
        b.iter(|| {
            let r = rt
                .block_on(client.query_heuristic(hreq.clone()))
                .expect("QueryHeuristic");
            black_box(r)
        });
    });
    group.finish();

    // 5. Throughput.
    let duration = if quick {
        Duration::from_millis(200)
    } else {
        THROUGHPUT_TIME
    };
    throughput(&rt, server.addr, &req, duration);

    // The baselines again: GetWorkspace computes the engine's statistics, whose latency windows
    // are now full.
    let _ = baselines(&rt, &channel, n_calls, "end");
    let stats = engine.stats();
    eprintln!(
        "engine: {} queries, {} library hits; server-side library latency p50 {:.1} us, p99 \
         {:.1} us (last {})",
        stats.queries,
        stats.library_hits,
        stats.library_latency.p50_us,
        stats.library_latency.p99_us,
        stats.library_latency.count
    );

    drop(client);
    drop(channel);
    rt.block_on(server.stop());
    rt.shutdown_timeout(Duration::from_secs(2));
}

fn config() -> Criterion {
    Criterion::default()
        .measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_secs(1))
}

fn main() {
    // `cargo bench` passes --bench; without it (cargo test --benches) run short loops.
    let quick = !std::env::args().any(|a| a == "--bench");
    let mut c = config().configure_from_args();
    let ws = workspace();
    bench_build(&mut c, &ws);
    let snap = warmed_snapshot(&ws);
    bench_query_uncached(&mut c, &ws, &snap);
    bench_grpc(&mut c, &ws, &snap, quick);
    c.final_summary();
}
