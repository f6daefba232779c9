//! `eval`: predicts every chip of every frame of held-out drives with a bank (through the
//! shared [`FramePredictor`] path), ties the chips to what the wheels later measured, and
//! scores each VTI with the contract's error next to the training-mean baseline, and against
//! the simulator's truth when the drive carries it.

use super::EvalError;
use crate::bank::ExemplarBank;
use crate::labels::{LabelParams, Labeler, Resolved};
use crate::log::{Drive, DriveOptions};
use crate::pipeline::drive::{self, Flow, FrameCtx, PassStats, Sink};
use crate::predict::{ChipOut, FramePrediction, FramePredictor, Learner};
use crate::truth::Truth;
use crate::vti::relative_error;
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
    /// The baseline value itself (the training mean), once a chip was scored with one.
    #[serde(skip)]
    baseline_value: Option<f64>,
}

impl Score {
    pub fn add(&mut self, predicted: f64, measured: f64, baseline: Option<f64>) {
        self.n += 1;
        self.sum += relative_error(predicted, measured);
        if let Some(b) = baseline {
            self.sum_base += relative_error(b, measured);
            self.n_base += 1;
            self.baseline_value = Some(b);
        }
        self.error = Some(self.sum / self.n as f64);
        self.baseline = (self.n_base > 0).then(|| self.sum_base / self.n_base as f64);
    }
    /// Adds `n` chips whose mean error was `mean` (no baseline).
    pub fn add_mean(&mut self, mean: f64, n: u64) {
        self.n += n;
        self.sum += mean * n as f64;
        if self.n > 0 {
            self.error = Some(self.sum / self.n as f64);
        }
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
        self.baseline_value = self.baseline_value.or(o.baseline_value);
    }
}

/// Range bands of the error decomposition: upper edges (m) and names.
pub const RANGE_BANDS: [(f64, &str); 4] = [
    (3.0, "0-3 m"),
    (6.0, "3-6 m"),
    (12.0, "6-12 m"),
    (f64::INFINITY, "beyond 12 m"),
];

/// The band a range falls in ([`RANGE_BANDS`]).
pub fn range_band(range_m: f64) -> &'static str {
    RANGE_BANDS
        .iter()
        .find(|(hi, _)| range_m <= *hi)
        .map_or(RANGE_BANDS[3].1, |(_, n)| n)
}

/// One labelled chip as it was scored, kept for the decomposition.
#[derive(Debug, Clone)]
struct ScoredChip {
    range_m: f64,
    known: bool,
    confidence: f64,
    exemplar: usize,
    /// The true kind of the ground under the chip's centre (drives with truth).
    kind: Option<String>,
    /// The majority true kind of the exemplar's training chips (banks built with truth).
    exemplar_kind: Option<String>,
    predicted: [Option<f64>; 3],
    fused: [Option<f64>; 3],
    measured: [Option<f64>; 3],
}

/// Where the error comes from (contract section 5 errors against the measured labels),
/// whenever a drive has truth: by range band, by the chip's true kind, known chips against
/// unknown ones, two oracles, and the confusion between kinds.
///
/// * The *kind oracle* predicts each chip the median measured value of its true kind over
///   the drives scored: the floor for a model that only tells kinds apart (the median is the
///   constant the contract's relative error favours; it is what the bank's tags take).
/// * The *tag oracle* gives each exemplar the median measured value of the chips assigned to
///   it here: the error left when the clustering is kept and only the tags are perfect.
/// * The confusion counts labelled chips by (true kind, majority true kind of their
///   exemplar's training chips); it needs a bank built from drives with truth.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Decomposition {
    /// Per range band ([`RANGE_BANDS`]) that holds chips: per-frame errors.
    pub by_range: std::collections::BTreeMap<String, [Score; 3]>,
    /// Per range band: errors of the fused values.
    pub fused_by_range: std::collections::BTreeMap<String, [Score; 3]>,
    /// Per true kind, against the measured labels.
    pub by_kind: std::collections::BTreeMap<String, [Score; 3]>,
    pub known: [Score; 3],
    pub unknown: [Score; 3],
    /// The most confident half of the labelled chips (by the prediction's `confidence`):
    /// where a confidence that ranks error puts the smaller error.
    pub confident_half: [Score; 3],
    pub kind_oracle: Option<[Score; 3]>,
    pub tag_oracle: [Score; 3],
    /// `(true kind, exemplar's kind) → chips`, as `"true -> exemplar"` keys.
    pub confusion: std::collections::BTreeMap<String, u64>,
    /// Per true kind, the chips in range and how many of them were called unknown.
    pub unknown_by_kind: std::collections::BTreeMap<String, (u64, u64)>,
    /// The same over the chips seen in the first [`FIRST_SECONDS`] after the kind's first
    /// chip in range was seen (per drive, then added up).
    pub unknown_first_by_kind: std::collections::BTreeMap<String, (u64, u64)>,
}

