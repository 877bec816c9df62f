"""Check a magsim log's /truth/disturbance/<i> with software nobody at magsim wrote.

The movers and the mains field of the world file are re-implemented here from their
documentation (sim/src/disturbance.rs): each mover parks at its route's start until
start_s, then drives the route there and back at speed_mps, a dipole of moment
k · B_earth + m_motor at height_m; the mains field is uniform,
A sin(2π f t + φ) along the normalised direction. magpylib computes the dipoles'
field at the logged sensor poses; it must agree with the log to 1e-12 T + 1e-9 of
the field.

usage: check_disturbance.py LOG.mcap WORLD.toml [--every N]
"""
import sys
import tomllib

import magpylib as magpy
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from check_log import quat_matrix

BOUND_T = 1e-12
BOUND_REL = 1e-9


def mover_position(m, t):
    route = np.array(m["route_m"], dtype=float)
    seg = np.linalg.norm(np.diff(route, axis=0), axis=1)
    length = seg.sum()
    s = max(0.0, t - m.get("start_s", 0.0)) * m["speed_mps"] % (2 * length)
    if s > length:
        s = 2 * length - s
    for a, b, l in zip(route[:-1], route[1:], seg):
        if s <= l:
            p = a + (b - a) * s / l
            return np.array([p[0], p[1], m["height_m"]])
        s -= l
    return np.array([route[-1][0], route[-1][1], m["height_m"]])


def main():
    log_path, world_path = sys.argv[1], sys.argv[2]
    every = int(sys.argv[sys.argv.index("--every") + 1]) if "--every" in sys.argv else 50
    with open(world_path, "rb") as f:
        world = tomllib.load(f)
    earth = np.array(world["earth"]["field_ut"], dtype=float)

    poses, logged, extrinsics = {}, {}, {}
    with open(log_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            topic = channel.topic
            if topic == "/ground_truth/pose":
                p, q = decoded.pose.position, decoded.pose.orientation
                poses[message.log_time] = (np.array([p.x, p.y, p.z]), quat_matrix(q.x, q.y, q.z, q.w))
            elif topic.startswith("/truth/disturbance/"):
                b = decoded.magnetic_field
                logged[(int(topic.rsplit("/", 1)[1]), message.log_time)] = np.array([b.x, b.y, b.z])
            elif topic == "/tf_static":
                for t in decoded.transforms:
                    tr, q = t.transform.translation, t.transform.rotation
                    extrinsics[int(t.child_frame_id.split("_")[1])] = (np.array([tr.x, tr.y, tr.z]), quat_matrix(q.x, q.y, q.z, q.w))
    assert logged, "no /truth/disturbance topics"

    stamps = sorted(poses)[::every]
    worst, checked = 0.0, 0
    for t_ns in stamps:
        t = t_ns * 1e-9
        p_base, r_base = poses[t_ns]
        dipoles = [
            magpy.misc.Dipole(
                moment=m.get("moment_per_field_am2_per_ut", 0.0) * earth + np.array(m.get("motor_moment_am2", [0.0] * 3)),
                position=mover_position(m, t),
            )
            for m in world.get("movers", [])
        ]
        for i, (t_ext, r_ext) in extrinsics.items():
            if (i, t_ns) not in logged:
                continue
            p = p_base + r_base @ t_ext
            r = r_base @ r_ext
            b_map = sum((d.getB(p) for d in dipoles), np.zeros(3))
            mains = world.get("mains")
            if mains:
                d = np.array(mains.get("direction", [0.0, 0.0, 1.0]), dtype=float)
                b_map = b_map + d / np.linalg.norm(d) * mains["amplitude_ut"] * 1e-6 * np.sin(
                    2 * np.pi * mains["frequency_hz"] * t + mains.get("phase_rad", 0.0))
            want = r.T @ b_map
            got = logged[(i, t_ns)]
            err = np.linalg.norm(got - want)
            assert err <= BOUND_T + BOUND_REL * np.linalg.norm(want), (i, t, got, want)
            worst = max(worst, err)
            checked += 1
    print(f"magpylib agrees with /truth/disturbance at {checked} sensor instants: worst {worst:.2e} T")


if __name__ == "__main__":
    main()
