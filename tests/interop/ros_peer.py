#!/usr/bin/env python3
"""An independent ROS 2 peer of `terramem node`, over Eclipse Cyclone DDS (the `cyclonedds`
Python package, whose wheel bundles the C library): nothing here comes from terramem.

Two modes.

Play mode (the default): the peer is the robot. It reads a drive's MCAP with `mcap` and
`mcap_ros2.decoder`, turns every message into the IDL types defined below (the standard
ROS 2 DDS mapping: topic `rt/<name>`, type `pkg::msg::dds_::Type_`) and publishes it at the
log's pace, with `/clock` (the log time) before each message whose time moved on, for a node
run with `use_sim_time:=true`. The QoS is a driver's: rclcpp's default (reliable, volatile,
keep last 10) for the camera, camera_info, IMU, joint_states and odom, as usb_cam /
image_transport, realsense-ros, ros2_control's broadcasters and diff_drive_controller offer
(`--sensor-qos` makes them best effort keep last 5, rclcpp::SensorDataQoS, instead);
`/tf_static` reliable transient local (tf2_ros' static broadcaster); `/clock` reliable keep
last 1. The samples are serialized before playing and written right after their /clock (the
node stamps a non-image message with the last /clock plus the wall time since it arrived).
Meanwhile it listens to `/terramem/predictions`, `/diagnostics` and the overlays, and, only
after `--late-join-s` of playing (a late joiner), reads `/terramem/costmap` (reliable,
transient local), `/terramem/costmap_updates`, the latched VTI grids, speed mask and costmap
filter info. At the end it checks:

  * predictions arrived for >= --min-frames-pct of the drive's camera frames, matched by
    stamp_ns against the images' log times (under sim time the node stamps a frame with
    its header stamp, which the simulator sets to the log time), and none for other stamps;
  * the late-joined costmap reader got a map;
  * the last costmap is in frame `odom`, 0.25 m cells, and has the size and origin of the
    `terramem run --out` costmap of the same header stamp (the nearest one) in
    --reference, with >= --min-cells-pct of its cells within +-2 of it and the unknown
    (-1) cells differing in <= --max-unknown-diff-pct of all cells (measured on 20 s drives
    of seeds 3 and 5: 99.95 and 99.86 % within +-2, 0.03 and 0.10 % unknown cells apart);
  * the late readers of the VTI grids and the speed mask got an `odom` grid of the
    costmap's shape, the filter info names the speed mask, and the three overlays came
    as JPEG for >= 90 % of every 3rd frame;
  * /diagnostics came at ~1 Hz, its "terramem: prediction" status had frames > 0, and the
    six "terramem: input ..." statuses were all at level 0 (OK) while playing.

It also notes (no check) every full map against the reference of its stamp, and the
costmap rebuilt from the full maps and the updates as a nav2 costmap subscriber does.

Listen-only mode (`--listen-only`): somebody else plays the drive (`terramem play`, no
/clock) to a node without sim time; the peer only listens: predictions (counted: their
stamps are wall times), a late reader of `/terramem/costmap` that must get a map, the
costmap's frame and cells, /diagnostics as above (the inputs while predictions came).

usage:
  ros_peer.py --drive d.mcap --reference run.mcap [--late-join-s 5] [--domain N]
  ros_peer.py --listen-only --drive d.mcap [--reference run.mcap] [--late-join-s 5] [--timeout-s 60]

Faults, to study the node: `--camera-latency-ms L` publishes images L ms after their stamp
(as a camera does); `--stall-at-s S [--stall-ms 15] [--stall-topic /imu/data]` once waits
between a /clock and the next message on that topic.

Exit status: 0 on PASS, 1 on FAIL, 2 on a usage or setup error.
"""

import argparse
import gc
import json
import os
import sys
import threading
import time
import typing
from dataclasses import dataclass, field
from inspect import isclass

import numpy as np
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t
from cyclonedds.pub import DataWriter, Publisher
from cyclonedds.sub import DataReader, Subscriber
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

# --------------------------------------------------------------------------------------------
# IDL types (ROS 2 Humble/Jazzy message definitions, DDS names)
# --------------------------------------------------------------------------------------------


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str = ""


