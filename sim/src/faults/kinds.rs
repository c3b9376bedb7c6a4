//! The fault kinds, their parameters and the parameters' range checks.
//!
//! The effects are documented in the table of the [module](super); each
//! parameter's doc says its unit and default.

use std::f64::consts::TAU;
use std::fmt::{self, Write};

use serde::{Deserialize, Serialize};

use super::FaultError;
use crate::dynamics::GRAVITY_M_S2;

/// Full-scale gyroscope range of the ADIS16448 (EuRoC's IMU) at its widest
/// setting, +-1000 deg/s, in rad/s: the clip of an `imu_saturation` fault at
/// intensity 0.
pub const NOMINAL_GYRO_RANGE_RAD_S: f64 = 1000.0 * std::f64::consts::PI / 180.0;

/// Full-scale accelerometer range of the ADIS16448, +-18 g, in m/s^2: the
/// clip of an `imu_saturation` fault at intensity 0.
pub const NOMINAL_ACCEL_RANGE_M_S2: f64 = 18.0 * GRAVITY_M_S2;

/// Largest `max_offset_ms` of a `camera_imu_time_offset` fault, ms: below
/// the 50 ms frame period of the 20 Hz camera, so that camera stamps still
/// increase where the offset starts and stops.
pub const MAX_CAMERA_IMU_TIME_OFFSET_MS: f64 = 40.0;

/// What a fault does, with the kind's own parameters; the scenario's `kind`
/// key selects the variant (snake_case names).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum FaultEffect {
    /// `motion_blur`: a longer exposure.
    MotionBlur(MotionBlurParams),
    /// `lighting`: dimmed, ramped, flickering or dark lights.
    Lighting(LightingParams),
    /// `imu_dropout`: IMU samples lost.
    ImuDropout(ImuDropoutParams),
    /// `occluder`: a person-sized box walking through the view.
    Occluder(OccluderParams),
    /// `frame_drop`: stereo frames lost.
    FrameDrop(FrameDropParams),
    /// `camera_imu_time_offset`: camera stamps shifted against the IMU's.
    CameraImuTimeOffset(CameraImuTimeOffsetParams),
    /// `extrinsic_error`: a wrong camera-IMU calibration written out.
    ExtrinsicError(ExtrinsicErrorParams),
    /// `imu_saturation`: gyro and accelerometer clipped to a narrow range.
    ImuSaturation(ImuSaturationParams),
    /// `imu_bias_jump`: a step in the IMU biases.
    ImuBiasJump(ImuBiasJumpParams),
    /// `image_noise`: more camera read noise.
    ImageNoise(ImageNoiseParams),
}

/// Parameters of `motion_blur`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionBlurParams {
    /// Exposure at intensity 1, ms (default 40).
    pub max_exposure_ms: f64,
}

impl Default for MotionBlurParams {
    fn default() -> Self {
        Self {
            max_exposure_ms: 40.0,
        }
    }
}

/// How a `lighting` fault changes the light gains over its window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LightingMode {
    /// Gain `1 - intensity` for the whole window (the default).
    #[default]
    Step,
    /// Gain from 1 at the window's start linearly to `1 - intensity` at its end.
    Ramp,
    /// Gain `1 - intensity * (1 - cos(2 pi f tau)) / 2`, `tau` the time since
    /// the window's start and `f` the `frequency_hz`: 1 at the start, lowest
    /// half a period later.
    Flicker,
    /// Gain 0 for the whole window at any intensity above 0.
    Blackout,
}

impl LightingMode {
    /// The gain of this mode at `elapsed_s` into a window of `window_s`, s.
    /// `frequency_hz` is used by [`LightingMode::Flicker`] only.
    pub fn gain(self, intensity: f64, elapsed_s: f64, window_s: f64, frequency_hz: f64) -> f64 {
        match self {
            Self::Step => 1.0 - intensity,
            Self::Ramp => 1.0 - intensity * elapsed_s / window_s,
            Self::Flicker => 1.0 - intensity * (1.0 - (TAU * frequency_hz * elapsed_s).cos()) / 2.0,
            Self::Blackout if intensity > 0.0 => 0.0,
            Self::Blackout => 1.0,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::Step => "step",
            Self::Ramp => "ramp",
            Self::Flicker => "flicker",
            Self::Blackout => "blackout",
        }
    }
}