/// The span after a kind first comes into view over which its unknown share is reported (s).
pub const FIRST_SECONDS: f64 = 10.0;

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
    /// The fused values (the terrain map) against the measured labels.
    pub fused: [Score; 3],
    /// Against the simulator's truth, when the drive has a truth file.
    pub truth: Option<[Score; 3]>,
    /// Against the simulator's truth, by the chip's true terrain kind (empty without truth):
    /// where the errors come from.
    pub truth_by_kind: std::collections::BTreeMap<String, [Score; 3]>,
    pub decomposition: Decomposition,
    pub pass: PassStats,
    #[serde(skip)]
    scored: Vec<ScoredChip>,
    /// Per true kind, `(stamp, known)` of every chip in range (drives with truth).
    #[serde(skip)]
    seen_by_kind: std::collections::BTreeMap<String, Vec<(i64, bool)>>,
}

impl DriveScore {
    pub fn labelled_share(&self) -> f64 {
        self.chips_labelled as f64 / self.chips_in_range.max(1) as f64
    }
    pub fn unknown_share(&self) -> f64 {
        self.chips_unknown as f64 / self.chips.max(1) as f64
    }

    /// Recomputes [`Self::decomposition`] from the chips scored (the oracles need every
    /// chip: they are medians over the drives).
    fn decompose(&mut self) {
        use std::collections::BTreeMap;
        let baseline = |s: &Score| s.baseline_value;
        let base: [Option<f64>; 3] = [
            baseline(&self.measured[0]),
            baseline(&self.measured[1]),
            baseline(&self.measured[2]),
        ];
        let mut d = Decomposition::default();
        let mut per_kind: BTreeMap<&str, [Vec<f64>; 3]> = BTreeMap::new();
        let mut per_exemplar: BTreeMap<usize, [Vec<f64>; 3]> = BTreeMap::new();
        for c in &self.scored {
            let band = range_band(c.range_m).to_string();
            let r = d.by_range.entry(band.clone()).or_default();
            let f = d.fused_by_range.entry(band).or_default();
            let side = if c.known {
                &mut d.known
            } else {
                &mut d.unknown
            };
            for k in 0..3 {
                let Some(m) = c.measured[k] else { continue };
                if let Some(p) = c.predicted[k] {
                    r[k].add(p, m, base[k]);
                    side[k].add(p, m, base[k]);
                }
                if let Some(p) = c.fused[k] {
                    f[k].add(p, m, base[k]);
                }
                per_exemplar.entry(c.exemplar).or_default()[k].push(m);
                if let Some(kind) = &c.kind {
                    per_kind.entry(kind).or_default()[k].push(m);
                }
            }
            if let Some(kind) = &c.kind {
                let by = d.by_kind.entry(kind.clone()).or_default();
                for k in 0..3 {
                    if let (Some(p), Some(m)) = (c.predicted[k], c.measured[k]) {
                        by[k].add(p, m, base[k]);
                    }
                }
                let ex = c.exemplar_kind.as_deref().unwrap_or("?");
                *d.confusion.entry(format!("{kind} -> {ex}")).or_default() += 1;
            }
        }
        let medians = |lists: [Vec<f64>; 3]| lists.map(|v| super::median(&v));
        let kind_median: BTreeMap<&str, [Option<f64>; 3]> =
            per_kind.into_iter().map(|(k, v)| (k, medians(v))).collect();
        let exemplar_median: BTreeMap<usize, [Option<f64>; 3]> = per_exemplar
            .into_iter()
            .map(|(k, v)| (k, medians(v)))
            .collect();
        let mut kind_oracle = [Score::default(); 3];
        let mut any_kind = false;
        for c in &self.scored {
            for k in 0..3 {
                let Some(m) = c.measured[k] else { continue };
                if let Some(Some(p)) = exemplar_median.get(&c.exemplar).map(|v| v[k]) {
                    d.tag_oracle[k].add(p, m, base[k]);
                }
                if let Some(Some(p)) = c
                    .kind
                    .as_deref()
                    .and_then(|kd| kind_median.get(kd))
                    .map(|v| v[k])
                {
                    kind_oracle[k].add(p, m, base[k]);
                    any_kind = true;
                }
            }
        }
        d.kind_oracle = any_kind.then_some(kind_oracle);
        // the most confident half: by confidence, highest first (ties in drive order)
        let mut order: Vec<usize> = (0..self.scored.len()).collect();
        order.sort_by(|&a, &b| {
            self.scored[b]
                .confidence
                .total_cmp(&self.scored[a].confidence)
        });
        for &i in order.iter().take(self.scored.len().div_ceil(2)) {
            let c = &self.scored[i];
            for (((slot, p), m), b) in d
                .confident_half
                .iter_mut()
                .zip(c.predicted)
                .zip(c.measured)
                .zip(base)
            {
                if let (Some(p), Some(m)) = (p, m) {
                    slot.add(p, m, b);
                }
            }
        }
        d.unknown_by_kind = std::mem::take(&mut self.decomposition.unknown_by_kind);
        d.unknown_first_by_kind = std::mem::take(&mut self.decomposition.unknown_first_by_kind);
        self.decomposition = d;
    }
}

