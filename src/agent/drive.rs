//! The agent as a sequential sink of the drive loop ([`crate::pipeline::drive`]): each event
//! in log order, each frame predicted between the events around it, the chips the wheels
//! resolve learnt as they come. What a caller does around it (outputs, checkpoints, marks of
//! a learning curve) is an [`Observer`]'s. `run`, the studies, the tests and a live source
//! all drive the agent through [`drive_agent`].

use super::{Agent, AgentError, ChipPayload, FrameOutcome, StepOutcome};
use crate::labels::{Labeler, Resolved};
use crate::log::LogEvent;
use crate::pipeline::drive::{self, Flow, FrameCtx, PassStats, Sink, Source};
use image::RgbImage;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// What a caller does as the agent goes: every method has a default that does nothing.
pub trait Observer {
    /// Before the agent takes `event` (every event but the frames it predicts).
    fn before(&mut self, _agent: &Agent, _event: &LogEvent) -> Result<(), AgentError> {
        Ok(())
    }
    /// A predicted frame; `latency_s` is the wall time from the start of its decoding to its
    /// prediction.
    fn frame(
        &mut self,
        _agent: &Agent,
        _frame: &FrameOutcome,
        _latency_s: f64,
    ) -> Result<(), AgentError> {
        Ok(())
    }
    /// A frame that did not decode or could not be predicted.
    fn skipped(&mut self, _why: &str) {}
    /// After each event and frame.
    fn stepped(&mut self, _agent: &Agent) -> Result<(), AgentError> {
        Ok(())
    }
    /// Seconds of log walked, now and then.
    fn progress(&mut self, _agent: &Agent, _log_s: f64) {}
    /// An input error ends the drive as its end (what came before is kept and saved) rather
    /// than failing it.
    fn keeps_input_errors(&self) -> bool {
        false
    }
}

/// An observer that does nothing.
impl Observer for () {}

/// Runs `agent` over `source` to its end (or `stop`). The caller ends the agent's input
/// with [`Agent::finish`] when the drive is over (not, say, when it was stopped).
pub fn drive_agent(
    agent: &mut Agent,
    source: &mut dyn Source,
    observer: &mut dyn Observer,
    stop: &AtomicBool,
) -> Result<PassStats, AgentError> {
    let mut sink = AgentSink { agent, observer };
    drive::run(source, &mut sink, &mut [()], stop)
}

struct AgentSink<'a> {
    agent: &'a mut Agent,
    observer: &'a mut dyn Observer,
}

impl Sink for AgentSink<'_> {
    type Payload = ChipPayload;
    type Worker = ();
    type Out = RgbImage;
    type Error = AgentError;

    fn flow(&self) -> Flow {
        Flow::Sequential
    }
    fn labeler(&mut self) -> Option<&mut Labeler<ChipPayload>> {
        Some(&mut self.agent.labeler)
    }
    /// A frozen agent asks for no labels (and gets no diagnosis of their absence).
    fn wants_labels(&self) -> bool {
        self.agent.params.learn
    }
    fn wants_frame(&mut self, _index: u64, _stamp_ns: i64) -> bool {
        true
    }
    fn work(_: &mut (), image: RgbImage, _ctx: FrameCtx) -> Result<RgbImage, AgentError> {
        Ok(image)
    }
    fn frame(&mut self, ctx: FrameCtx, image: RgbImage) -> Result<(), AgentError> {
        let t0 = Instant::now();
        self.agent.see(ctx.stamp_ns);
        match self.agent.frame(image, ctx) {
            StepOutcome::Frame(f) => {
                let latency_s = ctx.decode_s + t0.elapsed().as_secs_f64();
                self.observer.frame(self.agent, &f, latency_s)?;
            }
            StepOutcome::Skipped { why } => self.observer.skipped(&why),
        }
        Ok(())
    }
    fn event(&mut self, _index: Option<u64>, event: &LogEvent) -> Result<(), AgentError> {
        self.observer.before(self.agent, event)?;
        self.agent.see(event.t_ns());
        Ok(())
    }
    fn undecodable(&mut self, _index: u64, why: &str) {
        self.agent.skip_frame();
        self.observer.skipped(why);
    }
    /// The labeler is asked for its resolved chips on the frames whose chips it takes (every
    /// `learn_every`-th, learning on); a step's worth is learnt after every frame.
    fn collects(&self, ctx: &FrameCtx) -> bool {
        let p = &self.agent.params;
        p.learn && ctx.index.is_multiple_of(p.learn_every)
    }
    fn resolved(&mut self, chips: Vec<Resolved<ChipPayload>>) -> Result<(), AgentError> {
        self.agent.take_resolved(chips);
        Ok(())
    }
    fn stepped(&mut self) -> Result<(), AgentError> {
        self.observer.stepped(self.agent)
    }
    fn progress(&mut self, log_s: f64) {
        self.observer.progress(self.agent, log_s)
    }
    fn keeps_input_errors(&self) -> bool {
        self.observer.keeps_input_errors()
    }
}
