//! The forage crate's integration tests, one module per file, built as one test binary
//! (one link instead of one per file). `.ci/architecture` checks that every file here is listed.

mod cylinder_seek_centring;
mod fast_stepping;
mod foraging_behaviour;
mod trained_cylinder_seek;
