//! `muse dataset`: run folders into a MUSE training dataset (the VIO run
//! over each, frame records with ground truth and features, written as
//! safetensors files and a manifest).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use muse_estimator::muse::dataset::{FlightEntry, write_dataset};
use muse_estimator::muse::flight::{FlightRecord, FrameRecord, flight_name, load_flight};
use muse_estimator::vio::odometry::VioParams;

use crate::odometry::load_params;

#[derive(Args)]
pub struct DatasetArgs {
    /// Run folders as `muse generate` writes them (`mav0/` with ground
    /// truth, and `faults.csv`); each is one flight, named after its folder.
    #[arg(long, value_name = "DIR", num_args = 1.., required = true)]
    runs: Vec<PathBuf>,
    /// Output dataset folder (`manifest.json`, `flights/<name>.safetensors`);
    /// a dataset already there is replaced, anything else is refused.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// VIO settings, as `muse vio --params` takes them (TOML; keys as
    /// `VioParams`, missing keys take their defaults, unknown keys are
    /// errors).
    #[arg(long, value_name = "FILE.toml")]
    params: Option<PathBuf>,
}

pub fn run_dataset_command(args: &DatasetArgs) -> Result<()> {
    let params = load_params(args.params.as_deref())?;
    check_unique_names(&args.runs)?;
    let mut flights = Vec::with_capacity(args.runs.len());
    for (index, run) in args.runs.iter().enumerate() {
        let flight = load_run(run, &params, index, args.runs.len())?;
        println!("{}", flight_summary(&flight));
        flights.push(flight);
    }
    let manifest = write_dataset(&args.out, &flights)
        .with_context(|| format!("writing the dataset {}", args.out.display()))?;
    let frames: usize = manifest.flights.iter().map(|f| f.frames).sum();
    println!(
        "wrote {}: {} flight(s), {} frames",
        args.out.display(),
        manifest.flights.len(),
        frames
    );
    Ok(())
}

/// Refuses two runs that would give flights of the same name, before any
/// of them is loaded.
fn check_unique_names(runs: &[PathBuf]) -> Result<()> {
    let mut seen: HashMap<String, &Path> = HashMap::new();
    for run in runs {
        let name = flight_name(run)?;
        if let Some(first) = seen.insert(name.clone(), run) {
            bail!(
                "--runs {} and {} would both be flight {name:?}: flights are named after their folder",
                first.display(),
                run.display()
            );
        }
    }
    Ok(())
}

/// Loads one run, with a progress bar over its frames.
fn load_run(run: &Path, params: &VioParams, index: usize, runs: usize) -> Result<FlightRecord> {
    let bar = ProgressBar::new(0).with_style(
        ProgressStyle::with_template(
            "dataset {msg} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}",
        )
        .context("progress bar template")?
        .progress_chars("=> "),
    );
    bar.set_message(format!("{} ({}/{runs})", run.display(), index + 1));
    let flight = load_flight(run, params, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })
    .with_context(|| format!("loading the run {}", run.display()))?;
    bar.finish_and_clear();
    if flight.frames.is_empty() {
        bail!(
            "{}: the VIO never initialised: too short, or no texture",
            run.display()
        );
    }
    Ok(flight)
}

/// One line about a loaded flight.
fn flight_summary(flight: &FlightRecord) -> String {
    let entry = FlightEntry::of(flight);
    format!(
        "{}: {} frames over {:.2} s, {:.0} % with a fault, final position error {:.3} m (VIO anchored to the ground truth at the first frame)",
        entry.name,
        entry.frames,
        entry.duration_s,
        100.0 * entry.fault_fraction,
        final_position_error_m(&flight.frames)
    )
}

/// Distance between the VIO's and the true position at the last frame, m,
/// after moving the VIO's world onto the ground truth's by the transform
/// that makes their first poses equal: `true_from_vio = T_true,0 T_vio,0^-1`.
/// 0 without frames.
fn final_position_error_m(frames: &[FrameRecord]) -> f64 {
    let (Some(first), Some(last)) = (frames.first(), frames.last()) else {
        return 0.0;
    };
    let true_from_vio = first.world_from_body_true * first.world_from_body_vio.inverse();
    let anchored = true_from_vio * last.world_from_body_vio;
    (anchored.translation.vector - last.world_from_body_true.translation.vector).norm()
}
