//! A measurable criterion of **wall seeking with obstacle avoidance** for wall-seek networks,
//! from replays on held-out seeds in the wall-seek arena (walls in its centre). Pure functions
//! of a controller and its seeds; the fitness plays no part, so a genome cannot meet it by a
//! lucky trial score. Not a fitness function and not used by the GA: it judges the GA's output.
//!
//! What the foraging robot needs from wall-seek: carrying a cylinder from the middle of the
//! arena, it must reach a wall (where wall-detect hands over to corner-seek) without getting
//! stuck on one. A replay **seeks walls** ([`WallSeekReplay::seeks_walls`]) when all hold:
//!
//! | measure | threshold | what fails it |
//! |---|---|---|
//! | first time the body comes within [`NEAR_WALL_GAP`] (50 mm, the IR range) of any wall | ≤ [`MAX_SECONDS_TO_WALL`] (5 s) | circling in the open floor, standing still |
//! | longest unbroken contact with a wall | ≤ [`MAX_CONTACT_SECONDS`] (1 s) | pushing against a wall, getting stuck on one |
//! | share of one-second segments moving at least [`MIN_SECOND_DISPLACEMENT`] (20 mm) | ≥ [`MIN_MOVING_FRACTION`] (0.8) | spinning on the spot, parking |
//!
//! A genome seeks walls when at least [`MIN_REPLAYS_PASSED`] of its [`HELD_OUT_REPLAYS`]
//! replays do ([`WallSeekAssessment::robust`]); the seeds start at [`FIRST_HELD_OUT_SEED`]
//! (job seeds are 64-bit hashes, so they are not among them).

use brain::mlp::Mlp;

use crate::robot::{Pose, ROBOT_RADIUS};
use crate::scenario::Scenario;
use crate::trial::{DEFAULT_CONTROL_STEPS, TrialBehaviour, TrialError, traced_replays};
use crate::wall_following::{MIN_MOVING_FRACTION, MIN_SECOND_DISPLACEMENT, SAMPLE_STEPS};

/// The body's gap to a wall that counts as having reached it (metres): the IR range.
pub const NEAR_WALL_GAP: f64 = 0.05;
/// The latest a replay may first reach a wall, seconds.
pub const MAX_SECONDS_TO_WALL: f64 = 5.0;
/// The longest a replay may touch a wall without a break, seconds: a robot that meets a wall
/// and turns away touches it for a fraction of a second (binary sensors see about 13 mm).
pub const MAX_CONTACT_SECONDS: f64 = 1.0;
/// The first held-out replay seed.
pub const FIRST_HELD_OUT_SEED: u64 = 8_000_000;
/// Replays per genome.
pub const HELD_OUT_REPLAYS: u64 = 10;
/// Replays that must seek walls for the genome to do so.
pub const MIN_REPLAYS_PASSED: usize = 8;

/// One held-out replay's measures.
#[derive(Clone, Debug, PartialEq)]
pub struct WallSeekReplay {
    /// The replay's seed.
    pub seed: u64,
    /// Eq. 1 of the replay, for reference only.
    pub fitness: f64,
    /// Seconds until the body first came within [`NEAR_WALL_GAP`] of a wall (None: never).
    pub seconds_to_wall: Option<f64>,
    /// Share of steps touching a wall or cylinder.
    pub collision_fraction: f64,
    /// The longest unbroken contact, seconds.
    pub longest_contact_seconds: f64,
    /// Share of one-second segments with a displacement of at least [`MIN_SECOND_DISPLACEMENT`].
    pub moving_fraction: f64,
}

impl WallSeekReplay {
    /// True when the replay meets every threshold.
    pub fn seeks_walls(&self) -> bool {
        self.seconds_to_wall
            .is_some_and(|seconds| seconds <= MAX_SECONDS_TO_WALL)
            && self.longest_contact_seconds <= MAX_CONTACT_SECONDS
            && self.moving_fraction >= MIN_MOVING_FRACTION
    }
}

/// A genome's replays on the held-out seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct WallSeekAssessment {
    /// The replays, in seed order.
    pub replays: Vec<WallSeekReplay>,
}

impl WallSeekAssessment {
    /// Replays that seek walls.
    pub fn passed(&self) -> usize {
        self.replays.iter().filter(|r| r.seeks_walls()).count()
    }

    /// True when at least [`MIN_REPLAYS_PASSED`] replays seek walls.
    pub fn robust(&self) -> bool {
        self.passed() >= MIN_REPLAYS_PASSED
    }
}

