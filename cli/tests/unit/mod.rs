//! The cli library's own tests, against the items `evolve_cli::testing` re-exports (the library
//! has no unit-test harness, so the test build does not compile it a second time).
mod arena;
mod bg;
mod output;
mod plot;
mod plot_comparison;
mod plot_style;
mod plot_trajectory;
mod progress;
mod remote;
mod robust;
mod run_table;
