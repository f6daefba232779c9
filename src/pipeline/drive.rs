//! The one drive loop, after ripgrep's searcher and sink: [`run`] owns reading a [`Source`]
//! (a log file, a file still being written, a pipe, and live topics), decoding (once per
//! frame, and only the frames the sink asks for), the stop flag, progress, labelling (the
//! sink's [`Labeler`] gets every proprioceptive event and gives back the chips it resolves)
//! and the end-of-drive checks. What a pass does with frames is the [`Sink`]'s: `replay`,
//! `eval` and `show` are batched sinks (frames decoded and processed in parallel, handed back
//! in log order), the online agent is a sequential one (each frame in turn, between the
//! events around it). No other module walks a drive's events (`tests/layers.rs`).

use crate::geometry::chips::Roi;
use crate::labels::{LabelError, Labeler, Resolved};
use crate::log::{Drive, ImageMsg, LogError, LogEvent};
use crate::robot::Robot;
use image::RgbImage;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Frames decoded and processed together by a batched sink.
pub const FRAME_BATCH: usize = 8;

/// Progress is reported at most this often (wall time, ms).
const PROGRESS_EVERY_MS: u128 = 200;

/// Where a drive's events come from, in log-time order.
pub trait Source {
    /// The drive's name for messages (a path, `-`, or a node's name).
    fn name(&self) -> &str;
    /// The robot file the events are read with (topics, frames, wheels).
    fn robot(&self) -> &Robot;
    /// The next event; `None` at the end.
    fn next_event(&mut self) -> Result<Option<LogEvent>, LogError>;
    /// At the end of a whole drive: every required role was present.
    fn check_roles(&self) -> Result<(), LogError>;
    /// Messages skipped on the way (each logged).
    fn problems(&self) -> u64;
}

impl Source for Drive {
    fn name(&self) -> &str {
        Drive::name(self)
    }
    fn robot(&self) -> &Robot {
        Drive::robot(self)
    }
    fn next_event(&mut self) -> Result<Option<LogEvent>, LogError> {
        Drive::next_event(self)
    }
    fn check_roles(&self) -> Result<(), LogError> {
        Drive::check_roles(self)
    }
    fn problems(&self) -> u64 {
        Drive::problems(self)
    }
}

/// How a sink takes its frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// One frame at a time, between the events around it (the online agent).
    Sequential,
    /// [`FRAME_BATCH`] frames decoded and processed in parallel, one worker per chunk, then
    /// handed back in log order; the events read meanwhile are applied after them, as a
    /// one-at-a-time pass would have applied them to waiting chips.
    Batched,
}

/// Where a decoded frame came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameCtx {
    /// Index among all camera frames of the drive.
    pub index: u64,
    pub stamp_ns: i64,
    pub roi: Roi,
    pub width: u32,
    pub height: u32,
    /// Wall time spent decoding it (s).
    pub decode_s: f64,
}

/// What a pass does with a drive. Every method but [`Sink::work`] runs on the loop's thread,
/// in log order.
pub trait Sink {
    /// What waits in the labeler with each chip.
    type Payload;
    /// A worker's state for [`Sink::work`] (a predictor, a feature extractor).
    type Worker: Send;
    /// What a worker makes of a frame.
    type Out: Send;
    type Error: From<LogError> + From<LabelError> + Send;

