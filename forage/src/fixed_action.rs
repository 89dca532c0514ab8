//! The fixed action patterns cylinder-pickup and cylinder-deposit (SPEC §7): timed sequences
//! of wheel and gripper commands, with the busy signal they raise while they run.
//!
//! Not a controller of its own choosing: a pattern advances one step each control step in which
//! the basal ganglia select its channel, and does nothing otherwise.
//!
//! \[choice\] timings (seconds; converted to whole control steps, at least one each):
//!
//! | pattern | phase | duration | wheels | arm | fingers |
//! |---|---|---|---|---|---|
//! | pickup | open | 0.20 | stop | up | open |
//! | pickup | reverse | 0.15 | −2 / −2 units (−16 mm/s, ≈ 2.4 mm back) | up | open |
//! | pickup | lower | 1.00 | stop | down | open |
//! | pickup | close | 0.50 | stop | down | closed |
//! | pickup | raise | 1.00 | stop | up | closed |
//! | deposit | lower | 1.00 | stop | down | closed |
//! | deposit | release | 0.50 | stop | down | open |
//! | deposit | raise | 1.00 | stop | up | open |
//! | deposit | back off | 0.50 | −8 / −8 units (≈ 32 mm back) | up | open |
//! | deposit | turn away | 1.05 | −10 / +10 units (≈ 180° to the left) | up | open |
//!
//! Each gripper phase lasts as long as the gripper's own motion in the physics (`sim`: a full arm
//! stroke takes 1 s, a full finger stroke 0.5 s), so a pattern never commands the next movement
//! before the previous one has finished. The pickup's reverse is short because the gripper
//! takes a cylinder whose centre lies within 12 mm of the point 42 mm ahead of the robot's
//! centre, and cylinder-detect fires from about 52 mm: a longer reverse would back out of reach
//! (probed: 14 mm back missed every grasp; 3.5 mm back missed from 52 mm). It still makes a little room for the lowering arm.
//! The deposit's back-off leaves the released cylinder in the corner, clear of the front
//! sensors, and its turn points the robot back into the arena: cylinder-seek, which turns
//! towards whatever its side sensors see, otherwise dithers in the corner it was left in
//! (observed). Pickup takes 2.85 s and deposit 4.05 s in all.
//!
//! \[choice\] when the winner changes mid-pattern: the pattern is **abandoned** ([`reset`]); it
//! starts again from its first phase the next time it is selected, since a half-done grasp can
//! not be resumed after the robot has moved. The gripper is then left to the loop, which holds the
//! last commanded gripper position (the networks never command the gripper).
//! A pattern that has run to completion while its channel is still selected keeps the wheels
//! stopped and the gripper at its final position, with busy 0, until the channel loses.
//!
//! [`reset`]: FixedActionPattern::reset

use brain::{ArmPosition, FingerPosition, GripperCommand, MotorCommand};
use serde::{Deserialize, Serialize};

/// Which fixed action pattern.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum PatternKind {
    /// Open gripper, reverse, lower arm, close fingers, raise arm.
    Pickup,
    /// Lower arm, open fingers, raise arm, back off.
    Deposit,
}

/// One timed phase of a pattern.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Phase {
    /// Name for traces and docs.
    pub name: &'static str,
    /// Duration in seconds.
    pub seconds: f64,
    /// Wheel command during the phase.
    pub motor: MotorCommand,
    /// Gripper command during the phase.
    pub gripper: GripperCommand,
}

const fn gripper(arm: ArmPosition, fingers: FingerPosition) -> GripperCommand {
    GripperCommand { arm, fingers }
}

const fn wheels(speed: f64) -> MotorCommand {
    MotorCommand {
        left: speed,
        right: speed,
    }
}

/// The default pickup sequence (see the module table).
pub const PICKUP_PHASES: [Phase; 5] = [
    Phase {
        name: "open",
        seconds: 0.2,
        motor: MotorCommand::STOP,
        gripper: gripper(ArmPosition::Up, FingerPosition::Open),
    },
    Phase {
        name: "reverse",
        seconds: 0.15,
        motor: wheels(-2.0),
        gripper: gripper(ArmPosition::Up, FingerPosition::Open),
    },
    Phase {
        name: "lower",
        seconds: 1.0,
        motor: MotorCommand::STOP,
        gripper: gripper(ArmPosition::Down, FingerPosition::Open),
    },
    Phase {
        name: "close",
        seconds: 0.5,
        motor: MotorCommand::STOP,
        gripper: gripper(ArmPosition::Down, FingerPosition::Closed),
    },
    Phase {
        name: "raise",
        seconds: 1.0,
        motor: MotorCommand::STOP,
        gripper: gripper(ArmPosition::Up, FingerPosition::Closed),
    },
];

