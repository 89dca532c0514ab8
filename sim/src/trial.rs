//! Fitness trials: a wall-seek or corner-seek network drives the robot for a fixed number of
//! control steps, and the paper's fitness (eq. 1 and 2) is summed over them.
//!
//! The fitness functions are pure ([`step_fitness`], [`corner_seek_fitness`], [`close_to_wall`]);
//! [`run_trial`] wires them to a [`World`]. Each control step: read the current IR readings,
//! binarise sensors 0–5 at 750, run the network, add the step's fitness term for that command
//! and those readings, then step the world. A trial sums i = 0..control_steps.
//!
//! Choices (SPEC §5 \[choice\]):
//! - **"Close to a wall"** for tgh (eq. 2): the wall is *beside* the robot. A 90° side sensor
//!   (0 or 5) reads above [`CLOSE_TO_WALL_THRESHOLD`] (500, i.e. within about 25 mm of the
//!   sensor), neither central front sensor (2, 3) does, and the robot touches nothing. Sensors
//!   rather than geometry, so the measure is what the robot perceives; the side sensors and a
//!   clear front, so that facing a wall (head-on or obliquely, as a robot that parks or dithers
//!   at a wall does) does not count as following it; no collision, so scraping along a wall
//!   does not pay.
//! - **Divergence** ends the trial early with [`Termination::Diverged`]; the fitness summed up to
//!   that step is kept (never NaN) and the report says why it stopped.

use brain::body::{
    GripperCommand, IR_MAX, IrReadings, MAX_SPEED_UNITS, MotorCommand, binary_inputs,
};
use brain::mlp::Mlp;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::robot::Pose;
use crate::scenario::{Scenario, ScenarioError};
use crate::world::{CONTROL_STEP_SECONDS, Stepping, World};

/// The default trial length: 3000 control steps, 20 simulated seconds.
pub const DEFAULT_CONTROL_STEPS: u32 = 3000;
/// A side sensor above this reading means "close to a wall" (about 25 mm away).
pub const CLOSE_TO_WALL_THRESHOLD: u16 = 500;
/// The sensors that count for "close to a wall": the 90° side ones.
pub const CLOSE_TO_WALL_SENSORS: [usize; 2] = [0, 5];
/// The sensors that must not see a wall for "close to a wall": the central front ones.
pub const CLEAR_AHEAD_SENSORS: [usize; 2] = [2, 3];
/// The longest trial accepted: 10 simulated hours.
pub const MAX_CONTROL_STEPS: u32 = 5_400_000;

/// The behaviour a trial evaluates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrialBehaviour {
    /// Paper eq. 1, in the wall-seek arena.
    WallSeek,
    /// Paper eq. 2, in the corner-seek arena.
    CornerSeek,
}

/// The arena a behaviour is evolved in.
pub fn scenario_for(behaviour: TrialBehaviour) -> Scenario {
    match behaviour {
        TrialBehaviour::WallSeek => Scenario::wall_seek(),
        TrialBehaviour::CornerSeek => Scenario::corner_seek_from_walls(),
    }
}

/// How to run a trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialOptions {
    /// Control steps to run (default 3000).
    pub control_steps: u32,
    /// Keep a per-step trace in the report.
    pub record_trace: bool,
    /// Another arena instead of the behaviour's own ([`scenario_for`]).
    pub scenario: Option<Scenario>,
    /// How the world advances the physics ([`Stepping::Full`] by default).
    #[serde(default)]
    pub stepping: Stepping,
}

impl Default for TrialOptions {
    fn default() -> Self {
        TrialOptions {
            control_steps: DEFAULT_CONTROL_STEPS,
            record_trace: false,
            scenario: None,
            stepping: Stepping::default(),
        }
    }
}

/// Why a trial stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// Every control step ran.
    Completed,
    /// The physics diverged during this control step (0-based); the trial stopped there.
    Diverged {
        /// The control step, 0-based.
        step: u32,
    },
}

