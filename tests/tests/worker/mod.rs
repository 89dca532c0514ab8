//! The worker's loop against a real coordinator.
mod worker_loop;
