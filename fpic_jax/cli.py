"""The ``fpic`` command line: the dispatcher and the ``simulate`` command.

``fpic <command> [options]``. Commands are found through the ``fpic_jax.commands`` entry points
(see :mod:`fpic_jax._commands`): the core does not know the other packages' commands. A
command's implementation is imported only when it is the one being run (``fpic --help`` stays
fast). Exit statuses, for every command: 0 success,
1 the run failed (:class:`fpic_jax.SimulationError`, an I/O error), 2 a usage error or bad value
(argparse errors and any ``ValueError``, printed as ``fpic: error: <message>`` without a
traceback; set ``FPIC_DEBUG=1`` to get the traceback instead), 130 Ctrl-C, 143 SIGTERM (handled
as Ctrl-C is: temporary files removed; a tuner or sweep writes what is done, marked partial).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
from typing import Any

from ._commands import COMMANDS, Command, available_commands, register
from ._compile_cache import enable_command_cache
from ._model_presets import MODEL_PRESETS
from ._options import MAX_SEED, PROG, parse_sets, parse_window, set_keys, set_keys_help
from ._provenance import package_version
from ._spec import EXPERIMENTS, KERNELS, LOAD_NAMES, PARAMS, PLANTS

__all__ = ["COMMANDS", "Command", "PROG", "available_commands", "build_parser", "main",
           "parse_sets", "parse_window", "register", "set_keys"]


# ============================================================================================
# simulate


_SIM_DESCRIPTION = """\
Simulate one of the paper's scenarios (the PUMA arm of Section 5 or the DC motor rig of
Section 6) with a kinematic block and a deformation, print a header and the metrics, and
optionally save the trajectory (--out) and the metrics (--json).

Units: angles and errors in rad, time in s, rates (Lambda, lam, Lambda_f) in 1/s,
accelerations in rad/s². The control signal Q is a joint torque in N·m on puma3 and the PWM
duty in [-255, 255] on dc-motor (where qdd_def is the duty itself, so R and qdd_max are in
duty units there). Metrics over the window --window: e_max = max|e|, mu_e = mean|e|,
sigma_e = std of |e| (Table IV), RMS of Q, chattering = total variation of Q per second,
max |lambda_a*phi| (the abstract-rotation angle, rad); for --experiment setpoints also the
Table III metrics of each set-point over its whole segment (settling time into a 0.05 rad band,
overshoot % of the step, steady-state error e_ss). Non-finite metrics are null in --json.

