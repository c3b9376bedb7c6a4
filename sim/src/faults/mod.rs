//! Fault injection: the schedule of faults a scenario injects into a flight,
//! and the queries the flight loop and the renderer make of it.
//!
//! A scenario lists its faults as `[[faults]]` tables:
//!
//! ```toml
//! [[faults]]
//! kind = "imu_dropout"
//! start_s = 20.0
//! end_s = 22.0
//! intensity = 1.0          # fraction of samples lost in the window
//! burst_s = 0.1            # optional: lose samples in bursts of this length
//!
//! [[faults]]
//! kind = "lighting"
//! start_s = 30.0
//! end_s = 40.0
//! intensity = 0.8
//! mode = "flicker"         # step | ramp | flicker | blackout
//! frequency_hz = 5.0       # flicker only
//! light = 2                # optional: only this light; default all lights and the ambient
//! ```
//!
//! Every fault has a `kind`, a window `[start_s, end_s)` in seconds from the
//! recording start (inside the flight; in nanoseconds each bound is rounded
//! to the nearest ns and a time `t` is in the window when
//! `start_ns <= t < end_ns`), an `intensity` in `[0, 1]` (default 1) and the
//! kind's parameters. Intensity is the severity a fault sweep varies: 0 has
//! no effect (except where the table says otherwise), 1 the full effect the
//! parameters describe. Unknown kinds and unknown keys are errors.
//!
//! | kind | effect inside the window | intensity `I` | parameters (default) | overlap |
//! | --- | --- | --- | --- | --- |
//! | `motion_blur` | exposure `e0 + I * max(0, max_exposure_ms - e0)`, `e0` the camera's nominal exposure | lengthens the exposure | `max_exposure_ms` (40) | refused |
//! | `lighting` | gains of the ambient term and every light (or only light `light`) multiplied by `g`: `step` `1 - I`; `ramp` `1 - I * tau / T`; `flicker` `1 - I * (1 - cos(2 pi f tau)) / 2`; `blackout` 0 (`tau` time since start, `T` window length) | depth of the dimming; `blackout`: any `I > 0` is dark | `mode` (`step`), `frequency_hz` (flicker only, required), `light` (all) | gains multiply |
//! | `imu_dropout` | samples missing: each sample (or, with `burst_s`, each burst of `burst_s` from the window's start) lost when a seeded uniform draw is below `I` | expected fraction lost | `burst_s` (none: sample by sample) | losses unite |
//! | `occluder` | a box `size_m * I` stands on the floor and walks at constant speed along `path_m`, or by default straight across the view, crossing the optical axis at `distance_m` in front of the camera at mid-window, over `span_m` | scales the body | `size_m` (`[0.5, 0.3, 1.75]`), `path_m` (automatic), `distance_m` (1.5), `span_m` (4) | bodies coexist |
//! | `frame_drop` | each stereo frame (both images) lost when a seeded uniform draw is below `I` | drop probability per frame | none | losses unite |
//! | `camera_imu_time_offset` | images rendered at the true time `t`, stamped `t + round(I * max_offset_ms)` | fraction of the offset | `max_offset_ms` (20, at most +-40) | refused |
//! | `extrinsic_error` | written `T_BS` of cam0 is `body_from_cam0 * E`, `E` = rotation `I * rotation_deg` (roll, pitch, yaw) and translation `I * translation_m` in the camera frame; rendering unchanged; must span the whole flight | fraction of the error | `rotation_deg`, `translation_m` (zeros) | refused |
//! | `imu_saturation` | gyro and accelerometer clipped per axis at `r0 + I * (r1 - r0)`, `r0` the ADIS16448's own range (1000 deg/s, 18 g), `r1` the parameter | narrows the range; at 0 the sensor's own range | `gyro_range_rad_s` (2), `accel_range_m_s2` (2 g) | tightest clip |
//! | `imu_bias_jump` | `I * gyro_rad_s` and `I * accel_m_s2` added to the samples and to the ground-truth biases | fraction of the step | `gyro_rad_s`, `accel_m_s2` (zeros) | steps add |
//! | `image_noise` | camera read noise multiplied by `1 + I * (max_read_noise_factor - 1)` | fraction of the extra noise | `max_read_noise_factor` (10) | refused |
//!
//! "Refused" means that [`FaultSchedule::validate`] rejects two faults of
//! that kind whose windows overlap, since their effects would be ambiguous.
//!
//! The random draws (IMU dropouts, frame drops) are counter-based: the
//! uniform for a sample is ChaCha12 seeded by the scenario seed on its own
//! stream (2 for IMU dropouts, 3 for frame drops; the IMU's noise uses 1),
//! read at a block given by the fault's index and the sample's (or frame's,
//! or burst's) index. Results therefore depend on nothing but the seed, the
//! schedule and the index, never on the order of queries, and a dropped
//! sample leaves every other sample's noise as it was.

