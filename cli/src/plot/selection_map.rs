//! The two-channel selection map: for every pair of saliences of channels 1 and 2, which channel
//! the basal ganglia select (one, the other, none or both).

use std::path::Path;

use plotters::prelude::*;

use super::style::{DrawResult, FONT, Root, render_png};

/// What the model selected for one pair of saliences.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SelectionOutcome {
    /// Neither channel is below the threshold.
    Neither,
    /// Channel 1 alone.
    First,
    /// Channel 2 alone.
    Second,
    /// Both channels are below the threshold at once.
    Both,
}

impl SelectionOutcome {
    fn colour(self) -> RGBColor {
        match self {
            SelectionOutcome::Neither => RGBColor(200, 200, 200),
            SelectionOutcome::First => RGBColor(31, 119, 180),
            SelectionOutcome::Second => RGBColor(255, 127, 14),
            SelectionOutcome::Both => RGBColor(148, 103, 189),
        }
    }

    fn label(self) -> &'static str {
        match self {
            SelectionOutcome::Neither => "none selected",
            SelectionOutcome::First => "channel 1 selected",
            SelectionOutcome::Second => "channel 2 selected",
            SelectionOutcome::Both => "both selected",
        }
    }
}

/// A grid of outcomes: `outcomes[i][j]` for channel 1 salience `values[i]` and channel 2
/// salience `values[j]`.
#[derive(Clone, Debug, PartialEq)]
pub struct SelectionMap {
    /// The figure's title.
    pub title: String,
    /// The salience values of each axis, ascending and evenly spaced.
    pub values: Vec<f64>,
    /// The outcome per pair.
    pub outcomes: Vec<Vec<SelectionOutcome>>,
}

/// Draws the map as coloured cells with a legend.
pub fn draw_selection_map(path: &Path, map: &SelectionMap) -> anyhow::Result<()> {
    render_png(path, (1000, 820), |root| selection_map(root, map))
}

fn selection_map(root: Root<'_>, map: &SelectionMap) -> DrawResult {
    root.fill(&WHITE)?;
    let (plot, legend) = root.split_horizontally(800);
    let step = if map.values.len() > 1 {
        map.values[1] - map.values[0]
    } else {
        1.0
    };
    let low = map.values.first().copied().unwrap_or(0.0) - step / 2.0;
    let high = map.values.last().copied().unwrap_or(1.0) + step / 2.0;
    let mut chart = ChartBuilder::on(&plot)
        .caption(&map.title, (FONT, 22))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(low..high, low..high)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .label_style((FONT, 15))
        .x_desc("salience of channel 1")
        .y_desc("salience of channel 2")
        .axis_desc_style((FONT, 18))
        .draw()?;
    chart.draw_series(map.outcomes.iter().enumerate().flat_map(|(i, row)| {
        let x = map.values.get(i).copied().unwrap_or(0.0);
        row.iter().enumerate().map(move |(j, outcome)| {
            let y = map.values.get(j).copied().unwrap_or(0.0);
            Rectangle::new(
                [
                    (x - step / 2.0, y - step / 2.0),
                    (x + step / 2.0, y + step / 2.0),
                ],
                outcome.colour().filled(),
            )
        })
    }))?;

    let legend = legend.margin(80, 10, 5, 10);
    for (k, outcome) in [
        SelectionOutcome::First,
        SelectionOutcome::Second,
        SelectionOutcome::Both,
        SelectionOutcome::Neither,
    ]
    .into_iter()
    .enumerate()
    {
        let y = 40 * k as i32;
        legend.draw(&Rectangle::new(
            [(0, y), (24, y + 24)],
            outcome.colour().filled(),
        ))?;
        legend.draw(&Text::new(outcome.label(), (32, y + 4), (FONT, 15)))?;
    }
    root.present()?;
    Ok(())
}