Exit status: 0 success (SATURATED, the PWM limit being reached, is informational); 1 the run
stopped on an error (NONFINITE, DIVERGED, R_EXCEEDED), outputs written only with --no-throw;
2 a bad option or value."""


def _add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    from ._metrics import PAPER_TRACKING_WINDOW
    from ._spec import CONTROLLERS, DEFORMATIONS

    parser.description = _SIM_DESCRIPTION
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    w0, w1 = PAPER_TRACKING_WINDOW
    parser.epilog = (
        "--set keys (paper defaults of each scenario; '-' = not used by that plant; unit 1 = "
        "dimensionless):\n" + set_keys_help() + "\n\nexamples:\n"
        "  fpic simulate --controller wspd --deformation rotation --out run.npz\n"
        "  fpic simulate --plant dc-motor --load 1 --json metrics.json\n"
        "  fpic simulate --noise-sigma 1e-6 --seed 3 --set T=2 --set Lambda=15"
    )
    a = parser.add_argument
    a(
        "--plant",
        choices=PLANTS,
        default="puma3",
        help="puma3: 3-DoF PUMA-type arm, exact Table I plant with the approximate model; "
        "dc-motor: the 12 V gear-motor rig with encoder and IIR sensing (default: puma3)",
    )
    a(
        "--controller",
        choices=CONTROLLERS,
        default="wspd",
        help="kinematic block: pid (Eq. 5), ws (Eq. 12-13), wspd (Eq. 30b), foctc (FO-CTC, "
        "Eq. 9-10) (default: wspd)",
    )
    a(
        "--deformation",
        choices=DEFORMATIONS,
        default="rotation",
        help="adaptive deformation: rotation (abstract rotations, Algorithm 1), linear "
        "(linear FPI, Eq. 31), none (qdd_def = qdd_des) (default: rotation)",
    )
    a(
        "--kernel",
        choices=KERNELS,
        default=None,
        help="weighted-sum kernel of ws/wspd/foctc: exact (ring buffer, O(H) a step), soe "
        "(K exponential sums, O(K): --set soe_K=K or soe_tol=TOL), taps (free taps: --set "
        "taps_M=M) (default: exact; same as --set kernel=...)",
    )
    a(
        "--load",
        choices=LOAD_NAMES,
        default=None,
        help="dc-motor only: spring load of Eq. 37, none, 1 (D_s = 1.611 N/mm) or 2 "
        "(0.822 N/mm) (default: none)",
    )
    a(
        "--experiment",
        choices=EXPERIMENTS,
        default=None,
        help="dc-motor only: trajectory (4π·cos(0.2πt) rad) or setpoints (45°, 90°, -90°, "
        "5 s each) (default: trajectory)",
    )
    a(
        "--noise-sigma",
        type=float,
        default=None,
        metavar="SIGMA",
        help="puma3 only: std of Gaussian position noise [rad]; > 0 switches to noisy sensing "
        "with the Eq. 35 third-order filter (pole Lambda_f) (default: 0, exact sensing)",
    )
    a(
        "--seed",
        type=int,
        default=0,
        metavar="N",
        help="seed of the jax.random key that draws the noise (integer ≥ 0, default: 0)",
    )
    a(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="sets",
        help="override a parameter (repeatable; the last one wins); keys, units and defaults "
        "are listed below",
    )
    a(
        "--model",
        default=None,
        metavar="MODEL.json|PRESET",
        help="an identified plant (fpic-model/1, from fpic identify) or a preset shipped with "
        f"the package ({', '.join(MODEL_PRESETS)}): its parameters replace the plant's "
        "defaults, a preset's encoder chain and deformation limit the loop's (--set still wins)",
    )
    a(
        "--window",
        default=None,
        metavar="T0:T1",
        help=f"metrics window [s], both ends inclusive, either may be empty (e.g. '10:'); "
        f"default: the whole run on puma3 and for set-points, {w0:g}:{w1:g} for the "
        f"dc-motor trajectory (the paper's Table IV)",
    )
    a(
        "--out",
        default=None,
        metavar="FILE.npz",
        help="write the trajectory: t (N,) [s]; q_nom, q, e, e_meas [rad], qd [rad/s], Q, "
        "qdd_des, qdd_def, qdd (N, n); angle (N,) [rad]; status, status_step (int); "
        "config (JSON string of the settings used)",
    )
    a("--json", default=None, metavar="FILE", help="write the metrics (and the settings) as JSON")
    a(
        "--no-throw",
        action="store_true",
        help="when the run stops on an error, still write --out/--json (rows from the failing "
        "step on are NaN) and print the metrics; the exit status is still 1",
    )


def _build_scenario(args, sets):
    from ._scenarios import motor_scenario, puma_scenario

    ctor = {k: sets.pop(k) for k in list(sets) if PARAMS[k].group == "loop"}
    if getattr(args, "kernel", None) is not None:
        if ctor.get("kernel", args.kernel) != args.kernel:
            raise ValueError(f"--kernel {args.kernel} and --set kernel={ctor['kernel']} disagree")
        ctor["kernel"] = args.kernel
    sigma = args.noise_sigma
    if sigma is not None and not (math.isfinite(sigma) and sigma >= 0):
        raise ValueError(f"--noise-sigma must be a finite number ≥ 0 rad; got {sigma:g}")
    if not 0 <= args.seed <= MAX_SEED:
        raise ValueError(f"--seed must be an integer in [0, 2**63 - 1]; got {args.seed}")
    if args.plant == "puma3":
        if args.load not in (None, "none"):
            raise ValueError("--load applies to --plant dc-motor only")
        if args.experiment not in (None, "trajectory"):
            raise ValueError("--experiment applies to --plant dc-motor only")
        return puma_scenario(
            args.controller, args.deformation, noise_sigma=sigma or 0.0, **ctor, **sets
        )
    if sigma:
        raise ValueError(
            "--noise-sigma applies to --plant puma3 only (the rig is sensed by "
            "its encoder: see --set resolution, f_c)"
        )
    return motor_scenario(
        args.controller,
        args.deformation,
        load=args.load or "none",
        experiment=args.experiment or "trajectory",
        **ctor,
        **sets,
    )


def _print_report(info: dict[str, Any], metrics: dict[str, Any], stream) -> None:
    import numpy as np

    from ._metrics import format_table

    q_unit = "N·m" if info["plant"] == "puma3" else "PWM"
    scenario = info["plant"]
    if info["plant"] == "dc-motor":
        scenario += f" (load {info['load']}, {info['experiment']})"
    sensing = info["sensing"] + (
        f", sigma = {info['noise_sigma']:g} rad, seed {info['seed']}"
        if info["sensing"] == "noisy"
        else ""
    )
    status = f"{info['status']} ({info['status_text']})"
    if info["status_step"] >= 0:
        status += f" at step {info['status_step']} (t = {info['status_step'] * info['dt']:.6g} s)"
    print(f"scenario     {scenario}", file=stream)
    print(f"controller   {info['controller']}", file=stream)
    print(f"deformation  {info['deformation']}", file=stream)
    print(f"sensing      {sensing}", file=stream)
    print(f"dt           {info['dt']:g} s", file=stream)
    print(f"N steps      {info['N']} (T = {info['N'] * info['dt']:.6g} s)", file=stream)
    print(f"status       {status}", file=stream)
    w = metrics["window"]
    ends = ["" if b is None else format(b, "g") for b in w]
    wtxt = "whole run" if w == [None, None] else f"{ends[0]}:{ends[1]} s"
    print(f"\nmetrics over {wtxt} ({metrics['samples']} samples)", file=stream)
    if metrics["samples"] == 0:
        print("  (the window holds no sample: pass --window T0:T1 inside the run)", file=stream)
    n = len(metrics["e_max"])
    rows = {
        f"joint {j + 1}": {
            "e_max [rad]": metrics["e_max"][j],
            "mu_e [rad]": metrics["mu_e"][j],
            "sigma_e [rad]": metrics["sigma_e"][j],
            f"rms Q [{q_unit}]": metrics["rms_Q"][j],
            f"chatter [{q_unit}/s]": metrics["chattering"][j],
        }
        for j in range(n)
    }
    print(format_table(rows), file=stream)
    print(f"max |lambda_a*phi| = {metrics['angle_max']:.4g} rad", file=stream)
    sp = metrics.get("setpoints")
    if sp is not None:
        rows = {
            f"set-point {k + 1}": {
                "t_step [s]": sp["step_time"][k],
                "level [deg]": float(np.degrees(sp["level"][k])),
                "step [rad]": sp["step_size"][k],
                "t_s [s]": sp["t_s"][k],
                "overshoot [%]": sp["overshoot_pct"][k],
                "e_ss [rad]": sp["e_ss"][k],
            }
            for k in range(len(sp["t_s"]))
        }
        print("\nset-point metrics (Table III; 0.05 rad band)", file=stream)
        print(format_table(rows), file=stream)


def _write_npz(path: str, traj, status: int, status_step: int, config: str) -> None:
    import numpy as np

    from ._json import atomic_open

    arrays = {
        k: np.asarray(getattr(traj, k))
        for k in ("t", "q_nom", "q", "e", "Q", "qdd_des", "qdd_def", "qdd", "angle", "e_meas", "qd")
    }
    with atomic_open(path, "wb") as f:  # exactly this name (np.savez appends .npz to a str)
        np.savez(
            f,
            **arrays,
            status=np.asarray(status, np.int64),
            status_step=np.asarray(status_step, np.int64),
            config=np.asarray(config),
        )


def run_simulate(args: argparse.Namespace) -> int:
    import jax
    import numpy as np

    from ._json import check_output_path, to_json, write_json
    from ._kernels import kernel_label
    from ._kinematic import block_kernel
    from ._run_metrics import default_window, run_metrics
    from ._simulate import simulate
    from ._status import SimulationError, describe, is_error

    for path, option in ((args.out, "--out"), (args.json, "--json")):
        if path:  # before any work: a missing folder is found now, not after the run
            check_output_path(path, option)
    sets = parse_sets(args.sets, args.plant)
    if getattr(args, "model", None):
        from ._model_file import load_model, model_loop_overrides, model_overrides

        record = load_model(args.model)
        model = model_overrides(record, args.plant,
                                args.load or "none" if args.plant == "dc-motor" else None)
        sets = {**model_loop_overrides(record), **model, **sets}
    given = dict(sets)
    window = parse_window(args.window)
    loop, params = _build_scenario(args, sets)
    experiment = args.experiment or "trajectory"
    if window is None:
        window = default_window(args.plant, experiment, loop.n_steps * loop.dt)
    key = jax.random.key(args.seed) if loop.sensing.needs_noise else None

    result = simulate(loop, params, key, throw=False)
    traj = jax.tree_util.tree_map(np.asarray, result.trajectory)
    status, status_step = int(result.status), int(result.status_step)
    failed = bool(is_error(status))

    info = {
        "plant": args.plant,
        "controller": args.controller,
        "deformation": args.deformation,
        "load": (args.load or "none") if args.plant == "dc-motor" else None,
        "experiment": experiment if args.plant == "dc-motor" else None,
        "sensing": loop.sensing.name,
        "noise_sigma": float(args.noise_sigma or 0.0),
        "seed": args.seed,
        "set": given,
        "dt": loop.dt,
        "T": loop.n_steps * loop.dt,
        "N": loop.n_steps,
        "n": loop.n,
        "substeps": loop.substeps,
        "h_max": loop.h_max,
        "kernel": kernel_label(block_kernel(loop.block)),
        "window": list(window) if window is not None else None,
        "status": status,
        "status_text": describe(status),
        "status_step": status_step,
        "control": params.control,
        "sensing_params": params.sensing,
        "plant_params": params.plant,
        "model_params": params.model,
        "reference_params": params.reference,
        "q0": params.q0,
        "qd0": params.qd0,
    }
    config = to_json(info)
    setpoints = experiment == "setpoints" and args.plant == "dc-motor"
    metrics = run_metrics(traj, loop.dt, window, setpoints=setpoints).as_dict()
    error = SimulationError(status, status_step, loop.dt) if failed else None

    if error is None or args.no_throw:
        if args.out:
            _write_npz(args.out, traj, status, status_step, json.dumps(config))
        if args.json:
            write_json(args.json, {"config": config, "metrics": metrics})
        _print_report(info, metrics, sys.stdout)
    if error is not None:
        print(f"{PROG}: simulation failed: {error}", file=sys.stderr)
        return 1
    return 0


#: The ``simulate`` command object referenced by the registry.
SIMULATE = argparse.Namespace(add_arguments=_add_simulate_arguments, run=run_simulate)


# ============================================================================================
# dispatcher


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser; only the ``selected`` command is imported and fully configured."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="fpic-jax: fixed-point-iteration adaptive control (WSPD + abstract "
        "rotations) in JAX. Run 'fpic COMMAND --help' for a command's options.",
        epilog="exit status: 0 success, 1 the run failed, 2 a bad option or value",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for cmd in available_commands():
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help)
        if cmd.name == selected:
            impl = cmd.load()
            impl.add_arguments(p)
            p.set_defaults(_run=impl.run)
    return parser


def _selected_command(argv: list[str]) -> str | None:
    for tok in argv:
        if tok == "--":
            return None
        if not tok.startswith("-"):
            return tok
    return None


def _main(argv: list[str]) -> int:
    parser = build_parser(_selected_command(argv))
    args = parser.parse_args(argv)
    run = getattr(args, "_run", None)
    if run is None:
        parser.print_help(sys.stderr)
        print(f"{PROG}: error: a command is required", file=sys.stderr)
        return 2
    args._argv = list(argv)  # the command line, for launchers that rerun it (--processes N)
    enable_command_cache()  # the persistent compilation cache (FPIC_CACHE_DIR=off: none)
    from ._signals import sigterm_raises

    with sigterm_raises():  # SIGTERM as Ctrl-C: cleaned up, then exit 143
        rc = run(args)
    return 0 if rc is None else int(rc)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``fpic`` console script; returns the exit status (tests call it)."""
    from ._signals import Terminated, signal_status
    from ._status import SimulationError

    argv = sys.argv[1:] if argv is None else list(argv)
    debug = os.environ.get("FPIC_DEBUG", "") not in ("", "0")
    try:
        return _main(argv)
    except SystemExit as exc:  # argparse: --help, --version, usage errors
        code = exc.code
        if code is None:
            return 0
        if isinstance(code, int):
            return code
        print(code, file=sys.stderr)
        return 1
    except Terminated:
        print(f"{PROG}: terminated (SIGTERM)", file=sys.stderr)
        return signal_status(signal.SIGTERM)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except ValueError as exc:
        if debug:
            raise
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except SimulationError as exc:
        if debug:
            raise
        print(f"{PROG}: simulation failed: {exc}", file=sys.stderr)
        return 1
    except (OSError, ImportError) as exc:
        if debug:
            raise
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
