"""``fpic tune``: the :data:`TUNE` command object.

Declared in :mod:`tuning.commands` (entry point ``tune``); exit statuses as for every ``fpic``
command (0 ok, 1 a failed run or I/O error, 2 a bad option or value, reported before anything
runs). The scenario options it shares with ``fpic sweep``: :mod:`tuning._cli_common`.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import fpic_jax as fj
from fpic_jax.command_line import PROG, report_devices, use_every_core
from fpic_jax.files import check_output_path, to_json

from . import _defaults
from ._cli_common import (
    EXPERIMENTS,
    add_scenario_arguments,
    parse_weights,
    scenario_sets,
    split_csv,
)

# fpic tune's defaults (tuning/_defaults.py), in the CLI's syntax
DEFAULT_PARAMS = {k: ",".join(v) for k, v in _defaults.DEFAULT_PARAMS.items()}
DEFAULT_TERMS = {k: _defaults.weights_text(v) for k, v in _defaults.DEFAULT_TERMS.items()}
DEFAULT_BUDGET = _defaults.DEFAULT_BUDGET

_TUNE_DESCRIPTION = """\
Tune controller parameters through the closed loop, robustly over a batch of scenarios
(loads, model-mismatch draws, noise seeds), by gradients (adam/sgd; forward or reverse mode,
clipped, non-finite steps rejected) or a black-box baseline (cmaes, random) on the same
objective and budget. Terms are normalised by their value at the starting parameters per
scenario (1.0 = the start), aggregated over scenarios (--aggregation) and summed over the
experiments. Writes the gains file (schema fpic-gains/1, see fpic_jax/_gains.py), a loss
curve <out>_loss.png and before/after responses <out>_response.png.

terms: iae, ise, itae, mu_e, e_max (smooth), effort, chattering, saturation (penalty);
chattering_rise, effort_rise (penalty relu(x/x0 - rise_limit)^2, x0 at the start: the PWM
must not switch more, or the motor work harder, than with the starting gains);
set-points: overshoot (soft), overshoot_excess (penalty (overshoot - limit)^2), settle (smooth
time outside the 0.05 rad band)."""


def default_method(names) -> str:
    """``fpic tune``'s method without ``--method``: the measured winner for the family tuned,
    staged for a free kernel's taps (``taps@j`` in ``names``), else CMA-ES."""
    if any(n.partition("@")[0] == "taps" for n in names):
        return _defaults.DEFAULT_METHOD_FREE_KERNEL
    return _defaults.DEFAULT_METHOD


