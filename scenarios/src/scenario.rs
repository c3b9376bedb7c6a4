//! Scenario files: one TOML file describes one flight, from the room and
//! the airframe to the reference trajectory and the sensors.
//!
//! ```toml
//! name = "circle"
//! description = "Yaw-forward circle"
//! duration_s = 60.0
//! seed = 1                # every random draw of the flight (sensor noise, ...)
//!
//! [trajectory]            # kind = static | hover | circle | figure8 | square | random | replay
//! kind = "circle"
//! radius_m = 1.5
//! speed_m_s = 1.5
//! heading = "forward"
//!
//! [arena]                 # optional: ArenaSpec
//! [vehicle]               # optional: VehicleParams (RotorS hummingbird)
//! [controller]            # optional: ControllerGains
//! [imu]                   # optional: ImuSpec (EuRoC ADIS16448 at 200 Hz)
//! [rates]                 # optional: physics and ground-truth rates
//! [camera]                # optional: CameraSpec (EuRoC-like stereo at 20 Hz)
//! [lighting]              # optional: ambient and point lights
//! [[faults]]              # optional, repeated: FaultSchedule entries
//! ```
//!
//! Unknown keys are errors. A replay names its recording relative to the
//! scenario file: `file = "../data/trajectories/kaist_vio_circle.txt"`, with
//! the fit's options in `[trajectory.options]`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use muse_core::formats::FormatError;
use muse_core::formats::tum::read_tum;
use muse_sim::camera::rig::{CameraError, CameraSpec};
use muse_sim::control::geometric::ControllerGains;
use muse_sim::dynamics::arena::{Arena, ArenaError, ArenaSpec};
use muse_sim::dynamics::vehicle::VehicleParams;
use muse_sim::faults::{FaultError, FaultSchedule};
use muse_sim::flight::{FlightSpec, Motion, Rates};
use muse_sim::imu::ImuSpec;
use muse_sim::render::LightingSpec;
use muse_sim::trajectory::{
    Circle, CircleParams, Figure8, Figure8Params, Hover, HoverParams, RandomLoop, RandomParams,
    Replay, ReplayParams, Square, SquareParams, Trajectory, TrajectoryError,
};

/// One flight, as a scenario file describes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, used in reports.
    pub name: String,
    /// What the scenario is for.
    #[serde(default)]
    pub description: String,
    /// Flight duration, s.
    pub duration_s: f64,
    /// Seed of every random draw of the flight.
    #[serde(default)]
    pub seed: u64,
    /// The motion.
    pub trajectory: TrajectorySpec,
    /// The room.
    #[serde(default)]
    pub arena: ArenaSpec,
    /// The airframe.
    #[serde(default)]
    pub vehicle: VehicleParams,
    /// Controller bandwidths.
    #[serde(default)]
    pub controller: ControllerGains,
    /// The IMU.
    #[serde(default)]
    pub imu: ImuSpec,
    /// Physics and ground-truth rates.
    #[serde(default)]
    pub rates: Rates,
    /// The stereo camera.
    #[serde(default)]
    pub camera: CameraSpec,
    /// The room's lights; by default a grid of ceiling lights sized to the
    /// room.
    #[serde(default)]
    pub lighting: Option<LightingSpec>,
    /// Faults injected into the sensors (`[[faults]]` tables).
    #[serde(default)]
    pub faults: FaultSchedule,
    /// Folder that relative paths in the scenario are resolved against:
    /// the scenario file's folder (not part of the file).
    #[serde(skip)]
    pub base_dir: Option<PathBuf>,
}

/// The motion of a scenario, tagged by `kind`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TrajectorySpec {
    /// At rest on the floor, motors off (for IMU noise analysis).
    Static(RestParams),
    /// Hover at a point.
    Hover(HoverParams),
    /// A constant-speed circle.
    Circle(CircleParams),
    /// A lemniscate.
    Figure8(Figure8Params),
    /// A square with smoothed corners.
    Square(SquareParams),
    /// A smooth loop through random waypoints.
    Random(RandomParams),
    /// A real recorded flight, replayed.
    Replay(ReplaySpec),
}

/// Where a vehicle at rest sits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RestParams {
    /// Horizontal position on the floor, m.
    pub position_xy_m: [f64; 2],
    /// Heading, rad.
    pub yaw_rad: f64,
}

impl Default for RestParams {
    fn default() -> Self {
        Self {
            position_xy_m: [0.0, 0.0],
            yaw_rad: 0.0,
        }
    }
}

