//! The association index: wheel-track segments in a uniform grid hash, so that "which wheel
//! contacts fall inside this chip footprint" costs a few grid cells, not all pairs.
//!
//! A segment is the path of one contact-patch centre between two consecutive odometry poses.
//! The patch reaches `contact_length/2` ahead and behind its centre, so a segment stands for
//! the swept strip from `a − ½L·d̂` to `b + ½L·d̂` (`d̂` the travel direction; a zero-length
//! segment, a standing wheel, is just its point). It is registered in every grid cell that its
//! bounding box, inflated by `L/2`, touches.
//!
//! **Contact rule.** A segment contacts a footprint when any point of that (extended) segment
//! lies inside the footprint polygon or on its boundary: an exact segment/convex-polygon clip,
//! not sampling. The contact time is the segment's time interpolated to the middle of the
//! inside part (clamped to the segment's own times). One [`Contact`] per segment; two wheels on
//! one side crossing at the same time give two equal contacts. Output is sorted by
//! `(t_ns, side)`.

use std::collections::{HashMap, VecDeque};
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::{Point2, Vector2};

use super::footprint::cross;
use super::{Aabb, Footprint, GeometryError, Side, DEFAULT_CONTACT_LENGTH_M};

/// The grid cell size when not told: 0.25 m. On the 10-minute bench drive (500 chips of
/// 0.1–3 m per frame) it was the fastest of 0.125/0.25/0.5/1/2 m: 0.35 µs per footprint query
/// against 0.64 µs at 1 m and 1.7 µs at 2 m.
pub const DEFAULT_CELL_SIZE_M: f64 = 0.25;
/// Refuse a segment covering more cells than this (a pose jump, or a far too small cell).
const MAX_CELLS_PER_SEGMENT: u64 = 4096;

/// A wheel on `side` had its contact patch inside the queried footprint at `t_ns`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub struct Contact {
    pub t_ns: i64,
    pub side: Side,
}

#[derive(Debug, Clone, Copy)]
struct Segment {
    /// Extended start and end (see the module doc).
    a: Point2<f64>,
    b: Point2<f64>,
    /// Parameter range of the original segment within the extended one: `[lo, hi]`, in [0, 1].
    lo: f64,
    hi: f64,
    t_a_ns: i64,
    t_b_ns: i64,
    side: Side,
    /// Inclusive cell range `[x0, y0, x1, y1]`.
    cells: [i32; 4],
    bbox: Aabb,
}

/// Splitmix64 finaliser over a packed cell key: cheap and well mixed in the low bits.
#[derive(Default, Clone, Copy)]
struct CellHasher(u64);

impl Hasher for CellHasher {
    fn write(&mut self, bytes: &[u8]) {
        self.0 = crate::hash::fnv1a(self.0, bytes);
    }
    fn write_u64(&mut self, k: u64) {
        self.0 ^= k;
    }
    fn finish(&self) -> u64 {
        crate::hash::splitmix64(self.0.wrapping_add(0x9e37_79b9_7f4a_7c15))
    }
}

/// Cell → `(id, segment)` of the segments registered there, ids ascending. Segments are
/// stored inline (copied into each cell they touch) so a query reads cells contiguously.
type CellMap = HashMap<u64, Vec<(u64, Segment)>, BuildHasherDefault<CellHasher>>;

fn cell_key(cx: i32, cy: i32) -> u64 {
    (u64::from(cx as u32) << 32) | u64::from(cy as u32)
}

/// A uniform-grid spatial hash of wheel-track segments (see the module doc for the contact
/// rule). Segments are inserted in time order; [`Self::prune_before`] bounds memory.
#[derive(Debug, Clone)]
pub struct WheelTrackIndex {
    cell_size_m: f64,
    contact_length_m: f64,
    /// Segments in insertion order; the one at position `i` has id `first_id + i`.
    segments: VecDeque<Segment>,
    first_id: u64,
    cells: CellMap,
    last_t_a_ns: Option<i64>,
}

