//! `terramem paper`: the paper's protocol on simulated drives, with the project's targets.

use crate::cli::{parse_size, stop_flag};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;
use terramem::pipeline::replay::ReplayParams;
use terramem::predict::Learner;

#[derive(clap::Args, Debug)]
pub(super) struct PaperArgs {
    /// Work folder for the drives and banks.
    #[arg(long, default_value = "out/paper")]
    dir: PathBuf,
    #[arg(long)]
    textures: Option<PathBuf>,
    #[arg(long, value_delimiter = ',', default_value = "200")]
    clusters: Vec<usize>,
    /// Seconds per drive.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Frame size of the simulated drives (the paper's frames were 320x240).
    #[arg(long, value_parser = parse_size, default_value = "320x240")]
    size: (u32, u32),
    /// Chip features by name or preset (default: `default`; `paper` for the paper's five).
    #[arg(long, value_delimiter = ',')]
    features: Option<Vec<String>>,
    #[arg(long)]
    json: bool,
    /// Fail when a figure falls below its regression floor (the check CI runs); refused at
    /// settings the floors were not measured at (--seconds 20, 320x240, real photos, the
    /// default features and clusters). The targets' table (MET or MISSED) is printed always.
    #[arg(long)]
    check: bool,
    /// Plot the held-out FCM error against the cluster count to this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Where the test drives go: back over the training drive's site (the paper's
    /// companion runs), or over a new world of the same terrain kinds.
    #[arg(long, value_enum, default_value = "same-site")]
    companion: terramem::study::protocol::Companion,
    /// Also score a peer model on the same chips: scikit-learn's
    /// HistGradientBoostingRegressor, run by this Python (one with scikit-learn, e.g. from
    /// `pip install -r tests/interop/requirements.txt`) on `terramem chips` tables of the
    /// training and companion drives.
    #[arg(long)]
    peer: Option<PathBuf>,
    /// The peer's script.
    #[arg(long, default_value = "tests/interop/peer_hgb.py")]
    peer_script: PathBuf,
}

/// `terramem paper`.
pub(super) fn run(args: PaperArgs) -> Result<ExitCode> {
    let PaperArgs {
        dir,
        textures,
        clusters,
        seconds,
        size,
        features,
        json,
        check,
        plot,
        companion,
        peer,
        peer_script,
    } = args;
    let features = match features {
        Some(names) => Some(
            terramem::features::FeatureParams::default()
                .feature_names(&names)
                .check()
                .context("--features")?,
        ),
        None => None,
    };
    let p = terramem::study::protocol::ProtocolParams {
        seconds,
        width: size.0,
        height: size.1,
        textures,
        clusters,
        features,
        companion,
        ..Default::default()
    };
    if check {
        if let Err(why) = terramem::study::protocol::floors_for(&p) {
            anyhow::bail!("{why}");
        }
    }
    let peer = peer.map(|python| (python, peer_script));
    cmd_paper(&dir, &p, json, check, plot, peer)
}

