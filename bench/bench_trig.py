#!/usr/bin/env python
"""``ClosedLoop(trig="poly")`` against libm, lone and batched, and batch sizes (issue 22).

PUMA, WSPD + rotation (``--kernel``, default exact), ``--T`` seconds at 1 ms. For each of
``--trig libm,poly`` (``loop.replace(trig=...)``, ``fpic_jax._trig``): a lone rollout and
a vmapped batch of B gain sets (bench_rollout's ranges) on ONE device (one ``jax.vmap`` of all
B sets; ``--B`` lists the sizes, so it also measures which batch size amortises best), timed
interleaved (min over ``--repeat`` rounds, wall clock and process CPU time). Reports ns per
set-step, lone / per-set, libm / poly, and what poly changes in the results: max |Δe| of the
lone rollout and max relative |Δ mean |e|| over the batch.

    python bench/bench_trig.py [--B 128,1024] [--json out.json]
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.insert(0, HERE)

from bench_native import SPREAD, batch_gains, loadavg  # noqa: E402
from bench_rollout import timed_interleaved  # noqa: E402

import fpic_jax as fj  # noqa: E402


def batch_fn(loop, params, axes):
    def one(ctrl):
        out = fj.rollout(loop, params._replace(control=ctrl))
        return jnp.mean(jnp.abs(out.trajectory.e)), out.status

    return jax.jit(jax.vmap(one, in_axes=(axes,)))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--T", type=float, default=2.0)
    p.add_argument("--kernel", default="exact")
    p.add_argument("--B", default="128,1024")
    p.add_argument("--trig", default="libm,poly")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--json", default=None)
    cfg = p.parse_args(argv)
    res = {"load_before": loadavg(), "T": cfg.T, "kernel": cfg.kernel, "runs": {}}
    loop0, params = fj.puma_scenario("wspd", "rotation", kernel=cfg.kernel, T=cfg.T)
    N = loop0.n_steps
    trigs = cfg.trig.split(",")
    loops = {t: loop0.replace(trig=t) for t in trigs}
    roll = jax.jit(fj.rollout, static_argnums=0)
    rolls = {t: functools.partial(roll, lp) for t, lp in loops.items()}
    e = {t: np.asarray(r(params).trajectory.e) for t, r in rolls.items()}
    if "poly" in e and "libm" in e:
        res["lone_max_abs_de"] = float(np.max(np.abs(e["poly"] - e["libm"])))
        print(f"lone rollout: max |e_poly - e_libm| = {res['lone_max_abs_de']:.2e} rad")
    calls = {f"lone_{t}": (lambda r=r: jax.block_until_ready(r(params)))
             for t, r in rolls.items()}
    for B in (int(b) for b in cfg.B.split(",")):
        cb = batch_gains(params.control, B, 0, SPREAD["puma"])
        shared, axes = fj.split_varying(cb)
        means = {}
        for t in trigs:
            f = batch_fn(loops[t], params, axes)
            t0 = time.perf_counter()
            m, _ = jax.block_until_ready(f(shared))
            print(f"  B={B} {t}: first call {time.perf_counter() - t0:.1f} s", flush=True)
            means[t] = np.asarray(m)
            calls[f"B{B}_{t}"] = lambda f=f, s=shared: jax.block_until_ready(f(s))
        if "poly" in means and "libm" in means:
            rel = np.abs(means["poly"] - means["libm"]) / np.abs(means["libm"])
            res["runs"][f"B{B}_mean_rel_diff"] = float(np.nanmax(rel))
    t = timed_interleaved(calls, cfg.repeat)
    out = {}
    for k, v in t.items():
        B = 1 if k.startswith("lone") else int(k[1:].split("_")[0])
        out[k] = {"min_s": v["min"], "cpu_min_s": v["cpu_min"],
                  "ns_per_set_step": v["min"] / (B * N) * 1e9,
                  "cpu_ns_per_set_step": v["cpu_min"] / (B * N) * 1e9}
    res["timing"] = out
    res["load_after"] = loadavg()
    for k, v in out.items():
        tr = k.split("_")[-1]
        lone = out[f"lone_{tr}"]["ns_per_set_step"]
        lone_cpu = out[f"lone_{tr}"]["cpu_ns_per_set_step"]
        ref = out.get(k.replace(tr, "libm"), v)
        print(f"  {k:12s} {v['ns_per_set_step']:8.0f} ns/set-step "
              f"(CPU {v['cpu_ns_per_set_step']:.0f})"
              f"   lone/per-set {lone / v['ns_per_set_step']:.2f} (CPU "
              f"{lone_cpu / v['cpu_ns_per_set_step']:.2f})   libm/poly "
              f"{ref['ns_per_set_step'] / v['ns_per_set_step']:.2f} (CPU "
              f"{ref['cpu_ns_per_set_step'] / v['cpu_ns_per_set_step']:.2f})")
    print(f"  load {res['load_before']} -> {res['load_after']}; batch mean |e| rel diff "
          f"{ {k: f'{v:.1e}' for k, v in res['runs'].items()} }")
    if cfg.json:
        from fpic_jax.files import write_json

        write_json(cfg.json, res)
    return res


if __name__ == "__main__":
    main()
