#!/usr/bin/env bash
# Re-run one method over the cells a `magsim compare --suite --work-dir DIR` left
# behind (each world's map.mcap, each cell's run.mcap and pcal.toml: seed 1's in the
# distortion's folder, seed k's in its seed-k/), on raw and p-cal input, with the
# cell's seed as start-pose noise, as the suite has; print one line per cell:
#   world distortion seed K input ATE_m e_theta_uT longest_over_1m_s field_error_uT
#   longest_tracking_over_1m_s (the longest stretch beyond 1 m the method called
#   `tracking`; - for a method without states)
# (`scripts/suite_cells_summary.py FILE` turns them into the suite's tables).
# For comparing an estimator change on the suite in a minute instead of re-making
# the suite's logs and maps.
#
#   scripts/suite_cells.sh DIR [--binary PATH] [--method roslac|pf|rbpf] [-- ESTIMATE_ARGS...]
#   e.g. scripts/suite_cells.sh work --method roslac -- --roslac-config phys.toml
set -euo pipefail
dir=${1:?usage: suite_cells.sh DIR [--binary PATH] [--method M] [-- ESTIMATE_ARGS...]}
shift
bin=magsim
method=roslac
while [ $# -gt 0 ]; do
  case $1 in
    --binary) bin=$2; shift 2 ;;
    --method) method=$2; shift 2 ;;
    --) shift; break ;;
    *) echo "suite_cells.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
# shellcheck source=suite_cells_lib.sh
. "$(dirname "$0")/suite_cells_lib.sh"
est=$(mktemp --suffix=.mcap)
trap 'rm -f "$est" "$est.err"' EXIT
for world in "$dir"/*/; do
  [ -f "$world/map.mcap" ] || continue
  while IFS=$'\t' read -r cell seed distortion; do
    for input in raw pcal; do
      pre=(--seed "$seed")
      [ $input = pcal ] && pre+=(--precalibration "$cell/pcal.toml")
      label="$(basename "$world") $distortion seed $seed $input"
      if ! "$bin" estimate --method "$method" --log "$cell/run.mcap" --map "$world/map.mcap" \
        "${pre[@]}" "$@" --out "$est" </dev/null >/dev/null 2>"$est.err"; then
        echo "$label: estimate failed: $(tail -1 "$est.err")" >&2
        continue
      fi
      "$bin" score --log "$cell/run.mcap" --estimate "$est" --json |
        python3 -c "import json, sys; d = json.load(sys.stdin); e = d['calib_error_ut']
f = d.get('calib_field_error_ut')
i = d.get('integrity')
print('$label', round(d['ate_m'], 4),
      '-' if e is None else round(e, 3), d['longest_over_1m_s'],
      '-' if f is None else round(f, 3),
      '-' if i is None else round(i['longest_tracking_over_1m_s'], 2))"
    done
  done < <(suite_world_cells "$world")
done