/// Parameters of `lighting`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LightingParams {
    /// How the gains change (default `step`).
    pub mode: LightingMode,
    /// Flicker frequency, Hz; required by `flicker`, refused by the other
    /// modes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frequency_hz: Option<f64>,
    /// The one light affected (an index into the scene's lights); by default
    /// every light and the ambient term.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub light: Option<usize>,
}

/// Parameters of `imu_dropout`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuDropoutParams {
    /// Length of the bursts in which samples are lost, s; by default each
    /// sample is lost on its own.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub burst_s: Option<f64>,
}

/// Parameters of `occluder`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OccluderParams {
    /// Width (across the shoulders), depth and height of the box at
    /// intensity 1, m (default 0.5 x 0.3 x 1.75).
    pub size_m: [f64; 3],
    /// Floor path `[[x0, y0], [x1, y1], ...]` in the world frame, m, walked
    /// at constant speed across the window; by default a straight walk
    /// across the camera's view (see `distance_m` and `span_m`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub path_m: Option<Vec<[f64; 2]>>,
    /// Automatic path only: horizontal distance in front of the camera at
    /// which the walk crosses the optical axis, m (default 1.5).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_m: Option<f64>,
    /// Automatic path only: length of the straight walk, centred on the
    /// optical axis, m (default 4, wider than the view at 1.5 m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub span_m: Option<f64>,
}

impl Default for OccluderParams {
    fn default() -> Self {
        Self {
            size_m: [0.5, 0.3, 1.75],
            path_m: None,
            distance_m: None,
            span_m: None,
        }
    }
}

impl OccluderParams {
    /// Default of [`OccluderParams::distance_m`], m.
    pub const DEFAULT_DISTANCE_M: f64 = 1.5;
    /// Default of [`OccluderParams::span_m`], m.
    pub const DEFAULT_SPAN_M: f64 = 4.0;

    /// The automatic path's crossing distance, m, default filled in.
    pub fn distance_m(&self) -> f64 {
        self.distance_m.unwrap_or(Self::DEFAULT_DISTANCE_M)
    }

    /// The automatic path's length, m, default filled in.
    pub fn span_m(&self) -> f64 {
        self.span_m.unwrap_or(Self::DEFAULT_SPAN_M)
    }
}

/// Parameters of `frame_drop` (none: the intensity is the drop probability).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameDropParams {}

/// Parameters of `camera_imu_time_offset`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraImuTimeOffsetParams {
    /// Offset at intensity 1, ms, positive when camera stamps are late
    /// (default 20; at most [`MAX_CAMERA_IMU_TIME_OFFSET_MS`] either way).
    pub max_offset_ms: f64,
}

impl Default for CameraImuTimeOffsetParams {
    fn default() -> Self {
        Self {
            max_offset_ms: 20.0,
        }
    }
}

/// Parameters of `extrinsic_error`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExtrinsicErrorParams {
    /// Rotation error at intensity 1 as roll, pitch, yaw (extrinsic x-y-z,
    /// as `ImuSpec` writes rotations), degrees, in the camera frame.
    pub rotation_deg: [f64; 3],
    /// Translation error at intensity 1, m, in the camera frame.
    pub translation_m: [f64; 3],
}

/// Parameters of `imu_saturation`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuSaturationParams {
    /// Gyro clip per axis at intensity 1, rad/s (default 2; at most
    /// [`NOMINAL_GYRO_RANGE_RAD_S`]).
    pub gyro_range_rad_s: f64,
    /// Accelerometer clip per axis at intensity 1, m/s^2 (default 2 g; at
    /// most [`NOMINAL_ACCEL_RANGE_M_S2`]).
    pub accel_range_m_s2: f64,
}

impl Default for ImuSaturationParams {
    fn default() -> Self {
        Self {
            gyro_range_rad_s: 2.0,
            accel_range_m_s2: 2.0 * GRAVITY_M_S2,
        }
    }
}