/// The default deposit sequence (see the module table).
pub const DEPOSIT_PHASES: [Phase; 5] = [
    Phase {
        name: "lower",
        seconds: 1.0,
        motor: MotorCommand::STOP,
        gripper: gripper(ArmPosition::Down, FingerPosition::Closed),
    },
    Phase {
        name: "release",
        seconds: 0.5,
        motor: MotorCommand::STOP,
        gripper: gripper(ArmPosition::Down, FingerPosition::Open),
    },
    Phase {
        name: "raise",
        seconds: 1.0,
        motor: MotorCommand::STOP,
        gripper: gripper(ArmPosition::Up, FingerPosition::Open),
    },
    Phase {
        name: "back off",
        seconds: 0.5,
        motor: wheels(-8.0),
        gripper: gripper(ArmPosition::Up, FingerPosition::Open),
    },
    Phase {
        name: "turn away",
        seconds: 1.05,
        motor: MotorCommand {
            left: -10.0,
            right: 10.0,
        },
        gripper: gripper(ArmPosition::Up, FingerPosition::Open),
    },
];

/// Where a pattern is in its sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PatternState {
    /// Not started (or abandoned).
    Idle,
    /// `step` steps of the sequence have been executed (0 < step < total).
    Running { step: usize },
    /// The whole sequence has been executed and the channel is still selected.
    Complete,
}

/// A fixed action pattern: a timed sequence of phases run one control step at a time.
#[derive(Clone, Debug, PartialEq)]
pub struct FixedActionPattern {
    kind: PatternKind,
    phases: Vec<Phase>,
    /// Steps per phase, each ≥ 1.
    phase_steps: Vec<usize>,
    state: PatternState,
}

impl FixedActionPattern {
    /// A pattern of the given phases at control step `dt` seconds.
    pub fn new(kind: PatternKind, phases: &[Phase], dt: f64) -> FixedActionPattern {
        let phase_steps = phases
            .iter()
            .map(|p| ((p.seconds / dt).round() as usize).max(1))
            .collect();
        FixedActionPattern {
            kind,
            phases: phases.to_vec(),
            phase_steps,
            state: PatternState::Idle,
        }
    }

    /// The default pickup pattern.
    pub fn pickup(dt: f64) -> FixedActionPattern {
        FixedActionPattern::new(PatternKind::Pickup, &PICKUP_PHASES, dt)
    }

    /// The default deposit pattern.
    pub fn deposit(dt: f64) -> FixedActionPattern {
        FixedActionPattern::new(PatternKind::Deposit, &DEPOSIT_PHASES, dt)
    }

    /// Which pattern this is.
    pub fn kind(&self) -> PatternKind {
        self.kind
    }

    /// The current state.
    pub fn state(&self) -> PatternState {
        self.state
    }

    /// Total length of the sequence in control steps.
    pub fn total_steps(&self) -> usize {
        self.phase_steps.iter().sum()
    }

    /// The busy signal: +1 while the sequence is under way (started, not finished), else 0.
    pub fn busy(&self) -> f64 {
        match self.state {
            PatternState::Running { .. } => 1.0,
            PatternState::Idle | PatternState::Complete => 0.0,
        }
    }

    /// True once the sequence has run to its end (until [`FixedActionPattern::reset`]).
    pub fn is_complete(&self) -> bool {
        self.state == PatternState::Complete
    }

    /// The phase a given step index falls in.
    fn phase_at(&self, step: usize) -> &Phase {
        let mut remaining = step;
        for (phase, &steps) in self.phases.iter().zip(&self.phase_steps) {
            if remaining < steps {
                return phase;
            }
            remaining -= steps;
        }
        // Past the end: the last phase's gripper (callers stop the wheels).
        self.phases
            .last()
            .expect("a pattern has at least one phase")
    }

