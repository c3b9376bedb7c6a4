//! YAML calibration files: the EuRoC ASL `sensor.yaml` of each sensor folder,
//! and Kalibr's `imu.yaml` (the IMU file `kalibr_calibrate_imu_camera`
//! takes).
//!
//! Reading goes through yaml_serde, so every error carries the line and
//! column it reports, and the key path (`T_BS.data`). yaml_serde is the YAML
//! Organization's continuation of David Tolnay's archived YAML crate, on the
//! same c2rust port of libyaml, so its messages, locations, key paths and
//! quoting of written strings are unchanged; serde-saphyr keeps the line and
//! column but names no key path, words its messages its own way and pulls in
//! about ten more crates. Range checks (a rigid `T_BS`, positive rates,
//! non-negative noise, positive focal lengths) run inside deserialisation so
//! that their errors point at the offending value too. Keys this crate does
//! not use are ignored, as datasets in these layouts carry their own. Writing
//! lays the file out as the real files are laid out, comments and units
//! included, with floats in Rust's shortest round-trip form.

use std::fmt;
use std::marker::PhantomData;
use std::num::NonZeroU32;
use std::path::Path;

use nalgebra::{Matrix3, Rotation3, Translation3};
use serde::Deserialize;
use serde::de::{self, DeserializeOwned, Deserializer, SeqAccess, Visitor};

use super::{FormatError, FormatErrorKind};
use crate::data::ImuNoise;
use crate::lie::{SE3, SO3};

/// `T_BS` passes as a rotation when every entry of `R^T R - I` is within
/// this (the EuRoC files print nine to twelve digits).
const ORTHONORMAL_TOLERANCE: f64 = 1e-6;

const IMU_SENSOR_TYPE: &str = "imu";
const CAMERA_SENSOR_TYPE: &str = "camera";

/// An EuRoC ASL `sensor.yaml`: what the sensor is and where it sits on the
/// body.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorYaml {
    /// Free text describing the sensor (`comment`), e.g. "VI-Sensor cam0
    /// (MT9M034)"; empty when the file has none.
    pub comment: String,
    /// The sensor's pose on the body (`T_BS`, a 4x4 row-major matrix in the
    /// file): `point_in_body = body_from_sensor * point_in_sensor`,
    /// translation in metres. Reading converts the matrix rotation to a
    /// quaternion, so a write-then-read round trip reproduces the rotation
    /// to a few ulps rather than bit for bit; the translation is exact.
    pub body_from_sensor: SE3,
    /// Measurement rate, Hz (`rate_hz`); `None` when the file has none, as
    /// the ground-truth folder's file has none.
    pub rate_hz: Option<f64>,
    /// The sensor kind and its calibration; decides `sensor_type`.
    pub details: SensorDetails,
}

impl SensorYaml {
    /// The file's `sensor_type`: `imu`, `camera`, or the text of
    /// [`SensorDetails::Other`].
    pub fn sensor_type(&self) -> &str {
        match &self.details {
            SensorDetails::Imu(_) => IMU_SENSOR_TYPE,
            SensorDetails::Camera(_) => CAMERA_SENSOR_TYPE,
            SensorDetails::Other { sensor_type } => sensor_type,
        }
    }
}

/// The per-kind part of a [`SensorYaml`].
#[derive(Debug, Clone, PartialEq)]
pub enum SensorDetails {
    /// `sensor_type: imu`, with the noise keys `gyroscope_noise_density`,
    /// `gyroscope_random_walk`, `accelerometer_noise_density` and
    /// `accelerometer_random_walk` (Kalibr convention, see [`ImuNoise`]).
    Imu(ImuNoise),
    /// `sensor_type: camera`, a pinhole camera.
    Camera(CameraCalibration),
    /// Any other `sensor_type` (EuRoC's ground truth says `visual-inertial`,
    /// its Leica folder `position`), with no keys beyond the common ones.
    /// Never `imu` or `camera`.
    Other {
        /// The `sensor_type` text.
        sensor_type: String,
    },
}

/// A pinhole camera's intrinsic calibration, as EuRoC's camera
/// `sensor.yaml` holds it (`camera_model: pinhole`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraCalibration {
    /// Image `[width, height]` in pixels (`resolution`), both non-zero.
    pub resolution: [u32; 2],
    /// `[fu, fv, cu, cv]` in pixels (`intrinsics`): focal lengths (positive)
    /// and principal point.
    pub intrinsics: [f64; 4],
    /// Radial-tangential distortion `[k1, k2, p1, p2]` (`distortion_model:
    /// radial-tangential`, `distortion_coefficients`), or `None` for an
    /// undistorted camera (`distortion_model: none`, whose coefficients are
    /// ignored on read and written as zeros).
    pub distortion: Option<[f64; 4]>,
}

/// A Kalibr `imu.yaml`: the IMU noise and the rate Kalibr discretises it at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KalibrImuYaml {
    /// Continuous-time noise densities and random walks.
    pub noise: ImuNoise,
    /// IMU sample rate, Hz (`update_rate`).
    pub update_rate_hz: f64,
}

/// Reads an EuRoC `sensor.yaml`. Required keys: `sensor_type` and `T_BS`
/// (`cols: 4`, `rows: 4`, `data`: 16 numbers, row-major, a proper rotation
/// to 1e-6 and last row `0 0 0 1`); for an IMU the four noise keys; for a
/// camera `resolution`, `camera_model: pinhole`, `intrinsics`,
/// `distortion_model` (`radial-tangential` or `none`) and
/// `distortion_coefficients`. Optional: `comment`, `rate_hz`.
pub fn read_sensor_yaml(path: impl AsRef<Path>) -> Result<SensorYaml, FormatError> {
    let path = path.as_ref();
    let text = read_text(path)?;
    let common: RawCommon = parse(path, &text)?;
    let details = match common.sensor_type.as_str() {
        IMU_SENSOR_TYPE => SensorDetails::Imu(parse::<RawNoise>(path, &text)?.into()),
        CAMERA_SENSOR_TYPE => SensorDetails::Camera(parse::<RawCamera>(path, &text)?.into()),
        _ => SensorDetails::Other {
            sensor_type: common.sensor_type,
        },
    };
    Ok(SensorYaml {
        comment: common.comment,
        body_from_sensor: common.t_bs.data.0,
        rate_hz: common.rate_hz.map(|rate| rate.0),
        details,
    })
}

