//! The cli crate's integration tests, one module per file, built as one test binary
//! (one link instead of one per file). `.ci/architecture` checks that every file here is listed.

mod cli_flags;
mod export;
mod history_pages;
mod pipeline;
mod server_commands;
