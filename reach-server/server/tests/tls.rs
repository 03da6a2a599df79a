//! TLS and bearer tokens over real connections on 127.0.0.1: a CA and a server certificate made
//! at test time (rcgen), the server started with `--tls-cert`, `--tls-key` and `--token-file`.
//! A client that trusts the CA and sends a token is answered as its role allows; one without a
//! token is UNAUTHENTICATED, a `query` token asking for BuildGraph or GetGraph PERMISSION_DENIED,
//! a plaintext client gets no answer, one that does not trust the CA fails its handshake, and a
//! health check needs no token. A non-loopback `--listen` without TLS and tokens is refused
//! before anything is bound; bad token files are refused naming the line.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use common::{Server, p3};
use reach_api::proto::reachability_client::ReachabilityClient;
use reach_api::proto::{GetGraphRequest, GetStatsRequest, GetWorkspaceRequest, QueryPathRequest};
use tonic::Code;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_client::HealthClient;

const ROBOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../robots/pr2");
const ADMIN: &str = "admin-token-0123456789abcdef";
const QUERY: &str = "query-token-0123456789abcdef";

/// A small table scene with a 60-node graph.
fn scenario(dir: &Path) -> PathBuf {
    let text = format!(
        "robot = \"{ROBOT}\"\nname = \"tls\"\n[[box]]\nname = \"table\"\nkind = \"table\"\n\
         size = [0.8, 1.0, 0.1]\nposition = [1.4, 0.0, 0.6]\n[graph]\nn_nodes = 60\n\
         bounds_min = [0.2, -1.2, 0.7]\nbounds_max = [2.0, 1.2, 1.1]\nseed = 5\n"
    );
    let file = dir.join("tls.toml");
    std::fs::write(&file, text).unwrap();
    file
}

/// A CA and a certificate for `localhost` and 127.0.0.1 signed by it, written as PEM files:
/// (ca.pem, server.pem, server.key).
fn certificates(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair};
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca_params
        .distinguished_name
        .push(DnType::CommonName, "rlgp test CA");
    let ca_key = KeyPair::generate().unwrap();
    let ca = ca_params.self_signed(&ca_key).unwrap();
    let issuer = Issuer::new(ca_params, ca_key);
    let mut params =
        CertificateParams::new(vec!["localhost".to_owned(), "127.0.0.1".to_owned()]).unwrap();
    params
        .distinguished_name
        .push(DnType::CommonName, "reach-server test");
    let key = KeyPair::generate().unwrap();
    let cert = params.signed_by(&key, &issuer).unwrap();
    let files = (
        dir.join("ca.pem"),
        dir.join("server.pem"),
        dir.join("server.key"),
    );
    std::fs::write(&files.0, ca.pem()).unwrap();
    std::fs::write(&files.1, cert.pem()).unwrap();
    std::fs::write(&files.2, key.serialize_pem()).unwrap();
    files
}

async fn tls_channel(addr: &str, ca: &Path) -> Result<Channel, tonic::transport::Error> {
    let port = addr.rsplit(':').next().unwrap();
    let tls = ClientTlsConfig::new()
        .ca_certificate(Certificate::from_pem(std::fs::read(ca).unwrap()))
        .domain_name("localhost");
    Endpoint::from_shared(format!("https://localhost:{port}"))
        .unwrap()
        .tls_config(tls)?
        .connect_timeout(Duration::from_secs(10))
        .timeout(Duration::from_secs(30))
        .connect()
        .await
}

