//! File formats for the sensor data types of [`crate::data`]:
//!
//! - [`euroc`]: EuRoC ASL (MAV) dataset folders: `data.csv` tables for the
//!   IMU, ground truth and cameras, and [`euroc::EurocPaths`] for the
//!   standard layout under a dataset root.
//! - [`tum`]: TUM trajectories (`timestamp tx ty tz qx qy qz qw`).
//! - [`yaml`]: EuRoC `sensor.yaml` files and Kalibr's `imu.yaml`.
//! - [`camera_model`]: the pinhole + radial-tangential camera such a
//!   `sensor.yaml` describes; the simulator renders through it and the VIO
//!   projects through it, so the two cannot drift apart.
//! - [`image`]: 8-bit grayscale PNG images, as EuRoC stores its cameras'.
//! - [`faults`]: the `faults.csv` fault timeline beside a simulated dataset.
//! - [`covariance`]: per-pose 6x6 covariance files (`muse vio --cov`).
//! - [`trajectory_file`]: any trajectory file (TUM, EuRoC ground truth,
//!   EuRoC-style pose CSV), told apart by its content as evo's `tum` and
//!   `euroc` modes read them.
//! - [`atomic`]: atomic writes of files and folders (a hidden sibling
//!   renamed into place), and the removal of unfinished ones on a signal.
//!
//! Readers accept the files the real datasets ship (comment headers, spaces
//! after commas, CRLF line endings, blank trailing lines) and refuse anything
//! else with a [`FormatError`] that names the file, the line and the column.
//! Writers are deterministic (the same samples give byte-identical files),
//! write every `f64` in Rust's shortest round-trip form so that reading back
//! gives bit-identical values, and refuse to write what the readers would
//! refuse to read.

pub mod atomic;
pub mod camera_model;
pub mod covariance;
pub mod euroc;
pub mod faults;
pub mod image;
mod text_table;
pub mod trajectory_file;
pub mod tum;
pub mod yaml;

#[cfg(test)]
mod test_support;

use std::fmt;
use std::path::{Path, PathBuf};

/// A file that could not be read or written.
///
/// Displays as `path:line:column: what went wrong`, for example
/// `mav0/imu0/data.csv:17:43: bad number "1.2.3" in field 3 (w_RS_S_y [rad s^-1]), expected a decimal number`.
/// The path is always there; the line (1-based) and column (1-based, counted
/// in characters from the start of the line, as compilers and YAML parsers
/// count) are there when the problem has a place in the file. Table errors
/// also name the 1-based field (comma- or space-separated value) and its
/// column name in the message.
///
/// The details sit behind one box, so the error is a single pointer and
/// `Result<_, FormatError>` stays small on the success path.
#[derive(Debug, thiserror::Error)]
pub struct FormatError(Box<Located>);

#[derive(Debug)]
struct Located {
    path: PathBuf,
    line: Option<usize>,
    column: Option<usize>,
    kind: FormatErrorKind,
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0.path.display())?;
        if let Some(line) = self.0.line {
            write!(f, ":{line}")?;
            if let Some(column) = self.0.column {
                write!(f, ":{column}")?;
            }
        }
        write!(f, ": {}", self.0.kind)
    }
}

impl FormatError {
    /// The file being read or written.
    pub fn path(&self) -> &Path {
        &self.0.path
    }

    /// 1-based line, where the problem has one; for writers, the line that
    /// was about to be written.
    pub fn line(&self) -> Option<usize> {
        self.0.line
    }

    /// 1-based character column within [`FormatError::line`], where the
    /// problem has one.
    pub fn column(&self) -> Option<usize> {
        self.0.column
    }

    /// What went wrong.
    pub fn kind(&self) -> &FormatErrorKind {
        &self.0.kind
    }

    /// An error at `line` and `column` (both 1-based, where known).
    pub(crate) fn new(
        path: &Path,
        line: Option<usize>,
        column: Option<usize>,
        kind: FormatErrorKind,
    ) -> Self {
        Self(Box::new(Located {
            path: path.to_owned(),
            line,
            column,
            kind,
        }))
    }

    /// An error with no place in the file.
    pub(crate) fn whole_file(path: &Path, kind: FormatErrorKind) -> Self {
        Self::new(path, None, None, kind)
    }

    /// An I/O error while doing `action` ("open", "read", ...) on `path`.
    pub(crate) fn io(path: &Path, action: &'static str, error: std::io::Error) -> Self {
        Self::whole_file(path, FormatErrorKind::Io { action, error })
    }
}

