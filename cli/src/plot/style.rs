//! The look and the helpers every figure shares: channel names and colours, the label font, a
//! drawing error that names its file, and axis ranges padded so a flat series stays visible.

use std::path::Path;

use plotters::chart::{ChartContext, SeriesLabelPosition};
use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::{
    BLACK, BitMapBackend, Color, DrawingArea, IntoDrawingArea, PathElement, WHITE,
};
use plotters::style::{RGBColor, ShapeStyle};

/// Names of the five basal ganglia channels in channel order, then "None" (SPEC conventions).
pub const CHANNEL_NAMES: [&str; 6] = [
    "cylinder-seek",
    "cylinder-pickup",
    "wall-seek",
    "corner-seek",
    "cylinder-deposit",
    "None",
];

/// A colour per channel (index 0..4) and for "None" (index 5), readable on white.
pub const CHANNEL_COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(127, 127, 127),
];

/// The colour of channel `index` (`None` and out-of-range indices get the "None" grey).
pub fn channel_colour(index: Option<usize>) -> RGBColor {
    index
        .and_then(|i| CHANNEL_COLOURS.get(i).copied())
        .unwrap_or(CHANNEL_COLOURS[5])
}

/// The display name of channel `index` ("None" for no selection).
pub fn channel_name(index: Option<usize>) -> &'static str {
    index
        .and_then(|i| CHANNEL_NAMES.get(i).copied())
        .unwrap_or(CHANNEL_NAMES[5])
}

/// Font family of every label: DejaVu Sans, embedded in the binary (`cli/assets`, its licence
/// beside it) so figures look the same on every machine and need no system fonts.
pub(super) const FONT: &str = "sans-serif";

/// The TrueType file behind [`FONT`].
static FONT_FILE: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Registers [`FONT_FILE`] as [`FONT`] with plotters, once per process.
fn register_font() -> DrawResult {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let registered = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, plotters::style::FontStyle::Normal, FONT_FILE).is_ok()
    });
    if registered {
        Ok(())
    } else {
        Err("the embedded font cannot be read".into())
    }
}

/// The error type of the drawing code inside the plot module.
pub(super) type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// The drawing area of a figure: an RGB pixel buffer in memory.
pub(super) type Root<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Draws a figure of `width` × `height` pixels with `draw` into memory, then writes it to `path`
/// as a PNG. The error names the file.
pub(super) fn render_png(
    path: &Path,
    (width, height): (u32, u32),
    draw: impl FnOnce(Root<'_>) -> DrawResult,
) -> anyhow::Result<()> {
    let mut pixels = vec![0_u8; width as usize * height as usize * 3];
    register_font()
        .and_then(|()| {
            draw(BitMapBackend::with_buffer(&mut pixels, (width, height)).into_drawing_area())
        })
        .and_then(|()| write_png(path, width, height, &pixels))
        .map_err(|error| anyhow::anyhow!("cannot draw {}: {error}", path.display()))
}

/// Writes 8-bit RGB `pixels` (row by row) to `path` as a PNG, whole or not at all.
fn write_png(path: &Path, width: u32, height: u32, pixels: &[u8]) -> DrawResult {
    let mut file = Vec::new();
    let mut encoder = png::Encoder::new(&mut file, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(pixels)?;
    writer.finish()?;
    crate::output::write_file(path, file)?;
    Ok(())
}

/// `(min, max)` of finite values, widened so a flat series still has a visible range, with a
/// margin of `pad` of the range on each side.
pub fn padded_range(values: impl IntoIterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (mut low, mut high) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.into_iter().filter(|v| v.is_finite()) {
        low = low.min(v);
        high = high.max(v);
    }
    if !low.is_finite() {
        return (0.0, 1.0);
    }
    if high - low < 1e-9 {
        let half = if low.abs() > 1e-9 {
            low.abs() * 0.1
        } else {
            0.5
        };
        return (low - half, high + half);
    }
    let margin = (high - low) * pad;
    (low - margin, high + margin)
}

/// A legend swatch for a line series: a 25-pixel stroke of `style` (`.legend(line_swatch(s))`).
pub(super) fn line_swatch(style: ShapeStyle) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 25, y)], style)
}

/// Draws the chart's legend (framed, on white, labels of `font_size`) at `position`, then writes
/// the figure's file.
pub(super) fn draw_legend_and_save<'a, CT: CoordTranslate>(
    root: &Root<'a>,
    chart: &mut ChartContext<'a, BitMapBackend<'a>, CT>,
    position: SeriesLabelPosition,
    font_size: u32,
) -> DrawResult {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, font_size))
        .draw()?;
    root.present()?;
    Ok(())
}
