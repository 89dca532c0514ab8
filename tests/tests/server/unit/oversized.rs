//! Unit tests of `evolve_server::oversized`.

use evolve_server::oversized::*;
use tonic::codegen::http;

fn headers(status: &'static str, message: &'static str) -> http::HeaderMap {
    let mut headers = http::HeaderMap::new();
    headers.insert("grpc-status", http::HeaderValue::from_static(status));
    headers.insert("grpc-message", http::HeaderValue::from_static(message));
    headers
}

#[test]
fn only_the_size_limit_answer_is_relabelled() {
    let mut too_large = headers(
        "11",
        "Error,%20decoded%20message%20length%20too%20large:%20found%205242900%20bytes",
    );
    relabel(&mut too_large);
    assert_eq!(too_large["grpc-status"], "8");
    let mut other_range = headers("11", "generation%20out%20of%20range");
    relabel(&mut other_range);
    assert_eq!(other_range["grpc-status"], "11");
    let mut invalid = headers("3", "message%20length%20too%20large");
    relabel(&mut invalid);
    assert_eq!(invalid["grpc-status"], "3");
}