def _add_tune_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = _TUNE_DESCRIPTION
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = (
        "examples:\n"
        "  fpic tune --out gains.json            # the defaults: CMA-ES, 30 s, 7 parameters\n"
        "  fpic tune --method adam --steps 40 --params Lambda,lam,p,lambda_a --out gains.json\n"
        "  fpic tune --plant puma3 --params Lambda,lam --T 2 --terms e_max=1,effort=0.2"
    )
    a = parser.add_argument
    add_scenario_arguments(a, multi_experiment=True)
    a("--params", default=None, metavar="P1,P2",
      help="parameters to tune, the others frozen (default: dc-motor " + DEFAULT_PARAMS[
          "dc-motor"] + "; puma3 " + DEFAULT_PARAMS["puma3"] + "); a gain per joint as "
           "Lambda@0,Lambda@1 or Lambda@* (every joint): Lambda, lam, Lambda2")
    a("--bounds", action="append", default=[], metavar="NAME=LO:HI",
      help="tuning interval of a parameter (repeatable; defaults in tuning.DEFAULT_BOUNDS)")
    a("--method", choices=(*_defaults.METHOD_NAMES, "staged"), default=None,
      help="optimiser: mf-cmaes (the default: CMA-ES on one scenario per experiment for 50 "
      "evaluations per parameter or half the budget, then on every scenario from its best; "
      "the fastest to the best cost on the parametric problems measured, docs/tuning.md; "
      "staged is the default when --params names taps@), cmaes (CMA-ES on every scenario "
      "throughout), sep-cmaes (diagonal, many parameters), adam, sgd (gradient "
      "steps), lbfgs (optax, line search), lm (Levenberg-Marquardt on the objective's "
      "residuals, a step taken only when the true loss falls), hybrid (CMA-ES for 30%% of the "
      "budget, then lm), staged (for a free kernel: CMA-ES on the parametric family, p and eps "
      "in place of the taps with the paper's kernel, for --global-share of the budget, then "
      "adam on --params from its best), random, adabelief (optax)")
    a("--global-share", type=float, default=_defaults.HYBRID_GLOBAL_SHARE, metavar="F",
      help="staged: the share of the budget (steps and time) of its global phase (default: "
           f"{_defaults.HYBRID_GLOBAL_SHARE:g})")
    a("--steps", type=int, default=None,
      help="gradient steps or populations (default: until the time budget)")
    a("--time-budget", type=float, default=DEFAULT_BUDGET, metavar="S",
      help="wall-time budget after compilation [s] (stops at whichever of --steps and this "
           f"comes first; default: {DEFAULT_BUDGET:g})")
    a("--lr", type=float, default=0.1,
      help="learning rate in the unconstrained space (default: 0.1)")
    a("--clip", type=float, default=1.0, help="clip_by_global_norm threshold (0 = off)")
    a("--grad-mode", choices=("auto", "forward", "reverse"), default="auto",
      help="auto: forward mode (jacfwd) for ≤ 6 parameters, else reverse with checkpointing")
    a("--fd-check", action="store_true", help="check the gradient by central differences")
    a("--popsize", type=int, default=8, help="population of cmaes/random (default: 8)")
    a("--starts", type=int, default=1,
      help="lm: rank this many starts (the initial values and random points) in one vmapped "
      "batch and refine the best (default: 1)")
    a("--terms", default=None, metavar="T=W,...",
      help="trajectory terms and weights (default: dc-motor " + DEFAULT_TERMS["dc-motor"] +
           ": the PWM may not switch more than with the starting gains; puma3 " +
           DEFAULT_TERMS["puma3"] + ")")
    a("--setpoint-terms", default=_defaults.weights_text(_defaults.DEFAULT_SETPOINT_TERMS),
      metavar="T=W,...",
      help="set-point terms (default: overshoot_rise=100,settle=0.2: the overshoot may not "
           "grow; overshoot_excess=W is the absolute constraint overshoot ≤ --overshoot-limit)")
    a("--aggregation", choices=fj.AGGREGATIONS, default="smooth_max",
      help="over the scenarios of each experiment (default: smooth_max)")
    a("--temperature", type=float, default=0.05, help="smooth_max temperature (default: 0.05)")
    a("--alpha", type=float, default=0.5, help="CVaR level α (default: 0.5)")
    a("--overshoot-limit", type=float, default=0.5, metavar="PCT",
      help="constraint overshoot ≤ PCT %% (penalty term overshoot_excess; default: 0.5)")
    a("--smoothing", type=float, default=0.0, metavar="SIGMA",
      help="adam/sgd: randomised smoothing, perturbation std in u (0 = off): each gradient is "
           "the blend of first- and zeroth-order estimates of the smoothed loss; the log shows "
           "their cosine and the blend weight")
    a("--smoothing-samples", type=int, default=8, metavar="S",
      help="antithetic pairs per smoothed gradient (2S evaluations; default: 8)")
    a("--blend", choices=("inverse-variance", "first", "zeroth"), default="inverse-variance",
      help="smoothed gradient: inverse-variance blend with a bias check (default), or one "
           "estimator alone")
    a("--backtrack", type=float, default=None, metavar="RATIO",
      help="adam/sgd: reject a point whose loss is above RATIO (> 1) × the best so far and go "
           "back to the best with half the step; accepted steps regrow it (default: off)")
    a("--regularize", action="append", default=[], metavar="NAME=W",
      help="parameter regulariser added to the loss, e.g. taps_roughness=1e-3 (the free "
           "kernel's second-difference smoothness, with --set kernel=taps --params ...,taps@*)")
    a("--rise-limit", type=float, default=_defaults.DEFAULT_RISE_LIMIT, metavar="RATIO",
      help="constraint of the *_rise terms: the term ≤ RATIO × its value at the start "
           "(default: 0.95, a margin for the paper's 45 s beyond the 20 s tuning horizon)")
    a("--out", default="gains.json", metavar="FILE.json", help="gains file (default: gains.json)")
    a("--no-plots", action="store_true", help="skip the PNGs")
    from ._distributed import add_arguments as add_run_arguments

    add_run_arguments(a)


