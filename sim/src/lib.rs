//! The simulated Khepera robot in a rapier2d arena: robot, sensors, arenas and fitness trials.
//! Pure, synchronous and seeded: no I/O, no clock.
//!
//! # Map
//! - [`robot`]: the body, wheels, IR sensor layout and response curve, gripper rates, [`Pose`] and
//!   [`GripperState`]. Pure numbers.
//! - [`scenario`]: arenas as data ([`Scenario`], [`Wall`], [`Cylinder`], [`StartRegion`]) with
//!   the wall-seek, corner-seek and foraging arenas; corners; seeded start poses.
//! - [`world`]: the only module that names rapier types. [`World`] steps the physics one control
//!   step (1/150 s) at a time:
//!   ```text
//!   World::new(&scenario, seed) / World::with_start_pose(&scenario, pose, seed)
//!   world.step(MotorCommand, GripperCommand) -> StepEvents { picked_up, released, collided }
//!   world.ir_readings() -> [u16; 8]        world.pose() -> Pose { x, y, heading }
//!   world.gripper() -> GripperState        world.cylinders() -> Vec<CylinderState>
//!   world.in_collision()  world.time()  world.steps()  world.scenario()  world.diverged()
//!   world.set_stepping(Stepping::Fast | Stepping::Full)  world.engine_steps()
//!   ```
//!   Fast stepping (opt-in) skips rapier's pipeline in steps where nothing can touch the
//!   robot; full stepping (the default) runs it every step. [`WorldBatch`] holds several robots
//!   on their own trials in one arena without cylinders, stepped in full together: each moves
//!   bit for bit as alone, and rapier's fixed work per step is shared.
//! - [`trial`]: [`run_trial`] for wall-seek and corner-seek with the paper's fitness (eq. 1, 2)
//!   as pure functions, [`run_trials_batched`] for several at once (the same reports), and
//!   [`scenario_for`].
//! - [`wall_following`] and [`wall_seeking`]: criteria, from held-out replays, of what
//!   corner-seek and wall-seek networks must do (follow walls; reach walls and avoid them).
//! - [`bench`](mod@bench): a bare rapier2d loop with the same bodies and rays, to compare the cost of
//!   [`World`] against (timing is done by the caller; this crate has no clock).
//!
//! # Determinism
//! rapier2d is built with `enhanced-determinism`; every random draw (start pose, sensor noise)
//! comes from one `ChaCha8Rng` seeded with the trial's seed; nothing iterates a hash map. The same
//! genome, seed and build therefore give a bit-identical fitness; `tests/determinism.rs` pins it.

#![warn(missing_docs)]

pub mod bench;
pub mod robot;
pub mod scenario;
pub mod trial;
pub mod wall_following;
pub mod wall_seeking;
pub mod world;

pub use robot::{GripperState, Pose};
pub use scenario::{Cylinder, Scenario, ScenarioError, StartRegion, Wall};
pub use trial::{
    Termination, TraceStep, TrialBehaviour, TrialError, TrialOptions, TrialReport, run_trial,
    run_trials_batched, scenario_for,
};
pub use world::{CONTROL_STEP_SECONDS, CylinderState, StepEvents, Stepping, World, WorldBatch};