/// A recording to replay and how to fit it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplaySpec {
    /// TUM trajectory file, relative to the scenario file's folder.
    pub file: PathBuf,
    /// Heading, start offset and smoothing of the fit.
    #[serde(default)]
    pub options: ReplayParams,
}

/// Errors in loading or building a scenario. Each names the file and, for
/// parse errors, the line, column and field. The parts' errors are boxed:
/// some are large, and this error travels in every `Result` of a suite.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file cannot be read.
    #[error("cannot read scenario {path}: {source}")]
    Read {
        /// The scenario file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The TOML does not parse or does not match the schema (toml's message
    /// names the line, column and key).
    #[error("{origin}: {}", .source.to_string().trim_end())]
    Parse {
        /// The file, or `builtin:NAME`.
        origin: String,
        /// toml's error.
        source: Box<toml::de::Error>,
    },
    /// The room cannot be built.
    #[error("{origin}: {source}")]
    Arena {
        /// The scenario, and its folder when it came from a file.
        origin: String,
        /// What is wrong with `[arena]`.
        source: Box<ArenaError>,
    },
    /// The reference trajectory cannot be built in the room.
    #[error("{origin}: trajectory: {source}")]
    Trajectory {
        /// The scenario, and its folder when it came from a file.
        origin: String,
        /// What is wrong with `[trajectory]`.
        source: Box<TrajectoryError>,
    },
    /// A camera setting is out of range.
    #[error("{origin}: {source}")]
    Camera {
        /// The scenario, and its folder when it came from a file.
        origin: String,
        /// What is wrong with `[camera]`.
        source: Box<CameraError>,
    },
    /// The fault schedule does not fit the flight.
    #[error("{origin}: {source}")]
    Faults {
        /// The scenario, and its folder when it came from a file.
        origin: String,
        /// What is wrong with `[[faults]]`.
        source: Box<FaultError>,
    },
    /// The replayed recording cannot be read.
    #[error("{origin}: trajectory.file: {source}")]
    Recording {
        /// The scenario, and its folder when it came from a file.
        origin: String,
        /// The recording's read error (it names the file and line).
        source: Box<FormatError>,
    },
}

impl Scenario {
    /// Parses a scenario from TOML text; `origin` names where it came from
    /// in errors (a path or `builtin:NAME`), `base_dir` resolves relative
    /// paths.
    pub fn from_toml(
        text: &str,
        origin: &str,
        base_dir: Option<&Path>,
    ) -> Result<Self, ScenarioError> {
        let mut scenario: Scenario =
            toml::from_str(text).map_err(|source| ScenarioError::Parse {
                origin: origin.to_string(),
                source: Box::new(source),
            })?;
        scenario.base_dir = base_dir.map(Path::to_path_buf);
        Ok(scenario)
    }

