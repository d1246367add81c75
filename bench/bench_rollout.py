#!/usr/bin/env python
"""Benchmark of the fpic-jax closed loop against plain NumPy and numba (same process, same scenario).

Scenario: PUMA arm, WSPD (H = 200) + abstract rotation, δt = 1 ms, T = 10 s (10,000 steps),
``loop, params = fpic_jax.puma_scenario("wspd", "rotation", kernel=k)``, float64, for each
kernel k of the weighted sum: ``exact`` (the ring buffer, O(H) a step) and ``soe`` (K windowed
sums of exponentials, O(K) a step; every figure with soe comes with its max |Δe| against exact
in the same run). The NumPy and numba peers keep the exact O(H) sum.

The host is split into one JAX device per core (``fpic_jax.use_host_devices``, before JAX
starts; ``--host-devices N``): the batch is sharded over them (``fpic_jax.map_batch`` with
``fpic_jax.split_varying``: only the leaves that vary are vmapped). A single rollout runs on
one device, as before.

Sections (each reports min / median over repeats, wall-clock, ``block_until_ready``):

1. JAX single rollout: compile time (first call − warm median) and warm run time, for
   ``jax.jit(fpic_jax.rollout, static_argnums=0)`` and ``fpic_jax.simulate(..., throw=False)``;
   float32 variant (speed, max |e32 − e64|), also with R = 1e3.
2. Plain NumPy per-step loop (``reference_numpy.simulate_puma_numpy``), optionally on a shorter
   horizon scaled linearly (``--numpy-T``; said so in the output).
3. numba (``reference_numba.simulate_puma_numba``) after warm-up.
4. Batch of B parameter sets (Λ∈[8,16], λ∈[15,40], p∈[1,3], λ_a∈[0.02,0.1], fixed seed):
   JAX ``map_batch`` (sharded ``vmap``) of the rollout reduced to per-set mean/max |e| (equal
   work to numba's batch, which also returns only metrics), per kernel; the exact kernel also on
   one device (the unsharded ``vmap``); ``fpic_jax.simulate_batch`` (full trajectories) and
   ``simulate_puma_numba_batch`` (numba ``prange``); agreement of mean |e| per set.
5. ``jax.value_and_grad`` of mean(e²) w.r.t. (Λ, λ, p, λ_a) vs the forward loss alone, with
   ``loop.replace(checkpoint=K)``, K ∈ (0, 100, 1000), per kernel; finite-difference check.
6. Compiled memory of the gradient (``memory_analysis().temp_size_in_bytes``) vs horizon
   T = 2.5, 5, 10, 20 s, without checkpointing, with K = 100, 1000 and K = round(√N) (exact);
   and per kernel vs the memory length H = 200, 2000 (T = 2.5 s, no checkpoint): bytes per step.

Usage::

    python bench/bench_rollout.py [--quick] [--batch 1024] [--kernels exact,soe] [--json out.json]

``--quick``: T = 1 s, B = 64, fewer repeats, K ∈ (0, 100), memory sweep T = 0.5, 1 s, no
``simulate``/``simulate_batch`` timings. Its run time is dominated by XLA/numba compilation
(about a minute on an idle 2-core machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.insert(0, HERE)


def _early_xla_flags(argv):
    """``--xla-small-while BYTES`` must reach XLA_FLAGS before JAX creates its CPU backend."""
    for j, a in enumerate(argv):
        val = None
        if a == "--xla-small-while" and j + 1 < len(argv):
            val = argv[j + 1]
        elif a.startswith("--xla-small-while="):
            val = a.split("=", 1)[1]
        if val is not None:
            flag = f"--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold={int(val)}"
            os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + flag).strip()


def _early_host_devices(argv):
    """``--host-devices N|auto`` (default auto: one per core), applied before JAX starts."""
    val = "auto"
    for j, a in enumerate(argv):
        if a == "--host-devices" and j + 1 < len(argv):
            val = argv[j + 1]
        elif a.startswith("--host-devices="):
            val = a.split("=", 1)[1]
    return val


_early_xla_flags(sys.argv[1:])

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import reference_numpy  # noqa: E402

import fpic_jax  # noqa: E402  (switches float64 on)

if __name__ == "__main__":  # before any JAX computation: one CPU device per core
    fpic_jax.use_host_devices(_early_host_devices(sys.argv[1:]))

# ----------------------------------------------------------------------------- helpers


def _now():
    return time.perf_counter()


def timed(fn, repeat):
    """Run ``fn`` ``repeat`` times; returns {"min", "median", "all"} in seconds."""
    ts = []
    for _ in range(repeat):
        t0 = _now()
        fn()
        ts.append(_now() - t0)
    return {"min": min(ts), "median": statistics.median(ts), "all": ts}


def timed_interleaved(fns, repeat):
    """Time each of ``fns`` (a dict of callables) ``repeat`` times, one of each per round, so
    every peer sees the same share of a machine that other work loads; {"min", "median", "all"}
    per name, in seconds."""
    ts = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            c0, t0 = time.process_time(), _now()
            fn()
            ts[k].append(_now() - t0)
            cpu[k].append(time.process_time() - c0)
    return {
        k: {"min": min(v), "median": statistics.median(v), "all": v, "cpu_min": min(cpu[k]),
            "cpu_all": cpu[k]}
        for k, v in ts.items()
    }


def jax_call(f, *args):
    return lambda: jax.block_until_ready(f(*args))


def fmt_s(x):
    if x is None or not math.isfinite(x):
        return "n/a"
    if x >= 1.0:
        return f"{x:8.3f} s "
    if x >= 1e-3:
        return f"{x * 1e3:8.2f} ms"
    return f"{x * 1e6:8.2f} us"


def fmt_bytes(b):
    if b is None:
        return "n/a"
    for unit, div in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if b >= div:
            return f"{b / div:8.2f} {unit}"
    return f"{b:8d} B  "


def log(msg=""):
    print(msg, flush=True)


def nanmax_abs(a):
    a = np.abs(np.asarray(a, dtype=np.float64))
    return float(np.nanmax(a)) if np.any(np.isfinite(a)) else float("nan")


def status_text(status, step):
    status, step = int(status), int(step)
    if status & fpic_jax.ERROR_MASK:
        return f"{fpic_jax.describe(status)} at step {step}"
    return "ok" if status == 0 else f"ok ({fpic_jax.describe(status)})"


def memory_stats(compiled):
    """The fields of ``Compiled.memory_analysis()`` (CompiledMemoryStats in jax 0.10.2)."""
    m = compiled.memory_analysis()
    if m is None:
        return None
    keys = (
        "temp_size_in_bytes",
        "argument_size_in_bytes",
        "output_size_in_bytes",
        "alias_size_in_bytes",
        "generated_code_size_in_bytes",
        "peak_memory_in_bytes",
    )
    return {k: int(getattr(m, k)) for k in keys if hasattr(m, k)}


#: kernel -> warm single-rollout callable (section 1), re-timed against numba in section 3
SINGLE_CALLS: dict = {}


def scenario(kernel="exact", **kw):
    """The benchmark's scenario with the weighted sum computed by ``kernel``."""
    return fpic_jax.puma_scenario("wspd", "rotation", kernel=kernel, **kw)


