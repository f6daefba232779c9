//! terramem: predict how the terrain ahead will treat a ground robot (resistance, roughness,
//! friction) from the camera alone, learned without human labels from what the robot's own
//! wheels and IMU measured once it drove over that ground.
//!
//! This is the exemplar method of Karlson & Witus, "Terrain Understanding for Robot
//! Navigation". The modules follow the data:
//!
//! `log` (MCAP in) → `vti` (proprioceptive labels) → `geometry` (flat earth, footprints) →
//! `features` (chip appearance) → `bank` (fuzzy c-means, exemplars) → `eval` (scores), with
//! `sim` making drives whose truth is known.

pub mod agent;
pub mod bank;
pub mod eval;
pub mod features;
pub mod frames;
pub mod geometry;
pub mod labels;
pub mod log;
pub mod predict;
pub mod replay;
pub mod robot;
pub mod sim;
pub mod viz;
pub mod vti;

/// Writes a file atomically: a temp file in the same folder, fsync, rename over the target,
/// fsync the folder. A reader sees the old file or the new one, never half of one.
pub fn atomic_write(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        if let Ok(d) = std::fs::File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Any error of the library, for functions that span modules.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Log(#[from] log::LogError),
    #[error(transparent)]
    Labels(#[from] labels::LabelError),
    #[error(transparent)]
    Sim(#[from] sim::drive::SimError),
    #[error("{0}")]
    Other(String),
}
