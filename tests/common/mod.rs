//! Helpers shared by the scenario suites.
#![allow(dead_code)] // each suite uses a subset of the helpers

use std::path::PathBuf;

use muse_scenarios::scenario::Scenario;
use muse_sim::flight::{Recording, fly};

/// A shipped scenario file by name (`scenarios/NAME.toml`).
pub fn scenario(name: &str) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(format!("{name}.toml"));
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// Flies a scenario into memory.
pub fn fly_in_memory(scenario: &Scenario) -> Recording {
    let (spec, motion) = scenario.build().unwrap_or_else(|e| panic!("{e}"));
    let mut recording = Recording::default();
    fly(&spec, &motion, &mut recording, &mut |_| {})
        .unwrap_or_else(|e| panic!("{}: {e}", scenario.name));
    recording
}