/// Settings of an evaluation.
#[derive(Debug, Clone)]
pub struct EvalParams {
    /// The terrain map the fused values come from; `None`: no fusion.
    pub fusion: Option<crate::predict::fusion::MapParams>,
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
            fusion: Some(crate::predict::fusion::MapParams::default()),
            learner: None,
            max_range_m: None,
            every: 1,
            robot: None,
            labels: LabelParams::default(),
            threads: rayon::current_num_threads().max(1),
        }
    }
}

/// The training-mean baseline of a bank ([`ExemplarBank::training_means`]).
pub fn training_means(bank: &ExemplarBank) -> [Option<f64>; 3] {
    bank.training_means()
}

fn values(c: &ChipOut) -> [Option<f64>; 3] {
    c.vti.to_array()
}

/// Scores one drive. `on_frame` gets every frame's predictions (for `--predictions`).
pub fn evaluate_drive(
    bank: &ExemplarBank,
    log: &str,
    params: &EvalParams,
    stop: &AtomicBool,
    on_frame: &mut dyn FnMut(&FramePrediction) -> Result<(), EvalError>,
    progress: &mut dyn FnMut(f64),
) -> Result<DriveScore, EvalError> {
    let mut source = Drive::open(log, &DriveOptions::with_robot(params.robot.clone()))?;
    let truth = Truth::beside(log)?;
    let baseline = training_means(bank);
    let (learner, labels) =
        crate::predict::bank_settings(bank, params.learner, params.labels, params.max_range_m);
    let labeler: Labeler<ChipOut> = Labeler::new(source.robot(), labels)?;
    let mut workers = (0..params.threads.max(1))
        .map(|_| FramePredictor::new(bank, learner).map(|p| (p, bank)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(EvalError::from)?;
    let mut score = DriveScore {
        log: log.to_string(),
        truth: truth.as_ref().map(|_| [Score::default(); 3]),
        ..Default::default()
    };
    let mut sink = EvalSink {
        labeler,
        every: params.every.max(1),
        map: params.fusion.map(crate::predict::fusion::TerrainMap::new),
        on_frame,
        progress,
        counts: (0, 0, 0),
        score: &mut score,
        truth: truth.as_ref(),
        bank,
        baseline,
    };
    let pass = drive::run(&mut source, &mut sink, &mut workers, stop)?;
    let counts = sink.counts;
    score.pass = pass;
    (score.frames, score.chips, score.chips_unknown) = counts;
    score.unknown_first_seconds();
    score.decompose();
    Ok(score)
}

/// `eval`'s pass: every `every`-th frame predicted in parallel, fused in log order, its chips
/// scored once the wheels resolve them.
struct EvalSink<'a, 'b> {
    labeler: Labeler<ChipOut>,
    every: u64,
    map: Option<crate::predict::fusion::TerrainMap>,
    on_frame: &'b mut dyn FnMut(&FramePrediction) -> Result<(), EvalError>,
    progress: &'b mut dyn FnMut(f64),
    /// Frames, chips and unknown chips predicted.
    counts: (u64, u64, u64),
    score: &'b mut DriveScore,
    truth: Option<&'b Truth>,
    bank: &'a ExemplarBank,
    baseline: [Option<f64>; 3],
}

impl<'a> Sink for EvalSink<'a, '_> {
    type Payload = ChipOut;
    type Worker = (FramePredictor, &'a ExemplarBank);
    type Out = FramePrediction;
    type Error = EvalError;

    fn flow(&self) -> Flow {
        Flow::Batched
    }
    fn labeler(&mut self) -> Option<&mut Labeler<ChipOut>> {
        Some(&mut self.labeler)
    }
    fn wants_labels(&self) -> bool {
        true
    }
    fn wants_frame(&mut self, index: u64, _stamp_ns: i64) -> bool {
        index.is_multiple_of(self.every)
    }
    fn work(
        (p, bank): &mut Self::Worker,
        image: image::RgbImage,
        ctx: FrameCtx,
    ) -> Result<FramePrediction, EvalError> {
        p.predict(bank, &image, ctx.roi, ctx.stamp_ns, ctx.index)
            .map_err(EvalError::from)
    }
    fn frame(&mut self, ctx: FrameCtx, mut pred: FramePrediction) -> Result<(), EvalError> {
        if let Some(map) = self.map.as_mut() {
            crate::predict::fusion::fuse_frame(map, &self.labeler, ctx.stamp_ns, &mut pred);
        }
        (self.on_frame)(&pred)?;
        self.counts.0 += 1;
        self.counts.1 += pred.chips.len() as u64;
        self.counts.2 += pred.chips.iter().filter(|c| !c.known).count() as u64;
        self.labeler.add_frame(
            ctx.index,
            ctx.stamp_ns,
            pred.chips.into_iter().map(|c| (c.chip(), c)),
        );
        Ok(())
    }
    fn resolved(&mut self, chips: Vec<Resolved<ChipOut>>) -> Result<(), EvalError> {
        for r in chips {
            self.score
                .add_resolved(r, self.truth, self.bank, self.baseline);
        }
        Ok(())
    }
    fn progress(&mut self, log_s: f64) {
        (self.progress)(log_s)
    }
}

impl DriveScore {
    /// Scores one chip whose ground the wheels have resolved: against its label (measured
    /// and fused), against the simulator's truth, and in the decomposition.
    fn add_resolved(
        &mut self,
        r: Resolved<ChipOut>,
        truth: Option<&Truth>,
        bank: &ExemplarBank,
        baseline: [Option<f64>; 3],
    ) {
        self.chips_in_range += 1;
        let predicted = values(&r.payload);
        let kind = truth.as_ref().map(|t| {
            t.world
                .region_at(r.seen.centre[0], r.seen.centre[1])
                .kind
                .name()
                .to_string()
        });
        if let Some(k) = &kind {
            let e = self
                .decomposition
                .unknown_by_kind
                .entry(k.clone())
                .or_default();
            e.0 += u64::from(!r.payload.known);
            e.1 += 1;
            self.seen_by_kind
                .entry(k.clone())
                .or_default()
                .push((r.seen.stamp_ns, r.payload.known));
        }
        if let Some(label) = r.label {
            self.chips_labelled += 1;
            let measured = label.vti.to_array().map(|m| m.map(|m| m.mean));
            let fused = r.payload.fused.map_or([None; 3], |f| f.to_array());
            for k in 0..3 {
                if let Some(m) = measured[k] {
                    if let Some(p) = predicted[k] {
                        self.measured[k].add(p, m, baseline[k]);
                    }
                    if let Some(p) = fused[k] {
                        self.fused[k].add(p, m, baseline[k]);
                    }
                }
            }
            self.scored.push(ScoredChip {
                range_m: r.seen.range_m,
                known: r.payload.known,
                confidence: r.payload.confidence,
                exemplar: r.payload.exemplar,
                kind: kind.clone(),
                exemplar_kind: bank
                    .exemplars()
                    .get(r.payload.exemplar)
                    .and_then(|e| e.majority_truth())
                    .map(str::to_string),
                predicted,
                fused,
                measured,
            });
        }
        if let (Some(t), Some(scores)) = (&truth, self.truth.as_mut()) {
            let region = t.world.region_at(r.seen.centre[0], r.seen.centre[1]);
            let v = region.vti;
            let truth_v = v.to_array();
            let by_kind = self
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
    }

    /// Per true kind, the share of its chips called unknown in the first [`FIRST_SECONDS`] after
    /// the kind was first seen.
    fn unknown_first_seconds(&mut self) {
        for (kind, seen) in std::mem::take(&mut self.seen_by_kind) {
            let Some(first) = seen.iter().map(|s| s.0).min() else {
                continue;
            };
            let until = first + (FIRST_SECONDS * 1e9) as i64;
            let early: Vec<bool> = seen.iter().filter(|s| s.0 < until).map(|s| s.1).collect();
            self.decomposition.unknown_first_by_kind.insert(
                kind,
                (
                    early.iter().filter(|k| !**k).count() as u64,
                    early.len() as u64,
                ),
            );
        }
    }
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
            t.fused[k].merge(&s.fused[k]);
        }
        t.scored.extend(s.scored.iter().cloned());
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
        for (from, to) in [
            (
                &s.decomposition.unknown_by_kind,
                &mut t.decomposition.unknown_by_kind,
            ),
            (
                &s.decomposition.unknown_first_by_kind,
                &mut t.decomposition.unknown_first_by_kind,
            ),
        ] {
            for (kind, (u, n)) in from {
                let acc = to.entry(kind.clone()).or_default();
                acc.0 += u;
                acc.1 += n;
            }
        }
    }
    t.decompose();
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
        if d.fused.iter().any(|f| f.n > 0) {
            s.push_str(&scores_row("  fused (terrain map)", &d.fused));
        }
        if let Some(t) = &d.truth {
            s.push_str(&scores_row("  vs simulator truth", t));
        }
        if std::ptr::eq(d, &all) || scores.len() == 1 {
            let dc = &d.decomposition;
            s.push_str(&scores_row("  known chips", &dc.known));
            s.push_str(&scores_row("  unknown chips", &dc.unknown));
            if dc.confident_half.iter().any(|t| t.n > 0) {
                s.push_str(&scores_row("  most confident half", &dc.confident_half));
            }
            if !dc.by_range.is_empty() {
                s.push_str("  by range (per frame, then fused), against the measured labels:\n");
            }
            for (_, band) in RANGE_BANDS {
                if let Some(t) = dc.by_range.get(band) {
                    s.push_str(&scores_row(&format!("    {band}"), t));
                }
                if let Some(t) = dc
                    .fused_by_range
                    .get(band)
                    .filter(|t| t.iter().any(|x| x.n > 0))
                {
                    s.push_str(&scores_row(&format!("    {band}, fused"), t));
                }
            }
            if !dc.by_kind.is_empty() {
                s.push_str("  by true terrain kind, against the measured labels (share of its chips in range called unknown):\n");
            }
            for (kind, t) in &dc.by_kind {
                let share = |m: &std::collections::BTreeMap<String, (u64, u64)>| {
                    m.get(kind)
                        .map_or(0.0, |(u, n)| 100.0 * *u as f64 / (*n).max(1) as f64)
                };
                let unk = format!(
                    " ({:.0} % unknown, {:.0} % in its first {FIRST_SECONDS:.0} s)",
                    share(&dc.unknown_by_kind),
                    share(&dc.unknown_first_by_kind)
                );
                s.push_str(&scores_row(&format!("    {kind}{unk}"), t));
            }
            if let Some(t) = &dc.kind_oracle {
                s.push_str(&scores_row("  kind oracle", t));
            }
            if dc.tag_oracle.iter().any(|t| t.n > 0) {
                s.push_str(&scores_row("  tag oracle", &dc.tag_oracle));
            }
            if !d.truth_by_kind.is_empty() {
                s.push_str("  by true terrain kind (vs simulator truth):\n");
            }
            for (kind, t) in &d.truth_by_kind {
                s.push_str(&scores_row(&format!("    {kind}"), t));
            }
            s.push_str(&render_confusion(&dc.confusion));
        }
    }
    s
}

