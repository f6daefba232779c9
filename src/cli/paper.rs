//! `terramem paper`: the paper's protocol on simulated drives, with the project's targets.

use super::*;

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
    /// Fail unless every held-out resistance and roughness error beats the training-mean
    /// baseline (the check CI runs).
    #[arg(long)]
    check: bool,
    /// Plot the held-out FCM error against the cluster count to this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Where the test drives go: back over the training drive's site (the paper's
    /// companion runs), or over a new world of the same terrain kinds.
    #[arg(long, value_enum, default_value = "same-site")]
    companion: terramem::study::protocol::Companion,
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
    cmd_paper(&dir, &p, json, check, plot)
}

fn cmd_paper(
    dir: &std::path::Path,
    p: &terramem::study::protocol::ProtocolParams,
    json: bool,
    check: bool,
    plot: Option<PathBuf>,
) -> Result<ExitCode> {
    use terramem::study::protocol;
    let stop = stop_flag();
    let started = std::time::Instant::now();
    eprintln!(
        "paper protocol in {} (drives are made once and reused)",
        dir.display()
    );
    let report = protocol::run(dir, p, &stop).context("running the paper's protocol")?;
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
    if check {
        println!("\n{}", protocol::render_checks(&checks));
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
