#!/usr/bin/env python
"""Accelerator check (issue 14): rollout throughput at B = 1024, 16 384 and 65 536, a sweep and
a short tune, on JAX's default device (a GPU when there is one), each rollout figure with its
ratio to the 2-thread numba batch measured on the CPU in the same run.

Rollout: the PUMA arm, WSPD (H = 200) + abstract rotation, δt = 1 ms, T = 10 s (10 000 steps),
B gain sets (Λ∈[8,16], λ∈[15,40], p∈[1,3], λ_a∈[0.02,0.1], seed 0) through ``fj.map_batch``
reduced to mean/max |e| per set (numba's batch returns the same metrics). Throughput is in
set-steps per second (B · N / warm time). numba runs ``NUMBA_SETS`` sets on 2 threads (its
throughput is linear in B: one set per thread at a time) and the ratio is JAX / numba.
Sweep: ``tuning.sweep`` of a 32 × 32 Λ × λ grid over the rig's three loads (T = 45 s), warm =
the second call (its compile loaded from a persistent cache). Tune: CMA-ES
(``tuning.tune``) over the rig's trajectory objective (T = 20 s).

Usage: ``bench/device_check.sh`` (or ``python bench/device_check.py [--quick] [--json F]``).
``--quick`` (B = 64, 256; T = 0.5 s; a 4 × 4 sweep; 2 CMA-ES steps) checks on a CPU that the
script runs; its figures mean nothing for an accelerator.
"""

from __future__ import annotations

import argparse
import atexit
import os
import platform
import shutil
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))
os.environ.setdefault("NUMBA_NUM_THREADS", "2")

import jax  # noqa: E402
import numpy as np  # noqa: E402
from bench_rollout import BatchMetrics, timed  # noqa: E402

import fpic_jax as fj  # noqa: E402
from fpic_jax.files import check_output_path, write_json  # noqa: E402

#: Sets per vmap on an accelerator (bounds the per-chunk trajectory memory: ~2.4 MB a set).
ACCEL_CHUNK = 4096


def _gains(B, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.uniform(8.0, 16.0, B), rng.uniform(15.0, 40.0, B), rng.uniform(1.0, 3.0, B),
            rng.uniform(0.02, 0.1, B))


def rollout_check(T, sizes, numba_sets, repeat):
    loop, params = fj.puma_scenario("wspd", "rotation", T=T)
    N = loop.n_steps
    fn = BatchMetrics(loop, params._replace(control=None))
    accel = jax.devices()[0].platform != "cpu"
    rows = []
    for B in sizes:
        L, lam, p, la = _gains(B)
        ctrl = jax.tree_util.tree_map(lambda x, B=B: np.full((B,), float(x)), params.control)
        ctrl = ctrl._replace(Lambda=L, lam=lam, p=p, lambda_a=la, Lambda2=L)
        shared, axes = fj.split_varying(ctrl)
        chunk = min(B, ACCEL_CHUNK) if accel else None
        call = lambda shared=shared, axes=axes, chunk=chunk: jax.block_until_ready(
            fj.map_batch(fn, shared, axes, chunk=chunk))
        t0 = time.perf_counter()
        out = call()
        first = time.perf_counter() - t0
        warm = timed(call, repeat)["min"]
        ok = int(np.sum((np.asarray(out[2]) & fj.ERROR_MASK) == 0))
        rows.append({"B": B, "N": N, "first_call_s": first, "warm_s": warm,
                     "set_steps_per_s": B * N / warm, "ok_sets": ok})
        print(f"rollout B={B:6d}: first call {first:7.2f} s, warm {warm:8.4f} s, "
              f"{B * N / warm:10.4g} set-steps/s ({ok}/{B} sets ok)", flush=True)
    import numba
    import reference_numba

    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    L, lam, p, la = _gains(numba_sets)
    reference_numba.simulate_puma_numba_batch(L[:2], lam[:2], p[:2], la[:2], T=1e-3)  # compile
    t_nb = timed(lambda: reference_numba.simulate_puma_numba_batch(L, lam, p, la, T=T),
                 max(1, repeat - 1))["min"]
    nb = numba_sets * N / t_nb
    print(f"numba batch on the CPU ({numba.get_num_threads()} threads, {numba_sets} sets): "
          f"{t_nb:.3f} s, {nb:.4g} set-steps/s", flush=True)
    for r in rows:
        r["ratio_to_numba_2_threads"] = r["set_steps_per_s"] / nb
        print(f"  B={r['B']:6d}: {r['ratio_to_numba_2_threads']:8.2f} x numba (2 threads)")
    return {"T": T, "rows": rows, "numba": {"threads": numba.get_num_threads(),
                                           "sets": numba_sets, "s": t_nb,
                                           "set_steps_per_s": nb}}


