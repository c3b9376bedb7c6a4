//! TUM trajectories (Sturm et al., the TUM RGB-D benchmark's format, also
//! used by `evo` and OpenVINS): one pose per line,
//!
//! ```text
//! timestamp tx ty tz qx qy qz qw
//! ```
//!
//! time in seconds, translation in metres, the `world_from_body` rotation as
//! a quaternion with w last, separated by spaces or tabs. `#` comment lines
//! may appear anywhere, and rows may carry more than eight columns (KAIST VIO
//! files as converted by OpenVINS name covariance columns in their header);
//! only the first eight are read. Timestamps convert from the decimal text to
//! `i64` nanoseconds exactly, without a round trip through `f64`.

use std::path::Path;

use super::FormatError;
use super::text_table::{
    Cell, HeaderLine, Separator, TableFormat, TableWriter, TimeColumn, read_table, write_rows,
};
use crate::data::PoseStamped;

static TUM_TABLE: TableFormat = TableFormat {
    columns: &["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"],
    separator: Separator::Whitespace,
    header: HeaderLine {
        prefix: "# ",
        separator: " ",
        required: false,
    },
    time: TimeColumn::Seconds,
    extra_columns_allowed: true,
};

/// Reads a TUM trajectory. Quaternions are normalised, except that one
/// already unit to about 1e-12 is kept bit for bit; timestamps must strictly
/// increase; a file without poses is an error.
pub fn read_tum(path: impl AsRef<Path>) -> Result<Vec<PoseStamped>, FormatError> {
    read_table(path.as_ref(), &TUM_TABLE, |timestamp_ns, row| {
        Ok(PoseStamped {
            timestamp_ns,
            world_from_body: row.pose(1, [7, 4, 5, 6])?,
        })
    })
}

/// Writes `poses` as a TUM trajectory; see [`TumWriter`].
pub fn write_tum(path: impl AsRef<Path>, poses: &[PoseStamped]) -> Result<(), FormatError> {
    write_rows(
        TumWriter::create(path),
        poses,
        TumWriter::push,
        TumWriter::finish,
    )
}

/// Streams [`PoseStamped`]s to a TUM trajectory, behind a
/// `# timestamp tx ty tz qx qy qz qw` comment line.
///
/// Seconds are written `{s}.{ns:09}` (exact, negative times included) and
/// floats in Rust's shortest round-trip form, so reading back gives identical
/// poses. Timestamps must strictly increase and values be finite; a refused
/// pose writes nothing. Call [`TumWriter::finish`] to flush and see the last
/// write errors; a trajectory without poses is refused there.
pub struct TumWriter(TableWriter);

