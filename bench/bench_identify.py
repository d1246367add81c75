"""Identification targets of issue 15, measured (run under ``flock /tmp/fpic-bench.lock``).

1. The emulated rig with true J ×1.3, τ_c ×1.5, τ_s ×0.9, D_s ×1.2 of the defaults (Load 1):
   a 20-s open-loop chirp and the 45-s closed-loop trajectory (WSPD, the paper's gains) logged as
   the rig's telemetry CSV (float32 on the wire, ``fpic rig run --csv``'s writer), identified
   with ``tuning.identify``; each identifiable combination against the truth (within 3 %, inside
   ±3σ); a held-out set-point log (15 s, closed loop) predicted by one free run (NRMSE ≤ 5 %);
   the time of the fit of the 45-s log alone (< 30 s) and of both logs.
2. The PUMA arm: a 10-s closed-loop log (the paper's scenario, noise σ = 1e-6 rad on the logged
   position) identified from Table I's approximate model: masses and lengths within 1 %.

The chirp comes from the emulator's open-loop experiment (``hardware.rig_model.
OpenLoopExperiment``, the board's excitation generator) when it exists, else from
``tuning.simulate_log`` under the same chirp. Usage::

    flock /tmp/fpic-bench.lock python bench/bench_identify.py [--json out.json] [--skip-arm]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time

import numpy as np

import fpic_jax as fj
import tuning
from fpic_jax.files import write_json

TRUTH_FACTORS = {"J": 1.3, "tau_c": 1.5, "tau_s": 0.9, "D_s": 1.2}
LOAD = "1"
CHIRP = {"exc_amp": 150.0, "exc_f0": 0.2, "exc_f1": 4.0}


def rig_values(**changes) -> dict:
    from hardware.params_table import SCHEMA

    values = {p.name: float(p.default) for p in SCHEMA}
    values.update(changes)
    return values


def _wire(samples):
    """The samples as the host receives them (float32 on the wire)."""
    from hardware.messages import Sample

    for s in samples:
        yield Sample.unpack(s.pack())


def emulated_csv(path: str, experiment, kind: str, duration: float, plant: dict,
                 values: dict) -> str:
    """Run ``experiment`` (a rig_model experiment class) and write its telemetry CSV."""
    from hardware.telemetry import write_csv_stream

    exp = experiment(values, kind, duration, LOAD, plant=plant)

    def samples():
        while not exp.done:
            yield from exp.advance()

    write_csv_stream(_wire(samples()), path, duration, progress=False)
    exp.close()
    return path


def make_logs(folder: str, truth: dict) -> dict:
    from hardware import rig_model

    paths = {}
    paths["trajectory"] = emulated_csv(os.path.join(folder, "trajectory.csv"),
                                       rig_model.Experiment, "trajectory", 45.0, truth,
                                       rig_values())
    paths["setpoints"] = emulated_csv(os.path.join(folder, "setpoints.csv"),
                                      rig_model.Experiment, "setpoints", 15.0, truth,
                                      rig_values())
    chirp = os.path.join(folder, "chirp.csv")
    if hasattr(rig_model, "OpenLoopExperiment"):
        paths["chirp"] = emulated_csv(chirp, rig_model.OpenLoopExperiment, "chirp", 20.0, truth,
                                      rig_values(**CHIRP))
        paths["chirp_source"] = "hardware.rig_model.OpenLoopExperiment"
    else:
        spec = tuning.motor_spec(load=LOAD)
        dt, T = 4e-3, 20.0
        t = np.arange(int(round(T / dt))) * dt
        f0, f1 = CHIRP["exc_f0"], CHIRP["exc_f1"]
        u = CHIRP["exc_amp"] * np.sin(2 * np.pi * (f0 * t + (f1 - f0) / (2 * T) * t * t))
        log = tuning.simulate_log(spec, u, dt, params=spec.params._replace(**truth))
        tuning.write_log(chirp, log)
        paths["chirp"] = chirp
        paths["chirp_source"] = "tuning.simulate_log"
    return paths


def check_combinations(result, truth_params) -> list[dict]:
    rows = []
    for c in result.combinations:
        combo = next(x for x in result.spec.combinations if x.name == c["name"])
        true = float(combo.fn(truth_params))
        err = (c["value"] - true) / true
        rows.append({"name": c["name"], "value": c["value"], "std_error": c["std_error"],
                     "truth": true, "rel_error": err,
                     "sigmas": (c["value"] - true) / c["std_error"] if c["std_error"] else math.inf,
                     "within_3pct": abs(err) <= 0.03,
                     "inside_3sigma": abs(c["value"] - true) <= 3 * c["std_error"]})
    return rows


def bench_motor(folder: str) -> dict:
    spec = tuning.motor_spec(load=LOAD)
    P0 = spec.params
    truth = {k: float(getattr(P0, k)) * f for k, f in TRUTH_FACTORS.items()}
    truth_params = P0._replace(**truth)
    t0 = time.perf_counter()
    paths = make_logs(folder, truth)
    t_logs = time.perf_counter() - t0
    load = lambda p: tuning.load_log(p, u_limit=spec.u_limit, resolution=spec.resolution)
    chirp, traj, held = load(paths["chirp"]), load(paths["trajectory"]), load(paths["setpoints"])

    t0, c0 = time.perf_counter(), time.process_time()
    alone = tuning.identify([traj], spec)
    t_alone, c_alone = time.perf_counter() - t0, time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    both = tuning.identify([chirp, traj], spec)
    t_both, c_both = time.perf_counter() - t0, time.process_time() - c0
    rows = check_combinations(both, truth_params)
    pred = tuning.predict(both, held).metrics
    nominal = tuning.predict(spec, held).metrics
    return {
        "truth": truth, "chirp_source": paths["chirp_source"], "seconds_making_logs": t_logs,
        "fit_45s_alone": {"seconds": t_alone, "cpu_seconds": c_alone, "steps": alone.fit["steps"],
                          "converged": alone.fit["converged"],
                          "combinations": check_combinations(alone, truth_params)},
        "fit_chirp_and_trajectory": {"seconds": t_both, "cpu_seconds": c_both,
                                     "steps": both.fit["steps"],
                                     "converged": both.fit["converged"],
                                     "residual_std": both.fit["residual_std"],
                                     "correlation_time": both.fit["correlation_time"],
                                     "values": both.values, "std_errors": both.std_errors,
                                     "logs": both.logs},
        "combinations": rows,
        "held_out_setpoints": {"identified": pred, "nominal": nominal},
        "targets": {
            "every_combination_within_3pct": all(r["within_3pct"] for r in rows),
            "every_truth_inside_3sigma": all(r["inside_3sigma"] for r in rows),
            "held_out_nrmse_le_5pct": pred["nrmse_q"] <= 0.05,
            "fit_45s_under_30s": t_alone < 30.0,
        },
    }


def bench_arm() -> dict:
    import jax

    loop, params = fj.puma_scenario(noise_sigma=1e-6)
    run = fj.simulate(loop, params, key=jax.random.key(0))
    q = np.asarray(run.trajectory.q)
    q = q + 1e-6 * np.random.default_rng(1).standard_normal(q.shape)
    t = np.arange(q.shape[0]) * loop.dt
    log = tuning.make_log(t, q, np.asarray(run.trajectory.Q), name="puma3 10 s")
    spec = tuning.puma_spec()
    t0 = time.perf_counter()
    result = tuning.identify([log], spec, segment=0.5, noise=1e-6)
    seconds = time.perf_counter() - t0
    rows = {}
    for n in result.fitted:
        true = float(getattr(fj.PUMA_EXACT, n))
        rows[n] = {"value": result.values[n], "std_error": result.std_errors[n], "truth": true,
                   "start": float(getattr(spec.params, n)),
                   "rel_error": (result.values[n] - true) / true}
    combos = check_combinations(result, fj.PUMA_EXACT)
    return {"seconds": seconds, "steps": result.fit["steps"], "params": rows,
            "combinations": combos,
            "statements": result.statements,
            "targets": {"masses_lengths_within_1pct": all(
                abs(rows[n]["rel_error"]) <= 0.01 for n in ("L2", "L3", "m2", "m3")),
                "arm_combinations_inside_3sigma": all(r["inside_3sigma"] for r in combos)}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the figures as JSON")
    ap.add_argument("--skip-arm", action="store_true")
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep the logs in DIR")
    args = ap.parse_args(argv)
    out = {"cpu_count": os.cpu_count(), "note": "other work shared the CPU (2 cores)"}
    if args.keep:
        os.makedirs(args.keep, exist_ok=True)
        out["motor"] = bench_motor(args.keep)
    else:
        with tempfile.TemporaryDirectory() as folder:
            out["motor"] = bench_motor(folder)
    m = out["motor"]
    print(f"chirp from {m['chirp_source']}; logs made in {m['seconds_making_logs']:.1f} s")
    a, b = m["fit_45s_alone"], m["fit_chirp_and_trajectory"]
    print(f"45-s log alone: {a['seconds']:.1f} s wall, {a['cpu_seconds']:.1f} s CPU "
          f"({a['steps']} steps); chirp + trajectory: {b['seconds']:.1f} s wall, "
          f"{b['cpu_seconds']:.1f} s CPU (CPU time counts every thread; wall time includes "
          "waiting for the cores other work held)")
    rows = {r["name"]: {"value": r["value"], "truth": r["truth"],
                        "err [%]": 100 * r["rel_error"], "σ": r["std_error"],
                        "err/σ": r["sigmas"]} for r in m["combinations"]}
    print(fj.format_table(rows, ".5g", "combination"))
    h = m["held_out_setpoints"]
    print(f"held-out set-points: NRMSE {h['identified']['nrmse_q']:.4f} (nominal model "
          f"{h['nominal']['nrmse_q']:.4f})")
    if not args.skip_arm:
        out["arm"] = bench_arm()
        a = out["arm"]
        print(f"arm: {a['seconds']:.1f} s, {a['steps']} steps")
        print(fj.format_table({n: {"value": r["value"], "truth": r["truth"], "start": r["start"],
                                   "err [%]": 100 * r["rel_error"]}
                               for n, r in a["params"].items()}, ".6g", "parameter"))
    targets = {**m["targets"], **(out.get("arm", {}).get("targets", {}))}
    for k, v in targets.items():
        print(f"  {'met ' if v else 'MISSED'}  {k}")
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
