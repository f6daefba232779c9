//! `terramem simulate`: records a simulated drive and its truth file.

use crate::cli::{parse_size, progress_bar, stop_flag};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;
use terramem::sim::drive::{simulate, SimParams};

#[derive(clap::Args, Debug)]
pub(super) struct SimulateArgs {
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
}

/// `terramem simulate`.
pub(super) fn run(args: SimulateArgs) -> Result<ExitCode> {
    let SimulateArgs {
        out,
        seconds,
        seed,
        textures,
        size,
        world_seed,
        lighting,
        kinds,
        texture_seed,
    } = args;
    use terramem::truth::world::{TerrainKind, World};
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
