//! A MUSE training dataset on disk: flights of [`FrameRecord`]s as
//! safetensors files (which open in Python with `safetensors.numpy.load_file`
//! or `safetensors.torch.load_file`) and a JSON manifest.
//!
//! ```text
//! DS/manifest.json                 Manifest: format, version, feature layout, flights
//! DS/flights/<name>.safetensors    one file per flight, F frames, tensors below
//! ```
//!
//! | tensor | dtype | shape | content |
//! | --- | --- | --- | --- |
//! | `timestamps_ns` | I64 | `[F]` | frame times, ns, strictly increasing |
//! | `vio_pose` | F64 | `[F, 7]` | the VIO's `world_from_body`: `tx ty tz` (m), `qx qy qz qw` |
//! | `vio_covariance` | F64 | `[F, 6, 6]` | the VIO's pose-error covariance, MUSE convention, `[rho; phi]` (m, rad), row-major |
//! | `true_pose` | F64 | `[F, 7]` | ground-truth `world_from_body`, as `vio_pose` |
//! | `image_statistics` | F32 | `[F, 16]` | [`crate::network::image_statistics`], in its documented order |
//! | `imu` | F32 | `[F, 10, 7]` | IMU slots since the previous frame: gyro xyz (rad/s), accel xyz (m/s^2), validity |
//! | `image_features` | F32 | `[F, 128]` | the frozen keypoint encoder's features ([`crate::network::encoders::keypoint`]) |
//! | `imu_features` | F32 | `[F, 128]` | the frozen inertial encoder's features ([`crate::network::encoders::inertial`]) |
//! | `fault_active` | U8 | `[F]` | 1 when a fault is active at the frame, else 0 |
//!
//! A dataset is written atomically ([`write_dataset`]: into the hidden
//! sibling folder `.NAME.muse-partial`, renamed into place when complete,
//! by [`muse_core::formats::atomic::StagingDir`]) and read back bit for
//! bit ([`read_dataset`]), which checks the manifest's format, version and
//! feature layout against this code's, and every tensor's presence, dtype
//! and shape, naming the file and the tensor of any problem.

use std::collections::HashSet;
use std::fs;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix6, Quaternion, Translation3, UnitQuaternion, Vector4};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use crate::network::encoders::inertial::INERTIAL_FEATURE_DIM;
use crate::network::encoders::keypoint::KEYPOINT_FEATURE_DIM;
use crate::network::image_statistics::IMAGE_STATISTICS_NAMES;
use crate::records::flight::{
    FlightRecord, FrameRecord, IMAGE_STATISTICS_DIM, IMU_CHANNELS, IMU_SAMPLES_PER_FRAME,
};
use muse_core::formats::atomic::{AtomicWriteError, StagingDir};
use muse_core::lie::SE3;

/// The `format` of a manifest.
pub const DATASET_FORMAT: &str = "muse-flight-dataset";

/// Version of the layout this code writes and reads; bumped on any change
/// of the tensors or of the feature layout's meaning.
pub const DATASET_FORMAT_VERSION: u32 = 2;

/// The manifest's file name inside a dataset folder.
pub const MANIFEST_FILE: &str = "manifest.json";

/// The folder of the flight files inside a dataset folder.
pub const FLIGHTS_DIR: &str = "flights";

/// Names of the 7 pose values of `vio_pose` and `true_pose`.
pub const POSE_LAYOUT: [&str; 7] = ["tx", "ty", "tz", "qx", "qy", "qz", "qw"];

/// Names of the 6 tangent coordinates the covariances are over.
pub const COVARIANCE_TANGENT: [&str; 6] = ["rho_x", "rho_y", "rho_z", "phi_x", "phi_y", "phi_z"];

/// Names of the [`IMU_CHANNELS`] channels of an IMU slot.
pub const IMU_CHANNEL_NAMES: [&str; IMU_CHANNELS] = [
    "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z", "validity",
];

/// A quaternion in a file may differ from unit norm by this much (rounding
/// in another writer); more is an error.
const UNIT_NORM_TOLERANCE: f64 = 1e-6;

/// `DS/manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`DATASET_FORMAT`].
    pub format: String,
    /// [`DATASET_FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// The sizes and orders of the per-frame features.
    pub features: FeatureLayout,
    /// The identity of the frozen encoders that made `image_features` and
    /// `imu_features` ([`crate::network::encoders::FeatureEncoders::identity`]).
    pub encoders: String,
    /// The flights, in the order they were given to [`write_dataset`].
    pub flights: Vec<FlightEntry>,
}

/// The per-frame feature layout the dataset was written with; a reader
/// refuses a dataset whose layout differs from its own
/// ([`FeatureLayout::current`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureLayout {
    /// Order of the 7 values of a pose ([`POSE_LAYOUT`]).
    pub pose: Vec<String>,
    /// Order of the covariances' tangent ([`COVARIANCE_TANGENT`]).
    pub covariance_tangent: Vec<String>,
    /// [`IMAGE_STATISTICS_DIM`].
    pub image_statistics_dim: usize,
    /// Names of the image statistics ([`IMAGE_STATISTICS_NAMES`]).
    pub image_statistics: Vec<String>,
    /// [`IMU_SAMPLES_PER_FRAME`].
    pub imu_samples_per_frame: usize,
    /// [`IMU_CHANNELS`].
    pub imu_channels: usize,
    /// Names of the IMU channels ([`IMU_CHANNEL_NAMES`]).
    pub imu_channel_names: Vec<String>,
    /// [`KEYPOINT_FEATURE_DIM`].
    pub image_features_dim: usize,
    /// [`INERTIAL_FEATURE_DIM`].
    pub imu_features_dim: usize,
}

