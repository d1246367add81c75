"""Our CMA-ES variants against optuna's CmaEsSampler at equal numbers of evaluations (issue 21,
round C): the best loss after N evaluations of ``fpic tune``'s default objective, per seed.

Counting evaluations instead of seconds makes the comparison independent of the machine's load
(both spend ≈ all their time in the same compiled objective: 19–21 evaluations/s on one core
here, whatever the batch size from 1 to 32, so N evaluations ≈ N / 20 s; optuna's own overhead,
3–5 ms a point, is left out, which favours it slightly).

    python bench/bench_tuner_evals.py --variant base= --variant pop6=popsize:6 \\
        --variant model=model_step:true --optuna --seeds 0,1,2,3,4 --evals 100,200,400 \\
        --out bench/out/tuner_evals.json

A variant is ``name=option:value;option:value`` of :class:`tuning.CMAES` (values as JSON).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("FPIC_JAX_HOST_DEVICES", "1")
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def parse_variant(spec: str) -> tuple[str, dict]:
    name, _, rest = spec.partition("=")
    kw = {}
    for item in filter(None, rest.split(";")):
        key, _, value = item.partition(":")
        try:
            kw[key] = json.loads(value)
        except json.JSONDecodeError:
            kw[key] = value
    return name, kw


def best_after(evals, best, n, start):
    """The best loss among the first ``n`` evaluations (whole generations only)."""
    seen = [b for e, b in zip(evals, best, strict=True) if e <= n]
    return min(seen) if seen else start


def run_ours(objective, options, seed, n):
    import tuning

    solver = tuning.CMAES(**options)
    r = tuning.minimise(objective, solver, budget=tuning.Budget(steps=math.ceil(n / solver.popsize)
                                                                + 2), seed=seed, progress=False)
    h = r.history
    return [int(e) for e in h["evals"]], [min(r.initial_loss, float(b)) for b in h["best_loss"]]


def run_optuna(ev, box, seed, n):
    """optuna's CmaEsSampler as the board runs it (``bench_peers._run_optuna``: the start
    alone, then batches of 8), stopped after ``n`` evaluations instead of a time budget."""
    import bench_peers

    rec = bench_peers._run_optuna("cmaes", ev, box, seed, math.inf, max_evals=n)
    return rec.curve["evals"][1:], rec.curve["best_loss"][1:]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--variant", action="append", default=[], help="name=option:value;...")
    p.add_argument("--optuna", action="store_true", help="also optuna's CmaEsSampler (pop 8)")
    p.add_argument("--seeds", default="0,1,2,3,4")
    p.add_argument("--evals", default="100,200,400")
    p.add_argument("--T", type=float, default=20.0)
    p.add_argument("--out", default="bench/out/tuner_evals.json")
    args = p.parse_args(argv)
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    import bench_peers

    import tuning

    objective = tuning.default_objective(T=args.T)
    ev = bench_peers.Evaluator(objective)
    box = bench_peers.Box(objective.space)
    seeds = [int(s) for s in args.seeds.split(",")]
    marks = [int(n) for n in args.evals.split(",")]
    runs = [parse_variant(v) for v in args.variant] + ([("optuna", None)] if args.optuna else [])
    out = {"settings": vars(args), "start_loss": ev.start_loss, "throughput": ev.throughput,
           "loadavg": os.getloadavg(), "results": {}}
    for name, options in runs:
        t0, rows = time.perf_counter(), []
        for seed in seeds:
            e, b = (run_optuna(ev, box, seed, max(marks)) if options is None
                    else run_ours(objective, dict(options), seed, max(marks)))
            rows.append([best_after(e, b, n, ev.start_loss) for n in marks])
        out["results"][name] = {"options": options, "best_after": rows}
        a = np.array(rows)
        print(f"{name:12s} " + "  ".join(
            f"@{n}: {np.median(a[:, i]):.4f} [{a[:, i].min():.4f}, {a[:, i].max():.4f}]"
            for i, n in enumerate(marks)) + f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
