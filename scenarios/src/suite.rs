//! Suite files: one TOML file lists the runs of a dataset, each a scenario
//! flown with its own seed, duration and faults.
//!
//! ```toml
//! name = "muse_train"
//! description = "What the suite is for"
//!
//! [[runs]]
//! name = "circle_clean"            # unique; the run's folder name
//! scenario = "circle"              # a built-in scenario
//! seed = 1                         # optional: replaces the scenario's seed
//! duration_s = 60.0                # optional: replaces the scenario's duration, s
//!
//! [[runs]]
//! name = "kaist_circle_faults"
//! scenario = "../replay_kaist_circle.toml"   # a file, relative to this suite file
//! duration_s = 60.0
//!
//! [[runs.faults]]                  # optional: replaces the scenario's faults
//! kind = "lighting"                # same tables as a scenario's [[faults]]
//! start_s = 20.0
//! end_s = 23.0
//! mode = "blackout"
//! ```
//!
//! A `scenario` that ends in `.toml` or holds a `/` is a file, resolved
//! against the suite file's folder; anything else names a built-in scenario
//! ([`crate::scenario::BUILTIN`]). A run without `faults` keeps the
//! scenario's own; `faults = []` clears them. Each resolved scenario is
//! named after its run.
//!
//! A suite may fly another suite's runs on a different rig:
//!
//! ```toml
//! name = "muse_train_miscalibrated"
//! runs_from = "muse_train.toml"    # its runs come first (that file may not use runs_from)
//!
//! [calibration_error]              # the rig's: every run gets it
//! rotation_deg = [0.5, -0.5, 1.0]
//! translation_m = [0.003, -0.002, 0.004]
//! ```
//!
//! `calibration_error` is appended to every run's faults as an
//! `extrinsic_error` over the whole flight at intensity 1: the calibration
//! the VIO reads is off by it, the rendering is not, as with a real rig
//! whose calibration is a little wrong on every flight. Appended last, it
//! leaves the random draws of the run's other faults as they were. A run
//! that has an `extrinsic_error` of its own is an error.
//!
//! [`Suite::load`] resolves and checks every run: unknown keys, duplicate or
//! unusable run names, unknown scenarios, bad durations and faults that the
//! flight would refuse are all errors naming the suite file, the line and the
//! field (`runs[2].faults`).

use std::collections::HashMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::Spanned;

use muse_sim::faults::{ExtrinsicErrorParams, Fault, FaultEffect, FaultError, FaultSchedule};

use crate::scenario::{BUILTIN, Scenario, ScenarioError, builtin};

/// A suite: named runs, each a fully resolved scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Suite {
    /// Short name of the suite.
    pub name: String,
    /// What the suite is for, and how its runs were chosen.
    pub description: String,
    /// The runs, in file order.
    pub runs: Vec<SuiteRun>,
}

/// One run of a suite.
#[derive(Debug, Clone, PartialEq)]
pub struct SuiteRun {
    /// The run's name: its folder name, and its scenario's name.
    pub name: String,
    /// Where its scenario came from.
    pub source: ScenarioSource,
    /// The scenario with the run's overrides applied.
    pub scenario: Scenario,
}

/// Where a run's scenario came from.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum ScenarioSource {
    /// A built-in scenario, by name.
    Builtin(String),
    /// A scenario file, its path resolved against the suite file's folder.
    File(PathBuf),
}

impl std::fmt::Display for ScenarioSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Builtin(name) => f.write_str(name),
            Self::File(path) => write!(f, "{}", path.display()),
        }
    }
}

