//! Plots of runs and of their evaluation, as SVG.
//!
//! - [`trajectory_plot`]: top view and altitude of trajectories, as SVG.
//! - [`calibration_plot`]: reliability diagrams of predicted uncertainty,
//!   as SVG.

pub mod calibration_plot;
pub mod trajectory_plot;

use plotters::style::RGBColor;

/// Errors while drawing.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Nothing to draw (no poses, no bins with positive values).
    #[error("nothing to plot")]
    Empty,
    /// The drawing backend failed (e.g. the file could not be written).
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The SVG file being drawn, as given by the caller.
        path: String,
        /// The backend's own description of the failure.
        message: String,
    },
}

/// The series colours, in order (matplotlib's first four).
const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];
