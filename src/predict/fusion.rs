//! Fusion over time in the ground frame: a rolling terrain map in `odom`. A patch of ground is
//! seen in many frames, from far to near, before the wheels reach it; each chip prediction is
//! spread over the map cells its ground footprint covers, weighted by its confidence and by
//! how near the view was, and a cell's value is the weighted geometric mean of what was seen
//! there (the contract's error is relative, so values are averaged in log space). The map is
//! what a planner reads (`run --out` publishes it as `nav_msgs/OccupancyGrid`); each chip's
//! *fused* value is the map's value over its footprint once its own frame is added.
//!
//! The map is a square window of cells that moves with the vehicle ([`TerrainMap::recentre`]):
//! cells that leave it are forgotten, so memory is fixed however long the drive.

use crate::geometry::Footprint;
use crate::labels::Labeler;
use crate::predict::{ChipOut, FramePrediction};
use crate::vti::Vti;
use serde::{Deserialize, Serialize};

/// Settings of the terrain map. [`MapParams::default`] lists the defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MapParams {
    /// Cell side (m): 0.25.
    pub cell_m: f64,
    /// Side of the square window kept around the vehicle (m): 40.
    pub size_m: f64,
    /// Views nearer than this count fully; a view at range r beyond it counts
    /// `(near_m / r)²` (m): 2.
    pub near_m: f64,
    /// Values are floored here before their logarithm is taken: 1e-4.
    pub floor: f64,
}

impl Default for MapParams {
    fn default() -> Self {
        Self {
            cell_m: 0.25,
            size_m: 40.0,
            near_m: 2.0,
            floor: 1e-4,
        }
    }
}

/// One cell: per value, the total weight and the weighted sum of logarithms; and whether a
/// known chip was seen there.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Cell {
    weight: [f32; 3],
    log_sum: [f32; 3],
    known: bool,
}

impl Cell {
    fn value(&self, k: usize) -> Option<f64> {
        (self.weight[k] > 0.0).then(|| f64::from(self.log_sum[k] / self.weight[k]).exp())
    }
}

/// The rolling terrain map.
#[derive(Debug, Clone)]
pub struct TerrainMap {
    params: MapParams,
    /// Cells a side.
    n: usize,
    /// Index (in cells, from the odom origin) of the window's lower-left cell.
    origin: (i64, i64),
    /// `(n, n)` row-major, y as row.
    cells: Vec<Cell>,
    /// Cell indices of the last rasterised footprint (scratch).
    scratch: Vec<usize>,
}

impl TerrainMap {
    /// An empty map with its window centred on the odom origin.
    pub fn new(params: MapParams) -> Self {
        let n = ((params.size_m / params.cell_m).round() as usize).max(1);
        let mut map = Self {
            params,
            n,
            origin: (0, 0),
            cells: vec![Cell::default(); n * n],
            scratch: Vec::new(),
        };
        map.origin = map.origin_for(0.0, 0.0);
        map
    }

    pub fn params(&self) -> &MapParams {
        &self.params
    }

    fn origin_for(&self, x: f64, y: f64) -> (i64, i64) {
        let half = (self.n / 2) as i64;
        (
            (x / self.params.cell_m).floor() as i64 - half,
            (y / self.params.cell_m).floor() as i64 - half,
        )
    }

    /// Moves the window to be centred on `(x, y)` (odom, m), keeping the cells still inside.
    pub fn recentre(&mut self, x: f64, y: f64) {
        if !(x.is_finite() && y.is_finite()) {
            return;
        }
        let new = self.origin_for(x, y);
        if new == self.origin {
            return;
        }
        let n = self.n as i64;
        let (dx, dy) = (new.0 - self.origin.0, new.1 - self.origin.1);
        let mut cells = vec![Cell::default(); self.cells.len()];
        if dx.abs() < n && dy.abs() < n {
            for j in 0..n {
                let oj = j + dy;
                if !(0..n).contains(&oj) {
                    continue;
                }
                for i in 0..n {
                    let oi = i + dx;
                    if (0..n).contains(&oi) {
                        cells[(j * n + i) as usize] = self.cells[(oj * n + oi) as usize];
                    }
                }
            }
        }
        self.cells = cells;
        self.origin = new;
    }