def kernel_name(loop):
    return fpic_jax.kernel_label(loop.block.kernel)


# ----------------------------------------------------------------------------- sections


def bench_single(cfg, res):
    log("== 1. JAX single rollout ==")
    loop, params = fpic_jax.puma_scenario("wspd", "rotation", T=cfg.T)
    N = loop.n_steps
    roll = jax.jit(fpic_jax.rollout, static_argnums=0)

    t0 = _now()
    out = jax.block_until_ready(roll(loop, params))
    first = _now() - t0
    warm = timed(jax_call(roll, loop, params), cfg.rep_jax)
    e64 = np.asarray(out.trajectory.e)
    tr = out.trajectory
    # Direct AOT measurement too (a fresh function object, so nothing is reused from the cache).
    t0 = _now()
    lowered = jax.jit(lambda lp, p: fpic_jax.rollout(lp, p), static_argnums=0).lower(loop, params)
    aot_lower = _now() - t0
    t0 = _now()
    lowered.compile()
    aot_compile = _now() - t0
    r = {
        "n_steps": N,
        "first_call_s": first,
        "compile_s": first - warm["median"],
        "aot_lower_s": aot_lower,
        "aot_compile_s": aot_compile,
        "warm": warm,
        "us_per_step_min": warm["min"] / N * 1e6,
        "status": status_text(out.status, out.status_step),
        "max_abs_e": nanmax_abs(e64),
        "max_norm_qdd_des": float(np.max(np.linalg.norm(np.asarray(tr.qdd_des), axis=1))),
        "max_norm_qdd_def": float(np.max(np.linalg.norm(np.asarray(tr.qdd_def), axis=1))),
        "max_norm_qdd": float(np.max(np.linalg.norm(np.asarray(tr.qdd), axis=1))),
        "max_abs_angle": nanmax_abs(tr.angle),
    }
    log(
        f"  rollout f64: first call {first:.2f} s, warm min {fmt_s(warm['min'])}, "
        f"median {fmt_s(warm['median'])}, status {r['status']}"
    )

    # simulate(): validation + its own jit; first call compiles again.
    if cfg.no_simulate:
        r["simulate"] = None
    else:
        _bench_simulate(cfg, r, loop, params)

    # float32 variant.
    loop32 = loop.replace(dtype="float32")
    t0 = _now()
    out32 = jax.block_until_ready(roll(loop32, params))
    first32 = _now() - t0
    warm32 = timed(jax_call(roll, loop32, params), cfg.rep_jax)
    e32 = np.asarray(out32.trajectory.e, dtype=np.float64)
    r["float32"] = {
        "first_call_s": first32,
        "compile_s": first32 - warm32["median"],
        "warm": warm32,
        "status": status_text(out32.status, out32.status_step),
        "max_abs_dev_e": nanmax_abs(e32 - e64),
        "max_abs_e": nanmax_abs(e32),
        "max_abs_angle": nanmax_abs(out32.trajectory.angle),
        "max_abs_dev_angle": nanmax_abs(
            np.asarray(out32.trajectory.angle, np.float64) - np.asarray(tr.angle)
        ),
    }
    log(
        f"  rollout f32 (R=1e6): warm min {fmt_s(warm32['min'])}, status {r['float32']['status']}, "
        f"max|e32-e64| {r['float32']['max_abs_dev_e']:.3e} (max|e64| {r['max_abs_e']:.3e}); "
        f"max|angle| f64 {r['max_abs_angle']:.3e}, f32 {r['float32']['max_abs_angle']:.3e}"
    )

    # float32 with R = 1e3 (R is traced: no recompilation); compared with float64 at R = 1e3.
    params_r3 = fpic_jax.with_overrides(params, R=1e3)
    o64 = jax.block_until_ready(roll(loop, params_r3))
    o32 = jax.block_until_ready(roll(loop32, params_r3))
    warm32r = timed(jax_call(roll, loop32, params_r3), cfg.rep_jax)
    e64r = np.asarray(o64.trajectory.e)
    e32r = np.asarray(o32.trajectory.e, dtype=np.float64)
    r["float32_R1e3"] = {
        "warm": warm32r,
        "status_f64": status_text(o64.status, o64.status_step),
        "status_f32": status_text(o32.status, o32.status_step),
        "max_abs_dev_e": nanmax_abs(e32r - e64r),
        "max_abs_e_f64": nanmax_abs(e64r),
        "max_abs_dev_e_vs_R1e6_f64": nanmax_abs(e64r - e64),
        "max_abs_angle_f64": nanmax_abs(o64.trajectory.angle),
        "max_abs_angle_f32": nanmax_abs(o32.trajectory.angle),
    }
    rr = r["float32_R1e3"]
    log(
        f"  rollout f32 (R=1e3): status f64 {rr['status_f64']}, f32 {rr['status_f32']}, "
        f"max|e32-e64| {rr['max_abs_dev_e']:.3e}; max|angle| f64 {rr['max_abs_angle_f64']:.3e}, "
        f"f32 {rr['max_abs_angle_f32']:.3e}; |e(R=1e3)-e(R=1e6)| f64 {rr['max_abs_dev_e_vs_R1e6_f64']:.3e}"
    )
    # the other kernels of the weighted sum: speed, and max |Δe| against exact in this run
    r["kernels"] = {
        "exact": {"label": kernel_name(loop), "warm": warm, "first_call_s": first,
                  "max_abs_dev_e_vs_exact": 0.0, "status": r["status"]}
    }
    SINGLE_CALLS["exact"] = jax_call(roll, loop, params)
    for k in cfg.kernels:
        if k == "exact":
            continue
        loop_k, params_k = scenario(k, T=cfg.T)
        t0 = _now()
        out_k = jax.block_until_ready(roll(loop_k, params_k))
        first_k = _now() - t0
        warm_k = timed(jax_call(roll, loop_k, params_k), cfg.rep_jax)
        SINGLE_CALLS[k] = jax_call(roll, loop_k, params_k)
        rk = r["kernels"][k] = {
            "label": kernel_name(loop_k),
            "warm": warm_k,
            "first_call_s": first_k,
            "status": status_text(out_k.status, out_k.status_step),
            "max_abs_dev_e_vs_exact": nanmax_abs(np.asarray(out_k.trajectory.e) - e64),
        }
        log(
            f"  rollout f64, kernel {rk['label']}: warm min {fmt_s(warm_k['min'])}, "
            f"status {rk['status']}, max|e-e_exact| {rk['max_abs_dev_e_vs_exact']:.2e}"
        )
    res["jax_single"] = r
    return e64, loop, params


def _bench_simulate(cfg, r, loop, params):
    t0 = _now()
    jax.block_until_ready(fpic_jax.simulate(loop, params, throw=False))
    sim_first = _now() - t0
    sim = timed(
        lambda: jax.block_until_ready(fpic_jax.simulate(loop, params, throw=False)), cfg.rep_jax
    )
    r["simulate"] = {"first_call_s": sim_first, "compile_s": sim_first - sim["median"], "warm": sim}
    log(f"  simulate(throw=False): first call {sim_first:.2f} s, warm min {fmt_s(sim['min'])}")


