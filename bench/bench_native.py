#!/usr/bin/env python
"""JAX against a native C++ anchor and numba, in one process (issue 22).

The anchor (``bench/native/anchor.cpp``, built by :mod:`native_anchor` with the host ``g++ -O3
-march=native``, no fast-math; skipped with a message when there is no compiler) runs the same
closed loops as JAX:

* **PUMA**: ``fpic_jax.puma_scenario("wspd", "rotation", kernel=k)``, H = 200, 10 s at 1 ms, for
  k = exact and soe(56); numba (``reference_numba``, exact only) beside them.
* **motor**: the DC-motor rig loop of ``fpic tune`` (``tuning.default_scenarios()``'s trajectory:
  WSPD + rotation, encoder sensing, 20 s at 4 ms, 8 plant sub-steps), exact kernel, load 1.

Before anything is timed each anchor run is checked against JAX on the same scenario: max |Δe|
≤ :data:`E_TOL_PUMA` (PUMA) or :data:`E_TOL_MOTOR` rad (motor; the plant's libm and the
encoder's quantisation), every batch set's mean |e| to ≤ 1e-9 relative; a failed check stops
the bench. Then, single (one thread, one JAX device) and batched (B sets, the anchor on every
core with std::thread, JAX ``fpic_jax.map_batch`` sharded over one CPU device per core, numba
``prange``), all peers timed interleaved (one of each per round; min over rounds, wall clock;
process CPU time beside it). Reported: ns per set-step, flops per set-step (PUMA: counted by
``flop_count``: the reference loop run on counting floats), the share of the machine's peak
(``--flops-per-cycle`` × the clock of /proc/cpuinfo × cores used), every ratio (JAX/anchor,
numba/anchor, JAX/numba), and the load average before and after.

Usage::

    python bench/bench_native.py [--quick] [--batch 1024] [--trig libm|poly]
                                 [--json out.json] [--md out.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.insert(0, HERE)

import jax  # noqa: E402

import fpic_jax as fj  # noqa: E402

if __name__ == "__main__":  # before any JAX computation: one CPU device per core
    fj.use_host_devices("auto")

import native_anchor  # noqa: E402
from bench_rollout import BatchMetrics, timed_interleaved  # noqa: E402

#: Agreement required before timing: max |e_anchor − e_jax| [rad].
E_TOL_PUMA = 1e-12
E_TOL_MOTOR = 1e-10
#: Per set, |Δ mean |e|| / mean |e| in a batch.
BATCH_RTOL = 1e-9


def log(msg=""):
    print(msg, flush=True)


def loadavg() -> str:
    try:
        with open("/proc/loadavg") as f:
            return " ".join(f.read().split()[:3])
    except OSError:
        return "n/a"


def cpu_mhz() -> float | None:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("cpu mhz"):
                    return float(line.split(":")[1])
    except OSError:
        pass
    return None


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def check(name: str, dev: float, tol: float):
    log(f"  agreement {name}: max |Δ| {dev:.2e} (≤ {tol:g} required)")
    if not (dev <= tol):
        raise SystemExit(f"bench_native: {name} disagrees with JAX ({dev:.3g} > {tol:g}); "
                         "nothing timed")


def batch_gains(control, B: int, seed: int, spread: dict):
    """``control`` with (B,) leaves for the names of ``spread`` (uniform in ``(lo, hi)``)."""
    rng = np.random.default_rng(seed)
    leaves = {k: np.full((B,), float(v)) for k, v in control._asdict().items()}
    for k, (lo, hi) in spread.items():
        leaves[k] = rng.uniform(lo, hi, B)
    if "Lambda" in spread and "Lambda2" in leaves:
        leaves["Lambda2"] = leaves["Lambda"]
    return control._replace(**leaves)


#: The batch's gain ranges (as bench_rollout's batch for PUMA; around fpic tune's start for the
#: motor).
SPREAD = {"puma": {"Lambda": (8.0, 16.0), "lam": (15.0, 40.0), "p": (1.0, 3.0),
                   "lambda_a": (0.02, 0.1)},
          "motor": {"Lambda": (15.0, 35.0), "lam": (60.0, 120.0), "p": (0.5, 1.5),
                    "lambda_a": (0.5, 1.0)}}


def scenarios(cfg):
    """``{name: (loop, params, plant)}`` of the runs benchmarked."""
    import tuning

    out = {}
    for k in cfg.kernels:
        loop, params = fj.puma_scenario("wspd", "rotation", kernel=k, T=cfg.T)
        out[f"puma_{k}"] = (loop.replace(trig=cfg.trig), params, "puma")
    if not cfg.skip_motor:
        sset = tuning.default_scenarios(loads=("1",), experiments=("trajectory",),
                                        T=cfg.motor_T)["trajectory"]
        loop, params = fj.motor_scenario("wspd", "rotation", load="1", T=cfg.motor_T)
        if loop.replace(n_steps=sset.loop.n_steps) != sset.loop.replace(h_max=loop.h_max):
            log(f"  note: the tuner's loop is {sset.loop}")
        out["motor_exact"] = (loop.replace(trig=cfg.trig), params, "motor")
    return out


def run_case(cfg, lib, name, loop, params, plant, nb, res):
    """Agreement, then single and batch timings of one scenario into ``res[name]``."""
    N = loop.n_steps
    kernel = loop.block.kernel.name
    log(f"== {name}: {N} steps, kernel {fj.kernel_label(loop.block.kernel)} ==")
    roll = jax.jit(fj.rollout, static_argnums=0)
    out = jax.block_until_ready(roll(loop, params))
    e_jax = np.asarray(out.trajectory.e)
    one = native_anchor.puma if plant == "puma" else native_anchor.motor
    r = {"n_steps": N, "kernel": fj.kernel_label(loop.block.kernel), "plant": plant}
    single = {"jax": lambda: jax.block_until_ready(roll(loop, params))}
    if lib is not None:
        a = one(lib, loop, params)
        r["agreement_e_rad"] = float(np.nanmax(np.abs(a["e"] - e_jax)))
        check(f"{name} anchor single (e)", r["agreement_e_rad"],
              E_TOL_PUMA if plant == "puma" else E_TOL_MOTOR)
        # prepared once (constants, soe terms, nominal arrays): only the C loop is timed
        make = native_anchor.puma_call if plant == "puma" else native_anchor.motor_call
        single["anchor"] = make(lib, loop, params, params.control, threads=1)
    if nb is not None and plant == "puma" and kernel == "exact":
        e_nb = nb.simulate_puma_numba("wspd", "rotation", T=cfg.T)["e"]
        r["agreement_numba_e_rad"] = float(np.nanmax(np.abs(e_nb - e_jax)))
        check(f"{name} numba single (e)", r["agreement_numba_e_rad"], E_TOL_PUMA)
        single["numba"] = lambda: nb.simulate_puma_numba("wspd", "rotation", T=cfg.T)
    t = timed_interleaved(single, cfg.repeat)
    r["single"] = {k: {"min_s": v["min"], "median_s": v["median"], "cpu_min_s": v["cpu_min"],
                       "ns_per_step": v["min"] / N * 1e9} for k, v in t.items()}
    log("  single: " + ", ".join(f"{k} {v['ns_per_step']:.0f} ns/step"
                                 for k, v in r["single"].items()) + f"  (load {loadavg()})")
    if not cfg.skip_batch:
        r["batch"] = run_batch(cfg, lib, name, loop, params, plant, nb)
    res[name] = r


def run_batch(cfg, lib, name, loop, params, plant, nb):
    B, N = cfg.batch, loop.n_steps
    control_b = batch_gains(params.control, B, cfg.seed, SPREAD[plant])
    shared, axes = fj.split_varying(control_b)
    fn = BatchMetrics(loop, params._replace(control=None))
    jax_call = lambda: jax.block_until_ready(fj.map_batch(fn, shared, axes))
    t0 = time.perf_counter()
    mean_j, _, st_j = (np.asarray(x) for x in jax_call())
    log(f"  batch B={B}: JAX first call {time.perf_counter() - t0:.1f} s "
        f"({len(jax.devices())} devices)")
    calls = {"jax": jax_call}
    r = {"B": B, "devices": len(jax.devices()), "n_ok_jax": int(np.sum(st_j & fj.ERROR_MASK == 0))}
    ok = (st_j & fj.ERROR_MASK) == 0
    if lib is not None:
        make = native_anchor.puma_call if plant == "puma" else native_anchor.motor_call
        call = make(lib, loop, params, control_b, threads=cfg.threads)
        a = call()
        both = ok & (a["status"] == 0)
        rel = np.abs(a["mean_abs_e"][both] - mean_j[both]) / np.abs(mean_j[both])
        r["n_ok_anchor"] = int(np.sum(a["status"] == 0))
        r["agreement_mean_rel"] = float(rel.max()) if rel.size else float("nan")
        check(f"{name} anchor batch (mean |e|, {int(both.sum())} sets)", r["agreement_mean_rel"],
              BATCH_RTOL)
        if r["n_ok_anchor"] != r["n_ok_jax"]:
            raise SystemExit(f"bench_native: {name}: {r['n_ok_anchor']} sets ok in the anchor, "
                             f"{r['n_ok_jax']} in JAX; nothing timed")
        calls["anchor"] = call
        r["anchor_threads"] = cfg.threads or os.cpu_count()
    if nb is not None and plant == "puma" and loop.block.kernel.name == "exact":
        c = control_b
        run_nb = lambda: nb.simulate_puma_numba_batch(c.Lambda, c.lam, c.p, c.lambda_a, T=cfg.T)
        m = run_nb()
        both = ok & (m["status"] == 0)
        rel = np.abs(m["mean_abs_e"][both] - mean_j[both]) / np.abs(mean_j[both])
        r["agreement_numba_mean_rel"] = float(rel.max()) if rel.size else float("nan")
        check(f"{name} numba batch (mean |e|)", r["agreement_numba_mean_rel"], BATCH_RTOL)
        calls["numba"] = run_nb
        import numba

        r["numba_threads"] = int(numba.get_num_threads())
    t = timed_interleaved(calls, cfg.repeat_batch)
    r["timing"] = {k: {"min_s": v["min"], "median_s": v["median"], "cpu_min_s": v["cpu_min"],
                       "ns_per_set_step": v["min"] / (B * N) * 1e9} for k, v in t.items()}
    log("  batch: " + ", ".join(f"{k} {v['ns_per_set_step']:.0f} ns/set-step"
                                for k, v in r["timing"].items()) + f"  (load {loadavg()})")
    return r


def ratios(res) -> dict:
    """Every ratio of times (a/b: how many times slower a is than b), single and batch."""
    out = {}
    for name, r in res.items():
        if not isinstance(r, dict) or "single" not in r:
            continue
        d = {}
        for part, key, field in (("single", "single", "ns_per_step"),
                                 ("batch", "batch", "ns_per_set_step")):
            t = r[key] if part == "single" else r.get(key, {}).get("timing")
            if not t:
                continue
            for a, b in (("jax", "anchor"), ("numba", "anchor"), ("jax", "numba")):
                if a in t and b in t:
                    d[f"{part}_{a}/{b}"] = t[a][field] / t[b][field]
                    d[f"{part}_{a}/{b}_cpu"] = t[a]["cpu_min_s"] / t[b]["cpu_min_s"]
        if "batch" in r and "timing" in r["batch"] and "jax" in r["batch"]["timing"]:
            d["jax_lone/jax_batch_per_set"] = (r["single"]["jax"]["ns_per_step"]
                                               / r["batch"]["timing"]["jax"]["ns_per_set_step"])
            d["jax_lone/jax_batch_per_set_cpu"] = (
                r["single"]["jax"]["cpu_min_s"] * r["batch"]["B"]
                / r["batch"]["timing"]["jax"]["cpu_min_s"])
        out[name] = d
    return out


def flops_and_peak(cfg, res):
    """Flops per set-step (PUMA: counted) and the share of peak each peer reaches."""
    try:
        import flop_count
    except ImportError as exc:  # numba missing: the counter runs the numba reference's loop
        log(f"  flops not counted: {exc}")
        return
    mhz = cpu_mhz()
    peak_core = cfg.peak_gflops or (cfg.flops_per_cycle * mhz / 1e3 if mhz else None)
    res["peak"] = {"gflops_per_core": peak_core, "cpu_mhz": mhz,
                   "flops_per_cycle": cfg.flops_per_cycle, "cores": os.cpu_count(),
                   "how": "--peak-gflops, else --flops-per-cycle × /proc/cpuinfo's cpu MHz"}
    for r in res.values():
        if not (isinstance(r, dict) and r.get("plant") == "puma"):
            continue
        kernel = "soe" if r["kernel"].startswith("soe") else "exact"
        fl = flop_count.puma_flops(kernel)
        r["flops_per_set_step"] = fl
        if not peak_core:
            continue
        share = {}
        for k, v in r["single"].items():
            share[f"single_{k}"] = fl["flops"] / v["ns_per_step"] / peak_core
        for k, v in r.get("batch", {}).get("timing", {}).items():
            cores = r["batch"].get("devices" if k == "jax" else "anchor_threads", os.cpu_count())
            if k == "numba":
                cores = r["batch"].get("numba_threads", cores)
            share[f"batch_{k}"] = fl["flops"] / v["ns_per_set_step"] / (peak_core * cores)
        r["share_of_peak"] = share


def markdown(res) -> str:
    """The results as a Markdown table (what README's benchmark table is refreshed from)."""
    env = res["env"]
    lines = [f"bench_native on {env['cpu']} ({env['cores']} cores), jax {env['jax']} "
             f"(trig {env.get('trig', 'libm')}), "
             f"load average {env['load_before']} before, {env['load_after']} after; "
             f"{env['when']}, commit {env['commit']}.", "",
             "| run | peer | single ns/step | batch ns/set-step | flops/step | share of peak "
             "(single; batch) |", "|---|---|---|---|---|---|"]
    for name, r in res.items():
        if not (isinstance(r, dict) and "single" in r):
            continue
        fl = r.get("flops_per_set_step", {}).get("flops")
        for peer in ("anchor", "jax", "numba"):
            if peer not in r["single"]:
                continue
            b = r.get("batch", {}).get("timing", {}).get(peer)
            sh = r.get("share_of_peak", {})
            s1, s2 = sh.get(f"single_{peer}"), sh.get(f"batch_{peer}")
            lines.append(
                f"| {name} ({r['kernel']}) | {peer} | {r['single'][peer]['ns_per_step']:.0f} | "
                f"{b['ns_per_set_step']:.0f} |" if b else
                f"| {name} ({r['kernel']}) | {peer} | {r['single'][peer]['ns_per_step']:.0f} | – |")
            lines[-1] += (f" {fl:.0f} |" if fl else " – |")
            lines[-1] += (f" {s1:.1%}; {s2:.1%} |" if s1 and s2 else
                          f" {s1:.1%} |" if s1 else " – |")
    lines += ["", "Ratios of times (a/b > 1: a is slower), wall clock; CPU time (the "
              "process's, which other work inflates less) beside it.", "",
              "| run | ratio | wall | CPU |", "|---|---|---|---|"]
    for name, d in res.get("ratios", {}).items():
        for k, v in d.items():
            if not k.endswith("_cpu"):
                cpu = d.get(f"{k}_cpu")
                lines.append(f"| {name} | {k} | {v:.2f}× | "
                             + (f"{cpu:.2f}× |" if cpu is not None else "– |"))
    return "\n".join(lines) + "\n"


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="T = 1 s, motor 2 s, B = 64, 3 rounds")
    p.add_argument("--T", type=float, default=10.0, help="PUMA horizon [s]")
    p.add_argument("--motor-T", type=float, default=20.0, help="motor horizon [s]")
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--kernels", default="exact,soe")
    p.add_argument("--threads", type=int, default=0, help="anchor threads (0: every core)")
    p.add_argument("--repeat", type=int, default=7)
    p.add_argument("--repeat-batch", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trig", default="libm", choices=("libm", "poly"),
                   help="JAX's sin/cos (ClosedLoop.trig; the anchor and numba keep libm)")
    p.add_argument("--skip", default="", help="comma list of: batch, motor, numba")
    p.add_argument("--flops-per-cycle", type=float, default=16.0,
                   help="float64 flops per cycle per core (16: two 256-bit FMA pipes)")
    p.add_argument("--peak-gflops", type=float, default=None, help="per core, overrides the above")
    p.add_argument("--json", default=None)
    p.add_argument("--md", default=None)
    cfg = p.parse_args(argv)
    skip = {s for s in cfg.skip.split(",") if s}
    bad = skip - {"batch", "motor", "numba"}
    if bad:
        p.error(f"--skip: unknown {', '.join(sorted(bad))} (batch, motor, numba)")
    cfg.skip_batch, cfg.skip_motor, cfg.skip_numba = ("batch" in skip, "motor" in skip,
                                                     "numba" in skip)
    cfg.kernels = [k for k in cfg.kernels.split(",") if k]
    if cfg.quick:
        cfg.T, cfg.motor_T, cfg.batch, cfg.repeat, cfg.repeat_batch = 1.0, 2.0, 64, 3, 2
    return cfg


