//! Any trajectory file, told apart by its content, as evo's `tum` and
//! `euroc` modes read them (`evo/tools/file_interface.py`,
//! `read_tum_trajectory_file` and `read_euroc_csv_trajectory`):
//!
//! - [`TrajectoryFormat::Tum`]: `timestamp tx ty tz qx qy qz qw`, seconds,
//!   separated by spaces or tabs, quaternion w last; read by
//!   [`super::tum::read_tum`].
//! - [`TrajectoryFormat::EurocGroundTruth`]: an EuRoC
//!   `state_groundtruth_estimate0/data.csv` (17 columns behind the
//!   `#timestamp, p_RS_R_x [m], ...` header); read by
//!   [`super::euroc::read_groundtruth_csv`], keeping the poses.
//! - [`TrajectoryFormat::EurocPoses`]: any other EuRoC-style CSV of at least
//!   8 comma-separated columns, `timestamp [ns], p x y z [m], q w x y z`,
//!   header optional and columns after the eighth ignored (what evo's
//!   `euroc` mode reads, and what many VIOs write); read by
//!   [`read_euroc_pose_csv`].
//!
//! [`detect_trajectory_format`] looks at the first data row (the first line
//! that is neither blank nor a `#` comment) and the comment line before it:
//! commas make it EuRoC, a header naming `v_RS_R_x` the ground truth; no
//! commas and exactly 8 values make it TUM (evo requires 8 too; later rows
//! may carry more, as OpenVINS's files do). Anything else is refused with
//! the row's line, naming the formats tried. Time is kept in exact integer
//! nanoseconds, where evo converts EuRoC's nanoseconds to `f64` seconds.

use std::path::Path;

use super::euroc::{GROUNDTRUTH_COLUMNS, read_groundtruth_csv};
use super::text_table::{Lines, TableFormat, read_table};
use super::tum::read_tum;
use super::{FormatError, FormatErrorKind};
use crate::data::PoseStamped;

/// The ground truth's position and quaternion columns, time in nanoseconds.
const EUROC_POSE_COLUMNS: [&str; 8] =
    TableFormat::leading_columns(&GROUNDTRUTH_COLUMNS, "timestamp [ns]");

static EUROC_POSE_TABLE: TableFormat = TableFormat::euroc_csv(&EUROC_POSE_COLUMNS).lenient();

/// What a file that matches no format is told.
const UNKNOWN_FORMAT: &str = "expected a trajectory row: TUM (exactly 8 values separated by spaces: timestamp [s] tx ty tz qx qy qz qw) or EuRoC CSV (8 or more comma-separated values: timestamp [ns], p x y z [m], q w x y z); tried TUM, EuRoC ground truth and EuRoC pose CSV";

/// The trajectory file formats [`read_trajectory`] reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TrajectoryFormat {
    /// TUM: `timestamp tx ty tz qx qy qz qw`, seconds, whitespace-separated.
    Tum,
    /// EuRoC `state_groundtruth_estimate0/data.csv`, 17 columns.
    EurocGroundTruth,
    /// EuRoC-style pose CSV: `timestamp [ns], p x y z, q w x y z`, further
    /// columns ignored.
    EurocPoses,
}

/// Which format the trajectory file at `path` is in, by the rules of the
/// module doc. A file without a data row is refused as the readers refuse
/// it ("no data rows").
pub fn detect_trajectory_format(path: impl AsRef<Path>) -> Result<TrajectoryFormat, FormatError> {
    let path = path.as_ref();
    let mut lines = Lines::open(path)?;
    let mut header: Option<String> = None;
    while let Some((line, bytes)) = lines.next_line()? {
        // Invalid UTF-8 is left to the reader, which locates it exactly.
        let text = String::from_utf8_lossy(bytes);
        let text = text.trim_start_matches('\u{feff}').trim();
        if text.is_empty() {
            continue;
        }
        if text.starts_with('#') {
            header = Some(text.to_owned());
            continue;
        }
        return classify_row(text, header.as_deref()).ok_or_else(|| {
            FormatError::new(
                path,
                Some(line),
                Some(1),
                FormatErrorKind::BadText {
                    field: 1,
                    name: "timestamp",
                    text: text.to_owned(),
                    reason: UNKNOWN_FORMAT,
                },
            )
        });
    }
    Err(lines.end_of_file_error(FormatErrorKind::NoRows))
}

