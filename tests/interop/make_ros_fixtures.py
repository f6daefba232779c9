#!/usr/bin/env python3
"""Rewrite a drive recorded by `terramem simulate` the way a real ROS 2 robot's bag looks.

usage: make_ros_fixtures.py SRC.mcap OUT_DIR [--variants v1,v2,...] [--list]

The writer is Python's `rosbags` (an rosbag2 implementation independent of terramem and of
ROS 2 itself), with the ROS 2 Humble message definitions (`Stores.ROS2_HUMBLE`) and its
`serialize_cdr`. The source is read with `mcap` + `mcap-ros2-support`. For each variant this
writes a rosbag2 folder OUT_DIR/<variant>/ (metadata.yaml + storage files) and a robot file
OUT_DIR/<variant>.robot.toml, then prints one line. Everything is deterministic: the same
source gives byte-identical fixtures.

Every header stamp and every bag log time is the source's; every pixel and reading is the
source's except where a convention below changes it (and then by the exact rule given).

Common "real robot" conventions (every variant unless its entry says otherwise)
----------------------------------------------------------------------------
1. Camera as the RealSense driver publishes it: `/camera/color/image_raw/compressed`
   (sensor_msgs/msg/CompressedImage, `format` = "rgb8; jpeg compressed bgr8", image_transport's
   form, the source's JPEG bytes unchanged) and `/camera/color/camera_info`, header frame_id
   `camera_color_optical_frame` in both. CameraInfo is otherwise the source's (k, d, r, p ...).
2. `/tf_static`: two TFMessages, both logged (and stamped) at the source's /tf_static time, as
   two latched publishers give them; the topic's offered_qos_profiles in the bag metadata hold
   one transient_local profile per publisher (history unknown, depth 0, reliable,
   transient_local, infinite deadline/lifespan/lease, liveliness automatic: what rmw reports
   and ros2 bag record stores).
   Message 1, robot_state_publisher (parent -> child: translation m, quaternion x y z w):
       base_footprint -> base_link   (0, 0, 0.13)          (0, 0, 0, 1)
       base_link -> camera_link      solved, see below
       base_link -> imu_link         (0.1, -0.04, 0.09)    (0, 0, 1, 0)   yaw 180 degrees
       base_link -> laser            (0.35, 0, 0.25)       (0, 0, 0, 1)
   Message 2, the camera driver:
       camera_link -> camera_color_frame           (0, 0.015, 0)  q_c = normalise(0.0011,
                                                   -0.0007, 0.0018, 1): a factory extrinsic
       camera_color_frame -> camera_color_optical_frame  (0, 0, 0)  (-0.5, 0.5, -0.5, 0.5)
   base_link -> camera_link is solved so that the chain composes to the source's
   base_footprint -> camera optical frame transform S:
       T(bl->cl) = T(bf->bl)^-1 * S * (T(cl->cf) * T(cf->opt))^-1   (quaternion w >= 0)
   Composition: T_ab * T_bc = (t_ab + R_ab t_bc, q_ab q_bc), Hamilton product. For the
   simulator's default robot (S = (0.25, 0, 0.8), camera pitched 20 degrees down) this gives
       base_link -> camera_link  (0.24996057809321248, -0.014999866500659485, 0.6700495063193801)
                                 (-0.0013958518003641673, 0.17433711248190276,
                                  -0.0015816370533496271, 0.9846837671219402)
   (pitch 20.08 degrees: the factory extrinsic's small rotation is taken up by the mount).
3. IMU in `imu_link`: `/imu/data` header frame_id `imu_link`. With R = rotation of
   base_link -> imu_link (yaw 180: x -> -x, y -> -y, z -> z), v_imu = R^T v_base for
   linear_acceleration and angular_velocity, covariances C_imu = R^T C R, and the orientation
   (if given: orientation_covariance[0] != -1) q_imu = q_src * q(base_link->imu_link). The
   lever arm of the IMU offset is not simulated (accelerations are only rotated).
4. JointState like a Husky: names `<source wheel name>_joint` (front_left_wheel ->
   front_left_wheel_joint ...), two non-wheel joints first (`pan_joint`, `tilt_joint`,
   position/velocity/effort 0), then the wheels in the order rear_right, front_left, rear_left,
   front_right; position/velocity/effort the source's for each wheel.
5. Odometry on `/odometry/filtered`: header frame `odom`, child_frame_id `base_link`,
   position = p_src + R(q_src) (0, 0, 0.13), orientation = q_src * q(bf->bl) = q_src,
   twist and covariances unchanged.
The robot file is the source's robot.toml with wheel_joints renamed as in 4, [topics] set to
the variant's topics (image = /camera/color/image_raw/compressed, image_raw =
/camera/color/image_raw, camera_info = /camera/color/camera_info, tf_static, imu = /imu/data,
joint_states = /joint_states, odom = /odometry/filtered) and no [camera] section (every
variant but no_camera_chain has the tf chain; no_camera_chain must fail without it).
Convention variants use MCAP storage, so each tests one thing besides the storage variants.

Variants
--------
realsense_mcap       conventions 1-5, rosbag2 MCAP storage, metadata version 9.
realsense_sqlite3    the same in sqlite3 storage (.db3), metadata version 9 (rosbags' layout:
                     db schema 4 with message_definitions).
sqlite3_split        sqlite3 split as `ros2 bag record --max-bag-duration N` does, N = ceil(drive
                     duration / 3) whole seconds (4 s for a 12 s drive: 3 files), as rosbags
                     cannot split: each piece is written by rosbags and the folder is assembled
                     here. A new file starts at the first message whose log time is more than
                     N s after the current file's first message; files <name>_0.db3,
                     <name>_1.db3, <name>_2.db3, each with every topic registered;
                     metadata.yaml (version 9) lists them in relative_file_paths and `files`
                     (path, starting_time, duration, message_count of each file); each db's
                     metadata table holds that same metadata. /tf_static is not repeated.
sqlite3_zstd_file    sqlite3, compression_mode FILE, zstd: the .db3 is stored as <name>.db3.zstd.
sqlite3_zstd_message sqlite3, compression_mode MESSAGE, zstd: each message's CDR is a zstd frame.
meta_v4 .. meta_v9   sqlite3 with metadata.yaml version N. rosbags writes only versions 8 and 9;
                     meta_v4, meta_v5 and meta_v6 are written by rosbags as version 8 and then
                     rewritten here to what rosbag2 wrote at that version: metadata.yaml with
                     only the keys of that version (v4: no `files`; v5: + `files`, the ROS 2
                     Humble layout; v6: + `custom_data`), QoS as a YAML string with integer
                     enums, file <name>_0.db3; and the .db3 downgraded: no message_definitions
                     table, no topics.type_description_hash; v4 (Foxy) has no schema/metadata
                     tables, v5/v6 have schema_version 3, ros_distro humble and a metadata row.
joints_split_messages left wheels (front_left, rear_left) and right wheels (rear_right,
                     front_right) in two JointState messages on /joint_states, left first, both
                     with the source message's stamp and log time; no pan/tilt joints.
joints_split_topics  left wheels on /joint_states, right wheels on /wheel_joint_states (same
                     stamps); robot file: joint_states = ["/joint_states", "/wheel_joint_states"].
no_effort            JointState effort empty (real drivers that report no torque).
zero_effort          JointState effort all 0.0.
raw_rgb8, raw_bgr8   sensor_msgs/msg/Image on /camera/color/image_raw (no compressed topic):
                     the source JPEG decoded with Pillow (`Image.open(...).convert("RGB")`),
                     encoding rgb8 or bgr8, step = 3 * width, is_bigendian 0.
raw_bayer_<p>8       p in rggb, bggr, gbrg, grbg: one byte a pixel, the 2x2 pattern named by the
                     encoding starting at row 0, column 0 (rggb8: row 0 = R G R G ..., row 1 =
                     G B G B ...); each pixel is the decoded RGB frame's channel of its own
                     colour (no interpolation). step = width.
raw_uyvy             encoding `yuv422`, bytes U Y0 V Y1 for each pair of pixels (step 2*width).
raw_yuyv             encoding `yuv422_yuy2`, bytes Y0 U Y1 V.
                     Both: BT.601 limited range exactly as OpenCV's COLOR_RGB2YUV_UYVY /
                     COLOR_RGB2YUV_YUY2 (14-bit fixed point, checked bit-exact against cv2):
                       Y  = (4211 R + 8258 G + 1606 B + (16 << 14) + 8192) >> 14
                       with sums over the pixel pair (chroma from the AVERAGE of the two):
                       sR = R0 + R1, sG = G0 + G1, sB = B0 + B1
                       U  = (-1212 sR - 2384 sG + 3596 sB + (128 << 14) + 8192) >> 14
                       V  = ( 3596 sR - 3015 sG -  582 sB + (128 << 14) + 8192) >> 14
                     (>> is floor division by 16384, i.e. rounding half up; results are always
                     in [16, 240], clamped to [0, 255] for safety.) In floats: Y = 16 +
                     0.257 R + 0.504 G + 0.098 B, U = 128 - 0.148 R - 0.291 G + 0.439 B,
                     V = 128 + 0.439 R - 0.368 G - 0.071 B on the pair's mean R, G, B.
raw_mono16           encoding mono16: grey = (4899 R + 9617 G + 1868 B + 8192) >> 14 (OpenCV's
                     COLOR_RGB2GRAY, 0.299/0.587/0.114), stored as grey * 257, uint16
                     little-endian, is_bigendian 0, step = 2 * width.
raw_rgb16, raw_bgr16 each channel * 257, uint16 little-endian, step = 6 * width.
distorted_plumb_bob  rgb8 images on /camera/color/image_raw distorted by a real lens model:
                     camera_info distortion_model plumb_bob, d = [-0.28, 0.07, 0.0008, -0.0005,
                     0.0] (k1 k2 p1 p2 k3); k unchanged, r identity, p = [K | 0]. Each distorted
                     pixel (u, v) takes the source (pinhole) image's value at the undistorted
                     point of (u, v): cv2.undistortPoints(P=K, iterated to 1e-12, max 100
                     iterations), then bilinear sampling (cv2.remap INTER_LINEAR, outside the
                     source frame black: the lens sees more than the pinhole source did).
distorted_rational   the same with rational_polynomial, d = [k1 k2 p1 p2 k3 k4 k5 k6] =
                     [2.1, 0.9, 0.0004, -0.0003, 0.03, 2.4, 1.5, 0.12].
no_camera_chain      /tf_static is robot_state_publisher's message without camera_link (bf ->
                     base_link, base_link -> imu_link, base_link -> laser): no path from
                     base_footprint to the camera; robot file without [camera]: terramem must
                     fail loudly.
compressed_depth     realsense_mcap with the CompressedImage format "16UC1; compressedDepth png"
                     (same JPEG bytes): terramem must refuse it by its format with a clear message.
robot_description    realsense_mcap plus `/robot_description` (std_msgs/msg/String, latched, logged
                     at the /tf_static time): a URDF of the source's vehicle, as
                     robot_state_publisher publishes it. Links base_footprint, base_link (mass =
                     vehicle mass - 4 x 2.0 kg) and <wheel>_link (mass 2.0, collision cylinder of
                     the wheel radius, length 0.1, origin rpy = (pi/2, 0, 0)); joints
                     base_footprint_joint (fixed, xyz 0 0 0.13) and the Husky wheel names of 4
                     (continuous, parent base_link, xyz = (+-wheelbase/2, +-track/2,
                     radius - 0.13), front +x, left +y). `terramem robot` must draft the
                     source's robot file from it (mass, radius, track, wheelbase, joints, sides,
                     topics, no [camera]).
"""
from __future__ import annotations

