#!/usr/bin/env python3
"""Compare granmix's MD, its DSMC of the Enskog equation and its Sonine theory on random states.

    cargo build --release
    scripts/random_physics.py --states 40 --seed 1

A state is a random mixture of two or three species (diameters 1–2, masses 0.5–8, random
composition), φ = 0.02–0.2, and either elastic collisions or restitution coefficients drawn
per pair from 0.85–1; the driving is the HCS or the white-noise thermostat. For each state
`granmix simulate` (the paper's protocol with a 30-collision Haff phase, N ≈ 2000, 3 replicas), `granmix dsmc` (the exact
solution of the homogeneous Enskog equation, 2 × 10⁴ particles) and `granmix theory` (its
first Sonine approximation) give every species' temperature over the last one's, T_i/T_s.
As in Montanero and Garzó (Granular Matter 4, 17 (2002)) and README.md (`granmix dsmc`),
DSMC − Sonine is the Sonine truncation's error and MD − DSMC that of the Enskog equation.

Flagged (a lead to follow, not a failure by itself; exit status 1 if any):
- elastic collisions: MD off equipartition (T_i/T_s = 1) by more than 4 standard errors, or
  its compressibility P/(nT) off the Boublik–Mansoori–Carnahan–Starling–Leland equation of
  state (Mansoori et al., J. Chem. Phys. 54, 1523 (1971), Eq. 7) by more than 4 standard
  errors plus the error of its one-size limit, Carnahan–Starling, at that φ (its difference
  from the Kolafa–Labik–Malijevsky equation, Boublik and Nezbeda, Collect. Czech. Chem.
  Commun. 51, 2301 (1986): 0.13 % at φ = 0.2) plus 1/N for the finite system;
- the Sonine value off the DSMC by more than 4 standard errors plus 2 % (the first Sonine
  approximation is within 1.5 % of DSMC at the paper's points, docs/reproduction/REPORT.md);
- at φ ≤ 0.05 the MD off the DSMC by more than 4 standard errors plus 2 % (Fig. 5 of the
  reproduction: within 1.5 % at φ = 0.01 down to α = 0.6). At φ = 0.1–0.2 velocity
  correlations the Enskog equation leaves out shift the MD by up to tens of per cent for
  large mass ratios (the paper, Figs. 2–4), so there the difference is printed, not flagged.

Two more surveys, of the theory alone (no MD):

    scripts/random_physics.py --solves 2000     # every solve of random 2–4 species states
    scripts/random_physics.py --wide 40         # Sonine and Maxwell against DSMC, wide ranges
    scripts/random_physics.py --extreme 3000    # the theory at mass ratios 1e-14..1e14

`--solves` solves random states of two to four species (masses 0.1–20, diameters 1–3,
φ up to 0.4, α per pair 0.5–1) in both states and both approximations and flags any that has
no solution. `--wide` draws two or three species of masses 0.05–50, diameters 1–3, φ up to
0.2 and α 0.5–1, and prints the largest |Sonine/DSMC − 1| and |Maxwell/DSMC − 1| of the
temperature ratios beside the largest |c_i| and the DSMC's own relative error, then a summary by
|c_i| of the states where that error is under 1 % (a few heavy spheres among many light
ones leave the DSMC's ratio uncertain by up to tens of per cent at 2 × 10⁴ particles).
`--extreme` draws binary states of m1/m2 = 10^±14, σ1/σ2 = 10^±0.5, x_1 0.05–0.95, φ up to
0.45 and the three α 0.05–1, solves each in both states and with its species relabelled, and
flags a γ whose relabelled state does not give 1/γ to 1e-8, a state one labelling solves and
the other not, and a root far from the no-exchange point (|ln(T1 m2/(T2 m1))| > 15; the
solver goes no further than ln 10⁸ = 18.4, `states.rs`).
"""

import argparse
import json
import math
import os
import random
import statistics
import subprocess
import sys
import tempfile


