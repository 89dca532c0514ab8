//! Line figures over an iteration axis: fitness per generation (the paper's Figures 3 and 4) and
//! the backpropagation error curve (Figure 5).

use std::path::Path;

use plotters::prelude::*;

use super::style::{
    DrawResult, FONT, Root, draw_legend_and_save, line_swatch, padded_range, render_png,
};

/// Best and mean fitness of one generation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GenerationPoint {
    /// Generation number (0 = the initial population).
    pub generation: u32,
    /// Best fitness of the generation.
    pub best: f64,
    /// Mean fitness of the generation.
    pub mean: f64,
}

/// Draws best (solid) and mean (dashed) fitness per generation, titled `title`.
pub fn draw_fitness_curve(
    path: &Path,
    title: &str,
    points: &[GenerationPoint],
) -> anyhow::Result<()> {
    render_png(path, (900, 600), |root| fitness_curve(root, title, points))
}

fn fitness_curve(root: Root<'_>, title: &str, points: &[GenerationPoint]) -> DrawResult {
    root.fill(&WHITE)?;
    let last = points
        .iter()
        .map(|p| p.generation)
        .max()
        .unwrap_or(1)
        .max(1);
    let (_, high) = padded_range(points.iter().flat_map(|p| [p.best, p.mean, 0.0]), 0.08);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, 26))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..f64::from(last), 0.0..high)?;
    chart
        .configure_mesh()
        .x_desc("generation")
        .x_labels((last as usize + 1).min(12))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_desc("fitness")
        .light_line_style(WHITE)
        .axis_desc_style((FONT, 18))
        .draw()?;
    let best = RGBColor(214, 39, 40);
    let mean = RGBColor(31, 119, 180);
    chart
        .draw_series(LineSeries::new(
            points.iter().map(|p| (f64::from(p.generation), p.best)),
            best.stroke_width(3),
        ))?
        .label("best")
        .legend(line_swatch(best.stroke_width(3)));
    chart.draw_series(
        points
            .iter()
            .map(|p| Circle::new((f64::from(p.generation), p.best), 3, best.filled())),
    )?;
    chart
        .draw_series(DashedLineSeries::new(
            points.iter().map(|p| (f64::from(p.generation), p.mean)),
            8,
            5,
            mean.stroke_width(2),
        ))?
        .label("mean")
        .legend(line_swatch(mean.stroke_width(2)));
    draw_legend_and_save(&root, &mut chart, SeriesLabelPosition::LowerRight, 18)
}

/// Draws the total training error per iteration (`errors[0]` before the first step) on a logarithmic axis, with the stopping
/// threshold `target` as a horizontal line when given.
pub fn draw_error_curve(
    path: &Path,
    title: &str,
    errors: &[f64],
    target: Option<f64>,
) -> anyhow::Result<()> {
    render_png(path, (900, 600), |root| {
        error_curve(root, title, errors, target)
    })
}

fn error_curve(root: Root<'_>, title: &str, errors: &[f64], target: Option<f64>) -> DrawResult {
    root.fill(&WHITE)?;
    let positive = errors.iter().copied().filter(|e| e.is_finite() && *e > 0.0);
    let low = positive
        .clone()
        .chain(target)
        .fold(f64::INFINITY, f64::min)
        .min(1.0);
    let high = positive
        .chain(target)
        .fold(f64::NEG_INFINITY, f64::max)
        .max(low * 10.0);
    let low = if low.is_finite() { low * 0.7 } else { 1e-3 };
    let high = if high.is_finite() { high * 1.4 } else { 1.0 };
    let iterations = errors.len().saturating_sub(1).max(1) as f64;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, 26))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..iterations, (low..high).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("iteration")
        .y_desc("total error (log scale)")
        .axis_desc_style((FONT, 18))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.3}"))
        .draw()?;
    let line = RGBColor(31, 119, 180);
    chart
        .draw_series(LineSeries::new(
            errors
                .iter()
                .enumerate()
                .filter(|(_, e)| e.is_finite() && **e > 0.0)
                .map(|(i, e)| (i as f64, *e)),
            line.stroke_width(2),
        ))?
        .label(format!(
            "total error ({} iterations)",
            errors.len().saturating_sub(1)
        ))
        .legend(line_swatch(line.stroke_width(2)));
    if let Some(target) = target {
        let red = RGBColor(214, 39, 40);
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, target), (iterations, target)],
                8,
                5,
                red.stroke_width(2),
            ))?
            .label(format!("stop below {target}"))
            .legend(line_swatch(red.stroke_width(2)));
    }
    draw_legend_and_save(&root, &mut chart, SeriesLabelPosition::UpperRight, 18)
}
