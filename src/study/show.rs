//! `terramem show`: panels of chosen frames of a drive (the frame, its exemplar
//! reconstruction, the predicted VTI maps, and — once the wheels crossed the chips — the
//! measured labels and the simulator's truth), and the MCAP of those panels for Foxglove.
//!
//! The whole drive is walked by the drive loop ([`drive::run`]) so that the labeler sees every
//! proprioceptive message; only the chosen frames are decoded and predicted and their chips handed to the
//! [`Labeler`] (payload: the chip's slot), and each panel is drawn at the end, when all its
//! chips have resolved.

use super::StudyError;
use crate::bank::{ChipPrediction, ExemplarBank};
use crate::geometry::chips::ChipBox;
use crate::labels::{ChipLabel, LabelParams, Labeler};
use crate::log::msg::{Header, Image, MsgType, Time};
use crate::log::write::RosWriter;
use crate::log::{Drive, DriveOptions, LogEvent};
use crate::pipeline::drive::{self, Flow, FrameCtx, Sink};
use crate::predict::colour::{measured_values, VtiKind};
use crate::predict::{FramePrediction, FramePredictor, Learner};
use crate::truth::Truth;
use crate::viz::{panel, VizError};
use crate::viz::{reconstruction, vti_map};
use image::RgbImage;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// Topic of the panels in the `--mcap` output.
pub const PANEL_TOPIC: &str = "/terramem/show/panel";

/// Default number of frames shown when none are chosen.
pub const DEFAULT_FRAMES: usize = 4;

/// Which frames of a drive to show.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameChoice {
    /// These frame indices (among all camera frames of the drive, from 0).
    Indices(Vec<u64>),
    /// The first frame at or after every multiple of this many seconds from the first frame.
    Every(f64),
    /// This many frames evenly spread over the drive: frame `floor((i + 0.5) · n_frames / n)`.
    Spread(usize),
}

impl Default for FrameChoice {
    fn default() -> Self {
        FrameChoice::Spread(DEFAULT_FRAMES)
    }
}

/// Settings of `show` on a drive.
#[derive(Debug, Clone)]
pub struct ShowParams {
    pub frames: FrameChoice,
    pub robot: Option<PathBuf>,
    /// The model to show; the bank's own when `None`.
    pub learner: Option<Learner>,
    pub labels: LabelParams,
    pub threads: usize,
}

impl Default for ShowParams {
    fn default() -> Self {
        Self {
            frames: FrameChoice::default(),
            robot: None,
            learner: None,
            labels: LabelParams::default(),
            threads: rayon::current_num_threads().max(1),
        }
    }
}

/// One shown frame.
#[derive(Debug, Clone)]
pub struct ShownFrame {
    /// Index among all camera frames of the drive.
    pub index: u64,
    /// Log time of the frame (ns).
    pub stamp_ns: i64,
    /// Chips with a measured label.
    pub chips_labelled: usize,
    pub chips: usize,
    /// Whether the panel has a measured row and a truth row.
    pub has_measured: bool,
    pub has_truth: bool,
    pub panel: RgbImage,
}

/// The frame indices chosen from the stamps (ns) of all camera frames, ascending, unique.
pub fn choose_frames(choice: &FrameChoice, stamps_ns: &[i64]) -> Vec<u64> {
    let n = stamps_ns.len() as u64;
    let mut out: Vec<u64> = match choice {
        FrameChoice::Indices(v) => v.iter().copied().filter(|&i| i < n).collect(),
        FrameChoice::Spread(k) => {
            let k = (*k as u64).max(1);
            (0..k)
                .map(|i| ((2 * i + 1) * n) / (2 * k))
                .filter(|&i| i < n)
                .collect()
        }
        FrameChoice::Every(s) => {
            let step_ns = (s.max(1e-3) * 1e9) as i64;
            let mut v = Vec::new();
            if let Some(&t0) = stamps_ns.first() {
                let mut next = t0;
                for (i, &t) in stamps_ns.iter().enumerate() {
                    if t >= next {
                        v.push(i as u64);
                        next = t0 + ((t - t0) / step_ns + 1) * step_ns;
                    }
                }
            }
            v
        }
    };
    out.sort_unstable();
    out.dedup();
    out
}

/// The stamps (ns) of every camera frame of a drive, in log order (nothing is decoded).
pub fn frame_stamps(log: &str, robot: Option<PathBuf>) -> Result<Vec<i64>, StudyError> {
    let mut source = Drive::open(
        log,
        &DriveOptions {
            robot,
            ..Default::default()
        },
    )?;
    let mut sink = StampSink(Vec::new());
    drive::run(&mut source, &mut sink, &mut [()], &AtomicBool::new(false))?;
    Ok(sink.0)
}

