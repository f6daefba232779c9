//! What `run` (and the ROS 2 node) make of each predicted frame: the contract's JSON Lines,
//! per-VTI overlays (JPEG `sensor_msgs/msg/CompressedImage`, coloured as the paper's Fig. 7:
//! red least desirable, green most, unknown chips magenta..cyan), a ground grid per VTI
//! (`nav_msgs/msg/OccupancyGrid` in `odom` around the vehicle: 0 most desirable, 100 least,
//! −1 unknown), the planner's costmap (the three blended, [`CostWeights`]) and the
//! predictions as JSON text (`std_msgs/msg/String`); `run --out` writes them to an MCAP for
//! Foxglove.

use super::{AgentError, FrameOutcome};
use crate::log::msg::{
    CompressedImage, Header, MapMetaData, MsgType, OccupancyGrid, StringMsg, Time,
};
use crate::log::write::RosWriter;
use crate::predict::fusion::{MapLayer, TerrainMap};
use crate::predict::{ChipOut, FramePrediction};
use crate::vti::{Vti, VtiKind};
use image::RgbImage;
use std::io::Write;
use std::path::Path;

/// This value of a predicted chip.
fn value(kind: VtiKind, c: &ChipOut) -> Option<f64> {
    c.vti.get(kind)
}

/// How undesirable a value is, in [0, 1] (0 at the desirable end of [`VtiKind::range`]).
pub fn badness(kind: VtiKind, value: f64) -> f64 {
    let (good, bad) = kind.range();
    ((value - good) / (bad - good)).clamp(0.0, 1.0)
}

/// The colour of a value, as every picture of terramem draws it ([`crate::predict::colour::colour`]):
/// known chips go green (desirable) → yellow → red (least desirable); unknown chips go cyan
/// (desirable) → magenta.
pub fn colour(kind: VtiKind, value: f64, known: bool) -> [u8; 3] {
    crate::predict::colour::colour(kind, Some(value), known).0
}

/// The frame with each predicted chip blended (50 %) with its colour; chips without a value
/// are left as they are.
pub fn overlay(frame: &RgbImage, prediction: &FramePrediction, kind: VtiKind) -> RgbImage {
    let mut out = frame.clone();
    for c in &prediction.chips {
        let Some(v) = value(kind, c) else { continue };
        let col = colour(kind, v, c.known);
        for y in c.y..c.y.saturating_add(c.h).min(out.height()) {
            for x in c.x..c.x.saturating_add(c.w).min(out.width()) {
                let p = out.get_pixel_mut(x, y);
                for (ch, k) in p.0.iter_mut().zip(col) {
                    *ch = ((u16::from(*ch) + u16::from(k)) / 2) as u8;
                }
            }
        }
    }
    out
}

/// Size of the ground grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridParams {
    /// Side of the square grid (m).
    pub size_m: f64,
    /// Cell side (m).
    pub cell_m: f64,
}

impl Default for GridParams {
    fn default() -> Self {
        Self {
            size_m: 20.0,
            cell_m: 0.25,
        }
    }
}

/// The predicted VTI on the ground: an axis-aligned grid in `odom` centred on the vehicle,
/// each cell the mean badness (0–100) of the known chips whose centre falls in it, −1 where
/// there is none. `None` without a pose.
pub fn grid(
    outcome: &FrameOutcome,
    kind: VtiKind,
    params: GridParams,
    stamp_ns: i64,
) -> Option<OccupancyGrid> {
    let pose = outcome.pose?;
    let n = ((params.size_m / params.cell_m).round() as usize).max(1);
    let (x0, y0) = (pose.x - params.size_m / 2.0, pose.y - params.size_m / 2.0);
    let mut sum = vec![0.0f64; n * n];
    let mut cnt = vec![0u32; n * n];
    for (c, g) in outcome.prediction.chips.iter().zip(&outcome.ground) {
        let (Some(g), Some(v)) = (g, value(kind, c)) else {
            continue;
        };
        if !c.known {
            continue;
        }
        let ix = ((g[0] - x0) / params.cell_m).floor();
        let iy = ((g[1] - y0) / params.cell_m).floor();
        if ix < 0.0 || iy < 0.0 || ix >= n as f64 || iy >= n as f64 {
            continue;
        }
        let i = iy as usize * n + ix as usize;
        sum[i] += badness(kind, v);
        cnt[i] += 1;
    }
    let data = sum
        .iter()
        .zip(&cnt)
        .map(|(&s, &k)| {
            if k == 0 {
                -1
            } else {
                (100.0 * s / f64::from(k)).round().clamp(0.0, 100.0) as i8
            }
        })
        .collect();
    let stamp = Time::from_nanos(stamp_ns);
    Some(OccupancyGrid {
        header: Header {
            stamp,
            frame_id: "odom".into(),
        },
        info: MapMetaData {
            map_load_time: stamp,
            resolution: params.cell_m as f32,
            width: n as u32,
            height: n as u32,
            origin_position: [x0, y0, 0.0],
            origin_orientation: [0.0, 0.0, 0.0, 1.0],
        },
        data,
    })
}

