//! The simulated world: a flat ground plane (odom frame, x/y on the ground, z up, ground at
//! z = 0) divided into terrain regions, each with a terrain kind, a state ("dry"/"wet",
//! "packed"/"loose", ...) and its TRUE vehicle-terrain interaction values (CONTRACT.md §3).
//!
//! Layouts:
//! - [`World::generate`]: Voronoi patches around jittered seed points (regions ~5–15 m) with
//!   straight strips on top (later strips win over earlier ones, strips win over patches):
//!   long bands crossing the whole area at random angles, and shorter bands parallel to the
//!   x axis with one edge on y ≈ 0, so that the left and right wheels of a vehicle driving
//!   along x are sometimes on different ground.
//! - [`World::uniform`], [`World::split`] (left/right of y = 0), [`World::step`] (kind changes
//!   at x = x_step_m): analytic layouts for tests.
//!
//! Serialization keeps only the layout (seed points, strips, generating parameters), the
//! region list and the lighting gain. The lookup index is `#[serde(skip)]`ped and rebuilt by
//! [`World::rebuild`], which deserialization calls automatically (`serde(from = ...)`), so a
//! world read back from a truth JSON file answers [`World::region_at`] exactly as before.
//!
//! Lookup: the generated area is covered by square buckets (1 m, or coarser for very large
//! worlds so there are at most 400 × 400); each bucket lists the seeds that can be nearest
//! to some point inside it and the strips that can touch it, and a bucket owned by one seed
//! and no strip answers with a single load. [`World::region_at`] is
//! therefore exact (same answer as a brute-force nearest-seed search) and O(1). Points
//! outside the generated square are clamped onto its border.

mod index;
use crate::vti::Vti;

use crate::truth::world::index::{brute_force_lookup, build_index, LookupIndex};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

/// The terrain kinds, named like the folders in `textures/` (`asphalt`, `brick_pavers`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerrainKind {
    Asphalt,
    BrickPavers,
    Concrete,
    DirtMud,
    Grass,
    Gravel,
    Rock,
    Sand,
    SnowIce,
}

impl TerrainKind {
    /// Every kind, in declaration (alphabetical) order; `ALL[k.index()] == k`.
    pub const ALL: [TerrainKind; 9] = [
        TerrainKind::Asphalt,
        TerrainKind::BrickPavers,
        TerrainKind::Concrete,
        TerrainKind::DirtMud,
        TerrainKind::Grass,
        TerrainKind::Gravel,
        TerrainKind::Rock,
        TerrainKind::Sand,
        TerrainKind::SnowIce,
    ];