def bench_numpy(cfg, res, e_jax):
    log("== 2. plain NumPy loop ==")
    T_np = cfg.numpy_T if cfg.numpy_T else cfg.T
    N_np = int(round(T_np / 1e-3))
    N = int(round(cfg.T / 1e-3))
    holder = {}

    def run():
        holder["out"] = reference_numpy.simulate_puma_numpy("wspd", "rotation", T=T_np)

    t = timed(run, cfg.rep_numpy)
    scale = N / N_np
    r = {
        "T_run": T_np,
        "n_steps_run": N_np,
        "scale": scale,
        "run": t,
        "scaled_min": t["min"] * scale,
        "scaled_median": t["median"] * scale,
        "us_per_step_min": t["min"] / N_np * 1e6,
        "max_abs_dev_e_vs_jax": nanmax_abs(holder["out"]["e"] - e_jax[:N_np]),
    }
    note = f" (ran T={T_np:g} s, scaled x{scale:g})" if scale != 1 else ""
    log(
        f"  numpy: min {fmt_s(r['scaled_min'])}{note}, max|e-e_jax| {r['max_abs_dev_e_vs_jax']:.2e}"
    )
    res["numpy"] = r


def bench_numba(cfg, res, e_jax):
    log("== 3. numba ==")
    import reference_numba  # the optional ``bench`` extra; imported where it is used
    t0 = _now()
    reference_numba.simulate_puma_numba("wspd", "rotation", T=1e-3)
    comp = _now() - t0
    holder = {}

    def run():
        holder["out"] = reference_numba.simulate_puma_numba("wspd", "rotation", T=cfg.T)

    run()  # warm
    # interleaved with the JAX rollouts of section 1, so both see the machine's load alike
    times = timed_interleaved({"numba": run, **SINGLE_CALLS}, cfg.rep_numba)
    t = times.pop("numba")
    for k, tk in times.items():
        log(f"  jax {k} (interleaved with numba): warm min {fmt_s(tk['min'])}")
    N = int(round(cfg.T / 1e-3))
    r = {
        "compile_s": comp,
        "run": t,
        "jax_interleaved": times,
        "us_per_step_min": t["min"] / N * 1e6,
        "max_abs_dev_e_vs_jax": nanmax_abs(holder["out"]["e"] - e_jax),
    }
    log(
        f"  numba: compile {comp:.2f} s, min {fmt_s(t['min'])}, median {fmt_s(t['median'])}, "
        f"max|e-e_jax| {r['max_abs_dev_e_vs_jax']:.2e}"
    )
    res["numba"] = r


def bench_batch(cfg, res, loop, params):
    B = cfg.batch
    log(f"== 4. batch of B={B} parameter sets ==")
    import reference_numba  # the optional ``bench`` extra; imported where it is used
    rng = np.random.default_rng(cfg.seed)
    L = rng.uniform(8.0, 16.0, B)
    lam = rng.uniform(15.0, 40.0, B)
    p = rng.uniform(1.0, 3.0, B)
    la = rng.uniform(0.02, 0.1, B)
    N = loop.n_steps

    # JAX: map_batch over the gain sets, metrics only. The control leaves are stacked (B,) and
    # split_varying keeps batched only those that vary (Λ, λ, p, λ_a, Λ₂); the rest, and every
    # plant/model/reference leaf, is shared (in_axes None). Sharded over every host device.
    base = params.control
    ctrl_b = jax.tree_util.tree_map(lambda x: np.full((B,), float(x)), base)
    ctrl_b = ctrl_b._replace(Lambda=L, lam=lam, p=p, lambda_a=la, Lambda2=L)
    shared, axes = fpic_jax.split_varying(ctrl_b)
    varied = [k for k, a in axes._asdict().items() if a == 0]
    n_dev = len(jax.devices())

    def prepare_jax(kernel, devices=None):
        loop_k, params_k = scenario(kernel, T=cfg.T)
        fn = BatchMetrics(loop_k, params_k._replace(control=None))
        call = lambda: jax.block_until_ready(
            fpic_jax.map_batch(fn, shared, axes, devices=devices, chunk=cfg.chunk)
        )
        t0 = _now()
        out = call()
        first = _now() - t0
        n_used = n_dev if devices is None else len(devices)
        log(
            f"  jax map_batch ({kernel_name(loop_k)}, {n_used} device(s), vmapped "
            f"{','.join(varied)}): first call (incl. compile) {first:.2f} s"
        )
        info = {"label": kernel_name(loop_k), "devices": n_used, "first_call_s": first}
        return info, tuple(np.asarray(x) for x in out), call

    jax_runs, metrics, calls = {}, {}, {}
    for k in cfg.kernels:
        jax_runs[k], metrics[k], calls[k] = prepare_jax(k)
    if n_dev > 1 and not cfg.no_one_device:
        jax_runs["exact_one_device"], _, calls["exact_one_device"] = prepare_jax(
            "exact", devices=jax.devices()[:1]
        )
    mean_j, max_j, st_j = metrics["exact"]

    # numba parallel batch.
    t0 = _now()
    reference_numba.simulate_puma_numba_batch(L[:2], lam[:2], p[:2], la[:2], T=1e-3)
    ncomp = _now() - t0
    holder = {}

    def run_nb():
        holder["out"] = reference_numba.simulate_puma_numba_batch(L, lam, p, la, T=cfg.T)

    run_nb()  # warm
    # interleaved: every peer is timed in each round, so they share the machine's load alike
    times = timed_interleaved({**calls, "numba": run_nb}, cfg.rep_batch)
    for k, t in times.items():
        if k != "numba":
            jax_runs[k]["warm"] = t
            log(f"  jax {k}: warm min {fmt_s(t['min'])}, median {fmt_s(t['median'])}, "
                f"CPU time min {fmt_s(t['cpu_min'])}")
    tnb = times["numba"]
    nb = holder["out"]
    log(
        f"  numba prange ({_numba_threads()} threads): compile {ncomp:.2f} s, "
        f"min {fmt_s(tnb['min'])}, median {fmt_s(tnb['median'])}, CPU time min {fmt_s(tnb['cpu_min'])}"
    )

    ok_j = (st_j & fpic_jax.ERROR_MASK) == 0
    ok_n = nb["status"] == 0
    both = ok_j & ok_n
    rel = np.abs(mean_j[both] - nb["mean_abs_e"][both]) / np.abs(nb["mean_abs_e"][both])
    rel_max = np.abs(max_j[both] - nb["max_abs_e"][both]) / np.abs(nb["max_abs_e"][both])
    r = {
        "B": B,
        "n_steps": N,
        "seed": cfg.seed,
        "devices": n_dev,
        "chunk": cfg.chunk,
        "vmapped_leaves": varied,
        "jax_vmap_metrics": jax_runs["exact"],
        "jax_by_kernel": jax_runs,
        "numba_parallel": {"compile_s": ncomp, "run": tnb, "threads": _numba_threads()},
        "n_ok_jax": int(ok_j.sum()),
        "n_ok_numba": int(ok_n.sum()),
        "status_agree": bool(np.all(ok_j == ok_n)),
        "mean_abs_e_max_rel_diff": float(rel.max()) if rel.size else float("nan"),
        "max_abs_e_max_rel_diff": float(rel_max.max()) if rel_max.size else float("nan"),
        "mean_abs_e_range": [float(np.nanmin(mean_j)), float(np.nanmax(mean_j))],
    }
    r["agree_1e-8"] = bool(r["status_agree"] and r["mean_abs_e_max_rel_diff"] <= 1e-8)
    for k, (mk, xk, sk) in metrics.items():  # every kernel against exact, per set
        ok = both & ((sk & fpic_jax.ERROR_MASK) == 0)
        jax_runs[k]["mean_abs_e_max_abs_diff_vs_exact"] = (
            float(np.max(np.abs(mk[ok] - mean_j[ok]))) if ok.any() else float("nan")
        )
        jax_runs[k]["max_abs_e_max_abs_diff_vs_exact"] = (
            float(np.max(np.abs(xk[ok] - max_j[ok]))) if ok.any() else float("nan")
        )
    log(
        f"  agreement: ok sets jax {r['n_ok_jax']}/{B}, numba {r['n_ok_numba']}/{B}, "
        f"max rel diff of mean|e| {r['mean_abs_e_max_rel_diff']:.2e}, of max|e| "
        f"{r['max_abs_e_max_rel_diff']:.2e}"
    )

    # The public API: simulate_batch over stack_params (every leaf batched, full trajectories).
    if not cfg.no_simulate_batch:
        items = [
            fpic_jax.with_overrides(
                params,
                Lambda=float(L[b]),
                lam=float(lam[b]),
                p=float(p[b]),
                lambda_a=float(la[b]),
                Lambda2=float(L[b]),
            )
            for b in range(B)
        ]
        stacked = fpic_jax.stack_params(items)
        holder = {}

        def run_sb():
            out = fpic_jax.simulate_batch(loop, stacked)
            holder["out"] = jax.block_until_ready(out)
            del out

        t0 = _now()
        run_sb()
        sb_first = _now() - t0
        sb = timed(run_sb, cfg.rep_simulate_batch)
        e_sb = np.asarray(holder["out"].trajectory.e)
        mean_sb = np.mean(np.abs(e_sb), axis=(1, 2))
        holder.clear()
        d = np.abs(mean_sb[both] - nb["mean_abs_e"][both]) / np.abs(nb["mean_abs_e"][both])
        r["jax_simulate_batch"] = {
            "first_call_s": sb_first,
            "warm": sb,
            "mean_abs_e_max_rel_diff_vs_numba": float(d.max()) if d.size else float("nan"),
        }
        log(
            f"  jax simulate_batch (full trajectories): first {sb_first:.2f} s, warm min "
            f"{fmt_s(sb['min'])}, rel diff vs numba {r['jax_simulate_batch']['mean_abs_e_max_rel_diff_vs_numba']:.2e}"
        )
    res["batch"] = r


