//! Round trips for the seven ROS 2 message types (random field values, both byte orders),
//! hostile payloads that must give errors and never panic or allocate, and a simulated
//! drive read back through `Drive` against what the simulator says it wrote.

use proptest::prelude::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::AtomicBool;
use terramem::log::cdr::{CdrError, CdrWriter};
use terramem::log::msg::{
    CameraInfo, CompressedImage, Header, Image, Imu, JointState, Odometry, RegionOfInterest,
    TfMessage, Time, TransformStamped,
};
use terramem::log::{Drive, DriveOptions, ImageKind, LogEvent};
use terramem::robot::{Robot, RobotSource};
use terramem::sim::drive::{simulate, SimParams};
use terramem::truth::Truth;

// ---------------------------------------------------------------------------------------
// An allocator that records the largest request made by a thread that asked to be watched,
// so "refused before allocating" is checked, not assumed.

struct Watching;

thread_local! {
    static WATCH: Cell<bool> = const { Cell::new(false) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Watching {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

fn note(size: usize) {
    let _ = WATCH.try_with(|w| {
        if w.get() {
            let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
        }
    });
}

#[global_allocator]
static ALLOC: Watching = Watching;

/// Runs `f` and returns its result with the largest single allocation it made (bytes).
fn largest_allocation<T>(f: impl FnOnce() -> T) -> (T, usize) {
    LARGEST.with(|l| l.set(0));
    WATCH.with(|w| w.set(true));
    let out = f();
    WATCH.with(|w| w.set(false));
    (out, LARGEST.with(|l| l.get()))
}

// ---------------------------------------------------------------------------------------
// Strategies.

fn text() -> impl Strategy<Value = String> {
    // No NUL: a ROS string ends at its first NUL.
    "[a-zA-Z0-9_/ .é中-]{0,24}"
}

fn f64s<const N: usize>() -> impl Strategy<Value = [f64; N]> {
    prop::array::uniform::<_, N>(any::<f64>())
}

fn time() -> impl Strategy<Value = Time> {
    (any::<i32>(), any::<u32>()).prop_map(|(sec, nanosec)| Time { sec, nanosec })
}

fn header() -> impl Strategy<Value = Header> {
    (time(), text()).prop_map(|(stamp, frame_id)| Header { stamp, frame_id })
}

fn bytes(max: usize) -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(any::<u8>(), 0..max)
}

fn f64_vec(max: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(any::<f64>(), 0..max)
}

#[derive(Debug, Clone)]
struct OwnedCompressed {
    header: Header,
    format: String,
    data: Vec<u8>,
}

fn compressed() -> impl Strategy<Value = OwnedCompressed> {
    (header(), text(), bytes(300)).prop_map(|(header, format, data)| OwnedCompressed {
        header,
        format,
        data,
    })
}

#[derive(Debug, Clone)]
struct OwnedImage {
    header: Header,
    height: u32,
    width: u32,
    encoding: String,
    is_bigendian: u8,
    step: u32,
    data: Vec<u8>,
}

fn image() -> impl Strategy<Value = OwnedImage> {
    (
        header(),
        any::<u32>(),
        any::<u32>(),
        text(),
        any::<u8>(),
        any::<u32>(),
        bytes(300),
    )
        .prop_map(
            |(header, height, width, encoding, is_bigendian, step, data)| OwnedImage {
                header,
                height,
                width,
                encoding,
                is_bigendian,
                step,
                data,
            },
        )
}

fn camera_info() -> impl Strategy<Value = CameraInfo> {
    (
        (header(), any::<u32>(), any::<u32>(), text(), f64_vec(8)),
        (f64s::<9>(), f64s::<9>(), f64s::<12>()),
        (any::<u32>(), any::<u32>()),
        (
            any::<u32>(),
            any::<u32>(),
            any::<u32>(),
            any::<u32>(),
            any::<bool>(),
        ),
    )
        .prop_map(
            |((header, height, width, distortion_model, d), (k, r, p), (bx, by), roi)| CameraInfo {
                header,
                height,
                width,
                distortion_model,
                d,
                k,
                r,
                p,
                binning_x: bx,
                binning_y: by,
                roi: RegionOfInterest {
                    x_offset: roi.0,
                    y_offset: roi.1,
                    height: roi.2,
                    width: roi.3,
                    do_rectify: roi.4,
                },
            },
        )
}

fn tf() -> impl Strategy<Value = TfMessage> {
    prop::collection::vec(
        (header(), text(), f64s::<3>(), f64s::<4>()).prop_map(
            |(header, child_frame_id, translation, rotation)| TransformStamped {
                header,
                child_frame_id,
                translation,
                rotation,
            },
        ),
        0..5,
    )
    .prop_map(|transforms| TfMessage { transforms })
}

fn imu() -> impl Strategy<Value = Imu> {
    (
        header(),
        f64s::<4>(),
        f64s::<9>(),
        f64s::<3>(),
        f64s::<9>(),
        f64s::<3>(),
        f64s::<9>(),
    )
        .prop_map(|(header, o, oc, av, avc, la, lac)| Imu {
            header,
            orientation: o,
            orientation_covariance: oc,
            angular_velocity: av,
            angular_velocity_covariance: avc,
            linear_acceleration: la,
            linear_acceleration_covariance: lac,
        })
}

fn joint_state() -> impl Strategy<Value = JointState> {
    (
        header(),
        prop::collection::vec(text(), 0..6),
        f64_vec(6),
        f64_vec(6),
        f64_vec(6),
    )
        .prop_map(|(header, name, position, velocity, effort)| JointState {
            header,
            name,
            position,
            velocity,
            effort,
        })
}

fn odometry() -> impl Strategy<Value = Odometry> {
    (
        header(),
        text(),
        f64s::<3>(),
        f64s::<4>(),
        f64s::<36>(),
        f64s::<3>(),
        f64s::<3>(),
        f64s::<36>(),
    )
        .prop_map(|(header, child, pos, ori, pc, lin, ang, tc)| Odometry {
            header,
            child_frame_id: child,
            position: pos,
            orientation: ori,
            pose_covariance: pc,
            linear: lin,
            angular: ang,
            twist_covariance: tc,
        })
}

// ---------------------------------------------------------------------------------------
// Field-by-field comparison. Floats are compared by their bits, so NaN payloads and -0.0
// must survive too.

fn same_f64s(a: &[f64], b: &[f64], what: &str) -> Result<(), TestCaseError> {
    prop_assert_eq!(a.len(), b.len(), "{} length", what);
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        prop_assert_eq!(x.to_bits(), y.to_bits(), "{}[{}]: {} vs {}", what, i, x, y);
    }
    Ok(())
}

fn same_header(a: &Header, b: &Header) -> Result<(), TestCaseError> {
    prop_assert_eq!(a.stamp.sec, b.stamp.sec);
    prop_assert_eq!(a.stamp.nanosec, b.stamp.nanosec);
    prop_assert_eq!(&a.frame_id, &b.frame_id);
    Ok(())
}

fn is_big_endian(payload: &[u8]) -> bool {
    payload[..4] == [0, 0, 0, 0]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn compressed_image_round_trip(m in compressed(), le in any::<bool>()) {
        let msg = CompressedImage { header: m.header.clone(), format: m.format.clone(), data: &m.data };
        let bytes = msg.encode_endian(le);
        prop_assert_eq!(is_big_endian(&bytes), !le);
        let back = CompressedImage::decode(&bytes).unwrap();
        same_header(&back.header, &m.header)?;
        prop_assert_eq!(&back.format, &m.format);
        prop_assert_eq!(back.data, &m.data[..]);
    }

    #[test]
    fn image_round_trip(m in image(), le in any::<bool>()) {
        let msg = Image {
            header: m.header.clone(), height: m.height, width: m.width,
            encoding: m.encoding.clone(), is_bigendian: m.is_bigendian, step: m.step, data: &m.data,
        };
        let bytes = msg.encode_endian(le);
        prop_assert_eq!(is_big_endian(&bytes), !le);
        let back = Image::decode(&bytes).unwrap();
        same_header(&back.header, &m.header)?;
        prop_assert_eq!(back.height, m.height);
        prop_assert_eq!(back.width, m.width);
        prop_assert_eq!(&back.encoding, &m.encoding);
        prop_assert_eq!(back.is_bigendian, m.is_bigendian);
        prop_assert_eq!(back.step, m.step);
        prop_assert_eq!(back.data, &m.data[..]);
    }

    #[test]
    fn camera_info_round_trip(m in camera_info(), le in any::<bool>()) {
        let bytes = m.encode_endian(le);
        prop_assert_eq!(is_big_endian(&bytes), !le);
        let back = CameraInfo::decode(&bytes).unwrap();
        same_header(&back.header, &m.header)?;
        prop_assert_eq!(back.height, m.height);
        prop_assert_eq!(back.width, m.width);
        prop_assert_eq!(&back.distortion_model, &m.distortion_model);
        same_f64s(&back.d, &m.d, "d")?;
        same_f64s(&back.k, &m.k, "k")?;
        same_f64s(&back.r, &m.r, "r")?;
        same_f64s(&back.p, &m.p, "p")?;
        prop_assert_eq!(back.binning_x, m.binning_x);
        prop_assert_eq!(back.binning_y, m.binning_y);
        prop_assert_eq!(back.roi, m.roi);
    }

    #[test]
    fn tf_round_trip(m in tf(), le in any::<bool>()) {
        let bytes = m.encode_endian(le);
        prop_assert_eq!(is_big_endian(&bytes), !le);
        let back = TfMessage::decode(&bytes).unwrap();
        prop_assert_eq!(back.transforms.len(), m.transforms.len());
        for (b, a) in back.transforms.iter().zip(&m.transforms) {
            same_header(&b.header, &a.header)?;
            prop_assert_eq!(&b.child_frame_id, &a.child_frame_id);
            same_f64s(&b.translation, &a.translation, "translation")?;
            same_f64s(&b.rotation, &a.rotation, "rotation")?;
        }
    }

    #[test]
    fn imu_round_trip(m in imu(), le in any::<bool>()) {
        let bytes = m.encode_endian(le);
        prop_assert_eq!(is_big_endian(&bytes), !le);
        let back = Imu::decode(&bytes).unwrap();
        same_header(&back.header, &m.header)?;
        same_f64s(&back.orientation, &m.orientation, "orientation")?;
        same_f64s(&back.orientation_covariance, &m.orientation_covariance, "orientation_covariance")?;
        same_f64s(&back.angular_velocity, &m.angular_velocity, "angular_velocity")?;
        same_f64s(&back.angular_velocity_covariance, &m.angular_velocity_covariance, "angular_velocity_covariance")?;
        same_f64s(&back.linear_acceleration, &m.linear_acceleration, "linear_acceleration")?;
        same_f64s(&back.linear_acceleration_covariance, &m.linear_acceleration_covariance, "linear_acceleration_covariance")?;
    }

    #[test]
    fn joint_state_round_trip(m in joint_state(), le in any::<bool>()) {
        let bytes = m.encode_endian(le);
        prop_assert_eq!(is_big_endian(&bytes), !le);
        let back = JointState::decode(&bytes).unwrap();
        same_header(&back.header, &m.header)?;
        prop_assert_eq!(&back.name, &m.name);
        same_f64s(&back.position, &m.position, "position")?;
        same_f64s(&back.velocity, &m.velocity, "velocity")?;
        same_f64s(&back.effort, &m.effort, "effort")?;
    }

    #[test]
    fn odometry_round_trip(m in odometry(), le in any::<bool>()) {
        let bytes = m.encode_endian(le);
        prop_assert_eq!(is_big_endian(&bytes), !le);
        let back = Odometry::decode(&bytes).unwrap();
        same_header(&back.header, &m.header)?;
        prop_assert_eq!(&back.child_frame_id, &m.child_frame_id);
        same_f64s(&back.position, &m.position, "position")?;
        same_f64s(&back.orientation, &m.orientation, "orientation")?;
        same_f64s(&back.pose_covariance, &m.pose_covariance, "pose_covariance")?;
        same_f64s(&back.linear, &m.linear, "linear")?;
        same_f64s(&back.angular, &m.angular, "angular")?;
        same_f64s(&back.twist_covariance, &m.twist_covariance, "twist_covariance")?;
    }
}

/// One message of a type written out by hand in big-endian byte order, to pin the wire
/// format independently of the writer.
#[test]
fn big_endian_wire_layout_by_hand() {
    let js = JointState {
        header: Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: String::new(),
        },
        name: vec!["a".into()],
        position: vec![],
        velocity: vec![2.5],
        effort: vec![],
    };
    let mut expect = vec![0u8, 0, 0, 0];
    expect.extend_from_slice(&1i32.to_be_bytes());
    expect.extend_from_slice(&2u32.to_be_bytes());
    expect.extend_from_slice(&1u32.to_be_bytes()); // frame_id length incl. NUL
    expect.extend_from_slice(&[0, 0, 0, 0]); // NUL + pad to 4
    expect.extend_from_slice(&1u32.to_be_bytes()); // one name
    expect.extend_from_slice(&2u32.to_be_bytes());
    expect.extend_from_slice(&[b'a', 0, 0, 0]);
    expect.extend_from_slice(&0u32.to_be_bytes()); // position: empty
    expect.extend_from_slice(&1u32.to_be_bytes()); // velocity: one, at body offset 32
    expect.extend_from_slice(&[0, 0, 0, 0]); // pad: the double at body offset 40
    expect.extend_from_slice(&2.5f64.to_be_bytes());
    expect.extend_from_slice(&0u32.to_be_bytes());
    assert_eq!(js.encode_endian(false), expect);
    assert_eq!(JointState::decode(&expect).unwrap(), js);
}

