//! `terramem run`: the online agent on short simulated drives (320×240).
//!
//! * equivalence: with learning off, the agent's JSON Lines equal `eval`'s, line for line;
//! * kill: SIGKILL of the real binary after its first checkpoint leaves a loadable bank;
//! * cold start: from a folder that does not exist, a bank is learnt;
//! * learning helps: a bank learnt over a whole drive beats one learnt over its first part
//!   on a held-out drive;
//! * bounds: exemplars ≤ max_exemplars and pending chips ≤ max_pending at every step; a
//!   starved learner drops learning work, never a frame.

mod common;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::OnceLock;
use terramem::agent::checkpoint::load_checkpoint;
use terramem::agent::drive::{drive_agent, Observer};
use terramem::agent::run::{run, RunParams};
use terramem::agent::{Agent, AgentError, AgentParams, FrameOutcome, Refit};
use terramem::bank::ExemplarBank;
use terramem::eval::run::{evaluate_drive, DriveScore, EvalParams};
use terramem::log::{Drive, DriveOptions};

struct Fixture {
    _dir: tempfile::TempDir,
    dir: PathBuf,
    /// 30 s drive.
    a: String,
    /// The first 12 s of the same drive.
    a_part: String,
    /// A companion drive (other seed: other world and route, same terrain kinds).
    b: String,
    /// A bank replayed from `a_part` (10 clusters).
    bank: PathBuf,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().to_path_buf();
        let (a, _) = common::drive(&path, "a", common::small(30.0, 11));
        let (a_part, _) = common::drive(&path, "a_part", common::small(12.0, 11));
        let (b, _) = common::drive(&path, "b", common::small(20.0, 12));
        let bank = common::bank(&path, "bank-part", &[&a_part], 10);
        Fixture {
            dir: path,
            a: a.display().to_string(),
            a_part: a_part.display().to_string(),
            b: b.display().to_string(),
            bank,
            _dir: dir,
        }
    })
}

fn run_params(log: &str, bank: &Path) -> RunParams {
    RunParams {
        log: log.to_string(),
        robot: None,
        follow: false,
        bank: bank.to_path_buf(),
        out_bank: None,
        checkpoint_every_s: 30.0,
        predictions: None,
        out_mcap: None,
        outputs: Default::default(),
        agent: AgentParams::default(),
    }
}

fn mean_error(s: &DriveScore) -> f64 {
    let errs: Vec<f64> = s.measured.iter().filter_map(|m| m.error).collect();
    assert!(!errs.is_empty(), "nothing scored on {}", s.log);
    errs.iter().sum::<f64>() / errs.len() as f64
}

fn eval(bank: &ExemplarBank, log: &str) -> DriveScore {
    let params = EvalParams {
        threads: 1,
        ..EvalParams::default()
    };
    let stop = AtomicBool::new(false);
    evaluate_drive(bank, log, &params, &stop, &mut |_| Ok(()), &mut |_| {}).expect("eval")
}

