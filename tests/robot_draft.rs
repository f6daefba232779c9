//! `terramem robot`: robot files drafted from logs written in memory with `mcap::Writer` in a
//! real robot's conventions, checked against the values the log was written with.

mod log_common;

use log_common::*;
use terramem::log::msg::{CompressedImage, Header, MsgType, StringMsg, Time};
use terramem::robot::{Robot, RobotSource};
use terramem::robot_draft::draft;

/// A URDF with the four wheels at (±x, ±y) and cylinders of radius `r`, under `names`
/// (front-left, front-right, rear-left, rear-right).
fn urdf(names: [&str; 4], r: f64) -> String {
    let corners = [(0.3, 0.28), (0.3, -0.28), (-0.2, 0.28), (-0.2, -0.28)];
    let mut s = String::from(
        r#"<?xml version="1.0"?><robot name="t"><link name="base_footprint"/>
<link name="base_link"><inertial><mass value="40.5"/></inertial></link>
<joint name="j0" type="fixed"><parent link="base_footprint"/><child link="base_link"/><origin xyz="0 0 0.1"/></joint>"#,
    );
    for (name, (x, y)) in names.iter().zip(corners) {
        s.push_str(&format!(
            r#"<link name="{name}_link"><inertial><mass value="1.5"/></inertial><collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="{r}" length="0.1"/></geometry></collision></link>
<joint name="{name}" type="continuous"><parent link="base_link"/><child link="{name}_link"/><origin xyz="{x} {y} {}" rpy="0 0 0"/></joint>"#,
            r - 0.1
        ));
    }
    s.push_str("</robot>");
    s
}

fn description(text: &str) -> Msg {
    Msg::cdr(
        "/robot_description",
        MsgType::String,
        T0,
        StringMsg { data: text.into() }.encode(),
    )
}

fn depth_image(t_ns: u64) -> Msg {
    let m = CompressedImage {
        header: Header {
            stamp: Time::from_nanos(t_ns as i64),
            frame_id: "camera_depth_optical_frame".into(),
        },
        format: "16UC1; compressedDepth png".into(),
        data: jpeg(),
    };
    Msg::cdr(
        "/camera/depth/image_rect_raw/compressedDepth",
        MsgType::CompressedImage,
        t_ns,
        m.encode(),
    )
}

/// The test drive with its joints renamed, a URDF (when given) and a depth camera beside the
/// colour one, written with no robot.toml attachment.
fn write(dir: &std::path::Path, names: [&str; 4], urdf: Option<&str>, with_tf: bool) -> String {
    let mut msgs: Vec<Msg> = drive(2.0)
        .into_iter()
        .filter(|m| with_tf || m.topic != "/tf_static")
        .map(|m| {
            if m.topic == "/joint_states" {
                let mut names = names.to_vec();
                names.insert(0, "pan_joint");
                joints(m.t_ns, &names, 10.0, 1.5)
            } else {
                m
            }
        })
        .collect();
    for k in 0..40 {
        msgs.push(depth_image(T0 + k * 50_000_000));
    }
    if let Some(u) = urdf {
        msgs.insert(0, description(u));
    }
    msgs.sort_by_key(|m| m.t_ns);
    let layout = Layout {
        robot: false,
        ..Layout::default()
    };
    save(dir, "drive.mcap", &mcap_bytes(&msgs, &layout))
        .display()
        .to_string()
}

#[test]
fn a_urdf_and_the_tf_chain_give_a_complete_robot_file() {
    let dir = tempfile::tempdir().unwrap();
    let names = [
        "front_left_wheel_joint",
        "front_right_wheel_joint",
        "rear_left_wheel_joint",
        "rear_right_wheel_joint",
    ];
    let log = write(dir.path(), names, Some(&urdf(names, 0.165)), true);
    let d = draft(&log).unwrap();
    assert!(d.fill_in.is_empty(), "{:?}\n{}", d.fill_in, d.text);
    let r = d.robot().unwrap_or_else(|e| panic!("{e}\n{}", d.text));
    let v = &r.vehicle;
    assert!(
        (v.mass_kg - (40.5 + 4.0 * 1.5)).abs() < 1e-9,
        "{}",
        v.mass_kg
    );
    assert!((v.wheel_radius_m - 0.165).abs() < 1e-9);
    assert!((v.track_width_m - 0.56).abs() < 1e-9);
    assert!((v.wheelbase_m - 0.5).abs() < 1e-9);
    // the pan joint is not a wheel; the names carry the sides
    assert_eq!(v.wheel_joints, names);
    assert_eq!(v.base_frame, "base_footprint");
    // the tf chain reaches the camera: no [camera]
    assert_eq!(r.camera, None);
    assert!(
        d.text.contains("base_footprint -> camera_optical_frame"),
        "{}",
        d.text
    );
    // the colour camera, not the depth one
    assert_eq!(r.topics.image, "/camera/image_raw/compressed");
    assert_eq!(r.topics.camera_info, "/camera/camera_info");
    assert_eq!(r.topics.imu, "/imu/data");
    assert_eq!(r.topics.odom, "/odom");
    assert_eq!(r.topics.joint_states, ["/joint_states"]);
}

