#!/usr/bin/env python
"""Gains tuned on an identified model, run on the rig it was identified from (issue 24).

Three models of one emulated rig (Load 1, with the bench's effects; ``bench_identify_effects``'s
truth): the **true** one, the one **identified with the effects** (deadband, τ_st, backlash and
J, ω₀, τ_c, D_s) and the one identified with **today's structure** (J, ω₀, τ_c, D_s, rigid, no
effects), both from that bench's 60 s of emulated experiments (its ``--json``, or run here).
On each, ``fpic tune``'s objective (WSPD + rotation, the trajectory and the set-points, Load 1)
is minimised by its default solver with a fixed seed and a fixed number of steps; each tuned
set then runs the 45-s trajectory (window 10–45 s) on the **true** rig. Reported: μ_e, e_max
of each set on the true rig, the identified-model set against the true-model set (target:
within 5 %), and against today's structure's (target: better).

Usage::

    python bench/bench_tune_identified.py [--fits fits.json] [--steps 40] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import fpic_jax as fj  # noqa: E402
import tuning  # noqa: E402
from fpic_jax.files import write_json  # noqa: E402

LOAD = "1"


def _loadavg() -> str:
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def models(fits: dict) -> dict:
    """``{model: plant overrides}`` from ``bench_identify_effects``'s record."""
    ident = {k: r["value"] for k, r in fits["with the effects"]["params"].items()}
    today = {k: r["value"] for k, r in fits["today's structure"]["params"].items()}
    true = {k: r["truth"] for k, r in fits["with the effects"]["params"].items()}
    return {"true": true, "identified (effects)": ident, "identified (today's structure)": today}


def tune_on(plant: dict, steps: int, seed: int) -> dict:
    """``fpic tune``'s objective on one load with ``plant``'s constants, its default solver,
    ``steps`` steps from the paper's gains: the tuned values."""
    objective = tuning.default_objective(loads=(LOAD,), **plant)
    result = tuning.minimise(objective, tuning.default_solver(), budget=tuning.Budget(steps=steps),
                             seed=seed, progress=False)
    return {"values": dict(result.values), "loss": float(result.loss),
            "initial_loss": float(result.initial_loss), "compile_s": float(result.compile_time)}


def on_true_rig(true_plant: dict, gains: dict) -> dict:
    """μ_e, e_max [rad] and PWM TV of ``gains`` on the true rig (trajectory, 45 s)."""
    loop, params = fj.motor_scenario("wspd", "rotation", load=LOAD, **true_plant, **gains)
    r = fj.simulate(loop, params, throw=False)
    m = fj.run_metrics(r.trajectory, loop.dt,
                       fj.default_window("dc-motor", "trajectory", loop.n_steps * loop.dt))
    return {"mu_e": float(m.mu_e[0]), "e_max": float(m.e_max[0]),
            "pwm_tv": float(m.chattering[0]), "status": int(r.status)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fits", help="bench_identify_effects.py --json output (default: run it)")
    ap.add_argument("--steps", type=int, default=40, help="solver steps per tuning")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    if args.fits:
        with open(args.fits) as f:
            fits = json.load(f)
    else:
        from bench_identify_effects import main as identify_main

        path = os.path.join(tempfile.mkdtemp(), "fits.json")
        identify_main(["--json", path])
        with open(path) as f:
            fits = json.load(f)
    plants = models(fits)
    out = {"steps": args.steps, "seed": args.seed, "load": LOAD, "models": plants, "runs": {}}
    for name, plant in plants.items():
        t0 = time.perf_counter()
        tuned = tune_on(plant, args.steps, args.seed)
        on_rig = on_true_rig(plants["true"], tuned["values"])
        out["runs"][name] = {**tuned, "seconds": time.perf_counter() - t0, "on_true_rig": on_rig}
        print(f"tuned on {name}: loss {tuned['loss']:.4f} (from {tuned['initial_loss']:.4f}), "
              f"{time.perf_counter() - t0:.0f} s; on the true rig μ_e {on_rig['mu_e']:.5f} "
              f"e_max {on_rig['e_max']:.5f} TV {on_rig['pwm_tv']:.0f} status {on_rig['status']}",
              flush=True)
    out["paper_on_true_rig"] = on_true_rig(plants["true"], {})
    runs = out["runs"]
    t, i, o = (runs[k]["on_true_rig"] for k in plants)
    ratio = {m: i[m] / t[m] for m in ("mu_e", "e_max")}
    out["identified_vs_true"] = ratio
    out["within_5pct"] = all(abs(v - 1) <= 0.05 for v in ratio.values())
    out["better_than_today"] = all(i[m] < o[m] for m in ("mu_e", "e_max"))
    out["load_average"] = _loadavg()
    p = out["paper_on_true_rig"]
    print(f"paper's gains on the true rig: μ_e {p['mu_e']:.5f} e_max {p['e_max']:.5f}")
    print(f"identified/true: μ_e {ratio['mu_e']:.3f}, e_max {ratio['e_max']:.3f} (within 5 %: "
          f"{out['within_5pct']}); better than today's structure's: {out['better_than_today']}")
    print(f"load average {out['load_average']}")
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