impl FeatureLayout {
    /// The layout of this code.
    pub fn current() -> Self {
        let strings = |names: &[&str]| names.iter().map(|n| n.to_string()).collect();
        Self {
            pose: strings(&POSE_LAYOUT),
            covariance_tangent: strings(&COVARIANCE_TANGENT),
            image_statistics_dim: IMAGE_STATISTICS_DIM,
            image_statistics: strings(&IMAGE_STATISTICS_NAMES),
            imu_samples_per_frame: IMU_SAMPLES_PER_FRAME,
            imu_channels: IMU_CHANNELS,
            imu_channel_names: strings(&IMU_CHANNEL_NAMES),
            image_features_dim: KEYPOINT_FEATURE_DIM,
            imu_features_dim: INERTIAL_FEATURE_DIM,
        }
    }

    /// The first field in which `self` differs from `other`, with both
    /// values as JSON text.
    fn first_difference(&self, other: &Self) -> Option<(String, String, String)> {
        let (ours, theirs) = (
            serde_json::to_value(self).ok()?,
            serde_json::to_value(other).ok()?,
        );
        let (ours, theirs) = (ours.as_object()?, theirs.as_object()?);
        ours.iter().find_map(|(field, value)| {
            let other_value = theirs.get(field)?;
            (value != other_value)
                .then(|| (field.clone(), value.to_string(), other_value.to_string()))
        })
    }
}

/// One flight of a [`Manifest`]; its tensors are in
/// `flights/<name>.safetensors`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightEntry {
    /// [`FlightRecord::name`], unique within the dataset.
    pub name: String,
    /// Frames `F` in the flight's file.
    pub frames: usize,
    /// Time from the first to the last frame, s (0 with fewer than 2
    /// frames).
    pub duration_s: f64,
    /// Fraction of the frames with a fault active, in `[0, 1]` (0 without
    /// frames).
    pub fault_fraction: f64,
}

impl FlightEntry {
    /// The summary of `flight`.
    pub fn of(flight: &FlightRecord) -> Self {
        let frames = &flight.frames;
        let duration_ns = match (frames.first(), frames.last()) {
            (Some(first), Some(last)) => last.timestamp_ns - first.timestamp_ns,
            _ => 0,
        };
        let faulty = frames.iter().filter(|f| f.fault_active).count();
        Self {
            name: flight.name.clone(),
            frames: frames.len(),
            duration_s: duration_ns as f64 * 1e-9,
            fault_fraction: if frames.is_empty() {
                0.0
            } else {
                faulty as f64 / frames.len() as f64
            },
        }
    }
}

/// Errors of writing or reading a dataset; each names the file (and the
/// tensor or field) it is about.
#[derive(Debug, thiserror::Error)]
pub enum DatasetFileError {
    /// The operating system refused a file operation.
    #[error("{path}: cannot {action}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What was attempted ("read", "create", ...).
        action: &'static str,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The manifest is not valid JSON of the expected shape.
    #[error("{path}: invalid manifest: {source}")]
    Manifest {
        /// The manifest file.
        path: PathBuf,
        /// The parser's error, with line and column.
        source: serde_json::Error,
    },
    /// The manifest is another kind of file.
    #[error("{path}: format {found:?}, expected {DATASET_FORMAT:?}")]
    WrongFormat {
        /// The manifest file.
        path: PathBuf,
        /// Its `format`.
        found: String,
    },
    /// The dataset was written by another version of the layout.
    #[error("{path}: format_version {found}, this code reads version {expected}")]
    WrongVersion {
        /// The manifest file.
        path: PathBuf,
        /// Its `format_version`.
        found: u32,
        /// [`DATASET_FORMAT_VERSION`].
        expected: u32,
    },
    /// The manifest's feature layout differs from this code's.
    #[error("{path}: features.{field} is {found}, this code has {expected}")]
    WrongFeatureLayout {
        /// The manifest file.
        path: PathBuf,
        /// The first field that differs.
        field: String,
        /// Its value in the manifest, JSON.
        found: String,
        /// This code's value, JSON.
        expected: String,
    },
    /// A flight file is not a safetensors file.
    #[error("{path}: not a safetensors file: {message}")]
    Safetensors {
        /// The flight file.
        path: PathBuf,
        /// The safetensors crate's error.
        message: String,
    },
    /// A tensor is missing from a flight file.
    #[error("{path}: no tensor {tensor}")]
    MissingTensor {
        /// The flight file.
        path: PathBuf,
        /// The tensor's name.
        tensor: &'static str,
    },
    /// A flight file holds a tensor this layout does not have.
    #[error("{path}: unexpected tensor {tensor} (this layout has {})", TENSOR_NAMES.join(", "))]
    UnexpectedTensor {
        /// The flight file.
        path: PathBuf,
        /// The tensor's name.
        tensor: String,
    },
    /// A tensor has the wrong element type.
    #[error("{path}: tensor {tensor} has dtype {found}, expected {expected}")]
    WrongDtype {
        /// The flight file.
        path: PathBuf,
        /// The tensor's name.
        tensor: &'static str,
        /// Its dtype.
        found: String,
        /// The layout's dtype.
        expected: String,
    },
    /// A tensor has the wrong shape (the frame count is the manifest's).
    #[error("{path}: tensor {tensor} has shape {found:?}, expected {expected:?}")]
    WrongShape {
        /// The flight file.
        path: PathBuf,
        /// The tensor's name.
        tensor: &'static str,
        /// Its shape.
        found: Vec<usize>,
        /// The shape the manifest and the layout give.
        expected: Vec<usize>,
    },
    /// A value of a tensor is out of its range.
    #[error("{path}: tensor {tensor}, frame {frame}: {reason}")]
    BadValue {
        /// The flight file.
        path: PathBuf,
        /// The tensor's name.
        tensor: &'static str,
        /// The 0-based frame index.
        frame: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// Two flights share a name.
    #[error("{path}: two flights are named {name:?}")]
    DuplicateFlight {
        /// The dataset folder or its manifest.
        path: PathBuf,
        /// The name.
        name: String,
    },
    /// A flight name cannot be a file name.
    #[error("{path}: flight name {name:?} {reason}")]
    BadFlightName {
        /// The dataset folder or its manifest.
        path: PathBuf,
        /// The name.
        name: String,
        /// Why it is refused.
        reason: &'static str,
    },
    /// The output path holds something other than a dataset.
    #[error(
        "{0}: exists and is not an empty folder or a MUSE dataset (no {MANIFEST_FILE} of format {DATASET_FORMAT:?}); refusing to replace it"
    )]
    NotADataset(PathBuf),
    /// The hidden staging folder could not be created or moved into place
    /// (the output path has no folder name, such as `..`, or the operating
    /// system refused); the error names the folder.
    #[error(transparent)]
    Staging(#[from] AtomicWriteError),
}

