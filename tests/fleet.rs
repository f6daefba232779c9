//! A fleet's map and reduce: banks merged from one partial bank per drive against the bank
//! `replay` builds from the same drives on one machine, scored on a held-out companion drive
//! (same site, another route).

mod common;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use terramem::bank::partial::{read_partial, write_partial};
use terramem::bank::ExemplarBank;
use terramem::eval::run::{evaluate_drive, EvalParams};
use terramem::pipeline::merge::{bank_from_partial, merge_inputs, MergeInput};
use terramem::pipeline::replay::{replay, replay_partial, ReplayParams};
use terramem::truth::world::{TerrainKind, World};

const SITE: u64 = 4100;

fn drives(dir: &Path, n: u64) -> Vec<String> {
    (1..=n)
        .map(|seed| {
            let mut p = common::small(20.0, seed);
            p.world = Some(World::generate(SITE, &TerrainKind::ALL, 150.0));
            p.texture_seed = Some(SITE);
            let (log, _) = common::drive(dir, &format!("drive-{seed:02}"), p);
            log.display().to_string()
        })
        .collect()
}

fn params(max_chips: usize) -> ReplayParams {
    ReplayParams {
        clusters: 60,
        max_chips,
        ..ReplayParams::default()
    }
}

/// Mean contract error (resistance, roughness, friction) of `bank` on `log`.
fn score(bank: &ExemplarBank, log: &str) -> [f64; 3] {
    let eval = EvalParams {
        every: 2,
        ..EvalParams::default()
    };
    let s = evaluate_drive(
        bank,
        log,
        &eval,
        &AtomicBool::new(false),
        &mut |_| Ok(()),
        &mut |_| {},
    )
    .expect("eval");
    s.measured.map(|m| m.error.expect("scored chips"))
}

/// One partial per drive, as a fleet's map tasks write them.
fn map(dir: &Path, logs: &[String], p: &ReplayParams) -> Vec<PathBuf> {
    logs.iter()
        .enumerate()
        .map(|(i, log)| {
            let (part, _) = replay_partial(
                std::slice::from_ref(log),
                p,
                &AtomicBool::new(false),
                &mut |_, _| {},
            )
            .expect("replay --partial");
            let out = dir.join(format!("part-{i}.tmpart"));
            write_partial(&part.expect("not stopped"), &out).expect("write");
            out
        })
        .collect()
}

/// A tree reduce of fan-in 3 (inner merges written as partials), then the bank.
fn reduce(dir: &Path, parts: &[PathBuf], p: &ReplayParams) -> ExemplarBank {
    let stop = AtomicBool::new(false);
    let mut level: Vec<PathBuf> = parts.to_vec();
    let mut round = 0;
    while level.len() > 1 {
        level = level
            .chunks(3)
            .enumerate()
            .map(|(k, group)| {
                let inputs: Vec<MergeInput> = group.iter().map(|g| MergeInput::of(g)).collect();
                let merged =
                    merge_inputs(&inputs, None, p.seed, &stop, &mut |_| {}).expect("merge");
                let out = dir.join(format!("reduce-{round}-{k}.tmpart"));
                write_partial(&merged, &out).expect("write");
                out
            })
            .collect();
        round += 1;
    }
    let last = read_partial(&level[0]).expect("read");
    let (bank, _) = bank_from_partial(last, p).expect("build").expect("chips");
    bank
}

fn replay_bank(dir: &Path, logs: &[String], p: &ReplayParams) -> ExemplarBank {
    let (bank, _) = replay(
        logs,
        &dir.join("replayed"),
        p,
        &AtomicBool::new(false),
        &mut |_, _| {},
    )
    .expect("replay");
    bank.expect("bank")
}

/// N = 1, 3 and 8 drives: while the sample holds every chip the merged bank is the replay
/// bank (the same chips in the same order), so it scores the same to the last digit; the
/// issue's bound is 1 point. Then the sampled case.
#[test]
fn merged_banks_score_as_replay_does() {
    let dir = tempfile::tempdir().unwrap();
    let mut logs = drives(dir.path(), 9);
    let companion = logs.pop().expect("nine drives");
    exact_while_everything_fits(dir.path(), &logs, &companion);
    near_when_sampled(dir.path(), &logs, &companion);
    a_bank_joins_as_exemplars(dir.path(), &logs, &companion);
}