def _regularization(items) -> dict[str, float]:
    """``["taps_roughness=1e-3"]`` -> ``{"taps_roughness": 0.001}`` (names checked later)."""
    out = {}
    for item in items:
        name, sep, w = item.partition("=")
        try:
            weight = float(w) if sep else math.nan
        except ValueError:
            weight = math.nan
        if not (math.isfinite(weight) and weight >= 0):
            raise ValueError(f"--regularize expects NAME=WEIGHT (a number ≥ 0); got {item!r}")
        out[name.strip()] = weight
    return out


def _metrics_table(ev, sets):
    import numpy as np

    table = {}
    for (exp, s), m in zip(sets.items(), ev.metrics, strict=True):
        for b, lab in enumerate(s.labels):
            table[f"{exp}/{lab}"] = {k: float(np.asarray(v)[b]) for k, v in m.items()}
    return table


def _responses(sets, before, after, space, path, title):
    import jax
    import numpy as np

    from ._plots import plot_responses

    panels = {}
    for exp, s in sets.items():
        outs = {}
        for lab, vals in (("before", before), ("after", after)):
            knobs = space.apply(s.knobs, np.asarray(vals))
            outs[lab] = jax.jit(s.rollout)(knobs).trajectory
        t = np.arange(s.loop.n_steps) * s.loop.dt
        for b, name in enumerate(s.labels):
            if exp == "trajectory":
                panels[f"{exp} / {name}: error e [rad]"] = {
                    k: (t, np.asarray(tr.e)[b, :, 0]) for k, tr in outs.items()
                }
            else:
                curves = {"reference": (t, np.asarray(outs["after"].q_nom)[b, :, 0])}
                curves.update({k: (t, np.asarray(tr.q)[b, :, 0]) for k, tr in outs.items()})
                panels[f"{exp} / {name}: position q [rad]"] = curves
    plot_responses(path, panels, title)


def _tune_objective(args, sets, names, weights, regularization):
    """``fpic tune``'s objective over ``names`` on ``sets`` ({experiment: ScenarioSet}) with the
    shared options: :func:`tuning.default_objective`."""
    from ._recipe import default_objective
    from ._space import parse_bounds

    return default_objective(
        args.plant, scenarios=sets, params=names, terms=weights["trajectory"],
        setpoint_terms=weights["setpoints"], aggregation=args.aggregation,
        temperature=args.temperature, alpha=args.alpha, rise_limit=args.rise_limit,
        overshoot_limit=args.overshoot_limit, bounds=parse_bounds(args.bounds),
        regularization=regularization)


def _coarse_objective(args, experiments, weights, regularization, names):
    """``--method staged``'s global objective: the same scenarios and terms with the paper's
    kernel (``--set kernel``/``taps_M`` dropped) over ``names`` with p and ε in place of a free
    kernel's logits (``taps@j``), normalised at its own start."""
    from ._staged import parametric_names

    kept = [s for s in args.sets if s.partition("=")[0].strip() not in ("kernel", "taps_M")]
    sets = scenario_sets(argparse.Namespace(**{**vars(args), "sets": kept}), experiments)
    reg = {k: w for k, w in regularization.items() if k != "taps_roughness"}
    return _tune_objective(args, sets, parametric_names(names), weights, reg or None)


def _check_tune_memory(args, sets, k: int) -> None:
    """Refuse (``ValueError``) a tuning whose evaluation cannot fit: every scenario of every
    experiment at once, times the population (cmaes, mf-cmaes, random) or the copies a gradient
    carries (forward mode: the value and k tangents; reverse mode, checkpointed: about 2)."""
    from ._gradient import resolve_mode

    if args.method in ("cmaes", "mf-cmaes", "sep-cmaes", "random"):
        copies, why = args.popsize, f"a population of {args.popsize}"
    elif args.method == "hybrid":
        copies, why = max(args.popsize, k + 1), f"a population of {args.popsize} or {k} tangents"
    elif args.method == "staged":
        tangents = k + 1 if resolve_mode(args.grad_mode, k) == "forward" else 2
        copies, why = max(args.popsize, tangents), f"a population of {args.popsize}, then adam"
    elif args.method == "lm":
        copies, why = max(k + 1, args.starts), f"the value and {k} tangents, {args.starts} starts"
    elif resolve_mode(args.grad_mode, k) == "forward":
        copies, why = k + 1, f"the value and {k} forward-mode tangents"
    else:
        copies, why = 2, "reverse mode"
    if getattr(args, "smoothing", 0) and args.method in ("adam", "sgd"):
        points = 1 + 2 * args.smoothing_samples
        copies, why = copies * points, f"{why}, at {points} smoothing points"
    need = sum(fj.estimate_memory(s.loop, batch=s.size * copies) for s in sets.values())
    runs = sum(s.size for s in sets.values())
    fj.require_memory(need, f"tuning over {runs} scenario run(s) x {copies} ({why})",
                      "shorten T (--T), use fewer loads or draws, or a smaller --popsize")


