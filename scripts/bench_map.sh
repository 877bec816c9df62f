#!/usr/bin/env bash
# The warehouse survey's map, timed (the maps issue's "≤ 5 s on 2 cores"): the
# README's survey (`generate --route survey --distortion identity --seed 11`,
# made once into DIR), then `magsim map` with no held-out lines (one map, as the
# estimators use it) RUNS times; prints each run's wall and CPU time and peak
# memory, and the map's own time as `magsim map` reports it.
#
#   scripts/bench_map.sh [DIR] [--binary PATH] [--runs N] [-- MAP_ARGS...]
#   e.g. scripts/bench_map.sh /tmp/bench -- --model se
set -euo pipefail
dir=/tmp/magsim-bench-map
case ${1:-} in --* | "") ;; *) dir=$1; shift ;; esac
bin=magsim
runs=3
while [ $# -gt 0 ]; do
  case $1 in
    --binary) bin=$2; shift 2 ;;
    --runs) runs=$2; shift 2 ;;
    --) shift; break ;;
    *) echo "bench_map.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
[ -x /usr/bin/time ] || { echo "bench_map.sh: needs /usr/bin/time (apt-get install time)" >&2; exit 2; }
mkdir -p "$dir"
survey=$dir/survey.mcap
if [ ! -f "$survey" ]; then
  "$bin" generate --route survey --distortion identity --seed 11 --quiet --out "$survey.part"
  mv "$survey.part" "$survey"
fi
for k in $(seq "$runs"); do
  /usr/bin/time -f "run $k: %e s wall, %U + %S s CPU, %M KB peak" \
    "$bin" map --survey "$survey" --holdout-lines 0 "$@" --out "$dir/map.mcap" 2>&1 |
    grep -E "^run |^model " | sed 's/^model /  map: model /'
done
