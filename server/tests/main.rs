//! The server crate's integration tests, one module per file, built as one test binary
//! (one link instead of one per file). `.ci/architecture` checks that every file here is listed.

mod bad_input;
mod binary;
mod bounded_fitness;
mod common;
mod every_rpc;
mod full_run;
mod leases;
mod long_poll;
mod parameter_bounds;
mod parameter_extremes;
mod pipeline;
mod reflection;
mod resume;
mod selection;
mod single_coordinator;
mod store_invariants;
mod tls;
mod worker_secrets;
