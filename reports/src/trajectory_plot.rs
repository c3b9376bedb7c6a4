//! Trajectory plots: a top view (x-y) and the altitude over time, as SVG,
//! for a person to see at a glance what was flown.

use std::path::Path;

use plotters::prelude::*;

use muse_core::data::PoseStamped;

use crate::{COLORS, PlotError};

/// One named trajectory to draw.
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Poses, `world_from_body`, in time order.
    pub poses: &'a [PoseStamped],
}

/// Draws the series into an SVG file at `path`: the top view on the left
/// (equal axis scales, metres), the altitude over time (seconds from the
/// first pose of the first series) on the right. `room_xy_m` draws the
/// room's outline `[x_min, x_max, y_min, y_max]` in the top view.
pub fn write_trajectory_svg(
    path: &Path,
    title: &str,
    series: &[Series<'_>],
    room_xy_m: Option<[f64; 4]>,
) -> Result<(), PlotError> {
    let t0 = series
        .iter()
        .find_map(|s| s.poses.first())
        .ok_or(PlotError::Empty)?
        .timestamp_ns;
    let draw_error = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let all = || series.iter().flat_map(|s| s.poses.iter());
    let (mut x_range, mut y_range, mut z_range) = (
        range(all().map(|p| p.world_from_body.translation.x)),
        range(all().map(|p| p.world_from_body.translation.y)),
        range(all().map(|p| p.world_from_body.translation.z)),
    );
    if let Some([x0, x1, y0, y1]) = room_xy_m {
        x_range = (x_range.0.min(x0), x_range.1.max(x1));
        y_range = (y_range.0.min(y0), y_range.1.max(y1));
    }
    z_range = (z_range.0.min(0.0), z_range.1 + 0.1);
    let (x_range, y_range) = equal_aspect(x_range, y_range);
    let t_end = all()
        .map(|p| seconds(p.timestamp_ns - t0))
        .fold(0.0, f64::max)
        .max(1e-3);

    let root = SVGBackend::new(path, (1200, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_error(&e))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| draw_error(&e))?;
    let (left, right) = root.split_horizontally(560);

    let mut top = ChartBuilder::on(&left)
        .caption("top view", ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)
        .map_err(|e| draw_error(&e))?;
    top.configure_mesh()
        .x_desc("x [m]")
        .y_desc("y [m]")
        .draw()
        .map_err(|e| draw_error(&e))?;
    if let Some([x0, x1, y0, y1]) = room_xy_m {
        top.draw_series(std::iter::once(PathElement::new(
            vec![(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)],
            BLACK.stroke_width(2),
        )))
        .map_err(|e| draw_error(&e))?;
    }
    let mut side = ChartBuilder::on(&right)
        .caption("altitude", ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(0.0..t_end, z_range.0..z_range.1)
        .map_err(|e| draw_error(&e))?;
    side.configure_mesh()
        .x_desc("t [s]")
        .y_desc("z [m]")
        .draw()
        .map_err(|e| draw_error(&e))?;

    for (i, s) in series.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let xy = s.poses.iter().map(|p| {
            (
                p.world_from_body.translation.x,
                p.world_from_body.translation.y,
            )
        });
        top.draw_series(LineSeries::new(xy, color.stroke_width(2)))
            .map_err(|e| draw_error(&e))?
            .label(s.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        let tz = s.poses.iter().map(|p| {
            (
                seconds(p.timestamp_ns - t0),
                p.world_from_body.translation.z,
            )
        });
        side.draw_series(LineSeries::new(tz, color.stroke_width(2)))
            .map_err(|e| draw_error(&e))?;
    }
    top.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| draw_error(&e))?;
    root.present().map_err(|e| draw_error(&e))
}

fn seconds(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

/// Min and max of the values, widened to at least 0.1 m.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let pad = (0.05 * (hi - lo)).max(0.05);
    (lo - pad, hi + pad)
}

/// Widens the smaller range so one metre is as long on both axes of the
/// square top-view panel.
fn equal_aspect(x: (f64, f64), y: (f64, f64)) -> ((f64, f64), (f64, f64)) {
    let half = 0.5 * (x.1 - x.0).max(y.1 - y.0);
    let (cx, cy) = (0.5 * (x.0 + x.1), 0.5 * (y.0 + y.1));
    ((cx - half, cx + half), (cy - half, cy + half))
}

#[cfg(test)]
mod tests {
    use super::*;
    use muse_core::lie::SE3;

    fn circle(n: usize, radius: f64) -> Vec<PoseStamped> {
        (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                PoseStamped {
                    timestamp_ns: i as i64 * 5_000_000,
                    world_from_body: SE3::translation(radius * a.cos(), radius * a.sin(), 1.5),
                }
            })
            .collect()
    }

    #[test]
    fn svg_holds_both_panels_and_every_series() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plot.svg");
        let (a, b) = (circle(200, 1.5), circle(200, 1.4));
        let series = [
            Series {
                label: "ground truth",
                poses: &a,
            },
            Series {
                label: "reference",
                poses: &b,
            },
        ];
        write_trajectory_svg(&path, "circle", &series, Some([-3.5, 3.5, -2.5, 2.5])).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        for text in [
            "top view",
            "altitude",
            "ground truth",
            "reference",
            "x [m]",
            "t [s]",
        ] {
            assert!(svg.contains(text), "missing {text}");
        }
        assert!(
            svg.matches("<polyline").count() >= 4,
            "expected a line per series and panel"
        );
    }

    #[test]
    fn nothing_to_plot_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let err = write_trajectory_svg(&dir.path().join("p.svg"), "t", &[], None).unwrap_err();
        assert!(matches!(err, PlotError::Empty));
    }
}