def random_state(rng):
    s = rng.choice([2, 2, 3])
    elastic = rng.random() < 0.25
    diam = [rng.choice([1.0, 1.0, 1.2, 1.5, 2.0]) for _ in range(s)]
    mass = [rng.choice([0.5, 1.0, 2.0, 4.0, 8.0]) for _ in range(s)]
    share = [rng.random() + 0.3 for _ in range(s)]
    n = 2000
    count = [max(50, int(n * f / sum(share))) for f in share]
    phi = rng.choice([0.02, 0.05, 0.1, 0.1, 0.2])
    alpha = [[1.0] * s for _ in range(s)]
    if not elastic:
        for a in range(s):
            for b in range(a, s):
                alpha[a][b] = alpha[b][a] = round(rng.uniform(0.85, 1.0), 2)
    driving = "hcs" if elastic else rng.choice(["hcs", "stochastic"])
    return {"diam": diam, "mass": mass, "count": count, "phi": phi, "alpha": alpha, "driving": driving}


def config_text(st, seed):
    lines = [f"seed = {seed}", "replicas = 3", "[mixture]", f"phi = {st['phi']}", f"alpha_matrix = {st['alpha']}"]
    for m, d, c in zip(st["mass"], st["diam"], st["count"]):
        lines += ["[[mixture.species]]", f"mass = {m}", f"diameter = {d}", f"count = {c}"]
    return "\n".join(lines) + "\n"


def bmcsl(st, volume):
    """P/(nT) of the BMCSL equation of state; ξ_k = (π/6) Σ n_i σ_i^k."""
    xi = [math.pi / 6 * sum(c / volume * d**k for c, d in zip(st["count"], st["diam"])) for k in range(4)]
    x0, x1, x2, x3 = xi
    return 1 / (1 - x3) + 3 * x1 * x2 / (x0 * (1 - x3) ** 2) + (3 - x3) * x2**3 / (x0 * (1 - x3) ** 3)


def cs_error(phi):
    """Z_KLM − Z_CS for one size: η³/3 − 2η⁴/3 over (1 − η)³."""
    return (phi**3 / 3 - 2 * phi**4 / 3) / (1 - phi) ** 3


def run(binary, args):
    p = subprocess.run([binary] + args, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join([binary] + args)}: exit {p.returncode}: {p.stderr.strip()[-500:]}")
    return json.loads(p.stdout)


def wide_state(rng, s_choices, masses, phis):
    s = rng.choice(s_choices)
    st = {
        "diam": [rng.choice([1.0, 1.2, 1.5, 2.0, 3.0]) for _ in range(s)],
        "mass": [rng.choice(masses) for _ in range(s)],
        "phi": rng.choice(phis),
        "alpha": [[1.0] * s for _ in range(s)],
    }
    share = [rng.random() + 0.05 for _ in range(s)]
    st["count"] = [max(1, int(2000 * f / sum(share))) for f in share]
    for a in range(s):
        for b in range(a, s):
            st["alpha"][a][b] = st["alpha"][b][a] = round(rng.uniform(0.5, 1.0), 2)
    return st


def solves(args, rng, path):
    failed = 0
    for _ in range(args.solves):
        st = wide_state(rng, [2, 3, 3, 4], [0.1, 0.5, 1.0, 2.0, 4.0, 8.0, 20.0], [0.0001, 0.05, 0.1, 0.2, 0.3, 0.4])
        with open(path, "w") as f:
            f.write(config_text(st, 1))
        for drv in ["hcs", "stochastic"]:
            for approx in ["sonine", "maxwell"]:
                try:
                    run(args.binary, ["theory", "--config", path, "--json", "--driving", drv, "--approx", approx])
                except RuntimeError as e:
                    failed += 1
                    print(f"FLAG: {e}\n{config_text(st, 1)}", flush=True)
    print(f"{args.solves} states, {4 * args.solves} solves, {failed} without a solution")
    return failed


