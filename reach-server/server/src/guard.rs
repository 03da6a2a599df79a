//! A tower layer round every RPC the server answers (the Reachability service, health and
//! reflection), below tonic's own handling of the transport.
//!
//! Deadlines: a call with a `grpc-timeout` is answered DEADLINE_EXCEEDED by the server itself
//! slightly before the client's deadline ([`answer_by`]), counted from when the request
//! arrived, before its body is received and decoded. Without this, tonic's own timeout (which
//! starts at the same moment) fired first whenever decoding a large request used up part of
//! the budget that the handler, counting from its own start, did not know about, and answered
//! CANCELLED "Timeout expired". When the layer answers, it drops the handler, whose
//! [`reach_core::stop::CancelOnDrop`] stops the blocking work; the handler reads the same deadline
//! from the request's [`CallDeadline`] extension and passes it to the engine.
//!
//! Message sizes: tonic refuses a received message over the decoding limit, and a response
//! over the encoding limit, with OUT_OF_RANGE, and gives no setting for the code. gRPC's other
//! implementations answer RESOURCE_EXHAUSTED (grpc/grpc#10612), and so does this server: the
//! layer rewrites OUT_OF_RANGE to RESOURCE_EXHAUSTED in a response's status, keeping tonic's
//! message (which names the size and the limit). The service's own handlers never answer
//! OUT_OF_RANGE ([`crate::service::engine_status`] has no arm for it), so only tonic's limits
//! are rewritten.

use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use tonic::codegen::http;

use crate::echo::echo;

/// Least time the server answers before the client's deadline.
const MIN_MARGIN: Duration = Duration::from_millis(5);

/// Most time the server answers before the client's deadline. The server counts from the
/// request's arrival, the client from its call: a client that encodes a 6.5 MB request puts
/// its headers on the wire some 90 ms after its call on a loaded 2-core machine, and the answer
/// must still reach it before its own timer.
const MAX_MARGIN: Duration = Duration::from_millis(250);

/// When a call that arrived at `arrived` with a `grpc-timeout` of `timeout` is answered
/// DEADLINE_EXCEEDED: a tenth of the budget before the client's deadline, at least 5 ms and at
/// most 250 ms before it (the answer must cross the network before the client's own timer
/// fires), and never before `arrived`.
pub fn answer_by(arrived: Instant, timeout: Duration) -> Instant {
    let margin = (timeout / 10).clamp(MIN_MARGIN, MAX_MARGIN);
    arrived + timeout.saturating_sub(margin)
}

/// A request extension: when the call's deadline passes for the server ([`answer_by`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CallDeadline(pub Instant);

/// The layer: [`Guard`] round a service.
#[derive(Debug, Clone, Copy, Default)]
pub struct GuardLayer;

impl<S> tower::Layer<S> for GuardLayer {
    type Service = Guard<S>;

    fn layer(&self, inner: S) -> Guard<S> {
        Guard { inner }
    }
}

/// The service [`GuardLayer`] makes (see the module documentation).
#[derive(Debug, Clone)]
pub struct Guard<S> {
    inner: S,
}

impl<S, ReqBody, ResBody> tower::Service<http::Request<ReqBody>> for Guard<S>
where
    S: tower::Service<http::Request<ReqBody>, Response = http::Response<ResBody>>,
    S::Future: Send + 'static,
    S::Error: Send + 'static,
    ResBody: Default + Send + 'static,
{
    type Response = http::Response<ResBody>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut request: http::Request<ReqBody>) -> Self::Future {
        let arrived = Instant::now();
        let timeout = request
            .headers()
            .get("grpc-timeout")
            .and_then(|v| v.to_str().ok())
            .and_then(crate::service::parse_grpc_timeout);
        let deadline = timeout.map(|t| answer_by(arrived, t));
        if let Some(d) = deadline {
            request.extensions_mut().insert(CallDeadline(d));
        }
        let method = deadline.map(|_| echo(request.uri().path()));
        let answer = self.inner.call(request);
        Box::pin(async move {
            let answered = match deadline {
                None => answer.await,
                Some(d) => match tokio::time::timeout_at(d.into(), answer).await {
                    Ok(answered) => answered,
                    Err(_) => {
                        let timeout = timeout.unwrap_or_default();
                        let method = method.unwrap_or_default();
                        let message = format!(
                            "deadline exceeded: answered {} ms into a {} ms deadline, just \
                             before it passes for the client",
                            arrived.elapsed().as_millis(),
                            timeout.as_millis()
                        );
                        tracing::info!(method, "request failed: {message}");
                        crate::metrics::refused("deadline");
                        return Ok(tonic::Status::deadline_exceeded(message).into_http());
                    }
                },
            };
            let mut response = answered?;
            size_limit_is_resource_exhausted(response.headers_mut());
            Ok(response)
        })
    }
}

/// `grpc-status` OUT_OF_RANGE (11) becomes RESOURCE_EXHAUSTED (8); any other status stays.
fn size_limit_is_resource_exhausted(headers: &mut http::HeaderMap) {
    const GRPC_STATUS: &str = "grpc-status";
    let out_of_range = (tonic::Code::OutOfRange as i32).to_string();
    if headers
        .get(GRPC_STATUS)
        .is_some_and(|v| v.as_bytes() == out_of_range.as_bytes())
    {
        crate::metrics::refused("message_size");
        let exhausted = (tonic::Code::ResourceExhausted as i32).to_string();
        if let Ok(v) = http::HeaderValue::from_str(&exhausted) {
            headers.insert(GRPC_STATUS, v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_server_answers_a_little_before_the_client_deadline() {
        let t0 = Instant::now();
        let by = |ms: u64| answer_by(t0, Duration::from_millis(ms)) - t0;
        assert_eq!(by(5000), Duration::from_millis(4750), "250 ms at most");
        assert_eq!(by(500), Duration::from_millis(450), "a tenth");
        assert_eq!(by(20), Duration::from_millis(15), "5 ms at least");
        assert_eq!(by(3), Duration::ZERO, "never before arrival");
        assert!(by(60_000) < Duration::from_secs(60));
    }

    fn status_after(code: tonic::Code) -> Option<String> {
        let mut headers = http::HeaderMap::new();
        tonic::Status::new(code, "limit")
            .add_header(&mut headers)
            .expect("headers");
        size_limit_is_resource_exhausted(&mut headers);
        let kept = headers
            .get("grpc-message")
            .and_then(|v| v.to_str().ok())
            .map(str::to_string);
        assert_eq!(kept.as_deref(), Some("limit"));
        headers
            .get("grpc-status")
            .and_then(|v| v.to_str().ok())
            .map(str::to_string)
    }

    #[test]
    fn out_of_range_becomes_resource_exhausted_and_nothing_else_changes() {
        assert_eq!(status_after(tonic::Code::OutOfRange).as_deref(), Some("8"));
        for other in [
            tonic::Code::InvalidArgument,
            tonic::Code::Internal,
            tonic::Code::ResourceExhausted,
            tonic::Code::DeadlineExceeded,
        ] {
            assert_eq!(
                status_after(other),
                Some((other as i32).to_string()),
                "{other:?}"
            );
        }
        let mut ok = http::HeaderMap::new();
        size_limit_is_resource_exhausted(&mut ok);
        assert!(ok.is_empty(), "a response without a status is left alone");
    }
}
