//! Helpers shared by the scenario suites.
#![allow(dead_code)] // each suite uses a subset of the helpers

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use muse_estimator::inference::evaluation::{EmpiricalCovariances, MethodScore};
use muse_estimator::inference::predict::MuseEstimator;
use muse_estimator::network::encoders::FeatureEncoders;
use muse_estimator::records::flight::{FlightRecord, load_flight};
use muse_estimator::training::train::{ModelDir, read_json};
use muse_scenarios::generate::generate;
use muse_scenarios::suite::Suite;
use muse_vio::odometry::VioParams;

use muse_scenarios::scenario::Scenario;
use muse_sim::flight::{Recording, fly};

/// Runs the `muse` binary with `args`.
pub fn muse(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_muse"))
        .args(args)
        .output()
        .unwrap()
}

/// A command's standard output and error, together.
pub fn text(output: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}

/// A shipped scenario file by name (`scenarios/NAME.toml`), with its
/// cameras as the file says.
pub fn scenario_with_cameras(name: &str) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(format!("{name}.toml"));
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// A shipped scenario without its cameras: the suites of the flight and
/// the IMU need no images.
pub fn scenario(name: &str) -> Scenario {
    let mut scenario = scenario_with_cameras(name);
    scenario.camera.enabled = false;
    scenario
}

/// Flies a scenario into memory.
pub fn fly_in_memory(scenario: &Scenario) -> Recording {
    let (spec, motion) = scenario.build().unwrap_or_else(|e| panic!("{e}"));
    let mut recording = Recording::default();
    fly(&spec, &motion, &mut recording, &mut |_| {})
        .unwrap_or_else(|e| panic!("{}: {e}", scenario.name));
    recording
}

/// A stereo camera of the default rig in the default room, with the faults
/// of a `[[faults]]` TOML snippet, for a flight of `duration_s`.
pub struct Camera {
    pub camera: muse_sim::camera::StereoCamera,
    pub faults: muse_sim::faults::FaultInjector,
    pub body_from_cam0: muse_core::lie::SE3,
}

impl Camera {
    pub fn new(faults_toml: &str, duration_s: f64) -> Self {
        let text = format!(
            "name = \"camera\"\nduration_s = {duration_s}\n[trajectory]\nkind = \"hover\"\n{faults_toml}"
        );
        let scenario =
            Scenario::from_toml(&text, "camera test", None).unwrap_or_else(|e| panic!("{e}"));
        let (spec, _) = scenario.build().unwrap_or_else(|e| panic!("{e}"));
        let faults = muse_sim::faults::FaultInjector::new(
            &spec.faults,
            spec.seed,
            spec.duration_s,
            spec.lighting.lights.len(),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let camera = muse_sim::camera::StereoCamera::new(
            &spec.camera,
            &spec.arena,
            &spec.lighting,
            spec.seed,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        Self {
            camera,
            faults,
            body_from_cam0: spec.camera.body_from_cam0(),
        }
    }

    /// Feeds body poses at 1 kHz over `[0, until_ns]`.
    pub fn fly(&mut self, until_ns: i64, world_from_body: impl Fn(i64) -> muse_core::lie::SE3) {
        for t in (0..=until_ns).step_by(1_000_000) {
            self.camera.push_pose(t, world_from_body(t));
        }
    }

    /// The stereo pair of frame `index` at `t_ns`; the planned camera path is
    /// `world_from_body` too.
    pub fn frame(
        &mut self,
        index: u64,
        t_ns: i64,
        world_from_body: &dyn Fn(i64) -> muse_core::lie::SE3,
    ) -> muse_sim::camera::StereoImages {
        let body_from_cam0 = self.body_from_cam0;
        let planned = |t: i64| world_from_body(t) * body_from_cam0;
        self.camera
            .render_at(index, t_ns, &self.faults, &planned)
            .unwrap_or_else(|e| panic!("{e}"))
    }
}

/// Mean intensity of an image, DN.
pub fn mean_intensity(image: &muse_core::data::GrayImage) -> f64 {
    image.pixels.iter().map(|&p| p as f64).sum::<f64>() / image.pixels.len() as f64
}

/// Variance of the 4-neighbour Laplacian over the interior: the usual
/// focus (sharpness) measure.
pub fn laplacian_variance(image: &muse_core::data::GrayImage) -> f64 {
    let (w, h) = (image.width as usize, image.height as usize);
    let at = |u: usize, v: usize| image.pixels[v * w + u] as f64;
    let values: Vec<f64> = (1..h - 1)
        .flat_map(|v| (1..w - 1).map(move |u| (u, v)))
        .map(|(u, v)| at(u - 1, v) + at(u + 1, v) + at(u, v - 1) + at(u, v + 1) - 4.0 * at(u, v))
        .collect();
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / values.len() as f64
}

/// Every run of the suite file `suite` (relative to the repository root),
/// flown, rendered and run through the toy VIO and the shipped frozen
/// encoders, in file order.
pub fn suite_flights(suite: &str) -> Vec<FlightRecord> {
    let suite = Suite::load(Path::new(suite)).unwrap_or_else(|e| panic!("{e}"));
    let dir = tempfile::tempdir().expect("temporary folder");
    let encoders = FeatureEncoders::shipped().unwrap_or_else(|e| panic!("{e}"));
    suite
        .scenarios()
        .iter()
        .map(|(name, scenario)| {
            let run = dir.path().join(name);
            generate(scenario, &run, false, &mut |_| {})
                .unwrap_or_else(|e| panic!("generate {name}: {e}"));
            load_flight(&run, &VioParams::default(), &encoders, &mut |_, _| {})
                .unwrap_or_else(|e| panic!("VIO on {name}: {e}"))
        })
        .collect()
}

/// The row of `method` in a table of scores.
pub fn score<'a>(method: &str, scores: &'a [MethodScore]) -> &'a MethodScore {
    scores
        .iter()
        .find(|s| s.method == method)
        .unwrap_or_else(|| panic!("no {method} row"))
}

/// MUSE's translation RMSE over the raw VIO's, in a table of scores.
pub fn rmse_ratio(scores: &[MethodScore]) -> f64 {
    score("MUSE", scores).metrics.translation_rmse_m
        / score("raw VIO + filter covariance", scores)
            .metrics
            .translation_rmse_m
}

/// A shipped model directory's estimator and the empirical-covariance
/// baseline fitted on its training windows.
pub fn shipped_model(dir: &str) -> (MuseEstimator, EmpiricalCovariances) {
    let estimator = MuseEstimator::load(Path::new(dir)).unwrap_or_else(|e| panic!("{e}"));
    let empirical = read_json(&ModelDir::new(dir).empirical()).unwrap_or_else(|e| panic!("{e}"));
    (estimator, empirical)
}