/// Errors in loading a suite. Each names the suite file; all but read
/// errors name the line and the field too.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    /// The file cannot be read.
    #[error("cannot read suite {path}: {source}")]
    Read {
        /// The suite file.
        path: PathBuf,
        /// The failure.
        source: std::io::Error,
    },
    /// The TOML does not parse or does not match the schema (toml's message
    /// names the line, column and key).
    #[error("{origin}: {}", .source.to_string().trim_end())]
    Parse {
        /// The suite file.
        origin: String,
        /// toml's error.
        source: toml::de::Error,
    },
    /// The suite has neither runs of its own nor `runs_from`.
    #[error("{origin}: runs: a suite needs at least one [[runs]] table or runs_from")]
    NoRuns {
        /// The suite file.
        origin: String,
    },
    /// A run is wrong: a duplicate name, an unknown scenario, a bad value.
    #[error("{origin}:{line}: {field}: {problem}")]
    Run {
        /// The suite file.
        origin: String,
        /// Line of the offending value, 1-based.
        line: usize,
        /// The field, as `runs[INDEX].KEY`.
        field: String,
        /// What is wrong (boxed: a fault error is large).
        #[source]
        problem: Box<RunProblem>,
    },
}

/// What is wrong with one value of a suite file.
#[derive(Debug, thiserror::Error)]
pub enum RunProblem {
    /// A value the suite's own checks refuse: a run name, a duration, a
    /// scenario that is not built in, inheritance deeper than one level.
    #[error("{0}")]
    Invalid(String),
    /// The run's scenario cannot be loaded or is invalid.
    #[error(transparent)]
    Scenario(Box<ScenarioError>),
    /// The run's faults do not fit its flight.
    #[error(transparent)]
    Faults(#[from] FaultError),
    /// With the rig's `calibration_error` added, a run's faults no longer
    /// fit its flight.
    #[error("run {run:?}: {source}")]
    CalibratedFaults {
        /// The run.
        run: String,
        /// What is wrong with its faults.
        source: FaultError,
    },
    /// The suite `runs_from` names cannot be loaded.
    #[error(transparent)]
    RunsFrom(Box<SuiteError>),
}

impl From<String> for RunProblem {
    fn from(message: String) -> Self {
        Self::Invalid(message)
    }
}

impl From<&str> for RunProblem {
    fn from(message: &str) -> Self {
        Self::Invalid(message.to_string())
    }
}

impl From<ScenarioError> for RunProblem {
    fn from(error: ScenarioError) -> Self {
        Self::Scenario(Box::new(error))
    }
}

impl From<SuiteError> for RunProblem {
    fn from(error: SuiteError) -> Self {
        Self::RunsFrom(Box::new(error))
    }
}

/// The file as written, with the spans of the values that checks after
/// parsing point at.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SuiteFile {
    name: String,
    #[serde(default)]
    description: String,
    runs_from: Option<Spanned<String>>,
    calibration_error: Option<Spanned<ExtrinsicErrorParams>>,
    #[serde(default)]
    runs: Vec<RunFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RunFile {
    name: Spanned<String>,
    scenario: Spanned<String>,
    seed: Option<u64>,
    duration_s: Option<Spanned<f64>>,
    faults: Option<Spanned<FaultSchedule>>,
}

/// Turns spans of the suite text into `file:line: field` errors.
struct Locator<'a> {
    text: &'a str,
    origin: &'a str,
}

impl Locator<'_> {
    /// 1-based line of the byte `offset`.
    fn line(&self, offset: usize) -> usize {
        let offset = offset.min(self.text.len());
        self.text.as_bytes()[..offset]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1
    }

    fn error(
        &self,
        span: Range<usize>,
        index: usize,
        key: &str,
        problem: impl Into<RunProblem>,
    ) -> SuiteError {
        self.field_error(span, format!("runs[{index}].{key}"), problem)
    }

    fn field_error(
        &self,
        span: Range<usize>,
        field: String,
        problem: impl Into<RunProblem>,
    ) -> SuiteError {
        SuiteError::Run {
            origin: self.origin.to_string(),
            line: self.line(span.start),
            field,
            problem: Box::new(problem.into()),
        }
    }
}

impl Suite {
    /// Reads a suite file and resolves its runs; relative scenario paths are
    /// resolved against the file's folder.
    pub fn load(path: &Path) -> Result<Self, SuiteError> {
        Self::load_with(path, Inheritance::Allowed)
    }

