//! The cli's own tests, built as one test binary: the binary's flags and bad input (they need
//! only `CARGO_BIN_EXE_evolve-cli`) and the library's unit tests (`unit/`); the tests against a
//! coordinator are in `tests/tests/cli/`. `.ci/architecture` checks that every file here is listed.
mod cli_flags;
mod unit;
