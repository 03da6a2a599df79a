//! The server under hostile or careless clients, over real TCP on 127.0.0.1 (the binary,
//! started on port 0): echoed input is bounded, oversized requests are RESOURCE_EXHAUSTED and
//! undecodable ones INVALID_ARGUMENT; connections over the cap are refused and logged, calls
//! over a connection's stream limit wait, the limit flags are checked. Every test is bounded in time and its child is killed
//! even when an assertion fails.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use bytes::{Buf as _, BufMut as _};
use common::Server;
use prost::Message as _;
use reach_server::echo::MAX_ECHO_CHARS;
use reach_server::proto::reachability_client::ReachabilityClient;
use reach_server::proto::{GetStatsRequest, QueryPathRequest};
use reach_server::service::MAX_DECODING_MESSAGE_SIZE;
use tonic::Code;
use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
use tonic::codegen::http::uri::PathAndQuery;
use tonic::transport::Channel;

/// Bound of each test.
const TEST_TIMEOUT: Duration = Duration::from_secs(60);

/// The PR2 description, absolute (the scenario's `robot` key resolves relative to its file).
const ROBOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/pr2");

/// Runs a test body under [`TEST_TIMEOUT`].
async fn bounded(what: &str, body: impl Future<Output = ()>) {
    tokio::time::timeout(TEST_TIMEOUT, body)
        .await
        .unwrap_or_else(|_| panic!("{what} did not finish within {TEST_TIMEOUT:?}"));
}

/// A one-table scenario with a small graph (`n_nodes`), written into `dir`.
fn scenario(dir: &Path, n_nodes: usize) -> PathBuf {
    let text = format!(
        "robot = {ROBOT:?}\nname = \"hardening\"\n\n\
         [[box]]\nname = \"table\"\nkind = \"table\"\nsize = [0.8, 1.2, 0.1]\n\
         position = [1.6, 0.0, 0.6]\n\n\
         [graph]\nbounds_min = [0.3, -1.5, 0.7]\nbounds_max = [2.2, 1.5, 1.1]\n\
         n_nodes = {n_nodes}\nseed = 5\n"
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
        let server = Server::start_logged(
            &scenario(dir.path(), 20),
            &dir.path().join("db"),
            &["--no-build"],
            "info",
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
            assert!(reach_server::proto::Stats::decode(stats.as_slice()).is_ok());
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

async fn stats(channel: &Channel) -> Result<reach_server::proto::Stats, tonic::Status> {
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