impl WheelTrackIndex {
    /// An empty index with square cells of `cell_size_m` ([`DEFAULT_CELL_SIZE_M`] is a good
    /// value) and the default contact length [`DEFAULT_CONTACT_LENGTH_M`].
    pub fn new(cell_size_m: f64) -> Result<Self, GeometryError> {
        if !(cell_size_m.is_finite() && cell_size_m > 0.0) {
            return Err(GeometryError::BadCellSize { cell_size_m });
        }
        Ok(Self {
            cell_size_m,
            contact_length_m: DEFAULT_CONTACT_LENGTH_M,
            segments: VecDeque::new(),
            first_id: 0,
            cells: CellMap::default(),
            last_t_a_ns: None,
        })
    }

    /// Sets the contact-patch length (usually `WheelGeometry::contact_length_m`); must be
    /// finite and ≥ 0. Applies to segments inserted afterwards.
    pub fn with_contact_length_m(mut self, contact_length_m: f64) -> Result<Self, GeometryError> {
        if !(contact_length_m.is_finite() && contact_length_m >= 0.0) {
            return Err(GeometryError::BadLength {
                field: "contact_length_m",
                value: contact_length_m,
            });
        }
        self.contact_length_m = contact_length_m;
        Ok(self)
    }

    pub fn cell_size_m(&self) -> f64 {
        self.cell_size_m
    }
    pub fn contact_length_m(&self) -> f64 {
        self.contact_length_m
    }
    /// Number of segments held.
    pub fn len(&self) -> usize {
        self.segments.len()
    }
    pub fn is_empty(&self) -> bool {
        self.segments.is_empty()
    }
    /// Number of non-empty grid cells.
    pub fn cell_count(&self) -> usize {
        self.cells.len()
    }

    /// Inserts a segment swept at the single time `t_ns` (every contact on it reports `t_ns`).
    pub fn insert(
        &mut self,
        t_ns: i64,
        side: Side,
        a: Point2<f64>,
        b: Point2<f64>,
    ) -> Result<(), GeometryError> {
        self.insert_span(t_ns, t_ns, side, a, b)
    }

    /// Inserts the segment swept from `a` at `t_a_ns` to `b` at `t_b_ns`; contacts report the
    /// time interpolated to the inside part. Refuses `t_a_ns` earlier than the previous
    /// segment's start (segments go in time order; equal times are fine, e.g. four wheels),
    /// `t_b_ns < t_a_ns`, non-finite points and segments spanning more than 4096 cells.
    pub fn insert_span(
        &mut self,
        t_a_ns: i64,
        t_b_ns: i64,
        side: Side,
        a: Point2<f64>,
        b: Point2<f64>,
    ) -> Result<(), GeometryError> {
        if !(a.x.is_finite() && a.y.is_finite() && b.x.is_finite() && b.y.is_finite()) {
            return Err(GeometryError::NonFinite);
        }
        if t_b_ns < t_a_ns {
            return Err(GeometryError::SegmentTimesReversed { t_a_ns, t_b_ns });
        }
        if let Some(last_ns) = self.last_t_a_ns {
            if t_a_ns < last_ns {
                return Err(GeometryError::OutOfOrder {
                    t_ns: t_a_ns,
                    last_ns,
                });
            }
        }
        let half = 0.5 * self.contact_length_m;
        let d = b - a;
        let len = d.norm();
        let (ea, eb, lo, hi) = if len > 0.0 && half > 0.0 {
            let ext = d * (half / len);
            let total = len + 2.0 * half;
            (a - ext, b + ext, half / total, (half + len) / total)
        } else {
            (a, b, 0.0, 1.0)
        };
        let bbox = Aabb {
            min: Point2::new(a.x.min(b.x) - half, a.y.min(b.y) - half),
            max: Point2::new(a.x.max(b.x) + half, a.y.max(b.y) + half),
        };
        let cells = self.cell_range(&bbox);
        let n_cells = (i64::from(cells[2]) - i64::from(cells[0]) + 1) as u64
            * (i64::from(cells[3]) - i64::from(cells[1]) + 1) as u64;
        if n_cells > MAX_CELLS_PER_SEGMENT {
            return Err(GeometryError::SegmentTooLong {
                cells: n_cells,
                limit: MAX_CELLS_PER_SEGMENT,
            });
        }
        let id = self.first_id + self.segments.len() as u64;
        let seg = Segment {
            a: ea,
            b: eb,
            lo,
            hi,
            t_a_ns,
            t_b_ns,
            side,
            cells,
            bbox,
        };
        for cx in cells[0]..=cells[2] {
            for cy in cells[1]..=cells[3] {
                self.cells
                    .entry(cell_key(cx, cy))
                    .or_default()
                    .push((id, seg));
            }
        }
        self.segments.push_back(seg);
        self.last_t_a_ns = Some(t_a_ns);
        Ok(())
    }