/// Writes `sensor` as an EuRoC `sensor.yaml`, laid out and commented as the
/// dataset's files are. Refuses (naming the key) values the reader would
/// refuse, and an [`SensorDetails::Other`] named `imu` or `camera`.
pub fn write_sensor_yaml(path: impl AsRef<Path>, sensor: &SensorYaml) -> Result<(), FormatError> {
    let path = path.as_ref();
    let text = sensor_yaml_text(sensor).map_err(|e| e.in_file(path))?;
    write_text(path, &text)
}

/// Reads a Kalibr `imu.yaml`. Required keys: `accelerometer_noise_density`,
/// `accelerometer_random_walk`, `gyroscope_noise_density`,
/// `gyroscope_random_walk` (finite, >= 0) and `update_rate` (Hz, > 0); other
/// keys (`rostopic`, ...) are ignored.
pub fn read_kalibr_imu_yaml(path: impl AsRef<Path>) -> Result<KalibrImuYaml, FormatError> {
    let path = path.as_ref();
    let text = read_text(path)?;
    let noise: RawNoise = parse(path, &text)?;
    let rate: RawKalibrRate = parse(path, &text)?;
    Ok(KalibrImuYaml {
        noise: noise.into(),
        update_rate_hz: rate.update_rate.0,
    })
}

/// Writes `imu` as a Kalibr `imu.yaml` in the layout of Kalibr's example,
/// with `rostopic: /imu0`. Refuses (naming the key) negative or non-finite
/// noise and a rate that is not positive.
pub fn write_kalibr_imu_yaml(
    path: impl AsRef<Path>,
    imu: &KalibrImuYaml,
) -> Result<(), FormatError> {
    let path = path.as_ref();
    let text = kalibr_imu_yaml_text(imu).map_err(|e| e.in_file(path))?;
    write_text(path, &text)
}

fn read_text(path: &Path) -> Result<String, FormatError> {
    std::fs::read_to_string(path).map_err(|e| FormatError::io(path, "read", e))
}

fn write_text(path: &Path, text: &str) -> Result<(), FormatError> {
    std::fs::write(path, text).map_err(|e| FormatError::io(path, "write", e))
}

fn parse<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T, FormatError> {
    yaml_serde::from_str(text).map_err(|error| {
        let location = error.location();
        let mut message = error.to_string();
        // The location goes in front, as `path:line:column:`; drop the copy
        // yaml_serde appends.
        if let Some(location) = &location {
            let suffix = format!(" at line {} column {}", location.line(), location.column());
            message = message.replacen(&suffix, "", 1);
        }
        FormatError::new(
            path,
            location.as_ref().map(|l| l.line()),
            location.as_ref().map(|l| l.column()),
            FormatErrorKind::Yaml { message },
        )
    })
}

/// The keys every `sensor.yaml` has.
#[derive(Deserialize)]
#[serde(expecting = "a mapping of sensor.yaml keys")]
struct RawCommon {
    sensor_type: String,
    #[serde(default)]
    comment: String,
    #[serde(rename = "T_BS")]
    t_bs: RawTransform,
    #[serde(default)]
    rate_hz: Option<Checked<Positive>>,
}

/// `T_BS`; `cols` and `rows` are checked to be 4 and not needed after.
#[derive(Deserialize)]
#[serde(expecting = "a mapping with cols, rows and data")]
struct RawTransform {
    #[serde(rename = "cols")]
    _cols: Checked<Four>,
    #[serde(rename = "rows")]
    _rows: Checked<Four>,
    data: CheckedSeq<RigidTransform>,
}

/// The four Kalibr noise keys, shared by EuRoC's IMU `sensor.yaml` and
/// Kalibr's `imu.yaml`.
#[derive(Deserialize)]
#[serde(expecting = "a mapping of IMU noise keys")]
struct RawNoise {
    gyroscope_noise_density: Checked<NonNegative>,
    gyroscope_random_walk: Checked<NonNegative>,
    accelerometer_noise_density: Checked<NonNegative>,
    accelerometer_random_walk: Checked<NonNegative>,
}

impl From<RawNoise> for ImuNoise {
    fn from(raw: RawNoise) -> Self {
        Self {
            gyro_noise_density: raw.gyroscope_noise_density.0,
            gyro_random_walk: raw.gyroscope_random_walk.0,
            accel_noise_density: raw.accelerometer_noise_density.0,
            accel_random_walk: raw.accelerometer_random_walk.0,
        }
    }
}

#[derive(Deserialize)]
#[serde(expecting = "a mapping of Kalibr imu.yaml keys")]
struct RawKalibrRate {
    update_rate: Checked<Positive>,
}

#[derive(Deserialize)]
#[serde(expecting = "a mapping of camera keys")]
struct RawCamera {
    resolution: [NonZeroU32; 2],
    #[serde(rename = "camera_model")]
    _camera_model: CameraModel,
    intrinsics: CheckedSeq<Intrinsics>,
    distortion_model: DistortionModel,
    distortion_coefficients: CheckedSeq<Distortion>,
}

impl From<RawCamera> for CameraCalibration {
    fn from(raw: RawCamera) -> Self {
        Self {
            resolution: raw.resolution.map(NonZeroU32::get),
            intrinsics: raw.intrinsics.0,
            distortion: match raw.distortion_model {
                DistortionModel::RadialTangential => Some(raw.distortion_coefficients.0),
                DistortionModel::None => None,
            },
        }
    }
}