@dataclasses.dataclass(frozen=True)
class BatchMetrics:
    """One gain set's mean and max |e| and status (hashable: map_batch caches its compile)."""

    loop: object
    rest: object  #: LoopParams without its control field (shared by every set)

    def __hash__(self):
        return hash(self.loop)

    def __eq__(self, other):
        return isinstance(other, BatchMetrics) and self.loop == other.loop and self.rest is other.rest

    def __call__(self, control):
        out = fpic_jax.rollout(self.loop, self.rest._replace(control=control))
        ae = jnp.abs(out.trajectory.e)
        return jnp.mean(ae), jnp.max(ae), out.status


def _numba_threads():
    try:
        import numba

        return int(numba.get_num_threads())
    except Exception:  # pragma: no cover
        return -1


def _make_loss(loop, params):
    def loss(g):
        c = params.control._replace(Lambda=g[0], lam=g[1], p=g[2], lambda_a=g[3])
        out = fpic_jax.rollout(loop, params._replace(control=c))
        return jnp.mean(out.trajectory.e**2)

    return loss


_GRAD_CACHE: dict = {}


def compiled_grad(T, K, kernel="exact", H=None):
    """AOT-compiled value_and_grad of the loss for horizon T and checkpoint K (cached)."""
    key = (float(T), int(K), kernel, H)
    if key not in _GRAD_CACHE:
        kw = {} if H is None else {"H": float(H)}
        loop, params = scenario(kernel, T=T, checkpoint=K, **kw)
        g0 = _gains(params)
        lowered = jax.jit(jax.value_and_grad(_make_loss(loop, params))).lower(g0)
        t0 = _now()
        comp = lowered.compile()
        _GRAD_CACHE[key] = (comp, _now() - t0, loop.n_steps)
    return _GRAD_CACHE[key]


def _gains(params):
    c = params.control
    return jnp.array([c.Lambda, c.lam, c.p, c.lambda_a], dtype=jnp.float64)


def bench_grad(cfg, res):
    log("== 5. value_and_grad vs forward ==")
    res["grad"] = _grad_for(cfg, "exact")
    for k in cfg.kernels:
        if k != "exact":
            res.setdefault("grad_kernels", {})[k] = _grad_for(cfg, k, res["grad"])


def _grad_for(cfg, kernel, exact=None):
    loop0, params = scenario(kernel, T=cfg.T)
    label = kernel_name(loop0)
    g0 = _gains(params)
    N = loop0.n_steps
    out = {"label": label, "n_steps": N, "gains": ["Lambda", "lam", "p", "lambda_a"], "by_K": {}}
    grads = {}
    fwd0 = None
    for K in cfg.Ks:
        loop = loop0.replace(checkpoint=K)
        if fwd0 is None or cfg.forward_each_K:
            loss = _make_loss(loop, params)
            t0 = _now()
            fwd = jax.jit(loss).lower(g0).compile()
            fwd_comp = _now() - t0
            jax.block_until_ready(fwd(g0))
            tf = timed(jax_call(fwd, g0), cfg.rep_grad)
        else:  # --quick: the plain forward (K only matters in reverse mode) as the denominator
            fwd_comp, tf = float("nan"), fwd0
        vg, vg_comp, _ = compiled_grad(cfg.T, K, kernel)
        val, grad = jax.block_until_ready(vg(g0))
        tg = timed(jax_call(vg, g0), cfg.rep_grad)
        if fwd0 is None:
            fwd0 = tf
        grads[K] = np.asarray(grad)
        eff = (
            "plain scan"
            if (K <= 0 or K >= N)
            else f"{N // K} chunks of {K}" + (f" + {N % K}" if N % K else "")
        )
        out["by_K"][str(K)] = {
            "scan": eff,
            "forward_compile_s": fwd_comp,
            "grad_compile_s": vg_comp,
            "forward": tf,
            "grad": tg,
            "ratio_grad_over_forward_min": tg["min"] / tf["min"],
            "ratio_grad_over_forward_median": tg["median"] / tf["median"],
            "ratio_grad_over_plain_forward_min": tg["min"] / fwd0["min"],
            "loss": float(val),
            "grad_value": [float(x) for x in grad],
        }
        rK = out["by_K"][str(K)]
        if exact is not None and str(K) in exact["by_K"]:
            ge = np.asarray(exact["by_K"][str(K)]["grad_value"])
            rK["grad_max_rel_diff_vs_exact"] = float(
                np.max(np.abs(grads[K] - ge) / np.maximum(np.abs(ge), 1e-300))
            )
        log(
            f"  {label} K={K:5d} ({eff}): forward min {fmt_s(tf['min'])}, grad min "
            f"{fmt_s(tg['min'])}, ratio {rK['ratio_grad_over_forward_min']:.2f}  "
            f"(compile fwd {fwd_comp:.1f} s, grad {vg_comp:.1f} s)"
        )
        rK["forward_is_plain_scan"] = tf is fwd0
    ref = grads[cfg.Ks[0]]
    out["grad_max_rel_diff_across_K"] = float(
        max(np.max(np.abs(gk - ref) / np.maximum(np.abs(ref), 1e-300)) for gk in grads.values())
    )

    # Central finite differences of the forward loss (float64), relative step 1e-5.
    loss0 = jax.jit(_make_loss(loop0, params))
    fd = []
    for j in range(4):
        h = 1e-5 * abs(float(g0[j]))
        up = float(loss0(g0.at[j].add(h)))
        dn = float(loss0(g0.at[j].add(-h)))
        fd.append((up - dn) / (2 * h))
    fd = np.array(fd)
    out["finite_difference"] = [float(x) for x in fd]
    out["fd_max_rel_diff"] = float(np.max(np.abs(fd - ref) / np.maximum(np.abs(ref), 1e-300)))
    log(
        f"  {label}: grad = {np.array2string(ref, precision=4)}; FD rel diff "
        f"{out['fd_max_rel_diff']:.1e}; across K {out['grad_max_rel_diff_across_K']:.1e}"
    )
    return out


