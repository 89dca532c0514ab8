//! A bound on the open `grpc.health.v1.Health/Watch` streams. Health needs no token, so without
//! a bound anyone who can reach the port could hold any number of streams (and their memory)
//! open. This wrapper around the health service counts the open Watch streams over all
//! connections and answers one past the bound `RESOURCE_EXHAUSTED` at once; a stream counts until
//! its response body is dropped (the stream ended or the client cancelled it). `Check` is not
//! counted: it answers and ends.

use std::{
    convert::Infallible,
    future::Future,
    pin::Pin,
    sync::Arc,
    task::{Context, Poll},
};

use http_body::{Body as HttpBody, Frame, SizeHint};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tonic::{
    Status,
    body::Body,
    codegen::{Bytes, Service, http},
    server::NamedService,
};

/// The path of the health service's streaming call.
const WATCH_PATH: &str = "/grpc.health.v1.Health/Watch";

/// The health service with at most `limit` Watch streams open at once.
#[derive(Clone, Debug)]
pub struct BoundedWatches<S> {
    inner: S,
    open: Arc<Semaphore>,
    limit: usize,
}

impl<S> BoundedWatches<S> {
    /// Wraps `inner` (the health service) with a bound of `limit` open Watch streams.
    pub fn new(inner: S, limit: usize) -> BoundedWatches<S> {
        BoundedWatches {
            inner,
            open: Arc::new(Semaphore::new(limit)),
            limit,
        }
    }
}

impl<S: NamedService> NamedService for BoundedWatches<S> {
    const NAME: &'static str = S::NAME;
}

impl<S, RequestBody> Service<http::Request<RequestBody>> for BoundedWatches<S>
where
    S: Service<http::Request<RequestBody>, Response = http::Response<Body>, Error = Infallible>,
    S::Future: Send + 'static,
{
    type Response = http::Response<Body>;
    type Error = Infallible;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: http::Request<RequestBody>) -> Self::Future {
        if request.uri().path() != WATCH_PATH {
            return Box::pin(self.inner.call(request));
        }
        let Ok(permit) = self.open.clone().try_acquire_owned() else {
            let status = Status::resource_exhausted(format!(
                "{} health Watch streams are open, the most this server keeps \
                 (--max-health-watches); use Check, or watch again later",
                self.limit
            ));
            return Box::pin(std::future::ready(Ok(status.into_http())));
        };
        let answer = self.inner.call(request);
        Box::pin(async move {
            let response = answer.await?;
            Ok(response.map(|body| {
                Body::new(Counted {
                    body,
                    _permit: permit,
                })
            }))
        })
    }
}

/// A Watch stream's response body, holding its place under the bound until it is dropped.
struct Counted {
    body: Body,
    _permit: OwnedSemaphorePermit,
}

impl HttpBody for Counted {
    type Data = Bytes;
    type Error = Status;

    fn poll_frame(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, Status>>> {
        Pin::new(&mut self.get_mut().body).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.body.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.body.size_hint()
    }
}