import argparse
import io
import json
import math
import shutil
import sqlite3
import sys
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from PIL import Image as PILImage
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, get_typestore

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    tomllib = None

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types

# ---------------------------------------------------------------------------------------------
# Names, frames and transforms of the "real robot"
# ---------------------------------------------------------------------------------------------
TOPIC_IMAGE = "/camera/color/image_raw/compressed"
TOPIC_IMAGE_RAW = "/camera/color/image_raw"
TOPIC_INFO = "/camera/color/camera_info"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_IMU = "/imu/data"
TOPIC_JOINTS = "/joint_states"
TOPIC_WHEELS_RIGHT = "/wheel_joint_states"
TOPIC_ODOM = "/odometry/filtered"

FRAME_FOOTPRINT = "base_footprint"
FRAME_BASE = "base_link"
FRAME_CAMERA_LINK = "camera_link"
FRAME_COLOR = "camera_color_frame"
FRAME_OPTICAL = "camera_color_optical_frame"
FRAME_IMU = "imu_link"
FRAME_LASER = "laser"

Q_ID = (0.0, 0.0, 0.0, 1.0)
TF_FOOTPRINT_BASE = ((0.0, 0.0, 0.13), Q_ID)
TF_BASE_IMU = ((0.1, -0.04, 0.09), (0.0, 0.0, 1.0, 0.0))  # yaw 180 degrees about z
TF_BASE_LASER = ((0.35, 0.0, 0.25), Q_ID)
TF_CAMLINK_COLOR_RAW_Q = (0.0011, -0.0007, 0.0018, 1.0)  # normalised below
TF_COLOR_OPTICAL = ((0.0, 0.0, 0.0), (-0.5, 0.5, -0.5, 0.5))

