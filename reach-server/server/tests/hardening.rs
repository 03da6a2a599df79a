//! The server under hostile or careless clients, over real TCP on 127.0.0.1 (the binary,
//! started on port 0): echoed input is bounded, oversized requests are RESOURCE_EXHAUSTED and
//! undecodable ones INVALID_ARGUMENT; connections over the cap are refused and logged, calls
//! over a connection's stream limit wait, the limit flags are checked; an expired or cancelled
//! QueryPath / QueryHeuristic is DEADLINE_EXCEEDED (whatever the request's size) or stops, and
//! leaves the graph and the library as they were from then on. Every test is bounded in time and its child is killed
//! even when an assertion fails.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use bytes::{Buf as _, BufMut as _};
use common::Server;
use prost::Message as _;
use reach_api::proto::reachability_client::ReachabilityClient;
use reach_api::proto::{GetStatsRequest, QueryPathRequest};
use reach_server::echo::MAX_ECHO_CHARS;
use reach_server::service::MAX_DECODING_MESSAGE_SIZE;
use tonic::Code;
use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
use tonic::codegen::http::uri::PathAndQuery;
use tonic::transport::Channel;

/// Bound of each test.
const TEST_TIMEOUT: Duration = Duration::from_secs(60);

/// The PR2 description, absolute (the scenario's `robot` key resolves relative to its file).
const ROBOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../robots/pr2");

/// Runs a test body under [`TEST_TIMEOUT`].
async fn bounded(what: &str, body: impl Future<Output = ()>) {
    tokio::time::timeout(TEST_TIMEOUT, body)
        .await
        .unwrap_or_else(|_| panic!("{what} did not finish within {TEST_TIMEOUT:?}"));
}

/// A one-table scenario with a small graph (`n_nodes`), written into `dir`.
fn scenario(dir: &Path, n_nodes: usize) -> PathBuf {
    scenario_with(dir, n_nodes, "")
}