    /// The cell indices whose centres lie inside `fp` (at least the one under its centre),
    /// into `self.scratch`.
    fn rasterise(&mut self, fp: &Footprint) {
        self.scratch.clear();
        let c = self.params.cell_m;
        let b = fp.aabb();
        let n = self.n as i64;
        let i0 = ((b.min.x / c).floor() as i64 - self.origin.0).max(0);
        let i1 = ((b.max.x / c).floor() as i64 - self.origin.0).min(n - 1);
        let j0 = ((b.min.y / c).floor() as i64 - self.origin.1).max(0);
        let j1 = ((b.max.y / c).floor() as i64 - self.origin.1).min(n - 1);
        for j in j0..=j1 {
            for i in i0..=i1 {
                let p = nalgebra::Point2::new(
                    ((self.origin.0 + i) as f64 + 0.5) * c,
                    ((self.origin.1 + j) as f64 + 0.5) * c,
                );
                if fp.contains(&p) {
                    self.scratch.push((j * n + i) as usize);
                }
            }
        }
        if self.scratch.is_empty() {
            let i = (fp.centre.x / c).floor() as i64 - self.origin.0;
            let j = (fp.centre.y / c).floor() as i64 - self.origin.1;
            if (0..n).contains(&i) && (0..n).contains(&j) {
                self.scratch.push((j * n + i) as usize);
            }
        }
    }

    /// The weight of a view at `range_m` with `confidence`.
    pub fn view_weight(&self, confidence: f64, range_m: f64) -> f64 {
        let near = self.params.near_m / range_m.max(self.params.near_m);
        confidence.clamp(1e-3, 1.0) * near * near
    }

    /// Adds one chip's prediction over its footprint.
    pub fn add(&mut self, fp: &Footprint, chip: &ChipOut) {
        let values = chip.vti.to_array();
        if values.iter().all(Option::is_none) {
            return;
        }
        let w = self.view_weight(chip.confidence, fp.range_m) as f32;
        let floor = self.params.floor;
        self.rasterise(fp);
        for &i in &self.scratch {
            let cell = &mut self.cells[i];
            for (k, v) in values.iter().enumerate() {
                if let Some(v) = v.filter(|v| v.is_finite()) {
                    cell.weight[k] += w;
                    cell.log_sum[k] += w * v.max(floor).ln() as f32;
                }
            }
            cell.known |= chip.known;
        }
    }

    /// The fused values over `fp`: the weighted geometric mean over its cells; `None` where
    /// no view gave that value.
    pub fn fused(&mut self, fp: &Footprint) -> Vti<Option<f64>> {
        self.rasterise(fp);
        let mut out = [None; 3];
        for (k, slot) in out.iter_mut().enumerate() {
            let (mut w, mut s) = (0.0f64, 0.0f64);
            for &i in &self.scratch {
                let c = &self.cells[i];
                w += f64::from(c.weight[k]);
                s += f64::from(c.log_sum[k]);
            }
            if w > 0.0 {
                *slot = Some((s / w).exp());
            }
        }
        Vti::from_array(out)
    }

    /// Adds one frame's chips (each with its footprint, `None` where it has none) and then
    /// writes each chip's fused values into it.
    pub fn add_frame(&mut self, chips: &mut [ChipOut], footprints: &[Option<Footprint>]) {
        for (c, fp) in chips.iter().zip(footprints) {
            if let Some(fp) = fp {
                self.add(fp, c);
            }
        }
        for (c, fp) in chips.iter_mut().zip(footprints) {
            c.fused = fp.as_ref().map(|fp| self.fused(fp));
        }
    }

    /// The map as `(n, n)` cells, row-major with y as row, from the window's lower-left
    /// corner `origin_m` (odom, m): each cell's fused value of VTI `k` (0 resistance, 1
    /// roughness, 2 friction) and whether a known chip was seen there.
    pub fn layer(&self, k: usize) -> MapLayer {
        MapLayer {
            origin_m: [
                self.origin.0 as f64 * self.params.cell_m,
                self.origin.1 as f64 * self.params.cell_m,
            ],
            cell_m: self.params.cell_m,
            n: self.n,
            values: self
                .cells
                .iter()
                .map(|c| c.value(k).filter(|_| c.known))
                .collect(),
        }
    }
}

/// Adds a frame's predictions to the terrain map (its window moved to the vehicle, the chips'
/// footprints found by the labeler's camera model and the pose known at the frame's time, so
/// that a replayed drive fuses as the robot did live) and writes their fused values in.
pub fn fuse_frame<T>(
    map: &mut TerrainMap,
    labeler: &Labeler<T>,
    stamp_ns: i64,
    pred: &mut FramePrediction,
) {
    if let Some(pose) = labeler.pose_known_at(stamp_ns) {
        map.recentre(pose.x, pose.y);
    }
    let boxes: Vec<_> = pred.chips.iter().map(ChipOut::chip).collect();
    let fps = labeler.footprints(stamp_ns, &boxes);
    map.add_frame(&mut pred.chips, &fps);
}

