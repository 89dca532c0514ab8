//! Arenas as data: the size, walls, cylinders and start-pose distribution of a trial, with the
//! three arenas of the paper as constructors. Serde-serialisable, so an arena can live in a file.
//!
//! Coordinates: metres, origin at the arena's lower-left inner corner, x right, y up; the free
//! floor is `[0, width] × [0, height]` and the four outer walls lie outside it.
//! This module is geometry only; the physics is in `world`.
//!
//! Choices (SPEC §2 \[choice\]):
//! - every arena is a **1 m square** with 20 mm thick outer walls;
//! - **wall-seek** (paper Figure 1, "walls in its centre"): a cross of two 400 × 20 mm walls at
//!   the centre, so a robot that goes straight always meets a wall within about half a metre;
//! - **corner-seek**: the plain square;
//! - **foraging**: the plain square with four dynamic cylinders of **25 mm diameter** (12.5 mm
//!   radius) on the corners of a 140 mm square centred in the arena;
//! - start poses: uniform over the floor shrunk by the robot radius plus 10 mm, heading uniform in
//!   [−π, π), rejecting poses closer than [`START_CLEARANCE`] to a wall or a cylinder; the
//!   corner-seek fitness trials start beside a wall instead ([`Scenario::corner_seek_from_walls`]).

use std::f64::consts::PI;

use rand::Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::robot::{Pose, ROBOT_RADIUS};

/// Thickness of the outer walls of the built-in arenas.
pub const OUTER_WALL_THICKNESS: f64 = 0.02;
/// Minimum gap between the robot's body and any wall or cylinder at the start.
pub const START_CLEARANCE: f64 = 0.005;
/// Radius of the built-in foraging cylinders (25 mm diameter).
pub const CYLINDER_RADIUS: f64 = 0.0125;
/// How many start poses are drawn before a scenario is declared to have no free start pose.
pub const START_ATTEMPTS: usize = 10_000;

/// Errors in a scenario or while placing the robot in it.
#[derive(Debug, Error, PartialEq)]
pub enum ScenarioError {
    #[error("invalid scenario: {0}")]
    /// The scenario makes no sense (the message says which part).
    Invalid(String),
    #[error("no free start pose found in {attempts} draws")]
    /// Every start pose drawn overlapped a wall or a cylinder.
    NoFreeStartPose {
        /// How many poses were drawn.
        attempts: usize,
    },
}

/// A static wall: a rectangle with its centre, half extents and rotation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    /// Centre, metres.
    pub centre: [f64; 2],
    /// Half width and half height before rotation, metres.
    pub half_extents: [f64; 2],
    /// Rotation, radians counter-clockwise.
    pub angle: f64,
}

impl Wall {
    /// An axis-aligned rectangle from its corners.
    pub fn rect(x_min: f64, y_min: f64, x_max: f64, y_max: f64) -> Wall {
        Wall {
            centre: [(x_min + x_max) / 2.0, (y_min + y_max) / 2.0],
            half_extents: [(x_max - x_min).abs() / 2.0, (y_max - y_min).abs() / 2.0],
            angle: 0.0,
        }
    }

    /// A segment from `a` to `b` with the given thickness (the rectangle around it).
    pub fn segment(a: [f64; 2], b: [f64; 2], thickness: f64) -> Wall {
        let dx = b[0] - a[0];
        let dy = b[1] - a[1];
        Wall {
            centre: [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0],
            half_extents: [dx.hypot(dy) / 2.0, thickness / 2.0],
            angle: dy.atan2(dx),
        }
    }

    /// Distance from a point to the wall's surface; negative inside the wall.
    pub fn signed_distance(&self, point: [f64; 2]) -> f64 {
        let (sin, cos) = self.angle.sin_cos();
        let dx = point[0] - self.centre[0];
        let dy = point[1] - self.centre[1];
        // Into the wall's frame.
        let local_x = (cos * dx + sin * dy).abs() - self.half_extents[0];
        let local_y = (-sin * dx + cos * dy).abs() - self.half_extents[1];
        let outside = local_x.max(0.0).hypot(local_y.max(0.0));
        let inside = local_x.max(local_y).min(0.0);
        outside + inside
    }

