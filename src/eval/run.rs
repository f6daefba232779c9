//! `eval`: predicts every chip of every frame of held-out drives with a bank (through the
//! shared [`FramePredictor`] path), ties the chips to what the wheels later measured, and
//! scores each VTI with the contract's error next to the training-mean baseline, and against
//! the simulator's truth when the drive carries it.

use super::relative_error;
use crate::bank::ExemplarBank;
use crate::frames::{drive_frames, PassStats};
use crate::labels::{LabelParams, Labeler};
use crate::log::{Drive, DriveOptions};
use crate::predict::{ChipOut, FramePrediction, FramePredictor, Learner};
use crate::sim::drive::Truth;
use crate::Error;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// The three VTI values, in the contract's order.
pub const VTI_NAMES: [&str; 3] = ["resistance", "roughness", "friction"];

/// Running sums for one VTI.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Score {
    /// Chips scored.
    pub n: u64,
    /// Mean contract error of the predictions.
    pub error: Option<f64>,
    /// Mean contract error of the training-mean baseline on the same chips.
    pub baseline: Option<f64>,
    #[serde(skip)]
    sum: f64,
    #[serde(skip)]
    sum_base: f64,
    #[serde(skip)]
    n_base: u64,
}

impl Score {
    pub fn add(&mut self, predicted: f64, measured: f64, baseline: Option<f64>) {
        self.n += 1;
        self.sum += relative_error(predicted, measured);
        if let Some(b) = baseline {
            self.sum_base += relative_error(b, measured);
            self.n_base += 1;
        }
        self.error = Some(self.sum / self.n as f64);
        self.baseline = (self.n_base > 0).then(|| self.sum_base / self.n_base as f64);
    }
    pub fn merge(&mut self, o: &Score) {
        self.n += o.n;
        self.sum += o.sum;
        self.sum_base += o.sum_base;
        self.n_base += o.n_base;
        if self.n > 0 {
            self.error = Some(self.sum / self.n as f64);
        }
        self.baseline = (self.n_base > 0).then(|| self.sum_base / self.n_base as f64);
    }
}

/// The scores of one drive (or of all).
#[derive(Debug, Clone, Default, Serialize)]
pub struct DriveScore {
    pub log: String,
    pub frames: u64,
    pub chips: u64,
    pub chips_in_range: u64,
    pub chips_labelled: u64,
    pub chips_unknown: u64,
    /// Against the labels measured by the wheels: resistance, roughness, friction.
    pub measured: [Score; 3],
    /// Against the simulator's truth, when the drive has a truth file.
    pub truth: Option<[Score; 3]>,
    /// Against the simulator's truth, by the chip's true terrain kind (empty without truth):
    /// where the errors come from.
    pub truth_by_kind: std::collections::BTreeMap<String, [Score; 3]>,
    pub pass: PassStats,
}

impl DriveScore {
    pub fn labelled_share(&self) -> f64 {
        self.chips_labelled as f64 / self.chips_in_range.max(1) as f64
    }
    pub fn unknown_share(&self) -> f64 {
        self.chips_unknown as f64 / self.chips.max(1) as f64
    }
}

/// Settings of an evaluation.
#[derive(Debug, Clone)]
pub struct EvalParams {
    /// The model to score; the bank's own when `None`.
    pub learner: Option<Learner>,
    /// Chips farther than this are not predicted nor scored (m); the bank's range when `None`.
    pub max_range_m: Option<f64>,
    /// Predict every n-th frame (1: all).
    pub every: u64,
    pub robot: Option<PathBuf>,
    pub labels: LabelParams,
    pub threads: usize,
}

impl Default for EvalParams {
    fn default() -> Self {
        Self {
            learner: None,
            max_range_m: None,
            every: 1,
            robot: None,
            labels: LabelParams::default(),
            threads: rayon::current_num_threads().max(1),
        }
    }
}

/// The training-mean baseline of a bank: each VTI's mean over the labelled training chips.
pub fn training_means(bank: &ExemplarBank) -> [Option<f64>; 3] {
    let mut out = [None; 3];
    for (k, slot) in out.iter_mut().enumerate() {
        let (mut s, mut n) = (0.0, 0u64);
        for e in bank.exemplars() {
            let tag = [e.resistance, e.roughness, e.friction][k];
            if let Some(t) = tag {
                s += t.mean * t.count as f64;
                n += t.count;
            }
        }
        *slot = (n > 0).then(|| s / n as f64);
    }
    out
}

fn values(c: &ChipOut) -> [Option<f64>; 3] {
    [c.resistance, c.roughness, c.friction]
}

