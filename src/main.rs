//! `muse`: the command line of the MUSE harness.

mod bench;
mod learning;
mod odometry;
mod pretrain_command;
mod suite_command;

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::error::ErrorKind;
use clap::{Args, CommandFactory, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use muse_core::formats::image::write_gray_png;
use muse_estimator::compute::ComputeDevice;
use muse_scenarios::generate::generate;
use muse_scenarios::render::{render_frame, side_by_side};
use muse_scenarios::scenario::{BUILTIN, DEFAULT_SCENARIO, Scenario, builtin};

/// mimalloc instead of glibc's allocator: burn allocates and frees tensors
/// of tens of MB every training step, which glibc hands back to the kernel
/// and faults in again page by page (the figures: docs/benchmarks.md).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// `mi_option_purge_delay` of mimalloc 3's `mi_option_t` (`mimalloc.h`;
/// the Rust binding names no constant for it): how long freed memory waits
/// before it goes back to the kernel, in ms, -1 for never (1000 by
/// default, `options.c`).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Keeps freed memory in the process: with mimalloc's default delay of a
/// second, the buffers one training step frees are handed back before the
/// next step allocates them again, and the kernel faults in and zeroes
/// them anew. The price is a somewhat higher peak memory (the figures, of
/// `muse bench train` runs: docs/benchmarks.md).
fn keep_freed_memory() {
    // SAFETY: sets a plain integer option of the allocator; mimalloc reads
    // it when it next purges.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
}

/// Simulation-driven stress-testing harness for learned uncertainty in
/// visual-inertial odometry.
#[derive(Parser)]
#[command(name = "muse", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fly a scenario and write an EuRoC ASL dataset (IMU, ground truth,
    /// stereo cameras, calibration, fault timeline) plus TUM trajectories
    /// and a plot.
    Generate(GenerateArgs),
    /// Render one stereo frame of a scenario, both eyes side by side, as a
    /// PNG for a person to look at.
    Render(RenderArgs),
    /// Generate every run of a suite file (TOML: runs of scenarios with
    /// their seeds, durations and faults) into `DIR/<run name>/`, skipping
    /// runs already there.
    Suite(suite_command::SuiteArgs),
    /// Run the toy stereo VIO over an EuRoC ASL folder: a TUM trajectory
    /// and, with --cov, each pose's covariance.
    Vio(odometry::VioArgs),
    /// Score an estimated trajectory against ground truth: ATE, RPE and,
    /// with covariances, NEES.
    Score(odometry::ScoreArgs),
    /// The old name of `score`, too close to `eval`: refused with a hint
    /// for one release, whatever follows it.
    #[command(hide = true, disable_help_flag = true)]
    Evaluate {
        /// Everything after `evaluate`, echoed in the hint as `muse score`'s
        /// arguments.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
        args: Vec<OsString>,
    },
    /// Build a MUSE training dataset from run folders: the VIO over each
    /// run, frame records with ground truth, image statistics, IMU slots
    /// and fault flags, written as safetensors files and a JSON manifest.
    Dataset(learning::DatasetArgs),
    /// Pretrain one of MUSE's frozen encoders (keypoint image encoder,
    /// inertial ResNet1D) on generated run folders.
    Pretrain(pretrain_command::PretrainArgs),
    /// Train a MUSE model on a dataset (`muse dataset`), with checkpoints.
    Train(learning::TrainArgs),
    /// Fit a trained model's covariance recalibration (the factor on its
    /// translation-rotation cross-covariance, and with --scale on the whole)
    /// on the validation flights of its dataset.
    Recalibrate(learning::RecalibrateArgs),
    /// Run a MUSE model on a run folder or dataset: metrics of MUSE and its
    /// baselines on 100-frame chunks, corrected trajectories.
    Eval(learning::EvalArgs),
    /// Measure speed (figures for the README).
    Bench {
        #[command(subcommand)]
        target: BenchTarget,
    },
}

