//! Learning curves: the online agent drives one drive from an empty bank, and every `every_s`
//! seconds of drive time a copy of its bank is scored on a companion drive, next to the bank
//! that offline `replay` builds from the whole drive.

use crate::agent::{Agent, AgentParams};
use crate::eval::run::{evaluate_drive, DriveScore, EvalParams};
use crate::log::{Drive, DriveOptions};
use crate::pipeline::replay::{replay, ReplayParams};
use crate::Error;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};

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
) -> Result<Curve, Error> {
    let agent_err = Error::Agent;
    let mut drive = Drive::open(train, &DriveOptions::with_robot(eval.robot.clone()))?;
    let params = AgentParams {
        log_name: train.to_string(),
        // Refits in step, so that a snapshot is the bank as learned up to that time.
        background_refit: false,
        ..AgentParams::default()
    };
    let mut agent = Agent::new(None, drive.robot(), params).map_err(agent_err)?;
    let every_ns = (every_s.max(1.0) * 1e9) as i64;
    let mut points = Vec::new();
    let mut start: Option<i64> = None;
    let mut next_mark = i64::MAX;
    let mut score_now = |agent: &Agent, drive_s: f64| -> Result<CurvePoint, Error> {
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
    };
    let mut last_t = 0i64;
    while let Some(event) = drive.next_event()? {
        let t = event.t_ns();
        last_t = last_t.max(t);
        let t0 = *start.get_or_insert_with(|| {
            next_mark = t + every_ns;
            t
        });
        if t >= next_mark {
            next_mark += every_ns;
            points.push(score_now(&agent, (t - t0) as f64 * 1e-9)?);
        }
        agent.step(event);
        if stop.load(Ordering::Relaxed) {
            return Err(Error::Stopped("during the learning curve"));
        }
    }
    agent.finish();
    let end_s = (last_t - start.unwrap_or(last_t)) as f64 * 1e-9;
    // A mark within a second of the end is replaced by the finished bank.
    if points
        .last()
        .is_some_and(|p: &CurvePoint| p.drive_s >= end_s - 1.0)
    {
        points.pop();
    }
    points.push(score_now(&agent, end_s)?);

    let dir = std::env::temp_dir().join(format!("terramem-curve-{}", std::process::id()));
    let (bank, _) = replay(
        &[train.to_string()],
        &dir,
        &ReplayParams::default(),
        stop,
        &mut |_, _| {},
    )?;
    let _ = std::fs::remove_dir_all(&dir);
    let bank = bank.ok_or(Error::Stopped("during the learning curve"))?;
    let offline = evaluate_drive(&bank, test, eval, stop, &mut |_| Ok(()), &mut |_| {})?;
    Ok(Curve {
        points,
        offline,
        offline_exemplars: bank.exemplars().len(),
    })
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
