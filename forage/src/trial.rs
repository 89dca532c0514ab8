//! The foraging trial: the robot in the foraging arena, driven through the basal ganglia loop.
//!
//! This is the loop only; perception, motivation, the fixed action patterns, Table 1 and the
//! fitness are their own modules. Pure and seeded: the same configuration and seed give a
//! bit-identical report and trace.
//!
//! # One control step (dt = 1/150 s)
//! 1. read the IR sensors and the gripper; compute the four perceptual signals
//!    ([`crate::perception`]) and take the current fear and hunger ([`crate::motivation`]);
//! 2. build each channel's five inputs with `brain::salience::channel_inputs`: persistence from
//!    the previous step's GPi (gated, see below), busy from the fixed action patterns, the two
//!    perceptual signals and the motivation of SPEC §8's table;
//! 3. saliences = the weighted sums (`SalienceWeights::saliences`), mapped by the
//!    [`SalienceInput`] (brain's default, a scaling by 0.4) into the basal ganglia, one step;
//! 4. the selector (threshold and hysteresis, brain's `ActionSelector`) picks the winner or
//!    none. The winner alone drives: a network (wall-seek, corner-seek, cylinder-seek) maps the
//!    binarised sensors 0–5 to the wheels, a fixed action pattern plays its next step; with none
//!    selected the wheels stop. The gripper holds its last commanded position unless a pattern
//!    drives it. Patterns that lose the selection are abandoned;
//! 5. the world steps; a release inside a corner region is a deposit (hunger drops); the drives
//!    advance (every step counts as exploring for fear, see [`crate::motivation`]).
//!
//! # \[choice\] persistence released by the behaviour's own goal
//! With SPEC's persistence `p = clamp(1 − y_GPi(t−1)/y_rest, 0, 1)` a selected channel has
//! p ≈ 1, and with the hand-picked weights that alone outweighs every perceptual change: e.g.
//! cylinder-seek in front of a cylinder bids 1.0 + 0.9·hunger against cylinder-pickup's
//! 0.6 + 0.9·hunger, and corner-seek at a corner bids 1.9 + 0.6 + 0.8·fear against
//! cylinder-deposit's 1.5 + 0.5·hunger, so no foraging sequence could ever unfold. The loop
//! therefore releases (zeroes) a channel's persistence while the stimulus that completes its
//! behaviour is present: cylinder-detect for cylinder-seek, wall-detect for wall-seek,
//! corner-detect for corner-seek, and the end of the sequence for the two fixed action patterns.
//! Persistence still does what the paper uses it for — it keeps the active behaviour from
//! dithering against closely matched rivals *while* it works — and the behaviour's goal then
//! hands over to the next one through the unchanged weights. [`PersistenceRule::Spec`] turns
//! the gating off (the bare SPEC signal) for comparison.
//!
//! # \[choice\] a completed pattern still selected
//! A completed pickup that holds nothing (the grasp missed) starts again at once if it is still
//! selected and cylinder-detect still sees a cylinder (the stimulus is still there: try again);
//! any other completed pattern stands still with busy 0 until it loses the selection, which its
//! released persistence soon makes it do. (Retrying without the stimulus would keep a pickup
//! busy, and so selected, forever.)
//!
//! # \[choice\] the start and the corners
//! The robot starts near the middle of the arena, among the cylinders (the paper's set-up):
//! uniform in the 60 × 60 mm square around the centre, any heading (see [`foraging_scenario`]).
//! A corner region is the `corner_margin` × `corner_margin` square in each corner (default
//! 0.15 m, 15 % of the side: where a robot following a wall into the corner puts its cylinder).

use brain::basal_ganglia::resting_gpi;
use brain::body::binary_inputs;
use brain::salience::{SalienceSignals, channel_inputs, persistence};
use brain::{
    ActionSelector, ArmPosition, BasalGanglia, FingerPosition, GprParameters, GripperCommand, Mlp,
    MotorCommand, SalienceInput, SalienceWeights, SelectionThresholds,
};
use serde::{Deserialize, Serialize};
use sim::{CONTROL_STEP_SECONDS, Scenario, StartRegion, Stepping, World};

use crate::ethogram::{self, CHANNEL_COUNT, Table1};
use crate::fitness::{ForagingSummary, fitness_of_summary};
use crate::fixed_action::FixedActionPattern;
use crate::motivation::{Motivation, MotivationParameters};
use crate::perception::{Perception, PerceptionParameters};
use crate::trace::{ForagingEvent, ForagingTraceStep, PerceptRecord, TimedEvent};