// ---------------------------------------------------------------------------------------
// Hostile payloads.

/// Feeds bytes to every decoder; none may panic. Returns how many accepted them.
fn decode_all(bytes: &[u8]) -> usize {
    [
        CompressedImage::decode(bytes).is_ok(),
        Image::decode(bytes).is_ok(),
        CameraInfo::decode(bytes).is_ok(),
        TfMessage::decode(bytes).is_ok(),
        Imu::decode(bytes).is_ok(),
        JointState::decode(bytes).is_ok(),
        Odometry::decode(bytes).is_ok(),
    ]
    .into_iter()
    .filter(|ok| *ok)
    .count()
}

/// One valid payload of each type, with sequences and strings in it.
fn valid_payloads() -> Vec<Vec<u8>> {
    let h = Header {
        stamp: Time::from_nanos(1_700_000_000_123_456_789),
        frame_id: "camera_optical_frame".into(),
    };
    let data: Vec<u8> = (0..=255).collect();
    vec![
        CompressedImage {
            header: h.clone(),
            format: "jpeg".into(),
            data: &data,
        }
        .encode(),
        Image {
            header: h.clone(),
            height: 4,
            width: 8,
            encoding: "mono8".into(),
            is_bigendian: 0,
            step: 8,
            data: &data[..32],
        }
        .encode_endian(false),
        CameraInfo {
            header: h.clone(),
            width: 640,
            height: 480,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1; 5],
            k: [1.0; 9],
            ..Default::default()
        }
        .encode(),
        TfMessage {
            transforms: vec![
                TransformStamped {
                    header: h.clone(),
                    child_frame_id: "a".into(),
                    translation: [1.0, 2.0, 3.0],
                    rotation: [0.0, 0.0, 0.0, 1.0],
                };
                3
            ],
        }
        .encode(),
        Imu {
            header: h.clone(),
            linear_acceleration: [0.1, 0.2, 9.8],
            ..Default::default()
        }
        .encode_endian(false),
        JointState {
            header: h.clone(),
            name: vec!["front_left_wheel".into(), "front_right_wheel".into()],
            position: vec![1.0, 2.0],
            velocity: vec![3.0, 4.0],
            effort: vec![5.0, 6.0],
        }
        .encode(),
        Odometry {
            header: h,
            child_frame_id: "base_footprint".into(),
            ..Default::default()
        }
        .encode(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in bytes(4096)) {
        decode_all(&bytes);
    }

    #[test]
    fn arbitrary_bytes_after_a_valid_header_never_panic(le in any::<bool>(), body in bytes(2048)) {
        let mut bytes = vec![0, u8::from(le), 0, 0];
        bytes.extend_from_slice(&body);
        decode_all(&bytes);
    }

    #[test]
    fn truncated_and_flipped_payloads_never_panic(
        which in 0usize..7,
        cut in any::<prop::sample::Index>(),
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8),
    ) {
        let full = valid_payloads().swap_remove(which);
        // Every strict truncation of a valid payload is an error for its own type: every
        // one of these types ends in a field that needs its bytes.
        let short = &full[..cut.index(full.len())];
        decode_all(short);
        let own_ok = match which {
            0 => CompressedImage::decode(short).is_ok(),
            1 => Image::decode(short).is_ok(),
            2 => CameraInfo::decode(short).is_ok(),
            3 => TfMessage::decode(short).is_ok(),
            4 => Imu::decode(short).is_ok(),
            5 => JointState::decode(short).is_ok(),
            _ => Odometry::decode(short).is_ok(),
        };
        prop_assert!(!own_ok, "a payload cut to {} of {} bytes decoded", short.len(), full.len());
        let mut flipped = full.clone();
        for (at, x) in &flips {
            let i = at.index(flipped.len());
            flipped[i] ^= x | 1;
        }
        decode_all(&flipped);
    }
}