/// Parameters of `imu_bias_jump`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuBiasJumpParams {
    /// Gyro bias step at intensity 1, rad/s, IMU frame.
    pub gyro_rad_s: [f64; 3],
    /// Accelerometer bias step at intensity 1, m/s^2, IMU frame.
    pub accel_m_s2: [f64; 3],
}

/// Parameters of `image_noise`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImageNoiseParams {
    /// Read-noise multiplier at intensity 1 (default 10; at least 1).
    pub max_read_noise_factor: f64,
}

impl Default for ImageNoiseParams {
    fn default() -> Self {
        Self {
            max_read_noise_factor: 10.0,
        }
    }
}

/// Whether a kind's faults may act at the same time, and how they combine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Overlap {
    /// Overlapping faults combine (gains multiply, drops unite, bias steps
    /// add, the tightest clip wins, occluders coexist).
    Combines,
    /// Two at once would be ambiguous; validation refuses it.
    Refused,
}

/// Where a fault sits, for range checks and their messages.
pub(super) struct Context {
    /// Index in the schedule.
    pub(super) index: usize,
    pub(super) start_s: f64,
    pub(super) end_s: f64,
    pub(super) duration_s: f64,
    pub(super) light_count: usize,
}

impl Context {
    pub(super) fn value(
        &self,
        field: impl Into<String>,
        value: impl fmt::Display,
        reason: impl Into<String>,
    ) -> FaultError {
        FaultError::Value {
            index: self.index,
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }

    fn field(&self, field: impl Into<String>, reason: impl Into<String>) -> FaultError {
        FaultError::Field {
            index: self.index,
            field: field.into(),
            reason: reason.into(),
        }
    }

    fn positive(&self, field: &str, value: f64) -> Result<(), FaultError> {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(self.value(field, value, "must be a finite number > 0"))
        }
    }

    fn finite<const N: usize>(&self, field: &str, values: &[f64; N]) -> Result<(), FaultError> {
        match values.iter().position(|v| !v.is_finite()) {
            Some(i) => {
                Err(self.value(format!("{field}[{i}]"), values[i], "is not a finite number"))
            }
            None => Ok(()),
        }
    }
}

