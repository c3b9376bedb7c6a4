//! EuRoC ASL (MAV) dataset folders, as the ETH ASL EuRoC MAV dataset ships
//! them (Burri et al., "The EuRoC micro aerial vehicle datasets", IJRR 2016):
//!
//! ```text
//! <root>/mav0/imu0/data.csv                         ImuSample rows
//! <root>/mav0/imu0/sensor.yaml                      see formats::yaml
//! <root>/mav0/cam0/data.csv, cam1/data.csv          timestamp, image file name
//! <root>/mav0/cam0/data/<timestamp_ns>.png          the images
//! <root>/mav0/state_groundtruth_estimate0/data.csv  GroundTruthState rows
//! ```
//!
//! Timestamps are integer nanoseconds. In the ground truth, `p_RS_R` and
//! `q_RS` are the body (IMU) pose in the world frame (`world_from_body`,
//! quaternion written w first), `v_RS_R` the world-frame velocity, and
//! `b_w_RS_S`, `b_a_RS_S` the gyro and accelerometer biases.
//!
//! Readers accept the real files (comment header, spaces after commas, CRLF,
//! blank trailing lines) and check the header, the field count, numbers
//! (finite, timestamps integers) and strictly increasing time. Writers stream
//! rows and write the headers exactly as the dataset does.

use std::path::{Path, PathBuf};

use super::FormatError;
use super::text_table::{Cell, TableFormat, TableWriter, read_table, write_rows};
use crate::data::{GroundTruthState, ImuSample};

static IMU_TABLE: TableFormat = TableFormat::euroc_csv(&[
    "timestamp [ns]",
    "w_RS_S_x [rad s^-1]",
    "w_RS_S_y [rad s^-1]",
    "w_RS_S_z [rad s^-1]",
    "a_RS_S_x [m s^-2]",
    "a_RS_S_y [m s^-2]",
    "a_RS_S_z [m s^-2]",
]);

/// The columns of the ground truth; its first eight are also those of an
/// EuRoC-style pose CSV (`super::trajectory_file`).
pub(crate) const GROUNDTRUTH_COLUMNS: [&str; 17] = [
    "timestamp",
    "p_RS_R_x [m]",
    "p_RS_R_y [m]",
    "p_RS_R_z [m]",
    "q_RS_w []",
    "q_RS_x []",
    "q_RS_y []",
    "q_RS_z []",
    "v_RS_R_x [m s^-1]",
    "v_RS_R_y [m s^-1]",
    "v_RS_R_z [m s^-1]",
    "b_w_RS_S_x [rad s^-1]",
    "b_w_RS_S_y [rad s^-1]",
    "b_w_RS_S_z [rad s^-1]",
    "b_a_RS_S_x [m s^-2]",
    "b_a_RS_S_y [m s^-2]",
    "b_a_RS_S_z [m s^-2]",
];

static GROUNDTRUTH_TABLE: TableFormat =
    TableFormat::euroc_csv(&GROUNDTRUTH_COLUMNS).header_joined_by(", ");

static CAMERA_TABLE: TableFormat = TableFormat::euroc_csv(&["timestamp [ns]", "filename"]);

/// One of the two cameras of the EuRoC stereo rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EurocCamera {
    /// `cam0`, the left camera.
    Cam0,
    /// `cam1`, the right camera.
    Cam1,
}

impl EurocCamera {
    /// The sensor folder name: `cam0` or `cam1`.
    pub fn folder_name(self) -> &'static str {
        match self {
            Self::Cam0 => "cam0",
            Self::Cam1 => "cam1",
        }
    }
}

/// The standard paths of an EuRoC ASL dataset folder, so that no caller
/// builds them by hand.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EurocPaths {
    root: PathBuf,
}

impl EurocPaths {
    /// The layout under `root`, the folder that contains `mav0`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The dataset root, the folder that contains `mav0`.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `<root>/mav0/imu0/data.csv`.
    pub fn imu_csv(&self) -> PathBuf {
        self.sensor_dir("imu0").join("data.csv")
    }

    /// `<root>/mav0/imu0/sensor.yaml`.
    pub fn imu_sensor_yaml(&self) -> PathBuf {
        self.sensor_dir("imu0").join("sensor.yaml")
    }

    /// `<root>/mav0/state_groundtruth_estimate0/data.csv`.
    pub fn groundtruth_csv(&self) -> PathBuf {
        self.sensor_dir("state_groundtruth_estimate0")
            .join("data.csv")
    }

