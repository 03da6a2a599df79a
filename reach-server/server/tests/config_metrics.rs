//! Settings from a config file, `RLGP_*` variables and flags (in that order of precedence,
//! checked by `--print-config`, bad ones named with their file), and the Prometheus endpoint of
//! `--metrics-listen`: its figures follow the calls made (a library and a graph answer, a
//! refused call), and without the flag there is none.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;

use std::io::{Read as _, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{Server, p3, wait_serving};
use reach_api::proto::reachability_client::ReachabilityClient;
use reach_api::proto::{GetWorkspaceRequest, QueryPathRequest};
use reach_server::service::SERVICE_NAME;

fn scenario(dir: &Path) -> PathBuf {
    let robot = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/pr2");
    let text = format!(
        "robot = {robot:?}\nname = \"metrics\"\n\n[[box]]\nname = \"table\"\nkind = \"table\"\n\
         size = [0.8, 1.2, 0.05]\nposition = [1.5, 0.0, 0.7]\n\n[graph]\nn_nodes = 40\n",
        robot = robot.display().to_string()
    );
    let path = dir.join("metrics.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Runs the binary with `args` and `env` (every RLGP_* variable of the test's own environment
/// removed first): exit code, stdout, stderr.
fn run(args: &[&str], env: &[(&str, &str)]) -> (Option<i32>, String, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_reach-server"));
    for (k, _) in std::env::vars() {
        if k.starts_with("RLGP_") {
            c.env_remove(k);
        }
    }
    let out = c
        .args(args)
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The line of `key` in `--print-config` output.
fn setting<'a>(out: &'a str, key: &str) -> &'a str {
    out.lines()
        .find(|l| l.starts_with(&format!("{key} = ")))
        .unwrap_or_else(|| panic!("no {key} in {out}"))
}

#[test]
fn flags_beat_variables_beat_the_file_beat_defaults() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = scenario(dir.path());
    let config = dir.path().join("server.toml");
    std::fs::write(
        &config,
        format!(
            "scenario = {:?}\nlisten = \"127.0.0.1:6001\"\nmax_library_paths = 500\n\
             max-nodes = 900\nreflection = true\n",
            scenario.display().to_string()
        ),
    )
    .unwrap();
    let config = config.display().to_string();
    let (code, out, err) = run(
        &["--config", &config, "--print-config", "--max-nodes", "1200"],
        &[
            ("RLGP_LISTEN", "127.0.0.1:6002"),
            ("RLGP_MAX_LIBRARY_PATHS", "700"),
        ],
    );
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(
        setting(&out, "listen"),
        "listen = \"127.0.0.1:6002\"  # RLGP_LISTEN"
    );
    assert_eq!(
        setting(&out, "max_library_paths"),
        "max_library_paths = 700  # RLGP_MAX_LIBRARY_PATHS"
    );
    assert_eq!(setting(&out, "max_nodes"), "max_nodes = 1200  # flag");
    assert_eq!(
        setting(&out, "reflection"),
        "reflection = true  # config file"
    );
    assert_eq!(
        setting(&out, "keepalive_timeout"),
        "keepalive_timeout = 20  # default"
    );
    assert!(
        out.contains("# workspace metrics (robot pr2), signature "),
        "{out}"
    );
    // What it prints is a config file that gives the same settings.
    let printed = dir.path().join("printed.toml");
    std::fs::write(&printed, &out).unwrap();
    let (code, again, err) = run(
        &["--config", printed.to_str().unwrap(), "--print-config"],
        &[],
    );
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(
        setting(&again, "listen"),
        "listen = \"127.0.0.1:6002\"  # config file"
    );
    assert_eq!(
        setting(&again, "max_nodes"),
        "max_nodes = 1200  # config file"
    );
    // A variable switches a switch off over the file.
    let (_, out, _) = run(
        &["--config", &config, "--print-config"],
        &[("RLGP_REFLECTION", "false")],
    );
    assert_eq!(
        setting(&out, "reflection"),
        "reflection = false  # RLGP_REFLECTION"
    );
}

/// Exit 1 and one `error:` line that holds every one of `expected`.
fn refused(args: &[&str], env: &[(&str, &str)], expected: &[&str]) {
    let (code, _, err) = run(args, env);
    assert_eq!(code, Some(1), "{args:?}: {err}");
    assert!(
        err.starts_with("error: ") && err.trim_end().lines().count() == 1,
        "{err}"
    );
    for e in expected {
        assert!(err.contains(e), "{args:?}: '{e}' not in {err}");
    }
}

#[test]
fn bad_settings_are_named_with_where_they_came_from() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = scenario(dir.path()).display().to_string();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let unknown = write("unknown.toml", "max_node = 3\n");
    refused(
        &["--config", &unknown, "--print-config"],
        &[],
        &[&unknown, "unknown setting 'max_node'", "max_nodes"],
    );
    let range = write("range.toml", "max_nodes = 0\n");
    refused(
        &[
            "--config",
            &range,
            "--scenario",
            &scenario,
            "--print-config",
        ],
        &[],
        &[&range, "'0'", "--max-nodes"],
    );
    let not_toml = write("broken.toml", "listen = \n");
    refused(
        &["--config", &not_toml, "--print-config"],
        &[],
        &[&not_toml],
    );
    refused(
        &["--config", "/nonexistent/server.toml", "--print-config"],
        &[],
        &["cannot read the config file /nonexistent/server.toml"],
    );
    // The same file named by RLGP_CONFIG.
    refused(
        &["--print-config"],
        &[("RLGP_CONFIG", &unknown)],
        &[&unknown],
    );
    refused(&["--print-config"], &[], &["no scenario", "RLGP_SCENARIO"]);
    // The checks of a start: the exposure rule, TLS files, the scenario.
    refused(
        &[
            "--scenario",
            &scenario,
            "--listen",
            "0.0.0.0:6003",
            "--print-config",
        ],
        &[],
        &["refusing to serve 0.0.0.0:6003", "--insecure"],
    );
    refused(
        &[
            "--scenario",
            &scenario,
            "--tls-cert",
            "/nonexistent/c.pem",
            "--tls-key",
            "/x",
            "--print-config",
        ],
        &[],
        &["/nonexistent/c.pem"],
    );
    refused(
        &["--scenario", "/nonexistent/s.toml", "--print-config"],
        &[],
        &["/nonexistent/s.toml"],
    );
    refused(
        &[
            "--scenario",
            &scenario,
            "--metrics-listen",
            "nowhere",
            "--print-config",
        ],
        &[],
        &["--metrics-listen nowhere"],
    );
    // A bad variable is a usage error of clap's (exit 2), naming the variable's flag.
    let (code, _, err) = run(
        &["--scenario", &scenario, "--print-config"],
        &[("RLGP_MAX_CONNECTIONS", "many")],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--max-connections"), "{err}");
}

/// `GET path` on `addr` over plain HTTP/1.1: the status line and the body.
fn http_get(addr: &str, method: &str) -> (String, String) {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "{method} /metrics HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    (
        head.lines().next().unwrap_or_default().to_string(),
        body.to_string(),
    )
}

