#!/usr/bin/env python3
"""Run `granmix simulate` on random small states with every neighbour structure and check
that the outputs agree and that no run fails but with a clear refusal.

Use the test-profile binary, which keeps the engine's debug assertions (every collision at
contact, among others):

    cargo build --profile test          # target/debug/granmix, optimised, with assertions
    scripts/random_states.py --seconds 1200

Cells, lists and all pairs make the same collisions at the same times, so their JSON
outputs agree once the timings, the event counts and the structure's name are left out
(README.md, `--neighbours`). A state is a random mixture of two to four species (sizes,
masses, compositions, restitution coefficients, density, N), a random driving and start,
and for the lists a random shell. Prints one line per failure or difference, with the
command that shows it; refusals (bad input for such a state) are counted, not shown.
The fifty-second session found this way that all pairs missed collisions in a dilute gas
in a small box (README.md, the engine's all-pairs entry).
"""

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time

DROP_TOP = ["collisions_per_second", "wall_seconds", "neighbours"]
DROP_RUN = ["events", "setup_seconds"]


def random_state(rng, tmp):
    s = rng.choice([2, 2, 3, 4])
    phi = rng.choice([0.01, 0.05, 0.1, 0.2, 0.3, 0.35, 0.4, 0.45])
    n = rng.choice([20, 60, 150, 400, 1000, 2000])
    driving = rng.choice(["hcs", "hcs", "gaussian", "stochastic", "wall"])
    if driving == "wall":
        phi = min(phi, 0.3)
    diam = [rng.choice([1.0, 1.0, 1.3, 1.5, 2.0, 3.0]) for _ in range(s)]
    mass = [rng.choice([1.0, 0.3, 2.0, 8.0]) for _ in range(s)]
    share = [rng.random() + 0.2 for _ in range(s)]
    count = [max(1, int(n * f / sum(share))) for f in share]
    alpha = [[1.0] * s for _ in range(s)]
    for a in range(s):
        for b in range(a, s):
            alpha[a][b] = alpha[b][a] = rng.choice([1.0, 0.95, 0.85, 0.7])
    if driving == "stochastic" and all(x == 1.0 for row in alpha for x in row):
        alpha = [[0.9] * s for _ in range(s)]
    lines = [
        f"seed = {rng.randrange(1 << 32)}",
        "replicas = 1",
        "[mixture]",
        f"phi = {phi}",
        f"alpha_matrix = {alpha}",
    ]
    for k in range(s):
        lines += ["[[mixture.species]]", f"mass = {mass[k]}", f"diameter = {diam[k]}", f"count = {count[k]}"]
    lines += [
        "[protocol]",
        "haff_collisions = 3.0",
        "haff_samples = 100",
        "gamma_collisions = 6.0",
        "gamma_samples = 300",
        "[engine]",
        f'velocities = "{rng.choice(["uniform", "maxwell"])}"',
    ]
    path = os.path.join(tmp, "state.toml")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    extra = ["--driving", driving]
    shell = rng.choice([None, "0.15", "0.4", "1.0"])
    return path, extra, shell, sum(count), "\n".join(lines)


def stripped(text):
    d = json.loads(text)
    for k in DROP_TOP:
        d.pop(k, None)
    for r in d["runs"]:
        for k in DROP_RUN:
            r.pop(k, None)
    return json.dumps(d, sort_keys=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--binary", default="target/debug/granmix")
    ap.add_argument("--seconds", type=float, default=600)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    end = time.time() + args.seconds
    runs = refused = bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        while time.time() < end:
            path, extra, shell, n, text = random_state(rng, tmp)
            outputs = {}
            for nb in ["cells", "lists", "all-pairs"]:
                if nb == "all-pairs" and n > 1000:
                    continue
                cmd = [args.binary, "simulate", "--config", path, "--neighbours", nb, "--json"] + extra
                if shell and nb == "lists":
                    cmd += ["--shell", shell]
                p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
                runs += 1
                if p.returncode != 0:
                    last = p.stderr.strip().splitlines()[-1:] or [""]
                    if p.returncode == 2 and last[0].startswith("error: "):
                        refused += 1
                        break
                    bad += 1
                    print(f"FAIL ({nb}, exit {p.returncode}): {' '.join(cmd)}\n{text}\n{p.stderr[-2000:]}", flush=True)
                    break
                outputs[nb] = stripped(p.stdout)
            if len(set(outputs.values())) > 1:
                bad += 1
                print(f"DIFFERENT OUTPUTS {sorted(outputs)}: {' '.join(extra)} shell {shell}\n{text}", flush=True)
    print(f"{runs} runs, {refused} refused, {bad} failures or differences")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
