//! Unit tests of `evolve_server::dashboard`.

use evolve_server::dashboard::*;
use tonic::codegen::http::{HeaderMap, HeaderValue, header};

fn headers(name: header::HeaderName, value: &str) -> HeaderMap {
    let mut headers = HeaderMap::new();
    headers.insert(name, HeaderValue::from_str(value).expect("header"));
    headers
}

#[test]
fn without_a_token_everyone_reads() {
    assert!(Access::new(None).admits(&HeaderMap::new()));
}

#[test]
fn with_a_token_only_the_token_or_the_session_reads() {
    let access = Access::new(Some("s3cret".to_owned()));
    assert!(!access.admits(&HeaderMap::new()));
    assert!(access.admits(&headers(header::AUTHORIZATION, "Bearer s3cret")));
    assert!(!access.admits(&headers(header::AUTHORIZATION, "Bearer s3cre")));
    let cookie = format!("a=b; {SESSION_COOKIE}={}", access.session);
    assert!(access.admits(&headers(header::COOKIE, &cookie)));
    assert!(!access.admits(&headers(header::COOKIE, "evolve_session=s3cret")));
    assert_eq!(access.session.len(), 64);
    assert_ne!(
        access.session,
        Access::new(Some("s3cret".to_owned())).session
    );
}
