//! `muse generate` and `muse suite` stopped by SIGINT (Ctrl-C) or SIGTERM
//! while their flight streams images to disk: the hidden staging folder
//! they were filling is removed, no output folder appears, and the process
//! exits with 128 + the signal's number (130, 143).

#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How long the binary may take to start writing its staging folder.
const START_TIMEOUT: Duration = Duration::from_secs(60);

/// How long it may take to exit once signalled.
const EXIT_TIMEOUT: Duration = Duration::from_secs(30);

/// Starts `muse` with `args`, its output discarded (a full pipe would stall
/// it).
fn spawn_muse(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_muse"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Waits until the folder `path` holds a camera image somewhere below it
/// (the flight is under way, its images streaming in), or panics after
/// [`START_TIMEOUT`].
fn wait_until_images_arrive_in(child: &mut Child, path: &Path) {
    let started = Instant::now();
    while !holds_an_image(path) {
        if let Some(status) = child.try_wait().unwrap() {
            panic!(
                "muse exited ({status}) before {} held an image",
                path.display()
            );
        }
        assert!(
            started.elapsed() < START_TIMEOUT,
            "no image in {} within {START_TIMEOUT:?}",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn holds_an_image(path: &Path) -> bool {
    let Ok(entries) = std::fs::read_dir(path) else {
        return false;
    };
    entries.flatten().any(|entry| {
        let path = entry.path();
        path.extension().is_some_and(|e| e == "png") || holds_an_image(&path)
    })
}

/// Sends `signal` ("INT", "TERM") to `child` with kill(1) and returns its
/// exit code.
fn signal_and_wait(child: &mut Child, signal: &str) -> i32 {
    let sent = Command::new("kill")
        .arg(format!("-{signal}"))
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(sent.success(), "kill -{signal} failed");
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status
                .code()
                .unwrap_or_else(|| panic!("muse was ended by the signal: {status}"));
        }
        if started.elapsed() > EXIT_TIMEOUT {
            let _ = child.kill();
            panic!("muse did not exit within {EXIT_TIMEOUT:?} of SIG{signal}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Everything in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|entry| entry.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// `muse generate` of the default scenario, with its cameras, into
/// `TMP/demo`, signalled once images arrive in its staging folder.
fn interrupted_generate(signal: &str) -> (i32, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let mut child = spawn_muse(&["generate", "--out", out.to_str().unwrap()]);
    wait_until_images_arrive_in(&mut child, &dir.path().join(".demo.muse-partial"));
    (signal_and_wait(&mut child, signal), dir)
}

#[test]
fn sigint_during_generate_removes_the_partial_folder_and_exits_130() {
    let (code, dir) = interrupted_generate("INT");
    assert_eq!(code, 130);
    assert_eq!(names(dir.path()), Vec::<String>::new());
}

#[test]
fn sigterm_during_generate_removes_the_partial_folder_and_exits_143() {
    let (code, dir) = interrupted_generate("TERM");
    assert_eq!(code, 143);
    assert_eq!(names(dir.path()), Vec::<String>::new());
}

#[test]
fn sigint_during_generate_with_force_keeps_the_old_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let mut child = spawn_muse(&["generate", "--force", "--out", out.to_str().unwrap()]);
    wait_until_images_arrive_in(&mut child, &dir.path().join(".demo.muse-partial"));
    assert_eq!(signal_and_wait(&mut child, "INT"), 130);
    assert_eq!(names(dir.path()), ["demo"]);
    assert_eq!(names(&out), ["notes.txt"]);
}

/// Two runs of 20 s with cameras, generated one at a time: the first is
/// still under way when the signal comes.
const SUITE: &str = r#"name = "long"
description = "two runs longer than the test waits"

[[runs]]
name = "first"
scenario = "circle"
seed = 1
duration_s = 20.0
faults = []

[[runs]]
name = "second"
scenario = "hover"
seed = 2
duration_s = 20.0
faults = []
"#;

#[test]
fn sigterm_during_suite_removes_the_current_runs_staging_folder_and_exits_143() {
    let dir = tempfile::tempdir().unwrap();
    let suite = dir.path().join("long.toml");
    std::fs::write(&suite, SUITE).unwrap();
    let out: PathBuf = dir.path().join("runs");
    let mut child = spawn_muse(&[
        "suite",
        "--suite",
        suite.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "1",
    ]);
    wait_until_images_arrive_in(&mut child, &out.join(".first.muse-partial"));
    assert_eq!(signal_and_wait(&mut child, "TERM"), 143);
    // The suite's output folder was made before the runs; nothing is in it.
    assert_eq!(names(dir.path()), ["long.toml", "runs"]);
    assert_eq!(names(&out), Vec::<String>::new());
}
