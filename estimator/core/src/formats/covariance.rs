//! Per-pose covariance files, as `muse vio --cov` writes them beside a
//! trajectory: one CSV row per pose,
//!
//! ```text
//! #timestamp [ns],c11,c12,c13,c14,c15,c16,c22,c23,c24,c25,c26,c33,c34,c35,c36,c44,c45,c46,c55,c56,c66
//! 1403636580838555648,1e-4,0.0,0.0,0.0,0.0,0.0,1e-4,0.0,0.0,0.0,0.0,1e-4,0.0,0.0,0.0,4e-6,0.0,0.0,4e-6,0.0,4e-6
//! ```
//!
//! The timestamp is the pose's, integer nanoseconds; `cij` is entry `(i, j)`
//! (1-based) of the 6x6 covariance of the pose error `xi = [rho; phi]`, the
//! 21 entries of the upper triangle row by row; the lower triangle is their
//! mirror. Indices 1-3 are `rho` (x y z, metres), 4-6 are `phi` (x y z,
//! radians), so `c11..c33` are in m^2, `c14..c36` in m rad and `c44..c66` in
//! rad^2. The error convention is the project's (see
//! [`crate::metrics::nees`]): `T_err = T_gt * T_est^-1`,
//! `xi = lie::se3::log(T_err)`, a left perturbation in the world frame.
//!
//! Timestamps strictly increase and values are finite; every matrix is
//! symmetric positive semi-definite (its smallest eigenvalue at least
//! `-1e-12` times its largest, for rounding). Readers accept what the other
//! tables of [`crate::formats`] accept (comment lines, spaces after commas,
//! CRLF) and name the file, line and column of anything else; writers write
//! each value in Rust's shortest round-trip form, so reading back gives
//! bit-identical matrices. With pandas:
//! `pd.read_csv(path)`, then `row[1:]` fills the upper triangle.

use std::path::Path;

use nalgebra::Matrix6;

use super::text_table::{Cell, Row, TableFormat, TableWriter, read_table, write_rows};
use super::{FormatError, FormatErrorKind};

/// EuRoC's CSV conventions: the tables of a dataset folder read alike.
static COVARIANCE_TABLE: TableFormat = TableFormat::euroc_csv(&[
    "timestamp [ns]",
    "c11",
    "c12",
    "c13",
    "c14",
    "c15",
    "c16",
    "c22",
    "c23",
    "c24",
    "c25",
    "c26",
    "c33",
    "c34",
    "c35",
    "c36",
    "c44",
    "c45",
    "c46",
    "c55",
    "c56",
    "c66",
]);

/// An eigenvalue below `-PSD_TOLERANCE` times the largest eigenvalue
/// magnitude makes a matrix not positive semi-definite; above it, a
/// negative eigenvalue is rounding.
const PSD_TOLERANCE: f64 = 1e-12;

/// A matrix whose entries `(i, j)` and `(j, i)` differ by more than this
/// times its largest entry is refused by the writer, which stores only the
/// upper triangle.
const SYMMETRY_TOLERANCE: f64 = 1e-9;

const EXPECTED_PSD: &str = "entries of a symmetric positive semi-definite covariance (smallest eigenvalue >= -1e-12 x the largest)";

/// The covariance of one pose's error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseCovariance {
    /// The pose's time, nanoseconds.
    pub timestamp_ns: i64,
    /// Covariance of `xi = [rho; phi]` (rho in m, phi in rad; entries in
    /// m^2, m rad, rad^2), the left world-frame perturbation
    /// `T_gt = exp(xi) * T_est`; symmetric positive semi-definite.
    pub covariance: Matrix6<f64>,
}

/// The `(row, column)` (0-based) of each stored entry, in file order: the
/// upper triangle, row by row.
fn upper_triangle() -> impl Iterator<Item = (usize, usize)> {
    (0..6).flat_map(|row| (row..6).map(move |column| (row, column)))
}

/// The 0-based field of entry `(row, column)`, `row <= column`: after the
/// timestamp, rows `0..row` hold `6 + 5 + ...` entries.
fn field_of(row: usize, column: usize) -> usize {
    1 + 6 * row - row * row.saturating_sub(1) / 2 + (column - row)
}

