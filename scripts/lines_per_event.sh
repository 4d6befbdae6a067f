#!/bin/bash
# Cache lines an event brings in from beyond an L2-sized cache, by part of the engine: callgrind
# with its first-level data cache simulated as 2 MiB (16 ways), counting only inside
# `World::step`, for one state of `granmix bench`. valgrind simulates no software prefetch, so
# each count is the lines that part touches first (what the asking ahead has to fetch), not
# the misses the hardware waits for. (valgrind takes the machine's L3 for its last level
# whatever --LL says, hence the first level stands in for the L2.)
#
#   scripts/lines_per_event.sh GRANMIX N CASE [OUT]
#   scripts/lines_per_event.sh /tmp/td_v3/release/granmix 1000000 "mono-elastic phi=0.1"
#   scripts/lines_per_event.sh --report - - OUT     (the figures of an earlier run's OUT again)
#
# GRANMIX must be built without AVX-512, which valgrind does not run (the project's own
# build targets the native CPU), and with line tables for the per-function figures:
#   RUSTFLAGS="-C target-cpu=x86-64-v3" CARGO_PROFILE_RELEASE_DEBUG=line-tables-only \
#     cargo build --release --target-dir /tmp/td_v3
# At N = 10⁶ it runs ~12 minutes on CPU B and counts about 10⁶ collisions. Prints the
# predictions counted (two a collision, one a crossing) and, for the parts that touch the
# most, instructions and first-touched lines per prediction and per call. The rest of step
# (the asking ahead's first and third stages, the calendar's minimum) is inlined into it and
# not listed apart.
set -euo pipefail
if [ $# -lt 3 ]; then
  sed -n '2,21p' "$0" >&2
  exit 2
fi
bin=$1 n=$2 case=$3
out=${4:-/tmp/lines_per_event.cg}
if [ "$1" != "--report" ]; then
  valgrind --tool=callgrind --cache-sim=yes --D1=2097152,16,64 --collect-atstart=no \
    --toggle-collect='*World*step*' --callgrind-out-file="$out" \
    "$bin" bench --sizes "$n" --collisions 1 --warmup 0 --repeat 1 --case "$case" > "$out.log" 2>&1
  grep -E "cells|lists" "$out.log" | tail -n 1 || true
fi
callgrind_annotate --tree=calling --inclusive=yes --show=Ir,D1mr,D1mw "$out" 2>/dev/null > "$out.tree"
python3 - "$out.tree" <<'PY'
import re, sys
num = lambda s: 0 if s == "." else int(s.replace(",", ""))
# A count, then optionally its share in parentheses ("( 3.04%)").
col = r"([\d,]+|\.)(?: \(\s*[\d.]+%\))?\s+"
row = re.compile(r"^\s*" + col * 3 + r"([*>])\s+\S+?:(\S+)(?: \(([\d,]+)x\))?")
totals = re.compile(r"^\s*" + col * 3 + r"PROGRAM TOTALS")
# Only World::step is collected, so the program's totals are its own. Its callees follow its
# line (marked *) in the calling tree, each marked > with its number of calls.
step, callees, inside = None, {}, False
for line in open(sys.argv[1]):
    t = totals.match(line)
    if t:
        step = (num(t.group(1)), num(t.group(2)) + num(t.group(3)))
        continue
    m = row.match(line)
    if not m:
        inside = inside and bool(line.strip())
        continue
    ir, r, w, mark, name, calls = m.groups()
    if mark == "*":
        inside = name.endswith("World<C>::step") and line.rstrip().endswith("]")
    elif inside and calls and name not in callees:
        callees[name] = (num(ir), num(r) + num(w), num(calls))
if step is None:
    sys.exit("no totals in the profile")
events = sum(v[2] for k, v in callees.items() if k.split("::")[-1].startswith("predict"))
if events == 0:
    sys.exit("no predictions under World::step in the profile")
# A collision makes two full predictions (and a stale event one), a crossing one.
print(f"predictions made by step: {events}")
print(f"all of step: {step[0] / events:8.0f} instructions and {step[1] / events:6.2f} lines per prediction")
for name, (ir, lines, calls) in sorted(callees.items(), key=lambda kv: -kv[1][1])[:10]:
    print(f"  {name.split('::')[-1]:26s} {calls:>10}x {ir / events:7.0f} instr {lines / events:6.2f} lines "
          f"per prediction ({ir / calls:6.0f} and {lines / calls:6.2f} a call)")
PY
