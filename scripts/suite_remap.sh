#!/usr/bin/env bash
# Remake the maps and p-cals of the cells a `magsim compare --suite --work-dir DIR`
# left behind, into OUT (each world's map.mcap from its survey, each cell's
# pcal.toml from its calibration drive on that map; the run logs linked, not
# copied), so that `scripts/suite_cells.sh OUT` scores an estimator on another
# map: another realisation of the survey's LiDAR-like pose noise (`--map-seed`),
# or a map change (`--binary`). One realisation is one draw: RoSLAC's suite
# figures moved by more between map seeds 0 and 1 than most map changes do
# (README "The suite's map is one draw"), so compare a map change over seeds.
#
#   scripts/suite_remap.sh DIR OUT [--binary PATH] [--map-seed S] [-- MAP_ARGS...]
#   e.g. scripts/suite_remap.sh work work-seed1 --map-seed 1 &&
#        scripts/suite_cells.sh work-seed1 --method roslac
set -euo pipefail
# shellcheck source=suite_cells_lib.sh
. "$(dirname "$0")/suite_cells_lib.sh"
dir=${1:?usage: suite_remap.sh DIR OUT [--binary PATH] [--map-seed S] [-- MAP_ARGS...]}
out=${2:?usage: suite_remap.sh DIR OUT [--binary PATH] [--map-seed S] [-- MAP_ARGS...]}
shift 2
bin=magsim
seed=0
while [ $# -gt 0 ]; do
  case $1 in
    --binary) bin=$2; shift 2 ;;
    --map-seed) seed=$2; shift 2 ;;
    --) shift; break ;;
    *) echo "suite_remap.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
for world in "$dir"/*/; do
  [ -f "$world/survey.mcap" ] || continue
  target="$out/$(basename "$world")"
  mkdir -p "$target"
  "$bin" map --survey "$world/survey.mcap" --seed "$seed" "$@" --out "$target/map.mcap" \
    < /dev/null > "$target/map.log" 2>&1 || { echo "$world: map failed: $(tail -1 "$target/map.log")" >&2; continue; }
  while IFS=$'\t' read -r cell cseed _; do
    rel=${cell#"$world"}
    mkdir -p "$target/$rel"
    ln -sf "$(realpath "$cell/run.mcap")" "$target/$rel/run.mcap"
    [ -f "$cell/calibration.mcap" ] || continue
    # The cell's seed, as `compare --suite` calibrates it (`Recipe::seed_run`).
    if "$bin" calibrate --log "$cell/calibration.mcap" --map "$target/map.mcap" --seed "$cseed" \
      --out "$target/$rel/pcal.toml" < /dev/null > /dev/null 2> "$target/$rel/pcal.err"; then
      rm -f "$target/$rel/pcal.err"
    else
      echo "$cell: calibrate failed: $(tail -1 "$target/$rel/pcal.err")" >&2
    fi
  done < <(suite_world_cells "$world")
done
