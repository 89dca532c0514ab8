//! The headless worker: leases jobs from the coordinator and runs trials on a thread pool.
//! It keeps no state of its own (every job carries everything a trial needs); the coordinator
//! owns the run. [`connect`] is also the CLI's way of reaching the coordinator.
//!
//! - [`connect`]: server URL, bearer token, TLS trust → channel and typed clients.
//! - [`execute()`]: one job → one result, a pure call into `sim` / `forage`; also which fitness
//!   trial scores a behaviour ([`fitness_trial`]), for every crate that runs trials.
//! - [`wire`]: the behaviour enum to and from the wire.
//! - [`cores`]: the number of cores, which sizes every thread pool by default.
//! - [`run()`]: the worker loop (register, lease, heartbeat, submit, release at shutdown).
//! - `pool` (private): the trial threads and their queue.
//! - `policy` (private): the pure batching and backoff decisions the loop follows (its
//!   constants are public as `run::BATCH_WORK` and the like).

pub mod connect;
pub mod execute;
mod policy;
mod pool;
pub mod run;
pub mod wire;

pub use connect::{
    AuthInterceptor, ClientArgs, ClientConfig, ConnectError, UserClient, WorkerClient,
};
pub use execute::{ExecuteError, execute, fitness_trial};
pub use pool::cores;
pub use run::{Executor, WorkerConfig, WorkerError, WorkerSummary, run, run_with};
