//! The tests crate's integration tests, one module per file, built as one test binary
//! (one link instead of one per file). `.ci/architecture` checks that every file here is listed.
mod automatic_controller;
mod bad_input_binaries;
mod cli;
mod connections;
mod dashboard;
mod evolution;
mod faults;
mod foraging_jobs;
mod load;
mod log_colours;
mod operations;
mod postgres;
mod security;
mod server;
mod slurm;
mod webdriver;
mod worker;