/// Scores one drive. `on_frame` gets every frame's predictions (for `--predictions`).
pub fn evaluate_drive(
    bank: &ExemplarBank,
    log: &str,
    params: &EvalParams,
    stop: &AtomicBool,
    on_frame: &mut dyn FnMut(&FramePrediction) -> Result<(), Error>,
    progress: &mut dyn FnMut(f64),
) -> Result<DriveScore, Error> {
    let mut drive = Drive::open(log, &DriveOptions::with_robot(params.robot.clone()))?;
    let truth = Truth::beside(log)?;
    let baseline = training_means(bank);
    let (learner, labels) =
        crate::predict::bank_settings(bank, params.learner, params.labels, params.max_range_m);
    let mut labeler: Labeler<ChipOut> = Labeler::new(drive.robot(), labels)?;
    let mut workers = (0..params.threads.max(1))
        .map(|_| FramePredictor::new(bank, learner))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| Error::Other(e.to_string()))?;
    let mut score = DriveScore {
        log: log.to_string(),
        truth: truth.as_ref().map(|_| [Score::default(); 3]),
        ..Default::default()
    };
    let pass = drive_frames(
        &mut drive,
        &mut labeler,
        params.every,
        stop,
        &mut workers,
        |p: &mut FramePredictor, img, ctx| {
            p.predict(bank, img, ctx.roi, ctx.stamp_ns, ctx.index)
                .map_err(|e| Error::Other(e.to_string()))
        },
        |labeler, ctx, pred| {
            on_frame(&pred)?;
            score.frames += 1;
            score.chips += pred.chips.len() as u64;
            score.chips_unknown += pred.chips.iter().filter(|c| !c.known).count() as u64;
            labeler.add_frame(
                ctx.index,
                ctx.stamp_ns,
                pred.chips.into_iter().map(|c| (c.chip(), c)),
            );
            Ok(())
        },
        |r| {
            score.chips_in_range += 1;
            let predicted = values(&r.payload);
            if let Some(label) = r.label {
                score.chips_labelled += 1;
                let measured = [label.resistance, label.roughness, label.friction];
                for k in 0..3 {
                    if let (Some(p), Some(m)) = (predicted[k], measured[k]) {
                        score.measured[k].add(p, m.mean, baseline[k]);
                    }
                }
            }
            if let (Some(t), Some(scores)) = (&truth, score.truth.as_mut()) {
                let region = t.world.region_at(r.seen.centre[0], r.seen.centre[1]);
                let v = region.vti;
                let truth_v = [v.resistance, v.roughness, v.friction];
                let by_kind = score
                    .truth_by_kind
                    .entry(region.kind.name().to_string())
                    .or_default();
                for k in 0..3 {
                    if let Some(p) = predicted[k] {
                        scores[k].add(p, truth_v[k], baseline[k]);
                        by_kind[k].add(p, truth_v[k], baseline[k]);
                    }
                }
            }
        },
        progress,
    )?;
    score.pass = pass;
    Ok(score)
}

/// Adds up per-drive scores.
pub fn total(scores: &[DriveScore]) -> DriveScore {
    let mut t = DriveScore {
        log: "all".into(),
        ..Default::default()
    };
    for s in scores {
        t.frames += s.frames;
        t.chips += s.chips;
        t.chips_in_range += s.chips_in_range;
        t.chips_labelled += s.chips_labelled;
        t.chips_unknown += s.chips_unknown;
        for k in 0..3 {
            t.measured[k].merge(&s.measured[k]);
        }
        if let Some(ts) = &s.truth {
            let acc = t.truth.get_or_insert([Score::default(); 3]);
            for k in 0..3 {
                acc[k].merge(&ts[k]);
            }
        }
        for (kind, ks) in &s.truth_by_kind {
            let acc = t.truth_by_kind.entry(kind.clone()).or_default();
            for k in 0..3 {
                acc[k].merge(&ks[k]);
            }
        }
    }
    t
}

fn pct(x: Option<f64>) -> String {
    x.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v))
}

/// The error table as text.
pub fn render_table(scores: &[DriveScore]) -> String {
    let mut s = String::new();
    let all = total(scores);
    let mut rows: Vec<&DriveScore> = scores.iter().collect();
    if scores.len() > 1 {
        rows.push(&all);
    }
    s.push_str(&format!(
        "{:<28} {:>7} {:>9} {:>8} {:>8}   {:>21} {:>21} {:>21}\n",
        "drive",
        "frames",
        "chips",
        "labelled",
        "unknown",
        "resistance err/base",
        "roughness err/base",
        "friction err/base"
    ));
    let cell = |sc: &Score| format!("{} / {} (n={})", pct(sc.error), pct(sc.baseline), sc.n);
    for d in rows {
        let name = Path::new(&d.log)
            .file_name()
            .map_or(d.log.clone(), |n| n.to_string_lossy().into_owned());
        s.push_str(&format!(
            "{:<28} {:>7} {:>9} {:>7.1}% {:>7.1}%   {:>21} {:>21} {:>21}\n",
            name,
            d.frames,
            d.chips,
            100.0 * d.labelled_share(),
            100.0 * d.unknown_share(),
            cell(&d.measured[0]),
            cell(&d.measured[1]),
            cell(&d.measured[2]),
        ));
        // a row of scores only, under the drive's counts
        let scores_row = |name: &str, t: &[Score; 3]| {
            format!(
                "{:<28} {:>7} {:>9} {:>8} {:>8}   {:>21} {:>21} {:>21}\n",
                name,
                "",
                "",
                "",
                "",
                cell(&t[0]),
                cell(&t[1]),
                cell(&t[2])
            )
        };
        if let Some(t) = &d.truth {
            s.push_str(&scores_row("  vs simulator truth", t));
        }
        if std::ptr::eq(d, &all) || scores.len() == 1 {
            if !d.truth_by_kind.is_empty() {
                s.push_str("  by true terrain kind (vs simulator truth):\n");
            }
            for (kind, t) in &d.truth_by_kind {
                s.push_str(&scores_row(&format!("    {kind}"), t));
            }
        }
    }
    s
}