/// One tensor of the layout: its name, element type and per-frame shape.
struct TensorSpec {
    name: &'static str,
    dtype: Dtype,
    frame_shape: &'static [usize],
}

const TIMESTAMPS: TensorSpec = TensorSpec {
    name: "timestamps_ns",
    dtype: Dtype::I64,
    frame_shape: &[],
};
const VIO_POSE: TensorSpec = TensorSpec {
    name: "vio_pose",
    dtype: Dtype::F64,
    frame_shape: &[7],
};
const VIO_COVARIANCE: TensorSpec = TensorSpec {
    name: "vio_covariance",
    dtype: Dtype::F64,
    frame_shape: &[6, 6],
};
const TRUE_POSE: TensorSpec = TensorSpec {
    name: "true_pose",
    dtype: Dtype::F64,
    frame_shape: &[7],
};
const IMAGE_STATISTICS: TensorSpec = TensorSpec {
    name: "image_statistics",
    dtype: Dtype::F32,
    frame_shape: &[IMAGE_STATISTICS_DIM],
};
const IMU: TensorSpec = TensorSpec {
    name: "imu",
    dtype: Dtype::F32,
    frame_shape: &[IMU_SAMPLES_PER_FRAME, IMU_CHANNELS],
};
const IMAGE_FEATURES: TensorSpec = TensorSpec {
    name: "image_features",
    dtype: Dtype::F32,
    frame_shape: &[KEYPOINT_FEATURE_DIM],
};
const IMU_FEATURES: TensorSpec = TensorSpec {
    name: "imu_features",
    dtype: Dtype::F32,
    frame_shape: &[INERTIAL_FEATURE_DIM],
};
const FAULT_ACTIVE: TensorSpec = TensorSpec {
    name: "fault_active",
    dtype: Dtype::U8,
    frame_shape: &[],
};

const TENSOR_NAMES: [&str; 9] = [
    TIMESTAMPS.name,
    VIO_POSE.name,
    VIO_COVARIANCE.name,
    TRUE_POSE.name,
    IMAGE_STATISTICS.name,
    IMU.name,
    IMAGE_FEATURES.name,
    IMU_FEATURES.name,
    FAULT_ACTIVE.name,
];

impl TensorSpec {
    /// The full shape for `frames` frames.
    fn shape(&self, frames: usize) -> Vec<usize> {
        std::iter::once(frames)
            .chain(self.frame_shape.iter().copied())
            .collect()
    }
}

/// Writes `flights` as a dataset at `dir` (see the module docs) and returns
/// its manifest. The dataset is written into a hidden sibling folder and
/// renamed into place when complete, replacing a dataset already at `dir`;
/// anything else at `dir` but an empty folder is refused, as are two flights
/// of the same name and names that cannot be file names.
pub fn write_dataset(
    dir: &Path,
    flights: &[FlightRecord],
    encoders: &str,
) -> Result<Manifest, DatasetFileError> {
    check_flight_names(dir, flights.iter().map(|f| f.name.as_str()))?;
    check_replaceable(dir)?;
    let staging = StagingDir::create(dir)?;
    let flights_dir = staging.path().join(FLIGHTS_DIR);
    fs::create_dir(&flights_dir).map_err(io_error(&flights_dir, "create"))?;
    for flight in flights {
        let path = flights_dir.join(flight_file_name(&flight.name));
        let bytes = encode_flight(&flight.frames).map_err(|e| DatasetFileError::Safetensors {
            path: path.clone(),
            message: e.to_string(),
        })?;
        fs::write(&path, bytes).map_err(io_error(&path, "write"))?;
    }
    let manifest = Manifest {
        format: DATASET_FORMAT.to_string(),
        format_version: DATASET_FORMAT_VERSION,
        features: FeatureLayout::current(),
        encoders: encoders.to_string(),
        flights: flights.iter().map(FlightEntry::of).collect(),
    };
    let manifest_path = staging.path().join(MANIFEST_FILE);
    let mut text =
        serde_json::to_string_pretty(&manifest).map_err(|source| DatasetFileError::Manifest {
            path: manifest_path.clone(),
            source,
        })?;
    text.push('\n');
    fs::write(&manifest_path, text).map_err(io_error(&manifest_path, "write"))?;
    staging.commit()?;
    Ok(manifest)
}