    /// `<root>/mav0/state_groundtruth_estimate0/sensor.yaml`.
    pub fn groundtruth_sensor_yaml(&self) -> PathBuf {
        self.sensor_dir("state_groundtruth_estimate0")
            .join("sensor.yaml")
    }

    /// `<root>/mav0/cam0/data.csv` (or `cam1`).
    pub fn camera_csv(&self, camera: EurocCamera) -> PathBuf {
        self.sensor_dir(camera.folder_name()).join("data.csv")
    }

    /// `<root>/mav0/cam0/sensor.yaml` (or `cam1`).
    pub fn camera_sensor_yaml(&self, camera: EurocCamera) -> PathBuf {
        self.sensor_dir(camera.folder_name()).join("sensor.yaml")
    }

    /// `<root>/mav0/cam0/data`, the folder of the images (or `cam1`).
    pub fn camera_image_dir(&self, camera: EurocCamera) -> PathBuf {
        self.sensor_dir(camera.folder_name()).join("data")
    }

    /// `<root>/mav0/cam0/data/<filename>`, the image a camera CSV row names
    /// (or `cam1`).
    pub fn camera_image(&self, camera: EurocCamera, filename: &str) -> PathBuf {
        self.camera_image_dir(camera).join(filename)
    }

    /// Creates the sensor folders (`imu0`, `cam0/data`, `cam1/data`,
    /// `state_groundtruth_estimate0`) and their parents, as a writer needs
    /// them; folders already there are fine.
    pub fn create_dirs(&self) -> Result<(), FormatError> {
        let dirs = [
            self.sensor_dir("imu0"),
            self.camera_image_dir(EurocCamera::Cam0),
            self.camera_image_dir(EurocCamera::Cam1),
            self.sensor_dir("state_groundtruth_estimate0"),
        ];
        for dir in dirs {
            std::fs::create_dir_all(&dir).map_err(|e| FormatError::io(&dir, "create", e))?;
        }
        Ok(())
    }

    fn sensor_dir(&self, sensor: &str) -> PathBuf {
        self.root.join("mav0").join(sensor)
    }
}

/// The EuRoC image file name for an image taken at `timestamp_ns`:
/// `<timestamp_ns>.png`.
pub fn euroc_image_filename(timestamp_ns: i64) -> String {
    format!("{timestamp_ns}.png")
}

/// Reads an EuRoC `imu0/data.csv`: timestamp (ns), gyro x y z (rad/s),
/// accelerometer x y z (m/s^2), IMU frame.
pub fn read_imu_csv(path: impl AsRef<Path>) -> Result<Vec<ImuSample>, FormatError> {
    read_table(path.as_ref(), &IMU_TABLE, |timestamp_ns, row| {
        Ok(ImuSample {
            timestamp_ns,
            gyro: row.vector3(1)?,
            accel: row.vector3(4)?,
        })
    })
}

/// Writes `samples` as an EuRoC `imu0/data.csv`; see [`ImuCsvWriter`].
pub fn write_imu_csv(path: impl AsRef<Path>, samples: &[ImuSample]) -> Result<(), FormatError> {
    write_rows(
        ImuCsvWriter::create(path),
        samples,
        ImuCsvWriter::push,
        ImuCsvWriter::finish,
    )
}

/// Streams [`ImuSample`]s to an EuRoC `imu0/data.csv`, for recordings too
/// long to hold in memory.
///
/// Timestamps must strictly increase and values be finite; a refused sample
/// writes nothing. Call [`ImuCsvWriter::finish`] to flush and see the last
/// write errors; a file without samples is refused there.
pub struct ImuCsvWriter(TableWriter);

impl ImuCsvWriter {
    /// Creates (or truncates) the file at `path` and writes the header.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, FormatError> {
        TableWriter::create(path.as_ref(), &IMU_TABLE).map(Self)
    }

    /// Appends one sample.
    pub fn push(&mut self, sample: &ImuSample) -> Result<(), FormatError> {
        let (g, a) = (sample.gyro, sample.accel);
        self.0.push(
            sample.timestamp_ns,
            &[g.x, g.y, g.z, a.x, a.y, a.z].map(Cell::Number),
        )
    }

    /// Flushes the file; refuses a file without samples.
    pub fn finish(self) -> Result<(), FormatError> {
        self.0.finish()
    }
}

