//! The coherent wall-following criterion (`sim::wall_following`) on hand-built networks: the
//! right-hand wall follower passes it on the held-out seeds; a parked robot, a robot that pushes
//! against the first wall it meets, circling robots and an obstacle avoider fail it.

use crate::common;

use brain::mlp::{Mlp, WEIGHT_COUNT};
use common::{avoider, wall_follower};
use sim::wall_following::{self, GenomeAssessment, MIN_REPLAYS_PASSED};

/// A network whose wheels ignore the sensors: logits `left` and `right` from the three
/// constant hidden units (0.5 each, no input weights).
fn constant(left: f64, right: f64) -> Mlp {
    let mut w = [0.0; WEIGHT_COUNT];
    for h in 2..5 {
        w[30 + h] = left / 1.5;
        w[35 + h] = right / 1.5;
    }
    Mlp::from_weights(&w).unwrap()
}

/// Straight ahead at ≈ 19.3 units until a front sensor (2 or 3) fires, then stop: hidden 0 is
/// the front detector (0.5 when nothing is seen, ≈ 1 when a front sensor fires), the constant
/// units give each wheel a logit of +8 and the detector takes 8 off per 0.5 it rises, so the
/// logit is +4 with nothing seen and ≈ 0 (standstill) at a wall.
fn stop_at_wall() -> Mlp {
    let mut w = [0.0; WEIGHT_COUNT];
    w[2..4].fill(10.0);
    for out in 0..2 {
        w[30 + out * 5] = -8.0;
        for h in 2..5 {
            w[30 + out * 5 + h] = 16.0 / 1.5;
        }
    }
    Mlp::from_weights(&w).unwrap()
}

fn assess(name: &str, controller: &Mlp) -> GenomeAssessment {
    let assessment = wall_following::assess(controller).unwrap();
    for replay in &assessment.replays {
        let m = &replay.metrics;
        println!(
            "{name} seed {}: tgh {:.2} near {:.2} walls {} {:.2?} along {:.2} m following {:.2} bout {:.2} moving {:.2} \
             path {:.2} m {:?}",
            replay.seed,
            replay.wall_time_fraction,
            m.near_wall_fraction,
            m.walls_followed,
            m.wall_stretches,
            m.wall_path_length,
            m.following_fraction,
            m.longest_bout_fraction,
            m.moving_fraction,
            m.path_length,
            m.failures()
        );
    }
    assessment
}

#[test]
fn the_hand_written_wall_follower_follows_walls_on_every_held_out_seed() {
    let assessment = assess("follower", &wall_follower());
    assert_eq!(assessment.replays.len(), 10);
    assert!(assessment.coherent());
    // Seed 7000003 starts it on a circle of 0.33 m radius (its veer to the right with nothing
    // seen) that fits in the open floor: it never meets a wall, and that replay fails.
    assert!(
        assessment.passed() >= 9,
        "{} replays, not just {MIN_REPLAYS_PASSED}",
        assessment.passed()
    );
}

#[test]
fn parked_and_pushing_robots_fail_because_they_do_not_move_along_walls() {
    for (name, controller) in [
        ("standstill", constant(0.0, 0.0)),
        ("stop at the wall", stop_at_wall()),
        ("push ahead", constant(5.0, 5.0)),
    ] {
        let assessment = assess(name, &controller);
        assert!(!assessment.coherent(), "{name}");
        assert!(assessment.passed() <= 2, "{name}: {}", assessment.passed());
        for replay in &assessment.replays {
            assert!(
                replay.metrics.walls_followed < 2 || replay.metrics.moving_fraction < 0.8,
                "{name} seed {}",
                replay.seed
            );
        }
    }
}

#[test]
fn circling_robots_and_an_avoider_fail() {
    for (name, controller) in [
        ("spin on the spot", constant(-5.0, 5.0)),
        ("tight circle", constant(5.0, 1.0)),
        ("wide circle", constant(5.0, 2.0)),
        ("avoider", avoider()),
    ] {
        let assessment = assess(name, &controller);
        assert!(!assessment.coherent(), "{name}");
        assert!(assessment.passed() <= 2, "{name}: {}", assessment.passed());
    }
}

#[test]
fn the_criterion_is_replayed_on_held_out_seeds_and_is_deterministic() {
    let first = wall_following::assess(&wall_follower()).unwrap();
    let seeds: Vec<u64> = first.replays.iter().map(|replay| replay.seed).collect();
    assert_eq!(seeds, wall_following::HELD_OUT_SEEDS.collect::<Vec<_>>());
    assert_eq!(first, wall_following::assess(&wall_follower()).unwrap());
}
