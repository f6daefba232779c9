//! The bank on disk: `DIR/bank.json` (everything but the images), `DIR/exemplars/NNN.png`
//! (one chip per exemplar, loaded back by [`ExemplarBank::load`]) and `DIR/contact_sheet.png`
//! (all exemplar chips in a grid, for people). Every file is written atomically: a temporary
//! file in the same directory, fsync, rename, fsync of the directory. Nothing here reads the
//! clock, so the same bank always gives the same bytes.

use std::fs;
use std::path::Path;

use image::{ImageEncoder, Rgb, RgbImage};
use serde::{Deserialize, Serialize};

use super::levels::TreeModel;
use super::{
    BankError, BankMeta, BankParams, Calibration, ChipSource, Exemplar, ExemplarBank, FitReport,
    ProvenanceEntry, Tag,
};
use crate::vti::{Vti, VtiKind};
use std::collections::BTreeMap;

/// Version of the `bank.json` layout; [`ExemplarBank::load`] refuses any other.
pub const BANK_FORMAT_VERSION: u64 = 2;

/// File name of the bank description inside a bank directory.
pub const BANK_FILE: &str = "bank.json";
/// Sub-directory holding the exemplar chips.
pub const EXEMPLAR_DIR: &str = "exemplars";
/// File name of the contact sheet.
pub const CONTACT_SHEET: &str = "contact_sheet.png";

#[derive(Serialize, Deserialize)]
struct ExemplarRecord {
    id: usize,
    /// Relative to the bank directory.
    png: String,
    features: Vec<f32>,
    /// The `resistance`, `roughness` and `friction` tags.
    #[serde(flatten)]
    tags: Vti<Option<Tag>>,
    /// Recent label values of resistance, roughness, friction.
    recent: [Vec<f32>; 3],
    /// Lower bounds of friction behind the friction tag (censored values).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    friction_min: Vec<f32>,
    source: ChipSource,
    n_chips: u64,
    radius: f32,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    truth: BTreeMap<String, u64>,
}

#[derive(Serialize, Deserialize)]
struct BankFile {
    format_version: u64,
    n_features: usize,
    feature_config: crate::features::FeatureConfig,
    normalization: crate::features::Normalization,
    unknown_threshold: f32,
    params: BankParams,
    fit: FitReport,
    exemplars: Vec<ExemplarRecord>,
    tree: Option<TreeModel>,
    calibration: Option<Calibration>,
    provenance: Vec<ProvenanceEntry>,
}

#[derive(Deserialize)]
struct VersionProbe {
    format_version: u64,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> BankError + '_ {
    move |source| BankError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Saves `bank` so that a reader sees the old bank or the new one, never a mix: the new one is
/// written into a uniquely named folder beside the old (each file atomically), then the
/// folders are swapped. A kill between the two renames leaves only the old folder, moved
/// aside as `.NAME.old-…`, which [`ExemplarBank::load`]'s callers recover (the agent's
/// checkpoints do). Leftovers of earlier killed saves (`.NAME.new-…`, `.NAME.old-…`, older
/// than a minute) are removed once the new bank is in place.
pub fn save_bank(bank: &ExemplarBank, dir: &Path) -> Result<(), BankError> {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "bank".into());
    let parent = crate::fsio::folder_of(dir);
    std::fs::create_dir_all(parent).map_err(io_err(parent))?;
    // unique names: a leftover of a killed run with the same process id is never in the way
    let new_prefix = format!(".{name}.new-");
    let tmp = crate::fsio::temp_builder(&new_prefix, true)
        .tempdir_in(parent)
        .map_err(io_err(parent))?;
    bank.save(tmp.path())?;
    let old = if dir.exists() {
        let old_prefix = format!(".{name}.old-");
        let old = crate::fsio::temp_builder(&old_prefix, true)
            .tempdir_in(parent)
            .map_err(io_err(parent))?;
        // onto the empty folder just made (rename replaces an empty directory); dropped on
        // failure, it is removed
        std::fs::rename(dir, old.path()).map_err(io_err(dir))?;
        Some(old.keep())
    } else {
        None
    };
    let tmp = tmp.keep();
    if let Err(e) = std::fs::rename(&tmp, dir) {
        if let Some(old) = &old {
            let _ = std::fs::rename(old, dir);
        }
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(io_err(dir)(e));
    }
    if let Some(old) = old {
        let _ = std::fs::remove_dir_all(old);
    }
    remove_leftovers(parent, &name);
    Ok(())
}