/// The confusion between kinds as a matrix: rows the chips' true kinds, columns their
/// exemplars' majority kinds, cells the share of the row's labelled chips (%).
pub fn render_confusion(confusion: &std::collections::BTreeMap<String, u64>) -> String {
    use std::collections::{BTreeMap, BTreeSet};
    if confusion.is_empty() {
        return String::new();
    }
    let mut rows: BTreeMap<&str, BTreeMap<&str, u64>> = BTreeMap::new();
    let mut cols: BTreeSet<&str> = BTreeSet::new();
    for (key, &n) in confusion {
        let Some((t, e)) = key.split_once(" -> ") else {
            continue;
        };
        *rows.entry(t).or_default().entry(e).or_default() += n;
        cols.insert(e);
    }
    let short = |k: &str| k.chars().take(7).collect::<String>();
    let mut s = String::from(
        "  confusion: true kind (rows) against the exemplar's majority kind (columns), % of the row's labelled chips:\n",
    );
    s.push_str(&format!("    {:<14}", ""));
    for c in &cols {
        s.push_str(&format!(" {:>7}", short(c)));
    }
    s.push('\n');
    for (t, row) in &rows {
        let total: u64 = row.values().sum();
        s.push_str(&format!("    {:<14}", t));
        for c in &cols {
            let n = row.get(c).copied().unwrap_or(0);
            s.push_str(&format!(" {:>7.1}", 100.0 * n as f64 / total.max(1) as f64));
        }
        s.push('\n');
    }
    s
}
