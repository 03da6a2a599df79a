//! The cap on open connections: every accepted TCP connection holds a permit of a semaphore
//! for as long as it is open; one accepted beyond the cap is closed at once and logged at WARN,
//! naming the limit and the peer (at most one line a second, counting the refusals between).
//!
//! Closing at once, rather than leaving the connection in the kernel's backlog, tells the
//! client now (its connect fails, UNAVAILABLE) and keeps the server's file descriptors for the
//! connections it serves.

use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tokio_stream::{Stream, StreamExt as _};
use tonic::transport::server::{Connected, TcpConnectInfo};

/// File descriptors kept for everything but connections (the database's files, the listener,
/// stdout and stderr, the runtime) when the cap is fitted under the open-file limit.
pub const RESERVED_DESCRIPTORS: u64 = 32;

/// The cap on connections for a `requested` cap under an open-file limit of `open_files`
/// (`ulimit -n`; `None`: unlimited): the requested cap, or, when that would not leave
/// [`RESERVED_DESCRIPTORS`] free, as many as do (at least 1), with the WARN text that says
/// so. Above the limit, `accept` would fail for lack of descriptors, with nobody told, and the
/// database could no longer open its files.
pub fn fit_to_open_file_limit(
    requested: usize,
    open_files: Option<u64>,
) -> (usize, Option<String>) {
    let Some(limit) = open_files else {
        return (requested, None);
    };
    let room =
        usize::try_from(limit.saturating_sub(RESERVED_DESCRIPTORS).max(1)).unwrap_or(usize::MAX);
    if requested <= room {
        return (requested, None);
    }
    (
        room,
        Some(format!(
            "--max-connections {requested} lowered to {room}: the open-file limit is {limit} \
             (ulimit -n) and the server keeps {RESERVED_DESCRIPTORS} descriptors for its \
             database and logs"
        )),
    )
}

/// The process's open-file limit (the soft one), `None` when unlimited.
pub fn open_file_limit() -> Option<u64> {
    rustix::process::getrlimit(rustix::process::Resource::Nofile).current
}

/// Shortest time between two WARN lines about refused connections.
const REFUSAL_LOG_EVERY: Duration = Duration::from_secs(1);

/// An accepted connection that counts against the cap until it is dropped.
#[derive(Debug)]
pub struct Counted {
    stream: TcpStream,
    _permit: OwnedSemaphorePermit,
}

impl Connected for Counted {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> TcpConnectInfo {
        self.stream.connect_info()
    }
}

impl AsyncRead for Counted {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_read(cx, buf)
    }
}

impl AsyncWrite for Counted {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().stream).poll_write(cx, buf)
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().stream).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.stream.is_write_vectored()
    }
}

/// When the last WARN line was written and how many refusals it has not reported.
#[derive(Debug, Default)]
struct Refusals {
    last_line: Option<Instant>,
    unreported: u64,
}

impl Refusals {
    /// Records one refusal; logs it unless a line was written less than a second ago.
    fn refused(&mut self, peer: Option<SocketAddr>, limit: usize) {
        self.unreported += 1;
        let now = Instant::now();
        if self
            .last_line
            .is_some_and(|t| now.duration_since(t) < REFUSAL_LOG_EVERY)
        {
            return;
        }
        let peer = peer.map_or_else(|| "an unknown peer".to_string(), |p| p.to_string());
        let others = self.unreported - 1;
        let also = if others > 0 {
            format!(" ({others} more refused since the last line)")
        } else {
            String::new()
        };
        tracing::warn!(
            "refused a connection from {peer}: {limit} connections are open, the limit \
             (--max-connections {limit}){also}"
        );
        self.last_line = Some(now);
        self.unreported = 0;
    }
}

/// The connections of `incoming` that fit under `limit` open at once; the others are closed as
/// soon as they are accepted (see the module documentation). Accept errors pass through.
pub fn limit_connections(
    incoming: impl Stream<Item = io::Result<TcpStream>>,
    limit: usize,
) -> impl Stream<Item = io::Result<Counted>> {
    let permits = Arc::new(Semaphore::new(limit));
    let refusals = Mutex::new(Refusals::default());
    incoming.filter_map(move |accepted| match accepted {
        Err(e) => Some(Err(e)),
        Ok(stream) => match Arc::clone(&permits).try_acquire_owned() {
            Ok(permit) => Some(Ok(Counted {
                stream,
                _permit: permit,
            })),
            Err(_) => {
                crate::metrics::refused("connections");
                refusals
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .refused(stream.peer_addr().ok(), limit);
                drop(stream);
                None
            }
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cap_fits_under_the_open_file_limit() {
        assert_eq!(fit_to_open_file_limit(256, None), (256, None));
        assert_eq!(fit_to_open_file_limit(256, Some(1024)), (256, None));
        assert_eq!(fit_to_open_file_limit(32, Some(64)), (32, None));
        let (cap, why) = fit_to_open_file_limit(256, Some(64));
        assert_eq!(cap, 32);
        let why = why.expect("a reason");
        assert!(
            why.contains("--max-connections 256 lowered to 32") && why.contains("is 64"),
            "{why}"
        );
        assert_eq!(fit_to_open_file_limit(10, Some(8)).0, 1, "never 0");
    }

    #[tokio::test]
    async fn connections_over_the_limit_are_closed_and_a_freed_permit_admits_the_next() {
        use tokio::io::AsyncReadExt as _;
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let incoming = tokio_stream::wrappers::TcpListenerStream::new(listener);
        let mut admitted = Box::pin(limit_connections(incoming, 2));

        let _a = TcpStream::connect(addr).await.unwrap();
        let first = admitted.next().await.unwrap().unwrap();
        let _b = TcpStream::connect(addr).await.unwrap();
        let _second = admitted.next().await.unwrap().unwrap();
        // The third is accepted and closed: its client reads end of file.
        let mut c = TcpStream::connect(addr).await.unwrap();
        let next = tokio::time::timeout(Duration::from_millis(300), admitted.next()).await;
        assert!(next.is_err(), "nothing is admitted over the limit");
        let mut byte = [0u8; 1];
        let read = tokio::time::timeout(Duration::from_secs(10), c.read(&mut byte))
            .await
            .expect("the refused connection is closed");
        assert!(matches!(read, Ok(0) | Err(_)), "{read:?}");
        // Closing one admitted connection frees its permit.
        drop(first);
        let _d = TcpStream::connect(addr).await.unwrap();
        let fourth = tokio::time::timeout(Duration::from_secs(10), admitted.next())
            .await
            .expect("admitted once a permit is free");
        assert!(fourth.unwrap().is_ok());
    }
}
