//! The headless worker: leases jobs from the coordinator and runs trials on a thread pool.
//! It keeps no state of its own (every job carries everything a trial needs); the coordinator
//! owns the run. [`connect`] is also the CLI's way of reaching the coordinator.
//!
//! - [`connect`]: server URL, bearer token, TLS trust → channel and typed clients.
//! - [`diagnose`]: why a connection failed, when the user can fix it (a scheme the server does
//!   not speak, a server certificate the client cannot trust), in a sentence that says how.
//! - [`execute()`]: one job → one result, a pure call into `sim` / `forage`; also which fitness
//!   trial scores a behaviour ([`fitness_trial`]), for every crate that runs trials.
//! - [`wire`]: the behaviour enum to and from the wire.
//! - [`cores`]: the number of cores, which sizes every thread pool by default.
//! - [`run()`]: the worker loop (register, lease, heartbeat, submit, release at shutdown).
//! - [`replay`]: the dashboard's traced replays, leased and run beside the jobs.
//! - [`pool`]: the trial threads and their queue, and how many fitness trials a thread steps
//!   together ([`pool::MAX_JOBS_PER_TAKE`]).
//! - `policy` (private): the pure batching and backoff decisions the loop follows (its
//!   constants are public as `run::BATCH_WORK` and the like).

pub mod connect;
pub mod diagnose;
pub mod execute;
mod policy;
pub mod pool;
pub mod replay;
pub mod run;
pub mod wire;

pub use connect::{
    AuthInterceptor, ClientArgs, ClientConfig, ConnectError, UserClient, WorkerClient,
};
pub use diagnose::ConnectionProblem;
pub use execute::{ExecuteError, execute, execute_all, fitness_trial};
pub use pool::{cores, one_at_a_time};
pub use run::{Executor, WorkerConfig, WorkerError, WorkerSummary, Working, run, run_with};
