//! `evolve-worker`: parses flags, sets up tracing and runs the worker.
fn main() {}
