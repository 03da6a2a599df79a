//! Shared by the integration tests: the `lgp` binary run from the repository root, and the
//! real reach-server on 127.0.0.1 (port 0). Each test crate uses part of it.
#![allow(dead_code)] // each test crate uses part of it
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;

use reach_server::Engine;

/// The repository root (scenario paths in the tests are relative to it).
pub(crate) fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Runs the `lgp` binary that cargo built for this test, from the repository root.
pub(crate) fn lgp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lgp"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("runs lgp")
}

/// A run's standard error, as text.
pub(crate) fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The real reach-server service for `engine`, on 127.0.0.1 (port 0) in a background thread
/// with its own tokio runtime. Dropping it stops the service and joins the thread.
pub(crate) struct Served {
    /// `http://127.0.0.1:PORT`.
    pub(crate) url: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Starts the service; panics (failing the test) when it cannot bind within 30 s.
pub(crate) fn serve(engine: Arc<Engine>) -> Served {
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let (addr_tx, addr_rx) = std::sync::mpsc::channel();
    let thread = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
            addr_tx.send(listener.local_addr().unwrap()).unwrap();
            reach_server::service::serve(engine, listener, async move {
                let _ = stopped.await;
            })
            .await
            .unwrap();
        });
    });
    let addr = addr_rx
        .recv_timeout(std::time::Duration::from_secs(30))
        .unwrap();
    Served {
        url: format!("http://{addr}"),
        stop: Some(stop),
        thread: Some(thread),
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(thread) = self.thread.take() {
            // A panic in the service thread fails the test, unless the test is already failing.
            if thread.join().is_err() && !std::thread::panicking() {
                panic!("the reach-server thread panicked");
            }
        }
    }
}
