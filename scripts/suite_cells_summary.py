#!/usr/bin/env python3
"""Summarise `scripts/suite_cells.sh` output as the suite's tables (markdown).

    scripts/suite_cells.sh work > cells.txt
    scripts/suite_cells_summary.py cells.txt [more.txt ...]

Each input line is `world distortion seed K input ATE_m e_theta_uT
longest_over_1m_s field_error_uT [longest_tracking_over_1m_s]` (what
suite_cells.sh prints; files from before the last figure have eight). For each file it
prints, per input (raw, pcal), the runs, median and worst ATE, e_θ and e_B, and the
runs beyond 1 m for more than 5 s (the robustness issue's bounds), then per world
the medians of ATE, e_θ and e_B with the worst e_B and ATE. A `-` figure (no
calibration, e.g. PF) is left out of its median. Worlds are named by their folder's
first two dash-separated words (`plant-s104`). The per-input table is
`lab::suite::tables`' summary (which `compare --suite` prints from its own rows),
with the same lost criterion (`lab::suite::STAYED_LOST_S`), for the lines of a
re-run that has no rows.
"""

import statistics
import sys

LOST_S = 5.0  # lab::suite::STAYED_LOST_S


def figure(text):
    return None if text == "-" else float(text)


def load(path):
    rows = []
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, 1):
            words = line.split()
            if not words:
                continue
            if len(words) not in (9, 10) or words[2] != "seed":
                sys.exit(f"{path}:{number}: not a suite_cells.sh line: {line.strip()}")
            try:
                ate, e_theta, over, e_b = (figure(w) for w in words[5:9])
                unnoticed = figure(words[9]) if len(words) == 10 else None
            except ValueError:
                sys.exit(f"{path}:{number}: a figure is not a number: {line.strip()}")
            rows.append(
                {
                    "world": "-".join(words[0].split("-")[:2]),
                    "input": words[4].rstrip(":"),
                    "ate": ate,
                    "e_theta": e_theta,
                    "over": over,
                    "e_b": e_b,
                    "unnoticed": unnoticed,
                }
            )
    if not rows:
        sys.exit(f"{path}: no suite_cells.sh lines")
    return rows


def stats(values):
    values = [v for v in values if v is not None]
    if not values:
        return "—", "—"
    return f"{statistics.median(values):.3f}", f"{max(values):.3f}"


def summary(path, rows):
    print(f"## {path}\n")
    print("| input | runs | median ATE | worst ATE | median e_θ | worst e_θ | median e_B "
          "| worst e_B | runs > 1 m for > 5 s | of them saying tracking |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for inp in sorted({r["input"] for r in rows}, key=lambda i: (i != "raw", i)):
        cells = [r for r in rows if r["input"] == inp]
        ate, e_theta, e_b = (stats([r[k] for r in cells]) for k in ("ate", "e_theta", "e_b"))
        lost = sum(1 for r in cells if r["over"] is not None and r["over"] > LOST_S)
        states = [r["unnoticed"] for r in cells if r["unnoticed"] is not None]
        unnoticed = sum(1 for s in states if s > LOST_S) if states else "—"
        print(f"| {inp} | {len(cells)} | {ate[0]} m | {ate[1]} m | {e_theta[0]} µT "
              f"| {e_theta[1]} µT | {e_b[0]} µT | {e_b[1]} µT | {lost} | {unnoticed} |")
    print("\n| world | runs | median ATE | median e_θ | median e_B (worst) | worst ATE |")
    print("| --- | --- | --- | --- | --- | --- |")
    for world in sorted({r["world"] for r in rows}):
        cells = [r for r in rows if r["world"] == world]
        ate, e_theta, e_b = (stats([r[k] for r in cells]) for k in ("ate", "e_theta", "e_b"))
        print(f"| {world} | {len(cells)} | {ate[0]} m | {e_theta[0]} µT | {e_b[0]} µT ({e_b[1]}) | {ate[1]} m |")
    print()


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for path in sys.argv[1:]:
        try:
            rows = load(path)
        except OSError as e:
            sys.exit(f"{path}: {e.strerror}")
        summary(path, rows)


if __name__ == "__main__":
    main()