    fn load_with(path: &Path, inheritance: Inheritance) -> Result<Self, SuiteError> {
        let text = std::fs::read_to_string(path).map_err(|source| SuiteError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let base_dir = path.parent().unwrap_or(Path::new(""));
        Self::parse(&text, &path.display().to_string(), base_dir, inheritance)
    }

    /// Parses a suite from TOML text and resolves its runs; `origin` names
    /// the text in errors, `base_dir` resolves relative scenario paths.
    pub fn from_toml(text: &str, origin: &str, base_dir: &Path) -> Result<Self, SuiteError> {
        Self::parse(text, origin, base_dir, Inheritance::Allowed)
    }

    fn parse(
        text: &str,
        origin: &str,
        base_dir: &Path,
        inheritance: Inheritance,
    ) -> Result<Self, SuiteError> {
        let file: SuiteFile = toml::from_str(text).map_err(|source| SuiteError::Parse {
            origin: origin.to_string(),
            source,
        })?;
        let at = Locator { text, origin };
        let mut runs = match (&file.runs_from, inheritance) {
            (Some(reference), Inheritance::Refused) => {
                return Err(at.field_error(
                    reference.span(),
                    "runs_from".to_string(),
                    "this suite's runs are taken by another's runs_from, and suites inherit from one level only",
                ));
            }
            (Some(reference), Inheritance::Allowed) => inherited_runs(reference, base_dir, &at)?,
            (None, _) => Vec::new(),
        };
        let mut first_line: HashMap<String, String> = runs
            .iter()
            .map(|run| (run.name.clone(), "runs_from".to_string()))
            .collect();
        for (index, run) in file.runs.into_iter().enumerate() {
            let name = run.name.get_ref();
            let name_span = run.name.span();
            if let Some(reason) = folder_name_problem(name) {
                return Err(at.error(name_span, index, "name", format!("{name:?} {reason}")));
            }
            if let Some(place) = first_line.get(name) {
                return Err(at.error(
                    name_span,
                    index,
                    "name",
                    format!("duplicate run name {name:?} (first used at {place})"),
                ));
            }
            first_line.insert(name.clone(), format!("line {}", at.line(name_span.start)));
            runs.push(resolve(run, index, base_dir, &at)?);
        }
        if runs.is_empty() {
            return Err(SuiteError::NoRuns {
                origin: origin.to_string(),
            });
        }
        if let Some(error) = &file.calibration_error {
            for run in &mut runs {
                add_calibration_error(run, error, &at)?;
            }
        }
        Ok(Self {
            name: file.name,
            description: file.description,
            runs,
        })
    }

    /// Every run as `(run name, resolved scenario)`, in file order.
    pub fn scenarios(&self) -> Vec<(String, Scenario)> {
        self.runs
            .iter()
            .map(|run| (run.name.clone(), run.scenario.clone()))
            .collect()
    }
}

/// Whether a suite may take another suite's runs (`runs_from`): not when
/// its own runs are being taken, so that inheritance is one level deep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Inheritance {
    Allowed,
    Refused,
}

/// The runs of the suite file `reference` (relative to `base_dir`), for
/// `runs_from`; that file may not use `runs_from` itself.
fn inherited_runs(
    reference: &Spanned<String>,
    base_dir: &Path,
    at: &Locator,
) -> Result<Vec<SuiteRun>, SuiteError> {
    Suite::load_with(&base_dir.join(reference.get_ref()), Inheritance::Refused)
        .map(|suite| suite.runs)
        .map_err(|e| at.field_error(reference.span(), "runs_from".to_string(), e))
}