/// Removes the `.NAME.new-…` and `.NAME.old-…` folders of saves that were killed, once the
/// bank itself is in place; those touched in the last minute are left to a save still running.
fn remove_leftovers(parent: &Path, name: &str) {
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    let (new, old) = (format!(".{name}.new-"), format!(".{name}.old-"));
    for e in entries.flatten() {
        let f = e.file_name().to_string_lossy().into_owned();
        if !(f.starts_with(&new) || f.starts_with(&old)) {
            continue;
        }
        let stale = e
            .metadata()
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age.as_secs() >= 60);
        if stale {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// An exemplar's chip image, as saved in the bank.
fn read_chip(png: &Path) -> Result<RgbImage, BankError> {
    match image::open(png) {
        Ok(img) => Ok(img.to_rgb8()),
        Err(image::ImageError::IoError(e)) if e.kind() == std::io::ErrorKind::NotFound => {
            Err(BankError::MissingChip {
                path: png.display().to_string(),
            })
        }
        Err(source) => Err(BankError::Image {
            path: png.display().to_string(),
            source,
        }),
    }
}

/// Writes `bytes` to `path` atomically ([`crate::fsio::write`]).
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), BankError> {
    crate::fsio::write(path, bytes).map_err(io_err(path))
}

fn png_bytes(img: &RgbImage, path: &Path) -> Result<Vec<u8>, BankError> {
    let mut buf = Vec::new();
    image::codecs::png::PngEncoder::new(&mut buf)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|source| BankError::Image {
            path: path.display().to_string(),
            source,
        })?;
    Ok(buf)
}

/// All chips in a grid of `ceil(sqrt(n))` columns, cells as large as the largest chip plus a
/// 2-pixel grey border.
pub fn contact_sheet(exemplars: &[Exemplar]) -> RgbImage {
    let n = exemplars.len().max(1) as u32;
    let cols = (f64::from(n).sqrt().ceil() as u32).max(1);
    let rows = n.div_ceil(cols);
    let cw = exemplars.iter().map(|e| e.chip.width()).max().unwrap_or(1) + 2;
    let ch = exemplars.iter().map(|e| e.chip.height()).max().unwrap_or(1) + 2;
    let mut sheet = RgbImage::from_pixel(cols * cw, rows * ch, Rgb([96, 96, 96]));
    for (i, e) in exemplars.iter().enumerate() {
        let (c, r) = (i as u32 % cols, i as u32 / cols);
        image::imageops::replace(
            &mut sheet,
            &e.chip,
            i64::from(c * cw + 1),
            i64::from(r * ch + 1),
        );
    }
    sheet
}

fn png_name(id: usize) -> String {
    format!("{EXEMPLAR_DIR}/{id:03}.png")
}

impl ExemplarBank {
    /// Every number a saved bank holds is finite: JSON has no NaN nor infinity, so one would
    /// come back as `null` and the bank would not load.
    fn check_finite(&self) -> Result<(), BankError> {
        for (j, e) in self.exemplars.iter().enumerate() {
            for (kind, tag) in VtiKind::ALL.into_iter().zip(e.tags.to_array()) {
                let name = kind.name();
                if let Some(t) = tag {
                    if ![t.value, t.mean, t.spread].iter().all(|v| v.is_finite()) {
                        return Err(BankError::NonFiniteBank {
                            what: format!("{name} tag (exemplar {j})"),
                        });
                    }
                }
            }
            let features = e.features.iter().chain(e.recent.iter().flatten());
            if !e.radius.is_finite() || !features.chain(&e.friction_min).all(|v| v.is_finite()) {
                return Err(BankError::NonFiniteBank {
                    what: format!("feature, radius or label value (exemplar {j})"),
                });
            }
        }
        Ok(())
    }
}

