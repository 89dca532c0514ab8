//! The headless worker: leases jobs from the coordinator and runs trials on a thread pool.