/// A payload: an encapsulation header, `prefix` (fields before the sequence), a claimed
/// count of u32::MAX, then 64 bytes of zeros.
fn huge_claim(le: bool, prefix: impl FnOnce(&mut CdrWriter)) -> Vec<u8> {
    let mut w = CdrWriter::new(le);
    prefix(&mut w);
    w.u32(u32::MAX);
    for _ in 0..64 {
        w.u8(0);
    }
    w.finish()
}

fn stamp(w: &mut CdrWriter) {
    w.i32(5);
    w.u32(6);
}

fn header_fields(w: &mut CdrWriter) {
    stamp(w);
    w.string("f");
}

#[test]
fn huge_sequence_lengths_are_refused_without_allocating() {
    type Decoder = fn(&[u8]) -> Result<(), CdrError>;
    type Prefix = Box<dyn Fn(&mut CdrWriter)>;
    let cases: Vec<(&str, Decoder, Prefix)> = vec![
        (
            "header.frame_id",
            |b| Imu::decode(b).map(|_| ()),
            Box::new(stamp),
        ),
        (
            "format",
            |b| CompressedImage::decode(b).map(|_| ()),
            Box::new(header_fields),
        ),
        (
            "data",
            |b| CompressedImage::decode(b).map(|_| ()),
            Box::new(|w: &mut CdrWriter| {
                header_fields(w);
                w.string("jpeg");
            }),
        ),
        (
            "data",
            |b| Image::decode(b).map(|_| ()),
            Box::new(|w: &mut CdrWriter| {
                header_fields(w);
                w.u32(2);
                w.u32(2);
                w.string("mono8");
                w.u8(0);
                w.u32(2);
            }),
        ),
        (
            "d",
            |b| CameraInfo::decode(b).map(|_| ()),
            Box::new(|w: &mut CdrWriter| {
                header_fields(w);
                w.u32(480);
                w.u32(640);
                w.string("plumb_bob");
            }),
        ),
        (
            "transforms",
            |b| TfMessage::decode(b).map(|_| ()),
            Box::new(|_: &mut CdrWriter| {}),
        ),
        (
            "name",
            |b| JointState::decode(b).map(|_| ()),
            Box::new(header_fields),
        ),
        (
            "position",
            |b| JointState::decode(b).map(|_| ()),
            Box::new(|w: &mut CdrWriter| {
                header_fields(w);
                w.string_seq(&["a"]);
            }),
        ),
        (
            "velocity",
            |b| JointState::decode(b).map(|_| ()),
            Box::new(|w: &mut CdrWriter| {
                header_fields(w);
                w.string_seq(&["a"]);
                w.f64_seq(&[1.0]);
            }),
        ),
        (
            "effort",
            |b| JointState::decode(b).map(|_| ()),
            Box::new(|w: &mut CdrWriter| {
                header_fields(w);
                w.string_seq(&["a"]);
                w.f64_seq(&[1.0]);
                w.f64_seq(&[1.0]);
            }),
        ),
        (
            "child_frame_id",
            |b| Odometry::decode(b).map(|_| ()),
            Box::new(header_fields),
        ),
    ];
    for le in [true, false] {
        for (field, decode, prefix) in &cases {
            let payload = huge_claim(le, prefix);
            let (result, largest) = largest_allocation(|| decode(&payload));
            match result {
                Err(CdrError::AbsurdLength {
                    field: f, count, ..
                }) => {
                    assert!(f.ends_with(field), "{f} vs {field}");
                    assert_eq!(count, u64::from(u32::MAX));
                }
                other => panic!("{field}: expected AbsurdLength, got {other:?}"),
            }
            assert!(
                largest < 4096,
                "{field}: decoding allocated {largest} bytes for a claimed length of u32::MAX"
            );
            let msg = decode(&payload).unwrap_err().to_string();
            assert!(msg.contains(field) && msg.contains("4294967295"), "{msg}");
        }
    }
}