    /// Inclusive cell range `[x0, y0, x1, y1]` covered by a box (saturating far away).
    fn cell_range(&self, bbox: &Aabb) -> [i32; 4] {
        let c = |v: f64| (v / self.cell_size_m).floor() as i32;
        [c(bbox.min.x), c(bbox.min.y), c(bbox.max.x), c(bbox.max.y)]
    }

    /// Every segment contacting `footprint` (the rule is in the module doc), sorted by
    /// `(t_ns, side)`.
    pub fn query(&self, footprint: &Footprint) -> Vec<Contact> {
        let mut out = Vec::new();
        self.query_into(footprint, &mut out);
        out
    }

    /// As [`Self::query`], appending to `out` (cleared first) to reuse its allocation.
    pub fn query_into(&self, footprint: &Footprint, out: &mut Vec<Contact>) {
        out.clear();
        let bbox = footprint.aabb();
        if !(bbox.min.x.is_finite()
            && bbox.min.y.is_finite()
            && bbox.max.x.is_finite()
            && bbox.max.y.is_finite())
        {
            return;
        }
        let q = self.cell_range(&bbox);
        let n_cells = (i64::from(q[2]) - i64::from(q[0]) + 1) as u64
            * (i64::from(q[3]) - i64::from(q[1]) + 1) as u64;
        let clip = Clipper::new(footprint);
        let mut visit = |cx: i32, cy: i32, entries: &[(u64, Segment)]| {
            for (_, seg) in entries {
                // Each segment is handled in one cell only: the lowest cell shared by the
                // segment's and the query's ranges. No dedup pass needed.
                if cx != seg.cells[0].max(q[0])
                    || cy != seg.cells[1].max(q[1])
                    || !seg.bbox.intersects(&bbox)
                {
                    continue;
                }
                if let Some((l0, l1)) = clip.clip(seg.a, seg.b) {
                    let mid = (0.5 * (l0 + l1)).clamp(seg.lo, seg.hi);
                    let s = if seg.hi > seg.lo {
                        (mid - seg.lo) / (seg.hi - seg.lo)
                    } else {
                        0.0
                    };
                    let dt = (seg.t_b_ns - seg.t_a_ns) as f64;
                    let t_ns =
                        seg.t_a_ns + ((s * dt).round() as i64).clamp(0, seg.t_b_ns - seg.t_a_ns);
                    out.push(Contact {
                        t_ns,
                        side: seg.side,
                    });
                }
            }
        };
        if n_cells > self.cells.len() as u64 {
            // A footprint bigger than the whole map: walk the stored cells instead.
            for (&key, ids) in &self.cells {
                let (cx, cy) = ((key >> 32) as u32 as i32, key as u32 as i32);
                if cx >= q[0] && cx <= q[2] && cy >= q[1] && cy <= q[3] {
                    visit(cx, cy, ids);
                }
            }
        } else {
            for cx in q[0]..=q[2] {
                for cy in q[1]..=q[3] {
                    if let Some(ids) = self.cells.get(&cell_key(cx, cy)) {
                        visit(cx, cy, ids);
                    }
                }
            }
        }
        out.sort_unstable();
    }

