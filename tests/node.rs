//! `terramem node` and `terramem play` in one process on a private ROS_DOMAIN_ID, over
//! loopback: the node's predictions on a played drive equal `run`'s on the same log, frame for
//! frame, for every frame it kept, and at real rate on the developers' 2 cores it keeps at
//! least 99 % of the frames.

mod common;

use common::ros::{domain, node_params, play_log, predictions_by_stamp, ros, RunningNode};
use std::sync::atomic::AtomicBool;
use terramem::agent::run::{run, RunParams};

#[test]
fn node_predictions_equal_runs_frame_for_frame() {
    let dir = tempfile::tempdir().unwrap();
    // 640×480 at 15 Hz, as a robot's camera
    let params = terramem::sim::drive::SimParams {
        seconds: 10.0,
        seed: 31,
        ..terramem::sim::drive::SimParams::default()
    };
    let (log, _) = common::drive(dir.path(), "d", params);
    let bank = common::bank(dir.path(), "bank", &[&log], 10);

    // run's predictions of the log, learning off
    let run_jsonl = dir.path().join("run.jsonl");
    run(
        &RunParams {
            log: log.display().to_string(),
            robot: None,
            follow: false,
            bank: bank.clone(),
            out_bank: None,
            checkpoint_every_s: 30.0,
            predictions: Some(run_jsonl.clone()),
            out_mcap: None,
            outputs: Default::default(),
            agent: terramem::agent::AgentParams {
                learn: false,
                ..Default::default()
            },
        },
        &AtomicBool::new(false),
        &mut |_, _| {},
    )
    .expect("run");

    // the node, on the played log with its clock
    let d = domain(1);
    let node_jsonl = dir.path().join("node.jsonl");
    let node = RunningNode::start(node_params(
        &bank,
        ros(d, &[("use_sim_time", "true")]),
        false,
        Some(node_jsonl.clone()),
    ));
    let played = play_log(&log, ros(d, &[]), true, None);
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let summary = node.stop();

    let want = predictions_by_stamp(&run_jsonl);
    let got = predictions_by_stamp(&node_jsonl);
    assert!(played.messages > 0);
    let kept = got.len() as f64 / want.len() as f64;
    eprintln!(
        "node kept {} of {} frames ({:.1} %), dropped {}, latency median {:?} ms, p99 {:?} ms",
        got.len(),
        want.len(),
        100.0 * kept,
        summary.frames_dropped,
        summary.latency_median_ms,
        summary.latency_p99_ms
    );
    assert!(
        kept >= 0.99,
        "the node kept {:.1} % of the frames",
        100.0 * kept
    );
    let mut compared = 0;
    for (stamp, g) in &got {
        let w = want
            .get(stamp)
            .unwrap_or_else(|| panic!("the node predicted a frame at {stamp} that run did not"));
        assert_eq!(g["width"], w["width"]);
        assert_eq!(g["height"], w["height"]);
        let (gc, wc) = (
            g["chips"].as_array().unwrap(),
            w["chips"].as_array().unwrap(),
        );
        assert_eq!(gc.len(), wc.len(), "chips of the frame at {stamp}");
        for (a, b) in gc.iter().zip(wc) {
            // every field of the contract, exactly; the terrain map's fused values depend on
            // when odometry arrived, and are compared apart
            for k in [
                "x",
                "y",
                "w",
                "h",
                "resistance",
                "roughness",
                "friction",
                "confidence",
                "exemplar",
                "known",
            ] {
                assert_eq!(a[k], b[k], "{k} of a chip of the frame at {stamp}");
            }
        }
        compared += 1;
    }
    assert_eq!(compared, got.len());
}
