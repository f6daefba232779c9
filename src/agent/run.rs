//! The I/O around the [`Agent`]: opens the drive (file, rosbag2 folder, stdin or a file still
//! being written), feeds every event to [`Agent::step`], times each image step, writes the
//! outputs, checkpoints the bank, and stops cleanly on Ctrl-C (`stop`).

use super::checkpoint::{load_checkpoint, Checkpointer};
use super::drive::{drive_agent, Observer};
use super::output::{OutputParams, Outputs};
use super::{Agent, AgentError, AgentParams, AgentStats, FrameOutcome};
use crate::log::reader::ReadOptions;
use crate::log::{Drive, DriveOptions};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// Settings of `terramem run`.
#[derive(Debug, Clone)]
pub struct RunParams {
    /// An MCAP file, a rosbag2 folder, or `-` for stdin.
    pub log: String,
    pub robot: Option<PathBuf>,
    /// Keep reading a file that is still being written.
    pub follow: bool,
    /// The bank to start from; started cold when it does not exist.
    pub bank: PathBuf,
    /// Where the learnt bank goes (default: `bank`).
    pub out_bank: Option<PathBuf>,
    /// Checkpoint every this many seconds of log time.
    pub checkpoint_every_s: f64,
    pub predictions: Option<PathBuf>,
    pub out_mcap: Option<PathBuf>,
    /// What the MCAP holds (overlay cadence and quality, the costmap's blend).
    pub outputs: OutputParams,
    pub agent: AgentParams,
}

/// What a run did.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    pub frames: u64,
    /// Wall time of the image steps (ms): median and 99th percentile.
    pub latency_median_ms: Option<f64>,
    pub latency_p99_ms: Option<f64>,
    pub log_seconds: f64,
    pub wall_seconds: f64,
    pub started_cold: bool,
    /// Whether the agent learnt (`--learn on`); a frozen run leaves the bank as it was.
    pub learned: bool,
    pub checkpoints: u64,
    pub interrupted: bool,
    /// The input ended with an error (e.g. a truncated stream); what came before was used,
    /// learnt and checkpointed.
    pub input_error: Option<String>,
    /// Messages skipped by the reader.
    pub problems: u64,
    pub out_bank: PathBuf,
    pub agent: AgentStats,
    /// Why no chip got a label although the vehicle drove (only when learning).
    pub no_labels: Option<String>,
}

impl RunSummary {
    /// The summary as text, for people.
    pub fn render(&self) -> String {
        let ms = |x: Option<f64>| x.map_or("–".into(), |v| format!("{v:.2} ms"));
        let pct = |x: Option<f64>| x.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v));
        let a = &self.agent;
        format!(
            "frames: {} ({} undecodable, {} before the first bank), {:.1} s of log in {:.1} s\n\
             prediction latency: median {}, p99 {}\n\
             labels: {} received, {} learned ({} tag updates, {} candidates)\n\
             exemplars: {} now; {} added, {} merged, {} retired in {} refits\n\
             disputed exemplars: {} disputes, {} tags re-learnt at once, {} chips reported disputed, {} disputed now\n\
             learning work dropped: {} ({} labels, {} candidates, {} refits deferred, {} skipped)\n\
             online error before learning: resistance {}, roughness {}, friction {}\n\
             \x20 first {:.0} s: {} / {} / {}; after: {} / {} / {}; fused (terrain map): {} / {} / {}\n\
             {}{}{}",
            self.frames,
            a.frames_undecodable,
            a.frames_without_bank,
            self.log_seconds,
            self.wall_seconds,
            ms(self.latency_median_ms),
            ms(self.latency_p99_ms),
            a.labels_received,
            a.labels_learned,
            a.tags_updated,
            a.candidates,
            a.exemplars,
            a.exemplars_added,
            a.exemplars_merged,
            a.exemplars_retired,
            a.refits,
            a.disputes,
            a.retags,
            a.chips_disputed,
            a.disputed_exemplars,
            a.dropped(),
            a.dropped_labels,
            a.dropped_candidates,
            a.refits_deferred,
            a.refits_skipped,
            pct(a.online_error[0]),
            pct(a.online_error[1]),
            pct(a.online_error[2]),
            super::ONLINE_SPLIT_S,
            pct(a.online_early.error[0]),
            pct(a.online_early.error[1]),
            pct(a.online_early.error[2]),
            pct(a.online_late.error[0]),
            pct(a.online_late.error[1]),
            pct(a.online_late.error[2]),
            pct(a.online_fused.error[0]),
            pct(a.online_fused.error[1]),
            pct(a.online_fused.error[2]),
            if self.learned {
                format!("checkpoints: {} to {}", self.checkpoints, self.out_bank.display())
            } else {
                "learning off: nothing was learnt and the bank was left as it was".into()
            },
            if self.interrupted {
                " (interrupted)"
            } else {
                ""
            },
            self.input_error.as_ref().map_or(String::new(), |e| format!(
                "\ninput ended with an error: {e}"
            )) + &if self.problems > 0 {
                format!(
                    "\nskipped {} bad messages of the log (each was logged; `terramem inspect` lists them by topic)",
                    self.problems
                )
            } else {
                String::new()
            }
        )
    }
}