fn exact_while_everything_fits(dir: &Path, logs: &[String], companion: &str) {
    let p = params(40_000);
    for n in [1usize, 3, 8] {
        let sub = dir.join(format!("n{n}"));
        std::fs::create_dir_all(&sub).unwrap();
        let parts = map(&sub, &logs[..n], &p);
        let merged = reduce(&sub, &parts, &p);
        let replayed = replay_bank(&sub, &logs[..n], &p);
        let (m, r) = (score(&merged, companion), score(&replayed, companion));
        println!("N = {n}: merged {m:.4?}, replay {r:.4?}");
        for k in 0..3 {
            assert!(
                (m[k] - r[k]).abs() <= 0.01,
                "N = {n}, VTI {k}: {m:?} vs {r:?}"
            );
            assert!(
                (m[k] - r[k]).abs() < 1e-9,
                "N = {n}, VTI {k}: {m:?} vs {r:?}"
            );
        }
    }
}

/// When the drives hold more chips than the sample, the merged sample is a weighted one of
/// all the drives' chips (each kept chip standing for the chips dropped), and the bank still
/// scores within a point or two of replay's own reservoir sample of the same size.
fn near_when_sampled(dir: &Path, logs: &[String], companion: &str) {
    let dir = dir.join("sampled");
    std::fs::create_dir_all(&dir).unwrap();
    let p = params(2_500);
    let parts = map(&dir, logs, &p);
    let merged = reduce(&dir, &parts, &p);
    let replayed = replay_bank(&dir, logs, &p);
    let (m, r) = (score(&merged, companion), score(&replayed, companion));
    println!("8 drives, 2,500-chip sample: merged {m:.4?}, replay {r:.4?}");
    let n: u64 = merged.exemplars().iter().map(|e| e.n_chips).sum();
    let seen: usize = merged.provenance().iter().map(|p| p.n_chips).sum();
    assert!((n as f64 / seen as f64 - 1.0).abs() < 0.05, "{n} of {seen}");
    for k in 0..3 {
        // regression floor: measured 0.8, 0.2 and 0.2 points apart (resistance, roughness,
        // friction)
        assert!((m[k] - r[k]).abs() <= 0.02, "VTI {k}: {m:?} vs {r:?}");
    }
}

/// A bank a robot learnt (saved as `run` saves it) folds into the fleet's: its exemplars join
/// the partials' chips, each weighted by the chips it stands for.
fn a_bank_joins_as_exemplars(dir: &Path, logs: &[String], companion: &str) {
    let dir = dir.join("bank-in");
    std::fs::create_dir_all(&dir).unwrap();
    let p = params(40_000);
    let robot_bank = dir.join("robot-bank");
    let learnt = replay_bank(&dir, &logs[4..], &p);
    terramem::bank::save_bank(&learnt, &robot_bank).unwrap();
    let parts = map(&dir, &logs[..4], &p);
    let mut inputs: Vec<MergeInput> = parts.iter().map(|g| MergeInput::of(g)).collect();
    inputs.push(MergeInput::of(&robot_bank));
    assert!(matches!(inputs[4], MergeInput::Bank(_)));
    let stop = AtomicBool::new(false);
    let merged = merge_inputs(&inputs, None, p.seed, &stop, &mut |_| {}).expect("merge");
    assert_eq!(merged.header.banks.len(), 1);
    let bank_chips: u64 = learnt.exemplars().iter().map(|e| e.n_chips.max(1)).sum();
    assert_eq!(merged.header.banks[0].chips, bank_chips);
    let (with_bank, _) = bank_from_partial(merged, &p)
        .expect("build")
        .expect("chips");
    let parts_only = reduce(&dir, &parts, &p);
    let all = replay_bank(&dir.join("all"), logs, &p);
    let (w, o, a) = (
        score(&with_bank, companion),
        score(&parts_only, companion),
        score(&all, companion),
    );
    println!("4 drives + a bank of 4: {w:.4?}; the 4 drives alone {o:.4?}; all 8 replayed {a:.4?}");
    let n: u64 = with_bank.exemplars().iter().map(|e| e.n_chips).sum();
    let seen: u64 = with_bank
        .provenance()
        .iter()
        .map(|p| p.n_chips as u64)
        .sum();
    assert!((n as f64 / seen as f64 - 1.0).abs() < 0.05, "{n} of {seen}");
    assert!(with_bank
        .provenance()
        .iter()
        .any(|p| p.log.ends_with("robot-bank")));
}