/// The format of a first data row `text` (trimmed) behind the comment line
/// `header`, if any format fits.
fn classify_row(text: &str, header: Option<&str>) -> Option<TrajectoryFormat> {
    if text.contains(',') {
        if text.split(',').count() < 8 {
            return None;
        }
        let ground_truth = header.is_some_and(|header| header.contains("v_RS_R_x"));
        return Some(if ground_truth {
            TrajectoryFormat::EurocGroundTruth
        } else {
            TrajectoryFormat::EurocPoses
        });
    }
    (text.split_whitespace().count() == 8).then_some(TrajectoryFormat::Tum)
}

/// Reads a trajectory file of any [`TrajectoryFormat`], detected by
/// [`detect_trajectory_format`], as `world_from_body` poses with time in
/// nanoseconds. The reader of the detected format checks the whole file and
/// names the file, line and column of any problem.
pub fn read_trajectory(path: impl AsRef<Path>) -> Result<Vec<PoseStamped>, FormatError> {
    let path = path.as_ref();
    match detect_trajectory_format(path)? {
        TrajectoryFormat::Tum => read_tum(path),
        TrajectoryFormat::EurocGroundTruth => Ok(read_groundtruth_csv(path)?
            .into_iter()
            .map(|state| PoseStamped {
                timestamp_ns: state.timestamp_ns,
                world_from_body: state.world_from_body,
            })
            .collect()),
        TrajectoryFormat::EurocPoses => read_euroc_pose_csv(path),
    }
}

/// Reads an EuRoC-style pose CSV: per row `timestamp [ns], p_x, p_y, p_z
/// [m], q_w, q_x, q_y, q_z` (`world_from_body`, quaternion w first), commas
/// with optional spaces, columns after the eighth ignored, `#` comment lines
/// (a header among them) anywhere. Quaternions are normalised, except that
/// one already unit to about 1e-12 is kept bit for bit; timestamps must
/// strictly increase; a file without rows is an error.
pub fn read_euroc_pose_csv(path: impl AsRef<Path>) -> Result<Vec<PoseStamped>, FormatError> {
    read_table(path.as_ref(), &EUROC_POSE_TABLE, |timestamp_ns, row| {
        Ok(PoseStamped {
            timestamp_ns,
            world_from_body: row.pose(1, [4, 5, 6, 7])?,
        })
    })
}

#[cfg(test)]
mod tests {
    use nalgebra::{Quaternion, Vector3};

    use super::*;
    use crate::data::GroundTruthState;
    use crate::formats::euroc::write_groundtruth_csv;
    use crate::formats::test_support::{
        TempDir, assert_refused, random_pose, random_timestamps, seeded_rng,
    };
    use crate::formats::tum::write_tum;
    use crate::lie::SO3;

