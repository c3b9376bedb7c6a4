//! Shared helpers for the format tests: a scratch folder, seeded random
//! samples that stress float formatting, and the error-location assertions.

use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, Translation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::FormatError;
use crate::lie::{SE3, SO3};

/// A scratch folder removed when dropped.
pub(crate) struct TempDir(tempfile::TempDir);

impl TempDir {
    pub(crate) fn new() -> Self {
        Self(tempfile::tempdir().expect("a scratch folder can be created"))
    }

    /// `name` inside the folder.
    pub(crate) fn path(&self, name: &str) -> PathBuf {
        self.0.path().join(name)
    }

    /// Writes `text` to `name` inside the folder and returns its path.
    pub(crate) fn write(&self, name: &str, text: &str) -> PathBuf {
        let path = self.path(name);
        std::fs::write(&path, text).expect("a scratch file can be written");
        path
    }
}

/// The tests' random generator.
pub(crate) type Rng = ChaCha8Rng;

pub(crate) fn seeded_rng(seed: u64) -> Rng {
    Rng::seed_from_u64(seed)
}

/// A finite `f64` drawn to stress shortest round-trip formatting: mostly
/// ordinary magnitudes, also arbitrary bit patterns (subnormals, huge and
/// tiny exponents) and the edge values.
pub(crate) fn random_value(rng: &mut Rng) -> f64 {
    const EDGES: [f64; 8] = [
        0.0,
        -0.0,
        1.0,
        f64::MIN_POSITIVE,
        5e-324,
        f64::MAX,
        -f64::MAX,
        f64::EPSILON,
    ];
    match rng.random_range(0..10) {
        0..=5 => rng.random_range(-100.0..100.0),
        6 | 7 => loop {
            let value = f64::from_bits(rng.random());
            if value.is_finite() {
                break value;
            }
        },
        8 => rng.random_range(-1e-9..1e-9),
        _ => EDGES[rng.random_range(0..EDGES.len())],
    }
}

/// `count` strictly increasing timestamps with steps from 1 ns to 10 s,
/// centred on zero so that negative and positive times both occur.
pub(crate) fn random_timestamps(rng: &mut Rng, count: usize) -> Vec<i64> {
    let mut timestamp_ns = 0;
    let mut timestamps: Vec<i64> = (0..count)
        .map(|_| {
            timestamp_ns += if rng.random_bool(0.1) {
                1
            } else {
                rng.random_range(1..10_000_000_000)
            };
            timestamp_ns
        })
        .collect();
    if let Some(&middle) = timestamps.get(count / 2) {
        timestamps.iter_mut().for_each(|t| *t -= middle);
    }
    timestamps
}

/// A unit quaternion drawn from the 4-cube (rejecting the centre), so that
/// its components carry full 53-bit mantissas after normalisation.
pub(crate) fn random_rotation(rng: &mut Rng) -> SO3 {
    loop {
        let q = Quaternion::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if q.norm() > 0.1 {
            return SO3::new_normalize(q);
        }
    }
}

/// A pose with a random rotation and an ordinary translation in metres.
pub(crate) fn random_pose(rng: &mut Rng) -> SE3 {
    let translation = Vector3::from_fn(|_, _| rng.random_range(-1e3..1e3));
    SE3::from_parts(Translation3::from(translation), random_rotation(rng))
}

/// Asserts that `err` is located in `path` at `line` and that its message
/// says so as `path:line:`.
pub(crate) fn assert_error_at(err: &FormatError, path: &Path, line: usize) {
    let message = err.to_string();
    assert_eq!(err.path(), path, "{message}");
    assert_eq!(err.line(), Some(line), "{message}");
    let prefix = format!("{}:{line}:", path.display());
    assert!(
        message.starts_with(&prefix),
        "{message} should start with {prefix}"
    );
}

/// Asserts that reading the file at `path` gave an error (`read`, the
/// reader's result; `case` names it in failures) at `line` and `column`,
/// with a message containing `message`.
pub(crate) fn assert_refused<T: std::fmt::Debug>(
    read: Result<T, FormatError>,
    path: &Path,
    case: &str,
    line: usize,
    column: Option<usize>,
    message: &str,
) {
    let err = read.expect_err(case);
    assert_error_at(&err, path, line);
    assert_eq!(err.column(), column, "{case}: {err}");
    assert!(err.to_string().contains(message), "{case}: {err}");
}