/// A grid message over the map window of `layer` with cells `data`.
fn layer_grid(layer: &MapLayer, data: Vec<i8>, stamp_ns: i64) -> OccupancyGrid {
    let stamp = Time::from_nanos(stamp_ns);
    OccupancyGrid {
        header: Header {
            stamp,
            frame_id: "odom".into(),
        },
        info: MapMetaData {
            map_load_time: stamp,
            resolution: layer.cell_m as f32,
            width: layer.n as u32,
            height: layer.n as u32,
            origin_position: [layer.origin_m[0], layer.origin_m[1], 0.0],
            origin_orientation: [0.0, 0.0, 0.0, 1.0],
        },
        data,
    }
}

/// The terrain map's layer of one VTI as a planner's grid: each cell's badness (0 most
/// desirable … 100 least) of its fused value, −1 where no known chip was seen.
pub fn map_grid(layer: &MapLayer, kind: VtiKind, stamp_ns: i64) -> OccupancyGrid {
    let data = layer
        .values
        .iter()
        .map(|v| match v {
            Some(v) => (100.0 * badness(kind, *v)).round().clamp(0.0, 100.0) as i8,
            None => -1,
        })
        .collect();
    layer_grid(layer, data, stamp_ns)
}

/// How the costmap blends the three values: each cell's cost is the weighted mean of the
/// badness of the values known there. The default weighs them equally (1, 1, 1); a weight
/// of 0 leaves that value out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostWeights(pub Vti<f64>);

impl Default for CostWeights {
    fn default() -> Self {
        CostWeights(Vti {
            resistance: 1.0,
            roughness: 1.0,
            friction: 1.0,
        })
    }
}

/// The highest cost the costmap gives: terrain is graded, never lethal (Nav2 reads 100 as an
/// obstacle).
pub const MAX_TERRAIN_COST: f64 = 99.0;

/// The terrain map's three layers, in the contract's order (each taken once a frame, for the
/// grids and the costmap alike).
pub fn map_layers(map: &TerrainMap) -> [MapLayer; 3] {
    VtiKind::ALL.map(|k| map.layer(k as usize))
}

/// The planner's costmap from the terrain map's [`map_layers`]: per cell
/// `round(99 × Σ wₖ·badnessₖ / Σ wₖ)` over the values known there (0 best … 99 worst), −1
/// where none is.
pub fn costmap(layers: &[MapLayer; 3], weights: CostWeights, stamp_ns: i64) -> OccupancyGrid {
    let n = layers[0].values.len();
    let data = (0..n)
        .map(|i| {
            let (mut sum, mut total) = (0.0, 0.0);
            for (k, layer) in VtiKind::ALL.iter().zip(layers) {
                let w = weights.0.get(*k);
                if let (Some(v), true) = (layer.values[i], w > 0.0 && w.is_finite()) {
                    sum += w * badness(*k, v);
                    total += w;
                }
            }
            if total > 0.0 {
                (MAX_TERRAIN_COST * sum / total)
                    .round()
                    .clamp(0.0, MAX_TERRAIN_COST) as i8
            } else {
                -1
            }
        })
        .collect();
    layer_grid(&layers[0], data, stamp_ns)
}

/// The overlay of one VTI as a JPEG image message.
pub fn overlay_message(
    frame: &RgbImage,
    prediction: &FramePrediction,
    kind: VtiKind,
    quality: u8,
) -> Result<Vec<u8>, AgentError> {
    let img = overlay(frame, prediction, kind);
    let jpeg = crate::log::camera::encode_jpeg(&img, quality).map_err(|e| AgentError::Output {
        what: overlay_topic(kind),
        why: e.to_string(),
    })?;
    Ok(CompressedImage {
        header: Header {
            stamp: Time::from_nanos(prediction.stamp_ns),
            frame_id: "camera_optical_frame".into(),
        },
        format: "jpeg".into(),
        data: &jpeg,
    }
    .encode())
}

