//! Tables and plots from run and sweep results.
//!
//! - [`trajectory_plot`]: top view and altitude of trajectories, as SVG.

pub mod trajectory_plot;