/// The smallest and the largest-magnitude eigenvalue of a symmetric matrix.
fn eigenvalue_range(matrix: &Matrix6<f64>) -> (f64, f64) {
    let eigenvalues = matrix.symmetric_eigenvalues();
    (eigenvalues.min(), eigenvalues.amax())
}

fn is_positive_semi_definite(matrix: &Matrix6<f64>) -> bool {
    let (smallest, largest) = eigenvalue_range(matrix);
    smallest >= -PSD_TOLERANCE * largest
}

/// Reads a covariance file; see the module doc for the format. A matrix that
/// is not positive semi-definite is refused with its line, pointing at its
/// most negative variance if it has one and otherwise at its most
/// over-correlated entry (largest `|c_ij| / sqrt(c_ii c_jj)`).
pub fn read_covariance_csv(path: impl AsRef<Path>) -> Result<Vec<PoseCovariance>, FormatError> {
    read_table(path.as_ref(), &COVARIANCE_TABLE, |timestamp_ns, row| {
        let mut covariance = Matrix6::zeros();
        for (index, (r, c)) in upper_triangle().enumerate() {
            let value = row.number(index + 1)?;
            covariance[(r, c)] = value;
            covariance[(c, r)] = value;
        }
        if !is_positive_semi_definite(&covariance) {
            return Err(not_positive_semi_definite(row, &covariance));
        }
        Ok(PoseCovariance {
            timestamp_ns,
            covariance,
        })
    })
}

fn not_positive_semi_definite(row: &Row<'_>, covariance: &Matrix6<f64>) -> FormatError {
    let diagonal = (0..6).min_by(|&a, &b| covariance[(a, a)].total_cmp(&covariance[(b, b)]));
    let (r, c) = match diagonal {
        Some(i) if covariance[(i, i)] < 0.0 => (i, i),
        _ => upper_triangle()
            .filter(|(r, c)| r != c)
            .max_by(|&a, &b| correlation(covariance, a).total_cmp(&correlation(covariance, b)))
            .unwrap_or((0, 0)),
    };
    row.bad_number(field_of(r, c), EXPECTED_PSD)
}

/// `|c_ij| / sqrt(c_ii c_jj)`, infinite when a variance is zero and the
/// entry is not.
fn correlation(covariance: &Matrix6<f64>, (r, c): (usize, usize)) -> f64 {
    let product = covariance[(r, r)] * covariance[(c, c)];
    if product > 0.0 {
        covariance[(r, c)].abs() / product.sqrt()
    } else if covariance[(r, c)] != 0.0 {
        f64::INFINITY
    } else {
        0.0
    }
}

/// Writes `covariances` as a covariance file; see [`CovarianceCsvWriter`].
pub fn write_covariance_csv(
    path: impl AsRef<Path>,
    covariances: &[PoseCovariance],
) -> Result<(), FormatError> {
    write_rows(
        CovarianceCsvWriter::create(path),
        covariances,
        CovarianceCsvWriter::push,
        CovarianceCsvWriter::finish,
    )
}

/// Streams [`PoseCovariance`]s to a covariance file, one row per pose as the
/// module doc describes.
///
/// Refuses what the reader would refuse: timestamps that do not strictly
/// increase, non-finite values, and matrices that are not positive
/// semi-definite; and, since only the upper triangle is stored, matrices
/// that are not symmetric to 1e-9 of their largest entry. A refused pose
/// writes nothing. Call [`CovarianceCsvWriter::finish`] to flush and see the
/// last write errors; a file without rows is refused there.
pub struct CovarianceCsvWriter(TableWriter);

impl CovarianceCsvWriter {
    /// Creates (or truncates) the file at `path` and writes the header.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, FormatError> {
        TableWriter::create(path.as_ref(), &COVARIANCE_TABLE).map(Self)
    }

    /// Appends one pose's covariance.
    pub fn push(&mut self, pose: &PoseCovariance) -> Result<(), FormatError> {
        let matrix = &pose.covariance;
        // Non-finite values are left to the table writer, which names the
        // column.
        if matrix.iter().all(|value| value.is_finite())
            && let Some(reason) = matrix_problem(matrix)
        {
            return Err(self.0.error(FormatErrorKind::InvalidValue {
                key: format!("the covariance at {} ns", pose.timestamp_ns),
                reason,
            }));
        }
        let cells: Vec<Cell<'_>> = upper_triangle()
            .map(|(r, c)| Cell::Number(matrix[(r, c)]))
            .collect();
        self.0.push(pose.timestamp_ns, &cells)
    }

    /// Flushes the file; refuses a file without rows.
    pub fn finish(self) -> Result<(), FormatError> {
        self.0.finish()
    }
}

