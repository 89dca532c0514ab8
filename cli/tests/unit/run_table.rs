//! Tests of `cli/src/run_table.rs`.

use evolve_cli::testing::printable;

#[test]
fn escape_sequences_are_shown_not_sent() {
    assert_eq!(printable("run \u{1b}[2Jx"), "run \\u{1b}[2Jx");
    assert_eq!(printable("a\rb\u{7}"), "a\\u{d}b\\u{7}");
    assert_eq!(printable("plain name é"), "plain name é");
}