COMPRESSED_FORMAT = "rgb8; jpeg compressed bgr8"
DEPTH_FORMAT = "16UC1; compressedDepth png"
EXTRA_JOINTS = ["pan_joint", "tilt_joint"]
HUSKY_WHEEL_ORDER = ["rear_right", "front_left", "rear_left", "front_right"]

PLUMB_BOB_D = [-0.28, 0.07, 0.0008, -0.0005, 0.0]
RATIONAL_D = [2.1, 0.9, 0.0004, -0.0003, 0.03, 2.4, 1.5, 0.12]

SPLIT_FILES = 3  # --max-bag-duration is chosen to give this many files

INFINITE = QosTime(9223372036, 854775807)


def qos(reliability: QosReliability, durability: QosDurability) -> Qos:
    """A publisher's QoS as rmw reports it to `ros2 bag record` (history unknown, depth 0)."""
    return Qos(QosHistory.UNKNOWN, 0, reliability, durability, INFINITE, INFINITE,
               QosLiveliness.AUTOMATIC, INFINITE, False)


QOS_LATCHED = qos(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL)
QOS_RELIABLE = qos(QosReliability.RELIABLE, QosDurability.VOLATILE)
QOS_SENSOR = qos(QosReliability.BEST_EFFORT, QosDurability.VOLATILE)


# ---------------------------------------------------------------------------------------------
# Quaternions (x, y, z, w) and rigid transforms (t, q)
# ---------------------------------------------------------------------------------------------
def qnorm(q):
    n = math.sqrt(sum(c * c for c in q))
    return tuple(c / n for c in q)


def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def qconj(q):
    return (-q[0], -q[1], -q[2], q[3])


def qrot(q, v):
    p = qmul(qmul(q, (v[0], v[1], v[2], 0.0)), qconj(q))
    return p[:3]


def qmat(q):
    """Rotation matrix of a unit quaternion."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def tf_compose(a, b):
    ta, qa = a
    tb, qb = b
    rb = qrot(qa, tb)
    return ((ta[0] + rb[0], ta[1] + rb[1], ta[2] + rb[2]), qmul(qa, qb))


def tf_inverse(a):
    t, q = a
    qi = qconj(q)
    ti = qrot(qi, t)
    return ((-ti[0], -ti[1], -ti[2]), qi)


def canonical(q):
    return q if q[3] >= 0 else tuple(-c for c in q)


TF_CAMLINK_COLOR = ((0.0, 0.015, 0.0), qnorm(TF_CAMLINK_COLOR_RAW_Q))


def solve_base_camera_link(source_tf):
    """base_link -> camera_link such that the whole chain equals the source's transform."""
    cam_to_optical = tf_compose(TF_CAMLINK_COLOR, TF_COLOR_OPTICAL)
    t, q = tf_compose(tf_compose(tf_inverse(TF_FOOTPRINT_BASE), source_tf), tf_inverse(cam_to_optical))
    return (t, canonical(qnorm(q)))


# ---------------------------------------------------------------------------------------------
# The source drive
# ---------------------------------------------------------------------------------------------
DEFAULT_TOPICS = {
    "image": "/camera/image_raw/compressed",
    "image_raw": "/camera/image_raw",
    "camera_info": "/camera/camera_info",
    "tf_static": "/tf_static",
    "imu": "/imu/data",
    "joint_states": "/joint_states",
    "odom": "/odom",
}


@dataclass
class SrcMsg:
    topic: str
    log_time: int
    msg: object


@dataclass
class Source:
    messages: list
    robot_text: str
    robot: dict
    topics: dict
    camera_tf: tuple = None
    camera_frame: str = ""
    _frames: list = field(default_factory=list)

    def frames(self):
        """The camera frames decoded with Pillow as RGB uint8 (h, w, 3), in log order."""
        if not self._frames:
            for m in self.messages:
                if m.topic == self.topics["image"]:
                    img = PILImage.open(io.BytesIO(bytes(m.msg.data))).convert("RGB")
                    self._frames.append(np.asarray(img, dtype=np.uint8))
        return self._frames


def load_source(path: Path) -> Source:
    if tomllib is None:
        sys.exit("make_ros_fixtures.py needs Python >= 3.11 (tomllib)")
    messages = []
    robot_text = None
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for att in reader.iter_attachments():
            if att.name == "robot.toml":
                robot_text = bytes(att.data).decode()
        for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            messages.append(SrcMsg(channel.topic, message.log_time, decoded))
    if robot_text is None:
        sys.exit(f"{path}: no robot.toml attachment")
    robot = tomllib.loads(robot_text)
    topics = dict(DEFAULT_TOPICS)
    topics.update(robot.get("topics", {}))
    src = Source(messages, robot_text, robot, topics)
    have = {m.topic for m in messages}
    for key in ("image", "camera_info", "tf_static", "imu", "joint_states", "odom"):
        if topics[key] not in have:
            sys.exit(f"{path}: source topic {topics[key]} ({key}) missing; has {sorted(have)}")
    info = next(m.msg for m in messages if m.topic == topics["camera_info"])
    src.camera_frame = info.header.frame_id
    src.camera_tf = source_camera_tf(src, info.header.frame_id)
    return src


def source_camera_tf(src: Source, camera_frame: str):
    """base_footprint -> camera optical frame from the source's /tf_static (any chain)."""
    edges = {}
    for m in src.messages:
        if m.topic == src.topics["tf_static"]:
            for tr in m.msg.transforms:
                t = tr.transform.translation
                r = tr.transform.rotation
                edges[tr.child_frame_id] = (tr.header.frame_id, ((t.x, t.y, t.z), (r.x, r.y, r.z, r.w)))
    chain = []
    frame = camera_frame
    while frame != FRAME_FOOTPRINT:
        if frame not in edges:
            sys.exit(f"source /tf_static has no path from {FRAME_FOOTPRINT} to {camera_frame}")
        parent, tf = edges[frame]
        chain.append(tf)
        frame = parent
    result = ((0.0, 0.0, 0.0), Q_ID)
    for tf in reversed(chain):
        result = tf_compose(result, tf)
    return result


# ---------------------------------------------------------------------------------------------
# Building rosbags messages
# ---------------------------------------------------------------------------------------------
def header(h, frame_id=None):
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=h.stamp.sec, nanosec=h.stamp.nanosec),
        frame_id=h.frame_id if frame_id is None else frame_id)


def vec3(v):
    return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def quat(q):
    return T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def f64(values):
    return np.array(list(values), dtype=np.float64)