/// Reads and checks `dir/manifest.json`: its format, version and feature
/// layout must be this code's, and its flight names unique file names.
pub fn read_manifest(dir: &Path) -> Result<Manifest, DatasetFileError> {
    let path = dir.join(MANIFEST_FILE);
    let text = fs::read_to_string(&path).map_err(io_error(&path, "read"))?;
    // The format and version first, so that another kind of file or a
    // later layout is named as such rather than as a missing field.
    let header: serde_json::Value =
        serde_json::from_str(&text).map_err(|source| DatasetFileError::Manifest {
            path: path.clone(),
            source,
        })?;
    let format = header.get("format").and_then(|f| f.as_str()).unwrap_or("");
    if format != DATASET_FORMAT {
        return Err(DatasetFileError::WrongFormat {
            path,
            found: format.to_string(),
        });
    }
    if let Some(found) = header.get("format_version").and_then(|v| v.as_u64())
        && found != u64::from(DATASET_FORMAT_VERSION)
    {
        return Err(DatasetFileError::WrongVersion {
            path,
            found: u32::try_from(found).unwrap_or(u32::MAX),
            expected: DATASET_FORMAT_VERSION,
        });
    }
    let manifest: Manifest =
        serde_json::from_str(&text).map_err(|source| DatasetFileError::Manifest {
            path: path.clone(),
            source,
        })?;
    if let Some((field, found, expected)) = manifest
        .features
        .first_difference(&FeatureLayout::current())
    {
        return Err(DatasetFileError::WrongFeatureLayout {
            path,
            field,
            found,
            expected,
        });
    }
    check_flight_names(&path, manifest.flights.iter().map(|f| f.name.as_str()))?;
    Ok(manifest)
}

/// Reads the dataset at `dir`: every flight of its manifest, in order, bit
/// for bit as [`write_dataset`] was given them.
pub fn read_dataset(dir: &Path) -> Result<Vec<FlightRecord>, DatasetFileError> {
    let manifest = read_manifest(dir)?;
    manifest
        .flights
        .iter()
        .map(|entry| {
            let path = dir.join(FLIGHTS_DIR).join(flight_file_name(&entry.name));
            let bytes = fs::read(&path).map_err(io_error(&path, "read"))?;
            Ok(FlightRecord {
                name: entry.name.clone(),
                frames: decode_flight(&bytes, entry.frames, &path)?,
            })
        })
        .collect()
}

fn flight_file_name(name: &str) -> String {
    format!("{name}.safetensors")
}

fn io_error(path: &Path, action: &'static str) -> impl FnOnce(std::io::Error) -> DatasetFileError {
    let path = path.to_path_buf();
    move |source| DatasetFileError::Io {
        path,
        action,
        source,
    }
}

/// Refuses duplicate names and names that are not plain file names.
fn check_flight_names<'a>(
    path: &Path,
    names: impl Iterator<Item = &'a str>,
) -> Result<(), DatasetFileError> {
    let mut seen = HashSet::new();
    for name in names {
        let reason = if name.is_empty() {
            Some("is empty")
        } else if name.starts_with('.') {
            Some("starts with `.` (hidden, or a path component)")
        } else if name
            .chars()
            .any(|c| c == '/' || c == '\\' || c.is_control())
        {
            Some("holds a path separator or a control character")
        } else {
            None
        };
        if let Some(reason) = reason {
            return Err(DatasetFileError::BadFlightName {
                path: path.to_path_buf(),
                name: name.to_string(),
                reason,
            });
        }
        if !seen.insert(name) {
            return Err(DatasetFileError::DuplicateFlight {
                path: path.to_path_buf(),
                name: name.to_string(),
            });
        }
    }
    Ok(())
}

/// Whether `dir` may be replaced: absent, an empty folder, or a dataset.
fn check_replaceable(dir: &Path) -> Result<(), DatasetFileError> {
    if !dir.exists() {
        return Ok(());
    }
    let not_a_dataset = || DatasetFileError::NotADataset(dir.to_path_buf());
    if !dir.is_dir() {
        return Err(not_a_dataset());
    }
    let mut entries = fs::read_dir(dir).map_err(io_error(dir, "list"))?;
    if entries.next().is_none() {
        return Ok(());
    }
    let is_dataset = fs::read_to_string(dir.join(MANIFEST_FILE))
        .ok()
        .and_then(|text| serde_json::from_str::<serde_json::Value>(&text).ok())
        .is_some_and(|manifest| {
            manifest.get("format").and_then(|f| f.as_str()) == Some(DATASET_FORMAT)
        });
    if is_dataset {
        Ok(())
    } else {
        Err(not_a_dataset())
    }
}

/// A tensor being written: little-endian bytes, row-major.
struct OwnedTensor {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl safetensors::View for &OwnedTensor {
    fn dtype(&self) -> Dtype {
        self.dtype
    }

    fn shape(&self) -> &[usize] {
        &self.shape
    }

    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        (&self.bytes[..]).into()
    }

    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// `[tx ty tz qx qy qz qw]` of a pose.
fn pose_values(pose: &SE3) -> [f64; 7] {
    let t = pose.translation.vector;
    let q = pose.rotation.coords;
    [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
}

/// The row-major values of a covariance.
fn covariance_values(covariance: &Matrix6<f64>) -> impl Iterator<Item = f64> + '_ {
    (0..6).flat_map(move |r| (0..6).map(move |c| covariance[(r, c)]))
}

/// The safetensors file of one flight.
fn encode_flight(frames: &[FrameRecord]) -> Result<Vec<u8>, safetensors::SafeTensorError> {
    fn tensor<T, const N: usize>(
        spec: &TensorSpec,
        frames: &[FrameRecord],
        values: impl Fn(&FrameRecord) -> Vec<T>,
        to_bytes: impl Fn(T) -> [u8; N],
    ) -> (&'static str, OwnedTensor) {
        let bytes = frames
            .iter()
            .flat_map(|f| values(f).into_iter().flat_map(&to_bytes))
            .collect();
        let tensor = OwnedTensor {
            dtype: spec.dtype,
            shape: spec.shape(frames.len()),
            bytes,
        };
        (spec.name, tensor)
    }
    let tensors = [
        tensor(
            &TIMESTAMPS,
            frames,
            |f| vec![f.timestamp_ns],
            i64::to_le_bytes,
        ),
        tensor(
            &VIO_POSE,
            frames,
            |f| pose_values(&f.world_from_body_vio).to_vec(),
            f64::to_le_bytes,
        ),
        tensor(
            &VIO_COVARIANCE,
            frames,
            |f| covariance_values(&f.vio_covariance).collect(),
            f64::to_le_bytes,
        ),
        tensor(
            &TRUE_POSE,
            frames,
            |f| pose_values(&f.world_from_body_true).to_vec(),
            f64::to_le_bytes,
        ),
        tensor(
            &IMAGE_STATISTICS,
            frames,
            |f| f.image_statistics.to_vec(),
            f32::to_le_bytes,
        ),
        tensor(&IMU, frames, |f| f.imu.concat(), f32::to_le_bytes),
        tensor(
            &IMAGE_FEATURES,
            frames,
            |f| f.image_features.to_vec(),
            f32::to_le_bytes,
        ),
        tensor(
            &IMU_FEATURES,
            frames,
            |f| f.imu_features.to_vec(),
            f32::to_le_bytes,
        ),
        tensor(
            &FAULT_ACTIVE,
            frames,
            |f| vec![u8::from(f.fault_active)],
            u8::to_le_bytes,
        ),
    ];
    safetensors::serialize(tensors.iter().map(|(name, t)| (*name, t)), None)
}

/// The tensors of one flight file, checked against the layout.
struct FlightTensors<'a> {
    file: SafeTensors<'a>,
    frames: usize,
    path: &'a Path,
}

