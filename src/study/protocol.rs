//! The paper's protocol on simulated drives: five training drives over the paper's terrain
//! sets (rocks; brick pavers and grass; concrete and grass; asphalt and concrete; rough sand),
//! five companion test drives with the same kinds under other lighting, another route and
//! another seed. Train a bank on the first five, score it on the second five.
//!
//! Two kinds of companion drive ([`Companion`]): over the *same site* (the training drive's
//! world, as the paper's companion runs went back over the same terrain), or over a *new
//! world* of the same kinds (other layout and other photos of each kind: a harder test of
//! generalisation than the paper's).
//!
//! Beside the offline scores: the online agent on each companion drive, started from the
//! training bank and learning, scored as it predicts ([`OnlineResult`]); and one drive over
//! kinds the paper's sets lack (dirt and mud, gravel, snow and ice, beside grass), whose
//! chips should first be called unknown ([`ProtocolReport::unseen`]). [`check`] compares
//! everything with the project's targets and with the regression floors measured on CI's
//! run.

use super::StudyError;
use crate::agent::drive::{drive_agent, Observer};
use crate::agent::{Agent, AgentParams, Refit};
use crate::bank::Learner;
use crate::eval::run::{evaluate_drive, total, DriveScore, EvalParams, Score};
use crate::log::{Drive, DriveOptions};
use crate::pipeline::replay::{replay, ReplayParams};
use crate::sim::drive::{simulate, SimParams};
use crate::truth::world::{TerrainKind, World};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// The paper's five terrain sets (section IV).
pub fn paper_terrains() -> [Vec<TerrainKind>; 5] {
    use TerrainKind::*;
    [
        vec![Rock],
        vec![BrickPavers, Grass],
        vec![Concrete, Grass],
        vec![Asphalt, Concrete],
        vec![Sand],
    ]
}

/// Where the companion (test) drives go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Companion {
    /// The training drive's world (same layout, same photos), another route and seed.
    SameSite,
    /// Another world of the same kinds: other layout, other photos of each kind.
    NewWorld,
}

impl Companion {
    fn tag(self) -> &'static str {
        match self {
            Companion::SameSite => "test",
            Companion::NewWorld => "test-new",
        }
    }
}

/// Settings of a protocol run.
#[derive(Debug, Clone)]
pub struct ProtocolParams {
    pub seconds: f64,
    pub width: u32,
    pub height: u32,
    pub textures: Option<PathBuf>,
    pub clusters: Vec<usize>,
    pub learners: Vec<Learner>,
    pub seed: u64,
    /// Chip features; the replay's default when `None`.
    pub features: Option<crate::features::FeatureConfig>,
    pub companion: Companion,
    /// Also run the online agent on every companion drive.
    pub online: bool,
    /// Also score a drive over kinds the training drives lack.
    pub unseen: bool,
}

impl Default for ProtocolParams {
    fn default() -> Self {
        Self {
            seconds: 30.0,
            // The paper's frames were 320×240.
            width: 320,
            height: 240,
            textures: None,
            clusters: vec![crate::pipeline::replay::DEFAULT_CLUSTERS],
            learners: vec![Learner::Fcm, Learner::Tree],
            seed: 1,
            features: None,
            companion: Companion::SameSite,
            online: true,
            unseen: true,
        }
    }
}

/// One row of the result: a learner and cluster count, scored on training and test drives.
#[derive(Debug, Clone, Serialize)]
pub struct ProtocolRow {
    pub learner: Learner,
    pub clusters: usize,
    pub train: DriveScore,
    pub test: DriveScore,
}

/// Everything a protocol run measured.
#[derive(Debug, Clone, Serialize)]
pub struct ProtocolReport {
    pub companion: Companion,
    pub seconds: f64,
    pub width: u32,
    pub height: u32,
    /// The features the banks were built with (`NAME*W` where weighted).
    pub features: Vec<String>,
    pub rows: Vec<ProtocolRow>,
    /// The online agent on the companion drives (FCM, the first cluster count).
    pub online: Option<OnlineResult>,
    /// The first bank on the unseen drive.
    pub unseen: Option<DriveScore>,
    /// The online agent on the unseen drive, from the same bank.
    pub online_unseen: Option<OnlineUnseen>,
    /// The bank the online agent learns over the training drives from an empty bank.
    pub online_from_empty: Option<OnlineFromEmpty>,
    /// A peer model on the same companions' labelled chips, when one was run (`paper
    /// --peer`).
    pub peer: Option<PeerScore>,
}

/// A peer model's held-out errors on the companions' labelled chips: scikit-learn's
/// HistGradientBoostingRegressor trained on the training drives' `terramem chips` table
/// (`tests/interop/peer_hgb.py`), scored with the contract's error.
#[derive(Debug, Clone, Serialize)]
pub struct PeerScore {
    pub model: String,
    /// Against the measured labels: resistance, roughness, friction.
    pub labels: [Option<f64>; 3],
    /// Against the simulator's truth on the same chips.
    pub truth: [Option<f64>; 3],
}