def transform_stamped(stamp_header, parent, child, tf):
    return T["geometry_msgs/msg/TransformStamped"](
        header=header(stamp_header, parent), child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](translation=vec3(tf[0]), rotation=quat(tf[1])))


def tf_static_messages(src: Source, src_msg, camera_chain: bool):
    """robot_state_publisher's and the camera driver's latched TFMessages."""
    h = src_msg.transforms[0].header
    base_cam = solve_base_camera_link(src.camera_tf)
    rsp = [transform_stamped(h, FRAME_FOOTPRINT, FRAME_BASE, TF_FOOTPRINT_BASE)]
    if camera_chain:
        rsp.append(transform_stamped(h, FRAME_BASE, FRAME_CAMERA_LINK, base_cam))
    rsp += [transform_stamped(h, FRAME_BASE, FRAME_IMU, TF_BASE_IMU),
            transform_stamped(h, FRAME_BASE, FRAME_LASER, TF_BASE_LASER)]
    out = [T["tf2_msgs/msg/TFMessage"](transforms=rsp)]
    if camera_chain:
        out.append(T["tf2_msgs/msg/TFMessage"](transforms=[
            transform_stamped(h, FRAME_CAMERA_LINK, FRAME_COLOR, TF_CAMLINK_COLOR),
            transform_stamped(h, FRAME_COLOR, FRAME_OPTICAL, TF_COLOR_OPTICAL)]))
    return out


def camera_info(m, distortion=None):
    model, d = (m.distortion_model, list(m.d)) if distortion is None else distortion
    k = list(m.k)
    p = list(m.p)
    r = list(m.r)
    if distortion is not None:
        r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        p = [k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0]
    roi = m.roi
    return T["sensor_msgs/msg/CameraInfo"](
        header=header(m.header, FRAME_OPTICAL), height=m.height, width=m.width,
        distortion_model=model, d=f64(d), k=f64(k), r=f64(r), p=f64(p),
        binning_x=m.binning_x, binning_y=m.binning_y,
        roi=T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=roi.x_offset, y_offset=roi.y_offset, height=roi.height, width=roi.width,
            do_rectify=roi.do_rectify))


def compressed_image(m, fmt):
    return T["sensor_msgs/msg/CompressedImage"](
        header=header(m.header, FRAME_OPTICAL), format=fmt,
        data=np.frombuffer(bytes(m.data), dtype=np.uint8))


def raw_image(m, encoding, data: np.ndarray, height, width, step):
    return T["sensor_msgs/msg/Image"](
        header=header(m.header, FRAME_OPTICAL), height=height, width=width, encoding=encoding,
        is_bigendian=0, step=step, data=np.ascontiguousarray(data).reshape(-1).view(np.uint8))


def imu_message(m):
    """The source IMU (base_link axes) as an IMU mounted yawed 180 degrees in imu_link."""
    q_bi = TF_BASE_IMU[1]
    r_ib = qmat(qconj(q_bi))  # base_link vector -> imu_link vector
    r_bi = r_ib.T

    def rot_v(v):
        return vec3(qrot(qconj(q_bi), (v.x, v.y, v.z)))

    def rot_cov(c):
        return f64((r_ib @ np.array(list(c), dtype=np.float64).reshape(3, 3) @ r_bi).reshape(-1))

    o = m.orientation
    if m.orientation_covariance[0] == -1.0:
        orientation, ocov = quat((o.x, o.y, o.z, o.w)), f64(m.orientation_covariance)
    else:
        orientation = quat(qmul((o.x, o.y, o.z, o.w), q_bi))
        ocov = rot_cov(m.orientation_covariance)
    return T["sensor_msgs/msg/Imu"](
        header=header(m.header, FRAME_IMU), orientation=orientation,
        orientation_covariance=ocov, angular_velocity=rot_v(m.angular_velocity),
        angular_velocity_covariance=rot_cov(m.angular_velocity_covariance),
        linear_acceleration=rot_v(m.linear_acceleration),
        linear_acceleration_covariance=rot_cov(m.linear_acceleration_covariance))


def odometry_message(m):
    """Pose of base_link (not base_footprint) in odom, as robot_localization publishes it."""
    p = m.pose.pose.position
    o = m.pose.pose.orientation
    pose = tf_compose(((p.x, p.y, p.z), (o.x, o.y, o.z, o.w)), TF_FOOTPRINT_BASE)
    tw = m.twist.twist
    return T["nav_msgs/msg/Odometry"](
        header=header(m.header, m.header.frame_id), child_frame_id=FRAME_BASE,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=pose[0][0], y=pose[0][1], z=pose[0][2]),
                orientation=quat(pose[1])),
            covariance=f64(m.pose.covariance)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=vec3((tw.linear.x, tw.linear.y, tw.linear.z)),
                angular=vec3((tw.angular.x, tw.angular.y, tw.angular.z))),
            covariance=f64(m.twist.covariance)))


def joint_state(m, header_msg, names, positions, velocities, efforts):
    return T["sensor_msgs/msg/JointState"](
        header=header(header_msg.header), name=list(names), position=f64(positions),
        velocity=f64(velocities), effort=f64(efforts))


def wheel_name(source_name: str) -> str:
    return f"{source_name}_joint"


def source_wheels(m, wheel_joints):
    """{source wheel name: (position, velocity, effort)} of one source JointState."""
    out = {}
    for name in wheel_joints:
        i = list(m.name).index(name)
        pos = m.position[i] if len(m.position) > i else 0.0
        vel = m.velocity[i] if len(m.velocity) > i else 0.0
        eff = m.effort[i] if len(m.effort) > i else 0.0
        out[name] = (pos, vel, eff)
    return out


def wheel_by_corner(wheel_joints):
    """{'front_left': source name, ...} from the robot file's wheel_joints."""
    corners = {}
    for name in wheel_joints:
        for corner in HUSKY_WHEEL_ORDER:
            if corner in name:
                corners[corner] = name
    if len(corners) != 4:
        sys.exit(f"cannot tell the four corners from wheel_joints {wheel_joints}")
    return corners


def joint_messages(m, wheel_joints, mode):
    """[(topic, JointState)] for one source JointState."""
    wheels = source_wheels(m, wheel_joints)
    corners = wheel_by_corner(wheel_joints)

    def pack(order, extra=()):
        names = list(extra) + [wheel_name(corners[c]) for c in order]
        vals = [(0.0, 0.0, 0.0)] * len(extra) + [wheels[corners[c]] for c in order]
        pos, vel, eff = ([v[i] for v in vals] for i in range(3))
        if mode == "no_effort":
            eff = []
        elif mode == "zero_effort":
            eff = [0.0] * len(eff)
        return joint_state(m, m, names, pos, vel, eff)

    if mode in ("husky", "no_effort", "zero_effort"):
        return [(TOPIC_JOINTS, pack(HUSKY_WHEEL_ORDER, EXTRA_JOINTS))]
    left = pack(["front_left", "rear_left"])
    right = pack(["rear_right", "front_right"])
    if mode == "split_messages":
        return [(TOPIC_JOINTS, left), (TOPIC_JOINTS, right)]
    if mode == "split_topics":
        return [(TOPIC_JOINTS, left), (TOPIC_WHEELS_RIGHT, right)]
    raise ValueError(mode)


