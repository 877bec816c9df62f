#!/usr/bin/env bash
# The realism ablation (README "Ablation"): RoSLAC, PF and RBPF on the warehouse with
# each realism effect on alone and all together.
#
#   scripts/ablation.sh WORKDIR [SEEDS...]      (default seeds: 1 2)
#   METHODS="roslac rbpf" MAGSIM=path/to/magsim scripts/ablation.sh ...
#
# The map is the default model's (`map --survey`) from the README's survey
# (`generate --route survey --distortion identity --seed 11`, the ideal readout of a
# calibrated mapping robot in the building as surveyed). Each run is 180 s of the
# aisles route with default distortions; `estimate --method M --seed S` (start-pose
# noise of the run's seed) and `score --json`. Prints one TSV row per effect, seed and
# method: effect, seed, method, ATE m, e_θ µT (empty for PF, which does not
# calibrate), the longest stretch with an error above 1 m (s). Finished rows are kept in WORKDIR/rows.tsv, so an
# interrupted sweep resumes.
set -euo pipefail
work=${1:?usage: scripts/ablation.sh WORKDIR [SEEDS...]}
shift
seeds=("$@")
if [ ${#seeds[@]} -eq 0 ]; then seeds=(1 2); fi
root=$(cd "$(dirname "$0")/.." && pwd)
magsim=${MAGSIM:-$root/target/release/magsim}
mkdir -p "$work"
rows=$work/rows.tsv
touch "$rows"

if [ ! -f "$work/map.mcap" ]; then
    "$magsim" generate --quiet --route survey --distortion identity --seed 11 \
        --out "$work/survey.mcap"
    "$magsim" map --survey "$work/survey.mcap" --out "$work/map.mcap" >/dev/null
fi

# effect name, then the generate flags that turn it on.
effects=(
    "none|"
    "rm3100|--sensor-model rm3100"
    "mmc5983ma|--sensor-model mmc5983ma"
    "lis3mdl|--sensor-model lis3mdl"
    "bmm150|--sensor-model bmm150"
    "lis3mdl-warming|--sensor-model $root/worlds/sensors/lis3mdl-warming.toml"
    "robot-field|--robot-field $root/robots/scout_mini.field.toml"
    "busy-floor-world|--world $root/worlds/warehouse-busy.toml"
    "changes|--world $root/worlds/warehouse-changed.toml"
    "busy-floor-profile|--profile $root/worlds/profiles/busy-floor.toml"
    "everything|--profile $root/worlds/profiles/everything.toml"
)

for entry in "${effects[@]}"; do
    effect=${entry%%|*}
    flags=${entry#*|}
    for seed in "${seeds[@]}"; do
        run=$work/$effect-$seed.mcap
        if [ ! -f "$run" ]; then
            # shellcheck disable=SC2086 # the flags are words
            "$magsim" generate --quiet --seed "$seed" --duration 180 $flags --out "$run"
        fi
        for method in ${METHODS:-roslac pf rbpf}; do
            if grep -q "^$effect	$seed	$method	" "$rows"; then
                continue
            fi
            est=$work/$effect-$seed-$method.mcap
            "$magsim" estimate --log "$run" --map "$work/map.mcap" --method "$method" \
                --seed "$seed" --out "$est" >/dev/null 2>&1
            "$magsim" score --log "$run" --estimate "$est" --json |
                python3 -c '
import json, sys
s = json.load(sys.stdin)
e = s.get("calib_error_ut")
print("\t".join([sys.argv[1], sys.argv[2], sys.argv[3], "%.3f" % s["ate_m"],
                 "" if e is None else "%.2f" % e, "%.1f" % s["longest_over_1m_s"]]))
' "$effect" "$seed" "$method" >>"$rows"
            rm -f "$est"
        done
    done
done
cat "$rows"
