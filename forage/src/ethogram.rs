//! The paper's Table 1: elementary statistics of the bouts of each behaviour in one run.
//!
//! Pure arithmetic on a sequence of per-step selections; it knows nothing of the robot.
//! This module renders its result as Markdown or CSV strings and does no I/O.
//!
//! Definitions (the paper's columns):
//! - a **bout** is a maximal run of consecutive control steps with the same selection; its
//!   duration is its step count times `dt`;
//! - **Freq**: the number of bouts; **Latency**: the start time of the first bout (the time of its
//!   first step, `index · dt`, so a bout starting at step 0 has latency 0);
//! - **TotDur**: the summed bout durations; **TotDur%**: TotDur as a percentage of the run;
//! - **Mean**, **StdDev**, **StdErr**, **MinDur**, **MaxDur**: of the bout durations. StdDev is
//!   the *sample* standard deviation (divisor n − 1); a single bout has StdDev 0 (and StdErr 0);
//!   StdErr = StdDev / √n;
//! - a behaviour with no bout has Freq 0, TotDur 0, TotDur% 0 and no Latency, Mean, StdDev,
//!   StdErr, MinDur or MaxDur (rendered `-` in Markdown, empty in CSV);
//! - the **Total** row pools every bout of the run: Freq = all bouts, Latency = 0 (the run's
//!   first bout starts at step 0), TotDur = the run's duration (100 %), and the bout statistics
//!   over all bouts together (as the paper's Total row: Mean 0.14 = 37.36 / 272).
//!
//! Rows 1–5 are the channels in the basal ganglia's order, row 6 is "None" (no action selected).

use serde::{Deserialize, Serialize};

/// Number of behaviour channels (rows 1–5).
pub const CHANNEL_COUNT: usize = 5;
/// Number of behaviour rows including "None" (rows 1–6).
pub const ROW_COUNT: usize = CHANNEL_COUNT + 1;

/// The row labels in the paper's wording, rows 1–6.
pub const ROW_NAMES: [&str; ROW_COUNT] = [
    "Cylinder-seek",
    "Cylinder-pickup",
    "Wall-seek",
    "Corner-seek",
    "Cylinder-deposit",
    "None",
];

/// One row of Table 1. Times in seconds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Table1Row {
    /// Number of bouts.
    pub freq: usize,
    /// Start time of the first bout; `None` when there was no bout.
    pub latency: Option<f64>,
    /// Summed duration of the bouts.
    pub total_duration: f64,
    /// `total_duration` as a percentage of the run.
    pub total_duration_percent: f64,
    /// Mean bout duration.
    pub mean: Option<f64>,
    /// Sample standard deviation (n − 1) of the bout durations; 0 for a single bout.
    pub std_dev: Option<f64>,
    /// Standard error of the mean bout duration: `std_dev / √freq`.
    pub std_err: Option<f64>,
    /// Shortest bout.
    pub min_duration: Option<f64>,
    /// Longest bout.
    pub max_duration: Option<f64>,
}

/// The paper's Table 1: rows 1–5 (channels), 6 (None) and the Total row.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Table1 {
    /// Rows 1–6 in order: the five channels, then "None".
    pub rows: [Table1Row; ROW_COUNT],
    /// The Total row over all bouts.
    pub total: Table1Row,
    /// Duration of the run in seconds (steps × dt).
    pub duration: f64,
}

/// A maximal run of identical selections.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Bout {
    /// Row index 0..6 (channel index, or 5 = None).
    pub row: usize,
    /// First step of the bout.
    pub start_step: usize,
    /// Number of steps.
    pub steps: usize,
}

/// Maps a selection to its row index: the channel, or [`CHANNEL_COUNT`] for `None`.
///
/// Channels outside 0..5 are counted as "None" (they cannot be selected in a five-channel run).
pub fn row_of(selection: Option<usize>) -> usize {
    match selection {
        Some(channel) if channel < CHANNEL_COUNT => channel,
        _ => CHANNEL_COUNT,
    }
}

/// Splits a selection sequence into its bouts, in order.
pub fn bouts(selections: &[Option<usize>]) -> Vec<Bout> {
    let mut result: Vec<Bout> = Vec::new();
    for (step, &selection) in selections.iter().enumerate() {
        let row = row_of(selection);
        match result.last_mut() {
            Some(bout) if bout.row == row => bout.steps += 1,
            _ => result.push(Bout {
                row,
                start_step: step,
                steps: 1,
            }),
        }
    }
    result
}

/// Number of behaviour switches: bouts minus one (0 for an empty run).
pub fn switch_count(selections: &[Option<usize>]) -> usize {
    bouts(selections).len().saturating_sub(1)
}

