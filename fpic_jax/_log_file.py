"""The experiment log file: what a board measures, loaded and checked (identification reads
it; ``fpic rig run --csv`` writes it). A shared-layer format beside the gains file (fpic-gains/1)
and the model file (fpic-model/1), with their field checks (:mod:`fpic_jax._records`) and writer
(:func:`fpic_jax.atomic_open`); ``tuning.load_log`` and friends re-export it.

A log is time ``t`` (N,) [s], encoder position ``q`` (N, n) [rad] (quantised), the applied input
``u`` (N, n) (the PWM duty on the motor rig, a torque [N·m] on an arm) and, when known, the
reference ``q_ref`` (N, n). Never a true velocity or acceleration: the board's estimates of those
(the CSV's ``qd``, ``qdd``) are not read.

Row ``i`` is the sample of control step ``i``: ``q[i]`` read at ``t[i]``, then ``u[i]`` held over
``[t[i], t[i+1])`` (the rig's telemetry, ``fpic rig run --csv``, and :func:`fpic_jax.rollout`).

CSV columns (a header row, comma separated; other columns are ignored):

=================  ===========================================================================
``t``              time [s], increasing, regular (one control period per row)
``q`` / ``q0..``   encoder position, rad (or counts with ``units="counts"``); ``q0, q1, ...``
                   for several joints
``pwm`` / ``u``    applied input (``pwm``: the rig's duty in [−u_max, u_max]); ``u0, u1, ...``
``q_nom``          reference (optional; ``q_nom0..`` or ``q_ref..`` too)
``step``           control step index (optional; when present it must count 1 by 1: a
                   decimated log lacks the PWM between its rows)
=================  ===========================================================================

Every check runs before anything is fitted; a bad log is a :class:`LogError` (a ``ValueError``)
naming the file, the column and the row.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import math
import os

import numpy as np

from ._json import atomic_open
from ._records import Fields

__all__ = ["ExperimentLog", "LogError", "load_log", "make_log", "write_log", "MIN_SAMPLES"]

#: Fewest samples a log may have (a few time constants of the slowest mode at the rig's 4 ms).
MIN_SAMPLES = 200
#: Largest deviation of a time step from the log's period, as a fraction of it (the rig's
#: telemetry is float32 on the wire: 45 s has a 4e-6 s grid, 0.1 % of 4 ms).
TIME_JITTER = 0.01
#: The control periods [s] a log may have (a board's loop: 10 µs to 100 ms).
MIN_PERIOD, MAX_PERIOD = 1e-5, 0.1
#: Largest |q| [rad] a position in rad can have (beyond: counts, or garbage).
MAX_POSITION = 1e4
#: Outliers (issue 23, item 14): a position sample further than this many times the log's
#: typical step (the 95th percentile of |Δq|, at least one encoder count) from the median of the
#: ±OUTLIER_HALF rows around it (a glitch that returns within 2·OUTLIER_HALF + 1 rows), or a
#: one-period jump of more than OUTLIER_JUMP times the 99th percentile of |Δq| (a glitch that
#: stays). A real position cannot do either: it would take an acceleration of ~2·h/δt², far
#: beyond any motor's, and no encoder counts that fast.
OUTLIER_FACTOR = 20.0
OUTLIER_JUMP = 50.0
OUTLIER_HALF = 3


class LogError(ValueError):
    """A log that cannot be used for identification (the message says why and where)."""


@dataclasses.dataclass(frozen=True, eq=False)
class ExperimentLog:
    """One experiment's measurements (see the module docstring for the conventions).

    Attributes:
        name: label (the file name for a loaded log).
        t: time ``(N,)`` [s]; ``dt`` its period [s].
        q: measured position ``(N, n)`` [rad].
        u: applied input ``(N, n)``.
        q_ref: reference ``(N, n)`` [rad] or None.
        quantum: encoder count [rad] when ``q`` is quantised (estimated from the steps of ``q``
            unless given), else None.
        sha256: hash of the file's bytes (of the arrays for a log built in Python).
    """

    name: str
    t: np.ndarray
    q: np.ndarray
    u: np.ndarray
    dt: float
    q_ref: np.ndarray | None = None
    quantum: float | None = None
    sha256: str = ""

    @property
    def n(self) -> int:
        return int(self.q.shape[1])

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        return float(self.n_samples * self.dt)


_F = Fields("log {field}: {msg}", LogError)
_fail = _F.fail  # (log name, message)


def _as_2d(name: str, label: str, x, N: int | None = None) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        _fail(name, f"{label} must be (N,) or (N, n); got shape {a.shape}")
    if N is not None and a.shape[0] != N:
        _fail(name, f"{label} has {a.shape[0]} rows; t has {N}")
    return a


def _check_finite(name: str, label: str, a: np.ndarray) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        _fail(name, f"column {label} is not finite (NaN or inf) from row {row + 1} on "
                    f"({int(bad.any(axis=-1).sum() if bad.ndim > 1 else bad.sum())} rows): a run "
                    "that stopped early has NaN from its stopping step; cut the log there or "
                    "rerun it")


def _rolling_median(x: np.ndarray, half: int) -> np.ndarray:
    """The median of the ``2·half + 1`` rows around each row of ``x`` (N,) (reflected at the
    ends)."""
    padded = np.pad(x, half, mode="reflect" if x.size > half else "edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1), axis=1)


def _check_outliers(name: str, q: np.ndarray, dt: float) -> None:
    """:class:`LogError` naming the first row of ``q`` (N, n) [rad] that no encoder on a real
    plant can read (see :data:`OUTLIER_FACTOR`): a spike off its neighbours, or a jump."""
    quantum = estimate_quantum(q[np.all(np.abs(q) < MAX_POSITION, axis=1)]) or 0.0
    for j in range(q.shape[1]):
        x = q[:, j]
        col = f"q{j}" if q.shape[1] > 1 else "q"
        step = np.abs(np.diff(x))
        floor = 1e-12 * max(1.0, float(np.median(np.abs(x))))
        typical = max(float(np.percentile(step, 95)), quantum, floor)
        off = np.abs(x - _rolling_median(x, OUTLIER_HALF))
        if np.max(off) > OUTLIER_FACTOR * typical:
            r = int(np.argmax(off > OUTLIER_FACTOR * typical))
            around = np.delete(x[max(0, r - OUTLIER_HALF):r + OUTLIER_HALF + 1],
                               min(r, OUTLIER_HALF))
            _fail(name, f"column {col}, row {r + 1}: an outlier: {col} = {x[r]:.6g} rad where "
                        f"the rows around it read {np.median(around):.6g} rad ({off[r]:.3g} rad "
                        f"off, {off[r] / typical:.3g}× the log's typical step of "
                        f"{typical:.3g} rad): no encoder on a real plant reads that (it would "
                        f"take ~{2 * off[r] / dt**2:.3g} rad/s²); a glitch of the encoder or "
                        "the telemetry: remove or repair the row")
        fast = max(float(np.percentile(step, 99)), quantum, floor)
        if np.max(step) > OUTLIER_JUMP * fast:
            r = int(np.argmax(step > OUTLIER_JUMP * fast)) + 1
            _fail(name, f"column {col}, row {r + 1}: an outlier: {col} jumps by "
                        f"{x[r] - x[r - 1]:.6g} rad in one period ({step[r - 1] / dt:.3g} "
                        f"rad/s, {step[r - 1] / fast:.3g}× the log's fast steps of {fast:.3g} "
                        "rad): no motor moves that fast; lost encoder counts or a glitch of the "
                        "telemetry from this row on: repair or cut the log")


def estimate_quantum(q: np.ndarray) -> float | None:
    """The encoder count [rad] of a quantised position ``(N, n)``: the smallest step between
    readings when all steps are whole multiples of it (within 1 %), else None."""
    d = np.abs(np.diff(q, axis=0)).ravel()
    d = d[d > 1e-12 * max(1.0, float(np.max(np.abs(q))))]
    if d.size < 10:
        return None
    quantum = float(np.percentile(d, 1))
    ratio = d / quantum
    if np.max(np.abs(ratio - np.round(ratio))) > 0.05:
        return None
    return float(np.median(d[np.round(ratio) == 1]))


def make_log(t, q, u, *, name: str = "log", q_ref=None, quantum: float | None = None,
             u_limit: float | None = None, resolution: float | None = None,
             sha256: str | None = None, min_samples: int = MIN_SAMPLES) -> ExperimentLog:
    """A checked :class:`ExperimentLog` from arrays (``t`` (N,) [s], ``q`` (N, n) [rad], ``u``
    (N, n)).

    Checks (:class:`LogError` otherwise): shapes agree; everything finite; at least
    ``min_samples`` rows; time strictly increasing and regular (each step within 1 % of the
    median period), in seconds (a period of 10 µs to 100 ms); the input moves (no excitation
    otherwise) and the position too; units:
    ``|u| ≤ u_limit`` when given (and not all within ±1 when ``u_limit > 1``: a fraction, not a
    duty), ``|q| ≤ 1e4`` rad, and, when ``resolution`` [rad] (the expected encoder count) is
    given, a position quantum that matches it (not counts, not degrees); no outlier (a sample
    off its neighbours, or a one-period jump, that no encoder on a real plant reads:
    :data:`OUTLIER_FACTOR`), named by its row.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        _fail(name, f"t must be (N,); got shape {t.shape}")
    N = t.shape[0]
    q = _as_2d(name, "q", q, N)
    u = _as_2d(name, "u", u, N)
    if q.shape[1] != u.shape[1]:
        _fail(name, f"q has {q.shape[1]} joints and u {u.shape[1]}: one input per joint")
    if q_ref is not None:
        q_ref = _as_2d(name, "q_ref", q_ref, N)
    for label, a in (("t", t), ("q", q), ("u", u)) + ((("q_ref", q_ref),) if q_ref is not None
                                                       else ()):
        _check_finite(name, label, a)
    if N < min_samples:
        _fail(name, f"too short: {N} samples; identification needs at least {min_samples}")
    dts = np.diff(t)
    if np.any(dts <= 0):
        row = int(np.argmax(dts <= 0)) + 1
        _fail(name, f"time is not increasing at row {row + 1} (t = {t[row - 1]:.6g} then "
                    f"{t[row]:.6g} s)")
    dt = float(np.median(dts))
    dev = np.abs(dts - dt)
    if np.max(dev) > TIME_JITTER * dt:
        row = int(np.argmax(dev)) + 1
        _fail(name, f"irregular time: step {dts[row - 1]:.6g} s at row {row + 1} where the log's "
                    f"period is {dt:.6g} s (a gap, or a decimated log: identification needs "
                    "every control step's input)")
    if not MIN_PERIOD <= dt <= MAX_PERIOD:
        _fail(name, f"time units cannot be right: a period of {dt:g} s between rows (the log "
                    f"must be in seconds, one row per control step of {MIN_PERIOD:g} to "
                    f"{MAX_PERIOD:g} s{'; milliseconds?' if dt > MAX_PERIOD else ''})")
    # the period from a fit over all rows (float32 time stamps carry ~1e-3·dt of jitter)
    k = np.arange(N)
    dt = float(np.polyfit(k, t, 1)[0])
    span_u = np.ptp(u, axis=0)
    scale_u = np.maximum(1.0, np.max(np.abs(u), axis=0))
    if np.any(span_u <= 1e-9 * scale_u):
        j = int(np.argmax(span_u <= 1e-9 * scale_u))
        _fail(name, f"no excitation: the input u{j if u.shape[1] > 1 else ''} never moves "
                    f"(constant {u[0, j]:g}); run an identification experiment (chirp, prbs, "
                    "steps or a closed-loop trajectory)")
    if u_limit is not None:
        peak = float(np.max(np.abs(u)))
        if peak > u_limit * (1 + 1e-6):
            _fail(name, f"input units cannot be right: |u| reaches {peak:g} beyond the full "
                        f"scale ±{u_limit:g}")
        if u_limit > 1.0 and peak <= 1.0:
            _fail(name, f"input units cannot be right: |u| ≤ {peak:g} where the full scale is "
                        f"±{u_limit:g} (a duty fraction? the log must hold the duty itself)")
    _check_outliers(name, q, dt)
    peak_q = float(np.max(np.abs(q)))
    if peak_q > MAX_POSITION:
        _fail(name, f"position units cannot be right: |q| reaches {peak_q:g} rad (encoder "
                    "counts? load it with units='counts' and the encoder resolution)")
    if np.all(np.ptp(q, axis=0) == 0):
        _fail(name, "the position never moves: no response to identify from")
    found = estimate_quantum(q)
    if resolution is not None and found is not None:
        ratio = found / resolution
        if abs(ratio - round(ratio)) > 0.05 or not 1 <= round(ratio) <= 10:
            hint = (" (degrees? the log must be in rad)" if abs(ratio - 180 / math.pi) < 1.0
                    else " (encoder counts? use units='counts')" if abs(found - 1.0) < 1e-6
                    else "")
            _fail(name, f"position units cannot be right: q moves in steps of {found:.6g} where "
                        f"the encoder count is {resolution:.6g} rad{hint}")
    if quantum is None:
        quantum = found
    if sha256 is None:
        h = hashlib.sha256()
        for a in (t, q, u):
            h.update(np.ascontiguousarray(a).tobytes())
        sha256 = h.hexdigest()
    return ExperimentLog(name, t, q, u, dt, q_ref, quantum, sha256)