def wide(args, rng, path):
    rows = []
    for k in range(args.wide):
        st = wide_state(rng, [2, 3], [0.05, 0.1, 0.5, 1.0, 4.0, 20.0, 50.0], [0.0001, 0.1, 0.2])
        with open(path, "w") as f:
            f.write(config_text(st, 1))
        drive = ["--driving", rng.choice(["hcs", "stochastic"])]
        so = run(args.binary, ["theory", "--config", path, "--json"] + drive)
        mx = run(args.binary, ["theory", "--config", path, "--json", "--approx", "maxwell"] + drive)
        ds = run(args.binary, ["dsmc", "--config", path, "--json", "-n", "20000", "--collisions", "50"] + drive)
        c = max(abs(x) for x in so["c"])
        err = lambda th: max(abs(a / b - 1) for a, b in zip(th["temperature_ratios"], ds["temperature_ratios"]))
        noise = max(e / t for e, t in zip(ds["temperature_ratios_sem"], ds["temperature_ratios"]))
        if noise < 0.01:
            rows.append((c, err(so), err(mx)))
        print(
            f"#{k} {drive[1]} phi={st['phi']} m={st['mass']} sigma={st['diam']}: max |c_i| {c:.3f}, "
            f"Sonine {100 * err(so):.2f} %, Maxwell {100 * err(mx):.2f} % off DSMC (± {100 * noise:.2f} %)"
            + ("" if noise < 0.01 else ", left out of the summary"),
            flush=True,
        )
    print(f"summary of the {len(rows)} states whose DSMC ratios have relative errors under 1 %:")
    for lo, hi in [(0, 0.1), (0.1, 0.3), (0.3, 0.8), (0.8, 1e9)]:
        sel = [r for r in rows if lo <= r[0] < hi]
        if sel:
            med = lambda i: 100 * statistics.median(r[i] for r in sel)
            big = lambda i: 100 * max(r[i] for r in sel)
            print(
                f"|c_i| {lo}-{hi}: {len(sel)} states, Sonine median {med(1):.2f} % largest {big(1):.2f} %, "
                f"Maxwell median {med(2):.2f} % largest {big(2):.2f} %"
            )
    return 0