def main(argv=None):
    cfg = parse(argv)
    from fpic_jax.files import git_commit

    res = {"env": {"cpu": cpu_model(), "cores": os.cpu_count(), "jax": jax.__version__,
                   "devices": len(jax.devices()), "load_before": loadavg(),
                   "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                   "commit": git_commit(HERE), "flags": list(native_anchor.FLAGS[:3]),
                   "trig": cfg.trig,
                   "argv": sys.argv[1:] if argv is None else list(argv)}}
    try:
        lib = native_anchor.load()
        log(f"native anchor: {native_anchor.build()}")
    except native_anchor.AnchorUnavailable as exc:
        log(f"native anchor skipped: {exc}")
        lib = None
        res["env"]["anchor"] = str(exc)
    nb = None
    if not cfg.skip_numba:
        try:
            import reference_numba as nb

            nb.simulate_puma_numba("wspd", "rotation", T=1e-3)
            nb.simulate_puma_numba_batch([12.0] * 2, [25.0] * 2, [2.0] * 2, [0.06] * 2, T=1e-3)
        except ImportError as exc:
            log(f"numba skipped: {exc}")
            nb = None
    for name, (loop, params, plant) in scenarios(cfg).items():
        run_case(cfg, lib, name, loop, params, plant, nb, res)
    flops_and_peak(cfg, res)
    res["ratios"] = ratios(res)
    res["env"]["load_after"] = loadavg()
    log("== ratios (time / time) ==")
    for name, d in res["ratios"].items():
        log(f"  {name}: " + ", ".join(f"{k} {v:.2f}x" for k, v in d.items()))
    log(f"(peak: {res.get('peak')})")
    md = markdown(res)
    log(md)
    if cfg.json:
        from fpic_jax.files import write_json

        write_json(cfg.json, res)
    if cfg.md:
        with open(cfg.md, "w") as f:
            f.write(md)
    return res


if __name__ == "__main__":
    main()
