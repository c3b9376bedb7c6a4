//! `muse suite`: every run of a suite file generated into `OUT/<run name>/`,
//! resuming where an earlier invocation stopped.
//!
//! A run folder is complete when it exists: `generate` writes each run into
//! a hidden sibling and renames it into place only once every file is
//! written, so an interrupted run leaves nothing at `OUT/<run name>/`. SIGINT
//! and SIGTERM remove the hidden siblings of the runs under way before the
//! process exits (`src/main.rs`); what a killed run left is cleared when the
//! run is generated again. A run
//! whose folder exists is skipped if the folder's `scenario.toml` is the
//! flight the suite asks for; a folder holding another flight is an error,
//! reported before anything is generated, so that a changed suite never
//! silently mixes old and new runs.

use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Mutex, mpsc};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use muse_scenarios::generate::{GenerateError, GenerateSummary, generate};
use muse_scenarios::scenario::Scenario;
use muse_scenarios::suite::{Suite, SuiteRun};
use muse_sim::faults::{Fault, FaultEffect, LightingMode};

#[derive(Args)]
pub struct SuiteArgs {
    /// Suite TOML file: the runs, each a scenario (built-in name or file
    /// relative to the suite) with its seed, duration and faults.
    #[arg(long, value_name = "FILE")]
    suite: PathBuf,
    /// Output folder: one run folder per run, `DIR/<run name>/`, as `muse
    /// generate` writes it. Runs already there are skipped.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Runs generated at once. One run keeps about one core busy (the
    /// flight loop is serial, and llvmpipe's share of the frame is small),
    /// so on two cores two at once finish a suite sooner than one at a
    /// time; the files are the same byte for byte either way.
    #[arg(long, value_name = "N", default_value = "2")]
    jobs: NonZeroUsize,
}

/// What is at a run's folder.
enum Existing {
    /// Nothing (or an empty folder): the run is to be generated.
    Absent,
    /// The run, complete.
    Complete,
}

pub fn run_suite_command(args: &SuiteArgs) -> Result<()> {
    let started = Instant::now();
    let suite = Suite::load(&args.suite)?;
    let origin = args.suite.display();
    let mut pending = Vec::new();
    let mut conflicts = Vec::new();
    for run in &suite.runs {
        let dir = args.out.join(&run.name);
        match existing_run(&dir, &run.scenario) {
            Ok(Existing::Absent) => pending.push(run),
            Ok(Existing::Complete) => println!(
                "skipped {}: {} already holds this run",
                run.name,
                dir.display()
            ),
            Err(e) => conflicts.push(format!("{e:#}")),
        }
    }
    if !conflicts.is_empty() {
        bail!(
            "suite {origin}: {} run folder(s) in {} are not the suite's runs; move or remove them to regenerate them:\n  {}",
            conflicts.len(),
            args.out.display(),
            conflicts.join("\n  ")
        );
    }
    let skipped = suite.runs.len() - pending.len();
    if !pending.is_empty() {
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating the output folder {}", args.out.display()))?;
        generate_all(&suite, &pending, &args.out, args.jobs.get())
            .with_context(|| format!("suite {origin}"))?;
    }
    println!(
        "suite {}: {} run(s) in {}: {} generated, {} skipped, {:.1} s wall",
        suite.name,
        suite.runs.len(),
        args.out.display(),
        pending.len(),
        skipped,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Whether `dir` holds nothing yet or the complete run of `scenario`; an
/// error when it holds something else.
fn existing_run(dir: &Path, scenario: &Scenario) -> Result<Existing> {
    if !dir.exists() {
        return Ok(Existing::Absent);
    }
    if !dir.is_dir() {
        bail!("{} exists and is not a folder", dir.display());
    }
    let mut entries =
        std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?;
    if entries.next().is_none() {
        return Ok(Existing::Absent);
    }
    let path = dir.join("scenario.toml");
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "{} is not empty but has no readable scenario.toml: not a run of muse generate",
            dir.display()
        )
    })?;
    let written = Scenario::from_toml(&text, &path.display().to_string(), None)
        .with_context(|| format!("{} is not the run {}", dir.display(), scenario.name))?;
    let (written, wanted) = (as_flown(&written), as_flown(scenario));
    if written == wanted {
        return Ok(Existing::Complete);
    }
    let (written, wanted) = (written.to_toml(), wanted.to_toml());
    let difference = written
        .lines()
        .zip(wanted.lines())
        .find(|(a, b)| a != b)
        .map(|(a, b)| format!("it has `{a}` where the suite has `{b}`"))
        .unwrap_or_else(|| "the suite's scenario has more or fewer settings".to_string());
    bail!(
        "{} holds another flight than run {}: {difference}",
        path.display(),
        scenario.name
    )
}

