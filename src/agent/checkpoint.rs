//! Checkpoints of the learnt bank, in the manner of the mcap `Writer`: saves are atomic
//! folder swaps ([`crate::bank::save_bank`]), due every `every_s` of log time when the bank
//! changed; [`Checkpointer::finish`] is explicit and idempotent; after a failed save the
//! checkpointer is poisoned and refuses further saves rather than leave a mix on disk.
//!
//! `save_bank` moves the old folder aside before moving the new one in; a kill between those
//! two renames leaves only `.NAME.old-PID`. [`load_checkpoint`] puts it back, so a kill at
//! any moment leaves the last checkpoint loadable.

use crate::bank::ExemplarBank;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum CheckpointError {
    #[error("saving the bank to {path}: {why}")]
    Save { path: String, why: String },
    #[error("an earlier checkpoint to {path} failed; no further checkpoint is written")]
    Poisoned { path: String },
    #[error("loading the bank {path}: {source}")]
    Load {
        path: String,
        #[source]
        source: crate::bank::BankError,
    },
}

/// Saves the bank every so often (log time), atomically.
#[derive(Debug)]
pub struct Checkpointer {
    dir: PathBuf,
    every_ns: i64,
    last_ns: Option<i64>,
    saved_version: Option<u64>,
    saves: u64,
    poisoned: bool,
    finished: bool,
}

impl Checkpointer {
    /// Checkpoints into `dir` every `every_s` seconds of log time. The bank version the
    /// caller starts with (`start_version`) counts as saved already.
    pub fn new(dir: &Path, every_s: f64, start_version: u64) -> Self {
        Self {
            dir: dir.to_path_buf(),
            every_ns: (every_s.max(0.0) * 1e9) as i64,
            last_ns: None,
            saved_version: Some(start_version),
            saves: 0,
            poisoned: false,
            finished: false,
        }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }
    /// Checkpoints written.
    pub fn saves(&self) -> u64 {
        self.saves
    }
    pub fn is_poisoned(&self) -> bool {
        self.poisoned
    }

    /// Saves if `every_s` of log time passed since the last save (or the start) and the bank
    /// changed since. Returns whether it saved.
    pub fn maybe_save(
        &mut self,
        bank: Option<&ExemplarBank>,
        version: u64,
        now_ns: i64,
    ) -> Result<bool, CheckpointError> {
        let last = *self.last_ns.get_or_insert(now_ns);
        if now_ns.saturating_sub(last) < self.every_ns {
            return Ok(false);
        }
        self.save(bank, version, now_ns)
    }

    /// Saves now if the bank changed since the last save. Returns whether it saved.
    pub fn save(
        &mut self,
        bank: Option<&ExemplarBank>,
        version: u64,
        now_ns: i64,
    ) -> Result<bool, CheckpointError> {
        if self.poisoned {
            return Err(CheckpointError::Poisoned {
                path: self.dir.display().to_string(),
            });
        }
        let Some(bank) = bank else {
            return Ok(false);
        };
        self.last_ns = Some(now_ns);
        if self.saved_version == Some(version) {
            return Ok(false);
        }
        if let Err(e) = crate::bank::save_bank(bank, &self.dir) {
            self.poisoned = true;
            return Err(CheckpointError::Save {
                path: self.dir.display().to_string(),
                why: e.to_string(),
            });
        }
        self.saved_version = Some(version);
        self.saves += 1;
        tracing::info!(
            dir = %self.dir.display(),
            exemplars = bank.exemplars().len(),
            "checkpoint saved"
        );
        Ok(true)
    }

    /// The final checkpoint (end of input or Ctrl-C); a second call does nothing.
    pub fn finish(
        &mut self,
        bank: Option<&ExemplarBank>,
        version: u64,
        now_ns: i64,
    ) -> Result<bool, CheckpointError> {
        if self.finished {
            return Ok(false);
        }
        let r = self.save(bank, version, now_ns);
        self.finished = true;
        r
    }
}