fn with_token<T>(message: T, token: Option<&str>) -> tonic::Request<T> {
    let mut r = tonic::Request::new(message);
    if let Some(t) = token {
        r.metadata_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
    }
    r
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_with_tokens_answers_each_role_as_it_may() {
    let body = async {
        let dir = tempfile::tempdir().unwrap();
        let scenario = scenario(dir.path());
        let (ca, cert, key) = certificates(dir.path());
        let tokens = dir.path().join("tokens");
        std::fs::write(&tokens, format!("# test\nadmin {ADMIN}\nquery {QUERY}\n")).unwrap();
        let (cert, key, tokens) = (
            cert.display().to_string(),
            key.display().to_string(),
            tokens.display().to_string(),
        );
        let server = Server::start(
            &scenario,
            &dir.path().join("db"),
            &[
                "--tls-cert",
                &cert,
                "--tls-key",
                &key,
                "--token-file",
                &tokens,
            ],
        );
        let channel = tls_channel(&server.addr, &ca).await.expect("a TLS channel");
        // Health needs no token (probes).
        let mut health = HealthClient::new(channel.clone());
        let mut serving = false;
        for _ in 0..300 {
            let status = health
                .check(HealthCheckRequest {
                    service: String::new(),
                })
                .await
                .expect("health without a token")
                .into_inner()
                .status;
            if status == 1 {
                serving = true;
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert!(serving, "the server became SERVING over TLS");

        let mut client = ReachabilityClient::new(channel.clone());
        let e = client
            .get_workspace(GetWorkspaceRequest {})
            .await
            .expect_err("no token");
        assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
        assert!(e.message().contains("Bearer"), "{}", e.message());
        let e = client
            .get_workspace(with_token(
                GetWorkspaceRequest {},
                Some("guessed-token-00000000"),
            ))
            .await
            .expect_err("a wrong token");
        assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");

        // A query token: questions yes, the whole graph no.
        let ws = client
            .get_workspace(with_token(GetWorkspaceRequest {}, Some(QUERY)))
            .await
            .expect("a query token may read the workspace")
            .into_inner();
        assert!(ws.built);
        let asked = client
            .query_path(with_token(
                QueryPathRequest {
                    workspace_signature: String::new(),
                    start: p3([1.3, 0.3, 0.8]),
                    goal: p3([1.3, -0.3, 0.8]),
                    start_configuration: None,
                    goal_configuration: None,
                },
                Some(QUERY),
            ))
            .await;
        if let Err(e) = &asked {
            assert_eq!(
                e.code(),
                Code::NotFound,
                "a query token may ask for paths: {e:?}"
            );
        }
        let e = client
            .get_graph(with_token(GetGraphRequest::default(), Some(QUERY)))
            .await
            .expect_err("GetGraph needs admin");
        assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
        assert!(e.message().contains("admin"), "{}", e.message());
        client
            .get_stats(with_token(GetStatsRequest {}, Some(QUERY)))
            .await
            .expect("a query token may read stats");
        // An admin token may do everything.
        let g = client
            .get_graph(with_token(GetGraphRequest::default(), Some(ADMIN)))
            .await
            .expect("an admin token reads the graph")
            .into_inner();
        assert!(g.nodes.len() >= 60, "{} nodes", g.nodes.len());

        // Plaintext to a TLS server: no answer.
        let plain = Endpoint::from_shared(format!("http://{}", server.addr))
            .unwrap()
            .connect_timeout(Duration::from_secs(5))
            .timeout(Duration::from_secs(5))
            .connect()
            .await;
        if let Ok(plain) = plain {
            let e = ReachabilityClient::new(plain)
                .get_workspace(with_token(GetWorkspaceRequest {}, Some(ADMIN)))
                .await
                .expect_err("plaintext to a TLS port");
            assert_ne!(e.code(), Code::Ok);
        }
        // A client that trusts another CA: the handshake fails.
        let other = tempfile::tempdir().unwrap();
        let (other_ca, _, _) = certificates(other.path());
        let untrusted = match tls_channel(&server.addr, &other_ca).await {
            Err(_) => true,
            Ok(c) => ReachabilityClient::new(c)
                .get_workspace(with_token(GetWorkspaceRequest {}, Some(ADMIN)))
                .await
                .is_err(),
        };
        assert!(untrusted, "a certificate from an unknown CA was accepted");
    };
    tokio::time::timeout(Duration::from_secs(90), body)
        .await
        .expect("the TLS test finished in time");
}

/// Runs the binary with `args` (no `--listen` of the harness) and `env` (the token variables
/// of the test's own environment removed) and returns its exit code and stderr. A binary that
/// has not exited after 30 s (it should have refused to start) is killed: `None`.
fn run(args: &[&str], env: &[(&str, &str)]) -> (Option<i32>, String) {
    use std::io::Read as _;
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_reach-server"));
    c.args(args)
        .env_remove("RLGP_ADMIN_TOKEN")
        .env_remove("RLGP_QUERY_TOKEN")
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = c.spawn().unwrap();
    let until = std::time::Instant::now() + Duration::from_secs(30);
    let code = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status.code();
        }
        if std::time::Instant::now() > until {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    let _ = child.stderr.take().unwrap().read_to_string(&mut err);
    (code, err)
}

#[test]
fn a_non_loopback_listen_without_tls_and_tokens_is_refused_before_binding() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = scenario(dir.path()).display().to_string();
    let db = dir.path().join("db").display().to_string();
    let (code, err) = run(
        &[
            "--scenario",
            &scenario,
            "--db",
            &db,
            "--listen",
            "0.0.0.0:0",
            "--no-build",
        ],
        &[],
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("refusing") && err.contains("TLS") && err.contains("tokens"),
        "{err}"
    );
    assert!(err.contains("--insecure"), "{err}");
    assert!(
        !Path::new(&db).exists(),
        "nothing was opened before the refusal"
    );
    // Tokens alone are not enough.
    let (code, err) = run(
        &[
            "--scenario",
            &scenario,
            "--db",
            &db,
            "--listen",
            "0.0.0.0:0",
            "--no-build",
        ],
        &[("RLGP_ADMIN_TOKEN", ADMIN)],
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("TLS") && !err.contains("tokens ("), "{err}");
}

#[test]
fn bad_tokens_are_refused_naming_where() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = scenario(dir.path()).display().to_string();
    let db = dir.path().join("db").display().to_string();
    let tokens = dir.path().join("tokens");
    std::fs::write(&tokens, format!("admin {ADMIN}\nowner {QUERY}\n")).unwrap();
    let tokens = tokens.display().to_string();
    let (code, err) = run(
        &[
            "--scenario",
            &scenario,
            "--db",
            &db,
            "--token-file",
            &tokens,
            "--no-build",
            "--listen",
            "127.0.0.1:0",
        ],
        &[],
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("line 2") && err.contains("owner"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    let (code, err) = run(
        &[
            "--scenario",
            &scenario,
            "--db",
            &db,
            "--no-build",
            "--listen",
            "127.0.0.1:0",
        ],
        &[("RLGP_QUERY_TOKEN", "short")],
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("RLGP_QUERY_TOKEN") && err.contains("16"),
        "{err}"
    );
}

/// `reach-probe` with `args`: exit code and stderr.
fn probe(args: &[&str]) -> (Option<i32>, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_reach-probe"))
        .args(args)
        .env_remove("RLGP_TLS_CA")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn reach_probe_says_whether_the_server_is_serving() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = scenario(dir.path());
    let (ca, cert, key) = certificates(dir.path());
    let (cert, key, ca) = (
        cert.display().to_string(),
        key.display().to_string(),
        ca.display().to_string(),
    );
    // Not built: NOT_SERVING, exit 1 with one line naming it.
    let waiting = Server::start(&scenario, &dir.path().join("a"), &["--no-build"]);
    let (code, err) = probe(&["--addr", &waiting.addr]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("NOT_SERVING") && err.trim().lines().count() == 1,
        "{err}"
    );
    drop(waiting);
    // Built, over TLS: SERVING, exit 0 (the build of 60 nodes takes a moment).
    let tls = Server::start(
        &scenario,
        &dir.path().join("b"),
        &["--tls-cert", &cert, "--tls-key", &key],
    );
    let port = tls.addr.rsplit(':').next().unwrap().to_owned();
    let url = format!("https://localhost:{port}");
    let mut served = None;
    for _ in 0..300 {
        let (code, err) = probe(&["--addr", &url, "--tls-ca", &ca]);
        if code == Some(0) {
            served = Some(err);
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(served.is_some(), "the TLS server never probed SERVING");
    // Without the CA the handshake fails; a closed port cannot be reached.
    let (code, err) = probe(&["--addr", &url, "--timeout", "2"]);
    assert_eq!(code, Some(1), "{err}");
    drop(tls);
    let (code, err) = probe(&["--addr", &format!("127.0.0.1:{port}"), "--timeout", "2"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("cannot reach") || err.contains("health check"),
        "{err}"
    );
}