def run_tune(args: argparse.Namespace) -> int:
    import numpy as np

    from fpic_jax import format_table, make_gains_record

    from ._plots import plot_loss_curves
    from ._recipe import tuned_names
    from ._space import expand_joints, kernel_record, param_space, parse_bounds
    from ._staged import tune_staged
    from ._tune import tune

    use_every_core(args)  # one device per core unless told otherwise
    # every option is checked before anything runs
    experiments = split_csv(args.experiments, "--experiments", EXPERIMENTS)
    if args.plant == "puma3" and args.experiments == "trajectory,setpoints":
        experiments = ("trajectory",)
    args.params = args.params or DEFAULT_PARAMS[args.plant]
    args.terms = args.terms or DEFAULT_TERMS[args.plant]
    names = split_csv(args.params, "--params")
    args.method = args.method or default_method(names)
    if not any("taps@" in n for n in names):  # a free kernel's logits need the loop: below
        param_space(expand_joints(names, fj.PLANT_JOINTS[args.plant]), parse_bounds(args.bounds))
    regularization = _regularization(args.regularize)
    weights = {"trajectory": parse_weights(args.terms, "--terms"),
               "setpoints": parse_weights(args.setpoint_terms, "--setpoint-terms")}
    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps must be an integer ≥ 1; got {args.steps}")
    if args.time_budget is not None and not args.time_budget > 0:
        raise ValueError(f"--time-budget must be > 0 s; got {args.time_budget:g}")
    if not (args.lr > 0):
        raise ValueError(f"--lr must be > 0; got {args.lr:g}")
    if args.clip < 0:
        raise ValueError(f"--clip must be ≥ 0 (0 = off); got {args.clip:g}")
    if args.popsize < 2:
        raise ValueError(f"--popsize must be ≥ 2; got {args.popsize}")
    if not str(args.out).endswith(".json"):
        raise ValueError(f"--out must name a .json file; got {args.out!r}")
    if not (math.isfinite(args.rise_limit) and args.rise_limit > 0):
        raise ValueError(f"--rise-limit must be a finite ratio > 0; got {args.rise_limit:g}")
    smoothing = None
    if args.smoothing:
        from ._smoothing import Smoothing

        if args.method not in ("adam", "sgd"):
            raise ValueError(f"--smoothing applies to --method adam or sgd, not {args.method}")
        smoothing = Smoothing(args.smoothing, args.smoothing_samples, args.blend).check()
    if args.backtrack is not None and args.method not in ("adam", "sgd", "staged"):
        raise ValueError(f"--backtrack applies to --method adam, sgd or staged, not "
                         f"{args.method}")
    if args.method == "staged":
        if not 0 < args.global_share < 1:
            raise ValueError(f"--global-share must be in (0, 1); got {args.global_share:g}")
    if args.backtrack is not None and not (math.isfinite(args.backtrack) and args.backtrack > 1):
        raise ValueError(f"--backtrack must be a ratio > 1; got {args.backtrack:g}")
    if args.T is None and args.plant == "dc-motor":
        args.T = 20.0
    from . import _checkpoint as ckpt
    from . import _distributed as dist

    dist.check_arguments(args)
    stem = os.path.splitext(args.out)[0]
    for path in (args.out, *(() if args.no_plots else (stem + "_loss.png",
                                                       stem + "_response.png"))):
        check_output_path(path, "--out")  # the gains file and the PNGs next to it
    dist.join(args)  # one of several processes: joined before any JAX computation

    sets = scenario_sets(args, experiments)
    first = next(iter(sets.values()))
    names = tuned_names(names, sets)
    _check_tune_memory(args, sets, len(names))
    objective = _tune_objective(args, sets, names, weights, regularization)
    space = objective.space  # with the plant's joint count (per-joint gains)
    launched = dist.launch_if_asked(args)
    if launched is not None:
        return launched
    if dist.is_primary():
        report_devices("tune")
    common = dict(steps=args.steps, time_budget=args.time_budget, learning_rate=args.lr,
                  clip_norm=args.clip or None, mode=args.grad_mode, fd_check=args.fd_check,
                  popsize=args.popsize, seed=args.seed, progress=not args.no_progress,
                  backtrack=args.backtrack)
    if args.method == "staged":  # Ctrl-C: the best so far, partial
        coarse = _coarse_objective(args, experiments, weights, regularization, names)
        result = ckpt.run_command(args, "tune", tune_staged)(
            coarse, objective, global_share=args.global_share, **common)
    else:
        result = ckpt.run_command(args, "tune", tune)(
            objective, method=args.method, starts=args.starts, smoothing=smoothing, **common)

    before = space.initial(objective.base_knobs[0])
    after = np.array([result.values[n] for n in space.names])
    ev_fn = objective.jit_evaluate_values
    loss0, ev0 = ev_fn(before)
    loss1, ev1 = ev_fn(after)
    mb, ma = _metrics_table(ev0, sets), _metrics_table(ev1, sets)
    status_after = [int(s) for st in ev1.status for s in np.asarray(st)]
    if any(fj.is_error(s) for s in status_after):
        print(f"{PROG}: warning: the tuned parameters fail on some scenario", file=sys.stderr)

    knobs = space.apply(first.knobs, after)
    scen = {
        "experiments": list(sets),
        "T": {e: s.loop.n_steps * s.loop.dt for e, s in sets.items()},
        "window": list(sets.get("trajectory", first).window or (None, None)),
        "labels": {e: list(s.labels) for e, s in sets.items()},
        "mismatch_draws": args.mismatch_draws,
        "mismatch_spread": args.mismatch_spread,
        "effect_draws": getattr(args, "effect_draws", 0),
        "noise_sigma": args.noise_sigma,
        "h_max": first.loop.h_max,
        "substeps": first.loop.substeps,
    }
    notes = (f"loss {float(loss0):.6g} -> {float(loss1):.6g}; {args.method} "
             f"({result.stats.get('gradients') or result.stats.get('jacobian') or 'black box'}), "
             f"{len(result.history['time'])} steps, {result.stats.get('rejected', 0)} rejected, "
             f"{result.stats['failed']} failed, compile {result.compile_time:.1f} s")
    if result.moved:
        notes += f"; start moved inside bounds: {', '.join(result.moved)}"
    fd = result.stats.get("fd_check")
    if fd is not None:
        notes += f"; finite-difference check: max rel. error {fd['rel_error']:.2e}"
    record = make_gains_record(
        controller=args.controller, deformation=args.deformation, plant=args.plant,
        loads=list(split_csv(args.loads, "--loads")) if args.plant == "dc-motor" else [],
        dt=first.loop.dt, params=knobs.control, sensing=knobs.sensing,
        tuned=[n for n in space.names if not n.startswith("taps@")],
        scenario=scen,
        objective=objective.describe(), metrics_before=to_json(mb), metrics_after=to_json(ma),
        method=args.method, notes=notes, kernel=kernel_record(space, knobs),
    )
    if result.partial:  # stopped by Ctrl-C: the best so far
        record.update(partial=True, step=len(result.history["loss"]))
    if not dist.is_primary():  # process 0 writes and reports
        return ckpt.partial_status() if result.partial else 0
    fj.save_gains_or_print(args.out, record, PROG)  # the gains printed if the write fails
    rows = {}
    for k in mb:
        for m in ("mu_e", "e_max", "overshoot_pct", "overshoot_meas_pct"):
            if m in mb[k]:
                rows.setdefault(k, {})[f"{m} before"] = mb[k][m]
                rows[k][f"{m} after"] = ma[k][m]
    print(f"tuned {', '.join(f'{n} = {v:.6g}' for n, v in result.values.items())}")
    print(f"objective {float(loss0):.6g} -> {float(loss1):.6g}   ({notes})")
    print(format_table(rows))
    if result.partial:
        print(f"{PROG}: interrupted at step {record['step']}: wrote the best so far to "
              f"{args.out} (\"partial\": true)" + (
                  f"; --resume continues from {args.checkpoint}" if args.checkpoint else ""),
              file=sys.stderr)
        return ckpt.partial_status()
    if not args.no_plots:
        plot_loss_curves(stem + "_loss.png", {args.method: result.history})
        _responses(sets, before, after, space, stem + "_response.png",
                   f"{args.controller} + {args.deformation}: before (start) and after tuning")
        print(f"wrote {args.out}, {stem}_loss.png, {stem}_response.png")
    else:
        print(f"wrote {args.out}")
    return 0


#: ``fpic tune``.
TUNE = argparse.Namespace(add_arguments=_add_tune_arguments, run=run_tune)
