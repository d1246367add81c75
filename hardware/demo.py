"""``fpic demo``: tune WSPD + rotation on the rig model, export to the emulated rig, run.

On a machine with nothing attached: tune the rig's controller on the motor model as ``fpic tune``
does by default (its method, parameters and trajectory objective: ``tuning.DEFAULT_METHOD``,
``DEFAULT_PARAMS["dc-motor"]``, ``DEFAULT_TERMS["dc-motor"]``; a short budget), start the
emulated rig on a pseudo-terminal in this process, run the paper's trajectory experiment on the
rig's factory gains (the paper's), export the tuned gains over the serial link (validate,
stage, commit, read back, save), run it again, and write the CSVs, plots, the gains file and a
before/after summary. ``fpic demo --help`` names the method and parameters of this build.

``fpic demo --identify`` closes the sim-to-real loop instead (issue 15): on an emulated rig whose
true constants differ from the defaults (:data:`TRUE_SCALES`: J ×1.3, τ_c ×1.5, τ_s ×0.9,
D_s ×1.2), excite it (an open-loop chirp and the closed-loop trajectory on the factory gains),
identify the plant from those logs (``tuning.identify``), tune on the identified model, on the
nominal model and, as the reference, on the true one, export each gain set and run it on the
true rig: a table of μ_e and e_max of the three, the model file and the logs.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time

import fpic_jax as fj
import tuning as tuning_defaults  # fpic tune's defaults (tuning.DEFAULT_*)
from fpic_jax.command_line import report_devices, use_every_core
from fpic_jax.files import check_output_path, write_json

PROG = "fpic demo"


def _description() -> str:
    """``fpic demo --help``'s text: what :func:`run` does, the tuner as tuning's defaults say."""
    return (
        f"On a machine with nothing attached: tune {', '.join(TUNED)} of WSPD + rotation on "
        f"the motor model with {tuning_defaults.DEFAULT_METHOD} (fpic tune's default method, "
        f"parameters and trajectory objective, {' + '.join(TERMS)}; for --budget seconds or "
        "--steps steps, on --tune-horizon runs of --load), start the emulated rig on a "
        "pseudo-terminal in this process, run the paper's trajectory experiment on the rig's "
        "factory gains (the paper's), export the tuned gains over the serial link (validate, "
        "stage, commit, read back, save), run it again, and write the CSVs, plots, the gains "
        "file and a before/after summary. --identify runs the sim-to-real loop instead (below)."
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = _description()
    a = parser.add_argument
    a("--out", default="fpic-demo", help="output directory (default: ./fpic-demo)")
    a(
        "--load",
        choices=fj.LOAD_NAMES,
        default="1",
        help="spring load on the rig, for tuning and the runs (default: 1)",
    )
    a("--steps", type=int, default=None,
      help=f"tuning steps of {tuning_defaults.DEFAULT_METHOD}, fpic tune's default method "
           "(CMA-ES: populations; default: until --budget; --identify: "
           f"{IDENTIFY_GENERATIONS} CMA-ES populations per model)")
    a(
        "--budget",
        type=float,
        default=40.0,
        help="tuning wall-clock budget [s] after compilation (default: 40)",
    )
    a(
        "--tune-horizon",
        type=float,
        default=10.0,
        help="horizon of the tuning runs [s] (default: 10)",
    )
    a(
        "--duration",
        type=float,
        default=45.0,
        help="length of each rig experiment [s] (default: 45, the paper's)",
    )
    a(
        "--no-tune",
        action="store_true",
        help="skip tuning: export the paper's gains (Λ = 25, λ = 95)",
    )
    a(
        "--controller",
        choices=("jax", "firmware", "firmware-due"),
        default="jax",
        help="controller of the emulated rig: jax (default), firmware (the C++ firmware core "
        "in double) or firmware-due (the DUE sketch's float build with the integer weighted "
        "sum), built with g++: the runs exercise the code that would run on the board",
    )
    a(
        "--identify",
        action="store_true",
        help="sim-to-real: excite an emulated rig whose true constants differ from the "
        "defaults (J x1.3, tau_c x1.5, tau_s x0.9, D_s x1.2), identify its plant from the "
        "logs, tune on the identified, the nominal and the true model, run the three gain sets "
        "on the true rig and compare",
    )
    a(
        "--chirp",
        type=float,
        default=20.0,
        help="--identify: length of the open-loop chirp log [s] (default: 20)",
    )
    a(
        "--dither",
        type=int,
        default=None,
        help="--identify: encoder grid phases per tuning scenario (default: 2; more: a "
        "smoother objective, slower)",
    )
    a(
        "--model",
        default=None,
        metavar="MODEL.json|PRESET",
        help="the rig's plant: a model file (fpic-model/1) or a preset shipped with the package "
        f"({', '.join(fj.MODEL_PRESETS)}); it is both the model the gains are tuned on and the "
        "emulated motor (default: today's rig model). Its plant only: a preset's encoder chain "
        "is not the rig firmware's (docs/choices.md, 'Which model the demo and the "
        "reproduction use')",
    )
    a("--no-progress", action="store_true", help="no progress bars")


def demo_plant(args: argparse.Namespace) -> dict[str, float] | None:
    """The plant constants of ``--model`` for ``--load`` (None: today's rig model);
    ``ValueError`` for a bad file or name, or with ``--identify`` (whose true rig is the
    defaults × :data:`TRUE_SCALES`)."""
    if not getattr(args, "model", None):
        return None
    if args.identify:
        raise ValueError("--model does not apply with --identify (its true rig is today's model "
                         "with J x1.3, tau_c x1.5, tau_s x0.9, D_s x1.2)")
    return fj.model_overrides(fj.load_model(args.model), "dc-motor", args.load)


#: --identify: the emulated rig's true constants, as factors of the defaults (of the load's D_s).
TRUE_SCALES = {"J": 1.3, "tau_c": 1.5, "tau_s": 0.9, "D_s": 1.2}
#: --identify: encoder grid phases per tuning scenario (tuning.motor_scenarios dither_draws).
IDENTIFY_DITHER = 2
#: --identify: the chirp's amplitude [PWM] and band [Hz].
CHIRP = {"exc_amp": 100.0, "exc_f0": 0.2, "exc_f1": 6.0}


def true_plant(load: str) -> dict[str, float]:
    """The emulated rig's true constants: :data:`TRUE_SCALES` times the defaults of ``load``."""
    nominal = fj.motor_params(load)
    return {k: float(getattr(nominal, k)) * f for k, f in TRUE_SCALES.items()
            if float(getattr(nominal, k)) > 0}


def _say(msg: str) -> None:
    print(msg, flush=True)


#: What the demo tunes: ``fpic tune``'s default set on the rig (the gains, the IIR cut-off f_c,
#: ε and q̈_max; the filter's delay is what limits the paper's gains on the rig model).
TUNED = tuning_defaults.DEFAULT_PARAMS["dc-motor"]
#: The trajectory objective: ``fpic tune``'s (tracking; the PWM may not switch more).
TERMS = tuning_defaults.DEFAULT_TERMS["dc-motor"]
#: --identify: CMA-ES populations per model when --steps is not given.
IDENTIFY_GENERATIONS = 30


def tuning_objective(load: str, horizon: float, plant=None, dither: int = 0):
    """The demo's objective: ``fpic tune``'s recipe (:func:`tuning.default_objective`) on one
    load's trajectory over ``horizon`` s (a mean over the dither phases), h_max = 350."""
    import tuning

    return tuning.default_objective(params=TUNED, terms=dict(TERMS), loads=(load,), T=horizon,
                                    experiments=("trajectory",), aggregation="mean", h_max=350,
                                    dither_draws=dither, **dict(plant or {}))


def tune_gains(load: str, steps: int | None, budget: float | None, horizon: float,
               progress: bool, plant=None, method: str = tuning_defaults.DEFAULT_METHOD,
               dither: int = 0):
    """``(values, note, before, after)``: :data:`TUNED` on the rig model (its plant constants
    ``plant``, MotorParams fields, where given) by ``fpic tune``'s default method and
    trajectory objective, or None on fallback. ``method``: the tuner (``"cmaes"``: populations
    of 8, seed 0, deterministic when ``budget`` is None); ``dither``: encoder grid phases per
    scenario (a smoother objective).

    Only a bad setting (``ValueError``) or a tuned set whose run fails (``SimulationError``)
    falls back, with a warning on stderr; any other error is a bug and propagates.
    """
    import tuning
    from fpic_jax import SimulationError

    try:
        obj = tuning_objective(load, horizon, plant, dither)
        res = tuning.minimise(obj, tuning.default_solver(method, learning_rate=0.1),
                              budget=tuning.Budget(steps, budget), progress=progress, seed=0)
    except (ValueError, SimulationError) as exc:
        note = f"tuning failed ({type(exc).__name__}: {exc})"
        print(f"{PROG}: warning: {note}", file=sys.stderr)
        return None, note, None, None
    note = (
        f"tuned {', '.join(TUNED)} with {method}: {len(res.history['loss'])} steps, objective "
        f"({' + '.join(TERMS)}, normalised) {res.initial_loss:.4g} -> {res.loss:.4g}, "
        f"compile {res.compile_time:.0f} s"
    )
    return dict(res.values), note, res.initial_loss, res.loss


def _gains_record(values: dict, load: str, horizon: float, note: str, before, after):
    from tuning import Knobs, replace_knobs

    knobs = replace_knobs(Knobs(fj.MOTOR_CONTROL, fj.SensingParams()), values)
    return fj.make_gains_record(
        controller="wspd",
        deformation="rotation",
        plant="dc-motor",
        dt=0.004,
        params=knobs.control,
        sensing=knobs.sensing,
        tuned=[k for k in TUNED if k in values],
        loads=[load],
        scenario={
            "experiments": ["trajectory"],
            "T": {"trajectory": horizon},
            "window": list(fj.default_window("dc-motor", "trajectory", horizon)),
        },
        objective={
            "name": "+".join(TERMS),
            "terms": list(TERMS),
            "weights": dict(TERMS),
            "aggregation": "mean",
        },
        metrics_before={f"load {load}": {"objective": before}},
        metrics_after={f"load {load}": {"objective": after}},
        method=tuning_defaults.DEFAULT_METHOD if values else "manual",
        notes=note,
    )


def _worst_oscillation(t, pwm, span: float = 1.0) -> float:
    """The start [s] of the ``span``-second stretch where the PWM's sample-to-sample change
    carries the most energy (where a limit cycle is worst)."""
    import numpy as np

    from .telemetry import sample_time

    d2 = np.diff(np.asarray(pwm, float)) ** 2
    dt = sample_time(t)
    n = max(1, min(len(d2), int(round(span / dt))))
    energy = np.convolve(d2, np.ones(n), mode="valid")
    return float(t[int(np.argmax(energy))]) if len(energy) else float(t[0])


def _compare_plot(before_csv, after_csv, out, title):
    """e and the PWM before and after tuning, and the PWM zoomed to the second where its
    oscillation is worst (the share of its power above ``fj.OSCILLATION_HZ`` in the legend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    import fpic_jax as fj

    from .telemetry import read_csv, sample_time

    b, a = read_csv(before_csv), read_csv(after_csv)
    share = {k: float(fj.oscillation_share(np.asarray(d["pwm"], float), sample_time(d["t"])))
             for k, d in (("before", b), ("after", a))}
    lab = {k: f"{k} ({'paper' if k == 'before' else 'tuned'}; {100 * v:.1f} % of PWM power "
              f"above {fj.OSCILLATION_HZ:g} Hz)" for k, v in share.items()}
    fig, ax = plt.subplots(3, 1, figsize=(8, 8.5))
    ax[0].plot(b["t"], b["e"], lw=0.8, label="before (paper's gains)")
    ax[0].plot(a["t"], a["e"], lw=0.8, label="after (tuned)")
    ax[0].set_ylabel("e [rad]")
    ax[0].legend(loc="upper right")
    ax[0].set_title(title)
    ax[1].plot(b["t"], b["pwm"], lw=0.6, label=lab["before"])
    ax[1].plot(a["t"], a["pwm"], lw=0.6, label=lab["after"])
    ax[1].set_ylabel("PWM")
    ax[1].set_xlabel("t [s]")
    ax[1].legend(loc="upper right", fontsize=8)
    worse = b if share["before"] >= share["after"] else a  # zoom to where it is worst
    t0 = _worst_oscillation(worse["t"], worse["pwm"])
    for d, k in ((b, "before"), (a, "after")):
        inside = (d["t"] >= t0) & (d["t"] <= t0 + 1.0)
        ax[2].plot(d["t"][inside], d["pwm"][inside], lw=0.8, label=k)
    ax[2].set_ylabel("PWM")
    ax[2].set_xlabel("t [s]")
    ax[2].set_title(f"zoom: the second where the PWM oscillates most ({t0:.1f}-{t0 + 1:.1f} s)",
                    fontsize=9)
    ax[2].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    use_every_core(args)  # one device per core unless told otherwise
    plant = demo_plant(args)  # a bad --model (or one with --identify) before any work
    if args.identify:
        return run_identify(args)
    from fpic_jax import format_table
    from fpic_jax.files import to_json

    from .client import RigError
    from .emulator import emulated_rig
    from .gains import export, format_changes, plan
    from .telemetry import metric_row, metrics_from_csv, plot_csv, run_experiment

    _check_numbers(args, ("steps", "budget", "tune_horizon", "duration"))
    t_start = time.monotonic()
    path = _output_folder(args.out)
    report_devices("demo")
    progress = not args.no_progress

    if args.no_tune:
        values, note, before_loss, after_loss = None, "tuning skipped (--no-tune)", None, None
    else:
        _say(
            f"[1/5] tuning WSPD + rotation on the rig model (load {args.load}, "
            f"{args.tune_horizon:g} s runs, {tuning_defaults.DEFAULT_METHOD} for "
            f"{args.budget:g} s" + (f" or {args.steps} populations" if args.steps else "")
            + ") ..."
        )
        values, note, before_loss, after_loss = tune_gains(
            args.load, args.steps, args.budget, args.tune_horizon, progress,
            plant={k: v for k, v in (plant or {}).items() if k != "D_s"},  # the load's spring
        )
    if values is None:
        note += ": exporting the paper's gains (Lambda = 25, lam = 95) instead"
        values = {}
    _say(f"      {note}")
    record = _gains_record(values, args.load, args.tune_horizon, note, before_loss, after_loss)
    fj.save_gains_or_print(path("gains.json"), record, PROG)  # printed if the write fails

    with contextlib.ExitStack() as stack:
        try:  # a fresh board (factory gains: the paper's); the client connected
            emu, port, c = stack.enter_context(emulated_rig(
                path("rig-storage.bin"), fresh=True, timeout=2.0, load=args.load,
                controller=args.controller, plant=plant))
        except RuntimeError as exc:  # --controller firmware without g++, or no HELLO
            print(f"{PROG}: error: {exc}", file=sys.stderr)
            return 1
        _say(
            f"[2/5] emulated rig on {port} (load {args.load}, virtual time, "
            f"{args.controller} controller, "
            f"{'model ' + args.model if plant else 'the default rig model'})"
        )
        try:
            _say(f"[3/5] trajectory experiment, {args.duration:g} s, factory gains ...")
            run_experiment(c, "trajectory", args.duration, path("before.csv"), progress=progress)
            _say("[4/5] exporting the gains over the serial link ...")
            target, changes = plan(record, c.get(), c.schema)
            print(format_changes(changes, c.schema))
            gen = export(c, target)
            _say(f"      committed, read back and verified, saved (generation {gen})")
            _say(f"[5/5] trajectory experiment, {args.duration:g} s, exported gains ...")
            run_experiment(c, "trajectory", args.duration, path("after.csv"), progress=progress)
        except RigError as exc:
            print(f"{PROG}: error: {exc}", file=sys.stderr)
            return 1
    if _emulator_failed(emu):
        return 1

    results = {}
    for which in ("before", "after"):
        results[which] = metrics_from_csv(path(f"{which}.csv"), "trajectory")
        plot_csv(path(f"{which}.csv"), path(f"{which}.png"), f"rig trajectory, {which}")
    _compare_plot(
        path("before.csv"),
        path("after.csv"),
        path("compare.png"),
        f"rig trajectory, load {args.load}",
    )
    w = results["after"]["window"]
    wtxt = "whole run" if w == [None, None] else f"{w[0]:g}-{w[1]:g} s"
    rows = {
        "before (paper)": metric_row(results["before"]),
        "after (tuned)": metric_row(results["after"]),
    }
    summary = {
        "note": note,
        "model": args.model,
        "load": args.load,
        "duration": args.duration,
        "gains": {k: record["params"].get(k, record["sensing"].get(k)) for k in TUNED
                  if k in record["params"] or k in record["sensing"]},
        "metrics": to_json(results),
    }
    with open(path("summary.json"), "w", encoding="utf-8") as f:
        json.dump(summary, f, indent=2, allow_nan=False)
        f.write("\n")
    print(f"\nrig trajectory 4π·cos(0.2πt), load {args.load}: Table IV metrics over {wtxt}")
    print(format_table(rows))
    print(
        f"\nwrote {args.out}/: gains.json, before.csv, after.csv, before.png, after.png, "
        f"compare.png, summary.json ({time.monotonic() - t_start:.0f} s)"
    )
    return 0


def _emulator_failed(emu) -> bool:
    """Whether the emulated rig's thread failed (said on stderr): the run's exit status is 1."""
    if emu.error is not None:
        print(f"{PROG}: the emulated rig failed: {emu.error!r}", file=sys.stderr)
    return emu.error is not None


def _output_folder(out: str):
    """``--out``, checked before any work (a folder that can be written, or created in one:
    ``ValueError``) and created; returns ``name -> out/name``."""
    check_output_path(out, "--out", directory=True)
    os.makedirs(out, exist_ok=True)
    return lambda name: os.path.join(out, name)


def _check_numbers(args, names) -> None:
    for name in names:
        v = getattr(args, name)
        if v is None and name == "steps":  # not given: until the budget
            continue
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"--{name.replace('_', '-')} must be > 0; got {v:g}")


def run_identify(args: argparse.Namespace) -> int:
    """``fpic demo --identify``: excite → identify → tune (identified, nominal, true) → export
    → run on the true rig; the table of μ_e, e_max of the three."""
    import tuning
    from fpic_jax import format_table, save_model

    from .client import RigError
    from .emulator import emulated_rig
    from .gains import export, plan
    from .telemetry import apply_sets, metrics_from_csv, run_experiment

    _check_numbers(args, ("steps", "budget", "tune_horizon", "duration", "chirp"))
    dither = IDENTIFY_DITHER if args.dither is None else args.dither
    if not 1 <= dither <= 64:
        raise ValueError(f"--dither must be in [1, 64]; got {dither}")
    t_start = time.monotonic()
    path = _output_folder(args.out)
    report_devices("demo")
    progress = not args.no_progress
    truth = true_plant(args.load)
    rows, model = {}, None
    try:
        with emulated_rig(path("rig-storage.bin"), fresh=True, timeout=2.0, load=args.load,
                          controller=args.controller, plant=truth) as (emu, port, c):
            _say(f"[1/5] emulated rig on {port}, load {args.load}, true constants "
                 + ", ".join(f"{k} = {v:.4g} (x{TRUE_SCALES[k]:g})" for k, v in truth.items()))
            factory = c.get()
            _say(f"[2/5] excitation: open-loop chirp {args.chirp:g} s ({CHIRP['exc_amp']:g} PWM,"
                 f" {CHIRP['exc_f0']:g}-{CHIRP['exc_f1']:g} Hz), then the trajectory "
                 f"{args.duration:g} s on the factory gains ...")
            apply_sets(c, CHIRP)
            run_experiment(c, "chirp", args.chirp, path("id-chirp.csv"), progress=progress)
            run_experiment(c, "trajectory", args.duration, path("id-trajectory.csv"),
                           progress=progress)
            logs = [tuning.load_log(path(f"id-{k}.csv"), u_limit=255.0)
                    for k in ("chirp", "trajectory")]
            _say("[3/5] identifying the plant from the two logs (position and PWM only) ...")
            result = tuning.identify(logs, tuning.motor_spec(load=args.load), progress=progress)
            model = result.model_record(notes=f"fpic demo --identify, load {args.load}")
            save_model(path("model.json"), model)
            for problem in result.problems:  # a poor fit says so before its table
                _say(f"WARNING: {problem}")
            _say(_identification_table(result, truth, args.load))
            models = {"nominal model": {}, "identified model": result.overrides(),
                      "true model": truth}
            gains = {}
            for k, (label, plant) in enumerate(models.items()):
                if args.no_tune:  # a smoke run: the paper's gains stand for each tuning
                    gains[label] = {}
                    continue
                _say(f"[4/5] tuning on the {label} ({k + 1}/3) ...")
                # CMA-ES, same seed and populations for each model, no wall-clock budget: the
                # three tunings differ only by their model (Adam's path through the quantised
                # loss is chaotic: 15 steps end anywhere along it)
                values, note, _, _ = tune_gains(args.load, args.steps or IDENTIFY_GENERATIONS,
                                                None, args.tune_horizon,
                                                progress, plant=plant, method="cmaes",
                                                dither=dither)
                gains[label] = values or {}
                _say(f"      {note}")
            _say(f"[5/5] each gain set exported to the true rig and run ({args.duration:g} s "
                 "trajectory) ...")
            runs = {"factory (paper's gains)": None, **gains}
            for label, values in runs.items():
                if values is None:
                    target = factory
                else:
                    record = _gains_record(values, args.load, args.tune_horizon, label, None,
                                           None)
                    target, _ = plan(record, c.get(), c.schema)
                export(c, target, save=False)
                csv = path(f"run-{label.split()[0]}.csv")
                run_experiment(c, "trajectory", args.duration, csv, progress=progress)
                m = metrics_from_csv(csv, "trajectory")
                rows[f"tuned on the {label}" if values is not None else label] = {
                    "mu_e [rad]": float(m["mu_e"][0]), "e_max [rad]": float(m["e_max"][0]),
                    **({k: float(values[k]) for k in TUNED if k in values} if values else {})}
    except RigError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    if _emulator_failed(emu):
        return 1
    ref = rows["tuned on the true model"]
    for r in rows.values():
        r["mu_e / true's"] = r["mu_e [rad]"] / ref["mu_e [rad]"]
        r["e_max / true's"] = r["e_max [rad]"] / ref["e_max [rad]"]
    ident, nom = rows["tuned on the identified model"], rows["tuned on the nominal model"]
    verdict = {
        "identified within 5 % of true (mu_e, e_max)": bool(
            abs(ident["mu_e / true's"] - 1) <= 0.05 and abs(ident["e_max / true's"] - 1) <= 0.05),
        "identified better than nominal (mu_e, e_max)": bool(
            ident["mu_e [rad]"] < nom["mu_e [rad]"] and ident["e_max [rad]"] < nom["e_max [rad]"]),
    }
    summary = {"load": args.load, "true_plant": truth, "true_scales": TRUE_SCALES,
               "identified": model["params"] if model else None, "runs": rows,
               "verdict": verdict, "seconds": time.monotonic() - t_start}
    write_json(path("summary.json"), summary)
    print(f"\nthe true rig (load {args.load}), trajectory 4π·cos(0.2πt), {args.duration:g} s: "
          "Table IV metrics")
    print(format_table(rows))
    for k, v in verdict.items():
        print(f"  {k}: {'yes' if v else 'no'}")
    print(f"\nwrote {args.out}/: id-chirp.csv, id-trajectory.csv, model.json, run-*.csv, "
          f"summary.json ({time.monotonic() - t_start:.0f} s)")
    return 0


def _identification_table(result, truth: dict, load: str) -> str:
    """The identified combinations beside the true rig's (what the logs determine)."""
    from fpic_jax import format_table

    true_params = fj.motor_params(load)._replace(**truth)
    rows = {}
    for combo in result.combinations:
        spec = next(c for c in result.spec.combinations if c.name == combo["name"])
        true_value = float(spec.fn(true_params)) if hasattr(spec, "fn") else float("nan")
        rows[combo["name"]] = {"identified": combo["value"], "± std": combo["std_error"],
                               "true": true_value, "ratio": combo["value"] / true_value}
    return "      identified (the combinations the logs determine):\n" + format_table(rows)
