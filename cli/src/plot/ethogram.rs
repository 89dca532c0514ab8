//! Time courses of a foraging run: the ethogram with fear and hunger (the paper's Figure 10) and
//! the salience and GPi output of every channel (Figure 11).

use std::path::Path;

use plotters::prelude::*;

use super::style::{
    CHANNEL_NAMES, DrawResult, FONT, Root, channel_colour, channel_name, draw_legend_and_save,
    line_swatch, padded_range, render_png,
};

/// One foraging run's selection over time.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EthogramData {
    /// The figure's title.
    pub title: String,
    /// Time of each step, seconds.
    pub times: Vec<f64>,
    /// Selected channel per step (`None` = no action).
    pub selected: Vec<Option<usize>>,
    /// Fear per step, in [0, 1].
    pub fear: Vec<f64>,
    /// Hunger per step, in [0, 1].
    pub hunger: Vec<f64>,
}

/// Per-step salience and GPi output of every channel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SalienceGpiData {
    /// The figure's title.
    pub title: String,
    /// Time of each step, seconds.
    pub times: Vec<f64>,
    /// `saliences[step][channel]`.
    pub saliences: Vec<Vec<f64>>,
    /// `gpi[step][channel]`.
    pub gpi: Vec<Vec<f64>>,
    /// The selection threshold on the GPi output, drawn as a dashed line when given.
    pub threshold: Option<f64>,
}

/// Row of a label in the ethogram: channel 0 at the top, "None" at the bottom.
fn row(label: Option<usize>) -> f64 {
    5.0 - label.map_or(5, |k| k.min(5)) as f64
}

/// Draws the ethogram (one row per behaviour, a bar per bout) above fear and hunger.
pub fn draw_ethogram(path: &Path, data: &EthogramData) -> anyhow::Result<()> {
    render_png(path, (1300, 800), |root| ethogram(root, data))
}

fn ethogram(root: Root<'_>, data: &EthogramData) -> DrawResult {
    root.fill(&WHITE)?;
    let root = root.titled(&data.title, (FONT, 26))?;
    let (top, bottom) = root.split_vertically(470);
    let end = data.times.last().copied().unwrap_or(1.0).max(1e-3);

    let mut chart = ChartBuilder::on(&top)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(150)
        .build_cartesian_2d(0.0..end, -0.5..5.5)?;
    chart
        .configure_mesh()
        .y_labels(12)
        .y_label_formatter(&|v: &f64| {
            let k = v.round();
            if (v - k).abs() < 1e-6 && (0.0..=5.0).contains(&k) {
                let label = if k == 0.0 { None } else { Some(5 - k as usize) };
                channel_name(label).to_owned()
            } else {
                String::new()
            }
        })
        .y_label_style((FONT, 16))
        .x_desc("time (s)")
        .axis_desc_style((FONT, 16))
        .light_line_style(WHITE)
        .draw()?;
    let mut bouts = Vec::new();
    let mut start = 0;
    for i in 1..=data.selected.len() {
        if i == data.selected.len() || data.selected[i] != data.selected[start] {
            let t0 = data.times.get(start).copied().unwrap_or(0.0);
            let t1 = data.times.get(i).copied().unwrap_or(end);
            bouts.push((data.selected[start], t0, t1));
            start = i;
        }
    }
    chart.draw_series(bouts.iter().map(|&(label, t0, t1)| {
        let y = row(label);
        Rectangle::new(
            [(t0, y - 0.35), (t1, y + 0.35)],
            channel_colour(label).filled(),
        )
    }))?;

    let mut chart = ChartBuilder::on(&bottom)
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(150)
        .build_cartesian_2d(0.0..end, 0.0..1.05)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("motivation")
        .axis_desc_style((FONT, 16))
        .light_line_style(WHITE)
        .draw()?;
    let fear = RGBColor(214, 39, 40);
    let hunger = RGBColor(31, 119, 180);
    chart
        .draw_series(LineSeries::new(
            data.times.iter().copied().zip(data.fear.iter().copied()),
            fear.stroke_width(2),
        ))?
        .label("fear")
        .legend(line_swatch(fear.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(
            data.times.iter().copied().zip(data.hunger.iter().copied()),
            hunger.stroke_width(2),
        ))?
        .label("hunger")
        .legend(line_swatch(hunger.stroke_width(2)));
    draw_legend_and_save(&root, &mut chart, SeriesLabelPosition::UpperRight, 16)
}

/// Draws, per channel, its salience (left column) and GPi output (right column) over time.
pub fn draw_salience_gpi(path: &Path, data: &SalienceGpiData) -> anyhow::Result<()> {
    let channels = data
        .saliences
        .first()
        .map_or(0, Vec::len)
        .max(data.gpi.first().map_or(0, Vec::len))
        .max(1);
    render_png(path, (1400, 230 * channels as u32 + 60), |root| {
        salience_gpi(root, channels, data)
    })
}

fn salience_gpi(root: Root<'_>, channels: usize, data: &SalienceGpiData) -> DrawResult {
    root.fill(&WHITE)?;
    let root = root.titled(&data.title, (FONT, 26))?;
    let panels = root.split_evenly((channels, 2));
    let end = data.times.last().copied().unwrap_or(1.0).max(1e-3);
    let salience_range = padded_range(data.saliences.iter().flatten().copied(), 0.05);
    for channel in 0..channels {
        let colour = channel_colour(Some(channel));
        let name = CHANNEL_NAMES.get(channel).copied().unwrap_or("channel");
        for (column, (what, series, range)) in [
            (
                "salience (raw weighted sum)",
                &data.saliences,
                salience_range,
            ),
            ("GPi output", &data.gpi, (0.0, 1.0)),
        ]
        .into_iter()
        .enumerate()
        {
            let area = &panels[channel * 2 + column];
            let last_row = channel + 1 == channels;
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{} {name}: {what}", channel + 1), (FONT, 16))
                .margin(6)
                .x_label_area_size(if last_row { 35 } else { 20 })
                .y_label_area_size(55)
                .build_cartesian_2d(0.0..end, range.0..range.1)?;
            let mut mesh = chart.configure_mesh();
            mesh.y_labels(5).light_line_style(WHITE);
            if last_row {
                mesh.x_desc("time (s)");
            }
            mesh.draw()?;
            chart.draw_series(LineSeries::new(
                data.times
                    .iter()
                    .zip(series.iter())
                    .filter_map(|(&t, values)| values.get(channel).map(|&v| (t, v))),
                colour.stroke_width(1),
            ))?;
            if column == 1
                && let Some(threshold) = data.threshold
            {
                chart.draw_series(DashedLineSeries::new(
                    [(0.0, threshold), (end, threshold)],
                    6,
                    4,
                    BLACK.stroke_width(1),
                ))?;
            }
        }
    }
    root.present()?;
    Ok(())
}