    /// Reads a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string(), path.parent())
    }

    /// The scenario as TOML, with every default filled in: the exact record
    /// of what was flown.
    pub fn to_toml(&self) -> String {
        toml::to_string(self)
            .unwrap_or_else(|e| format!("# scenario could not be serialised: {e}\n"))
    }

    fn origin(&self) -> String {
        match &self.base_dir {
            Some(dir) => format!("scenario {} in {}", self.name, dir.display()),
            None => format!("scenario {}", self.name),
        }
    }

    /// The lighting of the scenario: `[lighting]` if given, else ceiling
    /// lights in a grid over the room.
    pub fn lighting(&self) -> LightingSpec {
        self.lighting
            .clone()
            .unwrap_or_else(|| LightingSpec::ceiling_grid(&self.arena))
    }

    /// The arena of the scenario.
    pub fn arena(&self) -> Result<Arena, ScenarioError> {
        Arena::new(self.arena.clone()).map_err(|source| ScenarioError::Arena {
            origin: self.origin(),
            source: Box::new(source),
        })
    }

    /// Builds the flight: the room, the vehicle, the sensors and the motion
    /// (fitting a replayed recording on the way).
    pub fn build(&self) -> Result<(FlightSpec, Motion), ScenarioError> {
        let arena = self.arena()?;
        let volume = arena.flight_volume(
            self.vehicle.horizontal_radius_m(),
            self.vehicle.half_height_m(),
        );
        let trajectory_error = |source| ScenarioError::Trajectory {
            origin: self.origin(),
            source: Box::new(source),
        };
        let track = |t: Box<dyn Trajectory>| Motion::Track(t);
        let motion = match &self.trajectory {
            TrajectorySpec::Static(rest) => Motion::Rest {
                position_xy_m: rest.position_xy_m,
                yaw_rad: rest.yaw_rad,
            },
            TrajectorySpec::Hover(p) => {
                track(Box::new(Hover::new(p, &volume).map_err(trajectory_error)?))
            }
            TrajectorySpec::Circle(p) => {
                track(Box::new(Circle::new(p, &volume).map_err(trajectory_error)?))
            }
            TrajectorySpec::Figure8(p) => track(Box::new(
                Figure8::new(p, &volume).map_err(trajectory_error)?,
            )),
            TrajectorySpec::Square(p) => {
                track(Box::new(Square::new(p, &volume).map_err(trajectory_error)?))
            }
            TrajectorySpec::Random(p) => track(Box::new(
                RandomLoop::new(p, &volume).map_err(trajectory_error)?,
            )),
            TrajectorySpec::Replay(replay) => {
                let poses = read_tum(self.resolve(&replay.file)).map_err(|source| {
                    ScenarioError::Recording {
                        origin: self.origin(),
                        source: Box::new(source),
                    }
                })?;
                track(Box::new(
                    Replay::fit(&poses, &replay.options, &volume).map_err(trajectory_error)?,
                ))
            }
        };
        let spec = FlightSpec {
            arena,
            vehicle: self.vehicle.clone(),
            gains: self.controller.clone(),
            imu: self.imu.clone(),
            rates: self.rates.clone(),
            duration_s: self.duration_s,
            seed: self.seed,
            camera: self.camera.clone(),
            lighting: self.lighting(),
            faults: self.faults.clone(),
        };
        self.camera
            .validate()
            .map_err(|source| ScenarioError::Camera {
                origin: self.origin(),
                source: Box::new(source),
            })?;
        let light_count = spec.lighting.lights.len();
        self.faults
            .validate(self.duration_s, light_count)
            .map_err(|source| ScenarioError::Faults {
                origin: self.origin(),
                source: Box::new(source),
            })?;
        Ok((spec, motion))
    }

    /// A path from the scenario, resolved against the scenario's folder.
    pub fn resolve(&self, path: &Path) -> PathBuf {
        match &self.base_dir {
            Some(dir) if path.is_relative() => dir.join(path),
            _ => path.to_path_buf(),
        }
    }
}

/// The scenarios compiled into the binary, by name: every shipped scenario
/// that needs no data file.
pub const BUILTIN: [(&str, &str); 6] = [
    ("circle", include_str!("../circle.toml")),
    ("figure8", include_str!("../figure8.toml")),
    ("hover", include_str!("../hover.toml")),
    ("random", include_str!("../random.toml")),
    ("square", include_str!("../square.toml")),
    ("static", include_str!("../static.toml")),
];

/// The scenario a bare `muse generate` flies.
pub const DEFAULT_SCENARIO: &str = "circle";

