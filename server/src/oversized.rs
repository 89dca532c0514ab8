//! Reports a request over the message size limit as `RESOURCE_EXHAUSTED`, the status the gRPC
//! specification gives for a message larger than the configured limit. tonic rejects such a
//! request before any handler runs, but labels it `OUT_OF_RANGE`; this wrapper around a service
//! relabels exactly that answer (its message, naming the size and the limit, is kept).

use std::{
    future::Future,
    pin::Pin,
    task::{Context, Poll},
};

use tonic::{
    codegen::{Service, http},
    server::NamedService,
};

/// A gRPC service whose "message length too large" answers say `RESOURCE_EXHAUSTED`.
#[derive(Clone, Debug)]
pub struct SizeLimitStatus<S>(pub S);

impl<S: NamedService> NamedService for SizeLimitStatus<S> {
    const NAME: &'static str = S::NAME;
}

impl<S, RequestBody, ResponseBody> Service<http::Request<RequestBody>> for SizeLimitStatus<S>
where
    S: Service<http::Request<RequestBody>, Response = http::Response<ResponseBody>>,
    S::Future: Send + 'static,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.0.poll_ready(cx)
    }

    fn call(&mut self, request: http::Request<RequestBody>) -> Self::Future {
        let answer = self.0.call(request);
        Box::pin(async move {
            let mut response = answer.await?;
            relabel(response.headers_mut());
            Ok(response)
        })
    }
}

/// `grpc-status` 11 (OUT_OF_RANGE) with tonic's size-limit message becomes 8
/// (RESOURCE_EXHAUSTED). The message is percent-encoded in the header.
#[doc(hidden)]
pub fn relabel(headers: &mut http::HeaderMap) {
    let out_of_range = headers
        .get("grpc-status")
        .is_some_and(|status| status.as_bytes() == b"11");
    let too_large = headers.get("grpc-message").is_some_and(|message| {
        String::from_utf8_lossy(message.as_bytes())
            .replace("%20", " ")
            .contains("message length too large")
    });
    if out_of_range && too_large {
        headers.insert("grpc-status", http::HeaderValue::from_static("8"));
    }
}