/// The only camera model [`CameraCalibration`] holds.
#[derive(Deserialize)]
enum CameraModel {
    #[serde(rename = "pinhole")]
    Pinhole,
}

#[derive(Deserialize)]
enum DistortionModel {
    #[serde(rename = "radial-tangential", alias = "radtan")]
    RadialTangential,
    #[serde(rename = "none")]
    None,
}

/// A range a YAML number must fall in.
trait NumberRule {
    const EXPECTED: &'static str;
    fn holds(value: f64) -> bool;
}

struct Positive;

impl NumberRule for Positive {
    const EXPECTED: &'static str = "a finite number > 0";
    fn holds(value: f64) -> bool {
        value.is_finite() && value > 0.0
    }
}

struct NonNegative;

impl NumberRule for NonNegative {
    const EXPECTED: &'static str = "a finite number >= 0";
    fn holds(value: f64) -> bool {
        value.is_finite() && value >= 0.0
    }
}

struct Four;

impl NumberRule for Four {
    const EXPECTED: &'static str = "4 (T_BS is a 4x4 matrix)";
    fn holds(value: f64) -> bool {
        value == 4.0
    }
}

/// A YAML number that satisfies `R`. The rule runs inside the visitor, so
/// yaml_serde marks a violation with the number's own line and column.
struct Checked<R>(f64, PhantomData<R>);

impl<'de, R: NumberRule> Deserialize<'de> for Checked<R> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct NumberVisitor<R>(PhantomData<R>);

        impl<R: NumberRule> NumberVisitor<R> {
            fn check<E: de::Error>(
                self,
                value: f64,
                found: de::Unexpected<'_>,
            ) -> Result<Checked<R>, E> {
                if R::holds(value) {
                    Ok(Checked(value, PhantomData))
                } else {
                    Err(E::invalid_value(found, &self))
                }
            }
        }

        impl<R: NumberRule> Visitor<'_> for NumberVisitor<R> {
            type Value = Checked<R>;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(R::EXPECTED)
            }

            fn visit_f64<E: de::Error>(self, value: f64) -> Result<Self::Value, E> {
                self.check(value, de::Unexpected::Float(value))
            }

            fn visit_i64<E: de::Error>(self, value: i64) -> Result<Self::Value, E> {
                self.check(value as f64, de::Unexpected::Signed(value))
            }

            fn visit_u64<E: de::Error>(self, value: u64) -> Result<Self::Value, E> {
                self.check(value as f64, de::Unexpected::Unsigned(value))
            }
        }

        deserializer.deserialize_f64(NumberVisitor(PhantomData))
    }
}

/// A rule on a YAML list of numbers, giving its value.
trait SeqRule {
    type Output;
    const EXPECTED: &'static str;
    fn check(values: &[f64]) -> Result<Self::Output, String>;
}

struct RigidTransform;

impl SeqRule for RigidTransform {
    type Output = SE3;
    const EXPECTED: &'static str = "16 numbers, a row-major 4x4 rigid transform";
    fn check(values: &[f64]) -> Result<SE3, String> {
        rigid_transform_from_row_major(values)
    }
}

struct Intrinsics;

impl SeqRule for Intrinsics {
    type Output = [f64; 4];
    const EXPECTED: &'static str = "[fu, fv, cu, cv] in pixels";
    fn check(values: &[f64]) -> Result<[f64; 4], String> {
        check_intrinsics(values)
    }
}

struct Distortion;

impl SeqRule for Distortion {
    type Output = [f64; 4];
    const EXPECTED: &'static str = "[k1, k2, p1, p2]";
    fn check(values: &[f64]) -> Result<[f64; 4], String> {
        check_distortion(values)
    }
}

/// A YAML list of numbers that satisfies `R`; as with [`Checked`], the rule
/// runs inside the visitor so errors point at the list.
struct CheckedSeq<R: SeqRule>(R::Output);

impl<'de, R: SeqRule> Deserialize<'de> for CheckedSeq<R> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct SeqVisitor<R>(PhantomData<R>);

        impl<'de, R: SeqRule> Visitor<'de> for SeqVisitor<R> {
            type Value = CheckedSeq<R>;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(R::EXPECTED)
            }

            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut values = Vec::new();
                while let Some(value) = seq.next_element::<f64>()? {
                    values.push(value);
                }
                R::check(&values).map(CheckedSeq).map_err(de::Error::custom)
            }
        }

        deserializer.deserialize_seq(SeqVisitor(PhantomData))
    }
}

/// The rigid transform of a row-major 4x4 matrix: finite, last row exactly
/// `0 0 0 1`, and a proper rotation (orthonormal to
/// [`ORTHONORMAL_TOLERANCE`], determinant positive), whose nearest unit
/// quaternion is taken.
fn rigid_transform_from_row_major(values: &[f64]) -> Result<SE3, String> {
    let m: &[f64; 16] = values.try_into().map_err(|_| {
        format!(
            "has {} numbers, expected 16 (4 rows x 4 cols, row-major)",
            values.len()
        )
    })?;
    if let Some(value) = m.iter().find(|v| !v.is_finite()) {
        return Err(format!("holds {value}, expected finite numbers"));
    }
    if m[12..] != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!(
            "last row is {:?}, expected [0.0, 0.0, 0.0, 1.0]",
            &m[12..]
        ));
    }
    let rotation = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let orthonormality_error = (rotation.transpose() * rotation - Matrix3::identity()).amax();
    if orthonormality_error > ORTHONORMAL_TOLERANCE {
        return Err(format!(
            "the rotation block is not orthonormal: R^T R departs from I by {orthonormality_error:e}, tolerance {ORTHONORMAL_TOLERANCE:e}"
        ));
    }
    let determinant = rotation.determinant();
    if determinant <= 0.0 {
        return Err(format!(
            "the rotation block has determinant {determinant}, expected +1 (it is a reflection)"
        ));
    }
    let quaternion = SO3::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rotation));
    Ok(SE3::from_parts(
        Translation3::new(m[3], m[7], m[11]),
        SO3::new_normalize(quaternion.into_inner()),
    ))
}

