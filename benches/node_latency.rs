//! Latency of `terramem node`, from a camera image's stamp to the costmap's publication:
//! a simulated 640×480 drive at 15 Hz played (with `/clock`) to a learning node, both in this
//! process on a private ROS_DOMAIN_ID over loopback, on the developers' machine. Budget:
//! median ≤ 20 ms and p99 ≤ 66 ms (one frame period) while learning. Prints the figures and
//! MET or MISSED. `TERRAMEM_BENCH_SECONDS` sets the drive's length (default 60 s).

#[path = "../tests/common/ros.rs"]
mod ros;

use std::sync::atomic::AtomicBool;

fn main() {
    // `cargo bench` passes --bench; `cargo test --benches` runs it with no argument: quick
    if !std::env::args().any(|a| a == "--bench") {
        eprintln!("node_latency: run with `cargo bench --bench node_latency`");
        return;
    }
    let seconds: f64 = std::env::var("TERRAMEM_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60.0);
    let dir = tempfile::tempdir().expect("tempdir");
    let stop = AtomicBool::new(false);
    let train = terramem::sim::drive::simulate(
        &terramem::sim::drive::SimParams {
            seconds: 30.0,
            seed: 51,
            ..Default::default()
        },
        &dir.path().join("train.mcap"),
        &stop,
        &mut |_| {},
    )
    .expect("simulate");
    let test = terramem::sim::drive::simulate(
        &terramem::sim::drive::SimParams {
            seconds,
            seed: 52,
            ..Default::default()
        },
        &dir.path().join("test.mcap"),
        &stop,
        &mut |_| {},
    )
    .expect("simulate");
    let bank = dir.path().join("bank");
    let (built, _) = terramem::pipeline::replay::replay(
        &[train.log.display().to_string()],
        &bank,
        &terramem::pipeline::replay::ReplayParams::default(),
        &stop,
        &mut |_, _| {},
    )
    .expect("replay");
    terramem::bank::save_bank(&built.expect("a bank"), &bank).expect("save");

    let d = ros::domain(19);
    let node = ros::RunningNode::start(ros::node_params(
        &bank,
        ros::ros(d, &[("use_sim_time", "true")]),
        true,
        None,
    ));
    let played = ros::play_log(&test.log, ros::ros(d, &[]), true, None);
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let s = node.stop();
    let (median, p99) = (
        s.latency_median_ms.unwrap_or(f64::INFINITY),
        s.latency_p99_ms.unwrap_or(f64::INFINITY),
    );
    let frames = (seconds * 15.0).round();
    println!(
        "node latency, image stamp to costmap, 640x480 at 15 Hz, learning ({:.0} s, {} messages played): \
         median {median:.1} ms, p99 {p99:.1} ms; {} of {frames} frames predicted, {} dropped, {} labels learned",
        seconds, played.messages, s.frames, s.frames_dropped, s.labels_learned
    );
    let met = median <= 20.0 && p99 <= 66.0;
    println!(
        "budget median <= 20 ms and p99 <= 66 ms: {}",
        if met { "MET" } else { "MISSED" }
    );
}
