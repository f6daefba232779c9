//! `terramem demo`: the first minutes of a new user, on a fresh machine, in five steps:
//! simulate a training and a test drive (if `logs/` lacks them), replay the first into a
//! bank, run the online agent on the second (starting from a copy of that bank), evaluate the
//! offline bank on the second, and draw a few frames and the bank's contact sheet.

use super::{
    eval as eval_cmd, replay as replay_cmd, run as run_cmd, show as show_cmd,
    simulate as simulate_cmd,
};
use crate::cli::stop_flag;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use terramem::eval::run::{evaluate_drive, render_table, DriveScore, EvalParams};
use terramem::pipeline::replay::ReplayParams;
use terramem::sim::drive::SimParams;
use terramem::study::{FrameChoice, ShowParams};
use terramem::viz::SheetSort;

#[derive(clap::Args, Debug)]
pub(super) struct DemoArgs {
    /// Where the drives go.
    #[arg(long, default_value = "logs")]
    logs: PathBuf,
    /// Where the bank goes.
    #[arg(long, default_value = "exemplars/demo")]
    bank: PathBuf,
    /// Where predictions and pictures go.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Length of each simulated drive (s).
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Real terrain photos for the simulator (DIR/<kind>/*.png).
    #[arg(long)]
    textures: Option<PathBuf>,
}

/// `terramem demo`.
pub(super) fn run(args: DemoArgs) -> Result<ExitCode> {
    let DemoArgs {
        logs,
        bank,
        out,
        seconds,
        textures,
    } = args;
    demo(&logs, &bank, &out, seconds, textures)
}

/// Frames drawn by the demo's `show` step.
const SHOW_FRAMES: usize = 4;

/// The demo's site: a yard of five kinds whose grip and resistance differ (asphalt, grass,
/// sand, dirt and mud, snow and ice), 300 m across, from this world seed.
pub const DEMO_WORLD_SEED: u64 = 1;
pub const DEMO_KINDS: [terramem::truth::world::TerrainKind; 5] = {
    use terramem::truth::world::TerrainKind::*;
    [Asphalt, Grass, Sand, DirtMud, SnowIce]
};

/// Copies the files of a bank folder (and its subfolders) into `to`, replacing it.
fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    let _ = std::fs::remove_dir_all(to);
    std::fs::create_dir_all(to).with_context(|| format!("creating {}", to.display()))?;
    for entry in std::fs::read_dir(from).with_context(|| format!("reading {}", from.display()))? {
        let entry = entry?;
        let dst = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_dir(&entry.path(), &dst)?;
        } else {
            std::fs::copy(entry.path(), &dst)
                .with_context(|| format!("copying to {}", dst.display()))?;
        }
    }
    Ok(())
}

/// The demo's verdict: the offline bank (per frame and fused) and the online agent against
/// the training mean, each value, with the target of at least 2× better.
fn against_the_mean(offline: &DriveScore, online: &terramem::agent::AgentStats) -> String {
    let names = ["resistance", "roughness", "friction"];
    let pct = |x: Option<f64>| x.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v));
    let times = |e: Option<f64>, b: Option<f64>| match (e, b) {
        (Some(e), Some(b)) if e > 0.0 => {
            let r = b / e;
            format!("{r:.2}× ({})", if r >= 2.0 { "MET" } else { "MISSED" })
        }
        _ => "–".into(),
    };
    let mut s = String::from(
        "\nagainst the training mean (target: at least 2× better on every value):\n\n| | value | error | training mean | times better |\n|---|---|---|---|---|\n",
    );
    for (k, name) in names.iter().enumerate() {
        let m = &offline.measured[k];
        s.push_str(&format!(
            "| offline bank, per frame | {name} | {} | {} | {} |\n",
            pct(m.error),
            pct(m.baseline),
            times(m.error, m.baseline)
        ));
    }
    for (k, name) in names.iter().enumerate() {
        let f = &offline.fused[k];
        s.push_str(&format!(
            "| offline bank, fused | {name} | {} | {} | {} |\n",
            pct(f.error),
            pct(f.baseline),
            times(f.error, f.baseline)
        ));
    }
    for (k, name) in names.iter().enumerate() {
        let (e, b) = (online.online_error[k], online.online_baseline.error[k]);
        s.push_str(&format!(
            "| online agent, as it predicted | {name} | {} | {} | {} |\n",
            pct(e),
            pct(b),
            times(e, b)
        ));
    }
    s
}

fn demo(
    logs: &Path,
    bank: &Path,
    out: &Path,
    seconds: f64,
    textures: Option<PathBuf>,
) -> Result<ExitCode> {
    let started = std::time::Instant::now();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    std::fs::create_dir_all(logs).with_context(|| format!("creating {}", logs.display()))?;
    let train = logs.join("sample-train.mcap");
    let test = logs.join("sample-test.mcap");
    let train_s = train.display().to_string();
    let test_s = test.display().to_string();

    simulate_drives(&train, &test, seconds, &textures)?;

    offline_bank(&train_s, bank, out)?;

    // 3. Online on the test drive, learning, from a copy of the bank.
    let online = out.join("bank-online");
    copy_dir(bank, &online)?;
    let predictions = out.join("predictions.jsonl");
    eprintln!(
        "[3/5] running the agent on {test_s} (learning on, from {})",
        online.display()
    );
    let run_mcap = out.join("run.mcap");
    let run_params = terramem::agent::run::RunParams {
        log: test_s.clone(),
        robot: None,
        follow: false,
        bank: online.clone(),
        out_bank: None,
        checkpoint_every_s: 30.0,
        predictions: Some(predictions.clone()),
        out_mcap: Some(run_mcap.clone()),
        outputs: Default::default(),
        agent: terramem::agent::AgentParams::default(),
    };
    let curve = out.join("learning_curve.png");
    let (_, online_run) = run_cmd::cmd_run(&run_params, false, Some(&curve))?;
    if stop_flag().load(std::sync::atomic::Ordering::Relaxed) {
        anyhow::bail!("stopped during the online run");
    }

    let (scores, error_plot) = score_offline(bank, &test_s, out, seconds)?;

    // 5. Pictures.
    eprintln!("[5/5] drawing {SHOW_FRAMES} frames of {test_s} and the bank's contact sheet");
    let show_mcap = out.join("show.mcap");
    let show = ShowParams {
        frames: FrameChoice::Spread(SHOW_FRAMES),
        ..ShowParams::default()
    };
    show_cmd::cmd_show(
        bank,
        Some(&test_s),
        out,
        &show,
        Some(&show_mcap),
        SheetSort::Appearance,
    )?;
    show_cmd::cmd_show(bank, None, out, &show, None, SheetSort::Appearance)?;

    println!(
        "\nerror of the offline bank {} on {test_s}:",
        bank.display()
    );
    print!("{}", render_table(&scores));
    print!("{}", against_the_mean(&scores[0], &online_run.agent));
    print_where(out, &error_plot, &curve, &show_mcap, &predictions, &online);
    eprintln!("demo finished in {:.0} s", started.elapsed().as_secs_f64());
    Ok(ExitCode::SUCCESS)
}

/// Step 1: the two drives over the same site, on other routes, the second in dimmer light
/// (the paper's companion runs); a drive already in `logs/` is used as it is.
fn simulate_drives(
    train: &Path,
    test: &Path,
    seconds: f64,
    textures: &Option<PathBuf>,
) -> Result<()> {
    let world = terramem::truth::world::World::generate(DEMO_WORLD_SEED, &DEMO_KINDS, 150.0);
    for (i, (path, seed, lighting)) in [(train, 1u64, 1.0f32), (test, 2u64, 0.9)]
        .into_iter()
        .enumerate()
    {
        if path.exists() {
            eprintln!(
                "[1/5] using {} (delete it to simulate a new one)",
                path.display()
            );
            continue;
        }
        eprintln!(
            "[1/5] simulating {} ({} of 2, {seconds:.0} s of driving)",
            path.display(),
            i + 1
        );
        let params = SimParams {
            seconds,
            seed,
            textures: textures.clone(),
            world: Some(world.clone()),
            texture_seed: Some(DEMO_WORLD_SEED),
            lighting: Some(lighting),
            ..SimParams::default()
        };
        if simulate_cmd::cmd_simulate(&params, path)? != ExitCode::SUCCESS {
            // A shorter drive must not be reused by the next demo.
            let _ = std::fs::remove_file(path);
            let _ = std::fs::remove_file(terramem::truth::Truth::path_for(path));
            anyhow::bail!("simulation was stopped");
        }
    }
    Ok(())
}

/// Step 2: the offline bank, built beside the old one, which is replaced only once the new
/// one is saved.
fn offline_bank(train_s: &str, bank: &Path, out: &Path) -> Result<()> {
    eprintln!("[2/5] building the bank {} from {train_s}", bank.display());
    let fresh = out.join("bank-build");
    let _ = std::fs::remove_dir_all(&fresh);
    if replay_cmd::cmd_replay(&[train_s.to_string()], &fresh, &ReplayParams::default())?
        != ExitCode::SUCCESS
    {
        anyhow::bail!("replay was stopped; {} was left as it was", bank.display());
    }
    let built = terramem::bank::ExemplarBank::load(&fresh)
        .with_context(|| format!("loading {}", fresh.display()))?;
    terramem::bank::save_bank(&built, bank)
        .with_context(|| format!("saving the bank {}", bank.display()))?;
    let _ = std::fs::remove_dir_all(&fresh);
    Ok(())
}

/// Step 4: the offline bank scored on the test drive, and the error plot.
fn score_offline(
    bank: &Path,
    test_s: &str,
    out: &Path,
    seconds: f64,
) -> Result<(Vec<terramem::eval::run::DriveScore>, PathBuf)> {
    eprintln!("[4/5] scoring the bank {} on {test_s}", bank.display());
    let offline = terramem::bank::ExemplarBank::load(bank)
        .with_context(|| format!("loading the bank {}", bank.display()))?;
    let stop = stop_flag();
    let pb = ProgressBar::new(((seconds * 10.0) as u64).max(1));
    pb.set_style(
        ProgressStyle::with_template("      eval [{bar:30}] {percent:>3}% ({elapsed}, eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let score = evaluate_drive(
        &offline,
        test_s,
        &EvalParams::default(),
        &stop,
        &mut |_| Ok(()),
        &mut |s| pb.set_position((s * 10.0) as u64),
    )
    .with_context(|| format!("evaluating {test_s}"))?;
    pb.finish_and_clear();
    let scores = vec![score];
    let error_plot = out.join("errors.png");
    eval_cmd::save_eval_plot(&error_plot, &scores)?;
    Ok((scores, error_plot))
}

/// Where the demo's results are.
fn print_where(
    out: &Path,
    error_plot: &Path,
    curve: &Path,
    show_mcap: &Path,
    predictions: &Path,
    online: &Path,
) {
    eprintln!("\nresults in {}:", out.display());
    eprintln!("  frame panels:   {}/frame_*.png", out.display());
    eprintln!(
        "  bank pictures:  {0}/bank_sheet.png, {0}/vti_distribution.png, {0}/coverage.png",
        out.display()
    );
    eprintln!(
        "  error plot:     {}; learning curve: {}",
        error_plot.display(),
        curve.display()
    );
    eprintln!(
        "  for Foxglove:   {} (panels on {}); {}/run.mcap (the online run: overlays, grids, costmap)",
        show_mcap.display(),
        terramem::study::PANEL_TOPIC,
        out.display()
    );
    eprintln!(
        "  predictions:    {} (online run); learnt bank: {}",
        predictions.display(),
        online.display()
    );
}
