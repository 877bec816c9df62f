# Sourced by the suite_*.sh scripts: the cells of one world folder a
# `magsim compare --suite --work-dir DIR` left (those with a run.mcap), one line
# each, tab-separated: the cell's folder, its seed, its distortion. Seed 1's cell
# is the distortion's folder, seed k's its seed-k/ (`lab::suite`'s `cell_dir`).
suite_world_cells() {
  local world=$1 cell seed
  for cell in "$world"*/ "$world"*/seed-*/; do
    [ -f "$cell/run.mcap" ] || continue
    case $(basename "$cell") in
      seed-*) seed=${cell%/}; seed=${seed##*seed-}
        printf '%s\t%s\t%s\n' "$cell" "$seed" "$(basename "$(dirname "$cell")")" ;;
      *) printf '%s\t1\t%s\n' "$cell" "$(basename "$cell")" ;;
    esac
  done
}