/// Loads the bank at `dir`, or `None` when there is none. When `dir` is missing but a
/// checkpoint swap was interrupted (only `.NAME.old-*` or a complete `.NAME.new-*` is left),
/// that folder is moved back into place first.
pub fn load_checkpoint(dir: &Path) -> Result<Option<ExemplarBank>, CheckpointError> {
    let load = |d: &Path| {
        ExemplarBank::load(d).map_err(|source| CheckpointError::Load {
            path: d.display().to_string(),
            source,
        })
    };
    if dir.join(crate::bank::store::BANK_FILE).exists() {
        return load(dir).map(Some);
    }
    if dir.exists() {
        // A folder without bank.json: not ours to replace.
        return load(dir).map(Some);
    }
    let (Some(name), Some(parent)) = (dir.file_name(), dir.parent()) else {
        return Ok(None);
    };
    let parent = if parent.as_os_str().is_empty() {
        Path::new(".")
    } else {
        parent
    };
    let name = name.to_string_lossy();
    let Ok(entries) = std::fs::read_dir(parent) else {
        return Ok(None);
    };
    let mut leftovers: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name().is_some_and(|f| {
                let f = f.to_string_lossy();
                f.starts_with(&format!(".{name}.old-")) || f.starts_with(&format!(".{name}.new-"))
            })
        })
        .collect();
    // Old folders first: a `.new-` one may be half written.
    leftovers.sort_by_key(|p| !p.to_string_lossy().contains(".old-"));
    for p in leftovers {
        if let Ok(bank) = ExemplarBank::load(&p) {
            if std::fs::rename(&p, dir).is_ok() {
                tracing::warn!(
                    "recovered the bank {} from an interrupted checkpoint",
                    dir.display()
                );
            }
            return Ok(Some(bank));
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bank::{BankMeta, BankParams, ChipLabels, ChipSource, TrainingSet};

    fn bank() -> ExemplarBank {
        let n = 6;
        let training = TrainingSet {
            features: ndarray::Array2::from_shape_fn((n, 2), |(i, j)| (i * 2 + j) as f32),
            chips: vec![image::RgbImage::new(2, 2); n],
            labels: vec![
                ChipLabels {
                    resistance: Some(0.1),
                    ..Default::default()
                };
                n
            ],
            sources: vec![ChipSource::default(); n],
            truth: Vec::new(),
            weights: Vec::new(),
            friction_min: Vec::new(),
        };
        ExemplarBank::build(&training, &BankParams::new(2), BankMeta::default()).unwrap()
    }

    #[test]
    fn saves_only_when_due_and_changed() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("b");
        let b = bank();
        let mut c = Checkpointer::new(&dir, 1.0, 0);
        assert!(!c.maybe_save(Some(&b), 1, 0).unwrap()); // starts the clock
        assert!(!c.maybe_save(Some(&b), 1, 999_999_999).unwrap()); // not due
        assert!(c.maybe_save(Some(&b), 1, 1_000_000_000).unwrap());
        assert!(!c.maybe_save(Some(&b), 1, 3_000_000_000).unwrap()); // unchanged
        assert_eq!(c.saves(), 1);
        assert_eq!(ExemplarBank::load(&dir).unwrap(), b);
        assert!(c.finish(Some(&b), 2, 3_000_000_001).unwrap());
        assert!(!c.finish(Some(&b), 3, 4_000_000_000).unwrap()); // idempotent
        assert_eq!(c.saves(), 2);
    }

    #[test]
    fn a_failed_save_poisons() {
        let tmp = tempfile::tempdir().unwrap();
        // The parent "folder" is a file: the save cannot succeed.
        let file = tmp.path().join("f");
        std::fs::write(&file, b"x").unwrap();
        let mut c = Checkpointer::new(&file.join("bank"), 0.0, 0);
        let b = bank();
        assert!(matches!(
            c.save(Some(&b), 1, 0),
            Err(CheckpointError::Save { .. })
        ));
        assert!(c.is_poisoned());
        assert!(matches!(
            c.save(Some(&b), 2, 1),
            Err(CheckpointError::Poisoned { .. })
        ));
    }

    #[test]
    fn an_interrupted_swap_is_recovered() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("bank");
        assert!(load_checkpoint(&dir).unwrap().is_none());
        // As a kill between save_bank's two renames leaves it: only the old folder.
        let b = bank();
        b.save(tmp.path().join(".bank.old-4242")).unwrap();
        let got = load_checkpoint(&dir).unwrap().expect("recovered");
        assert_eq!(got, b);
        assert!(dir.join("bank.json").exists());
        assert!(!tmp.path().join(".bank.old-4242").exists());
    }
}
