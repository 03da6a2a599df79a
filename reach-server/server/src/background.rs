//! The service on 127.0.0.1 in a thread of its own, with its own tokio runtime: for tests and
//! for programs that embed a server beside synchronous code. Dropping the handle stops the
//! service (in-flight calls drain) and joins the thread; [`Background::stop`] does the same and
//! returns the service's error, if any.

use std::sync::Arc;
use std::time::Duration;

use reach_core::Engine;

/// How long [`Background::start`] waits for the listener.
const BIND_WAIT: Duration = Duration::from_secs(30);

/// A running service; see the [module docs](self).
#[derive(Debug)]
pub struct Background {
    /// `http://127.0.0.1:PORT`, or `https://localhost:PORT` with TLS.
    pub url: String,
    /// Sends the shutdown signal.
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    /// The thread that runs the runtime.
    thread: Option<std::thread::JoinHandle<Result<(), String>>>,
}

impl Background {
    /// Serves `engine` on 127.0.0.1 on a port the system picks. Errors when the runtime or the
    /// listener cannot be made within 30 s, with the reason.
    pub fn start(engine: Arc<Engine>) -> Result<Background, String> {
        Background::start_with(engine, crate::service::ServeOptions::default())
    }

    /// [`Background::start`] with `options` (TLS and tokens among them); with TLS the url is
    /// `https://localhost:PORT`, the name a test certificate is made for.
    pub fn start_with(
        engine: Arc<Engine>,
        options: crate::service::ServeOptions,
    ) -> Result<Background, String> {
        let scheme_host = if options.tls.is_some() {
            "https://localhost"
        } else {
            "http://127.0.0.1"
        };
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || -> Result<(), String> {
            let fail = |what: &str, e: std::io::Error| format!("{what}: {e}");
            let started = (|| -> Result<_, String> {
                let rt = tokio::runtime::Builder::new_multi_thread()
                    .worker_threads(2)
                    .enable_all()
                    .build()
                    .map_err(|e| fail("cannot start a tokio runtime", e))?;
                let listener = rt
                    .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
                    .map_err(|e| fail("cannot bind 127.0.0.1:0", e))?;
                let addr = listener
                    .local_addr()
                    .map_err(|e| fail("cannot read the bound address", e))?;
                Ok((rt, listener, addr))
            })();
            let (rt, listener) = match started {
                Ok((rt, listener, addr)) => {
                    let _ = addr_tx.send(Ok(addr));
                    (rt, listener)
                }
                Err(message) => {
                    let _ = addr_tx.send(Err(message.clone()));
                    return Err(message);
                }
            };
            rt.block_on(async move {
                let service = crate::service::ReachService::new(engine).await;
                crate::service::serve_with(service, listener, &options, async move {
                    let _ = stopped.await;
                })
                .await
            })
            .map_err(|e| e.to_string())
        });
        let addr = match addr_rx.recv_timeout(BIND_WAIT) {
            Ok(Ok(addr)) => addr,
            Ok(Err(message)) => return Err(message),
            Err(_) => return Err("the service did not start within 30 s".to_owned()),
        };
        Ok(Background {
            url: format!("{scheme_host}:{}", addr.port()),
            stop: Some(stop),
            thread: Some(thread),
        })
    }

    /// Stops the service and waits for it; the service's own error, if it failed.
    pub fn stop(mut self) -> Result<(), String> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<(), String> {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        match self.thread.take() {
            Some(thread) => thread
                .join()
                .map_err(|_| "the service thread panicked".to_owned())?,
            None => Ok(()),
        }
    }
}

impl Drop for Background {
    fn drop(&mut self) {
        // Call [`Background::stop`] to see the error; dropped, it is logged.
        if let Err(e) = self.shutdown() {
            tracing::error!("reach-server in the background: {e}");
        }
    }
}
