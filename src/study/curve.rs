//! Learning curves: the online agent drives one drive from an empty bank, and every `every_s`
//! seconds of drive time a copy of its bank is scored on a companion drive, next to the bank
//! that offline `replay` builds from the whole drive.

use super::StudyError;
use crate::agent::drive::{drive_agent, Observer};
use crate::agent::{Agent, AgentError, AgentParams, Refit};
use crate::eval::run::{evaluate_drive, DriveScore, EvalParams};
use crate::log::{Drive, DriveOptions, LogEvent};
use crate::pipeline::replay::{replay, ReplayParams};
use serde::Serialize;
use std::sync::atomic::AtomicBool;

/// The held-out score of the online bank after some drive time.
#[derive(Debug, Clone, Serialize)]
pub struct CurvePoint {
    pub drive_s: f64,
    pub exemplars: usize,
    pub labels_learned: u64,
    /// `None` while the agent has no bank yet (cold start).
    pub score: Option<DriveScore>,
}

/// A learning curve and its reference.
#[derive(Debug, Clone, Serialize)]
pub struct Curve {
    pub points: Vec<CurvePoint>,
    /// The offline `replay` bank of the whole training drive, scored the same way.
    pub offline: DriveScore,
    pub offline_exemplars: usize,
}

/// Runs the agent over `train` from an empty bank, scoring its bank on `test` every
/// `every_s` seconds of drive time and at the end.
pub fn learning_curve(
    train: &str,
    test: &str,
    every_s: f64,
    eval: &EvalParams,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(f64),
) -> Result<Curve, StudyError> {
    let agent_err = StudyError::Agent;
    let mut drive = Drive::open(train, &DriveOptions::with_robot(eval.robot.clone()))?;
    let params = AgentParams {
        log_name: train.to_string(),
        // Refits in step, so that a snapshot is the bank as learned up to that time.
        refit: Refit::Sync,
        ..AgentParams::default()
    };
    let mut agent = Agent::new(None, drive.robot(), params).map_err(agent_err)?;
    let mut score =
        |agent: &Agent, drive_s: f64| score_now(agent, drive_s, test, eval, stop, progress);
    let mut marks = Marks {
        every_ns: (every_s.max(1.0) * 1e9) as i64,
        start: None,
        next_mark: i64::MAX,
        points: Vec::new(),
        score: &mut score,
        failed: None,
    };
    let pass = drive_agent(&mut agent, &mut drive, &mut marks, stop);
    if let Some(e) = marks.failed.take() {
        return Err(e);
    }
    let pass = pass.map_err(agent_err)?;
    if pass.interrupted {
        return Err(StudyError::Stopped("during the learning curve"));
    }
    agent.finish();
    let end_s = pass.log_seconds;
    let mut points = std::mem::take(&mut marks.points);
    // A mark within a second of the end is replaced by the finished bank.
    if points
        .last()
        .is_some_and(|p: &CurvePoint| p.drive_s >= end_s - 1.0)
    {
        points.pop();
    }
    points.push((marks.score)(&agent, end_s)?);

    let dir = std::env::temp_dir().join(format!("terramem-curve-{}", std::process::id()));
    let (bank, _) = replay(
        &[train.to_string()],
        &dir,
        &ReplayParams::default(),
        stop,
        &mut |_, _| {},
    )?;
    let _ = std::fs::remove_dir_all(&dir);
    let bank = bank.ok_or(StudyError::Stopped("during the learning curve"))?;
    let offline = evaluate_drive(&bank, test, eval, stop, &mut |_| Ok(()), &mut |_| {})?;
    Ok(Curve {
        points,
        offline,
        offline_exemplars: bank.exemplars().len(),
    })
}

/// The online bank scored on the test drive after `drive_s` of drive.
fn score_now(
    agent: &Agent,
    drive_s: f64,
    test: &str,
    eval: &EvalParams,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(f64),
) -> Result<CurvePoint, StudyError> {
    progress(drive_s);
    let score = match agent.bank() {
        Some(bank) => Some(evaluate_drive(
            bank,
            test,
            eval,
            stop,
            &mut |_| Ok(()),
            &mut |_| {},
        )?),
        None => None,
    };
    Ok(CurvePoint {
        drive_s,
        exemplars: agent.bank().map_or(0, |b| b.exemplars().len()),
        labels_learned: agent.stats().labels_learned,
        score,
    })
}

/// Scores the agent's bank every `every_ns` of log time, before the event that crosses it.
struct Marks<'a> {
    every_ns: i64,
    start: Option<i64>,
    next_mark: i64,
    points: Vec<CurvePoint>,
    score: &'a mut dyn FnMut(&Agent, f64) -> Result<CurvePoint, StudyError>,
    /// The scoring error that ended the drive.
    failed: Option<StudyError>,
}

impl Marks<'_> {
    /// Scores the bank when log time `t` crosses the next mark.
    fn at(&mut self, agent: &Agent, t: i64) -> Result<(), AgentError> {
        let every_ns = self.every_ns;
        let next_mark = &mut self.next_mark;
        let t0 = *self.start.get_or_insert_with(|| {
            *next_mark = t + every_ns;
            t
        });
        if t >= self.next_mark {
            self.next_mark += every_ns;
            match (self.score)(agent, (t - t0) as f64 * 1e-9) {
                Ok(p) => self.points.push(p),
                Err(e) => {
                    let why = e.to_string();
                    self.failed = Some(e);
                    return Err(AgentError::Observer(why.into()));
                }
            }
        }
        Ok(())
    }
}

impl Observer for Marks<'_> {
    fn before(&mut self, agent: &Agent, event: &LogEvent) -> Result<(), AgentError> {
        self.at(agent, event.t_ns())
    }
    fn before_frame(&mut self, agent: &Agent, stamp_ns: i64) -> Result<(), AgentError> {
        self.at(agent, stamp_ns)
    }
}

/// The curve as a Markdown table (mean contract error on the test drive's labelled chips).
pub fn render_markdown(c: &Curve) -> String {
    let pct = |x: Option<f64>| x.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v));
    let mut s = String::from(
        "| drive time | exemplars | labels learned | resistance | roughness | friction | resistance / offline |\n|---|---|---|---|---|---|---|\n",
    );
    let off = &c.offline.measured;
    for p in &c.points {
        let m = p.score.as_ref().map(|d| d.measured);
        let e = |k: usize| m.as_ref().and_then(|m| m[k].error);
        let ratio = match (e(0), off[0].error) {
            (Some(a), Some(b)) if b > 0.0 => format!("{:.2}×", a / b),
            _ => "–".into(),
        };
        s.push_str(&format!(
            "| {:.0} s | {} | {} | {} | {} | {} | {} |\n",
            p.drive_s,
            p.exemplars,
            p.labels_learned,
            pct(e(0)),
            pct(e(1)),
            pct(e(2)),
            ratio
        ));
    }
    s.push_str(&format!(
        "| offline replay bank | {} | – | {} | {} | {} | 1.00× |\n",
        c.offline_exemplars,
        pct(off[0].error),
        pct(off[1].error),
        pct(off[2].error)
    ));
    s
}
