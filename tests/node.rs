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

/// The node's parameters are declared: a ROS 2 client (ros2-client's own, as `ros2 param get`
/// does it) reads back the values given with `-p` and the defaults.
#[test]
fn parameters_can_be_read_back() {
    use ros2_client::rcl_interfaces::{GetParametersRequest, GetParametersResponse};
    use ros2_client::{
        Context, ContextOptions, Name, NodeName, NodeOptions, ParameterValue, QosProfile,
        ServiceMapping, ServiceTypeName,
    };
    let dir = tempfile::tempdir().unwrap();
    let (log, _) = common::drive(dir.path(), "p", common::small(8.0, 5));
    let bank = common::bank(dir.path(), "bank", &[&log], 5);
    let d = domain(8);
    let _node = RunningNode::start(node_params(
        &bank,
        ros(d, &[("cost_weight_friction", "0.5")]),
        false,
        None,
    ));
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let context = Context::with_options(ContextOptions::new().domain_id(d)).unwrap();
        let mut node = context
            .new_node(
                NodeName::new("/", "param_reader").unwrap(),
                NodeOptions::new().enable_rosout(false),
            )
            .unwrap();
        let spinner = node.spinner().unwrap();
        std::thread::spawn(move || futures::executor::block_on(spinner.spin()));
        let client = node
            .create_client::<GetParametersRequest, GetParametersResponse>(
                ServiceMapping::Enhanced,
                &Name::new("/terramem", "get_parameters").unwrap(),
                &ServiceTypeName::new("rcl_interfaces", "GetParameters"),
                QosProfile::publisher_default(),
                QosProfile::publisher_default(),
            )
            .unwrap();
        let response = futures::executor::block_on(async {
            client.wait_for_service(&node).await;
            client
                .async_call_service(GetParametersRequest {
                    names: vec![
                        "cost_weight_friction".into(),
                        "cost_weight_resistance".into(),
                        "overlay_every".into(),
                        "use_sim_time".into(),
                    ],
                })
                .await
        });
        let values: Vec<ParameterValue> = response
            .expect("get_parameters")
            .values
            .into_iter()
            .map(ParameterValue::from)
            .collect();
        let _ = tx.send(values);
    });
    let values = rx
        .recv_timeout(std::time::Duration::from_secs(30))
        .expect("the node answered get_parameters within 30 s");
    assert_eq!(
        values,
        vec![
            ParameterValue::Double(0.5),
            ParameterValue::Double(1.0),
            ParameterValue::Integer(3),
            ParameterValue::Boolean(false),
        ]
    );
}