/// Appends the rig's `calibration_error` to `run` as an `extrinsic_error`
/// over its whole flight at intensity 1, and checks the run's faults again.
fn add_calibration_error(
    run: &mut SuiteRun,
    error: &Spanned<ExtrinsicErrorParams>,
    at: &Locator,
) -> Result<(), SuiteError> {
    let problem = |problem: RunProblem| {
        at.field_error(error.span(), "calibration_error".to_string(), problem)
    };
    let scenario = &mut run.scenario;
    if scenario
        .faults
        .faults
        .iter()
        .any(|f| matches!(f.effect, FaultEffect::ExtrinsicError(_)))
    {
        return Err(problem(RunProblem::Invalid(format!(
            "run {:?} has an extrinsic_error of its own; a rig has one calibration",
            run.name
        ))));
    }
    scenario.faults.faults.push(Fault {
        start_s: 0.0,
        end_s: scenario.duration_s,
        intensity: 1.0,
        effect: FaultEffect::ExtrinsicError(error.get_ref().clone()),
    });
    let lights = scenario.lighting().lights.len();
    scenario
        .faults
        .validate(scenario.duration_s, lights)
        .map_err(|source| {
            problem(RunProblem::CalibratedFaults {
                run: run.name.clone(),
                source,
            })
        })
}

/// Why `name` cannot be a run's folder name, if it cannot.
fn folder_name_problem(name: &str) -> Option<&'static str> {
    if name.is_empty() {
        Some("is empty")
    } else if name.starts_with('.') {
        Some("starts with '.' (hidden folders hold unfinished runs)")
    } else if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
    {
        Some("is not a folder name: use letters, digits, '_', '-' and '.'")
    } else {
        None
    }
}

/// Loads a run's scenario and applies the run's overrides.
fn resolve(
    run: RunFile,
    index: usize,
    base_dir: &Path,
    at: &Locator,
) -> Result<SuiteRun, SuiteError> {
    let reference = run.scenario.get_ref();
    let scenario_error = |e: ScenarioError| at.error(run.scenario.span(), index, "scenario", e);
    let is_file = reference.ends_with(".toml") || reference.contains('/');
    let (source, mut scenario) = if is_file {
        let path = base_dir.join(reference);
        let scenario = Scenario::load(&path).map_err(scenario_error)?;
        (ScenarioSource::File(path), scenario)
    } else {
        let Some(scenario) = builtin(reference) else {
            let names: Vec<_> = BUILTIN.iter().map(|(n, _)| *n).collect();
            return Err(at.error(
                run.scenario.span(),
                index,
                "scenario",
                format!(
                    "{reference:?} is not a built-in scenario ({}); a scenario file ends in .toml",
                    names.join(", ")
                ),
            ));
        };
        (
            ScenarioSource::Builtin(reference.clone()),
            scenario.map_err(scenario_error)?,
        )
    };
    scenario.name = run.name.into_inner();
    if let Some(seed) = run.seed {
        scenario.seed = seed;
    }
    if let Some(duration) = run.duration_s {
        let value = *duration.get_ref();
        if !(value.is_finite() && value > 0.0) {
            return Err(at.error(
                duration.span(),
                index,
                "duration_s",
                format!("{value} must be a positive number of seconds"),
            ));
        }
        scenario.duration_s = value;
    }
    // Checked here, not first at flight time, so that a bad window is
    // reported against the suite line that wrote it.
    let (faults_span, faults_key) = match run.faults {
        Some(faults) => {
            let span = faults.span();
            scenario.faults = faults.into_inner();
            (span, "faults")
        }
        None => (run.scenario.span(), "scenario"),
    };
    let lights = scenario.lighting().lights.len();
    scenario
        .faults
        .validate(scenario.duration_s, lights)
        .map_err(|e| at.error(faults_span, index, faults_key, e))?;
    Ok(SuiteRun {
        name: scenario.name.clone(),
        source,
        scenario,
    })
}

#[cfg(test)]
mod tests {
    use std::collections::HashSet;

    use super::*;

    fn parse(text: &str) -> Result<Suite, SuiteError> {
        Suite::from_toml(text, "test_suite.toml", Path::new("."))
    }

    fn error(text: &str) -> String {
        parse(text).unwrap_err().to_string()
    }

    const HEADER: &str = "name = \"t\"\ndescription = \"test\"\n";