impl<'a> FlightTensors<'a> {
    fn open(bytes: &'a [u8], frames: usize, path: &'a Path) -> Result<Self, DatasetFileError> {
        let file = SafeTensors::deserialize(bytes).map_err(|e| DatasetFileError::Safetensors {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        if let Some(extra) = file.names().into_iter().find(|n| !TENSOR_NAMES.contains(n)) {
            return Err(DatasetFileError::UnexpectedTensor {
                path: path.to_path_buf(),
                tensor: extra.to_string(),
            });
        }
        Ok(Self { file, frames, path })
    }

    /// Tensor `spec`, after checking its dtype and shape.
    fn view(&self, spec: &TensorSpec) -> Result<TensorView<'a>, DatasetFileError> {
        let path = || self.path.to_path_buf();
        let view = self
            .file
            .tensor(spec.name)
            .map_err(|_| DatasetFileError::MissingTensor {
                path: path(),
                tensor: spec.name,
            })?;
        if view.dtype() != spec.dtype {
            return Err(DatasetFileError::WrongDtype {
                path: path(),
                tensor: spec.name,
                found: format!("{:?}", view.dtype()),
                expected: format!("{:?}", spec.dtype),
            });
        }
        let expected = spec.shape(self.frames);
        if view.shape() != expected {
            return Err(DatasetFileError::WrongShape {
                path: path(),
                tensor: spec.name,
                found: view.shape().to_vec(),
                expected,
            });
        }
        Ok(view)
    }

    /// The values of tensor `spec` frame by frame, each element decoded
    /// from its `N` little-endian bytes.
    fn frame_values<T, const N: usize>(
        &self,
        spec: &TensorSpec,
        from_bytes: fn([u8; N]) -> T,
    ) -> Result<Vec<Vec<T>>, DatasetFileError> {
        let view = self.view(spec)?;
        let frame_bytes = spec.frame_shape.iter().product::<usize>() * N;
        let element = |bytes: &[u8]| {
            let mut array = [0; N];
            array.copy_from_slice(bytes);
            from_bytes(array)
        };
        Ok(view
            .data()
            .chunks_exact(frame_bytes)
            .map(|frame| frame.chunks_exact(N).map(element).collect())
            .collect())
    }

    fn bad_value(&self, spec: &TensorSpec, frame: usize, reason: &'static str) -> DatasetFileError {
        DatasetFileError::BadValue {
            path: self.path.to_path_buf(),
            tensor: spec.name,
            frame,
            reason,
        }
    }

    fn timestamps(&self) -> Result<Vec<i64>, DatasetFileError> {
        let values: Vec<i64> = self
            .frame_values(&TIMESTAMPS, i64::from_le_bytes)?
            .into_iter()
            .flatten()
            .collect();
        match values.windows(2).position(|pair| pair[1] <= pair[0]) {
            Some(i) => {
                Err(self.bad_value(&TIMESTAMPS, i + 1, "not after the previous frame's time"))
            }
            None => Ok(values),
        }
    }

    fn poses(&self, spec: &TensorSpec) -> Result<Vec<SE3>, DatasetFileError> {
        let rows = self.frame_values(spec, f64::from_le_bytes)?;
        rows.iter()
            .enumerate()
            .map(|(frame, v)| {
                if v.iter().any(|x| !x.is_finite()) {
                    return Err(self.bad_value(spec, frame, "a non-finite pose value"));
                }
                let q = Quaternion::from(Vector4::new(v[3], v[4], v[5], v[6]));
                if (q.norm() - 1.0).abs() > UNIT_NORM_TOLERANCE {
                    return Err(self.bad_value(spec, frame, "the quaternion is not of unit norm"));
                }
                Ok(SE3::from_parts(
                    Translation3::new(v[0], v[1], v[2]),
                    UnitQuaternion::new_unchecked(q),
                ))
            })
            .collect()
    }

    fn covariances(&self) -> Result<Vec<Matrix6<f64>>, DatasetFileError> {
        let rows = self.frame_values(&VIO_COVARIANCE, f64::from_le_bytes)?;
        rows.iter()
            .enumerate()
            .map(|(frame, v)| {
                if v.iter().any(|x| !x.is_finite()) {
                    return Err(self.bad_value(
                        &VIO_COVARIANCE,
                        frame,
                        "a non-finite covariance value",
                    ));
                }
                Ok(Matrix6::from_row_slice(v))
            })
            .collect()
    }

    /// The rows of an F32 tensor of `N` values per frame.
    fn rows<const N: usize>(&self, spec: &TensorSpec) -> Result<Vec<[f32; N]>, DatasetFileError> {
        let rows = self.frame_values(spec, f32::from_le_bytes)?;
        Ok(rows.iter().map(|v| std::array::from_fn(|i| v[i])).collect())
    }

    fn imu(&self) -> Result<Vec<[[f32; IMU_CHANNELS]; IMU_SAMPLES_PER_FRAME]>, DatasetFileError> {
        let rows = self.frame_values(&IMU, f32::from_le_bytes)?;
        Ok(rows
            .iter()
            .map(|v| std::array::from_fn(|k| std::array::from_fn(|c| v[k * IMU_CHANNELS + c])))
            .collect())
    }

    fn fault_flags(&self) -> Result<Vec<bool>, DatasetFileError> {
        let values = self.frame_values(&FAULT_ACTIVE, u8::from_le_bytes)?;
        values
            .into_iter()
            .flatten()
            .enumerate()
            .map(|(frame, flag)| match flag {
                0 => Ok(false),
                1 => Ok(true),
                _ => Err(self.bad_value(&FAULT_ACTIVE, frame, "a flag other than 0 or 1")),
            })
            .collect()
    }
}

/// The frames of one flight file, `frames` of them (the manifest's count).
fn decode_flight(
    bytes: &[u8],
    frames: usize,
    path: &Path,
) -> Result<Vec<FrameRecord>, DatasetFileError> {
    let file = FlightTensors::open(bytes, frames, path)?;
    let timestamps = file.timestamps()?;
    let vio_poses = file.poses(&VIO_POSE)?;
    let covariances = file.covariances()?;
    let true_poses = file.poses(&TRUE_POSE)?;
    let statistics = file.rows::<IMAGE_STATISTICS_DIM>(&IMAGE_STATISTICS)?;
    let imu = file.imu()?;
    let image_features = file.rows::<KEYPOINT_FEATURE_DIM>(&IMAGE_FEATURES)?;
    let imu_features = file.rows::<INERTIAL_FEATURE_DIM>(&IMU_FEATURES)?;
    let faults = file.fault_flags()?;
    Ok((0..frames)
        .map(|i| FrameRecord {
            timestamp_ns: timestamps[i],
            world_from_body_vio: vio_poses[i],
            vio_covariance: covariances[i],
            world_from_body_true: true_poses[i],
            image_statistics: statistics[i],
            imu: imu[i],
            image_features: image_features[i],
            imu_features: imu_features[i],
            fault_active: faults[i],
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use muse_core::lie::se3;

    /// A frame whose every value depends on `i`, with values that do not
    /// round-trip through decimal text or `f32` (to catch any lossy step).
    fn frame(i: usize) -> FrameRecord {
        let x = i as f64;
        let pose = |offset: f64| {
            se3::exp(&nalgebra::Vector6::new(
                x / 3.0 + offset,
                -x / 7.0,
                0.1 + offset,
                0.01 * x,
                -0.2 / (x + 1.0),
                std::f64::consts::PI / 3.0,
            ))
        };
        let a = nalgebra::Matrix6::from_fn(|r, c| (r * 6 + c) as f64 / 11.0 + x);
        FrameRecord {
            timestamp_ns: 1_000_000_007 + 50_000_000 * i as i64,
            world_from_body_vio: pose(0.0),
            vio_covariance: a * a.transpose() * 1e-7 + Matrix6::identity() * f64::MIN_POSITIVE,
            world_from_body_true: pose(1.0 / 3.0),
            image_statistics: std::array::from_fn(|k| (k as f32 + 0.1) / (x as f32 + 3.0)),
            imu: std::array::from_fn(|k| {
                std::array::from_fn(|c| {
                    if c == IMU_CHANNELS - 1 {
                        (k % 2) as f32
                    } else {
                        (k * c) as f32 / 7.0 + x as f32
                    }
                })
            }),
            image_features: std::array::from_fn(|k| (k as f32 - x as f32) / 9.0),
            imu_features: std::array::from_fn(|k| (k as f32 * 0.3 + x as f32).sin()),
            fault_active: i.is_multiple_of(3),
        }
    }

    fn flight(name: &str, frames: usize) -> FlightRecord {
        FlightRecord {
            name: name.to_string(),
            frames: (0..frames).map(frame).collect(),
        }
    }

    /// Rewrites tensor `name` of flight file `path` with `tensor` (or drops
    /// it for `None`), keeping the others.
    fn replace_tensor(path: &Path, name: &str, tensor: Option<OwnedTensor>) {
        let bytes = fs::read(path).unwrap();
        let file = SafeTensors::deserialize(&bytes).unwrap();
        let mut tensors: Vec<(String, OwnedTensor)> = file
            .tensors()
            .into_iter()
            .filter(|(n, _)| n != name)
            .map(|(n, view)| {
                let owned = OwnedTensor {
                    dtype: view.dtype(),
                    shape: view.shape().to_vec(),
                    bytes: view.data().to_vec(),
                };
                (n, owned)
            })
            .collect();
        if let Some(tensor) = tensor {
            tensors.push((name.to_string(), tensor));
        }
        let out =
            safetensors::serialize(tensors.iter().map(|(n, t)| (n.as_str(), t)), None).unwrap();
        fs::write(path, out).unwrap();
    }

    fn written(flights: &[FlightRecord]) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let dataset = dir.path().join("ds");
        write_dataset(&dataset, flights, "test-encoders").unwrap();
        (dir, dataset)
    }

    fn error_of(dataset: &Path) -> String {
        read_dataset(dataset).unwrap_err().to_string()
    }

    #[test]
    fn dataset_round_trips_bit_for_bit() {
        let flights = [
            flight("circle_1", 37),
            flight("hover", 1),
            flight("empty", 0),
        ];
        assert!(flights.iter().map(|f| f.frames.len()).sum::<usize>() >= 3);
        let (_dir, dataset) = written(&flights);
        let back = read_dataset(&dataset).unwrap();
        assert_eq!(back, flights);
        // Bit for bit, not only equal (equal would also pass 0.0 == -0.0).
        for (a, b) in back
            .iter()
            .flat_map(|f| &f.frames)
            .zip(flights.iter().flat_map(|f| &f.frames))
        {
            let bits = |m: &Matrix6<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a.vio_covariance), bits(&b.vio_covariance));
            assert_eq!(
                pose_values(&a.world_from_body_true).map(f64::to_bits),
                pose_values(&b.world_from_body_true).map(f64::to_bits)
            );
        }
    }

    #[test]
    fn manifest_summarises_each_flight_and_states_the_layout() {
        let (_dir, dataset) = written(&[flight("a", 7), flight("b", 0)]);
        let manifest = read_manifest(&dataset).unwrap();
        assert_eq!(manifest.format_version, DATASET_FORMAT_VERSION);
        assert_eq!(manifest.features, FeatureLayout::current());
        assert_eq!(manifest.encoders, "test-encoders");
        let a = &manifest.flights[0];
        assert_eq!((a.name.as_str(), a.frames), ("a", 7));
        assert!((a.duration_s - 0.3).abs() < 1e-12, "{a:?}");
        // Frames 0, 3 and 6 of 7 are faulty.
        assert!((a.fault_fraction - 3.0 / 7.0).abs() < 1e-12, "{a:?}");
        assert_eq!(
            manifest.flights[1],
            FlightEntry {
                name: "b".into(),
                frames: 0,
                duration_s: 0.0,
                fault_fraction: 0.0
            }
        );
        let json: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(dataset.join(MANIFEST_FILE)).unwrap())
                .unwrap();
        assert_eq!(json["features"]["image_statistics"][2], "left_sharpness");
        assert!(dataset.join(FLIGHTS_DIR).join("a.safetensors").is_file());
    }

