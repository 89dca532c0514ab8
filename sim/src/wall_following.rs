//! A measurable criterion of **coherent wall following** for corner-seek networks, computed from
//! the robot's path in replays on held-out seeds. Pure functions of a path (or of a controller
//! and its seeds); the fitness plays no part, so a genome cannot meet it by a lucky trial score.
//!
//! # One replay
//! [`path_metrics`] measures a path (the poses of a trial's trace, then its final pose) against
//! the arena's walls. A pose is **near a wall** when the gap between the robot's body and the
//! nearest wall surface is at most [`NEAR_WALL_GAP`] (50 mm, the IR range: the wall is within
//! sight of a sensor). Distances are taken over one-second segments ([`SAMPLE_STEPS`]), so that
//! jitter in place (a robot pushing against a wall, dithering at the edge of the binary range)
//! adds nothing. A replay **follows walls** ([`PathMetrics::follows_walls`]) when all hold:
//!
//! | measure | threshold | what fails it |
//! |---|---|---|
//! | longest unbroken run of poses near walls (a corner turned without leaving the walls stays in the run) | ≥ [`MIN_LONGEST_BOUT_FRACTION`] (half the replay, 10 s) | circling or wandering in the open floor; an obstacle avoider, which leaves each wall it meets |
//! | walls followed: walls along which the robot covered, near that wall, a stretch of at least [`MIN_WALL_STRETCH`] (0.2 m) | ≥ [`MIN_WALLS_FOLLOWED`] (2) | parking or pushing at a wall, circling at one spot of a wall |
//! | progress along walls: over the one-second segments that start and end near the same wall, the distance along its axis | ≥ [`MIN_WALL_PATH`] (0.8 m) | parking, creeping, bouncing off walls |
//! | moving: share of one-second segments with a displacement of at least [`MIN_SECOND_DISPLACEMENT`] (20 mm) | ≥ [`MIN_MOVING_FRACTION`] (0.8) | parking, spinning on the spot, stopping after a first stretch |
//!
//! Two walls means that the robot turned a corner and carried on along the next wall: that is
//! what the foraging robot needs from corner-seek (it reaches corners by following walls).
//!
//! Why these values (measured on the held-out seeds below, 3000 steps = 20 s): the hand-written
//! right-hand follower of the sim tests stays near walls for unbroken runs of 0.67–1.0 of the
//! replay, follows 2–4 walls, progresses 1.5–2.4 m along them and moves in every second (9 of
//! 10 replays; on the tenth its open-floor veer is a circle that never meets a wall); forage's
//! reference follower passes all 10. Evolved networks that park against a wall follow no wall
//! (stretches under 0.2 m), progress at most 0.26 m and move in 0–60 % of their seconds; robots
//! that stop at or push against the first wall move in 5–30 %; spinning or circling robots
//! follow no wall; the obstacle avoider's longest run near walls is 0.19–0.45 of the replay.
//! Evolved followers progress 1.2–2.0 m along 2–3 walls and move in every second.
//!
//! # A genome
//! [`assess`] replays a controller in the corner-seek arena for the fitness trial's 3000 control
//! steps on held-out seeds ([`HELD_OUT_SEEDS`]: 10 seeds from [`FIRST_HELD_OUT_SEED`] =
//! 7 000 000; job seeds are `evo::derive_seed`'s 64-bit hashes of the run seed and the job's
//! coordinates, so they are not among them). The genome shows coherent wall following
//! ([`GenomeAssessment::coherent`]) when at least [`MIN_REPLAYS_PASSED`] (8 of the 10) replays
//! follow walls: most start poses, not one lucky one.
//!
//! Not a fitness function and not used by the GA: it judges the GA's output.

use brain::mlp::Mlp;

use crate::robot::{Pose, ROBOT_RADIUS};
use crate::scenario::Scenario;
use crate::trial::{DEFAULT_CONTROL_STEPS, TrialBehaviour, TrialError, traced_replays};