/// Why a finite matrix cannot be stored, if it cannot.
fn matrix_problem(matrix: &Matrix6<f64>) -> Option<String> {
    let largest = matrix.amax();
    for (r, c) in upper_triangle().filter(|(r, c)| r != c) {
        let difference = (matrix[(r, c)] - matrix[(c, r)]).abs();
        if difference > SYMMETRY_TOLERANCE * largest {
            return Some(format!(
                "it is not symmetric: entries ({}, {}) and ({}, {}) differ by {difference:e}, and only the upper triangle is stored",
                r + 1,
                c + 1,
                c + 1,
                r + 1
            ));
        }
    }
    let upper = Matrix6::from_fn(|r, c| matrix[(r.min(c), r.max(c))]);
    let (smallest, largest) = eigenvalue_range(&upper);
    (smallest < -PSD_TOLERANCE * largest).then(|| {
        format!(
            "it is not positive semi-definite: smallest eigenvalue {smallest:e}, largest {largest:e}"
        )
    })
}

#[cfg(test)]
mod tests {
    use rand::RngExt;

    use super::*;
    use crate::formats::test_support::{
        TempDir, assert_error_at, assert_refused, random_timestamps, seeded_rng,
    };

    const HEADER: &str = "#timestamp [ns],c11,c12,c13,c14,c15,c16,c22,c23,c24,c25,c26,c33,c34,c35,c36,c44,c45,c46,c55,c56,c66\n";

    /// A random covariance `A A^T`, with rank-deficient ones mixed in and
    /// entries that stress shortest round-trip formatting.
    fn random_covariances(count: usize, seed: u64) -> Vec<PoseCovariance> {
        let mut rng = seeded_rng(seed);
        random_timestamps(&mut rng, count)
            .into_iter()
            .map(|timestamp_ns| {
                let rank = if rng.random_bool(0.2) {
                    rng.random_range(0..6)
                } else {
                    6
                };
                let scale = 10f64.powf(rng.random_range(-8.0..2.0));
                let factor = nalgebra::Matrix6::<f64>::from_fn(|_, c| {
                    if c < rank {
                        rng.random_range(-1.0..1.0) * scale
                    } else {
                        0.0
                    }
                });
                let product = factor * factor.transpose();
                // Mirror the upper triangle so that the matrix is exactly symmetric.
                let covariance = Matrix6::from_fn(|r, c| product[(r.min(c), r.max(c))]);
                PoseCovariance {
                    timestamp_ns,
                    covariance,
                }
            })
            .collect()
    }

    #[test]
    fn field_numbers_follow_the_upper_triangle_row_by_row() {
        let fields: Vec<usize> = upper_triangle().map(|(r, c)| field_of(r, c)).collect();
        assert_eq!(fields, (1..=21).collect::<Vec<_>>());
        assert_eq!(COVARIANCE_TABLE.columns[field_of(2, 4)], "c35");
    }

    #[test]
    fn covariance_round_trip_is_bit_exact() {
        let covariances = random_covariances(300, 31);
        assert!(covariances.len() >= 300, "the property needs samples");
        let singular = covariances.iter().filter(|c| {
            let (smallest, largest) = eigenvalue_range(&c.covariance);
            smallest < 1e-12 * largest
        });
        assert!(
            singular.count() > 10,
            "semi-definite matrices are exercised"
        );
        let dir = TempDir::new();
        let path = dir.path("cov.csv");
        write_covariance_csv(&path, &covariances).expect("writes");
        assert_eq!(read_covariance_csv(&path).expect("reads"), covariances);
        let again = dir.path("again.csv");
        write_covariance_csv(&again, &covariances).expect("writes");
        assert_eq!(std::fs::read(&path).ok(), std::fs::read(&again).ok());
    }

