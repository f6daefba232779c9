//! `terramem show` as a user runs it, on small simulated drives (320×240): the panel of a
//! frame has the size the layout formula gives and holds the frame itself; the bank-only
//! pictures open; the `--mcap` output has one panel per chosen frame at its log time; frame
//! choice by index, interval and spread; `eval --plot` draws its chart.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::AtomicBool;
use std::sync::OnceLock;
use terramem::bank::save_bank;
use terramem::log::{Drive, DriveOptions, LogEvent};
use terramem::study::{self, FrameChoice};
use terramem::viz::{self, GAP, TITLE_HEIGHT};

struct Fixture {
    _dir: tempfile::TempDir,
    dir: PathBuf,
    test: String,
    bank: PathBuf,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().to_path_buf();
        let (train, _) = common::drive(&path, "train", common::small(14.0, 21));
        let (test, _) = common::drive(&path, "test", common::small(12.0, 22));
        let bank = common::bank(&path, "bank", &[&train], 10);
        Fixture {
            dir: path,
            test: test.display().to_string(),
            bank,
            _dir: dir,
        }
    })
}

fn terramem(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_terramem"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Every camera frame of a drive, decoded, with its stamp.
fn frames_of(log: &str) -> Vec<(i64, image::RgbImage)> {
    let mut d = Drive::open(log, &DriveOptions::default()).unwrap();
    let mut out = Vec::new();
    while let Some(e) = d.next_event().unwrap() {
        if let LogEvent::Image(m) = e {
            out.push((m.t_ns, m.decode().unwrap()));
        }
    }
    out
}

/// The panel size written out from the layout rules: columns frame, reconstruction (both the
/// frame's width) and three maps (frame + 72 px colour bar); every row as high as the frame
/// (at least 120) plus its title strip, GAP around and between everything.
fn expected_size(w: u32, h: u32, rows: u32) -> (u32, u32) {
    let map_w = w + 72;
    let row_h = h.max(120);
    (
        GAP + (w + GAP) + (w + GAP) + 3 * (map_w + GAP),
        GAP + rows * (TITLE_HEIGHT + row_h + GAP),
    )
}

#[test]
fn panels_have_layout_size_and_hold_the_frame() {
    let f = fixture();
    let all = frames_of(&f.test);
    let n = all.len() as u64;
    assert!(n > 100, "{n} frames");
    let chosen = [n / 3, n / 2];
    let out = f.dir.join("panels");
    let mcap = f.dir.join("panels.mcap");
    let list = format!("{},{}", chosen[0], chosen[1]);
    ok(&terramem(&[
        "show",
        "--bank",
        f.bank.to_str().unwrap(),
        "--log",
        &f.test,
        "--frames",
        &list,
        "--out",
        out.to_str().unwrap(),
        "--mcap",
        mcap.to_str().unwrap(),
    ]));
    for &i in &chosen {
        let p = out.join(format!("frame_{i:06}.png"));
        let img = image::open(&p)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            .to_rgb8();
        // A frame in the middle of a simulated drive: its near chips are crossed (measured
        // row) and the drive has a truth file (truth row).
        assert_eq!(img.dimensions(), expected_size(320, 240, 3), "frame {i}");
        // The first cell is the frame itself, below its title.
        let frame = &all[i as usize].1;
        for (x, y, px) in frame.enumerate_pixels() {
            assert_eq!(
                img.get_pixel(GAP + x, GAP + TITLE_HEIGHT + y),
                px,
                "frame {i} at {x},{y}"
            );
        }
    }
    // The MCAP: one panel per chosen frame, at the frame's log time, the panel's size.
    let bytes = std::fs::read(&mcap).unwrap();
    let mut got = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.topic, study::PANEL_TOPIC);
        let im = terramem::log::msg::Image::decode(&m.data).unwrap();
        assert_eq!(im.encoding, "rgb8");
        assert_eq!((im.width, im.height), expected_size(320, 240, 3));
        assert_eq!(im.data.len() as u32, im.width * im.height * 3);
        got.push(m.log_time as i64);
    }
    let want: Vec<i64> = chosen.iter().map(|&i| all[i as usize].0).collect();
    assert_eq!(got, want);
}