fn check_intrinsics(values: &[f64]) -> Result<[f64; 4], String> {
    let intrinsics = four_finite(values)?;
    if !(intrinsics[0] > 0.0 && intrinsics[1] > 0.0) {
        return Err(format!(
            "focal lengths fu = {}, fv = {}, expected both > 0",
            intrinsics[0], intrinsics[1]
        ));
    }
    Ok(intrinsics)
}

fn check_distortion(values: &[f64]) -> Result<[f64; 4], String> {
    four_finite(values)
}

fn four_finite(values: &[f64]) -> Result<[f64; 4], String> {
    let four: [f64; 4] = values
        .try_into()
        .map_err(|_| format!("has {} numbers, expected 4", values.len()))?;
    match four.iter().find(|v| !v.is_finite()) {
        Some(value) => Err(format!("holds {value}, expected finite numbers")),
        None => Ok(four),
    }
}

/// A value a writer refuses, before the file is known.
struct Refused {
    key: &'static str,
    reason: String,
}

impl Refused {
    fn in_file(self, path: &Path) -> FormatError {
        FormatError::whole_file(
            path,
            FormatErrorKind::InvalidValue {
                key: self.key.to_owned(),
                reason: self.reason,
            },
        )
    }
}

fn refuse(key: &'static str) -> impl FnOnce(String) -> Refused {
    move |reason| Refused { key, reason }
}

fn checked_number<R: NumberRule>(key: &'static str, value: f64) -> Result<f64, Refused> {
    if R::holds(value) {
        Ok(value)
    } else {
        Err(Refused {
            key,
            reason: format!("{value:?} is not {}", R::EXPECTED),
        })
    }
}

/// `text` as a YAML scalar that reads back as the same string.
fn yaml_string(key: &'static str, text: &str) -> Result<String, Refused> {
    yaml_serde::to_string(text)
        .map(|yaml| yaml.trim_end_matches('\n').to_owned())
        .map_err(|e| Refused {
            key,
            reason: e.to_string(),
        })
}

/// `values` in shortest round-trip form, separated by `, `.
fn numbers(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|v| format!("{v:?}")).collect();
    items.join(", ")
}

/// `key: value`, padded so that the comment starts in column 41 as in the
/// EuRoC and Kalibr files.
fn commented(key: &str, value: &str, comment: &str) -> String {
    format!("{:<39} {comment}\n", format!("{key}: {value}"))
}

fn sensor_yaml_text(sensor: &SensorYaml) -> Result<String, Refused> {
    if let SensorDetails::Other { sensor_type } = &sensor.details
        && (sensor_type == IMU_SENSOR_TYPE || sensor_type == CAMERA_SENSOR_TYPE)
    {
        return Err(Refused {
            key: "sensor_type",
            reason: format!(
                "{sensor_type:?} needs its calibration; use SensorDetails::Imu or ::Camera"
            ),
        });
    }
    let mut text = String::from("# General sensor definitions.\n");
    text += &format!(
        "sensor_type: {}\n",
        yaml_string("sensor_type", sensor.sensor_type())?
    );
    text += &format!("comment: {}\n", yaml_string("comment", &sensor.comment)?);
    text += "\n# Sensor extrinsics wrt. the body-frame.\n";
    text += &t_bs_text(&sensor.body_from_sensor)?;
    let rate = sensor
        .rate_hz
        .map(|rate| checked_number::<Positive>("rate_hz", rate))
        .transpose()?
        .map(|rate| format!("rate_hz: {rate:?}\n"))
        .unwrap_or_default();
    match &sensor.details {
        SensorDetails::Imu(noise) => {
            text += &rate;
            text += "\n# inertial sensor noise model parameters (static)\n";
            text += &noise_text(noise, NoiseLayout::Euroc)?;
        }
        SensorDetails::Camera(camera) => {
            text += "\n# Camera specific definitions.\n";
            text += &rate;
            text += &camera_text(camera)?;
        }
        SensorDetails::Other { .. } => text += &rate,
    }
    Ok(text)
}

fn t_bs_text(body_from_sensor: &SE3) -> Result<String, Refused> {
    let matrix = body_from_sensor.to_homogeneous();
    let row_major: Vec<f64> = (0..16).map(|i| matrix[(i / 4, i % 4)]).collect();
    rigid_transform_from_row_major(&row_major).map_err(refuse("T_BS"))?;
    let rows: Vec<String> = row_major.chunks(4).map(numbers).collect();
    Ok(format!(
        "T_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\n",
        rows.join(",\n         ")
    ))
}

fn camera_text(camera: &CameraCalibration) -> Result<String, Refused> {
    let [width, height] = camera.resolution;
    if width == 0 || height == 0 {
        return Err(Refused {
            key: "resolution",
            reason: format!("[{width}, {height}] has a zero side"),
        });
    }
    let intrinsics = check_intrinsics(&camera.intrinsics).map_err(refuse("intrinsics"))?;
    let (model, coefficients) = match camera.distortion {
        Some(coefficients) => (
            "radial-tangential",
            check_distortion(&coefficients).map_err(refuse("distortion_coefficients"))?,
        ),
        None => ("none", [0.0; 4]),
    };
    Ok(format!(
        "resolution: [{width}, {height}]\n\
         camera_model: pinhole\n\
         intrinsics: [{}] #fu, fv, cu, cv\n\
         distortion_model: {model}\n\
         distortion_coefficients: [{}]\n",
        numbers(&intrinsics),
        numbers(&coefficients),
    ))
}