/// A scenario as `generate` records it in `scenario.toml`: the room's
/// default lights filled in, and no folder (which the file does not store).
fn as_flown(scenario: &Scenario) -> Scenario {
    Scenario {
        lighting: Some(scenario.lighting()),
        base_dir: None,
        ..scenario.clone()
    }
}

/// Generates `pending` into `out` with `jobs` runs at a time; after a
/// failure no further run is started, the runs under way finish, and the
/// first failure is returned.
fn generate_all(suite: &Suite, pending: &[&SuiteRun], out: &Path, jobs: usize) -> Result<()> {
    let bar = ProgressBar::new(pending.len() as u64).with_style(
        ProgressStyle::with_template(
            "suite {prefix} [{bar:30}] {pos}/{len} runs, {elapsed} elapsed, eta {eta}: {msg}",
        )
        .context("progress bar template")?
        .progress_chars("=> "),
    );
    bar.set_prefix(suite.name.clone());
    let jobs = jobs.min(pending.len());
    // What each worker is flying: run name, simulated seconds done, total.
    let current: Mutex<Vec<Option<(String, f64, f64)>>> = Mutex::new(vec![None; jobs]);
    let show = |slot: usize, state: Option<(String, f64, f64)>| {
        let Ok(mut current) = current.lock() else {
            return;
        };
        current[slot] = state;
        let message: Vec<String> = current
            .iter()
            .flatten()
            .map(|(name, done, total)| format!("{name} {done:.0}/{total:.0} s"))
            .collect();
        bar.set_message(message.join(", "));
    };
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let (sender, receiver) = mpsc::channel::<(&SuiteRun, Result<GenerateSummary, GenerateError>)>();
    let mut failure = None;
    let mut done = 0;
    std::thread::scope(|scope| {
        for slot in 0..jobs {
            let sender = sender.clone();
            let (next, stop, show) = (&next, &stop, &show);
            scope.spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    let Some(run) = pending.get(next.fetch_add(1, Ordering::Relaxed)) else {
                        break;
                    };
                    let total = run.scenario.duration_s;
                    show(slot, Some((run.name.clone(), 0.0, total)));
                    let result = generate(&run.scenario, &out.join(&run.name), false, &mut |s| {
                        show(slot, Some((run.name.clone(), s, total)))
                    });
                    show(slot, None);
                    if result.is_err() {
                        stop.store(true, Ordering::Relaxed);
                    }
                    if sender.send((run, result)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(sender);
        for (run, result) in receiver {
            match result {
                Ok(summary) => {
                    done += 1;
                    bar.inc(1);
                    bar.suspend(|| println!("{}", run_line(run, &summary, done, pending.len())));
                }
                Err(e) if failure.is_none() => {
                    failure = Some(anyhow::Error::new(e).context(format!(
                        "generating run {} into {}",
                        run.name,
                        out.join(&run.name).display()
                    )));
                }
                Err(e) => bar.suspend(|| eprintln!("run {} failed too: {e}", run.name)),
            }
        }
    });
    bar.finish_and_clear();
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// The line printed when a run is written: name, flight, timing, faults.
fn run_line(run: &SuiteRun, summary: &GenerateSummary, done: usize, total: usize) -> String {
    let faults = &run.scenario.faults.faults;
    let faults = match faults.is_empty() {
        true => "no faults".to_string(),
        false => format!(
            "faults: {}",
            faults
                .iter()
                .map(fault_label)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    format!(
        "done {} ({done}/{total}): {}, seed {}, {:.1} s simulated in {:.1} s wall, {} stereo pairs; {faults}",
        run.name,
        run.source,
        run.scenario.seed,
        summary.simulated_s,
        summary.wall_s,
        summary.stereo_frames,
    )
}

/// A fault in a few words: `lighting blackout [21, 24) s at 1`.
fn fault_label(fault: &Fault) -> String {
    let kind = match &fault.effect {
        FaultEffect::Lighting(params) => {
            let mode = match params.mode {
                LightingMode::Step => "step",
                LightingMode::Ramp => "ramp",
                LightingMode::Flicker => "flicker",
                LightingMode::Blackout => "blackout",
            };
            format!("lighting {mode}")
        }
        _ => fault.kind().to_string(),
    };
    format!(
        "{kind} [{}, {}) s at {}",
        fault.start_s, fault.end_s, fault.intensity
    )
}