/// A pose is near a wall when the body's gap to the wall surface is at most this (metres): the
/// IR range, so the wall is within sight of a sensor.
pub const NEAR_WALL_GAP: f64 = 0.05;
/// The shortest unbroken run of poses near walls, as a share of the replay, in a replay that
/// follows walls: half of it (10 s of a 20 s trial).
pub const MIN_LONGEST_BOUT_FRACTION: f64 = 0.5;
/// The smallest stretch (metres, along the wall) covered near a wall for it to count as followed.
pub const MIN_WALL_STRETCH: f64 = 0.2;
/// The fewest walls followed in a replay that follows walls.
pub const MIN_WALLS_FOLLOWED: usize = 2;
/// The least distance (metres) travelled near walls in a replay that follows walls.
pub const MIN_WALL_PATH: f64 = 0.8;
/// Control steps per path sample: one second.
pub const SAMPLE_STEPS: usize = 150;
/// A one-second segment in which the robot moves at least this far (metres, start to end) is
/// moving: 20 mm/s, an eighth of the cruising speed of a follower.
pub const MIN_SECOND_DISPLACEMENT: f64 = 0.02;
/// The smallest share of moving one-second segments in a replay that follows walls.
pub const MIN_MOVING_FRACTION: f64 = 0.8;
/// The first of the held-out replay seeds.
pub const FIRST_HELD_OUT_SEED: u64 = 7_000_000;
/// How many held-out seeds a genome is replayed on.
pub const HELD_OUT_REPLAYS: u64 = 10;
/// The fewest replays (of [`HELD_OUT_REPLAYS`]) that must follow walls.
pub const MIN_REPLAYS_PASSED: usize = 8;

/// The held-out replay seeds, in order.
pub const HELD_OUT_SEEDS: std::ops::Range<u64> =
    FIRST_HELD_OUT_SEED..FIRST_HELD_OUT_SEED + HELD_OUT_REPLAYS;

/// What one path shows of wall following.
#[derive(Clone, Debug, PartialEq)]
pub struct PathMetrics {
    /// Poses measured.
    pub poses: usize,
    /// Share of poses near a wall.
    pub near_wall_fraction: f64,
    /// Path length over one-second samples (metres).
    pub path_length: f64,
    /// Progress along walls (metres): over the one-second segments that start and end near the
    /// same wall, the distance covered along that wall's axis.
    pub wall_path_length: f64,
    /// The longest run of consecutive poses near a wall, as a share of the poses.
    pub longest_bout_fraction: f64,
    /// Share of the one-second segments that start and end near the same wall and progress at
    /// least [`MIN_SECOND_DISPLACEMENT`] along it.
    pub following_fraction: f64,
    /// Share of the one-second segments in which the robot moved at least
    /// [`MIN_SECOND_DISPLACEMENT`].
    pub moving_fraction: f64,
    /// Per wall of the scenario (in its order): the stretch along the wall covered near it.
    pub wall_stretches: Vec<f64>,
    /// Walls whose stretch is at least [`MIN_WALL_STRETCH`].
    pub walls_followed: usize,
}

impl PathMetrics {
    /// The thresholds this path misses, named (empty when it follows walls).
    pub fn failures(&self) -> Vec<&'static str> {
        let mut failed = Vec::new();
        if self.longest_bout_fraction < MIN_LONGEST_BOUT_FRACTION {
            failed.push("unbroken time near walls");
        }
        if self.walls_followed < MIN_WALLS_FOLLOWED {
            failed.push("walls followed");
        }
        if self.wall_path_length < MIN_WALL_PATH {
            failed.push("distance along walls");
        }
        if self.moving_fraction < MIN_MOVING_FRACTION {
            failed.push("moving");
        }
        failed
    }

    /// True when the path meets every threshold of the criterion.
    pub fn follows_walls(&self) -> bool {
        self.failures().is_empty()
    }
}

/// A wall's long axis: its unit direction (for the projection of positions along it).
fn long_axis(wall: &crate::scenario::Wall) -> [f64; 2] {
    let (sin, cos) = wall.angle.sin_cos();
    if wall.half_extents[0] >= wall.half_extents[1] {
        [cos, sin]
    } else {
        [-sin, cos]
    }
}

fn distance(a: &Pose, b: &Pose) -> f64 {
    (b.x - a.x).hypot(b.y - a.y)
}

