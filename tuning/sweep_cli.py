"""``fpic sweep``: the :data:`SWEEP` command object.

Declared in :mod:`tuning.commands` (entry point ``sweep``); exit statuses as for every ``fpic``
command (0 ok, 1 a failed run or I/O error, 2 a bad option or value, reported before anything
runs). The scenario options it shares with ``fpic tune``: :mod:`tuning._cli_common`.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

from fpic_jax.command_line import PROG, use_every_core
from fpic_jax.files import check_output_path

from ._cli_common import add_scenario_arguments, scenario_sets

_SWEEP_DESCRIPTION = """\
Sweep controller parameters over a grid (--grid NAME=LO:HI:N[:log] or NAME=V1,V2,..., repeat
for more axes) or random samples (--random N with --bounds NAME=LO:HI), every point over every
scenario (loads, mismatch draws), vmapped in chunks and sharded across all JAX devices. Each
(point, scenario) keeps its status: failed runs are reported, the rest kept. Writes NPZ
(--out), CSV (--csv, default next to --out) and a heatmap / line / facet plot (--plot).

metrics: mu_e, e_max, sigma_e [rad] over the window, rms_Q, chattering [Q/s]; with
--experiment setpoints also overshoot_pct [%], t_s [s], e_ss [rad] (worst set-point)."""


def _add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = _SWEEP_DESCRIPTION
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = (
        "examples:\n"
        "  fpic sweep --grid Lambda=5:80:32 --grid lam=20:160:32 --metric mu_e "
        "--out sweep.npz --plot sweep.png\n"
        "  fpic sweep --grid Lambda=5:80:8 --grid lam=20:160:8 --grid H=50:400:8 --T 20\n"
        "  fpic sweep --random 200 --bounds Lambda=5:80 --bounds p=0:3 --metric e_max"
    )
    a = parser.add_argument
    add_scenario_arguments(a, multi_experiment=False)
    a("--grid", action="append", default=[], metavar="NAME=LO:HI:N",
      help="a grid axis (repeatable; ':log' for a geometric grid)")
    a("--random", type=int, default=None, metavar="N", help="N random samples within --bounds")
    a("--bounds", action="append", default=[], metavar="NAME=LO:HI",
      help="box of the random samples (repeatable)")
    a("--metric", default="mu_e", help="metric of the plot and the summary (default: mu_e)")
    a("--reduce", choices=("max", "mean"), default="max",
      help="over scenarios, for the plot and the summary (default: max, the worst case)")
    a("--chunk", type=int, default=64,
      help="points per compiled call of each device (default: 64)")
    a("--out", default="sweep.npz", metavar="FILE.npz", help="results (default: sweep.npz)")
    a("--csv", default=None, metavar="FILE.csv", help="CSV (default: <out>.csv)")
    a("--plot", default=None, metavar="FILE.png", help="plot (default: none)")
    from ._distributed import add_arguments as add_run_arguments

    add_run_arguments(a)


def run_sweep(args: argparse.Namespace) -> int:
    import jax
    import numpy as np

    from fpic_jax import describe, is_error

    from ._space import parse_bounds
    from ._sweep import (
        check_sweep_memory,
        grid_points,
        parse_grid,
        random_points,
        save_csv,
        save_npz,
        sweep,
    )

    use_every_core(args)  # one device per core unless told otherwise
    if bool(args.grid) == (args.random is not None):
        raise ValueError("give either --grid (one or more) or --random N with --bounds")
    metrics_ok = ("mu_e", "e_max", "sigma_e", "rms_Q", "chattering")
    if args.experiment == "setpoints":
        metrics_ok += ("overshoot_pct", "t_s", "e_ss")
    if args.metric not in metrics_ok:
        raise ValueError(f"--metric must be one of {', '.join(metrics_ok)}; got {args.metric!r}")
    if args.chunk < 1:
        raise ValueError(f"--chunk must be ≥ 1; got {args.chunk}")
    if not str(args.out).endswith(".npz"):
        raise ValueError(f"--out must name a .npz file; got {args.out!r}")
    from . import _checkpoint as ckpt
    from . import _distributed as dist

    dist.check_arguments(args)
    csv_path = args.csv or os.path.splitext(args.out)[0] + ".csv"
    for path, opt in ((args.out, "--out"), (csv_path, "--csv"), (args.plot, "--plot")):
        if path:
            check_output_path(path, opt)
    dist.join(args)  # one of several processes: joined before any JAX computation
    if args.grid:
        axes = dict(parse_grid(g) for g in args.grid)
        if len(axes) != len(args.grid):
            raise ValueError("each --grid parameter may appear once")
        size = (math.prod(len(v) for v in axes.values()), len(axes))
    else:
        bounds = parse_bounds(args.bounds)
        size = (args.random, len(bounds))
    s = scenario_sets(args, (args.experiment,))[args.experiment]
    check_sweep_memory(s, *size, args.chunk)  # before the grid is built
    if args.grid:
        names, points = grid_points(axes)
        axis_values = tuple(axes.values())
    else:
        names, points = random_points(bounds, args.random, args.seed)
        axis_values = None
    launched = dist.launch_if_asked(args)
    if launched is not None:
        return launched
    primary = dist.is_primary()
    if primary:
        print(f"sweep {len(points)} points x {s.size} scenarios on {len(jax.devices())} "
              f"device(s) ({jax.devices()[0].platform}, {dist.process_count()} process(es))",
              file=sys.stderr)
    with ckpt.session(args, "sweep"):
        res = sweep(s, names, points, axes=axis_values, chunk=args.chunk,
                    progress=not args.no_progress)
    if not primary:  # process 0 writes and reports
        return ckpt.partial_status() if res.partial else 0
    save_npz(args.out, res)
    save_csv(csv_path, res)
    if res.partial:
        print(f"{PROG}: interrupted: wrote the {len(res.points)} of {res.total} points done "
              f"(partial) to {args.out}, {csv_path}" + (
                  f"; --resume continues from {args.checkpoint}" if args.checkpoint else ""),
              file=sys.stderr)
        return ckpt.partial_status()
    points = res.points
    failed = is_error(res.status)
    z = res.reduced(args.metric, args.reduce)
    print(f"{failed.any(axis=1).sum()} of {len(points)} points failed on some scenario")
    for st in np.unique(res.status[failed]) if failed.any() else ():
        print(f"  {describe(int(st))}: {(res.status == st).sum()} runs")
    if np.isfinite(z).any():
        i = int(np.nanargmin(z))
        best = ", ".join(f"{n} = {v:g}" for n, v in zip(names, points[i], strict=True))
        print(f"best {args.reduce} {args.metric} = {z[i]:.6g} at {best}")
    if args.plot:
        from ._plots import plot_sweep

        plot_sweep(args.plot, res, args.metric, args.reduce)
    print(f"wrote {args.out}, {csv_path}" + (f", {args.plot}" if args.plot else ""))
    return 0


#: ``fpic sweep``.
SWEEP = argparse.Namespace(add_arguments=_add_sweep_arguments, run=run_sweep)
