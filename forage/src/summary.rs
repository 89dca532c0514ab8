//! Foraging statistics over many seeds: mean deposits, Table 1 averages, the clean-selection
//! share. Runs the trials (on a few threads) and averages; prints nothing.

use serde::{Deserialize, Serialize};

use crate::ethogram::{COLUMNS, ROW_COUNT, ROW_NAMES, Table1, Table1Row};
use crate::trial::{ForagingConfig, ForagingReport, run_foraging};

/// The headline numbers of one seed's run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedResult {
    pub seed: u64,
    pub cylinders_deposited: u32,
    pub last_deposit_seconds: f64,
    pub behaviour_switches: u32,
    pub none_fraction: f64,
    pub clean_selection_fraction: f64,
    pub fitness: f64,
}

impl SeedResult {
    fn of(report: &ForagingReport) -> SeedResult {
        SeedResult {
            seed: report.seed,
            cylinders_deposited: report.cylinders_deposited,
            last_deposit_seconds: report.last_deposit_seconds,
            behaviour_switches: report.behaviour_switches,
            none_fraction: report.none_fraction,
            clean_selection_fraction: report.clean_selection_fraction,
            fitness: report.fitness,
        }
    }
}

/// One averaged Table 1 cell: the mean over the seeds where it is defined, and how many those
/// were (a behaviour never selected in a run has no Latency or Mean there).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AveragedCell {
    pub mean: Option<f64>,
    pub defined_in: usize,
}

/// Means over the seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedSummary {
    pub seeds: Vec<u64>,
    pub per_seed: Vec<SeedResult>,
    pub duration_seconds: f64,
    pub mean_deposited: f64,
    /// Runs that deposited at least 3 cylinders.
    pub runs_with_three_or_more: usize,
    pub mean_last_deposit_seconds: f64,
    pub mean_switches: f64,
    pub mean_none_fraction: f64,
    pub mean_clean_selection_fraction: f64,
    pub mean_fitness: f64,
    /// Table 1 averaged cell by cell: rows 1–6 then Total, columns as [`COLUMNS`].
    pub table1_mean: Vec<[AveragedCell; 9]>,
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { 0.0 } else { sum / n as f64 }
}

fn average_tables(tables: &[&Table1]) -> Vec<[AveragedCell; 9]> {
    let rows_of = |t: &Table1| -> Vec<Table1Row> {
        let mut rows: Vec<Table1Row> = t.rows.to_vec();
        rows.push(t.total.clone());
        rows
    };
    let all: Vec<Vec<Table1Row>> = tables.iter().map(|t| rows_of(t)).collect();
    (0..ROW_COUNT + 1)
        .map(|row| {
            std::array::from_fn(|column| {
                let defined: Vec<f64> = all
                    .iter()
                    .filter_map(|rows| rows[row].values()[column])
                    .collect();
                AveragedCell {
                    mean: (!defined.is_empty()).then(|| mean(defined.iter().copied())),
                    defined_in: defined.len(),
                }
            })
        })
        .collect()
}

/// Runs `config` once per seed (the config's own seed is replaced) and averages.
///
/// The runs are spread over up to `threads` threads (at least 1); the result does not depend on
/// the thread count.
pub fn summary_over_seeds(config: &ForagingConfig, seeds: &[u64], threads: usize) -> SeedSummary {
    let threads = threads.clamp(1, seeds.len().max(1));
    let mut reports: Vec<Option<ForagingReport>> = vec![None; seeds.len()];
    std::thread::scope(|scope| {
        let chunk = seeds.len().div_ceil(threads).max(1);
        for (seed_chunk, report_chunk) in seeds.chunks(chunk).zip(reports.chunks_mut(chunk)) {
            scope.spawn(move || {
                for (seed, slot) in seed_chunk.iter().zip(report_chunk.iter_mut()) {
                    let mut run = config.clone();
                    run.seed = *seed;
                    run.record_trace = false;
                    *slot = Some(run_foraging(&run));
                }
            });
        }
    });
    let reports: Vec<ForagingReport> = reports.into_iter().flatten().collect();
    let per_seed: Vec<SeedResult> = reports.iter().map(SeedResult::of).collect();
    let tables: Vec<&Table1> = reports.iter().map(|r| &r.table1).collect();
    SeedSummary {
        seeds: seeds.to_vec(),
        duration_seconds: config.duration_seconds,
        mean_deposited: mean(per_seed.iter().map(|r| f64::from(r.cylinders_deposited))),
        runs_with_three_or_more: per_seed
            .iter()
            .filter(|r| r.cylinders_deposited >= 3)
            .count(),
        mean_last_deposit_seconds: mean(per_seed.iter().map(|r| r.last_deposit_seconds)),
        mean_switches: mean(per_seed.iter().map(|r| f64::from(r.behaviour_switches))),
        mean_none_fraction: mean(per_seed.iter().map(|r| r.none_fraction)),
        mean_clean_selection_fraction: mean(per_seed.iter().map(|r| r.clean_selection_fraction)),
        mean_fitness: mean(per_seed.iter().map(|r| r.fitness)),
        table1_mean: average_tables(&tables),
        per_seed,
    }
}

impl SeedSummary {
    /// The averages as Markdown: the headline numbers, then Table 1's mean cells.
    pub fn to_markdown(&self) -> String {
        let mut out = format!(
            "Over {} seeds of {:.0} s each:\n\n\
             | measure | mean |\n|---|---:|\n\
             | cylinders deposited (of 4) | {:.2} |\n\
             | runs with ≥ 3 deposited | {} / {} |\n\
             | time of the last deposit (s) | {:.1} |\n\
             | behaviour switches | {:.1} |\n\
             | share of steps with no action | {:.3} |\n\
             | clean-selection share | {:.3} |\n\
             | fitness | {:.3} |\n\n",
            self.seeds.len(),
            self.duration_seconds,
            self.mean_deposited,
            self.runs_with_three_or_more,
            self.seeds.len(),
            self.mean_last_deposit_seconds,
            self.mean_switches,
            self.mean_none_fraction,
            self.mean_clean_selection_fraction,
            self.mean_fitness,
        );
        out.push_str("Table 1, mean over seeds (cells undefined in a run are left out):\n\n");
        out.push_str("| Behavioral elements |");
        for column in COLUMNS {
            out.push_str(&format!(" {column} |"));
        }
        out.push_str("\n|---|");
        out.push_str(&"---:|".repeat(COLUMNS.len()));
        out.push('\n');
        for (row, cells) in self.table1_mean.iter().enumerate() {
            let label = if row < ROW_COUNT {
                format!("{}. {}", row + 1, ROW_NAMES[row])
            } else {
                "Total".to_string()
            };
            out.push_str(&format!("| {label} |"));
            for cell in cells {
                match cell.mean {
                    Some(v) => out.push_str(&format!(" {v:.2} |")),
                    None => out.push_str(" - |"),
                }
            }
            out.push('\n');
        }
        out
    }
}
