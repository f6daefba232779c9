//! Argument parsing (clap derive) and one function per subcommand.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use terramem::eval::run::{evaluate_drive, render_table, DriveScore, EvalParams};
use terramem::log::inspect;
use terramem::predict::Learner;
use terramem::replay::{replay, save_bank, ReplayParams};
use terramem::sim::drive::{simulate, SimParams};
use terramem::viz::{FrameChoice, SheetSort, ShowParams};

fn parse_seconds(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let t = t.strip_suffix('s').unwrap_or(t);
    match t.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!(
            "`{s}` is not a positive duration in seconds, e.g. 5s"
        )),
    }
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}` is not WIDTHxHEIGHT, e.g. 640x480"))?;
    let w: u32 = w
        .trim()
        .parse()
        .map_err(|_| format!("bad width in `{s}`"))?;
    let h: u32 = h
        .trim()
        .parse()
        .map_err(|_| format!("bad height in `{s}`"))?;
    Ok((w, h))
}

/// A flag set by Ctrl-C: long work checks it and stops after saving what it has.
pub(crate) fn stop_flag() -> Arc<AtomicBool> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        let f = flag.clone();
        let _ = ctrlc::set_handler(move || {
            if f.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
            eprintln!("\nterramem: stopping after saving (Ctrl-C again to abort)");
        });
        flag
    })
    .clone()
}

fn progress_bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix:>10} [{bar:30}] {percent:>3}% {msg} ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

pub(crate) fn cmd_simulate(params: &SimParams, out: &std::path::Path) -> Result<ExitCode> {
    let stop = stop_flag();
    let pb = progress_bar(1000, "simulate");
    let started = std::time::Instant::now();
    let outcome = simulate(params, out, &stop, &mut |f| {
        pb.set_position((f * 1000.0) as u64)
    })
    .with_context(|| format!("simulating {}", out.display()))?;
    pb.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "simulated {:.1} s of driving in {:.1} s ({:.1}x real time): {} frames, {} messages\n  log:   {}\n  truth: {}",
        outcome.seconds,
        wall,
        outcome.seconds / wall.max(1e-9),
        outcome.frames,
        outcome.messages,
        outcome.log.display(),
        outcome.truth.display()
    );
    Ok(if outcome.interrupted {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

#[derive(Parser, Debug)]
#[command(
    name = "terramem",
    version,
    about = "Predict how the terrain ahead will treat a ground robot, learned from its own wheels and IMU"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum OnOff {
    On,
    Off,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Label chips with what the wheels felt when they crossed that ground (JSON Lines).
    Labels {
        /// An MCAP file, a rosbag2 folder, or `-` for stdin.
        log: String,
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Output JSON Lines file, one line per labelled chip.
        #[arg(long)]
        out: PathBuf,
        /// Chips whose ground lies farther than this are not labelled (m).
        #[arg(long, default_value_t = 12.0)]
        max_range: f64,
    },
    /// Write the labelled chips of drives as a table (CSV): where each was seen, its
    /// labels, the simulator's truth when the drive has it, and its appearance features.
    Chips {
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
    },
    /// Build (or extend) an exemplar bank from logged drives.
    Replay {
        /// MCAP files or rosbag2 folders.
        #[arg(required = true)]
        logs: Vec<String>,
        /// The bank folder, e.g. exemplars/NAME.
        #[arg(long)]
        bank: PathBuf,
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Number of fuzzy c-means clusters (exemplars; the paper used 40).
        #[arg(long, default_value_t = terramem::replay::DEFAULT_CLUSTERS)]
        clusters: usize,
        #[arg(long, value_enum, default_value_t = Learner::Fcm)]
        learner: Learner,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Use every n-th camera frame (the paper used every fifth).
        #[arg(long, default_value_t = 5)]
        every: u64,
        /// At most this many labelled chips are sampled for the fit.
        #[arg(long, default_value_t = 40_000)]
        max_chips: usize,
        /// Chip features by name or preset (`paper`: the paper's five; default: `default`,
        /// brightness-invariant colour and multi-scale texture).
        #[arg(long, value_delimiter = ',')]
        features: Option<Vec<String>>,
        /// A chip farther from its exemplar than this percentile of that exemplar's training
        /// chips' distances is unknown.
        #[arg(long, default_value_t = 95.0)]
        unknown_percentile: f64,
        /// Choose the features by forward selection, scored on the held-out end of each
        /// drive, among these candidates (`--features` gives them; the built-in candidate
        /// list when `--features` is not given).
        #[arg(long)]
        select_features: bool,
        /// Share of each drive's time, at its end, held out to calibrate the confidence and
        /// to score a feature selection.
        #[arg(long, default_value_t = 0.2)]
        holdout: f64,
        /// Exemplars each prediction blends (1: the nearest).
        #[arg(long, default_value_t = 1)]
        blend: usize,
        /// Chips whose ground lies farther than this are neither labelled nor predicted (m;
        /// default 6).
        #[arg(long)]
        max_range: Option<f64>,
    },
    /// Predict every chip of held-out drives with a bank and score it (contract section 5).
    Eval {
        #[arg(long)]
        bank: PathBuf,
        #[arg(required = true)]
        logs: Vec<String>,
        #[arg(long)]
        robot: Option<PathBuf>,
        /// The model to score (default: the one the bank was built with).
        #[arg(long, value_enum)]
        learner: Option<Learner>,
        /// Chips farther than this are not predicted (m; default: the bank's range).
        #[arg(long)]
        max_range: Option<f64>,
        /// Write every frame's predictions here (JSON Lines, contract section 4).
        #[arg(long)]
        predictions: Option<PathBuf>,
        /// Predict every n-th frame only.
        #[arg(long, default_value_t = 1)]
        every: u64,
        #[arg(long)]
        json: bool,
        /// Also draw the error table as bar charts (error vs baseline per VTI) into this PNG.
        #[arg(long)]
        plot: Option<PathBuf>,
    },
    /// On a fresh machine: simulate a training and a test drive (if logs/ lacks them), build a
    /// bank from the first, run the learning agent on the second, score the bank on it, draw a
    /// few frames and the bank, and say where the results are.
    Demo {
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
    },
    /// Reproduce the paper's protocol on simulated drives: train on 5 drives, test on 5
    /// companion drives, for each cluster count and learner.
    Paper {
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
        companion: terramem::eval::protocol::Companion,
    },
    /// Learning curve: the online agent drives TRAIN from an empty bank; every --every
    /// seconds its bank is scored on TEST, next to the offline replay bank of TRAIN.
    Curve {
        #[arg(long)]
        train: String,
        #[arg(long)]
        test: String,
        #[arg(long, default_value_t = 30.0)]
        every: f64,
        /// Score every n-th frame of TEST.
        #[arg(long, default_value_t = 3)]
        eval_every: u64,
        #[arg(long)]
        robot: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Record a simulated drive (MCAP, as `ros2 bag record` writes it) and its truth file.
    Simulate {
        /// Output MCAP file; the truth goes beside it as NAME.truth.json.
        #[arg(long)]
        out: PathBuf,
        /// Length of the drive in seconds.
        #[arg(long, default_value_t = 60.0)]
        seconds: f64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Real terrain photos in DIR/<kind>/*.png (default: procedural textures).
        #[arg(long)]
        textures: Option<PathBuf>,
        /// Image size, WIDTHxHEIGHT.
        #[arg(long, default_value = "640x480", value_parser = parse_size)]
        size: (u32, u32),
        /// Drive over the world (layout, kinds, textures) of this seed instead of the drive's
        /// own: drives with one world seed and different seeds are companion drives over one
        /// site, on other routes.
        #[arg(long)]
        world_seed: Option<u64>,
        /// Overall light level (1 = nominal; drawn from the seed, 0.85 to 1.15, by default).
        #[arg(long)]
        lighting: Option<f32>,
        /// The terrain kinds of the world (default: all nine), e.g. asphalt,grass,sand; a kind
        /// named twice is drawn twice as often.
        #[arg(long, value_delimiter = ',')]
        kinds: Option<Vec<String>>,
        /// Seed of the procedural textures (default: the world seed, else the drive's seed).
        #[arg(long)]
        texture_seed: Option<u64>,
    },
    /// Learn while driving: predict every frame of a drive (file, rosbag2 folder, `-` for
    /// stdin, or a file still being written with --follow) and learn from what the wheels
    /// feel, checkpointing the bank as it goes.
    Run {
        /// An MCAP file, a rosbag2 folder, or `-` for stdin.
        log: String,
        /// The bank folder to start from; started cold (empty) when it does not exist.
        #[arg(long)]
        bank: PathBuf,
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Keep reading a log that is still being written.
        #[arg(long)]
        follow: bool,
        /// `off` freezes the bank: prediction only.
        #[arg(long, value_enum, default_value_t = OnOff::On)]
        learn: OnOff,
        /// Where the learnt bank goes (default: --bank, updated in place atomically).
        #[arg(long)]
        out_bank: Option<PathBuf>,
        #[arg(long, default_value_t = 200)]
        max_exemplars: usize,
        /// Checkpoint the bank every this many seconds of log time.
        #[arg(long, default_value_t = 30.0)]
        checkpoint_every: f64,
        /// Seconds of wheel tracks and VTI samples kept for labelling chips: memory stays
        /// flat however long the drive; a chip gets no label from a crossing older than this.
        #[arg(long, default_value_t = 300.0)]
        label_history: f64,
        /// Every frame's predictions (JSON Lines, contract section 4).
        #[arg(long)]
        predictions: Option<PathBuf>,
        /// An MCAP for Foxglove: overlays, ground grids and predictions.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the summary as JSON on stdout.
        #[arg(long)]
        json: bool,
        /// Draw the learning curve (the online error before learning over drive time) here.
        #[arg(long)]
        plot: Option<PathBuf>,
    },
    /// Pictures: panels of chosen frames of a drive (frame, exemplar reconstruction, predicted
    /// VTI maps, measured labels, simulator truth), or without --log the bank's contact sheet
    /// and plots.
    Show {
        /// The bank folder, e.g. exemplars/NAME.
        #[arg(long)]
        bank: PathBuf,
        /// An MCAP file or rosbag2 folder; without it, pictures of the bank alone.
        #[arg(long)]
        log: Option<String>,
        /// Frame indices to show, e.g. 0,100,200 (default: 4 spread over the drive).
        #[arg(long, value_delimiter = ',', conflicts_with = "every")]
        frames: Option<Vec<u64>>,
        /// Show a frame every this long, e.g. 5s (seconds of log time).
        #[arg(long, value_parser = parse_seconds)]
        every: Option<f64>,
        /// Folder for the PNG files.
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Also write the panels to this MCAP (sensor_msgs/msg/Image on /terramem/show/panel).
        #[arg(long)]
        mcap: Option<PathBuf>,
        /// The model to show (default: the one the bank was built with).
        #[arg(long, value_enum)]
        learner: Option<Learner>,
        /// Order of the exemplars on the bank sheet.
        #[arg(long, value_enum, default_value_t = SheetSort::Appearance)]
        sort: SheetSort,
    },
    /// Draft a robot file from a log: the topics, the wheel joints and their sides, the base
    /// frame and the camera's tf chain; the mass, wheel radius and spacing from a URDF on
    /// /robot_description, else marked FILL IN.
    Robot {
        /// An MCAP file or a rosbag2 folder.
        log: String,
        /// Where to write the robot file (refused if it exists, unless --force).
        #[arg(long, default_value = "robot.toml")]
        out: PathBuf,
        /// Overwrite --out.
        #[arg(long)]
        force: bool,
    },
    /// Show each topic of a log and whether the log satisfies every role of the contract.
    Inspect {
        /// An MCAP file, a rosbag2 folder, or `-` for stdin.
        log: String,
        /// The robot file (TOML); default: the log's robot.toml attachment.
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
        /// The labelling range (m) the geometry check counts chips within (the bank's).
        #[arg(long, default_value_t = terramem::replay::DEFAULT_MAX_RANGE_M)]
        max_range: f64,
        /// Only the topics and roles: skip the geometry and labelling check.
        #[arg(long)]
        no_check: bool,
    },
}

pub fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Robot { log, out, force } => cmd_robot(&log, &out, force),
        Command::Inspect {
            log,
            robot,
            json,
            max_range,
            no_check,
        } => cmd_inspect(&log, robot, json, (!no_check).then_some(max_range)),
        Command::Show {
            bank,
            log,
            frames,
            every,
            out,
            robot,
            mcap,
            learner,
            sort,
        } => {
            let choice = match (frames, every) {
                (Some(f), _) => FrameChoice::Indices(f),
                (None, Some(s)) => FrameChoice::Every(s),
                (None, None) => FrameChoice::default(),
            };
            let params = ShowParams {
                frames: choice,
                robot,
                learner,
                ..ShowParams::default()
            };
            cmd_show(&bank, log.as_deref(), &out, &params, mcap.as_deref(), sort)
        }
        Command::Run {
            log,
            bank,
            robot,
            follow,
            learn,
            out_bank,
            max_exemplars,
            checkpoint_every,
            label_history,
            predictions,
            out,
            json,
            plot,
        } => {
            let defaults = terramem::agent::AgentParams::default();
            let params = terramem::agent::run::RunParams {
                log,
                robot,
                follow,
                bank,
                out_bank,
                checkpoint_every_s: checkpoint_every,
                predictions,
                out_mcap: out,
                agent: terramem::agent::AgentParams {
                    learn: learn == OnOff::On,
                    max_exemplars,
                    labels: terramem::labels::LabelParams {
                        history_s: label_history,
                        ..defaults.labels
                    },
                    ..defaults
                },
            };
            cmd_run(&params, json, plot.as_deref()).map(|(code, _)| code)
        }
        Command::Demo {
            logs,
            bank,
            out,
            seconds,
            textures,
        } => crate::demo::run(&logs, &bank, &out, seconds, textures),
        Command::Paper {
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
        } => {
            let features = match features {
                Some(names) => Some(
                    terramem::features::FeatureParams::default()
                        .feature_names(&names)
                        .check()
                        .context("--features")?,
                ),
                None => None,
            };
            let p = terramem::eval::protocol::ProtocolParams {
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
        Command::Curve {
            train,
            test,
            every,
            eval_every,
            robot,
            json,
        } => {
            let eval = EvalParams {
                every: eval_every,
                robot,
                ..EvalParams::default()
            };
            let stop = stop_flag();
            let pb = ProgressBar::new_spinner();
            let curve = terramem::eval::curve::learning_curve(
                &train,
                &test,
                every,
                &eval,
                &stop,
                &mut |s| {
                    pb.set_message(format!("curve: scoring the bank after {s:.0} s of driving"));
                    pb.tick();
                },
            )
            .context("learning curve")?;
            pb.finish_and_clear();
            if json {
                println!("{}", serde_json::to_string_pretty(&curve)?);
            } else {
                print!("{}", terramem::eval::curve::render_markdown(&curve));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Replay {
            logs,
            bank,
            robot,
            clusters,
            learner,
            seed,
            every,
            max_chips,
            features,
            unknown_percentile,
            select_features,
            holdout,
            blend,
            max_range,
        } => {
            if !(0.0..1.0).contains(&holdout) {
                anyhow::bail!("--holdout must be in [0, 1), got {holdout}");
            }
            let mut params = ReplayParams {
                unknown_percentile,
                clusters,
                learner,
                seed,
                every,
                max_chips,
                robot,
                holdout,
                blend,
                ..ReplayParams::default()
            };
            if let Some(r) = max_range {
                params.labels.max_range_m = r;
            }
            let names = match (features, select_features) {
                (Some(n), _) => Some(n),
                (None, true) => Some(
                    terramem::replay::select::CANDIDATES
                        .iter()
                        .map(|s| s.to_string())
                        .collect(),
                ),
                (None, false) => None,
            };
            if let Some(names) = names {
                params.features = terramem::features::FeatureParams::default()
                    .feature_names(&names)
                    .check()
                    .context("--features")?;
            }
            if select_features {
                params.select = Some(terramem::replay::select::SelectParams::default());
            }
            cmd_replay(&logs, &bank, &params)
        }
        Command::Eval {
            bank,
            logs,
            robot,
            learner,
            max_range,
            predictions,
            every,
            json,
            plot,
        } => {
            let params = EvalParams {
                learner,
                max_range_m: max_range,
                every,
                robot,
                ..EvalParams::default()
            };
            let scores = cmd_eval(&bank, &logs, &params, predictions.as_deref(), json)?;
            if let Some(p) = plot {
                save_eval_plot(&p, &scores)?;
            }
            if scores.iter().any(|d| d.pass.interrupted) {
                eprintln!("stopped: the scores above are partial");
                return Ok(ExitCode::from(3));
            }
            let mut code = ExitCode::SUCCESS;
            for d in &scores {
                if let Some(why) = &d.pass.no_labels {
                    eprintln!("warning: {}: {why}", d.log);
                    code = ExitCode::from(3);
                }
            }
            Ok(code)
        }
        Command::Labels {
            log,
            robot,
            out,
            max_range,
        } => cmd_labels(&log, robot, &out, max_range),
        Command::Chips {
            logs,
            robot,
            out,
            features,
            every,
            whole_roi,
        } => {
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
        Command::Simulate {
            out,
            seconds,
            seed,
            textures,
            size,
            world_seed,
            lighting,
            kinds,
            texture_seed,
        } => {
            use terramem::sim::world::{TerrainKind, World};
            let kinds = match kinds {
                Some(names) => names
                    .iter()
                    .map(|n| {
                        TerrainKind::from_name(n.trim()).with_context(|| {
                            format!(
                                "--kinds: unknown terrain kind `{n}`; the kinds are {}",
                                TerrainKind::ALL.map(|k| k.name()).join(", ")
                            )
                        })
                    })
                    .collect::<Result<Vec<_>>>()?,
                None => TerrainKind::ALL.to_vec(),
            };
            let params = SimParams {
                seconds,
                seed,
                textures,
                width: size.0,
                height: size.1,
                world: Some(World::generate(world_seed.unwrap_or(seed), &kinds, 150.0)),
                texture_seed: texture_seed.or(world_seed),
                lighting,
                ..SimParams::default()
            };
            cmd_simulate(&params, &out)
        }
    }
}

pub(crate) fn cmd_inspect(
    log: &str,
    robot: Option<PathBuf>,
    json: bool,
    check_range: Option<f64>,
) -> Result<ExitCode> {
    use terramem::labels::label_drive;
    let report =
        inspect::inspect(log, robot.as_deref()).with_context(|| format!("inspecting {log}"))?;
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
                    labelled[0] += u64::from(l.resistance.is_some());
                    labelled[1] += u64::from(l.roughness.is_some());
                    labelled[2] += u64::from(l.friction.is_some());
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
        write!(stdout, "{}", inspect::render_text(&report))?;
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

/// Opens `log` for labelling, with the labelling range `max_range_m`.
fn drive_for_labels(
    log: &str,
    robot: Option<PathBuf>,
    max_range_m: f64,
) -> Result<(terramem::log::Drive, terramem::labels::LabelParams)> {
    let drive = terramem::log::Drive::open(
        log,
        &terramem::log::DriveOptions {
            robot,
            ..Default::default()
        },
    )
    .with_context(|| format!("opening {log}"))?;
    let params = terramem::labels::LabelParams {
        max_range_m,
        ..terramem::labels::LabelParams::default()
    };
    Ok((drive, params))
}

/// `robot`: drafts a robot file from a log and writes it atomically.
fn cmd_robot(log: &str, out: &std::path::Path, force: bool) -> Result<ExitCode> {
    if out.exists() && !force {
        anyhow::bail!(
            "{} exists: pass --force to overwrite it, or --out another file",
            out.display()
        );
    }
    let draft = terramem::robot_draft::draft(log).with_context(|| format!("reading {log}"))?;
    for line in &draft.found {
        eprintln!("{line}");
    }
    if draft.fill_in.is_empty() {
        // a complete draft must load: anything else is a bug worth a clear error
        draft
            .robot()
            .with_context(|| format!("the robot file drafted from {log} does not load"))?;
    }
    terramem::bank::store::write_atomic(out, draft.text.as_bytes())
        .with_context(|| format!("writing {}", out.display()))?;
    eprintln!("wrote {}", out.display());
    if draft.fill_in.is_empty() {
        eprintln!(
            "check its values, then: terramem inspect {log} --robot {}",
            out.display()
        );
    } else {
        eprintln!(
            "fill in before use (the file is refused until then):\n  {}",
            draft.fill_in.join("\n  ")
        );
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

fn cmd_labels(
    log: &str,
    robot: Option<PathBuf>,
    out: &std::path::Path,
    max_range: f64,
) -> Result<ExitCode> {
    use std::io::Write;
    use terramem::labels::label_drive;
    let (mut drive, params) = drive_for_labels(log, robot, max_range)?;
    let tmp = out.with_extension("jsonl.part");
    let file =
        std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let mut w = std::io::BufWriter::new(file);
    let (mut n, mut n_res, mut n_rough, mut n_fric) = (0u64, 0u64, 0u64, 0u64);
    let mut delays = Vec::new();
    let mut write_err = None;
    let stop = stop_flag();
    let spinner = ProgressBar::new_spinner();
    spinner.set_message("labelling");
    let summary = label_drive(&mut drive, params, &stop, |r| {
        let Some(label) = r.label else { return };
        n += 1;
        n_res += u64::from(label.resistance.is_some());
        n_rough += u64::from(label.roughness.is_some());
        n_fric += u64::from(label.friction.is_some());
        delays.push(label.delay_s);
        if n % 5000 == 0 {
            spinner.set_message(format!("{n} chips labelled"));
        }
        let line = serde_json::json!({
            "stamp_ns": r.seen.stamp_ns, "frame": r.seen.frame,
            "x": r.seen.chip.x, "y": r.seen.chip.y, "w": r.seen.chip.w, "h": r.seen.chip.h,
            "centre": r.seen.centre, "range_m": r.seen.range_m, "side": label.side,
            "resistance": label.resistance.map(|s| s.mean),
            "roughness": label.roughness.map(|s| s.mean),
            "friction": label.friction.map(|s| s.mean),
            "samples": label.contacts, "delay_s": label.delay_s,
        });
        if write_err.is_none() {
            if let Err(e) = writeln!(w, "{line}") {
                write_err = Some(e);
            }
        }
    })
    .with_context(|| format!("labelling {log}"))?;
    spinner.finish_and_clear();
    if let Some(e) = write_err {
        return Err(e).with_context(|| format!("writing {}", tmp.display()));
    }
    let file = w.into_inner().map_err(|e| e.into_error())?;
    file.sync_all()?;
    std::fs::rename(&tmp, out).with_context(|| format!("moving into place {}", out.display()))?;
    let stats = summary.stats;
    let share = |k: u64| 100.0 * k as f64 / stats.chips_resolved.max(1) as f64;
    eprintln!("camera mounting: {}", camera_source_text(&summary.camera));
    eprintln!(
        "frames: {} ({} before the camera model, {} without a pose)\nchips: {} in range of {} seen\nlabelled: {} chips ({:.1} %): resistance {:.1} %, roughness {:.1} %, friction {:.1} %",
        stats.frames, stats.frames_without_camera, stats.frames_without_pose,
        stats.chips_resolved, stats.chips_seen, n, share(n), share(n_res), share(n_rough), share(n_fric)
    );
    let q = |p| terramem::eval::quantile(&delays, p).unwrap_or(f64::NAN);
    eprintln!(
        "sight-to-contact delay (s): min {:.2}, p10 {:.2}, median {:.2}, p90 {:.2}, max {:.2}",
        q(0.0),
        q(0.1),
        q(0.5),
        q(0.9),
        q(1.0)
    );
    if drive.problems() > 0 {
        eprintln!(
            "skipped {} bad messages (see `terramem inspect {log}`)",
            drive.problems()
        );
    }
    eprintln!("wrote {}", out.display());
    for note in &summary.notes {
        eprintln!("note: {log}: {note}");
    }
    if let Some(why) = &summary.no_labels {
        eprintln!("warning: {log}: {why}");
    }
    Ok(
        if drive.problems() > 0 || stop.load(Ordering::Relaxed) || summary.no_labels.is_some() {
            ExitCode::from(3)
        } else {
            ExitCode::SUCCESS
        },
    )
}

/// Where the camera's mounting came from, for people.
pub(crate) fn camera_source_text(c: &terramem::labels::CameraSource) -> String {
    use terramem::labels::CameraSource;
    match c {
        CameraSource::Tf(chain) => format!("the log's tf tree: {}", chain.join(" → ")),
        CameraSource::RobotFile => {
            "the robot file's [camera] (no tf chain to the camera's frame)".into()
        }
        CameraSource::None => "none: no camera_info, or no tf chain and no [camera]".into(),
    }
}

/// `chips`: the labelled chips of `logs` as CSV.
fn cmd_chips(
    logs: &[String],
    params: &ReplayParams,
    out: &std::path::Path,
    whole_roi: bool,
) -> Result<ExitCode> {
    use terramem::replay::{gather, FeatureArea, Gather};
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
        let truth = terramem::sim::drive::Truth::beside(log)
            .with_context(|| format!("reading the truth beside {log}"))?;
        let work = Gather {
            area: if whole_roi {
                FeatureArea::WholeRoi
            } else {
                FeatureArea::LabelledChips
            },
            relight: false,
        };
        let mut sink = |s: terramem::replay::Sample| {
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
    terramem::atomic_write(out, text.as_bytes())
        .with_context(|| format!("writing {}", out.display()))?;
    eprintln!("{rows} labelled chips -> {}", out.display());
    Ok(if stop.load(Ordering::Relaxed) {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

pub(crate) fn cmd_replay(
    logs: &[String],
    bank_dir: &std::path::Path,
    params: &ReplayParams,
) -> Result<ExitCode> {
    let stop = stop_flag();
    let started = std::time::Instant::now();
    let pb = ProgressBar::new_spinner();
    pb.set_style(
        ProgressStyle::with_template("{spinner} replay {msg} ({elapsed})")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    let (bank, report) = replay(logs, bank_dir, params, &stop, &mut |i, s| {
        pb.set_message(format!(
            "{} [{}/{}]: {:.0} s of log",
            logs[i],
            i + 1,
            logs.len(),
            s
        ));
        pb.tick();
    })
    .with_context(|| format!("building the bank {}", bank_dir.display()))?;
    pb.finish_and_clear();
    let diagnoses: Vec<String> = report
        .logs
        .iter()
        .filter_map(|(log, st)| st.no_labels.as_ref().map(|w| format!("{log}: {w}")))
        .collect();
    for d in &diagnoses {
        eprintln!("warning: {d}");
    }
    let Some(bank) = bank else {
        if report.interrupted {
            eprintln!(
                "stopped: the bank {} was left as it was",
                bank_dir.display()
            );
        } else {
            eprintln!(
                "no chip got a label, so no bank was built; {} was left as it was",
                bank_dir.display()
            );
        }
        return Ok(ExitCode::from(3));
    };
    save_bank(&bank, bank_dir)
        .with_context(|| format!("saving the bank {}", bank_dir.display()))?;
    if let Some(sel) = &report.selection {
        eprintln!("features chosen (held-out error after each step, res / rough / fric):");
        let pct = |x: Option<f64>| x.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v));
        for s in &sel.steps {
            eprintln!(
                "  {:<16} weight {:<4} {} / {} / {}",
                s.feature,
                s.weight,
                pct(s.held_out[0]),
                pct(s.held_out[1]),
                pct(s.held_out[2])
            );
        }
        eprintln!("  --features {}", sel.names.join(","));
    }
    let wall = started.elapsed().as_secs_f64();
    let log_s: f64 = report.logs.iter().map(|(_, s)| s.log_seconds).sum();
    let code = if diagnoses.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    };
    eprintln!(
        "{} bank {}: {} exemplars from {} labelled chips (sample of {}; {} FCM iterations)\nreplayed {:.1} s of log in {:.1} s ({:.1}x real time)",
        if report.extended { "extended" } else { "built" },
        bank_dir.display(),
        report.exemplars,
        report.chips_used,
        report.chips_labelled,
        report.fcm_iterations,
        log_s,
        wall,
        log_s / wall.max(1e-9)
    );
    Ok(code)
}

pub(crate) fn cmd_eval(
    bank_dir: &std::path::Path,
    logs: &[String],
    params: &EvalParams,
    predictions: Option<&std::path::Path>,
    json: bool,
) -> Result<Vec<DriveScore>> {
    use std::io::Write;
    let bank = terramem::bank::ExemplarBank::load(bank_dir)
        .with_context(|| format!("loading the bank {}", bank_dir.display()))?;
    let stop = stop_flag();
    let mut out = match predictions {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    let mut scores = Vec::new();
    let pb = ProgressBar::new_spinner();
    for log in logs {
        pb.set_message(format!("eval {log}"));
        let score = evaluate_drive(
            &bank,
            log,
            params,
            &stop,
            &mut |frame| {
                if let Some(w) = out.as_mut() {
                    serde_json::to_writer(&mut *w, frame)
                        .map_err(|e| terramem::Error::Other(e.to_string()))?;
                    writeln!(w).map_err(|e| terramem::Error::Other(e.to_string()))?;
                }
                Ok(())
            },
            &mut |s| {
                pb.set_message(format!("eval {log}: {s:.0} s"));
                pb.tick();
            },
        )
        .with_context(|| format!("evaluating {log}"))?;
        scores.push(score);
    }
    pb.finish_and_clear();
    if let Some(w) = out {
        w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
    }
    if json {
        let total = terramem::eval::run::total(&scores);
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({"drives": scores, "all": total}))?
        );
    } else {
        println!(
            "learner: {:?}, bank: {} ({} exemplars, chips up to {} m)",
            params.learner.unwrap_or(bank.learner()),
            bank_dir.display(),
            bank.exemplars().len(),
            params.max_range_m.unwrap_or(bank.params().max_range_m)
        );
        print!("{}", render_table(&scores));
    }
    Ok(scores)
}

/// The error table of `scores` (each drive, and all when there are several) as bar charts.
pub(crate) fn save_eval_plot(path: &std::path::Path, scores: &[DriveScore]) -> Result<()> {
    let mut rows: Vec<&DriveScore> = scores.iter().collect();
    let all = terramem::eval::run::total(scores);
    if scores.len() > 1 {
        rows.push(&all);
    }
    let rows: Vec<terramem::viz::ErrorRow> = rows
        .iter()
        .map(|d| terramem::viz::ErrorRow {
            name: std::path::Path::new(&d.log)
                .file_stem()
                .map_or(d.log.clone(), |n| n.to_string_lossy().into_owned()),
            error: d.measured.map(|s| s.error),
            baseline: d.measured.map(|s| s.baseline),
        })
        .collect();
    let img = terramem::viz::plot_eval_errors(&rows).context("drawing the error plot")?;
    terramem::viz::save_png(path, &img).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("error plot: {}", path.display());
    Ok(())
}

pub(crate) fn cmd_run(
    params: &terramem::agent::run::RunParams,
    json: bool,
    plot: Option<&std::path::Path>,
) -> Result<(ExitCode, terramem::agent::run::RunSummary)> {
    let stop = stop_flag();
    let spinner = ProgressBar::new_spinner();
    spinner.set_style(
        ProgressStyle::with_template("{spinner} run {msg} ({elapsed})")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    // (log s, online error of each VTI), sampled whenever the run reports progress.
    let mut curve: Vec<(f64, [Option<f64>; 3])> = Vec::new();
    let summary = terramem::agent::run::run(params, &stop, &mut |s, log_s| {
        curve.push((log_s, s.online_error));
        spinner.set_message(format!(
            "{}: {:.0} s of log, {} frames, {} labels learned, {} exemplars",
            params.log, log_s, s.frames, s.labels_learned, s.exemplars
        ));
        spinner.tick();
    })
    .with_context(|| format!("running on {}", params.log))?;
    spinner.finish_and_clear();
    curve.push((summary.log_seconds, summary.agent.online_error));
    if json {
        let mut stdout = std::io::stdout().lock();
        writeln!(stdout, "{}", serde_json::to_string_pretty(&summary)?)?;
    }
    eprintln!("{}", summary.render());
    if let Some(p) = plot {
        save_learning_curve(p, &curve)?;
    }
    if let Some(why) = &summary.no_labels {
        eprintln!("warning: {}: {why}", params.log);
    }
    let code = if summary.interrupted
        || summary.problems > 0
        || summary.input_error.is_some()
        || summary.no_labels.is_some()
    {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    };
    Ok((code, summary))
}

fn cmd_paper(
    dir: &std::path::Path,
    p: &terramem::eval::protocol::ProtocolParams,
    json: bool,
    check: bool,
    plot: Option<PathBuf>,
) -> Result<ExitCode> {
    use terramem::eval::protocol;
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

/// `show`: the panels of chosen frames of `log`, or the bank's pictures without a log.
/// Returns the files written.
pub(crate) fn cmd_show(
    bank_dir: &std::path::Path,
    log: Option<&str>,
    out: &std::path::Path,
    params: &ShowParams,
    mcap: Option<&std::path::Path>,
    sort: SheetSort,
) -> Result<ExitCode> {
    use terramem::viz;
    let bank = terramem::bank::ExemplarBank::load(bank_dir)
        .with_context(|| format!("loading the bank {}", bank_dir.display()))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let save = |name: &str, img: &image::RgbImage| -> Result<PathBuf> {
        let p = out.join(name);
        viz::save_png(&p, img).with_context(|| format!("writing {}", p.display()))?;
        Ok(p)
    };
    let Some(log) = log else {
        let sheet = save("bank_sheet.png", &viz::bank_sheet(&bank, sort))?;
        let dist = save(
            "vti_distribution.png",
            &viz::plot_vti_distribution(&bank).context("drawing the VTI distribution")?,
        )?;
        let cov = save(
            "coverage.png",
            &viz::plot_coverage(&bank).context("drawing the coverage")?,
        )?;
        if mcap.is_some() {
            eprintln!("--mcap needs --log: no MCAP written");
        }
        eprintln!(
            "bank {} ({} exemplars):\n  {}\n  {}\n  {}",
            bank_dir.display(),
            bank.exemplars().len(),
            sheet.display(),
            dist.display(),
            cov.display()
        );
        return Ok(ExitCode::SUCCESS);
    };
    let stop = stop_flag();
    let pb = progress_bar(1000, "show");
    let mut params = params.clone();
    let mut t0_ns = None;
    if log != "-" {
        // One quick pass (nothing decoded) for the length and to turn the choice into indices.
        let stamps = viz::show::frame_stamps(log, params.robot.clone())
            .with_context(|| format!("reading {log}"))?;
        if let (Some(a), Some(b)) = (stamps.first(), stamps.last()) {
            pb.set_length(((b - a) as f64 * 1e-8) as u64 + 1);
            t0_ns = Some(*a);
        }
        params.frames = FrameChoice::Indices(viz::choose_frames(&params.frames, &stamps));
    }
    let frames = viz::show_drive(&bank, log, &params, &stop, &mut |s| {
        pb.set_position((s * 10.0) as u64)
    })
    .with_context(|| format!("showing {log}"))?;
    pb.finish_and_clear();
    if frames.is_empty() {
        anyhow::bail!("{log}: none of the chosen frames is in the drive");
    }
    for f in &frames {
        let p = save(&viz::panel_file_name(f.index), &f.panel)?;
        eprintln!(
            "frame {:>6} at {:.1} s: {} chips, {} labelled{} -> {}",
            f.index,
            (f.stamp_ns - t0_ns.unwrap_or(0)) as f64 * 1e-9,
            f.chips,
            f.chips_labelled,
            if f.has_truth { ", with truth" } else { "" },
            p.display()
        );
    }
    if let Some(m) = mcap {
        viz::write_panels_mcap(m, &frames).with_context(|| format!("writing {}", m.display()))?;
        eprintln!(
            "{} panels on {} -> {}",
            frames.len(),
            viz::PANEL_TOPIC,
            m.display()
        );
    }
    Ok(if stop.load(Ordering::Relaxed) {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

/// The learning curve of a run: one plot per VTI (stacked) of the online error against log
/// time; skipped with a message when the run never measured one.
fn save_learning_curve(path: &std::path::Path, curve: &[(f64, [Option<f64>; 3])]) -> Result<()> {
    use terramem::viz::{self, Tile, VtiKind};
    let mut plots = Vec::new();
    for (k, kind) in VtiKind::ALL.iter().enumerate() {
        let pts: Vec<(f64, f64)> = curve
            .iter()
            .filter_map(|(t, e)| e[k].map(|v| (*t, 100.0 * v)))
            .collect();
        if pts.is_empty() {
            continue;
        }
        let title = format!("online {} error (%) before learning", kind.name());
        plots.push((
            kind.name().to_string(),
            viz::plot_learning_curve(&pts, None, &title).context("drawing the learning curve")?,
        ));
    }
    if plots.is_empty() {
        eprintln!("no online error was measured: no learning curve drawn");
        return Ok(());
    }
    let rows: Vec<Vec<Option<Tile>>> = plots
        .iter()
        .map(|(name, img)| {
            vec![Some(Tile {
                title: name.as_str(),
                image: img,
            })]
        })
        .collect();
    viz::save_png(path, &viz::grid(&rows))
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!("learning curve: {}", path.display());
    Ok(())
}
