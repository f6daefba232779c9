//! The parts of a URDF (`/robot_description`) a robot file needs: each link's pose in the root
//! link, the masses, each joint's child link and the wheels' cylinder radii.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use std::collections::BTreeMap;
/// Pose of every URDF link in the root link's frame, the masses, and each joint's child.
#[derive(Debug, Default)]
pub(super) struct Urdf {
    /// link → pose in the root link.
    pub(super) link_pose: BTreeMap<String, Isometry3<f64>>,
    /// joint → child link.
    pub(super) joint_child: BTreeMap<String, String>,
    /// link → wheel radius from its collision (else visual) cylinder or sphere.
    pub(super) link_radius: BTreeMap<String, f64>,
    pub(super) mass_kg: f64,
    pub(super) links_with_mass: usize,
}

pub(super) fn xyz(s: Option<&str>) -> Option<[f64; 3]> {
    let v: Vec<f64> = s?
        .split_whitespace()
        .map(str::parse)
        .collect::<Result<_, _>>()
        .ok()?;
    (v.len() == 3 && v.iter().all(|x| x.is_finite())).then(|| [v[0], v[1], v[2]])
}

/// Parses the parts of a URDF the robot file needs; `Err` says why it cannot.
pub(super) fn parse_urdf(text: &str) -> Result<Urdf, String> {
    let doc = roxmltree::Document::parse(text).map_err(|e| format!("not valid XML: {e}"))?;
    let root = doc.root_element();
    if root.tag_name().name() != "robot" {
        return Err(format!(
            "the root element is <{}>, not <robot>",
            root.tag_name().name()
        ));
    }
    let mut u = Urdf::default();
    let mut parent_of: BTreeMap<String, (String, Isometry3<f64>)> = BTreeMap::new();
    let mut links = Vec::new();
    for node in root.children().filter(|n| n.is_element()) {
        match node.tag_name().name() {
            "link" => {
                let Some(name) = node.attribute("name") else {
                    continue;
                };
                links.push(name.to_string());
                let mass = node
                    .descendants()
                    .find(|n| n.has_tag_name("mass"))
                    .and_then(|n| n.attribute("value"))
                    .and_then(|v| v.trim().parse::<f64>().ok())
                    .filter(|m| m.is_finite() && *m > 0.0);
                if let Some(m) = mass {
                    u.mass_kg += m;
                    u.links_with_mass += 1;
                }
                let radius = ["collision", "visual"].iter().find_map(|kind| {
                    node.children()
                        .filter(|n| n.has_tag_name(*kind))
                        .flat_map(|n| n.descendants())
                        .find(|n| n.has_tag_name("cylinder") || n.has_tag_name("sphere"))
                        .and_then(|n| n.attribute("radius"))
                        .and_then(|r| r.trim().parse::<f64>().ok())
                        .filter(|r| r.is_finite() && *r > 0.0)
                });
                if let Some(r) = radius {
                    u.link_radius.insert(name.to_string(), r);
                }
            }
            "joint" => {
                let (Some(name), Some(parent), Some(child)) = (
                    node.attribute("name"),
                    node.children()
                        .find(|n| n.has_tag_name("parent"))
                        .and_then(|n| n.attribute("link")),
                    node.children()
                        .find(|n| n.has_tag_name("child"))
                        .and_then(|n| n.attribute("link")),
                ) else {
                    continue;
                };
                let origin = node.children().find(|n| n.has_tag_name("origin"));
                let t = origin
                    .and_then(|o| xyz(o.attribute("xyz")))
                    .unwrap_or([0.0; 3]);
                let r = origin
                    .and_then(|o| xyz(o.attribute("rpy")))
                    .unwrap_or([0.0; 3]);
                let iso = Isometry3::from_parts(
                    Translation3::new(t[0], t[1], t[2]),
                    UnitQuaternion::from_euler_angles(r[0], r[1], r[2]),
                );
                parent_of.insert(child.to_string(), (parent.to_string(), iso));
                u.joint_child.insert(name.to_string(), child.to_string());
            }
            _ => {}
        }
    }
    for link in &links {
        let mut pose = Isometry3::identity();
        let mut at = link.clone();
        for _ in 0..=links.len() {
            let Some((parent, iso)) = parent_of.get(&at) else {
                break;
            };
            pose = iso * pose;
            at = parent.clone();
        }
        u.link_pose.insert(link.clone(), pose);
    }
    Ok(u)
}
