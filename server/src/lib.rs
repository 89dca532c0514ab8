//! The evolve coordinator: the genetic algorithm's driver, the job queue with leases, the gRPC
//! services and the SQLite store.