#[test]
fn sides_come_from_the_urdf_when_the_names_do_not_say() {
    let dir = tempfile::tempdir().unwrap();
    // listed rear-right first: the draft must reorder to left, right, left, right
    let names = ["wheel_3", "wheel_0", "wheel_1", "wheel_2"];
    let positions = ["wheel_0", "wheel_1", "wheel_2", "wheel_3"]; // fl, fr, rl, rr
    let log = write(dir.path(), names, Some(&urdf(positions, 0.1)), true);
    let d = draft(&log).unwrap();
    let r = d.robot().unwrap_or_else(|e| panic!("{e}\n{}", d.text));
    assert_eq!(
        r.vehicle.wheel_joints,
        ["wheel_0", "wheel_1", "wheel_2", "wheel_3"],
        "front first, left before right: {}",
        d.text
    );
    assert!(
        d.text.contains("sides: left, right, left, right"),
        "{}",
        d.text
    );
}

#[test]
fn what_the_log_cannot_tell_is_marked_and_refused_until_filled() {
    let dir = tempfile::tempdir().unwrap();
    let log = write(dir.path(), WHEELS, None, false);
    let d = draft(&log).unwrap();
    let fields: Vec<&str> = d
        .fill_in
        .iter()
        .map(|f| f.split(':').next().unwrap())
        .collect();
    assert_eq!(
        fields,
        [
            "vehicle.mass_kg",
            "vehicle.wheel_radius_m",
            "vehicle.track_width_m",
            "vehicle.wheelbase_m",
            "camera.height_m, camera.pitch_deg, camera.forward_m"
        ]
    );
    let e = d.robot().unwrap_err().to_string();
    assert!(e.contains("vehicle.mass_kg"), "{e}");
    // filled in, it loads: the builtin robot's values give the builtin robot
    let b = Robot::builtin();
    let mut text = d.text.clone();
    for (key, value) in [
        ("mass_kg", b.vehicle.mass_kg),
        ("wheel_radius_m", b.vehicle.wheel_radius_m),
        ("track_width_m", b.vehicle.track_width_m),
        ("wheelbase_m", b.vehicle.wheelbase_m),
        ("height_m", 0.8),
        ("pitch_deg", 20.0),
        ("forward_m", 0.25),
    ] {
        text = text.replace(&format!("{key} = nan"), &format!("{key} = {value:?}"));
    }
    let r = Robot::from_toml(&text, RobotSource::Builtin).unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!(r.vehicle, b.vehicle);
    assert_eq!(r.camera, b.camera);
}

#[test]
fn the_command_writes_atomically_and_keeps_an_existing_file() {
    let dir = tempfile::tempdir().unwrap();
    let log = write(dir.path(), WHEELS, None, true);
    let out = dir.path().join("robot.toml");
    let bin = env!("CARGO_BIN_EXE_terramem");
    let run = |extra: &[&str]| {
        let mut args = vec!["robot", log.as_str(), "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        std::process::Command::new(bin)
            .args(&args)
            .output()
            .unwrap()
    };
    let o = run(&[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let first = std::fs::read_to_string(&out).unwrap();
    assert!(first.contains("FILL IN"), "{first}");
    std::fs::write(&out, "# mine\n").unwrap();
    let o = run(&[]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("exists") && err.contains("--force"), "{err}");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "# mine\n");
    let o = run(&["--force"]);
    assert!(o.status.success());
    assert_eq!(std::fs::read_to_string(&out).unwrap(), first);
}
