#!/usr/bin/env python
"""Identification of the bench's effects (issue 24), measured on the emulated rig.

The emulated rig (Load 1) with deadband 12 PWM, breakaway 1.8·τ_c (τ_st = 0.8·τ_c) and
backlash 0.02 rad runs three 20-s open-loop experiments (60 s in all: ``prbs``, ``steps``,
``chirp`` of the board's excitation generator, its telemetry CSV as ``fpic rig run`` writes
it) and a held-out 15-s closed-loop set-point run (WSPD, the paper's gains). Two fits of the
three logs (``tuning.identify``, multiple shooting): today's structure (J, ω₀, τ_c, D_s, the
rigid plant without effects) and the one with the effects (the same and deadband, τ_st,
backlash, from starts 8 PWM, 0.015 N·m, 0.012 rad). Reported: each estimate against the
truth (relative error, in σ), the breakaway τ_c + τ_st, and the held-out log's position
NRMSE by one free run of each identified model.

Usage::

    python bench/bench_identify_effects.py [--json out.json]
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
EXCITATIONS = {"prbs": dict(exc_amp=80.0, exc_f0=0.2, exc_f1=4.0),
               "steps": dict(exc_amp=60.0, exc_f0=0.25, exc_f1=4.0),
               "chirp": dict(exc_amp=120.0, exc_f0=0.2, exc_f1=4.0)}
BASE_FIT = ("J", "omega0", "tau_c", "D_s")


def main(argv=None) -> int:
    from hardware import rig_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    folder = tempfile.mkdtemp()
    paths = {k: emulated_csv(os.path.join(folder, f"{k}.csv"), rig_model.OpenLoopExperiment, k,
                             20.0, TRUTH, rig_values(pos_limit=1000.0, **v))
             for k, v in EXCITATIONS.items()}
    held = emulated_csv(os.path.join(folder, "setpoints.csv"), rig_model.Experiment,
                        "setpoints", 15.0, TRUTH, rig_values())
    out = {"truth": TRUTH, "start": START, "seconds_of_experiments": 60.0}
    base_spec = tuning.motor_spec(load="1")
    spec = tuning.motor_spec(load="1", **START)

    def load(p, s):
        return tuning.load_log(p, u_limit=s.u_limit, resolution=s.resolution)

    for name, s, fit in (("today's structure", base_spec, BASE_FIT),
                         ("with the effects", spec, BASE_FIT + tuple(TRUTH))):
        t0 = time.perf_counter()
        res = tuning.identify([load(p, s) for p in paths.values()], s, fit=fit)
        seconds = time.perf_counter() - t0
        pred = tuning.predict(res, load(held, s)).metrics
        est = {k: float(getattr(res.params, k)) for k in fit}
        std = {k: float(res.std_errors.get(k, float("nan"))) for k in fit}
        truth = {**{k: float(getattr(fj.motor_params("1"), k)) for k in BASE_FIT}, **TRUTH}
        rows = {k: {"value": est[k], "std_error": std[k], "truth": truth[k],
                    "rel_error": est[k] / truth[k] - 1.0,
                    "sigmas": (est[k] - truth[k]) / std[k] if std[k] else float("inf")}
                for k in fit}
        out[name] = {"seconds": seconds, "params": rows, "held_out_nrmse_q": pred["nrmse_q"]}
        print(f"{name}: fit {seconds:.0f} s, held-out set-points NRMSE(q) "
              f"{pred['nrmse_q']:.4f}")
        for k, r in rows.items():
            print(f"  {k:9s} {r['value']:.5g} ± {r['std_error']:.2g}  truth {r['truth']:.5g}  "
                  f"{100 * r['rel_error']:+.1f} %  {r['sigmas']:+.1f} σ")
        if "tau_st" in est:
            brk = est["tau_c"] + est["tau_st"]
            print(f"  breakaway τ_c + τ_st {brk:.5g}, truth {TAU_C + TRUTH['tau_st']:.5g} "
                  f"({100 * (brk / (TAU_C + TRUTH['tau_st']) - 1):+.1f} %)")
            out[name]["breakaway"] = brk
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