    #[test]
    fn suite_runs_resolve_builtins_with_their_overrides() {
        let suite = parse(&format!(
            "{HEADER}[[runs]]\nname = \"a\"\nscenario = \"circle\"\n\n[[runs]]\nname = \"b\"\nscenario = \"hover\"\nseed = 42\nduration_s = 5.0\n"
        ))
        .unwrap();
        let circle = builtin("circle").unwrap().unwrap();
        let scenarios = suite.scenarios();
        assert_eq!(scenarios.len(), 2);
        let (name, a) = &scenarios[0];
        assert_eq!((name.as_str(), a.name.as_str()), ("a", "a"));
        assert_eq!(
            Scenario {
                name: "circle".into(),
                ..a.clone()
            },
            circle,
            "no override leaves the built-in as it is"
        );
        let (_, b) = &scenarios[1];
        assert_eq!((b.name.as_str(), b.seed, b.duration_s), ("b", 42, 5.0));
        assert_eq!(
            suite.runs[1].source,
            ScenarioSource::Builtin("hover".into())
        );
    }

    #[test]
    fn suite_scenario_paths_are_relative_to_the_suite_file() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("suites");
        std::fs::create_dir(&sub).unwrap();
        std::fs::write(
            dir.path().join("mine.toml"),
            "name = \"mine\"\nduration_s = 7.0\nseed = 3\n[trajectory]\nkind = \"hover\"\n[[faults]]\nkind = \"frame_drop\"\nstart_s = 1.0\nend_s = 2.0\n",
        )
        .unwrap();
        let path = sub.join("s.toml");
        std::fs::write(
            &path,
            format!("{HEADER}[[runs]]\nname = \"r\"\nscenario = \"../mine.toml\"\n"),
        )
        .unwrap();
        let suite = Suite::load(&path).unwrap();
        let run = &suite.runs[0];
        assert_eq!(run.source, ScenarioSource::File(sub.join("../mine.toml")));
        assert_eq!(
            (run.scenario.name.as_str(), run.scenario.duration_s),
            ("r", 7.0)
        );
        assert_eq!(
            run.scenario.faults.faults.len(),
            1,
            "a run without faults keeps the scenario's"
        );
        assert_eq!(
            run.scenario.base_dir.as_deref(),
            Some(sub.join("..").as_path())
        );
    }

    #[test]
    fn suite_run_faults_replace_the_scenarios() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("faulty.toml"),
            "name = \"f\"\nduration_s = 10.0\n[trajectory]\nkind = \"hover\"\n[[faults]]\nkind = \"frame_drop\"\nstart_s = 1.0\nend_s = 2.0\n",
        )
        .unwrap();
        let text = format!(
            "{HEADER}[[runs]]\nname = \"replaced\"\nscenario = \"faulty.toml\"\n[[runs.faults]]\nkind = \"lighting\"\nmode = \"blackout\"\nstart_s = 3.0\nend_s = 5.0\n[[runs.faults]]\nkind = \"imu_dropout\"\nstart_s = 6.0\nend_s = 8.0\nintensity = 0.5\n\n[[runs]]\nname = \"cleared\"\nscenario = \"faulty.toml\"\nfaults = []\n"
        );
        let suite = Suite::from_toml(&text, "s.toml", dir.path()).unwrap();
        let kinds: Vec<_> = suite.runs[0]
            .scenario
            .faults
            .faults
            .iter()
            .map(|f| (f.kind(), f.start_s, f.end_s, f.intensity))
            .collect();
        assert_eq!(
            kinds,
            [("lighting", 3.0, 5.0, 1.0), ("imu_dropout", 6.0, 8.0, 0.5)]
        );
        assert!(suite.runs[1].scenario.faults.faults.is_empty());
    }

    #[test]
    fn suite_flies_another_suites_runs_with_the_rigs_calibration_error() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("base.toml"),
            format!(
                "{HEADER}[[runs]]\nname = \"a\"\nscenario = \"hover\"\nduration_s = 8.0\n[[runs.faults]]\nkind = \"frame_drop\"\nstart_s = 1.0\nend_s = 2.0\n\n[[runs]]\nname = \"b\"\nscenario = \"circle\"\nduration_s = 5.0\nfaults = []\n"
            ),
        )
        .unwrap();
        let text = format!(
            "{HEADER}runs_from = \"base.toml\"\n[calibration_error]\nrotation_deg = [0.5, -0.5, 1.0]\ntranslation_m = [0.003, 0.0, 0.0]\n\n[[runs]]\nname = \"c\"\nscenario = \"hover\"\nduration_s = 3.0\nfaults = []\n"
        );
        let suite = Suite::from_toml(&text, "rig.toml", dir.path()).unwrap();
        let base = Suite::load(&dir.path().join("base.toml")).unwrap();
        let names: Vec<_> = suite.runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, ["a", "b", "c"], "inherited runs first, in order");
        for (run, duration) in suite.runs.iter().zip([8.0, 5.0, 3.0]) {
            let faults = &run.scenario.faults.faults;
            let last = faults.last().expect("the calibration error");
            assert_eq!(
                (last.kind(), last.start_s, last.end_s, last.intensity),
                ("extrinsic_error", 0.0, duration, 1.0),
                "{}",
                run.name
            );
            let FaultEffect::ExtrinsicError(params) = &last.effect else {
                unreachable!("checked the kind")
            };
            assert_eq!(params.rotation_deg, [0.5, -0.5, 1.0]);
            assert_eq!(params.translation_m, [0.003, 0.0, 0.0]);
        }
        for (inherited, original) in suite.runs.iter().zip(&base.runs) {
            let faults = &inherited.scenario.faults.faults;
            assert_eq!(
                faults[..faults.len() - 1],
                original.scenario.faults.faults[..],
                "the run's own faults come first, as they were"
            );
            assert_eq!(
                Scenario {
                    faults: original.scenario.faults.clone(),
                    ..inherited.scenario.clone()
                },
                original.scenario
            );
        }
    }

    #[test]
    fn suite_inheritance_errors_name_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let run = "[[runs]]\nname = \"a\"\nscenario = \"hover\"\nduration_s = 5.0\n";
        std::fs::write(dir.path().join("base.toml"), format!("{HEADER}{run}")).unwrap();
        std::fs::write(
            dir.path().join("nested.toml"),
            format!("{HEADER}runs_from = \"base.toml\"\n"),
        )
        .unwrap();
        std::fs::write(
            dir.path().join("calibrated.toml"),
            format!(
                "{HEADER}{run}[[runs.faults]]\nkind = \"extrinsic_error\"\nstart_s = 0.0\nend_s = 5.0\nrotation_deg = [1.0, 0.0, 0.0]\n"
            ),
        )
        .unwrap();
        let calibration = "[calibration_error]\nrotation_deg = [0.0, 0.0, 1.0]\n";
        let cases = [
            (
                "missing file",
                format!("{HEADER}runs_from = \"nowhere.toml\"\n"),
                ":3: runs_from",
                "nowhere.toml",
            ),
            (
                "nested",
                format!("{HEADER}runs_from = \"nested.toml\"\n"),
                ":3: runs_from",
                "one level",
            ),
            (
                "duplicate name",
                format!("{HEADER}runs_from = \"base.toml\"\n{run}"),
                ":5: runs[0].name",
                "first used at runs_from",
            ),
            (
                "second calibration",
                format!("{HEADER}runs_from = \"calibrated.toml\"\n{calibration}"),
                ":4: calibration_error",
                "of its own",
            ),
            (
                "unknown key",
                format!("{HEADER}runs_from = \"base.toml\"\n[calibration_error]\nyaw_deg = 1.0\n"),
                "line 5",
                "yaw_deg",
            ),
        ];
        for (case, text, place, detail) in cases {
            let err = Suite::from_toml(&text, "rig.toml", dir.path())
                .unwrap_err()
                .to_string();
            assert!(err.starts_with("rig.toml"), "{case}: {err}");
            assert!(err.contains(place), "{case}: {err}");
            assert!(err.contains(detail), "{case}: {err}");
        }
    }

    #[test]
    fn suite_errors_name_the_file_line_and_field() {
        let run = "[[runs]]\nname = \"a\"\nscenario = \"hover\"\n";
        let cases = [
            (
                "unknown top-level key",
                format!("{HEADER}colour = 1\n{run}"),
                "line 3",
                "colour",
            ),
            (
                "unknown run key",
                format!("{HEADER}{run}speed = 2.0\n"),
                "line 6",
                "speed",
            ),
            (
                "duplicate run name",
                format!("{HEADER}{run}{run}"),
                ":7: runs[1].name",
                "first used at line 4",
            ),
            (
                "unknown built-in",
                format!("{HEADER}[[runs]]\nname = \"a\"\nscenario = \"loop\"\n"),
                ":5: runs[0].scenario",
                "circle, figure8",
            ),
            (
                "missing scenario file",
                format!("{HEADER}[[runs]]\nname = \"a\"\nscenario = \"nowhere.toml\"\n"),
                ":5: runs[0].scenario",
                "nowhere.toml",
            ),
            (
                "a name that is no folder",
                format!("{HEADER}[[runs]]\nname = \"a/b\"\nscenario = \"hover\"\n"),
                ":4: runs[0].name",
                "folder name",
            ),
            (
                "a hidden name",
                format!("{HEADER}[[runs]]\nname = \".a\"\nscenario = \"hover\"\n"),
                ":4: runs[0].name",
                "starts with '.'",
            ),
            (
                "a bad duration",
                format!("{HEADER}{run}duration_s = -1.0\n"),
                ":6: runs[0].duration_s",
                "positive",
            ),
            (
                "an unknown fault kind",
                format!(
                    "{HEADER}{run}[[runs.faults]]\nkind = \"quake\"\nstart_s = 1.0\nend_s = 2.0\n"
                ),
                "line",
                "quake",
            ),
            (
                "a fault window past the flight",
                format!(
                    "{HEADER}{run}duration_s = 5.0\n\n[[runs.faults]]\nkind = \"frame_drop\"\nstart_s = 4.0\nend_s = 9.0\n"
                ),
                ":8: runs[0].faults",
                "end_s",
            ),
            (
                "overlapping faults",
                format!(
                    "{HEADER}{run}[[runs.faults]]\nkind = \"motion_blur\"\nstart_s = 1.0\nend_s = 3.0\n[[runs.faults]]\nkind = \"motion_blur\"\nstart_s = 2.0\nend_s = 4.0\n"
                ),
                ":6: runs[0].faults",
                "overlap",
            ),
            (
                "no runs",
                format!("{HEADER}runs = []\n"),
                "runs",
                "at least one",
            ),
        ];
        for (case, text, place, detail) in cases {
            let err = error(&text);
            assert!(err.starts_with("test_suite.toml"), "{case}: {err}");
            assert!(err.contains(place), "{case}: {err}");
            assert!(err.contains(detail), "{case}: {err}");
        }
    }

    #[test]
    fn suite_run_errors_keep_the_error_that_refused_the_run() {
        let run = "[[runs]]\nname = \"a\"\nscenario = \"nowhere.toml\"\n";
        let missing = parse(&format!("{HEADER}{run}")).unwrap_err();
        let mut chain =
            std::iter::successors(Some(&missing as &(dyn std::error::Error + 'static)), |e| {
                e.source()
            });
        assert!(
            chain.any(|e| e.downcast_ref::<std::io::Error>().is_some()),
            "the read error is lost: {missing:?}"
        );
        let late = parse(&format!(
            "{HEADER}[[runs]]\nname = \"a\"\nscenario = \"hover\"\nduration_s = 5.0\n[[runs.faults]]\nkind = \"frame_drop\"\nstart_s = 4.0\nend_s = 9.0\n"
        ))
        .unwrap_err();
        assert!(
            matches!(&late, SuiteError::Run { problem, .. } if matches!(**problem, RunProblem::Faults(_))),
            "{late:?}"
        );
    }

    /// The shipped suites, resolved.
    fn shipped(name: &str) -> Suite {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("suites")
            .join(format!("{name}.toml"));
        Suite::load(&path).unwrap_or_else(|e| panic!("{e}"))
    }

    /// A fault window, to compare suites by: its bounds in ns.
    fn windows(suite: &Suite) -> HashSet<(i64, i64)> {
        suite
            .runs
            .iter()
            .flat_map(|run| &run.scenario.faults.faults)
            .map(|f| (f.start_ns(), f.end_ns()))
            .collect()
    }

    #[test]
    fn shipped_suites_resolve_and_build() {
        for name in ["muse_train", "muse_val", "muse_test"] {
            let suite = shipped(name);
            assert_eq!(suite.name, name);
            assert!(!suite.description.is_empty(), "{name}: no description");
            let faulted = suite
                .runs
                .iter()
                .filter(|r| !r.scenario.faults.faults.is_empty())
                .count();
            assert!(
                faulted > 0 && faulted < suite.runs.len(),
                "{name}: both clean and faulted runs"
            );
            for run in &suite.runs {
                run.scenario
                    .build()
                    .unwrap_or_else(|e| panic!("{name}/{}: {e}", run.name));
                assert!(run.scenario.camera.enabled, "{name}/{}", run.name);
            }
        }
        assert!((16..=20).contains(&shipped("muse_train").runs.len()));
        assert!((6..=8).contains(&shipped("muse_val").runs.len()));
        assert!((6..=8).contains(&shipped("muse_test").runs.len()));
    }

    #[test]
    fn miscalibrated_suites_fly_the_shipped_suites_on_one_rig() {
        let mut calibrations = Vec::new();
        for name in ["muse_train", "muse_val", "muse_test"] {
            let base = shipped(name);
            let rig = shipped(&format!("{name}_miscalibrated"));
            assert_eq!(rig.runs.len(), base.runs.len(), "{name}");
            for (run, original) in rig.runs.iter().zip(&base.runs) {
                let (last, own) = run
                    .scenario
                    .faults
                    .faults
                    .split_last()
                    .expect("the calibration error");
                assert_eq!(own, &original.scenario.faults.faults[..], "{}", run.name);
                let FaultEffect::ExtrinsicError(params) = &last.effect else {
                    panic!("{}: the last fault is a {}", run.name, last.kind())
                };
                calibrations.push(params.clone());
            }
        }
        assert!(calibrations.windows(2).all(|pair| pair[0] == pair[1]));
        assert!(calibrations[0].rotation_deg.iter().any(|&r| r != 0.0));
    }

    #[test]
    fn shipped_suites_share_no_seed_run_name_or_fault_window() {
        // Training, validation (the kept epoch and the recalibration) and
        // the held-out test: each pair apart.
        for (first, second) in [
            ("muse_train", "muse_test"),
            ("muse_train", "muse_val"),
            ("muse_val", "muse_test"),
        ] {
            let (a, b) = (shipped(first), shipped(second));
            assert!(!a.runs.is_empty() && !b.runs.is_empty());
            let seeds: HashSet<u64> = a.runs.iter().map(|r| r.scenario.seed).collect();
            let names: HashSet<&str> = a.runs.iter().map(|r| r.name.as_str()).collect();
            for run in &b.runs {
                assert!(
                    !seeds.contains(&run.scenario.seed),
                    "{second}/{}: seed {} is used in {first}",
                    run.name,
                    run.scenario.seed
                );
                assert!(
                    !names.contains(run.name.as_str()),
                    "{second}/{}: a run name of {first} too would share an output folder",
                    run.name
                );
            }
            let (a_windows, b_windows) = (windows(&a), windows(&b));
            assert!(!b_windows.is_empty(), "{second}: no fault window");
            let shared: Vec<_> = b_windows.intersection(&a_windows).collect();
            assert!(
                shared.is_empty(),
                "windows in {first} and {second} (ns): {shared:?}"
            );
        }
        let test = shipped("muse_test");
        let replays = test
            .runs
            .iter()
            .filter(|r| matches!(r.source, ScenarioSource::File(_)))
            .filter(|r| {
                matches!(
                    r.scenario.trajectory,
                    crate::scenario::TrajectorySpec::Replay(_)
                )
            })
            .count();
        assert!(replays >= 2, "the test suite replays real flights");
    }
}