#[derive(Clone, Copy)]
enum NoiseLayout {
    /// Gyroscope first, as EuRoC's IMU `sensor.yaml`.
    Euroc,
    /// Accelerometer first, under `#Accelerometers` and `#Gyroscopes`
    /// headings, as Kalibr's example `imu.yaml`.
    Kalibr,
}

fn noise_text(noise: &ImuNoise, layout: NoiseLayout) -> Result<String, Refused> {
    let line = |key: &'static str, value: f64, comment: &str| {
        checked_number::<NonNegative>(key, value)
            .map(|v| commented(key, &format!("{v:?}"), comment))
    };
    let gyro_density = line(
        "gyroscope_noise_density",
        noise.gyro_noise_density,
        "# [ rad / s / sqrt(Hz) ]   ( gyro \"white noise\" )",
    )?;
    let gyro_walk = line(
        "gyroscope_random_walk",
        noise.gyro_random_walk,
        "# [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )",
    )?;
    let accel_density = line(
        "accelerometer_noise_density",
        noise.accel_noise_density,
        "# [ m / s^2 / sqrt(Hz) ]   ( accel \"white noise\" )",
    )?;
    let accel_walk = line(
        "accelerometer_random_walk",
        noise.accel_random_walk,
        "# [ m / s^3 / sqrt(Hz) ]   ( accel bias diffusion )",
    )?;
    Ok(match layout {
        NoiseLayout::Euroc => [gyro_density, gyro_walk, accel_density, accel_walk].concat(),
        NoiseLayout::Kalibr => format!(
            "#Accelerometers\n{accel_density}{accel_walk}\n#Gyroscopes\n{gyro_density}{gyro_walk}"
        ),
    })
}

fn kalibr_imu_yaml_text(imu: &KalibrImuYaml) -> Result<String, Refused> {
    let rate = checked_number::<Positive>("update_rate", imu.update_rate_hz)?;
    Ok(format!(
        "{}\n{}{}",
        noise_text(&imu.noise, NoiseLayout::Kalibr)?,
        commented("rostopic", "/imu0", "#the IMU ROS topic"),
        commented(
            "update_rate",
            &format!("{rate:?}"),
            "#Hz (for discretization of the values above)"
        ),
    ))
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix4, Vector3};
    use rand::RngExt;

    use super::*;
    use crate::formats::test_support::{
        Rng, TempDir, assert_error_at, random_pose, random_value, seeded_rng,
    };

    /// EuRoC MH_01_easy `mav0/cam0/sensor.yaml`, as shipped.
    const REAL_CAM0_YAML: &str = "# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,
         0.0, 0.0, 0.0, 1.0]

# Camera specific definitions.
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
";

    /// EuRoC MH_01_easy `mav0/imu0/sensor.yaml`, as shipped.
    const REAL_IMU0_YAML: &str = "#Default imu sensor yaml file
sensor_type: imu
comment: VI-Sensor IMU (ADIS16448)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.0,
         0.0, 1.0, 0.0, 0.0,
         0.0, 0.0, 1.0, 0.0,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 200

# inertial sensor noise model parameters (static)
gyroscope_noise_density: 1.6968e-04     # [ rad / s / sqrt(Hz) ]   ( gyro \"white noise\" )
gyroscope_random_walk: 1.9393e-05       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )
accelerometer_noise_density: 2.0000e-3  # [ m / s^2 / sqrt(Hz) ]   ( accel \"white noise\" )
accelerometer_random_walk: 3.0000e-3    # [ m / s^3 / sqrt(Hz) ].  ( accel bias diffusion )
";

    /// EuRoC MH_01_easy `mav0/state_groundtruth_estimate0/sensor.yaml`.
    const REAL_GROUNDTRUTH_YAML: &str = "# Sensor extrinsics wrt. the body-frame. This is the transformation of the
# tracking prima to the body frame.
sensor_type: visual-inertial
comment: The nonlinear least-squares batch solution over the Vicon pose and IMU measurements including time offset estimation. The orientation is only partly observable.
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.0,
         0.0, 1.0, 0.0, 0.0,
         0.0, 0.0, 1.0, 0.0,
         0.0, 0.0, 0.0, 1.0]
";

    /// A Kalibr `imu.yaml` as users write them, with extra keys.
    const REAL_KALIBR_YAML: &str = "#Accelerometers
accelerometer_noise_density: 1.86e-03   #Noise density (continuous-time)
accelerometer_random_walk:   4.33e-04   #Bias random walk

#Gyroscopes
gyroscope_noise_density:     1.87e-04   #Noise density (continuous-time)
gyroscope_random_walk:       2.66e-05   #Bias random walk