impl TumWriter {
    /// Creates (or truncates) the file at `path` and writes the comment line.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, FormatError> {
        TableWriter::create(path.as_ref(), &TUM_TABLE).map(Self)
    }

    /// Appends one pose.
    pub fn push(&mut self, pose: &PoseStamped) -> Result<(), FormatError> {
        let t = pose.world_from_body.translation.vector;
        let q = pose.world_from_body.rotation;
        let values = [t.x, t.y, t.z, q.i, q.j, q.k, q.w];
        self.0.push(pose.timestamp_ns, &values.map(Cell::Number))
    }

    /// Flushes the file; refuses a trajectory without poses.
    pub fn finish(self) -> Result<(), FormatError> {
        self.0.finish()
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Quaternion, Translation3, Vector3};

    use super::*;
    use crate::formats::FormatErrorKind;
    use crate::formats::test_support::{
        TempDir, assert_error_at, assert_refused, random_rotation, random_timestamps, random_value,
        seeded_rng,
    };
    use crate::lie::{SE3, SO3};

    /// (file, poses, first timestamp in ns), the files of
    /// `data/trajectories/`, counted with `grep -vc '^#'`.
    const REAL_TRAJECTORIES: [(&str, usize, i64); 7] = [
        (
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../data/trajectories/euroc_mav_MH_01_easy.txt"
            ),
            36382,
            1_403_636_580_838_560_000,
        ),
        (
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../data/trajectories/euroc_mav_MH_05_difficult.txt"
            ),
            22212,
            1_403_638_519_492_830_000,
        ),
        (
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../data/trajectories/euroc_mav_V1_01_easy.txt"
            ),
            2895,
            1_403_715_273_262_140_000,
        ),
        (
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../data/trajectories/kaist_vio_circle.txt"
            ),
            8361,
            1_598_870_181_883_210_000,
        ),
        (
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../data/trajectories/kaist_vio_circle_head.txt"
            ),
            7010,
            1_598_871_243_216_590_000,
        ),
        (
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../data/trajectories/kaist_vio_infinite.txt"
            ),
            8516,
            1_598_871_591_156_160_000,
        ),
        (
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../data/trajectories/kaist_vio_square_fast.txt"
            ),
            5647,
            1_599_132_717_037_200_000,
        ),
    ];

    #[test]
    fn real_trajectories_parse_with_exact_row_counts_and_first_times() {
        for (path, rows, first_ns) in REAL_TRAJECTORIES {
            let poses = read_tum(path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(poses.len(), rows, "{path}");
            assert_eq!(poses[0].timestamp_ns, first_ns, "{path}");
            for pose in &poses {
                assert!((pose.world_from_body.rotation.norm() - 1.0).abs() < 1e-15);
            }
        }
    }

    #[test]
    fn first_real_pose_reads_x_y_z_w_order() {
        let poses = read_tum(REAL_TRAJECTORIES[0].0).expect("MH_01 parses");
        // 1403636580.83856 4.688319 -1.786938 0.783338 -0.153029 -0.827383 -0.082152 0.534108
        let pose = poses[0].world_from_body;
        assert_eq!(
            pose.translation.vector,
            Vector3::new(4.688319, -1.786938, 0.783338)
        );
        let expected =
            SO3::new_normalize(Quaternion::new(0.534108, -0.153029, -0.827383, -0.082152));
        assert!(pose.rotation.angle_to(&expected) < 1e-12);
    }

    #[test]
    fn comments_anywhere_tabs_and_extra_columns_are_accepted() {
        let dir = TempDir::new();
        let text = "# timestamp(s) tx ty tz qx qy qz qw Pr11 Pr12\n\
            1.5 1 2 3 0 0 0 1 0.1 0.2\n\
            # a comment in the middle\n\
            \t2.5\t4  5 6 0 0 0 1\r\n\
            \n";
        let path = dir.write("traj.txt", text);
        let poses = read_tum(&path).expect("parses");
        assert_eq!(poses.len(), 2);
        assert_eq!(poses[1].timestamp_ns, 2_500_000_000);
        assert_eq!(
            poses[1].world_from_body.translation.vector,
            Vector3::new(4.0, 5.0, 6.0)
        );
    }

    fn random_poses(count: usize, seed: u64) -> Vec<PoseStamped> {
        let mut rng = seeded_rng(seed);
        random_timestamps(&mut rng, count)
            .into_iter()
            .map(|timestamp_ns| PoseStamped {
                timestamp_ns,
                world_from_body: SE3::from_parts(
                    Translation3::from(Vector3::from_fn(|_, _| random_value(&mut rng))),
                    random_rotation(&mut rng),
                ),
            })
            .collect()
    }

    #[test]
    fn tum_round_trip_is_bit_exact_negative_times_included() {
        let poses = random_poses(300, 11);
        assert!(poses.len() >= 300, "the property needs samples");
        assert!(
            poses.iter().any(|p| p.timestamp_ns < 0) && poses.iter().any(|p| p.timestamp_ns > 0)
        );
        let dir = TempDir::new();
        let path = dir.path("traj.txt");
        write_tum(&path, &poses).expect("writes");
        assert_eq!(read_tum(&path).expect("reads"), poses);
        let again = dir.path("again.txt");
        write_tum(&again, &poses).expect("writes");
        assert_eq!(std::fs::read(&path).ok(), std::fs::read(&again).ok());
    }

    #[test]
    fn writer_layout_is_tum_with_exact_seconds() {
        let dir = TempDir::new();
        let path = dir.path("traj.txt");
        let pose = |timestamp_ns| PoseStamped {
            timestamp_ns,
            world_from_body: SE3::from_parts(
                Translation3::new(1.0, -2.5, 0.1),
                SO3::new_unchecked(Quaternion::new(1.0, 0.0, 0.0, 0.0)),
            ),
        };
        let poses = [
            pose(-1_500_000_000),
            pose(-1),
            pose(1_403_636_580_838_560_000),
        ];
        write_tum(&path, &poses).expect("writes");
        assert_eq!(read_tum(&path).expect("reads"), poses);
        assert_eq!(
            std::fs::read_to_string(&path).expect("reads"),
            "# timestamp tx ty tz qx qy qz qw\n\
             -1.500000000 1.0 -2.5 0.1 0.0 0.0 0.0 1.0\n\
             -0.000000001 1.0 -2.5 0.1 0.0 0.0 0.0 1.0\n\
             1403636580.838560000 1.0 -2.5 0.1 0.0 0.0 0.0 1.0\n"
        );
    }

    #[test]
    fn unnormalised_quaternions_are_normalised_on_read() {
        let dir = TempDir::new();
        let path = dir.write("traj.txt", "0 0 0 0 0 0 0 2\n1 0 0 0 0 3 0 4\n");
        let poses = read_tum(&path).expect("parses");
        assert_eq!(
            *poses[0].world_from_body.rotation.quaternion(),
            Quaternion::identity()
        );
        let q = poses[1].world_from_body.rotation;
        assert!((q.w - 0.8).abs() < 1e-15 && (q.j - 0.6).abs() < 1e-15);
    }

    #[test]
    fn malformed_tum_files_are_refused_with_file_and_line() {
        // (case, text, line, column, text the message must contain)
        let cases = [
            (
                "row with 7 columns",
                "# timestamp tx ty tz qx qy qz qw\n1.0 1 2 3 0 0 0 1\n2.0 1 2 3 0 0 0\n",
                3,
                Some(16),
                "missing field 8 (qw): a row needs 8 fields, this one has 7",
            ),
            (
                "bad timestamp",
                "1.0 1 2 3 0 0 0 1\n1.2.3 1 2 3 0 0 0 1\n",
                2,
                Some(1),
                "bad number \"1.2.3\" in field 1 (timestamp), expected decimal seconds",
            ),
            (
                "timestamp out of range",
                "9300000000 1 2 3 0 0 0 1\n",
                1,
                Some(1),
                "bad number \"9300000000\" in field 1 (timestamp)",
            ),
            (
                "time going backwards",
                "1.000000002 1 2 3 0 0 0 1\n1.000000001 1 2 3 0 0 0 1\n",
                2,
                Some(1),
                "timestamp 1000000001 ns is not after the previous row's 1000000002 ns",
            ),
            (
                "duplicate time within a nanosecond",
                "1.0000000001 1 2 3 0 0 0 1\n1.0000000002 1 2 3 0 0 0 1\n",
                2,
                Some(1),
                "timestamp 1000000000 ns is not after",
            ),
            (
                "NaN",
                "1.0 NaN 2 3 0 0 0 1\n",
                1,
                Some(5),
                "non-finite value \"NaN\" in field 2 (tx)",
            ),
            (
                "inf",
                "1.0 1 2 3 0 0 -inf 1\n",
                1,
                Some(15),
                "non-finite value \"-inf\" in field 7 (qz)",
            ),
            (
                "zero quaternion",
                "1.0 1 2 3 0 0 0 1\n2.0 1 2 3 0.0 0 0 0\n",
                2,
                Some(11),
                "quaternion in fields 5..8 (qx, ...) has norm 0e0",
            ),
            ("empty file", "", 1, None, "no data rows"),
            (
                "comments only",
                "# timestamp tx ty tz qx qy qz qw\n\n",
                3,
                None,
                "no data rows",
            ),
        ];
        let dir = TempDir::new();
        for (index, (case, text, line, column, message)) in cases.into_iter().enumerate() {
            let path = dir.write(&format!("case{index}.txt"), text);
            assert_refused(read_tum(&path), &path, case, line, column, message);
        }
    }

    #[test]
    fn writer_refuses_time_that_does_not_increase() {
        let dir = TempDir::new();
        let path = dir.path("traj.txt");
        let poses = random_poses(2, 12);
        let err = write_tum(&path, &[poses[1], poses[0]]).expect_err("backwards");
        assert!(matches!(
            err.kind(),
            FormatErrorKind::TimeNotIncreasing { .. }
        ));
        assert_error_at(&err, &path, 3);
    }
}