    #[test]
    fn flight_file_holds_the_documented_tensors() {
        let (_dir, dataset) = written(&[flight("a", 4)]);
        let bytes = fs::read(dataset.join("flights/a.safetensors")).unwrap();
        let file = SafeTensors::deserialize(&bytes).unwrap();
        let mut found: Vec<(String, Dtype, Vec<usize>)> = file
            .tensors()
            .into_iter()
            .map(|(n, v)| (n, v.dtype(), v.shape().to_vec()))
            .collect();
        found.sort();
        let mut expected = vec![
            ("fault_active".to_string(), Dtype::U8, vec![4]),
            ("image_features".to_string(), Dtype::F32, vec![4, 128]),
            ("image_statistics".to_string(), Dtype::F32, vec![4, 16]),
            ("imu".to_string(), Dtype::F32, vec![4, 10, 7]),
            ("imu_features".to_string(), Dtype::F32, vec![4, 128]),
            ("timestamps_ns".to_string(), Dtype::I64, vec![4]),
            ("true_pose".to_string(), Dtype::F64, vec![4, 7]),
            ("vio_covariance".to_string(), Dtype::F64, vec![4, 6, 6]),
            ("vio_pose".to_string(), Dtype::F64, vec![4, 7]),
        ];
        expected.sort();
        assert_eq!(found, expected);
        // Row-major covariance: element [0, 1] is the second value.
        let covariance = file.tensor("vio_covariance").unwrap();
        let second = f64::from_le_bytes(covariance.data()[8..16].try_into().unwrap());
        assert_eq!(second, frame(0).vio_covariance[(0, 1)]);
        // The pose is tx ty tz qx qy qz qw.
        let pose = file.tensor("vio_pose").unwrap();
        let qw = f64::from_le_bytes(pose.data()[48..56].try_into().unwrap());
        assert_eq!(qw, frame(0).world_from_body_vio.rotation.w);
    }