    /// The snake_case name, also the texture folder name.
    pub fn name(self) -> &'static str {
        match self {
            TerrainKind::Asphalt => "asphalt",
            TerrainKind::BrickPavers => "brick_pavers",
            TerrainKind::Concrete => "concrete",
            TerrainKind::DirtMud => "dirt_mud",
            TerrainKind::Grass => "grass",
            TerrainKind::Gravel => "gravel",
            TerrainKind::Rock => "rock",
            TerrainKind::Sand => "sand",
            TerrainKind::SnowIce => "snow_ice",
        }
    }

    /// Inverse of [`TerrainKind::name`]; `None` for an unknown name.
    pub fn from_name(name: &str) -> Option<TerrainKind> {
        TerrainKind::ALL.iter().copied().find(|k| k.name() == name)
    }

    /// Position in [`TerrainKind::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Nominal true VTI of this kind in its default (first) state, before region variation.
    pub fn nominal_vti(self) -> Vti<f64> {
        let (resistance, roughness, friction) = match self {
            TerrainKind::Asphalt => (0.012, 0.3, 0.9),
            TerrainKind::BrickPavers => (0.02, 1.0, 0.75),
            TerrainKind::Concrete => (0.015, 0.4, 0.85),
            TerrainKind::DirtMud => (0.10, 0.9, 0.3),
            TerrainKind::Grass => (0.05, 0.8, 0.55),
            TerrainKind::Gravel => (0.06, 1.5, 0.6),
            TerrainKind::Rock => (0.04, 2.5, 0.7),
            TerrainKind::Sand => (0.20, 0.6, 0.45),
            TerrainKind::SnowIce => (0.02, 0.2, 0.12),
        };
        Vti {
            resistance,
            roughness,
            friction,
        }
    }

    /// The states this kind can be in; the first is the default (used by
    /// [`World::uniform`], [`World::split`], [`World::step`]).
    pub fn states(self) -> &'static [TerrainState] {
        const DRY: TerrainState = TerrainState::plain("dry", 0.7);
        const WET_PAVED: TerrainState = TerrainState {
            name: "wet",
            probability: 0.3,
            resistance_mul: 1.0,
            roughness_mul: 1.0,
            friction_mul: 0.7,
            tint: [0.62, 0.63, 0.67],
        };
        const ASPHALT: [TerrainState; 2] = [DRY, WET_PAVED];
        const GRASS: [TerrainState; 2] = [
            DRY,
            TerrainState {
                name: "wet",
                probability: 0.3,
                resistance_mul: 1.1,
                roughness_mul: 1.0,
                friction_mul: 0.75,
                tint: [0.8, 0.86, 0.8],
            },
        ];
        const GRAVEL: [TerrainState; 2] = [
            TerrainState {
                name: "packed",
                probability: 0.5,
                resistance_mul: 0.8,
                roughness_mul: 0.9,
                friction_mul: 1.05,
                tint: [0.95, 0.95, 0.95],
            },
            TerrainState {
                name: "loose",
                probability: 0.5,
                resistance_mul: 1.3,
                roughness_mul: 1.2,
                friction_mul: 0.9,
                tint: [1.05, 1.04, 1.02],
            },
        ];
        const SAND: [TerrainState; 2] = [
            TerrainState {
                name: "loose",
                probability: 0.5,
                resistance_mul: 1.0,
                roughness_mul: 1.0,
                friction_mul: 1.0,
                tint: [1.03, 1.02, 1.0],
            },
            TerrainState {
                name: "packed",
                probability: 0.5,
                resistance_mul: 0.55,
                roughness_mul: 1.0,
                friction_mul: 1.2,
                tint: [0.88, 0.86, 0.84],
            },
        ];
        const DIRT: [TerrainState; 2] = [
            TerrainState {
                name: "mud",
                probability: 0.5,
                resistance_mul: 1.0,
                roughness_mul: 1.0,
                friction_mul: 1.0,
                tint: [0.85, 0.85, 0.85],
            },
            TerrainState {
                name: "dry",
                probability: 0.5,
                resistance_mul: 0.6,
                roughness_mul: 1.1,
                friction_mul: 1.8,
                tint: [1.15, 1.12, 1.08],
            },
        ];
        const ROCK: [TerrainState; 2] = [
            DRY,
            TerrainState {
                name: "wet",
                probability: 0.3,
                resistance_mul: 1.0,
                roughness_mul: 1.0,
                friction_mul: 0.75,
                tint: [0.7, 0.7, 0.73],
            },
        ];
        const SNOW: [TerrainState; 2] = [
            TerrainState::plain("ice", 0.6),
            TerrainState {
                name: "snow",
                probability: 0.4,
                resistance_mul: 2.0,
                roughness_mul: 1.5,
                friction_mul: 2.0,
                tint: [1.05, 1.05, 1.03],
            },
        ];
        match self {
            TerrainKind::Asphalt | TerrainKind::Concrete | TerrainKind::BrickPavers => &ASPHALT,
            TerrainKind::Grass => &GRASS,
            TerrainKind::Gravel => &GRAVEL,
            TerrainKind::Sand => &SAND,
            TerrainKind::DirtMud => &DIRT,
            TerrainKind::Rock => &ROCK,
            TerrainKind::SnowIce => &SNOW,
        }
    }
}

/// A terrain state: how it changes the nominal VTI and the look (tint) of a kind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TerrainState {
    pub name: &'static str,
    /// Chance of this state in [`World::generate`] (the states of a kind sum to 1).
    pub probability: f64,
    pub resistance_mul: f64,
    pub roughness_mul: f64,
    pub friction_mul: f64,
    /// RGB multiplier applied to the texture (wet ground is darker).
    pub tint: [f32; 3],
}