def extreme(args, rng, path):
    """Binary states of mass ratios 10^±14: where the roots lie, and the relabelling symmetry."""
    flagged, reach, none = 0, {True: 0.0, False: 0.0}, 0
    for _ in range(args.extreme):
        m1 = 10 ** rng.uniform(-14, 14)
        st = {
            "mass": [m1, 1.0],
            "diam": [10 ** rng.uniform(-0.5, 0.5), 1.0],
            "phi": round(rng.uniform(0, 0.45), 3),
        }
        x1 = rng.uniform(0.05, 0.95)
        st["count"] = [max(1, round(1e4 * x1)), max(1, round(1e4 * (1 - x1)))]
        a11, a12, a22 = (round(rng.uniform(0.05, 1.0), 3) for _ in range(3))
        for drv in ["hcs", "stochastic"]:
            results = []
            for order in [(0, 1), (1, 0)]:
                sw = {k: [st[k][i] for i in order] for k in ["mass", "diam", "count"]}
                sw["phi"] = st["phi"]
                sw["alpha"] = [[a11, a12], [a12, a22]] if order == (0, 1) else [[a22, a12], [a12, a11]]
                with open(path, "w") as f:
                    f.write(config_text(sw, 1))
                try:
                    results.append(run(args.binary, ["theory", "--config", path, "--json", "--driving", drv]))
                except RuntimeError:
                    results.append(None)
            a, b = results
            if (a is None) != (b is None):
                flagged += 1
                print(f"FLAG {drv}: solved one labelling only\n{config_text(st, 1)}", flush=True)
                continue
            if a is None:
                none += 1
                continue
            # ln of the species' ratio of mean square speeds, T_1 m_2/(T_2 m_1).
            d = math.log(a["gamma"] / m1)
            small = max(abs(c) for c in a["c"]) < 1
            reach[small] = max(reach[small], abs(d))
            if abs(a["gamma"] * b["gamma"] - 1) > 1e-8 or abs(d) > 15:
                flagged += 1
                print(f"FLAG {drv}: gamma {a['gamma']} and relabelled {b['gamma']}, speed log {d:.2f}", flush=True)
    print(
        f"{2 * args.extreme} solves (each also relabelled): {none} without a state, {flagged} flagged; "
        f"largest |ln(T1 m2/(T2 m1))| {reach[True]:.2f} where |c_i| < 1, {reach[False]:.2f} elsewhere"
    )
    return flagged


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--binary", default="target/release/granmix")
    ap.add_argument("--states", type=int, default=40)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--solves", type=int, default=0, help="survey the theory's solves only")
    ap.add_argument("--wide", type=int, default=0, help="survey Sonine and Maxwell against DSMC only")
    ap.add_argument("--extreme", type=int, default=0, help="survey the theory at mass ratios 1e-14..1e14 only")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    if args.solves or args.wide or args.extreme:
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "state.toml")
            survey = solves if args.solves else wide if args.wide else extreme
            bad = survey(args, rng, path)
        sys.exit(1 if bad else 0)
    flagged = 0
    devs = []
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "state.toml")
        for k in range(args.states):
            st = random_state(rng)
            with open(path, "w") as f:
                f.write(config_text(st, rng.randrange(1 << 32)))
            drive = ["--driving", st["driving"]]
            th = run(args.binary, ["theory", "--config", path, "--json"] + drive)
            ds = run(args.binary, ["dsmc", "--config", path, "--json", "-n", "20000"] + drive)
            # A 30-collision Haff phase: γ settles from m1/m2 before it is sampled (README.md,
            # the protocol, item 2).
            md = run(args.binary, ["simulate", "--config", path, "--json", "--haff-collisions", "30"] + drive)
            elastic = all(a == 1.0 for row in st["alpha"] for a in row)
            desc = (
                f"#{k} {st['driving']} phi={st['phi']} m={st['mass']} sigma={st['diam']} N={st['count']} "
                f"alpha={'1' if elastic else st['alpha']}"
            )
            print(desc)
            reps = md["runs"]
            notes = []
            for i in range(len(st["mass"]) - 1):
                vals = [r["temperature_ratios"][i] for r in reps]
                m = statistics.mean(vals)
                # The larger of the replicas' scatter and their own block-averaged errors: three
                # replicas alone can agree by chance to a tenth of their error.
                own = math.sqrt(sum(r["temperature_ratios_sem"][i] ** 2 for r in reps)) / len(reps)
                sem = max(statistics.stdev(vals) / math.sqrt(len(vals)), own)
                t = th["temperature_ratios"][i]
                d, dsem = ds["temperature_ratios"][i], ds["temperature_ratios_sem"][i]
                flags = []
                if elastic:
                    if abs(m - 1) > 4 * sem:
                        flags.append("MD off equipartition")
                else:
                    if abs(t - d) > 4 * dsem + 0.02 * d:
                        flags.append("Sonine off DSMC")
                    if st["phi"] <= 0.05 and abs(m - d) > 4 * math.hypot(sem, dsem) + 0.02 * d:
                        flags.append("MD off DSMC")
                    devs.append((st["phi"], abs(m / d - 1), abs(t / d - 1)))
                flagged += bool(flags)
                notes.append(
                    f"  T{i + 1}/T{len(st['mass'])}: MD {m:.4f} ± {sem:.4f}, DSMC {d:.4f} ± {dsem:.4f}, "
                    f"Sonine {t:.4f}; MD/DSMC {100 * (m / d - 1):+.2f} %, Sonine/DSMC {100 * (t / d - 1):+.2f} %"
                    + ("  FLAG: " + ", ".join(flags) if flags else "")
                )
            if elastic:
                vol = md["mixture"]["box_length"] ** 3
                zs = [r["compressibility"] for r in reps]
                z, zsem = statistics.mean(zs), statistics.stdev(zs) / math.sqrt(len(zs))
                ref = bmcsl(st, vol)
                bad = abs(z - ref) > 4 * zsem + cs_error(st["phi"]) + ref / sum(st["count"])
                flagged += bad
                notes.append(
                    f"  P/(nT): MD {z:.4f} ± {zsem:.4f}, BMCSL {ref:.4f}, deviation "
                    f"{100 * (z / ref - 1):+.2f} %{'  FLAG' if bad else ''}"
                )
            print("\n".join(notes), flush=True)
    for lo, hi in [(0.0, 0.05), (0.1, 0.2)]:
        sel = [x for x in devs if lo <= x[0] <= hi]
        if sel:
            md_dev = sorted(x[1] for x in sel)
            so_dev = sorted(x[2] for x in sel)
            print(
                f"phi {lo}-{hi}, {len(sel)} inelastic ratios: |MD/DSMC - 1| median {100 * md_dev[len(sel) // 2]:.2f} %, "
                f"largest {100 * md_dev[-1]:.2f} %; |Sonine/DSMC - 1| median {100 * so_dev[len(sel) // 2]:.2f} %, "
                f"largest {100 * so_dev[-1]:.2f} %"
            )
    print(f"{args.states} states, {flagged} flagged")
    sys.exit(1 if flagged else 0)


if __name__ == "__main__":
    main()
