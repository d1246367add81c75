"""``fpic identify``: fit the plant to logged experiments and write an ``fpic-model/1`` file.

Declared in :mod:`tuning.commands` (entry point ``identify``). Exit statuses as for every
``fpic`` command: 0 ok, 1 an I/O error or a poor fit (one that did not converge or does not
explain its logs: said first, the model not written unless ``--accept-poor-fit``), 2 a bad
option, value or log (reported before any fit).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

import numpy as np

import fpic_jax as fj
from fpic_jax.command_line import parse_sets, report_devices, use_every_core
from fpic_jax.files import atomic_open, check_output_path

EPILOG = """\
examples:
  fpic identify chirp.csv traj.csv --load 1 --out model.json --plot fit.png
  fpic identify id.csv --out model.json --params J,omega0,tau_c     (which to fit)
  fpic identify id.csv --out model.json --set tau_s=4.0            (start / held values)
  fpic identify arm.csv --plant puma3 --noise 1e-6 --segment 0.5 --out arm.json
  fpic simulate --model model.json ...   fpic tune --model model.json ...
  fpic rig emulate --model model.json ...

Logs: the rig's telemetry CSV (fpic rig run --csv) or any CSV with t, q (q0, q1, ...) and
pwm (u0, u1, ...) columns; only time, encoder position and the applied input are read.
The motor's torques and inertia scale together (position and PWM cannot tell them apart):
tau_s is held as the anchor, theta_w is tied into J and b into omega0 (see docs/identify.md).
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Identify the plant from logged experiments: simulation-error least "
                     "squares (multiple shooting) driven by the logged input; prints each "
                     "parameter with its standard error and correlations, the fit per log and "
                     "what the logs cannot tell apart; writes an fpic-model/1 JSON.")
    p.epilog = EPILOG
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("logs", nargs="+", metavar="LOG.csv", help="experiment logs (CSV)")
    p.add_argument("--plant", choices=("dc-motor", "puma3"), default="dc-motor",
                   help="the plant to fit (default: dc-motor)")
    p.add_argument("--load", choices=fj.LOAD_NAMES, default="none",
                   help="dc-motor: the spring mounted during the logs (default: none)")
    p.add_argument("--out", required=True, metavar="MODEL.json", help="model file to write")
    p.add_argument("--params", default=None, metavar="P1,P2",
                   help="parameters to fit (default: dc-motor J,omega0,tau_c[,D_s]; puma3 "
                        "Theta1,L2,L3,m2,m3)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="sets",
                   help="start value of a plant parameter (the held ones stay there)")
    p.add_argument("--segment", type=float, default=None, metavar="S",
                   help="multiple-shooting segment [s] (default: dc-motor 2, puma3 0.5)")
    p.add_argument("--noise", type=float, default=None, metavar="SIGMA",
                   help="position noise std [rad] (default: the encoder count/√12)")
    p.add_argument("--units", choices=("rad", "counts"), default="rad",
                   help="the logs' position unit (counts: times the encoder resolution)")
    p.add_argument("--max-steps", type=int, default=60, metavar="N",
                   help="Levenberg–Marquardt steps at most (default: 60)")
    p.add_argument("--max-rel-std", type=float, default=0.5, metavar="R",
                   help="a direction with a relative standard error above R is held "
                        "(default: 0.5)")
    p.add_argument("--plot", default=None, metavar="FIT.png",
                   help="measured vs simulated position and the residuals, per log")
    p.add_argument("--accept-poor-fit", action="store_true",
                   help="write the model (and exit 0) even when the fit did not converge or "
                        "its residuals are far above the noise (it still says so)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _spec(args, sets):
    import tuning

    if args.plant == "dc-motor":
        return tuning.motor_spec(load=args.load, **sets)
    if args.load != "none":
        raise ValueError("--load applies to --plant dc-motor only")
    spec = tuning.puma_spec()
    if sets:
        spec = dataclasses.replace(spec, params=spec.params._replace(**sets))
    return spec


def _check(args) -> None:
    if args.segment is not None and not (math.isfinite(args.segment) and args.segment > 0):
        raise ValueError(f"--segment must be a finite number > 0 s; got {args.segment:g}")
    if args.noise is not None and not (math.isfinite(args.noise) and args.noise > 0):
        raise ValueError(f"--noise must be a finite number > 0 rad; got {args.noise:g}")
    if args.max_steps < 1:
        raise ValueError(f"--max-steps must be an integer ≥ 1; got {args.max_steps}")
    if not (math.isfinite(args.max_rel_std) and args.max_rel_std > 0):
        raise ValueError(f"--max-rel-std must be a finite number > 0; got {args.max_rel_std:g}")
    if not str(args.out).endswith(".json"):
        raise ValueError(f"--out must name a .json file; got {args.out!r}")
    check_output_path(args.out, "--out")
    if args.plot is not None:
        if not str(args.plot).endswith(".png"):
            raise ValueError(f"--plot must name a .png file; got {args.plot!r}")
        check_output_path(args.plot, "--plot")


def format_result(result) -> str:
    """The parameter table, correlations, combinations, fit per log and the statements."""
    rows = {n: {"value": result.values[n], "std err": result.std_errors[n],
                "rel [%]": 100 * result.rel_std[n]} for n in result.fitted}
    lines = []
    if result.problems:
        lines += ["WARNING: this fit does not support its estimates"]
        lines += [f"  ! {s}" for s in result.problems] + [""]
    lines += ["identified parameters (std err: Gauss–Newton, scaled by the residual variance "
              "and correlation time" + ("; NOT the errors of this poor fit, see the warning"
                                        if result.problems else "") + ")",
              fj.format_table(rows, ".5g", "parameter")]
    if len(result.fitted) > 1:
        corr = {n: {m: float(result.correlation[i, j]) for j, m in enumerate(result.fitted)}
                for i, n in enumerate(result.fitted)}
        lines += ["", "correlation", fj.format_table(corr, "+.3f", "")]
    if result.combinations:
        combo = {c["text"]: {"value": c["value"], "std err": c["std_error"],
                             "rel [%]": 100 * c["std_error"] / abs(c["value"])}
                 for c in result.combinations}
        lines += ["", "what the logs determine (identifiable combinations)",
                  fj.format_table(combo, ".5g", "combination")]
    fits = {}
    for log in result.logs:
        f, s = log["fit"], log["simulation"]
        fits[log["name"]] = {"NRMSE q": f["nrmse_q"], "VAF q [%]": f["vaf_q"],
                             "NRMSE q̇": f["nrmse_qd"], "VAF q̇ [%]": f["vaf_qd"],
                             "free-run NRMSE q": s["nrmse_q"], "segments": log["segments"]}
    lines += ["", "fit per log (q̇ derived from the encoder; free run: one simulation from the "
              "first state)", fj.format_table(fits, ".4g", "log")]
    fit = result.fit
    lines += ["", f"{fit['steps']} Levenberg–Marquardt steps in {fit['seconds']:.1f} s "
                  f"({'converged' if fit['converged'] else 'NOT converged: raise --max-steps'}); "
                  f"residual std {fit['residual_std']:.3g} σ, correlation time "
                  f"{fit['correlation_time']:.1f} samples", "", "identifiability:"]
    lines += [f"  - {s}" for s in result.statements[len(result.problems):]]
    return "\n".join(lines)


def plot_fit(path: str, result, title: str = "") -> None:
    """Per log: measured and simulated position (fit and free run), and the fit's residual."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(result.traces)
    fig, axs = plt.subplots(2 * n, 1, figsize=(9, 4.4 * n), squeeze=False)
    for k, (tr, log) in enumerate(zip(result.traces, result.logs, strict=True)):
        ax, rx = axs[2 * k, 0], axs[2 * k + 1, 0]
        t = tr["t"]
        for j in range(tr["q"].shape[1]):
            sfx = f" q{j}" if tr["q"].shape[1] > 1 else ""
            ax.plot(t, tr["q"][:, j], lw=1.2, label=f"measured{sfx}")
            ax.plot(t, tr["q_fit"][:, j], lw=0.8, ls="--", label=f"fit (re-anchored){sfx}")
            ax.plot(t, tr["q_sim"][:, j], lw=0.6, alpha=0.7, label=f"free run{sfx}")
            rx.plot(t, 1e3 * (tr["q"][:, j] - tr["q_fit"][:, j]), lw=0.6, label=f"residual{sfx}")
        for t0 in tr["starts"][1:]:
            rx.axvline(t0, color="0.8", lw=0.5)
        ax.set_title(f"{log['name']}: NRMSE {log['fit']['nrmse_q']:.3g}, "
                     f"VAF {log['fit']['vaf_q']:.2f} %", fontsize=9)
        ax.set_ylabel("q [rad]")
        rx.set_ylabel("measured − fit [mrad]")
        rx.set_xlabel("t [s]")
        for a in (ax, rx):
            a.grid(alpha=0.3)
            a.legend(fontsize=7, loc="upper right")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_open(path, "wb") as f:
        fig.savefig(f, dpi=110, format="png")
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    import tuning

    use_every_core(args)  # one device per core unless told otherwise
    _check(args)
    sets = parse_sets(args.sets, args.plant)
    plant_names = fj.PARAMS.names("plant", args.plant)
    others = [k for k in sets if k not in plant_names]
    if others:
        raise ValueError(f"--set {others[0]}: fpic identify takes the plant's parameters "
                         f"({', '.join(plant_names)})")
    spec = _spec(args, sets)
    fit = None
    if args.params is not None:
        fit = tuple(s.strip() for s in args.params.split(",") if s.strip())
        if not fit:
            raise ValueError("--params: give at least one name")
    resolution = spec.resolution if args.plant == "dc-motor" else None
    if args.units == "counts" and resolution is None:
        raise ValueError("--units counts applies to the rig's encoder (--plant dc-motor)")
    logs = [tuning.load_log(p, units=args.units, resolution=resolution, u_limit=spec.u_limit)
            for p in args.logs]
    segment = args.segment if args.segment is not None else (
        2.0 if args.plant == "dc-motor" else 0.5)
    report_devices("identify")
    result = tuning.identify(logs, spec, fit=fit, segment=segment, noise=args.noise,
                             max_steps=args.max_steps, max_rel_std=args.max_rel_std,
                             progress=not args.no_progress)
    print(format_result(result))
    poor = bool(result.problems) and not args.accept_poor_fit
    if not poor:
        fj.save_model(args.out, result.model_record())
        print(f"\nwrote {args.out}")
    if args.plot:
        plot_fit(args.plot, result, f"fpic identify: {spec.name}")
        print(f"wrote {args.plot}")
    if not np.isfinite(result.fit["cost"]):
        print("the fit's cost is not finite", file=sys.stderr)
        return 1
    if poor:
        why = tuning.identification.problem_summary(result.fit)
        print(f"fpic identify: a poor fit ({why}); {args.out} not written "
              "(--accept-poor-fit writes it anyway)", file=sys.stderr)
        return 1
    return 0


#: The command object (``add_arguments``/``run``) named by :data:`tuning.commands.IDENTIFY`.
IDENTIFY = argparse.Namespace(add_arguments=add_arguments, run=run)