def bench_memory_H(cfg, res):
    """Compiled temp memory of value_and_grad (no checkpoint) per step, at two memory lengths."""
    log("== 7. compiled memory of value_and_grad vs memory length H ==")
    rows = []
    T = cfg.memH_T
    N = int(round(T / 1e-3))
    for k in cfg.kernels:
        for H in cfg.mem_H:
            comp, ctime, _ = compiled_grad(T, 0, k, H)
            m = memory_stats(comp) or {}
            label = kernel_name(scenario(k, T=T, H=float(H))[0])
            rows.append({"kernel": k, "label": label, "H": H, "T": T, "n_steps": N,
                         "compile_s": ctime, **m,
                         "bytes_per_step": m.get("temp_size_in_bytes", 0) / N})
            log(f"  {label:>8s} H={H:5d}: temp {fmt_bytes(m.get('temp_size_in_bytes'))} = "
                f"{rows[-1]['bytes_per_step']:.0f} B/step (compile {ctime:.1f} s)")
    res["memory_H"] = {"T": T, "rows": rows}


def bench_memory(cfg, res):
    log("== 6. compiled memory of value_and_grad vs horizon ==")
    rows = []
    for T in cfg.mem_T:
        N = int(round(T / 1e-3))
        for label in cfg.mem_K:
            K = int(round(math.sqrt(N))) if label == "sqrt" else int(label)
            comp, ctime, _ = compiled_grad(T, K)
            m = memory_stats(comp)
            rows.append(
                {
                    "T": T,
                    "n_steps": N,
                    "K_label": str(label),
                    "K": K,
                    "compile_s": ctime,
                    **(m or {}),
                }
            )
            log(
                f"  T={T:5.2f} s  K={str(label):>5s} ({K:4d}): temp {fmt_bytes(m['temp_size_in_bytes'])}"
                f"  (compile {ctime:.1f} s)"
            )
    growth = {}
    for label in cfg.mem_K:
        sel = [r for r in rows if r["K_label"] == str(label)]
        a, b = sel[0], sel[-1]
        ratio = b["temp_size_in_bytes"] / max(a["temp_size_in_bytes"], 1)
        slope = math.log(ratio) / math.log(b["n_steps"] / a["n_steps"])
        growth[str(label)] = {
            "ratio": ratio,
            "horizon_ratio": b["n_steps"] / a["n_steps"],
            "loglog_slope": slope,
            "bytes_per_extra_step": (b["temp_size_in_bytes"] - a["temp_size_in_bytes"])
            / (b["n_steps"] - a["n_steps"]),
        }
    res["memory"] = {
        "metric": "temp_size_in_bytes of jax.jit(value_and_grad).lower().compile()"
        ".memory_analysis()",
        "rows": rows,
        "growth": growth,
    }


# ----------------------------------------------------------------------------- report