impl TerrainState {
    const fn plain(name: &'static str, probability: f64) -> TerrainState {
        TerrainState {
            name,
            probability,
            resistance_mul: 1.0,
            roughness_mul: 1.0,
            friction_mul: 1.0,
            tint: [1.0, 1.0, 1.0],
        }
    }
}

/// One terrain region with its true values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Region {
    /// Index of this region in [`World::regions`].
    pub id: u32,
    pub kind: TerrainKind,
    /// State name, one of `kind.states()` ("dry", "wet", "packed", "loose", "mud", ...).
    pub state: String,
    pub vti: Vti<f64>,
    /// Which texture (photo) of the kind; the texture set takes it modulo its count.
    pub texture_variant: u32,
    /// RGB brightness/colour multiplier (state and region variation).
    pub tint: [f32; 3],
}

/// A Voronoi seed point: every point of the generated area whose nearest seed this is
/// (and which no strip covers) belongs to `region`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Seed {
    pub x_m: f64,
    pub y_m: f64,
    pub region: u32,
}

/// A straight band (a rectangle): centre, direction of its long axis (radians from +x),
/// half length along that axis, half width across it. Boundaries are inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Strip {
    pub cx_m: f64,
    pub cy_m: f64,
    pub angle_rad: f64,
    pub half_length_m: f64,
    pub half_width_m: f64,
    pub region: u32,
}

impl Strip {
    /// Whether (x, y) lies in the band (inclusive).
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        let (along, across) = self.local(x_m, y_m);
        along.abs() <= self.half_length_m && across.abs() <= self.half_width_m
    }

    fn local(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        let (s, c) = self.angle_rad.sin_cos();
        let dx = x_m - self.cx_m;
        let dy = y_m - self.cy_m;
        (dx * c + dy * s, -dx * s + dy * c)
    }
}

/// The parameters [`World::generate`] was called with (kept in the truth file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerateParams {
    pub seed: u64,
    pub kinds: Vec<TerrainKind>,
    pub half_extent_m: f64,
}

/// How the ground is divided into regions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum Layout {
    /// Region 0 everywhere.
    Uniform,
    /// Region 0 where y > 0 (left of a vehicle driving along +x), region 1 where y ≤ 0.
    Split,
    /// Region 0 where x < x_step_m, region 1 where x ≥ x_step_m.
    Step { x_step_m: f64 },
    /// Voronoi patches plus strips over the square |x|, |y| ≤ half_extent_m.
    Patches {
        params: GenerateParams,
        seeds: Vec<Seed>,
        strips: Vec<Strip>,
    },
}

/// Serialized form of [`World`].
#[derive(Serialize, Deserialize)]
struct WorldFile {
    layout: Layout,
    regions: Vec<Region>,
    #[serde(default = "default_lighting")]
    lighting: f32,
}

fn default_lighting() -> f32 {
    1.0
}

/// The ground: layout, regions with their true VTI, and a lighting gain.
///
/// Serialize it (serde) to keep the truth of a drive; deserializing rebuilds the lookup.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(try_from = "WorldFile", into = "WorldFile")]
pub struct World {
    layout: Layout,
    regions: Vec<Region>,
    /// Lighting gain multiplying every ground and sky colour (e.g. 0.8–1.2), so companion
    /// drives over the same world can be lit differently.
    pub lighting: f32,
    index: LookupIndex,
}

/// Why a deserialized world was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    #[error("world has no regions")]
    NoRegions,
    #[error("region at position {position} has id {id}; ids must equal positions")]
    BadRegionId { position: usize, id: u32 },
    #[error("layout refers to region {region}, but there are only {n_regions} regions")]
    MissingRegion { region: u32, n_regions: usize },
    #[error("half_extent_m must be finite and positive, got {0}")]
    BadExtent(f64),
}

impl TryFrom<WorldFile> for World {
    type Error = WorldError;

