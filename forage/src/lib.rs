//! The foraging trial through the basal ganglia loop, its trace and its statistics.
//! Pure and synchronous: no I/O, no clock.
//!
//! # Map
//! - [`trial`]: [`run_foraging`] — the robot in the foraging arena, every control step through
//!   perception, motivation, salience, the basal ganglia and the selected behaviour;
//!   [`ForagingConfig`], [`ForagingReport`].
//! - [`perception`]: wall-, cylinder-, corner-detect and gripper-status (±1).
//! - [`motivation`]: fear and hunger.
//! - [`fixed_action`]: the cylinder-pickup and cylinder-deposit sequences and their busy signal.
//! - [`ethogram`]: the paper's Table 1 from the selection sequence, as Markdown and CSV.
//! - [`trace`]: the per-step record and its CSV.
//! - [`fitness`]: the salience-tuning fitness and the summary a worker reports.
//! - [`summary`]: statistics over many seeds.
//! - [`reference_controllers`]: hand-designed wall-seek, corner-seek and cylinder-seek networks
//!   (baselines).
//!
//! The automatic controller's results over run seeds are measured by the `controller_sweep`
//! benchmark (package evolve-tests) and reported in the README; the hand-designed networks of
//! [`reference_controllers`] are a baseline and a fixture for tests, not part of it.

pub mod ethogram;
pub mod fitness;
pub mod fixed_action;
pub mod motivation;
pub mod perception;
pub mod reference_controllers;
pub mod summary;
pub mod trace;
pub mod trial;

pub use ethogram::{Table1, Table1Row, table1};
pub use fitness::{ForagingSummary, fitness_of_summary};
pub use summary::{SeedSummary, summary_over_seeds};
pub use trace::{ForagingEvent, ForagingTraceStep, TimedEvent, trace_to_csv};
pub use trial::{
    DEFAULT_DURATION_SECONDS, DEFAULT_SEED, ForagingConfig, ForagingError, ForagingReport,
    ForagingTermination, PersistenceRule, foraging_fitness, foraging_scenario, run_foraging,
    try_run_foraging,
};
