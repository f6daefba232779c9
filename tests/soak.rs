//! Soak of `terramem run` (issue #6): a long simulated drive (320×240, 15 Hz, procedural
//! textures unless `TERRAMEM_TEXTURES` is set) through the real binary, watched from outside:
//!
//! * resident memory (`VmRSS` from `/proc/PID/status`, sampled every 0.2–0.5 s) must not grow
//!   with drive length once warmed up: the peak over the last quarter of the drive is at most
//!   10 % above the peak over the warm-up window (minutes 5–10 of a 60-minute drive, or
//!   the second sixth of a shorter one);
//! * the bank stays within `--max-exemplars` in every checkpoint and at the end;
//! * every checkpoint is loadable: every 1–5 s of wall time the agent is paused (`SIGSTOP`),
//!   its bank folder (with any half-swapped `.NAME.old-*`/`.NAME.new-*` beside it) is copied,
//!   the agent resumed (`SIGCONT`), and the copy loaded with [`load_checkpoint`].
//!
//! Drive time is read from the agent's file position in the log (`/proc/PID/fdinfo`), which
//! grows in proportion to drive time (every second of the drive holds about the same bytes).
//!
//! The agent forgets wheel tracks older than `--label-history` (300 s by default), so its
//! memory must level off once that much drive is behind it.
//!
//! `soak_short` (3 minutes of drive, 30 s of label history; 25–35 s here, 10 s of it
//! simulating) runs with the other tests;
//! `soak_10_minutes` (60 s of label history) is CI's, `#[ignore]`d here;
//! `soak_60_minutes` is `#[ignore]`d: `cargo test --release --test soak -- --ignored
//! --nocapture` (8.5 minutes here, plus 2.5 minutes to simulate the 714 MB drive the first
//! time; `TERRAMEM_SOAK_MINUTES` changes its length). Both print
//! the RSS timeline. The drive goes to `target/tmp/soak-N/` and is reused by later runs
//! (`-procedural` or `-photos` in the folder name). Linux only (`/proc`).
#![cfg(target_os = "linux")]

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use terramem::agent::checkpoint::load_checkpoint;

const MAX_EXEMPLARS: usize = 200;

/// One sample of the running agent.
#[derive(Debug, Clone, Copy)]
struct Sample {
    wall_s: f64,
    drive_s: f64,
    rss_kib: u64,
}

fn rss_kib(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The agent's read position in `log` (bytes), from `/proc/PID/fdinfo`: the lowest over
/// the descriptors open on it (the reader may look at the summary at the end through another).
fn log_position(pid: u32, log: &Path) -> Option<u64> {
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?;
    fds.flatten()
        .filter(|fd| std::fs::read_link(fd.path()).ok().as_deref() == Some(log))
        .filter_map(|fd| {
            let name = fd.file_name();
            let info =
                std::fs::read_to_string(format!("/proc/{pid}/fdinfo/{}", name.to_str()?)).ok()?;
            let pos = info.lines().find(|l| l.starts_with("pos:"))?;
            pos.split_whitespace().nth(1)?.parse().ok()
        })
        .min()
}

fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .is_ok_and(|s| s.success());
    assert!(ok, "kill {sig} {pid}");
}

fn copy_dir(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for e in std::fs::read_dir(from)? {
        let e = e?;
        let dest = to.join(e.file_name());
        if e.file_type()?.is_dir() {
            copy_dir(&e.path(), &dest)?;
        } else {
            std::fs::copy(e.path(), dest)?;
        }
    }
    Ok(())
}

/// Copies the bank folder `bank` and any half-swapped folders of it beside it (the agent is
/// paused meanwhile) into `snap`, and returns the copied bank path.
fn snapshot(pid: u32, bank: &Path, snap: &Path) -> PathBuf {
    let _ = std::fs::remove_dir_all(snap);
    std::fs::create_dir_all(snap).expect("snapshot dir");
    let name = bank.file_name().expect("bank name").to_string_lossy();
    let parent = bank.parent().expect("bank parent");
    signal(pid, "-STOP");
    let copied = std::fs::read_dir(parent).map(|entries| {
        for e in entries.flatten() {
            let f = e.file_name().to_string_lossy().into_owned();
            let ours = f == name
                || f.starts_with(&format!(".{name}.old-"))
                || f.starts_with(&format!(".{name}.new-"));
            if ours {
                copy_dir(&e.path(), &snap.join(&f)).expect("copy bank");
            }
        }
    });
    signal(pid, "-CONT");
    copied.expect("list bank parent");
    snap.join(&*name)
}

/// The peak RSS over samples with drive time in [from_s, to_s].
fn peak(samples: &[Sample], from_s: f64, to_s: f64) -> u64 {
    samples
        .iter()
        .filter(|s| s.drive_s >= from_s && s.drive_s <= to_s)
        .map(|s| s.rss_kib)
        .max()
        .unwrap_or(0)
}

