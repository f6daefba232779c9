//! Labels against the simulator's truth (issue: "What the wheels felt").

mod common;

use std::sync::atomic::AtomicBool;
use terramem::eval::{median, relative_error};
use terramem::labels::{Crossed, LabelParams, Resolved};
use terramem::log::{Drive, DriveOptions};
use terramem::pipeline::labels::label_drive;
use terramem::sim::vehicle::RouteKind;
use terramem::truth::world::{TerrainKind, World};

fn labels_of(log: &std::path::Path) -> Vec<Resolved<()>> {
    let mut drive = Drive::open(log.to_str().unwrap(), &DriveOptions::default()).unwrap();
    let mut out = Vec::new();
    // 12 m, twice the default range: these tests follow chips seen far ahead.
    let params = LabelParams {
        max_range_m: 12.0,
        ..LabelParams::default()
    };
    label_drive(&mut drive, params, &AtomicBool::new(false), |r| {
        if r.label.is_some() {
            out.push(r)
        }
    })
    .unwrap();
    out
}

struct Errors {
    resistance: f64,
    roughness: f64,
    /// Roughness away from the strips that the simulator lays along the start of every route
    /// with one edge between the wheels (|y| > 4 m): roughness belongs to the whole vehicle
    /// (contract 3.4), so where the two sides cross different ground it is their mix.
    roughness_same_ground: f64,
    friction_low_grip: Option<f64>,
    n: usize,
}

fn errors(labels: &[Resolved<()>], world: &World) -> Errors {
    let (mut er, mut eh, mut ef, mut es) = (vec![], vec![], vec![], vec![]);
    for r in labels {
        let l = r.label.unwrap();
        let t = world.vti_at(r.seen.centre[0], r.seen.centre[1]);
        if let Some(s) = l.vti.resistance {
            er.push(relative_error(s.mean, t.resistance));
        }
        if let Some(s) = l.vti.roughness {
            let e = relative_error(s.mean, t.roughness);
            eh.push(e);
            if r.seen.centre[1].abs() > 4.0 {
                es.push(e);
            }
        }
        if let (Some(s), true) = (l.vti.friction, t.friction < 0.5) {
            ef.push(relative_error(s.mean, t.friction));
        }
    }
    Errors {
        resistance: median(&er).unwrap(),
        roughness: median(&eh).unwrap(),
        roughness_same_ground: median(&es).unwrap_or(f64::NAN),
        friction_low_grip: median(&ef),
        n: labels.len(),
    }
}

#[test]
fn labels_match_truth_on_a_mixed_drive() {
    let dir = tempfile::tempdir().unwrap();
    let (log, truth) = common::drive(dir.path(), "mixed", common::small(60.0, 3));
    let labels = labels_of(&log);
    let e = errors(&labels, &truth.world);
    eprintln!(
        "mixed drive: {} labelled chips; median error resistance {:.3}, roughness {:.3} ({:.3} where both sides cross the same ground), friction (low grip) {:?}",
        e.n, e.resistance, e.roughness, e.roughness_same_ground, e.friction_low_grip
    );
    assert!(e.n > 1000, "{}", e.n);
    assert!(e.resistance <= 0.05, "resistance {}", e.resistance);
    assert!(
        e.roughness_same_ground <= 0.15,
        "roughness {}",
        e.roughness_same_ground
    );
    assert!(
        e.friction_low_grip.unwrap_or(0.0) <= 0.10,
        "{:?}",
        e.friction_low_grip
    );
}

#[test]
fn friction_is_measured_on_low_grip_ground() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = common::small(30.0, 4);
    p.world = Some(World::uniform(TerrainKind::SnowIce));
    let (log, truth) = common::drive(dir.path(), "ice", p);
    let labels = labels_of(&log);
    let e = errors(&labels, &truth.world);
    eprintln!(
        "ice: {} chips, friction error {:?}",
        e.n, e.friction_low_grip
    );
    assert!(
        e.friction_low_grip.unwrap() <= 0.10,
        "{:?}",
        e.friction_low_grip
    );
    let mut p = common::small(30.0, 5);
    p.world = Some(World::uniform(TerrainKind::DirtMud));
    let (log, truth) = common::drive(dir.path(), "mud", p);
    let e = errors(&labels_of(&log), &truth.world);
    eprintln!(
        "mud: {} chips, friction error {:?}",
        e.n, e.friction_low_grip
    );
    assert!(
        e.friction_low_grip.unwrap() <= 0.10,
        "{:?}",
        e.friction_low_grip
    );
}

#[test]
fn each_side_is_labelled_from_its_own_wheels() {
    // Left wheels on sand, right wheels on asphalt, driving straight along y = 0.
    let dir = tempfile::tempdir().unwrap();
    let mut p = common::small(30.0, 6);
    p.world = Some(World::split(TerrainKind::Sand, TerrainKind::Asphalt));
    p.route = RouteKind::Straight { speed_mps: 1.5 };
    let (log, truth) = common::drive(dir.path(), "split", p);
    let labels = labels_of(&log);
    let one_sided: Vec<_> = labels
        .iter()
        .filter(|r| r.label.unwrap().side != Crossed::Both)
        .collect();
    let correct = one_sided
        .iter()
        .filter(|r| {
            let left_ground = r.seen.centre[1] > 0.0;
            (r.label.unwrap().side == Crossed::Left) == left_ground
        })
        .count();
    let share = correct as f64 / one_sided.len().max(1) as f64;
    let e = errors(&labels, &truth.world);
    eprintln!(
        "split: {} chips, {} one-sided, {:.1} % correct side; resistance error {:.3}",
        labels.len(),
        one_sided.len(),
        100.0 * share,
        e.resistance
    );
    assert!(one_sided.len() > 100);
    assert!(share >= 0.8, "{share}");
    assert!(e.resistance <= 0.05, "{}", e.resistance);
}