/// Channel index of cylinder-seek (SPEC's order).
pub const CYLINDER_SEEK: usize = 0;
/// Channel index of cylinder-pickup.
pub const CYLINDER_PICKUP: usize = 1;
/// Channel index of wall-seek.
pub const WALL_SEEK: usize = 2;
/// Channel index of corner-seek.
pub const CORNER_SEEK: usize = 3;
/// Channel index of cylinder-deposit.
pub const CYLINDER_DEPOSIT: usize = 4;

/// The default seed of a foraging run (the run the documentation and tests show).
pub const DEFAULT_SEED: u64 = 3;
/// Default duration of a foraging run, simulated seconds.
pub const DEFAULT_DURATION_SECONDS: f64 = 180.0;
/// Default side of a corner region, metres.
pub const DEFAULT_CORNER_MARGIN: f64 = 0.15;
/// Default "well above" level of a loser's GPi for the clean-selection share: twice the
/// selection's `off` threshold (0.1), above the resting output (≈ 0.169). Over seeds 0..20 the
/// share hardly depends on it (it moves by about one point between 0.1 and 0.3, see
/// `cargo run -p forage --example variants`): losers sit far above.
pub const DEFAULT_CLEAN_LOSER_MIN: f64 = 0.2;

/// How the persistence input is formed (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PersistenceRule {
    /// SPEC's signal, released while the behaviour's completing stimulus is present.
    #[default]
    GoalReleased,
    /// SPEC's signal unchanged.
    Spec,
}

/// Everything a foraging run needs.
#[derive(Clone, Debug, PartialEq)]
pub struct ForagingConfig {
    /// The wall-seek network (evolved, or the hand-designed
    /// [`crate::reference_controllers::wall_avoider`]).
    pub wall_seek: Mlp,
    /// The corner-seek network (evolved, or the hand-designed
    /// [`crate::reference_controllers::wall_follower`]).
    pub corner_seek: Mlp,
    /// The cylinder-seek network.
    pub cylinder_seek: Mlp,
    /// The 5 × 5 salience weights (hand-picked by default, or tuned).
    pub salience: SalienceWeights,
    /// How raw saliences enter the basal ganglia (brain's default scaling).
    pub salience_input: SalienceInput,
    /// The basal ganglia model's parameters (dopamine, variant, …).
    pub gpr: GprParameters,
    /// The selection thresholds and hysteresis.
    pub selection: SelectionThresholds,
    /// How the persistence input is formed.
    pub persistence_rule: PersistenceRule,
    /// Thresholds of the perceptual sub-systems.
    pub perception: PerceptionParameters,
    /// Rates and initial levels of fear and hunger.
    pub motivation: MotivationParameters,
    /// The arena, cylinders and start region ([`foraging_scenario`] by default).
    pub scenario: Scenario,
    /// Side of the square corner regions where a release counts as a deposit, metres.
    pub corner_margin: f64,
    /// A loser's GPi must exceed this for a step to count as a clean selection.
    pub clean_loser_min: f64,
    /// The run's seed (start pose and sensor noise).
    pub seed: u64,
    /// Simulated seconds to run.
    pub duration_seconds: f64,
    /// Keep the per-step trace in the report.
    pub record_trace: bool,
    /// How the world advances the physics ([`Stepping::Full`] by default).
    pub stepping: Stepping,
}

impl ForagingConfig {
    /// A configuration with the given networks and every other setting at its default: the
    /// hand-picked salience weights, brain's salience mapping and selection thresholds, the GPR
    /// defaults, [`DEFAULT_DURATION_SECONDS`], [`DEFAULT_SEED`], no trace, full stepping.
    pub fn new(wall_seek: Mlp, corner_seek: Mlp, cylinder_seek: Mlp) -> ForagingConfig {
        ForagingConfig {
            wall_seek,
            corner_seek,
            cylinder_seek,
            salience: SalienceWeights::hand_picked(),
            salience_input: SalienceInput::DEFAULT,
            gpr: GprParameters::default(),
            selection: SelectionThresholds::default(),
            persistence_rule: PersistenceRule::default(),
            perception: PerceptionParameters::default(),
            motivation: MotivationParameters::default(),
            scenario: foraging_scenario(),
            corner_margin: DEFAULT_CORNER_MARGIN,
            clean_loser_min: DEFAULT_CLEAN_LOSER_MIN,
            seed: DEFAULT_SEED,
            duration_seconds: DEFAULT_DURATION_SECONDS,
            record_trace: false,
            stepping: Stepping::default(),
        }
    }
}

