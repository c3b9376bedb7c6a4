//! The same scenario and seed give byte-identical dataset folders (PNG
//! images included, rendered on whatever adapter the machine has: llvmpipe
//! in CI); another seed gives other sensor noise.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use muse_scenarios::generate::generate;

/// Every file under `root`, by relative path, with its bytes.
fn read_tree(root: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let relative = path
                    .strip_prefix(root)
                    .unwrap()
                    .to_string_lossy()
                    .into_owned();
                files.insert(relative, std::fs::read(&path).unwrap());
            }
        }
    }
    files
}

fn generate_into(dir: &Path, name: &str, seed: u64, cameras: bool) -> BTreeMap<String, Vec<u8>> {
    let mut scenario = common::scenario_with_cameras(name);
    scenario.camera.enabled = cameras;
    scenario.duration_s = if cameras { 2.0 } else { 5.0 };
    scenario.seed = seed;
    let out = dir.join(format!("{name}-{seed}-{}", dir.read_dir().unwrap().count()));
    generate(&scenario, &out, false, &mut |_| {}).unwrap();
    read_tree(&out)
}

#[test]
fn same_scenario_and_seed_give_byte_identical_folders() {
    let dir = tempfile::tempdir().unwrap();
    for (name, cameras) in [
        ("random", false),
        ("static", false),
        ("replay_kaist_circle", false),
        ("circle", true),
    ] {
        let first = generate_into(dir.path(), name, 9, cameras);
        let second = generate_into(dir.path(), name, 9, cameras);
        assert!(
            first.contains_key("mav0/imu0/data.csv"),
            "{name}: {:?}",
            first.keys()
        );
        assert!(first.contains_key("mav0/state_groundtruth_estimate0/data.csv"));
        assert!(first.contains_key("groundtruth.tum"));
        if cameras {
            let images = first
                .keys()
                .filter(|k| k.starts_with("mav0/cam1/data/"))
                .count();
            assert_eq!(images, 40, "{name}: two seconds at 20 Hz");
        }
        assert_eq!(
            first.keys().collect::<Vec<_>>(),
            second.keys().collect::<Vec<_>>(),
            "{name}"
        );
        for (file, bytes) in &first {
            assert!(
                bytes == &second[file],
                "{name}: {file} differs between two runs"
            );
        }
    }
}

#[test]
fn another_seed_gives_other_imu_noise_on_the_same_flight() {
    let dir = tempfile::tempdir().unwrap();
    let a = generate_into(dir.path(), "circle", 1, false);
    let b = generate_into(dir.path(), "circle", 2, false);
    assert_ne!(a["mav0/imu0/data.csv"], b["mav0/imu0/data.csv"]);
    let poses = |tree: &BTreeMap<String, Vec<u8>>| tree["reference.tum"].clone();
    assert_eq!(
        poses(&a),
        poses(&b),
        "the reference does not depend on the noise seed"
    );
}
