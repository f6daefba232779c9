//! The lookup grid of a `Patches` world: which seeds and strips can own each bucket, so that
//! finding a point's region checks a few candidates, not every seed.

use crate::truth::world::{Seed, Strip};
use rayon::iter::{IntoParallelIterator, ParallelIterator};
/// Per-bucket candidate lists (ranges into the flat arrays of [`LookupIndex`]).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Bucket {
    pub(super) seeds_start: u32,
    pub(super) seeds_len: u32,
    pub(super) strips_start: u32,
    pub(super) strips_len: u32,
}

/// The rebuilt-on-load lookup grid of a `Patches` layout.
#[derive(Debug, Clone, Default)]
pub(super) struct LookupIndex {
    pub(super) half_extent_m: f64,
    pub(super) inv_bucket_m: f64,
    pub(super) n_side: usize,
    /// (n_side * n_side): the region of a bucket that one seed owns entirely with no strip
    /// touching it, or that lies entirely inside its last (winning) strip, else `u32::MAX`
    /// (the fast path of the lookup).
    pub(super) pure_region: Vec<u32>,
    /// (n_side * n_side), row-major with y as row.
    pub(super) buckets: Vec<Bucket>,
    pub(super) seed_ids: Vec<u32>,
    pub(super) strip_ids: Vec<u32>,
    /// (cos, sin) of each strip's angle, by strip index.
    pub(super) strip_cos_sin: Vec<[f64; 2]>,
}

/// Reference lookup: last strip containing the point, else the nearest seed (lowest index
/// on ties).
pub(super) fn brute_force_lookup(seeds: &[Seed], strips: &[Strip], x_m: f64, y_m: f64) -> usize {
    if let Some(s) = strips.iter().rev().find(|s| s.contains(x_m, y_m)) {
        return s.region as usize;
    }
    let mut best = f64::INFINITY;
    let mut best_region = 0;
    for seed in seeds {
        let d = (seed.x_m - x_m).powi(2) + (seed.y_m - y_m).powi(2);
        if d < best {
            best = d;
            best_region = seed.region as usize;
        }
    }
    best_region
}

/// Buckets per block side in [`build_index`].
pub(super) const BLOCK: usize = 8;

/// Indices of `seeds` that can be nearest to some point of the axis-aligned box with centre
/// (cx, cy) and half side `half`, chosen among `pool`. For the box's half-diagonal r, the
/// seed nearest to any point p of the box is within d_min(c) + 2r of the centre c
/// (d_min(c) = distance from c to its nearest seed); of those, a seed s is dropped when
/// another candidate is strictly closer than s at all four corners (the box then lies in
/// the open half-plane where the other one wins, so s is never nearest). `prune` enables
/// that second step.
pub(super) fn seed_candidates(
    seeds: &[Seed],
    pool: &[u32],
    cx: f64,
    cy: f64,
    half: f64,
    prune: bool,
) -> Vec<u32> {
    let r = half * std::f64::consts::SQRT_2;
    let d2 = |k: u32, x: f64, y: f64| {
        seeds
            .get(k as usize)
            .map_or(f64::INFINITY, |s| (s.x_m - x).powi(2) + (s.y_m - y).powi(2))
    };
    let d_min = pool
        .iter()
        .map(|&k| d2(k, cx, cy))
        .fold(f64::INFINITY, f64::min)
        .sqrt();
    let limit = (d_min + 2.0 * r) * (1.0 + 1e-9) + 1e-9;
    let near: Vec<u32> = pool
        .iter()
        .copied()
        .filter(|&k| d2(k, cx, cy) <= limit * limit)
        .collect();
    if !prune || near.len() <= 1 {
        return near;
    }
    let corners = [
        (cx - half, cy - half),
        (cx + half, cy - half),
        (cx - half, cy + half),
        (cx + half, cy + half),
    ];
    near.iter()
        .copied()
        .filter(|&k| {
            !near.iter().any(|&o| {
                o != k
                    && corners
                        .iter()
                        .all(|&(x, y)| d2(o, x, y) < d2(k, x, y) * (1.0 - 1e-12) - 1e-12)
            })
        })
        .collect()
}

/// Indices of `strips` (among `pool`) that may touch the box with centre (cx, cy) and half
/// diagonal r: the centre is within r of the rectangle along both its axes (conservative).
pub(super) fn strip_candidates(
    strips: &[Strip],
    pool: &[u32],
    cx: f64,
    cy: f64,
    r: f64,
) -> Vec<u32> {
    pool.iter()
        .copied()
        .filter(|&k| {
            strips.get(k as usize).is_some_and(|s| {
                let (along, across) = s.local(cx, cy);
                along.abs() <= s.half_length_m + r + 1e-9
                    && across.abs() <= s.half_width_m + r + 1e-9
            })
        })
        .collect()
}

