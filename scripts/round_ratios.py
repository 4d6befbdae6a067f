#!/usr/bin/env python3
"""Ratios of `granmix bench --alternate --json` segments, round by round, with error bars.

    granmix bench --sizes 1000,1000000 --case "phi=0.2,binary" --warmup 1 --collisions 3 \\
        --repeat 15 --alternate --json > run.json
    scripts/round_ratios.py run.json --ref "mono-elastic phi=0.2"

With --alternate, segment k of every state and size runs in round k, seconds apart, so the
ratio of two segments of one round is free of the shared machine's drift between rounds
(docs/PERFORMANCE.md, "How the figures are taken"). Prints, over the rounds, the mean of the
per-round ratios, its standard error (sample standard deviation / sqrt(rounds)), the median
and the range:
  * for every state timed at two sizes or more: speed at the largest N / at the smallest;
  * with --ref TEXT (a state's name, or a text only its name holds): at every N, the
    reference state's speed / each other state's speed, i.e. how many times slower it is.
"""
import argparse
import json
import math
import statistics
import sys


def summary(ratios):
    k = len(ratios)
    mean = statistics.fmean(ratios)
    se = statistics.stdev(ratios) / math.sqrt(k) if k > 1 else float("nan")
    return f"{mean:.3f} ± {se:.3f} (median {statistics.median(ratios):.3f}, {min(ratios):.3f}–{max(ratios):.3f}, {k} rounds)"


def per_round(a, b):
    sa, sb = a["segments"], b["segments"]
    if len(sa) != len(sb):
        sys.exit(f"{a['case']} N={a['n']} and {b['case']} N={b['n']} have different numbers of segments: was the run --alternate?")
    return [x / y for x, y in zip(sa, sb)]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("json", help="output of granmix bench --alternate --json ('-' for standard input)")
    ap.add_argument("--ref", help="the state the others are compared with at each N")
    args = ap.parse_args()
    data = json.load(sys.stdin if args.json == "-" else open(args.json))
    results = data["results"]
    if "--alternate" not in data.get("machine", {}).get("command", ["--alternate"]):
        print("warning: not an --alternate run: its segments were not timed in rounds", file=sys.stderr)
    if any("segments" not in r for r in results):
        sys.exit("no 'segments' in the results: a granmix older than the twenty-ninth session")
    by_case = {}
    for r in results:
        by_case.setdefault(r["case"], []).append(r)
    for case, rs in by_case.items():
        if len(rs) > 1:
            lo, hi = min(rs, key=lambda r: r["n"]), max(rs, key=lambda r: r["n"])
            print(f"{case}: N = {hi['n']} / N = {lo['n']}: {summary(per_round(hi, lo))}")
    if args.ref:
        refs = [c for c in by_case if c == args.ref] or [c for c in by_case if args.ref in c]
        if len(refs) != 1:
            sys.exit(f"--ref {args.ref!r} names {len(refs)} of the states {list(by_case)}; it must name one")
        for ref in by_case[refs[0]]:
            for r in results:
                if r["n"] == ref["n"] and r["case"] != ref["case"]:
                    print(f"{ref['case']} / {r['case']}, N = {r['n']}: {summary(per_round(ref, r))}")


if __name__ == "__main__":
    main()
