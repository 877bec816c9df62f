#!/usr/bin/env python3
"""Convert sequences of the AaltoML magnetic-data set into `magsim import csv` tables.

The data set (https://github.com/AaltoML/magnetic-data, Solin et al., IEEE T-RO
34(4) 2018; third-party, not part of magsim: cite the paper if you use it) has, per
sensor and sequence N, three headerless CSV files with one row per sample (50 Hz for
the Invensense MPU-9150):

  N-time.csv  t (s since the start of the trial)
  N-loc.csv   x, y (m): the sensor's 2-D location from a Vicon system
  N-mag.csv   bx, by, bz (uT): calibrated, and already rotated into the world frame
              ("the robot orientation changes have been corrected for")

This writes, into --out-dir:

  readings.csv  t_s,sensor,bx_ut,by_ut,bz_ut   (sensor 0)
  poses.csv     t_s,x_m,y_m,yaw_rad
  sensors.toml  one sensor at base_link's origin raised 0.2 m, field_frame = "map",
                calibrated = true

The data has no orientation. The yaw written is the direction of motion (the robot
is a differential-drive DiddyBorg driven forward): the heading of the displacement
over +-5 samples (0.1 s each side), held where the sensor moved less than 1 cm in that
window (turning on the spot, standing). With field_frame = "map" the importer turns
each reading into the sensor frame with this yaw, and an estimator turns it back
with its own estimate, so the readings are consistent whatever the yaw's error; the
yaw matters for odometry (--synthetic-odometry integrates it) and for the score of
heading. The 0.2 m height is the data set's ~20 cm Styrofoam mount and puts the
readings on the middle layer of `magsim map` (0.1, 0.2, 0.3 m).

Several sequences (e.g. 1,2,3,4 for a survey) are joined in order, each shifted to
start 1 s after the previous one ends, so time always increases.

Usage:
  scripts/aalto_to_csv.py --data REPO --sequences 1,2,3,4 --out-dir survey/
  scripts/aalto_to_csv.py --data REPO --sequences 5 --out-dir run/

REPO is a clone (with data/<sensor>/...) or a bare git repository (read with
`git show HEAD:...`).
"""

import argparse
import math
import os
import subprocess
import sys

HALF_WINDOW = 5
MIN_DISPLACEMENT_M = 0.01
GAP_S = 1.0
SENSOR_HEIGHT_M = 0.2


def read_table(repo, sensor, seq, kind):
    rel = f"data/{sensor}/{seq}-{kind}.csv"
    path = os.path.join(repo, rel)
    if os.path.exists(path):
        with open(path) as f:
            text = f.read()
    else:
        try:
            text = subprocess.run(
                ["git", "-C", repo, "show", f"HEAD:{rel}"],
                check=True, capture_output=True, text=True).stdout
        except (subprocess.CalledProcessError, FileNotFoundError) as e:
            sys.exit(f"aalto_to_csv: cannot read {rel} from {repo}: {e}")
    rows = []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            rows.append([float(v) for v in line.split(",")])
        except ValueError:
            sys.exit(f"aalto_to_csv: {rel}:{n}: not numbers: {line!r}")
    return rows


def headings(xy):
    """Direction of motion per sample (see the module doc)."""
    n = len(xy)
    yaw = [None] * n
    for i in range(n):
        a, b = xy[max(0, i - HALF_WINDOW)], xy[min(n - 1, i + HALF_WINDOW)]
        dx, dy = b[0] - a[0], b[1] - a[1]
        if math.hypot(dx, dy) >= MIN_DISPLACEMENT_M:
            yaw[i] = math.atan2(dy, dx)
    first = next((y for y in yaw if y is not None), 0.0)
    last = first
    for i in range(n):
        if yaw[i] is None:
            yaw[i] = last
        last = yaw[i]
    # Unwrapped is not needed: the importer takes any angle.
    return yaw


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, help="the magnetic-data repository")
    p.add_argument("--sensor", default="invensense")
    p.add_argument("--sequences", required=True, help="e.g. 1,2,3,4")
    p.add_argument("--out-dir", required=True)
    args = p.parse_args()
    seqs = [s.strip() for s in args.sequences.split(",") if s.strip()]
    os.makedirs(args.out_dir, exist_ok=True)
    readings, poses = [], []
    offset, end = 0.0, None
    for seq in seqs:
        t = [r[0] for r in read_table(args.data, args.sensor, seq, "time")]
        loc = read_table(args.data, args.sensor, seq, "loc")
        mag = read_table(args.data, args.sensor, seq, "mag")
        if not (len(t) == len(loc) == len(mag)):
            sys.exit(f"aalto_to_csv: sequence {seq}: {len(t)} times, {len(loc)} locations, {len(mag)} readings")
        if end is not None:
            offset = end + GAP_S - t[0]
        yaw = headings(loc)
        for ti, (x, y), b, w in zip(t, loc, mag, yaw):
            ts = ti + offset
            readings.append(f"{ts:.6f},0,{b[0]!r},{b[1]!r},{b[2]!r}")
            poses.append(f"{ts:.6f},{x!r},{y!r},{w!r}")
        end = t[-1] + offset
    with open(os.path.join(args.out_dir, "readings.csv"), "w") as f:
        f.write("t_s,sensor,bx_ut,by_ut,bz_ut\n" + "\n".join(readings) + "\n")
    with open(os.path.join(args.out_dir, "poses.csv"), "w") as f:
        f.write("t_s,x_m,y_m,yaw_rad\n" + "\n".join(poses) + "\n")
    with open(os.path.join(args.out_dir, "sensors.toml"), "w") as f:
        f.write(
            f"# AaltoML magnetic-data, {args.sensor}, sequences {','.join(seqs)}\n"
            "[[sensor]]\n"
            f"frame_id = \"{args.sensor}\"\n"
            f"translation_m = [0.0, 0.0, {SENSOR_HEIGHT_M}]\n"
            "rpy_rad = [0.0, 0.0, 0.0]\n"
            "field_frame = \"map\"\n"
            "calibrated = true\n")
    print(f"wrote {args.out_dir}: {len(readings)} readings, sequences {','.join(seqs)}")


if __name__ == "__main__":
    main()