/// Measures a path (one pose per control step, in order; headings are not used) in `scenario`.
pub fn path_metrics(scenario: &Scenario, path: &[Pose]) -> PathMetrics {
    let walls = &scenario.walls;
    // Per wall: (min, max) of the projections of the near-wall positions on its long axis.
    let mut extents: Vec<Option<(f64, f64)>> = vec![None; walls.len()];
    // Per pose: the nearest wall when it is near, and the position along that wall's axis.
    let mut near_walls: Vec<Option<(usize, f64)>> = Vec::with_capacity(path.len());
    for pose in path {
        let point = [pose.x, pose.y];
        let nearest = walls
            .iter()
            .enumerate()
            .map(|(index, wall)| (index, wall.signed_distance(point) - ROBOT_RADIUS))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let near = match nearest {
            Some((index, gap)) if gap <= NEAR_WALL_GAP => {
                let axis = long_axis(&walls[index]);
                let along = axis[0] * pose.x + axis[1] * pose.y;
                let extent = extents[index].get_or_insert((along, along));
                extent.0 = extent.0.min(along);
                extent.1 = extent.1.max(along);
                Some((index, along))
            }
            _ => None,
        };
        near_walls.push(near);
    }
    // One-second segments: jitter in place (a robot pushing against a wall, dithering at the
    // edge of the binary range) adds nothing to them.
    let mut path_length = 0.0;
    let mut wall_path_length = 0.0;
    let mut segments = 0usize;
    let mut moving = 0usize;
    let mut following = 0usize;
    let mut start = 0;
    while start + 1 < path.len() {
        let end = (start + SAMPLE_STEPS).min(path.len() - 1);
        let length = distance(&path[start], &path[end]);
        path_length += length;
        // Along a wall: near the same wall at both ends; the progress is along its axis.
        let along = match (near_walls[start], near_walls[end]) {
            (Some((a, from)), Some((b, to))) if a == b => (to - from).abs(),
            _ => 0.0,
        };
        wall_path_length += along;
        // A last, partial segment counts for the distances only.
        if end - start == SAMPLE_STEPS {
            segments += 1;
            if length >= MIN_SECOND_DISPLACEMENT {
                moving += 1;
            }
            if along >= MIN_SECOND_DISPLACEMENT {
                following += 1;
            }
        }
        start = end;
    }
    let wall_stretches: Vec<f64> = extents
        .iter()
        .map(|extent| extent.map_or(0.0, |(low, high)| high - low))
        .collect();
    let near = near_walls.iter().filter(|near| near.is_some()).count();
    // Bouts: maximal runs of consecutive poses near a wall (any wall: a corner turned without
    // leaving the walls stays in the bout).
    let mut longest_bout = 0usize;
    let mut bout = 0usize;
    for near in &near_walls {
        bout = if near.is_some() { bout + 1 } else { 0 };
        longest_bout = longest_bout.max(bout);
    }
    let share = |count: usize, of: usize| {
        if of == 0 {
            0.0
        } else {
            count as f64 / of as f64
        }
    };
    PathMetrics {
        poses: path.len(),
        near_wall_fraction: share(near, path.len()),
        path_length,
        wall_path_length,
        moving_fraction: share(moving, segments),
        following_fraction: share(following, segments),
        longest_bout_fraction: share(longest_bout, path.len()),
        walls_followed: wall_stretches
            .iter()
            .filter(|&&stretch| stretch >= MIN_WALL_STRETCH)
            .count(),
        wall_stretches,
    }
}

/// One held-out replay of a genome.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    /// The replay's seed.
    pub seed: u64,
    /// The corner-seek fitness of the replay (eq. 2), for reference only.
    pub fitness: f64,
    /// tgh of the replay, for reference only.
    pub wall_time_fraction: f64,
    /// What the path shows.
    pub metrics: PathMetrics,
}

/// A genome's replays on the held-out seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct GenomeAssessment {
    /// The replays, in seed order.
    pub replays: Vec<Replay>,
}

impl GenomeAssessment {
    /// Replays whose path follows walls.
    pub fn passed(&self) -> usize {
        self.replays
            .iter()
            .filter(|replay| replay.metrics.follows_walls())
            .count()
    }

    /// True when at least [`MIN_REPLAYS_PASSED`] replays follow walls: coherent wall following.
    pub fn coherent(&self) -> bool {
        self.passed() >= MIN_REPLAYS_PASSED
    }

    /// Mean tgh over the replays.
    pub fn mean_wall_time_fraction(&self) -> f64 {
        mean(self.replays.iter().map(|replay| replay.wall_time_fraction))
    }

