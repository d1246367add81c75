#!/usr/bin/env python
"""Kernels of the weighted sums (issue 12): soe(K) and taps(M) against the exact ring buffer.

Sections (``--sections``, default all; JSON to ``--json``, a table on stdout):

``table``     the ℓ1 kernel error ``Σ_ℓ |C_ℓ^soe − C_ℓ|`` (relative to ``Σ C_ℓ``) per K, worst over
              p ∈ [0, 4], ε ∈ [1e-3, 10], H ∈ {20, 200, 2000} (Eq. 34) and α_FO ∈ [0, 1]
              (Eq. 10): the table ``fpic_jax._kernels.SOE_ERRORS`` that ``fj.soe_order(tol)``
              reads (``--print-table`` prints it as Python).
``accuracy``  full-length closed loops at float64, max |Δe| of soe (default K, and ``--Ks``)
              against exact: the Table II arm (T = 10 s) and the rig trajectory (T = 45 s), every
              block with a weighted sum (ws, wspd, foctc), p ∈ {0, 1, 2, 4} × H ∈ {20, 200,
              2000} in one vmapped run per (plant, block, kernel), h_max = 2000.
``float32``   the same loops at float32 (exact and soe) against exact at float64: what rates close
              to 1 do to the recursion's rounding.
``timing``    forward loss and ``value_and_grad`` (4 gains Λ, λ, p, λ_a) of mean(e²) on the arm
              (WSPD + rotation), exact vs soe, ``checkpoint`` K ∈ {0, 100, 1000}, H = 200 and
              2000; each soe figure with its max |Δe| against exact in the same run. Timed runs
              take ``/tmp/fpic-bench.lock`` (flock) themselves.

Usage::

    python bench/bench_kernels.py [--quick] [--sections table,accuracy,float32,timing]
                                  [--json bench/out/kernels.json]
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import fpic_jax as fj  # noqa: E402
from fpic_jax.files import write_json  # noqa: E402

LOCK = "/tmp/fpic-bench.lock"
PS = (0.0, 1.0, 2.0, 4.0)
HS = (20, 200, 2000)


def log(msg=""):
    print(msg, flush=True)


@contextlib.contextmanager
def bench_lock():
    """Hold the shared benchmark lock (timed runs never overlap)."""
    with open(LOCK, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


# -- table -------------------------------------------------------------------------------------


def _soe_taps(law, K, H):
    r, w, Z = fj.Soe(K).terms(law)
    ell = jnp.arange(H, dtype=float)
    return law.total() * (jnp.exp(ell[:, None] * jnp.log(r)[None, :]) @ w) / Z


def kernel_table(Ks, quick=False):
    p_grid = jnp.array([0.0, 1e-3, 0.1, 0.5, 1.0, 2.0, 3.0, 4.0])
    eps_grid = (1e-3, 0.1, 1.0, 10.0)
    alphas = jnp.array([0.0, 0.01, 0.3, 0.5, 0.8, 0.99, 1.0])
    Hs = (20, 200) if quick else HS
    out = {}
    for K in Ks:
        worst = {"power_law": 0.0, "fractional": 0.0}
        where = {}
        for H in Hs:
            for eps in eps_grid:
                def err(p, eps=eps, H=H, K=K):
                    law = fj.PowerLaw(p, eps, float(H))
                    return jnp.sum(jnp.abs(_soe_taps(law, K, H) - law.taps(H)))

                e = np.asarray(jax.jit(jax.vmap(err))(p_grid))
                if e.max() > worst["power_law"]:
                    worst["power_law"] = float(e.max())
                    where["power_law"] = {"H": H, "eps": eps, "p": float(p_grid[e.argmax()])}

            def ferr(a, H=H, K=K):
                law = fj.FractionalLaw(a, 4e-3, float(H))
                exact = law.taps(H)
                return jnp.sum(jnp.abs(_soe_taps(law, K, H) - exact)) / jnp.sum(exact)

            e = np.asarray(jax.jit(jax.vmap(ferr))(alphas))
            if e.max() > worst["fractional"]:
                worst["fractional"] = float(e.max())
                where["fractional"] = {"H": H, "alpha": float(alphas[e.argmax()])}
        out[K] = {"worst": max(worst.values()), **worst, "where": where}
        log(f"  K={K:3d}: Σ|ΔC| ≤ {out[K]['worst']:.2e} (Eq. 34 {worst['power_law']:.1e} at "
            f"{where.get('power_law')}, FO {worst['fractional']:.1e})")
    return out


def kernel_float32(N=11250, seed=0):
    """The weighted sum alone at float32 (exact and soe) against exact at float64, on a smooth
    random signal of N steps (a sum of sines plus noise, |x| ~ 1): relative max error."""
    rng = np.random.default_rng(seed)
    t = np.arange(N)[:, None] * 4e-3
    x64 = np.sin(2 * np.pi * 0.1 * t + rng.uniform(0, 6, (1, 2))) + 0.1 * rng.normal(size=(N, 2))
    out = {}
    for H in (200, 2000):
        for p in (0.0, 1.0, 2.0, 4.0):
            ref = np.asarray(jax.jit(lambda x, H=H, p=p: fj.weighted_sums(
                fj.Exact(), fj.PowerLaw(jnp.float64(p), 0.1, float(H)), H, x))(jnp.asarray(x64)))
            scale = np.abs(ref).max()
            row = {}
            for name, kern in (("exact", fj.Exact()), ("soe", fj.Soe(fj.soe_order()))):
                for dtype in (jnp.float64, jnp.float32):
                    law = fj.PowerLaw(jnp.asarray(p, dtype), jnp.asarray(0.1, dtype),
                                      jnp.asarray(float(H), dtype))
                    got = jax.jit(lambda x, kern=kern, law=law, H=H: fj.weighted_sums(
                        kern, law, H, x))(jnp.asarray(x64, dtype))
                    row[f"{name}@{jnp.dtype(dtype).name}"] = float(
                        np.abs(np.asarray(got, np.float64) - ref).max() / scale)
            out[f"H={H},p={p:g}"] = row
            log(f"  H={H:5d} p={p:g}: " + ", ".join(f"{k} {v:.1e}" for k, v in row.items()))
    return out


# -- closed loops --------------------------------------------------------------------------------


def _scenario(plant, controller, T, dtype="float64"):
    if plant == "arm":
        return fj.puma_scenario(controller, "rotation", T=T, h_max=max(HS), dtype=dtype)
    return fj.motor_scenario(controller, "rotation", T=T, h_max=max(HS), dtype=dtype)


def _grid_params(params):
    ps, Hs = np.meshgrid(np.array(PS), np.array(HS, float), indexing="ij")
    control = params.control._replace(p=jnp.asarray(ps.ravel()), H=jnp.asarray(Hs.ravel()))
    axes_c = type(params.control)(*[None] * len(params.control))._replace(p=0, H=0)
    axes = params._replace(control=axes_c, **{f: None for f in params._fields if f != "control"})
    return params._replace(control=control), axes, list(zip(ps.ravel(), Hs.ravel(), strict=True))


def grid_errors(loop, params):
    """``(P·H, N, n)`` errors e of the vmapped grid p × H (one compile)."""
    batch, axes, cases = _grid_params(params)
    run = jax.jit(jax.vmap(lambda b: fj.rollout(loop, b).trajectory.e, in_axes=(axes,)))
    return np.asarray(run(batch), dtype=np.float64), cases


def closed_loop_accuracy(Ks, T_arm, T_rig, dtypes=("float64",)):
    out = {}
    for plant, T in (("arm", T_arm), ("rig", T_rig)):
        for controller in ("ws", "wspd", "foctc"):
            loop, params = _scenario(plant, controller, T)
            t0 = time.perf_counter()
            e_ref, cases = grid_errors(loop, params)
            row = {"N": loop.n_steps, "max_abs_e_exact": float(np.nanmax(np.abs(e_ref)))}
            for dtype in dtypes:
                kernels = [("exact", None)] if dtype != "float64" else []
                kernels += [("soe", K) for K in Ks]
                for name, K in kernels:
                    lp, pp = _scenario(plant, controller, T, dtype)
                    if name == "soe":
                        lp, pp = fj.with_kernel_choice(lp, pp, "soe", soe_K=K)
                    e, _ = grid_errors(lp, pp)
                    de = np.abs(e - e_ref).reshape(len(cases), -1)
                    worst = int(np.nanargmax(de.max(axis=1)))
                    label = f"{fj.kernel_label(fj.block_kernel(lp.block))}@{dtype}"
                    row[label] = {
                        "max_abs_de": float(np.nanmax(de)),
                        "worst_case": {"p": float(cases[worst][0]), "H": int(cases[worst][1])},
                        "by_case": {f"p={p:g},H={int(H)}": float(d) for (p, H), d
                                    in zip(cases, de.max(axis=1), strict=True)},
                        "finite": bool(np.all(np.isfinite(e))),
                    }
                    log(f"  {plant:3s} {controller:5s} {label:18s} max|Δe| = "
                        f"{row[label]['max_abs_de']:.2e} rad (worst p={cases[worst][0]:g}, "
                        f"H={int(cases[worst][1])}; |e| ≤ {row['max_abs_e_exact']:.2e})")
            row["wall_s"] = time.perf_counter() - t0
            out[f"{plant}/{controller}"] = row
    return out


# -- timing ------------------------------------------------------------------------------------


def _timed(fn, arg, repeat):
    jax.block_until_ready(fn(arg))
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(arg))
        ts.append(time.perf_counter() - t0)
    return {"min": min(ts), "median": float(np.median(ts))}


def _gain_loss(loop, params):
    def loss(g):
        c = params.control._replace(Lambda=g[0], lam=g[1], p=g[2], lambda_a=g[3])
        return jnp.mean(fj.rollout(loop, params._replace(control=c)).trajectory.e ** 2)

    return loss


def timing(T, Hs, checkpoints, repeat, K=None):
    out = {}
    for H in Hs:
        loop, params = fj.puma_scenario("wspd", "rotation", T=T, H=float(H))
        soe_loop, soe_params = fj.with_kernel_choice(loop, params, "soe", soe_K=K)
        g0 = jnp.array([params.control.Lambda, params.control.lam, params.control.p,
                        params.control.lambda_a], float)
        e = {}
        for name, (lp, pp) in (("exact", (loop, params)), ("soe", (soe_loop, soe_params))):
            e[name] = np.asarray(jax.jit(lambda p, lp=lp: fj.rollout(lp, p).trajectory.e)(pp))
            for ck in checkpoints:
                lk = lp.replace(checkpoint=ck)
                fwd = jax.jit(_gain_loss(lk, pp)).lower(g0).compile()
                vg = jax.jit(jax.value_and_grad(_gain_loss(lk, pp))).lower(g0).compile()
                mem = vg.memory_analysis()
                with bench_lock():
                    tf = _timed(fwd, g0, repeat)
                    tg = _timed(vg, g0, repeat)
                key = f"H={H}/{name}/checkpoint={ck}"
                out[key] = {
                    "kernel": fj.kernel_label(fj.block_kernel(lp.block)),
                    "forward_s": tf, "value_and_grad_s": tg,
                    "ratio_grad_over_forward_min": tg["min"] / tf["min"],
                    "grad_temp_bytes": int(mem.temp_size_in_bytes),
                    "grad_temp_bytes_per_step": mem.temp_size_in_bytes / loop.n_steps,
                }
                log(f"  H={H:5d} {out[key]['kernel']:8s} ckpt={ck:5d}: forward "
                    f"{tf['min'] * 1e3:8.2f} ms, value_and_grad {tg['min'] * 1e3:8.2f} ms, "
                    f"ratio {out[key]['ratio_grad_over_forward_min']:.2f}, grad temp "
                    f"{mem.temp_size_in_bytes / 2**20:.1f} MiB")
        de = float(np.nanmax(np.abs(e["soe"] - e["exact"])))
        for ck in checkpoints:
            ex, so = out[f"H={H}/exact/checkpoint={ck}"], out[f"H={H}/soe/checkpoint={ck}"]
            so["max_abs_de_vs_exact"] = de
            so["forward_speedup_vs_exact"] = ex["forward_s"]["min"] / so["forward_s"]["min"]
            so["grad_speedup_vs_exact"] = (ex["value_and_grad_s"]["min"]
                                           / so["value_and_grad_s"]["min"])
        log(f"  H={H}: soe max|Δe| vs exact = {de:.2e} rad (same run)")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default="table,accuracy,float32,timing",
                    help="comma-separated; float32_kernel alone: the weighted sum only")
    ap.add_argument("--quick", action="store_true", help="short horizons, fewer cases")
    ap.add_argument("--Ks", default=None, help="soe K values for accuracy (default: the "
                    "default K)")
    ap.add_argument("--json", default="bench/out/kernels.json")
    ap.add_argument("--print-table", action="store_true")
    args = ap.parse_args(argv)
    sections = args.sections.split(",")
    default_K = fj.soe_order()
    Ks = [int(k) for k in args.Ks.split(",")] if args.Ks else [default_K]
    res = {
        "host": platform.node(), "cpus": os.cpu_count(), "jax": jax.__version__,
        "soe_tol": fj.SOE_TOL, "default_K": default_K,
        "note": "other work shared the 2-core CPU during these runs" if not args.quick else "",
    }
    if "table" in sections:
        log("== Σ|ΔC| of soe(K), worst over the registry's ranges ==")
        res["table"] = kernel_table((16, 24, 32, 40, 48, 56, 64, 72, 80) if not args.quick
                                    else (24, 40, 56), quick=args.quick)
        if args.print_table:
            log("SOE_ERRORS = {" + ", ".join(f"{K}: {v['worst']:.1e}"
                                              for K, v in res["table"].items()) + "}")
    T_arm, T_rig = (1.0, 3.0) if args.quick else (10.0, 45.0)
    if "accuracy" in sections:
        log(f"== closed-loop max|Δe|, float64 (arm T = {T_arm} s, rig T = {T_rig} s) ==")
        res["accuracy"] = closed_loop_accuracy(Ks, T_arm, T_rig)
    if "float32" in sections:
        log("== closed-loop max|Δe| at float32 against exact at float64 ==")
        log("  the weighted sum alone, relative max error against exact at float64:")
        res["float32_kernel"] = kernel_float32(2000 if args.quick else 11250)
        res["float32"] = closed_loop_accuracy([default_K], T_arm, T_rig, dtypes=("float32",))
    if "float32_kernel" in sections:
        res["float32_kernel"] = kernel_float32(2000 if args.quick else 11250)
    if "timing" in sections:
        log("== forward and value_and_grad, arm WSPD + rotation (under flock) ==")
        res["timing"] = timing(1.0 if args.quick else 10.0, (200, 2000),
                               (0, 100) if args.quick else (0, 100, 1000),
                               2 if args.quick else 5)
    if args.json:
        os.makedirs(os.path.dirname(args.json) or ".", exist_ok=True)
        write_json(args.json, res)
        log(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