/// Makes the ten drives (if missing) under `dir`: `train-K.mcap`, and `test-K.mcap` (same
/// site) or `test-new-K.mcap` (new world).
pub fn make_drives(
    dir: &Path,
    p: &ProtocolParams,
    stop: &AtomicBool,
) -> Result<(Vec<String>, Vec<String>), StudyError> {
    let mut train = Vec::new();
    let mut test = Vec::new();
    for (k, kinds) in paper_terrains().iter().enumerate() {
        for (role, list, offset, lighting) in [
            ("train", &mut train, 0u64, 1.0f32),
            (p.companion.tag(), &mut test, 100, 0.85),
        ] {
            let seed = p.seed * 1000 + k as u64 + offset;
            let world_seed = match p.companion {
                Companion::SameSite => p.seed * 1000 + k as u64,
                Companion::NewWorld => seed,
            };
            let out = dir.join(format!("{role}-{}.mcap", k + 1));
            if !out.exists() {
                let params = SimParams {
                    seconds: p.seconds,
                    seed,
                    width: p.width,
                    height: p.height,
                    textures: p.textures.clone(),
                    world: Some(World::generate(world_seed, kinds, 150.0)),
                    lighting: Some(lighting + 0.1 * (k as f32 - 2.0) / 2.0),
                    texture_seed: Some(world_seed),
                    ..SimParams::default()
                };
                let outcome = simulate(&params, &out, stop, &mut |_| {})?;
                if outcome.interrupted {
                    // A shorter drive must not be reused by the next run.
                    let _ = std::fs::remove_file(&outcome.log);
                    let _ = std::fs::remove_file(&outcome.truth);
                    return Err(StudyError::Stopped("while simulating"));
                }
            }
            list.push(out.display().to_string());
        }
    }
    Ok((train, test))
}

/// The kinds of the unseen drive: three the paper's sets lack, and grass, which they have.
pub fn unseen_kinds() -> Vec<TerrainKind> {
    use TerrainKind::*;
    vec![DirtMud, Gravel, SnowIce, Grass]
}

/// Makes (if missing) `unseen-1.mcap` under `dir`: a drive over [`unseen_kinds`] in the
/// companions' light.
pub fn make_unseen_drive(
    dir: &Path,
    p: &ProtocolParams,
    stop: &AtomicBool,
) -> Result<String, StudyError> {
    let out = dir.join("unseen-1.mcap");
    if !out.exists() {
        let seed = p.seed * 1000 + 200;
        let params = SimParams {
            seconds: p.seconds,
            seed,
            width: p.width,
            height: p.height,
            textures: p.textures.clone(),
            world: Some(World::generate(seed, &unseen_kinds(), 150.0)),
            lighting: Some(0.85),
            texture_seed: Some(seed),
            ..SimParams::default()
        };
        let outcome = simulate(&params, &out, stop, &mut |_| {})?;
        if outcome.interrupted {
            let _ = std::fs::remove_file(&outcome.log);
            let _ = std::fs::remove_file(&outcome.truth);
            return Err(StudyError::Stopped("while simulating"));
        }
    }
    Ok(out.display().to_string())
}

/// The online agent over the companion drives: each drive started from the training bank,
/// learning, scored on the chips it learnt from as it predicted them (before learning from
/// them), in all, in the first [`crate::agent::ONLINE_SPLIT_S`] and after, and its fused
/// values.
#[derive(Debug, Clone, Default, Serialize)]
pub struct OnlineResult {
    pub all: [Score; 3],
    pub early: [Score; 3],
    pub late: [Score; 3],
    pub fused: [Score; 3],
    /// Over the first 10, 30 and 60 s of each drive ([`crate::agent::ONLINE_FIRST_S`]).
    pub first: [[Score; 3]; 3],
    /// Exemplars disputed, and chips reported disputed.
    pub disputes: u64,
    pub chips_disputed: u64,
    pub drives: usize,
}

impl OnlineResult {
    /// Adds one drive's agent statistics, weighted by their chip counts.
    fn add(&mut self, st: &crate::agent::AgentStats) {
        let all = crate::agent::OnlineErrors {
            error: st.online_error,
            n: st.online_n,
        };
        let [f10, f30, f60] = &mut self.first;
        for (slot, part) in [
            (&mut self.all, all),
            (&mut self.early, st.online_early),
            (&mut self.late, st.online_late),
            (&mut self.fused, st.online_fused),
            (f10, st.online_first[0]),
            (f30, st.online_first[1]),
            (f60, st.online_first[2]),
        ] {
            for ((sc, e), &n) in slot.iter_mut().zip(part.error).zip(&part.n) {
                if let Some(e) = e {
                    sc.add_mean(e, n);
                }
            }
        }
        self.disputes += st.disputes;
        self.chips_disputed += st.chips_disputed;
        self.drives += 1;
    }
}

/// Runs the agent over `log` from `bank` (a cold start without one; learning on, refits in
/// step, so the run is reproducible), handing every predicted frame to `on_frame`; the agent
/// as it ended.
fn run_agent(
    bank: Option<crate::bank::ExemplarBank>,
    log: &str,
    stop: &AtomicBool,
    on_frame: &mut dyn FnMut(&crate::agent::FrameOutcome),
) -> Result<Agent, StudyError> {
    let mut drive = Drive::open(log, &DriveOptions::default())?;
    let params = AgentParams {
        refit: Refit::Sync,
        log_name: log.to_string(),
        ..AgentParams::default()
    };
    let mut agent = Agent::new(bank, drive.robot(), params).map_err(StudyError::from)?;
    let pass = drive_agent(&mut agent, &mut drive, &mut Frames(on_frame), stop)?;
    if pass.interrupted {
        return Err(StudyError::Stopped("during the protocol"));
    }
    agent.finish();
    Ok(agent)
}