    fn flow(&self) -> Flow;
    /// The labeler the loop feeds; `None`: the sink labels nothing.
    fn labeler(&mut self) -> Option<&mut Labeler<Self::Payload>>;
    /// Whether the sink asked for labels (the end-of-drive diagnosis is given only then).
    fn wants_labels(&self) -> bool;
    /// Whether camera frame `index` (among all of the drive's) is decoded and handed to
    /// [`Sink::work`] and [`Sink::frame`].
    fn wants_frame(&mut self, index: u64, stamp_ns: i64) -> bool;
    /// The parallel part of a frame (batched sinks; a sequential sink's runs in line).
    fn work(
        worker: &mut Self::Worker,
        image: RgbImage,
        ctx: FrameCtx,
    ) -> Result<Self::Out, Self::Error>;
    /// A frame's result, in log order (nothing to do for a sink that asks for no frames).
    fn frame(&mut self, _ctx: FrameCtx, _out: Self::Out) -> Result<(), Self::Error> {
        Ok(())
    }
    /// Every event but the frames handed to [`Sink::frame`], in log order, before the labeler
    /// takes it (camera frames it did not ask for come here too, undecoded, with their index;
    /// a sink that adds their chips to its labeler collects what resolves itself).
    fn event(&mut self, _index: Option<u64>, _event: &LogEvent) -> Result<(), Self::Error> {
        Ok(())
    }
    /// A frame asked for did not decode (logged and counted; the pass goes on).
    fn undecodable(&mut self, _index: u64, _stamp_ns: i64, _why: &str) {}
    /// Whether the chips resolved so far are collected after frame `ctx` (default: after every
    /// frame); [`Sink::resolved`] is called after every frame all the same, with none when not.
    fn collects(&self, _ctx: &FrameCtx) -> bool {
        true
    }
    /// Chips whose label is final, after each frame handed to [`Sink::frame`] and at the end.
    fn resolved(&mut self, _chips: Vec<Resolved<Self::Payload>>) -> Result<(), Self::Error> {
        Ok(())
    }
    /// After each event and frame (a sequential sink's checkpoints).
    fn stepped(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
    /// Seconds of log walked, now and then.
    fn progress(&mut self, _log_s: f64) {}
    /// An input error ends the pass as an end of drive (what came before is kept, and the
    /// error is reported in [`PassStats::input_error`], or a missing role in
    /// [`PassStats::roles_error`]) rather than failing it. (Only for sequential sinks: a
    /// batched one would lose the batch in flight.)
    fn keeps_input_errors(&self) -> bool {
        false
    }
    /// Whether the loop ends the labeler's input at the end of a drive (its last chips to
    /// [`Sink::resolved`], the no-label diagnosis): true, as replay and eval want even when
    /// stopped. A sink whose owner ends it (the agent's [`finish`]) says false.
    ///
    /// [`finish`]: ../../agent/struct.Agent.html#method.finish
    fn finishes_labeler(&self) -> bool {
        true
    }
}

/// What one pass saw.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct PassStats {
    pub frames_seen: u64,
    pub frames_processed: u64,
    pub frames_undecodable: u64,
    pub log_seconds: f64,
    pub interrupted: bool,
    /// The input ended with this read error ([`Sink::keeps_input_errors`]).
    pub input_error: Option<String>,
    /// The whole drive was read, but a role the contract needs was missing from it
    /// ([`Sink::keeps_input_errors`]).
    pub roles_error: Option<String>,
    /// Messages the source skipped.
    pub problems: u64,
    /// Why no chip got a label although the vehicle drove ([`Labeler::diagnosis`]); only
    /// for a sink that asked for labels.
    pub no_labels: Option<String>,
}

/// Runs one pass of `sink` over `source`, with `workers` for a batched sink's frames (at
/// least one). Stops between events when `stop` is raised (`PassStats::interrupted`).
pub fn run<S: Sink>(
    source: &mut dyn Source,
    sink: &mut S,
    workers: &mut [S::Worker],
    stop: &AtomicBool,
) -> Result<PassStats, S::Error>
where
    S::Worker: Send,
{
    let mut pass = Pass {
        stats: PassStats::default(),
        clock: Clock::default(),
        last_progress: Instant::now(),
        stop,
    };
    let ended = match sink.flow() {
        Flow::Sequential => pass.sequential(source, sink, workers),
        Flow::Batched => pass.batched(source, sink, workers),
    };
    match ended {
        Ok(()) => {}
        Err(End::Input(e)) if sink.keeps_input_errors() => {
            tracing::error!("reading {}: {e}", source.name());
            pass.stats.input_error = Some(e.to_string());
        }
        Err(End::Input(e)) => return Err(e.into()),
        Err(End::Sink(e)) => return Err(e),
    }
    pass.end(source, sink)
}