#[test]
fn learning_off_predicts_exactly_as_eval() {
    let f = fixture();
    let bank = ExemplarBank::load(&f.bank).expect("load");
    // eval's path, one worker so frames are handled one by one in log order.
    let mut eval_lines = Vec::new();
    let params = EvalParams {
        threads: 1,
        ..EvalParams::default()
    };
    let stop = AtomicBool::new(false);
    evaluate_drive(
        &bank,
        &f.a,
        &params,
        &stop,
        &mut |p| {
            eval_lines.push(serde_json::to_string(p).expect("json"));
            Ok(())
        },
        &mut |_| {},
    )
    .expect("eval");
    let out = f.dir.join("equiv.jsonl");
    let mcap = f.dir.join("equiv.mcap");
    let mut p = run_params(&f.a, &f.bank);
    p.agent.learn = false;
    p.predictions = Some(out.clone());
    p.out_mcap = Some(mcap.clone());
    let summary = run(&p, &stop, &mut |_, _| {}).expect("run");
    let text = std::fs::read_to_string(&out).expect("read predictions");
    let run_lines: Vec<&str> = text.lines().collect();
    assert!(eval_lines.len() > 100, "only {} frames", eval_lines.len());
    assert_eq!(run_lines.len(), eval_lines.len());
    for (i, (a, b)) in run_lines.iter().zip(&eval_lines).enumerate() {
        assert_eq!(a, b, "frame {i} differs");
    }
    // Frozen: no learning, no checkpoint, the bank on disk untouched, and no diagnosis of
    // labels that were never asked for.
    assert!(!summary.learned);
    assert_eq!(summary.no_labels, None);
    assert_eq!(summary.agent.labels_learned, 0);
    assert_eq!(summary.checkpoints, 0);
    assert_eq!(ExemplarBank::load(&f.bank).expect("load"), bank);
    // The MCAP holds 1 JSON message per frame, 3 JPEG overlays every 3rd frame, and per
    // frame 3 grids (the terrain map's window around the vehicle) and the costmap that
    // blends them.
    let bytes = std::fs::read(&mcap).expect("mcap");
    let n = eval_lines.len();
    let mut per_topic = std::collections::BTreeMap::<String, usize>::new();
    let mut grids = 0;
    let mut by_stamp = std::collections::BTreeMap::<(u64, String), Vec<i8>>::new();
    for m in mcap::MessageStream::new(&bytes).expect("stream") {
        let m = m.expect("message");
        *per_topic.entry(m.channel.topic.clone()).or_default() += 1;
        if m.channel.topic == "/terramem/grid/resistance" {
            let g = terramem::log::msg::OccupancyGrid::decode(&m.data).expect("grid");
            let map = terramem::predict::fusion::MapParams::default();
            let side = (map.size_m / map.cell_m).round() as usize;
            assert_eq!(g.data.len(), side * side);
            assert_eq!(g.info.resolution as f64, map.cell_m);
            assert_eq!(g.header.frame_id, "odom");
            assert!(g.data.iter().all(|&v| v == -1 || (0..=100).contains(&v)));
            grids += usize::from(g.data.iter().any(|&v| v >= 0));
        }
        if m.channel.topic.starts_with("/terramem/grid/") || m.channel.topic == "/terramem/costmap"
        {
            let g = terramem::log::msg::OccupancyGrid::decode(&m.data).expect("grid");
            by_stamp.insert((m.log_time, m.channel.topic.clone()), g.data);
        }
        if m.channel.topic.starts_with("/terramem/overlay/") {
            let c = terramem::log::msg::CompressedImage::decode(&m.data).expect("overlay");
            assert_eq!(c.format, "jpeg");
            let img = image::load_from_memory(c.data).expect("a JPEG");
            assert_eq!((img.width(), img.height()), (320, 240));
        }
        if m.channel.topic == "/terramem/predictions" {
            let text = terramem::log::msg::StringMsg::decode(&m.data).expect("string");
            let p: serde_json::Value = serde_json::from_str(&text.data).expect("json");
            assert!(p["chips"].is_array());
        }
    }
    // the costmap, against the three grids blended by hand: equal weights, 0..99, unknown
    // only where all three are
    let stamps: std::collections::BTreeSet<u64> = by_stamp.keys().map(|(t, _)| *t).collect();
    let mut cells = 0;
    for t in &stamps {
        let get = |topic: &str| by_stamp.get(&(*t, topic.to_string()));
        let (Some(cost), Some(r), Some(g), Some(f)) = (
            get("/terramem/costmap"),
            get("/terramem/grid/resistance"),
            get("/terramem/grid/roughness"),
            get("/terramem/grid/friction"),
        ) else {
            continue;
        };
        for i in 0..cost.len() {
            let known: Vec<f64> = [r[i], g[i], f[i]]
                .iter()
                .filter(|&&v| v >= 0)
                .map(|&v| f64::from(v) / 100.0)
                .collect();
            if known.is_empty() {
                assert_eq!(cost[i], -1);
            } else {
                let want = 99.0 * known.iter().sum::<f64>() / known.len() as f64;
                assert!(
                    (f64::from(cost[i]) - want).abs() <= 1.5,
                    "cost {} for {want}",
                    cost[i]
                );
                cells += 1;
            }
        }
    }
    assert!(cells > 1000, "{cells} costmap cells compared");
    for k in ["resistance", "roughness", "friction"] {
        assert_eq!(
            per_topic[&format!("/terramem/overlay/{k}/compressed")],
            n.div_ceil(3)
        );
        let g = per_topic[&format!("/terramem/grid/{k}")];
        assert!(g <= n && g + 5 >= n, "{g} grids for {n} frames");
    }
    assert_eq!(per_topic["/terramem/predictions"], n);
    assert!(
        grids > eval_lines.len() / 2,
        "{grids} grids with a known cell"
    );
}

