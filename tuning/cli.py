"""``fpic tune`` and ``fpic sweep``: the :data:`TUNE` and :data:`SWEEP` command objects.

Declared in :mod:`tuning.commands` (entry points); exit statuses as for every ``fpic`` command
(0 ok, 1 a failed run or I/O error, 2 a bad option or value, reported before anything runs).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys

import fpic_jax as fj
from fpic_jax import PROG, parse_sets, parse_window, to_json

from . import _defaults

_PLANTS = tuple(reversed(fj.PLANTS))  # dc-motor first: the default
_LOADS = fj.LOAD_NAMES
_EXPERIMENTS = fj.EXPERIMENTS


# ------------------------------------------------------------------------------------------
# shared parsing


def _csv(text: str, what: str, choices=None) -> tuple[str, ...]:
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    if not items:
        raise ValueError(f"{what}: give at least one value")
    if choices is not None:
        for s in items:
            if s not in choices:
                raise ValueError(f"{what}: {s!r} is not one of {', '.join(choices)}")
    return items




def _seeds(text: str, what: str) -> tuple[int, ...]:
    """``"0,1,2"`` -> ``(0, 1, 2)``, each an integer in [0, MAX_SEED]."""
    out = []
    for s in _csv(text, what):
        try:
            seed = int(s)
        except ValueError:
            seed = -1
        if not 0 <= seed <= fj.MAX_SEED:
            raise ValueError(f"{what}: {s!r} is not an integer in [0, 2**63 - 1]")
        out.append(seed)
    return tuple(out)


def parse_weights(text: str, what: str) -> dict[str, float]:
    """``"mu_e=1,e_max=0.5"`` -> ``{"mu_e": 1.0, "e_max": 0.5}`` (a bare name has weight 1)."""
    from ._terms import TERMS

    out = {}
    for item in _csv(text, what):
        name, sep, w = item.partition("=")
        name = name.strip()
        if name not in TERMS:
            raise ValueError(f"{what}: unknown term {name!r}; valid: {', '.join(TERMS)}")
        try:
            out[name] = float(w) if sep else 1.0
        except ValueError:
            raise ValueError(f"{what}: weight of {name} is not a number: {w!r}") from None
        if not math.isfinite(out[name]):
            raise ValueError(f"{what}: weight of {name} must be finite")
    return out


def _add_scenario_arguments(a, *, multi_experiment: bool):
    from fpic_jax import CONTROLLERS, DEFORMATION_NAMES

    a("--plant", choices=_PLANTS, default="dc-motor",
      help="dc-motor (the rig, Section 6) or puma3 (the arm, Section 5) (default: dc-motor)")
    a("--controller", choices=CONTROLLERS, default="wspd", help="kinematic block (default: wspd)")
    a("--deformation", choices=DEFORMATION_NAMES, default="rotation",
      help="adaptive deformation (default: rotation)")
    a("--loads", default="none,1,2", metavar="L1,L2",
      help="dc-motor: spring loads, each a scenario of the batch (default: none,1,2)")
    if multi_experiment:
        a("--experiments", default="trajectory,setpoints", metavar="E1,E2",
          help="dc-motor: trajectory and/or setpoints, each a task of the objective, summed "
               "(default: trajectory,setpoints)")
    else:
        a("--experiment", choices=_EXPERIMENTS, default="trajectory",
          help="dc-motor: trajectory or setpoints (default: trajectory)")
    a("--T", type=float, default=None, metavar="S",
      help="trajectory horizon [s] (default: dc-motor 45 for sweeps and 20 for tuning, i.e.\n"
           "one period after the 10 s transient; puma3 10)")
    a("--window", default=None, metavar="T0:T1",
      help="window of the tracking terms and metrics [s] (default: 10:45 clipped to T on "
           "dc-motor; 1:T on puma3)")
    a("--mismatch-draws", type=int, default=0, metavar="N",
      help="per load (or for the arm), N plants with log-normally perturbed parameters")
    a("--mismatch-spread", type=float, default=0.1, metavar="S",
      help="std of the log of the relative perturbation (default: 0.1)")
    a("--noise-sigma", type=float, default=0.0, metavar="SIGMA",
      help="puma3: position noise std [rad] (> 0: noisy sensing, one key per --noise-seeds)")
    a("--noise-seeds", default="0", metavar="S1,S2", help="puma3: noise seeds (default: 0)")
    a("--set", action="append", default=[], metavar="KEY=VALUE", dest="sets",
      help="starting/frozen parameter or loop key (dt, h_max, ...), as in 'fpic simulate'")
    a("--model", default=None, metavar="MODEL.json",
      help="an identified plant (fpic-model/1, from fpic identify): its parameters replace the "
           "plant's defaults (--set still wins; each load's spring: its nominal constant times "
           "the identified ratio)")
    a("--seed", type=int, default=0, help="seed of model-mismatch draws and random methods")
    a("--no-progress", action="store_true", help="no progress bar")


def _scenario_sets(args, experiments):
    """{experiment: ScenarioSet} from the shared options (:func:`tuning.default_scenarios`)."""
    from ._recipe import default_scenarios

    sets = parse_sets(args.sets, args.plant)
    springs = 1.0
    if getattr(args, "model", None):
        record = fj.load_model(args.model)
        model = fj.model_overrides(record, args.plant)
        if args.plant == "dc-motor":  # the spring constant is the load's: scaled per load below
            model.pop("D_s", None)
            springs = 1.0 if "D_s" in sets else fj.spring_ratio(record)
        sets = {**model, **sets}
    window = parse_window(args.window)
    _seeds(str(args.seed), "--seed")
    if args.T is not None and not (math.isfinite(args.T) and args.T > 0):
        raise ValueError(f"--T must be a horizon > 0 s; got {args.T:g}")
    T_set = sets.pop("T", None)
    T = args.T if args.T is not None else T_set
    if args.mismatch_draws < 0:
        raise ValueError(f"--mismatch-draws must be ≥ 0; got {args.mismatch_draws}")
    if args.plant == "puma3":
        if args.noise_sigma < 0:
            raise ValueError("--noise-sigma must be ≥ 0 rad")
        seeds = _seeds(args.noise_seeds, "--noise-seeds")
    else:
        seeds = (0,)
    out = default_scenarios(
        args.plant, args.controller, args.deformation, experiments=experiments,
        loads=_csv(args.loads, "--loads", _LOADS) if args.plant == "dc-motor" else (),
        T=T, window=window, mismatch_draws=args.mismatch_draws,
        mismatch_spread=args.mismatch_spread, noise_sigma=args.noise_sigma, noise_seeds=seeds,
        seed=args.seed, **sets)
    if springs != 1.0:
        for e, s in out.items():
            p = s.params
            out[e] = dataclasses.replace(s, params=p._replace(
                plant=p.plant._replace(D_s=p.plant.D_s * springs)))
    return out


# ------------------------------------------------------------------------------------------
# tune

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
    _add_scenario_arguments(a, multi_experiment=True)
    a("--params", default=None, metavar="P1,P2",
      help="parameters to tune, the others frozen (default: dc-motor " + DEFAULT_PARAMS[
          "dc-motor"] + "; puma3 " + DEFAULT_PARAMS["puma3"] + "); a gain per joint as "
           "Lambda@0,Lambda@1 or Lambda@* (every joint): Lambda, lam, Lambda2")
    a("--bounds", action="append", default=[], metavar="NAME=LO:HI",
      help="tuning interval of a parameter (repeatable; defaults in tuning.DEFAULT_BOUNDS)")
    a("--method", choices=(*_defaults.METHOD_NAMES, "staged"), default=None,
      help="optimiser: cmaes (the default: the fastest to the best cost on the parametric "
      "problems measured, docs/tuning.md; staged is the default when --params names taps@), "
      "sep-cmaes (diagonal, many parameters), adam, sgd (gradient "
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
    sets = _scenario_sets(argparse.Namespace(**{**vars(args), "sets": kept}), experiments)
    reg = {k: w for k, w in regularization.items() if k != "taps_roughness"}
    return _tune_objective(args, sets, parametric_names(names), weights, reg or None)


def _check_tune_memory(args, sets, k: int) -> None:
    """Refuse (``ValueError``) a tuning whose evaluation cannot fit: every scenario of every
    experiment at once, times the population (cmaes, random) or the copies a gradient carries
    (forward mode: the value and k tangents; reverse mode, checkpointed: about 2)."""
    from ._gradient import resolve_mode

    if args.method in ("cmaes", "sep-cmaes", "random"):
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

    from fpic_jax import format_table, make_gains_record, save_gains

    from ._plots import plot_loss_curves
    from ._recipe import tuned_names
    from ._space import expand_joints, kernel_record, param_space, parse_bounds
    from ._staged import tune_staged
    from ._tune import tune

    fj.use_every_core(args)  # one device per core unless told otherwise
    # every option is checked before anything runs
    experiments = _csv(args.experiments, "--experiments", _EXPERIMENTS)
    if args.plant == "puma3" and args.experiments == "trajectory,setpoints":
        experiments = ("trajectory",)
    args.params = args.params or DEFAULT_PARAMS[args.plant]
    args.terms = args.terms or DEFAULT_TERMS[args.plant]
    names = _csv(args.params, "--params")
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
    fj.check_output_path(args.out, "--out")  # and the PNGs next to it
    dist.join(args)  # one of several processes: joined before any JAX computation

    sets = _scenario_sets(args, experiments)
    first = next(iter(sets.values()))
    names = tuned_names(names, sets)
    _check_tune_memory(args, sets, len(names))
    objective = _tune_objective(args, sets, names, weights, regularization)
    space = objective.space  # with the plant's joint count (per-joint gains)
    launched = dist.launch_if_asked(args)
    if launched is not None:
        return launched
    if dist.is_primary():
        fj.report_devices("tune")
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
        loads=list(_csv(args.loads, "--loads")) if args.plant == "dc-motor" else [],
        dt=first.loop.dt, params=knobs.control, sensing=knobs.sensing,
        tuned=[n for n in space.names if not n.startswith("taps@")],
        scenario=scen,
        objective=objective.describe(), metrics_before=to_json(mb), metrics_after=to_json(ma),
        method=args.method, notes=notes, kernel=kernel_record(space, knobs),
    )
    if result.partial:  # stopped by Ctrl-C: the best so far
        record.update(partial=True, step=len(result.history["loss"]))
    if not dist.is_primary():  # process 0 writes and reports
        return 130 if result.partial else 0
    save_gains(args.out, record)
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
        return 130
    if not args.no_plots:
        stem = os.path.splitext(args.out)[0]
        plot_loss_curves(stem + "_loss.png", {args.method: result.history})
        _responses(sets, before, after, space, stem + "_response.png",
                   f"{args.controller} + {args.deformation}: before (start) and after tuning")
        print(f"wrote {args.out}, {stem}_loss.png, {stem}_response.png")
    else:
        print(f"wrote {args.out}")
    return 0


#: ``fpic tune``.
TUNE = argparse.Namespace(add_arguments=_add_tune_arguments, run=run_tune)


# ------------------------------------------------------------------------------------------
# sweep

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
    _add_scenario_arguments(a, multi_experiment=False)
    a("--grid", action="append", default=[], metavar="NAME=LO:HI:N",
      help="a grid axis (repeatable; ':log' for a geometric grid)")
    a("--random", type=int, default=None, metavar="N", help="N random samples within --bounds")
    a("--bounds", action="append", default=[], metavar="NAME=LO:HI",
      help="box of the random samples (repeatable)")
    a("--metric", default="mu_e", help="metric of the plot and the summary (default: mu_e)")
    a("--reduce", choices=("max", "mean"), default="max",
      help="over scenarios, for the plot and the summary (default: max, the worst case)")
    a("--chunk", type=int, default=64,
      help="points per compiled call of each process (default: 64)")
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

    fj.use_every_core(args)  # one device per core unless told otherwise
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
            fj.check_output_path(path, opt)
    dist.join(args)  # one of several processes: joined before any JAX computation
    if args.grid:
        axes = dict(parse_grid(g) for g in args.grid)
        if len(axes) != len(args.grid):
            raise ValueError("each --grid parameter may appear once")
        size = (math.prod(len(v) for v in axes.values()), len(axes))
    else:
        bounds = parse_bounds(args.bounds)
        size = (args.random, len(bounds))
    s = _scenario_sets(args, (args.experiment,))[args.experiment]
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
    with ckpt.interruptible(), ckpt.using(ckpt.from_args(args, "sweep")):
        res = sweep(s, names, points, axes=axis_values, chunk=args.chunk,
                    progress=not args.no_progress)
    if not primary:  # process 0 writes and reports
        return 130 if res.partial else 0
    save_npz(args.out, res)
    save_csv(csv_path, res)
    if res.partial:
        print(f"{PROG}: interrupted: wrote the {len(res.points)} of {res.total} points done "
              f"(partial) to {args.out}, {csv_path}" + (
                  f"; --resume continues from {args.checkpoint}" if args.checkpoint else ""),
              file=sys.stderr)
        return 130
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
