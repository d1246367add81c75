"""``fpic rig``: talk to the motor rig (or its emulator) over a serial port.

Subcommands: ``emulate`` (serve an emulated rig on a pty), ``info``, ``export GAINS.json``,
``set NAME=VALUE ...``, ``run``, ``get`` (``--json``: a gains record), ``save``, ``load``,
``estop``, ``reset`` (clear the ESTOP latch). Errors on the link print one readable line and
exit 1; bad options or values exit 2. This module parses arguments and prints; what ``run`` does
with the rig is :mod:`.telemetry`'s, and ``get --json``'s record :func:`.gains.gains_record`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import struct
import sys
import tempfile
import time

import fpic_jax as fj
from fpic_jax.command_line import parse_sets
from fpic_jax.files import check_output_path

from . import messages
from .client import RigError
from .emulator import MAX_DURATION

PROG = "fpic rig"
DEFAULT_STORAGE = os.path.join(tempfile.gettempdir(), "fpic-rig-storage.bin")

_DESCRIPTION = """\
Talk to the motor rig over a serial port (a device path such as /dev/ttyACM0, or any pyserial
URL such as socket://host:port or rfc2217://host:port). No rig attached? Start one:

  fpic rig emulate --fast            # prints the device path, e.g. /dev/pts/3

then, in another terminal:

  fpic rig info --port /dev/pts/3
  fpic rig export gains.json --port /dev/pts/3 --dry-run
  fpic rig export gains.json --port /dev/pts/3
  fpic rig set Lambda=30 --port /dev/pts/3 --save
  fpic rig run --port /dev/pts/3 --experiment trajectory --duration 45 --csv run.csv --plot run.png

Exit status: 0 success, 1 the rig refused, timed out or the link failed, 2 a bad option or
value (including a gains file that does not fit the rig)."""


def _bounded(lo: float, hi: float, *, integer: bool = False, lo_open: bool = False,
             unit: str = ""):
    """An argparse ``type``: a number in [lo, hi] (``lo_open``: (lo, hi]); anything else (NaN,
    inf, too large for the wire) is a usage error naming the valid range (exit 2)."""
    what = "an integer" if integer else "a number"
    valid = f"must be {what} in {'(' if lo_open else '['}{lo:g}, {hi:g}]" + (
        f" {unit}" if unit else "")

    def parse(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{valid}; got {text!r}") from None
        if not ((value > lo if lo_open else value >= lo) and value <= hi):
            raise argparse.ArgumentTypeError(f"{valid}; got {text}")
        return value

    return parse


def _wire_max(layout, field: int) -> int:
    """The largest value field ``field`` of the ``struct.Struct`` ``layout`` carries (an
    unsigned integer code: B, H, I or Q)."""
    codes = "".join(c * int(n or 1) for n, c in re.findall(r"(\d*)([a-zA-Z?])", layout.format))
    code = codes[field]
    if code not in "BHIQ":
        raise TypeError(f"field {field} of {layout.format!r} is not an unsigned integer")
    return 2 ** (8 * struct.calcsize(code)) - 1


#: Seconds a reply may be waited for: an hour (START, which compiles the loop, takes < 60 s).
MAX_TIMEOUT = 3600.0
#: Resends of a lost request.
MAX_RETRIES = 100
#: Baud rates the OS's serial API takes (a C int).
MAX_BAUD = 2**31 - 1
#: START's decimation is a u16 on the wire.
MAX_DECIMATION = _wire_max(messages.START, 2)


def _port_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", required=True, help="serial device path or pyserial URL")
    p.add_argument("--baud", type=_bounded(1, MAX_BAUD, integer=True), default=115200,
                   help="baud rate (default: 115200)")
    p.add_argument("--timeout", type=_bounded(0, MAX_TIMEOUT, lo_open=True, unit="s"),
                   default=1.0, help=f"seconds to wait for each reply, in (0, {MAX_TIMEOUT:g}] "
                   "(default: 1)")
    p.add_argument(
        "--retries",
        type=_bounded(0, MAX_RETRIES, integer=True),
        default=3,
        help=f"resends of a request whose reply is lost, 0 to {MAX_RETRIES} (default: 3)",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = _DESCRIPTION
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    sub = parser.add_subparsers(dest="rig_command", metavar="SUBCOMMAND", required=True)

    p = sub.add_parser("emulate", help="serve an emulated rig on a pseudo-terminal")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--realtime",
        dest="realtime",
        action="store_true",
        help="run experiments at wall-clock speed, as the board does",
    )
    mode.add_argument(
        "--fast",
        dest="realtime",
        action="store_false",
        help="run experiments in virtual time, as fast as the host reads (default)",
    )
    p.add_argument(
        "--load",
        choices=fj.LOAD_NAMES,
        default="none",
        help="spring load of Eq. 37 mounted on the emulated shaft (default: none)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="sets",
        help="a physical constant of the emulated motor (repeatable): "
        + ", ".join(fj.PARAMS.names("plant", "dc-motor"))
        + " (units and defaults: fpic simulate --help); a rig whose model is not the default "
        "one, e.g. --set J=0.026 --set tau_c=0.045. The gains are set over the link "
        "(fpic rig export), not here",
    )
    p.add_argument(
        "--model",
        default=None,
        metavar="MODEL.json|PRESET",
        help="an identified plant (fpic-model/1, from fpic identify) or a preset shipped with "
        f"the package ({', '.join(fj.MODEL_PRESETS)}): the emulated motor's constants (--set "
        "still wins; another --load: its nominal spring times the identified ratio); a "
        "preset's loop values are the controller's, set over the link (fpic rig export)",
    )
    p.add_argument(
        "--log",
        default=None,
        metavar="FILE",
        help="write the emulator's event log to FILE ('-': stderr), appended: every request "
        "and reply, START/END, ESTOP, the watchdog and a line per second of a run, stamped with "
        "rig time (the seconds since the emulator started), the rig's own lag and the bytes "
        "queued for the host",
    )
    p.add_argument(
        "--storage",
        default=DEFAULT_STORAGE,
        help=f"file emulating the board's EEPROM (default: {DEFAULT_STORAGE})",
    )
    p.add_argument(
        "--controller",
        choices=("jax", "firmware", "firmware-due", "qemu"),
        default="jax",
        help="who computes the PWM: jax (the JAX core, default), firmware (the C++ firmware "
        "core of hardware/firmware/core in double) or firmware-due (the DUE sketch's build: "
        "float, integer weighted sum), built with g++ into ~/.cache/fpic-jax/firmware or "
        "$FPIC_FIRMWARE_CACHE: firmware in the loop, PID or WSPD with rotation or no "
        "deformation; qemu: the whole ARM build (dispatcher included) on qemu-system-arm's "
        "Cortex-M3 with the motor model inside (needs arm-none-eabi-g++ and qemu-system-arm; "
        "--realtime and --storage do not apply)",
    )

    p = sub.add_parser("info", help="firmware, protocol, schema hash and the parameter table")
    _port_options(p)
    p = sub.add_parser("get", help="print the applied parameter values")
    _port_options(p)
    p.add_argument(
        "--json",
        action="store_true",
        help="print them as a gains record (schema fpic-gains/1) that fpic rig export takes "
        "back: controller, deformation, dt, the gains and f_c; the rig's own settings (limits, "
        "watchdog) are not gains and stay out of it",
    )
    p = sub.add_parser(
        "set", help="set parameters by hand: validated, staged, committed, read back"
    )
    p.add_argument(
        "assignments",
        nargs="+",
        metavar="NAME=VALUE",
        help="a parameter of the rig's table (fpic rig info lists them, with their ranges) and "
        "its value; an enumeration by name (controller=pid)",
    )
    _port_options(p)
    p.add_argument("--save", action="store_true", help="also SAVE the new set in the storage")
    p = sub.add_parser("save", help="persist the applied values in the rig's storage")
    _port_options(p)
    p = sub.add_parser("load", help="restore the values saved in the rig's storage")
    _port_options(p)
    p = sub.add_parser("estop", help="emergency stop: motor off now, latched (START refused "
                       "until fpic rig reset)")
    _port_options(p)
    p = sub.add_parser("reset", help="clear the ESTOP latch (after checking the rig), so that "
                       "START is accepted again")
    _port_options(p)

    p = sub.add_parser("export", help="validate a gains file, send it, verify it, save it")
    p.add_argument("gains", help="gains JSON (schema fpic-gains/1, written by fpic tune)")
    _port_options(p)
    p.add_argument(
        "--dry-run", action="store_true", help="validate and show what would change, write nothing"
    )
    p.add_argument("--no-save", action="store_true", help="commit but do not SAVE")

    p = sub.add_parser("run", help="run an experiment, stream telemetry to CSV, print metrics")
    _port_options(p)
    p.add_argument(
        "--experiment",
        choices=fj.RIG_EXPERIMENTS,
        required=True,
        help="trajectory: 4π·cos(0.2πt); setpoints: 45°, 90°, -90°, 5 s each (closed loop, "
        "the rig's gains); chirp, prbs, steps, ramp, reversals: open-loop PWM for "
        "identification (fpic "
        "identify), amplitude exc_amp and band exc_f0..exc_f1 of the rig's table (or "
        "--amplitude, --band), within its limits: |q| > pos_limit stops the run",
    )
    p.add_argument(
        "--amplitude",
        type=_bounded(0, 255, unit="PWM"),
        default=None,
        metavar="PWM",
        help="open-loop experiments: set exc_amp first (committed, not saved; the duty is "
        "clamped to pwm_limit anyway)",
    )
    p.add_argument(
        "--band",
        default=None,
        metavar="F0:F1",
        help="open-loop experiments: set exc_f0, exc_f1 [Hz] first (chirp sweep F0 to F1; "
        "PRBS bits up to F1; steps held 1/(4·F0); ramp: a triangle of period 1/F0; reversals "
        "held 1/(2·F0))",
    )
    p.add_argument(
        "--duration",
        type=_bounded(0, MAX_DURATION, lo_open=True, unit="s"),
        required=True,
        metavar="S",
        help=f"experiment length [s], in (0, {MAX_DURATION:g}] (the rig's limit; the paper: 45 "
        "trajectory, 15 set-points)",
    )
    p.add_argument("--csv", required=True, metavar="OUT.csv", help="telemetry CSV to write")
    p.add_argument("--plot", default=None, metavar="OUT.png", help="plot q, e and PWM")
    p.add_argument(
        "--decimation",
        type=_bounded(1, MAX_DECIMATION, integer=True),
        default=1,
        metavar="N",
        help=f"keep every N-th control step, 1 to {MAX_DECIMATION} (a u16 on the wire; "
        "default: 1)",
    )
    p.add_argument(
        "--window",
        default=None,
        metavar="T0:T1",
        help="tracking-metrics window [s] (default: 10:45 for a trajectory longer "
        "than 10 s, else the whole run)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


# -- commands -----------------------------------------------------------------------------------


def _client(args):
    from .client import RigClient

    return RigClient(args.port, baudrate=args.baud, timeout=args.timeout, retries=args.retries)


def _table_text(schema, values) -> str:
    from fpic_jax import format_table

    rows = {
        p.name: {"value": p.show(values[p.name]), "unit": p.unit or "-", "valid": p.interval()}
        for p in schema
    }
    return format_table(rows, name_header="parameter")


def _emulate_qemu(args) -> int:
    """The ARM build on qemu's Cortex-M3 (mps2-an385), its UART on a pty: the board's own code,
    dispatcher included, with the motor model in the image (``hardware/firmware/qemu_rig``)."""
    from .firmware.qemu_rig import QemuRig

    try:
        rig = QemuRig(load=args.load)
    except RuntimeError as exc:  # no qemu-system-arm or arm-none-eabi-g++, or the build fails
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    # Ctrl-C and SIGTERM stop it cleanly (qemu is killed on the way out), even where SIGINT was
    # inherited ignored (a background job of a non-interactive shell).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    with rig:
        print(rig.port, flush=True)
        print(
            f"qemu rig (Cortex-M3 mps2-an385, the DUE build) on {rig.port}: load {args.load}, "
            "virtual time, storage in the image's RAM. Ctrl-C to stop.",
            file=sys.stderr,
            flush=True,
        )
        try:
            while rig.alive:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
    return 0


def _plant_sets(items) -> dict[str, float]:
    """``--set`` of ``fpic rig emulate``: the motor's physical constants only."""
    sets = parse_sets(items, "dc-motor")
    others = [k for k in sets if fj.PARAMS[k].group != "plant"]
    if others:
        raise ValueError(
            f"--set {others[0]}: fpic rig emulate takes the emulated motor's physical "
            f"constants ({', '.join(fj.PARAMS.names('plant', 'dc-motor'))}); gains and "
            "filters are the rig's table, set over the link (fpic rig export / the gains file)"
        )
    return sets


def _open_log(path: str | None):
    """``--log``: None, stderr for '-', else FILE opened for appending (``ValueError`` naming
    it when it cannot be)."""
    if path is None:
        return None
    if path == "-":
        return sys.stderr
    try:
        return open(path, "a", encoding="utf-8", buffering=1)  # noqa: SIM115 - the emulator's life
    except OSError as exc:
        raise ValueError(f"--log {path}: {exc.strerror}") from None


def cmd_emulate(args) -> int:
    from .emulator import RigEmulator, check_plant_constants

    plant = _plant_sets(args.sets)
    if args.model:
        model = fj.model_overrides(fj.load_model(args.model), "dc-motor", args.load)
        plant = {**model, **plant}
    plant = check_plant_constants(plant)
    if args.controller == "qemu":
        if plant:
            raise ValueError("--set/--model do not apply to --controller qemu (its motor model is "
                             "compiled into the image)")
        return _emulate_qemu(args)
    log = _open_log(args.log)
    try:
        emu = RigEmulator(
            args.storage, load=args.load, realtime=args.realtime, controller=args.controller,
            plant=plant, log=log,
        )
    except RuntimeError as exc:  # no g++, or the firmware core does not build
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    path = emu.open()
    signal.signal(signal.SIGTERM, lambda *_: emu._stop.set())  # stop cleanly, close the pty
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even if inherited ignored
    mode = "realtime" if args.realtime else "fast (virtual time)"
    print(path, flush=True)
    print(
        f"rig emulator on {path}: load {args.load}, {mode}, {args.controller} controller, "
        + (f"plant {', '.join(f'{k}={v:g}' for k, v in plant.items())}, " if plant else "")
        + f"storage {args.storage}. "
        "Ctrl-C to stop.",
        file=sys.stderr,
        flush=True,
    )
    try:
        emu.serve()
    except KeyboardInterrupt:
        pass
    finally:
        emu.close()
    return 0


def cmd_info(args) -> int:
    with _client(args) as c:
        h = c.hello
        print(f"port       {args.port}")
        print(f"firmware   {'.'.join(map(str, h.firmware))}")
        print(f"protocol   {h.protocol}")
        print(f"schema     {h.schema_hash.hex()} ({len(c.schema)} parameters, buffer {h.buffer})")
        print(f"table hash {c.table_hash().hex()}")
        print(f"estop      {_latch_text(h.estop)}")
        print()
        print(_table_text(c.schema, c.get()))
    return 0


def cmd_get(args) -> int:
    from .gains import gains_record

    with _client(args) as c:
        values, kernel = c.get(), c.get_kernel()
        if args.json:
            print(json.dumps(gains_record(values, args.port, kernel), indent=2,
                             allow_nan=False))
            return 0
        for p in c.schema:
            print(f"{p.name} = {p.show(values[p.name])}")
        print(f"kernel = {kernel.describe()}")
    return 0


def _table_value(p, text: str) -> float:
    """``text`` as the rig's table holds it for entry ``p`` (an enumeration's choice by name or
    index, else a number); ``ValueError`` naming ``p`` and its valid values."""
    if p.kind == "enum" and text in p.choices:
        return float(p.choices.index(text))
    try:
        value = float(text)
    except ValueError:
        what = f"one of {p.interval()}" if p.kind in ("enum", "choice") else "a number"
        raise ValueError(f"{p.name} must be {what}; got {text!r}") from None
    reason = p.check(value)
    if reason:
        raise ValueError(f"{p.name} {reason}")
    return value


def parse_assignments(items, schema) -> dict[str, float]:
    """``["Lambda=30", "controller=pid"]`` -> ``{name: table value}``, each checked against the
    rig's ``schema`` (``ValueError`` naming the entry and its range)."""
    by_name = {p.name: p for p in schema}
    values: dict[str, float] = {}
    for item in items:
        name, sep, text = (part.strip() for part in item.partition("="))
        if not sep or not name or not text:
            raise ValueError(f"fpic rig set expects NAME=VALUE; got {item!r}")
        if name not in by_name:
            raise ValueError(f"the rig has no parameter {name!r}; it has {', '.join(by_name)}")
        if name in values:
            raise ValueError(f"{name} is set twice")
        values[name] = _table_value(by_name[name], text)
    return values


def cmd_set(args) -> int:
    from .gains import Change, export, format_changes
    from .params_table import SCHEMA, check_all

    values = parse_assignments(args.assignments, SCHEMA)  # exit 2 before touching the port
    with _client(args) as c:
        current = c.get()
        target = {**current, **values}
        # the cross-checks (R > q̈_max) and the board's cycle with the rig's kernel
        check_all(c.schema, [target[p.name] for p in c.schema], c.get_kernel())
        changes = [Change(n, current[n], v) for n, v in values.items() if current[n] != v]
        print(format_changes(changes, c.schema))
        gen = export(c, target, save=args.save)
        saved = f"saved (generation {gen})" if gen is not None else "not saved (fpic rig save)"
        print(f"set {len(values)} value(s), {len(changes)} changed: committed, read back and "
              f"verified, {saved}; table hash {c.table_hash().hex()}")
    return 0


def cmd_save(args) -> int:
    with _client(args) as c:
        gen = c.save()
        print(f"saved (storage generation {gen}, table hash {c.table_hash().hex()})")
    return 0


def cmd_load(args) -> int:
    with _client(args) as c:
        gen = c.load()
        print(f"loaded storage generation {gen} (table hash {c.table_hash().hex()})")
    return 0


def cmd_estop(args) -> int:
    """ESTOP at once, a few times: no handshake and no port lock, so that it gets through while
    another client (a ``fpic rig run``) holds the port, and never reads that client's replies."""
    from .client import ESTOP_INTERVAL, send_estop

    n = send_estop(args.port, baudrate=args.baud)
    print(
        f"ESTOP sent to {args.port} ({n} frames over {(n - 1) * ESTOP_INTERVAL * 1e3:.0f} ms, "
        "no reply awaited): the motor stops; a running client sees END|ESTOP; the rig "
        "refuses START until fpic rig reset"
    )
    return 0


def _latch_text(latched: int) -> str:
    return "LATCHED (START refused: fpic rig reset clears it)" if latched else "clear"


def cmd_reset(args) -> int:
    """RESET: clear the ESTOP latch, saying whether it was set."""
    with _client(args) as c:
        was = c.reset()
    print(f"ESTOP latch on {args.port} cleared (it was {'set' if was else 'not set'}): "
          "START is accepted again")
    return 0


def cmd_export(args) -> int:
    from .gains import export, format_changes, load_record, plan, plan_kernel

    record = load_record(args.gains)  # ValueError: exit 2, before touching the port
    with _client(args) as c:
        target, changes = plan(record, c.get(), c.schema)  # the kernel checked with it
        kernel = plan_kernel(record, target)
        print(format_changes(changes, c.schema))
        print(f"kernel: {c.get_kernel().describe()} -> {kernel.describe()}")
        if args.dry_run:
            print("dry run: nothing written")
            return 0
        gen = export(c, target, save=not args.no_save, kernel=kernel)
        saved = f", saved (generation {gen})" if gen is not None else ", not saved"
        print(
            f"exported {record['controller']} + {record['deformation']}: "
            f"{len(changes)} value(s) changed, read back and verified{saved}; "
            f"table hash {c.table_hash().hex()}"
        )
    return 0


def cmd_run(args) -> int:
    from fpic_jax.command_line import parse_window

    from .messages import Flag, flag_names
    from .telemetry import (
        apply_sets,
        format_excitation,
        format_metrics,
        metrics_from_csv,
        plot_csv,
        read_csv,
        run_experiment,
    )

    if not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration must be a number > 0 s; got {args.duration:g}")
    if args.decimation < 1:
        raise ValueError("--decimation must be ≥ 1")
    window = parse_window(args.window)
    excitation = _excitation_sets(args)  # exit 2 before touching the port
    for path, option in ((args.csv, "--csv"), (args.plot, "--plot")):
        if path:  # a missing folder is found now, not after the experiment
            check_output_path(path, option)
    t0 = time.monotonic()
    with _client(args) as c:
        if excitation:
            apply_sets(c, excitation)
        if args.experiment in fj.EXCITATIONS:
            v = c.get()
            print(f"open-loop {args.experiment}: amplitude {v['exc_amp']:g} PWM (clamped to "
                  f"{v['pwm_limit']:g}), band {v['exc_f0']:g}-{v['exc_f1']:g} Hz, envelope "
                  f"|q| ≤ pos_limit = {v['pos_limit']:g} rad")
        flags = run_experiment(
            c,
            args.experiment,
            args.duration,
            args.csv,
            decimation=args.decimation,
            progress=not args.no_progress,
        )
        gaps, lag = c.gaps, c.lag
    ended = flag_names(flags & ~Flag.END & ~Flag.SATURATED)
    print(f"wrote {args.csv} ({time.monotonic() - t0:.1f} s); experiment ended: {ended}")
    _lag_reported(lag)
    if args.experiment in fj.EXCITATIONS:
        print(format_excitation(read_csv(args.csv)))
    else:
        print(format_metrics(metrics_from_csv(args.csv, args.experiment, window)))
    if args.plot:
        plot_csv(args.csv, args.plot, f"rig {args.experiment}")
        print(f"wrote {args.plot}")
    faults = Flag.NONFINITE | Flag.DIVERGED | Flag.R_EXCEEDED | Flag.POS_LIMIT | Flag.WATCHDOG
    return 1 if flags & (faults | Flag.ESTOP) or _gaps_reported(gaps) else 0


def _excitation_sets(args) -> dict[str, float]:
    """``--amplitude`` and ``--band`` as rig table values (``ValueError`` naming them)."""
    from .params_table import SCHEMA

    items = []
    if args.amplitude is not None:
        items.append(f"exc_amp={args.amplitude!r}")
    if args.band is not None:
        f0, sep, f1 = args.band.partition(":")
        if not sep:
            raise ValueError(f"--band must be F0:F1 [Hz]; got {args.band!r}")
        items += [f"exc_f0={f0}", f"exc_f1={f1}"]
    if items and args.experiment not in fj.EXCITATIONS:
        raise ValueError(f"--amplitude and --band are for the open-loop experiments "
                         f"({', '.join(fj.EXCITATIONS)}), not {args.experiment}")
    return parse_assignments(items, SCHEMA)


#: Seconds behind the rig past which `fpic rig run` warns that this host read the telemetry late.
LAG_WARNING_S = 0.5


def _lag_reported(lag) -> None:
    """The host's lag behind the rig (a :class:`~.client.Lag`); a warning past LAG_WARNING_S."""
    print(f"telemetry read {lag}")
    if lag.max > LAG_WARNING_S:
        print(
            f"{PROG}: warning: this host read the telemetry up to {lag.max:.1f} s behind the "
            f"rig (over {LAG_WARNING_S:g} s: a loaded host); what the rig did (an ESTOP, a "
            "fault, the END) reached this client that late; the rig's own times are in its "
            "event log (fpic rig emulate --log)",
            file=sys.stderr,
        )


def _gaps_reported(gaps) -> bool:
    """A run whose telemetry has holes fails (exit 1), with the count, whatever the motor did."""
    if gaps:
        print(
            f"{PROG}: warning: telemetry incomplete: {gaps} (frames dropped on the link: another "
            "reader on the port, or a host too slow); the CSV and the metrics have holes",
            file=sys.stderr,
        )
    return bool(gaps)


COMMANDS = {
    "emulate": cmd_emulate,
    "info": cmd_info,
    "get": cmd_get,
    "save": cmd_save,
    "load": cmd_load,
    "estop": cmd_estop,
    "reset": cmd_reset,
    "export": cmd_export,
    "set": cmd_set,
    "run": cmd_run,
}


def run(args: argparse.Namespace) -> int:
    try:
        return COMMANDS[args.rig_command](args)
    except RigError as exc:
        if os.environ.get("FPIC_DEBUG", "") not in ("", "0"):
            raise
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