/// `terramem run --learn off` predicts, says that it did not learn, warns of nothing and
/// exits 0.
#[test]
fn a_frozen_run_exits_0_without_a_label_warning() {
    let f = fixture();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_terramem"))
        .args(["run", &f.a, "--learn", "off", "--bank"])
        .arg(&f.bank)
        .output()
        .expect("run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {err}", out.status);
    assert!(err.contains("learning off"), "{err}");
    assert!(
        !err.contains("warning") && !err.contains("no chip"),
        "{err}"
    );
}

/// With `--refit sync` a run is the same every time: statistics, online errors and the bank.
#[test]
fn sync_refits_repeat_exactly() {
    let f = fixture();
    let runs: Vec<_> = (0..2)
        .map(|i| {
            let mut p = run_params(&f.a, &f.bank);
            p.agent.refit = Refit::Sync;
            p.agent.refit_every_s = 5.0;
            let out = f.dir.join(format!("sync-{i}"));
            p.out_bank = Some(out.clone());
            let s = run(&p, &AtomicBool::new(false), &mut |_, _| {}).expect("run");
            (s.agent, ExemplarBank::load(&out).expect("load"))
        })
        .collect();
    assert!(runs[0].0.refits >= 2, "{:?}", runs[0].0);
    assert_eq!(runs[0].0, runs[1].0, "statistics differ");
    assert_eq!(runs[0].1, runs[1].1, "banks differ");
}

/// The real binary running `terramem run -` on the fixture's bank, checkpointing every second
/// of log time into `out_bank`; the caller feeds the drive on its stdin.
fn spawn_run_from_stdin(
    f: &Fixture,
    out_bank: &Path,
    stderr: std::process::Stdio,
) -> std::process::Child {
    use std::process::{Command, Stdio};
    Command::new(env!("CARGO_BIN_EXE_terramem"))
        .args(["run", "-", "--bank"])
        .arg(&f.bank)
        .arg("--out-bank")
        .arg(out_bank)
        .args(["--checkpoint-every", "1"])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .expect("spawn")
}