    #[test]
    fn layout_is_the_documented_upper_triangle() {
        // Entry (i, j) reads "0.ij" off the diagonal, "i0.0" on it.
        #[rustfmt::skip]
        let covariance = Matrix6::from_row_slice(&[
            10.0, 0.12, 0.13, 0.14, 0.15, 0.16,
            0.12, 20.0, 0.23, 0.24, 0.25, 0.26,
            0.13, 0.23, 30.0, 0.34, 0.35, 0.36,
            0.14, 0.24, 0.34, 40.0, 0.45, 0.46,
            0.15, 0.25, 0.35, 0.45, 50.0, 0.56,
            0.16, 0.26, 0.36, 0.46, 0.56, 60.0,
        ]);
        let dir = TempDir::new();
        let path = dir.path("cov.csv");
        write_covariance_csv(
            &path,
            &[PoseCovariance {
                timestamp_ns: 7,
                covariance,
            }],
        )
        .expect("writes");
        let text = std::fs::read_to_string(&path).expect("reads");
        assert_eq!(
            text,
            format!(
                "{HEADER}7,10.0,0.12,0.13,0.14,0.15,0.16,20.0,0.23,0.24,0.25,0.26,30.0,0.34,0.35,0.36,40.0,0.45,0.46,50.0,0.56,60.0\n"
            )
        );
        let back = read_covariance_csv(&path).expect("reads");
        assert_eq!(back[0].covariance, covariance);
        assert_eq!(back[0].covariance[(5, 0)], 0.16);
    }

    #[test]
    fn real_world_spacing_comments_and_crlf_are_accepted() {
        let dir = TempDir::new();
        let row = |t: u32| {
            format!(
                "{t}, 1e-4, 0, 0, 0, 0, 0, 1e-4, 0, 0, 0, 0, 1e-4, 0, 0, 0, 4e-6, 0, 0, 4e-6, 0, 4e-6\r\n"
            )
        };
        let text = format!(
            "# timestamp [ns], c11, c12, c13, c14, c15, c16, c22, c23, c24, c25, c26, c33, c34, c35, c36, c44, c45, c46, c55, c56, c66\r\n{}# a comment\r\n\r\n{}",
            row(1),
            row(2)
        );
        let path = dir.write("cov.csv", &text);
        let read = read_covariance_csv(&path).expect("reads");
        assert_eq!(read.len(), 2);
        assert_eq!(read[1].covariance[(3, 3)], 4e-6);
    }

    /// A row of the identity at `timestamp`, with the given fields (1-based,
    /// the timestamp being field 1) replaced.
    fn row_with_values(timestamp: &str, replaced: &[(usize, &str)]) -> String {
        let mut values: Vec<String> = upper_triangle()
            .map(|(r, c)| if r == c { "1" } else { "0" }.to_owned())
            .collect();
        values.insert(0, timestamp.to_owned());
        for &(field, value) in replaced {
            values[field - 1] = value.to_owned();
        }
        values.join(",") + "\n"
    }

    fn row_with(timestamp: &str, field: usize, value: &str) -> String {
        row_with_values(timestamp, &[(field, value)])
    }