/// Prediction latencies in a fixed set of log-spaced bins (1 % wide, 1 µs to 100 s), so a
/// drive of any length is summarised in constant memory; quantiles come back to within 0.5 %.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    counts: Vec<u64>,
    n: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    const MIN_MS: f64 = 1e-3;
    const MAX_MS: f64 = 1e5;
    const STEP: f64 = 1.01;

    pub fn new() -> Self {
        let bins = ((Self::MAX_MS / Self::MIN_MS).ln() / Self::STEP.ln()).ceil() as usize + 1;
        LatencyHistogram {
            counts: vec![0; bins],
            n: 0,
        }
    }

    pub fn add(&mut self, ms: f64) {
        let x = ms.clamp(Self::MIN_MS, Self::MAX_MS);
        let i = ((x / Self::MIN_MS).ln() / Self::STEP.ln()) as usize;
        let last = self.counts.len() - 1;
        self.counts[i.min(last)] += 1;
        self.n += 1;
    }

    /// The `q` quantile (nearest rank), as the geometric centre of its bin.
    pub fn quantile_ms(&self, q: f64) -> Option<f64> {
        if self.n == 0 {
            return None;
        }
        let rank = ((self.n - 1) as f64 * q).round() as u64;
        let mut seen = 0u64;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen > rank {
                return Some(Self::MIN_MS * Self::STEP.powf(i as f64 + 0.5));
            }
        }
        None
    }
}