/// Topic of the overlay of one VTI (compressed, as image_transport names it).
pub fn overlay_topic(kind: VtiKind) -> String {
    format!("/terramem/overlay/{}/compressed", kind.name())
}
/// Topic of the ground grid of one VTI.
pub fn grid_topic(kind: VtiKind) -> String {
    format!("/terramem/grid/{}", kind.name())
}
/// Topic of the JSON predictions.
pub const PREDICTIONS_TOPIC: &str = "/terramem/predictions";
/// Topic of the planner's costmap.
pub const COSTMAP_TOPIC: &str = "/terramem/costmap";

/// Overlays are drawn for every this many predicted frames by default (5 Hz for a 15 Hz
/// camera).
pub const DEFAULT_OVERLAY_EVERY: u64 = 3;

/// What the outputs draw, and how often.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutputParams {
    /// Overlays are drawn for every this many predicted frames (1: all).
    pub overlay_every: u64,
    /// Their JPEG quality.
    pub jpeg_quality: u8,
    pub cost: CostWeights,
}

impl Default for OutputParams {
    /// Overlays of every third frame at quality 75: at 640×480 and 15 Hz the three come to
    /// about 0.5 MB/s, and `run --out` stays below the size of its input log.
    fn default() -> Self {
        Self {
            overlay_every: DEFAULT_OVERLAY_EVERY,
            jpeg_quality: 75,
            cost: CostWeights::default(),
        }
    }
}

impl OutputParams {
    /// Whether predicted frame number `n` (from 0) gets overlays.
    pub fn draws_overlay(&self, n: u64) -> bool {
        n.is_multiple_of(self.overlay_every.max(1))
    }
}

/// The optional outputs of a run. Each file is written under a temporary name and moved into
/// place by [`Outputs::finish`].
pub struct Outputs {
    /// The predictions' JSON lines, written atomically.
    jsonl: Option<crate::fsio::AtomicFile>,
    mcap: Option<RosWriter>,
    grid: GridParams,
    params: OutputParams,
    frames: u64,
}

fn out_err(what: &Path, e: impl std::fmt::Display) -> AgentError {
    AgentError::Output {
        what: what.display().to_string(),
        why: e.to_string(),
    }
}

impl Outputs {
    pub fn create(
        predictions: Option<&Path>,
        mcap: Option<&Path>,
        params: OutputParams,
    ) -> Result<Self, AgentError> {
        let jsonl = match predictions {
            Some(p) => Some(crate::fsio::AtomicFile::create(p).map_err(|e| out_err(p, e))?),
            None => None,
        };
        let mcap = match mcap {
            Some(p) => {
                let mut w = RosWriter::create(p)?;
                for k in VtiKind::ALL {
                    w.add_topic(&overlay_topic(k), MsgType::CompressedImage)?;
                    w.add_topic(&grid_topic(k), MsgType::OccupancyGrid)?;
                }
                w.add_topic(COSTMAP_TOPIC, MsgType::OccupancyGrid)?;
                // JSON text in a std_msgs/String: Foxglove shows it, and every ROS 2 reader
                // (mcap-ros2-support included) decodes it, which a `json` channel is not.
                w.add_topic(PREDICTIONS_TOPIC, MsgType::String)?;
                Some(w)
            }
            None => None,
        };
        Ok(Self {
            jsonl,
            mcap,
            grid: GridParams::default(),
            params,
            frames: 0,
        })
    }

