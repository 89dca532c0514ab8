//! Conversion of the simulator's arenas (walls, starting cylinders) into the plotting module's
//! plain shapes.

use sim::{Scenario, Wall};

use crate::plot::{ArenaShapes, CircleShape};

/// The four corners of a (possibly rotated) wall rectangle.
pub fn wall_polygon(wall: &Wall) -> Vec<(f64, f64)> {
    let (sin, cos) = wall.angle.sin_cos();
    let [hx, hy] = wall.half_extents;
    [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
        .into_iter()
        .map(|(x, y)| {
            (
                wall.centre[0] + x * cos - y * sin,
                wall.centre[1] + x * sin + y * cos,
            )
        })
        .collect()
}

/// The arena's walls and starting cylinders, drawn over the region the walls cover.
pub fn scenario_shapes(scenario: &Scenario) -> ArenaShapes {
    let walls: Vec<Vec<(f64, f64)>> = scenario.walls.iter().map(wall_polygon).collect();
    let corners = walls.iter().flatten();
    let min = corners
        .clone()
        .fold((0.0f64, 0.0f64), |(x, y), p| (x.min(p.0), y.min(p.1)));
    let max = corners.fold((scenario.width, scenario.height), |(x, y), p| {
        (x.max(p.0), y.max(p.1))
    });
    ArenaShapes {
        min,
        max,
        walls,
        cylinders: scenario
            .cylinders
            .iter()
            .map(|c| CircleShape {
                center: (c.x, c.y),
                radius: c.radius,
            })
            .collect(),
        placed_cylinders: Vec::new(),
    }
}
