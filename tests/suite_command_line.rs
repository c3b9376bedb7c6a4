//! `muse suite` as a user runs it: every run written to its folder with its
//! faults, a second invocation skipping what is done, a changed suite
//! refused rather than mixed with old runs, and errors that name the suite
//! file and line.

mod common;

use std::path::Path;

use common::{muse, text};
use muse_core::formats::faults::read_faults_csv;

/// Two runs of 4 s, the second with a lighting blackout.
const TINY: &str = r#"name = "tiny"
description = "two short runs"

[[runs]]
name = "hover_clean"
scenario = "hover"
seed = 3
duration_s = 4.0
faults = []

[[runs]]
name = "circle_dark"
scenario = "circle"
seed = 4
duration_s = 4.0

[[runs.faults]]
kind = "lighting"
mode = "blackout"
start_s = 1.0
end_s = 2.5
"#;

fn run_suite(suite: &Path, out: &Path) -> std::process::Output {
    muse(&[
        "suite",
        "--suite",
        suite.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

#[test]
fn suite_writes_every_run_then_skips_them_when_run_again() {
    let dir = tempfile::tempdir().unwrap();
    let suite = dir.path().join("tiny.toml");
    std::fs::write(&suite, TINY).unwrap();
    let out = dir.path().join("runs");

    let first = run_suite(&suite, &out);
    assert!(first.status.success(), "{}", text(&first));
    let message = text(&first);
    assert!(
        message.contains("done circle_dark") && message.contains("lighting blackout [1, 2.5) s"),
        "{message}"
    );
    let clean = read_faults_csv(out.join("hover_clean/faults.csv")).unwrap();
    assert!(clean.is_empty(), "{clean:?}");
    let dark = read_faults_csv(out.join("circle_dark/faults.csv")).unwrap();
    assert_eq!(dark.len(), 1, "{dark:?}");
    assert_eq!(
        (dark[0].kind.as_str(), dark[0].start_ns, dark[0].end_ns),
        ("lighting", 1_000_000_000, 2_500_000_000)
    );
    assert!(dark[0].parameters.contains("blackout"), "{dark:?}");
    for run in ["hover_clean", "circle_dark"] {
        assert!(out.join(run).join("mav0/cam0/data.csv").exists(), "{run}");
        let scenario = std::fs::read_to_string(out.join(run).join("scenario.toml")).unwrap();
        assert!(
            scenario.contains(&format!("name = \"{run}\"")),
            "{scenario}"
        );
    }

    // A file of ours in a finished run survives: the run is not rewritten.
    std::fs::write(out.join("circle_dark/notes.txt"), "mine").unwrap();
    let again = run_suite(&suite, &out);
    assert!(again.status.success(), "{}", text(&again));
    let message = text(&again);
    assert!(
        message.contains("skipped hover_clean") && message.contains("skipped circle_dark"),
        "{message}"
    );
    assert!(message.contains("0 generated, 2 skipped"), "{message}");
    assert!(out.join("circle_dark/notes.txt").exists());

    // The suite changed under a finished run: refused, nothing generated.
    std::fs::write(&suite, TINY.replace("seed = 3", "seed = 30")).unwrap();
    let changed = run_suite(&suite, &out);
    assert!(!changed.status.success());
    let message = text(&changed);
    assert!(
        message.contains("hover_clean") && message.contains("seed = 30"),
        "{message}"
    );
}

#[test]
fn a_bad_suite_file_is_reported_with_file_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("runs");
    let cases = [
        (
            "unknown key",
            TINY.replace("seed = 4", "sead = 4"),
            "line 14",
            "sead",
        ),
        (
            "duplicate name",
            TINY.replace("circle_dark", "hover_clean"),
            "bad.toml:12: runs[1].name",
            "duplicate",
        ),
        (
            "unknown scenario",
            TINY.replace("\"circle\"", "\"spiral\""),
            "bad.toml:13: runs[1].scenario",
            "spiral",
        ),
    ];
    for (case, suite_text, place, detail) in cases {
        let suite = dir.path().join("bad.toml");
        std::fs::write(&suite, suite_text).unwrap();
        let output = run_suite(&suite, &out);
        assert!(!output.status.success(), "{case}");
        let message = text(&output);
        assert!(
            message.contains("bad.toml") && message.contains(place) && message.contains(detail),
            "{case}: {message}"
        );
        assert!(!out.exists(), "{case}: nothing is written for a bad suite");
    }
}

/// Every file under `root`, by its path relative to `root`, with its bytes.
fn files_under(root: &Path) -> std::collections::BTreeMap<std::path::PathBuf, Vec<u8>> {
    let mut files = std::collections::BTreeMap::new();
    let mut folders = vec![root.to_path_buf()];
    while let Some(folder) = folders.pop() {
        for entry in std::fs::read_dir(&folder).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                folders.push(path);
            } else {
                let bytes = std::fs::read(&path).unwrap();
                files.insert(path.strip_prefix(root).unwrap().to_path_buf(), bytes);
            }
        }
    }
    files
}

#[test]
fn one_job_and_two_jobs_write_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let suite = dir.path().join("tiny.toml");
    std::fs::write(&suite, TINY).unwrap();
    let mut written = Vec::new();
    for jobs in ["1", "2"] {
        let out = dir.path().join(format!("jobs{jobs}"));
        let output = muse(&[
            "suite",
            "--suite",
            suite.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--jobs",
            jobs,
        ]);
        assert!(output.status.success(), "--jobs {jobs}: {}", text(&output));
        written.push(files_under(&out));
    }
    assert!(
        written[0].len() > 20,
        "too few files to compare: {:?}",
        written[0].keys().collect::<Vec<_>>()
    );
    assert_eq!(
        written[0].keys().collect::<Vec<_>>(),
        written[1].keys().collect::<Vec<_>>()
    );
    for (path, bytes) in &written[0] {
        assert!(
            written[1][path] == *bytes,
            "{} differs between --jobs 1 and --jobs 2",
            path.display()
        );
    }
}
