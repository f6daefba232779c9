#!/usr/bin/env python3
"""Read back every fixture written by make_ros_fixtures.py and check it against the source drive.

usage: verify_ros_fixtures.py SRC.mcap OUT_DIR [--variants v1,v2,...]

Independent of the writer's code path: the bags are read with `rosbags.rosbag2.Reader` and
deserialized with the Humble typestore, the source with `mcap` + `mcap-ros2-support`, and the
geometry is redone here with 4x4 matrices (the writer works with quaternions). For each variant:

* the storage (mcap / sqlite3, file names, zstd FILE or MESSAGE compression, split files and
  their per-file metadata, metadata.yaml version and db schema) is the one the variant names;
* the topics are exactly the variant's, each with the source's message count (times the
  messages per source message) and the source's log times and header stamps, in order;
* /tf_static: every publisher's QoS is transient_local; base_footprint -> camera optical frame
  (the camera_info's frame) composes through the tree to the source's transform within 1e-9
  (no_camera_chain: no such path exists);
* /imu/data rotated back into base_link through the tree equals the source (1e-12);
  odometry moved back to base_footprint through the tree equals the source (1e-12);
* the wheel joints named in the robot file carry the source's position/velocity/effort;
* images: compressed bytes and format; raw rgb8/bgr8/rgb16/bgr16 exactly the Pillow-decoded
  source; mono16 OpenCV's RGB2GRAY * 257 (to its rounding); Bayer exactly the source channel of each
  pixel's own colour; yuv422 / yuv422_yuy2 within 1 of the float BT.601 limited-range formula
  (chroma from the pair's mean) and decoding back with OpenCV within a small mean error;
  distorted images undistorted with cv2.undistort match the source away from the border;
* the robot file has no [camera] and names the variant's wheel joints and topics.

Prints one line per variant and ends with "N passed, N failed"; exits 1 on any failure.
"""
from __future__ import annotations

import argparse
import io
import re
import sqlite3
import sys
from pathlib import Path

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from PIL import Image as PILImage
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    tomllib = None

TS = get_typestore(Stores.ROS2_HUMBLE)

IMAGE = "/camera/color/image_raw/compressed"
IMAGE_RAW = "/camera/color/image_raw"
INFO = "/camera/color/camera_info"
TF = "/tf_static"
IMU = "/imu/data"
JOINTS = "/joint_states"
JOINTS_RIGHT = "/wheel_joint_states"
ODOM = "/odometry/filtered"
OPTICAL = "camera_color_optical_frame"


def spec(storage="mcap", version=9, compression="", files=1, image="compressed",
         joints="husky", chain=True, jpeg_format="rgb8; jpeg compressed bgr8"):
    return dict(storage=storage, version=version, compression=compression, files=files,
                image=image, joints=joints, chain=chain, jpeg_format=jpeg_format)


EXPECT = {
    "realsense_mcap": spec(),
    "realsense_sqlite3": spec(storage="sqlite3"),
    "sqlite3_split": spec(storage="sqlite3", files=(2, 3)),
    "sqlite3_zstd_file": spec(storage="sqlite3", compression="file"),
    "sqlite3_zstd_message": spec(storage="sqlite3", compression="message"),
    **{f"meta_v{n}": spec(storage="sqlite3", version=n) for n in (4, 5, 6, 8, 9)},
    "joints_split_messages": spec(joints="split_messages"),
    "joints_split_topics": spec(joints="split_topics"),
    "no_effort": spec(joints="no_effort"),
    "zero_effort": spec(joints="zero_effort"),
    "raw_rgb8": spec(image="rgb8"),
    "raw_bgr8": spec(image="bgr8"),
    **{f"raw_bayer_{p}8": spec(image=f"bayer_{p}8") for p in ("rggb", "bggr", "gbrg", "grbg")},
    "raw_uyvy": spec(image="yuv422"),
    "raw_yuyv": spec(image="yuv422_yuy2"),
    "raw_mono16": spec(image="mono16"),
    "raw_rgb16": spec(image="rgb16"),
    "raw_bgr16": spec(image="bgr16"),
    "distorted_plumb_bob": spec(image="distorted:plumb_bob"),
    "distorted_rational": spec(image="distorted:rational_polynomial"),
    "no_camera_chain": spec(chain=False),
    "compressed_depth": spec(jpeg_format="16UC1; compressedDepth png"),
}
DISTORTION = {
    "plumb_bob": [-0.28, 0.07, 0.0008, -0.0005, 0.0],
    "rational_polynomial": [2.1, 0.9, 0.0004, -0.0003, 0.03, 2.4, 1.5, 0.12],
}