def report(cfg, res):
    W = 100
    log()
    log("=" * W)
    log(
        f"fpic-jax rollout benchmark   PUMA, WSPD H=200 + rotation, dt=1 ms, T={cfg.T:g} s "
        f"({int(round(cfg.T / 1e-3))} steps), float64{'   [--quick]' if cfg.quick else ''}"
    )
    env = res["env"]
    log(
        f"jax {env['jax']} ({env['backend']}), numba {env['numba']}, numpy {env['numpy']}, "
        f"{env['cpu_count']} CPUs, load avg at start {env['loadavg_start']}, end {env.get('loadavg_end')}"
    )
    log(f"XLA_FLAGS={env['XLA_FLAGS']!r}")
    log("=" * W)
    log(f"{'what':52s} {'min':>11s} {'median':>11s}  notes")
    log("-" * W)

    def row(name, t_min, t_med, note=""):
        log(f"{name:52s} {fmt_s(t_min):>11s} {fmt_s(t_med):>11s}  {note}")

    s = res.get("jax_single")
    if s:
        row(
            "JAX rollout f64 (jit, warm)",
            s["warm"]["min"],
            s["warm"]["median"],
            f"{s['us_per_step_min']:.2f} us/step, {s['status']}",
        )
        row(
            "JAX rollout f64 compile (first - warm median)",
            s["compile_s"],
            None,
            f"AOT: trace+lower {s['aot_lower_s']:.2f} s + compile {s['aot_compile_s']:.2f} s",
        )
        for k, kr in s.get("kernels", {}).items():
            if k == "exact":
                continue
            row(
                f"JAX rollout f64, kernel {kr['label']} (warm)",
                kr["warm"]["min"],
                kr["warm"]["median"],
                f"{kr['status']}; max|e - e_exact| = {kr['max_abs_dev_e_vs_exact']:.2g} rad",
            )
        sim = s["simulate"]
        if sim:
            row(
                "JAX simulate(throw=False) (warm, incl. validate)",
                sim["warm"]["min"],
                sim["warm"]["median"],
                f"compile {sim['compile_s']:.2f} s",
            )
        f32 = s["float32"]
        row(
            "JAX rollout f32, R=1e6 (warm)",
            f32["warm"]["min"],
            f32["warm"]["median"],
            f"{f32['status']}; max|e32-e64| = {f32['max_abs_dev_e']:.3g} rad (max|e| {s['max_abs_e']:.3g}); "
            f"max angle {s['max_abs_angle']:.2g} rad",
        )
        r3 = s["float32_R1e3"]
        row(
            "JAX rollout f32, R=1e3 (warm)",
            r3["warm"]["min"],
            r3["warm"]["median"],
            f"f64 {r3['status_f64']}, f32 {r3['status_f32']}; max|e32-e64| = {r3['max_abs_dev_e']:.3g} rad; "
            f"max angle {r3['max_abs_angle_f64']:.2g} rad",
        )
    n = res.get("numpy")
    if n:
        note = f"{n['us_per_step_min']:.1f} us/step"
        if n["scale"] != 1:
            note += f"; ran T={n['T_run']:g} s, scaled x{n['scale']:g} (linear)"
        row("NumPy per-step loop", n["scaled_min"], n["scaled_median"], note)
    nb = res.get("numba")
    if nb:
        row(
            "numba (warm)",
            nb["run"]["min"],
            nb["run"]["median"],
            f"{nb['us_per_step_min']:.2f} us/step; compile {nb['compile_s']:.2f} s",
        )
        for k, tk in nb.get("jax_interleaved", {}).items():
            row(f"  JAX rollout {k}, interleaved with numba", tk["min"], tk["median"],
                "the ratios' denominators")
    b = res.get("batch")
    if b:
        for jv in b["jax_by_kernel"].values():
            extra = ""
            if "mean_abs_e_max_abs_diff_vs_exact" in jv and jv["label"] != "exact":
                extra = f"; max|d mean|e|| vs exact {jv['mean_abs_e_max_abs_diff_vs_exact']:.1e}"
            row(
                f"JAX batch B={b['B']}, {jv['label']}, {jv['devices']} dev (mean/max|e|)",
                jv["warm"]["min"],
                jv["warm"]["median"],
                f"first call (incl. compile) {jv['first_call_s']:.2f} s{extra}",
            )
        if "jax_simulate_batch" in b:
            sb = b["jax_simulate_batch"]
            row(
                f"JAX simulate_batch B={b['B']} (full trajectories)",
                sb["warm"]["min"],
                sb["warm"]["median"],
                f"first call (incl. compile) {sb['first_call_s']:.2f} s",
            )
        npar = b["numba_parallel"]
        row(
            f"numba prange batch B={b['B']} ({npar['threads']} threads)",
            npar["run"]["min"],
            npar["run"]["median"],
            f"compile {npar['compile_s']:.2f} s",
        )
        log(
            f"{'  batch agreement (mean|e| per set, rel.)':52s} {b['mean_abs_e_max_rel_diff']:11.2e} "
            f"{'':11s}  ok sets {b['n_ok_jax']}/{b['B']} jax, {b['n_ok_numba']}/{b['B']} numba; "
            f"{'PASS' if b['agree_1e-8'] else 'FAIL'} (<= 1e-8)"
        )
    grads = [res["grad"]] if res.get("grad") else []
    grads += list(res.get("grad_kernels", {}).values())
    for g in grads:
        lab = g.get("label", "exact")
        for K, r in g["by_K"].items():
            if K == next(iter(g["by_K"])) or cfg.forward_each_K:
                row(
                    f"forward loss, {lab}, checkpoint K={K}",
                    r["forward"]["min"],
                    r["forward"]["median"],
                    r["scan"],
                )
            vs = ""
            if "grad_max_rel_diff_vs_exact" in r:
                vs = f"; grad vs exact rel {r['grad_max_rel_diff_vs_exact']:.1e}"
            row(
                f"value_and_grad (4 gains), {lab}, checkpoint K={K}",
                r["grad"]["min"],
                r["grad"]["median"],
                f"grad/forward = {r['ratio_grad_over_forward_min']:.2f} (min), "
                f"{r['ratio_grad_over_forward_median']:.2f} (median); compile {r['grad_compile_s']:.1f} s; {r['scan']}{vs}",
            )
        log(
            f"{'  gradient check ' + lab:52s}  FD rel diff {g['fd_max_rel_diff']:.1e}, across K "
            f"{g['grad_max_rel_diff_across_K']:.1e}"
        )
    log("-" * W)
    mh = res.get("memory_H")
    if mh:
        log(f"Compiled temp memory of value_and_grad per step vs H (T={mh['T']:g} s, no checkpoint):")
        for rr in mh["rows"]:
            log(f"  {rr['label']:>10s} H={rr['H']:5d}: {rr['bytes_per_step']:10.0f} B/step "
                f"({fmt_bytes(rr.get('temp_size_in_bytes')).strip()})")
        log("-" * W)

    m = res.get("memory")
    if m:
        log("Compiled temp memory of value_and_grad (memory_analysis().temp_size_in_bytes):")
        labels = [str(x) for x in cfg.mem_K]
        hdr = f"{'T [s]':>7s} {'steps':>7s} " + " ".join(
            f"{('K=' + lab) if lab != '0' else 'no ckpt':>16s}" for lab in labels
        )
        log(hdr)
        for T in cfg.mem_T:
            cells = []
            N = None
            for lab in labels:
                r = next(x for x in m["rows"] if x["T"] == T and x["K_label"] == lab)
                N = r["n_steps"]
                extra = f"({r['K']})" if lab == "sqrt" else ""
                cells.append(f"{fmt_bytes(r['temp_size_in_bytes']).strip() + extra:>16s}")
            log(f"{T:7.2f} {N:7d} " + " ".join(cells))
        gr = m["growth"]
        log(
            f"{'growth x' + format(next(iter(gr.values()))['horizon_ratio'], 'g') + ' horizon':>15s} "
            + " ".join(
                f"{'x' + format(gr[lab]['ratio'], '.2f') + ' (N^' + format(gr[lab]['loglog_slope'], '.2f') + ')':>16s}"
                for lab in labels
            )
        )
        log(
            f"{'B/extra step':>15s} "
            + " ".join(f"{gr[lab]['bytes_per_extra_step']:16.0f}" for lab in labels)
        )
        log("-" * W)

    log("Ratios (target):")
    rat = res["ratios"]

    def rline(name, val, target, ok):
        v = "n/a" if val is None or not math.isfinite(val) else f"{val:8.2f}x"
        log(f"  {name:58s} {v:>10s}   target {target:10s} {'MET' if ok else 'NOT MET'}")

    if "jax_vs_numpy" in rat:
        rline(
            "JAX single (f64) vs NumPy speed-up",
            rat["jax_vs_numpy"],
            ">= 100x",
            rat["jax_vs_numpy"] >= 100,
        )
    if "jax_vs_numba" in rat:
        rline(
            "JAX single (f64) vs numba (numba time / JAX time)",
            rat["jax_vs_numba"],
            ">= 2x",
            rat["jax_vs_numba"] >= 2,
        )
    if "jax_f32_vs_f64" in rat:
        log(f"  {'JAX f32 speed-up over f64':58s} {rat['jax_f32_vs_f64']:8.2f}x")
    if "batch_jax_vs_numba" in rat:
        rline(
            "batch: JAX vmap vs numba prange (numba / JAX)",
            rat["batch_jax_vs_numba"],
            ">= 3x",
            rat["batch_jax_vs_numba"] >= 3,
        )
        if "batch_simulate_batch_vs_numba" in rat:
            rline(
                "batch: JAX simulate_batch vs numba prange",
                rat["batch_simulate_batch_vs_numba"],
                ">= 3x",
                rat["batch_simulate_batch_vs_numba"] >= 3,
            )
        rline(
            "batch: JAX single-rollout time / per-set time",
            rat["batch_per_set_vs_single"],
            ">= 2x",
            rat["batch_per_set_vs_single"] >= 2,
        )
    one = rat.get("batch_one_device")
    if one:
        log(f"  {'batch exact on ONE device: numba / JAX':58s} {one['batch_jax_vs_numba']:8.2f}x   "
            f"(single / per-set {one['batch_per_set_vs_single']:.2f}x; sharding gains "
            f"{one['sharding_speedup']:.2f}x)")
    for k, d in rat.get("by_kernel", {}).items():
        if k == "exact":
            continue
        lab = d["label"]
        log(f"  kernel {lab}: max|e - e_exact| {d['max_abs_dev_e_vs_exact']:.2e} rad (single), "
            f"max|d mean|e|| over the batch {d.get('batch_mean_abs_e_max_abs_diff_vs_exact', float('nan')):.2e}")
        if "jax_vs_numpy" in d:
            rline(f"  {lab}: JAX single vs NumPy", d["jax_vs_numpy"], "kept", d["jax_vs_numpy"] >= 100)
        if "jax_vs_numba" in d:
            rline(f"  {lab}: numba time / JAX time (single)", d["jax_vs_numba"], ">= 2x",
                  d["jax_vs_numba"] >= 2)
        if "batch_jax_vs_numba" in d:
            rline(f"  {lab}: batch numba prange / JAX ({d['batch_devices']} dev)",
                  d["batch_jax_vs_numba"], ">= 3x", d["batch_jax_vs_numba"] >= 3)
            rline(f"  {lab}: JAX single / batch per-set time", d["batch_per_set_vs_single"],
                  ">= 2x", d["batch_per_set_vs_single"] >= 2)
    for d in rat.get("by_kernel", {}).values():
        parts = []
        if "jax_vs_numba_cpu" in d:
            parts.append(f"single numba/JAX {d['jax_vs_numba_cpu']:.2f}x")
        if "batch_jax_vs_numba_cpu" in d:
            parts.append(f"batch numba/JAX {d['batch_jax_vs_numba_cpu']:.2f}x "
                         f"(JAX batch CPU/wall {d['batch_cpu_over_wall']:.2f} cores)")
        if parts:
            log(f"  {d['label'] + ' by process CPU time':58s} " + "; ".join(parts))
    for k, byK in rat.get("grad_over_forward_by_kernel", {}).items():
        for K, v in byK.items():
            rline(f"  {k}: grad/forward, checkpoint K={K}", v, "<= 3x", v <= 3)
    for k, v in rat.get("memory_per_step_H_ratio", {}).items():
        hs = f"H={max(cfg.mem_H)} / H={min(cfg.mem_H)}"
        log(f"  {k + ': grad memory per step, ' + hs:58s} {v:8.2f}x   (1 = independent of H)")
    for K, v in rat.get("grad_over_forward", {}).items():
        rline(f"grad/forward, checkpoint K={K}", v, "<= 3x", v <= 3)
    for lab, v in rat.get("memory_growth", {}).items():
        name = "no checkpoint" if lab == "0" else f"K={lab}"
        log(
            f"  {'memory growth ' + name + ' over x' + format(v['horizon_ratio'], 'g') + ' horizon':58s} "
            f"{v['ratio']:8.2f}x   (~N^{v['loglog_slope']:.2f})"
        )
    log("=" * W)


