//! The cli binary's own tests (flags, bad input), built as one test binary. They need only the
//! binary (`CARGO_BIN_EXE_evolve-cli`); the tests against a coordinator are in
//! `tests/tests/cli/`. `.ci/architecture` checks that every file here is listed.
mod cli_flags;