/// One control step of a trace: what the controller saw and did at `time`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceStep {
    /// Simulated time at the start of the step, seconds.
    pub time: f64,
    /// The robot's pose at the start of the step.
    pub pose: Pose,
    /// The readings the controller saw.
    pub ir: IrReadings,
    /// The command it gave.
    pub motors: MotorCommand,
    /// The robot touched a wall or cylinder at the start of the step.
    pub in_collision: bool,
}

/// The outcome of a trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialReport {
    /// The behaviour whose fitness this is.
    pub behaviour: TrialBehaviour,
    /// f1 (wall-seek) or f2 = f1 · tgh² (corner-seek).
    pub fitness: f64,
    /// Control steps run.
    pub steps: u32,
    /// Number of collisions begun (steps where the robot starts touching something).
    pub collisions: u32,
    /// Steps spent touching a wall or cylinder.
    pub collision_steps: u32,
    /// Why the trial stopped.
    pub termination: Termination,
    /// tgh: the fraction of steps spent close to a wall (computed for both behaviours).
    pub wall_time_fraction: f64,
    /// f1 (computed for both behaviours).
    pub wall_seek_fitness: f64,
    /// The robot's pose before the first step.
    pub start_pose: Pose,
    /// The robot's pose after the last step.
    pub final_pose: Pose,
    /// Every step, when `record_trace` was set.
    pub trace: Option<Vec<TraceStep>>,
    /// Control steps for which rapier's pipeline stepped (all of them with [`Stepping::Full`];
    /// with [`Stepping::Fast`], those in which something could touch the robot).
    #[serde(default)]
    pub engine_steps: u32,
}

impl TrialReport {
    /// The robot's path: the pose at the start of every traced step, then the final pose (just
    /// the start and final poses without a trace).
    pub fn path(&self) -> Vec<Pose> {
        let mut path = match &self.trace {
            Some(trace) => trace.iter().map(|step| step.pose).collect(),
            None => vec![self.start_pose],
        };
        path.push(self.final_pose);
        path
    }
}