def single_min(res, kernel="exact"):
    """The fastest warm single rollout of ``kernel``: section 1's and the interleaved repeats."""
    s = res["jax_single"]
    ts = [s["kernels"][kernel]["warm"]["min"]]
    inter = res.get("numba", {}).get("jax_interleaved", {})
    if kernel in inter:
        ts.append(inter[kernel]["min"])
    return min(ts)


def compute_ratios(res):
    rat = {}
    s = res.get("jax_single")
    if s and "numpy" in res:
        rat["jax_vs_numpy"] = res["numpy"]["scaled_min"] / single_min(res)
    if s and "numba" in res:
        inter = res["numba"].get("jax_interleaved", {})
        t_jax = inter["exact"]["min"] if "exact" in inter else s["warm"]["min"]
        rat["jax_vs_numba"] = res["numba"]["run"]["min"] / t_jax
    if s:
        rat["jax_f32_vs_f64"] = s["warm"]["min"] / s["float32"]["warm"]["min"]
    b = res.get("batch")
    if b:
        rat["batch_jax_vs_numba"] = (
            b["numba_parallel"]["run"]["min"] / b["jax_vmap_metrics"]["warm"]["min"]
        )
        if "jax_simulate_batch" in b:
            rat["batch_simulate_batch_vs_numba"] = (
                b["numba_parallel"]["run"]["min"] / b["jax_simulate_batch"]["warm"]["min"]
            )
        if s:
            rat["batch_per_set_vs_single"] = single_min(res) / (
                b["jax_vmap_metrics"]["warm"]["min"] / b["B"]
            )
    for k, kr in (s or {}).get("kernels", {}).items():
        t = single_min(res, k)
        d = rat.setdefault("by_kernel", {}).setdefault(k, {"label": kr["label"]})
        d["max_abs_dev_e_vs_exact"] = kr["max_abs_dev_e_vs_exact"]
        d["single_min_s"] = t
        if "numpy" in res:
            d["jax_vs_numpy"] = res["numpy"]["scaled_min"] / t
        if "numba" in res:
            inter = res["numba"].get("jax_interleaved", {})
            d["jax_vs_numba"] = res["numba"]["run"]["min"] / (inter[k]["min"] if k in inter else t)
            if k in inter:  # process CPU time: robust to other work on the machine
                d["jax_vs_numba_cpu"] = res["numba"]["run"]["cpu_min"] / inter[k]["cpu_min"]
        jb = (b or {}).get("jax_by_kernel", {}).get(k)
        if jb:
            d["batch_jax_vs_numba"] = b["numba_parallel"]["run"]["min"] / jb["warm"]["min"]
            d["batch_jax_vs_numba_cpu"] = (
                b["numba_parallel"]["run"]["cpu_min"] / jb["warm"]["cpu_min"]
            )
            d["batch_cpu_over_wall"] = jb["warm"]["cpu_min"] / jb["warm"]["min"]
            d["batch_per_set_vs_single"] = t / (jb["warm"]["min"] / b["B"])
            d["batch_devices"] = jb["devices"]
            d["batch_mean_abs_e_max_abs_diff_vs_exact"] = jb.get(
                "mean_abs_e_max_abs_diff_vs_exact", float("nan"))
    one = (b or {}).get("jax_by_kernel", {}).get("exact_one_device")
    if one and s:
        rat["batch_one_device"] = {
            "batch_jax_vs_numba": b["numba_parallel"]["run"]["min"] / one["warm"]["min"],
            "batch_per_set_vs_single": single_min(res) / (one["warm"]["min"] / b["B"]),
            "sharding_speedup": one["warm"]["min"] / b["jax_vmap_metrics"]["warm"]["min"],
        }
    g = res.get("grad")
    if g:
        rat["grad_over_forward"] = {
            K: r["ratio_grad_over_forward_min"] for K, r in g["by_K"].items()
        }
    for k, gk in res.get("grad_kernels", {}).items():
        rat.setdefault("grad_over_forward_by_kernel", {})[k] = {
            K: r["ratio_grad_over_forward_min"] for K, r in gk["by_K"].items()
        }
    mh = res.get("memory_H")
    if mh:
        per = {}
        for rr in mh["rows"]:
            per.setdefault(rr["kernel"], {})[rr["H"]] = rr["bytes_per_step"]
        rat["memory_per_step_H_ratio"] = {
            k: v[max(v)] / max(v[min(v)], 1e-300) for k, v in per.items() if len(v) > 1
        }
    m = res.get("memory")
    if m:
        rat["memory_growth"] = m["growth"]
    res["ratios"] = rat