    /// Mean fitness (eq. 2) over the replays.
    pub fn mean_fitness(&self) -> f64 {
        mean(self.replays.iter().map(|replay| replay.fitness))
    }
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, count) = values.fold((0.0, 0usize), |(sum, count), v| (sum + v, count + 1));
    if count == 0 { 0.0 } else { sum / count as f64 }
}

/// Replays `controller` in the corner-seek arena for `control_steps` on each of `seeds` and
/// measures each path. [`assess`] is this with the criterion's seeds and trial length.
pub fn assess_on(
    controller: &Mlp,
    seeds: impl IntoIterator<Item = u64>,
    control_steps: u32,
) -> Result<GenomeAssessment, TrialError> {
    let scenario = Scenario::corner_seek();
    let replays = traced_replays(
        TrialBehaviour::CornerSeek,
        controller,
        &scenario,
        seeds,
        control_steps,
    )?
    .into_iter()
    .map(|(seed, report)| Replay {
        seed,
        fitness: report.fitness,
        wall_time_fraction: report.wall_time_fraction,
        metrics: path_metrics(&scenario, &report.path()),
    })
    .collect();
    Ok(GenomeAssessment { replays })
}

/// Replays `controller` on the held-out seeds ([`HELD_OUT_SEEDS`]) for the fitness trial's
/// length (3000 control steps) in the corner-seek arena.
pub fn assess(controller: &Mlp) -> Result<GenomeAssessment, TrialError> {
    assess_on(controller, HELD_OUT_SEEDS, DEFAULT_CONTROL_STEPS)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(from: [f64; 2], to: [f64; 2], poses: usize) -> Vec<Pose> {
        (0..poses)
            .map(|k| {
                let t = k as f64 / (poses - 1) as f64;
                Pose::new(
                    from[0] + t * (to[0] - from[0]),
                    from[1] + t * (to[1] - from[1]),
                    0.0,
                )
            })
            .collect()
    }

    #[test]
    fn an_l_shaped_path_along_two_walls_follows_them() {
        let scenario = Scenario::corner_seek();
        let y = ROBOT_RADIUS + 0.02;
        let mut path = line([0.1, y], [1.0 - y, y], 1000);
        path.extend(line([1.0 - y, y], [1.0 - y, 0.9], 1000));
        let metrics = path_metrics(&scenario, &path);
        assert_eq!(metrics.near_wall_fraction, 1.0);
        assert_eq!(metrics.walls_followed, 2);
        let length = 0.9 - y + 0.9 - y;
        assert!(metrics.path_length <= length + 1e-9 && metrics.path_length > length - 0.05);
        assert_eq!(metrics.moving_fraction, 1.0);
        assert!(metrics.follows_walls(), "{:?}", metrics.failures());
    }

    #[test]
    fn a_parked_path_and_an_open_floor_path_fail_for_their_reasons() {
        let scenario = Scenario::corner_seek();
        let parked = vec![Pose::new(0.5, ROBOT_RADIUS + 0.001, 0.0); 3000];
        let metrics = path_metrics(&scenario, &parked);
        assert_eq!(metrics.near_wall_fraction, 1.0);
        assert_eq!(metrics.path_length, 0.0);
        assert_eq!(
            metrics.failures(),
            ["walls followed", "distance along walls", "moving"]
        );
        let open = line([0.3, 0.3], [0.7, 0.7], 3000);
        assert_eq!(
            path_metrics(&scenario, &open).failures(),
            [
                "unbroken time near walls",
                "walls followed",
                "distance along walls"
            ]
        );
    }

    #[test]
    fn the_gap_is_measured_from_the_body_not_the_centre() {
        let scenario = Scenario::corner_seek();
        let inside = [Pose::new(0.5, ROBOT_RADIUS + NEAR_WALL_GAP - 1e-6, 0.0)];
        let outside = [Pose::new(0.5, ROBOT_RADIUS + NEAR_WALL_GAP + 1e-6, 0.0)];
        assert_eq!(path_metrics(&scenario, &inside).near_wall_fraction, 1.0);
        assert_eq!(path_metrics(&scenario, &outside).near_wall_fraction, 0.0);
        assert_eq!(path_metrics(&scenario, &[]).near_wall_fraction, 0.0);
    }
}