/// Which scenario, and the overrides every command accepts.
#[derive(Args)]
struct ScenarioArgs {
    /// Scenario TOML file, or the name of a built-in scenario (circle,
    /// figure8, hover, random, square, static). Default: the built-in circle.
    #[arg(long, value_name = "FILE|NAME")]
    scenario: Option<String>,
    /// Override the scenario's seed.
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Override the scenario's duration, seconds.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Do not render the cameras (the IMU-only fast path).
    #[arg(long)]
    no_camera: bool,
    /// Render each image at the middle of its exposure, without motion blur.
    #[arg(long)]
    no_blur: bool,
}

impl ScenarioArgs {
    fn load(&self) -> Result<Scenario> {
        let mut scenario = load_scenario(self.scenario.as_deref())?;
        if let Some(seed) = self.seed {
            scenario.seed = seed;
        }
        if let Some(duration) = self.duration {
            scenario.duration_s = duration;
        }
        if self.no_camera {
            scenario.camera.enabled = false;
        }
        if self.no_blur {
            scenario.camera.motion_blur = false;
        }
        Ok(scenario)
    }
}

#[derive(Args)]
struct GenerateArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Output folder of the dataset.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Replace a non-empty output folder.
    #[arg(long)]
    force: bool,
}

#[derive(Args)]
struct RenderArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Time of the frame in the flight, seconds.
    #[arg(long, value_name = "T", default_value_t = 5.0)]
    time: f64,
    /// Output PNG: left | right.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
}