// ---------------------------------------------------------------------------------------
// A simulated drive, read back.

#[test]
fn simulated_drive_reads_back_as_written() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d.mcap");
    let params = SimParams {
        seconds: 3.0,
        width: 160,
        height: 120,
        ..Default::default()
    };
    let outcome = simulate(&params, &out, &AtomicBool::new(false), &mut |_| {}).unwrap();
    let truth = Truth::load(&outcome.truth).unwrap();

    let mut drive = Drive::open(out.to_str().unwrap(), &DriveOptions::default()).unwrap();
    assert_eq!(drive.robot(), &Robot::builtin());
    assert_eq!(drive.robot_source(), &RobotSource::Attachment);

    let (fx, fy, cx, cy) = params.intrinsics();
    let mut images = 0u64;
    let mut infos = 0u64;
    let mut tfs = 0u64;
    let mut imus = 0u64;
    let mut wheels = 0u64;
    let mut odoms = Vec::new();
    let mut last_t = i64::MIN;
    let mut n_events = 0u64;
    while let Some(ev) = drive.next_event().unwrap() {
        n_events += 1;
        assert!(ev.t_ns() >= last_t, "events out of log-time order");
        last_t = ev.t_ns();
        match ev {
            LogEvent::Image(img) => {
                assert_eq!(img.kind, ImageKind::Compressed);
                let rgb = img.decode().unwrap();
                assert_eq!(rgb.dimensions(), (160, 120));
                images += 1;
            }
            LogEvent::CameraInfo { info, .. } => {
                assert_eq!((info.width, info.height), (160, 120));
                let k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0];
                for (a, b) in info.k.iter().zip(k) {
                    assert!((a - b).abs() < 1e-9, "K {:?} vs {:?}", info.k, k);
                }
                infos += 1;
            }
            LogEvent::Tf { tf, .. } => {
                assert_eq!(tf.transforms.len(), 1);
                assert_eq!(tf.transforms[0].header.frame_id, "base_footprint");
                tfs += 1;
            }
            LogEvent::Imu {
                linear_acceleration,
                ..
            } => {
                // Gravity is included: z is near 9.81 on flat ground.
                assert!((linear_acceleration[2] - 9.81).abs() < 5.0);
                imus += 1;
            }
            LogEvent::Wheels {
                velocity, effort, ..
            } => {
                assert_eq!(velocity.len(), 4);
                assert_eq!(effort.len(), 4);
                wheels += 1;
            }
            LogEvent::Odom {
                t_ns,
                position,
                orientation,
                ..
            } => odoms.push((t_ns, position, orientation)),
        }
    }
    assert_eq!(drive.problems(), 0);
    // 3 s at 15 Hz, 100 Hz and 50 Hz.
    assert_eq!(images, 45);
    assert_eq!(infos, 45);
    assert_eq!(tfs, 1);
    assert_eq!(imus, 300);
    assert_eq!(wheels, 150);
    assert_eq!(odoms.len(), 150);
    assert_eq!(outcome.frames, images);
    assert_eq!(outcome.messages, n_events);
    let counts = drive.counts();
    assert_eq!(counts["/imu/data"].messages, 300);
    assert_eq!(counts["/camera/image_raw/compressed"].messages, 45);
    drive.check_roles().unwrap();

    assert_eq!(truth.poses.len(), odoms.len());
    for (p, (t_ns, pos, q)) in truth.poses.iter().zip(&odoms) {
        assert_eq!(p.t_ns, *t_ns);
        // Within an ulp or two, not bit-equal: the truth file goes through serde_json,
        // whose default float parser is not correctly rounded (no `float_roundtrip`).
        assert!(
            (p.x - pos[0]).abs() <= 1e-12 * p.x.abs().max(1.0)
                && (p.y - pos[1]).abs() <= 1e-12 * p.y.abs().max(1.0),
            "odom ({}, {}) vs truth ({}, {}) at {t_ns}",
            pos[0],
            pos[1],
            p.x,
            p.y
        );
        assert_eq!(pos[2], 0.0);
        // yaw from the quaternion (rotation about z only).
        let yaw = 2.0 * q[2].atan2(q[3]);
        let d = (yaw - p.yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        assert!(d.abs() < 1e-9, "yaw {yaw} vs truth {}", p.yaw);
    }
}