impl ExemplarBank {
    /// Writes the bank into `dir` (created if needed): `bank.json`, `exemplars/NNN.png`,
    /// `contact_sheet.png`. Identical banks give identical bytes.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<(), BankError> {
        let dir = dir.as_ref();
        self.check_finite()?;
        let ex_dir = dir.join(EXEMPLAR_DIR);
        fs::create_dir_all(&ex_dir).map_err(io_err(&ex_dir))?;
        let mut records = Vec::with_capacity(self.exemplars.len());
        for (id, e) in self.exemplars.iter().enumerate() {
            let rel = png_name(id);
            let path = dir.join(&rel);
            write_atomic(&path, &png_bytes(&e.chip, &path)?)?;
            records.push(ExemplarRecord {
                id,
                png: rel,
                features: e.features.clone(),
                tags: e.tags,
                recent: e.recent.clone(),
                friction_min: e.friction_min.clone(),
                source: e.source.clone(),
                n_chips: e.n_chips,
                radius: e.radius,
                truth: e.truth.clone(),
            });
        }
        let sheet_path = dir.join(CONTACT_SHEET);
        write_atomic(
            &sheet_path,
            &png_bytes(&contact_sheet(&self.exemplars), &sheet_path)?,
        )?;
        let file = BankFile {
            format_version: BANK_FORMAT_VERSION,
            n_features: self.n_features,
            feature_config: self.feature_config.clone(),
            normalization: self.normalization.clone(),
            unknown_threshold: self.unknown_threshold,
            params: self.params.clone(),
            fit: self.report,
            exemplars: records,
            tree: self.tree.clone(),
            calibration: self.calibration.clone(),
            provenance: self.provenance.clone(),
        };
        let json_path = dir.join(BANK_FILE);
        let mut json = serde_json::to_vec_pretty(&file).map_err(|e| BankError::Io {
            path: json_path.display().to_string(),
            source: std::io::Error::other(e),
        })?;
        json.push(b'\n');
        write_atomic(&json_path, &json)?;
        tracing::info!(dir = %dir.display(), n_exemplars = self.exemplars.len(), "bank saved");
        Ok(())
    }

    /// Reads a bank written by [`Self::save`].
    pub fn load(dir: impl AsRef<Path>) -> Result<Self, BankError> {
        let dir = dir.as_ref();
        if !dir.is_dir() {
            return Err(BankError::NotFound {
                path: dir.display().to_string(),
            });
        }
        let json_path = dir.join(BANK_FILE);
        let shown = json_path.display().to_string();
        let bytes = match fs::read(&json_path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(BankError::MissingFile { path: shown })
            }
            Err(e) => return Err(io_err(&json_path)(e)),
        };
        let corrupt = |e: serde_json::Error| BankError::Corrupt {
            path: shown.clone(),
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        };
        let probe: VersionProbe = serde_json::from_slice(&bytes).map_err(corrupt)?;
        if probe.format_version != BANK_FORMAT_VERSION {
            return Err(BankError::FormatVersion {
                path: shown,
                found: probe.format_version,
                expected: BANK_FORMAT_VERSION,
            });
        }
        let file: BankFile = serde_json::from_slice(&bytes).map_err(corrupt)?;
        let inconsistent = |why: String| BankError::Inconsistent {
            path: shown.clone(),
            why,
        };
        let mut exemplars = Vec::with_capacity(file.exemplars.len());
        for (i, r) in file.exemplars.into_iter().enumerate() {
            if r.features.len() != file.n_features {
                return Err(inconsistent(format!(
                    "exemplar {i} has {} features, n_features is {}",
                    r.features.len(),
                    file.n_features
                )));
            }
            if !(r.radius.is_finite() && r.radius >= 0.0) {
                return Err(inconsistent(format!(
                    "exemplar {i} has radius {}; it must be finite and >= 0",
                    r.radius
                )));
            }
            if r.features.iter().any(|v| !v.is_finite()) {
                return Err(inconsistent(format!(
                    "exemplar {i} has non-finite features"
                )));
            }
            let rel = Path::new(&r.png);
            if rel.is_absolute() || rel.components().any(|c| c.as_os_str() == "..") {
                return Err(inconsistent(format!(
                    "exemplar {i} image path {} leaves the bank",
                    r.png
                )));
            }
            let chip = read_chip(&dir.join(rel))?;
            exemplars.push(Exemplar {
                features: r.features,
                chip,
                tags: r.tags,
                recent: r.recent,
                friction_min: r.friction_min,
                source: r.source,
                n_chips: r.n_chips,
                radius: r.radius,
                truth: r.truth,
            });
        }
        let norm = &file.normalization;
        if !norm.mean.is_empty()
            && (norm.mean.len() != file.n_features || norm.std.len() != file.n_features)
        {
            return Err(inconsistent(format!(
                "the normalisation has {} features, n_features is {}",
                norm.mean.len(),
                file.n_features
            )));
        }
        if let Some(t) = &file.tree {
            if t.n_features() != file.n_features {
                return Err(inconsistent(format!(
                    "tree expects {} features, n_features is {}",
                    t.n_features(),
                    file.n_features
                )));
            }
        }
        let mut bank = ExemplarBank::assemble(
            file.params,
            file.n_features,
            super::Clustered {
                exemplars,
                threshold: file.unknown_threshold,
                report: file.fit,
            },
            BankMeta {
                feature_config: file.feature_config,
                normalization: file.normalization,
                provenance: file.provenance,
            },
            file.tree,
        );
        bank.calibration = file.calibration;
        bank.refresh();
        Ok(bank)
    }
}
