//! Test harness for the integration tests: finds the built binaries, starts them on loopback
//! ports with temporary databases, and stops them.
