//! The foraging trial through the basal ganglia loop, its trace and its statistics.
//! Pure and synchronous: no I/O, no clock.

pub mod ethogram;
pub mod fitness;
pub mod fixed_action;
pub mod motivation;
pub mod perception;
pub mod reference_controllers;

pub use ethogram::{Table1, Table1Row, table1};
pub use fitness::{ForagingSummary, fitness_of_summary};