impl FaultEffect {
    /// The kind's name as scenario files and `faults.csv` write it.
    pub fn kind_name(&self) -> &'static str {
        match self {
            Self::MotionBlur(_) => "motion_blur",
            Self::Lighting(_) => "lighting",
            Self::ImuDropout(_) => "imu_dropout",
            Self::Occluder(_) => "occluder",
            Self::FrameDrop(_) => "frame_drop",
            Self::CameraImuTimeOffset(_) => "camera_imu_time_offset",
            Self::ExtrinsicError(_) => "extrinsic_error",
            Self::ImuSaturation(_) => "imu_saturation",
            Self::ImuBiasJump(_) => "imu_bias_jump",
            Self::ImageNoise(_) => "image_noise",
        }
    }

    pub(super) fn overlap(&self) -> Overlap {
        match self {
            Self::MotionBlur(_)
            | Self::CameraImuTimeOffset(_)
            | Self::ExtrinsicError(_)
            | Self::ImageNoise(_) => Overlap::Refused,
            Self::Lighting(_)
            | Self::ImuDropout(_)
            | Self::Occluder(_)
            | Self::FrameDrop(_)
            | Self::ImuSaturation(_)
            | Self::ImuBiasJump(_) => Overlap::Combines,
        }
    }

    /// Checks the kind's parameters (the window and intensity are checked
    /// by the caller).
    pub(super) fn check(&self, at: &Context) -> Result<(), FaultError> {
        match self {
            Self::MotionBlur(p) => at.positive("max_exposure_ms", p.max_exposure_ms),
            Self::Lighting(p) => check_lighting(p, at),
            Self::ImuDropout(p) => match p.burst_s {
                Some(burst_s) => {
                    at.positive("burst_s", burst_s)?;
                    let window_s = at.end_s - at.start_s;
                    if burst_s > window_s {
                        return Err(at.value(
                            "burst_s",
                            burst_s,
                            format!("is longer than the window ({window_s} s)"),
                        ));
                    }
                    Ok(())
                }
                None => Ok(()),
            },
            Self::Occluder(p) => check_occluder(p, at),
            Self::FrameDrop(_) => Ok(()),
            Self::CameraImuTimeOffset(p) => {
                let offset = p.max_offset_ms;
                if offset.is_finite() && offset.abs() <= MAX_CAMERA_IMU_TIME_OFFSET_MS {
                    Ok(())
                } else {
                    Err(at.value(
                        "max_offset_ms",
                        offset,
                        format!(
                            "is outside +-{MAX_CAMERA_IMU_TIME_OFFSET_MS} ms (below the camera's frame period, so that stamps keep increasing)"
                        ),
                    ))
                }
            }
            Self::ExtrinsicError(p) => {
                const TOLERANCE_S: f64 = 1e-9;
                if at.start_s.abs() > TOLERANCE_S {
                    return Err(at.value(
                        "start_s",
                        at.start_s,
                        "must be 0: an extrinsic_error is a calibration error and spans the whole flight",
                    ));
                }
                if (at.end_s - at.duration_s).abs() > TOLERANCE_S {
                    return Err(at.value(
                        "end_s",
                        at.end_s,
                        format!(
                            "must be the flight's duration ({} s): an extrinsic_error is a calibration error and spans the whole flight",
                            at.duration_s
                        ),
                    ));
                }
                at.finite("rotation_deg", &p.rotation_deg)?;
                at.finite("translation_m", &p.translation_m)
            }
            Self::ImuSaturation(p) => {
                let ranges = [
                    (
                        "gyro_range_rad_s",
                        p.gyro_range_rad_s,
                        NOMINAL_GYRO_RANGE_RAD_S,
                        "rad/s",
                    ),
                    (
                        "accel_range_m_s2",
                        p.accel_range_m_s2,
                        NOMINAL_ACCEL_RANGE_M_S2,
                        "m/s^2",
                    ),
                ];
                for (field, range, nominal, unit) in ranges {
                    at.positive(field, range)?;
                    if range > nominal {
                        return Err(at.value(
                            field,
                            range,
                            format!("is above the ADIS16448's own range ({nominal} {unit})"),
                        ));
                    }
                }
                Ok(())
            }
            Self::ImuBiasJump(p) => {
                at.finite("gyro_rad_s", &p.gyro_rad_s)?;
                at.finite("accel_m_s2", &p.accel_m_s2)
            }
            Self::ImageNoise(p) => {
                let factor = p.max_read_noise_factor;
                if factor.is_finite() && factor >= 1.0 {
                    Ok(())
                } else {
                    Err(at.value(
                        "max_read_noise_factor",
                        factor,
                        "must be a finite number >= 1",
                    ))
                }
            }
        }
    }

    /// The parameters as `faults.csv` writes them: `key=value` pairs joined
    /// by `;`, defaults filled in, vectors as space-separated numbers.
    pub(super) fn parameters(&self) -> String {
        let mut pairs = Pairs::default();
        match self {
            Self::MotionBlur(p) => pairs.number("max_exposure_ms", p.max_exposure_ms),
            Self::Lighting(p) => {
                pairs.text("mode", p.mode.name());
                if let Some(frequency_hz) = p.frequency_hz {
                    pairs.number("frequency_hz", frequency_hz);
                }
                if let Some(light) = p.light {
                    pairs.text("light", light);
                }
            }
            Self::ImuDropout(p) => {
                if let Some(burst_s) = p.burst_s {
                    pairs.number("burst_s", burst_s);
                }
            }
            Self::Occluder(p) => {
                pairs.numbers("size_m", p.size_m.iter());
                match &p.path_m {
                    Some(path) => pairs.numbers("path_m", path.iter().flatten()),
                    None => {
                        pairs.number("distance_m", p.distance_m());
                        pairs.number("span_m", p.span_m());
                    }
                }
            }
            Self::FrameDrop(_) => {}
            Self::CameraImuTimeOffset(p) => pairs.number("max_offset_ms", p.max_offset_ms),
            Self::ExtrinsicError(p) => {
                pairs.numbers("rotation_deg", p.rotation_deg.iter());
                pairs.numbers("translation_m", p.translation_m.iter());
            }
            Self::ImuSaturation(p) => {
                pairs.number("gyro_range_rad_s", p.gyro_range_rad_s);
                pairs.number("accel_range_m_s2", p.accel_range_m_s2);
            }
            Self::ImuBiasJump(p) => {
                pairs.numbers("gyro_rad_s", p.gyro_rad_s.iter());
                pairs.numbers("accel_m_s2", p.accel_m_s2.iter());
            }
            Self::ImageNoise(p) => pairs.number("max_read_noise_factor", p.max_read_noise_factor),
        }
        pairs.0
    }
}