/// The ways a file can be wrong; [`FormatError`] adds where.
///
/// `field` numbers are 1-based positions of a value within its row and `name`
/// is that column's name as the format declares it (for EuRoC, the header
/// text, units included).
#[derive(Debug, thiserror::Error)]
pub enum FormatErrorKind {
    /// The operating system refused to open, create, read or write the file.
    #[error("cannot {action} the file: {error}")]
    Io {
        /// What was attempted: "open", "create", "read" or "write".
        action: &'static str,
        /// The operating system's error.
        error: std::io::Error,
    },
    /// A line is not valid UTF-8 text.
    #[error("the line is not valid UTF-8 text")]
    NotUtf8,
    /// The first line is not the header the format requires.
    #[error("wrong header: expected `{expected}`, found {}", found_or_end(found))]
    WrongHeader {
        /// The header the format requires.
        expected: String,
        /// The line found instead; `None` at end of file.
        found: Option<String>,
    },
    /// A row has fewer values than the format requires.
    #[error("missing field {field} ({name}): a row needs {required} fields, this one has {found}")]
    MissingColumn {
        /// The first missing field.
        field: usize,
        /// Its column name.
        name: &'static str,
        /// How many fields a row needs.
        required: usize,
        /// How many the row has.
        found: usize,
    },
    /// A row has more values than the format allows.
    #[error("unexpected field {field}: a row has exactly {expected} fields")]
    ExtraColumn {
        /// The first field too many.
        field: usize,
        /// How many fields a row has.
        expected: usize,
    },
    /// A value is not a number of the kind its column holds.
    #[error("bad number \"{text}\" in field {field} ({name}), expected {expected}")]
    BadNumber {
        /// The field.
        field: usize,
        /// Its column name.
        name: &'static str,
        /// The text found.
        text: String,
        /// What the column holds, e.g. "integer nanoseconds".
        expected: &'static str,
    },
    /// A value is NaN or infinite (or overflows `f64`).
    #[error("non-finite value \"{text}\" in field {field} ({name}), expected a finite number")]
    NotFinite {
        /// The field.
        field: usize,
        /// Its column name.
        name: &'static str,
        /// The text found (for writers, the value as `{:?}` prints it).
        text: String,
    },
    /// A text value (an image file name) that the format cannot hold.
    #[error("bad text {text:?} in field {field} ({name}): {reason}")]
    BadText {
        /// The field.
        field: usize,
        /// Its column name.
        name: &'static str,
        /// The text found or given.
        text: String,
        /// Why it is refused.
        reason: &'static str,
    },
    /// A timestamp is not after the previous row's (duplicates included).
    #[error(
        "timestamp {timestamp_ns} ns is not after the previous row's {previous_ns} ns; timestamps must strictly increase"
    )]
    TimeNotIncreasing {
        /// The previous row's timestamp, nanoseconds.
        previous_ns: i64,
        /// This row's timestamp, nanoseconds.
        timestamp_ns: i64,
    },
    /// A quaternion is too close to zero to normalise.
    #[error(
        "quaternion in fields {first_field}..{} ({name}, ...) has norm {norm:e}, expected a non-zero quaternion",
        first_field + 3
    )]
    ZeroQuaternion {
        /// The quaternion's first field.
        first_field: usize,
        /// That field's column name.
        name: &'static str,
        /// Its Euclidean norm.
        norm: f64,
    },
    /// The file ends without a single data row.
    #[error("no data rows before the end of the file, expected at least one")]
    NoRows,
    /// A YAML file does not parse, lacks a required key, or holds a value
    /// out of range; the message names the key (yaml_serde's path, e.g.
    /// `T_BS.data`).
    #[error("{message}")]
    Yaml {
        /// What is wrong, with the key concerned.
        message: String,
    },
    /// A PNG image cannot be decoded or encoded, or is not what the
    /// cameras need.
    #[error("image: {message}")]
    Image {
        /// What is wrong.
        message: String,
    },
    /// A value given to a writer that its format cannot hold, or that the
    /// reader would refuse.
    #[error("cannot write {key}: {reason}")]
    InvalidValue {
        /// The key or column concerned.
        key: String,
        /// Why it is refused.
        reason: String,
    },
}

fn found_or_end(found: &Option<String>) -> String {
    match found {
        Some(line) => format!("`{line}`"),
        None => "the end of the file".to_owned(),
    }
}
