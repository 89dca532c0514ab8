//! The foraging trial through the basal ganglia loop, its trace and its statistics.
//! Pure and synchronous: no I/O, no clock.
