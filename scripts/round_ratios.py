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
Where the run timed the memory before each round (`machine.load_latency_ns.rounds`, since the
forty-first session), it also prints the range of those latencies, and for each state timed
at two sizes its ratio's correlation with the latency from the largest block and its mean over
the rounds at or below the median latency and over those above: the figures at N = 10⁶ follow
the memory (docs/PERFORMANCE.md).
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


def round_latency(data, rounds):
    """(block MiB, [ns per dependent load before each round]) from the largest block the run
    timed before each round, or None; prints their range."""
    probes = (data.get("machine", {}).get("load_latency_ns") or {}).get("rounds") or []
    if len(probes) != rounds:
        return None
    mib = max(probes[0], key=int)
    ns = [r[mib] for r in probes]
    print(f"memory before each round, a dependent load from {mib} MiB: {min(ns):.0f}–{max(ns):.0f} ns "
          f"(median {statistics.median(ns):.0f})")
    return mib, ns


def by_latency(ratios, ns):
    """The ratios' correlation with the rounds' latencies, and their means below and above the
    median latency."""
    med = statistics.median(ns)
    low = [r for r, t in zip(ratios, ns) if t <= med]
    high = [r for r, t in zip(ratios, ns) if t > med]
    corr = statistics.correlation(ratios, ns) if len(ratios) > 2 and len(set(ns)) > 1 else float("nan")
    text = f"correlation with the memory's latency {corr:+.2f}; rounds at or below its median: {statistics.fmean(low):.3f}"
    return text + (f", above: {statistics.fmean(high):.3f}" if high else "")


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
    latency = round_latency(data, len(results[0]["segments"]))
    for case, rs in by_case.items():
        if len(rs) > 1:
            lo, hi = min(rs, key=lambda r: r["n"]), max(rs, key=lambda r: r["n"])
            ratios = per_round(hi, lo)
            print(f"{case}: N = {hi['n']} / N = {lo['n']}: {summary(ratios)}")
            if latency:
                print(f"    {by_latency(ratios, latency[1])}")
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