#[test]
fn kill_after_first_checkpoint_leaves_a_loadable_bank() {
    use std::io::Write;
    use std::process::Stdio;
    let f = fixture();
    let out_bank = f.dir.join("killed-bank");
    let bytes = std::fs::read(&f.a).expect("read drive");
    let mut child = spawn_run_from_stdin(f, &out_bank, Stdio::null());
    // Feed the first 70 % of the drive and keep the pipe open: the run cannot end by itself.
    let mut stdin = child.stdin.take().expect("stdin");
    stdin
        .write_all(&bytes[..bytes.len() * 7 / 10])
        .expect("feed");
    stdin.flush().expect("flush");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while !out_bank.join("bank.json").exists() {
        assert!(
            std::time::Instant::now() < deadline,
            "no checkpoint within 120 s"
        );
        assert!(
            child.try_wait().expect("wait").is_none(),
            "run ended before it was killed"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().expect("SIGKILL");
    child.wait().expect("reap");
    drop(stdin);
    let bank = load_checkpoint(&out_bank)
        .expect("load")
        .expect("a checkpoint");
    let start = ExemplarBank::load(&f.bank).expect("load");
    assert!(!bank.exemplars().is_empty());
    assert_eq!(bank.n_features(), start.n_features());
    // The checkpoint holds learnt tags: more chips behind the exemplars than at the start.
    let chips = |b: &ExemplarBank| b.exemplars().iter().map(|e| e.n_chips).sum::<u64>();
    assert!(chips(&bank) > chips(&start));
}

#[test]
fn cold_start_learns_a_bank() {
    let f = fixture();
    let dir = f.dir.join("cold-bank");
    assert!(!dir.exists());
    let preds = f.dir.join("cold.jsonl");
    let mut p = run_params(&f.a, &dir);
    p.predictions = Some(preds.clone());
    let stop = AtomicBool::new(false);
    let s = run(&p, &stop, &mut |_, _| {}).expect("run");
    assert!(s.started_cold);
    assert!(s.agent.labels_learned > 0);
    assert!(s.agent.exemplars > 0);
    assert!(s.agent.bank_built_ns.is_some(), "{:?}", s.agent);
    assert!(s.checkpoints >= 1);
    let bank = ExemplarBank::load(&dir).expect("learnt bank");
    assert_eq!(bank.exemplars().len(), s.agent.exemplars);
    assert!(bank.exemplars().len() <= 200);
    // Before the first bank: null values and unknown chips; after it, values.
    let text = std::fs::read_to_string(&preds).expect("predictions");
    let frames: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    assert_eq!(frames.len() as u64, s.frames);
    let first = &frames[0]["chips"][0];
    assert!(first["resistance"].is_null() && first["known"] == false);
    let last = frames.last().expect("frames");
    assert!(last["chips"]
        .as_array()
        .expect("chips")
        .iter()
        .any(|c| !c["roughness"].is_null()));
}

#[test]
fn learning_over_the_whole_drive_beats_its_first_part() {
    let f = fixture();
    let stop = AtomicBool::new(false);
    let learn = |log: &str, name: &str| {
        let dir = f.dir.join(name);
        let mut p = run_params(log, &dir);
        p.agent.refit = Refit::Sync;
        run(&p, &stop, &mut |_, _| {}).expect("run");
        ExemplarBank::load(&dir).expect("bank")
    };
    let part = learn(&f.a_part, "learn-part");
    let whole = learn(&f.a, "learn-whole");
    let (e_part, e_whole) = (
        mean_error(&eval(&part, &f.b)),
        mean_error(&eval(&whole, &f.b)),
    );
    eprintln!("held-out error: first part {e_part:.3}, whole drive {e_whole:.3}");
    assert!(
        e_whole < e_part,
        "whole {e_whole:.3} is not better than part {e_part:.3}"
    );
}

#[test]
fn bank_and_pending_chips_stay_bounded() {
    let f = fixture();
    let bank = ExemplarBank::load(&f.bank).expect("load");
    let mut drive = Drive::open(&f.a, &DriveOptions::default()).expect("open");
    let mut params = AgentParams {
        refit: Refit::Sync,
        max_exemplars: 12,
        refit_every_s: 5.0,
        promote_count: 2,
        ..AgentParams::default()
    };
    params.labels.max_pending = 300;
    let mut agent = Agent::new(Some(bank), drive.robot(), params).expect("agent");
    /// Counts frames and checks the bounds after every step.
    struct Bounds(u64);
    impl Observer for Bounds {
        fn frame(&mut self, _: &Agent, _: &FrameOutcome, _: f64) -> Result<(), AgentError> {
            self.0 += 1;
            Ok(())
        }
        fn stepped(&mut self, agent: &Agent) -> Result<(), AgentError> {
            assert!(agent.pending() <= 300, "pending {}", agent.pending());
            let n = agent.bank().map_or(0, |b| b.exemplars().len());
            assert!(n <= 12, "{n} exemplars");
            Ok(())
        }
    }
    let mut bounds = Bounds(0);
    drive_agent(&mut agent, &mut drive, &mut bounds, &AtomicBool::new(false)).expect("drive");
    agent.finish();
    let frames = bounds.0;
    let s = agent.stats();
    assert_eq!(s.frames, frames);
    assert!(s.max_pending <= 300 && s.max_pending > 0);
    assert!(agent.label_stats().chips_dropped_full > 0);
    assert!(s.labels_learned > 0 && s.refits > 0, "{s:?}");
    assert!(agent.bank().expect("bank").exemplars().len() <= 12);
}

#[test]
fn a_starved_learner_drops_learning_not_frames() {
    let f = fixture();
    let bank = ExemplarBank::load(&f.bank).expect("load");
    let mut drive = Drive::open(&f.a_part, &DriveOptions::default()).expect("open");
    let params = AgentParams {
        learn_per_step: 1,
        learn_queue: 8,
        ..AgentParams::default()
    };
    let mut agent = Agent::new(Some(bank), drive.robot(), params).expect("agent");
    /// Counts frames and checks the learning queue's bound after every step.
    struct Queue(u64);
    impl Observer for Queue {
        fn frame(&mut self, agent: &Agent, _: &FrameOutcome, _: f64) -> Result<(), AgentError> {
            self.0 += 1;
            assert!(agent.queued() <= 8);
            Ok(())
        }
    }
    let mut queue = Queue(0);
    let stop = AtomicBool::new(false);
    let pass = drive_agent(&mut agent, &mut drive, &mut queue, &stop).expect("drive");
    let (frames, images) = (queue.0, pass.frames_seen);
    let s = agent.stats();
    assert_eq!(frames, images, "every frame is predicted");
    assert!(s.dropped_labels > 0, "{s:?}");
    assert_eq!(
        s.labels_received,
        s.labels_learned + s.dropped_labels + agent.queued() as u64
    );
}

#[test]
fn ctrl_c_checkpoints_and_exits_3() {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let f = fixture();
    let out_bank = f.dir.join("sigint-bank");
    let bytes = std::fs::read(&f.a).expect("read drive");
    let mut child = spawn_run_from_stdin(f, &out_bank, Stdio::piped());
    let mut stdin = child.stdin.take().expect("stdin");
    let half = bytes.len() / 2;
    stdin.write_all(&bytes[..half]).expect("feed");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while !out_bank.join("bank.json").exists() {
        assert!(std::time::Instant::now() < deadline, "no checkpoint");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let first = ExemplarBank::load(&out_bank).expect("first checkpoint");
    let st = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill -INT");
    assert!(st.success());
    // More input lets the blocked read return; the run then stops, saves and exits 3.
    let _ = stdin.write_all(&bytes[half..]);
    drop(stdin);
    let out = child.wait_with_output().expect("wait");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(err.contains("(interrupted)"), "{err}");
    let last = ExemplarBank::load(&out_bank).expect("final checkpoint");
    let chips = |b: &ExemplarBank| b.exemplars().iter().map(|e| e.n_chips).sum::<u64>();
    assert!(chips(&last) >= chips(&first));
}

#[test]
fn learning_curve_scores_the_growing_bank_against_the_offline_one() {
    let f = fixture();
    let eval = terramem::eval::run::EvalParams {
        every: 5,
        ..Default::default()
    };
    let curve = terramem::study::curve::learning_curve(
        &f.a,
        &f.b,
        10.0,
        &eval,
        &AtomicBool::new(false),
        &mut |_| {},
    )
    .expect("curve");
    // Marks at 10 s and 20 s, plus the end of the 30 s drive.
    assert!(curve.points.len() >= 3, "{:?}", curve.points.len());
    for w in curve.points.windows(2) {
        assert!(w[1].drive_s > w[0].drive_s);
        assert!(w[1].labels_learned >= w[0].labels_learned);
    }
    let last = curve.points.last().unwrap();
    let score = last.score.as_ref().expect("a bank by the end of the drive");
    assert!(score.measured[0].error.is_some() && score.measured[1].error.is_some());
    assert!(curve.offline.measured[0].error.is_some());
    assert!(curve.offline_exemplars > 0 && last.exemplars > 0);
}

#[test]
fn eval_breaks_the_truth_score_down_by_true_kind() {
    let f = fixture();
    let bank = ExemplarBank::load(&f.bank).expect("load");
    let s = eval(&bank, &f.b);
    let truth = s.truth.expect("the simulated drive carries truth");
    assert!(s.truth_by_kind.len() >= 2, "{:?}", s.truth_by_kind.keys());
    let truth_file = terramem::truth::Truth::beside(&f.b)
        .expect("truth")
        .expect("truth file");
    let world_kinds: Vec<&str> = truth_file
        .world
        .regions()
        .iter()
        .map(|r| r.kind.name())
        .collect();
    for k in 0..3 {
        // The kinds partition the scored chips: counts add up, and the total error is their
        // count-weighted mean.
        let n: u64 = s.truth_by_kind.values().map(|v| v[k].n).sum();
        assert_eq!(n, truth[k].n);
        let weighted: f64 = s
            .truth_by_kind
            .values()
            .filter_map(|v| v[k].error.map(|e| e * v[k].n as f64))
            .sum::<f64>()
            / n.max(1) as f64;
        assert!((weighted - truth[k].error.unwrap_or(0.0)).abs() < 1e-9);
    }
    for kind in s.truth_by_kind.keys() {
        assert!(
            world_kinds.contains(&kind.as_str()),
            "{kind} is not in the world"
        );
    }
}

/// Runs the agent (learning, refits in step) from `bank` over `log`, with disputes on or
/// off: its statistics and the chips it reported disputed.
fn run_agent(bank: ExemplarBank, log: &str, disputes: bool) -> (terramem::agent::AgentStats, u64) {
    let mut drive = Drive::open(log, &DriveOptions::default()).expect("open");
    let params = AgentParams {
        refit: Refit::Sync,
        log_name: log.to_string(),
        disputes,
        ..AgentParams::default()
    };
    let mut agent = Agent::new(Some(bank), drive.robot(), params).expect("agent");
    /// Counts the chips reported disputed.
    struct Disputed(u64);
    impl Observer for Disputed {
        fn frame(&mut self, _: &Agent, f: &FrameOutcome, _: f64) -> Result<(), AgentError> {
            for c in &f.prediction.chips {
                if c.reason == Some(terramem::predict::UnknownReason::Disputed) {
                    assert!(!c.known, "a disputed chip is reported unknown");
                    self.0 += 1;
                }
            }
            Ok(())
        }
    }
    let mut disputed = Disputed(0);
    drive_agent(
        &mut agent,
        &mut drive,
        &mut disputed,
        &AtomicBool::new(false),
    )
    .expect("drive");
    agent.finish();
    (agent.stats().clone(), disputed.0)
}

/// Exemplars whose tags the ground contradicts are disputed, re-tagged from the drive's
/// labels at once, and their chips reported unknown meanwhile: the drive's online error falls
/// below that of the same agent without disputes, which waits for the labels to outvote the
/// old tags. A bank whose tags fit the ground is seldom disputed.
#[test]
fn wrong_tags_are_disputed_and_relearnt_within_the_drive() {
    use terramem::vti::VtiKind;
    let f = fixture();
    // a bank of the drive itself: tags that fit the ground
    let clean =
        ExemplarBank::load(common::bank(&f.dir, "bank-a", &[Path::new(&f.a)], 40)).expect("bank");
    // the same bank with every resistance value behind every tag four times too high:
    // ground that looks as it did, and resists otherwise
    let mut wrong = clean.clone();
    for j in 0..wrong.exemplars().len() {
        let values: Vec<f64> = wrong.exemplars()[j].recent[0]
            .iter()
            .map(|&v| 4.0 * f64::from(v))
            .collect();
        wrong
            .retag(j, VtiKind::Resistance, &values, &[])
            .expect("retag");
    }
    let (st_clean, disputed_clean) = run_agent(clean, &f.a, true);
    let (st_on, disputed_on) = run_agent(wrong.clone(), &f.a, true);
    let (st_off, _) = run_agent(wrong, &f.a, false);
    let res = |s: &terramem::agent::AgentStats| s.online_error[0].expect("online resistance");
    eprintln!(
        "clean bank: {} disputes, {disputed_clean} chips disputed of {}, online resistance {:.3}; tags 4x too high: disputes on {} disputes, {} re-tags, {disputed_on} chips disputed, online resistance {:.3}; disputes off {:.3}",
        st_clean.disputes,
        st_clean.chips_predicted,
        res(&st_clean),
        st_on.disputes,
        st_on.retags,
        res(&st_on),
        res(&st_off),
    );
    assert_eq!(st_on.chips_disputed, disputed_on);
    assert!(st_on.disputes >= 10, "{}", st_on.disputes);
    assert!(st_on.retags >= st_on.disputes);
    assert!(disputed_on > 0);
    assert_eq!(st_off.disputes, 0);
    assert!(
        res(&st_on) < res(&st_off),
        "disputes on {:.3}, off {:.3}",
        res(&st_on),
        res(&st_off)
    );
    assert!(
        (disputed_clean as f64) <= 0.05 * st_clean.chips_predicted as f64,
        "{disputed_clean} of {}",
        st_clean.chips_predicted
    );
}