mod injector;
mod kinds;
mod occluder;
mod wire;

use muse_core::formats::faults::FaultRecord;
use muse_core::lie::SE3;

pub use injector::{CameraEffects, FaultInjector, ImuEffects};
pub use kinds::{
    CameraImuTimeOffsetParams, ExtrinsicErrorParams, FaultEffect, FrameDropParams,
    ImageNoiseParams, ImuBiasJumpParams, ImuDropoutParams, ImuSaturationParams, LightingMode,
    LightingParams, MAX_CAMERA_IMU_TIME_OFFSET_MS, MotionBlurParams, NOMINAL_ACCEL_RANGE_M_S2,
    NOMINAL_GYRO_RANGE_RAD_S, OccluderParams,
};
pub use occluder::Occluder;

use kinds::{Context, Overlap};

/// Nanoseconds per second.
const NS_PER_S: f64 = 1e9;

/// The faults of one scenario, in the order the scenario lists them (that
/// order is each fault's index in errors and in the random draws). In a
/// scenario file, the `[[faults]]` tables; empty by default.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(transparent)]
pub struct FaultSchedule {
    /// The faults, as listed.
    pub faults: Vec<Fault>,
}

/// One fault: a kind with its parameters, acting over a window with an
/// intensity. In a scenario file, one `[[faults]]` table with the keys
/// `kind`, `start_s`, `end_s`, `intensity` and the kind's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    /// Start of the window, s from the recording start (inclusive).
    pub start_s: f64,
    /// End of the window, s from the recording start (exclusive).
    pub end_s: f64,
    /// Severity in `[0, 1]`: 0 no effect, 1 the full effect of the
    /// parameters (default 1).
    pub intensity: f64,
    /// The kind and its parameters.
    pub effect: FaultEffect,
}

impl Fault {
    /// The kind's name, e.g. `imu_dropout`.
    pub fn kind(&self) -> &'static str {
        self.effect.kind_name()
    }

    /// Start of the window, nanoseconds (rounded to the nearest ns).
    pub fn start_ns(&self) -> i64 {
        seconds_to_ns(self.start_s)
    }

    /// End of the window, nanoseconds (rounded to the nearest ns; exclusive).
    pub fn end_ns(&self) -> i64 {
        seconds_to_ns(self.end_s)
    }

    /// Middle of the window, nanoseconds: where an automatic occluder path
    /// crosses the camera's optical axis.
    pub fn mid_ns(&self) -> i64 {
        let (start, end) = (self.start_ns(), self.end_ns());
        start + (end - start) / 2
    }

    /// Whether `t_ns` (nanoseconds) falls in the window `[start, end)`.
    pub fn is_active(&self, t_ns: i64) -> bool {
        (self.start_ns()..self.end_ns()).contains(&t_ns)
    }

    /// The body of an `occluder` fault at `t_ns`, given the camera's pose
    /// `world_from_camera_mid` at [`Fault::mid_ns`] (camera z along the
    /// optical axis, x right, y down, as in EuRoC); `None` outside the
    /// window, at intensity 0, or for any other kind. See [`Occluder`].
    pub fn occluder_at(&self, t_ns: i64, world_from_camera_mid: &SE3) -> Option<Occluder> {
        match &self.effect {
            FaultEffect::Occluder(params) => occluder::walk(
                params,
                self.intensity,
                (self.start_ns(), self.end_ns()),
                t_ns,
                world_from_camera_mid,
            ),
            _ => None,
        }
    }

    fn check(&self, index: usize, duration_s: f64, light_count: usize) -> Result<(), FaultError> {
        let at = Context {
            index,
            start_s: self.start_s,
            end_s: self.end_s,
            duration_s,
            light_count,
        };
        let (start_s, end_s) = (self.start_s, self.end_s);
        if !start_s.is_finite() {
            return Err(at.value("start_s", start_s, "is not a finite number"));
        }
        if start_s < 0.0 {
            return Err(at.value("start_s", start_s, "is before the flight's start (0 s)"));
        }
        if !end_s.is_finite() {
            return Err(at.value("end_s", end_s, "is not a finite number"));
        }
        if end_s > duration_s {
            return Err(at.value(
                "end_s",
                end_s,
                format!("is after the flight's end ({duration_s} s)"),
            ));
        }
        if self.end_ns() <= self.start_ns() {
            return Err(at.value(
                "end_s",
                end_s,
                format!("is not after start_s = {start_s} (by at least 1 ns)"),
            ));
        }
        if !(0.0..=1.0).contains(&self.intensity) {
            return Err(at.value("intensity", self.intensity, "is outside [0, 1]"));
        }
        self.effect.check(&at)
    }
}

