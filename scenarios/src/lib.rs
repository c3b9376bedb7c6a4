//! Scenarios: the TOML files that describe flights, and the runners that
//! fly them into datasets or straight into the VIO.
//!
//! - [`scenario`]: the scenario schema, loading, built-in scenarios.
//! - [`generate`]: fly a scenario into an EuRoC ASL dataset.
//! - [`render`]: one stereo frame of a scenario, for viewing.
//! - [`runner`]: fly a scenario straight into the VIO, in memory.
//! - [`suite`]: suite files, the runs of a dataset resolved into scenarios.

pub mod generate;
pub mod render;
pub mod runner;
pub mod scenario;
pub mod suite;