/// The peer model on the protocol's drives: the chips of the training drives (every 5th
/// frame, as replay reads them) and of the companions (every frame, as eval scores them)
/// as CSV, then the script's figures.
fn run_peer(
    dir: &std::path::Path,
    p: &terramem::study::protocol::ProtocolParams,
    python: &std::path::Path,
    script: &std::path::Path,
) -> Result<terramem::study::protocol::PeerScore> {
    use terramem::study::protocol;
    let stop = stop_flag();
    let (train, test) = protocol::make_drives(dir, p, &stop).context("the protocol's drives")?;
    let out = dir.join("peer");
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let (train_csv, test_csv, json) = (
        out.join("train-chips.csv"),
        out.join("test-chips.csv"),
        out.join("peer.json"),
    );
    let every = |every| ReplayParams {
        every,
        ..ReplayParams::default()
    };
    let mut features = ReplayParams::default().features;
    if let Some(f) = &p.features {
        features = f.clone();
    }
    for (logs, csv, step) in [(&train, &train_csv, 5), (&test, &test_csv, 1)] {
        let params = ReplayParams {
            features: features.clone(),
            ..every(step)
        };
        let code = super::chips::cmd_chips(logs, &params, csv, false)?;
        if code != ExitCode::SUCCESS {
            anyhow::bail!("the peer's chips were not all written (stopped)");
        }
    }
    eprintln!(
        "peer: {} {} (scikit-learn's HistGradientBoostingRegressor)",
        python.display(),
        script.display()
    );
    let status = std::process::Command::new(python)
        .arg(script)
        .arg("--train-chips")
        .arg(&train_csv)
        .arg("--test-chips")
        .arg(&test_csv)
        .arg("--json")
        .arg(&json)
        .stdout(std::process::Stdio::null())
        .status()
        .with_context(|| {
            format!(
                "starting the peer {} {} (--peer names a Python with scikit-learn: pip install -r tests/interop/requirements.txt)",
                python.display(),
                script.display()
            )
        })?;
    if !status.success() {
        anyhow::bail!(
            "the peer {} failed ({status}); run it by hand to see why: {} {} --train-chips {} --test-chips {}",
            script.display(),
            python.display(),
            script.display(),
            train_csv.display(),
            test_csv.display()
        );
    }
    let text =
        std::fs::read_to_string(&json).with_context(|| format!("reading {}", json.display()))?;
    let doc: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", json.display()))?;
    let get = |v: &str, against: &str| {
        doc.pointer(&format!("/values/{v}/{against}/peer"))
            .and_then(serde_json::Value::as_f64)
    };
    let names = ["resistance", "roughness", "friction"];
    Ok(protocol::PeerScore {
        model: doc
            .get("model")
            .and_then(|m| m.as_str())
            .unwrap_or("peer")
            .to_string(),
        labels: names.map(|v| get(v, "labels")),
        truth: names.map(|v| get(v, "truth")),
    })
}

fn cmd_paper(
    dir: &std::path::Path,
    p: &terramem::study::protocol::ProtocolParams,
    json: bool,
    check: bool,
    plot: Option<PathBuf>,
    peer: Option<(PathBuf, PathBuf)>,
) -> Result<ExitCode> {
    use terramem::study::protocol;
    let stop = stop_flag();
    let started = std::time::Instant::now();
    eprintln!(
        "paper protocol in {} (drives are made once and reused)",
        dir.display()
    );
    let mut report = protocol::run(dir, p, &stop).context("running the paper's protocol")?;
    if let Some((python, script)) = &peer {
        report.peer = Some(run_peer(dir, p, python, script)?);
    }
    let checks = protocol::check(&report);
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({"report": report, "checks": checks}))?
        );
    } else {
        print!("{}", protocol::render_markdown(&report));
    }
    eprintln!("done in {:.0} s", started.elapsed().as_secs_f64());
    if let Some(path) = plot {
        let points: Vec<(usize, f64, f64)> = report
            .rows
            .iter()
            .filter(|r| r.learner == Learner::Fcm)
            .map(|r| {
                let e = |k: usize| r.test.measured[k].error.unwrap_or(f64::NAN);
                (r.clusters, e(0), e(1))
            })
            .collect();
        let img = terramem::viz::plot_error_by_clusters(&points).context("plotting")?;
        terramem::viz::save_png(&path, &img)
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("plot: {}", path.display());
    }
    if !json {
        // the targets, MET or MISSED, at any settings
        println!("\n{}", protocol::render_checks(&checks));
    }
    if check {
        let regressed: Vec<&str> = checks
            .iter()
            .filter(|c| c.regressed)
            .map(|c| c.what.as_str())
            .collect();
        if !regressed.is_empty() {
            anyhow::bail!(
                "{} figure(s) fell below their regression floor: {}",
                regressed.len(),
                regressed.join("; ")
            );
        }
        let missed = checks.iter().filter(|c| !c.met).count();
        eprintln!(
            "check: {} of {} targets met, {missed} missed, none below its regression floor",
            checks.len() - missed,
            checks.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}
