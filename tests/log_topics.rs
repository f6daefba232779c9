//! Contract section 1: the raw image topic is used only when the compressed one is absent,
//! even when raw frames come first in the log.

use terramem::log::msg::{CompressedImage, Header, Image, MsgType, Time};
use terramem::log::write::RosWriter;
use terramem::log::{Drive, DriveOptions, ImageKind, LogEvent};
use terramem::robot::Robot;

fn header(t: i64) -> Header {
    Header {
        stamp: Time::from_nanos(t),
        frame_id: "camera".into(),
    }
}

#[test]
fn compressed_topic_wins_over_raw_frames_logged_before_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("both.mcap");
    let robot = Robot::builtin();
    let mut w = RosWriter::create(&path).unwrap();
    w.attach(
        "robot.toml",
        "application/toml",
        robot.to_toml().as_bytes(),
        0,
    )
    .unwrap();
    w.add_topic(&robot.topics.image_raw, MsgType::Image)
        .unwrap();
    w.add_topic(&robot.topics.image, MsgType::CompressedImage)
        .unwrap();
    let pixels = vec![128u8; 4 * 4 * 3];
    let mut png = Vec::new();
    image::RgbImage::from_raw(4, 4, pixels.clone())
        .unwrap()
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    for k in 0..6i64 {
        let t = 1_000_000_000 + k * 10_000_000;
        if k % 2 == 0 {
            let raw = Image {
                header: header(t),
                height: 4,
                width: 4,
                encoding: "rgb8".into(),
                is_bigendian: 0,
                step: 12,
                data: &pixels,
            };
            w.write(&robot.topics.image_raw, t, &raw.encode()).unwrap();
        } else {
            let c = CompressedImage {
                header: header(t),
                format: "png".into(),
                data: &png,
            };
            w.write(&robot.topics.image, t, &c.encode()).unwrap();
        }
    }
    w.finish().unwrap();
    let mut drive = Drive::open(path.to_str().unwrap(), &DriveOptions::default()).unwrap();
    let mut kinds = Vec::new();
    while let Some(e) = drive.next_event().unwrap() {
        if let LogEvent::Image(img) = e {
            assert_eq!(img.decode().unwrap().dimensions(), (4, 4));
            kinds.push(img.kind);
        }
    }
    assert_eq!(kinds, vec![ImageKind::Compressed; 3]);
}
