//! `evolve-cli`: the command line of evolve.
fn main() {}
