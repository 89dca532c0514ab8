//! Figures as PNG files, drawn with plotters from plain data (numbers, names, shapes).
//!
//! Every function here takes already-computed values and a path, and writes one PNG: it knows
//! nothing of the simulator, the basal ganglia or the server, so the commands (and the pipeline)
//! convert their reports into these inputs. The figures follow the paper's: the arena and the
//! robot's path (Figure 9), fitness per generation (Figures 3 and 4), the training error
//! (Figure 5), the ethogram with fear and hunger (Figure 10), salience and GPi output per channel
//! (Figure 11), plus the two-channel selection map and the weight-set comparison.

pub(crate) mod comparison;
mod curves;
mod ethogram;
mod selection_map;
pub(crate) mod style;
pub(crate) mod trajectory;

pub use comparison::{ComparisonMetric, draw_comparison};
pub use curves::{GenerationPoint, draw_error_curve, draw_fitness_curve};
pub use ethogram::{EthogramData, SalienceGpiData, draw_ethogram, draw_salience_gpi};
pub use selection_map::{SelectionMap, SelectionOutcome, draw_selection_map};
pub use trajectory::{ArenaShapes, CircleShape, TrajectoryData, draw_trajectory};