impl ForagingConfig {
    /// The configuration of one salience-stage foraging trial: the three networks, the salience
    /// weights, the trial's seed and duration, every other setting at its default. Workers run
    /// their foraging jobs with it and the in-process benchmarks and final runs use it, so a
    /// trial is the same bits wherever it runs.
    pub fn salience_trial(
        networks: [&Mlp; 3],
        salience: SalienceWeights,
        seed: u64,
        duration_seconds: f64,
    ) -> ForagingConfig {
        let [wall_seek, corner_seek, cylinder_seek] = networks;
        let mut config = ForagingConfig::new(
            wall_seek.clone(),
            corner_seek.clone(),
            cylinder_seek.clone(),
        );
        config.salience = salience;
        config.seed = seed;
        config.duration_seconds = duration_seconds;
        config
    }

    /// The reference configuration: the hand-designed networks of
    /// [`crate::reference_controllers`] for wall-seek (wall avoider) and corner-seek (wall
    /// follower), cylinder-seek trained by backpropagation
    /// ([`brain::cylinder_seek::train_default`]), and every default.
    pub fn reference() -> ForagingConfig {
        use crate::reference_controllers::{wall_avoider, wall_follower};
        ForagingConfig::new(
            wall_avoider(),
            wall_follower(),
            brain::cylinder_seek::train_default().mlp,
        )
    }
}