rostopic:                    /imu0      #the IMU ROS topic
update_rate:                 200.0      #Hz (for discretization of the values above)
time_offset: 0.0
";

    #[test]
    fn real_euroc_cam0_sensor_yaml_parses() {
        let dir = TempDir::new();
        let sensor = read_sensor_yaml(dir.write("sensor.yaml", REAL_CAM0_YAML))
            .expect("the real cam0 sensor.yaml parses");
        assert_eq!(sensor.sensor_type(), "camera");
        assert_eq!(sensor.comment, "VI-Sensor cam0 (MT9M034)");
        assert_eq!(sensor.rate_hz, Some(20.0));
        assert_eq!(
            sensor.details,
            SensorDetails::Camera(CameraCalibration {
                resolution: [752, 480],
                intrinsics: [458.654, 457.296, 367.215, 248.375],
                distortion: Some([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]),
            })
        );
        let expected = Matrix4::new(
            0.0148655429818,
            -0.999880929698,
            0.00414029679422,
            -0.0216401454975,
            0.999557249008,
            0.0149672133247,
            0.025715529948,
            -0.064676986768,
            -0.0257744366974,
            0.00375618835797,
            0.999660727178,
            0.00981073058949,
            0.0,
            0.0,
            0.0,
            1.0,
        );
        let body_from_cam0 = sensor.body_from_sensor;
        assert_eq!(
            body_from_cam0.translation.vector,
            Vector3::new(-0.0216401454975, -0.064676986768, 0.00981073058949)
        );
        assert!((body_from_cam0.to_homogeneous() - expected).amax() < 1e-9);
    }

    #[test]
    fn real_euroc_imu0_sensor_yaml_parses_to_the_default_noise() {
        let dir = TempDir::new();
        let sensor = read_sensor_yaml(dir.write("sensor.yaml", REAL_IMU0_YAML))
            .expect("the real imu0 sensor.yaml parses");
        assert_eq!(
            sensor,
            SensorYaml {
                comment: "VI-Sensor IMU (ADIS16448)".to_owned(),
                body_from_sensor: SE3::identity(),
                rate_hz: Some(200.0),
                details: SensorDetails::Imu(ImuNoise::default()),
            }
        );
    }

    #[test]
    fn real_euroc_groundtruth_sensor_yaml_parses_as_other() {
        let dir = TempDir::new();
        let sensor = read_sensor_yaml(dir.write("sensor.yaml", REAL_GROUNDTRUTH_YAML))
            .expect("the real ground-truth sensor.yaml parses");
        assert_eq!(sensor.sensor_type(), "visual-inertial");
        assert_eq!(sensor.rate_hz, None);
        assert_eq!(sensor.body_from_sensor, SE3::identity());
        assert!(sensor.comment.ends_with("only partly observable."));
    }

    #[test]
    fn real_kalibr_imu_yaml_parses_ignoring_extra_keys() {
        let dir = TempDir::new();
        let imu = read_kalibr_imu_yaml(dir.write("imu.yaml", REAL_KALIBR_YAML))
            .expect("a real Kalibr imu.yaml parses");
        assert_eq!(
            imu,
            KalibrImuYaml {
                noise: ImuNoise {
                    gyro_noise_density: 1.87e-4,
                    gyro_random_walk: 2.66e-5,
                    accel_noise_density: 1.86e-3,
                    accel_random_walk: 4.33e-4,
                },
                update_rate_hz: 200.0,
            }
        );
    }

    #[test]
    fn written_sensor_yaml_has_the_euroc_layout() {
        let dir = TempDir::new();
        let path = dir.path("sensor.yaml");
        let sensor = SensorYaml {
            comment: "VI-Sensor IMU (ADIS16448)".to_owned(),
            body_from_sensor: SE3::identity(),
            rate_hz: Some(200.0),
            details: SensorDetails::Imu(ImuNoise::default()),
        };
        write_sensor_yaml(&path, &sensor).expect("writes");
        let text = std::fs::read_to_string(&path).expect("reads back");
        assert_eq!(
            text,
            "# General sensor definitions.
sensor_type: imu
comment: VI-Sensor IMU (ADIS16448)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.0,
         0.0, 1.0, 0.0, 0.0,
         0.0, 0.0, 1.0, 0.0,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 200.0

# inertial sensor noise model parameters (static)
gyroscope_noise_density: 0.00016968     # [ rad / s / sqrt(Hz) ]   ( gyro \"white noise\" )
gyroscope_random_walk: 1.9393e-5        # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )
accelerometer_noise_density: 0.002      # [ m / s^2 / sqrt(Hz) ]   ( accel \"white noise\" )
accelerometer_random_walk: 0.003        # [ m / s^3 / sqrt(Hz) ]   ( accel bias diffusion )
"
        );
        assert_eq!(read_sensor_yaml(&path).expect("reads"), sensor);
    }

    #[test]
    fn written_camera_sensor_yaml_has_the_euroc_layout() {
        let dir = TempDir::new();
        let path = dir.path("sensor.yaml");
        let sensor = SensorYaml {
            comment: "VI-Sensor cam0 (MT9M034)".to_owned(),
            body_from_sensor: SE3::identity(),
            rate_hz: Some(20.0),
            details: SensorDetails::Camera(CameraCalibration {
                resolution: [752, 480],
                intrinsics: [458.654, 457.296, 367.215, 248.375],
                distortion: Some([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]),
            }),
        };
        write_sensor_yaml(&path, &sensor).expect("writes");
        assert_eq!(
            std::fs::read_to_string(&path).expect("reads back"),
            "# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.0,
         0.0, 1.0, 0.0, 0.0,
         0.0, 0.0, 1.0, 0.0,
         0.0, 0.0, 0.0, 1.0]

# Camera specific definitions.
rate_hz: 20.0
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-5]
"
        );
        assert_eq!(read_sensor_yaml(&path).expect("reads"), sensor);
    }

    #[test]
    fn written_kalibr_yaml_has_the_kalibr_layout() {
        let dir = TempDir::new();
        let path = dir.path("imu.yaml");
        let imu = KalibrImuYaml {
            noise: ImuNoise::default(),
            update_rate_hz: 200.0,
        };
        write_kalibr_imu_yaml(&path, &imu).expect("writes");
        assert_eq!(
            std::fs::read_to_string(&path).expect("reads back"),
            "#Accelerometers
accelerometer_noise_density: 0.002      # [ m / s^2 / sqrt(Hz) ]   ( accel \"white noise\" )
accelerometer_random_walk: 0.003        # [ m / s^3 / sqrt(Hz) ]   ( accel bias diffusion )

#Gyroscopes
gyroscope_noise_density: 0.00016968     # [ rad / s / sqrt(Hz) ]   ( gyro \"white noise\" )
gyroscope_random_walk: 1.9393e-5        # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )

rostopic: /imu0                         #the IMU ROS topic
update_rate: 200.0                      #Hz (for discretization of the values above)
"
        );
    }

    fn random_noise(rng: &mut Rng) -> ImuNoise {
        let mut non_negative = || random_value(rng).abs();
        ImuNoise {
            gyro_noise_density: non_negative(),
            gyro_random_walk: non_negative(),
            accel_noise_density: non_negative(),
            accel_random_walk: non_negative(),
        }
    }

    /// Text drawn from characters YAML treats specially, so that quoting is
    /// exercised.
    fn random_text(rng: &mut Rng) -> String {
        const CHARS: [&str; 24] = [
            "a", "Z", "0", " ", ":", "#", "-", "'", "\"", "\\", "\n", "\t", "[", "]", "{", "}",
            ",", "&", "*", "!", "|", ">", "%", "\u{b5}",
        ];
        let len = rng.random_range(0..12);
        (0..len)
            .map(|_| CHARS[rng.random_range(0..CHARS.len())])
            .collect()
    }

    /// Everything but the rotation must match bit for bit; the rotation
    /// passes through a matrix and matches to within a few ulps.
    fn assert_same_sensor(read: &SensorYaml, written: &SensorYaml) {
        let rotation_error = read
            .body_from_sensor
            .rotation
            .angle_to(&written.body_from_sensor.rotation);
        assert!(
            rotation_error < 1e-15,
            "rotation off by {rotation_error:e} rad"
        );
        assert_eq!(
            read.body_from_sensor.translation,
            written.body_from_sensor.translation
        );
        let mut read = read.clone();
        read.body_from_sensor.rotation = written.body_from_sensor.rotation;
        assert_eq!(&read, written);
    }

    #[test]
    fn sensor_yaml_round_trip_is_exact_up_to_rotation_ulps() {
        let mut rng = seeded_rng(21);
        let sensors: Vec<SensorYaml> = (0..300)
            .map(|i| SensorYaml {
                comment: random_text(&mut rng),
                body_from_sensor: random_pose(&mut rng),
                rate_hz: rng
                    .random_bool(0.8)
                    .then(|| random_value(&mut rng).abs())
                    .filter(|rate| *rate > 0.0),
                details: match i % 3 {
                    0 => SensorDetails::Imu(random_noise(&mut rng)),
                    1 => SensorDetails::Camera(CameraCalibration {
                        resolution: [rng.random_range(1..=u32::MAX), rng.random_range(1..=4096)],
                        intrinsics: [
                            rng.random_range(1e-3..1e4),
                            rng.random_range(1e-3..1e4),
                            random_value(&mut rng),
                            random_value(&mut rng),
                        ],
                        distortion: rng
                            .random_bool(0.8)
                            .then(|| [0; 4].map(|_| random_value(&mut rng))),
                    }),
                    _ => SensorDetails::Other {
                        sensor_type: format!("visual-inertial{}", random_text(&mut rng)),
                    },
                },
            })
            .collect();
        assert!(sensors.len() >= 300, "the property needs samples");
        let dir = TempDir::new();
        for (index, sensor) in sensors.iter().enumerate() {
            let path = dir.path(&format!("sensor{index}.yaml"));
            write_sensor_yaml(&path, sensor).unwrap_or_else(|e| panic!("{e}"));
            let read = read_sensor_yaml(&path).unwrap_or_else(|e| panic!("{e}"));
            assert_same_sensor(&read, sensor);
        }
    }

    #[test]
    fn kalibr_yaml_round_trip_is_bit_exact() {
        let mut rng = seeded_rng(22);
        let files: Vec<KalibrImuYaml> = (0..300)
            .map(|_| KalibrImuYaml {
                noise: random_noise(&mut rng),
                update_rate_hz: random_value(&mut rng).abs().max(f64::MIN_POSITIVE),
            })
            .collect();
        assert!(files.len() >= 300, "the property needs samples");
        let dir = TempDir::new();
        let path = dir.path("imu.yaml");
        for imu in &files {
            write_kalibr_imu_yaml(&path, imu).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(
                &read_kalibr_imu_yaml(&path).unwrap_or_else(|e| panic!("{e}")),
                imu
            );
        }
    }

    #[test]
    fn writers_refuse_values_the_reader_would_refuse() {
        let dir = TempDir::new();
        let path = dir.path("sensor.yaml");
        let good = SensorYaml {
            comment: String::new(),
            body_from_sensor: SE3::identity(),
            rate_hz: Some(20.0),
            details: SensorDetails::Camera(CameraCalibration {
                resolution: [752, 480],
                intrinsics: [458.654, 457.296, 367.215, 248.375],
                distortion: None,
            }),
        };
        write_sensor_yaml(&path, &good).expect("a good camera writes");
        assert_eq!(read_sensor_yaml(&path).expect("reads"), good);
        let camera = |calibration| SensorYaml {
            details: SensorDetails::Camera(calibration),
            ..good.clone()
        };
        let base = CameraCalibration {
            resolution: [752, 480],
            intrinsics: [458.654, 457.296, 367.215, 248.375],
            distortion: None,
        };
        let cases = [
            (
                "rate_hz",
                SensorYaml {
                    rate_hz: Some(0.0),
                    ..good.clone()
                },
            ),
            (
                "resolution",
                camera(CameraCalibration {
                    resolution: [0, 480],
                    ..base
                }),
            ),
            (
                "intrinsics",
                camera(CameraCalibration {
                    intrinsics: [-1.0, 1.0, 0.0, 0.0],
                    ..base
                }),
            ),
            (
                "distortion_coefficients",
                camera(CameraCalibration {
                    distortion: Some([f64::NAN, 0.0, 0.0, 0.0]),
                    ..base
                }),
            ),
            (
                "gyroscope_random_walk",
                SensorYaml {
                    details: SensorDetails::Imu(ImuNoise {
                        gyro_random_walk: -1e-5,
                        ..ImuNoise::default()
                    }),
                    ..good.clone()
                },
            ),
            (
                "sensor_type",
                SensorYaml {
                    details: SensorDetails::Other {
                        sensor_type: "imu".to_owned(),
                    },
                    ..good.clone()
                },
            ),
            (
                "T_BS",
                SensorYaml {
                    body_from_sensor: SE3::from_parts(
                        Translation3::new(f64::INFINITY, 0.0, 0.0),
                        SO3::identity(),
                    ),
                    ..good.clone()
                },
            ),
        ];
        for (key, sensor) in cases {
            let err = write_sensor_yaml(&path, &sensor).expect_err(key);
            let message = err.to_string();
            assert!(
                message.starts_with(&format!("{}: cannot write {key}: ", path.display())),
                "{message}"
            );
        }
        let imu = KalibrImuYaml {
            noise: ImuNoise::default(),
            update_rate_hz: f64::NAN,
        };
        let err = write_kalibr_imu_yaml(&path, &imu).expect_err("NaN rate");
        assert!(
            err.to_string().contains("cannot write update_rate"),
            "{err}"
        );
    }

    #[test]
    fn malformed_yaml_is_refused_with_file_line_and_key() {
        let t_bs = |data: &str| {
            format!(
                "sensor_type: visual-inertial\ncomment: test\nT_BS:\n  cols: 4\n  rows: 4\n  data: {data}\n"
            )
        };
        let cam0_with = |from: &str, to: &str| REAL_CAM0_YAML.replace(from, to);
        // (case, reader is Kalibr, text, line, column, text the message must contain)
        let cases: Vec<(&str, bool, String, usize, usize, &str)> = vec![
            (
                "missing noise key",
                false,
                REAL_IMU0_YAML.replace("gyroscope_random_walk: 1.9393e-05       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )\n", ""),
                2,
                1,
                "missing field `gyroscope_random_walk`",
            ),
            (
                "missing T_BS",
                false,
                "sensor_type: imu\ncomment: x\n".to_owned(),
                1,
                1,
                "missing field `T_BS`",
            ),
            (
                "T_BS with 12 numbers",
                false,
                t_bs("[1.0, 0.0, 0.0, 0.0,\n         0.0, 1.0, 0.0, 0.0,\n         0.0, 0.0, 1.0, 0.0]"),
                6,
                9,
                "T_BS.data: has 12 numbers, expected 16",
            ),
            (
                "T_BS rows 3",
                false,
                t_bs("[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]")
                    .replace("rows: 4", "rows: 3"),
                5,
                9,
                "T_BS.rows: invalid value: floating point `3.0`, expected 4",
            ),
            (
                "T_BS not a rotation",
                false,
                t_bs("[1.0, 0.1, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]"),
                6,
                9,
                "T_BS.data: the rotation block is not orthonormal",
            ),
            (
                "T_BS a reflection",
                false,
                t_bs("[-1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]"),
                6,
                9,
                "has determinant -1, expected +1",
            ),
            (
                "T_BS last row",
                false,
                t_bs("[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0]"),
                6,
                9,
                "last row is [0.0, 0.0, 1.0, 1.0], expected [0.0, 0.0, 0.0, 1.0]",
            ),
            (
                "bad YAML syntax",
                false,
                cam0_with("resolution: [752, 480]", "resolution: [752, 480"),
                17,
                13,
                "did not find expected ',' or ']'",
            ),
            (
                "camera model",
                false,
                cam0_with("camera_model: pinhole", "camera_model: omni"),
                17,
                15,
                "camera_model: unknown variant `omni`, expected `pinhole`",
            ),
            (
                "focal length",
                false,
                cam0_with("[458.654, 457.296,", "[0.0, 457.296,"),
                18,
                13,
                "intrinsics: focal lengths fu = 0, fv = 457.296, expected both > 0",
            ),
            (
                "text where a number belongs",
                false,
                cam0_with("rate_hz: 20", "rate_hz: fast"),
                15,
                10,
                "rate_hz: invalid type: string \"fast\", expected a finite number > 0",
            ),
            (
                "negative noise",
                true,
                REAL_KALIBR_YAML.replace("4.33e-04", "-4.33e-04"),
                3,
                30,
                "accelerometer_random_walk: invalid value: floating point `-0.000433`, expected a finite number >= 0",
            ),
            (
                "Kalibr missing update_rate",
                true,
                REAL_KALIBR_YAML.replace("update_rate:", "rate:"),
                2,
                1,
                "missing field `update_rate`",
            ),
            ("empty file", true, String::new(), 1, 1, "missing field"),
            (
                "T_BS not a mapping",
                false,
                "sensor_type: imu\nT_BS: 5\n".to_owned(),
                2,
                7,
                "T_BS: invalid type: integer `5`, expected a mapping with cols, rows and data",
            ),
            (
                "not a mapping at all",
                false,
                "- sensor_type\n- imu\n".to_owned(),
                1,
                1,
                "invalid type: sequence, expected a mapping of sensor.yaml keys",
            ),
        ];
        assert!(cases.len() >= 12, "the table needs cases");
        let dir = TempDir::new();
        for (index, (case, kalibr, text, line, column, message)) in cases.into_iter().enumerate() {
            let path = dir.write(&format!("case{index}.yaml"), &text);
            let err = if kalibr {
                read_kalibr_imu_yaml(&path).map(drop)
            } else {
                read_sensor_yaml(&path).map(drop)
            }
            .expect_err(case);
            assert_error_at(&err, &path, line);
            assert_eq!(err.column(), Some(column), "{case}: {err}");
            assert!(err.to_string().contains(message), "{case}: {err}");
            let repeated = format!(" at line {line} column {column}");
            assert!(
                !err.to_string().contains(&repeated),
                "{case}: location given twice: {err}"
            );
        }
    }
}