    /// Drops segments that ended before `t_ns`, in insertion order (stopping at the first one
    /// that ends at or after `t_ns`), and the grid entries that pointed at them.
    pub fn prune_before(&mut self, t_ns: i64) {
        while let Some(seg) = self.segments.front().copied() {
            if seg.t_b_ns >= t_ns {
                break;
            }
            self.segments.pop_front();
            self.first_id += 1;
            for cx in seg.cells[0]..=seg.cells[2] {
                for cy in seg.cells[1]..=seg.cells[3] {
                    let key = cell_key(cx, cy);
                    if let Some(ids) = self.cells.get_mut(&key) {
                        let n_old = ids.partition_point(|&(id, _)| id < self.first_id);
                        ids.drain(..n_old);
                        if ids.is_empty() {
                            self.cells.remove(&key);
                        }
                    }
                }
            }
        }
    }
}

/// Cyrus–Beck clipping of segments against one convex quadrilateral.
struct Clipper {
    corners: [Point2<f64>; 4],
    edges: [Vector2<f64>; 4],
    /// +1 for counter-clockwise corners, −1 for clockwise.
    orientation: f64,
}

impl Clipper {
    fn new(fp: &Footprint) -> Self {
        let c = fp.corners;
        let edges = [c[1] - c[0], c[2] - c[1], c[3] - c[2], c[0] - c[3]];
        let orientation = if fp.signed_area2() >= 0.0 { 1.0 } else { -1.0 };
        Self {
            corners: c,
            edges,
            orientation,
        }
    }

