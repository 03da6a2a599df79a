//! A tower layer round every RPC the server answers (the Reachability service, health and
//! reflection), below tonic's own handling of the transport.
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

use tonic::codegen::http;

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
{
    type Response = http::Response<ResBody>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: http::Request<ReqBody>) -> Self::Future {
        let answer = self.inner.call(request);
        Box::pin(async move {
            let mut response = answer.await?;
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
        let exhausted = (tonic::Code::ResourceExhausted as i32).to_string();
        if let Ok(v) = http::HeaderValue::from_str(&exhausted) {
            headers.insert(GRPC_STATUS, v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
