"""Does ``fpic tune`` with its defaults meet its own bar (issue 11, item 5)?

Runs the first tuning command of the README exactly as a new user types it (no extra flags),
then re-simulates every load over the paper's 10–45 s window at T = 45 s against the paper's
gains (Λ = 25, λ = 95, p = 1, λ_a = 1) and reports, per load, tuned/paper ratios of μ_e and
e_max (the bar: ≤ 0.70 on every load and metric) and of the PWM's total variation per second
(the bar: ≤ 1.00, the motor must not work harder) and the tuned PWM's share of power above
5 Hz (the bar: ≤ 5 %, no limit cycle), plus the command's wall time.

    python bench/bench_tune_default.py [--out DIR] [--extra "--method cmaes ..."]

Writes ``DIR/tune_default.json``. This is a benchmark, not a test: it takes minutes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import subprocess
import sys
import time

COMMAND = ("fpic tune --plant dc-motor --controller wspd --deformation rotation "
           "--loads none,1,2 --out {out}")
PAPER = {"Lambda": 25.0, "lam": 95.0, "p": 1.0, "lambda_a": 1.0}
LOADS = ("none", "1", "2")
#: The tuned PWM's share of power above 5 Hz may not exceed this (issue 21: no limit cycle).
OSCILLATION_BAR = 0.05


def evaluate(values: dict, sensing: dict | None = None) -> dict:
    """Per-load μ_e, e_max [rad] and PWM total variation [duty/s] over 10–45 s at T = 45 s."""
    import jax
    import numpy as np

    import fpic_jax as fj
    import tuning

    out = {}
    s = tuning.motor_scenarios("wspd", "rotation", loads=LOADS, T=45.0, window=(10.0, 45.0))
    s = s.with_control(**values)
    if sensing:
        sens = s.params.sensing._replace(
            **{k: np.full((s.size,), float(v)) for k, v in sensing.items()})
        s = dataclasses.replace(s, params=s.params._replace(sensing=sens))
    tr = jax.jit(s.rollout)().trajectory
    for b, load in enumerate(LOADS):
        one = jax.tree_util.tree_map(lambda a, b=b: np.asarray(a)[b], tr)
        m = fj.run_metrics(one, s.loop.dt, s.window).pooled()
        out[load] = {k: float(m[k]) for k in ("mu_e", "e_max", "chattering", "oscillation")}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench/out")
    ap.add_argument("--extra", default="", help="extra flags appended to the command")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    gains = os.path.join(args.out, "tune_default_gains.json")
    cmd = shlex.split(COMMAND.format(out=gains)) + shlex.split(args.extra) + ["--no-plots"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    wall = time.perf_counter() - t0
    with open(gains) as f:
        record = json.load(f)
    paper = evaluate(PAPER)
    tuned = evaluate(record["params"], record.get("sensing"))
    rows, ok = {}, True
    for load in LOADS:
        r = {k: tuned[load][k] / paper[load][k] for k in ("mu_e", "e_max", "chattering")}
        osc = tuned[load]["oscillation"]
        passed = (r["mu_e"] <= 0.70 and r["e_max"] <= 0.70 and r["chattering"] <= 1.0
                  and osc <= OSCILLATION_BAR)
        ok &= passed
        rows[load] = {"paper": paper[load], "tuned": tuned[load], "ratio": r, "pass": passed}
        print(f"load {load:>4}: mu_e x{r['mu_e']:.3f}  e_max x{r['e_max']:.3f}  "
              f"PWM TV x{r['chattering']:.3f}  PWM power above 5 Hz {100 * osc:.1f} % (paper's "
              f"{100 * paper[load]['oscillation']:.1f} %)  {'ok' if passed else 'MISSED'}")
    print(f"command: {' '.join(cmd)}\nwall time {wall:.1f} s; bar {'met' if ok else 'missed'}")
    report = {"command": cmd, "wall_s": wall, "params": record["params"],
              "sensing": record.get("sensing"), "loads": rows, "met": ok}
    with open(os.path.join(args.out, "tune_default.json"), "w") as f:
        json.dump(report, f, indent=2)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