fn row_statistics(durations: &[f64], first_start: Option<f64>, run_duration: f64) -> Table1Row {
    let n = durations.len();
    // A fold from +0 (an empty `sum()` of f64 is −0, which would print as "-0.00").
    let total: f64 = durations.iter().fold(0.0, |sum, d| sum + d);
    let percent = if run_duration > 0.0 {
        100.0 * total / run_duration
    } else {
        0.0
    };
    if n == 0 {
        return Table1Row {
            total_duration_percent: percent,
            ..Table1Row::default()
        };
    }
    let mean = total / n as f64;
    let std_dev = if n > 1 {
        let squares: f64 = durations.iter().map(|d| (d - mean) * (d - mean)).sum();
        (squares / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    let min = durations.iter().copied().fold(f64::INFINITY, f64::min);
    let max = durations.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Table1Row {
        freq: n,
        latency: first_start,
        total_duration: total,
        total_duration_percent: percent,
        mean: Some(mean),
        std_dev: Some(std_dev),
        std_err: Some(std_dev / (n as f64).sqrt()),
        min_duration: Some(min),
        max_duration: Some(max),
    }
}

/// Computes Table 1 from one selection per control step, each step lasting `dt` seconds.
pub fn table1(selections: &[Option<usize>], dt: f64) -> Table1 {
    let all = bouts(selections);
    let duration = selections.len() as f64 * dt;
    let rows = std::array::from_fn(|row| {
        let of_row: Vec<&Bout> = all.iter().filter(|b| b.row == row).collect();
        let durations: Vec<f64> = of_row.iter().map(|b| b.steps as f64 * dt).collect();
        let first = of_row.first().map(|b| b.start_step as f64 * dt);
        row_statistics(&durations, first, duration)
    });
    let durations: Vec<f64> = all.iter().map(|b| b.steps as f64 * dt).collect();
    let first = all.first().map(|b| b.start_step as f64 * dt);
    Table1 {
        rows,
        total: row_statistics(&durations, first, duration),
        duration,
    }
}

/// The column headers, in the paper's order.
pub const COLUMNS: [&str; 9] = [
    "Freq", "Latency", "TotDur", "TotDur%", "Mean", "StdDev", "StdErr", "MinDur", "MaxDur",
];

impl Table1Row {
    /// The nine values in column order (`None` where undefined).
    pub fn values(&self) -> [Option<f64>; 9] {
        [
            Some(self.freq as f64),
            self.latency,
            Some(self.total_duration),
            Some(self.total_duration_percent),
            self.mean,
            self.std_dev,
            self.std_err,
            self.min_duration,
            self.max_duration,
        ]
    }
}

impl Table1 {
    /// Row labels with their numbers (`1. Cylinder-seek` … `6. None`, `Total`) and rows.
    fn labelled_rows(&self) -> Vec<(String, &Table1Row)> {
        let mut labelled: Vec<(String, &Table1Row)> = self
            .rows
            .iter()
            .enumerate()
            .map(|(i, row)| (format!("{}. {}", i + 1, ROW_NAMES[i]), row))
            .collect();
        labelled.push(("Total".to_string(), &self.total));
        labelled
    }

    /// Renders the table as GitHub Markdown, times in seconds with two decimals (as the paper).
    pub fn to_markdown(&self) -> String {
        let mut out = String::from("| Behavioral elements |");
        for column in COLUMNS {
            out.push_str(&format!(" {column} |"));
        }
        out.push_str("\n|---|");
        out.push_str(&"---:|".repeat(COLUMNS.len()));
        out.push('\n');
        for (label, row) in self.labelled_rows() {
            out.push_str(&format!("| {label} |"));
            for value in row.values() {
                match value {
                    Some(v) => out.push_str(&format!(" {v:.2} |")),
                    None => out.push_str(" - |"),
                }
            }
            out.push('\n');
        }
        out
    }

    /// Renders the table as CSV (header line, then rows 1–6 and Total); full precision,
    /// undefined values empty.
    pub fn to_csv(&self) -> String {
        let mut header = vec!["behaviour".to_owned()];
        header.extend(COLUMNS.iter().map(|column| (*column).to_owned()));
        let mut rows = vec![header];
        for (label, row) in self.labelled_rows() {
            let mut fields = vec![label];
            fields.extend(
                row.values()
                    .into_iter()
                    .map(|value| value.map_or_else(String::new, |v| v.to_string())),
            );
            rows.push(fields);
        }
        crate::trace::csv_text(rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    /// A hand-made run, dt = 0.5 s:
    /// steps: 0 0 0 N N 2 0 0 2 2 2 2  (N = None)
    /// bouts: ch0 [0,3) 1.5 s; None [3,5) 1.0 s; ch2 [5,6) 0.5 s; ch0 [6,8) 1.0 s; ch2 [8,12) 2.0 s
    fn hand_made() -> Vec<Option<usize>> {
        let s = Some;
        vec![
            s(0),
            s(0),
            s(0),
            None,
            None,
            s(2),
            s(0),
            s(0),
            s(2),
            s(2),
            s(2),
            s(2),
        ]
    }

    #[test]
    fn bouts_are_maximal_runs() {
        let found = bouts(&hand_made());
        let rows: Vec<(usize, usize, usize)> = found
            .iter()
            .map(|b| (b.row, b.start_step, b.steps))
            .collect();
        assert_eq!(
            rows,
            vec![(0, 0, 3), (5, 3, 2), (2, 5, 1), (0, 6, 2), (2, 8, 4)]
        );
        assert_eq!(switch_count(&hand_made()), 4);
        assert_eq!(switch_count(&[]), 0);
    }

    #[test]
    fn hand_made_sequence_gives_hand_computed_table() {
        let table = table1(&hand_made(), 0.5);
        assert!(close(table.duration, 6.0));

        // Cylinder-seek: bouts 1.5 and 1.0.
        let row = &table.rows[0];
        assert_eq!(row.freq, 2);
        assert_eq!(row.latency, Some(0.0));
        assert!(close(row.total_duration, 2.5));
        assert!(close(row.total_duration_percent, 100.0 * 2.5 / 6.0));
        assert!(close(row.mean.unwrap(), 1.25));
        // Sample SD of {1.5, 1.0}: sqrt((0.0625 + 0.0625) / 1) = sqrt(0.125).
        assert!(close(row.std_dev.unwrap(), 0.125f64.sqrt()));
        assert!(close(row.std_err.unwrap(), 0.125f64.sqrt() / 2f64.sqrt()));
        assert_eq!(row.min_duration, Some(1.0));
        assert_eq!(row.max_duration, Some(1.5));

        // Wall-seek: bouts 0.5 and 2.0, first at step 5 → latency 2.5 s.
        let row = &table.rows[2];
        assert_eq!(row.freq, 2);
        assert_eq!(row.latency, Some(2.5));
        assert!(close(row.mean.unwrap(), 1.25));
        assert!(close(row.std_dev.unwrap(), 1.125f64.sqrt()));

        // None: a single bout of 1.0 s at step 3: StdDev and StdErr are 0 by definition.
        let row = &table.rows[5];
        assert_eq!(row.freq, 1);
        assert_eq!(row.latency, Some(1.5));
        assert_eq!(row.std_dev, Some(0.0));
        assert_eq!(row.std_err, Some(0.0));
        assert_eq!(row.min_duration, Some(1.0));

        // Behaviours never selected: zero and undefined.
        for row in [&table.rows[1], &table.rows[3], &table.rows[4]] {
            assert_eq!(row.freq, 0);
            assert_eq!(row.latency, None);
            assert_eq!(row.total_duration, 0.0);
            assert_eq!(row.mean, None);
            assert_eq!(row.std_dev, None);
        }

        // Total: five bouts {1.5, 1.0, 0.5, 1.0, 2.0}, mean 1.2, sample variance 0.325.
        let total = &table.total;
        assert_eq!(total.freq, 5);
        assert_eq!(total.latency, Some(0.0));
        assert!(close(total.total_duration, 6.0));
        assert!(close(total.total_duration_percent, 100.0));
        assert!(close(total.mean.unwrap(), 1.2));
        assert!(close(total.std_dev.unwrap(), 0.325f64.sqrt()));
        assert!(close(total.std_err.unwrap(), 0.325f64.sqrt() / 5f64.sqrt()));
        assert_eq!(total.min_duration, Some(0.5));
        assert_eq!(total.max_duration, Some(2.0));

        let summed: f64 = table.rows.iter().map(|r| r.total_duration).sum();
        assert!(close(summed, table.duration));
    }

    #[test]
    fn empty_run_has_empty_table() {
        let table = table1(&[], 0.1);
        assert_eq!(table.total.freq, 0);
        assert_eq!(table.total.latency, None);
        assert_eq!(table.duration, 0.0);
    }

    #[test]
    fn markdown_and_csv_have_the_papers_columns_and_rows() {
        let table = table1(&hand_made(), 0.5);
        let markdown = table.to_markdown();
        let lines: Vec<&str> = markdown.lines().collect();
        assert_eq!(lines.len(), 2 + 7);
        assert_eq!(
            lines[0],
            "| Behavioral elements | Freq | Latency | TotDur | TotDur% | Mean | StdDev | StdErr \
             | MinDur | MaxDur |"
        );
        assert_eq!(
            lines[2],
            "| 1. Cylinder-seek | 2.00 | 0.00 | 2.50 | 41.67 | 1.25 | 0.35 | 0.25 | 1.00 | 1.50 |"
        );
        assert_eq!(
            lines[3],
            "| 2. Cylinder-pickup | 0.00 | - | 0.00 | 0.00 | - | - | - | - | - |"
        );
        assert!(lines[7].starts_with("| 6. None | 1.00 | 1.50 |"));
        assert!(lines[8].starts_with("| Total | 5.00 | 0.00 | 6.00 | 100.00 |"));

        let csv = table.to_csv();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 8);
        assert_eq!(
            lines[0],
            "behaviour,Freq,Latency,TotDur,TotDur%,Mean,StdDev,StdErr,MinDur,MaxDur"
        );
        assert_eq!(lines[2], "2. Cylinder-pickup,0,,0,0,,,,,");
        assert_eq!(lines[6], "6. None,1,1.5,1,16.666666666666668,1,0,0,1,1");
        for line in &lines {
            assert_eq!(line.split(',').count(), 10);
        }
    }
}
