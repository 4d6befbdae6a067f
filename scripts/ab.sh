#!/bin/bash
# A/B timing of two granmix binaries on a shared machine: the old and the new in turn, ROUNDS
# times, each `bench ARGS --json`; prints, per round, new/old of every state's median
# collisions per second (and the old binary's own figure, to show the machine's drift).
#
#   scripts/ab.sh OLD NEW ROUNDS bench-args...
#   scripts/ab.sh /tmp/gm_old target/release/granmix 3 --sizes 1000000 --case "phi=0.1" --warmup 1 --collisions 3 --repeat 3
#
# Needs python3. The JSON of each run is left in ${AB_DIR:-/tmp}/ab_{old,new}_ROUND.json.
set -euo pipefail
if [ $# -lt 3 ]; then
  sed -n '2,8p' "$0" >&2
  exit 2
fi
old=$1 new=$2 rounds=$3
shift 3
dir=${AB_DIR:-/tmp}
for r in $(seq 1 "$rounds"); do
  "$old" bench "$@" --json > "$dir/ab_old_$r.json"
  "$new" bench "$@" --json > "$dir/ab_new_$r.json"
  python3 - "$dir/ab_old_$r.json" "$dir/ab_new_$r.json" "$r" <<'PY'
import json, sys
old = json.load(open(sys.argv[1]))["results"]
new = json.load(open(sys.argv[2]))["results"]
cells = []
for a, b in zip(old, new):
    ratio = b["collisions_per_second"] / a["collisions_per_second"]
    cells.append(f"{a['case']} N={a['n']}: {ratio:.3f} (old {a['collisions_per_second']:.3e})")
print(f"round {sys.argv[3]}: " + "; ".join(cells))
PY
done
