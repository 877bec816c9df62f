"""Check a magsim log with software nobody at magsim wrote.

1. The `mcap` reader and `mcap-ros2-support` decoder decode every message of every
   topic, and the counts match the log's own statistics.
2. `magpylib` recomputes the true field at the logged sensor poses from the sources
   `magsim sources` printed; it must agree with /truth/mag/<i> to the generator's
   documented bound (sim/src/field.rs: 1e-10 T and 2e-6 of the field).

usage: check_log.py LOG.mcap SOURCES.json [--every N]
"""
import json
import sys

import magpylib as magpy
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

BOUND_T = 1e-10
BOUND_REL = 2e-6


def quat_matrix(x, y, z, w):
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def main():
    log_path, sources_path = sys.argv[1], sys.argv[2]
    every = int(sys.argv[sys.argv.index("--every") + 1]) if "--every" in sys.argv else 100

    counts, poses, truth, extrinsics = {}, {}, {}, {}
    with open(log_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        stats = reader.get_summary().statistics
        channels = reader.get_summary().channels
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr", channel.topic
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            topic = channel.topic
            if topic == "/ground_truth/pose":
                p, q = decoded.pose.position, decoded.pose.orientation
                poses[message.log_time] = (np.array([p.x, p.y, p.z]), quat_matrix(q.x, q.y, q.z, q.w))
            elif topic.startswith("/truth/mag/"):
                b = decoded.magnetic_field
                truth[(int(topic.rsplit("/", 1)[1]), message.log_time)] = np.array([b.x, b.y, b.z])
            elif topic == "/tf_static":
                for t in decoded.transforms:
                    tr, q = t.transform.translation, t.transform.rotation
                    extrinsics[int(t.child_frame_id.split("_")[1])] = (np.array([tr.x, tr.y, tr.z]), quat_matrix(q.x, q.y, q.z, q.w))
    expected = {channels[cid].topic: n for cid, n in stats.channel_message_counts.items()}
    assert counts == expected, (counts, expected)
    total = sum(counts.values())
    print(f"decoded all {total} messages on {len(counts)} topics with mcap-ros2-support")

    with open(sources_path) as f:
        sources = json.load(f)
    earth = np.array(sources["earth_field"])
    positions = np.array([d["position"] for d in sources["dipoles"]])
    moments = np.array([d["moment"] for d in sources["dipoles"]])

    times = sorted(poses)[::every]
    worst_abs, worst_rel, checked = 0.0, 0.0, 0
    for t in times:
        p_base, r_base = poses[t]
        for i, (p_ext, r_ext) in sorted(extrinsics.items()):
            r_sensor = r_base @ r_ext
            p_sensor = p_base + r_base @ p_ext
            b_map = earth + magpy.func.dipole_field(
                "B", observers=p_sensor - positions, moments=moments
            ).sum(axis=0)
            b_sensor = r_sensor.T @ b_map
            logged = truth[(i, t)]
            err = np.linalg.norm(b_sensor - logged)
            worst_abs = max(worst_abs, err)
            worst_rel = max(worst_rel, err / np.linalg.norm(b_sensor))
            checked += 1
    print(f"magpylib {magpy.__version__}: {checked} sensor readings, {len(positions)} dipoles: "
          f"worst |ΔB| = {worst_abs:.3e} T, relative {worst_rel:.3e}")
    assert worst_abs < BOUND_T and worst_rel < BOUND_REL, (worst_abs, worst_rel)
    print("1 passed, 0 failed")


if __name__ == "__main__":
    main()