/// `sim::Scenario::foraging()` with the robot starting near the middle (see the module docs).
pub fn foraging_scenario() -> Scenario {
    let mut scenario = Scenario::foraging();
    let (cx, cy) = (scenario.width / 2.0, scenario.height / 2.0);
    scenario.start = StartRegion::Rect {
        x_min: cx - 0.03,
        x_max: cx + 0.03,
        y_min: cy - 0.03,
        y_max: cy + 0.03,
        heading_min: -std::f64::consts::PI,
        heading_max: std::f64::consts::PI,
    };
    scenario
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ForagingTermination {
    /// The whole duration was simulated.
    Completed,
    /// The physics diverged (non-finite state or the robot left the arena); the run stopped.
    Diverged,
}

/// The outcome of a foraging run.
#[derive(Clone, Debug, PartialEq)]
pub struct ForagingReport {
    /// The seed the run used.
    pub seed: u64,
    /// Control steps simulated.
    pub steps: usize,
    /// Simulated seconds (steps × dt).
    pub duration_seconds: f64,
    /// Why the run ended.
    pub termination: ForagingTermination,
    /// Cylinders lying in a corner at the end, put there by a deposit.
    pub cylinders_deposited: u32,
    /// Deposit events (a cylinder taken out of a corner and deposited again counts twice here).
    pub deposit_events: u32,
    /// Pickups.
    pub pickups: u32,
    /// Releases outside every corner region.
    pub releases_elsewhere: u32,
    /// Time of the last deposit, seconds (the duration when there was none).
    pub last_deposit_seconds: f64,
    /// Number of behaviour switches: bouts − 1, "None" counting as a behaviour.
    pub behaviour_switches: u32,
    /// Share of steps with no channel selected.
    pub none_fraction: f64,
    /// Share of steps with a winner whose GPi is below the selection's `off` threshold while
    /// every loser's GPi exceeds `clean_loser_min`.
    pub clean_selection_fraction: f64,
    /// The salience-tuning fitness ([`crate::fitness`]).
    pub fitness: f64,
    /// Every event with its time.
    pub events: Vec<TimedEvent>,
    /// The selection of every step (always kept: Table 1 is computed from it).
    pub selections: Vec<Option<usize>>,
    /// Table 1 of this run.
    pub table1: Table1,
    /// The per-step trace when `record_trace` was set.
    pub trace: Option<Vec<ForagingTraceStep>>,
}

impl ForagingReport {
    /// The numbers a worker reports back.
    pub fn summary(&self) -> ForagingSummary {
        ForagingSummary {
            cylinders_deposited: self.cylinders_deposited,
            last_deposit_seconds: self.last_deposit_seconds,
            behaviour_switches: self.behaviour_switches,
            none_fraction: self.none_fraction,
            duration_seconds: self.duration_seconds,
        }
    }
}

/// The salience-tuning fitness of a run (see [`crate::fitness`]).
pub fn foraging_fitness(report: &ForagingReport) -> f64 {
    fitness_of_summary(&report.summary())
}

/// The gripper position to hold when no pattern drives it.
fn resting_gripper(held: bool) -> GripperCommand {
    GripperCommand {
        arm: ArmPosition::Up,
        fingers: if held {
            FingerPosition::Closed
        } else {
            FingerPosition::Open
        },
    }
}

/// Why a foraging run could not start.
#[derive(Debug, thiserror::Error)]
pub enum ForagingError {
    /// The scenario is invalid or has no free start pose.
    #[error("cannot place the robot: {0}")]
    Scenario(#[from] sim::ScenarioError),
    /// The duration is negative or not finite.
    #[error("the duration must be finite and non-negative, got {0} s")]
    Duration(f64),
}

/// Runs one foraging trial.
///
/// # Panics
/// If the configured scenario is invalid or has no free start pose, or the duration is negative
/// or not finite; [`try_run_foraging`] reports those as errors. The default scenario never fails.
pub fn run_foraging(config: &ForagingConfig) -> ForagingReport {
    match try_run_foraging(config) {
        Ok(report) => report,
        Err(error) => panic!("foraging run not possible: {error}"),
    }
}

/// Runs one foraging trial, or says why it cannot start.
pub fn try_run_foraging(config: &ForagingConfig) -> Result<ForagingReport, ForagingError> {
    let dt = CONTROL_STEP_SECONDS;
    if !(config.duration_seconds.is_finite() && config.duration_seconds >= 0.0) {
        return Err(ForagingError::Duration(config.duration_seconds));
    }
    let total_steps = (config.duration_seconds / dt).round() as usize;
    let mut world = World::try_new(&config.scenario, config.seed)?;
    world.set_stepping(config.stepping);
    let perception = Perception::new(config.perception);
    let mut motivation = Motivation::new(config.motivation);
    let mut basal_ganglia = BasalGanglia::new(CHANNEL_COUNT, config.gpr);
    let y_rest = resting_gpi(CHANNEL_COUNT, &config.gpr, dt);
    let mut selector = ActionSelector::new(config.selection);
    let mut pickup = FixedActionPattern::pickup(dt);
    let mut deposit = FixedActionPattern::deposit(dt);
    let mut gripper_command = resting_gripper(false);
    let mut previous_gpi = [y_rest; CHANNEL_COUNT];

    let mut selections = Vec::with_capacity(total_steps);
    let mut trace = config.record_trace.then(|| Vec::with_capacity(total_steps));
    let mut events: Vec<TimedEvent> = Vec::new();
    let mut in_corner_by_deposit = vec![false; config.scenario.cylinders.len()];
    let (mut pickups, mut deposits, mut elsewhere) = (0u32, 0u32, 0u32);
    let mut last_deposit: Option<f64> = None;
    let mut clean_steps = 0usize;
    let mut termination = ForagingTermination::Completed;

    for step in 0..total_steps {
        if world.diverged() {
            termination = ForagingTermination::Diverged;
            break;
        }
        let time = step as f64 * dt;
        let readings = world.ir_readings();
        let held = world.gripper().held.is_some();
        let percepts = perception.perceive(&readings, held);
        let signals = SalienceSignals {
            wall_detect: percepts.wall,
            cylinder_detect: percepts.cylinder,
            corner_detect: percepts.corner,
            gripper_status: percepts.gripper,
            fear: motivation.fear(),
            hunger: motivation.hunger(),
        };

        let mut persistence_inputs = previous_gpi.map(|y| persistence(y, y_rest));
        if config.persistence_rule == PersistenceRule::GoalReleased {
            let released = [
                percepts.cylinder > 0.0,
                pickup.is_complete(),
                percepts.wall > 0.0,
                percepts.corner > 0.0,
                deposit.is_complete(),
            ];
            for (p, released) in persistence_inputs.iter_mut().zip(released) {
                if released {
                    *p = 0.0;
                }
            }
        }
        let mut busy = [0.0; CHANNEL_COUNT];
        busy[CYLINDER_PICKUP] = pickup.busy();
        busy[CYLINDER_DEPOSIT] = deposit.busy();
        let inputs = channel_inputs(&signals, &persistence_inputs, &busy);
        let saliences = config.salience.saliences(&inputs);
        basal_ganglia.step(&config.salience_input.apply_all(&saliences), dt);
        let mut gpi = [0.0; CHANNEL_COUNT];
        gpi.copy_from_slice(basal_ganglia.gpi());
        let selected = selector.select(&gpi);

        if let Some(winner) = selected {
            let clean = gpi[winner] < config.selection.off
                && gpi
                    .iter()
                    .enumerate()
                    .all(|(k, &y)| k == winner || y > config.clean_loser_min);
            if clean {
                clean_steps += 1;
            }
        }

        // Patterns that lost the selection are abandoned; the gripper returns to rest.
        for (channel, pattern) in [
            (CYLINDER_PICKUP, &mut pickup),
            (CYLINDER_DEPOSIT, &mut deposit),
        ] {
            if selected != Some(channel)
                && pattern.state() != crate::fixed_action::PatternState::Idle
            {
                if !pattern.is_complete() {
                    gripper_command = resting_gripper(held);
                }
                pattern.reset();
            }
        }
        let network_command = |mlp: &Mlp| mlp.motor_command(&binary_inputs(&readings));
        let motors = match selected {
            None => MotorCommand::STOP,
            Some(CYLINDER_SEEK) => network_command(&config.cylinder_seek),
            Some(WALL_SEEK) => network_command(&config.wall_seek),
            Some(CORNER_SEEK) => network_command(&config.corner_seek),
            Some(CYLINDER_PICKUP) => {
                if pickup.is_complete() && !held && percepts.cylinder > 0.0 {
                    pickup.reset();
                }
                let (motors, gripper) = pickup.step();
                gripper_command = gripper;
                motors
            }
            Some(_) => {
                let (motors, gripper) = deposit.step();
                gripper_command = gripper;
                motors
            }
        };

        let pose = world.pose();
        let step_events = world.step(motors, gripper_command);
        let mut step_records = Vec::new();
        if let Some(cylinder) = step_events.picked_up {
            pickups += 1;
            in_corner_by_deposit[cylinder] = false;
            step_records.push(ForagingEvent::Pickup { cylinder });
        }
        if let Some((cylinder, position)) = step_events.released {
            match config.scenario.corner_of(position, config.corner_margin) {
                Some(corner) => {
                    deposits += 1;
                    in_corner_by_deposit[cylinder] = true;
                    last_deposit = Some(time);
                    motivation.deposit();
                    step_records.push(ForagingEvent::Deposit {
                        cylinder,
                        corner,
                        position,
                    });
                }
                None => {
                    elsewhere += 1;
                    step_records.push(ForagingEvent::ReleaseElsewhere { cylinder, position });
                }
            }
        }
        events.extend(
            step_records
                .iter()
                .map(|&event| TimedEvent { step, time, event }),
        );
        if let Some(trace) = trace.as_mut() {
            trace.push(ForagingTraceStep {
                step,
                time,
                selected,
                saliences,
                gpi,
                fear: motivation.fear(),
                hunger: motivation.hunger(),
                percepts: PerceptRecord {
                    wall: percepts.wall,
                    cylinder: percepts.cylinder,
                    corner: percepts.corner,
                    gripper: percepts.gripper,
                },
                x: pose.x,
                y: pose.y,
                heading: pose.heading,
                left: motors.left,
                right: motors.right,
                events: step_records,
            });
        }
        motivation.step(dt, true);
        previous_gpi = gpi;
        selections.push(selected);
    }

    let steps = selections.len();
    let duration_seconds = steps as f64 * dt;
    let none_steps = selections.iter().filter(|s| s.is_none()).count();
    let fraction = |count: usize| {
        if steps == 0 {
            0.0
        } else {
            count as f64 / steps as f64
        }
    };
    // A cylinder still counts as deposited if it lies where it was deposited (not re-taken).
    let cylinders_deposited = in_corner_by_deposit.iter().filter(|&&d| d).count() as u32;
    let mut report = ForagingReport {
        seed: config.seed,
        steps,
        duration_seconds,
        termination,
        cylinders_deposited,
        deposit_events: deposits,
        pickups,
        releases_elsewhere: elsewhere,
        last_deposit_seconds: last_deposit.unwrap_or(duration_seconds),
        behaviour_switches: ethogram::switch_count(&selections) as u32,
        none_fraction: fraction(none_steps),
        clean_selection_fraction: fraction(clean_steps),
        fitness: 0.0,
        events,
        table1: ethogram::table1(&selections, dt),
        selections,
        trace,
    };
    report.fitness = foraging_fitness(&report);
    Ok(report)
}
