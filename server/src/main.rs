//! `evolve-server`: parses flags, sets up tracing and runs the coordinator.
fn main() {}
