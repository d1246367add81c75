#!/usr/bin/env python
"""Identification of the bench's effects (issue 24), measured on the emulated rig.

The emulated rig (Load 1) with deadband 12 PWM, breakaway 1.8·τ_c (τ_st = 0.8·τ_c) and
backlash 0.02 rad (``--truth deadband=…,tau_st=…,backlash=…`` for others) runs three 20-s
open-loop experiments (60 s in all: ``ramp``, ``steps``, ``reversals`` of the board's excitation
generator, its telemetry CSV as ``fpic rig run`` writes it) and a held-out 15-s closed-loop
set-point run (WSPD, the paper's gains). Two fits of the three logs (``tuning.identify``,
multiple shooting): today's structure (J, ω₀, τ_c, D_s, the rigid plant without effects) and
the one with the effects (the same and deadband, τ_st, backlash, from starts 8 PWM, 0.015 N·m,
0.012 rad: not the truth). Reported: each estimate against the truth (relative error, in σ),
the breakaway τ_c + τ_st, and the held-out log's position NRMSE by one free run of each
identified model. ``--per-experiment`` adds, for every excitation (``chirp``, ``prbs``,
``steps``, ``ramp``, ``reversals``, 20 s each), the relative standard errors of the seven
parameters from that log alone (a short fit started at the truth): which experiment sees which
effect.

Usage::

    python bench/bench_identify_effects.py [--json out.json] [--per-experiment]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from bench_identify import emulated_csv, rig_values  # noqa: E402

import fpic_jax as fj  # noqa: E402
import tuning  # noqa: E402
from fpic_jax.files import write_json  # noqa: E402

TAU_C = float(fj.MotorParams().tau_c)
TRUTH = {"deadband": 12.0, "tau_st": 0.8 * TAU_C, "backlash": 0.02}
START = {"deadband": 8.0, "tau_st": 0.015, "backlash": 0.012}
#: Every excitation (20 s each) and its table values; the fit uses :data:`USED`.
EXCITATIONS = {"prbs": dict(exc_amp=80.0, exc_f0=0.2, exc_f1=4.0),
               "steps": dict(exc_amp=60.0, exc_f0=0.25, exc_f1=4.0),
               "chirp": dict(exc_amp=120.0, exc_f0=0.2, exc_f1=4.0),
               "ramp": dict(exc_amp=60.0, exc_f0=0.05, exc_f1=4.0),
               "reversals": dict(exc_amp=40.0, exc_f0=0.5, exc_f1=4.0)}
#: The 60 s of experiments the fits use: the slow ramp (deadband, and τ_st apart from τ_c),
#: steps and direction reversals (backlash, the inertia and back-EMF).
USED = ("ramp", "steps", "reversals")
BASE_FIT = ("J", "omega0", "tau_c", "D_s")


def main(argv=None) -> int:
    from hardware import rig_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json")
    ap.add_argument("--truth", default="", metavar="NAME=VALUE,...",
                    help="the emulated rig's effects (default deadband=12,tau_st=0.024,"
                         "backlash=0.02)")
    ap.add_argument("--per-experiment", action="store_true",
                    help="also each excitation's standard errors from its log alone")
    args = ap.parse_args(argv)
    truth_fx = dict(TRUTH)
    for item in filter(None, args.truth.split(",")):
        k, v = item.split("=")
        truth_fx[k.strip()] = float(v)
    folder = tempfile.mkdtemp()
    kinds = tuple(EXCITATIONS) if args.per_experiment else USED
    paths = {k: emulated_csv(os.path.join(folder, f"{k}.csv"), rig_model.OpenLoopExperiment, k,
                             20.0, truth_fx, rig_values(pos_limit=1000.0, **EXCITATIONS[k]))
             for k in kinds}
    held = emulated_csv(os.path.join(folder, "setpoints.csv"), rig_model.Experiment,
                        "setpoints", 15.0, truth_fx, rig_values())
    out = {"truth": truth_fx, "start": START, "experiments": list(USED),
           "seconds_of_experiments": 20.0 * len(USED), "load_average": _loadavg()}
    base_spec = tuning.motor_spec(load="1")
    spec = tuning.motor_spec(load="1", **START)
    truth = {**{k: float(getattr(fj.motor_params("1"), k)) for k in BASE_FIT}, **truth_fx}

    def load(p, s):
        return tuning.load_log(p, u_limit=s.u_limit, resolution=s.resolution)

    if args.per_experiment:
        out["per_experiment"] = per_experiment(paths, truth_fx, load)
    for name, s, fit in (("today's structure", base_spec, BASE_FIT),
                         ("with the effects", spec, BASE_FIT + tuple(TRUTH))):
        t0 = time.perf_counter()
        res = tuning.identify([load(paths[k], s) for k in USED], s, fit=fit)
        seconds = time.perf_counter() - t0
        pred = tuning.predict(res, load(held, s)).metrics
        est = {k: float(getattr(res.params, k)) for k in fit}
        std = {k: float(res.std_errors.get(k, float("nan"))) for k in fit}
        rows = {k: {"value": est[k], "std_error": std[k], "truth": truth[k],
                    "rel_error": est[k] / truth[k] - 1.0,
                    "sigmas": (est[k] - truth[k]) / std[k] if std[k] else float("inf")}
                for k in fit}
        out[name] = {"seconds": seconds, "params": rows, "held_out_nrmse_q": pred["nrmse_q"],
                     "residual_std": res.fit["residual_std"], "converged": res.fit["converged"],
                     "steps": res.fit["steps"], "problems": res.fit["problems"]}
        print(f"{name}: fit {seconds:.0f} s ({res.fit['steps']} steps, residuals "
              f"{res.fit['residual_std']:.2f}σ), held-out set-points NRMSE(q) "
              f"{pred['nrmse_q']:.4f}")
        for k, r in rows.items():
            print(f"  {k:9s} {r['value']:.5g} ± {r['std_error']:.2g}  truth {r['truth']:.5g}  "
                  f"{100 * r['rel_error']:+.1f} %  {r['sigmas']:+.1f} σ")
        if "tau_st" in est:
            brk, true_brk = est["tau_c"] + est["tau_st"], truth["tau_c"] + truth["tau_st"]
            print(f"  breakaway τ_c + τ_st {brk:.5g}, truth {true_brk:.5g} "
                  f"({100 * (brk / true_brk - 1):+.1f} %)")
            out[name]["breakaway"] = brk
            ok = all(abs(rows[k]["rel_error"]) <= 0.10 and abs(rows[k]["sigmas"]) <= 3.0
                     for k in TRUTH)
            print(f"  target (each effect within 10 %, inside ±3σ, NRMSE ≤ 5 %): "
                  f"{'met' if ok and pred['nrmse_q'] <= 0.05 else 'NOT met'}")
            out[name]["target_met"] = bool(ok and pred["nrmse_q"] <= 0.05)
    print(f"load average {out['load_average']}")
    if args.json:
        write_json(args.json, out)
    return 0


def _loadavg() -> str:
    try:
        with open("/proc/loadavg") as f:
            return " ".join(f.read().split()[:3])
    except OSError:
        return "n/a"


def per_experiment(paths: dict, truth_fx: dict, load) -> dict:
    """Each log alone, fitted from the truth (8 steps, nothing held for being weak): the seven
    parameters' relative standard errors [1] and the residuals' std [σ]."""
    spec = tuning.motor_spec(load="1", **truth_fx)
    fit = BASE_FIT + tuple(TRUTH)
    out = {}
    print("relative standard errors from each 20-s log alone (fit started at the truth):")
    print("  " + " ".join(f"{k:>9s}" for k in ("log",) + fit) + "  residuals")
    for kind, path in paths.items():
        res = tuning.identify([load(path, spec)], spec, fit=fit, max_steps=8, max_rel_std=1e9)
        rel = {k: res.rel_std.get(k) for k in fit}
        out[kind] = {"rel_std": rel, "residual_std": res.fit["residual_std"]}
        cells = " ".join(f"{100 * v:8.2g}%" if v is not None else f"{'held':>9s}"
                         for v in rel.values())
        print(f"  {kind:>9s} {cells}  {res.fit['residual_std']:.2f}σ")
    return out


if __name__ == "__main__":
    raise SystemExit(main())