# ---------------------------------------------------------------------------------------------
# Image encodings
# ---------------------------------------------------------------------------------------------
BAYER_CHANNEL = {"r": 0, "g": 1, "b": 2}


def encode_bayer(rgb: np.ndarray, pattern: str) -> np.ndarray:
    """One byte a pixel; pattern (e.g. 'rggb') gives the colours of (0,0), (0,1), (1,0), (1,1)."""
    out = np.empty(rgb.shape[:2], dtype=np.uint8)
    for k, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        out[dy::2, dx::2] = rgb[dy::2, dx::2, BAYER_CHANNEL[pattern[k]]]
    return out


def encode_yuv422(rgb: np.ndarray, order: str) -> np.ndarray:
    """BT.601 limited range 4:2:2, OpenCV's fixed-point formula (see the module docstring)."""
    h, w, _ = rgb.shape
    if w % 2:
        raise ValueError("yuv422 needs an even width")
    c = rgb.astype(np.int64)
    r, g, b = c[..., 0], c[..., 1], c[..., 2]
    y = (4211 * r + 8258 * g + 1606 * b + (16 << 14) + 8192) >> 14
    sr, sg, sb = r[:, 0::2] + r[:, 1::2], g[:, 0::2] + g[:, 1::2], b[:, 0::2] + b[:, 1::2]
    u = (-1212 * sr - 2384 * sg + 3596 * sb + (128 << 14) + 8192) >> 14
    v = (3596 * sr - 3015 * sg - 582 * sb + (128 << 14) + 8192) >> 14
    y, u, v = (np.clip(a, 0, 255).astype(np.uint8) for a in (y, u, v))
    out = np.empty((h, w // 2, 4), dtype=np.uint8)
    if order == "uyvy":
        out[..., 0], out[..., 1], out[..., 2], out[..., 3] = u, y[:, 0::2], v, y[:, 1::2]
    else:  # yuyv
        out[..., 0], out[..., 1], out[..., 2], out[..., 3] = y[:, 0::2], u, y[:, 1::2], v
    return out.reshape(h, w * 2)


def grey(rgb: np.ndarray) -> np.ndarray:
    c = rgb.astype(np.int64)
    return ((4899 * c[..., 0] + 9617 * c[..., 1] + 1868 * c[..., 2] + 8192) >> 14).astype(np.uint8)


def check_against_opencv(rgb: np.ndarray) -> None:
    """The formulas above are OpenCV's: YUV bit for bit, grey to its rounding (checked on the
    first frame)."""
    if not np.array_equal(encode_yuv422(rgb, "uyvy"), cv2.cvtColor(rgb, cv2.COLOR_RGB2YUV_UYVY).reshape(rgb.shape[0], -1)):
        sys.exit("yuv422 (UYVY) formula differs from OpenCV's COLOR_RGB2YUV_UYVY")
    if not np.array_equal(encode_yuv422(rgb, "yuyv"), cv2.cvtColor(rgb, cv2.COLOR_RGB2YUV_YUY2).reshape(rgb.shape[0], -1)):
        sys.exit("yuv422_yuy2 formula differs from OpenCV's COLOR_RGB2YUV_YUY2")
    # OpenCV's vector paths round the half-way cases of the grey sum their own way (AVX2 and
    # AVX-512 builds differ), so grey is checked to within one level on under 1 % of pixels
    diff = np.abs(grey(rgb).astype(np.int16) - cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.int16))
    if diff.max() > 1 or np.count_nonzero(diff) > 0.01 * diff.size:
        sys.exit(f"grey formula differs from OpenCV's COLOR_RGB2GRAY (by up to {diff.max()} "
                 f"on {100 * np.count_nonzero(diff) / diff.size:.2f} % of pixels)")


def u16le(a: np.ndarray) -> np.ndarray:
    return (a.astype(np.uint16) * np.uint16(257)).astype("<u2")


def encode_raw(rgb: np.ndarray, encoding: str):
    """(data array, step) of one frame in a sensor_msgs/Image encoding."""
    h, w, _ = rgb.shape
    if encoding == "rgb8":
        return rgb, 3 * w
    if encoding == "bgr8":
        return rgb[..., ::-1], 3 * w
    if encoding.startswith("bayer_"):
        return encode_bayer(rgb, encoding[len("bayer_"):-1]), w
    if encoding == "yuv422":
        return encode_yuv422(rgb, "uyvy"), 2 * w
    if encoding == "yuv422_yuy2":
        return encode_yuv422(rgb, "yuyv"), 2 * w
    if encoding == "mono16":
        return u16le(grey(rgb)), 2 * w
    if encoding == "rgb16":
        return u16le(rgb), 6 * w
    if encoding == "bgr16":
        return u16le(rgb[..., ::-1]), 6 * w
    raise ValueError(encoding)


def distortion_maps(info, model: str, d):
    """For every distorted pixel, the undistorted (pinhole) pixel it shows."""
    k = np.array(list(info.k), dtype=np.float64).reshape(3, 3)
    dist = np.array(d, dtype=np.float64)
    w, h = info.width, info.height
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    und = cv2.undistortPoints(pts, k, dist, None, k, criteria=crit).reshape(h, w, 2)
    # The iteration has converged: distorting the result again gives (u, v) back.
    norm = np.stack([(und[..., 0] - k[0, 2]) / k[0, 0], (und[..., 1] - k[1, 2]) / k[1, 1],
                     np.ones((h, w))], axis=-1).reshape(-1, 1, 3)
    back, _ = cv2.projectPoints(norm, np.zeros(3), np.zeros(3), k, dist)
    err = np.abs(back.reshape(h, w, 2) - np.stack([u, v], axis=-1)).max()
    if err > 1e-3:
        sys.exit(f"{model}: undistortPoints did not converge (max {err:.2e} px)")
    return und[..., 0].astype(np.float32), und[..., 1].astype(np.float32)


def distort(rgb: np.ndarray, maps) -> np.ndarray:
    return cv2.remap(rgb, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=0)


# ---------------------------------------------------------------------------------------------
# Variants
# ---------------------------------------------------------------------------------------------
@dataclass
class Variant:
    name: str
    storage: str = "mcap"            # mcap | sqlite3
    version: int = 9                 # metadata.yaml version
    compression: str = ""            # "" | file | message
    split: bool = False
    image: str = "compressed"        # compressed | compressed_depth | raw:<enc> | distorted:<model>
    joints: str = "husky"            # husky | split_messages | split_topics | no_effort | zero_effort
    camera_chain: bool = True
    robot_description: bool = False


TOPIC_ROBOT_DESCRIPTION = "/robot_description"
WHEEL_MASS = 2.0


def urdf_text(robot: dict) -> str:
    """The URDF of the robot_description variant (see the module docstring)."""
    v = robot["vehicle"]
    r, half_track, half_base = v["wheel_radius_m"], v["track_width_m"] / 2, v["wheelbase_m"] / 2
    body = v["mass_kg"] - 4 * WHEEL_MASS
    parts = [
        '<?xml version="1.0"?>',
        '<robot name="fixture">',
        '  <link name="base_footprint"/>',
        f'  <link name="base_link"><inertial><mass value="{body!r}"/></inertial></link>',
        '  <joint name="base_footprint_joint" type="fixed">',
        '    <parent link="base_footprint"/><child link="base_link"/>',
        f'    <origin xyz="0 0 {TF_FOOTPRINT_BASE[0][2]!r}" rpy="0 0 0"/>',
        '  </joint>',
    ]
    for corner in ("front_left", "front_right", "rear_left", "rear_right"):
        x = half_base if corner.startswith("front") else -half_base
        y = half_track if corner.endswith("left") else -half_track
        z = r - TF_FOOTPRINT_BASE[0][2]
        parts += [
            f'  <link name="{corner}_wheel_link">',
            f'    <inertial><mass value="{WHEEL_MASS!r}"/></inertial>',
            f'    <collision><origin xyz="0 0 0" rpy="{math.pi / 2!r} 0 0"/>'
            f'<geometry><cylinder radius="{r!r}" length="0.1"/></geometry></collision>',
            '  </link>',
            f'  <joint name="{corner}_wheel_joint" type="continuous">',
            f'    <parent link="base_link"/><child link="{corner}_wheel_link"/>',
            f'    <origin xyz="{x!r} {y!r} {z!r}" rpy="0 0 0"/><axis xyz="0 1 0"/>',
            '  </joint>',
        ]
    parts.append("</robot>")
    return "\n".join(parts) + "\n"


def variants() -> list:
    v = [
        Variant("realsense_mcap"),
        Variant("realsense_sqlite3", storage="sqlite3"),
        Variant("sqlite3_split", storage="sqlite3", split=True),
        Variant("sqlite3_zstd_file", storage="sqlite3", compression="file"),
        Variant("sqlite3_zstd_message", storage="sqlite3", compression="message"),
    ]
    v += [Variant(f"meta_v{n}", storage="sqlite3", version=n) for n in (4, 5, 6, 8, 9)]
    v += [Variant(f"joints_{m}", joints=m) for m in ("split_messages", "split_topics")]
    v += [Variant("no_effort", joints="no_effort"), Variant("zero_effort", joints="zero_effort")]
    v += [Variant(f"raw_{e}", image=f"raw:{e}") for e in ("rgb8", "bgr8")]
    v += [Variant(f"raw_bayer_{p}8", image=f"raw:bayer_{p}8") for p in ("rggb", "bggr", "gbrg", "grbg")]
    v += [Variant("raw_uyvy", image="raw:yuv422"), Variant("raw_yuyv", image="raw:yuv422_yuy2")]
    v += [Variant(f"raw_{e}", image=f"raw:{e}") for e in ("mono16", "rgb16", "bgr16")]
    v += [Variant("distorted_plumb_bob", image="distorted:plumb_bob"),
          Variant("distorted_rational", image="distorted:rational_polynomial")]
    v += [Variant("no_camera_chain", camera_chain=False),
          Variant("compressed_depth", image="compressed_depth")]
    v += [Variant("robot_description", robot_description=True)]
    return v


@dataclass
class OutMsg:
    topic: str
    msgtype: str
    log_time: int
    data: bytes


def build_messages(src: Source, var: Variant) -> list:
    """The variant's messages, serialized, in log-time order (source order kept for ties)."""
    tp = src.topics
    wheel_joints = src.robot["vehicle"]["wheel_joints"]
    distortion = None
    maps = None
    if var.image.startswith("distorted:"):
        model = var.image.split(":", 1)[1]
        distortion = (model, PLUMB_BOB_D if model == "plumb_bob" else RATIONAL_D)
        info0 = next(m.msg for m in src.messages if m.topic == tp["camera_info"])
        maps = distortion_maps(info0, model, distortion[1])
    frames = src.frames() if var.image.startswith(("raw:", "distorted:")) else None
    out = []
    frame_idx = 0

    def emit(topic, msg, t):
        out.append(OutMsg(topic, msg.__msgtype__, t, bytes(TS.serialize_cdr(msg, msg.__msgtype__))))

    for sm in src.messages:
        m, t = sm.msg, sm.log_time
        if sm.topic == tp["tf_static"]:
            for tfm in tf_static_messages(src, m, var.camera_chain):
                emit(TOPIC_TF_STATIC, tfm, t)
            if var.robot_description:
                emit(TOPIC_ROBOT_DESCRIPTION, T["std_msgs/msg/String"](data=urdf_text(src.robot)), t)
        elif sm.topic == tp["camera_info"]:
            emit(TOPIC_INFO, camera_info(m, distortion), t)
        elif sm.topic == tp["image"]:
            if var.image == "compressed":
                emit(TOPIC_IMAGE, compressed_image(m, COMPRESSED_FORMAT), t)
            elif var.image == "compressed_depth":
                emit(TOPIC_IMAGE, compressed_image(m, DEPTH_FORMAT), t)
            else:
                rgb = frames[frame_idx]
                if var.image.startswith("distorted:"):
                    rgb, enc = distort(rgb, maps), "rgb8"
                else:
                    enc = var.image.split(":", 1)[1]
                data, step = encode_raw(rgb, enc)
                emit(TOPIC_IMAGE_RAW, raw_image(m, enc, data, rgb.shape[0], rgb.shape[1], step), t)
            frame_idx += 1
        elif sm.topic == tp["imu"]:
            emit(TOPIC_IMU, imu_message(m), t)
        elif sm.topic == tp["joint_states"]:
            for topic, js in joint_messages(m, wheel_joints, var.joints):
                emit(topic, js, t)
        elif sm.topic == tp["odom"]:
            emit(TOPIC_ODOM, odometry_message(m), t)
        # other source topics are not part of the robot
    out.sort(key=lambda o: o.log_time)  # stable: ties keep the source order
    return out


def topic_qos(topic: str, var: Variant) -> list:
    if topic == TOPIC_TF_STATIC:
        return [QOS_LATCHED, QOS_LATCHED] if var.camera_chain else [QOS_LATCHED]
    if topic == TOPIC_ROBOT_DESCRIPTION:
        return [QOS_LATCHED]
    if topic == TOPIC_IMU:
        return [QOS_SENSOR]
    return [QOS_RELIABLE]


def connections_order(msgs: list) -> list:
    """(topic, msgtype) in order of first message; /tf_static first."""
    seen = {}
    for m in msgs:
        seen.setdefault(m.topic, m.msgtype)
    topics = sorted(seen, key=lambda t: t != TOPIC_TF_STATIC)
    return [(t, seen[t]) for t in topics]


# ---------------------------------------------------------------------------------------------
# Writing bags
# ---------------------------------------------------------------------------------------------
def write_rosbags(path: Path, msgs: list, var: Variant, storage: str, version: int, compression: str):
    writer = Writer(path, version=version,
                    storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
    if compression:
        mode = CompressionMode.FILE if compression == "file" else CompressionMode.MESSAGE
        writer.set_compression(mode, CompressionFormat.ZSTD)
    with writer:
        conns = {}
        for topic, msgtype in connections_order(msgs):
            conns[topic] = writer.add_connection(topic, msgtype, typestore=TS,
                                                 offered_qos_profiles=topic_qos(topic, var))
        for m in msgs:
            writer.write(conns[m.topic], m.log_time, m.data)


def yaml_scalar(v) -> str:
    if v is None:
        return "~"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return str(v)
    s = str(v)
    if s == "" or "\n" in s or s[0] in "-?:,[]{}#&*!|>'\"%@`" or ": " in s or s.strip() != s:
        return json.dumps(s)
    return s


def yaml_dump(obj, indent=0) -> str:
    """Block-style YAML as yaml-cpp writes rosbag2's metadata.yaml."""
    pad = " " * indent
    lines = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            if isinstance(v, (dict, list)) and v:
                lines.append(f"{pad}{k}:")
                lines.append(yaml_dump(v, indent + 2))
            elif isinstance(v, dict):
                lines.append(f"{pad}{k}: {{}}")
            elif isinstance(v, list):
                lines.append(f"{pad}{k}: []")
            else:
                lines.append(f"{pad}{k}: {yaml_scalar(v)}")
    else:
        for item in obj:
            if isinstance(item, (dict, list)):
                sub = yaml_dump(item, indent + 2).split("\n")
                lines.append(f"{pad}- {sub[0].lstrip()}")
                lines.extend(sub[1:])
            else:
                lines.append(f"{pad}- {yaml_scalar(item)}")
    return "\n".join(lines)


def qos_v8_string(profiles: list) -> str:
    """offered_qos_profiles as rosbag2 up to version 8 stores it: a YAML string, int enums."""
    if not profiles:
        return ""
    return yaml_dump([{
        "history": q.history.value, "depth": q.depth, "reliability": q.reliability.value,
        "durability": q.durability.value,
        "deadline": {"sec": q.deadline.sec, "nsec": q.deadline.nsec},
        "lifespan": {"sec": q.lifespan.sec, "nsec": q.lifespan.nsec},
        "liveliness": q.liveliness.value,
        "liveliness_lease_duration": {"sec": q.liveliness_lease_duration.sec,
                                      "nsec": q.liveliness_lease_duration.nsec},
        "avoid_ros_namespace_conventions": q.avoid_ros_namespace_conventions} for q in profiles])


def qos_v9_list(profiles: list) -> list:
    return [{
        "history": q.history.name.lower(), "depth": q.depth,
        "reliability": q.reliability.name.lower(), "durability": q.durability.name.lower(),
        "deadline": {"sec": q.deadline.sec, "nsec": q.deadline.nsec},
        "lifespan": {"sec": q.lifespan.sec, "nsec": q.lifespan.nsec},
        "liveliness": q.liveliness.name.lower(),
        "liveliness_lease_duration": {"sec": q.liveliness_lease_duration.sec,
                                      "nsec": q.liveliness_lease_duration.nsec},
        "avoid_ros_namespace_conventions": q.avoid_ros_namespace_conventions} for q in profiles]


def file_info(path: str, msgs: list) -> dict:
    start = min(m.log_time for m in msgs)
    return {"path": path, "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": max(m.log_time for m in msgs) - start},
            "message_count": len(msgs)}


def bag_metadata(version: int, files: list, msgs: list, var: Variant) -> dict:
    """metadata.yaml's rosbag2_bagfile_information for the given version (4..9)."""
    start = min(m.log_time for m in msgs)
    topics = []
    for topic, msgtype in connections_order(msgs):
        tm = {"name": topic, "type": msgtype, "serialization_format": "cdr",
              "offered_qos_profiles": (qos_v9_list(topic_qos(topic, var)) if version >= 9
                                       else qos_v8_string(topic_qos(topic, var)))}
        if version >= 7:
            tm["type_description_hash"] = TS.hash_rihs01(msgtype)
        topics.append({"topic_metadata": tm,
                       "message_count": sum(1 for m in msgs if m.topic == topic)})
    info = {"version": version, "storage_identifier": "sqlite3",
            "duration": {"nanoseconds": max(m.log_time for m in msgs) - start},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": len(msgs), "topics_with_message_count": topics,
            "compression_format": "", "compression_mode": "",
            "relative_file_paths": [f["path"] for f in files]}
    if version >= 5:
        info["files"] = files
    if version >= 6:
        info["custom_data"] = None
    if version >= 8:
        info["ros_distro"] = "rosbags"
    return info


def write_metadata_yaml(bag: Path, info: dict) -> str:
    text = yaml_dump({"rosbag2_bagfile_information": info}) + "\n"
    (bag / "metadata.yaml").write_text(text)
    return yaml_dump(info)


def set_db_metadata(db: Path, version: int, text: str) -> None:
    with sqlite3.connect(db) as conn:
        conn.execute("DELETE FROM metadata")
        conn.execute("INSERT INTO metadata(metadata_version, metadata) VALUES(?, ?)", (version, text))
    conn.close()


def write_split(bag: Path, msgs: list, var: Variant) -> None:
    """Pieces as `--max-bag-duration N` splits them, each written by rosbags."""
    duration_ns = msgs[-1].log_time - msgs[0].log_time
    max_duration_ns = max(1, math.ceil(duration_ns / SPLIT_FILES / 1e9)) * 1_000_000_000
    pieces = [[]]
    for m in msgs:
        if pieces[-1] and m.log_time - pieces[-1][0].log_time > max_duration_ns:
            pieces.append([])
        pieces[-1].append(m)
    all_topics = connections_order(msgs)
    bag.mkdir(parents=True)
    files = []
    for i, piece in enumerate(pieces):
        tmp = bag.parent / f".{bag.name}.piece{i}"
        if tmp.exists():
            shutil.rmtree(tmp)
        writer = Writer(tmp, version=9, storage_plugin=StoragePlugin.SQLITE3)
        with writer:
            conns = {t: writer.add_connection(t, mt, typestore=TS, offered_qos_profiles=topic_qos(t, var))
                     for t, mt in all_topics}
            for m in piece:
                writer.write(conns[m.topic], m.log_time, m.data)
        name = f"{bag.name}_{i}.db3"
        (tmp / f"{tmp.name}.db3").replace(bag / name)
        shutil.rmtree(tmp)
        files.append(file_info(name, piece))
    text = write_metadata_yaml(bag, bag_metadata(9, files, msgs, var))
    for f in files:
        set_db_metadata(bag / f["path"], 9, text)


DB_TOPICS_V2 = """CREATE TABLE topics_v2(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL)"""


def downgrade(bag: Path, msgs: list, var: Variant, version: int) -> None:
    """A version-8 rosbags bag rewritten to what rosbag2 wrote at metadata version 4, 5 or 6."""
    old = bag / f"{bag.name}.db3"
    db = bag / f"{bag.name}_0.db3"
    old.replace(db)
    conn = sqlite3.connect(db)
    conn.execute(DB_TOPICS_V2)
    conn.execute("INSERT INTO topics_v2 SELECT id, name, type, serialization_format, "
                 "offered_qos_profiles FROM topics")
    conn.execute("DROP TABLE topics")
    conn.execute("ALTER TABLE topics_v2 RENAME TO topics")
    conn.execute("DROP TABLE message_definitions")
    for topic, _msgtype in connections_order(msgs):  # QoS strings as yaml-cpp writes them
        conn.execute("UPDATE topics SET offered_qos_profiles = ? WHERE name = ?",
                     (qos_v8_string(topic_qos(topic, var)), topic))
    info = bag_metadata(version, [file_info(db.name, msgs)], msgs, var)
    text = yaml_dump(info)
    if version == 4:  # Foxy: db schema 2 (no schema, no metadata table)
        conn.execute("DROP TABLE schema")
        conn.execute("DROP TABLE metadata")
    else:  # Humble: db schema 3
        conn.execute("UPDATE schema SET schema_version = 3, ros_distro = 'humble'")
        conn.execute("DELETE FROM metadata")
        conn.execute("INSERT INTO metadata(metadata_version, metadata) VALUES(?, ?)", (version, text))
    conn.commit()
    conn.execute("VACUUM")
    conn.close()
    write_metadata_yaml(bag, info)


def write_bag(bag: Path, msgs: list, var: Variant) -> None:
    if bag.exists():
        shutil.rmtree(bag)
    if var.split:
        write_split(bag, msgs, var)
    elif var.version in (8, 9):
        write_rosbags(bag, msgs, var, var.storage, var.version, var.compression)
    else:
        write_rosbags(bag, msgs, var, "sqlite3", 8, "")
        downgrade(bag, msgs, var, var.version)


# ---------------------------------------------------------------------------------------------
# Robot file
# ---------------------------------------------------------------------------------------------
def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(v)


def robot_file(src: Source, var: Variant, src_name: str) -> str:
    vehicle = dict(src.robot["vehicle"])
    vehicle["wheel_joints"] = [wheel_name(n) for n in vehicle["wheel_joints"]]
    lines = [f"# robot file of the {var.name} fixture, from {src_name} by make_ros_fixtures.py",
             "# no [camera]: the camera pose comes from /tf_static" if var.camera_chain else
             "# no [camera] and no camera chain in /tf_static: terramem must refuse this drive",
             "", "[vehicle]"]
    lines += [f"{k} = {toml_value(v)}" for k, v in vehicle.items()]
    for section, table in src.robot.items():
        if section not in ("vehicle", "camera", "topics") and isinstance(table, dict):
            lines += ["", f"[{section}]"] + [f"{k} = {toml_value(v)}" for k, v in table.items()]
    lines += ["", "[topics]",
              f"image = {toml_value(TOPIC_IMAGE)}",
              f"image_raw = {toml_value(TOPIC_IMAGE_RAW)}",
              f"camera_info = {toml_value(TOPIC_INFO)}",
              f"tf_static = {toml_value(TOPIC_TF_STATIC)}",
              f"imu = {toml_value(TOPIC_IMU)}"]
    if var.joints == "split_topics":
        lines += ["# the wheels come on two topics (left on the first, right on the second); the",
                  "# robot-file key for this is not settled yet: proposed here as a TOML array",
                  f"joint_states = {toml_value([TOPIC_JOINTS, TOPIC_WHEELS_RIGHT])}"]
    else:
        lines.append(f"joint_states = {toml_value(TOPIC_JOINTS)}")
    lines.append(f"odom = {toml_value(TOPIC_ODOM)}")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------
def describe(bag: Path, msgs: list) -> str:
    files = sorted(p.name for p in bag.iterdir() if p.name != "metadata.yaml")
    topics = {}
    for m in msgs:
        topics[m.topic] = topics.get(m.topic, 0) + 1
    size = sum(p.stat().st_size for p in bag.iterdir()) / 1e6
    return f"{len(msgs)} messages on {len(topics)} topics, {', '.join(files)} ({size:.1f} MB)"


def main() -> int:
    all_variants = variants()
    names = [v.name for v in all_variants]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", type=Path, nargs="?")
    ap.add_argument("out", type=Path, nargs="?")
    ap.add_argument("--variants", default="", help="comma-separated, default all: " + ",".join(names))
    ap.add_argument("--list", action="store_true", help="print the variant names and exit")
    args = ap.parse_args()
    if args.list:
        print("\n".join(names))
        return 0
    if args.src is None or args.out is None:
        ap.error("SRC.mcap and OUT_DIR are required")
    wanted = [n for n in args.variants.split(",") if n] or names
    unknown = [n for n in wanted if n not in names]
    if unknown:
        ap.error(f"unknown variants {unknown}; known: {names}")
    src = load_source(args.src)
    if any(v.name in wanted and v.image.startswith(("raw:", "distorted:")) for v in all_variants):
        check_against_opencv(src.frames()[0])
    args.out.mkdir(parents=True, exist_ok=True)
    for var in all_variants:
        if var.name not in wanted:
            continue
        msgs = build_messages(src, var)
        bag = args.out / var.name
        write_bag(bag, msgs, var)
        (args.out / f"{var.name}.robot.toml").write_text(robot_file(src, var, args.src.name))
        print(f"{var.name}: {describe(bag, msgs)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
