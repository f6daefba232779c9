//! `terramem chips`: every labelled chip's features and labels, as CSV.

use crate::cli::{progress_bar, stop_flag};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use terramem::pipeline::replay::ReplayParams;

#[derive(clap::Args, Debug)]
pub(super) struct ChipsArgs {
    /// MCAP files or rosbag2 folders.
    #[arg(required = true)]
    logs: Vec<String>,
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Output CSV file.
    #[arg(long)]
    out: PathBuf,
    /// Chip features by name (default: the default set).
    #[arg(long, value_delimiter = ',')]
    features: Option<Vec<String>>,
    /// Use every n-th camera frame.
    #[arg(long, default_value_t = 5)]
    every: u64,
    /// Compute features over the frame's whole region of interest, as prediction does
    /// (default: over the labelled chips only).
    #[arg(long)]
    whole_roi: bool,
}

/// `terramem chips`.
pub(super) fn run(args: ChipsArgs) -> Result<ExitCode> {
    let ChipsArgs {
        logs,
        robot,
        out,
        features,
        every,
        whole_roi,
    } = args;
    let mut params = ReplayParams {
        every,
        robot,
        ..ReplayParams::default()
    };
    if let Some(names) = features {
        params.features = terramem::features::FeatureParams::default()
            .feature_names(&names)
            .check()
            .context("--features")?;
    }
    cmd_chips(&logs, &params, &out, whole_roi)
}

/// `chips`: the labelled chips of `logs` as CSV.
pub(super) fn cmd_chips(
    logs: &[String],
    params: &ReplayParams,
    out: &std::path::Path,
    whole_roi: bool,
) -> Result<ExitCode> {
    use terramem::pipeline::replay::{gather, FeatureArea, Gather};
    let stop = stop_flag();
    let mut text = String::from(
        "log,frame,stamp_ns,x,y,range_m,cx,cy,resistance,roughness,friction,truth_kind,truth_state,truth_resistance,truth_roughness,truth_friction,truth_region,rgb_r,rgb_g,rgb_b",
    );
    for name in params.features.feature_names() {
        text.push(',');
        text.push_str(name);
    }
    if whole_roi {
        for name in params.features.feature_names() {
            text.push_str(",_frame_");
            text.push_str(name);
        }
    }
    text.push('\n');
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v}"));
    let pb = progress_bar(logs.len() as u64, "chips");
    let mut rows = 0u64;
    for log in logs {
        let truth = terramem::truth::Truth::beside(log)
            .with_context(|| format!("reading the truth beside {log}"))?;
        let work = Gather {
            area: if whole_roi {
                FeatureArea::WholeRoi
            } else {
                FeatureArea::LabelledChips
            },
            relight: false,
        };
        let mut sink = |s: terramem::pipeline::replay::Sample| {
            use std::fmt::Write as _;
            let (kind, state, tv, region) = match &truth {
                Some(t) => {
                    let r = t.world.region_at(s.centre[0], s.centre[1]);
                    (
                        r.kind.name().to_string(),
                        r.state.clone(),
                        [
                            Some(r.vti.resistance),
                            Some(r.vti.roughness),
                            Some(r.vti.friction),
                        ],
                        r.id.to_string(),
                    )
                }
                None => (String::new(), String::new(), [None; 3], String::new()),
            };
            let _ = write!(
                text,
                "{log},{},{},{},{},{:.3},{:.3},{:.3},{},{},{},{kind},{state},{},{},{},{region}",
                s.frame,
                s.source.stamp_ns,
                s.source.x,
                s.source.y,
                s.range_m,
                s.centre[0],
                s.centre[1],
                opt(s.labels.resistance),
                opt(s.labels.roughness),
                opt(s.labels.friction),
                opt(tv[0]),
                opt(tv[1]),
                opt(tv[2]),
            );
            let mut rgb = [0.0f64; 3];
            for p in s.chip.pixels() {
                for (acc, &c) in rgb.iter_mut().zip(&p.0) {
                    *acc += f64::from(c);
                }
            }
            let n = f64::from((s.chip.width() * s.chip.height()).max(1));
            let _ = write!(
                text,
                ",{:.3},{:.3},{:.3}",
                rgb[0] / n,
                rgb[1] / n,
                rgb[2] / n
            );
            for v in s.features.iter().chain(&s.frame_median) {
                let _ = write!(text, ",{v}");
            }
            text.push('\n');
            rows += 1;
        };
        let (stats, _) = gather(log, params, work, &mut sink, &stop, &mut |_| {})
            .with_context(|| format!("reading {log}"))?;
        pb.inc(1);
        if stats.interrupted {
            break;
        }
    }
    pb.finish_and_clear();
    terramem::fsio::write(out, text.as_bytes())
        .with_context(|| format!("writing {}", out.display()))?;
    eprintln!("{rows} labelled chips -> {}", out.display());
    Ok(if stop.load(Ordering::Relaxed) {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}
