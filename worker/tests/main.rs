//! The worker binary's own tests (flags, bad input), built as one test binary. They need only
//! the binary (`CARGO_BIN_EXE_evolve-worker`); the worker's loop against a coordinator is tested
//! in `tests/tests/worker/`. `.ci/architecture` checks that every file here is listed.
mod cli_flags;