fn replay_measures(
    scenario: &Scenario,
    seed: u64,
    fitness: f64,
    path: &[Pose],
    contacts: &[bool],
) -> WallSeekReplay {
    let dt = crate::world::CONTROL_STEP_SECONDS;
    let (mut longest, mut current) = (0usize, 0usize);
    for &contact in contacts {
        current = if contact { current + 1 } else { 0 };
        longest = longest.max(current);
    }
    let seconds_to_wall = path
        .iter()
        .position(|pose| scenario.wall_distance([pose.x, pose.y]) - ROBOT_RADIUS <= NEAR_WALL_GAP)
        .map(|step| step as f64 * dt);
    let samples: Vec<&Pose> = path.iter().step_by(SAMPLE_STEPS).collect();
    let segments = samples.len().saturating_sub(1);
    let moving = samples
        .windows(2)
        .filter(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y) >= MIN_SECOND_DISPLACEMENT)
        .count();
    WallSeekReplay {
        seed,
        fitness,
        seconds_to_wall,
        collision_fraction: contacts.iter().filter(|&&c| c).count() as f64
            / contacts.len().max(1) as f64,
        longest_contact_seconds: longest as f64 * dt,
        moving_fraction: if segments == 0 {
            0.0
        } else {
            moving as f64 / segments as f64
        },
    }
}

/// Replays `controller` in the wall-seek arena on each seed for `control_steps`.
pub fn assess_on(
    controller: &Mlp,
    seeds: impl IntoIterator<Item = u64>,
    control_steps: u32,
) -> Result<WallSeekAssessment, TrialError> {
    let scenario = Scenario::wall_seek();
    let replays = traced_replays(
        TrialBehaviour::WallSeek,
        controller,
        &scenario,
        seeds,
        control_steps,
    )?
    .into_iter()
    .map(|(seed, report)| {
        let contacts: Vec<bool> = report
            .trace
            .as_deref()
            .unwrap_or_default()
            .iter()
            .map(|step| step.in_collision)
            .collect();
        replay_measures(&scenario, seed, report.fitness, &report.path(), &contacts)
    })
    .collect();
    Ok(WallSeekAssessment { replays })
}

/// Replays `controller` on the held-out seeds for the fitness trial's 3000 control steps.
pub fn assess(controller: &Mlp) -> Result<WallSeekAssessment, TrialError> {
    assess_on(
        controller,
        FIRST_HELD_OUT_SEED..FIRST_HELD_OUT_SEED + HELD_OUT_REPLAYS,
        DEFAULT_CONTROL_STEPS,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn weights_driving(left: f64, right: f64) -> Mlp {
        // No input weights: every hidden unit sits at 0.5, so the outputs are constant.
        let mut w = [0.0; brain::mlp::WEIGHT_COUNT];
        for h in 0..5 {
            w[brain::mlp::OUTPUT_WEIGHTS_START + h] = left / 2.5;
            w[brain::mlp::OUTPUT_WEIGHTS_START + 5 + h] = right / 2.5;
        }
        Mlp::from_weights(&w).unwrap()
    }

    #[test]
    fn standing_still_spinning_and_pushing_fail_and_the_thresholds_are_checked() {
        // Pre-activation 0: the wheels stop.
        let parked = assess_on(&weights_driving(0.0, 0.0), 1..3, 1500).unwrap();
        assert_eq!(parked.passed(), 0);
        // Spinning on the spot never moves.
        let spinning = assess_on(&weights_driving(4.0, -4.0), 1..3, 1500).unwrap();
        assert_eq!(spinning.passed(), 0);
        assert!(spinning.replays.iter().all(|r| r.moving_fraction < 0.2));
        // Straight ahead reaches a wall fast, then pushes against it.
        let pushing = assess_on(&weights_driving(4.0, 4.0), 1..3, 3000).unwrap();
        assert!(pushing.replays.iter().all(|r| r.seconds_to_wall.is_some()));
        assert!(
            pushing
                .replays
                .iter()
                .all(|r| r.longest_contact_seconds > MAX_CONTACT_SECONDS)
        );
        assert!(pushing.replays.iter().all(|r| !r.seeks_walls()));
    }

    #[test]
    fn a_replay_that_reaches_a_wall_moving_and_without_contact_passes() {
        let replay = WallSeekReplay {
            seed: 0,
            fitness: 0.0,
            seconds_to_wall: Some(2.0),
            collision_fraction: 0.05,
            longest_contact_seconds: 0.2,
            moving_fraction: 1.0,
        };
        assert!(replay.seeks_walls());
        let stuck = WallSeekReplay {
            longest_contact_seconds: MAX_CONTACT_SECONDS + 0.1,
            ..replay.clone()
        };
        assert!(!stuck.seeks_walls());
        let late = WallSeekReplay {
            seconds_to_wall: Some(MAX_SECONDS_TO_WALL + 0.1),
            ..replay.clone()
        };
        assert!(!late.seeks_walls());
        let never = WallSeekReplay {
            seconds_to_wall: None,
            ..replay.clone()
        };
        assert!(!never.seeks_walls());
    }
}
