//! The paper's protocol on simulated drives: five training drives over the paper's terrain
//! sets (rocks; brick pavers and grass; concrete and grass; asphalt and concrete; rough sand),
//! five companion test drives with the same kinds under other lighting, another route and
//! another seed. Train a bank on the first five, score it on the second five.
//!
//! Two kinds of companion drive ([`Companion`]): over the *same site* (the training drive's
//! world, as the paper's companion runs went back over the same terrain), or over a *new
//! world* of the same kinds (other layout and other photos of each kind: a harder test of
//! generalisation than the paper's).

use super::run::{evaluate_drive, total, DriveScore, EvalParams};
use crate::predict::Learner;
use crate::replay::{replay, ReplayParams};
use crate::sim::drive::{simulate, SimParams};
use crate::sim::world::{TerrainKind, World};
use crate::Error;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// The paper's five terrain sets (section IV).
pub fn paper_terrains() -> [Vec<TerrainKind>; 5] {
    use TerrainKind::*;
    [
        vec![Rock],
        vec![BrickPavers, Grass],
        vec![Concrete, Grass],
        vec![Asphalt, Concrete],
        vec![Sand],
    ]
}

/// Where the companion (test) drives go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Companion {
    /// The training drive's world (same layout, same photos), another route and seed.
    SameSite,
    /// Another world of the same kinds: other layout, other photos of each kind.
    NewWorld,
}

impl Companion {
    fn tag(self) -> &'static str {
        match self {
            Companion::SameSite => "test",
            Companion::NewWorld => "test-new",
        }
    }
}

/// Settings of a protocol run.
#[derive(Debug, Clone)]
pub struct ProtocolParams {
    pub seconds: f64,
    pub width: u32,
    pub height: u32,
    pub textures: Option<PathBuf>,
    pub clusters: Vec<usize>,
    pub learners: Vec<Learner>,
    pub seed: u64,
    /// Chip features; the replay's default when `None`.
    pub features: Option<crate::features::FeatureConfig>,
    pub companion: Companion,
}

impl Default for ProtocolParams {
    fn default() -> Self {
        Self {
            seconds: 30.0,
            // The paper's frames were 320×240.
            width: 320,
            height: 240,
            textures: None,
            clusters: vec![crate::replay::DEFAULT_CLUSTERS],
            learners: vec![Learner::Fcm, Learner::Tree],
            seed: 1,
            features: None,
            companion: Companion::SameSite,
        }
    }
}

/// One row of the result: a learner and cluster count, scored on training and test drives.
#[derive(Debug, Clone, Serialize)]
pub struct ProtocolRow {
    pub learner: Learner,
    pub clusters: usize,
    pub train: DriveScore,
    pub test: DriveScore,
}

/// Makes the ten drives (if missing) under `dir`: `train-K.mcap`, and `test-K.mcap` (same
/// site) or `test-new-K.mcap` (new world).
pub fn make_drives(
    dir: &Path,
    p: &ProtocolParams,
    stop: &AtomicBool,
) -> Result<(Vec<String>, Vec<String>), Error> {
    let mut train = Vec::new();
    let mut test = Vec::new();
    for (k, kinds) in paper_terrains().iter().enumerate() {
        for (role, list, offset, lighting) in [
            ("train", &mut train, 0u64, 1.0f32),
            (p.companion.tag(), &mut test, 100, 0.85),
        ] {
            let seed = p.seed * 1000 + k as u64 + offset;
            let world_seed = match p.companion {
                Companion::SameSite => p.seed * 1000 + k as u64,
                Companion::NewWorld => seed,
            };
            let out = dir.join(format!("{role}-{}.mcap", k + 1));
            if !out.exists() {
                let params = SimParams {
                    seconds: p.seconds,
                    seed,
                    width: p.width,
                    height: p.height,
                    textures: p.textures.clone(),
                    world: Some(World::generate(world_seed, kinds, 150.0)),
                    lighting: Some(lighting + 0.1 * (k as f32 - 2.0) / 2.0),
                    texture_seed: Some(world_seed),
                    ..SimParams::default()
                };
                let outcome = simulate(&params, &out, stop, &mut |_| {})?;
                if outcome.interrupted {
                    // A shorter drive must not be reused by the next run.
                    let _ = std::fs::remove_file(&outcome.log);
                    let _ = std::fs::remove_file(&outcome.truth);
                    return Err(Error::Other("stopped while simulating".into()));
                }
            }
            list.push(out.display().to_string());
        }
    }
    Ok((train, test))
}