    /// The parameter interval `[l0, l1] ⊆ [0, 1]` of `a + λ(b − a)` inside the polygon.
    fn clip(&self, a: Point2<f64>, b: Point2<f64>) -> Option<(f64, f64)> {
        let d = b - a;
        let (mut l0, mut l1) = (0.0f64, 1.0f64);
        for (p, e) in self.corners.iter().zip(&self.edges) {
            // Inside this edge's half-plane: orientation · cross(e, q − p) ≥ 0.
            let num = self.orientation * cross(*e, a - p);
            let den = self.orientation * cross(*e, d);
            if den == 0.0 {
                if num < 0.0 {
                    return None;
                }
            } else {
                let l = -num / den;
                if den > 0.0 {
                    l0 = l0.max(l);
                } else {
                    l1 = l1.min(l);
                }
            }
            if l0 > l1 {
                return None;
            }
        }
        Some((l0, l1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{
        base_from_camera_fallback, chip_footprint, contact_patches, CameraModel, Pose2,
        WheelGeometry,
    };
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// One segment as the brute force sees it: original end points and times.
    #[derive(Debug, Clone, Copy)]
    struct RawSegment {
        t_a_ns: i64,
        t_b_ns: i64,
        side: Side,
        a: Point2<f64>,
        b: Point2<f64>,
    }

    /// Plain reference: extend the segment by L/2 at each end, collect the parameters of
    /// every point where it is inside (inside end points, crossings with edges), take the
    /// middle of their span.
    fn brute_force(segments: &[RawSegment], fp: &Footprint, contact_length_m: f64) -> Vec<Contact> {
        let mut out = Vec::new();
        for s in segments {
            let len = (s.b - s.a).norm();
            let half = 0.5 * contact_length_m;
            let (a, b) = if len > 0.0 && half > 0.0 {
                let dir = (s.b - s.a) / len;
                (s.a - dir * half, s.b + dir * half)
            } else {
                (s.a, s.b)
            };
            let mut lambdas = Vec::new();
            if fp.contains(&a) {
                lambdas.push(0.0);
            }
            if fp.contains(&b) {
                lambdas.push(1.0);
            }
            for i in 0..4 {
                let (p, q) = (fp.corners[i], fp.corners[(i + 1) % 4]);
                // Solve a + λ(b − a) = p + μ(q − p).
                let (r, e) = (b - a, q - p);
                let den = r.x * e.y - r.y * e.x;
                if den.abs() < 1e-300 {
                    continue;
                }
                let w = p - a;
                let lam = (w.x * e.y - w.y * e.x) / den;
                let mu = (w.x * r.y - w.y * r.x) / den;
                if (0.0..=1.0).contains(&lam) && (0.0..=1.0).contains(&mu) {
                    lambdas.push(lam);
                }
            }
            if lambdas.is_empty() {
                continue;
            }
            let lmin = lambdas.iter().cloned().fold(f64::INFINITY, f64::min);
            let lmax = lambdas.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            // Back to the original segment's parameter, clamped to it.
            let mid = 0.5 * (lmin + lmax);
            let s_orig = if len == 0.0 {
                0.0
            } else if half == 0.0 {
                mid
            } else {
                ((mid * (len + 2.0 * half) - half) / len).clamp(0.0, 1.0)
            };
            let t = s.t_a_ns as f64 + s_orig * (s.t_b_ns - s.t_a_ns) as f64;
            out.push(Contact {
                t_ns: t.round() as i64,
                side: s.side,
            });
        }
        out.sort();
        out
    }

    fn same_contacts(got: &[Contact], want: &[Contact]) -> bool {
        got.len() == want.len()
            && got
                .iter()
                .zip(want)
                .all(|(g, w)| g.side == w.side && (g.t_ns - w.t_ns).abs() <= 2)
    }

    /// A random wandering drive at 50 Hz: four wheel segments per odometry step.
    fn random_drive(seed: u64, n_steps: usize) -> Vec<RawSegment> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let wheels = WheelGeometry::new(0.45, 0.5, 0.12).unwrap();
        let mut pose = Pose2::new(
            rng.gen_range(-5.0..5.0),
            rng.gen_range(-5.0..5.0),
            rng.gen_range(-3.0..3.0),
        );
        let mut yaw_rate = 0.0;
        let mut out = Vec::new();
        let dt_ns = 20_000_000i64;
        for k in 0..n_steps as i64 {
            yaw_rate = (yaw_rate + rng.gen_range(-0.2..0.2f64)).clamp(-1.0, 1.0);
            let speed = rng.gen_range(0.0..2.0);
            let next = pose.compose(&Pose2::new(speed * 0.02, 0.0, yaw_rate * 0.02));
            let p0 = contact_patches(&wheels, &pose);
            let p1 = contact_patches(&wheels, &next);
            for i in 0..4 {
                out.push(RawSegment {
                    t_a_ns: k * dt_ns,
                    t_b_ns: (k + 1) * dt_ns,
                    side: p0[i].0,
                    a: p0[i].1,
                    b: p1[i].1,
                });
            }
            pose = next;
        }
        out
    }

    fn build(segments: &[RawSegment], cell: f64, contact_length_m: f64) -> WheelTrackIndex {
        let mut idx = WheelTrackIndex::new(cell)
            .unwrap()
            .with_contact_length_m(contact_length_m)
            .unwrap();
        for s in segments {
            idx.insert_span(s.t_a_ns, s.t_b_ns, s.side, s.a, s.b)
                .unwrap();
        }
        idx
    }

    fn quad(cx: f64, cy: f64, half_w: f64, half_h: f64, rot: f64, skew: f64) -> Footprint {
        let (s, c) = rot.sin_cos();
        let local = [
            (-half_w - skew, -half_h),
            (half_w + skew, -half_h),
            (half_w, half_h),
            (-half_w, half_h),
        ];
        let corners = local.map(|(x, y)| Point2::new(cx + c * x - s * y, cy + s * x + c * y));
        Footprint {
            corners,
            centre: Point2::new(cx, cy),
            range_m: 0.0,
        }
    }

    #[test]
    fn rules() {
        assert!(WheelTrackIndex::new(0.0).is_err());
        assert!(WheelTrackIndex::new(f64::NAN).is_err());
        let mut idx = WheelTrackIndex::new(1.0).unwrap();
        let (a, b) = (Point2::new(0.0, 0.0), Point2::new(0.1, 0.0));
        idx.insert(10, Side::Left, a, b).unwrap();
        idx.insert(10, Side::Right, a, b).unwrap();
        assert!(matches!(
            idx.insert(5, Side::Left, a, b),
            Err(GeometryError::OutOfOrder { .. })
        ));
        assert!(matches!(
            idx.insert_span(20, 19, Side::Left, a, b),
            Err(GeometryError::SegmentTimesReversed { .. })
        ));
        assert!(matches!(
            idx.insert(20, Side::Left, a, Point2::new(f64::NAN, 0.0)),
            Err(GeometryError::NonFinite)
        ));
        assert!(matches!(
            idx.insert(20, Side::Left, a, Point2::new(1e6, 0.0)),
            Err(GeometryError::SegmentTooLong { .. })
        ));
        assert_eq!(idx.len(), 2);
    }

    #[test]
    fn contact_time_is_interpolated_to_the_inside_part() {
        // A wheel driving along +x from x = 0 at t = 0 to x = 10 at t = 10 s; the footprint
        // spans x ∈ [4, 6]. Contact length 0: the inside part is x ∈ [4, 6], middle at 5 s.
        let mut idx = WheelTrackIndex::new(1.0)
            .unwrap()
            .with_contact_length_m(0.0)
            .unwrap();
        idx.insert_span(
            0,
            10_000_000_000,
            Side::Left,
            Point2::new(0.0, 0.0),
            Point2::new(10.0, 0.0),
        )
        .unwrap();
        let fp = quad(5.0, 0.0, 1.0, 1.0, 0.0, 0.0);
        assert_eq!(
            idx.query(&fp),
            vec![Contact {
                t_ns: 5_000_000_000,
                side: Side::Left
            }]
        );
        // Footprint over the far end, x ∈ [9, 11]: inside part x ∈ [9, 10], middle 9.5 s.
        let fp = quad(10.0, 0.0, 1.0, 1.0, 0.0, 0.0);
        assert_eq!(
            idx.query(&fp),
            vec![Contact {
                t_ns: 9_500_000_000,
                side: Side::Left
            }]
        );
        // Beyond the end but within the patch's half length (0.05 m) only with a contact length.
        let fp = quad(10.08, 0.0, 0.05, 1.0, 0.0, 0.0);
        assert!(idx.query(&fp).is_empty());
        let mut idx = WheelTrackIndex::new(1.0).unwrap();
        idx.insert_span(
            0,
            10_000_000_000,
            Side::Right,
            Point2::new(0.0, 0.0),
            Point2::new(10.0, 0.0),
        )
        .unwrap();
        assert_eq!(
            idx.query(&fp),
            vec![Contact {
                t_ns: 10_000_000_000,
                side: Side::Right
            }]
        );
    }

    #[test]
    fn camera_chip_finds_the_wheels_that_drive_over_it() {
        // Drive straight along +x at 1 m/s. A chip seen at t = 0 straight ahead (~2.45 m),
        // wider than the track, must be crossed by both sides, first by the front wheels.
        let cam = CameraModel::from_intrinsics(
            640,
            480,
            [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0],
            base_from_camera_fallback(0.8, 20.0, 0.25),
        )
        .unwrap();
        let fp = chip_footprint(&cam, &Pose2::identity(), 240, 228, 160, 24, 12.0).unwrap();
        assert!(fp.corners[0].y > 0.3 && fp.corners[1].y < -0.3);
        let wheels = WheelGeometry::new(0.45, 0.5, 0.12).unwrap();
        let mut idx = WheelTrackIndex::new(1.0).unwrap();
        for k in 0..500i64 {
            let (t0, t1) = (k * 20_000_000, (k + 1) * 20_000_000);
            let p0 = contact_patches(&wheels, &Pose2::new(k as f64 * 0.02, 0.0, 0.0));
            let p1 = contact_patches(&wheels, &Pose2::new((k + 1) as f64 * 0.02, 0.0, 0.0));
            for i in 0..4 {
                idx.insert_span(t0, t1, p0[i].0, p0[i].1, p1[i].1).unwrap();
            }
        }
        let contacts = idx.query(&fp);
        let near_x = fp.corners[3].x.min(fp.corners[2].x);
        // The front wheels (at +0.25 m) reach the near edge at t = near_x − 0.25 − L/2.
        let first_s = (near_x - 0.25 - 0.05).max(0.0);
        assert!(!contacts.is_empty());
        assert!(
            (contacts[0].t_ns as f64 * 1e-9 - first_s).abs() < 0.021,
            "{:?}",
            contacts[0]
        );
        assert!(
            contacts.iter().any(|c| c.side == Side::Left)
                && contacts.iter().any(|c| c.side == Side::Right)
        );
    }

    #[test]
    fn prune_drops_old_segments() {
        let segs = random_drive(7, 300);
        let mut idx = build(&segs, 0.5, 0.1);
        let cut = 150 * 20_000_000;
        idx.prune_before(cut);
        let kept: Vec<RawSegment> = segs.iter().copied().filter(|s| s.t_b_ns >= cut).collect();
        assert_eq!(idx.len(), kept.len());
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(99);
        for _ in 0..200 {
            let fp = quad(
                rng.gen_range(-15.0..15.0),
                rng.gen_range(-15.0..15.0),
                2.0,
                1.0,
                rng.gen_range(-3.0..3.0),
                0.3,
            );
            assert!(same_contacts(
                &idx.query(&fp),
                &brute_force(&kept, &fp, 0.1)
            ));
        }
        idx.prune_before(i64::MAX);
        assert!(idx.is_empty());
        assert_eq!(idx.cell_count(), 0);
    }

    #[test]
    fn huge_footprint_walks_the_map() {
        let segs = random_drive(3, 100);
        let idx = build(&segs, 0.25, 0.1);
        let fp = quad(0.0, 0.0, 1e5, 1e5, 0.3, 0.0);
        let got = idx.query(&fp);
        assert_eq!(got.len(), segs.len());
        assert!(same_contacts(&got, &brute_force(&segs, &fp, 0.1)));
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]
        #[test]
        fn index_equals_brute_force(
            seed in 0u64..1_000_000,
            n_steps in 50usize..400,
            cell in 0.2f64..3.0,
            contact_length_m in prop_oneof![Just(0.0), 0.0f64..0.3],
        ) {
            let segs = random_drive(seed, n_steps);
            let idx = build(&segs, cell, contact_length_m);
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0xabc);
            let mut n_hit = 0;
            for k in 0..60 {
                // Every other footprint is centred on a point of the track, so hits are sure.
                let (cx, cy) = if k % 2 == 0 {
                    let s = segs[rng.gen_range(0..segs.len())];
                    (s.a.x, s.a.y)
                } else {
                    (rng.gen_range(-12.0..12.0), rng.gen_range(-12.0..12.0))
                };
                let fp = quad(
                    cx, cy,
                    rng.gen_range(0.05..3.0), rng.gen_range(0.05..3.0),
                    rng.gen_range(-3.2..3.2), rng.gen_range(-0.04..0.5),
                );
                let got = idx.query(&fp);
                let want = brute_force(&segs, &fp, contact_length_m);
                prop_assert!(same_contacts(&got, &want), "got {:?}\nwant {:?}", got, want);
                n_hit += usize::from(!got.is_empty());
            }
            prop_assert!(n_hit >= 30);
        }
    }
}