def sweep_check(n, T):
    import tuning

    s = tuning.motor_scenarios(loads=("none", "1", "2"), T=T)
    names, points = tuning.grid_points({"Lambda": np.linspace(5, 80, n),
                                        "lam": np.linspace(20, 160, n)})
    # sweep() compiles on every call: the second one loads it from the persistent cache
    t0 = time.perf_counter()
    tuning.sweep(s, names, points, chunk=min(len(points), 1024))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = tuning.sweep(s, names, points, chunk=min(len(points), 1024))
    warm = time.perf_counter() - t0
    runs = len(points) * s.size
    rate = runs * s.loop.n_steps / warm
    print(f"sweep {len(points)} points x {s.size} loads, T = {T:g} s: first {first:.2f} s, "
          f"warm {warm:.3f} s, {rate:.4g} run-steps/s ({int(res.failed.sum())} failed runs)",
          flush=True)
    return {"points": len(points), "scenarios": s.size, "T": T, "first_s": first,
            "warm_s": warm, "run_steps_per_s": rate}


def tune_check(steps, popsize, T):
    import tuning

    s = tuning.motor_scenarios(loads=("none", "1", "2"), T=T)
    obj = tuning.make_objective(tuning.param_space(("Lambda", "lam", "p", "lambda_a")),
                                [tuning.Task(s, {"mu_e": 1.0, "e_max": 1.0})])
    t0 = time.perf_counter()
    r = tuning.tune(obj, method="cmaes", steps=steps, popsize=popsize, progress=False)
    total = time.perf_counter() - t0
    run_s = r.history["time"][-1] if r.history["time"] else float("nan")
    evals = r.history["evals"][-1]
    print(f"tune cmaes {steps} steps x {popsize}: compile {r.compile_time:.2f} s, run "
          f"{run_s:.3f} s ({evals / run_s:.4g} evaluations/s), total {total:.2f} s, loss "
          f"{r.initial_loss:.4g} -> {r.loss:.4g}", flush=True)
    return {"steps": steps, "popsize": popsize, "T": T, "compile_s": r.compile_time,
            "run_s": run_s, "evals_per_s": evals / run_s, "loss": r.loss}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="small sizes: checks on a CPU that the script runs")
    ap.add_argument("--json", default=None, metavar="FILE", help="write the figures as JSON")
    args = ap.parse_args(argv)
    if args.json:
        check_output_path(args.json, "--json")
    cache = tempfile.mkdtemp(prefix="fpic-device-check-xla-")  # for the sweep's second call
    atexit.register(shutil.rmtree, cache, True)
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    dev = jax.devices()[0]
    print(f"device: {dev.platform} {getattr(dev, 'device_kind', '')} x {len(jax.devices())}; "
          f"host {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"jax {jax.__version__}", flush=True)
    if args.quick:
        res = {"rollout": rollout_check(0.5, (64, 256), 16, 2), "sweep": sweep_check(4, 2.0),
               "tune": tune_check(2, 4, 1.0)}
    else:
        res = {"rollout": rollout_check(10.0, (1024, 16384, 65536), 64, 3),
               "sweep": sweep_check(32, 45.0), "tune": tune_check(10, 32, 20.0)}
    res["device"] = {"platform": dev.platform, "kind": getattr(dev, "device_kind", ""),
                     "count": len(jax.devices()), "quick": args.quick}
    if args.json:
        write_json(args.json, res)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
