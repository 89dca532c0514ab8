//! Side-by-side comparison of two weight sets over many seeds: one panel per metric, a bar for
//! the mean of each set with ± one standard deviation, and every seed's value as a dot.

use std::path::Path;

use plotters::prelude::*;

use super::style::{DrawResult, FONT, Root, padded_range, render_png};

/// One metric measured for both sets on every seed.
#[derive(Clone, Debug, PartialEq)]
pub struct ComparisonMetric {
    /// The panel's title (the metric and its unit).
    pub name: String,
    /// The first set's value per seed.
    pub first: Vec<f64>,
    /// The second set's value per seed.
    pub second: Vec<f64>,
}

pub fn mean_and_deviation(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let variance = if values.len() > 1 {
        values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, variance.sqrt())
}

/// Draws the comparison; `names` labels the two sets (e.g. "hand-picked", "tuned").
pub fn draw_comparison(
    path: &Path,
    title: &str,
    names: [&str; 2],
    metrics: &[ComparisonMetric],
) -> anyhow::Result<()> {
    let columns = metrics.len().clamp(1, 3);
    let rows = metrics.len().div_ceil(columns).max(1);
    render_png(
        path,
        (420 * columns as u32, 360 * rows as u32 + 50),
        |root| comparison(root, (rows, columns), title, names, metrics),
    )
}

fn comparison(
    root: Root<'_>,
    (rows, columns): (usize, usize),
    title: &str,
    names: [&str; 2],
    metrics: &[ComparisonMetric],
) -> DrawResult {
    root.fill(&WHITE)?;
    let root = root.titled(title, (FONT, 24))?;
    let panels = root.split_evenly((rows, columns));
    let colours = [RGBColor(127, 127, 127), RGBColor(31, 119, 180)];
    for (metric, area) in metrics.iter().zip(panels.iter()) {
        let (low, high) = padded_range(
            metric
                .first
                .iter()
                .chain(&metric.second)
                .copied()
                .chain([0.0]),
            0.1,
        );
        let mut chart = ChartBuilder::on(area)
            .caption(&metric.name, (FONT, 17))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.6..1.6, low..high)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .light_line_style(WHITE)
            .x_labels(5)
            .x_label_formatter(&|v: &f64| {
                if v.abs() < 1e-6 {
                    names[0].to_owned()
                } else if (v - 1.0).abs() < 1e-6 {
                    names[1].to_owned()
                } else {
                    String::new()
                }
            })
            .x_label_style((FONT, 15))
            .draw()?;
        for (k, values) in [&metric.first, &metric.second].into_iter().enumerate() {
            if values.is_empty() {
                continue;
            }
            let x = k as f64;
            let (mean, deviation) = mean_and_deviation(values);
            chart.draw_series([Rectangle::new(
                [(x - 0.3, 0.0), (x + 0.3, mean)],
                colours[k].mix(0.45).filled(),
            )])?;
            chart.draw_series([ErrorBar::new_vertical(
                x,
                mean - deviation,
                mean,
                mean + deviation,
                BLACK.stroke_width(2),
                14,
            )])?;
            let count = values.len().max(1) as f64;
            chart.draw_series(values.iter().enumerate().map(|(i, &v)| {
                let jitter = (i as f64 / count - 0.5) * 0.4;
                Circle::new((x + jitter, v), 3, colours[k].filled())
            }))?;
        }
    }
    root.present()?;
    Ok(())
}