/// The value of the sample `name` (with its labels, as rendered) in an exposition.
fn sample(body: &str, name: &str) -> Option<f64> {
    body.lines()
        .find_map(|l| l.strip_prefix(name).and_then(|v| v.strip_prefix(' ')))
        .and_then(|v| v.trim().parse().ok())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_follow_the_calls() {
    tokio::time::timeout(Duration::from_secs(180), metrics_body())
        .await
        .expect("the metrics test finishes in time");
}

async fn metrics_body() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = scenario(dir.path());
    let mut server = Server::start(
        &scenario,
        &dir.path().join("db"),
        &["--metrics-listen", "127.0.0.1:0"],
    );
    let line = server.next_line();
    let metrics = line
        .strip_prefix("metrics on http://")
        .and_then(|l| l.strip_suffix("/metrics"))
        .unwrap_or_else(|| panic!("unexpected line {line:?}"))
        .to_string();
    let channel = server.channel().await;
    wait_serving(&channel, SERVICE_NAME, Duration::from_secs(120)).await;
    let mut client = ReachabilityClient::new(channel);
    let ws = client
        .get_workspace(GetWorkspaceRequest {})
        .await
        .unwrap()
        .into_inner();
    let (lo, hi) = (ws.bounds_min.unwrap(), ws.bounds_max.unwrap());
    let at = |f: f64| {
        [
            lo.x + f * (hi.x - lo.x),
            lo.y + f * (hi.y - lo.y),
            (lo.z + hi.z) / 2.0,
        ]
    };
    let ask = |signature: String| QueryPathRequest {
        workspace_signature: signature,
        start: p3(at(0.3)),
        goal: p3(at(0.7)),
        start_configuration: None,
        goal_configuration: None,
    };
    // From the graph, then the same pair from the library, then one refused.
    client.query_path(ask(ws.signature.clone())).await.unwrap();
    client.query_path(ask(ws.signature.clone())).await.unwrap();
    let wrong = client.query_path(ask("f".repeat(64))).await.unwrap_err();
    assert_eq!(wrong.code(), tonic::Code::FailedPrecondition, "{wrong:?}");

    // The engine's figures are copied once a second.
    let mut body = String::new();
    for _ in 0..50 {
        let (status, b) = tokio::task::spawn_blocking({
            let m = metrics.clone();
            move || http_get(&m, "GET")
        })
        .await
        .unwrap();
        assert!(status.contains("200"), "{status}");
        body = b;
        if sample(&body, "rlgp_library_paths").is_some_and(|n| n >= 1.0) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let count = |name: &str| sample(&body, name).unwrap_or_else(|| panic!("no {name} in {body}"));
    assert_eq!(
        count("rlgp_query_path_duration_seconds_count{answer=\"graph\"}"),
        1.0
    );
    assert_eq!(
        count("rlgp_query_path_duration_seconds_count{answer=\"library\"}"),
        1.0
    );
    assert_eq!(
        count("rlgp_rpc_duration_seconds_count{rpc=\"QueryPath\",code=\"OK\"}"),
        2.0
    );
    assert_eq!(
        count("rlgp_rpc_duration_seconds_count{rpc=\"QueryPath\",code=\"FAILED_PRECONDITION\"}"),
        1.0
    );
    assert_eq!(count("rlgp_rpc_in_flight{rpc=\"QueryPath\"}"), 0.0);
    assert!(count("rlgp_library_hits_total") >= 1.0);
    assert!(count("rlgp_library_paths") >= 1.0);
    assert!(count("rlgp_graph_nodes") >= 40.0);
    assert!(count("rlgp_graph_edges") > 0.0);
    assert_eq!(count("rlgp_serving"), 1.0);
    let (status, _) = tokio::task::spawn_blocking(move || http_get(&metrics, "POST"))
        .await
        .unwrap();
    assert!(status.contains("405"), "{status}");
    assert!(server.terminate().success());

    assert!(server.rest().is_empty());

    // Without the flag: no metrics line. With `--log-format json`, one object per log line.
    let log = dir.path().join("json.log");
    let mut plain = Server::start_log_to(
        &scenario,
        &dir.path().join("db2"),
        &["--no-build", "--log-format", "json"],
        "info",
        &log,
    );
    assert!(plain.terminate().success());
    let rest = plain.rest();
    assert!(rest.iter().all(|l| !l.contains("metrics")), "{rest:?}");
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.lines().count() >= 3, "{text}");
    for l in text.lines() {
        assert!(
            l.starts_with('{') && l.ends_with('}') && l.contains("\"level\":\"INFO\""),
            "not a JSON log line: {l}"
        );
    }
    assert!(text.contains("\"message\":\"serving\""), "{text}");
}