/// Hands each predicted frame on.
struct Frames<'a>(&'a mut dyn FnMut(&crate::agent::FrameOutcome));

impl Observer for Frames<'_> {
    fn frame(
        &mut self,
        _agent: &Agent,
        f: &crate::agent::FrameOutcome,
        _latency_s: f64,
    ) -> Result<(), crate::agent::AgentError> {
        (self.0)(f);
        Ok(())
    }
}

/// The agent's statistics over `log`, from a copy of `bank`.
fn online_drive(
    bank: &crate::bank::ExemplarBank,
    log: &str,
    stop: &AtomicBool,
    on_frame: &mut dyn FnMut(&crate::agent::FrameOutcome),
) -> Result<crate::agent::AgentStats, StudyError> {
    Ok(run_agent(Some(bank.clone()), log, stop, on_frame)?
        .stats()
        .clone())
}

/// The bank the online agent learns from an empty bank over the training drives in turn
/// (a cold start on the first, each next drive from the bank the last one left), scored on
/// the companions as the replayed bank is.
#[derive(Debug, Clone, Serialize)]
pub struct OnlineFromEmpty {
    pub test: DriveScore,
    pub exemplars: usize,
    pub added: u64,
    pub merged: u64,
    pub retired: u64,
    pub refits: u64,
}

fn online_from_empty(
    train: &[String],
    test: &[String],
    stop: &AtomicBool,
) -> Result<Option<OnlineFromEmpty>, StudyError> {
    let mut bank: Option<crate::bank::ExemplarBank> = None;
    let (mut added, mut merged, mut retired, mut refits) = (0, 0, 0, 0);
    for log in train {
        let agent = run_agent(bank.take(), log, stop, &mut |_| {})?;
        let st = agent.stats();
        (added, merged, retired, refits) = (
            added + st.exemplars_added,
            merged + st.exemplars_merged,
            retired + st.exemplars_retired,
            refits + st.refits,
        );
        bank = agent.into_bank();
    }
    let Some(mut bank) = bank else {
        return Ok(None);
    };
    bank.set_learner(Learner::Fcm);
    Ok(Some(OnlineFromEmpty {
        test: score_drives(&bank, test, Learner::Fcm, stop)?,
        exemplars: bank.exemplars().len(),
        added,
        merged,
        retired,
        refits,
    }))
}

/// The online agent on the unseen drive, from the training bank: per kind, the chips in
/// range predicted in the first [`FIRST_CROSSED_S`] after the wheels first crossed that
/// kind, and how many of them were reported unknown (far from every exemplar, or disputed).
#[derive(Debug, Clone, Default, Serialize)]
pub struct OnlineUnseen {
    /// kind → (unknown or disputed, chips)
    pub unknown_after_crossing: std::collections::BTreeMap<String, (u64, u64)>,
    /// kind → (disputed, chips), over the same chips
    pub disputed_after_crossing: std::collections::BTreeMap<String, (u64, u64)>,
    pub online: OnlineResult,
}

/// The span after the wheels first cross a kind over which its chips' unknown share is
/// reported online (s).
pub const FIRST_CROSSED_S: f64 = 10.0;

fn online_unseen(
    bank: &crate::bank::ExemplarBank,
    log: &str,
    stop: &AtomicBool,
) -> Result<OnlineUnseen, StudyError> {
    let truth = crate::truth::Truth::beside(log)?;
    let mut out = OnlineUnseen::default();
    // when the vehicle's centre first stood on each kind
    let mut crossed: std::collections::BTreeMap<&'static str, i64> = Default::default();
    if let Some(t) = &truth {
        for p in &t.poses {
            crossed
                .entry(t.world.region_at(p.x, p.y).kind.name())
                .or_insert(p.t_ns);
        }
    }
    let window = (FIRST_CROSSED_S * 1e9) as i64;
    let range = bank.params().max_range_m;
    let st = online_drive(bank, log, stop, &mut |f| {
        let (Some(t), Some(pose)) = (&truth, f.pose) else {
            return;
        };
        let stamp = f.prediction.stamp_ns;
        for (c, g) in f.prediction.chips.iter().zip(&f.ground) {
            let Some([x, y]) = *g else { continue };
            if (x - pose.x).hypot(y - pose.y) > range {
                continue;
            }
            let kind = t.world.region_at(x, y).kind.name();
            let Some(&t0) = crossed.get(kind) else {
                continue;
            };
            if stamp < t0 || stamp >= t0 + window {
                continue;
            }
            let u = out
                .unknown_after_crossing
                .entry(kind.to_string())
                .or_default();
            u.0 += u64::from(!c.known);
            u.1 += 1;
            let d = out
                .disputed_after_crossing
                .entry(kind.to_string())
                .or_default();
            d.0 += u64::from(c.reason == Some(crate::predict::UnknownReason::Disputed));
            d.1 += 1;
        }
    })?;
    out.online.add(&st);
    Ok(out)
}

/// `bank`'s scores with `learner` on one drive.
fn score_drive(
    bank: &crate::bank::ExemplarBank,
    log: &str,
    learner: Learner,
    stop: &AtomicBool,
) -> Result<DriveScore, StudyError> {
    let eval = EvalParams {
        learner: Some(learner),
        ..EvalParams::default()
    };
    Ok(evaluate_drive(
        bank,
        log,
        &eval,
        stop,
        &mut |_| Ok(()),
        &mut |_| {},
    )?)
}

