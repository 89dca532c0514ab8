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
use crate::world::{CONTROL_STEP_SECONDS, Stepping, World, WorldBatch};

/// The default trial length: 3000 control steps, 20 simulated seconds.
pub const DEFAULT_CONTROL_STEPS: u32 = 3000;
/// A side sensor above this reading means "close to a wall" (about 25 mm away).
pub const CLOSE_TO_WALL_THRESHOLD: u16 = 500;
/// The sensors that count for "close to a wall": the 90° side ones.
pub const CLOSE_TO_WALL_SENSORS: [usize; 2] = [0, 5];
/// The sensors that must not see a wall for "close to a wall": the central front ones.
pub const CLEAR_AHEAD_SENSORS: [usize; 2] = [2, 3];
/// How many trials evolve's runners step side by side in one [`WorldBatch`] by default
/// [choice]: eight 20-s trials together cost about 0.4 of eight alone (`evolve-cli bench`);
/// sixteen or more save only a little more per trial.
pub const TRIALS_PER_BATCH: usize = 8;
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
    #[error("a batch of trials steps rapier's pipeline every step; stepping {0:?} was asked for")]
    /// [`run_trials_batched`] was asked for a stepping other than [`Stepping::Full`].
    BatchStepping(Stepping),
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
    let scenario = trial_scenario(behaviour, options)?;
    let world = World::try_new(&scenario, seed)?;
    Ok(run_trial_in(behaviour, controller, world, options))
}

/// The arena of a trial: the options' own or the behaviour's, once the options are checked.
fn trial_scenario(
    behaviour: TrialBehaviour,
    options: &TrialOptions,
) -> Result<std::borrow::Cow<'_, Scenario>, TrialError> {
    if options.control_steps > MAX_CONTROL_STEPS {
        return Err(TrialError::TooManySteps(options.control_steps));
    }
    Ok(match &options.scenario {
        Some(scenario) => std::borrow::Cow::Borrowed(scenario),
        None => std::borrow::Cow::Owned(scenario_for(behaviour)),
    })
}

/// Runs several fitness trials side by side, [`WorldBatch::MAX_ROBOTS`] at most to a
/// [`WorldBatch`], sharing rapier's fixed work per step: trial `k` is `trials[k].0` from the
/// start pose `trials[k].1` gives. The reports are [`run_trial`]'s with [`Stepping::Full`], bit
/// for bit (`tests/batch.rs`), in the same order; `options.stepping` must be [`Stepping::Full`]
/// (a batch always steps the pipeline).
pub fn run_trials_batched(
    behaviour: TrialBehaviour,
    trials: &[(&Mlp, u64)],
    options: &TrialOptions,
) -> Result<Vec<TrialReport>, TrialError> {
    if options.stepping != Stepping::Full {
        return Err(TrialError::BatchStepping(options.stepping));
    }
    let scenario = trial_scenario(behaviour, options)?;
    let mut reports = Vec::with_capacity(trials.len());
    for trials in trials.chunks(WorldBatch::MAX_ROBOTS) {
        reports.extend(run_batch(behaviour, trials, &scenario, options)?);
    }
    Ok(reports)
}

fn run_batch(
    behaviour: TrialBehaviour,
    trials: &[(&Mlp, u64)],
    scenario: &Scenario,
    options: &TrialOptions,
) -> Result<Vec<TrialReport>, TrialError> {
    let seeds: Vec<u64> = trials.iter().map(|&(_, seed)| seed).collect();
    let mut batch = WorldBatch::try_new(scenario, &seeds)?;
    let mut scores: Vec<TrialScore> = (0..batch.len())
        .map(|k| TrialScore::new(batch.pose(k), batch.in_collision(k), options))
        .collect();
    let mut commands: Vec<Option<MotorCommand>> = vec![None; batch.len()];
    for step in 0..options.control_steps {
        for (k, (score, command)) in scores.iter_mut().zip(&mut commands).enumerate() {
            *command = score.running().then(|| {
                score.command(
                    step,
                    trials[k].0,
                    batch.ir_readings(k),
                    batch.in_collision(k),
                    || batch.pose(k),
                )
            });
        }
        if commands.iter().all(Option::is_none) {
            break;
        }
        batch.step(&commands);
        for (k, (score, command)) in scores.iter_mut().zip(&commands).enumerate() {
            if command.is_some() {
                score.stepped(step, batch.diverged(k), batch.in_collision(k));
            }
        }
    }
    Ok(scores
        .into_iter()
        .enumerate()
        .map(|(k, score)| {
            let steps = score.steps;
            score.report(behaviour, batch.pose(k), steps)
        })
        .collect())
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
    let engine_steps_before = world.engine_steps();
    let mut score = TrialScore::new(world.pose(), world.in_collision(), options);
    for step in 0..options.control_steps {
        let motors = score.command(
            step,
            controller,
            world.ir_readings(),
            world.in_collision(),
            || world.pose(),
        );
        world.step(motors, GripperCommand::default());
        score.stepped(step, world.diverged(), world.in_collision());
        if !score.running() {
            break;
        }
    }
    let engine_steps =
        u32::try_from(world.engine_steps() - engine_steps_before).unwrap_or(u32::MAX);
    score.report(behaviour, world.pose(), engine_steps)
}