/// Collects the stamps of the camera frames, decoding none.
struct StampSink(Vec<i64>);

impl Sink for StampSink {
    type Payload = ();
    type Worker = ();
    type Out = ();
    type Error = StudyError;

    fn flow(&self) -> Flow {
        Flow::Sequential
    }
    fn labeler(&mut self) -> Option<&mut Labeler<()>> {
        None
    }
    fn wants_labels(&self) -> bool {
        false
    }
    fn wants_frame(&mut self, _index: u64, _stamp_ns: i64) -> bool {
        false
    }
    fn work(_: &mut (), _image: RgbImage, _ctx: FrameCtx) -> Result<(), StudyError> {
        Ok(())
    }
    fn event(&mut self, index: Option<u64>, event: &LogEvent) -> Result<(), StudyError> {
        if let (Some(_), LogEvent::Image(m)) = (index, event) {
            self.0.push(m.t_ns);
        }
        Ok(())
    }
}

/// `show`'s pass: the chosen frames predicted and held until their chips resolve.
struct ShowSink<'a> {
    labeler: Labeler<(usize, usize)>,
    chosen: &'a [u64],
    held: Vec<Held>,
    done: Vec<Done>,
    progress: &'a mut dyn FnMut(f64),
}

impl<'a> Sink for ShowSink<'a> {
    type Payload = (usize, usize);
    type Worker = (FramePredictor, &'a ExemplarBank);
    type Out = (FramePrediction, Vec<ChipPrediction>, RgbImage);
    type Error = StudyError;

    fn flow(&self) -> Flow {
        Flow::Batched
    }
    fn labeler(&mut self) -> Option<&mut Labeler<(usize, usize)>> {
        Some(&mut self.labeler)
    }
    fn wants_labels(&self) -> bool {
        true
    }
    fn wants_frame(&mut self, index: u64, _stamp_ns: i64) -> bool {
        self.chosen.binary_search(&index).is_ok()
    }
    fn work(
        (p, bank): &mut Self::Worker,
        image: RgbImage,
        ctx: FrameCtx,
    ) -> Result<Self::Out, StudyError> {
        let pred = p
            .predict(bank, &image, ctx.roi, ctx.stamp_ns, ctx.index)
            .map_err(StudyError::from)?;
        Ok((pred, p.bank_predictions().to_vec(), image))
    }
    fn frame(
        &mut self,
        ctx: FrameCtx,
        (pred, bank_preds, image): Self::Out,
    ) -> Result<(), StudyError> {
        let slot = self.held.len();
        let n = pred.chips.len();
        self.labeler.add_frame(
            ctx.index,
            ctx.stamp_ns,
            pred.chips
                .iter()
                .enumerate()
                .map(|(i, c)| (c.chip(), (slot, i))),
        );
        self.held.push(Held {
            index: ctx.index,
            stamp_ns: ctx.stamp_ns,
            image,
            pred,
            bank_preds,
            labels: vec![None; n],
            truth: vec![None; n],
        });
        Ok(())
    }
    /// The chips resolved by the frames not drawn are collected too (as the labeler is asked
    /// after every frame, which also lets it forget old wheel tracks).
    fn event(&mut self, index: Option<u64>, _event: &LogEvent) -> Result<(), StudyError> {
        if index.is_some() {
            let chips = self.labeler.pop_resolved();
            self.resolved(chips)?;
        }
        Ok(())
    }
    fn resolved(
        &mut self,
        chips: Vec<crate::labels::Resolved<(usize, usize)>>,
    ) -> Result<(), StudyError> {
        self.done.extend(
            chips
                .into_iter()
                .map(|r| (r.payload, r.label, r.seen.centre)),
        );
        Ok(())
    }
    fn progress(&mut self, log_s: f64) {
        (self.progress)(log_s)
    }
}

/// A resolved chip of a held frame: (slot, chip), its label, its footprint centre in `odom`.
type Done = ((usize, usize), Option<ChipLabel>, [f64; 2]);

/// A chosen frame while the drive is walked.
struct Held {
    index: u64,
    stamp_ns: i64,
    image: RgbImage,
    pred: FramePrediction,
    bank_preds: Vec<ChipPrediction>,
    labels: Vec<Option<ChipLabel>>,
    truth: Vec<Option<crate::vti::Vti<f64>>>,
}

/// Predicted `(value, known)` of `kind` for each chip of a frame's predictions (so that the
/// tree learner's values are shown when it was chosen).
fn predicted(kind: VtiKind, pred: &FramePrediction) -> Vec<(Option<f64>, bool)> {
    pred.chips
        .iter()
        .map(|c| (c.vti.get(kind), c.known))
        .collect()
}

fn viz_err(e: VizError) -> StudyError {
    StudyError::Viz(e)
}

/// Draws the panel of one held frame.
fn draw(bank: &ExemplarBank, h: &Held, with_truth: bool) -> Result<ShownFrame, VizError> {
    let boxes: Vec<ChipBox> = h.pred.chips.iter().map(|c| c.chip()).collect();
    let (w, hh) = h.image.dimensions();
    let recon = reconstruction(w, hh, &boxes, &h.bank_preds, bank, Some(&h.image))?;
    let maps = |values: &dyn Fn(VtiKind) -> Vec<(Option<f64>, bool)>| {
        VtiKind::ALL
            .iter()
            .map(|&k| Ok((k, vti_map(k, &h.image, &boxes, &values(k))?)))
            .collect::<Result<Vec<_>, VizError>>()
    };
    let pred_maps = maps(&|k| predicted(k, &h.pred))?;
    let labelled = h.labels.iter().filter(|l| l.is_some()).count();
    let measured = if labelled > 0 {
        Some(maps(&|k| measured_values(k, &h.labels))?)
    } else {
        None
    };
    let truth = if with_truth {
        Some(maps(&|k| {
            h.truth
                .iter()
                .map(|t| (t.as_ref().map(|v| v.get(k)), true))
                .collect()
        })?)
    } else {
        None
    };
    let img = panel(
        &h.image,
        &recon,
        &pred_maps,
        measured.as_deref(),
        truth.as_deref(),
    );
    Ok(ShownFrame {
        index: h.index,
        stamp_ns: h.stamp_ns,
        chips_labelled: labelled,
        chips: boxes.len(),
        has_measured: measured.is_some(),
        has_truth: truth.is_some(),
        panel: img,
    })
}

/// Walks a drive and draws the panel of each chosen frame (in frame order). The truth row
/// appears when the drive has a truth file beside it (`Truth::path_for`), the measured row
/// when any chip of the frame got a label. `progress` gets the seconds of log walked.
pub fn show_drive(
    bank: &ExemplarBank,
    log: &str,
    params: &ShowParams,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(f64),
) -> Result<Vec<ShownFrame>, StudyError> {
    let chosen: Vec<u64> = match &params.frames {
        FrameChoice::Indices(v) => {
            let mut v = v.clone();
            v.sort_unstable();
            v.dedup();
            v
        }
        other if log == "-" => return Err(StudyError::ShowNeedsFrames(format!("{other:?}"))),
        other => choose_frames(other, &frame_stamps(log, params.robot.clone())?),
    };
    let truth = Truth::beside(log)?;
    let mut source = Drive::open(log, &DriveOptions::with_robot(params.robot.clone()))?;
    let (learner, labels) =
        crate::predict::bank_settings(bank, params.learner, params.labels, None);
    let labeler: Labeler<(usize, usize)> = Labeler::new(source.robot(), labels)?;
    let mut workers = (0..params.threads.max(1))
        .map(|_| FramePredictor::new(bank, learner).map(|p| (p, bank)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(StudyError::from)?;
    let mut sink = ShowSink {
        labeler,
        chosen: &chosen,
        held: Vec::new(),
        done: Vec::new(),
        progress,
    };
    drive::run(&mut source, &mut sink, &mut workers, stop)?;
    let ShowSink { mut held, done, .. } = sink;
    for ((slot, i), label, centre) in done {
        if let Some(h) = held.get_mut(slot) {
            if let Some(l) = h.labels.get_mut(i) {
                *l = label;
            }
            if let (Some(t), Some(v)) = (&truth, h.truth.get_mut(i)) {
                *v = Some(t.world.vti_at(centre[0], centre[1]));
            }
        }
    }
    held.iter()
        .map(|h| draw(bank, h, truth.is_some()).map_err(viz_err))
        .collect()
}

/// File name of the panel of frame `index`: `frame_NNNNNN.png`.
pub fn panel_file_name(index: u64) -> String {
    format!("frame_{index:06}.png")
}

/// Writes the panels as `sensor_msgs/msg/Image` (rgb8) on [`PANEL_TOPIC`], each at its
/// frame's log time.
pub fn write_panels_mcap(path: &Path, frames: &[ShownFrame]) -> Result<(), StudyError> {
    let mut w = RosWriter::create(path)?;
    w.add_topic(PANEL_TOPIC, MsgType::Image)?;
    for f in frames {
        let img = &f.panel;
        let msg = Image {
            header: Header {
                stamp: Time::from_nanos(f.stamp_ns),
                frame_id: "terramem_show".into(),
            },
            height: img.height(),
            width: img.width(),
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: img.width() * 3,
            data: img.as_raw(),
        };
        w.write(PANEL_TOPIC, f.stamp_ns, &msg.encode())?;
    }
    w.finish()?;
    Ok(())
}