#[test]
fn library_marks_measured_and_truth_rows() {
    let f = fixture();
    let bank = terramem::bank::ExemplarBank::load(&f.bank).unwrap();
    let stop = AtomicBool::new(false);
    let n = frames_of(&f.test).len() as u64;
    let params = study::ShowParams {
        frames: FrameChoice::Indices(vec![n / 2, n - 1]),
        ..Default::default()
    };
    let shown = study::show_drive(&bank, &f.test, &params, &stop, &mut |_| {}).unwrap();
    assert_eq!(
        shown.iter().map(|s| s.index).collect::<Vec<_>>(),
        [n / 2, n - 1]
    );
    let mid = &shown[0];
    assert!(mid.has_truth && mid.has_measured && mid.chips_labelled > 0);
    // The last frame's ground is never reached by the wheels: no measured row.
    let last = &shown[1];
    assert!(last.has_truth);
    assert_eq!(last.chips_labelled, 0);
    assert!(!last.has_measured);
    assert_eq!(last.panel.dimensions(), expected_size(320, 240, 2));
}

#[test]
fn frame_choice() {
    // 15 fps for 20 s.
    let stamps: Vec<i64> = (0..300).map(|i| 1_000 + i * 66_666_667).collect();
    assert_eq!(
        study::choose_frames(&FrameChoice::Spread(4), &stamps),
        [37, 112, 187, 262]
    );
    // Brute force: the first frame at or after each multiple of 5 s.
    let mut want = Vec::new();
    for k in 0..4i64 {
        let t = stamps[0] + k * 5_000_000_000;
        if let Some(i) = stamps.iter().position(|&s| s >= t) {
            want.push(i as u64);
        }
    }
    assert_eq!(
        study::choose_frames(&FrameChoice::Every(5.0), &stamps),
        want
    );
    assert_eq!(
        study::choose_frames(&FrameChoice::Indices(vec![200, 5, 400, 5]), &stamps),
        [5, 200]
    );
    assert!(study::choose_frames(&FrameChoice::Spread(4), &[]).is_empty());
}

#[test]
fn bank_pictures_and_eval_plot_open() {
    let f = fixture();
    let out = f.dir.join("bankpics");
    ok(&terramem(&[
        "show",
        "--bank",
        f.bank.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--sort",
        "coverage",
    ]));
    let open = |p: &Path| {
        image::open(p)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            .to_rgb8()
    };
    let bank = terramem::bank::ExemplarBank::load(&f.bank).unwrap();
    let sheet = open(&out.join("bank_sheet.png"));
    assert_eq!(
        sheet.dimensions(),
        viz::bank_sheet(&bank, viz::SheetSort::Coverage).dimensions()
    );
    assert_eq!(
        open(&out.join("vti_distribution.png")).dimensions(),
        viz::VTI_DISTRIBUTION_SIZE
    );
    assert_eq!(
        open(&out.join("coverage.png")).dimensions(),
        viz::COVERAGE_SIZE
    );
    let plot = f.dir.join("errors.png");
    ok(&terramem(&[
        "eval",
        "--bank",
        f.bank.to_str().unwrap(),
        &f.test,
        "--every",
        "5",
        "--plot",
        plot.to_str().unwrap(),
    ]));
    assert_eq!(open(&plot).dimensions(), viz::EVAL_ERRORS_SIZE);
}

#[test]
fn run_plot_draws_a_learning_curve_per_vti() {
    let f = fixture();
    // Learn on a copy, so that the shared bank stays as replayed.
    let bank = f.dir.join("bank-run");
    save_bank(&terramem::bank::ExemplarBank::load(&f.bank).unwrap(), &bank).unwrap();
    let plot = f.dir.join("curve.png");
    ok(&terramem(&[
        "run",
        &f.test,
        "--bank",
        bank.to_str().unwrap(),
        "--plot",
        plot.to_str().unwrap(),
    ]));
    let img = image::open(&plot).unwrap().to_rgb8();
    // Three learning curves stacked in one column of viz::grid.
    let (w, h) = viz::LEARNING_CURVE_SIZE;
    assert_eq!(
        img.dimensions(),
        (GAP + w + GAP, GAP + 3 * (TITLE_HEIGHT + h + GAP))
    );
}
