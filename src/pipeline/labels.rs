//! Labelling a whole drive without decoding an image (`terramem labels`, `inspect`): chips
//! need only the frame size, which the camera model knows.

use crate::labels::{GeometryCheck, LabelError, LabelParams, LabelSummary, Labeler, Resolved};
use crate::log::{LogError, LogEvent};
use crate::pipeline::drive::{self, Flow, FrameCtx, Sink, Source};
use image::RgbImage;
use std::sync::atomic::AtomicBool;

/// Errors of labelling a drive: reading it, or the labels' settings.
#[derive(Debug, thiserror::Error)]
pub enum LabelDriveError {
    #[error(transparent)]
    Log(#[from] LogError),
    #[error(transparent)]
    Labels(#[from] LabelError),
}

/// Labels a whole drive in one pass. `sink` gets every resolved chip, labelled or not.
pub fn label_drive(
    source: &mut dyn Source,
    params: LabelParams,
    stop: &AtomicBool,
    sink: impl FnMut(Resolved<()>),
) -> Result<LabelSummary, LabelDriveError> {
    let mut pass = LabelSink {
        labeler: Labeler::new(source.robot(), params)?,
        chip_size: params.chip_size,
        sink,
    };
    drive::run(source, &mut pass, &mut [()], stop)?;
    let l = &pass.labeler;
    Ok(LabelSummary {
        stats: l.stats(),
        camera: l.camera_source().clone(),
        no_labels: l.diagnosis(),
        notes: l.notes(),
        geometry: l.camera().map(|c| GeometryCheck::of(c, &params)),
    })
}

struct LabelSink<F> {
    labeler: Labeler<()>,
    chip_size: u32,
    sink: F,
}

impl<F: FnMut(Resolved<()>)> Sink for LabelSink<F> {
    type Payload = ();
    type Worker = ();
    type Out = ();
    type Error = LabelDriveError;

    fn flow(&self) -> Flow {
        Flow::Sequential
    }
    fn labeler(&mut self) -> Option<&mut Labeler<()>> {
        Some(&mut self.labeler)
    }
    fn wants_labels(&self) -> bool {
        true
    }
    /// No frame is decoded: [`Sink::event`] adds each frame's chips.
    fn wants_frame(&mut self, _index: u64, _stamp_ns: i64) -> bool {
        false
    }
    fn work(_: &mut (), _image: RgbImage, _ctx: FrameCtx) -> Result<(), LabelDriveError> {
        Ok(())
    }
    fn event(&mut self, index: Option<u64>, event: &LogEvent) -> Result<(), LabelDriveError> {
        let (Some(index), LogEvent::Image(img)) = (index, event) else {
            return Ok(());
        };
        let l = &mut self.labeler;
        l.set_image_frame(&img.frame_id);
        let Some((w, h)) = l.camera().map(|c| (c.width(), c.height())) else {
            l.add_frame(index, img.t_ns, std::iter::empty());
            return Ok(());
        };
        let chips = crate::geometry::chip_grid(l.roi(w, h), self.chip_size);
        l.add_frame(index, img.t_ns, chips.into_iter().map(|c| (c, ())));
        l.pop_resolved().into_iter().for_each(&mut self.sink);
        Ok(())
    }
    fn resolved(&mut self, chips: Vec<Resolved<()>>) -> Result<(), LabelDriveError> {
        chips.into_iter().for_each(&mut self.sink);
        Ok(())
    }
}