@dataclass
class Clock(IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time = field(default_factory=Time)


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0
    w: t.float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose = field(default_factory=Pose)
    covariance: t.array[t.float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist = field(default_factory=Twist)
    covariance: t.array[t.float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: t.sequence[TransformStamped] = field(default_factory=list)


@dataclass
class CompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    header: Header = field(default_factory=Header)
    format: str = ""
    data: t.sequence[t.uint8] = field(default_factory=bytes)


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header = field(default_factory=Header)
    height: t.uint32 = 0
    width: t.uint32 = 0
    encoding: str = ""
    is_bigendian: t.uint8 = 0
    step: t.uint32 = 0
    data: t.sequence[t.uint8] = field(default_factory=bytes)


@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: t.uint32 = 0
    y_offset: t.uint32 = 0
    height: t.uint32 = 0
    width: t.uint32 = 0
    do_rectify: bool = False


@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header = field(default_factory=Header)
    height: t.uint32 = 0
    width: t.uint32 = 0
    distortion_model: str = ""
    d: t.sequence[t.float64] = field(default_factory=list)
    k: t.array[t.float64, 9] = field(default_factory=lambda: [0.0] * 9)
    r: t.array[t.float64, 9] = field(default_factory=lambda: [0.0] * 9)
    p: t.array[t.float64, 12] = field(default_factory=lambda: [0.0] * 12)
    binning_x: t.uint32 = 0
    binning_y: t.uint32 = 0
    roi: RegionOfInterest = field(default_factory=RegionOfInterest)


@dataclass
class Imu(IdlStruct, typename="sensor_msgs::msg::dds_::Imu_"):
    header: Header = field(default_factory=Header)
    orientation: Quaternion = field(default_factory=Quaternion)
    orientation_covariance: t.array[t.float64, 9] = field(default_factory=lambda: [0.0] * 9)
    angular_velocity: Vector3 = field(default_factory=Vector3)
    angular_velocity_covariance: t.array[t.float64, 9] = field(default_factory=lambda: [0.0] * 9)
    linear_acceleration: Vector3 = field(default_factory=Vector3)
    linear_acceleration_covariance: t.array[t.float64, 9] = field(
        default_factory=lambda: [0.0] * 9
    )


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header = field(default_factory=Header)
    name: t.sequence[str] = field(default_factory=list)
    position: t.sequence[t.float64] = field(default_factory=list)
    velocity: t.sequence[t.float64] = field(default_factory=list)
    effort: t.sequence[t.float64] = field(default_factory=list)


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class MapMetaData(IdlStruct, typename="nav_msgs::msg::dds_::MapMetaData_"):
    map_load_time: Time = field(default_factory=Time)
    resolution: t.float32 = 0.0
    width: t.uint32 = 0
    height: t.uint32 = 0
    origin: Pose = field(default_factory=Pose)


@dataclass
class OccupancyGrid(IdlStruct, typename="nav_msgs::msg::dds_::OccupancyGrid_"):
    header: Header = field(default_factory=Header)
    info: MapMetaData = field(default_factory=MapMetaData)
    data: t.sequence[t.int8] = field(default_factory=list)


@dataclass
class OccupancyGridUpdate(IdlStruct, typename="map_msgs::msg::dds_::OccupancyGridUpdate_"):
    header: Header = field(default_factory=Header)
    x: t.int32 = 0
    y: t.int32 = 0
    width: t.uint32 = 0
    height: t.uint32 = 0
    data: t.sequence[t.int8] = field(default_factory=list)


@dataclass
class CostmapFilterInfo(IdlStruct, typename="nav2_msgs::msg::dds_::CostmapFilterInfo_"):
    header: Header = field(default_factory=Header)
    type: t.uint8 = 0
    filter_mask_topic: str = ""
    base: t.float32 = 0.0
    multiplier: t.float32 = 0.0


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str = ""
    value: str = ""


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: t.byte = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: t.sequence[KeyValue] = field(default_factory=list)


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header = field(default_factory=Header)
    status: t.sequence[DiagnosticStatus] = field(default_factory=list)


# The drive's ROS types this peer can publish.
PUBLISHABLE = {
    "sensor_msgs/msg/CompressedImage": CompressedImage,
    "sensor_msgs/msg/Image": Image,
    "sensor_msgs/msg/CameraInfo": CameraInfo,
    "sensor_msgs/msg/Imu": Imu,
    "sensor_msgs/msg/JointState": JointState,
    "nav_msgs/msg/Odometry": Odometry,
    "tf2_msgs/msg/TFMessage": TFMessage,
}

CAMERA_TOPICS = ("/camera/image_raw/compressed", "/camera/image_raw")
NODE = "terramem"
VTIS = ("resistance", "roughness", "friction")
INPUT_ROLES = ("camera", "camera_info", "tf", "imu", "wheels", "odom")

# --------------------------------------------------------------------------------------------
# decoded MCAP message -> IDL object
# --------------------------------------------------------------------------------------------

_PLANS: dict[type, list[tuple[str, str, type | None]]] = {}


def _plan(cls: type) -> list[tuple[str, str, type | None]]:
    """How to fill each field of `cls`: ("struct", sub), ("structs", sub), ("bytes"),
    ("list") or ("scalar")."""
    if cls in _PLANS:
        return _PLANS[cls]
    plan = []
    for name, hint in typing.get_type_hints(cls, include_extras=True).items():
        if isclass(hint) and issubclass(hint, IdlStruct):
            plan.append((name, "struct", hint))
            continue
        kind, sub = "scalar", None
        if typing.get_origin(hint) is typing.Annotated:
            meta = typing.get_args(hint)[1]
            if isinstance(meta, (t.sequence, t.array)):
                sub = meta.subtype
                if isclass(sub) and issubclass(sub, IdlStruct):
                    kind = "structs"
                elif sub in (t.uint8, t.byte):
                    kind = "bytes"
                else:
                    kind = "list"
        plan.append((name, kind, sub))
    _PLANS[cls] = plan
    return plan


def to_idl(cls: type, msg) -> IdlStruct:
    kwargs = {}
    for name, kind, sub in _plan(cls):
        v = getattr(msg, name)
        if kind == "struct":
            kwargs[name] = to_idl(sub, v)
        elif kind == "structs":
            kwargs[name] = [to_idl(sub, x) for x in v]
        elif kind == "bytes":
            kwargs[name] = bytes(v)
        elif kind == "list":
            kwargs[name] = list(v)
        else:
            kwargs[name] = v
    return cls(**kwargs)


def preserialize(obj: IdlStruct, writer: DataWriter) -> None:
    """Serializes `obj` now, as `writer` will (cyclonedds' DataWriter.write calls
    `sample.serialize(use_version_2=...)`), so that writing it later costs no Python work."""
    v2 = getattr(writer, "_use_version_2", None)
    data = obj.serialize(use_version_2=v2)
    object.__setattr__(obj, "serialize", lambda use_version_2=None, _d=data: _d)


def stamp_ns(time_: Time) -> int:
    return int(time_.sec) * 1_000_000_000 + int(time_.nanosec)


def ns_to_time(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# --------------------------------------------------------------------------------------------
# QoS
# --------------------------------------------------------------------------------------------


def qos_reliable(depth: int, transient_local: bool = False) -> Qos:
    return Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.TransientLocal if transient_local else Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
    )


def qos_best_effort(depth: int) -> Qos:
    return Qos(
        Policy.Reliability.BestEffort,
        Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
    )


def driver_qos(topic: str, sensor_qos: bool) -> Qos:
    if topic.endswith("tf_static"):
        return qos_reliable(100, transient_local=True)
    if sensor_qos and topic != "/tf":
        return qos_best_effort(5)
    return qos_reliable(10)


# --------------------------------------------------------------------------------------------
# inputs: the drive and the reference
# --------------------------------------------------------------------------------------------


def read_drive(path: str) -> tuple[list[tuple[int, str, str, IdlStruct]], list[int]]:
    """The drive's messages in log-time order as (log_time_ns, topic, ros_type, IDL object),
    and the camera frames' log times."""
    messages, frames, skipped = [], [], {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            cls = PUBLISHABLE.get(schema.name)
            if cls is None:
                skipped[channel.topic] = skipped.get(channel.topic, 0) + 1
                continue
            messages.append((message.log_time, channel.topic, schema.name, to_idl(cls, decoded)))
            if channel.topic in CAMERA_TOPICS:
                frames.append(message.log_time)
    for topic, n in skipped.items():
        print(f"ros_peer: {topic}: {n} messages of a type this peer does not publish", file=sys.stderr)
    return messages, frames


def camera_frames(path: str) -> list[int]:
    frames = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, _channel, message in reader.iter_messages(topics=list(CAMERA_TOPICS)):
            frames.append(message.log_time)
    return frames


@dataclass
class Grid:
    stamp_ns: int
    frame_id: str
    resolution: float
    width: int
    height: int
    origin: tuple[float, ...]
    data: np.ndarray
    recv_s: float = 0.0


def grid_of(msg) -> Grid:
    o = msg.info.origin
    return Grid(
        stamp_ns=int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec),
        frame_id=msg.header.frame_id,
        resolution=float(msg.info.resolution),
        width=int(msg.info.width),
        height=int(msg.info.height),
        origin=(
            o.position.x, o.position.y, o.position.z,
            o.orientation.x, o.orientation.y, o.orientation.z, o.orientation.w,
        ),
        data=np.asarray(msg.data, dtype=np.int8).copy(),
    )


def read_reference(path: str) -> dict[int, Grid]:
    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, _c, _m, decoded in reader.iter_decoded_messages(topics=["/terramem/costmap"]):
            g = grid_of(decoded)
            out[g.stamp_ns] = g
    return out


# --------------------------------------------------------------------------------------------
# the listener
# --------------------------------------------------------------------------------------------


class Listener:
    """Takes samples from the node's topics on its own thread; creates the costmap readers
    when `join_costmap` is set (the late joiner)."""

    def __init__(self, dp: DomainParticipant):
        self.dp = dp
        self.sub = Subscriber(dp)
        self.t0 = time.monotonic()
        self.lock = threading.Lock()
        self.predictions: list[tuple[float, dict]] = []
        self.bad_predictions: list[str] = []
        self.diagnostics: list[tuple[float, DiagnosticArray]] = []
        self.costmaps: list[Grid] = []
        self.updates: list[tuple[float, OccupancyGridUpdate]] = []
        self.costmap_joined_s: float | None = None
        # the other outputs: role -> [(reception s, summary)]
        self.others: dict[str, list[tuple[float, object]]] = {}
        self.join_costmap = threading.Event()
        self.stop = threading.Event()
        self.readers: list[tuple[str, DataReader]] = []
        self._add("predictions", "rt/terramem/predictions", String, qos_reliable(100))
        self._add("diagnostics", "rt/diagnostics", DiagnosticArray, qos_reliable(100))
        for v in VTIS:
            self._add(f"overlay/{v}", f"rt/terramem/overlay/{v}/compressed", CompressedImage, qos_best_effort(10))
        self.thread = threading.Thread(target=self._run, daemon=True)

    def now(self) -> float:
        return time.monotonic() - self.t0

    def _add(self, role: str, topic: str, cls: type, qos: Qos) -> None:
        self.readers.append((role, DataReader(self.sub, Topic(self.dp, topic, cls), qos=qos)))

    def start(self) -> None:
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)

    def _run(self) -> None:
        while not self.stop.is_set():
            if self.join_costmap.is_set() and self.costmap_joined_s is None:
                self._add("costmap", "rt/terramem/costmap", OccupancyGrid, qos_reliable(1, True))
                self._add("updates", "rt/terramem/costmap_updates", OccupancyGridUpdate, qos_reliable(100))
                for v in VTIS:
                    self._add(f"grid/{v}", f"rt/terramem/{v}", OccupancyGrid, qos_reliable(1, True))
                self._add("grid/speed_mask", "rt/terramem/speed_mask", OccupancyGrid, qos_reliable(1, True))
                self._add("filter_info", "rt/terramem/costmap_filter_info", CostmapFilterInfo,
                          qos_reliable(1, True))
                self.costmap_joined_s = self.now()
            busy = False
            for role, reader in self.readers:
                samples = reader.take(N=256)
                if samples:
                    busy = True
                now = self.now()
                with self.lock:
                    for s in samples:
                        self._keep(role, s, now)
            if not busy:
                time.sleep(0.005)

    def _keep(self, role: str, s, now: float) -> None:
        if role == "predictions":
            try:
                self.predictions.append((now, json.loads(s.data)))
            except (ValueError, TypeError) as e:
                self.bad_predictions.append(f"{e}: {s.data[:80]!r}")
        elif role == "diagnostics":
            self.diagnostics.append((now, s))
        elif role == "costmap":
            g = grid_of(s)
            g.recv_s = now
            self.costmaps.append(g)
        elif role == "updates":
            self.updates.append((now, s))
        elif role.startswith("grid/"):
            g = grid_of(s)
            g.data = np.empty(0, dtype=np.int8) if len(self.others.get(role, [])) > 2 else g.data
            self.others.setdefault(role, []).append((now, g))
        elif role.startswith("overlay/"):
            self.others.setdefault(role, []).append(
                (now, (stamp_ns(s.header.stamp), s.header.frame_id, s.format, bytes(s.data[:3]), len(s.data))))
        else:
            self.others.setdefault(role, []).append((now, s))


# --------------------------------------------------------------------------------------------
# checks
# --------------------------------------------------------------------------------------------


class Report:
    def __init__(self) -> None:
        self.rows: list[tuple[bool, str]] = []
        self.notes: list[str] = []

    def check(self, ok: bool, what: str) -> bool:
        self.rows.append((bool(ok), what))
        return ok

    def note(self, what: str) -> None:
        self.notes.append(what)

    def finish(self, title: str) -> int:
        failed = [w for ok, w in self.rows if not ok]
        print(f"== ros_peer {title}")
        for ok, what in self.rows:
            print(f"  {'PASS' if ok else 'FAIL'}  {what}")
        for n in self.notes:
            print(f"  note  {n}")
        print(f"ros_peer: {'FAIL' if failed else 'PASS'} ({len(self.rows) - len(failed)}/{len(self.rows)} checks)")
        sys.stdout.flush()
        return 1 if failed else 0


def compare_grids(a: Grid, ref: Grid) -> dict:
    """Cells of `a` within +-2 of `ref` (of all cells), and the cells unknown in exactly one."""
    if a.data.size != ref.data.size:
        return {"within2_pct": 0.0, "exact_pct": 0.0, "unknown_diff_pct": 100.0, "max_abs": None}
    x = a.data.astype(np.int16)
    y = ref.data.astype(np.int16)
    n = x.size
    unk_x, unk_y = x < 0, y < 0
    unknown_diff = np.count_nonzero(unk_x != unk_y)
    both_known = ~unk_x & ~unk_y
    close = (both_known & (np.abs(x - y) <= 2)) | (unk_x & unk_y)
    diff = np.abs(x - y)[both_known]
    return {
        "within2_pct": 100.0 * np.count_nonzero(close) / n,
        "exact_pct": 100.0 * np.count_nonzero(x == y) / n,
        "unknown_diff_pct": 100.0 * unknown_diff / n,
        "max_abs": int(diff.max()) if diff.size else 0,
        "unknown_pct": 100.0 * np.count_nonzero(unk_x) / n,
        "ref_unknown_pct": 100.0 * np.count_nonzero(unk_y) / n,
    }


def nearest(ref: dict[int, Grid], stamp: int) -> Grid:
    if stamp in ref:
        return ref[stamp]
    k = min(ref, key=lambda s: abs(s - stamp))
    return ref[k]


def apply_update(base: np.ndarray, width: int, u: OccupancyGridUpdate) -> np.ndarray | None:
    grid = base.reshape(-1, width).copy()
    x, y, w, h = int(u.x), int(u.y), int(u.width), int(u.height)
    if x < 0 or y < 0 or x + w > grid.shape[1] or y + h > grid.shape[0] or len(u.data) != w * h:
        return None
    grid[y:y + h, x:x + w] = np.asarray(u.data, dtype=np.int8).reshape(h, w)
    return grid.reshape(-1)


def check_predictions(rep: Report, lst: Listener, frames: list[int], min_pct: float, by_stamp: bool,
                      window: tuple[float, float] | None = None) -> None:
    preds = [p for _, p in lst.predictions]
    n_frames = len(frames)
    if by_stamp:
        want = set(frames)
        got = {int(p.get("stamp_ns", -1)) for p in preds}
        matched = len(want & got)
        stray = len(got - want)
        pct = 100.0 * matched / max(1, n_frames)
        rep.check(pct >= min_pct,
                  f"predictions for {matched}/{n_frames} camera frames by stamp_ns ({pct:.1f} % >= {min_pct} %)")
        rep.check(stray == 0, f"predictions whose stamp_ns is no frame's log time: {stray}")
        dup = len(preds) - len(got)
        rep.note(f"predictions received {len(preds)}, distinct stamps {len(got)}, duplicates {dup}")
    else:
        pct = 100.0 * len(preds) / max(1, n_frames)
        rep.check(pct >= min_pct,
                  f"predictions received {len(preds)} for {n_frames} camera frames ({pct:.1f} % >= {min_pct} %)")
    frames_field = [p.get("frame") for p in preds]
    if frames_field and all(isinstance(f, int) for f in frames_field):
        gaps = sum(1 for a, b in zip(frames_field, frames_field[1:]) if b != a + 1)
        rep.note(f"prediction 'frame' runs {frames_field[0]}..{frames_field[-1]}, {gaps} gaps/reorders")
    shapes = {(p.get("width"), p.get("height")) for p in preds}
    chips = [len(p.get("chips", [])) for p in preds]
    if preds:
        rep.note(f"prediction image sizes {sorted(shapes)}; chips per frame {min(chips)}..{max(chips)}")
        missing_keys = [k for k in ("stamp_ns", "frame", "width", "height", "chips") if k not in preds[0]]
        rep.check(not missing_keys, f"prediction JSON has stamp_ns, frame, width, height, chips"
                  + (f" (missing {missing_keys})" if missing_keys else ""))
    if lst.bad_predictions:
        rep.check(False, f"{len(lst.bad_predictions)} predictions are not JSON: {lst.bad_predictions[0]}")


def check_late_costmap(rep: Report, lst: Listener) -> Grid | None:
    maps = lst.costmaps
    joined = lst.costmap_joined_s
    if joined is None:
        rep.check(False, "the late costmap reader was never created")
        return None
    first = f", first {maps[0].recv_s - joined:.2f} s after joining" if maps else ""
    rep.check(len(maps) >= 1, f"late-joined /terramem/costmap reader (joined at {joined:.1f} s) "
              f"received {len(maps)} maps{first}")
    if len(maps) >= 2:
        gaps = np.diff([m.recv_s for m in maps])
        rep.note(f"costmap full maps: {len(maps)}, gap between them max {gaps.max():.2f} s, "
                 f"median {np.median(gaps):.2f} s; updates received {len(lst.updates)}")
    return maps[-1] if maps else None


def check_costmap_shape(rep: Report, last: Grid) -> None:
    rep.check(last.frame_id == "odom", f"last costmap frame_id {last.frame_id!r} == 'odom'")
    rep.check(abs(last.resolution - 0.25) < 1e-6, f"last costmap resolution {last.resolution} == 0.25")
    vals = last.data
    ok = bool(np.all((vals == -1) | ((vals >= 0) & (vals <= 100))))
    rep.check(ok and last.data.size == last.width * last.height,
              f"last costmap {last.width}x{last.height}, {last.data.size} cells, values in -1..100 "
              f"(min {int(vals.min()) if vals.size else '-'}, max {int(vals.max()) if vals.size else '-'})")


def check_other_outputs(rep: Report, lst: Listener, costmap: Grid | None, n_frames: int) -> None:
    """The VTI grids, the speed mask and its filter info (latched: the late reader gets
    them), and the overlays (best effort, every 3rd frame)."""
    for role in [f"grid/{v}" for v in VTIS] + ["grid/speed_mask"]:
        got = lst.others.get(role, [])
        desc = f"late-joined /terramem/{role[5:]} reader received {len(got)} grids"
        if got:
            g = got[0][1]
            same = costmap is None or (g.width, g.height, g.resolution) == (costmap.width, costmap.height, costmap.resolution)
            desc += f" ({g.frame_id!r}, {g.width}x{g.height} at {g.resolution} m)"
            rep.check(g.frame_id == "odom" and same, desc)
        else:
            rep.check(False, desc)
    fi = lst.others.get("filter_info", [])
    if fi:
        f = fi[-1][1]
        rep.check(f.filter_mask_topic.rstrip("/").endswith("speed_mask"),
                  f"/terramem/costmap_filter_info (latched, late reader): type {f.type}, mask "
                  f"{f.filter_mask_topic!r}, base {f.base}, multiplier {f.multiplier}")
    else:
        rep.check(False, "late-joined /terramem/costmap_filter_info reader received nothing")
    for v in VTIS:
        got = lst.others.get(f"overlay/{v}", [])
        want = n_frames / 3
        jpeg = all(x[3][:2] == b"\xff\xd8" for _, x in got)
        sizes = [x[4] for _, x in got]
        rep.check(len(got) >= 0.9 * want and jpeg,
                  f"/terramem/overlay/{v}/compressed: {len(got)} images for {n_frames} frames "
                  f"(>= 90 % of every 3rd), JPEG {jpeg}"
                  + (f", {min(sizes) // 1000}..{max(sizes) // 1000} KB" if sizes else ""))


def check_diagnostics(rep: Report, lst: Listener, play_window: tuple[float, float] | None) -> None:
    diags = lst.diagnostics
    if len(diags) < 2:
        rep.check(False, f"/diagnostics: {len(diags)} arrays received")
        return
    times = np.array([d[0] for d in diags])
    span = times[-1] - times[0]
    rate = (len(diags) - 1) / span if span > 0 else float("inf")
    gaps = np.diff(times)
    rep.check(0.8 <= rate <= 1.25 and gaps.max() < 2.5,
              f"/diagnostics {len(diags)} arrays at {rate:.2f} Hz (max gap {gaps.max():.2f} s; want 0.8..1.25 Hz)")
    pred_frames = []
    for _, d in diags:
        for s in d.status:
            if s.name == f"{NODE}: prediction":
                kv = {x.key: x.value for x in s.values}
                try:
                    pred_frames.append((int(kv.get("frames", "0")), kv, s))
                except ValueError:
                    pass
    if not pred_frames:
        rep.check(False, f"no '{NODE}: prediction' status in /diagnostics")
    else:
        top, kv, s = max(pred_frames, key=lambda x: x[0])
        rep.check(top > 0, f"'{NODE}: prediction' frames reached {top} (> 0)")
        rep.note("last prediction status: level %d %r; %s" % (
            pred_frames[-1][2].level, pred_frames[-1][2].message,
            ", ".join(f"{k}={v}" for k, v in pred_frames[-1][1].items())))
    if play_window is None:
        return
    lo, hi = play_window
    during = [(tm, d) for tm, d in diags if lo <= tm <= hi]
    if not during:
        rep.check(False, f"no /diagnostics while playing ({lo:.1f}..{hi:.1f} s)")
        return
    bad, absent = [], set()
    for tm, d in during:
        by_name = {s.name: s for s in d.status}
        for role in INPUT_ROLES:
            s = by_name.get(f"{NODE}: input {role}")
            if s is None:
                absent.add(role)
            elif s.level != 0:
                extra = "; ".join(f"{kv.key}: {kv.value}" for kv in s.values if "skipped" in kv.key)
                bad.append(f"{tm:.1f} s {role}: level {s.level} {s.message!r}" + (f" ({extra})" if extra else ""))
    rep.check(not absent and not bad,
              f"six input statuses at level 0 in all {len(during)} arrays while playing "
              f"({lo:.1f}..{hi:.1f} s)" + (f"; absent: {sorted(absent)}" if absent else "")
              + (f"; {len(bad)} not OK, first: {bad[0]}" if bad else ""))
    for b in bad[1:6]:
        rep.note("not OK: " + b)


# --------------------------------------------------------------------------------------------
# modes
# --------------------------------------------------------------------------------------------


def play_mode(args) -> int:
    t_load = time.monotonic()
    messages, frames = read_drive(args.drive)
    if not messages:
        print(f"ros_peer: {args.drive} has nothing to publish", file=sys.stderr)
        return 2
    ref = read_reference(args.reference)
    if not ref:
        print(f"ros_peer: {args.reference} has no /terramem/costmap", file=sys.stderr)
        return 2
    print(f"ros_peer: {len(messages)} messages ({len(frames)} camera frames) and {len(ref)} reference "
          f"costmaps read in {time.monotonic() - t_load:.1f} s", file=sys.stderr)

    t_disc = time.monotonic()
    dp = DomainParticipant(args.domain)
    pub = Publisher(dp)
    writers: dict[str, DataWriter] = {}
    for _, topic, ros_type, obj in messages:
        if topic not in writers:
            writers[topic] = DataWriter(pub, Topic(dp, "rt" + topic, type(obj)),
                                        qos=driver_qos(topic, args.sensor_qos))
    clock = DataWriter(pub, Topic(dp, "rt/clock", Clock), qos=qos_reliable(1))
    lst = Listener(dp)
    lst.start()

    # discovery: wait until the node's subscriptions match our writers (or give up)
    deadline = time.monotonic() + args.discovery_s
    while time.monotonic() < deadline:
        unmatched = [tp for tp, w in writers.items() if not w.get_matched_subscriptions()]
        if not unmatched and clock.get_matched_subscriptions():
            break
        time.sleep(0.05)
    unmatched = [tp for tp, w in writers.items() if not w.get_matched_subscriptions()]
    if not clock.get_matched_subscriptions():
        unmatched.append("/clock")
    print(f"ros_peer: discovery took {time.monotonic() - t_disc:.2f} s"
          + (f"; no subscriber yet for {unmatched}" if unmatched else ""), file=sys.stderr)
    time.sleep(args.settle_s)

    # play at the log's pace
    # a camera's frames reach the network --camera-latency-ms after their stamp (exposure)
    lat_ns = int(args.camera_latency_ms * 1e6)
    schedule = sorted(
        ((log_ns + (lat_ns if topic in CAMERA_TOPICS or topic.endswith("camera_info") else 0), topic, obj)
         for log_ns, topic, _ros_type, obj in messages),
        key=lambda m: m[0])
    log0 = schedule[0][0]
    # The node stamps a message with the last /clock plus the wall time since that /clock
    # arrived: the write of /clock and of the messages of its tick must follow each other
    # closely (a 10 ms stall before an IMU message makes its time overtake the next one's).
    # So the samples are serialized before playing, the collector is kept off the drive's
    # objects, and the listener thread gives the GIL back within 0.5 ms.
    for _, topic, obj in schedule:
        preserialize(obj, writers[topic])
    gc.collect()
    gc.freeze()
    sys.setswitchinterval(0.0005)
    stall_ns = int(args.stall_at_s * 1e9) if args.stall_at_s is not None else None
    late_count = 0
    gaps: list[float] = []
    wall0 = time.monotonic()
    play_start = lst.now()
    last_clock = None
    clock_at = 0.0
    clock_again = 0
    late_ns = int(args.late_join_s * 1e9)
    published = 0
    max_lag = 0.0
    for log_ns, topic, obj in schedule:
        due = wall0 + (log_ns - log0) * 1e-9 / args.rate
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:
            max_lag = max(max_lag, -delay)
            late_count += -delay > 0.02
        if not lst.join_costmap.is_set() and log_ns - log0 >= late_ns:
            lst.join_costmap.set()
        if last_clock is None or log_ns > last_clock:
            clock_at = time.monotonic()
            clock.write(Clock(clock=ns_to_time(log_ns)))
            last_clock = log_ns
        elif time.monotonic() - clock_at > 0.001:
            # this tick's /clock went out over 1 ms ago (the peer was preempted): again, so
            # that the node's time for the message stays the tick's
            clock_at = time.monotonic()
            clock.write(Clock(clock=ns_to_time(log_ns)))
            clock_again += 1
        if stall_ns is not None and topic == args.stall_topic and log_ns - log0 >= stall_ns:
            # --stall-at-s: one late message after its /clock (what a busy player does)
            time.sleep(args.stall_ms * 1e-3)
            stall_ns = None
        writers[topic].write(obj)
        if topic not in CAMERA_TOPICS:
            # how long after its tick's /clock this message went out (an image's time is
            # its stamp)
            gaps.append(time.monotonic() - clock_at)
        published += 1
    play_end = lst.now()
    print(f"ros_peer: published {published} messages in {play_end - play_start:.1f} s "
          f"(max lag behind the log's pace {max_lag * 1000:.0f} ms, {late_count} over 20 ms; "
          f"non-image messages written at most {max(gaps) * 1000:.1f} ms after their /clock, {sum(g > 0.005 for g in gaps)} over 5 ms; /clock sent again {clock_again} times)",
          file=sys.stderr)
    # keep listening: the last frames' predictions, a full costmap after the last update
    time.sleep(args.tail_s)
    lst.close()

    if args.dump:
        dump(args.dump, lst)
    rep = Report()
    rep.note(f"play {play_end - play_start:.1f} s for {(messages[-1][0] - log0) * 1e-9:.1f} s of log, "
             f"max lag {max_lag * 1000:.0f} ms ({late_count} messages over 20 ms late); QoS {'sensor-data best effort' if args.sensor_qos else 'reliable volatile keep-last 10'}")
    check_predictions(rep, lst, frames, args.min_frames_pct, by_stamp=True)
    last = check_late_costmap(rep, lst)
    if last is not None:
        check_costmap_shape(rep, last)
        r = nearest(ref, last.stamp_ns)
        dt = (last.stamp_ns - r.stamp_ns) * 1e-9
        rep.check(dt == 0, f"last costmap stamp {last.stamp_ns} has a reference costmap "
                  f"(nearest is {dt * 1000:+.1f} ms away)")
        rep.check((last.width, last.height) == (r.width, r.height),
                  f"last costmap size {last.width}x{last.height} == reference {r.width}x{r.height}")
        same_origin = np.allclose(last.origin, r.origin, atol=1e-6)
        rep.check(same_origin, f"last costmap origin {fmt_origin(last.origin)} == reference {fmt_origin(r.origin)}")
        c = compare_grids(last, r)
        rep.check(c["within2_pct"] >= args.min_cells_pct,
                  f"last costmap cells within +-2 of the reference {c['within2_pct']:.2f} % (>= {args.min_cells_pct} %); "
                  f"exact {c['exact_pct']:.2f} %, max |diff| {c['max_abs']}")
        rep.check(c["unknown_diff_pct"] <= args.max_unknown_diff_pct,
                  f"last costmap unknown cells differ in {c['unknown_diff_pct']:.2f} % of cells "
                  f"(<= {args.max_unknown_diff_pct} %); unknown {c['unknown_pct']:.1f} % vs reference {c['ref_unknown_pct']:.1f} %")
        # every full map received, against the reference at its stamp
        allc = []
        for g in lst.costmaps:
            rg = nearest(ref, g.stamp_ns)
            if rg.stamp_ns == g.stamp_ns and g.data.size == rg.data.size:
                allc.append((compare_grids(g, rg), np.allclose(g.origin, rg.origin, atol=1e-6)))
        if allc:
            rep.note(f"all {len(allc)}/{len(lst.costmaps)} full maps with a same-stamp reference: within +-2 "
                     f"min {min(a['within2_pct'] for a, _ in allc):.2f} %, exact min "
                     f"{min(a['exact_pct'] for a, _ in allc):.2f} %, unknown diff max "
                     f"{max(a['unknown_diff_pct'] for a, _ in allc):.2f} %, origins equal "
                     f"{sum(o for _, o in allc)}/{len(allc)}")
        check_updates(rep, lst, ref)
    check_other_outputs(rep, lst, last, len(frames))
    check_diagnostics(rep, lst, (play_start + 2.0, play_end))
    return rep.finish(f"play {args.drive} on ROS_DOMAIN_ID {args.domain}")


def shifted_overlap(a: Grid, ref: Grid) -> Grid | None:
    """`a`'s cells over the part of the plane `ref` covers too, as a grid of `ref`'s shape
    (unknown elsewhere) when the two windows differ by whole cells; None otherwise."""
    res = ref.resolution
    dx = (a.origin[0] - ref.origin[0]) / res
    dy = (a.origin[1] - ref.origin[1]) / res
    if abs(dx - round(dx)) > 1e-3 or abs(dy - round(dy)) > 1e-3 or a.origin[3:] != ref.origin[3:]:
        return None
    dx, dy = int(round(dx)), int(round(dy))
    src = a.data.reshape(a.height, a.width)
    out = np.full((ref.height, ref.width), -1, dtype=np.int8)
    # cell (i, j) of `a` is cell (i + dy, j + dx) of `ref`
    y0, y1 = max(0, dy), min(ref.height, a.height + dy)
    x0, x1 = max(0, dx), min(ref.width, a.width + dx)
    if y0 < y1 and x0 < x1:
        out[y0:y1, x0:x1] = src[y0 - dy:y1 - dy, x0 - dx:x1 - dx]
    return Grid(ref.stamp_ns, a.frame_id, res, ref.width, ref.height, ref.origin, out.reshape(-1))


def check_updates(rep: Report, lst: Listener, ref: dict[int, Grid]) -> None:
    """The costmap rebuilt from the full maps and /terramem/costmap_updates (as nav2's
    costmap subscriber does), against the reference at each update's stamp; where the
    reference's window had moved and the node's had not, on the cells both cover."""
    # in stamp order (a full map and an update taken in one poll of the two readers share
    # a reception time); at one stamp the full map first
    events = [(g.stamp_ns, 0, g) for g in lst.costmaps] + [(stamp_ns(u.header.stamp), 1, u) for _, u in lst.updates]
    events.sort(key=lambda e: (e[0], e[1]))
    cur = None
    stats, unapplied, no_ref, moved = [], 0, 0, 0
    for _, kind, e in events:
        if kind == 0:
            cur = e
            continue
        if cur is None:
            unapplied += 1
            continue
        s = stamp_ns(e.header.stamp)
        data = apply_update(cur.data, cur.width, e)
        if data is None:
            unapplied += 1
            continue
        cur = Grid(s, cur.frame_id, cur.resolution, cur.width, cur.height, cur.origin, data, 0.0)
        r = ref.get(s)
        if r is None:
            no_ref += 1
            continue
        if cur.origin != r.origin or cur.data.size != r.data.size:
            moved += 1
            c = shifted_overlap(cur, r)
            if c is None:
                continue
            cmp = compare_grids(c, r)
            # the strip the reference's window newly covers is unknown to the node's
            cmp["unknown_diff_pct"] = None
            stats.append(cmp)
        else:
            stats.append(compare_grids(cur, r))
    if not lst.updates:
        rep.note("no /terramem/costmap_updates received")
        return
    if stats:
        ud = [s["unknown_diff_pct"] for s in stats if s["unknown_diff_pct"] is not None]
        rep.note(f"costmap rebuilt from {len(lst.updates)} updates: {len(stats)} compared, within +-2 min "
                 f"{min(s['within2_pct'] for s in stats):.2f} % / median "
                 f"{float(np.median([s['within2_pct'] for s in stats])):.2f} %, unknown diff max "
                 f"{max(ud) if ud else 0:.2f} %; {moved} at a stamp where the reference's window had "
                 f"moved and the node's not (compared on the overlap); not applicable {unapplied}, "
                 f"no same-stamp reference {no_ref}")
    else:
        rep.note(f"{len(lst.updates)} updates, none comparable (not applicable {unapplied}, no reference {no_ref})")


def dump(path: str, lst: Listener) -> None:
    import pickle
    with open(path, "wb") as f:
        pickle.dump({
            "predictions": lst.predictions,
            "costmaps": [g.__dict__ for g in lst.costmaps],
            "updates": [(tm, stamp_ns(u.header.stamp), u.header.frame_id, u.x, u.y, u.width, u.height,
                         np.asarray(u.data, dtype=np.int8)) for tm, u in lst.updates],
            "diagnostics": [(tm, stamp_ns(d.header.stamp),
                             [(s.level, s.name, s.message, [(kv.key, kv.value) for kv in s.values]) for s in d.status])
                            for tm, d in lst.diagnostics],
            "costmap_joined_s": lst.costmap_joined_s,
        }, f)


def fmt_origin(o) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in o[:3]) + ")"


def listen_mode(args) -> int:
    frames = camera_frames(args.drive)
    dp = DomainParticipant(args.domain)
    lst = Listener(dp)
    lst.start()
    t_first = None
    deadline = time.monotonic() + args.timeout_s
    # wait for the first prediction, join the costmap late, stop when predictions stop
    while time.monotonic() < deadline:
        time.sleep(0.1)
        with lst.lock:
            n = len(lst.predictions)
            last_at = lst.predictions[-1][0] if n else None
        if n and t_first is None:
            t_first = lst.now()
            print(f"ros_peer: first prediction at {t_first:.1f} s", file=sys.stderr)
        if t_first is not None and lst.now() - t_first >= args.late_join_s:
            lst.join_costmap.set()
        if last_at is not None and lst.costmap_joined_s is not None and lst.now() - last_at > args.quiet_s:
            break
    print(f"ros_peer: listened {lst.now():.1f} s", file=sys.stderr)
    time.sleep(0.5)
    lst.close()
    rep = Report()
    if t_first is None:
        rep.check(False, f"no prediction within {args.timeout_s} s")
    check_predictions(rep, lst, frames, args.min_frames_pct, by_stamp=False)
    if lst.predictions:
        stamps = [int(p.get("stamp_ns", 0)) for _, p in lst.predictions]
        wall = time.time_ns()
        rep.note(f"prediction stamps are wall times: last one {(wall - stamps[-1]) * 1e-9:.1f} s before now")
    last = check_late_costmap(rep, lst)
    if last is not None:
        check_costmap_shape(rep, last)
        if args.reference:
            ref = read_reference(args.reference)
            r = ref[max(ref)]
            c = compare_grids(last, r)
            rep.note(f"last costmap vs the reference's last: size {last.width}x{last.height} vs "
                     f"{r.width}x{r.height}, origin {fmt_origin(last.origin)} vs {fmt_origin(r.origin)}, "
                     f"within +-2 {c['within2_pct']:.2f} %, unknown diff {c['unknown_diff_pct']:.2f} %")
    window = None
    if t_first is not None and lst.predictions:
        # while the drive played: from 2 s after the first prediction to the last one
        window = (t_first + 2.0, lst.predictions[-1][0])
    check_diagnostics(rep, lst, window)
    return rep.finish(f"listen-only on ROS_DOMAIN_ID {args.domain}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--drive", required=True, help="the simulated drive (MCAP)")
    ap.add_argument("--reference", help="`terramem run --out` of the drive (MCAP); required to play")
    ap.add_argument("--listen-only", action="store_true", help="only listen (someone else plays)")
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")),
                    help="DDS domain (default: $ROS_DOMAIN_ID)")
    ap.add_argument("--late-join-s", type=float, default=5.0,
                    help="join /terramem/costmap this long after playing starts (listen-only: after the first prediction)")
    ap.add_argument("--rate", type=float, default=1.0, help="speed against the log's")
    ap.add_argument("--sensor-qos", action="store_true",
                    help="publish sensors best effort keep last 5 (rclcpp::SensorDataQoS)")
    ap.add_argument("--camera-latency-ms", type=float, default=0.0,
                    help="publish images (and camera_info) this long after their stamp, as a camera does")
    ap.add_argument("--stall-at-s", type=float, help="(a fault) once, this long into the drive, ...")
    ap.add_argument("--stall-ms", type=float, default=15.0, help="... wait this long between /clock and ...")
    ap.add_argument("--stall-topic", default="/imu/data", help="... the next message on this topic")
    ap.add_argument("--discovery-s", type=float, default=10.0, help="wait at most this long for the node's readers")
    ap.add_argument("--settle-s", type=float, default=0.5, help="wait this long after discovery before playing")
    ap.add_argument("--tail-s", type=float, default=3.0, help="keep listening this long after the last message")
    ap.add_argument("--timeout-s", type=float, default=90.0, help="listen-only: give up after this long")
    ap.add_argument("--quiet-s", type=float, default=3.0, help="listen-only: stop when no prediction came for this long")
    ap.add_argument("--dump", help="save what was received here (pickle), to study a failure")
    ap.add_argument("--min-frames-pct", type=float, default=99.0, help="frames with a prediction at least")
    ap.add_argument("--min-cells-pct", type=float, default=99.0,
                    help="last costmap: cells within +-2 of the reference at least (measured 99.86 to 99.95 %%)")
    ap.add_argument("--max-unknown-diff-pct", type=float, default=0.5,
                    help="last costmap: cells unknown in one only at most (measured 0.03 to 0.10 %%)")
    args = ap.parse_args()
    if not os.path.isfile(args.drive):
        ap.error(f"{args.drive}: no such file")
    if args.listen_only:
        return listen_mode(args)
    if not args.reference or not os.path.isfile(args.reference):
        ap.error("--reference run.mcap is required to play")
    return play_mode(args)


if __name__ == "__main__":
    sys.exit(main())