class Failure(Exception):
    pass


def check(cond, what):
    if not cond:
        raise Failure(what)


# ---------------------------------------------------------------------------------------------
# Geometry with homogeneous matrices
# ---------------------------------------------------------------------------------------------
def rotation(x, y, z, w):
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
    ])


def matrix(translation, q):
    m = np.eye(4)
    m[:3, :3] = rotation(q.x, q.y, q.z, q.w)
    m[:3, 3] = [translation.x, translation.y, translation.z]
    return m


def tf_tree(tf_msgs):
    """{child: (parent, 4x4 parent_T_child)} from TFMessages."""
    tree = {}
    for msg in tf_msgs:
        for tr in msg.transforms:
            check(tr.child_frame_id not in tree, f"/tf_static: {tr.child_frame_id} has two parents")
            tree[tr.child_frame_id] = (tr.header.frame_id, matrix(tr.transform.translation, tr.transform.rotation))
    return tree


def lookup(tree, parent, child):
    """parent_T_child walking up from child, or None when there is no path."""
    m = np.eye(4)
    frame = child
    seen = set()
    while frame != parent:
        if frame not in tree or frame in seen:
            return None
        seen.add(frame)
        up, t = tree[frame]
        m = t @ m
        frame = up
    return m


# ---------------------------------------------------------------------------------------------
# Source and bag reading
# ---------------------------------------------------------------------------------------------
def read_source(path: Path):
    by_topic = {}
    robot = None
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for att in reader.iter_attachments():
            if att.name == "robot.toml":
                robot = tomllib.loads(bytes(att.data).decode())
        for _s, ch, m, d in reader.iter_decoded_messages(log_time_order=True):
            by_topic.setdefault(ch.topic, []).append((m.log_time, d))
    check(robot is not None, "source has no robot.toml attachment")
    topics = {"image": "/camera/image_raw/compressed", "camera_info": "/camera/camera_info",
              "tf_static": "/tf_static", "imu": "/imu/data", "joint_states": "/joint_states",
              "odom": "/odom"}
    topics.update({k: v for k, v in robot.get("topics", {}).items() if k in topics})
    src = {k: by_topic[v] for k, v in topics.items()}
    src["robot"] = robot
    src["frames"] = [np.asarray(PILImage.open(io.BytesIO(bytes(d.data))).convert("RGB"))
                     for _t, d in src["image"]]
    return src


def read_bag(path: Path):
    by_topic = {}
    with Reader(path) as reader:
        info = {
            "compression_mode": reader.compression_mode,
            "compression_format": reader.compression_format,
            "files": list(reader.storage.files),
            "paths": [p.name for p in sorted(path.iterdir()) if p.name != "metadata.yaml"],
            "qos": {c.topic: list(c.ext.offered_qos_profiles) for c in reader.connections},
            "types": {c.topic: c.msgtype for c in reader.connections},
        }
        for conn, t, raw in reader.messages():
            by_topic.setdefault(conn.topic, []).append((t, TS.deserialize_cdr(raw, conn.msgtype)))
    return by_topic, info


