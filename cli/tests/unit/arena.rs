//! Tests of `cli/src/arena.rs`.

use evolve_cli::testing::{scenario_shapes, wall_polygon};
use sim::{Scenario, Wall};

#[test]
fn a_rotated_wall_keeps_its_size() {
    let wall = Wall::segment([0.0, 0.0], [1.0, 1.0], 0.02);
    let corners = wall_polygon(&wall);
    let side = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).hypot(a.1 - b.1);
    assert!((side(corners[0], corners[1]) - 2f64.sqrt()).abs() < 1e-9);
    assert!((side(corners[1], corners[2]) - 0.02).abs() < 1e-9);
}

#[test]
fn the_region_covers_the_outer_walls() {
    let shapes = scenario_shapes(&Scenario::wall_seek());
    assert!(shapes.min.0 < 0.0 && shapes.max.0 > 1.0);
    assert_eq!(shapes.walls.len(), Scenario::wall_seek().walls.len());
}
