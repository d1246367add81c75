#!/usr/bin/env python
"""Cold starts of ``fpic identify`` and ``fpic tune`` (issue 22): a fresh process each, with
the persistent compilation cache off, cold (an empty folder) and warm (the folder the cold run
filled), each timed from the process's start to its exit (wall and CPU).

``identify``: ``bench_identify``'s 45-s closed-loop trajectory log of the emulated rig (true J
×1.3, τ_c ×1.5, τ_s ×0.9, D_s ×1.2, Load 1), ``fpic identify LOG --load 1``. Targets: ≤ 10 s
cold cache, ≤ 5 s warm. ``tune``: the README's first ``fpic tune`` command with one population
(``--steps 1 --no-plots``): its start, compilation and one population, no target. Usage::

    python bench/bench_cold_start.py [--command identify|tune] [--repeat 2] [--json out.json]
                                     [--keep DIR] [--source CHECKOUT]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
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


#: ``fpic tune``'s case: the README's first tuning command, one population.
TUNE = ("tune --plant dc-motor --controller wspd --deformation rotation --loads none,1,2 "
        "--steps 1 --no-plots --no-progress --out {out}")


def command(which: str, folder: str) -> list[str]:
    """The ``fpic`` arguments of case ``which`` ("identify", "tune"), its files in ``folder``."""
    if which == "tune":
        return TUNE.format(out=os.path.join(folder, "gains.json")).split()
    from bench_identify import LOAD

    log = os.path.join(folder, "trajectory.csv")
    if not os.path.exists(log):
        make_log(folder)
    return ["identify", log, "--load", LOAD, "--out", os.path.join(folder, "model.json"),
            "--no-progress"]


def timed(args: list[str], cache: str, source: str) -> dict:
    """``fpic ARGS`` in a fresh process running the checkout ``source``, with
    FPIC_CACHE_DIR=cache; wall and CPU s."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    env["FPIC_CACHE_DIR"] = cache
    env["PYTHONPATH"] = os.pathsep.join([source, env.get("PYTHONPATH", "")])
    cmd = [sys.executable, "-m", "fpic_jax.cli", *args]
    t0 = time.perf_counter()
    r0 = os.times()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600, cwd=source)
    r1 = os.times()
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"fpic {args[0]} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    cpu = (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)
    return {"wall_s": wall, "cpu_s": cpu}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--command", choices=("identify", "tune"), default="identify")
    ap.add_argument("--repeat", type=int, default=2, help="runs of each case (default 2)")
    ap.add_argument("--source", default=os.path.dirname(HERE), metavar="CHECKOUT",
                    help="the checkout whose fpic runs (default this one; e.g. another branch's "
                         "worktree for a before/after on the same log)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep the log and caches here")
    a = ap.parse_args(argv)
    folder = a.keep or tempfile.mkdtemp(prefix="fpic-cold-")
    os.makedirs(folder, exist_ok=True)
    args = command(a.command, folder)
    load0 = [round(x, 2) for x in os.getloadavg()]
    rows = {"off": [], "cold": [], "warm": []}
    for k in range(a.repeat):
        cache = os.path.join(folder, f"cache-{a.command}{k}")
        shutil.rmtree(cache, ignore_errors=True)  # cold: an empty folder, whatever ran before
        rows["off"].append(timed(args, "off", a.source))
        rows["cold"].append(timed(args, cache, a.source))  # an empty folder: fills it
        rows["warm"].append(timed(args, cache, a.source))
    load1 = [round(x, 2) for x in os.getloadavg()]
    what = "fpic identify, 45-s log" if a.command == "identify" else "fpic tune --steps 1"
    print(f"{what} ({a.source}), fresh process each, {os.cpu_count()} CPUs, load avg {load0} "
          f"-> {load1}")
    targets = {"off": None, "cold": 10.0, "warm": 5.0} if a.command == "identify" else {}
    for case in ("off", "cold", "warm"):
        target = targets.get(case)
        walls = [r["wall_s"] for r in rows[case]]
        cpus = [r["cpu_s"] for r in rows[case]]
        bar = f"(target ≤ {target:g} s: {'met' if min(walls) <= target else 'missed'})" \
            if target else ""
        print(f"  cache {case:4s}: wall {' '.join(f'{w:5.1f}' for w in walls)} s, CPU "
              f"{' '.join(f'{c:5.1f}' for c in cpus)} s {bar}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"command": args, "source": a.source, "load_start": load0,
                       "load_end": load1, "runs": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