/// The least-squares slope of RSS (KiB) over drive time (s) for samples from `from_s` on.
fn slope(samples: &[Sample], from_s: f64) -> f64 {
    let pts: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.drive_s >= from_s)
        .map(|s| (s.drive_s, s.rss_kib as f64))
        .collect();
    let n = pts.len() as f64;
    if n < 2.0 {
        return 0.0;
    }
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// Drives `minutes` through `terramem run` (with `--label-history` when given) and checks.
fn soak(minutes: f64, label_history_s: Option<f64>) {
    let seconds = minutes * 60.0;
    let textures = if common::textures().is_some() {
        "photos"
    } else {
        "procedural"
    };
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("soak-{}-{textures}", seconds as u64));
    // Short drives are watched more closely (their run lasts seconds).
    let (sample_every, snapshot_every) = if seconds < 600.0 {
        (Duration::from_millis(200), Duration::from_secs(1))
    } else {
        (Duration::from_millis(500), Duration::from_secs(5))
    };
    std::fs::create_dir_all(&dir).expect("soak dir");
    let log = dir.join("drive.mcap");
    let t_sim = Instant::now();
    if !log.exists() || !dir.join("drive.truth.json").exists() {
        common::drive(&dir, "drive", common::small(seconds, 7));
    }
    let log = log.canonicalize().expect("log path");
    let log_bytes = std::fs::metadata(&log).expect("log size").len();
    eprintln!(
        "soak: {minutes} min drive {} ({:.0} MB), ready in {:.0} s",
        log.display(),
        log_bytes as f64 / 1e6,
        t_sim.elapsed().as_secs_f64()
    );
    let bank = dir.join("bank");
    let _ = std::fs::remove_dir_all(&bank);
    let summary_path = dir.join("summary.json");
    let t0 = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_terramem"))
        .arg("run")
        .arg(&log)
        .arg("--bank")
        .arg(&bank)
        .args(["--max-exemplars", &MAX_EXEMPLARS.to_string()])
        .args(["--checkpoint-every", "30", "--json"])
        .args(label_history_s.map_or(Vec::new(), |h| {
            vec!["--label-history".to_string(), h.to_string()]
        }))
        .stdout(std::fs::File::create(&summary_path).expect("summary file"))
        .stderr(std::fs::File::create(dir.join("run.stderr")).expect("stderr file"))
        .stdin(Stdio::null())
        .spawn()
        .expect("spawn terramem run");
    let pid = child.id();
    let mut samples: Vec<Sample> = Vec::new();
    let mut drive_s = 0.0f64;
    let mut checkpoints_loaded = 0u32;
    let mut largest_checkpoint = 0usize;
    let mut last_snap = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break status;
        }
        if let Some(pos) = log_position(pid, &log) {
            drive_s = drive_s.max(seconds * pos as f64 / log_bytes as f64);
        }
        if let Some(rss) = rss_kib(pid) {
            samples.push(Sample {
                wall_s: t0.elapsed().as_secs_f64(),
                drive_s,
                rss_kib: rss,
            });
        }
        if last_snap.elapsed() >= snapshot_every {
            last_snap = Instant::now();
            let copy = snapshot(pid, &bank, &dir.join("snapshot"));
            // Nothing before the first checkpoint; afterwards always a loadable bank.
            match load_checkpoint(&copy) {
                Ok(Some(b)) => {
                    checkpoints_loaded += 1;
                    largest_checkpoint = largest_checkpoint.max(b.exemplars().len());
                    assert!(
                        b.exemplars().len() <= MAX_EXEMPLARS,
                        "checkpoint at {drive_s:.0} s holds {} exemplars",
                        b.exemplars().len()
                    );
                }
                Ok(None) => assert!(
                    checkpoints_loaded == 0,
                    "the bank vanished at {drive_s:.0} s of drive"
                ),
                Err(e) => panic!("checkpoint at {drive_s:.0} s does not load: {e}"),
            }
        }
        std::thread::sleep(sample_every);
    };
    let wall_s = t0.elapsed().as_secs_f64();
    let stderr = std::fs::read_to_string(dir.join("run.stderr")).unwrap_or_default();
    assert!(status.success(), "run failed: {status}\n{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary_path).expect("summary"))
            .expect("summary json");
    let exemplars = summary["agent"]["exemplars"].as_u64().expect("exemplars");
    let final_bank = load_checkpoint(&bank).expect("final bank").expect("a bank");

    // The RSS timeline and the criteria.
    let mut report = String::new();
    let at = |t: f64| {
        samples
            .iter()
            .rfind(|s| s.drive_s <= t)
            .map_or(0, |s| s.rss_kib)
    };
    report.push_str(&format!(
        "soak: {minutes} min of drive in {wall_s:.0} s wall; label history {}; {} samples\n",
        label_history_s.map_or("300 s (default)".into(), |h| format!("{h} s")),
        samples.len()
    ));
    let marks: Vec<f64> = [
        0.5, 1.0, 2.0, 3.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 60.0,
    ]
    .into_iter()
    .map(|m| m * 60.0)
    .filter(|&t| t <= seconds)
    .collect();
    for t in marks {
        report.push_str(&format!(
            "  drive {:>5.1} min: RSS {:>7.1} MiB\n",
            t / 60.0,
            at(t) as f64 / 1024.0
        ));
    }
    let (w0, w1) = if seconds >= 3600.0 {
        (300.0, 600.0)
    } else {
        (seconds / 6.0, seconds / 3.0)
    };
    let warm = peak(&samples, w0, w1);
    let late = peak(&samples, 0.75 * seconds, seconds);
    let overall = samples.iter().map(|s| s.rss_kib).max().unwrap_or(0);
    report.push_str(&format!(
        "  peak RSS: warm-up window {:.0}-{:.0} s {:.1} MiB, last quarter {:.1} MiB ({:+.1} %), overall {:.1} MiB\n",
        w0,
        w1,
        warm as f64 / 1024.0,
        late as f64 / 1024.0,
        100.0 * (late as f64 / warm.max(1) as f64 - 1.0),
        overall as f64 / 1024.0
    ));
    report.push_str(&format!(
        "  RSS slope after the warm-up window: {:+.2} MiB per 10 min of drive\n",
        slope(&samples, w0) * 600.0 / 1024.0
    ));
    report.push_str(&format!(
        "  checkpoints: {} written (summary), {checkpoints_loaded} snapshots loaded (largest {largest_checkpoint} exemplars); final bank {} exemplars (summary {exemplars}), max {MAX_EXEMPLARS}\n",
        summary["checkpoints"],
        final_bank.exemplars().len()
    ));
    report.push_str(&format!(
        "  agent: frames {}, labels learned {}, refits {}, dropped {} labels / {} candidates / {} refits deferred / {} skipped, max pending {}\n",
        summary["agent"]["frames"],
        summary["agent"]["labels_learned"],
        summary["agent"]["refits"],
        summary["agent"]["dropped_labels"],
        summary["agent"]["dropped_candidates"],
        summary["agent"]["refits_deferred"],
        summary["agent"]["refits_skipped"],
        summary["agent"]["max_pending"],
    ));
    eprint!("{report}");
    let _ = std::fs::File::create(dir.join("report.txt")).and_then(|mut f| {
        f.write_all(report.as_bytes())?;
        for s in &samples {
            writeln!(f, "{:.1}\t{:.1}\t{}", s.wall_s, s.drive_s, s.rss_kib)?;
        }
        Ok(())
    });

    assert!(
        drive_s > 0.9 * seconds,
        "the drive position was not followed"
    );
    assert!(
        samples
            .iter()
            .filter(|s| s.drive_s >= w0 && s.drive_s <= w1)
            .count()
            >= 3,
        "too few samples in the warm-up window"
    );
    assert!(
        late as f64 <= 1.10 * warm as f64,
        "RSS grew with drive length: {warm} KiB at {w0}-{w1} s, {late} KiB in the last quarter"
    );
    assert!(exemplars as usize <= MAX_EXEMPLARS);
    assert!(final_bank.exemplars().len() <= MAX_EXEMPLARS);
    assert!(
        checkpoints_loaded >= 3,
        "only {checkpoints_loaded} checkpoints seen"
    );
    assert_eq!(summary["agent"]["learn_errors"].as_u64(), Some(0));
}

/// Three minutes of drive with 30 s of label history, so that the history is full by the
/// warm-up window (30–60 s) as the default 300 s is in the 60-minute soak.
#[test]
fn soak_short() {
    soak(3.0, Some(30.0));
}

/// Ten minutes of drive with 60 s of label history (full by the warm-up window, 100–200 s):
/// CI's soak, about two minutes of wall time.
#[test]
#[ignore = "10 minutes of drive, about 2 minutes of wall time: CI runs it (--ignored soak_10_minutes)"]
fn soak_10_minutes() {
    soak(10.0, Some(60.0));
}

#[test]
#[ignore = "60 minutes of drive, about 9 minutes of wall time: run with --ignored"]
fn soak_60_minutes() {
    let minutes = std::env::var("TERRAMEM_SOAK_MINUTES")
        .ok()
        .and_then(|m| m.parse().ok())
        .unwrap_or(60.0);
    soak(minutes, None);
}
