//! The headless worker: leases jobs from the coordinator and runs trials on a thread pool.
//! It keeps no state of its own (every job carries everything a trial needs); the coordinator
//! owns the run. [`connect`] is also the CLI's way of reaching the coordinator.

pub mod connect;

pub use connect::{
    AuthInterceptor, ClientArgs, ClientConfig, ConnectError, UserClient, WorkerClient,
};