/// `bank`'s scores with `learner` over `logs`, added up.
fn score_drives(
    bank: &crate::bank::ExemplarBank,
    logs: &[String],
    learner: Learner,
    stop: &AtomicBool,
) -> Result<DriveScore, StudyError> {
    let mut all = Vec::new();
    for log in logs {
        all.push(score_drive(bank, log, learner, stop)?);
    }
    if stop.load(std::sync::atomic::Ordering::Relaxed) {
        return Err(StudyError::Stopped(
            "during scoring: the scores would be partial",
        ));
    }
    Ok(total(&all))
}

/// The cluster count whose bank the targets are checked on: the default when asked for,
/// else the first.
fn main_clusters(clusters: &[usize]) -> usize {
    if clusters.contains(&crate::pipeline::replay::DEFAULT_CLUSTERS) {
        crate::pipeline::replay::DEFAULT_CLUSTERS
    } else {
        clusters
            .first()
            .copied()
            .unwrap_or(crate::pipeline::replay::DEFAULT_CLUSTERS)
    }
}

/// Runs the protocol for every learner and cluster count.
pub fn run(
    dir: &Path,
    p: &ProtocolParams,
    stop: &AtomicBool,
) -> Result<ProtocolReport, StudyError> {
    std::fs::create_dir_all(dir).map_err(|source| StudyError::Io {
        what: "creating",
        path: dir.to_path_buf(),
        source,
    })?;
    let (train, test) = make_drives(dir, p, stop)?;
    let unseen_log = if p.unseen {
        Some(make_unseen_drive(dir, p, stop)?)
    } else {
        None
    };
    let stopped = || stop.load(std::sync::atomic::Ordering::Relaxed);
    let features = p
        .features
        .clone()
        .unwrap_or_else(|| ReplayParams::default().features);
    let mut report = ProtocolReport {
        companion: p.companion,
        seconds: p.seconds,
        width: p.width,
        height: p.height,
        features: features.weighted_names(),
        rows: Vec::new(),
        online: None,
        unseen: None,
        online_unseen: None,
        online_from_empty: None,
        peer: None,
    };
    // the online agent and the unseen drive use the bank of the default cluster count, or of
    // the first one asked for
    let main_clusters = main_clusters(&p.clusters);
    for &clusters in &p.clusters {
        let learner_bank = if p.learners.contains(&Learner::Tree) {
            Learner::Tree
        } else {
            Learner::Fcm
        };
        let mut params = ReplayParams {
            clusters,
            learner: learner_bank,
            seed: p.seed,
            ..ReplayParams::default()
        };
        if let Some(f) = &p.features {
            params.features = f.clone();
        }
        let bank_dir = dir.join(format!("bank-{clusters}"));
        let _ = std::fs::remove_dir_all(&bank_dir);
        let (bank, _) = replay(&train, &bank_dir, &params, stop, &mut |_, _| {})?;
        let Some(mut bank) = bank else {
            return Err(StudyError::Stopped("during the protocol"));
        };
        if stopped() {
            return Err(StudyError::Stopped("during the protocol"));
        }
        for &learner in &p.learners {
            let score = |logs: &[String]| score_drives(&bank, logs, learner, stop);
            rows_push(
                &mut report.rows,
                learner,
                clusters,
                score(&train)?,
                score(&test)?,
            );
        }
        if clusters == main_clusters {
            bank.set_learner(Learner::Fcm);
            if p.online {
                let mut acc = OnlineResult::default();
                for log in &test {
                    acc.add(&online_drive(&bank, log, stop, &mut |_| {})?);
                }
                report.online = Some(acc);
                report.online_from_empty = online_from_empty(&train, &test, stop)?;
                if let Some(log) = &unseen_log {
                    report.online_unseen = Some(online_unseen(&bank, log, stop)?);
                }
            }
            if let Some(log) = &unseen_log {
                report.unseen = Some(score_drive(&bank, log, Learner::Fcm, stop)?);
            }
        }
    }
    Ok(report)
}

fn rows_push(
    rows: &mut Vec<ProtocolRow>,
    learner: Learner,
    clusters: usize,
    train: DriveScore,
    test: DriveScore,
) {
    rows.push(ProtocolRow {
        learner,
        clusters,
        train,
        test,
    });
}

