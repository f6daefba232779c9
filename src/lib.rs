//! terramem: predict how the terrain ahead will treat a ground robot (resistance, roughness,
//! friction) from the camera alone, learned without human labels from what the robot's own
//! wheels and IMU measured once it drove over that ground.
//!
//! This is the exemplar method of Karlson & Witus, "Terrain Understanding for Robot
//! Navigation". The modules follow the data:
//!
//! `log` (drives in) → `vti` (proprioceptive labels) → `geometry` (tf, camera, flat earth,
//! footprints) → `labels` (VTI tied to chips) → `features` (chip appearance) → `bank` (fuzzy
//! c-means, exemplars) → `predict` (one per-frame path, the terrain map) → `pipeline` (the drive
//! loop, building banks) → `agent` (online) / `eval` (scores) / `viz` (pictures) → `study`
//! (what joins them over whole drives), with `sim` making drives whose truth is known. No
//! module imports one above it (`tests/layers.rs`).

// `unsafe` is allowed only behind the feature kernels' wall (`features::kernels`), where the
// vector intrinsics are.
#![deny(unsafe_code)]

pub mod agent;
pub mod bank;
pub mod eval;
pub mod features;
pub mod geometry;
pub mod hash;
pub mod labels;
pub mod log;
pub mod pipeline;
pub mod predict;
pub mod robot;
pub mod robot_draft;
pub mod sim;
pub mod study;
pub mod viz;
pub mod vti;

/// Writes a file atomically: a temp file in the same folder, fsync, rename over the target,
/// fsync the folder. A reader sees the old file or the new one, never half of one. The temp
/// name holds the process id and a per-process counter, so concurrent writers (processes or
/// threads) never share a temp file.
pub fn atomic_write(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    atomic_write_with(path, &mut |f| f.write_all(bytes))
}

/// [`atomic_write`] with the contents written by `write` to the temp file (which is then
/// synced and renamed over `path`): for files too large to hold in memory twice. When `write`
/// fails, the temp file is removed and `path` is left as it was.
pub fn atomic_write_with(
    path: &std::path::Path,
    write: &mut dyn FnMut(&mut std::fs::File) -> std::io::Result<()>,
) -> std::io::Result<()> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static SERIAL: AtomicU64 = AtomicU64::new(0);
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let serial = SERIAL.fetch_add(1, Ordering::Relaxed);
    let tmp = dir.join(format!(".{name}.{}-{serial}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        write(&mut f)?;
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

#[cfg(test)]
mod tests {
    #[test]
    fn atomic_write_from_many_threads_leaves_one_whole_file_and_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.json");
        std::thread::scope(|s| {
            for t in 0..8u8 {
                let path = &path;
                s.spawn(move || {
                    for _ in 0..20 {
                        super::atomic_write(path, &vec![t; 4096]).unwrap();
                    }
                });
            }
        });
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), 4096);
        assert!(bytes.iter().all(|&b| b == bytes[0]), "a mix of two writes");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().collect();
        assert_eq!(names.len(), 1, "temp files left behind");
    }
}

/// Any error of the library, for functions that span modules: each module's own error, or
/// one of the few that belong to no single module.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Log(#[from] log::LogError),
    #[error(transparent)]
    Labels(#[from] labels::LabelError),
    #[error(transparent)]
    Sim(#[from] sim::drive::SimError),
    #[error("features: {0}")]
    Features(#[from] features::FeatureError),
    #[error("features: {0}")]
    FeatureParams(#[from] features::FeatureParamsError),
    #[error(transparent)]
    Bank(#[from] bank::BankError),
    #[error(transparent)]
    Predict(#[from] predict::PredictError),
    #[error(transparent)]
    Agent(#[from] agent::AgentError),
    #[error(transparent)]
    Viz(#[from] viz::VizError),
    #[error("{what} {}: {source}", path.display())]
    Io {
        what: &'static str,
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("writing JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// Ctrl-C: the work stopped after saving what it had.
    #[error("stopped {0}")]
    Stopped(&'static str),
    #[error("feature selection needs labelled chips both before and in the held-out part of the drives ({fit} and {check} here): replay longer drives or raise the hold-out share")]
    SelectionNeedsLabels { fit: usize, check: usize },
    #[error("feature selection found no candidate with a finite held-out error: are the held-out chips labelled?")]
    SelectionFoundNothing,
    #[error("{0:?} needs the whole drive twice: give --frames when reading stdin")]
    ShowNeedsFrames(String),
}