/// A trial's running score: the fitness terms, wall time and collisions summed step by step,
/// the same for a trial alone ([`run_trial_in`]) and in a batch ([`run_trials_batched`]).
struct TrialScore {
    start_pose: Pose,
    control_steps: u32,
    trace: Option<Vec<TraceStep>>,
    wall_seek_fitness: f64,
    close_steps: u32,
    collisions: u32,
    collision_steps: u32,
    was_colliding: bool,
    termination: Termination,
    steps: u32,
}

impl TrialScore {
    fn new(start_pose: Pose, in_collision: bool, options: &TrialOptions) -> TrialScore {
        TrialScore {
            start_pose,
            control_steps: options.control_steps,
            trace: options
                .record_trace
                .then(|| Vec::with_capacity(options.control_steps as usize)),
            wall_seek_fitness: 0.0,
            close_steps: 0,
            collisions: 0,
            collision_steps: 0,
            was_colliding: in_collision,
            termination: Termination::Completed,
            steps: 0,
        }
    }

    /// True until the trial has run its steps or diverged.
    fn running(&self) -> bool {
        self.termination == Termination::Completed && self.steps < self.control_steps
    }

    /// Control step `step` begins: the controller's command for what the robot senses, with
    /// the step's fitness term and wall time counted (and traced, with the `pose`).
    fn command(
        &mut self,
        step: u32,
        controller: &Mlp,
        readings: IrReadings,
        colliding: bool,
        pose: impl FnOnce() -> Pose,
    ) -> MotorCommand {
        let motors = controller.motor_command(&binary_inputs(&readings));
        self.wall_seek_fitness += step_fitness(motors, &readings);
        if close_to_wall(&readings, colliding) {
            self.close_steps += 1;
        }
        if let Some(trace) = self.trace.as_mut() {
            trace.push(TraceStep {
                time: f64::from(step) * CONTROL_STEP_SECONDS,
                pose: pose(),
                ir: readings,
                motors,
                in_collision: colliding,
            });
        }
        motors
    }

    /// Control step `step` has been stepped: counts it and its collision, or ends the trial if
    /// the world diverged.
    fn stepped(&mut self, step: u32, diverged: bool, now_colliding: bool) {
        self.steps = step + 1;
        if diverged {
            self.termination = Termination::Diverged { step };
            return;
        }
        if now_colliding {
            self.collision_steps += 1;
            if !self.was_colliding {
                self.collisions += 1;
            }
        }
        self.was_colliding = now_colliding;
    }

    fn report(self, behaviour: TrialBehaviour, final_pose: Pose, engine_steps: u32) -> TrialReport {
        let wall_time_fraction = if self.steps == 0 {
            0.0
        } else {
            f64::from(self.close_steps) / f64::from(self.steps)
        };
        let fitness = match behaviour {
            TrialBehaviour::WallSeek => self.wall_seek_fitness,
            TrialBehaviour::CornerSeek => {
                corner_seek_fitness(self.wall_seek_fitness, wall_time_fraction)
            }
        };
        TrialReport {
            behaviour,
            fitness,
            steps: self.steps,
            collisions: self.collisions,
            collision_steps: self.collision_steps,
            termination: self.termination,
            wall_time_fraction,
            wall_seek_fitness: self.wall_seek_fitness,
            start_pose: self.start_pose,
            final_pose,
            trace: self.trace,
            engine_steps,
        }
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
