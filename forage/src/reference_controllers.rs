//! Hand-designed 40-weight networks for wall-seek (obstacle avoidance), corner-seek (wall
//! following) and cylinder-seek: baselines and test fixtures, never part of the automatic
//! controller the pipeline grows.
//!
//! Not evolved and not trained: each network is built by hand from a few "detector" hidden
//! units. Index order (as `brain::mlp`): `w[h * 6 + i]` for input `i` → hidden `h`;
//! `w[30 + o * 5 + h]` for hidden `h` → output `o` (0 = left motor, 1 = right motor).
//!
//! Construction: the network has no biases, so hidden unit 0 has no input weights and sits at
//! 0.5 — a constant that plays the bias of the outputs. A detector unit `h` with input weights
//! +8 on some sensors is 0.5 when none of them fires and ≈ 1 when any does; writing it as
//! `0.5 + d` with `d ∈ {0, 0.5}`, an output's pre-activation is
//! `0.5 · (w_o0 + Σ_h w_oh) + Σ_h w_oh · d_h`, so `w_oh` sets what detector `h` adds and `w_o0`
//! sets the pre-activation when nothing is seen. A pre-activation of ±4 gives ≈ ±19.3 units.

use brain::Mlp;

const DETECTOR_GAIN: f64 = 8.0;

/// Builds a 40-weight vector from detectors (`sensors` of each hidden unit 1..) and, per output,
/// the pre-activation with nothing seen (`baseline`) and each detector's contribution (`gain`).
fn from_detectors(
    detectors: &[&[usize]],
    baseline: [f64; 2],
    gains: [&[f64]; 2],
) -> [f64; brain::mlp::WEIGHT_COUNT] {
    let mut w = [0.0; brain::mlp::WEIGHT_COUNT];
    for (d, sensors) in detectors.iter().enumerate() {
        let hidden = d + 1;
        for &sensor in sensors.iter() {
            w[hidden * 6 + sensor] = DETECTOR_GAIN;
        }
    }
    for output in 0..2 {
        let start = brain::mlp::OUTPUT_WEIGHTS_START + output * 5;
        let sum: f64 = gains[output].iter().sum();
        w[start] = 2.0 * baseline[output] - sum;
        for (d, &gain) in gains[output].iter().enumerate() {
            w[start + d + 1] = gain;
        }
    }
    w
}

/// Obstacle avoidance (a wall-seek stand-in): straight ahead at ≈ 19 units when nothing is
/// within the binary range; an obstacle on the left (sensors 0–2) spins it right, on the right
/// (3–5) spins it left, on both (a wall ahead) spins it right.
pub fn wall_avoider_weights() -> [f64; brain::mlp::WEIGHT_COUNT] {
    // Left motor: +20 for a left obstacle, −16 for a right one (both: +2 → still forward).
    // Right motor: −16 for a left obstacle (both: −4 → backward), 0 for a right one.
    from_detectors(
        &[&[0, 1, 2], &[3, 4, 5]],
        [4.0, 4.0],
        [&[20.0, -16.0], &[-16.0, 0.0]],
    )
}

/// Wall following with the wall on the right (a corner-seek stand-in): with nothing seen it
/// drives forward veering very slightly right (≈ 19.3 / 18.8 units, a 2 m radius: nearly
/// straight, so that it meets walls front-on rather than grazing them with its left side); a
/// wall on the right (sensors 4–5) veers it slightly leftwards (≈ 17 / 19.3), so along a wall it
/// zig-zags at the edge of the binary range; a wall ahead (2–3) spins it left, which leaves the
/// wall on its right; a wall on the left only (0–1) turns it sharply left (≈ −5 / 19.3) into
/// the wall-ahead case, so it ends up following that wall on its right too. At a corner the wall
/// ahead turns it left to follow the next wall.
pub fn wall_follower_weights() -> [f64; brain::mlp::WEIGHT_COUNT] {
    from_detectors(
        &[&[2, 3], &[4, 5], &[0, 1]],
        [4.0, 3.47],
        [&[-16.0, -2.98, -9.0], &[1.06, 1.06, 1.06]],
    )
}