/// The tables as Markdown: each learner's offline scores (per frame and fused, the known
/// chips alone, the unknown share), the online agent, the unseen drive, and the paper's
/// figures.
pub fn render_markdown(report: &ProtocolReport) -> String {
    let pct = |x: Option<f64>| x.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v));
    let three = |s: &[Score; 3]| {
        format!(
            "{} / {} / {}",
            pct(s[0].error),
            pct(s[1].error),
            pct(s[2].error)
        )
    };
    let base = |s: &[Score; 3]| {
        format!(
            "{} / {} / {}",
            pct(s[0].baseline),
            pct(s[1].baseline),
            pct(s[2].baseline)
        )
    };
    let truth_three = |s: &Option<[Score; 3]>| s.as_ref().map_or("–".into(), &three);
    let truth_base = |s: &Option<[Score; 3]>| s.as_ref().map_or("–".into(), &base);
    let mut s = format!(
        "companion drives: {}, {:.0} s each\n\n| learner | clusters | train res / rough / fric | test res / rough / fric | test, fused | test, known chips | test, unknown chips | test, most confident half | unknown | baseline (test) | test vs truth | baseline vs truth |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        match report.companion {
            Companion::SameSite => "same site",
            Companion::NewWorld => "new world",
        },
        report.seconds
    );
    for r in &report.rows {
        let t = &r.test;
        s.push_str(&format!(
            "| {:?} | {} | {} | {} | {} | {} | {} | {} | {:.1} % | {} | {} | {} |\n",
            r.learner,
            r.clusters,
            three(&r.train.measured),
            three(&t.measured),
            three(&t.fused),
            three(&t.decomposition.known),
            three(&t.decomposition.unknown),
            three(&t.decomposition.confident_half),
            100.0 * t.unknown_share(),
            base(&t.measured),
            truth_three(&t.truth),
            truth_base(&t.truth),
        ));
    }
    s.push_str("| paper, FCM | 40 | 6.2 % / 34.2 % / – | 9.7 % / 47.0 % / – | – | – | – | – | – | – | – | – |\n");
    s.push_str("| paper, tree | – | 5.9 % / 30.9 % / – | 9.3 % / 50.3 % / – | – | – | – | – | – | – | – | – |\n");
    if let Some(o) = &report.online {
        s.push_str(&format!(
            "\nonline (FCM, from the training bank, learning, scored as it predicts), {} drives ({} exemplars disputed, {} chips reported disputed):\n\n| | res / rough / fric |\n|---|---|\n| all | {} |\n| first 10 s | {} |\n| first 30 s | {} |\n| first {:.0} s | {} |\n| after | {} |\n| fused | {} |\n",
            o.drives,
            o.disputes,
            o.chips_disputed,
            three(&o.all),
            three(&o.first[0]),
            three(&o.first[1]),
            crate::agent::ONLINE_SPLIT_S,
            three(&o.early),
            three(&o.late),
            three(&o.fused),
        ));
    }
    if let Some(o) = &report.online_from_empty {
        s.push_str(&format!(
            "\nonline from an empty bank over the training drives in turn ({} exemplars; {} added, {} merged, {} retired in {} refits), scored offline on the companions:\n\n| | res / rough / fric |\n|---|---|\n| all | {} |\n",
            o.exemplars, o.added, o.merged, o.retired, o.refits,
            three(&o.test.measured),
        ));
        for (_, band) in crate::eval::run::RANGE_BANDS {
            if let Some(t) = o.test.decomposition.by_range.get(band) {
                s.push_str(&format!("| {band} | {} |\n", three(t)));
            }
        }
        let counts: Vec<usize> = report.rows.iter().map(|r| r.clusters).collect();
        let main = main_clusters(&counts);
        if let Some(r) = report
            .rows
            .iter()
            .find(|r| r.learner == Learner::Fcm && r.clusters == main)
        {
            s.push_str(&format!(
                "| replay's bank, all | {} |\n",
                three(&r.test.measured)
            ));
            for (_, band) in crate::eval::run::RANGE_BANDS {
                if let Some(t) = r.test.decomposition.by_range.get(band) {
                    s.push_str(&format!("| replay's bank, {band} | {} |\n", three(t)));
                }
            }
        }
    }
    if let Some(u) = &report.online_unseen {
        s.push_str(&format!(
            "\nonline on the unseen drive, from the same bank ({} exemplars disputed): res / rough / fric over the first 10 s {}, 30 s {}, all {}\n\n| kind | unknown or disputed, first {FIRST_CROSSED_S:.0} s after the wheels first crossed it | of which disputed |\n|---|---|---|\n",
            u.online.disputes,
            three(&u.online.first[0]),
            three(&u.online.first[1]),
            three(&u.online.all),
        ));
        for (kind, (unk, n)) in &u.unknown_after_crossing {
            let d = u.disputed_after_crossing.get(kind).map_or(0, |x| x.0);
            s.push_str(&format!(
                "| {kind} | {:.1} % (n={n}) | {:.1} % |\n",
                100.0 * *unk as f64 / (*n).max(1) as f64,
                100.0 * d as f64 / (*n).max(1) as f64,
            ));
        }
    }
    if let Some(peer) = &report.peer {
        let three = |v: &[Option<f64>; 3]| v.map(pct).join(" / ");
        s.push_str(&format!(
            "\npeer model on the same companions' labelled chips ({}, trained on the training drives' chips, the same features):\n\n| | res / rough / fric |\n|---|---|\n| against the labels | {} |\n| against the truth | {} |\n",
            peer.model,
            three(&peer.labels),
            three(&peer.truth),
        ));
    }
    if let Some(u) = &report.unseen {
        s.push_str("\nunseen drive (kinds the training drives lack, beside grass):\n\n| kind | unknown | unknown in its first 10 s |\n|---|---|---|\n");
        let d = &u.decomposition;
        for (kind, (unk, n)) in &d.unknown_by_kind {
            let first = d
                .unknown_first_by_kind
                .get(kind)
                .map_or(0.0, |(a, b)| *a as f64 / (*b).max(1) as f64);
            s.push_str(&format!(
                "| {kind} | {:.1} % | {:.1} % |\n",
                100.0 * *unk as f64 / (*n).max(1) as f64,
                100.0 * first
            ));
        }
    }
    s
}

/// One target of the project, checked.
#[derive(Debug, Clone, Serialize)]
pub struct TargetCheck {
    /// Stable name of the check (the key of its regression floor).
    pub key: String,
    pub what: String,
    pub target: String,
    pub measured: Option<f64>,
    pub met: bool,
    /// The regression floor (the figure measured on CI's run, with slack), if any.
    pub floor: Option<f64>,
    /// Worse than the floor: a regression.
    pub regressed: bool,
}