/// Reads an EuRoC `state_groundtruth_estimate0/data.csv`: timestamp (ns),
/// position (m), quaternion w x y z, velocity (m/s), gyro bias (rad/s),
/// accelerometer bias (m/s^2). Quaternions are normalised, except that one
/// already unit to about 1e-12 is kept bit for bit.
pub fn read_groundtruth_csv(path: impl AsRef<Path>) -> Result<Vec<GroundTruthState>, FormatError> {
    read_table(path.as_ref(), &GROUNDTRUTH_TABLE, |timestamp_ns, row| {
        Ok(GroundTruthState {
            timestamp_ns,
            world_from_body: row.pose(1, [4, 5, 6, 7])?,
            velocity_world: row.vector3(8)?,
            gyro_bias: row.vector3(11)?,
            accel_bias: row.vector3(14)?,
        })
    })
}

/// Writes `states` as an EuRoC `state_groundtruth_estimate0/data.csv`; see
/// [`GroundTruthCsvWriter`].
pub fn write_groundtruth_csv(
    path: impl AsRef<Path>,
    states: &[GroundTruthState],
) -> Result<(), FormatError> {
    write_rows(
        GroundTruthCsvWriter::create(path),
        states,
        GroundTruthCsvWriter::push,
        GroundTruthCsvWriter::finish,
    )
}

/// Streams [`GroundTruthState`]s to an EuRoC
/// `state_groundtruth_estimate0/data.csv`, quaternion written w x y z.
///
/// Same rules as [`ImuCsvWriter`].
pub struct GroundTruthCsvWriter(TableWriter);

impl GroundTruthCsvWriter {
    /// Creates (or truncates) the file at `path` and writes the header.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, FormatError> {
        TableWriter::create(path.as_ref(), &GROUNDTRUTH_TABLE).map(Self)
    }

    /// Appends one state.
    pub fn push(&mut self, state: &GroundTruthState) -> Result<(), FormatError> {
        let p = state.world_from_body.translation.vector;
        let q = state.world_from_body.rotation;
        let (v, bw, ba) = (state.velocity_world, state.gyro_bias, state.accel_bias);
        let values = [
            p.x, p.y, p.z, q.w, q.i, q.j, q.k, v.x, v.y, v.z, bw.x, bw.y, bw.z, ba.x, ba.y, ba.z,
        ];
        self.0.push(state.timestamp_ns, &values.map(Cell::Number))
    }

    /// Flushes the file; refuses a file without states.
    pub fn finish(self) -> Result<(), FormatError> {
        self.0.finish()
    }
}

/// Reads an EuRoC `cam0/data.csv` (or `cam1`): `(timestamp_ns, filename)`
/// per image, the file name relative to
/// [`EurocPaths::camera_image_dir`].
pub fn read_camera_csv(path: impl AsRef<Path>) -> Result<Vec<(i64, String)>, FormatError> {
    read_table(path.as_ref(), &CAMERA_TABLE, |timestamp_ns, row| {
        Ok((timestamp_ns, row.text(1)?.to_owned()))
    })
}

/// Writes `(timestamp_ns, filename)` rows as an EuRoC `cam0/data.csv`; see
/// [`CameraCsvWriter`].
pub fn write_camera_csv(
    path: impl AsRef<Path>,
    images: &[(i64, String)],
) -> Result<(), FormatError> {
    write_rows(
        CameraCsvWriter::create(path),
        images,
        |writer, (timestamp_ns, filename)| writer.push(*timestamp_ns, filename),
        CameraCsvWriter::finish,
    )
}

/// Streams image rows to an EuRoC `cam0/data.csv` (or `cam1`).
///
/// Same rules as [`ImuCsvWriter`]; a file name must also be non-empty,
/// without commas, control characters or surrounding whitespace.
pub struct CameraCsvWriter(TableWriter);