/// Builds the bucket grid (1 m buckets, at most 400 × 400). Buckets are processed in
/// blocks of [`BLOCK`] × [`BLOCK`]: a block's candidate seeds and strips are found among
/// all of them, each bucket's among its block's (see [`seed_candidates`]), so the cost is
/// O(n_blocks · n_seeds + n_buckets · block candidates).
pub(super) fn build_index(half_extent_m: f64, seeds: &[Seed], strips: &[Strip]) -> LookupIndex {
    let n_side = ((2.0 * half_extent_m).ceil() as usize).clamp(1, 400);
    let bucket_m = 2.0 * half_extent_m / n_side as f64;
    let half_bucket = bucket_m / 2.0;
    let n_blocks = n_side.div_ceil(BLOCK);
    let all_seeds: Vec<u32> = (0..seeds.len() as u32).collect();
    let all_strips: Vec<u32> = (0..strips.len() as u32).collect();
    let centre = |i: usize| -half_extent_m + (i as f64 + 0.5) * bucket_m;
    // Per block row: per bucket (row-major within the row of blocks) its candidate lists.
    // ((row, column), (pure region, seed candidates, strip candidates)) per bucket.
    type Entry = ((usize, usize), (u32, Vec<u32>, Vec<u32>));
    type Lists = Vec<Entry>;
    let block_rows: Vec<Lists> = (0..n_blocks)
        .into_par_iter()
        .map(|bj| {
            let mut out = Vec::new();
            for bi in 0..n_blocks {
                let (i0, j0) = (bi * BLOCK, bj * BLOCK);
                let (i1, j1) = ((i0 + BLOCK).min(n_side), (j0 + BLOCK).min(n_side));
                let bcx = -half_extent_m + (i0 + i1) as f64 * half_bucket;
                let bcy = -half_extent_m + (j0 + j1) as f64 * half_bucket;
                let bhalf = (i1 - i0).max(j1 - j0) as f64 * half_bucket;
                let block_seeds = seed_candidates(seeds, &all_seeds, bcx, bcy, bhalf, false);
                let block_strips = strip_candidates(
                    strips,
                    &all_strips,
                    bcx,
                    bcy,
                    bhalf * std::f64::consts::SQRT_2,
                );
                for j in j0..j1 {
                    for i in i0..i1 {
                        let (cx, cy) = (centre(i), centre(j));
                        let s = seed_candidates(seeds, &block_seeds, cx, cy, half_bucket, true);
                        let t = strip_candidates(
                            strips,
                            &block_strips,
                            cx,
                            cy,
                            half_bucket * std::f64::consts::SQRT_2,
                        );
                        // A bucket entirely inside its last (winning) strip belongs to it.
                        let inside_last =
                            t.last().and_then(|&k| strips.get(k as usize)).filter(|st| {
                                [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)]
                                    .iter()
                                    .all(|(sx, sy)| {
                                        st.contains(cx + sx * half_bucket, cy + sy * half_bucket)
                                    })
                            });
                        let pure = match (inside_last, s.as_slice(), t.is_empty()) {
                            (Some(st), _, _) => st.region,
                            (None, [only], true) => {
                                seeds.get(*only as usize).map_or(u32::MAX, |sd| sd.region)
                            }
                            _ => u32::MAX,
                        };
                        out.push(((j, i), (pure, s, t)));
                    }
                }
            }
            out
        })
        .collect();
    let mut lists: Vec<Entry> = block_rows.into_iter().flatten().collect();
    lists.sort_by_key(|(k, _)| *k);
    let mut ix = LookupIndex {
        half_extent_m,
        inv_bucket_m: 1.0 / bucket_m,
        n_side,
        pure_region: Vec::with_capacity(n_side * n_side),
        buckets: Vec::with_capacity(n_side * n_side),
        seed_ids: Vec::new(),
        strip_ids: Vec::new(),
        strip_cos_sin: strips
            .iter()
            .map(|s| {
                let (sn, c) = s.angle_rad.sin_cos();
                [c, sn]
            })
            .collect(),
    };
    for (_, (pure, seed_ids, strip_ids)) in lists {
        ix.pure_region.push(pure);
        ix.buckets.push(Bucket {
            seeds_start: ix.seed_ids.len() as u32,
            seeds_len: seed_ids.len() as u32,
            strips_start: ix.strip_ids.len() as u32,
            strips_len: strip_ids.len() as u32,
        });
        ix.seed_ids.extend(seed_ids);
        ix.strip_ids.extend(strip_ids);
    }
    tracing::debug!(
        n_side,
        n_pure = ix.pure_region.iter().filter(|&&r| r != u32::MAX).count(),
        bucket_m,
        n_seed_refs = ix.seed_ids.len(),
        n_strip_refs = ix.strip_ids.len(),
        "world lookup index built"
    );
    ix
}