    /// Frames written.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Writes one frame to every output: the ground grids come from the terrain map `map`
    /// when there is one, else from this frame's chips alone.
    pub fn write(
        &mut self,
        outcome: &FrameOutcome,
        map: Option<&TerrainMap>,
    ) -> Result<(), AgentError> {
        let n = self.frames;
        self.frames += 1;
        let pred = &outcome.prediction;
        if let Some(w) = self.jsonl.as_mut() {
            let path = w.path().to_path_buf();
            serde_json::to_writer(&mut *w, pred).map_err(|e| out_err(&path, e))?;
            writeln!(w).map_err(|e| out_err(&path, e))?;
        }
        let Some(w) = self.mcap.as_mut() else {
            return Ok(());
        };
        let t = pred.stamp_ns;
        let overlays = self.params.draws_overlay(n);
        let layers = map.map(map_layers);
        for k in VtiKind::ALL {
            if overlays {
                let msg = overlay_message(&outcome.image, pred, k, self.params.jpeg_quality)?;
                w.write(&overlay_topic(k), t, &msg)?;
            }
            let g = match &layers {
                Some(l) => Some(map_grid(&l[k as usize], k, t)),
                None => grid(outcome, k, self.grid, t),
            };
            if let Some(g) = g {
                w.write(&grid_topic(k), t, &g.encode())?;
            }
        }
        if let Some(l) = &layers {
            w.write(COSTMAP_TOPIC, t, &costmap(l, self.params.cost, t).encode())?;
        }
        let json = serde_json::to_string(pred).map_err(|e| out_err(Path::new("mcap"), e))?;
        w.write(PREDICTIONS_TOPIC, t, &StringMsg { data: json }.encode())?;
        Ok(())
    }

    /// Flushes and moves every file into place.
    pub fn finish(self) -> Result<(), AgentError> {
        if let Some(w) = self.jsonl {
            let path = w.path().to_path_buf();
            w.commit().map_err(|e| out_err(&path, e))?;
        }
        if let Some(w) = self.mcap {
            w.finish()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_follow_desirability() {
        // Desirable ends are green, undesirable ends red, for every VTI (friction reversed).
        assert_eq!(colour(VtiKind::Resistance, 0.01, true), [0, 255, 0]);
        assert_eq!(colour(VtiKind::Resistance, 0.25, true), [255, 0, 0]);
        assert_eq!(colour(VtiKind::Roughness, 0.2, true), [0, 255, 0]);
        assert_eq!(colour(VtiKind::Roughness, 9.0, true), [255, 0, 0]);
        assert_eq!(colour(VtiKind::Friction, 0.9, true), [0, 255, 0]);
        assert_eq!(colour(VtiKind::Friction, 0.1, true), [255, 0, 0]);
        assert_eq!(colour(VtiKind::Friction, 0.5, true), [255, 255, 0]);
        // Unknown: cyan (desirable) .. magenta (least desirable), always blue-heavy.
        assert_eq!(colour(VtiKind::Resistance, 0.01, false), [0, 255, 255]);
        assert_eq!(colour(VtiKind::Resistance, 0.25, false), [255, 0, 255]);
        assert!((badness(VtiKind::Friction, 0.7) - 0.25).abs() < 1e-12);
        assert!((badness(VtiKind::Resistance, 0.13) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn grid_places_chips_in_odom_cells() {
        let chip = |x, r: Option<f64>, known| ChipOut {
            x,
            y: 0,
            w: 8,
            h: 8,
            vti: crate::vti::Vti {
                resistance: r,
                roughness: None,
                friction: None,
            },
            confidence: 0.5,
            exemplar: 0,
            known,
            reason: None,
            fused: None,
        };
        let outcome = FrameOutcome {
            prediction: FramePrediction {
                stamp_ns: 5,
                frame: 0,
                width: 32,
                height: 8,
                chips: vec![
                    chip(0, Some(0.13), true),
                    chip(8, Some(0.25), true),
                    chip(16, Some(0.01), false),
                    chip(24, None, true),
                ],
            },
            image: RgbImage::new(32, 8),
            ground: vec![
                Some([11.1, 20.1]),
                Some([11.15, 20.2]),
                Some([12.0, 20.0]),
                Some([13.0, 20.0]),
            ],
            pose: Some(crate::geometry::Pose2::new(10.0, 20.0, 1.0)),
        };
        let g = grid(
            &outcome,
            VtiKind::Resistance,
            GridParams {
                size_m: 4.0,
                cell_m: 0.5,
            },
            5,
        )
        .unwrap();
        assert_eq!((g.info.width, g.info.height), (8, 8));
        assert_eq!(g.info.origin_position, [8.0, 18.0, 0.0]);
        // Chips 0 and 1 share cell (ix = floor(3.1 / 0.5) = 6, iy = floor(2.1 / 0.5) = 4):
        // mean badness (0.5 + 1.0) / 2 = 75. The unknown chip and the one without a value
        // leave their cells unknown.
        let mut expect = vec![-1i8; 64];
        expect[4 * 8 + 6] = 75;
        assert_eq!(g.data, expect);
    }
}
