//! evolve-cli against a real coordinator: its server commands, history pages, export and the pipeline.
mod export;
mod history_pages;
mod pipeline;
mod server_commands;
