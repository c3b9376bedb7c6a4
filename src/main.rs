//! `muse`: the command line of the MUSE harness.

mod bench;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use muse_scenarios::generate::generate;
use muse_scenarios::scenario::{BUILTIN, DEFAULT_SCENARIO, Scenario, builtin};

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
    /// calibration) plus TUM trajectories and a plot.
    Generate(GenerateArgs),
    /// Measure speed (figures for the README).
    Bench {
        #[command(subcommand)]
        target: BenchTarget,
    },
}

#[derive(Subcommand)]
enum BenchTarget {
    /// Throughput of `generate` without cameras, in simulated seconds per
    /// wall second.
    Generate {
        /// Scenario TOML file or built-in name.
        #[arg(long, value_name = "FILE|NAME")]
        scenario: Option<String>,
        /// Simulated duration per run, seconds.
        #[arg(long, default_value_t = 60.0)]
        duration: f64,
        /// Runs; the median is reported.
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
}

#[derive(Args)]
struct GenerateArgs {
    /// Scenario TOML file, or the name of a built-in scenario (circle,
    /// figure8, hover, random, square, static). Default: the built-in circle.
    #[arg(long, value_name = "FILE|NAME")]
    scenario: Option<String>,
    /// Output folder of the dataset.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Override the scenario's seed.
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Override the scenario's duration, seconds.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Replace a non-empty output folder.
    #[arg(long)]
    force: bool,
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
    let mut scenario = load_scenario(args.scenario.as_deref())?;
    if let Some(seed) = args.seed {
        scenario.seed = seed;
    }
    if let Some(duration) = args.duration {
        scenario.duration_s = duration;
    }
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
        "wrote {}: {:.1} s simulated in {:.2} s wall ({:.0}x real time), {} IMU samples, {} ground-truth states",
        summary.path.display(),
        summary.simulated_s,
        summary.wall_s,
        summary.simulated_s / summary.wall_s.max(1e-9),
        summary.imu_samples,
        summary.groundtruth_samples
    );
    if let Some(rmse) = summary.tracking_rmse_m {
        println!(
            "tracking RMSE against the reference after the first second: {:.2} cm",
            rmse * 100.0
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Generate(args) => run_generate(args),
        Command::Bench {
            target:
                BenchTarget::Generate {
                    scenario,
                    duration,
                    repeats,
                },
        } => load_scenario(scenario.as_deref()).and_then(|mut s| {
            s.duration_s = *duration;
            bench::bench_generate(&s, *repeats)
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