/// Regression floors, by check: the figures of CI's run (`paper --seconds 20` over the real
/// photos of `../shared/textures`, both companions, 320×240, the default features and
/// cluster count), with slack, as of the code that first met them. They are checked on runs
/// of those settings only: other settings land on either side (longer drives visit more
/// regions, for one).
const FLOORS_SECONDS: f64 = 20.0;
/// The floors themselves, by check key.
const FLOORS: &[(&str, f64)] = &[
    // regression floor: measured 14.8 / 19.6 / 6.5 %
    ("same-site/fcm/resistance", 0.19),
    ("same-site/fcm/roughness", 0.25),
    ("same-site/fcm/friction", 0.07),
    // regression floor: measured 5.19x / 3.12x
    ("same-site/fcm/resistance/vs-baseline", 4.0),
    ("same-site/fcm/roughness/vs-baseline", 2.5),
    // regression floor: measured 37.2 / 32.0 / 17.2 % (friction against the labels, which
    // exist only where the wheels slipped: since friction is also predicted where they never
    // did, from lower bounds, new-world chips that slipped but look like ground that never
    // did are scored too, at the high-grip prior)
    ("new-world/fcm/resistance", 0.45),
    ("new-world/fcm/roughness", 0.40),
    ("new-world/fcm/friction", 0.20),
    // regression floor: measured 2.23x (same site) and 1.34x (new world) on every chip in
    // range against the simulator's truth
    ("same-site/fcm/friction/truth-vs-baseline", 1.9),
    ("new-world/fcm/friction/truth-vs-baseline", 1.15),
    // regression floor: measured 2.15x
    ("new-world/fcm/resistance/vs-baseline", 1.7),
    // regression floor: measured 24.6 / 23.8 / 16.9 % (friction: as offline, above)
    ("online/resistance", 0.30),
    ("online/roughness", 0.29),
    ("online/friction", 0.20),
    // regression floor: measured 8.2 % of the companions' chips unknown
    ("same-site/unknown", 0.12),
    ("new-world/unknown", 0.12),
];

/// Whether the regression floors hold for a run of these settings: `Err` says which
/// settings they were measured at (for `paper --check`, which refuses other settings rather
/// than pass whatever the figures).
pub fn floors_for(p: &ProtocolParams) -> Result<(), String> {
    let main = main_clusters(&p.clusters);
    let features = p
        .features
        .as_ref()
        .map(|f| f.weighted_names())
        .unwrap_or_else(|| crate::features::FeatureConfig::default().weighted_names());
    let wanted = format!(
        "--seconds {FLOORS_SECONDS} --size 320x240 --textures DIR (real photos), the default features and {} clusters",
        crate::pipeline::replay::DEFAULT_CLUSTERS
    );
    let same = p.seconds == FLOORS_SECONDS
        && (p.width, p.height) == (320, 240)
        && p.textures.is_some()
        && main == crate::pipeline::replay::DEFAULT_CLUSTERS
        && features == crate::features::FeatureConfig::default().weighted_names();
    if same {
        Ok(())
    } else {
        Err(format!(
            "--check has regression floors only for runs of {wanted} (the settings CI measured them at); other settings land on either side of them. Run with those settings, or without --check to see the targets"
        ))
    }
}

fn floor_of(key: &str) -> Option<f64> {
    FLOORS.iter().find(|(k, _)| *k == key).map(|(_, v)| *v)
}

/// The checks being collected, with the floors when they apply.
struct Checks {
    out: Vec<TargetCheck>,
    floors_apply: bool,
}

impl Checks {
    fn push(
        &mut self,
        key: String,
        what: String,
        target: String,
        measured: Option<f64>,
        met: bool,
        lower_is_better: bool,
    ) {
        let floor = floor_of(&key).filter(|_| self.floors_apply);
        let regressed = match (floor, measured) {
            (Some(f), Some(m)) => {
                if lower_is_better {
                    m > f
                } else {
                    m < f
                }
            }
            (Some(_), None) => true,
            _ => false,
        };
        self.out.push(TargetCheck {
            key,
            what,
            target,
            measured,
            met,
            floor,
            regressed,
        });
    }
}

/// Compares the report with the project's targets (issue: "Predictions worth acting on")
/// on the rows of the default cluster count (or the first asked for), and with the
/// regression floors, which hold for the default cluster count only.
pub fn check(report: &ProtocolReport) -> Vec<TargetCheck> {
    let counts: Vec<usize> = report.rows.iter().map(|r| r.clusters).collect();
    let main = main_clusters(&counts);
    let floors_apply = main == crate::pipeline::replay::DEFAULT_CLUSTERS
        && report.seconds == FLOORS_SECONDS
        && (report.width, report.height) == (320, 240)
        && report.features == crate::features::FeatureConfig::default().weighted_names();
    let comp = match report.companion {
        Companion::SameSite => "same-site",
        Companion::NewWorld => "new-world",
    };
    let mut c = Checks {
        out: Vec::new(),
        floors_apply,
    };
    check_rows(report, main, comp, &mut c);
    check_online(report, &mut c);
    check_unseen(report, comp, &mut c);
    check_peer(report, main, comp, &mut c);
    check_online_from_empty(report, main, comp, &mut c);
    c.out
}

