//! The coordinator's library on loopback: every RPC, leases, selection, resume, TLS, the store's invariants.
mod bad_input;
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
mod store_invariants;
mod tls;
mod unit;
mod worker_secrets;
