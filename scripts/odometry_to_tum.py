#!/usr/bin/env python3
"""Dead reckoning as a TUM trajectory, for `magsim score --estimate DR.tum`.

Reads the tables `magsim export csv` writes (odometry.csv: base_link in odom;
poses.csv: base_link in map) and puts the odometry on the first true pose, reduced
to x, y and yaw (z from that pose), as the estimators are started: map_from_base(t)
= start * odom_from_base(0)^-1 * odom_from_base(t). The start is the exact first
pose, so this dead reckoning is given slightly more than an estimator, whose start
pose is noised (5 cm, 1 degree).

Usage: scripts/odometry_to_tum.py EXPORT_DIR OUT.tum
"""

import csv
import math
import sys


def rows(path):
    with open(path) as f:
        return [{k: float(v) if v not in ("", None) else None for k, v in r.items()}
                for r in csv.DictReader(f)]


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    folder, out = sys.argv[1], sys.argv[2]
    odo = rows(f"{folder}/odometry.csv")
    start = rows(f"{folder}/poses.csv")[0]
    x0, y0, w0 = start["x_m"], start["y_m"], start["yaw_rad"]
    z0 = start.get("z_m") or 0.0
    ox, oy, ow = odo[0]["x_m"], odo[0]["y_m"], odo[0]["yaw_rad"]
    with open(out, "w") as f:
        f.write("# dead reckoning: odometry on the first true pose\n")
        for r in odo:
            # The odometry's motion since its first sample, in that sample's frame.
            dx, dy = r["x_m"] - ox, r["y_m"] - oy
            c, s = math.cos(-ow), math.sin(-ow)
            lx, ly = c * dx - s * dy, s * dx + c * dy
            c, s = math.cos(w0), math.sin(w0)
            x, y = x0 + c * lx - s * ly, y0 + s * lx + c * ly
            yaw = w0 + r["yaw_rad"] - ow
            f.write(f"{r['t_s']:.9f} {x!r} {y!r} {z0!r} 0 0 {math.sin(yaw / 2)!r} {math.cos(yaw / 2)!r}\n")


if __name__ == "__main__":
    main()
