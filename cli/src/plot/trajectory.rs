//! The arena seen from above with the robot's path (the paper's Figure 9): walls, cylinders (where
//! they started and where they ended), the path coloured by the behaviour that drove each step
//! when labels are given, and the start and end marked.

use std::path::Path;

use plotters::prelude::*;

use super::style::{
    DrawResult, FONT, Root, channel_colour, channel_name, draw_legend_and_save, render_png,
};

/// A disc in arena coordinates (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CircleShape {
    /// Centre, metres.
    pub center: (f64, f64),
    /// Radius, metres.
    pub radius: f64,
}

/// What the arena contains, in metres.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ArenaShapes {
    /// Lower-left corner of the drawn region.
    pub min: (f64, f64),
    /// Upper-right corner of the drawn region.
    pub max: (f64, f64),
    /// Every wall (outer and inner) as a closed polygon.
    pub walls: Vec<Vec<(f64, f64)>>,
    /// Cylinders at the start.
    pub cylinders: Vec<CircleShape>,
    /// Where cylinders were put down by the gripper (drawn filled; the start ones then as
    /// outlines).
    pub placed_cylinders: Vec<CircleShape>,
}

/// A trajectory figure's data.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrajectoryData {
    /// The figure's title.
    pub title: String,
    /// Walls and cylinders.
    pub arena: ArenaShapes,
    /// Robot centre per step.
    pub path: Vec<(f64, f64)>,
    /// Per step, the selected channel (`None` = no action); empty for an unlabelled path.
    pub labels: Vec<Option<usize>>,
    /// The robot's radius, drawn at the end position.
    pub robot_radius: f64,
}

/// Draws the arena and the path to a square PNG.
pub fn draw_trajectory(path: &Path, data: &TrajectoryData) -> anyhow::Result<()> {
    // Wide enough that a metre is as long across as up (the arena stays square).
    render_png(path, (1150, 960), |root| trajectory(root, data))
}

/// Points of a circle as a polygon, for discs in data units.
fn circle_points(circle: &CircleShape) -> Vec<(f64, f64)> {
    (0..48)
        .map(|k| {
            let angle = k as f64 / 48.0 * std::f64::consts::TAU;
            (
                circle.center.0 + circle.radius * angle.cos(),
                circle.center.1 + circle.radius * angle.sin(),
            )
        })
        .collect()
}

/// Maximal runs of consecutive steps with the same label, each with the index range it covers
/// (including the first point of the next run, so the drawn path has no gaps).
pub fn runs(labels: &[Option<usize>], points: usize) -> Vec<(Option<usize>, usize, usize)> {
    let mut runs = Vec::new();
    let mut start = 0;
    for i in 1..=points {
        let boundary = i == points || labels.get(i) != labels.get(start);
        if boundary {
            runs.push((
                labels.get(start).copied().flatten(),
                start,
                (i + 1).min(points),
            ));
            start = i;
        }
    }
    runs
}

/// The strip right of the arena that holds the legend, as a fraction of the arena's span
/// [choice]: outside the arena, the legend never hides a corner (where the cylinders go).
const LEGEND_STRIP: f64 = 0.3;

fn trajectory(root: Root<'_>, data: &TrajectoryData) -> DrawResult {
    root.fill(&WHITE)?;
    let arena = &data.arena;
    let span = (arena.max.0 - arena.min.0)
        .max(arena.max.1 - arena.min.1)
        .max(1e-3);
    let pad = span * 0.03;
    let arena_right = arena.min.0 + span + pad;
    let x_max = arena_right + span * LEGEND_STRIP;
    let x_range = arena.min.0 - pad..x_max;
    let (y_min, y_max) = (arena.min.1 - pad, arena.min.1 + span + pad);
    let y_range = y_min..y_max;
    let mut chart = ChartBuilder::on(&root)
        .caption(&data.title, (FONT, 24))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x_range, y_range)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .axis_desc_style((FONT, 18))
        .light_line_style(WHITE)
        .x_label_formatter(&|x: &f64| {
            if *x <= arena_right {
                format!("{x:.1}")
            } else {
                String::new()
            }
        })
        .draw()?;
    // The legend's strip is blank paper, not more floor.
    chart.draw_series([Rectangle::new(
        [(arena_right, y_min), (x_max, y_max)],
        WHITE.filled(),
    )])?;

    let wall = RGBColor(70, 70, 70);
    chart
        .draw_series(
            arena
                .walls
                .iter()
                .map(|w| Polygon::new(w.clone(), wall.filled())),
        )?
        .label("walls")
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], wall.filled()));
    let cylinder = RGBColor(184, 134, 11);
    let ring = |c: &CircleShape| {
        let mut ring = circle_points(c);
        ring.push(ring[0]);
        ring
    };
    if !arena.placed_cylinders.is_empty() {
        chart
            .draw_series(
                arena
                    .cylinders
                    .iter()
                    .map(|c| PathElement::new(ring(c), cylinder.stroke_width(2))),
            )?
            .label("cylinders at start")
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, cylinder.stroke_width(2)));
        chart
            .draw_series(
                arena
                    .placed_cylinders
                    .iter()
                    .map(|c| Polygon::new(circle_points(c), cylinder.filled())),
            )?
            .label("cylinders put down")
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, cylinder.filled()));
    } else if !arena.cylinders.is_empty() {
        chart
            .draw_series(
                arena
                    .cylinders
                    .iter()
                    .map(|c| Polygon::new(circle_points(c), cylinder.filled())),
            )?
            .label("cylinders")
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, cylinder.filled()));
    }

    let points = &data.path;
    if data.labels.is_empty() {
        let blue = RGBColor(31, 119, 180);
        chart
            .draw_series(LineSeries::new(
                points.iter().copied(),
                blue.stroke_width(2),
            ))?
            .label("robot path")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2))
            });
    } else {
        let runs = runs(&data.labels, points.len());
        chart.draw_series(runs.iter().map(|&(label, start, end)| {
            PathElement::new(
                points[start..end].to_vec(),
                channel_colour(label).stroke_width(2),
            )
        }))?;
        let mut present: Vec<Option<usize>> = runs.iter().map(|r| r.0).collect();
        present.sort_by_key(|label| label.unwrap_or(usize::MAX));
        present.dedup();
        for label in present {
            let colour = channel_colour(label);
            chart
                .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
                .label(channel_name(label))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
                });
        }
    }

    if let (Some(&start), Some(&end)) = (points.first(), points.last()) {
        let green = RGBColor(0, 150, 0);
        chart
            .draw_series([Circle::new(start, 7, green.filled())])?
            .label("start")
            .legend(move |(x, y)| Circle::new((x + 10, y), 6, green.filled()));
        let red = RGBColor(200, 0, 0);
        if data.robot_radius > 0.0 {
            let mut body = circle_points(&CircleShape {
                center: end,
                radius: data.robot_radius,
            });
            body.push(body[0]);
            chart.draw_series([PathElement::new(body, red.stroke_width(2))])?;
        }
        chart
            .draw_series([TriangleMarker::new(end, 9, red.filled())])?
            .label("end")
            .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 7, red.filled()));
    }

    draw_legend_and_save(&root, &mut chart, SeriesLabelPosition::UpperRight, 16)
}
