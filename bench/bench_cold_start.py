#!/usr/bin/env python
"""Cold starts of ``fpic identify`` (issue 22): a fresh process on a 45-s log, with the
persistent compilation cache off, cold (an empty folder) and warm (the folder the cold run
filled), each timed from the process's start to its exit.

The log is ``bench_identify``'s 45-s closed-loop trajectory of the emulated rig (true J ×1.3,
τ_c ×1.5, τ_s ×0.9, D_s ×1.2, Load 1). Targets: ≤ 10 s cold cache, ≤ 5 s warm. Usage::

    python bench/bench_cold_start.py [--repeat 2] [--json out.json] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [p for p in (HERE, os.path.dirname(HERE)) if p not in sys.path]


def make_log(folder: str) -> str:
    """The 45-s trajectory log, written once into ``folder``."""
    from bench_identify import LOAD, TRUTH_FACTORS, emulated_csv, rig_values

    import tuning
    from hardware import rig_model

    P0 = tuning.motor_spec(load=LOAD).params
    truth = {k: float(getattr(P0, k)) * f for k, f in TRUTH_FACTORS.items()}
    return emulated_csv(os.path.join(folder, "trajectory.csv"), rig_model.Experiment,
                        "trajectory", 45.0, truth, rig_values())


def timed_identify(log: str, out: str, cache: str) -> dict:
    """``fpic identify LOG`` in a fresh process with FPIC_CACHE_DIR=cache; wall and CPU s."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    env["FPIC_CACHE_DIR"] = cache
    env["PYTHONPATH"] = os.pathsep.join([os.path.dirname(HERE), env.get("PYTHONPATH", "")])
    from bench_identify import LOAD

    cmd = [sys.executable, "-m", "fpic_jax.cli", "identify", log, "--load", LOAD, "--out", out,
           "--no-progress"]
    t0 = time.perf_counter()
    r0 = os.times()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    r1 = os.times()
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"fpic identify failed ({proc.returncode}): {proc.stderr[-2000:]}")
    cpu = (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)
    return {"wall_s": wall, "cpu_s": cpu}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2, help="runs of each case (default 2)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep the log and caches here")
    a = ap.parse_args(argv)
    folder = a.keep or tempfile.mkdtemp(prefix="fpic-cold-")
    os.makedirs(folder, exist_ok=True)
    log = os.path.join(folder, "trajectory.csv")
    if not os.path.exists(log):
        make_log(folder)
    out = os.path.join(folder, "model.json")
    load0 = [round(x, 2) for x in os.getloadavg()]
    rows = {"off": [], "cold": [], "warm": []}
    for k in range(a.repeat):
        cache = os.path.join(folder, f"cache{k}")
        rows["off"].append(timed_identify(log, out, "off"))
        rows["cold"].append(timed_identify(log, out, cache))  # an empty folder: fills it
        rows["warm"].append(timed_identify(log, out, cache))
    load1 = [round(x, 2) for x in os.getloadavg()]
    print(f"fpic identify, 45-s log, fresh process each, {os.cpu_count()} CPUs, load avg {load0} "
          f"-> {load1}")
    for case, target in (("off", None), ("cold", 10.0), ("warm", 5.0)):
        walls = [r["wall_s"] for r in rows[case]]
        cpus = [r["cpu_s"] for r in rows[case]]
        bar = f"(target ≤ {target:g} s: {'met' if min(walls) <= target else 'missed'})" \
            if target else ""
        print(f"  cache {case:4s}: wall {' '.join(f'{w:5.1f}' for w in walls)} s, CPU "
              f"{' '.join(f'{c:5.1f}' for c in cpus)} s {bar}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"load_start": load0, "load_end": load1, "runs": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