/// Why a pass ended early.
enum End<E> {
    Input(LogError),
    Sink(E),
}

/// A sink's error ends the pass as it is.
trait OrEnd<T, E> {
    fn or_end(self) -> Result<T, End<E>>;
}

impl<T, E> OrEnd<T, E> for Result<T, E> {
    fn or_end(self) -> Result<T, End<E>> {
        self.map_err(End::Sink)
    }
}

/// A frame read and waiting to be decoded.
type Queued = (u64, ImageMsg);

/// A frame's context and its worker's result; `Err` with why when it did not decode.
type Processed<R, E> = Result<(FrameCtx, Result<R, E>), String>;

struct Pass<'a> {
    stats: PassStats,
    clock: Clock,
    last_progress: Instant,
    stop: &'a AtomicBool,
}

impl Pass<'_> {
    fn stopped(&mut self) -> bool {
        if self.stop.load(Ordering::Relaxed) {
            self.stats.interrupted = true;
        }
        self.stats.interrupted
    }

    fn progress<S: Sink>(&mut self, sink: &mut S) {
        if self.last_progress.elapsed().as_millis() >= PROGRESS_EVERY_MS {
            self.last_progress = Instant::now();
            sink.progress(self.clock.seconds());
        }
    }

    /// Reads the next event, counting camera frames: `(frame index, event)`.
    fn read<E>(&mut self, source: &mut dyn Source) -> Result<Option<Item>, End<E>> {
        let Some(event) = source.next_event().map_err(End::Input)? else {
            return Ok(None);
        };
        self.clock.see(event.t_ns());
        Ok(Some(match event {
            LogEvent::Image(msg) => {
                let index = self.stats.frames_seen;
                self.stats.frames_seen += 1;
                Item::Frame(index, msg)
            }
            other => Item::Event(other),
        }))
    }

    fn sequential<S: Sink>(
        &mut self,
        source: &mut dyn Source,
        sink: &mut S,
        workers: &mut [S::Worker],
    ) -> Result<(), End<S::Error>> {
        let Some(worker) = workers.first_mut() else {
            return Ok(());
        };
        while !self.stopped() {
            let Some(item) = self.read(source)? else {
                break;
            };
            match item {
                Item::Event(e) => apply(sink, None, e).or_end()?,
                Item::Frame(index, msg) if !sink.wants_frame(index, msg.t_ns) => {
                    apply(sink, Some(index), LogEvent::Image(msg)).or_end()?
                }
                Item::Frame(index, msg) => {
                    let roi_model = sink.labeler().map(|l| {
                        l.set_image_frame(&msg.frame_id);
                        l.roi_model()
                    });
                    let done = decode(index, &msg, roi_model.as_ref())
                        .map(|(image, ctx)| (ctx, S::work(worker, image, ctx)));
                    self.emit(sink, (index, msg.t_ns), done).or_end()?;
                }
            }
            sink.stepped().or_end()?;
            self.progress(sink);
        }
        Ok(())
    }

    fn batched<S: Sink>(
        &mut self,
        source: &mut dyn Source,
        sink: &mut S,
        workers: &mut [S::Worker],
    ) -> Result<(), End<S::Error>> {
        let mut queue: Vec<Queued> = Vec::with_capacity(FRAME_BATCH);
        let mut next: Vec<Queued> = Vec::with_capacity(FRAME_BATCH);
        let mut ahead: Vec<(Option<u64>, LogEvent)> = Vec::new();
        // The first batch is applied as it is read.
        let mut ended = self.read_batch(source, sink, &mut queue, &mut |sink, index, e| {
            apply(sink, index, e)
        })?;
        while !queue.is_empty() {
            // the camera's frame, for its tf chain (frames of one drive share it)
            let roi_model = sink.labeler().map(|l| {
                if let Some((_, m)) = queue.first() {
                    l.set_image_frame(&m.frame_id);
                }
                l.roi_model()
            });
            // While the workers process this batch, the next one is read ahead (its events
            // held back), then everything is applied in log order as if read after the flush.
            let mut processed: Vec<Processed<S::Out, S::Error>> = Vec::new();
            let mut read: Result<bool, End<S::Error>> = Ok(true);
            rayon::in_place_scope(|scope| {
                let (queue, workers, processed) = (&queue, &mut *workers, &mut processed);
                let roi_model = roi_model.as_ref();
                scope.spawn(move |_| *processed = process::<S>(queue, workers, roi_model));
                if !ended {
                    read = self.read_held(source, sink, &mut next, &mut ahead);
                }
            });
            ended = read?;
            for (done, (index, msg)) in processed.into_iter().zip(&queue) {
                self.emit(sink, (*index, msg.t_ns), done).or_end()?;
            }
            for (index, e) in ahead.drain(..) {
                apply(sink, index, e).or_end()?;
            }
            sink.stepped().or_end()?;
            self.progress(sink);
            std::mem::swap(&mut queue, &mut next);
            next.clear();
        }
        Ok(())
    }

    /// [`Pass::read_batch`] with every event held back in `ahead`.
    fn read_held<S: Sink>(
        &mut self,
        source: &mut dyn Source,
        sink: &mut S,
        queue: &mut Vec<Queued>,
        ahead: &mut Vec<(Option<u64>, LogEvent)>,
    ) -> Result<bool, End<S::Error>> {
        self.read_batch(source, sink, queue, &mut |_, index, e| {
            ahead.push((index, e));
            Ok(())
        })
    }

    /// Reads events until [`FRAME_BATCH`] frames the sink asked for are in `queue`, the drive
    /// ends or `stop` is raised; every other event goes to `apply`, in log order. Returns
    /// whether the drive is done (ended or stopped).
    #[allow(clippy::type_complexity)]
    fn read_batch<S: Sink>(
        &mut self,
        source: &mut dyn Source,
        sink: &mut S,
        queue: &mut Vec<Queued>,
        apply: &mut dyn FnMut(&mut S, Option<u64>, LogEvent) -> Result<(), S::Error>,
    ) -> Result<bool, End<S::Error>> {
        while !self.stopped() {
            let Some(item) = self.read(source)? else {
                return Ok(true);
            };
            match item {
                Item::Frame(index, msg) if sink.wants_frame(index, msg.t_ns) => {
                    queue.push((index, msg))
                }
                Item::Frame(index, msg) => {
                    apply(sink, Some(index), LogEvent::Image(msg)).or_end()?
                }
                Item::Event(e) => apply(sink, None, e).or_end()?,
            }
            if queue.len() >= FRAME_BATCH {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// Hands a processed frame to the sink, then the chips it resolved.
    fn emit<S: Sink>(
        &mut self,
        sink: &mut S,
        (index, stamp_ns): (u64, i64),
        done: Processed<S::Out, S::Error>,
    ) -> Result<(), S::Error> {
        match done {
            Err(why) => {
                tracing::warn!("{why}: frame skipped");
                self.stats.frames_undecodable += 1;
                sink.undecodable(index, stamp_ns, &why);
                Ok(())
            }
            Ok((ctx, out)) => {
                self.stats.frames_processed += 1;
                if let Some(l) = sink.labeler() {
                    l.set_frame_size(ctx.width, ctx.height);
                }
                sink.frame(ctx, out?)?;
                let chips = if sink.collects(&ctx) {
                    sink.labeler().map(|l| l.pop_resolved()).unwrap_or_default()
                } else {
                    Vec::new()
                };
                sink.resolved(chips)
            }
        }
    }

    /// The end-of-drive checks: roles (for a whole drive), the last chips, the diagnosis.
    fn end<S: Sink>(mut self, source: &dyn Source, sink: &mut S) -> Result<PassStats, S::Error> {
        if !self.stats.interrupted && self.stats.input_error.is_none() {
            if let Err(e) = source.check_roles() {
                if !sink.keeps_input_errors() {
                    return Err(e.into());
                }
                self.stats.roles_error = Some(e.to_string());
            }
        }
        let (wants_labels, finishes) = (sink.wants_labels(), sink.finishes_labeler());
        if let Some(l) = sink.labeler().filter(|_| finishes) {
            let last = l.finish();
            if wants_labels {
                self.stats.no_labels = l.diagnosis();
                for note in l.notes() {
                    tracing::warn!("{}: {note}", source.name());
                }
            }
            sink.resolved(last)?;
        }
        if let Some(why) = &self.stats.no_labels {
            tracing::warn!("{}: {why}", source.name());
        }
        self.stats.log_seconds = self.clock.seconds();
        self.stats.problems = source.problems();
        sink.progress(self.stats.log_seconds);
        Ok(self.stats)
    }
}

/// An event read: a camera frame (with its index) or anything else. (As large as a
/// `LogEvent`, which travels by value the same way: one lives at a time.)
#[allow(clippy::large_enum_variant)]
enum Item {
    Frame(u64, ImageMsg),
    Event(LogEvent),
}

/// Gives an event to the sink, then to its labeler.
fn apply<S: Sink>(sink: &mut S, index: Option<u64>, event: LogEvent) -> Result<(), S::Error> {
    sink.event(index, &event)?;
    if let (Some(l), None) = (sink.labeler(), index) {
        // camera frames are the sink's to add; the labeler takes the rest
        l.push(&event);
    }
    Ok(())
}

/// Decodes a frame (the only place terramem decodes camera images).
fn decode(
    index: u64,
    msg: &ImageMsg,
    roi_model: Option<&crate::labels::RoiModel>,
) -> Result<(RgbImage, FrameCtx), String> {
    let t0 = Instant::now();
    let image = msg.decode().map_err(|e| e.to_string())?;
    let (width, height) = image.dimensions();
    let ctx = FrameCtx {
        index,
        stamp_ns: msg.t_ns,
        roi: roi_model.map_or(Roi::full(width, height), |m| m.roi(width, height)),
        width,
        height,
        decode_s: t0.elapsed().as_secs_f64(),
    };
    Ok((image, ctx))
}

/// Decodes and processes the frames of `queue` in parallel, one chunk per worker; results in
/// queue order.
fn process<S: Sink>(
    queue: &[Queued],
    workers: &mut [S::Worker],
    roi_model: Option<&crate::labels::RoiModel>,
) -> Vec<Processed<S::Out, S::Error>> {
    let per_worker = queue.len().div_ceil(workers.len().max(1)).max(1);
    let nested: Vec<Vec<Processed<S::Out, S::Error>>> = workers
        .par_iter_mut()
        .zip(queue.par_chunks(per_worker))
        .map(|(w, chunk)| {
            chunk
                .iter()
                .map(|(index, msg)| {
                    decode(*index, msg, roi_model).map(|(image, ctx)| (ctx, S::work(w, image, ctx)))
                })
                .collect()
        })
        .collect();
    nested.into_iter().flatten().collect()
}

/// First and last log time seen.
#[derive(Debug, Default)]
struct Clock {
    first_ns: Option<i64>,
    last_ns: i64,
}

impl Clock {
    fn see(&mut self, t_ns: i64) {
        self.first_ns.get_or_insert(t_ns);
        self.last_ns = self.last_ns.max(t_ns);
    }
    fn seconds(&self) -> f64 {
        (self.last_ns - self.first_ns.unwrap_or(self.last_ns)) as f64 * 1e-9
    }
}
