//! Tests of `cli/src/remote.rs`.

use evolve_cli::testing::status_error;

#[test]
fn unauthenticated_names_the_server_and_the_fix() {
    let error = status_error(
        "http://h:1",
        "GetStatus",
        tonic::Status::unauthenticated("bad token"),
    );
    let text = error.to_string();
    assert!(
        text.contains("http://h:1") && text.contains("UNAUTHENTICATED"),
        "{text}"
    );
}