/// Online learning as good as replay over the same drives: the bank learnt online from an
/// empty bank within 1.5× of replay's on every value, overall and in each range band.
fn check_online_from_empty(report: &ProtocolReport, main: usize, comp: &str, c: &mut Checks) {
    let Some(o) = &report.online_from_empty else {
        return;
    };
    let Some(r) = report
        .rows
        .iter()
        .find(|r| r.learner == Learner::Fcm && r.clusters == main)
    else {
        return;
    };
    let mut pairs = vec![("all".to_string(), &o.test.measured, &r.test.measured)];
    for (_, band) in crate::eval::run::RANGE_BANDS {
        if let (Some(a), Some(b)) = (
            o.test.decomposition.by_range.get(band),
            r.test.decomposition.by_range.get(band),
        ) {
            pairs.push((band.to_string(), a, b));
        }
    }
    for (part, online, replayed) in pairs {
        for (k, name) in NAMES.iter().enumerate() {
            let ratio = match (online[k].error, replayed[k].error) {
                (Some(a), Some(b)) if b > 0.0 => Some(a / b),
                _ => None,
            };
            c.push(
                format!("{comp}/online-from-empty/{part}/{name}"),
                format!("{comp} {name}, {part}: the bank learnt online from empty, its error over replay's"),
                "≤ 1.5×".into(),
                ratio,
                ratio.is_some_and(|x| x <= 1.5),
                true,
            );
        }
    }
}

/// Against the peer model: the bank (FCM or tree, whichever is better) beats it on every
/// value, offline, on the same chips.
fn check_peer(report: &ProtocolReport, main: usize, comp: &str, c: &mut Checks) {
    let Some(peer) = &report.peer else { return };
    for (k, name) in NAMES.iter().enumerate() {
        let best = report
            .rows
            .iter()
            .filter(|r| r.clusters == main)
            .filter_map(|r| r.test.measured[k].error)
            .fold(None, |a: Option<f64>, e| Some(a.map_or(e, |a| a.min(e))));
        let ratio = match (best, peer.labels[k]) {
            (Some(b), Some(p)) if b > 0.0 => Some(p / b),
            _ => None,
        };
        c.push(
            format!("{comp}/peer/{name}"),
            format!(
                "{comp} {name}: the bank's error against the gradient-boosted peer's, times better"
            ),
            "> 1×".into(),
            ratio,
            ratio.is_some_and(|r| r > 1.0),
            false,
        );
    }
}

const NAMES: [&str; 3] = ["resistance", "roughness", "friction"];

/// The offline rows' targets: errors, times better than the mean, unknown share, known chips.
fn check_rows(report: &ProtocolReport, main: usize, comp: &str, c: &mut Checks) {
    let names = NAMES;
    let limits: [f64; 3] = match report.companion {
        Companion::SameSite => [0.097, 0.30, 0.10],
        Companion::NewWorld => [0.20, 0.25, 0.15],
    };
    for r in report.rows.iter().filter(|r| r.clusters == main) {
        let l = format!("{:?}", r.learner).to_lowercase();
        for k in 0..3 {
            let sc = &r.test.measured[k];
            if r.learner == Learner::Fcm {
                c.push(
                    format!("{comp}/{l}/{}", names[k]),
                    format!("{comp} {}, {l}", names[k]),
                    format!("≤ {:.1} %", 100.0 * limits[k]),
                    sc.error,
                    sc.error.is_some_and(|e| e <= limits[k]),
                    true,
                );
            }
            let ratio = match (sc.error, sc.baseline) {
                (Some(e), Some(b)) if e > 0.0 => Some(b / e),
                _ => None,
            };
            c.push(
                format!("{comp}/{l}/{}/vs-baseline", names[k]),
                format!(
                    "{comp} {}, {l}: times better than the training mean",
                    names[k]
                ),
                "≥ 2×".into(),
                ratio,
                ratio.is_some_and(|r| r >= 2.0),
                false,
            );
        }
        if r.learner == Learner::Fcm {
            let unk = r.test.unknown_share();
            c.push(
                format!("{comp}/unknown"),
                format!("{comp}: share of the companions' chips (known kinds) called unknown"),
                "≤ 5 %".into(),
                Some(unk),
                unk <= 0.05,
                true,
            );
            check_confidence(r, comp, c);
            check_truth(r, comp, c);
            let d = &r.test.decomposition;
            for (k, name) in names.iter().enumerate() {
                let (kn, un, b) = (
                    d.known[k].error,
                    d.unknown[k].error,
                    r.test.measured[k].baseline,
                );
                c.push(
                    format!("{comp}/known-vs-mean/{name}"),
                    format!("{comp} {name}: known chips against the training mean"),
                    "better".into(),
                    kn,
                    matches!((kn, b), (Some(a), Some(b)) if a < b),
                    true,
                );
                if un.is_some() {
                    c.push(
                        format!("{comp}/known-vs-unknown/{name}"),
                        format!("{comp} {name}: known chips against unknown ones"),
                        "better".into(),
                        kn,
                        matches!((kn, un), (Some(a), Some(b)) if a < b),
                        true,
                    );
                }
            }
        }
    }
}