    const REAL_TUM_FILES: [&str; 7] = [
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/trajectories/euroc_mav_MH_01_easy.txt"
        ),
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/trajectories/euroc_mav_MH_05_difficult.txt"
        ),
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/trajectories/euroc_mav_V1_01_easy.txt"
        ),
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/trajectories/kaist_vio_circle.txt"
        ),
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/trajectories/kaist_vio_circle_head.txt"
        ),
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/trajectories/kaist_vio_infinite.txt"
        ),
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/trajectories/kaist_vio_square_fast.txt"
        ),
    ];

    /// The first lines of EuRoC MH_01_easy
    /// `mav0/state_groundtruth_estimate0/data.csv`, as shipped.
    const REAL_GROUNDTRUTH_CSV: &str = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\r\n\
        1403636580838555648,4.688319,-1.786938,0.783338,0.534108,-0.153029,-0.827383,-0.082152,-0.027876,0.033207,0.800006,-0.003172,0.021267,0.078502,-0.025266,0.136696,0.075593\r\n\
        1403636580843555328,4.688177,-1.786770,0.787350,0.534640,-0.152990,-0.826976,-0.082863,-0.029272,0.033992,0.804771,-0.003172,0.021267,0.078502,-0.025266,0.136696,0.075593\r\n";

    #[test]
    fn real_tum_files_are_detected_and_read_as_tum() {
        assert!(REAL_TUM_FILES.len() >= 7, "the property needs files");
        for path in REAL_TUM_FILES {
            assert_eq!(
                detect_trajectory_format(path).ok(),
                Some(TrajectoryFormat::Tum),
                "{path}"
            );
            let poses = read_trajectory(path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(poses, read_tum(path).expect("reads as TUM"), "{path}");
        }
    }

    #[test]
    fn real_euroc_ground_truth_is_detected_and_keeps_the_poses() {
        let dir = TempDir::new();
        let path = dir.write("data.csv", REAL_GROUNDTRUTH_CSV);
        assert_eq!(
            detect_trajectory_format(&path).ok(),
            Some(TrajectoryFormat::EurocGroundTruth)
        );
        let poses = read_trajectory(&path).expect("reads");
        assert_eq!(poses.len(), 2);
        assert_eq!(poses[0].timestamp_ns, 1_403_636_580_838_555_648);
        assert_eq!(
            poses[0].world_from_body.translation.vector,
            Vector3::new(4.688319, -1.786938, 0.783338)
        );
        let expected =
            SO3::new_normalize(Quaternion::new(0.534108, -0.153029, -0.827383, -0.082152));
        assert!(poses[0].world_from_body.rotation.angle_to(&expected) < 1e-12);
        // The same rows without the header are an EuRoC pose CSV: the first
        // eight columns give the same poses.
        let headerless = REAL_GROUNDTRUTH_CSV
            .split_once('\n')
            .map(|(_, rows)| rows)
            .unwrap_or_default();
        let path = dir.write("headerless.csv", headerless);
        assert_eq!(
            detect_trajectory_format(&path).ok(),
            Some(TrajectoryFormat::EurocPoses)
        );
        assert_eq!(read_trajectory(&path).expect("reads"), poses);
    }

    #[test]
    fn written_files_of_each_kind_read_back() {
        let mut rng = seeded_rng(41);
        let poses: Vec<PoseStamped> = random_timestamps(&mut rng, 50)
            .into_iter()
            .map(|timestamp_ns| PoseStamped {
                timestamp_ns,
                world_from_body: random_pose(&mut rng),
            })
            .collect();
        let dir = TempDir::new();
        let tum = dir.path("traj.txt");
        write_tum(&tum, &poses).expect("writes");
        assert_eq!(
            detect_trajectory_format(&tum).ok(),
            Some(TrajectoryFormat::Tum)
        );
        assert_eq!(read_trajectory(&tum).expect("reads"), poses);
        let states: Vec<GroundTruthState> = poses
            .iter()
            .map(|p| GroundTruthState {
                timestamp_ns: p.timestamp_ns,
                world_from_body: p.world_from_body,
                velocity_world: Vector3::new(1.0, 2.0, 3.0),
                gyro_bias: Vector3::zeros(),
                accel_bias: Vector3::zeros(),
            })
            .collect();
        let csv = dir.path("data.csv");
        write_groundtruth_csv(&csv, &states).expect("writes");
        assert_eq!(
            detect_trajectory_format(&csv).ok(),
            Some(TrajectoryFormat::EurocGroundTruth)
        );
        assert_eq!(read_trajectory(&csv).expect("reads"), poses);
    }

    #[test]
    fn euroc_pose_columns_are_the_ground_truths_first_eight_with_time_in_ns() {
        assert_eq!(EUROC_POSE_COLUMNS[0], "timestamp [ns]");
        assert_eq!(EUROC_POSE_COLUMNS[1..], GROUNDTRUTH_COLUMNS[1..8]);
        assert_eq!(EUROC_POSE_COLUMNS[1], "p_RS_R_x [m]");
        assert_eq!(EUROC_POSE_COLUMNS[7], "q_RS_z []");
    }

    #[test]
    fn euroc_pose_csv_reads_w_first_with_or_without_header() {
        let dir = TempDir::new();
        let rows = "1000, 1.0, 2.0, 3.0, 0.0, 1.0, 0.0, 0.0\r\n2000,4,5,6,2,0,0,0,0.5,extra\r\n";
        for (name, text) in [
            (
                "header.csv",
                format!(
                    "\u{feff}#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []\r\n{rows}"
                ),
            ),
            ("bare.csv", rows.to_owned()),
            ("commented.csv", format!("# estimate of some VIO\n\n{rows}")),
        ] {
            let path = dir.write(name, &text);
            assert_eq!(
                detect_trajectory_format(&path).ok(),
                Some(TrajectoryFormat::EurocPoses),
                "{name}"
            );
            let poses = read_trajectory(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(poses.len(), 2);
            assert_eq!(poses[0].timestamp_ns, 1000);
            // w x y z = 0 1 0 0: half a turn about x.
            assert_eq!(
                *poses[0].world_from_body.rotation.quaternion(),
                Quaternion::new(0.0, 1.0, 0.0, 0.0)
            );
            assert_eq!(
                *poses[1].world_from_body.rotation.quaternion(),
                Quaternion::identity()
            );
            assert_eq!(
                poses[1].world_from_body.translation.vector,
                Vector3::new(4.0, 5.0, 6.0)
            );
        }
    }

    #[test]
    fn unknown_or_broken_content_is_refused_with_file_and_line() {
        // (case, file text, line, column, text the message must contain)
        let cases = [
            (
                "three values",
                "# a comment\n1 2 3\n",
                2,
                Some(1),
                "bad text \"1 2 3\" in field 1 (timestamp): expected a trajectory row: TUM",
            ),
            (
                "twelve values (KITTI)",
                "1 0 0 0 0 1 0 0 0 0 1 0\n",
                1,
                Some(1),
                "tried TUM, EuRoC ground truth and EuRoC pose CSV",
            ),
            (
                "three comma values",
                "\n\n1,2,3\n",
                3,
                Some(1),
                "or EuRoC CSV (8 or more comma-separated values",
            ),
            ("empty file", "", 1, None, "no data rows"),
            (
                "comments only",
                "# timestamp tx ty tz qx qy qz qw\n\n",
                3,
                None,
                "no data rows",
            ),
            (
                "TUM row broken further down",
                "1 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n3 0 0 x 0 0 0 1\n",
                3,
                Some(7),
                "bad number \"x\" in field 4 (tz)",
            ),
            (
                "nanoseconds in a TUM file",
                "1403636580838555648 0 0 0 0 0 0 1\n",
                1,
                Some(1),
                "expected decimal seconds within",
            ),
            (
                "seconds in a EuRoC CSV",
                "1403636580.83,0,0,0,1,0,0,0\n",
                1,
                Some(1),
                "expected integer nanoseconds",
            ),
        ];
        let dir = TempDir::new();
        for (index, (case, text, line, column, message)) in cases.into_iter().enumerate() {
            let path = dir.write(&format!("case{index}.txt"), text);
            assert_refused(read_trajectory(&path), &path, case, line, column, message);
        }
        let missing = dir.path("absent.txt");
        let err = read_trajectory(&missing).expect_err("no such file");
        assert!(matches!(
            err.kind(),
            FormatErrorKind::Io { action: "open", .. }
        ));
    }
}
