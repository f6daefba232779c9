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
    /// Before the agent predicts the frame stamped `stamp_ns`.
    fn before_frame(&mut self, _agent: &Agent, _stamp_ns: i64) -> Result<(), AgentError> {
        Ok(())
    }
    /// A predicted frame, once its learning step is done; `latency_s` is the wall time from the
    /// start of its decoding to then.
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
    let mut sink = AgentSink {
        agent,
        observer,
        predicted: None,
        skipped: false,
    };
    drive::run(source, &mut sink, &mut [()], stop)
}

struct AgentSink<'a> {
    agent: &'a mut Agent,
    observer: &'a mut dyn Observer,
    /// The frame just predicted, with when its decoding started, until its learning step is
    /// done (the latency covers decoding, prediction and learning, as a robot waits for all).
    predicted: Option<(Box<FrameOutcome>, Instant)>,
    /// The frame just handed over could not be predicted: nothing is collected nor learnt.
    skipped: bool,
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
    /// [`Agent::finish`] ends the labeler's input (learning what resolves), not the loop.
    fn finishes_labeler(&self) -> bool {
        false
    }
    fn wants_frame(&mut self, _index: u64, _stamp_ns: i64) -> bool {
        true
    }
    fn work(_: &mut (), image: RgbImage, _ctx: FrameCtx) -> Result<RgbImage, AgentError> {
        Ok(image)
    }
    fn frame(&mut self, ctx: FrameCtx, image: RgbImage) -> Result<(), AgentError> {
        let decoding = std::time::Duration::from_secs_f64(ctx.decode_s);
        let started = Instant::now()
            .checked_sub(decoding)
            .unwrap_or_else(Instant::now);
        self.observer.before_frame(self.agent, ctx.stamp_ns)?;
        self.agent.see(ctx.stamp_ns);
        match self.agent.frame(image, ctx) {
            StepOutcome::Frame(f) => {
                self.skipped = false;
                self.predicted = Some((f, started));
            }
            StepOutcome::Skipped { why } => {
                self.skipped = true;
                self.observer.skipped(&why);
            }
        }
        Ok(())
    }
    fn event(&mut self, _index: Option<u64>, event: &LogEvent) -> Result<(), AgentError> {
        self.observer.before(self.agent, event)?;
        self.agent.see(event.t_ns());
        Ok(())
    }
    fn undecodable(&mut self, _index: u64, stamp_ns: i64, why: &str) {
        self.agent.see(stamp_ns);
        self.agent.skip_frame(stamp_ns);
        self.observer.skipped(why);
    }
    /// The labeler is asked for its resolved chips on the frames whose chips it takes (every
    /// `learn_every`-th, learning on); a step's worth is learnt after every frame predicted.
    fn collects(&self, ctx: &FrameCtx) -> bool {
        let p = &self.agent.params;
        !self.skipped && p.learn && ctx.index.is_multiple_of(p.learn_every)
    }
    fn resolved(&mut self, chips: Vec<Resolved<ChipPayload>>) -> Result<(), AgentError> {
        if !self.skipped {
            self.agent.take_resolved(chips);
        }
        if let Some((f, started)) = self.predicted.take() {
            let latency_s = started.elapsed().as_secs_f64();
            self.observer.frame(self.agent, &f, latency_s)?;
        }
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