impl CameraCsvWriter {
    /// Creates (or truncates) the file at `path` and writes the header.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, FormatError> {
        TableWriter::create(path.as_ref(), &CAMERA_TABLE).map(Self)
    }

    /// Appends the image taken at `timestamp_ns` and stored as `filename`
    /// (EuRoC names it [`euroc_image_filename`]`(timestamp_ns)`).
    pub fn push(&mut self, timestamp_ns: i64, filename: &str) -> Result<(), FormatError> {
        self.0.push(timestamp_ns, &[Cell::Text(filename)])
    }

    /// Flushes the file; refuses a file without images.
    pub fn finish(self) -> Result<(), FormatError> {
        self.0.finish()
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Quaternion, Vector3};
    use rand::RngExt;

    use super::*;
    use crate::formats::FormatErrorKind;
    use crate::formats::test_support::{
        TempDir, assert_error_at, assert_refused, random_pose, random_timestamps, random_value,
        seeded_rng,
    };
    use crate::lie::SO3;

    /// The first lines of EuRoC MH_01_easy `mav0/imu0/data.csv`, as shipped
    /// (CRLF line endings).
    const REAL_IMU_CSV: &str = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\r\n\
        1403636579758555392,-0.099134701513277898,0.14730578886832138,0.02722713633111154,8.1476917083333333,-0.37592158333333331,-2.4026292499999999\r\n\
        1403636579763555584,-0.099134701513277898,0.14032447186034408,0.029321531433504733,8.033280791666666,-0.40861041666666664,-2.4026292499999999\r\n\
        1403636579768555520,-0.098436569812480182,0.12775810124598494,0.037699111843077518,7.8861810416666662,-0.42495483333333334,-2.4353180833333332\r\n";

    /// The first lines of EuRoC MH_01_easy
    /// `mav0/state_groundtruth_estimate0/data.csv`, as shipped.
    const REAL_GROUNDTRUTH_CSV: &str = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\r\n\
        1403636580838555648,4.688319,-1.786938,0.783338,0.534108,-0.153029,-0.827383,-0.082152,-0.027876,0.033207,0.800006,-0.003172,0.021267,0.078502,-0.025266,0.136696,0.075593\r\n\
        1403636580843555328,4.688177,-1.786770,0.787350,0.534640,-0.152990,-0.826976,-0.082863,-0.029272,0.033992,0.804771,-0.003172,0.021267,0.078502,-0.025266,0.136696,0.075593\r\n\
        \r\n";

    /// The first lines of EuRoC MH_01_easy `mav0/cam0/data.csv`, as shipped.
    const REAL_CAMERA_CSV: &str = "#timestamp [ns],filename\r\n\
        1403636579763555584,1403636579763555584.png\r\n\
        1403636579813555456,1403636579813555456.png\r\n";

    // The literals carry the file's digits, beyond f64 precision, to show
    // that parsing the text gives what Rust makes of the same literal.
    #[allow(clippy::excessive_precision)]
    #[test]
    fn real_euroc_imu_csv_parses_with_crlf() {
        let dir = TempDir::new();
        let path = dir.write("data.csv", REAL_IMU_CSV);
        let samples = read_imu_csv(&path).expect("the real EuRoC IMU file parses");
        assert_eq!(samples.len(), 3);
        assert_eq!(
            samples[0],
            ImuSample {
                timestamp_ns: 1_403_636_579_758_555_392,
                gyro: Vector3::new(
                    -0.099134701513277898,
                    0.14730578886832138,
                    0.02722713633111154
                ),
                accel: Vector3::new(
                    8.1476917083333333,
                    -0.37592158333333331,
                    -2.4026292499999999
                ),
            }
        );
        assert_eq!(samples[2].timestamp_ns, 1_403_636_579_768_555_520);
    }

    #[test]
    fn euroc_csv_accepts_spaces_after_commas_and_blank_lines() {
        let dir = TempDir::new();
        let text = "# timestamp [ns], w_RS_S_x [rad s^-1], w_RS_S_y [rad s^-1], w_RS_S_z [rad s^-1], a_RS_S_x [m s^-2], a_RS_S_y [m s^-2], a_RS_S_z [m s^-2]\r\n\
            \r\n\
            10, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6\r\n\
            20 , -1 ,\t2 , 3, 4, 5, 6\r\n\
            \r\n\
            \r\n";
        let path = dir.write("data.csv", text);
        let samples = read_imu_csv(&path).expect("spaced CSV parses");
        assert_eq!(samples.len(), 2);
        assert_eq!(samples[1].gyro, Vector3::new(-1.0, 2.0, 3.0));
    }

    #[test]
    fn real_euroc_groundtruth_csv_parses_with_w_first_quaternion() {
        let dir = TempDir::new();
        let path = dir.write("data.csv", REAL_GROUNDTRUTH_CSV);
        let states = read_groundtruth_csv(&path).expect("the real EuRoC ground truth parses");
        assert_eq!(states.len(), 2);
        let first = &states[0];
        assert_eq!(first.timestamp_ns, 1_403_636_580_838_555_648);
        assert_eq!(
            first.world_from_body.translation.vector,
            Vector3::new(4.688319, -1.786938, 0.783338)
        );
        let expected_rotation =
            SO3::new_normalize(Quaternion::new(0.534108, -0.153029, -0.827383, -0.082152));
        assert!(first.world_from_body.rotation.angle_to(&expected_rotation) < 1e-12);
        assert!((first.world_from_body.rotation.norm() - 1.0).abs() < 1e-15);
        assert_eq!(
            first.velocity_world,
            Vector3::new(-0.027876, 0.033207, 0.800006)
        );
        assert_eq!(first.gyro_bias, Vector3::new(-0.003172, 0.021267, 0.078502));
        assert_eq!(
            first.accel_bias,
            Vector3::new(-0.025266, 0.136696, 0.075593)
        );
    }

    #[test]
    fn real_euroc_camera_csv_parses() {
        let dir = TempDir::new();
        let path = dir.write("data.csv", REAL_CAMERA_CSV);
        let images = read_camera_csv(&path).expect("the real EuRoC camera file parses");
        assert_eq!(
            images,
            [
                (
                    1_403_636_579_763_555_584,
                    "1403636579763555584.png".to_owned()
                ),
                (
                    1_403_636_579_813_555_456,
                    "1403636579813555456.png".to_owned()
                ),
            ]
        );
        assert_eq!(euroc_image_filename(images[0].0), images[0].1);
    }

    fn random_imu_samples(count: usize, seed: u64) -> Vec<ImuSample> {
        let mut rng = seeded_rng(seed);
        random_timestamps(&mut rng, count)
            .into_iter()
            .map(|timestamp_ns| ImuSample {
                timestamp_ns,
                gyro: Vector3::from_fn(|_, _| random_value(&mut rng)),
                accel: Vector3::from_fn(|_, _| random_value(&mut rng)),
            })
            .collect()
    }

    fn random_groundtruth(count: usize, seed: u64) -> Vec<GroundTruthState> {
        let mut rng = seeded_rng(seed);
        random_timestamps(&mut rng, count)
            .into_iter()
            .map(|timestamp_ns| GroundTruthState {
                timestamp_ns,
                world_from_body: random_pose(&mut rng),
                velocity_world: Vector3::from_fn(|_, _| random_value(&mut rng)),
                gyro_bias: Vector3::from_fn(|_, _| random_value(&mut rng)),
                accel_bias: Vector3::from_fn(|_, _| random_value(&mut rng)),
            })
            .collect()
    }

    #[test]
    fn imu_csv_round_trip_is_bit_exact() {
        let samples = random_imu_samples(300, 1);
        assert!(samples.len() >= 300, "the property needs samples");
        let dir = TempDir::new();
        let path = dir.path("data.csv");
        write_imu_csv(&path, &samples).expect("random samples write");
        assert_eq!(read_imu_csv(&path).expect("written file reads"), samples);
    }

    #[test]
    fn groundtruth_csv_round_trip_is_bit_exact() {
        let states = random_groundtruth(300, 2);
        assert!(states.len() >= 300, "the property needs samples");
        let dir = TempDir::new();
        let path = dir.path("data.csv");
        write_groundtruth_csv(&path, &states).expect("random states write");
        assert_eq!(
            read_groundtruth_csv(&path).expect("written file reads"),
            states
        );
    }

    #[test]
    fn camera_csv_round_trip_is_exact() {
        let mut rng = seeded_rng(3);
        let images: Vec<(i64, String)> = random_timestamps(&mut rng, 300)
            .into_iter()
            .map(|t| {
                let name = if rng.random_bool(0.5) {
                    euroc_image_filename(t)
                } else {
                    format!("frame {}.png", rng.random_range(0..10_000))
                };
                (t, name)
            })
            .collect();
        assert!(images.len() >= 300, "the property needs samples");
        let dir = TempDir::new();
        let path = dir.path("data.csv");
        write_camera_csv(&path, &images).expect("random rows write");
        assert_eq!(read_camera_csv(&path).expect("written file reads"), images);
    }

    #[allow(clippy::excessive_precision)]
    #[test]
    fn writers_are_deterministic_and_write_the_real_headers() {
        let dir = TempDir::new();
        let sample = ImuSample {
            timestamp_ns: 1_403_636_579_758_555_392,
            gyro: Vector3::new(-0.099134701513277898, 0.1, 1e-7),
            accel: Vector3::new(8.1476917083333333, -0.0, 1e20),
        };
        let (a, b) = (dir.path("a.csv"), dir.path("b.csv"));
        write_imu_csv(&a, &[sample]).expect("writes");
        write_imu_csv(&b, &[sample]).expect("writes");
        let text = std::fs::read_to_string(&a).expect("reads back");
        assert_eq!(std::fs::read(&b).expect("reads back"), text.as_bytes());
        assert_eq!(
            text,
            "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n\
             1403636579758555392,-0.0991347015132779,0.1,1e-7,8.147691708333333,-0.0,1e20\n"
        );
        let gt = dir.path("gt.csv");
        write_groundtruth_csv(&gt, &random_groundtruth(1, 4)).expect("writes");
        let gt_text = std::fs::read_to_string(&gt).expect("reads back");
        let header = REAL_GROUNDTRUTH_CSV.lines().next().expect("has a header");
        assert_eq!(gt_text.lines().next(), Some(header.trim_end()));
        let cam = dir.path("cam.csv");
        write_camera_csv(&cam, &[(5, euroc_image_filename(5))]).expect("writes");
        assert_eq!(
            std::fs::read_to_string(&cam).expect("reads back"),
            "#timestamp [ns],filename\n5,5.png\n"
        );
    }

    #[test]
    fn streaming_writer_refuses_time_going_backwards_and_keeps_going() {
        let dir = TempDir::new();
        let path = dir.path("data.csv");
        let samples = random_imu_samples(3, 5);
        let mut writer = ImuCsvWriter::create(&path).expect("creates");
        writer.push(&samples[0]).expect("first sample");
        writer.push(&samples[1]).expect("second sample");
        for refused in [samples[0], samples[1]] {
            let err = writer.push(&refused).expect_err("time must increase");
            assert!(matches!(
                err.kind(),
                FormatErrorKind::TimeNotIncreasing { .. }
            ));
            assert_error_at(&err, &path, 4);
        }
        let mut not_finite = samples[2];
        not_finite.accel.y = f64::NAN;
        let err = writer.push(&not_finite).expect_err("NaN is refused");
        assert!(
            err.to_string().contains("field 6 (a_RS_S_y [m s^-2])"),
            "{err}"
        );
        writer.push(&samples[2]).expect("third sample");
        writer.finish().expect("finishes");
        assert_eq!(read_imu_csv(&path).expect("reads"), samples);
    }

    #[test]
    fn writers_refuse_what_readers_would_refuse() {
        let dir = TempDir::new();
        let path = dir.path("empty.csv");
        let err = write_imu_csv(&path, &[]).expect_err("no samples");
        assert!(matches!(err.kind(), FormatErrorKind::NoRows));
        assert_error_at(&err, &path, 2);
        let path = dir.path("cam.csv");
        for bad in ["", "a,b.png", " a.png", "a\nb.png"] {
            let err = write_camera_csv(&path, &[(1, bad.to_owned())]).expect_err("bad name");
            assert!(
                matches!(err.kind(), FormatErrorKind::BadText { .. }),
                "{err}"
            );
            assert_error_at(&err, &path, 2);
        }
        let mut state = random_groundtruth(1, 6)[0];
        state.gyro_bias.z = f64::INFINITY;
        let err = write_groundtruth_csv(dir.path("gt.csv"), &[state]).expect_err("inf");
        assert!(err.to_string().contains("b_w_RS_S_z"), "{err}");
    }

    #[test]
    fn paths_follow_the_euroc_layout() {
        let paths = EurocPaths::new("/data/MH_01_easy");
        let root = Path::new("/data/MH_01_easy/mav0");
        assert_eq!(paths.root(), Path::new("/data/MH_01_easy"));
        assert_eq!(paths.imu_csv(), root.join("imu0/data.csv"));
        assert_eq!(paths.imu_sensor_yaml(), root.join("imu0/sensor.yaml"));
        assert_eq!(
            paths.groundtruth_csv(),
            root.join("state_groundtruth_estimate0/data.csv")
        );
        assert_eq!(
            paths.groundtruth_sensor_yaml(),
            root.join("state_groundtruth_estimate0/sensor.yaml")
        );
        assert_eq!(
            paths.camera_csv(EurocCamera::Cam1),
            root.join("cam1/data.csv")
        );
        assert_eq!(
            paths.camera_sensor_yaml(EurocCamera::Cam0),
            root.join("cam0/sensor.yaml")
        );
        assert_eq!(
            paths.camera_image(EurocCamera::Cam0, &euroc_image_filename(7)),
            root.join("cam0/data/7.png")
        );
    }

    #[test]
    fn created_dirs_take_every_file_of_a_recording() {
        let dir = TempDir::new();
        let paths = EurocPaths::new(dir.path("MH_sim"));
        paths.create_dirs().expect("creates");
        paths.create_dirs().expect("creating again is fine");
        write_imu_csv(paths.imu_csv(), &random_imu_samples(2, 7)).expect("imu");
        write_groundtruth_csv(paths.groundtruth_csv(), &random_groundtruth(2, 8)).expect("gt");
        for camera in [EurocCamera::Cam0, EurocCamera::Cam1] {
            write_camera_csv(paths.camera_csv(camera), &[(1, euroc_image_filename(1))])
                .expect("camera");
            assert!(paths.camera_image_dir(camera).is_dir());
        }
    }

    type Reader = fn(&Path) -> Result<(), FormatError>;

    fn imu(path: &Path) -> Result<(), FormatError> {
        read_imu_csv(path).map(drop)
    }

    fn groundtruth(path: &Path) -> Result<(), FormatError> {
        read_groundtruth_csv(path).map(drop)
    }

    fn camera(path: &Path) -> Result<(), FormatError> {
        read_camera_csv(path).map(drop)
    }

    const IMU_HEADER: &str = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\r\n";
    const GT_HEADER: &str = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\r\n";
    const IMU_ROW: &str = "1403636579758555392,-0.0991,0.1473,0.0272,8.1476,-0.3759,-2.4026\r\n";
    const GT_ROW: &str = "1403636580838555648,4.688319,-1.786938,0.783338,0.534108,-0.153029,-0.827383,-0.082152,-0.027876,0.033207,0.800006,-0.003172,0.021267,0.078502,-0.025266,0.136696,0.075593\r\n";

    /// (case, reader, file text, line, column, text the message must contain)
    type Case = (
        &'static str,
        Reader,
        String,
        usize,
        Option<usize>,
        &'static str,
    );

    fn malformed_cases() -> Vec<Case> {
        vec![
            (
                "missing column",
                imu,
                format!("{IMU_HEADER}1403636579758555392,-0.0991,0.1473,0.0272,8.1476,-0.3759\r\n"),
                2,
                Some(57),
                "missing field 7 (a_RS_S_z [m s^-2]): a row needs 7 fields, this one has 6",
            ),
            (
                "extra column",
                imu,
                format!("{IMU_HEADER}{IMU_ROW}1403636579763555584,1,2,3,4,5,6,7\r\n"),
                3,
                Some(33),
                "unexpected field 8: a row has exactly 7 fields",
            ),
            (
                "bad number",
                imu,
                format!(
                    "{IMU_HEADER}{IMU_ROW}1403636579763555584,-0.0991,1.2.3,0.0272,8.1476,-0.3759,-2.4026\r\n"
                ),
                3,
                Some(29),
                "bad number \"1.2.3\" in field 3 (w_RS_S_y [rad s^-1]), expected a decimal number",
            ),
            (
                "empty value",
                imu,
                format!(
                    "{IMU_HEADER}1403636579758555392,-0.0991,,0.0272,8.1476,-0.3759,-2.4026\r\n"
                ),
                2,
                Some(29),
                "bad number \"\" in field 3",
            ),
            (
                "float timestamp",
                imu,
                format!(
                    "{IMU_HEADER}1403636579.758555392,-0.0991,0.1473,0.0272,8.1476,-0.3759,-2.4026\r\n"
                ),
                2,
                Some(1),
                "bad number \"1403636579.758555392\" in field 1 (timestamp [ns]), expected integer nanoseconds",
            ),
            (
                "non-monotonic time",
                imu,
                format!("{IMU_HEADER}{IMU_ROW}1403636579758555391,1,2,3,4,5,6\r\n"),
                3,
                Some(1),
                "timestamp 1403636579758555391 ns is not after the previous row's 1403636579758555392 ns",
            ),
            (
                "duplicate time",
                groundtruth,
                format!("{GT_HEADER}{GT_ROW}{GT_ROW}"),
                3,
                Some(1),
                "is not after the previous row's 1403636580838555648 ns",
            ),
            (
                "NaN",
                groundtruth,
                format!(
                    "{GT_HEADER}1403636580838555648,4.688319,-1.786938,0.783338,0.534108,-0.153029,-0.827383,-0.082152,nan,0.033207,0.800006,-0.003172,0.021267,0.078502,-0.025266,0.136696,0.075593\r\n"
                ),
                2,
                Some(88),
                "non-finite value \"nan\" in field 9 (v_RS_R_x [m s^-1])",
            ),
            (
                "inf",
                imu,
                format!(
                    "{IMU_HEADER}\r\n\r\n1403636579758555392,-0.0991,0.1473,0.0272,inf,-0.3759,-2.4026\r\n"
                ),
                4,
                Some(43),
                "non-finite value \"inf\" in field 5 (a_RS_S_x [m s^-2])",
            ),
            (
                "overflowing number",
                imu,
                format!(
                    "{IMU_HEADER}1403636579758555392,1e400,0.1473,0.0272,1,-0.3759,-2.4026\r\n"
                ),
                2,
                Some(21),
                "non-finite value \"1e400\" in field 2",
            ),
            (
                "empty file",
                imu,
                String::new(),
                1,
                None,
                "wrong header: expected `#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]`, found the end of the file",
            ),
            (
                "header only",
                camera,
                "#timestamp [ns],filename\r\n".to_owned(),
                2,
                None,
                "no data rows before the end of the file",
            ),
            (
                "wrong header (ground truth given an IMU file)",
                groundtruth,
                format!("{IMU_HEADER}{IMU_ROW}"),
                1,
                Some(2),
                "wrong header: expected `#timestamp, p_RS_R_x [m], p_RS_R_y [m]",
            ),
            (
                "missing header",
                imu,
                IMU_ROW.to_owned(),
                1,
                Some(1),
                "wrong header: expected `#timestamp [ns],",
            ),
            (
                "zero quaternion",
                groundtruth,
                format!(
                    "{GT_HEADER}1403636580838555648,4.688319,-1.786938,0.783338,0.0,0.0,-0.0,0,-0.027876,0.033207,0.800006,-0.003172,0.021267,0.078502,-0.025266,0.136696,0.075593\r\n"
                ),
                2,
                Some(49),
                "quaternion in fields 5..8 (q_RS_w [], ...) has norm 0e0",
            ),
            (
                "empty file name",
                camera,
                "#timestamp [ns],filename\r\n1403636579763555584, \r\n".to_owned(),
                2,
                Some(22),
                "bad text \"\" in field 2 (filename)",
            ),
        ]
    }

    #[test]
    fn malformed_euroc_tables_are_refused_with_file_line_and_column() {
        let cases = malformed_cases();
        assert!(cases.len() >= 12, "the table needs cases");
        let dir = TempDir::new();
        for (index, (case, read, text, line, column, message)) in cases.into_iter().enumerate() {
            let path = dir.write(&format!("case{index}.csv"), &text);
            assert_refused(read(&path), &path, case, line, column, message);
        }
    }

    #[test]
    fn invalid_utf8_is_refused_with_its_line_and_column() {
        let dir = TempDir::new();
        let path = dir.path("data.csv");
        std::fs::write(&path, b"#timestamp [ns],filename\n1,ab\xff.png\n").expect("writes");
        let err = read_camera_csv(&path).expect_err("not UTF-8");
        assert!(matches!(err.kind(), FormatErrorKind::NotUtf8));
        assert_error_at(&err, &path, 2);
        assert_eq!(err.column(), Some(5));
    }

    #[test]
    fn missing_file_error_names_the_path() {
        let dir = TempDir::new();
        let path = dir.path("absent/data.csv");
        let err = read_imu_csv(&path).expect_err("no such file");
        assert!(matches!(
            err.kind(),
            FormatErrorKind::Io { action: "open", .. }
        ));
        assert!(
            err.to_string()
                .starts_with(&format!("{}: cannot open", path.display()))
        );
    }
}
