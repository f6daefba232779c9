//! What the simulator knows and a log does not: the ground of a world (terrain regions with
//! their true VTI, [`world`]) and the truth file written beside each simulated drive. `eval`
//! and `replay` read it to score against the truth; `sim` writes it.

pub mod world;

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use world::World;

/// Errors of reading a truth file.
#[derive(Debug, thiserror::Error)]
pub enum TruthError {
    #[error("reading the truth file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("truth file {path} is not valid: {message} (simulate the drive again, or move the file away to score without truth)")]
    Invalid { path: String, message: String },
}

/// One true pose of the vehicle (base_footprint in odom).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthPose {
    pub t_ns: i64,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    pub speed: f64,
}

/// What the simulator knows and the log does not: written as `NAME.truth.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Truth {
    pub format: u32,
    pub seed: u64,
    pub seconds: f64,
    pub textures: Option<String>,
    pub world: World,
    pub poses: Vec<TruthPose>,
}

impl Truth {
    /// The truth file beside a drive: `logs/a.mcap` → `logs/a.truth.json`.
    pub fn path_for(log: &Path) -> PathBuf {
        log.with_extension("truth.json")
    }

    /// The truth beside a drive, when there is one (never for stdin, `-`).
    pub fn beside(log: &str) -> Result<Option<Self>, TruthError> {
        if log == "-" {
            return Ok(None);
        }
        let p = Self::path_for(Path::new(log));
        if p.exists() {
            Self::load(&p).map(Some)
        } else {
            Ok(None)
        }
    }

    pub fn load(path: &Path) -> Result<Self, TruthError> {
        let text = std::fs::read_to_string(path).map_err(|e| TruthError::Io {
            path: path.display().to_string(),
            source: e,
        })?;
        let mut t: Truth = serde_json::from_str(&text).map_err(|e| TruthError::Invalid {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        t.world.rebuild();
        Ok(t)
    }
}