    #[test]
    fn missing_wrong_dtype_wrong_shape_and_extra_tensors_are_named() {
        let (_dir, dataset) = written(&[flight("a", 4)]);
        let path = dataset.join("flights/a.safetensors");
        let original = fs::read(&path).unwrap();
        let restore = || fs::write(&path, &original).unwrap();

        replace_tensor(&path, "imu", None);
        let message = error_of(&dataset);
        assert!(
            message.contains("a.safetensors: no tensor imu"),
            "{message}"
        );
        restore();

        let f32_faults = OwnedTensor {
            dtype: Dtype::F32,
            shape: vec![4],
            bytes: vec![0; 16],
        };
        replace_tensor(&path, "fault_active", Some(f32_faults));
        let message = error_of(&dataset);
        assert!(
            message.contains("tensor fault_active has dtype F32, expected U8"),
            "{message}"
        );
        restore();

        let short = OwnedTensor {
            dtype: Dtype::F32,
            shape: vec![4, 15],
            bytes: vec![0; 4 * 15 * 4],
        };
        replace_tensor(&path, "image_statistics", Some(short));
        let message = error_of(&dataset);
        assert!(
            message.contains("tensor image_statistics has shape [4, 15], expected [4, 16]"),
            "{message}"
        );
        restore();

        let extra = OwnedTensor {
            dtype: Dtype::U8,
            shape: vec![1],
            bytes: vec![0],
        };
        replace_tensor(&path, "depth", Some(extra));
        let message = error_of(&dataset);
        assert!(message.contains("unexpected tensor depth"), "{message}");
        restore();

        fs::write(&path, b"not a tensor file").unwrap();
        let message = error_of(&dataset);
        assert!(
            message.contains("a.safetensors: not a safetensors file"),
            "{message}"
        );
        restore();
        assert_eq!(read_dataset(&dataset).unwrap(), [flight("a", 4)]);
    }

    #[test]
    fn frame_count_differing_from_the_manifest_is_a_shape_error() {
        let (_dir, dataset) = written(&[flight("a", 4)]);
        let manifest_path = dataset.join(MANIFEST_FILE);
        let text = fs::read_to_string(&manifest_path).unwrap();
        fs::write(
            &manifest_path,
            text.replace("\"frames\": 4", "\"frames\": 5"),
        )
        .unwrap();
        let message = error_of(&dataset);
        assert!(
            message.contains("tensor timestamps_ns has shape [4], expected [5]"),
            "{message}"
        );
    }

