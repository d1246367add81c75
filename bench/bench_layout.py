#!/usr/bin/env python
"""The weighted sums' state layout (issue 22), old against new in one process.

Scenario: ``bench_rollout``'s (PUMA WSPD H = 200 + abstract rotation, δt = 1 ms, T = 10 s,
float64), for each kernel: the library's (rings ``(n, h_max)`` read as ``buf @ window``, soe state
``(n, K)``) and the old layout's (``bench/legacy_layout.py``: rings ``(h_max, n)``,
``window @ buf``, soe ``(K, n)``), timed interleaved. Reports the warm rollout and
value_and_grad (in Λ, λ, p, λ_a) times, ns per set-step, the ratios old/new and the largest
differences of the trajectories and gradients between the layouts, with the load average.

Usage::

    python bench/bench_layout.py [--T 10] [--repeat 7] [--kernels exact,soe] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [p for p in (HERE, os.path.dirname(HERE)) if p not in sys.path]

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from bench_rollout import _gains, _make_loss, timed_interleaved  # noqa: E402
from legacy_layout import OldExact, OldSoe, OldTaps  # noqa: E402

import fpic_jax as fj  # noqa: E402

OLD = {"exact": OldExact(), "soe": OldSoe(fj.soe_order()), "taps": OldTaps(200)}
NEW = {"exact": fj.Exact(), "soe": fj.Soe(fj.soe_order()), "taps": fj.Taps(200)}


def _compiled(loop, params):
    """Warm rollout (trajectory e) and value_and_grad of mean(e²), both compiled."""
    g0 = _gains(params)
    fwd = jax.jit(lambda p: fj.rollout(loop, p).trajectory.e).lower(params).compile()
    vg = jax.jit(jax.value_and_grad(_make_loss(loop, params))).lower(g0).compile()
    return (lambda: jax.block_until_ready(fwd(params))), (lambda: jax.block_until_ready(vg(g0)))


def bench_kernel(kernel, T, repeat):
    loop, params = fj.puma_scenario("wspd", "rotation", T=T)
    runs = {}
    for tag, k in (("new", NEW[kernel]), ("old", OLD[kernel])):
        runs[tag] = _compiled(*fj.with_kernel_choice(loop, params, k))
    fwd = timed_interleaved({t: r[0] for t, r in runs.items()}, repeat)
    vg = timed_interleaved({t: r[1] for t, r in runs.items()}, max(3, repeat // 2))
    e_new, e_old = runs["new"][0](), runs["old"][0]()
    (l_new, g_new), (l_old, g_old) = runs["new"][1](), runs["old"][1]()
    steps = loop.n_steps
    row = {
        "kernel": kernel, "steps": steps,
        "forward_s": {t: fwd[t]["min"] for t in runs},
        "value_and_grad_s": {t: vg[t]["min"] for t in runs},
        "ns_per_step": {t: 1e9 * fwd[t]["min"] / steps for t in runs},
        "max_abs_de": float(np.abs(np.asarray(e_new) - np.asarray(e_old)).max()),
        "e_bit_identical": bool(np.array_equal(e_new, e_old)),
        "loss_rel_diff": float(abs(l_new - l_old) / abs(l_old)),
        "grad_max_rel_diff": float(np.max(np.abs(g_new - g_old) / np.abs(g_old))),
    }
    row["speedup_forward"] = row["forward_s"]["old"] / row["forward_s"]["new"]
    row["speedup_grad"] = row["value_and_grad_s"]["old"] / row["value_and_grad_s"]["new"]
    row["grad_over_forward_new"] = row["value_and_grad_s"]["new"] / row["forward_s"]["new"]
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--T", type=float, default=10.0, help="horizon [s] (default 10)")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--kernels", default="exact,soe", help="of exact, soe, taps (taps(200))")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    load0 = [round(x, 2) for x in os.getloadavg()]
    rows = [bench_kernel(k, a.T, a.repeat) for k in a.kernels.split(",")]
    load1 = [round(x, 2) for x in os.getloadavg()]
    print(f"PUMA WSPD H=200 + rotation, T = {a.T:g} s, {os.cpu_count()} CPUs, load avg {load0} -> "
          f"{load1}, jax {jax.__version__}")
    print(f"{'kernel':7s} {'old ns/step':>11s} {'new ns/step':>11s} {'fwd old/new':>11s} "
          f"{'vg old [s]':>10s} {'vg new [s]':>10s} {'vg old/new':>10s} {'vg/fwd new':>10s} "
          f"{'max|Δe|':>9s} {'grad rel Δ':>10s}")
    for r in rows:
        print(f"{r['kernel']:7s} {r['ns_per_step']['old']:11.0f} {r['ns_per_step']['new']:11.0f} "
              f"{r['speedup_forward']:11.2f} {r['value_and_grad_s']['old']:10.3f} "
              f"{r['value_and_grad_s']['new']:10.3f} {r['speedup_grad']:10.2f} "
              f"{r['grad_over_forward_new']:10.2f} {r['max_abs_de']:9.1e} "
              f"{r['grad_max_rel_diff']:10.1e}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"load_start": load0, "load_end": load1, "T": a.T, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    jnp.zeros(())  # float64 is on (fpic_jax's import)
    main()
