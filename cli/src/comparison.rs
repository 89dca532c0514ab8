//! Two salience weight sets on the same held-out seeds — cylinders deposited, time to the last
//! deposit, behaviour switches, share of time with no action, clean selection, fitness — as a
//! Markdown table, `comparison.png` and JSON; shared by `forage compare` and the pipeline.
//!
//! [`compare_weights`] does the computation (forage's `summary_over_seeds` for both sets on the
//! same seeds); [`Comparison`] renders it.

use std::path::Path;

use anyhow::Context;
use brain::SalienceWeights;
use forage::{ForagingConfig, SeedSummary};
use serde::Serialize;

use crate::plot::{self, ComparisonMetric};

/// Both weight sets' results on the same seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// Label of the baseline set in tables and figures ("hand-picked" by default).
    pub baseline_name: String,
    /// Label of the tuned set.
    pub tuned_name: String,
    /// The baseline's results on every seed.
    pub baseline: SeedSummary,
    /// The tuned set's results on the same seeds.
    pub tuned: SeedSummary,
}

/// Runs `base` (its salience weights replaced) with `baseline` and with `tuned` on every seed,
/// on up to `threads` threads. Deterministic: the result does not depend on `threads`.
pub fn compare_weights(
    base: &ForagingConfig,
    baseline: SalienceWeights,
    tuned: SalienceWeights,
    seeds: &[u64],
    threads: usize,
) -> Comparison {
    let with = |weights: SalienceWeights| {
        let mut config = base.clone();
        config.salience = weights;
        config.record_trace = false;
        forage::summary_over_seeds(&config, seeds, threads)
    };
    Comparison {
        baseline_name: "hand-picked".to_owned(),
        tuned_name: "tuned".to_owned(),
        baseline: with(baseline),
        tuned: with(tuned),
    }
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { 0.0 } else { sum / n as f64 }
}

impl Comparison {
    /// The compared metrics, per seed, for the figure and the table.
    pub fn metrics(&self) -> Vec<ComparisonMetric> {
        let metric =
            |name: &str, value: &dyn Fn(&forage::summary::SeedResult) -> f64| ComparisonMetric {
                name: name.to_owned(),
                first: self.baseline.per_seed.iter().map(value).collect(),
                second: self.tuned.per_seed.iter().map(value).collect(),
            };
        vec![
            metric("cylinders deposited (of 4)", &|r| {
                f64::from(r.cylinders_deposited)
            }),
            metric("time of the last deposit (s)", &|r| r.last_deposit_seconds),
            metric("behaviour switches", &|r| f64::from(r.behaviour_switches)),
            metric("time with no action (%)", &|r| r.none_fraction * 100.0),
            metric("clean selection (%)", &|r| {
                r.clean_selection_fraction * 100.0
            }),
            metric("fitness", &|r| r.fitness),
        ]
    }

    /// True when the tuned weights have the higher mean fitness and deposit no fewer cylinders
    /// on average (the acceptance rule).
    pub fn tuned_is_better(&self) -> bool {
        self.tuned.mean_fitness > self.baseline.mean_fitness
            && self.tuned.mean_deposited >= self.baseline.mean_deposited
    }

    /// The comparison as a Markdown table (means over the seeds) with the verdict.
    pub fn to_markdown(&self) -> String {
        let seeds = &self.baseline.seeds;
        let range = match (seeds.first(), seeds.last()) {
            (Some(first), Some(last)) => format!("seeds {first}..={last}"),
            _ => "no seeds".to_owned(),
        };
        let mut out = format!(
            "{} held-out {range}, {:.0} s each; mean over seeds (min–max)\n\n\
             | measure | {} | {} |\n|---|---:|---:|\n",
            seeds.len(),
            self.baseline.duration_seconds,
            self.baseline_name,
            self.tuned_name
        );
        for metric in self.metrics() {
            let cell = |values: &[f64]| {
                let low = values.iter().copied().fold(f64::INFINITY, f64::min);
                let high = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                if values.is_empty() {
                    "-".to_owned()
                } else {
                    format!(
                        "{:.2} ({:.2}–{:.2})",
                        mean(values.iter().copied()),
                        low,
                        high
                    )
                }
            };
            out += &format!(
                "| {} | {} | {} |\n",
                metric.name,
                cell(&metric.first),
                cell(&metric.second)
            );
        }
        out += &format!(
            "| runs with ≥ 3 deposited | {} / {} | {} / {} |\n\n",
            self.baseline.runs_with_three_or_more,
            seeds.len(),
            self.tuned.runs_with_three_or_more,
            seeds.len()
        );
        out += &format!(
            "{} weights: fitness {:.4} vs {:.4}, deposited {:.2} vs {:.2} -> {}\n",
            self.tuned_name,
            self.tuned.mean_fitness,
            self.baseline.mean_fitness,
            self.tuned.mean_deposited,
            self.baseline.mean_deposited,
            if self.tuned_is_better() {
                "better (higher fitness, no fewer cylinders)"
            } else {
                "NOT better (needs a higher fitness and no fewer cylinders)"
            }
        );
        out
    }

    /// Draws the comparison figure.
    pub fn draw(&self, path: &Path) -> anyhow::Result<()> {
        plot::draw_comparison(
            path,
            &format!(
                "{} vs {} salience weights on {} held-out seeds (bars: mean ± s.d.; dots: seeds)",
                self.baseline_name,
                self.tuned_name,
                self.baseline.seeds.len()
            ),
            [&self.baseline_name, &self.tuned_name],
            &self.metrics(),
        )
    }

    /// Writes `comparison.png`, `comparison.md` and `comparison.json` into `dir`.
    pub fn write(&self, dir: &Path) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        self.draw(&dir.join("comparison.png"))?;
        let write = |name: &str, text: String| crate::output::write_file(&dir.join(name), text);
        write("comparison.md", self.to_markdown())?;
        write(
            "comparison.json",
            serde_json::to_string_pretty(self)? + "\n",
        )?;
        Ok(())
    }
}
