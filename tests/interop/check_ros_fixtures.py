#!/usr/bin/env python3
"""Runs terramem on every fixture of make_ros_fixtures.py, as a user of a real robot would,
and checks it against the source drive.

usage: check_ros_fixtures.py TERRAMEM SRC.mcap OUT_DIR BANK [--variants v1,v2,...]
                             [--tolerance 0.005]

For each variant (the source's labels and its `eval` with BANK are computed once):

* `inspect` exits 0 and names the tf chain base_footprint -> base_link -> camera_link ->
  camera_color_frame -> camera_color_optical_frame;
* `labels` gives the same labelled chips (frame, x, y) as the source, and per VTI value the
  mean contract error between the two labels of each chip is at most the tolerance;
* `eval` with BANK labels the same number of chips, and each measured error (resistance,
  roughness, friction) is the source's within the tolerance (relative);
except where the variant's own pixels or readings differ by design:

* distorted_*: the lens moves the ground under the chip grid, so the chips are not the same
  ones (and the rows in range start on another 24-pixel row: fewer chips in range); `eval`
  must label the same share of its chips in range and score within 10 % (the lens moves each
  chip's ground, and the distorted frames are resampled by OpenCV's remap, so each chip's
  pixels are blurred and shifted, with a rounding that differs between CPUs' vector paths;
  measured on CI's drives: share 5.1 %, scores 2 to 6 %);
* raw_bayer_*, raw_uyvy, raw_yuyv, raw_mono16: the images are not the source's (a Bayer
  mosaic demosaiced back, 4:2:2 chroma, no colour at all): labels must match (they do not look
  at pixels), and `eval` is reported, not checked;
* no_effort, zero_effort: roughness labels as the source's; resistance and friction none; a
  note names the missing effort;
* no_camera_chain: `labels` exits 3 and names the camera chain;
* compressed_depth: `labels` fails and names compressedDepth;
* robot_description: `terramem robot` drafts a robot file that loads, and labels with it are
  the source's.

Prints one line per variant and "N passed, N failed"; exits 1 on any failure.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare_labels import err as contract_err, load as load_labels  # noqa: E402

CHAIN = ("base_footprint → base_link → camera_link → camera_color_frame → "
         "camera_color_optical_frame")
PIXELS_DIFFER = ("raw_bayer_", "raw_uyvy", "raw_yuyv", "raw_mono16")
VALUES = ("resistance", "roughness", "friction")


def run(cmd, **kw):
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)


def compare_labels(src, fix, values=VALUES):
    """(worst difference, text): chips not shared, and per value the mean contract error."""
    common = src.keys() & fix.keys()
    union = src.keys() | fix.keys()
    worst = 1 - len(common) / max(1, len(union))
    parts = [f"{len(fix)} chips, {100 * worst:.2f} % not shared"]
    for v in values:
        pairs = [(src[k][v], fix[k][v]) for k in common
                 if src[k][v] is not None and fix[k][v] is not None]
        one_side = sum(1 for k in common if (src[k][v] is None) != (fix[k][v] is None))
        if pairs:
            e = sum(contract_err(p, q) for p, q in pairs) / len(pairs)
            worst = max(worst, e, one_side / max(1, len(common)))
            parts.append(f"{v} {100 * e:.3f} %")
    return worst, ", ".join(parts)


def eval_json(terramem, log, robot, bank):
    cmd = [terramem, "eval", log, "--bank", bank, "--json"]
    if robot:
        cmd += ["--robot", robot]
    p = run(cmd)
    if p.returncode not in (0, 3):
        raise RuntimeError(f"eval {log}: exit {p.returncode}: {p.stderr.strip()[-400:]}")
    return json.loads(p.stdout)["all"]


def compare_eval(src, fix, tol, share=False, score_tol=None):
    """(ok, worst, text): labelled chips (or, with `share`, their share of the chips in range)
    within `tol` and the measured error of each value within `score_tol` (default `tol`),
    relative; `worst` is the largest of those differences."""
    score_tol = tol if score_tol is None else score_tol
    n_s, n_f = src["chips_labelled"], fix["chips_labelled"]
    if share:
        s_s = n_s / max(1, src["chips_in_range"])
        s_f = n_f / max(1, fix["chips_in_range"])
        count = abs(s_f - s_s) / max(1e-12, s_s)
        parts = [f"eval {n_f} of {fix['chips_in_range']} chips labelled "
                 f"({n_s} of {src['chips_in_range']})"]
    else:
        count = abs(n_f - n_s) / max(1, n_s)
        parts = [f"eval {n_f} labelled ({n_s})"]
    ok = count <= tol
    worst = count
    for v, a, b in zip(VALUES, src["measured"], fix["measured"]):
        if a["error"] is None or b["error"] is None:
            if (a["error"] is None) != (b["error"] is None):
                ok, worst = False, max(worst, 1.0)
            continue
        d = abs(b["error"] - a["error"]) / max(1e-12, abs(a["error"]))
        ok = ok and d <= score_tol
        worst = max(worst, d)
        parts.append(f"{v} {b['error']:.4f} ({a['error']:.4f})")
    return ok, worst, ", ".join(parts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("terramem")
    ap.add_argument("src")
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("bank")
    ap.add_argument("--variants", default="")
    ap.add_argument("--tolerance", type=float, default=0.005)
    a = ap.parse_args()
    tol = a.tolerance
    tmp = Path(tempfile.mkdtemp(prefix="terramem-fixtures-"))
    src_labels_path = tmp / "src.jsonl"
    p = run([a.terramem, "labels", a.src, "--out", src_labels_path])
    if p.returncode != 0:
        sys.exit(f"labels on the source failed: {p.stderr}")
    src_labels = load_labels(src_labels_path)
    src_eval = eval_json(a.terramem, a.src, None, a.bank)
    names = sorted(d.name for d in a.out_dir.iterdir() if d.is_dir())
    if a.variants:
        names = [n for n in names if n in a.variants.split(",")]
    passed = failed = 0
    for name in names:
        bag = a.out_dir / name
        robot = a.out_dir / f"{name}.robot.toml"
        labels = tmp / f"{name}.jsonl"
        problems, info = [], []
        lab = run([a.terramem, "labels", bag, "--robot", robot, "--out", labels])
        if name == "no_camera_chain":
            if lab.returncode != 3 or "camera chain" not in lab.stderr:
                problems.append(f"labels exit {lab.returncode}, wanted 3 naming the camera chain: "
                                f"{lab.stderr.strip()[-300:]}")
            else:
                info.append("labels exit 3: " + lab.stderr.strip().splitlines()[-1][:160])
        elif name == "compressed_depth":
            if lab.returncode == 0 or "compressedDepth" not in lab.stderr:
                problems.append(f"labels exit {lab.returncode}, wanted a failure naming "
                                f"compressedDepth: {lab.stderr.strip()[-300:]}")
            else:
                info.append("refused: " + lab.stderr.strip().splitlines()[-1][:160])
        else:
            ins = run([a.terramem, "inspect", bag, "--robot", robot])
            if ins.returncode != 0 or CHAIN not in ins.stdout:
                problems.append(f"inspect exit {ins.returncode} or no tf chain in its report: "
                                f"{(ins.stdout + ins.stderr).strip()[-400:]}")
            if lab.returncode != 0:
                problems.append(f"labels exit {lab.returncode}: {lab.stderr.strip()[-300:]}")
            else:
                fix_labels = load_labels(labels)
                if name.startswith("distorted_"):
                    info.append(f"{len(fix_labels)} labelled chips ({len(src_labels)} in the source)")
                elif name in ("no_effort", "zero_effort"):
                    worst, text = compare_labels(src_labels, fix_labels, ("roughness",))
                    others = sum(1 for r in fix_labels.values()
                                 if r["resistance"] is not None or r["friction"] is not None)
                    info.append(text + f"; {others} chips with resistance or friction")
                    if worst > tol or others:
                        problems.append("labels differ")
                    if "no wheel effort" not in lab.stderr:
                        problems.append("no note names the missing effort")
                else:
                    worst, text = compare_labels(src_labels, fix_labels)
                    info.append(text)
                    if worst > tol:
                        problems.append(f"labels differ by {100 * worst:.2f} %")
                if name not in ("no_effort", "zero_effort"):
                    fe = eval_json(a.terramem, bag, robot, a.bank)
                    if name.startswith("distorted_"):
                        ok, worst, text = compare_eval(src_eval, fe, 0.10, share=True)
                    else:
                        ok, worst, text = compare_eval(src_eval, fe, tol)
                    if name.startswith(PIXELS_DIFFER):
                        text += " (pixels differ by design: reported)"
                    elif not ok:
                        problems.append(f"eval differs by {100 * worst:.2f} %")
                    info.append(text)
            if name == "robot_description":
                drafted = tmp / "drafted.toml"
                rb = run([a.terramem, "robot", bag, "--out", drafted, "--force"])
                dl = tmp / "drafted.jsonl"
                lb = run([a.terramem, "labels", bag, "--robot", drafted, "--out", dl])
                if rb.returncode != 0 or lb.returncode != 0 or "= nan" in drafted.read_text():
                    problems.append(f"robot draft: {rb.stderr.strip()[-300:]} {lb.stderr.strip()[-300:]}")
                else:
                    worst, text = compare_labels(src_labels, load_labels(dl))
                    info.append("drafted robot file: " + text)
                    if worst > tol:
                        problems.append("labels with the drafted robot file differ")
        ok = not problems
        passed += ok
        failed += not ok
        print(f"{'ok  ' if ok else 'FAIL'} {name}: " + "; ".join(info + problems), flush=True)
    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
