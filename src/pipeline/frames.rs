//! Walking a drive frame by frame: proprioceptive events go to the [`Labeler`], selected
//! camera frames are decoded and processed in parallel batches (one worker per thread), and
//! their results are handed back in log order. `replay` and `eval` are built on it.

use crate::features::Roi;
use crate::labels::{Labeler, Resolved};
use crate::log::{Drive, LogEvent};
use crate::Error;
use image::RgbImage;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

/// A frame's context and its worker's result; `None` when the frame did not decode.
type Processed<R> = Option<(FrameCtx, Result<R, Error>)>;

/// Frames decoded and processed together.
pub const FRAME_BATCH: usize = 8;

/// Where a processed frame came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameCtx {
    /// Index among all camera frames of the drive.
    pub index: u64,
    pub stamp_ns: i64,
    pub roi: Roi,
    pub width: u32,
    pub height: u32,
}

/// Counts for the summary of one pass.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct PassStats {
    pub frames_seen: u64,
    pub frames_processed: u64,
    pub frames_undecodable: u64,
    pub log_seconds: f64,
    pub interrupted: bool,
    /// Why no chip got a label although the vehicle drove ([`Labeler::diagnosis`]).
    pub no_labels: Option<String>,
}

/// Runs one pass over a drive. `work` runs in parallel on each selected frame (every
/// `every`-th); `emit` gets its results in log order with the labeler; `resolved` gets every
/// chip whose label is final.
#[allow(clippy::too_many_arguments)]
pub fn drive_frames<W, R, T>(
    drive: &mut Drive,
    labeler: &mut Labeler<T>,
    every: u64,
    stop: &AtomicBool,
    workers: &mut [W],
    work: impl Fn(&mut W, &RgbImage, FrameCtx) -> Result<R, Error> + Sync,
    mut emit: impl FnMut(&mut Labeler<T>, FrameCtx, R) -> Result<(), Error>,
    mut resolved: impl FnMut(Resolved<T>),
    progress: &mut dyn FnMut(f64),
) -> Result<PassStats, Error>
where
    W: Send,
    R: Send,
{
    let every = every.max(1);
    // A fixed batch, whatever the number of workers, so that results do not depend on the
    // machine's core count.
    let batch = FRAME_BATCH;
    let mut stats = PassStats::default();
    let mut clock = Clock::default();
    let mut queue: Vec<(u64, crate::log::ImageMsg)> = Vec::with_capacity(batch);
    let mut next: Vec<(u64, crate::log::ImageMsg)> = Vec::with_capacity(batch);
    let mut ahead: Vec<LogEvent> = Vec::new();
    // The first batch is read straight into the labeler.
    let reader = BatchReader { every, batch, stop };
    let mut ended = reader.read(drive, &mut stats, &mut clock, &mut queue, &mut |e| {
        labeler.push(&e)
    })?;
    while !queue.is_empty() {
        // the camera's frame, for its tf chain (frames of one drive share it)
        if let Some((_, m)) = queue.first() {
            labeler.set_image_frame(&m.frame_id);
        }
        // While the workers process this batch, the next one is read ahead (its events held
        // back), then everything is applied in log order as if read after the flush: the
        // labeler sees exactly the sequence a one-step-at-a-time pass gives it.
        let roi_model = labeler.roi_model();
        let mut processed: Vec<Processed<R>> = Vec::new();
        let mut read: Result<bool, Error> = Ok(true);
        rayon::in_place_scope(|scope| {
            let (queue, workers, work, processed) = (&queue, &mut *workers, &work, &mut processed);
            scope.spawn(move |_| *processed = process(queue, workers, work, &roi_model));
            if !ended {
                read = reader.read(drive, &mut stats, &mut clock, &mut next, &mut |e| {
                    ahead.push(e)
                });
            }
        });
        ended = read?;
        for r in processed {
            match r {
                None => stats.frames_undecodable += 1,
                Some((ctx, result)) => {
                    stats.frames_processed += 1;
                    labeler.set_frame_size(ctx.width, ctx.height);
                    emit(labeler, ctx, result?)?;
                    labeler.pop_resolved().into_iter().for_each(&mut resolved);
                }
            }
        }
        ahead.drain(..).for_each(|e| labeler.push(&e));
        progress(clock.seconds());
        std::mem::swap(&mut queue, &mut next);
        next.clear();
    }
    if !stats.interrupted {
        drive.check_roles()?;
    }
    labeler.finish().into_iter().for_each(&mut resolved);
    stats.log_seconds = clock.seconds();
    stats.no_labels = labeler.diagnosis();
    if let Some(why) = &stats.no_labels {
        tracing::warn!("{}: {why}", drive.name());
    }
    for note in labeler.notes() {
        tracing::warn!("{}: {note}", drive.name());
    }
    Ok(stats)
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

/// Reads a drive a batch of selected frames at a time.
struct BatchReader<'a> {
    /// Select every `every`-th camera frame.
    every: u64,
    batch: usize,
    stop: &'a AtomicBool,
}

impl BatchReader<'_> {
    /// Reads events until `batch` selected frames are in `queue`, the drive ends or `stop` is
    /// raised; every other event goes to `apply`, in log order. Returns whether the drive is
    /// done (ended or stopped).
    fn read(
        &self,
        drive: &mut Drive,
        stats: &mut PassStats,
        clock: &mut Clock,
        queue: &mut Vec<(u64, crate::log::ImageMsg)>,
        apply: &mut dyn FnMut(LogEvent),
    ) -> Result<bool, Error> {
        let Self { every, batch, stop } = *self;
        while let Some(event) = drive.next_event()? {
            clock.see(event.t_ns());
            match event {
                LogEvent::Image(msg) => {
                    let index = stats.frames_seen;
                    stats.frames_seen += 1;
                    if index.is_multiple_of(every) {
                        queue.push((index, msg));
                    }
                }
                other => apply(other),
            }
            if stop.load(Ordering::Relaxed) {
                stats.interrupted = true;
                return Ok(true);
            }
            if queue.len() >= batch {
                return Ok(false);
            }
        }
        Ok(true)
    }
}

/// Decodes and processes the frames of `queue` in parallel, one chunk per worker; results in
/// queue order.
fn process<W, R>(
    queue: &[(u64, crate::log::ImageMsg)],
    workers: &mut [W],
    work: &(impl Fn(&mut W, &RgbImage, FrameCtx) -> Result<R, Error> + Sync),
    roi_model: &crate::labels::RoiModel,
) -> Vec<Processed<R>>
where
    W: Send,
    R: Send,
{
    let per_worker = queue.len().div_ceil(workers.len().max(1)).max(1);
    let nested: Vec<Vec<Processed<R>>> = workers
        .par_iter_mut()
        .zip(queue.par_chunks(per_worker))
        .map(|(w, chunk)| {
            chunk
                .iter()
                .map(|(index, msg)| {
                    let img = match msg.decode() {
                        Ok(img) => img,
                        Err(e) => {
                            tracing::warn!("{e}: frame skipped");
                            return None;
                        }
                    };
                    let (width, height) = img.dimensions();
                    let ctx = FrameCtx {
                        index: *index,
                        stamp_ns: msg.t_ns,
                        roi: roi_model.roi(width, height),
                        width,
                        height,
                    };
                    Some((ctx, work(w, &img, ctx)))
                })
                .collect()
        })
        .collect();
    nested.into_iter().flatten().collect()
}