    /// Name of the phase the next step will execute (`None` when complete).
    pub fn current_phase_name(&self) -> Option<&'static str> {
        match self.state {
            PatternState::Idle => self.phases.first().map(|p| p.name),
            PatternState::Running { step } => Some(self.phase_at(step).name),
            PatternState::Complete => None,
        }
    }

    /// Executes one step (the channel is selected): the wheel and gripper commands for it.
    pub fn step(&mut self) -> (MotorCommand, GripperCommand) {
        let step = match self.state {
            PatternState::Idle => 0,
            PatternState::Running { step } => step,
            PatternState::Complete => {
                let last = self.phase_at(usize::MAX);
                return (MotorCommand::STOP, last.gripper);
            }
        };
        let phase = *self.phase_at(step);
        let next = step + 1;
        self.state = if next >= self.total_steps() {
            PatternState::Complete
        } else {
            PatternState::Running { step: next }
        };
        (phase.motor, phase.gripper)
    }

    /// Abandons the sequence (the channel lost the selection): back to idle.
    pub fn reset(&mut self) {
        self.state = PatternState::Idle;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1.0 / 150.0;

    /// Runs a pattern to completion and splits its commands into runs of equal commands.
    fn phase_runs(mut pattern: FixedActionPattern) -> Vec<(usize, MotorCommand, GripperCommand)> {
        let mut runs: Vec<(usize, MotorCommand, GripperCommand)> = Vec::new();
        for _ in 0..pattern.total_steps() {
            assert!(!pattern.is_complete());
            let (motor, gripper) = pattern.step();
            match runs.last_mut() {
                Some(run) if run.1 == motor && run.2 == gripper => run.0 += 1,
                _ => runs.push((1, motor, gripper)),
            }
        }
        assert!(pattern.is_complete());
        runs
    }

    #[test]
    fn pickup_runs_its_phases_in_order_and_is_busy_meanwhile() {
        let mut pickup = FixedActionPattern::pickup(DT);
        assert_eq!(pickup.busy(), 0.0);
        pickup.step();
        assert_eq!(pickup.busy(), 1.0);
        let runs = phase_runs(FixedActionPattern::pickup(DT));
        let open = gripper(ArmPosition::Up, FingerPosition::Open);
        let held = gripper(ArmPosition::Up, FingerPosition::Closed);
        assert_eq!(
            runs,
            vec![
                (30, MotorCommand::STOP, open),
                (22, wheels(-2.0), open),
                (
                    150,
                    MotorCommand::STOP,
                    gripper(ArmPosition::Down, FingerPosition::Open)
                ),
                (
                    75,
                    MotorCommand::STOP,
                    gripper(ArmPosition::Down, FingerPosition::Closed)
                ),
                (150, MotorCommand::STOP, held),
            ]
        );
        let mut pickup = FixedActionPattern::pickup(DT);
        for _ in 0..pickup.total_steps() {
            pickup.step();
        }
        assert_eq!(pickup.busy(), 0.0);
        // Still selected after completion: stand still, keep holding.
        assert_eq!(pickup.step(), (MotorCommand::STOP, held));
        assert!(pickup.is_complete());
    }

    #[test]
    fn deposit_lowers_releases_raises_then_backs_off_and_turns_away() {
        let runs = phase_runs(FixedActionPattern::deposit(DT));
        let lifted = gripper(ArmPosition::Up, FingerPosition::Open);
        assert_eq!(
            runs,
            vec![
                (
                    150,
                    MotorCommand::STOP,
                    gripper(ArmPosition::Down, FingerPosition::Closed)
                ),
                (
                    75,
                    MotorCommand::STOP,
                    gripper(ArmPosition::Down, FingerPosition::Open)
                ),
                (150, MotorCommand::STOP, lifted),
                (75, wheels(-8.0), lifted),
                (
                    158,
                    MotorCommand {
                        left: -10.0,
                        right: 10.0
                    },
                    lifted
                ),
            ]
        );
    }

    #[test]
    fn an_abandoned_pattern_restarts_from_its_first_phase() {
        let mut pickup = FixedActionPattern::pickup(DT);
        for _ in 0..100 {
            pickup.step();
        }
        // Step 100 is in the lowering phase (steps 52..202).
        assert_eq!(pickup.current_phase_name(), Some("lower"));
        pickup.reset();
        assert_eq!(pickup.busy(), 0.0);
        assert_eq!(pickup.state(), PatternState::Idle);
        assert_eq!(pickup.current_phase_name(), Some("open"));
        assert_eq!(pickup.step().0, MotorCommand::STOP);
        assert_eq!(pickup.state(), PatternState::Running { step: 1 });
    }

    #[test]
    fn every_phase_lasts_at_least_one_step() {
        let phases = [Phase {
            name: "blink",
            seconds: 0.0,
            motor: MotorCommand::STOP,
            gripper: GripperCommand::default(),
        }];
        let mut pattern = FixedActionPattern::new(PatternKind::Deposit, &phases, DT);
        assert_eq!(pattern.total_steps(), 1);
        pattern.step();
        assert!(pattern.is_complete());
    }
}