    #[test]
    fn bad_values_are_named_by_tensor_and_frame() {
        let tensor = |dtype, shape, bytes| {
            Some(OwnedTensor {
                dtype,
                shape,
                bytes,
            })
        };
        let le_i64 = |values: [i64; 4]| values.iter().flat_map(|t| t.to_le_bytes()).collect();
        let mut bad_pose: Vec<u8> = frame(0)
            .world_from_body_true
            .rotation
            .coords
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        bad_pose.splice(0..0, [0.0f64; 3].iter().flat_map(|v| v.to_le_bytes()));
        bad_pose[48..56].copy_from_slice(&2.0f64.to_le_bytes());
        bad_pose.extend(
            std::iter::repeat_n(bad_pose.clone(), 3)
                .flatten()
                .collect::<Vec<u8>>(),
        );
        let cases = [
            (
                "fault_active",
                tensor(Dtype::U8, vec![4], vec![0, 1, 2, 0]),
                "tensor fault_active, frame 2: a flag other than 0 or 1",
            ),
            (
                "timestamps_ns",
                tensor(Dtype::I64, vec![4], le_i64([0, 5, 5, 9])),
                "tensor timestamps_ns, frame 2: not after",
            ),
            (
                "true_pose",
                tensor(Dtype::F64, vec![4, 7], bad_pose),
                "tensor true_pose, frame 0: the quaternion is not of unit norm",
            ),
        ];
        for (name, replacement, expected) in cases {
            let (_dir, dataset) = written(&[flight("a", 4)]);
            replace_tensor(&dataset.join("flights/a.safetensors"), name, replacement);
            let message = error_of(&dataset);
            assert!(message.contains(expected), "{message}");
        }
    }

    #[test]
    fn manifest_of_another_version_format_or_layout_is_refused() {
        let (_dir, dataset) = written(&[flight("a", 2)]);
        let manifest_path = dataset.join(MANIFEST_FILE);
        let text = fs::read_to_string(&manifest_path).unwrap();
        let edit = |from: &str, to: &str| {
            assert!(text.contains(from), "{from} not in {text}");
            fs::write(&manifest_path, text.replace(from, to)).unwrap();
            read_dataset(&dataset).unwrap_err().to_string()
        };
        let message = edit("\"format_version\": 2", "\"format_version\": 1");
        assert!(
            message.contains("manifest.json: format_version 1, this code reads version 2"),
            "{message}"
        );
        let message = edit(DATASET_FORMAT, "something-else");
        assert!(
            message.contains("manifest.json: format \"something-else\""),
            "{message}"
        );
        let message = edit(
            "\"imu_samples_per_frame\": 10",
            "\"imu_samples_per_frame\": 20",
        );
        assert!(
            message
                .contains("manifest.json: features.imu_samples_per_frame is 20, this code has 10"),
            "{message}"
        );
        let message = edit("\"left_sharpness\"", "\"left_focus\"");
        assert!(
            message.contains("features.image_statistics is"),
            "{message}"
        );
        let message = edit("\"fault_fraction\"", "\"faults\"");
        assert!(
            message.contains("manifest.json: invalid manifest"),
            "{message}"
        );
        fs::remove_file(&manifest_path).unwrap();
        let message = read_dataset(&dataset).unwrap_err().to_string();
        assert!(message.contains("manifest.json: cannot read"), "{message}");
    }

    #[test]
    fn duplicate_and_path_like_flight_names_are_refused_before_writing() {
        let dir = tempfile::tempdir().unwrap();
        let dataset = dir.path().join("ds");
        let message = write_dataset(&dataset, &[flight("a", 1), flight("a", 2)], "test-encoders")
            .unwrap_err()
            .to_string();
        assert!(message.contains("two flights are named \"a\""), "{message}");
        for name in ["", "..", "../up", "a/b", ".hidden"] {
            let message = write_dataset(&dataset, &[flight(name, 1)], "test-encoders")
                .unwrap_err()
                .to_string();
            assert!(message.contains("flight name"), "{name}: {message}");
        }
        assert!(!dataset.exists());
        assert_eq!(
            fs::read_dir(dir.path()).unwrap().count(),
            0,
            "no staging folder left behind"
        );
    }

    #[test]
    fn existing_dataset_is_replaced_but_other_folders_are_kept() {
        let (dir, dataset) = written(&[flight("old", 3)]);
        write_dataset(&dataset, &[flight("new", 2)], "test-encoders").unwrap();
        let back = read_dataset(&dataset).unwrap();
        assert_eq!(back, [flight("new", 2)]);
        assert!(!dataset.join("flights/old.safetensors").exists());

        let precious = dir.path().join("precious");
        fs::create_dir(&precious).unwrap();
        fs::write(precious.join("notes.txt"), "keep").unwrap();
        let message = write_dataset(&precious, &[flight("a", 1)], "test-encoders")
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("precious: exists and is not an empty folder or a MUSE dataset"),
            "{message}"
        );
        assert_eq!(
            fs::read_to_string(precious.join("notes.txt")).unwrap(),
            "keep"
        );
        let file = dir.path().join("file.txt");
        fs::write(&file, "x").unwrap();
        assert!(write_dataset(&file, &[flight("a", 1)], "test-encoders").is_err());

        let empty = dir.path().join("empty");
        fs::create_dir(&empty).unwrap();
        write_dataset(&empty, &[flight("a", 1)], "test-encoders").unwrap();
        let mut names: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        names.sort();
        assert_eq!(
            names,
            ["ds", "empty", "file.txt", "precious"],
            "no staging folder left behind"
        );
    }
}
