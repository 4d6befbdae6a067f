#!/bin/bash
# A/B timing of two granmix binaries at the same time, one per core (`taskset`), the cores
# swapped each round: both see the same phase of a shared machine, whose speed drifts by tens
# of percent within minutes. Prints, per round, new/old of every state's median collisions
# per second (and both figures).
#
#   scripts/ab_at_once.sh OLD NEW ROUNDS bench-args...
#   scripts/ab_at_once.sh /tmp/gm_old target/release/granmix 4 --sizes 1000000 --case binary --warmup 1 --collisions 3 --repeat 3
#
# OLD and NEW are split into words, so either may carry environment settings for a scratch
# switch ("env GM_X=1 /tmp/gm"). The same binary against itself, without a switch, measured
# 0.94–1.03 at N = 10⁶ on CPU B (docs/PERFORMANCE.md, twenty-eighth session): a change must
# beat that spread over several rounds. Needs python3 and taskset, and two cores.
# The JSON of each run is left in ${AB_DIR:-/tmp}/ab_once_{old,new}_ROUND.json.
set -euo pipefail
if [ $# -lt 3 ]; then
  sed -n '2,14p' "$0" >&2
  exit 2
fi
read -r -a old <<< "$1"
read -r -a new <<< "$2"
rounds=$3
shift 3
dir=${AB_DIR:-/tmp}
for r in $(seq 1 "$rounds"); do
  if [ $((r % 2)) -eq 1 ]; then co=0 cn=1; else co=1 cn=0; fi
  taskset -c "$co" "${old[@]}" bench "$@" --json > "$dir/ab_once_old_$r.json" &
  po=$!
  taskset -c "$cn" "${new[@]}" bench "$@" --json > "$dir/ab_once_new_$r.json" &
  pn=$!
  wait "$po"
  wait "$pn"
  python3 - "$dir/ab_once_old_$r.json" "$dir/ab_once_new_$r.json" "$r" "$co" <<'PY'
import json, sys
old = json.load(open(sys.argv[1]))["results"]
new = json.load(open(sys.argv[2]))["results"]
cells = []
for a, b in zip(old, new):
    ratio = b["collisions_per_second"] / a["collisions_per_second"]
    cells.append(
        f"{a['case']} N={a['n']}: {ratio:.3f} "
        f"({a['collisions_per_second']:.3e} -> {b['collisions_per_second']:.3e})"
    )
print(f"round {sys.argv[3]} (old on core {sys.argv[4]}): " + "; ".join(cells))
PY
done