fn check_lighting(p: &LightingParams, at: &Context) -> Result<(), FaultError> {
    match (p.mode, p.frequency_hz) {
        (LightingMode::Flicker, Some(frequency_hz)) => at.positive("frequency_hz", frequency_hz)?,
        (LightingMode::Flicker, None) => {
            return Err(at.field("frequency_hz", "is required by mode = \"flicker\""));
        }
        (mode, Some(frequency_hz)) => {
            return Err(at.value(
                "frequency_hz",
                frequency_hz,
                format!(
                    "is only used by mode = \"flicker\", not \"{}\"",
                    mode.name()
                ),
            ));
        }
        (_, None) => {}
    }
    if let Some(light) = p.light
        && light >= at.light_count
    {
        let lights = match at.light_count {
            0 => "the scene has no lights".to_owned(),
            1 => "the scene has 1 light, index 0".to_owned(),
            n => format!("the scene has {n} lights, indices 0 to {}", n - 1),
        };
        return Err(at.value(
            "light",
            light,
            format!("is not a light of the scene: {lights}"),
        ));
    }
    Ok(())
}

/// Consecutive path points closer than this, m, make a segment without a
/// direction.
const MIN_SEGMENT_M: f64 = 1e-6;

fn check_occluder(p: &OccluderParams, at: &Context) -> Result<(), FaultError> {
    for (i, &size) in p.size_m.iter().enumerate() {
        at.positive(&format!("size_m[{i}]"), size)?;
    }
    if let Some(path) = &p.path_m {
        for (field, given) in [("distance_m", p.distance_m), ("span_m", p.span_m)] {
            if let Some(value) = given {
                return Err(at.value(
                    field,
                    value,
                    "is only used by the automatic path: remove it or path_m",
                ));
            }
        }
        if path.len() < 2 {
            return Err(at.field(
                "path_m",
                format!("has {} points, needs at least 2", path.len()),
            ));
        }
        for (i, point) in path.iter().enumerate() {
            at.finite(&format!("path_m[{i}]"), point)?;
        }
        for (i, pair) in path.windows(2).enumerate() {
            let length = (pair[1][0] - pair[0][0]).hypot(pair[1][1] - pair[0][1]);
            if length < MIN_SEGMENT_M {
                return Err(at.field(
                    format!("path_m[{}]", i + 1),
                    format!("repeats the point before it ({:?})", pair[0]),
                ));
            }
        }
    } else {
        at.positive("distance_m", p.distance_m())?;
        at.positive("span_m", p.span_m())?;
    }
    Ok(())
}

/// `key=value` pairs joined by `;`.
#[derive(Default)]
struct Pairs(String);

impl Pairs {
    fn start(&mut self, key: &str) {
        if !self.0.is_empty() {
            self.0.push(';');
        }
        self.0.push_str(key);
        self.0.push('=');
    }

    fn text(&mut self, key: &str, value: impl fmt::Display) {
        self.start(key);
        // Writing to a String cannot fail.
        let _ = write!(self.0, "{value}");
    }

    /// Shortest round-trip form, as the CSV writers use.
    fn number(&mut self, key: &str, value: f64) {
        self.text(key, format_args!("{value:?}"));
    }

    fn numbers<'a>(&mut self, key: &str, values: impl Iterator<Item = &'a f64>) {
        self.start(key);
        for (i, value) in values.enumerate() {
            let separator = if i == 0 { "" } else { " " };
            let _ = write!(self.0, "{separator}{value:?}");
        }
    }
}
