//! Shared test helpers: short simulated drives made on the fly in a temp folder.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use terramem::sim::drive::{simulate, SimParams};
use terramem::truth::Truth;

/// Simulates a drive into `dir/name.mcap` and loads its truth.
pub fn drive(dir: &Path, name: &str, params: SimParams) -> (PathBuf, Truth) {
    let out = dir.join(format!("{name}.mcap"));
    let stop = AtomicBool::new(false);
    let outcome = simulate(&params, &out, &stop, &mut |_| {}).expect("simulate");
    let truth = Truth::load(&outcome.truth).expect("truth");
    (outcome.log, truth)
}

/// Real photos for the simulator when `TERRAMEM_TEXTURES` names a folder (CI sets it to
/// `../shared/textures`); procedural textures otherwise.
pub fn textures() -> Option<PathBuf> {
    std::env::var_os("TERRAMEM_TEXTURES").map(PathBuf::from)
}

/// Small, fast defaults for tests: 320×240 frames.
pub fn small(seconds: f64, seed: u64) -> SimParams {
    SimParams {
        seconds,
        seed,
        width: 320,
        height: 240,
        textures: textures(),
        ..SimParams::default()
    }
}

/// Replays `logs` into a new bank `dir/name` with `clusters` exemplars and saves it.
pub fn bank(dir: &Path, name: &str, logs: &[&Path], clusters: usize) -> PathBuf {
    let bank = dir.join(name);
    let params = terramem::pipeline::replay::ReplayParams {
        clusters,
        ..terramem::pipeline::replay::ReplayParams::default()
    };
    let logs: Vec<String> = logs.iter().map(|p| p.display().to_string()).collect();
    let (built, _) = terramem::pipeline::replay::replay(
        &logs,
        &bank,
        &params,
        &AtomicBool::new(false),
        &mut |_, _| {},
    )
    .expect("replay");
    terramem::bank::save_bank(&built.expect("bank"), &bank).expect("save");
    bank
}

pub mod ros;
