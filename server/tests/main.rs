//! The server binary's own tests, one module per file, built as one test binary. They need only
//! the binary (`CARGO_BIN_EXE_evolve-server`); the tests of the library over gRPC are in
//! `tests/tests/server/`. `.ci/architecture` checks that every file here is listed.
mod binary;
mod single_coordinator;
