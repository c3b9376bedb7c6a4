//! Reliability diagrams of predicted uncertainty: each method's ENCE bins
//! (root mean squared error against root mean predicted variance, Levi et
//! al. 2022) on log-log axes, with the diagonal a calibrated method lies
//! on, as SVG. Above the diagonal a method is over-confident, below it
//! under-confident.

use std::path::Path;

use plotters::prelude::*;

use muse_core::metrics::uncertainty::CalibrationBin;

use crate::{COLORS, PlotError};

/// One method's bins.
pub struct CalibrationSeries<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Its ENCE bins, in increasing predicted uncertainty.
    pub bins: &'a [CalibrationBin],
}

/// Draws the reliability diagram of `series` into an SVG file at `path`.
/// Both axes are m plus rad (as `tr Sigma` adds them), log-scaled over the
/// range of every bin's RMV and RMSE.
pub fn write_calibration_svg(
    path: &Path,
    title: &str,
    series: &[CalibrationSeries<'_>],
) -> Result<(), PlotError> {
    let values = series
        .iter()
        .flat_map(|s| s.bins.iter())
        .flat_map(|bin| [bin.rmv, bin.rmse])
        .filter(|v| *v > 0.0 && v.is_finite());
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if lo > hi {
        return Err(PlotError::Empty);
    }
    let (lo, hi) = (lo / 1.5, hi * 1.5);
    let draw_error = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let root = SVGBackend::new(path, (760, 680)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_error(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d((lo..hi).log_scale(), (lo..hi).log_scale())
        .map_err(|e| draw_error(&e))?;
    chart
        .configure_mesh()
        .x_desc("RMV, root mean predicted variance [m + rad]")
        .y_desc("RMSE, root mean squared error [m + rad]")
        .axis_desc_style(("sans-serif", 16))
        .label_style(("sans-serif", 14))
        .x_labels(12)
        .y_labels(12)
        .x_label_formatter(&|v| format!("{v:.0e}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(|e| draw_error(&e))?;
    chart
        .draw_series(DashedLineSeries::new(
            [(lo, lo), (hi, hi)],
            6,
            4,
            BLACK.stroke_width(1),
        ))
        .map_err(|e| draw_error(&e))?
        .label("calibrated (RMSE = RMV)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(1)));
    for (i, s) in series.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let points: Vec<(f64, f64)> = s
            .bins
            .iter()
            .map(|bin| (bin.rmv, bin.rmse))
            .filter(|(x, y)| *x > 0.0 && *y > 0.0)
            .collect();
        chart
            .draw_series(LineSeries::new(points.clone(), color.stroke_width(2)))
            .map_err(|e| draw_error(&e))?
            .label(s.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        chart
            .draw_series(
                points
                    .into_iter()
                    .map(|p| Circle::new(p, 4, color.filled())),
            )
            .map_err(|e| draw_error(&e))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| draw_error(&e))?;
    root.present().map_err(|e| draw_error(&e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bin(rmv: f64, rmse: f64) -> CalibrationBin {
        CalibrationBin {
            rmv,
            rmse,
            samples: 10,
        }
    }

    #[test]
    fn the_diagram_names_every_method_and_draws_each_bin() {
        let dir = tempfile::tempdir().expect("temporary folder");
        let path = dir.path().join("calibration.svg");
        let calibrated = [bin(0.01, 0.01), bin(0.02, 0.021), bin(0.05, 0.048)];
        let confident = [bin(0.001, 0.01), bin(0.002, 0.03)];
        write_calibration_svg(
            &path,
            "held-out chunks",
            &[
                CalibrationSeries {
                    label: "MUSE (ENCE 0.03)",
                    bins: &calibrated,
                },
                CalibrationSeries {
                    label: "filter (ENCE 9.5)",
                    bins: &confident,
                },
            ],
        )
        .expect("drawn");
        let svg = std::fs::read_to_string(&path).expect("written");
        for text in [
            "held-out chunks",
            "MUSE (ENCE 0.03)",
            "filter (ENCE 9.5)",
            "RMV",
        ] {
            assert!(svg.contains(text), "{text} missing");
        }
        assert_eq!(svg.matches("<circle").count(), 5, "one marker per bin");
    }

    #[test]
    fn nothing_to_draw_is_an_error_and_writes_nothing() {
        let dir = tempfile::tempdir().expect("temporary folder");
        let path = dir.path().join("calibration.svg");
        let empty = write_calibration_svg(&path, "none", &[]);
        assert!(matches!(empty, Err(PlotError::Empty)), "{empty:?}");
        let zeros = [bin(0.0, 0.0)];
        let degenerate = write_calibration_svg(
            &path,
            "zeros",
            &[CalibrationSeries {
                label: "zero",
                bins: &zeros,
            }],
        );
        assert!(
            matches!(degenerate, Err(PlotError::Empty)),
            "{degenerate:?}"
        );
        assert!(!path.exists());
    }
}
