"""What ``fpic tune`` and ``fpic sweep`` share: the scenario options (plant, loads, horizon,
window, mismatch draws, noise, ``--set``, ``--model``), their parsing into scenario sets,
comma lists, seeds and term weights.

The commands themselves: :mod:`tuning.tune_cli` and :mod:`tuning.sweep_cli` (declared in
:mod:`tuning.commands`).
"""

from __future__ import annotations

import dataclasses
import math

import fpic_jax as fj
from fpic_jax.command_line import MAX_SEED, parse_sets, parse_window

PLANTS = tuple(reversed(fj.PLANTS))  # dc-motor first: the default
LOADS = fj.LOAD_NAMES
EXPERIMENTS = fj.EXPERIMENTS


def split_csv(text: str, what: str, choices=None) -> tuple[str, ...]:
    """``"a, b"`` -> ``("a", "b")``; ``ValueError`` naming ``what`` when empty or not in
    ``choices``."""
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    if not items:
        raise ValueError(f"{what}: give at least one value")
    if choices is not None:
        for s in items:
            if s not in choices:
                raise ValueError(f"{what}: {s!r} is not one of {', '.join(choices)}")
    return items


def parse_seeds(text: str, what: str) -> tuple[int, ...]:
    """``"0,1,2"`` -> ``(0, 1, 2)``, each an integer in [0, MAX_SEED]."""
    out = []
    for s in split_csv(text, what):
        try:
            seed = int(s)
        except ValueError:
            seed = -1
        if not 0 <= seed <= MAX_SEED:
            raise ValueError(f"{what}: {s!r} is not an integer in [0, 2**63 - 1]")
        out.append(seed)
    return tuple(out)


def parse_weights(text: str, what: str) -> dict[str, float]:
    """``"mu_e=1,e_max=0.5"`` -> ``{"mu_e": 1.0, "e_max": 0.5}`` (a bare name has weight 1)."""
    from ._terms import TERMS

    out = {}
    for item in split_csv(text, what):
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


def add_scenario_arguments(a, *, multi_experiment: bool):
    """Declare the scenario options with ``a`` (``parser.add_argument``); ``fpic tune`` takes
    ``--experiments`` (several), ``fpic sweep`` ``--experiment`` (one)."""
    from fpic_jax import CONTROLLERS, DEFORMATION_NAMES

    a("--plant", choices=PLANTS, default="dc-motor",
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
        a("--experiment", choices=EXPERIMENTS, default="trajectory",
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
    a("--effect-draws", type=int, default=0, metavar="N",
      help="dc-motor: per load, N rigs with the bench's effects (deadband, breakaway, sag, "
           "backlash) drawn over plausible ranges (tuning.EFFECT_RANGES)")
    a("--noise-sigma", type=float, default=0.0, metavar="SIGMA",
      help="puma3: position noise std [rad] (> 0: noisy sensing, one key per --noise-seeds)")
    a("--noise-seeds", default="0", metavar="S1,S2", help="puma3: noise seeds (default: 0)")
    a("--set", action="append", default=[], metavar="KEY=VALUE", dest="sets",
      help="starting/frozen parameter or loop key (dt, h_max, ...), as in 'fpic simulate'")
    a("--model", default=None, metavar="MODEL.json|PRESET",
      help="an identified plant (fpic-model/1, from fpic identify) or a preset shipped with the "
           f"package ({', '.join(fj.MODEL_PRESETS)}): its parameters replace the plant's "
           "defaults, a preset's encoder chain and deformation limit the loop's starting values "
           "(--set still wins; each load's spring: its nominal constant times the identified "
           "ratio)")
    a("--seed", type=int, default=0, help="seed of model-mismatch draws and random methods")
    a("--no-progress", action="store_true", help="no progress bar")


def scenario_sets(args, experiments):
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
        sets = {**fj.model_loop_overrides(record), **model, **sets}
    window = parse_window(args.window)
    parse_seeds(str(args.seed), "--seed")
    if args.T is not None and not (math.isfinite(args.T) and args.T > 0):
        raise ValueError(f"--T must be a horizon > 0 s; got {args.T:g}")
    T_set = sets.pop("T", None)
    T = args.T if args.T is not None else T_set
    if args.mismatch_draws < 0:
        raise ValueError(f"--mismatch-draws must be ≥ 0; got {args.mismatch_draws}")
    effects = getattr(args, "effect_draws", 0)
    if effects < 0 or (effects and args.plant != "dc-motor"):
        raise ValueError(f"--effect-draws must be ≥ 0, and applies to --plant dc-motor only; "
                         f"got {effects}")
    if effects:
        sets["effect_draws"] = effects
    if args.plant == "puma3":
        if args.noise_sigma < 0:
            raise ValueError("--noise-sigma must be ≥ 0 rad")
        seeds = parse_seeds(args.noise_seeds, "--noise-seeds")
    else:
        seeds = (0,)
    out = default_scenarios(
        args.plant, args.controller, args.deformation, experiments=experiments,
        loads=split_csv(args.loads, "--loads", LOADS) if args.plant == "dc-motor" else (),
        T=T, window=window, mismatch_draws=args.mismatch_draws,
        mismatch_spread=args.mismatch_spread, noise_sigma=args.noise_sigma, noise_seeds=seeds,
        seed=args.seed, **sets)
    if springs != 1.0:
        for e, s in out.items():
            p = s.params
            out[e] = dataclasses.replace(s, params=p._replace(
                plant=p.plant._replace(D_s=p.plant.D_s * springs)))
    return out
