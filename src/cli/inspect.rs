//! `terramem inspect`: a log's storage, topics and roles, then the geometry and labelling check.

use crate::cli::{camera_source_text, drive_for_labels, stop_flag};
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use terramem::log::inspect as log_inspect;

#[derive(clap::Args, Debug)]
pub(super) struct InspectArgs {
    /// An MCAP file, a rosbag2 folder, or `-` for stdin.
    log: String,
    /// The robot file (TOML); default: the log's robot.toml attachment.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// The labelling range (m) the geometry check counts chips within (the bank's).
    #[arg(long, default_value_t = terramem::labels::DEFAULT_MAX_RANGE_M)]
    max_range: f64,
    /// Only the topics and roles: skip the geometry and labelling check.
    #[arg(long)]
    no_check: bool,
}

/// `terramem inspect`.
pub(super) fn run(args: InspectArgs) -> Result<ExitCode> {
    let InspectArgs {
        log,
        robot,
        json,
        max_range,
        no_check,
    } = args;
    cmd_inspect(&log, robot, json, (!no_check).then_some(max_range))
}

pub(crate) fn cmd_inspect(
    log: &str,
    robot: Option<PathBuf>,
    json: bool,
    check_range: Option<f64>,
) -> Result<ExitCode> {
    use terramem::pipeline::labels::label_drive;
    let report =
        log_inspect::inspect(log, robot.as_deref()).with_context(|| format!("inspecting {log}"))?;
    let bad: Vec<String> = report
        .roles
        .iter()
        .filter(|r| r.required && !r.ok)
        .map(|r| format!("{}: {}", r.role.name(), r.detail))
        .collect();
    // The geometry and labelling check: the camera chain used, where the chips see the
    // ground, and whether any chip gets a label. Only for a readable drive (not stdin, which
    // the report has consumed).
    let check = match check_range {
        Some(max_range_m) if bad.is_empty() && report.error.is_none() && log != "-" => {
            let (mut drive, params) = drive_for_labels(log, robot, max_range_m)?;
            let spinner = ProgressBar::new_spinner();
            spinner.set_message("checking the geometry and labels");
            let (mut chips, mut labelled) = (0u64, [0u64; 3]);
            let summary = label_drive(&mut drive, params, &stop_flag(), |r| {
                chips += 1;
                if let Some(l) = &r.label {
                    labelled[0] += u64::from(l.vti.resistance.is_some());
                    labelled[1] += u64::from(l.vti.roughness.is_some());
                    labelled[2] += u64::from(l.vti.friction.is_some());
                }
                if chips % 5000 == 0 {
                    spinner.tick();
                }
            })
            .with_context(|| format!("labelling {log}"))?;
            spinner.finish_and_clear();
            Some((summary, chips, labelled))
        }
        _ => None,
    };
    // `writeln!`, not `println!`: a closed pipe (`| head`) is an error main handles, not a
    // panic.
    let mut stdout = std::io::stdout().lock();
    if json {
        let mut value = serde_json::to_value(&report)?;
        if let (Some((summary, chips, labelled)), Some(obj)) = (&check, value.as_object_mut()) {
            obj.insert(
                "check".into(),
                serde_json::json!({
                    "summary": summary, "chips_in_range": chips,
                    "labelled": {"resistance": labelled[0], "roughness": labelled[1], "friction": labelled[2]},
                }),
            );
        }
        writeln!(stdout, "{}", serde_json::to_string_pretty(&value)?)?;
    } else {
        write!(stdout, "{}", log_inspect::render_text(&report))?;
        if let Some((summary, chips, labelled)) = &check {
            write!(stdout, "{}", check_text(summary, *chips, labelled))?;
        }
    }
    stdout.flush()?;
    if let Some(e) = &report.error {
        anyhow::bail!("{log}: {e}");
    }
    if !bad.is_empty() {
        eprintln!(
            "terramem: {log} cannot be used as a drive:\n  {}",
            bad.join("\n  ")
        );
        return Ok(ExitCode::from(3));
    }
    if let Some((summary, ..)) = &check {
        for note in &summary.notes {
            eprintln!("note: {log}: {note}");
        }
        if let Some(why) = &summary.no_labels {
            eprintln!("warning: {log}: {why}");
            return Ok(ExitCode::from(3));
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The geometry and labelling section of `inspect`.
fn check_text(summary: &terramem::labels::LabelSummary, chips: u64, labelled: &[u64; 3]) -> String {
    let mut s = String::from("\ngeometry:\n");
    s.push_str(&format!(
        "  camera mounting  {}\n",
        camera_source_text(&summary.camera)
    ));
    let m = |r: Option<f64>| r.map_or("no ground".into(), |r| format!("{r:.2} m"));
    match &summary.geometry {
        Some(g) => {
            s.push_str(&format!(
                "  camera           {}×{}, {:.2} m above the ground, horizon at row {}\n",
                g.width,
                g.height,
                g.camera_height_m,
                g.horizon_row.map_or("(none)".into(), |h| format!("{h:.1}"))
            ));
            s.push_str(&format!(
                "  chip rows        {}; lowest chip row sees {}, highest {}\n",
                g.roi_rows
                    .map_or("none within range".into(), |(a, b)| format!(
                        "rows {a}..{b} see ground within {:.1} m",
                        g.max_range_m
                    )),
                m(g.lowest_chip_row_m),
                m(g.highest_chip_row_m)
            ));
            s.push_str(&format!(
                "  chips per frame  {} of {} within {:.1} m\n",
                g.chips_in_range_per_frame, g.chips_per_frame, g.max_range_m
            ));
        }
        None => s.push_str("  camera           no camera model (see the mounting above)\n"),
    }
    let st = &summary.stats;
    let pct = |k: u64| 100.0 * k as f64 / chips.max(1) as f64;
    s.push_str(&format!(
        "  drive            moved {:.1} s (odometry), wheels turned {:.1} s; {} frames, {} without a camera model, {} without a pose\n",
        st.moving_s, st.wheels_turning_s, st.frames, st.frames_without_camera, st.frames_without_pose
    ));
    s.push_str(&format!(
        "  labels           {} of {} chips in range ({:.1} %): resistance {:.1} %, roughness {:.1} %, friction {:.1} %\n",
        st.chips_labelled,
        chips,
        pct(st.chips_labelled),
        pct(labelled[0]),
        pct(labelled[1]),
        pct(labelled[2])
    ));
    s
}