/// Seconds to the nearest nanosecond (saturating; NaN gives 0).
fn seconds_to_ns(seconds: f64) -> i64 {
    (seconds * NS_PER_S).round() as i64
}

/// A fault schedule that does not fit its flight. Displays with the field
/// path, e.g. `faults[2].end_s = 70 is after the flight's end (60 s)`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultError {
    /// A value out of range.
    #[error("faults[{index}].{field} = {value} {reason}")]
    Value {
        /// Index of the fault in the schedule.
        index: usize,
        /// The key, with an element index where it has one (`path_m[1]`).
        field: String,
        /// The value found.
        value: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A key missing, or wrong as a whole.
    #[error("faults[{index}].{field} {reason}")]
    Field {
        /// Index of the fault in the schedule.
        index: usize,
        /// The key.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// Two faults of a kind that cannot act together overlap in time.
    #[error(
        "faults[{first}] and faults[{second}] are both {kind} and overlap in time ({first_window} and {second_window}); two {kind} faults at once would be ambiguous"
    )]
    Overlap {
        /// The kind's name.
        kind: &'static str,
        /// Index of the earlier-listed fault.
        first: usize,
        /// Index of the later-listed fault.
        second: usize,
        /// The first window, `[start, end) s`.
        first_window: String,
        /// The second window, `[start, end) s`.
        second_window: String,
    },
}

impl FaultSchedule {
    /// Checks the schedule against a flight of `duration_s` seconds whose
    /// scene has `light_count` lights: every window inside the flight
    /// (`0 <= start_s < end_s <= duration_s`), intensities in `[0, 1]`, each
    /// kind's parameters in range, light indices below `light_count`, and no
    /// two faults of a kind that cannot combine (see the module table)
    /// overlapping. The first problem is returned.
    pub fn validate(&self, duration_s: f64, light_count: usize) -> Result<(), FaultError> {
        for (index, fault) in self.faults.iter().enumerate() {
            fault.check(index, duration_s, light_count)?;
        }
        for (second, b) in self.faults.iter().enumerate() {
            if b.effect.overlap() == Overlap::Combines {
                continue;
            }
            let earlier = self.faults[..second].iter().enumerate();
            for (first, a) in earlier {
                let same_kind = a.kind() == b.kind();
                if same_kind && a.start_ns() < b.end_ns() && b.start_ns() < a.end_ns() {
                    let window = |f: &Fault| format!("[{}, {}) s", f.start_s, f.end_s);
                    return Err(FaultError::Overlap {
                        kind: b.kind(),
                        first,
                        second,
                        first_window: window(a),
                        second_window: window(b),
                    });
                }
            }
        }
        Ok(())
    }

    /// The fault timeline as `faults.csv` stores it: one record per fault,
    /// sorted by start (faults with equal starts in schedule order), the
    /// parameters with their defaults filled in.
    pub fn records(&self) -> Vec<FaultRecord> {
        let mut records: Vec<FaultRecord> = self
            .faults
            .iter()
            .map(|fault| FaultRecord {
                start_ns: fault.start_ns(),
                end_ns: fault.end_ns(),
                kind: fault.kind().to_owned(),
                intensity: fault.intensity,
                parameters: fault.effect.parameters(),
            })
            .collect();
        records.sort_by_key(|record| record.start_ns);
        records
    }
}

#[cfg(test)]
mod tests;
