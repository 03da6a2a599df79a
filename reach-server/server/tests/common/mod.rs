//! Helpers shared by the end-to-end tests of the `reach-server` binary: the child process
//! (started on 127.0.0.1:0, its `listening on` line read from stdout, killed on drop), a
//! bounded connect, SIGTERM / SIGKILL with a bounded wait for the exit, and health checks.

// Each test crate uses a subset of these helpers.
#![allow(dead_code)]

use std::io::{BufRead as _, BufReader};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use reach_api::proto::Point3;
use tonic::transport::Channel;
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;

/// Bound of one wait for the child (its stdout line, its exit).
pub(crate) const CHILD_TIMEOUT: Duration = Duration::from_secs(60);

/// Log filter of the child when the test does not choose one.
pub(crate) const DEFAULT_LOG: &str = "info,reach_server=debug";

/// The reach-server binary for `scenario` and `db` on 127.0.0.1:0 with `extra` flags and
/// `RUST_LOG=log`, stdin closed; the caller sets stdout and stderr.
pub(crate) fn server_command(scenario: &Path, db: &Path, extra: &[&str], log: &str) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_reach-server"));
    c.arg("--scenario")
        .arg(scenario)
        .arg("--db")
        .arg(db)
        .args(["--listen", "127.0.0.1:0"])
        .args(extra)
        .env("RUST_LOG", log)
        .stdin(Stdio::null());
    c
}

/// The child process, killed on drop (also when an assertion fails).
#[derive(Debug)]
pub(crate) struct Server {
    child: Child,
    /// The bound address, `127.0.0.1:PORT`.
    pub(crate) addr: String,
    /// The child's further stdout lines.
    lines: mpsc::Receiver<String>,
}

impl Server {
    /// Starts the binary with [`DEFAULT_LOG`] and waits for its `listening on` line.
    pub(crate) fn start(scenario: &Path, db: &Path, extra: &[&str]) -> Server {
        Server::start_logged(scenario, db, extra, DEFAULT_LOG)
    }

    /// Starts the binary with the log filter `log` (`RUST_LOG`; logs go to the test's stderr)
    /// and waits (bounded) for its `listening on 127.0.0.1:PORT` line.
    pub(crate) fn start_logged(scenario: &Path, db: &Path, extra: &[&str], log: &str) -> Server {
        Server::start_with_stderr(scenario, db, extra, log, Stdio::inherit())
    }

    /// [`Server::start_logged`] with the child's log discarded (`/dev/null`): for a test that
    /// limits the child's file sizes, under which writing its log to a file would fail too.
    pub(crate) fn start_quiet(scenario: &Path, db: &Path, extra: &[&str]) -> Server {
        Server::start_with_stderr(scenario, db, extra, "info", Stdio::null())
    }

    /// [`Server::start_logged`] with the child's stderr (its log) written to `log_file`.
    pub(crate) fn start_log_to(
        scenario: &Path,
        db: &Path,
        extra: &[&str],
        log: &str,
        log_file: &Path,
    ) -> Server {
        let file = std::fs::File::create(log_file).expect("create the log file");
        Server::start_with_stderr(scenario, db, extra, log, Stdio::from(file))
    }

    fn start_with_stderr(
        scenario: &Path,
        db: &Path,
        extra: &[&str],
        log: &str,
        stderr: Stdio,
    ) -> Server {
        let mut child = server_command(scenario, db, extra, log)
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .expect("the binary starts");
        let stdout = child.stdout.take().expect("stdout is piped");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        // Guard first, so that a timeout below still kills the child.
        let mut server = Server {
            child,
            addr: String::new(),
            lines: rx,
        };
        let line = server
            .lines
            .recv_timeout(CHILD_TIMEOUT)
            .expect("the server prints its address in time");
        let addr = line
            .strip_prefix("listening on ")
            .unwrap_or_else(|| panic!("unexpected first line {line:?}"));
        assert!(addr.starts_with("127.0.0.1:"), "{addr}");
        server.addr = addr.to_string();
        server
    }

    /// The child's next stdout line after `listening on` (bounded wait).
    pub(crate) fn next_line(&self) -> String {
        self.lines
            .recv_timeout(CHILD_TIMEOUT)
            .expect("the server prints its next line in time")
    }

    /// The stdout lines the child printed after those read, once it has exited (bounded wait
    /// for its stdout to close).
    pub(crate) fn rest(&self) -> Vec<String> {
        let mut out = Vec::new();
        loop {
            match self.lines.recv_timeout(CHILD_TIMEOUT) {
                Ok(line) => out.push(line),
                Err(mpsc::RecvTimeoutError::Disconnected) => return out,
                Err(mpsc::RecvTimeoutError::Timeout) => panic!("stdout stayed open"),
            }
        }
    }

    /// The child's process id.
    pub(crate) fn pid(&self) -> u32 {
        self.child.id()
    }

    /// A connected channel (bounded connect; requests time out after 60 s).
    pub(crate) async fn channel(&self) -> Channel {
        connect(&self.addr).await
    }

    /// Sends `signal` (`TERM`, `KILL` ...) with `kill`, then waits (bounded) for the exit.
    pub(crate) fn signal(&mut self, signal: &str) -> ExitStatus {
        let status = Command::new("kill")
            .args([&format!("-{signal}"), &self.child.id().to_string()])
            .status()
            .expect("kill runs");
        assert!(status.success(), "kill -{signal} failed: {status:?}");
        self.wait_exit()
    }

    /// SIGTERM, then the exit status (bounded).
    pub(crate) fn terminate(&mut self) -> ExitStatus {
        self.signal("TERM")
    }

    /// Waits (bounded by [`CHILD_TIMEOUT`]) for the child to exit.
    pub(crate) fn wait_exit(&mut self) -> ExitStatus {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                return s;
            }
            assert!(
                t0.elapsed() < CHILD_TIMEOUT,
                "the server did not exit in time"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A channel to `addr` (bounded connect; requests time out after 60 s).
pub(crate) async fn connect(addr: &str) -> Channel {
    tonic::transport::Endpoint::from_shared(format!("http://{addr}"))
        .expect("a valid URI")
        .connect_timeout(Duration::from_secs(5))
        .timeout(Duration::from_secs(60))
        .connect()
        .await
        .expect("connects")
}

/// A wire point.
pub(crate) fn p3(p: [f64; 3]) -> Option<Point3> {
    Some(Point3 {
        x: p[0],
        y: p[1],
        z: p[2],
    })
}

/// The health status of `service` (`""` for the overall status).
pub(crate) async fn health(channel: &Channel, service: &str) -> ServingStatus {
    let mut h = HealthClient::new(channel.clone());
    let r = h
        .check(HealthCheckRequest {
            service: service.to_string(),
        })
        .await
        .expect("health check answers");
    r.into_inner().status()
}

/// Polls the health of `service` until it is SERVING; panics after `timeout`.
pub(crate) async fn wait_serving(channel: &Channel, service: &str, timeout: Duration) {
    let t0 = Instant::now();
    loop {
        let status = health(channel, service).await;
        if status == ServingStatus::Serving {
            return;
        }
        assert!(
            t0.elapsed() < timeout,
            "not SERVING after {timeout:?}: {status:?}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}
