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
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct PassStats {
    pub frames_seen: u64,
    pub frames_processed: u64,
    pub frames_undecodable: u64,
    pub log_seconds: f64,
    pub interrupted: bool,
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
    let mut queue: Vec<(u64, crate::log::ImageMsg)> = Vec::with_capacity(batch);
    let (mut first_ns, mut last_ns) = (None, 0i64);
    let mut flush = |labeler: &mut Labeler<T>,
                     queue: &mut Vec<(u64, crate::log::ImageMsg)>,
                     stats: &mut PassStats,
                     resolved: &mut dyn FnMut(Resolved<T>)|
     -> Result<(), Error> {
        if queue.is_empty() {
            return Ok(());
        }
        let roi_model = labeler.roi_model();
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
        queue.clear();
        for r in nested.into_iter().flatten() {
            match r {
                None => stats.frames_undecodable += 1,
                Some((ctx, result)) => {
                    stats.frames_processed += 1;
                    labeler.set_frame_size(ctx.width, ctx.height);
                    emit(labeler, ctx, result?)?;
                    labeler.pop_resolved().into_iter().for_each(&mut *resolved);
                }
            }
        }
        Ok(())
    };
    while let Some(event) = drive.next_event()? {
        let t = event.t_ns();
        first_ns.get_or_insert(t);
        last_ns = last_ns.max(t);
        match event {
            LogEvent::Image(msg) => {
                let index = stats.frames_seen;
                stats.frames_seen += 1;
                if index % every == 0 {
                    queue.push((index, msg));
                    if queue.len() >= batch {
                        flush(labeler, &mut queue, &mut stats, &mut resolved)?;
                        progress((last_ns - first_ns.unwrap_or(last_ns)) as f64 * 1e-9);
                    }
                }
            }
            other => labeler.push(&other),
        }
        if stop.load(Ordering::Relaxed) {
            stats.interrupted = true;
            break;
        }
    }
    flush(labeler, &mut queue, &mut stats, &mut resolved)?;
    if !stats.interrupted {
        drive.check_roles()?;
    }
    labeler.finish().into_iter().for_each(&mut resolved);
    stats.log_seconds = (last_ns - first_ns.unwrap_or(last_ns)) as f64 * 1e-9;
    Ok(stats)
}