/// Bad trial input.
#[derive(Debug, Error, PartialEq)]
pub enum TrialError {
    #[error(transparent)]
    /// The scenario is invalid or has no free start pose.
    Scenario(#[from] ScenarioError),
    #[error("a trial runs at most {MAX_CONTROL_STEPS} control steps, {0} were asked for")]
    /// More than [`MAX_CONTROL_STEPS`] control steps were asked for.
    TooManySteps(u32),
}

/// The wall-seek fitness term of one step (paper eq. 1): ls · (1 − √ds) · (1 − maxIR), with the
/// wheel speeds normalised by 20 and maxIR the highest of the 8 readings over 1023.
pub fn step_fitness(motors: MotorCommand, readings: &IrReadings) -> f64 {
    let motors = MotorCommand::clamped(motors.left, motors.right);
    let left = motors.left / MAX_SPEED_UNITS;
    let right = motors.right / MAX_SPEED_UNITS;
    let linear = (left + right).abs() / 2.0;
    let differential = (left - right).abs() / 2.0;
    let max_ir = f64::from(readings.iter().copied().max().unwrap_or(0)) / f64::from(IR_MAX);
    linear * (1.0 - differential.sqrt()) * (1.0 - max_ir)
}

/// Paper eq. 2: f2 = f1 · tgh².
pub fn corner_seek_fitness(wall_seek_fitness: f64, wall_time_fraction: f64) -> f64 {
    wall_seek_fitness * wall_time_fraction * wall_time_fraction
}

/// True when a step counts as "close to a wall" for tgh: a 90° side sensor
/// ([`CLOSE_TO_WALL_SENSORS`]) above [`CLOSE_TO_WALL_THRESHOLD`], no central front sensor
/// ([`CLEAR_AHEAD_SENSORS`]) above it, and no collision.
pub fn close_to_wall(readings: &IrReadings, in_collision: bool) -> bool {
    let above = |sensor: &usize| readings[*sensor] > CLOSE_TO_WALL_THRESHOLD;
    !in_collision
        && CLOSE_TO_WALL_SENSORS.iter().any(above)
        && !CLEAR_AHEAD_SENSORS.iter().any(above)
}

/// Runs one fitness trial of `controller` from the start pose the seed gives.
pub fn run_trial(
    behaviour: TrialBehaviour,
    controller: &Mlp,
    seed: u64,
    options: &TrialOptions,
) -> Result<TrialReport, TrialError> {
    if options.control_steps > MAX_CONTROL_STEPS {
        return Err(TrialError::TooManySteps(options.control_steps));
    }
    let default_scenario;
    let scenario = match &options.scenario {
        Some(scenario) => scenario,
        None => {
            default_scenario = scenario_for(behaviour);
            &default_scenario
        }
    };
    let world = World::try_new(scenario, seed)?;
    Ok(run_trial_in(behaviour, controller, world, options))
}

/// Replays `controller` in `scenario` on each seed for `control_steps`, with the trace recorded:
/// the held-out replays the criteria of `wall_following` and `wall_seeking` measure.
pub fn traced_replays(
    behaviour: TrialBehaviour,
    controller: &Mlp,
    scenario: &Scenario,
    seeds: impl IntoIterator<Item = u64>,
    control_steps: u32,
) -> Result<Vec<(u64, TrialReport)>, TrialError> {
    let options = TrialOptions {
        control_steps,
        record_trace: true,
        scenario: None,
        stepping: Stepping::default(),
    };
    seeds
        .into_iter()
        .map(|seed| {
            let world = World::try_new(scenario, seed)?;
            Ok((seed, run_trial_in(behaviour, controller, world, &options)))
        })
        .collect()
}

/// Runs a trial in a prepared world (e.g. one from [`World::with_start_pose`]).
pub fn run_trial_in(
    behaviour: TrialBehaviour,
    controller: &Mlp,
    mut world: World,
    options: &TrialOptions,
) -> TrialReport {
    world.set_stepping(options.stepping);
    let start_pose = world.pose();
    let engine_steps_before = world.engine_steps();
    let mut trace = options
        .record_trace
        .then(|| Vec::with_capacity(options.control_steps as usize));
    let mut wall_seek_fitness = 0.0;
    let mut close_steps = 0u32;
    let mut collisions = 0u32;
    let mut collision_steps = 0u32;
    let mut was_colliding = world.in_collision();
    let mut termination = Termination::Completed;
    let mut steps = 0u32;
    for step in 0..options.control_steps {
        let readings = world.ir_readings();
        let colliding = world.in_collision();
        let motors = controller.motor_command(&binary_inputs(&readings));
        wall_seek_fitness += step_fitness(motors, &readings);
        if close_to_wall(&readings, colliding) {
            close_steps += 1;
        }
        if let Some(trace) = trace.as_mut() {
            trace.push(TraceStep {
                time: f64::from(step) * CONTROL_STEP_SECONDS,
                pose: world.pose(),
                ir: readings,
                motors,
                in_collision: colliding,
            });
        }
        world.step(motors, GripperCommand::default());
        steps = step + 1;
        if world.diverged() {
            termination = Termination::Diverged { step };
            break;
        }
        let now_colliding = world.in_collision();
        if now_colliding {
            collision_steps += 1;
            if !was_colliding {
                collisions += 1;
            }
        }
        was_colliding = now_colliding;
    }
    let wall_time_fraction = if steps == 0 {
        0.0
    } else {
        f64::from(close_steps) / f64::from(steps)
    };
    let fitness = match behaviour {
        TrialBehaviour::WallSeek => wall_seek_fitness,
        TrialBehaviour::CornerSeek => corner_seek_fitness(wall_seek_fitness, wall_time_fraction),
    };
    TrialReport {
        behaviour,
        fitness,
        steps,
        collisions,
        collision_steps,
        termination,
        wall_time_fraction,
        wall_seek_fitness,
        start_pose,
        final_pose: world.pose(),
        trace,
        engine_steps: u32::try_from(world.engine_steps() - engine_steps_before).unwrap_or(u32::MAX),
    }
}

#[cfg(test)]
mod tests {
    use brain::body::IR_SENSOR_COUNT;

