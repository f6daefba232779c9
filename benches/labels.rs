//! Labelling throughput: a simulated drive's proprioception and camera chip grids (no image
//! decoding, as the target says) pushed through the `Labeler`: VTI filters, trajectory,
//! wheel-track index, footprints and association. Throughput is in seconds of drive.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;
use terramem::features::{chip_grid, ChipBox};
use terramem::labels::{LabelParams, Labeler};
use terramem::log::msg::CameraInfo;
use terramem::log::LogEvent;
use terramem::robot::Robot;
use terramem::sim::vehicle::{Ground, RouteKind, Vehicle, VehicleParams};

const DRIVE_S: f64 = 120.0;

/// The events of a drive in log order, with the frames' chip grids.
fn drive() -> (Robot, Vec<LogEvent>, Vec<ChipBox>) {
    let robot = Robot::builtin();
    let mut v = Vehicle::new(
        VehicleParams::from_robot(&robot),
        RouteKind::Mixed,
        3,
        150.0,
    );
    let ground = |x: f64, _y: f64| Ground {
        resistance: if (x / 5.0).floor() as i64 % 2 == 0 {
            0.02
        } else {
            0.1
        },
        roughness: 0.8,
        friction: 0.4,
    };
    let (f, c) = (457.0, (320.0, 240.0));
    let mut events = vec![LogEvent::CameraInfo {
        t_ns: 0,
        info: CameraInfo {
            width: 640,
            height: 480,
            k: [f, 0.0, c.0, 0.0, f, c.1, 0.0, 0.0, 1.0],
            ..Default::default()
        },
    }];
    let steps = (DRIVE_S * 100.0) as u64;
    for i in 1..=steps {
        let w = v.step(0.01, &ground);
        let s = *v.state();
        let t_ns = (i * 10_000_000) as i64;
        events.push(LogEvent::Imu {
            frame_id: "base_link".into(),
            t_ns,
            linear_acceleration: [s.accel, 0.0, 9.81 + 0.1 * ((i * 7919) % 13) as f64 / 13.0],
            angular_velocity: [0.0, 0.0, s.yaw_rate],
        });
        if i % 2 == 0 {
            events.push(LogEvent::Wheels {
                t_ns,
                velocity: w.velocity.to_vec(),
                effort: w.effort.to_vec(),
            });
            events.push(LogEvent::Odom {
                child_frame_id: "base_footprint".into(),
                t_ns,
                position: [s.x, s.y, 0.0],
                orientation: [0.0, 0.0, (s.yaw / 2.0).sin(), (s.yaw / 2.0).cos()],
                speed_mps: s.speed,
                yaw_rate: s.yaw_rate,
            });
        }
    }
    let mut labeler: Labeler<()> = Labeler::new(&robot, LabelParams::default()).unwrap();
    labeler.push(&events[0]);
    let chips = chip_grid(labeler.roi(640, 480), 24);
    (robot, events, chips)
}

fn label(robot: &Robot, events: &[LogEvent], chips: &[ChipBox]) -> u64 {
    let mut labeler: Labeler<()> = Labeler::new(robot, LabelParams::default()).unwrap();
    let mut next_frame = 0i64;
    let mut frame = 0u64;
    let mut labelled = 0u64;
    for e in events {
        labeler.push(e);
        if e.t_ns() >= next_frame {
            next_frame += 66_666_667;
            labeler.add_frame(frame, e.t_ns(), chips.iter().map(|c| (*c, ())));
            frame += 1;
            labelled += labeler
                .pop_resolved()
                .iter()
                .filter(|r| r.label.is_some())
                .count() as u64;
        }
    }
    labelled
        + labeler
            .finish()
            .iter()
            .filter(|r| r.label.is_some())
            .count() as u64
}

fn bench(c: &mut Criterion) {
    let (robot, events, chips) = drive();
    let mut g = c.benchmark_group("labels");
    g.sample_size(10);
    g.measurement_time(std::time::Duration::from_secs(20));
    g.throughput(Throughput::Elements(DRIVE_S as u64));
    g.bench_function(
        format!("{DRIVE_S:.0}s_drive_640x480_{}chips", chips.len()),
        |b| b.iter(|| black_box(label(&robot, &events, &chips))),
    );
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
