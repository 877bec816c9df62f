"""Decode a `magsim demo` report's view.mcap and an estimate log with the Python
`mcap` + `mcap-ros2-support` packages (what Foxglove's ROS 2 decoding follows), and
check the fields the Foxglove layout plots.

Usage: check_view.py VIEW.mcap ESTIMATE.mcap
"""

import math
import sys
from collections import Counter

from mcap_ros2.reader import read_ros2_messages


def main(view, estimate):
    counts = Counter()
    for m in read_ros2_messages(view):
        topic, msg = m.channel.topic, m.ros_msg
        counts[topic] += 1
        if topic == "/map/field":
            info = msg.info
            assert len(msg.data) == info.width * info.height, "grid size"
            assert all(0 <= v <= 100 for v in msg.data), "grid values 0-100"
            assert info.resolution > 0 and msg.header.frame_id == "map"
        elif topic == "/score/error":
            assert math.isfinite(msg.roslac_m) and msg.roslac_m >= 0
        elif topic.endswith("/path"):
            assert all(p.header.frame_id == "map" for p in msg.poses)
        elif topic == "/estimate/roslac/diagnostics":
            assert len(msg.gradient_ut_per_m) == 2 and isinstance(msg.degenerate, bool)
    needed = [
        "/map/field", "/ground_truth/pose", "/ground_truth/path", "/tf", "/tf_static",
        "/score/error", "/estimate/roslac/diagnostics",
    ] + [f"/estimate/{m}/{k}" for m in ("roslac", "rbpf", "pf") for k in ("pose", "path")]
    missing = [t for t in needed if counts[t] == 0]
    assert not missing, f"missing topics: {missing}"
    flags = Counter()
    for m in read_ros2_messages(estimate, topics=["/estimate/diagnostics"]):
        d = m.ros_msg
        assert len(d.weakest_direction) == 2 and len(d.information_per_m2) == 2
        flags[d.degenerate] += 1
    assert sum(flags.values()) > 0, "diagnostics present"
    print(f"decoded view: {sum(counts.values())} messages on {len(counts)} topics; "
          f"estimate diagnostics: {sum(flags.values())} frames, {flags[True]} degenerate")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