/// Runs the protocol for every learner and cluster count.
pub fn run(dir: &Path, p: &ProtocolParams, stop: &AtomicBool) -> Result<Vec<ProtocolRow>, Error> {
    std::fs::create_dir_all(dir)
        .map_err(|e| Error::Other(format!("creating {}: {e}", dir.display())))?;
    let (train, test) = make_drives(dir, p, stop)?;
    let mut rows = Vec::new();
    for &clusters in &p.clusters {
        let learner_bank = if p.learners.contains(&Learner::Tree) {
            Learner::Tree
        } else {
            Learner::Fcm
        };
        let mut params = ReplayParams {
            clusters,
            learner: learner_bank,
            seed: p.seed,
            ..ReplayParams::default()
        };
        if let Some(f) = &p.features {
            params.features = f.clone();
        }
        let bank_dir = dir.join(format!("bank-{clusters}"));
        let _ = std::fs::remove_dir_all(&bank_dir);
        let (bank, _) = replay(&train, &bank_dir, &params, stop, &mut |_, _| {})?;
        let Some(bank) = bank else {
            return Err(Error::Other("stopped".into()));
        };
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(Error::Other("stopped".into()));
        }
        for &learner in &p.learners {
            let eval = EvalParams {
                learner: Some(learner),
                ..EvalParams::default()
            };
            let score = |logs: &[String]| -> Result<DriveScore, Error> {
                let mut all = Vec::new();
                for log in logs {
                    all.push(evaluate_drive(
                        &bank,
                        log,
                        &eval,
                        stop,
                        &mut |_| Ok(()),
                        &mut |_| {},
                    )?);
                }
                if stop.load(std::sync::atomic::Ordering::Relaxed) {
                    return Err(Error::Other("stopped: the scores would be partial".into()));
                }
                Ok(total(&all))
            };
            rows.push(ProtocolRow {
                learner,
                clusters,
                train: score(&train)?,
                test: score(&test)?,
            });
        }
    }
    Ok(rows)
}

/// The table against the paper's figures, as Markdown.
pub fn render_markdown(rows: &[ProtocolRow]) -> String {
    let pct = |x: Option<f64>| x.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v));
    let mut s = String::from(
        "| learner | clusters | train resistance | train roughness | test resistance | test roughness | test friction | baseline (test) res / rough / fric | test vs truth res / rough / fric |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let t = &r.test;
        let truth = t.truth.as_ref().map_or("–".into(), |tr| {
            format!(
                "{} / {} / {}",
                pct(tr[0].error),
                pct(tr[1].error),
                pct(tr[2].error)
            )
        });
        s.push_str(&format!(
            "| {:?} | {} | {} | {} | {} | {} | {} | {} / {} / {} | {} |\n",
            r.learner,
            r.clusters,
            pct(r.train.measured[0].error),
            pct(r.train.measured[1].error),
            pct(t.measured[0].error),
            pct(t.measured[1].error),
            pct(t.measured[2].error),
            pct(t.measured[0].baseline),
            pct(t.measured[1].baseline),
            pct(t.measured[2].baseline),
            truth
        ));
    }
    s.push_str("| paper, FCM | 40 | 6.2 % | 34.2 % | 9.7 % | 47.0 % | – | – | – |\n");
    s.push_str("| paper, tree | – | 5.9 % | 30.9 % | 9.3 % | 50.3 % | – | – | – |\n");
    s
}