    fn is_valid(&self) -> bool {
        self.centre.iter().all(|v| v.is_finite())
            && self.half_extents.iter().all(|v| v.is_finite() && *v > 0.0)
            && self.angle.is_finite()
    }
}

/// A cylinder standing on the floor (a dynamic body the robot can push and pick up).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cylinder {
    /// Centre, metres.
    pub x: f64,
    /// Centre, metres.
    pub y: f64,
    /// Metres.
    pub radius: f64,
}

/// Where the robot may start.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartRegion {
    /// Uniform over a rectangle and a heading interval `[heading_min, heading_max)`.
    Rect {
        /// Metres.
        x_min: f64,
        /// Metres.
        x_max: f64,
        /// Metres.
        y_min: f64,
        /// Metres.
        y_max: f64,
        /// Radians.
        heading_min: f64,
        /// Radians (exclusive).
        heading_max: f64,
    },
    /// One of these poses, chosen uniformly.
    Poses(Vec<Pose>),
    /// Beside one of the four outer walls, chosen with equal chance: the body's gap to that
    /// wall uniform in `[gap_min, gap_max]`, the position along it uniform, the heading
    /// uniform in [−π, π) (so half the starts face the wall).
    AlongWalls {
        /// Metres.
        gap_min: f64,
        /// Metres.
        gap_max: f64,
    },
}

/// An arena: size, walls, cylinders and the start-pose distribution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// A short name for reports and plots.
    pub name: String,
    /// Inner width (x), metres.
    pub width: f64,
    /// Inner height (y), metres.
    pub height: f64,
    /// Static walls, outer ones included.
    pub walls: Vec<Wall>,
    /// Dynamic cylinders, in index order (the index names a cylinder in events).
    pub cylinders: Vec<Cylinder>,
    /// Where the robot starts.
    pub start: StartRegion,
}

impl Scenario {
    /// A plain `width × height` square with outer walls and the default start region.
    pub fn square(name: &str, width: f64, height: f64) -> Scenario {
        let t = OUTER_WALL_THICKNESS;
        let walls = vec![
            Wall::rect(-t, -t, width + t, 0.0),
            Wall::rect(-t, height, width + t, height + t),
            Wall::rect(-t, 0.0, 0.0, height),
            Wall::rect(width, 0.0, width + t, height),
        ];
        let margin = ROBOT_RADIUS + 0.01;
        Scenario {
            name: name.to_string(),
            width,
            height,
            walls,
            cylinders: Vec::new(),
            start: StartRegion::Rect {
                x_min: margin,
                x_max: width - margin,
                y_min: margin,
                y_max: height - margin,
                heading_min: -PI,
                heading_max: PI,
            },
        }
    }

    /// The wall-seek arena: a 1 m square with a cross of two 400 × 20 mm walls in its centre.
    pub fn wall_seek() -> Scenario {
        let mut scenario = Scenario::square("wall-seek", 1.0, 1.0);
        scenario.walls.push(Wall::rect(0.3, 0.49, 0.7, 0.51));
        scenario.walls.push(Wall::rect(0.49, 0.3, 0.51, 0.7));
        scenario
    }

    /// The corner-seek arena: the plain 1 m square.
    pub fn corner_seek() -> Scenario {
        Scenario::square("corner-seek", 1.0, 1.0)
    }

    /// The corner-seek arena with the robot starting beside a wall (body 5–40 mm from it, any
    /// heading): where the foraging robot's corner-seek starts, handed over by wall-seek at a
    /// wall, at whatever angle it met it.
    pub fn corner_seek_from_walls() -> Scenario {
        let mut scenario = Scenario::corner_seek();
        scenario.start = StartRegion::AlongWalls {
            gap_min: START_CLEARANCE,
            gap_max: 0.04,
        };
        scenario
    }