/// A built-in scenario by name.
pub fn builtin(name: &str) -> Option<Result<Scenario, ScenarioError>> {
    BUILTIN
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(n, text)| Scenario::from_toml(text, &format!("builtin:{n}"), None))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_scenario_parses_and_builds() {
        assert!(!BUILTIN.is_empty());
        for (name, _) in BUILTIN {
            let scenario = builtin(name).unwrap().unwrap();
            assert_eq!(scenario.name, name);
            scenario.build().unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    #[test]
    fn every_shipped_scenario_file_parses_and_builds() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut files: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| {
                p.extension().is_some_and(|e| e == "toml")
                    && p.file_name().is_some_and(|n| n != "Cargo.toml")
            })
            .collect();
        files.sort();
        assert!(
            files.len() >= 13,
            "expected the six parametric and seven replay scenarios, found {files:?}"
        );
        for file in files {
            let scenario = Scenario::load(&file).unwrap_or_else(|e| panic!("{e}"));
            scenario
                .build()
                .unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        }
    }

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_toml(text, "test.toml", None)
    }

    const MINIMAL: &str = "name = \"t\"\nduration_s = 1.0\n[trajectory]\nkind = \"hover\"\n";

    #[test]
    fn a_minimal_scenario_takes_every_default() {
        let scenario = parse(MINIMAL).unwrap();
        assert_eq!(scenario.imu, ImuSpec::default());
        assert_eq!(scenario.vehicle, VehicleParams::default());
        assert_eq!(scenario.arena, ArenaSpec::default());
    }

    #[test]
    fn unknown_keys_are_errors_naming_file_line_and_key() {
        let cases = [
            ("top level", format!("colour = 3\n{MINIMAL}"), "colour", 1),
            // serde buffers the tagged trajectory table, so toml can only
            // point at the table's header line; the key is still named.
            ("trajectory", format!("{MINIMAL}speed = 3\n"), "speed", 3),
            (
                "imu table",
                format!("{MINIMAL}[imu]\nrate = 200\n"),
                "rate",
                6,
            ),
            (
                "nested noise",
                format!("{MINIMAL}[imu.noise]\ngyro_density = 1.0\n"),
                "gyro_density",
                6,
            ),
            (
                "vehicle",
                format!("{MINIMAL}[vehicle]\nmass = 1.0\n"),
                "mass",
                6,
            ),
        ];
        for (case, text, key, line) in cases {
            let err = parse(&text).unwrap_err().to_string();
            assert!(err.starts_with("test.toml:"), "{case}: {err}");
            assert!(err.contains(key), "{case}: {err}");
            assert!(err.contains(&format!("line {line}")), "{case}: {err}");
        }
    }

    #[test]
    fn unknown_trajectory_parameters_and_kinds_are_errors() {
        let err = parse(
            "name = \"t\"\nduration_s = 1.0\n[trajectory]\nkind = \"circle\"\nradius = 1.0\n",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("radius"), "{err}");
        let err = parse("name = \"t\"\nduration_s = 1.0\n[trajectory]\nkind = \"spiral\"\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("spiral") && err.contains("circle"), "{err}");
    }

    #[test]
    fn wrong_types_and_missing_keys_are_errors() {
        let err = parse("name = \"t\"\nduration_s = \"long\"\n[trajectory]\nkind = \"hover\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("line 2") && err.contains("duration_s"),
            "{err}"
        );
        let err = parse("name = \"t\"\n[trajectory]\nkind = \"hover\"\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("duration_s"), "{err}");
    }

    #[test]
    fn out_of_range_values_name_the_field() {
        let scenario = parse(
            "name = \"t\"\nduration_s = 1.0\n[trajectory]\nkind = \"circle\"\nradius_m = -1.0\n",
        )
        .unwrap();
        let err = scenario.build().err().unwrap().to_string();
        assert!(err.contains("radius_m"), "{err}");
        let scenario = parse(&format!("{MINIMAL}[arena]\nsize_m = [1.0, 1.0, 1.0]\n")).unwrap();
        let err = scenario.build().err().unwrap().to_string();
        assert!(err.contains("arena.size_m"), "{err}");
    }

    #[test]
    fn errors_keep_the_error_that_refused_the_value() {
        use std::error::Error;
        let circle =
            "name = \"t\"\nduration_s = 1.0\n[trajectory]\nkind = \"circle\"\nradius_m = -1.0\n";
        let cases = [
            ("a typo", parse(&format!("colour = 3\n{MINIMAL}")).err()),
            ("a negative radius", parse(circle).unwrap().build().err()),
            (
                "a room too small",
                parse(&format!("{MINIMAL}[arena]\nsize_m = [1.0, 1.0, 1.0]\n"))
                    .unwrap()
                    .build()
                    .err(),
            ),
        ];
        let mut kinds = Vec::new();
        for (case, err) in cases {
            let err = err.unwrap_or_else(|| panic!("{case} was accepted"));
            assert!(err.source().is_some(), "{case}: {err:?} has no source");
            kinds.push(match err {
                ScenarioError::Parse { .. } => "parse",
                ScenarioError::Trajectory { .. } => "trajectory",
                ScenarioError::Arena { .. } => "arena",
                other => panic!("{case}: {other:?}"),
            });
        }
        assert_eq!(kinds, ["parse", "trajectory", "arena"]);
    }

    #[test]
    fn a_missing_recording_names_the_file() {
        let scenario = parse("name = \"t\"\nduration_s = 1.0\n[trajectory]\nkind = \"replay\"\nfile = \"nowhere.txt\"\n").unwrap();
        let err = scenario.build().err().unwrap().to_string();
        assert!(err.contains("nowhere.txt"), "{err}");
    }

    #[test]
    fn to_toml_round_trips() {
        let scenario = builtin("random").unwrap().unwrap();
        let again = parse(&scenario.to_toml()).unwrap();
        assert_eq!(again, scenario);
    }
}