/// Confidence that ranks error: on each value, the known chips at most half the error of the
/// unknown ones and of the training mean; the most confident half ≥ 1.5× better than all.
fn check_confidence(r: &ProtocolRow, comp: &str, c: &mut Checks) {
    let d = &r.test.decomposition;
    for (k, name) in NAMES.iter().enumerate() {
        let known = d.known[k].error;
        let ratio = |other: Option<f64>| match (known, other) {
            (Some(a), Some(b)) if a > 0.0 => Some(b / a),
            _ => None,
        };
        for (key, what, other) in [
            (
                "known-vs-unknown-2x",
                "unknown chips' error over the known chips'",
                d.unknown[k].error,
            ),
            (
                "known-vs-mean-2x",
                "the training mean's error over the known chips'",
                r.test.measured[k].baseline,
            ),
        ] {
            let x = ratio(other);
            c.push(
                format!("{comp}/confidence/{key}/{name}"),
                format!("{comp} {name}: {what}"),
                "≥ 2×".into(),
                x,
                x.is_some_and(|x| x >= 2.0),
                false,
            );
        }
        let half = match (r.test.measured[k].error, d.confident_half[k].error) {
            (Some(all), Some(h)) if h > 0.0 => Some(all / h),
            _ => None,
        };
        c.push(
            format!("{comp}/confidence/confident-half/{name}"),
            format!("{comp} {name}: all chips' error over the most confident half's"),
            "≥ 1.5×".into(),
            half,
            half.is_some_and(|x| x >= 1.5),
            false,
        );
    }
}

/// Against the simulator's truth on every chip in range: friction at least twice better
/// than the training mean (labels exist only where the wheels slipped; the truth covers the
/// ground that did not).
fn check_truth(r: &ProtocolRow, comp: &str, c: &mut Checks) {
    let Some(t) = &r.test.truth else { return };
    let f = &t[2];
    let ratio = match (f.error, f.baseline) {
        (Some(e), Some(b)) if e > 0.0 => Some(b / e),
        _ => None,
    };
    c.push(
        format!("{comp}/fcm/friction/truth-vs-baseline"),
        format!("{comp} friction against the truth, fcm: times better than the training mean"),
        "≥ 2×".into(),
        ratio,
        ratio.is_some_and(|r| r >= 2.0),
        false,
    );
}

/// The online agent's targets on new-world companions: over the whole drive, and resistance
/// over its first 30 s.
fn check_online(report: &ProtocolReport, c: &mut Checks) {
    let names = NAMES;
    if let (Some(o), Companion::NewWorld) = (&report.online, report.companion) {
        let limits = [0.12, 0.15, 0.10];
        for k in 0..3 {
            c.push(
                format!("online/{}", names[k]),
                format!("online on new-world companions, {}", names[k]),
                format!("≤ {:.0} %", 100.0 * limits[k]),
                o.all[k].error,
                o.all[k].error.is_some_and(|e| e <= limits[k]),
                true,
            );
        }
        let first = o.first[1][0].error;
        c.push(
            "online/resistance/first-30s".into(),
            "online on new-world companions, resistance over the first 30 s".into(),
            "≤ 20 %".into(),
            first,
            first.is_some_and(|e| e <= 0.20),
            true,
        );
    }
}

/// Kinds absent from training: unknown in their first 10 s (offline), and unknown or
/// disputed in the first 10 s after the wheels first crossed them (online).
fn check_unseen(report: &ProtocolReport, comp: &str, c: &mut Checks) {
    if let Some(u) = &report.online_unseen {
        push_unseen(
            c,
            &format!("{comp}/unseen-online"),
            "online: unknown or disputed in the first 10 s after the wheels first crossed it",
            &u.unknown_after_crossing,
        );
    }
    if let Some(u) = &report.unseen {
        push_unseen(
            c,
            &format!("{comp}/unseen"),
            "unknown in its first 10 s",
            &u.decomposition.unknown_first_by_kind,
        );
    }
}

/// One check per kind absent from training: its share of chips called unknown (≥ 90 %), from
/// `(unknown, chips)` by kind.
fn push_unseen(
    c: &mut Checks,
    key: &str,
    what: &str,
    by_kind: &std::collections::BTreeMap<String, (u64, u64)>,
) {
    for kind in unseen_kinds().iter().filter(|k| **k != TerrainKind::Grass) {
        let share = by_kind
            .get(kind.name())
            .map(|(a, b)| *a as f64 / (*b).max(1) as f64);
        c.push(
            format!("{key}/{}", kind.name()),
            format!("{} (absent from training), {what}", kind.name()),
            "≥ 90 %".into(),
            share,
            share.is_some_and(|s| s >= 0.9),
            false,
        );
    }
}

/// The checks as a table: MET or MISSED for each target, and REGRESSED where a figure is
/// worse than its floor.
pub fn render_checks(checks: &[TargetCheck]) -> String {
    let mut s = String::from(
        "| target | required | measured | regression floor | |\n|---|---|---|---|---|\n",
    );
    for c in checks {
        let ratio = c.target.contains('×');
        let show = |v: Option<f64>| match v {
            Some(v) if ratio => format!("{v:.2}×"),
            Some(v) => format!("{:.1} %", 100.0 * v),
            None => "–".into(),
        };
        let (m, f) = (show(c.measured), show(c.floor));
        let verdict = if c.regressed {
            "REGRESSED (below its floor)"
        } else if c.met {
            "MET"
        } else {
            "MISSED"
        };
        s.push_str(&format!(
            "| {} | {} | {m} | {f} | {verdict} |\n",
            c.what, c.target
        ));
    }
    s
}
