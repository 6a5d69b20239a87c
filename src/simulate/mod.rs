//! The simulated subject: the project's own test bench.