# ----------------------------------------------------------------------------- main


def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="T = 1 s, B = 64, short memory sweep")
    ap.add_argument(
        "--batch", type=int, default=None, help="batch size B (default 1024; 64 with --quick)"
    )
    ap.add_argument(
        "--T", type=float, default=None, help="horizon [s] (default 10; 1 with --quick)"
    )
    ap.add_argument(
        "--numpy-T",
        type=float,
        default=None,
        help="run the NumPy loop on this horizon and scale linearly (default: the full T)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--kernels",
        default="exact,soe",
        help="comma list of weighted-sum kernels to time (exact first; default exact,soe)",
    )
    ap.add_argument(
        "--host-devices",
        default="auto",
        help="JAX CPU devices the batch is sharded over (default auto: one per core)",
    )
    ap.add_argument(
        "--chunk",
        type=int,
        default=None,
        help="gain sets per vmap on each device (lax.map chunks; 0 = all at once; default: "
        "fpic_jax.CPU_CHUNK on CPU)",
    )
    ap.add_argument(
        "--no-one-device",
        action="store_true",
        help="skip the unsharded (one-device) batch reference run",
    )
    ap.add_argument("--json", default=None, help="write results to this JSON file")
    ap.add_argument(
        "--skip",
        default="",
        help="comma list of sections to skip: numpy,numba,batch,grad,memory,memory_H,"
        "simulate_batch",
    )
    ap.add_argument(
        "--xla-small-while",
        type=int,
        default=None,
        metavar="BYTES",
        help="append --xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold="
        "BYTES to XLA_FLAGS (XLA:CPU then compiles while loops up to that many bytes "
        "accessed into one kernel instead of dispatching every op as a thunk)",
    )
    ap.add_argument(
        "--no-simulate-batch",
        action="store_true",
        help="skip timing fpic_jax.simulate_batch (full trajectories, large memory)",
    )
    cfg = ap.parse_args(argv)
    cfg.skip = {s.strip() for s in cfg.skip.split(",") if s.strip()}
    cfg.kernels = tuple(k.strip() for k in cfg.kernels.split(",") if k.strip())
    if not cfg.kernels or cfg.kernels[0] != "exact":
        cfg.kernels = ("exact",) + tuple(k for k in cfg.kernels if k != "exact")
    for k in cfg.kernels:
        if k not in fpic_jax.KERNEL_NAMES:
            ap.error(f"--kernels: {k!r} is not one of {', '.join(fpic_jax.KERNEL_NAMES)}")
    if "simulate_batch" in cfg.skip:
        cfg.no_simulate_batch = True
    if cfg.quick:
        cfg.T = cfg.T or 1.0
        cfg.batch = cfg.batch or 64
        cfg.rep_jax, cfg.rep_numpy, cfg.rep_numba = 5, 2, 5
        cfg.rep_batch, cfg.rep_simulate_batch, cfg.rep_grad = 3, 2, 3
        cfg.Ks = (0, 100)
        cfg.forward_each_K = False
        cfg.mem_T = (0.5, 1.0)
        cfg.mem_K = ("0", "100")
        cfg.mem_H, cfg.memH_T = (200, 1000), 0.5
        cfg.no_simulate_batch = True
        cfg.no_simulate = True
    else:
        cfg.T = cfg.T or 10.0
        cfg.batch = cfg.batch or 1024
        cfg.rep_jax, cfg.rep_numpy, cfg.rep_numba = 15, 3, 15
        cfg.rep_batch, cfg.rep_simulate_batch, cfg.rep_grad = 3, 2, 7
        cfg.Ks = (0, 100, 1000)
        cfg.forward_each_K = True
        cfg.no_simulate = False
        cfg.mem_T = (2.5, 5.0, 10.0, 20.0)
        cfg.mem_K = ("0", "100", "1000", "sqrt")
        cfg.mem_H, cfg.memH_T = (200, 2000), 2.5
    return cfg


def main(argv=None):
    cfg = parse(argv)
    if not jax.config.jax_enable_x64:
        raise SystemExit("float64 is off (FPIC_JAX_X64=0?): this benchmark needs it")
    import numba

    t_start = _now()
    res = {
        "env": {
            "jax": jax.__version__,
            "backend": jax.default_backend(),
            "devices": [str(d) for d in jax.devices()],
            "numba": numba.__version__,
            "numba_threads": _numba_threads(),
            "numpy": np.__version__,
            "python": platform.python_version(),
            "cpu_count": os.cpu_count(),
            "machine": platform.machine(),
            "loadavg_start": [round(x, 2) for x in os.getloadavg()],
            "XLA_FLAGS": os.environ.get("XLA_FLAGS", ""),
        },
        "config": {
            "T": cfg.T,
            "dt": 1e-3,
            "batch": cfg.batch,
            "quick": cfg.quick,
            "seed": cfg.seed,
            "Ks": list(cfg.Ks),
            "mem_T": list(cfg.mem_T),
            "mem_K": list(cfg.mem_K),
            "scenario": "puma_scenario('wspd', 'rotation', kernel=k), H=200, float64",
            "kernels": list(cfg.kernels),
            "host_devices": len(jax.devices()),
            "chunk": cfg.chunk,
        },
    }
    e_jax, loop, params = bench_single(cfg, res)
    if "numpy" not in cfg.skip:
        bench_numpy(cfg, res, e_jax)
    if "numba" not in cfg.skip:
        bench_numba(cfg, res, e_jax)
    if "batch" not in cfg.skip:
        bench_batch(cfg, res, loop, params)
    if "grad" not in cfg.skip:
        bench_grad(cfg, res)
    if "memory" not in cfg.skip:
        bench_memory(cfg, res)
    if "memory_H" not in cfg.skip:
        bench_memory_H(cfg, res)
    res["env"]["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    res["total_wall_s"] = _now() - t_start
    compute_ratios(res)
    report(cfg, res)
    log(f"total wall time {res['total_wall_s']:.1f} s")
    if cfg.json:
        with open(cfg.json, "w") as fh:
            json.dump(res, fh, indent=2, default=float)
        log(f"wrote {cfg.json}")
    return res


if __name__ == "__main__":
    main()