#[test]
fn turning_in_circles_labels_as_well_as_driving_straight() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = common::small(40.0, 7);
    p.route = RouteKind::Circle {
        radius_m: 6.0,
        speed_mps: 1.2,
    };
    let (log, truth) = common::drive(dir.path(), "circle", p);
    let circle = errors(&labels_of(&log), &truth.world);
    let mut p = common::small(40.0, 7);
    p.route = RouteKind::Straight { speed_mps: 1.2 };
    let (log, truth) = common::drive(dir.path(), "straight", p);
    let straight = errors(&labels_of(&log), &truth.world);
    eprintln!(
        "circle: {} chips res {:.3} rough {:.3}; straight: {} chips res {:.3} rough {:.3}",
        circle.n,
        circle.resistance,
        circle.roughness,
        straight.n,
        straight.resistance,
        straight.roughness
    );
    assert!(circle.n > 500);
    assert!(circle.resistance <= 0.05 && circle.roughness <= 0.15);
    assert!(circle.resistance <= straight.resistance.max(0.02) * 1.5);
}

#[test]
fn a_chip_seen_ahead_takes_the_samples_from_when_the_wheels_got_there() {
    // Asphalt until x = 12 m, sand after. From x ≈ 4 m the camera sees the sand 8 m ahead
    // while the wheels are still on asphalt.
    let dir = tempfile::tempdir().unwrap();
    let mut p = common::small(20.0, 8);
    p.world = Some(World::step(TerrainKind::Asphalt, TerrainKind::Sand, 12.0));
    p.route = RouteKind::Straight { speed_mps: 1.5 };
    let (log, truth) = common::drive(dir.path(), "step", p);
    let labels = labels_of(&log);
    let sand = truth.world.vti_at(20.0, 0.0).resistance;
    let asphalt = truth.world.vti_at(0.0, 0.0).resistance;
    // Chips on the sand seen far ahead, at frames when the vehicle was still on asphalt.
    let ahead: Vec<f64> = labels
        .iter()
        .filter(|r| {
            // Seen from at least 6 m away, while the vehicle stood before x = 10 m.
            r.seen.range_m > 6.0
                && r.seen.centre[0] - r.seen.range_m < 10.0
                && r.seen.centre[0] > 12.5
        })
        .filter_map(|r| r.label.unwrap().vti.resistance.map(|s| s.mean))
        .collect();
    let before: Vec<f64> = labels
        .iter()
        .filter(|r| r.seen.centre[0] < 11.5)
        .filter_map(|r| r.label.unwrap().vti.resistance.map(|s| s.mean))
        .collect();
    let m_ahead = median(&ahead).unwrap();
    let m_before = median(&before).unwrap();
    eprintln!("sand ahead {m_ahead:.3} (true {sand:.3}), asphalt {m_before:.3} (true {asphalt:.3}), {} chips", ahead.len());
    assert!(ahead.len() > 20);
    assert!(relative_error(m_ahead, sand) < 0.05, "{m_ahead} vs {sand}");
    assert!(
        relative_error(m_before, asphalt) < 0.1,
        "{m_before} vs {asphalt}"
    );
}

/// Where the wheels pulled without measurable slip, the label carries a lower bound of friction
/// instead of a measurement, and the simulator's true friction lies above it.
#[test]
fn friction_lower_bounds_hold_where_the_wheels_did_not_slip() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = common::small(30.0, 9);
    // grass (μ 0.55, C_rr 0.05): the slip hovers about the 1 % threshold, so a drive gives
    // both measurements and bounds; rock (μ 0.7, C_rr 0.04) slips about 0.5 %: bounds only
    p.world = Some(World::step(TerrainKind::Grass, TerrainKind::Rock, 15.0));
    p.route = RouteKind::Straight { speed_mps: 1.5 };
    let (log, truth) = common::drive(dir.path(), "grip", p);
    let labels = labels_of(&log);
    let (mut bounds, mut below, mut both, mut rock) = (0usize, 0usize, 0usize, 0usize);
    let mut tightness = Vec::new();
    for r in &labels {
        let l = r.label.unwrap();
        let Some(b) = l.friction_min else { continue };
        bounds += 1;
        both += usize::from(l.vti.friction.is_some());
        let t = truth
            .world
            .vti_at(r.seen.centre[0], r.seen.centre[1])
            .friction;
        // a chip's bound is the mean of its samples' bounds; each is the friction formula at
        // the 1 % slip threshold, so none may exceed the truth beyond the sensors' noise
        below += usize::from(b.mean <= t * 1.05);
        tightness.push(b.mean / t);
        let kind = truth
            .world
            .region_at(r.seen.centre[0], r.seen.centre[1])
            .kind;
        rock += usize::from(kind == TerrainKind::Rock);
    }
    let share = below as f64 / bounds.max(1) as f64;
    eprintln!(
        "grip: {} labelled chips, {bounds} with a friction bound ({rock} on rock), {:.1} % at or below the truth, median bound / truth {:.2}",
        labels.len(),
        100.0 * share,
        median(&tightness).unwrap_or(f64::NAN)
    );
    assert!(bounds > 100, "{bounds} chips with a bound");
    assert!(rock > 100, "rock hardly slips: it must get bounds ({rock})");
    assert_eq!(both, 0, "a measured friction supersedes the bounds");
    assert!(share >= 0.95, "{share}");
}