    fn try_from(f: WorldFile) -> Result<World, WorldError> {
        let n_regions = f.regions.len();
        if n_regions == 0 {
            return Err(WorldError::NoRegions);
        }
        for (position, r) in f.regions.iter().enumerate() {
            if r.id as usize != position {
                return Err(WorldError::BadRegionId { position, id: r.id });
            }
        }
        let referenced: Vec<u32> = match &f.layout {
            Layout::Uniform => vec![0],
            Layout::Split | Layout::Step { .. } => vec![0, 1],
            Layout::Patches {
                params,
                seeds,
                strips,
            } => {
                if !(params.half_extent_m.is_finite() && params.half_extent_m > 0.0) {
                    return Err(WorldError::BadExtent(params.half_extent_m));
                }
                seeds
                    .iter()
                    .map(|s| s.region)
                    .chain(strips.iter().map(|s| s.region))
                    .collect()
            }
        };
        if let Some(&region) = referenced.iter().find(|&&r| r as usize >= n_regions) {
            return Err(WorldError::MissingRegion { region, n_regions });
        }
        let mut w = World {
            layout: f.layout,
            regions: f.regions,
            lighting: f.lighting,
            index: LookupIndex::default(),
        };
        w.rebuild();
        Ok(w)
    }
}

impl From<World> for WorldFile {
    fn from(w: World) -> WorldFile {
        WorldFile {
            layout: w.layout,
            regions: w.regions,
            lighting: w.lighting,
        }
    }
}

/// The region of `kind` in its default state with nominal values.
fn nominal_region(id: u32, kind: TerrainKind) -> Region {
    let state = kind.states()[0];
    let n = kind.nominal_vti();
    Region {
        id,
        kind,
        state: state.name.to_string(),
        vti: Vti {
            resistance: n.resistance * state.resistance_mul,
            roughness: n.roughness * state.roughness_mul,
            friction: n.friction * state.friction_mul,
        },
        texture_variant: 0,
        tint: state.tint,
    }
}

/// A region of a random kind from `kinds`, random state, ±10 % variation of each VTI value,
/// random texture variant and ±5 % brightness variation.
fn random_region(id: u32, kinds: &[TerrainKind], rng: &mut Xoshiro256PlusPlus) -> Region {
    let kind = kinds[rng.gen_range(0..kinds.len())];
    let states = kind.states();
    let mut pick: f64 = rng.gen();
    let mut state = states[states.len() - 1];
    for s in states {
        if pick < s.probability {
            state = *s;
            break;
        }
        pick -= s.probability;
    }
    let n = kind.nominal_vti();
    let mut vary = || 1.0 + rng.gen_range(-0.1..0.1);
    let vti = Vti {
        resistance: n.resistance * state.resistance_mul * vary(),
        roughness: n.roughness * state.roughness_mul * vary(),
        friction: (n.friction * state.friction_mul * vary()).min(1.5),
    };
    let brightness: f32 = 1.0 + rng.gen_range(-0.05..0.05);
    Region {
        id,
        kind,
        state: state.name.to_string(),
        vti,
        texture_variant: rng.gen_range(0..1024),
        tint: state.tint.map(|t| t * brightness),
    }
}