def stamp_ns(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def same_times(out, src, topic, repeat=1):
    """Log times and header stamps of `out` are the source's (each repeated `repeat` times)."""
    want_t = [t for t, _ in src for _ in range(repeat)]
    want_s = [stamp_ns(m.header) for _, m in src for _ in range(repeat)]
    check([t for t, _ in out] == want_t, f"{topic}: log times differ from the source's")
    check([stamp_ns(m.header) for _, m in out] == want_s, f"{topic}: header stamps differ from the source's")


# ---------------------------------------------------------------------------------------------
# Checks
# ---------------------------------------------------------------------------------------------
def check_storage(name, path: Path, e, info):
    text = (path / "metadata.yaml").read_text()
    version = int(re.search(r"^\s*version:\s*(\d+)", text, re.M).group(1))
    check(version == e["version"], f"metadata.yaml version {version}, expected {e['version']}")
    storage = re.search(r"^\s*storage_identifier:\s*(\S+)", text, re.M).group(1)
    check(storage == e["storage"], f"storage_identifier {storage}, expected {e['storage']}")
    paths = info["paths"]
    nfiles = e["files"] if isinstance(e["files"], tuple) else (e["files"],)
    check(len(paths) in nfiles, f"{len(paths)} storage files {paths}, expected {nfiles}")
    suffix = {"mcap": ".mcap", "sqlite3": ".db3"}[e["storage"]]
    if e["compression"] == "file":
        suffix += ".zstd"
        for p in paths:
            check((path / p).read_bytes()[:4] == b"\x28\xb5\x2f\xfd", f"{p} is not a zstd file")
    check(all(p.endswith(suffix) for p in paths), f"storage files {paths} do not end with {suffix}")
    mode = e["compression"]
    check((info["compression_mode"] or "") == mode, f"compression_mode {info['compression_mode']}, expected {mode}")
    if mode:
        check(info["compression_format"] == "zstd", f"compression_format {info['compression_format']}")
    if e["compression"] == "message":
        with sqlite3.connect(path / paths[0]) as db:
            blob = db.execute("SELECT data FROM messages LIMIT 1").fetchone()[0]
        check(blob[:4] == b"\x28\xb5\x2f\xfd", "MESSAGE compression: a message is not a zstd frame")
    keys = {"files:": 5, "custom_data:": 6, "type_description_hash:": 7, "ros_distro:": 8}
    for key, since in keys.items():
        present = re.search(rf"^\s*{key}", text, re.M) is not None
        check(present == (version >= since), f"metadata v{version}: `{key}` {'missing' if version >= since else 'present'}")
    if e["storage"] == "sqlite3" and not e["compression"] == "file":
        for p in paths:
            with sqlite3.connect(path / p) as db:
                tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
                cols = {r[1] for r in db.execute("PRAGMA table_info(topics)")}
                schema = db.execute("SELECT schema_version FROM schema").fetchone()[0] if "schema" in tables else None
            want = 4 if version >= 7 else 3 if version >= 5 else None
            check(schema == want, f"{p}: db schema_version {schema}, expected {want}")
            check(("message_definitions" in tables) == (version >= 7), f"{p}: message_definitions table")
            check(("type_description_hash" in cols) == (version >= 7), f"{p}: topics.type_description_hash")
            check("offered_qos_profiles" in cols, f"{p}: topics.offered_qos_profiles missing")
    if version >= 5:
        check([f["path"] for f in info["files"]] == paths,
              f"metadata files {[f['path'] for f in info['files']]} vs {paths}")
    if len(paths) > 1:  # split: per-file info is the content of each file, files in time order
        prev_end = -1
        for f in info["files"]:
            with sqlite3.connect(path / f["path"]) as db:
                n, lo, hi = db.execute("SELECT count(*), min(timestamp), max(timestamp) FROM messages").fetchone()
                ntopics = db.execute("SELECT count(*) FROM topics").fetchone()[0]
            check(n == f["message_count"], f"{f['path']}: {n} messages, metadata says {f['message_count']}")
            check(lo == f["starting_time"]["nanoseconds_since_epoch"], f"{f['path']}: starting_time")
            check(hi - lo == f["duration"]["nanoseconds"], f"{f['path']}: duration")
            check(lo >= prev_end, f"{f['path']} starts before the previous file ends")
            check(ntopics == len(info["types"]), f"{f['path']}: {ntopics} topics, expected every topic")
            prev_end = hi


def check_tf(out, src, e, info):
    tf = [m for _, m in out[TF]]
    check(len(tf) == (2 if e["chain"] else 1), f"/tf_static: {len(tf)} messages")
    qos = info["qos"][TF]
    check(len(qos) == len(tf) and all(q.durability == QosDurability.TRANSIENT_LOCAL for q in qos),
          f"/tf_static QoS not transient_local for every publisher: {qos}")
    check([t for t, _ in out[TF]] == [src["tf_static"][0][0]] * len(tf), "/tf_static log times")
    check(all(stamp_ns(tr.header) == stamp_ns(src["tf_static"][0][1].transforms[0].header)
              for m in tf for tr in m.transforms), "/tf_static header stamps")
    tree = tf_tree(tf)
    src_tree = tf_tree([m for _, m in src["tf_static"]])
    src_cam = src["camera_info"][0][1].header.frame_id
    want = lookup(src_tree, "base_footprint", src_cam)
    got = lookup(tree, "base_footprint", OPTICAL)
    if not e["chain"]:
        check(got is None and "camera_link" not in tree, "no_camera_chain has a camera chain")
        return tree
    check(got is not None, f"no /tf_static path base_footprint -> {OPTICAL}")
    err = np.abs(got - want).max()
    check(err < 1e-9, f"tf chain differs from the source by {err:.2e}")
    opt = tree[OPTICAL]
    check(opt[0] == "camera_color_frame" and np.abs(opt[1][:3, :3] - rotation(-0.5, 0.5, -0.5, 0.5)).max() < 1e-15,
          "camera_color_frame -> optical is not the standard optical rotation")
    check(tree["base_link"][0] == "base_footprint" and abs(tree["base_link"][1][2, 3] - 0.13) < 1e-15,
          "base_footprint -> base_link is not z = 0.13")
    return tree


def check_imu(out, src, tree):
    same_times(out[IMU], src["imu"], IMU)
    frame = out[IMU][0][1].header.frame_id
    check(frame == "imu_link", f"IMU frame {frame}")
    base_imu = lookup(tree, "base_link", frame)
    check(base_imu is not None, f"no tf base_link -> {frame}")
    r = base_imu[:3, :3]
    check(np.abs(r - np.diag([-1.0, -1.0, 1.0])).max() < 1e-15, "imu_link is not yawed 180 degrees")

    def v(x):
        return np.array([x.x, x.y, x.z])

    worst = 0.0
    for (_, m), (_, s) in zip(out[IMU], src["imu"]):
        check(m.header.frame_id == frame, "IMU frame changes")
        for field in ("linear_acceleration", "angular_velocity"):
            worst = max(worst, np.abs(r @ v(getattr(m, field)) - v(getattr(s, field))).max())
            c = np.asarray(getattr(m, field + "_covariance")).reshape(3, 3)
            worst = max(worst, np.abs(r @ c @ r.T - np.asarray(getattr(s, field + "_covariance")).reshape(3, 3)).max())
        if s.orientation_covariance[0] != -1.0:
            o, so = m.orientation, s.orientation
            back = rotation(o.x, o.y, o.z, o.w) @ r.T
            worst = max(worst, np.abs(back - rotation(so.x, so.y, so.z, so.w)).max())
    check(worst < 1e-12, f"IMU rotated back differs from the source by {worst:.2e}")


def check_odom(out, src, tree):
    same_times(out[ODOM], src["odom"], ODOM)
    worst = 0.0
    for (_, m), (_, s) in zip(out[ODOM], src["odom"]):
        check(m.header.frame_id == s.header.frame_id, f"odometry frame {m.header.frame_id}")
        check(m.child_frame_id == "base_link", f"odometry child {m.child_frame_id}")
        bf_child = lookup(tree, "base_footprint", m.child_frame_id)
        pose = matrix(m.pose.pose.position, m.pose.pose.orientation) @ np.linalg.inv(bf_child)
        want = matrix(s.pose.pose.position, s.pose.pose.orientation)
        worst = max(worst, np.abs(pose - want).max())
        a, b = m.twist.twist, s.twist.twist
        check((a.linear.x, a.linear.y, a.linear.z, a.angular.x, a.angular.y, a.angular.z) ==
              (b.linear.x, b.linear.y, b.linear.z, b.angular.x, b.angular.y, b.angular.z), "odometry twist changed")
    check(worst < 1e-12, f"odometry moved back to base_footprint differs by {worst:.2e}")


def check_joints(out, src, e, robot):
    topics = robot["topics"]["joint_states"]
    topics = topics if isinstance(topics, list) else [topics]
    want_topics = [JOINTS, JOINTS_RIGHT] if e["joints"] == "split_topics" else [JOINTS]
    check(topics == want_topics, f"robot file joint_states {topics}, expected {want_topics}")
    repeat = 2 if e["joints"] == "split_messages" else 1
    for t in topics:
        same_times(out[t], src["joint_states"], t, repeat)
    src_wheels = src["robot"]["vehicle"]["wheel_joints"]
    names = robot["vehicle"]["wheel_joints"]
    check(names == [n + "_joint" for n in src_wheels], f"robot file wheel_joints {names}")
    merged = {}
    for t in topics:
        for log_time, m in out[t]:
            d = merged.setdefault(log_time, {})
            if e["joints"] == "husky":
                check(list(m.name) == ["pan_joint", "tilt_joint", "rear_right_wheel_joint",
                                       "front_left_wheel_joint", "rear_left_wheel_joint",
                                       "front_right_wheel_joint"], f"joint names {list(m.name)}")
            if e["joints"] == "no_effort":
                check(len(m.effort) == 0, "no_effort: effort not empty")
            for i, n in enumerate(m.name):
                check(n not in d, f"joint {n} twice at {log_time}")
                d[n] = (m.position[i], m.velocity[i], m.effort[i] if len(m.effort) else None)
    for log_time, s in src["joint_states"]:
        d = merged[log_time]
        for sn, rn in zip(src_wheels, names):
            i = list(s.name).index(sn)
            check(rn in d, f"wheel {rn} missing at {log_time}")
            pos, vel, eff = d[rn]
            check(pos == s.position[i] and vel == s.velocity[i], f"{rn}: position/velocity differ")
            want_eff = {"no_effort": None, "zero_effort": 0.0}.get(e["joints"], s.effort[i])
            check(eff == want_eff, f"{rn}: effort {eff}, expected {want_eff}")


def bt601_float(rgb):
    """BT.601 limited range, floats: Y, and Cb/Cr of each horizontal pixel pair's mean."""
    c = rgb.astype(np.float64)
    luma = 0.299 * c[..., 0] + 0.587 * c[..., 1] + 0.114 * c[..., 2]
    y = 16 + 219 / 255 * luma
    pair = (c[:, 0::2] + c[:, 1::2]) / 2
    pl = (luma[:, 0::2] + luma[:, 1::2]) / 2
    cb = 128 + 224 / 255 * (pair[..., 2] - pl) / 1.772
    cr = 128 + 224 / 255 * (pair[..., 0] - pl) / 1.402
    return y, cb, cr


def decode_image(m, enc):
    h, w = m.height, m.width
    data = np.asarray(m.data, dtype=np.uint8)
    check(m.is_bigendian == 0, "is_bigendian is not 0")
    check(len(data) == h * m.step, f"{enc}: data length {len(data)} != height * step")
    return data.reshape(h, m.step), h, w


def check_raw_frame(m, enc, src_rgb):
    check(m.encoding == enc, f"encoding {m.encoding}, expected {enc}")
    rows, h, w = decode_image(m, enc)
    check((h, w) == src_rgb.shape[:2], "image size differs")
    if enc in ("rgb8", "bgr8"):
        check(m.step == 3 * w, "step")
        img = rows.reshape(h, w, 3)
        img = img if enc == "rgb8" else img[..., ::-1]
        check(np.array_equal(img, src_rgb), f"{enc} pixels differ from the source")
    elif enc in ("rgb16", "bgr16", "mono16"):
        ch = 1 if enc == "mono16" else 3
        check(m.step == 2 * ch * w, "step")
        v = rows.reshape(-1).view("<u2").reshape(h, w, ch).astype(np.int64)
        want = cv2.cvtColor(src_rgb, cv2.COLOR_RGB2GRAY)[..., None] if enc == "mono16" else \
            (src_rgb if enc == "rgb16" else src_rgb[..., ::-1])
        if enc == "mono16":
            # OpenCV's vector paths round the grey sum's half-way cases their own way (AVX2
            # and AVX-512 builds differ): within one level on under 1 % of pixels
            check(np.all(v % 257 == 0), "mono16 values are not grey * 257")
            d = np.abs(v // 257 - want.astype(np.int64))
            check(d.max() <= 1 and np.count_nonzero(d) <= 0.01 * d.size,
                  f"mono16 differs from OpenCV's grey by up to {d.max()} levels")
        else:
            check(np.array_equal(v, want.astype(np.int64) * 257), f"{enc} values are not source * 257")
    elif enc.startswith("bayer_"):
        check(m.step == w, "step")
        pattern = enc[len("bayer_"):-1]
        ys, xs = np.mgrid[0:h, 0:w]
        colour = np.array(["rgb".index(c) for c in pattern])[(ys % 2) * 2 + xs % 2]
        want = np.take_along_axis(src_rgb, colour[..., None], axis=2)[..., 0]
        check(np.array_equal(rows, want), f"{enc}: a pixel is not the source's own colour")
        # OpenCV's sensor-layout names (COLOR_BayerRGGB2RGB ...) demosaic it back closely
        # (its older names are shifted: ROS bayer_rggb8 is COLOR_BayerBG2RGB).
        dm = cv2.cvtColor(rows, getattr(cv2, f"COLOR_Bayer{pattern.upper()}2RGB")).astype(np.int64)
        mean = np.abs(dm - src_rgb)[4:-4, 4:-4].mean()
        check(mean < 4.0, f"{enc}: OpenCV's demosaic of the named pattern is off by {mean:.2f}")
    elif enc in ("yuv422", "yuv422_yuy2"):
        check(m.step == 2 * w, "step")
        q = rows.reshape(h, w // 2, 4).astype(np.float64)
        if enc == "yuv422":  # U Y0 V Y1
            u, y0, v, y1 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        else:  # Y0 U Y1 V
            y0, u, y1, v = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        fy, fcb, fcr = bt601_float(src_rgb)
        err_y = max(np.abs(y0 - fy[:, 0::2]).max(), np.abs(y1 - fy[:, 1::2]).max())
        err_c = max(np.abs(u - fcb).max(), np.abs(v - fcr).max())
        check(err_y < 1.0 and err_c < 1.0, f"{enc}: Y off by {err_y:.2f}, chroma by {err_c:.2f} from BT.601")
        code = cv2.COLOR_YUV2RGB_UYVY if enc == "yuv422" else cv2.COLOR_YUV2RGB_YUY2
        back = cv2.cvtColor(rows.reshape(h, w, 2), code).astype(np.int64)
        mean = np.abs(back - src_rgb).mean()
        check(mean < 2.0, f"{enc}: decoded back with OpenCV, mean error {mean:.2f}")
    else:
        raise Failure(f"unknown encoding {enc}")


def check_images(out, src, e):
    info_out = out[INFO]
    same_times(info_out, src["camera_info"], INFO)
    for (_, m), (_, s) in zip(info_out, src["camera_info"]):
        check(m.header.frame_id == OPTICAL, f"camera_info frame {m.header.frame_id}")
        check((m.width, m.height) == (s.width, s.height) and list(m.k) == list(s.k), "camera_info k/size changed")
    if e["image"] == "compressed":
        check(IMAGE_RAW not in out, f"{IMAGE_RAW} present")
        same_times(out[IMAGE], src["image"], IMAGE)
        for (_, m), (_, s) in zip(out[IMAGE], src["image"]):
            check(m.header.frame_id == OPTICAL, f"image frame {m.header.frame_id}")
            check(m.format == e["jpeg_format"], f"format {m.format!r}")
            check(bytes(m.data) == bytes(s.data), "compressed bytes differ from the source")
        return
    check(IMAGE not in out, f"{IMAGE} present in a raw variant")
    same_times(out[IMAGE_RAW], src["image"], IMAGE_RAW)
    if e["image"].startswith("distorted:"):
        model = e["image"].split(":", 1)[1]
        d = DISTORTION[model]
        worst = 0.0
        for (_, m), (_, s) in zip(info_out, src["camera_info"]):
            check(m.distortion_model == model and list(m.d) == d, f"camera_info distortion {m.distortion_model} {list(m.d)}")
            check(list(m.r) == [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], "camera_info r is not identity")
            k = list(s.k)
            check(list(m.p) == k[0:3] + [0.0] + k[3:6] + [0.0] + k[6:9] + [0.0], "camera_info p is not [K|0]")
        k = np.array(list(src["camera_info"][0][1].k)).reshape(3, 3)
        margin = 8
        errs = []
        for i, ((_, m), rgb) in enumerate(zip(out[IMAGE_RAW], src["frames"])):
            check(m.encoding == "rgb8", f"distorted encoding {m.encoding}")
            rows, h, w = decode_image(m, "rgb8")
            img = rows.reshape(h, w, 3)
            if i % 10:
                continue
            und = cv2.undistort(img, k, np.array(d))
            a = und[margin:-margin, margin:-margin].astype(np.int64)
            b = rgb[margin:-margin, margin:-margin].astype(np.int64)
            errs.append(np.abs(a - b).mean())
            same = np.abs(img.astype(np.int64) - rgb).mean()
            worst = max(worst, same)
        mean = float(np.mean(errs))
        check(mean < 3.0, f"{model}: undistorted differs from the source by {mean:.2f} on average")
        check(worst > 3 * mean, f"{model}: the image does not look distorted at all")
        return
    for (_, m), rgb in zip(out[IMAGE_RAW], src["frames"]):
        check(m.header.frame_id == OPTICAL, f"image frame {m.header.frame_id}")
        check_raw_frame(m, e["image"], rgb)


def check_robot(path: Path, e, out):
    robot = tomllib.loads(path.read_text())
    check("camera" not in robot, "robot file has a [camera] section")
    t = robot["topics"]
    check(t.get("camera_info") == INFO and t.get("imu") == IMU and t.get("odom") == ODOM
          and t.get("tf_static") == TF, f"robot file topics {t}")
    image_topic = t["image"] if e["image"] in ("compressed",) else t["image_raw"]
    check(image_topic in out, f"robot file's image topic {image_topic} not in the bag")
    return robot


def verify(name, src, out_dir: Path):
    e = EXPECT[name]
    bag = out_dir / name
    check(bag.is_dir(), f"{bag} missing")
    out, info = read_bag(bag)
    check_storage(name, bag, e, info)
    robot = check_robot(out_dir / f"{name}.robot.toml", e, out)
    want = {TF, INFO, IMU, ODOM, JOINTS, IMAGE if e["image"] == "compressed" else IMAGE_RAW}
    if e["joints"] == "split_topics":
        want.add(JOINTS_RIGHT)
    check(set(out) == want, f"topics {sorted(out)}, expected {sorted(want)}")
    tree = check_tf(out, src, e, info)
    if e["chain"]:
        check_imu(out, src, tree)
        check_odom(out, src, tree)
    check_joints(out, src, e, robot)
    check_images(out, src, e)
    return ", ".join(f"{t} {len(v)}" for t, v in sorted(out.items()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--variants", default="")
    args = ap.parse_args()
    if tomllib is None:
        sys.exit("verify_ros_fixtures.py needs Python >= 3.11 (tomllib)")
    names = [n for n in args.variants.split(",") if n] or list(EXPECT)
    unknown = [n for n in names if n not in EXPECT]
    if unknown:
        ap.error(f"unknown variants {unknown}")
    src = read_source(args.src)
    passed = failed = 0
    for name in names:
        try:
            summary = verify(name, src, args.out)
            print(f"ok    {name}: {summary}", flush=True)
            passed += 1
        except Failure as exc:
            print(f"FAIL  {name}: {exc}", flush=True)
            failed += 1
        except Exception as exc:  # a bag that does not even read
            print(f"FAIL  {name}: {type(exc).__name__}: {exc}", flush=True)
            failed += 1
    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
