//! The sim crate's integration tests, one module per file, built as one test binary
//! (one link instead of one per file). `.ci/architecture` checks that every file here is listed.

mod batch;
mod common;
mod determinism;
mod fast_stepping;
mod landscape;
mod robustness;
mod trial;
mod wall_following;
mod world;