    use super::*;

    const QUIET: IrReadings = [0; IR_SENSOR_COUNT];

    #[test]
    fn straight_full_speed_in_the_open_scores_one_per_step() {
        assert_eq!(
            step_fitness(
                MotorCommand {
                    left: 20.0,
                    right: 20.0
                },
                &QUIET
            ),
            1.0
        );
        assert_eq!(
            step_fitness(
                MotorCommand {
                    left: -20.0,
                    right: -20.0
                },
                &QUIET
            ),
            1.0
        );
    }

    #[test]
    fn turning_stopping_and_nearby_obstacles_cost_fitness() {
        // Spinning on the spot: ls = 0.
        assert_eq!(
            step_fitness(
                MotorCommand {
                    left: -20.0,
                    right: 20.0
                },
                &QUIET
            ),
            0.0
        );
        assert_eq!(step_fitness(MotorCommand::STOP, &QUIET), 0.0);
        // l = 1, r = 0.5: ls = 0.75, ds = 0.25, √ds = 0.5.
        let arc = step_fitness(
            MotorCommand {
                left: 20.0,
                right: 10.0,
            },
            &QUIET,
        );
        assert!((arc - 0.375).abs() < 1e-12);
        // maxIR over all 8 sensors, including the back ones.
        let mut readings = QUIET;
        readings[7] = 1023;
        assert_eq!(
            step_fitness(
                MotorCommand {
                    left: 20.0,
                    right: 20.0
                },
                &readings
            ),
            0.0
        );
        readings[7] = 0;
        readings[2] = 341;
        let near = step_fitness(
            MotorCommand {
                left: 20.0,
                right: 20.0,
            },
            &readings,
        );
        assert!((near - (1.0 - 341.0 / 1023.0)).abs() < 1e-12);
    }

    #[test]
    fn corner_seek_fitness_is_f1_times_tgh_squared() {
        assert_eq!(corner_seek_fitness(1000.0, 0.5), 250.0);
        assert_eq!(corner_seek_fitness(1000.0, 0.0), 0.0);
        assert_eq!(corner_seek_fitness(800.0, 1.0), 800.0);
    }

    #[test]
    fn close_to_wall_needs_a_side_sensor_above_threshold_a_clear_front_and_no_collision() {
        let mut readings = QUIET;
        assert!(!close_to_wall(&readings, false));
        readings[0] = CLOSE_TO_WALL_THRESHOLD;
        assert!(!close_to_wall(&readings, false), "the threshold is strict");
        readings[0] = CLOSE_TO_WALL_THRESHOLD + 1;
        assert!(close_to_wall(&readings, false));
        assert!(!close_to_wall(&readings, true), "touching does not count");
        let mut readings = QUIET;
        readings[5] = 900;
        assert!(close_to_wall(&readings, false));
        // A wall ahead as well: the robot faces a wall (parked, dithering, or at a corner).
        for ahead in [2, 3] {
            let mut facing = readings;
            facing[ahead] = CLOSE_TO_WALL_THRESHOLD + 1;
            assert!(!close_to_wall(&facing, false));
        }
        // The diagonal sensors alone (a wall met at 45°), head-on, and behind do not count.
        for sensor in [1, 4, 2, 3, 6, 7] {
            let mut readings = QUIET;
            readings[sensor] = 1000;
            assert!(!close_to_wall(&readings, false), "sensor {sensor} alone");
        }
    }
}