/// [`scenario`] with more `[graph]` lines.
fn scenario_with(dir: &Path, n_nodes: usize, graph: &str) -> PathBuf {
    let text = format!(
        "robot = {ROBOT:?}\nname = \"hardening\"\n\n\
         [[box]]\nname = \"table\"\nkind = \"table\"\nsize = [0.8, 1.2, 0.1]\n\
         position = [1.6, 0.0, 0.6]\n\n\
         [graph]\nbounds_min = [0.3, -1.5, 0.7]\nbounds_max = [2.2, 1.5, 1.1]\n\
         n_nodes = {n_nodes}\nseed = 5\n{graph}"
    );
    let path = dir.join("hardening.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// A codec that sends and receives raw bytes: requests no generated client could send.
#[derive(Debug, Clone, Copy, Default)]
struct RawCodec;

impl Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawCodec;
    type Decoder = RawCodec;

    fn encoder(&mut self) -> RawCodec {
        RawCodec
    }

    fn decoder(&mut self) -> RawCodec {
        RawCodec
    }
}

impl Encoder for RawCodec {
    type Item = Vec<u8>;
    type Error = tonic::Status;

    fn encode(&mut self, item: Vec<u8>, buf: &mut EncodeBuf<'_>) -> Result<(), tonic::Status> {
        buf.put_slice(&item);
        Ok(())
    }
}

impl Decoder for RawCodec {
    type Item = Vec<u8>;
    type Error = tonic::Status;

    fn decode(&mut self, buf: &mut DecodeBuf<'_>) -> Result<Option<Vec<u8>>, tonic::Status> {
        Ok(Some(buf.copy_to_bytes(buf.remaining()).to_vec()))
    }
}

/// Calls `/rlgp.reach.v1.Reachability/{method}` with `body` as the request's bytes.
async fn raw_call(
    channel: &Channel,
    method: &'static str,
    body: Vec<u8>,
) -> Result<Vec<u8>, tonic::Status> {
    let mut grpc = tonic::client::Grpc::new(channel.clone());
    grpc.ready().await.unwrap();
    let path = PathAndQuery::try_from(format!("/rlgp.reach.v1.Reachability/{method}")).unwrap();
    grpc.unary(tonic::Request::new(body), path, RawCodec)
        .await
        .map(tonic::Response::into_inner)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn echoed_input_is_bounded() {
    bounded("echoed_input_is_bounded", async {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("server.log");
        let server = Server::start_log_to(
            &scenario(dir.path(), 20),
            &dir.path().join("db"),
            &["--no-build"],
            "info",
            &log,
        );
        let mut client = ReachabilityClient::new(server.channel().await);
        // A 1 MiB wrong signature: the status names it by its first 64 characters and its
        // length (the message used to carry all of it, over a client's metadata limit).
        let wrong = "z".repeat(1 << 20);
        let e = client
            .query_path(QueryPathRequest {
                workspace_signature: wrong,
                ..QueryPathRequest::default()
            })
            .await
            .expect_err("a wrong signature");
        assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
        let m = e.message();
        assert!(
            m.len() < 400,
            "{} bytes: {}",
            m.len(),
            &m[..400.min(m.len())]
        );
        assert!(
            m.contains(&format!(
                "{}... (1048576 bytes)",
                "z".repeat(MAX_ECHO_CHARS)
            )),
            "{m}"
        );
        assert!(!m.contains(&"z".repeat(MAX_ECHO_CHARS + 1)), "{m}");
        // A short wrong signature is echoed whole.
        let e = client
            .query_path(QueryPathRequest {
                workspace_signature: "not-this-one".into(),
                ..QueryPathRequest::default()
            })
            .await
            .expect_err("a wrong signature");
        assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
        assert!(
            e.message().contains("the request is for not-this-one, "),
            "{}",
            e.message()
        );
        // The INFO log line of the failed request carries the same bounded text.
        let text = std::fs::read_to_string(&log).unwrap();
        let line = text
            .lines()
            .find(|l| l.contains("(1048576 bytes)"))
            .unwrap_or_else(|| panic!("no log line names the signature's length:\n{text}"));
        assert!(line.len() < 1000, "{} bytes in one log line", line.len());
        assert!(text.len() < 64 * 1024, "{} bytes of log", text.len());
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn oversized_and_undecodable_requests_get_their_codes() {
    bounded(
        "oversized_and_undecodable_requests_get_their_codes",
        async {
            let dir = tempfile::tempdir().unwrap();
            let server = Server::start_logged(
                &scenario(dir.path(), 20),
                &dir.path().join("db"),
                &["--no-build"],
                "info",
            );
            let channel = server.channel().await;

            // One byte over the decoding limit: RESOURCE_EXHAUSTED (tonic says OUT_OF_RANGE).
            let e = raw_call(
                &channel,
                "QueryPath",
                vec![0; MAX_DECODING_MESSAGE_SIZE + 1],
            )
            .await
            .expect_err("over the limit");
            assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
            assert!(
                e.message()
                    .contains(&format!("{}", MAX_DECODING_MESSAGE_SIZE + 1))
                    && e.message()
                        .contains(&format!("{MAX_DECODING_MESSAGE_SIZE}")),
                "the size and the limit are named: {}",
                e.message()
            );

            // Bytes that are not a QueryPathRequest (a string field running past the end).
            for method in ["QueryPath", "QueryHeuristic", "GetStats"] {
                let e = raw_call(&channel, method, vec![0x0a, 0x7f, b'x'])
                    .await
                    .expect_err("undecodable");
                assert_eq!(e.code(), Code::InvalidArgument, "{method}: {e:?}");
                assert!(
                    e.message().contains("does not decode"),
                    "{method}: {}",
                    e.message()
                );
            }

            // The same paths with well-formed bytes decode: GetStats answers, and a QueryPath
            // for another workspace gets as far as the signature check.
            let stats = raw_call(&channel, "GetStats", GetStatsRequest {}.encode_to_vec())
                .await
                .expect("GetStats decodes");
            assert!(reach_api::proto::Stats::decode(stats.as_slice()).is_ok());
            let ask = QueryPathRequest {
                workspace_signature: "other".into(),
                ..QueryPathRequest::default()
            };
            let e = raw_call(&channel, "QueryPath", ask.encode_to_vec())
                .await
                .expect_err("a wrong signature");
            assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
            // Large but under the limit: decoded and answered (FAILED_PRECONDITION, not a size error).
            let ask = QueryPathRequest {
                workspace_signature: "y".repeat(MAX_DECODING_MESSAGE_SIZE - 64),
                ..QueryPathRequest::default()
            };
            let e = raw_call(&channel, "QueryPath", ask.encode_to_vec())
                .await
                .expect_err("a wrong signature");
            assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
        },
    )
    .await;
}

/// A channel to `addr` that connects now (bounded); the error when the server will not have it.
async fn try_connect(addr: &str) -> Result<Channel, tonic::transport::Error> {
    tonic::transport::Endpoint::from_shared(format!("http://{addr}"))
        .unwrap()
        .connect_timeout(Duration::from_secs(5))
        .timeout(Duration::from_secs(30))
        .connect()
        .await
}

async fn stats(channel: &Channel) -> Result<reach_api::proto::Stats, tonic::Status> {
    ReachabilityClient::new(channel.clone())
        .get_stats(GetStatsRequest {})
        .await
        .map(tonic::Response::into_inner)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_over_the_cap_are_refused_and_logged() {
    bounded("connections_over_the_cap_are_refused_and_logged", async {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("server.log");
        let server = Server::start_log_to(
            &scenario(dir.path(), 20),
            &dir.path().join("db"),
            &["--no-build", "--max-connections", "2"],
            "info",
            &log,
        );
        // Two connections fit under the cap and are served.
        let a = try_connect(&server.addr)
            .await
            .expect("the first connection");
        let b = try_connect(&server.addr)
            .await
            .expect("the second connection");
        stats(&a).await.expect("served");
        stats(&b).await.expect("served");
        // The third is closed as soon as it is accepted.
        match try_connect(&server.addr).await {
            Err(_) => {}
            Ok(c) => {
                stats(&c)
                    .await
                    .expect_err("a connection over the cap is not served");
            }
        }
        let text = std::fs::read_to_string(&log).unwrap();
        let line = text
            .lines()
            .find(|l| l.contains("refused a connection from 127.0.0.1:"))
            .unwrap_or_else(|| panic!("no WARN line about the refusal in:\n{text}"));
        assert!(
            line.contains("WARN") && line.contains("--max-connections 2"),
            "{line}"
        );
        // Closing one frees its place (the server notices the close within a moment).
        drop(a);
        let t0 = std::time::Instant::now();
        let c = loop {
            if let Ok(c) = try_connect(&server.addr).await
                && stats(&c).await.is_ok()
            {
                break c;
            }
            assert!(t0.elapsed() < Duration::from_secs(20), "no place freed");
            tokio::time::sleep(Duration::from_millis(50)).await;
        };
        stats(&b)
            .await
            .expect("the second connection is still served");
        drop(c);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calls_beyond_the_stream_limit_wait_for_a_free_stream() {
    use tonic_health::pb::HealthCheckRequest;
    use tonic_health::pb::health_client::HealthClient;
    bounded(
        "calls_beyond_the_stream_limit_wait_for_a_free_stream",
        async {
            let dir = tempfile::tempdir().unwrap();
            let server = Server::start_logged(
                &scenario(dir.path(), 20),
                &dir.path().join("db"),
                &["--no-build", "--max-concurrent-streams", "1"],
                "info",
            );
            let one = server.channel().await;
            // A health Watch is a stream that stays open: it holds the connection's one stream.
            let watch = HealthClient::new(one.clone())
                .watch(HealthCheckRequest {
                    service: String::new(),
                })
                .await
                .expect("Watch")
                .into_inner();
            let mut queued = tonic::Request::new(GetStatsRequest {});
            queued.set_timeout(Duration::from_millis(500));
            let r = ReachabilityClient::new(one.clone()).get_stats(queued).await;
            assert!(r.is_err(), "a second stream on the connection waits: {r:?}");
            // Another connection has its own stream.
            let other = server.channel().await;
            stats(&other).await.expect("another connection is served");
            // Once the Watch ends, the first connection's calls go through again.
            drop(watch);
            let t0 = std::time::Instant::now();
            while stats(&one).await.is_err() {
                assert!(
                    t0.elapsed() < Duration::from_secs(20),
                    "the stream was not freed"
                );
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        },
    )
    .await;
}

#[test]
fn limit_flags_are_documented_and_checked() {
    let bin = env!("CARGO_BIN_EXE_reach-server");
    let help = std::process::Command::new(bin)
        .arg("--help")
        .output()
        .unwrap();
    assert!(help.status.success());
    let help = String::from_utf8_lossy(&help.stdout);
    for flag in [
        "--reflection",
        "--max-connections",
        "--max-concurrent-streams",
        "--keepalive-interval",
        "--keepalive-timeout",
        "--tcp-keepalive",
    ] {
        assert!(help.contains(flag), "{flag} is not in --help:\n{help}");
    }
    for (flag, bad) in [
        ("--max-connections", "0"),
        ("--max-concurrent-streams", "0"),
        ("--keepalive-timeout", "0"),
        ("--tcp-keepalive", "a-while"),
    ] {
        let out = std::process::Command::new(bin)
            .args(["--scenario", "unused.toml", flag, bad])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{flag} {bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(flag), "{flag} {bad}: {err}");
    }
}

/// Points in the scenario's box from a seeded generator: mostly questions the library has not
/// seen (many unreachable, each then costing the IK's every attempt).
fn fresh_pairs(n: usize, seed: u64) -> Vec<reach_api::proto::PointPair> {
    let mut state = seed;
    let mut uniform = |lo: f64, hi: f64| {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        lo + (hi - lo) * ((state >> 11) as f64 / (1u64 << 53) as f64)
    };
    let mut point = || common::p3([uniform(0.3, 2.2), uniform(-1.5, 1.5), uniform(0.7, 1.1)]);
    (0..n)
        .map(|_| reach_api::proto::PointPair {
            start: point(),
            goal: point(),
        })
        .collect()
}

/// What changes when the graph or the library does work.
fn work(s: &reach_api::proto::Stats) -> (u64, u64, u64, u64, u64) {
    (
        s.queries,
        s.graph_queries,
        s.edges_checked,
        s.node_count,
        s.edge_count,
    )
}

/// Waits for the graph of the server on `channel` (built at start).
async fn ready(channel: &Channel) {
    common::wait_serving(channel, "", Duration::from_secs(40)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_expired_query_path_is_deadline_exceeded_and_stores_nothing() {
    bounded(
        "an_expired_query_path_is_deadline_exceeded_and_stores_nothing",
        async {
            let dir = tempfile::tempdir().unwrap();
            // Every edge check visits at least 100000 states: one uncached query checks many
            // edges, each far longer than a millisecond, so it outlasts the deadline below.
            let scenario = scenario_with(
                dir.path(),
                60,
                "min_edge_steps = 100000\nmax_edge_states = 1000000\n",
            );
            let server = Server::start_logged(&scenario, &dir.path().join("db"), &[], "info");
            let channel = server.channel().await;
            ready(&channel).await;
            let mut client = ReachabilityClient::new(channel.clone());
            let ask = QueryPathRequest {
                start: common::p3([1.4, 0.4, 0.8]),
                goal: common::p3([0.6, 1.0, 0.9]),
                ..QueryPathRequest::default()
            };
            let before = stats(&channel).await.unwrap();
            let expiring = |timeout: Duration| {
                let mut r = tonic::Request::new(ask.clone());
                r.set_timeout(timeout);
                r
            };
            let t0 = std::time::Instant::now();
            let e = client
                .query_path(expiring(Duration::from_millis(1000)))
                .await
                .expect_err("expires");
            eprintln!("QueryPath expired after {:?}: {e:?}", t0.elapsed());
            assert_eq!(e.code(), Code::DeadlineExceeded, "{e:?}");
            // The stopped query ends its work: from a moment after the answer on, nothing changes.
            tokio::time::sleep(Duration::from_millis(1000)).await;
            let after = stats(&channel).await.unwrap();
            tokio::time::sleep(Duration::from_millis(2500)).await;
            let later = stats(&channel).await.unwrap();
            assert_eq!(
                work(&after),
                work(&later),
                "work went on after the deadline"
            );
            assert_eq!(
                after.failures, before.failures,
                "a stopped query is not a failure"
            );
            assert!(after.queries > before.queries, "the query was asked");
            // Nothing was stored: asked again, the question is not a library hit (which would be
            // answered at once) but expires again.
            let e = client
                .query_path(expiring(Duration::from_millis(1000)))
                .await
                .expect_err("not in the library");
            assert_eq!(e.code(), Code::DeadlineExceeded, "{e:?}");
        },
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn large_and_cancelled_heuristic_calls_stop() {
    bounded("large_and_cancelled_heuristic_calls_stop", async {
        let dir = tempfile::tempdir().unwrap();
        let server = Server::start_logged(
            &scenario(dir.path(), 60),
            &dir.path().join("db"),
            &[],
            "info",
        );
        let channel = server.channel().await;
        ready(&channel).await;

        // 100000 pairs (6.5 MB) with a deadline: DEADLINE_EXCEEDED (it was tonic's CANCELLED
        // "Timeout expired" when decoding used up part of the budget).
        let mut big = tonic::Request::new(reach_api::proto::QueryHeuristicRequest {
            workspace_signature: String::new(),
            pairs: fresh_pairs(reach_server::MAX_HEURISTIC_PAIRS, 7),
        });
        big.set_timeout(Duration::from_millis(2500));
        let t0 = std::time::Instant::now();
        let e = ReachabilityClient::new(channel.clone())
            .query_heuristic(big)
            .await
            .expect_err("expires");
        eprintln!("100000 pairs expired after {:?}: {e:?}", t0.elapsed());
        assert_eq!(e.code(), Code::DeadlineExceeded, "{e:?}");
        tokio::time::sleep(Duration::from_millis(1000)).await;
        let after = stats(&channel).await.unwrap();
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let later = stats(&channel).await.unwrap();
        assert_eq!(
            work(&after),
            work(&later),
            "work went on after the deadline"
        );

        // A call the client abandons: while it runs the graph answers pair after pair; once it
        // is cancelled nothing changes any more.
        let call = {
            let channel = channel.clone();
            tokio::spawn(async move {
                ReachabilityClient::new(channel)
                    .query_heuristic(reach_api::proto::QueryHeuristicRequest {
                        workspace_signature: String::new(),
                        pairs: fresh_pairs(5000, 11),
                    })
                    .await
            })
        };
        let start = stats(&channel).await.unwrap();
        let t0 = std::time::Instant::now();
        loop {
            let now = stats(&channel).await.unwrap();
            if now.graph_queries >= start.graph_queries + 3 {
                break;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "the call does no work: {now:?}"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        call.abort();
        assert!(call.await.is_err(), "the call was cancelled, not finished");
        tokio::time::sleep(Duration::from_millis(1000)).await;
        let after = stats(&channel).await.unwrap();
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let later = stats(&channel).await.unwrap();
        assert!(after.graph_queries >= start.graph_queries + 3);
        assert_eq!(work(&after), work(&later), "work went on after the cancel");
    })
    .await;
}

#[test]
fn the_connection_cap_fits_under_the_open_file_limit() {
    // Under `ulimit -n 64` the default cap (256) would run the server out of descriptors: it is
    // lowered to 32, and said so at start.
    let dir = tempfile::tempdir().unwrap();
    let scenario = scenario(dir.path(), 20);
    let db = dir.path().join("db");
    let bin = env!("CARGO_BIN_EXE_reach-server");
    let run = |extra: &str| {
        let script = format!(
            "ulimit -n 64 && exec \"$0\" --scenario \"$1\" --db \"$2\" --listen 127.0.0.1:0 \
             --no-build {extra} & pid=$!; sleep 2; kill $pid; wait $pid"
        );
        let out = std::process::Command::new("sh")
            .args(["-c", &script, bin])
            .arg(&scenario)
            .arg(&db)
            .env("RUST_LOG", "info")
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    let log = run("");
    assert!(
        log.contains("--max-connections 256 lowered to 32: the open-file limit is 64"),
        "{log}"
    );
    assert!(log.contains("max_connections=32"), "{log}");
    // A cap that fits is kept, without a warning.
    let log = run("--max-connections 20");
    assert!(!log.contains("lowered"), "{log}");
    assert!(log.contains("max_connections=20"), "{log}");
}

#[test]
fn an_error_with_stderr_on_a_full_disk_exits_1_not_by_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full");
    let Ok(full) = full else {
        eprintln!("note: /dev/full is not there; skipped");
        return;
    };
    let status = common::server_command(
        &dir.path().join("no-such-scenario.toml"),
        &dir.path().join("db"),
        &[],
        "info",
    )
    .stdout(std::process::Stdio::null())
    .stderr(full)
    .status()
    .unwrap();
    // 101 is a panic (eprintln! panics when it cannot write).
    assert_eq!(status.code(), Some(1), "{status:?}");
}
