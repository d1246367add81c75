#!/usr/bin/env python
"""The weighted sum's adjoint (issue 22): ``value_and_grad`` with ``ClosedLoop.weights_adjoint``
(``fpic_jax._adjoint``: the weights' gradient by a probe and one FFT correlation, the history's
by a ring of pending cotangents, each step rematerialised from its packed carry) against plain
autodiff, in one process.

Scenario: ``bench_rollout``'s (PUMA WSPD + abstract rotation, δt = 1 ms, T = 10 s, float64): the
exact and soe kernels at H = 200 (and ``--H``), in (Λ, λ, p, λ_a), and taps(H) (the paper's
logits), in (Λ, λ, λ_a) and the H logits. Reports the warm forward pass, value_and_grad with the
adjoint and plain, grad/forward for each, the compiled temporary memory of each gradient per
step, and the largest difference of the two gradients relative to the largest component, with
the load. Each gradient is timed interleaved with the forward pass in its own rounds (the plain
one's GB of temporaries would otherwise slow the next call of the other).

Usage::

    python bench/bench_adjoint.py [--T 10] [--H 200,2000] [--kernels exact,soe,taps]
                                  [--repeat 5] [--json out.json]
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
from bench_rollout import _gains, _make_loss, memory_stats, timed_interleaved  # noqa: E402

import fpic_jax as fj  # noqa: E402


def _taps_loss(loop, params):
    """mean(e²) of (Λ, λ, λ_a, the M logits): taps' weights depend on the logits, not on p."""
    def loss(g):
        c = params.control._replace(Lambda=g[0], lam=g[1], lambda_a=g[2])
        p = params._replace(control=c, kernel=fj.TapsParams(g[3:]))
        return jnp.mean(fj.rollout(loop, p).trajectory.e ** 2)

    return loss


def bench_case(kernel, H, T, repeat):
    loop, params = fj.puma_scenario("wspd", "rotation", T=T, H=float(H), h_max=H,
                                    kernel=kernel)
    if kernel == "taps":
        c = params.control
        g0 = jnp.concatenate([jnp.array([c.Lambda, c.lam, c.lambda_a]), params.kernel.logits])
        make = _taps_loss
    else:
        g0, make = _gains(params), _make_loss
    fwd = jax.jit(make(loop, params)).lower(g0).compile()
    vg = {tag: jax.jit(jax.value_and_grad(make(loop.replace(weights_adjoint=on), params)))
          .lower(g0).compile() for tag, on in (("plain", False), ("adjoint", True))}
    forward = lambda: jax.block_until_ready(fwd(g0))
    forward()
    t, forwards = {}, []
    for tag in ("adjoint", "plain"):  # each gradient in rounds of its own, beside the forward
        call = lambda c=vg[tag]: jax.block_until_ready(c(g0))
        call()
        both = timed_interleaved({"forward": forward, tag: call}, repeat)
        t[tag] = both[tag]
        forwards.append(both["forward"])
    t["forward"] = min(forwards, key=lambda v: v["min"])
    (l_p, g_p), (l_a, g_a) = vg["plain"](g0), vg["adjoint"](g0)
    N = loop.n_steps
    mem = {k: memory_stats(c)["temp_size_in_bytes"] / N for k, c in vg.items()}
    return {
        "kernel": fj.kernel_label(loop.block.kernel), "H": H, "steps": N,
        "seconds": {k: v["min"] for k, v in t.items()},
        "grad_over_forward": {k: t[k]["min"] / t["forward"]["min"] for k in vg},
        "temp_bytes_per_step": mem,
        "loss_equal": bool(l_p == l_a),
        "grad_max_rel_diff": float(np.max(np.abs(g_a - g_p)) / np.max(np.abs(g_p))),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--T", type=float, default=10.0, help="horizon [s] (default 10)")
    ap.add_argument("--H", default="200", help="comma list of memory lengths (default 200)")
    ap.add_argument("--kernels", default="exact,soe,taps")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    load0 = [round(x, 2) for x in os.getloadavg()]
    rows = [bench_case(k, int(H), a.T, a.repeat) for k in a.kernels.split(",")
            for H in a.H.split(",")]
    load1 = [round(x, 2) for x in os.getloadavg()]
    print(f"PUMA WSPD + rotation, T = {a.T:g} s, {os.cpu_count()} CPUs, load avg {load0} -> "
          f"{load1}, jax {jax.__version__}")
    print(f"{'kernel':10s} {'H':>5s} {'fwd [s]':>8s} {'plain [s]':>9s} {'adj [s]':>8s} "
          f"{'plain/fwd':>9s} {'adj/fwd':>8s} {'plain B/step':>12s} {'adj B/step':>10s} "
          f"{'grad rel Δ':>10s}")
    for r in rows:
        s, q, m = r["seconds"], r["grad_over_forward"], r["temp_bytes_per_step"]
        print(f"{r['kernel']:10s} {r['H']:5d} {s['forward']:8.3f} {s['plain']:9.3f} "
              f"{s['adjoint']:8.3f} {q['plain']:9.2f} {q['adjoint']:8.2f} {m['plain']:12.0f} "
              f"{m['adjoint']:10.0f} {r['grad_max_rel_diff']:10.1e}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"load_start": load0, "load_end": load1, "T": a.T, "rows": rows}, f,
                      indent=1)


if __name__ == "__main__":
    main()
