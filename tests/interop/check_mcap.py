#!/usr/bin/env python3
"""Independent check: decode every message of an MCAP written by terramem with the
ROS 2 ecosystem's own Python readers (mcap + mcap-ros2-support), and compare with what
terramem says the file holds.

usage: check_mcap.py FILE.mcap [--expect-topics T1,T2,...] [--min-messages N]
"""
import sys
from collections import Counter

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main() -> int:
    args = sys.argv[1:]
    if not args:
        print(__doc__)
        return 2
    path = args[0]
    expect = []
    min_messages = 1
    if "--expect-topics" in args:
        expect = args[args.index("--expect-topics") + 1].split(",")
    if "--min-messages" in args:
        min_messages = int(args[args.index("--min-messages") + 1])
    counts = Counter()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        if header.profile != "ros2":
            print(f"FAIL: profile is {header.profile!r}, expected 'ros2'")
            return 1
        last = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            topic = channel.topic
            counts[topic] += 1
            if last.get(topic, -1) > message.log_time:
                print(f"FAIL: {topic} goes back in time at {message.log_time}")
                return 1
            last[topic] = message.log_time
            name = schema.name if schema else ""
            if name.endswith("CompressedImage"):
                assert decoded.format in ("jpeg", "png"), decoded.format
                assert len(decoded.data) > 100
                assert bytes(decoded.data[:2]) in (b"\xff\xd8", b"\x89P"), "not JPEG/PNG bytes"
            elif name.endswith("/Image"):
                assert len(decoded.data) == decoded.height * decoded.step
            elif name.endswith("JointState"):
                assert len(decoded.name) == len(decoded.velocity) == len(decoded.effort)
            elif name.endswith("Imu"):
                assert abs(decoded.linear_acceleration.z) < 100
            elif name.endswith("Odometry"):
                assert decoded.child_frame_id == "base_footprint"
            elif name.endswith("CameraInfo"):
                assert decoded.k[0] > 0 and decoded.width > 0
            elif name.endswith("TFMessage"):
                assert len(decoded.transforms) >= 1
            elif name.endswith("OccupancyGrid"):
                assert len(decoded.data) == decoded.info.width * decoded.info.height
        attachments = [a.name for a in reader.iter_attachments()]
    missing = [t for t in expect if counts[t] == 0]
    total = sum(counts.values())
    for topic, n in sorted(counts.items()):
        print(f"  {topic:40s} {n:8d}")
    print(f"  attachments: {attachments}")
    if missing:
        print(f"FAIL: topics missing: {missing}")
        return 1
    if total < min_messages:
        print(f"FAIL: only {total} messages")
        return 1
    print(f"OK: {total} messages decoded by mcap-ros2-support")
    return 0


if __name__ == "__main__":
    sys.exit(main())
