//! The simulated Khepera robot in a rapier2d arena: robot, sensors, arenas and fitness trials.
//! Pure, synchronous and seeded: no I/O, no clock.