    #[test]
    fn malformed_covariance_files_are_refused_with_file_line_and_column() {
        let good = |t: &str| row_with_values(t, &[]);
        // (case, file text, line, column, text the message must contain)
        let cases = [
            (
                "wrong header",
                format!("#timestamp [ns],c11\n{}", good("1")),
                1,
                Some(20),
                "wrong header: expected `#timestamp [ns],c11,c12",
            ),
            (
                "missing field",
                format!("{HEADER}{}1,1,0,0\n", good("0")),
                3,
                Some(8),
                "missing field 5 (c14): a row needs 22 fields, this one has 4",
            ),
            (
                "extra field",
                format!("{HEADER}{}", good("1").trim_end().to_owned() + ",0\n"),
                2,
                Some(45),
                "unexpected field 23: a row has exactly 22 fields",
            ),
            (
                "bad number",
                format!("{HEADER}{}{}", good("1"), row_with("2", 9, "0.x")),
                3,
                Some(17),
                "bad number \"0.x\" in field 9 (c23), expected a decimal number",
            ),
            (
                "NaN",
                format!("{HEADER}{}", row_with("1", 22, "NaN")),
                2,
                Some(43),
                "non-finite value \"NaN\" in field 22 (c66)",
            ),
            (
                "time not increasing",
                format!("{HEADER}{}{}", good("5"), good("5")),
                3,
                Some(1),
                "timestamp 5 ns is not after the previous row's 5 ns",
            ),
            (
                "float timestamp",
                format!("{HEADER}{}", good("1.5")),
                2,
                Some(1),
                "bad number \"1.5\" in field 1 (timestamp [ns]), expected integer nanoseconds",
            ),
            (
                "negative variance",
                format!("{HEADER}{}{}", good("1"), row_with("2", 13, "-0.5")),
                3,
                Some(25),
                "bad number \"-0.5\" in field 13 (c33), expected entries of a symmetric positive semi-definite covariance",
            ),
            (
                "correlation above one",
                format!("{HEADER}{}", row_with("1", 3, "1.5")),
                2,
                Some(5),
                "bad number \"1.5\" in field 3 (c12), expected entries of a symmetric positive semi-definite",
            ),
            ("header only", HEADER.to_owned(), 2, None, "no data rows"),
        ];
        assert!(cases.len() >= 6, "the table needs cases");
        let dir = TempDir::new();
        for (index, (case, text, line, column, message)) in cases.into_iter().enumerate() {
            let path = dir.write(&format!("case{index}.csv"), &text);
            assert_refused(
                read_covariance_csv(&path),
                &path,
                case,
                line,
                column,
                message,
            );
        }
    }

    #[test]
    fn rounding_below_the_tolerance_is_accepted_as_semi_definite() {
        // c11 = c12 = 1: a 2x2 block of eigenvalues 2 and 1 - c22.
        let dir = TempDir::new();
        for (c22, accepted) in [("1", true), ("0.99999999999999", true), ("0.9999", false)] {
            let row = row_with_values("1", &[(3, "1"), (8, c22)]);
            let path = dir.write("cov.csv", &format!("{HEADER}{row}"));
            match read_covariance_csv(&path) {
                Ok(read) => {
                    assert!(accepted, "c22 = {c22} is not semi-definite");
                    assert_eq!(read[0].covariance[(1, 0)], 1.0);
                }
                Err(err) => {
                    assert!(!accepted, "c22 = {c22}: {err}");
                    assert!(err.to_string().contains("in field 3 (c12)"), "{err}");
                }
            }
        }
    }

    #[test]
    fn writer_refuses_what_the_reader_would_refuse() {
        let dir = TempDir::new();
        let path = dir.path("cov.csv");
        let good = random_covariances(2, 32);
        let mut writer = CovarianceCsvWriter::create(&path).expect("creates");
        writer.push(&good[0]).expect("first");
        let mut asymmetric = good[1];
        asymmetric.covariance[(4, 1)] += 1.0;
        let err = writer.push(&asymmetric).expect_err("asymmetric");
        assert_error_at(&err, &path, 3);
        assert!(
            err.to_string().contains("entries (2, 5) and (5, 2) differ"),
            "{err}"
        );
        let mut indefinite = good[1];
        indefinite.covariance[(2, 2)] = -1.0;
        let err = writer.push(&indefinite).expect_err("indefinite");
        assert!(
            err.to_string().contains("not positive semi-definite"),
            "{err}"
        );
        let mut not_finite = good[1];
        not_finite.covariance[(5, 5)] = f64::INFINITY;
        let err = writer.push(&not_finite).expect_err("inf");
        assert!(err.to_string().contains("field 22 (c66)"), "{err}");
        let err = writer.push(&good[0]).expect_err("time going backwards");
        assert!(matches!(
            err.kind(),
            FormatErrorKind::TimeNotIncreasing { .. }
        ));
        writer.push(&good[1]).expect("second");
        writer.finish().expect("finishes");
        assert_eq!(read_covariance_csv(&path).expect("reads"), good);
        let err = write_covariance_csv(dir.path("empty.csv"), &[]).expect_err("no rows");
        assert!(matches!(err.kind(), FormatErrorKind::NoRows));
    }
}