/// A hand-built cylinder-seek stand-in that cannot deadlock at walls: forward curving gently
/// right (≈ 12 / 10 units, a 0.3 m radius, so its path crosses the middle of the arena rather
/// than orbiting along the walls) with nothing seen; one central sensor (2 or 3) turns it gently towards that side
/// (≈ 4.8 / 8.5 units); both central sensors alone (a centred cylinder) creep it forward at
/// ≈ 2.3 units, until cylinder-detect hands over to the pickup — or, at a wall met head-on (the
/// same binary pattern), until the ±45° sensors fire; anything on a side or diagonal sensor
/// (0, 1, 4, 5: walls, mostly) spins it to the right, always the same way, so in a corner it
/// turns until it faces open floor instead of dithering between the two walls.
///
/// `brain::cylinder_seek`'s 15 training patterns teach the same behaviour except that the
/// trained network turns left towards a cylinder seen front-left (sensor 1 alone, or 1 and 2)
/// where this one spins right; on the other inputs it turns the same way (a test checks it). The
/// trained network is the one the foraging runs use; this hand-built one stays as the reference
/// it is compared with.
pub fn cylinder_seeker_weights() -> [f64; brain::mlp::WEIGHT_COUNT] {
    from_detectors(
        &[&[0, 1], &[4, 5], &[2], &[3]],
        [1.386, 1.1],
        [&[4.0, 4.0, -1.8, -0.5], &[-8.8, -8.8, -0.4, -1.33]],
    )
}

/// [`cylinder_seeker_weights`] as a network.
pub fn hand_cylinder_seeker() -> Mlp {
    Mlp::from_weights(&cylinder_seeker_weights()).expect("40 finite weights")
}

/// [`wall_avoider_weights`] as a network.
pub fn wall_avoider() -> Mlp {
    Mlp::from_weights(&wall_avoider_weights()).expect("40 finite weights")
}

/// [`wall_follower_weights`] as a network.
pub fn wall_follower() -> Mlp {
    Mlp::from_weights(&wall_follower_weights()).expect("40 finite weights")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(on: &[usize]) -> [f64; 6] {
        let mut x = [0.0; 6];
        for &i in on {
            x[i] = 1.0;
        }
        x
    }

    #[test]
    fn avoider_drives_straight_when_clear_and_turns_away_from_obstacles() {
        let net = wall_avoider();
        let clear = net.motor_command(&inputs(&[]));
        assert!(clear.left > 18.0 && clear.right > 18.0);
        let left_obstacle = net.motor_command(&inputs(&[1]));
        assert!(left_obstacle.left > 15.0 && left_obstacle.right < -15.0);
        let right_obstacle = net.motor_command(&inputs(&[4]));
        assert!(right_obstacle.left < -15.0 && right_obstacle.right > 15.0);
        let ahead = net.motor_command(&inputs(&[2, 3]));
        assert!(ahead.left > ahead.right + 15.0);
    }

    #[test]
    fn seeker_creeps_onto_a_centred_cylinder_and_spins_right_at_walls() {
        let net = hand_cylinder_seeker();
        let clear = net.motor_command(&inputs(&[]));
        assert!(clear.left > clear.right && clear.right > 8.0);
        let centred = net.motor_command(&inputs(&[2, 3]));
        assert!(
            centred.left > 0.5 && centred.left < 5.0 && (centred.left - centred.right).abs() < 0.5
        );
        let left_of_centre = net.motor_command(&inputs(&[2]));
        assert!(left_of_centre.right > left_of_centre.left + 3.0);
        for wall in [&[0][..], &[5], &[1, 2, 3, 4], &[0, 1, 2], &[3, 4, 5]] {
            let command = net.motor_command(&inputs(wall));
            assert!(
                command.left > 10.0 && command.right < -10.0,
                "{wall:?}: {command:?}"
            );
        }
    }

    #[test]
    fn follower_drives_nearly_straight_and_keeps_walls_on_its_right() {
        let net = wall_follower();
        let clear = net.motor_command(&inputs(&[]));
        assert!(clear.left > clear.right && clear.right > 18.0);
        let right_wall = net.motor_command(&inputs(&[5]));
        assert!(right_wall.right > right_wall.left && right_wall.left > 15.0);
        let ahead = net.motor_command(&inputs(&[2, 3, 4]));
        assert!(ahead.left < -15.0 && ahead.right > 15.0);
        let left_wall = net.motor_command(&inputs(&[0]));
        assert!(left_wall.left < 0.0 && left_wall.right > 18.0);
    }
}