/// One VTI of the map: `(n, n)` cells from `origin_m`, `None` where nothing known was seen.
#[derive(Debug, Clone, PartialEq)]
pub struct MapLayer {
    pub origin_m: [f64; 2],
    pub cell_m: f64,
    pub n: usize,
    pub values: Vec<Option<f64>>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point2;

    fn square(x: f64, y: f64, side: f64, range_m: f64) -> Footprint {
        Footprint {
            corners: [
                Point2::new(x, y),
                Point2::new(x + side, y),
                Point2::new(x + side, y + side),
                Point2::new(x, y + side),
            ],
            centre: Point2::new(x + side / 2.0, y + side / 2.0),
            range_m,
        }
    }

    fn chip(r: f64, conf: f64) -> ChipOut {
        ChipOut {
            x: 0,
            y: 0,
            w: 24,
            h: 24,
            vti: crate::vti::Vti {
                resistance: Some(r),
                roughness: None,
                friction: Some(0.5),
            },
            confidence: conf,
            exemplar: 0,
            known: true,
            reason: None,
            fused: None,
        }
    }

    #[test]
    fn a_near_view_outweighs_a_far_one_in_log_space() {
        let mut m = TerrainMap::new(MapParams::default());
        let fp_far = square(1.0, 1.0, 1.0, 8.0);
        let fp_near = square(1.0, 1.0, 1.0, 2.0);
        m.add(&fp_far, &chip(0.2, 0.8));
        m.add(&fp_near, &chip(0.02, 0.8));
        // weights (2/8)^2 = 1/16 and 1: the weighted mean of the logarithms, written out
        let want = ((0.2f64.ln() / 16.0 + 0.02f64.ln()) / (1.0 / 16.0 + 1.0)).exp();
        let got = m.fused(&fp_near);
        assert!((got[0].unwrap() - want).abs() < 1e-5, "{got:?} vs {want}");
        assert_eq!(got[1], None);
        assert!((got[2].unwrap() - 0.5).abs() < 1e-6);
        // 4 x 4 cells of 0.25 m inside a 1 m square
        m.rasterise(&fp_near);
        assert_eq!(m.scratch.len(), 16);
    }

    #[test]
    fn confidence_weighs_views() {
        let mut m = TerrainMap::new(MapParams::default());
        let fp = square(-3.0, 2.0, 0.5, 1.0);
        m.add(&fp, &chip(0.1, 0.9));
        m.add(&fp, &chip(0.01, 0.1));
        let want = ((0.9 * 0.1f64.ln() + 0.1 * 0.01f64.ln()) / 1.0).exp();
        assert!((m.fused(&fp)[0].unwrap() - want).abs() < 1e-5);
    }

    #[test]
    fn the_window_follows_the_vehicle_and_forgets_what_it_leaves() {
        let p = MapParams {
            size_m: 4.0,
            ..MapParams::default()
        };
        let mut m = TerrainMap::new(p);
        let fp = square(0.5, 0.5, 0.5, 1.0);
        m.add(&fp, &chip(0.05, 1.0));
        m.recentre(1.0, 0.0);
        assert!((m.fused(&fp)[0].unwrap() - 0.05).abs() < 1e-6, "kept");
        let layer = m.layer(0);
        assert_eq!(layer.origin_m, [1.0 - 2.0, -2.0]);
        assert_eq!(layer.values.iter().filter(|v| v.is_some()).count(), 4);
        m.recentre(100.0, 0.0);
        assert_eq!(m.fused(&fp)[0], None, "forgotten");
        assert!(m.layer(0).values.iter().all(Option::is_none));
    }

    #[test]
    fn add_frame_writes_fused_values_into_the_chips() {
        let mut m = TerrainMap::new(MapParams::default());
        let fps = [Some(square(0.0, 0.0, 0.5, 2.0)), None];
        let mut chips = [chip(0.1, 1.0), chip(0.2, 1.0)];
        m.add_frame(&mut chips, &fps);
        let f = chips[0].fused.unwrap();
        assert!((f.resistance.unwrap() - 0.1).abs() < 1e-6);
        assert_eq!(chips[1].fused, None);
    }
}