#[derive(Subcommand)]
enum BenchTarget {
    /// Throughput of `generate`, in simulated seconds per wall second.
    Generate {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Runs; the median is reported.
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// Stereo render and read-back rate of the renderer.
    Render {
        /// Stereo pairs per measurement.
        #[arg(long, default_value_t = 200)]
        frames: usize,
    },
    /// Frame rate of the VIO (front end and filter) on one core, on stereo
    /// pairs rendered beforehand.
    Vio {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Runs; the median is reported.
        #[arg(long, default_value_t = 3)]
        repeats: usize,
    },
    /// Seconds per MUSE training step at the paper's sizes (T = 100
    /// frames, 300 tokens, 4 Mamba blocks of width 128).
    Train {
        /// Windows per batch.
        #[arg(long, default_value_t = 32)]
        batch: usize,
        /// Timed steps (after one warm-up); the median is reported.
        #[arg(long, default_value_t = 5)]
        steps: usize,
        /// Where the steps run: cpu, or wgpu (a build with `--features wgpu`).
        #[arg(long, default_value = "cpu", value_name = "cpu|wgpu")]
        device: ComputeDevice,
    },
    /// The selective-scan kernel alone, forward and backward, at one
    /// training step's size per Mamba block.
    Scan {
        /// Sequences per batch.
        #[arg(long, default_value_t = 32)]
        batch: usize,
        /// Runs; the median is reported.
        #[arg(long, default_value_t = 10)]
        repeats: usize,
    },
    /// MUSE inference on one core: one window of 100 frames, and the
    /// streaming update per frame.
    Inference {
        /// Runs; the median is reported.
        #[arg(long, default_value_t = 50)]
        repeats: usize,
        /// Where the window runs: cpu, or wgpu (a build with `--features
        /// wgpu`); the streaming update and the encoders run on the CPU.
        #[arg(long, default_value = "cpu", value_name = "cpu|wgpu")]
        device: ComputeDevice,
    },
}

/// Refuses `muse evaluate ARGS` as clap refuses a usage error (exit code
/// 2), naming the command it became and the one it is easily taken for,
/// with the command line to run instead.
fn refuse_evaluate(args: &[OsString]) -> ! {
    let command_line: Vec<String> = ["muse", "score"]
        .into_iter()
        .map(String::from)
        .chain(args.iter().map(|arg| shell_word(&arg.to_string_lossy())))
        .collect();
    Cli::command()
        .error(
            ErrorKind::InvalidSubcommand,
            format!(
                "`muse evaluate` was renamed `muse score` (score a trajectory against ground truth); `muse eval` runs a MUSE model\n\n  tip: {}",
                command_line.join(" ")
            ),
        )
        .exit()
}

/// `word` as a POSIX shell reads it back: as it is when it has no special
/// characters, else in single quotes.
fn shell_word(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./,:=+@%".contains(c));
    if plain {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

/// Reads a scenario given as a file path or a built-in name.
fn load_scenario(arg: Option<&str>) -> Result<Scenario> {
    let name = arg.unwrap_or(DEFAULT_SCENARIO);
    let path = Path::new(name);
    if path.exists() {
        return Ok(Scenario::load(path)?);
    }
    match builtin(name) {
        Some(scenario) => Ok(scenario?),
        None => {
            let names: Vec<_> = BUILTIN.iter().map(|(n, _)| *n).collect();
            bail!(
                "scenario {name}: no such file, and not a built-in scenario (built-in: {})",
                names.join(", ")
            )
        }
    }
}

fn run_generate(args: &GenerateArgs) -> Result<()> {
    let scenario = args.scenario.load()?;
    let bar = ProgressBar::new((scenario.duration_s * 1000.0).round().max(1.0) as u64).with_style(
        ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} ms simulated, {elapsed} elapsed, eta {eta}",
        )
        .context("progress bar template")?
        .progress_chars("=> "),
    );
    bar.set_message(format!("generate {}", scenario.name));
    let summary = generate(&scenario, &args.out, args.force, &mut |done_s| {
        bar.set_position((done_s * 1000.0).round() as u64)
    })
    .with_context(|| format!("generating {}", args.out.display()))?;
    bar.finish_and_clear();
    println!(
        "wrote {}: {:.1} s simulated in {:.2} s wall ({:.0}x real time), {} IMU samples, {} ground-truth states, {} stereo pairs",
        summary.path.display(),
        summary.simulated_s,
        summary.wall_s,
        summary.simulated_s / summary.wall_s.max(1e-9),
        summary.imu_samples,
        summary.groundtruth_samples,
        summary.stereo_frames,
    );
    if let Some(rmse) = summary.tracking_rmse_m {
        println!(
            "tracking RMSE against the reference after the first second: {:.2} cm",
            rmse * 100.0
        );
    }
    Ok(())
}

fn run_render(args: &RenderArgs) -> Result<()> {
    let scenario = args.scenario.load()?;
    let frame = render_frame(&scenario, args.time)
        .with_context(|| format!("rendering {} at {} s", scenario.name, args.time))?;
    write_gray_png(&args.out, &side_by_side(&frame.left, &frame.right))?;
    println!(
        "wrote {}: {} at t = {:.3} s, {} x {} per eye, exposure {:.1} ms in {} sub-frame(s)",
        args.out.display(),
        scenario.name,
        frame.exposure_mid_ns as f64 * 1e-9,
        frame.left.width,
        frame.left.height,
        frame.exposure_ms,
        frame.subframes
    );
    Ok(())
}

/// Removes the unfinished outputs (the hidden staging folders and temporary
/// files of [`muse_core::formats::atomic`]) when SIGINT or SIGTERM arrives,
/// then exits with 128 + the signal's number (130, 143), as a shell reports
/// a process the signal ended. The outputs' destructors, which remove them
/// when a command fails, do not run when a signal ends the process.
#[cfg(unix)]
fn remove_unfinished_outputs_on_signals() -> Result<()> {
    use muse_core::formats::atomic::remove_unfinished;
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
        .context("listening for SIGINT and SIGTERM")?;
    std::thread::Builder::new()
        .name("signals".to_string())
        .spawn(move || {
            if let Some(signal) = signals.forever().next() {
                // Held until the exit: no output is created or committed
                // after the removal.
                let removal = remove_unfinished();
                for path in removal.removed() {
                    eprintln!("interrupted: removed the unfinished {}", path.display());
                }
                for (path, error) in removal.failed() {
                    eprintln!(
                        "interrupted: cannot remove the unfinished {}: {error}",
                        path.display()
                    );
                }
                // The bare _exit: `std::process::exit` runs the C
                // libraries' at-exit hooks and destructors, which crashed
                // (SIGSEGV, SIGABRT) while the renderer's threads ran on.
                signal_hook::low_level::exit(128 + signal);
            }
        })
        .context("starting the thread that takes SIGINT and SIGTERM")?;
    Ok(())
}

/// An error and its causes on one line, each said once: the libraries'
/// errors quote their source in their own message and also return it as
/// `source()`, so anyhow's `{:#}` would print it twice
/// ("Is a directory (os error 21): Is a directory (os error 21)").
fn error_message(error: &anyhow::Error) -> String {
    let mut message = String::new();
    for cause in error.chain() {
        let text = cause.to_string();
        if message.contains(&text) {
            continue;
        }
        if !message.is_empty() {
            message.push_str(": ");
        }
        message.push_str(&text);
    }
    message
}

fn main() -> ExitCode {
    // Mesa's Vulkan loader complains on stderr when XDG_RUNTIME_DIR is unset
    // (as in containers and CI); any writable folder silences it.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        // SAFETY: the first statement of `main`, before any thread exists.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir()) };
    }
    keep_freed_memory();
    let cli = Cli::parse();
    #[cfg(unix)]
    if let Err(e) = remove_unfinished_outputs_on_signals() {
        eprintln!(
            "warning: {}; an interrupted command may leave hidden unfinished outputs",
            error_message(&e)
        );
    }
    let result = match &cli.command {
        Command::Generate(args) => run_generate(args),
        Command::Render(args) => run_render(args),
        Command::Suite(args) => suite_command::run_suite_command(args),
        Command::Vio(args) => odometry::run_vio_command(args),
        Command::Score(args) => odometry::run_score_command(args),
        Command::Evaluate { args } => refuse_evaluate(args),
        Command::Dataset(args) => learning::run_dataset_command(args),
        Command::Pretrain(args) => pretrain_command::run_pretrain_command(args),
        Command::Train(args) => learning::run_train_command(args),
        Command::Recalibrate(args) => learning::run_recalibrate_command(args),
        Command::Eval(args) => learning::run_eval_command(args),
        Command::Bench { target } => match target {
            BenchTarget::Generate { scenario, repeats } => scenario
                .load()
                .and_then(|s| bench::bench_generate(&s, *repeats)),
            BenchTarget::Render { frames } => bench::bench_render(*frames),
            BenchTarget::Vio { scenario, repeats } => {
                scenario.load().and_then(|s| bench::bench_vio(&s, *repeats))
            }
            BenchTarget::Train {
                batch,
                steps,
                device,
            } => bench::bench_train_step(*batch, *steps, *device),
            BenchTarget::Scan { batch, repeats } => bench::bench_scan(*batch, *repeats),
            BenchTarget::Inference { repeats, device } => bench::bench_inference(*repeats, *device),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_message(&e));
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_message_says_each_cause_once() {
        let io = std::io::Error::new(std::io::ErrorKind::IsADirectory, "Is a directory");
        let quoting = anyhow::Error::new(io).context("cannot read /tmp: Is a directory");
        let error = quoting.context("loading the scenario");
        assert_eq!(
            error_message(&error),
            "loading the scenario: cannot read /tmp: Is a directory"
        );
        let plain = anyhow::anyhow!("no such run").context("suite s.toml");
        assert_eq!(error_message(&plain), "suite s.toml: no such run");
    }

    #[test]
    fn purge_delay_option_is_mimallocs_and_is_set_to_never() {
        // SAFETY: reads and sets plain integer options of the allocator.
        let get = || unsafe { libmimalloc_sys::mi_option_get(MI_OPTION_PURGE_DELAY) };
        // mimalloc's default for the purge delay; another index would name
        // another option, with another default.
        assert_eq!(get(), 1000);
        keep_freed_memory();
        assert_eq!(get(), -1);
    }
}
