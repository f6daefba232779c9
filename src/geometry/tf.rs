//! A tf tree: the transforms a log's `/tf_static` (and `/tf`) messages give between named
//! frames, each child with one parent as tf2 requires, and the transform between any two
//! frames the tree connects, composed along it. Transforms are `parent_from_child`: they map a
//! point in the child frame into the parent frame (tf's `TransformStamped` from
//! `header.frame_id` to `child_frame_id`).

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use std::collections::HashMap;

/// Longest chain followed (a guard against a malformed tree).
const MAX_DEPTH: usize = 64;

/// One link of the tree.
#[derive(Debug, Clone, PartialEq)]
struct Link {
    parent: String,
    parent_from_child: Isometry3<f64>,
    /// From `/tf_static`.
    is_static: bool,
}

/// Frames and the transforms between them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TfTree {
    links: HashMap<String, Link>,
}

/// The isometry of a tf translation and x, y, z, w rotation; `None` if not finite or the
/// quaternion has no length.
pub fn isometry(translation: [f64; 3], rotation: [f64; 4]) -> Option<Isometry3<f64>> {
    let [x, y, z, w] = rotation;
    let q = Quaternion::new(w, x, y, z);
    if !(translation.iter().chain(&rotation).all(|v| v.is_finite()) && q.norm() > 1e-9) {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(translation[0], translation[1], translation[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

impl TfTree {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds or replaces the link `parent -> child`. A frame that would become its own
    /// ancestor is refused (`false`).
    pub fn insert(
        &mut self,
        parent: &str,
        child: &str,
        parent_from_child: Isometry3<f64>,
        is_static: bool,
    ) -> bool {
        if parent == child || parent.is_empty() || child.is_empty() {
            return false;
        }
        // the new parent must not descend from the child
        let mut f = parent;
        for _ in 0..MAX_DEPTH {
            match self.links.get(f) {
                Some(l) if l.parent == child => return false,
                Some(l) => f = &l.parent,
                None => break,
            }
        }
        self.links.insert(
            child.to_string(),
            Link {
                parent: parent.to_string(),
                parent_from_child,
                is_static,
            },
        );
        true
    }

    /// Adds every transform of a `TFMessage`; returns how many changed the tree.
    pub fn add_message(&mut self, tf: &crate::log::msg::TfMessage, is_static: bool) -> usize {
        let mut changed = 0;
        for t in &tf.transforms {
            let Some(iso) = isometry(t.translation, t.rotation) else {
                continue;
            };
            let parent = t.header.frame_id.trim_start_matches('/');
            let child = t.child_frame_id.trim_start_matches('/');
            let same = self
                .links
                .get(child)
                .is_some_and(|l| l.parent == parent && l.parent_from_child == iso);
            if !same && self.insert(parent, child, iso, is_static) {
                changed += 1;
            }
        }
        changed
    }

    /// Whether the tree knows `frame`.
    pub fn has_frame(&self, frame: &str) -> bool {
        self.links.contains_key(frame) || self.links.values().any(|l| l.parent == frame)
    }

    /// The frames from `frame` up to its root, `frame` first, each with
    /// `that_frame_from_frame` (so the last is `root_from_frame`).
    fn up(&self, frame: &str) -> Vec<(String, Isometry3<f64>)> {
        let mut out = vec![(frame.to_string(), Isometry3::identity())];
        let mut f = frame.to_string();
        let mut acc = Isometry3::identity();
        for _ in 0..MAX_DEPTH {
            let Some(l) = self.links.get(&f) else { break };
            acc = l.parent_from_child * acc;
            f = l.parent.clone();
            out.push((f.clone(), acc));
        }
        out
    }

    /// `target_from_source`: maps points in frame `source` into frame `target`, composed
    /// through their nearest common ancestor. `None` when the tree does not connect them.
    pub fn lookup(&self, target: &str, source: &str) -> Option<Isometry3<f64>> {
        let target = target.trim_start_matches('/');
        let source = source.trim_start_matches('/');
        if target == source {
            return Some(Isometry3::identity());
        }
        let from_source = self.up(source);
        let from_target = self.up(target);
        for (name, anc_from_source) in &from_source {
            if let Some((_, anc_from_target)) = from_target.iter().find(|(n, _)| n == name) {
                return Some(anc_from_target.inverse() * anc_from_source);
            }
        }
        None
    }

    /// The frames from `target` to `source` along the tree (both included), as `inspect`
    /// shows the chain; `None` when they are not connected.
    pub fn chain(&self, target: &str, source: &str) -> Option<Vec<String>> {
        let up_s: Vec<String> = self.up(source).into_iter().map(|(n, _)| n).collect();
        let up_t: Vec<String> = self.up(target).into_iter().map(|(n, _)| n).collect();
        let (i, common) = up_s.iter().enumerate().find(|(_, n)| up_t.contains(n))?;
        let j = up_t.iter().position(|n| n == common)?;
        let mut out: Vec<String> = up_t[..=j].to_vec();
        out.extend(up_s[..i].iter().rev().cloned());
        Some(out)
    }

    /// Whether every link along `chain` is static.
    pub fn is_static_chain(&self, chain: &[String]) -> bool {
        chain
            .iter()
            .filter_map(|f| self.links.get(f))
            .all(|l| l.is_static)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};
    use proptest::prelude::*;

    fn iso(t: [f64; 3], axis: [f64; 3], angle: f64) -> Isometry3<f64> {
        let axis = Vector3::from(axis);
        let rot = if axis.norm() > 1e-9 {
            UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle)
        } else {
            UnitQuaternion::identity()
        };
        Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), rot)
    }

    #[test]
    fn a_realsense_chain_composes_to_the_product() {
        let mut tf = TfTree::new();
        let a = iso([0.0, 0.0, 0.13], [0.0, 0.0, 1.0], 0.0);
        let b = iso([0.25, -0.015, 0.67], [0.0, 1.0, 0.0], 0.35);
        let c = iso([0.0, 0.015, 0.0], [1.0, 2.0, 3.0], 0.002);
        let d = iso(
            [0.0, 0.0, 0.0],
            [1.0, -1.0, 1.0],
            -2.0 * std::f64::consts::PI / 3.0,
        );
        assert!(tf.insert("base_footprint", "base_link", a, true));
        assert!(tf.insert("base_link", "camera_link", b, true));
        assert!(tf.insert("camera_link", "camera_color_frame", c, true));
        assert!(tf.insert("camera_color_frame", "camera_color_optical_frame", d, true));
        assert!(tf.insert(
            "base_link",
            "imu_link",
            iso([0.1, 0.0, 0.1], [0.0, 0.0, 1.0], 3.0),
            true
        ));
        let got = tf
            .lookup("base_footprint", "camera_color_optical_frame")
            .unwrap();
        let want = a * b * c * d;
        assert!((got.to_homogeneous() - want.to_homogeneous()).abs().max() < 1e-12);
        // the other way, and across branches
        let back = tf
            .lookup("camera_color_optical_frame", "base_footprint")
            .unwrap();
        assert!(
            (back.to_homogeneous() - want.inverse().to_homogeneous())
                .abs()
                .max()
                < 1e-12
        );
        let imu_in_cam = tf.lookup("camera_link", "imu_link").unwrap();
        let want = b.inverse() * iso([0.1, 0.0, 0.1], [0.0, 0.0, 1.0], 3.0);
        assert!(
            (imu_in_cam.to_homogeneous() - want.to_homogeneous())
                .abs()
                .max()
                < 1e-12
        );
        assert_eq!(
            tf.chain("base_footprint", "camera_color_optical_frame")
                .unwrap(),
            [
                "base_footprint",
                "base_link",
                "camera_link",
                "camera_color_frame",
                "camera_color_optical_frame"
            ]
        );
        assert!(tf.lookup("base_footprint", "laser").is_none());
    }

    #[test]
    fn cycles_are_refused() {
        let mut tf = TfTree::new();
        assert!(tf.insert("a", "b", Isometry3::identity(), true));
        assert!(tf.insert("b", "c", Isometry3::identity(), true));
        assert!(!tf.insert("c", "a", Isometry3::identity(), true));
        assert!(!tf.insert("a", "a", Isometry3::identity(), true));
        assert!(tf.lookup("a", "c").is_some());
    }

    proptest! {
        /// Any chain of random links composes to the product written out with nalgebra, and a
        /// point carried through the chain lands where the product puts it.
        #[test]
        fn lookup_equals_the_product(
            links in prop::collection::vec(
                (prop::array::uniform3(-2.0f64..2.0), prop::array::uniform3(-1.0f64..1.0), -3.0f64..3.0),
                1..7,
            ),
            p in prop::array::uniform3(-5.0f64..5.0),
        ) {
            let mut tf = TfTree::new();
            let mut product = Isometry3::identity();
            for (i, (t, axis, angle)) in links.iter().enumerate() {
                let l = iso(*t, *axis, *angle);
                tf.insert(&format!("f{i}"), &format!("f{}", i + 1), l, i % 2 == 0);
                product *= l;
            }
            let n = links.len();
            let got = tf.lookup("f0", &format!("f{n}")).unwrap();
            prop_assert!((got.to_homogeneous() - product.to_homogeneous()).abs().max() < 1e-9);
            let q = Point3::from(p);
            prop_assert!((got * q - product * q).norm() < 1e-9);
            let inv = tf.lookup(&format!("f{n}"), "f0").unwrap();
            prop_assert!(((inv * got).to_homogeneous() - Isometry3::<f64>::identity().to_homogeneous()).abs().max() < 1e-9);
        }
    }
}