impl World {
    /// A generated world over |x|, |y| ≤ `half_extent_m` (clamped to ≥ 1 m) with regions of
    /// the given kinds (all kinds if `kinds` is empty), deterministic in `seed`.
    ///
    /// Patches: one seed per jittered 8 m grid cell (Voronoi regions ~5–15 m across).
    /// Strips: about one per 40 m of extent crossing the whole area at a random angle
    /// (2–5 m wide), and about one per 50 m parallel to x, 15–50 m long, 0.6–3 m wide, with
    /// one long edge within ±0.15 m of y = 0 (alternately on the left and right side).
    pub fn generate(seed: u64, kinds: &[TerrainKind], half_extent_m: f64) -> World {
        let half = if half_extent_m.is_finite() {
            half_extent_m.max(1.0)
        } else {
            1.0
        };
        let kinds: Vec<TerrainKind> = if kinds.is_empty() {
            TerrainKind::ALL.to_vec()
        } else {
            kinds.to_vec()
        };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut regions = Vec::new();
        let mut seeds = Vec::new();
        let spacing_m = 8.0;
        let n_cells = ((2.0 * half / spacing_m).ceil() as usize).max(1);
        let cell_m = 2.0 * half / n_cells as f64;
        for j in 0..n_cells {
            for i in 0..n_cells {
                let id = regions.len() as u32;
                regions.push(random_region(id, &kinds, &mut rng));
                seeds.push(Seed {
                    x_m: -half + (i as f64 + rng.gen::<f64>()) * cell_m,
                    y_m: -half + (j as f64 + rng.gen::<f64>()) * cell_m,
                    region: id,
                });
            }
        }
        let mut strips = Vec::new();
        let n_cross = ((2.0 * half / 40.0).round() as usize).max(2);
        for _ in 0..n_cross {
            let id = regions.len() as u32;
            regions.push(random_region(id, &kinds, &mut rng));
            strips.push(Strip {
                cx_m: rng.gen_range(-0.8..0.8) * half,
                cy_m: rng.gen_range(-0.8..0.8) * half,
                angle_rad: rng.gen_range(0.0..std::f64::consts::PI),
                half_length_m: 3.0 * half,
                half_width_m: rng.gen_range(1.0..2.5),
                region: id,
            });
        }
        let n_parallel = ((2.0 * half / 50.0).round() as usize).max(2);
        for k in 0..n_parallel {
            let id = regions.len() as u32;
            regions.push(random_region(id, &kinds, &mut rng));
            let half_width_m = rng.gen_range(0.3..1.5);
            let side = if k % 2 == 0 { 1.0 } else { -1.0 };
            let half_length_m = rng.gen_range(7.5..25.0_f64).min(half);
            strips.push(Strip {
                cx_m: rng.gen_range(-1.0..1.0) * (half - half_length_m).max(0.0),
                cy_m: side * (half_width_m + rng.gen_range(-0.15..0.15)),
                angle_rad: 0.0,
                half_length_m,
                half_width_m,
                region: id,
            });
        }
        let mut w = World {
            layout: Layout::Patches {
                params: GenerateParams {
                    seed,
                    kinds,
                    half_extent_m: half,
                },
                seeds,
                strips,
            },
            regions,
            lighting: 1.0,
            index: LookupIndex::default(),
        };
        w.rebuild();
        w
    }

    /// One region of `kind` (default state, nominal values) everywhere.
    pub fn uniform(kind: TerrainKind) -> World {
        World {
            layout: Layout::Uniform,
            regions: vec![nominal_region(0, kind)],
            lighting: 1.0,
            index: LookupIndex::default(),
        }
    }

    /// `left_kind` where y > 0 (region 0), `right_kind` where y ≤ 0 (region 1), both in
    /// their default state with nominal values.
    pub fn split(left_kind: TerrainKind, right_kind: TerrainKind) -> World {
        World {
            layout: Layout::Split,
            regions: vec![nominal_region(0, left_kind), nominal_region(1, right_kind)],
            lighting: 1.0,
            index: LookupIndex::default(),
        }
    }

    /// `kind_before` where x < `x_step_m` (region 0), `kind_after` where x ≥ `x_step_m`
    /// (region 1), both in their default state with nominal values.
    pub fn step(kind_before: TerrainKind, kind_after: TerrainKind, x_step_m: f64) -> World {
        World {
            layout: Layout::Step { x_step_m },
            regions: vec![
                nominal_region(0, kind_before),
                nominal_region(1, kind_after),
            ],
            lighting: 1.0,
            index: LookupIndex::default(),
        }
    }

    /// The same world with another lighting gain.
    pub fn with_lighting(mut self, lighting: f32) -> World {
        self.lighting = lighting;
        self
    }

    /// Rebuilds the lookup index from the layout (done by every constructor and by
    /// deserialization; call it only after changing a world by hand).
    pub fn rebuild(&mut self) {
        self.index = match &self.layout {
            Layout::Patches {
                params,
                seeds,
                strips,
            } => build_index(params.half_extent_m, seeds, strips),
            _ => LookupIndex::default(),
        };
    }

    /// The layout.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// All regions; `regions()[r.id as usize] == r`.
    pub fn regions(&self) -> &[Region] {
        &self.regions
    }