    /// The foraging arena: the plain 1 m square with four 25 mm cylinders near the middle.
    pub fn foraging() -> Scenario {
        let mut scenario = Scenario::square("foraging", 1.0, 1.0);
        for (dx, dy) in [(-0.07, -0.07), (0.07, -0.07), (-0.07, 0.07), (0.07, 0.07)] {
            scenario.cylinders.push(Cylinder {
                x: 0.5 + dx,
                y: 0.5 + dy,
                radius: CYLINDER_RADIUS,
            });
        }
        scenario
    }

    /// The four inner corners: lower-left, lower-right, upper-right, upper-left.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        [
            [0.0, 0.0],
            [self.width, 0.0],
            [self.width, self.height],
            [0.0, self.height],
        ]
    }

    /// The index (as [`Scenario::corners`]) of the corner whose `margin × margin` square holds
    /// the point, if any.
    pub fn corner_of(&self, point: [f64; 2], margin: f64) -> Option<usize> {
        self.corners().iter().position(|corner| {
            (point[0] - corner[0]).abs() <= margin && (point[1] - corner[1]).abs() <= margin
        })
    }

    /// True when the point lies within `margin` of a corner along both axes.
    pub fn in_corner(&self, point: [f64; 2], margin: f64) -> bool {
        self.corner_of(point, margin).is_some()
    }

    /// The smallest distance from a point to any wall surface (negative inside a wall).
    pub fn wall_distance(&self, point: [f64; 2]) -> f64 {
        self.walls
            .iter()
            .map(|wall| wall.signed_distance(point))
            .fold(f64::INFINITY, f64::min)
    }

    /// True when a robot at this position keeps `clearance` from every wall and cylinder.
    pub fn is_free(&self, point: [f64; 2], clearance: f64) -> bool {
        let body = ROBOT_RADIUS + clearance;
        self.wall_distance(point) >= body
            && self
                .cylinders
                .iter()
                .all(|c| (point[0] - c.x).hypot(point[1] - c.y) >= body + c.radius)
            && point[0] >= 0.0
            && point[0] <= self.width
            && point[1] >= 0.0
            && point[1] <= self.height
    }

    /// Checks sizes, walls, cylinders and the start region for sense.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let invalid = |message: String| Err(ScenarioError::Invalid(message));
        if !(self.width.is_finite() && self.height.is_finite())
            || self.width <= 2.0 * ROBOT_RADIUS
            || self.height <= 2.0 * ROBOT_RADIUS
            || self.width > 100.0
            || self.height > 100.0
        {
            return invalid(format!(
                "arena size {} × {} m must be finite, wider than the robot and at most 100 m",
                self.width, self.height
            ));
        }
        if let Some(index) = self.walls.iter().position(|w| !w.is_valid()) {
            return invalid(format!(
                "wall {index} has a non-finite or non-positive size"
            ));
        }
        for (index, c) in self.cylinders.iter().enumerate() {
            let inside = c.x >= 0.0 && c.x <= self.width && c.y >= 0.0 && c.y <= self.height;
            if !(c.radius.is_finite() && c.radius > 0.0 && c.radius < 0.5 && inside) {
                return invalid(format!(
                    "cylinder {index} must have a radius in (0, 0.5) m and lie on the floor"
                ));
            }
        }
        match &self.start {
            StartRegion::Rect {
                x_min,
                x_max,
                y_min,
                y_max,
                heading_min,
                heading_max,
            } => {
                let finite = [x_min, x_max, y_min, y_max, heading_min, heading_max]
                    .iter()
                    .all(|v| v.is_finite());
                if !finite || x_min > x_max || y_min > y_max || heading_min > heading_max {
                    return invalid("the start rectangle must be finite and ordered".into());
                }
            }
            StartRegion::Poses(poses) => {
                if poses.is_empty() || poses.iter().any(|p| !p.is_finite()) {
                    return invalid("the start pose list must be non-empty and finite".into());
                }
            }
            StartRegion::AlongWalls { gap_min, gap_max } => {
                let room = self.width.min(self.height) / 2.0 - ROBOT_RADIUS;
                if !(gap_min.is_finite() && gap_max.is_finite())
                    || *gap_min < 0.0
                    || gap_min > gap_max
                    || *gap_max > room
                {
                    return invalid(format!(
                        "the wall band's gaps must be ordered, non-negative and at most {room} m"
                    ));
                }
            }
        }
        Ok(())
    }

    /// Draws a start pose from the start region, rejecting poses that overlap a wall or cylinder.
    pub fn draw_start_pose(&self, rng: &mut impl Rng) -> Result<Pose, ScenarioError> {
        self.validate()?;
        for _ in 0..START_ATTEMPTS {
            let pose = match &self.start {
                StartRegion::Rect {
                    x_min,
                    x_max,
                    y_min,
                    y_max,
                    heading_min,
                    heading_max,
                } => Pose {
                    x: x_min + (x_max - x_min) * rng.random::<f64>(),
                    y: y_min + (y_max - y_min) * rng.random::<f64>(),
                    heading: heading_min + (heading_max - heading_min) * rng.random::<f64>(),
                },
                StartRegion::Poses(poses) => poses[rng.random_range(0..poses.len())],
                StartRegion::AlongWalls { gap_min, gap_max } => {
                    let wall = rng.random_range(0..4u32);
                    let offset = ROBOT_RADIUS + gap_min + (gap_max - gap_min) * rng.random::<f64>();
                    let along = rng.random::<f64>();
                    let heading = -PI + 2.0 * PI * rng.random::<f64>();
                    let (x, y) = match wall {
                        0 => (along * self.width, offset),
                        1 => (self.width - offset, along * self.height),
                        2 => (along * self.width, self.height - offset),
                        _ => (offset, along * self.height),
                    };
                    Pose { x, y, heading }
                }
            };
            if self.is_free([pose.x, pose.y], START_CLEARANCE) {
                return Ok(pose);
            }
        }
        Err(ScenarioError::NoFreeStartPose {
            attempts: START_ATTEMPTS,
        })
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    #[test]
    fn wall_distance_is_signed_and_respects_rotation() {
        let wall = Wall::rect(0.0, 0.0, 1.0, 0.1);
        assert!((wall.signed_distance([0.5, 0.3]) - 0.2).abs() < 1e-12);
        assert!((wall.signed_distance([0.5, 0.05]) + 0.05).abs() < 1e-12);
        assert!((wall.signed_distance([1.3, 0.5]) - 0.5).abs() < 1e-12);
        let diagonal = Wall::segment([0.0, 0.0], [1.0, 1.0], 0.02);
        let d = diagonal.signed_distance([0.0, 1.0]);
        assert!((d - (0.5f64.sqrt() - 0.01)).abs() < 1e-12);
    }

    #[test]
    fn built_in_arenas_are_valid_and_have_what_the_spec_says() {
        for scenario in [
            Scenario::wall_seek(),
            Scenario::corner_seek(),
            Scenario::foraging(),
        ] {
            scenario.validate().unwrap();
            assert_eq!((scenario.width, scenario.height), (1.0, 1.0));
        }
        assert_eq!(Scenario::wall_seek().walls.len(), 6);
        assert!(Scenario::wall_seek().wall_distance([0.5, 0.5]) < 0.0);
        assert_eq!(Scenario::corner_seek().walls.len(), 4);
        let foraging = Scenario::foraging();
        assert_eq!(foraging.cylinders.len(), 4);
        for c in &foraging.cylinders {
            assert!((c.x - 0.5).abs() < 0.1 && (c.y - 0.5).abs() < 0.1);
            assert_eq!(c.radius * 2.0, 0.025);
        }
    }

    #[test]
    fn corners_are_found_within_their_margin_only() {
        let scenario = Scenario::foraging();
        assert_eq!(scenario.corner_of([0.05, 0.05], 0.1), Some(0));
        assert_eq!(scenario.corner_of([0.95, 0.97], 0.1), Some(2));
        assert!(scenario.in_corner([0.02, 0.92], 0.1));
        assert!(!scenario.in_corner([0.15, 0.05], 0.1));
        assert!(!scenario.in_corner([0.5, 0.5], 0.1));
    }

    #[test]
    fn start_poses_are_seeded_and_never_overlap_walls_or_cylinders() {
        for scenario in [Scenario::wall_seek(), Scenario::foraging()] {
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            for _ in 0..500 {
                let pose = scenario.draw_start_pose(&mut rng).unwrap();
                assert!(scenario.is_free([pose.x, pose.y], START_CLEARANCE));
                assert!((-PI..PI).contains(&pose.heading));
            }
        }
        let draw = |seed| {
            Scenario::wall_seek()
                .draw_start_pose(&mut ChaCha8Rng::seed_from_u64(seed))
                .unwrap()
        };
        assert_eq!(draw(1), draw(1));
        assert_ne!(draw(1), draw(2));
    }

    #[test]
    fn wall_band_starts_lie_beside_a_wall_and_are_seeded() {
        let scenario = Scenario::corner_seek_from_walls();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut walls_seen = [false; 4];
        for _ in 0..400 {
            let pose = scenario.draw_start_pose(&mut rng).unwrap();
            let gap = scenario.wall_distance([pose.x, pose.y]) - ROBOT_RADIUS;
            assert!((START_CLEARANCE..=0.04 + 1e-12).contains(&gap), "gap {gap}");
            let nearest = [pose.y, 1.0 - pose.x, 1.0 - pose.y, pose.x]
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .map(|(i, _)| i)
                .unwrap();
            walls_seen[nearest] = true;
        }
        assert_eq!(walls_seen, [true; 4]);
        let mut band = Scenario::corner_seek();
        band.start = StartRegion::AlongWalls {
            gap_min: 0.05,
            gap_max: 0.01,
        };
        assert!(band.validate().is_err());
    }

    #[test]
    fn bad_scenarios_are_rejected_with_a_reason() {
        let mut scenario = Scenario::corner_seek();
        scenario.width = f64::NAN;
        assert!(matches!(
            scenario.validate(),
            Err(ScenarioError::Invalid(_))
        ));
        let mut blocked = Scenario::corner_seek();
        blocked.walls.push(Wall::rect(0.0, 0.0, 1.0, 1.0));
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert_eq!(
            blocked.draw_start_pose(&mut rng),
            Err(ScenarioError::NoFreeStartPose {
                attempts: START_ATTEMPTS
            })
        );
        let mut empty = Scenario::corner_seek();
        empty.start = StartRegion::Poses(Vec::new());
        assert!(empty.validate().is_err());
    }

    #[test]
    fn scenarios_round_trip_through_json() {
        let scenario = Scenario::foraging();
        let text = serde_json::to_string(&scenario).unwrap();
        let back: Scenario = serde_json::from_str(&text).unwrap();
        // serde_json parses floats to within an ulp, not always bit-exactly.
        assert_eq!(back.name, scenario.name);
        assert_eq!(back.cylinders, scenario.cylinders);
        assert_eq!(back.walls.len(), scenario.walls.len());
        for (a, b) in back.walls.iter().zip(&scenario.walls) {
            assert!((a.centre[0] - b.centre[0]).abs() < 1e-12);
            assert!((a.half_extents[1] - b.half_extents[1]).abs() < 1e-12);
        }
        assert!(matches!(back.start, StartRegion::Rect { .. }));
    }
}