def _columns(header: list[str], base: tuple[str, ...]) -> list[str] | None:
    """The header's columns for one signal: ``base[k]`` itself, or ``base[k]0, base[k]1, …``."""
    for b in base:
        if b in header:
            return [b]
        numbered = []
        while f"{b}{len(numbered)}" in header:
            numbered.append(f"{b}{len(numbered)}")
        if numbered:
            return numbered
    return None


def load_log(path: str, *, units: str = "rad", resolution: float | None = None,
             u_limit: float | None = None, min_samples: int = MIN_SAMPLES) -> ExperimentLog:
    """Read and check a log CSV (columns in the module docstring; the rig's telemetry CSV
    as it is). ``units``: the position column's, ``"rad"`` or ``"counts"`` (then ``resolution``
    [rad/count] is required). ``u_limit``: the input's full scale (255 on the rig), checked.
    :class:`LogError` for anything that cannot be used (see :func:`make_log`)."""
    if units not in ("rad", "counts"):
        raise ValueError(f"units must be 'rad' or 'counts'; got {units!r}")
    if units == "counts" and not (resolution and resolution > 0):
        raise ValueError("units='counts' needs resolution (the encoder count in rad)")
    name = os.path.basename(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as exc:
        _fail(path, f"cannot be read ({exc.strerror or exc})")
    text = raw.decode("utf-8", errors="replace").splitlines()
    rows = list(csv.reader(text))
    if not rows:
        _fail(name, "empty file")
    header = [h.strip() for h in rows[0]]
    cols = {"t": _columns(header, ("t", "time")), "q": _columns(header, ("q",)),
            "u": _columns(header, ("pwm", "u", "Q"))}
    missing = [k for k, v in cols.items() if v is None]
    if missing:
        want = {"t": "t", "q": "q (or q0, q1, ...)", "u": "pwm (or u, u0, u1, ...)"}
        _fail(name, f"missing column(s) {', '.join(want[k] for k in missing)}; the header has "
                    f"{', '.join(header) or 'nothing'}")
    ref = _columns(header, ("q_nom", "q_ref"))
    step = "step" if "step" in header else None
    wanted = [c for v in cols.values() for c in v] + (ref or []) + ([step] if step else [])
    index = {c: header.index(c) for c in wanted}
    data = {c: np.empty(len(rows) - 1) for c in wanted}
    for r, row in enumerate(rows[1:]):
        if len(row) != len(header):
            _fail(name, f"row {r + 2} has {len(row)} fields; the header has {len(header)}")
        for c, i in index.items():
            try:
                data[c][r] = float(row[i])
            except ValueError:
                _fail(name, f"column {c}, row {r + 2}: {row[i]!r} is not a number")
    if step is not None and len(rows) > 2:
        steps = np.diff(data[step])
        if np.any(steps != 1):
            row = int(np.argmax(steps != 1)) + 2
            _fail(name, f"the step column jumps by {steps[row - 2]:g} at row {row + 1}: a "
                        "decimated log or lost samples (identification needs every control "
                        "step's input: run with --decimation 1)")
    q = np.stack([data[c] for c in cols["q"]], axis=1)
    if units == "counts":
        q = q * resolution
    u = np.stack([data[c] for c in cols["u"]], axis=1)
    q_ref = np.stack([data[c] for c in ref], axis=1) if ref else None
    if q_ref is not None and q_ref.shape[1] != q.shape[1]:
        q_ref = None
    return make_log(data[cols["t"][0]], q, u, name=name, q_ref=q_ref, u_limit=u_limit,
                    resolution=resolution, sha256=hashlib.sha256(raw).hexdigest(),
                    min_samples=min_samples)


def write_log(path: str, log: ExperimentLog, *, input_name: str | None = None) -> None:
    """Write ``log`` as a CSV :func:`load_log` reads (``step, t, q…, pwm|u…, q_nom…``),
    atomically. ``input_name``: ``"pwm"`` (default for one joint) or ``"u"``."""
    n = log.n
    one = n == 1
    inp = input_name or ("pwm" if one else "u")
    names = lambda b: [b] if one else [f"{b}{j}" for j in range(n)]
    header = ["step", "t"] + names("q") + names(inp) + (names("q_nom") if log.q_ref is not None
                                                          else [])
    with atomic_open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for i in range(log.n_samples):
            row = [i, repr(float(log.t[i]))] + [repr(float(x)) for x in log.q[i]]
            row += [repr(float(x)) for x in log.u[i]]
            if log.q_ref is not None:
                row += [repr(float(x)) for x in log.q_ref[i]]
            w.writerow(row)