    /// Index into [`World::regions`] of the region at ground point (x, y) in odom.
    #[inline]
    pub fn region_index_at(&self, x_m: f64, y_m: f64) -> usize {
        match &self.layout {
            Layout::Uniform => 0,
            Layout::Split => usize::from(y_m <= 0.0),
            Layout::Step { x_step_m } => usize::from(x_m >= *x_step_m),
            Layout::Patches { seeds, strips, .. } => self.patches_lookup(seeds, strips, x_m, y_m),
        }
    }

    /// The region at ground point (x, y) in odom. O(1).
    pub fn region_at(&self, x_m: f64, y_m: f64) -> &Region {
        let i = self.region_index_at(x_m, y_m);
        // Constructors and deserialization guarantee a non-empty region list and valid
        // indices; the fallback to region 0 only keeps this free of panics.
        self.regions.get(i).unwrap_or(&self.regions[0])
    }

    /// The true VTI at ground point (x, y) in odom.
    pub fn vti_at(&self, x_m: f64, y_m: f64) -> Vti<f64> {
        self.region_at(x_m, y_m).vti
    }

    fn patches_lookup(&self, seeds: &[Seed], strips: &[Strip], x_m: f64, y_m: f64) -> usize {
        let ix = &self.index;
        if ix.n_side == 0 {
            return brute_force_lookup(seeds, strips, x_m, y_m);
        }
        let h = ix.half_extent_m;
        // max/min (not clamp) so that NaN maps onto the border instead of panicking.
        let x = x_m.max(-h).min(h);
        let y = y_m.max(-h).min(h);
        let last = ix.n_side - 1;
        let bi = (((x + h) * ix.inv_bucket_m) as usize).min(last);
        let bj = (((y + h) * ix.inv_bucket_m) as usize).min(last);
        let k = bj * ix.n_side + bi;
        if let Some(&r) = ix.pure_region.get(k) {
            if r != u32::MAX {
                return r as usize;
            }
        }
        let Some(b) = ix.buckets.get(k) else {
            return brute_force_lookup(seeds, strips, x, y);
        };
        let st = b.strips_start as usize;
        let strip_ids = ix
            .strip_ids
            .get(st..st + b.strips_len as usize)
            .unwrap_or(&[]);
        for &s in strip_ids.iter().rev() {
            if let (Some(strip), Some(&[c, sn])) =
                (strips.get(s as usize), ix.strip_cos_sin.get(s as usize))
            {
                let dx = x - strip.cx_m;
                let dy = y - strip.cy_m;
                if (dx * c + dy * sn).abs() <= strip.half_length_m
                    && (dy * c - dx * sn).abs() <= strip.half_width_m
                {
                    return strip.region as usize;
                }
            }
        }
        let ss = b.seeds_start as usize;
        let seed_ids = ix
            .seed_ids
            .get(ss..ss + b.seeds_len as usize)
            .unwrap_or(&[]);
        if let [only] = seed_ids {
            return seeds.get(*only as usize).map_or(0, |s| s.region as usize);
        }
        let mut best = f64::INFINITY;
        let mut best_region = 0;
        for &s in seed_ids {
            if let Some(seed) = seeds.get(s as usize) {
                let d = (seed.x_m - x).powi(2) + (seed.y_m - y).powi(2);
                if d < best {
                    best = d;
                    best_region = seed.region as usize;
                }
            }
        }
        best_region
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Plain reference: the last strip (in list order) containing the point wins, else the
    /// nearest seed, lowest index on ties; written independently of the library helpers.
    fn reference(seeds: &[Seed], strips: &[Strip], x: f64, y: f64) -> u32 {
        let mut hit = None;
        for s in strips {
            let dx = x - s.cx_m;
            let dy = y - s.cy_m;
            let along = dx * s.angle_rad.cos() + dy * s.angle_rad.sin();
            let across = -dx * s.angle_rad.sin() + dy * s.angle_rad.cos();
            if along.abs() <= s.half_length_m && across.abs() <= s.half_width_m {
                hit = Some(s.region);
            }
        }
        if let Some(r) = hit {
            return r;
        }
        let mut best = (f64::INFINITY, 0);
        for s in seeds {
            let d = ((s.x_m - x).powi(2) + (s.y_m - y).powi(2)).sqrt();
            if d < best.0 {
                best = (d, s.region);
            }
        }
        best.1
    }

    #[test]
    fn names_round_trip_and_serde_matches() {
        for k in TerrainKind::ALL {
            assert_eq!(TerrainKind::from_name(k.name()), Some(k));
            assert_eq!(TerrainKind::ALL[k.index()], k);
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{}\"", k.name()));
        }
        assert_eq!(TerrainKind::from_name("lava"), None);
    }

    #[test]
    fn state_probabilities_sum_to_one() {
        for k in TerrainKind::ALL {
            let p: f64 = k.states().iter().map(|s| s.probability).sum();
            assert!((p - 1.0).abs() < 1e-12, "{k:?}");
        }
    }

    #[test]
    fn region_at_matches_brute_force() {
        let w = World::generate(7, &[], 60.0);
        let Layout::Patches { seeds, strips, .. } = w.layout() else {
            panic!("generate must make patches")
        };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(99);
        let mut n_strip_hits = 0;
        for _ in 0..20_000 {
            let x = rng.gen_range(-60.0..60.0);
            let y = rng.gen_range(-60.0..60.0);
            let want = reference(seeds, strips, x, y);
            let got = w.region_at(x, y);
            assert_eq!(got.id, want, "at ({x}, {y})");
            if strips.iter().any(|s| s.region == want) {
                n_strip_hits += 1;
            }
        }
        assert!(n_strip_hits > 100, "strips should cover some ground");
        // Region size: ~8 m cells, so ~ (120/8)^2 seeds.
        assert_eq!(seeds.len(), 15 * 15);
        // Most buckets answer without a search.
        let pure = w
            .index
            .pure_region
            .iter()
            .filter(|&&r| r != u32::MAX)
            .count();
        assert!(pure * 2 > w.index.pure_region.len(), "pure {pure}");
    }

    #[test]
    fn region_at_matches_brute_force_on_bucket_edges_and_other_sizes() {
        for (seed, half) in [(1, 1.0), (2, 3.3), (3, 17.25), (4, 230.0)] {
            let w = World::generate(seed, &[], half);
            let Layout::Patches { seeds, strips, .. } = w.layout() else {
                panic!("generate must make patches")
            };
            let bucket = 1.0 / w.index.inv_bucket_m;
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
            for _ in 0..4000 {
                // Points on bucket edges and corners, and just beside them.
                let i = rng.gen_range(0..=w.index.n_side) as f64;
                let j = rng.gen_range(0..=w.index.n_side) as f64;
                let jitter = [0.0, 1e-9, -1e-9, 0.5 * bucket][rng.gen_range(0..4)];
                let x = (-half + i * bucket + jitter).clamp(-half, half);
                let y = (-half + j * bucket + rng.gen_range(0.0..bucket)).clamp(-half, half);
                let (x, y) = if rng.gen() { (x, y) } else { (y, x) };
                assert_eq!(
                    w.region_at(x, y).id,
                    reference(seeds, strips, x, y),
                    "({x}, {y})"
                );
            }
        }
    }

    #[test]
    fn strips_along_x_split_the_wheels_somewhere() {
        let w = World::generate(3, &[TerrainKind::Asphalt, TerrainKind::Grass], 150.0);
        let half_track = 0.225;
        let mut differ = 0;
        let mut x = -150.0;
        while x < 150.0 {
            if w.region_at(x, half_track).id != w.region_at(x, -half_track).id {
                differ += 1;
            }
            x += 0.5;
        }
        // Some but not all of the line y=0 has different ground under the two wheels.
        assert!(differ > 20 && differ < 550, "differ = {differ}");
    }

    #[test]
    fn generated_vti_within_ten_percent_of_state_values() {
        let w = World::generate(11, &[], 40.0);
        for r in w.regions() {
            let n = r.kind.nominal_vti();
            let st = r
                .kind
                .states()
                .iter()
                .find(|s| s.name == r.state)
                .expect("state belongs to the kind");
            let ratio = r.vti.resistance / (n.resistance * st.resistance_mul);
            assert!((0.9..=1.1).contains(&ratio), "{r:?}");
            let ratio = r.vti.roughness / (n.roughness * st.roughness_mul);
            assert!((0.9..=1.1).contains(&ratio), "{r:?}");
            assert!(r.vti.friction > 0.0 && r.vti.friction <= 1.5);
        }
        let wet = w.regions().iter().filter(|r| r.state == "wet").count();
        assert!(wet > 0);
    }

    #[test]
    fn split_and_step_boundaries() {
        let w = World::split(TerrainKind::Grass, TerrainKind::Asphalt);
        assert_eq!(w.region_at(5.0, 0.01).kind, TerrainKind::Grass);
        assert_eq!(w.region_at(5.0, 0.0).kind, TerrainKind::Asphalt);
        assert_eq!(w.region_at(-3.0, -0.01).kind, TerrainKind::Asphalt);

        let w = World::step(TerrainKind::Asphalt, TerrainKind::Sand, 10.0);
        assert_eq!(w.vti_at(9.99, 3.0), TerrainKind::Asphalt.nominal_vti());
        // Sand's default state is "loose", whose multipliers are all 1.
        assert_eq!(w.vti_at(10.0, -3.0), TerrainKind::Sand.nominal_vti());
        assert_eq!(w.vti_at(10.0, -3.0).resistance, 0.20);
        assert_eq!(w.region_at(100.0, 0.0).state, "loose");

        let w = World::uniform(TerrainKind::SnowIce);
        assert_eq!(w.vti_at(-1e6, 1e6).friction, 0.12);
    }

    #[test]
    fn serde_round_trip_keeps_lookup() {
        let w = World::generate(5, &[], 50.0).with_lighting(0.9);
        let json = serde_json::to_string(&w).unwrap();
        assert!(json.len() < 200_000, "truth file too big: {}", json.len());
        let back: World = serde_json::from_str(&json).unwrap();
        assert_eq!(back.lighting, 0.9);
        // serde_json's default float parser may be 1 ULP off, so compare with a tolerance.
        assert_eq!(back.regions().len(), w.regions().len());
        for (a, b) in back.regions().iter().zip(w.regions()) {
            assert_eq!(
                (a.id, a.kind, &a.state, a.texture_variant),
                (b.id, b.kind, &b.state, b.texture_variant)
            );
            assert!((a.vti.resistance - b.vti.resistance).abs() < 1e-12);
            assert!((a.vti.roughness - b.vti.roughness).abs() < 1e-12);
            assert!((a.vti.friction - b.vti.friction).abs() < 1e-12);
            assert!((0..3).all(|c| (a.tint[c] - b.tint[c]).abs() < 1e-6));
        }
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        for _ in 0..5000 {
            let x = rng.gen_range(-70.0..70.0);
            let y = rng.gen_range(-70.0..70.0);
            assert_eq!(back.region_at(x, y).id, w.region_at(x, y).id);
        }
        let bad = json.replacen("\"id\":0,", "\"id\":7,", 1);
        assert!(serde_json::from_str::<World>(&bad).is_err());
        let empty = r#"{"layout":{"type":"uniform"},"regions":[],"lighting":1.0}"#;
        assert!(serde_json::from_str::<World>(empty).is_err());
        for w in [
            World::split(TerrainKind::Rock, TerrainKind::Sand),
            World::step(TerrainKind::Rock, TerrainKind::Sand, 4.0),
        ] {
            let back: World = serde_json::from_str(&serde_json::to_string(&w).unwrap()).unwrap();
            assert_eq!(back.region_at(4.5, -1.0), w.region_at(4.5, -1.0));
            assert_eq!(back.region_at(3.5, 1.0), w.region_at(3.5, 1.0));
        }
    }

    #[test]
    fn generate_is_deterministic_and_outside_is_clamped() {
        let a = World::generate(42, &[TerrainKind::Gravel, TerrainKind::Sand], 30.0);
        let b = World::generate(42, &[TerrainKind::Gravel, TerrainKind::Sand], 30.0);
        assert_eq!(a.regions(), b.regions());
        assert!(a
            .regions()
            .iter()
            .all(|r| matches!(r.kind, TerrainKind::Gravel | TerrainKind::Sand)));
        assert_eq!(a.region_at(1000.0, 5.0).id, a.region_at(30.0, 5.0).id);
        let _ = a.region_at(f64::NAN, f64::INFINITY);
    }
}