/// Runs the agent over a drive. `progress` gets the stats and the log seconds now and then.
pub fn run(
    params: &RunParams,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&AgentStats, f64),
) -> Result<RunSummary, AgentError> {
    let started = Instant::now();
    let mut drive = Drive::open(
        &params.log,
        &DriveOptions {
            robot: params.robot.clone(),
            read: ReadOptions {
                follow: params.follow,
                ..Default::default()
            },
        },
    )?;
    let bank = load_checkpoint(&params.bank)?;
    let started_cold = bank.is_none();
    if started_cold && !params.agent.learn {
        return Err(AgentError::NoBank(params.bank.display().to_string()));
    }
    let mut agent_params = params.agent.clone();
    if agent_params.log_name.is_empty() {
        agent_params.log_name = params.log.clone();
    }
    let mut agent = Agent::new(bank, drive.robot(), agent_params)?;
    let out_bank = params
        .out_bank
        .clone()
        .unwrap_or_else(|| params.bank.clone());
    let mut observer = RunObserver {
        checkpoints: Checkpointer::new(&out_bank, params.checkpoint_every_s, 0),
        outputs: Outputs::create(
            params.predictions.as_deref(),
            params.out_mcap.as_deref(),
            params.outputs,
        )?,
        latencies: LatencyHistogram::new(),
        progress,
    };
    let pass = drive_agent(&mut agent, &mut drive, &mut observer, stop)?;
    // a drive read to its end (even one missing a role) ends the agent's input: what waits
    // is learnt; a stopped or broken one is checkpointed as it stands
    if !pass.interrupted && pass.input_error.is_none() {
        agent.finish();
    }
    // (the CLI warns of it)
    let no_labels = agent.no_labels().filter(|_| agent.params().learn);
    let RunObserver {
        mut checkpoints,
        outputs,
        latencies,
        ..
    } = observer;
    let saved = if agent.params().learn {
        checkpoints.finish(agent.bank(), agent.bank_version(), agent.now_ns())?
    } else {
        false
    };
    outputs.finish()?;
    if saved || checkpoints.saves() > 0 {
        tracing::info!("bank saved to {}", out_bank.display());
    }
    Ok(RunSummary {
        frames: agent.stats().frames,
        latency_median_ms: latencies.quantile_ms(0.5),
        latency_p99_ms: latencies.quantile_ms(0.99),
        log_seconds: pass.log_seconds,
        wall_seconds: started.elapsed().as_secs_f64(),
        started_cold,
        learned: agent.params().learn,
        checkpoints: checkpoints.saves(),
        interrupted: pass.interrupted,
        input_error: pass.input_error.or(pass.roles_error),
        problems: pass.problems,
        out_bank,
        agent: agent.stats().clone(),
        no_labels,
    })
}

/// `run`'s work around the agent: outputs, checkpoints, latencies, progress.
struct RunObserver<'a> {
    checkpoints: Checkpointer,
    outputs: Outputs,
    latencies: LatencyHistogram,
    progress: &'a mut dyn FnMut(&AgentStats, f64),
}

impl Observer for RunObserver<'_> {
    fn frame(&mut self, agent: &Agent, f: &FrameOutcome, latency_s: f64) -> Result<(), AgentError> {
        self.latencies.add(latency_s * 1e3);
        self.outputs.write(f, agent.map())
    }
    fn skipped(&mut self, why: &str) {
        tracing::warn!("{why}: frame skipped");
    }
    fn stepped(&mut self, agent: &Agent) -> Result<(), AgentError> {
        if agent.params().learn {
            self.checkpoints
                .maybe_save(agent.bank(), agent.bank_version(), agent.now_ns())?;
        }
        Ok(())
    }
    fn progress(&mut self, agent: &Agent, log_s: f64) {
        (self.progress)(agent.stats(), log_s)
    }
    /// Keep what was learnt: a broken input is checkpointed and its outputs closed first.
    fn keeps_input_errors(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::LatencyHistogram;

    #[test]
    fn latency_quantiles_match_the_sorted_list_within_half_a_percent() {
        let mut h = LatencyHistogram::new();
        let mut all = Vec::new();
        let mut x = 0.37f64;
        for _ in 0..20_000 {
            // a spread of latencies from 0.05 ms to 50 ms
            x = (x * 997.0 + 0.123).fract();
            let ms = 0.05 * 1000f64.powf(x);
            h.add(ms);
            all.push(ms);
        }
        all.sort_by(|a, b| a.total_cmp(b));
        for q in [0.0, 0.5, 0.9, 0.99, 1.0] {
            let want = all[((all.len() - 1) as f64 * q).round() as usize];
            let got = h.quantile_ms(q).unwrap();
            assert!((got / want - 1.0).abs() < 0.005, "q {q}: {got} vs {want}");
        }
        assert_eq!(LatencyHistogram::new().quantile_ms(0.5), None);
        // out of range values land in the end bins
        h.add(f64::NAN);
        h.add(1e9);
    }
}
