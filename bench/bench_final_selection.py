"""Would choosing the final set on other scenarios improve the held-out figure? (issue 21, round C)

Per seed: a run of the default CMA-ES (``--generations`` of 8 on ``fpic tune``'s default
objective), its ten best distinct points, each scored on validation scenarios (3 loads × nominal
+ 3 mismatch draws of seed 2, 45-s runs, window 10-45 s: the held-out measure on other draws)
and on the board's held-out scenarios (draws of seed 1, ``bench_tuning._heldout``); the held-out
figure of the point chosen by training loss, by validation, and the best in hindsight.

    python bench/bench_final_selection.py --seeds 0,1,2,3,4 --out bench/out/final_selection.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("FPIC_JAX_HOST_DEVICES", "1")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", default="0,1,2,3,4")
    p.add_argument("--generations", type=int, default=100)
    p.add_argument("--candidates", type=int, default=10)
    p.add_argument("--out", default="bench/out/final_selection.json")
    args = p.parse_args(argv)
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    import bench_tuning

    import tuning
    from tuning.solvers import _cmaes

    objective = tuning.default_objective(T=20.0)
    names = objective.space.names
    held = bench_tuning._heldout(names, 0.5, 3)

    def scorer(evaluate):
        ref = evaluate(held.defaults)  # the paper's gains
        return lambda v: max(max(m["mu_e"] / ref[s]["mu_e"], m["e_max"] / ref[s]["e_max"])
                             for s, m in evaluate(v).items())

    validation = bench_tuning._heldout(names, 0.5, 3, seed=2)  # the same, other draws

    score_val, score_held = scorer(validation), scorer(held)
    seen = []
    evaluate = _cmaes.evaluate_in_chunks

    def recording(batch, U, chunk):  # every evaluated point and its loss
        f = evaluate(batch, U, chunk)
        seen.extend(zip(np.asarray(f), np.asarray(U), strict=True))
        return f

    _cmaes.evaluate_in_chunks = recording
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        seen.clear()
        tuning.minimise(objective, tuning.CMAES(), budget=tuning.Budget(steps=args.generations),
                        seed=seed, progress=False)
        best = []
        for loss, u in sorted(((float(f), u) for f, u in seen if np.isfinite(f)),
                              key=lambda t: t[0]):
            if all(np.abs(u - w).max() > 1e-9 for _, w in best):
                best.append((loss, u))
            if len(best) == args.candidates:
                break
        table = []
        for loss, u in best:
            v = dict(zip(names, map(float, objective.space.to_values(u)), strict=True))
            table.append((loss, score_val(v), score_held(v)))
        t = np.array(table)
        row = {"seed": seed, "train": t[:, 0].tolist(), "val": t[:, 1].tolist(),
               "held": t[:, 2].tolist(), "by_train": float(t[0, 2]),
               "by_val": float(t[int(np.argmin(t[:, 1])), 2]),
               "best_possible": float(t[:, 2].min())}
        rows.append(row)
        print(seed, {k: round(row[k], 4) for k in ("by_train", "by_val", "best_possible")},
              flush=True)
    summary = {k: float(np.median([r[k] for r in rows])) for k in
               ("by_train", "by_val", "best_possible")}
    print("medians", summary)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump({"settings": vars(args), "rows": rows, "median": summary}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
