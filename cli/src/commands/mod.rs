//! One module per command of `evolve-cli`: its flags (clap `Args`) and its `run`. No command
//! module uses another: what several commands share lives beside this folder, in the crate's
//! other modules.

pub mod bench;
pub mod bg;
pub mod export;
pub mod fetch_best;
pub mod forage;
pub mod local_worker;
pub mod pipeline;
pub mod plot;
pub mod replay;
pub mod runs;
pub mod status;
pub mod watch;
