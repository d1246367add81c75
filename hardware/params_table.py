"""The rig's parameter table: schema (names, kinds, units, ranges), validation, staging, hash.

The schema is derived from the parameter registry :data:`fpic_jax.PARAMS` (its rig entries,
:meth:`~fpic_jax.Registry.rig_table`, in wire order): ranges are the core's own, tightened where
the board has a hard limit (H ≤ the 350-sample buffer, δt one of the timer's periods); defaults
are the paper's rig settings (the ``"dc-motor"`` scenario). Values travel as float64; integers
and enumerations are integer-valued floats (an enumeration is the index of its choice).
"""

from __future__ import annotations

import hashlib
import math
import struct
from typing import NamedTuple

import fpic_jax as fj

#: History buffer of the board (samples): the largest memory length H.
BUFFER = int(fj.PARAMS["H"].rig_hi)
CONTROLLERS = fj.PARAMS["controller"].choices
DEFORMATIONS = fj.PARAMS["deformation"].choices

KINDS = ("float", "int", "enum", "choice")


class TableEntry(NamedTuple):
    """One entry of the rig's parameter table (not the registry's :class:`fpic_jax.Param`, which
    it is derived from: :func:`table_entry`). ``choices``: names (enum) or allowed values
    (choice)."""

    name: str
    kind: str
    unit: str
    lo: float
    lo_inc: bool
    hi: float
    hi_inc: bool
    default: float
    choices: tuple = ()

    def interval(self) -> str:
        if self.kind == "enum":
            return "{" + ", ".join(self.choices) + "}"
        if self.kind == "choice":
            return "{" + ", ".join(f"{c:g}" for c in self.choices) + "}"
        left, right = ("[" if self.lo_inc else "("), ("]" if self.hi_inc else ")")
        return f"{left}{self.lo:g}, {self.hi:g}{right}"

    def check(self, value: float) -> str | None:
        """Why ``value`` is not acceptable, or ``None``."""
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            return f"must be a number, got {type(value).__name__}"
        value = float(value)
        if not math.isfinite(value):
            return f"must be finite, got {value!r}"
        if self.kind == "enum":
            if value != int(value) or not 0 <= value < len(self.choices):
                return f"must be one of {self.interval()} (index 0..{len(self.choices) - 1})"
            return None
        if self.kind == "choice":
            if value not in self.choices:
                return f"must be one of {self.interval()} {self.unit}, got {value:g}"
            return None
        if self.kind == "int" and value != int(value):
            return f"must be an integer, got {value:g}"
        ok_lo = value >= self.lo if self.lo_inc else value > self.lo
        ok_hi = value <= self.hi if self.hi_inc else value < self.hi
        if not (ok_lo and ok_hi):
            return f"must be in {self.interval()} {self.unit}, got {value:g}".replace("  ", " ")
        return None

    def show(self, value: float) -> str:
        """``value`` as a user reads it (enum names, integers without decimals)."""
        if self.kind == "enum" and float(value).is_integer() and 0 <= value < len(self.choices):
            return self.choices[int(value)]
        if self.kind == "int":
            return str(int(value))
        return f"{value:.10g}"


#: Registry kinds -> wire kinds (a real with ``rig_choices`` is a "choice" on the rig).
_KIND = {"real": "float", "integer": "int", "enum": "enum"}


def table_entry(p: fj.Param) -> TableEntry:
    """The table entry of the registry's parameter ``p`` (as the rig states it)."""
    default = float(p.default_for("dc-motor"))
    unit = p.rig_unit or p.unit
    if p.rig_choices:
        choices = tuple(p.rig_choices)
        return TableEntry(
            p.name, "choice", unit, min(choices), True, max(choices), True, default, choices
        )
    hi, hi_inc = (p.hi, p.hi_inc) if p.rig_hi is None else (p.rig_hi, True)
    return TableEntry(
        p.name,
        _KIND[p.kind],
        unit,
        p.lo,
        p.lo_inc,
        hi,
        hi_inc,
        default,
        tuple(p.choices) if p.kind == "enum" else (),
    )


def default_schema() -> tuple[TableEntry, ...]:
    """The table of firmware 1.0 (order = parameter index on the wire)."""
    return tuple(table_entry(p) for p in fj.PARAMS.rig_table())


SCHEMA = default_schema()


def index_of(schema, name: str) -> int:
    for i, p in enumerate(schema):
        if p.name == name:
            return i
    raise KeyError(name)


# -- wire encoding of the schema (carried in HELLO) -------------------------------------------

_ENTRY = struct.Struct("<BBddd")


def _text(s: str) -> bytes:
    b = s.encode("utf-8")
    return bytes([len(b)]) + b


def encode_schema(schema) -> bytes:
    out = bytearray([len(schema)])
    for p in schema:
        flags = int(p.lo_inc) | int(p.hi_inc) << 1
        out += _ENTRY.pack(KINDS.index(p.kind), flags, p.lo, p.hi, p.default)
        out += _text(p.name) + _text(p.unit) + bytes([len(p.choices)])
        for c in p.choices:
            out += _text(c) if p.kind == "enum" else struct.pack("<d", c)
    return bytes(out)


def decode_schema(data: bytes) -> tuple[TableEntry, ...]:
    """Inverse of :func:`encode_schema`; ``ValueError`` on malformed bytes."""
    try:
        pos = 1
        params = []

        def text():
            nonlocal pos
            n = data[pos]
            s = data[pos + 1 : pos + 1 + n]
            if len(s) != n:
                raise ValueError("truncated text")
            pos += 1 + n
            return s.decode("utf-8")

        for _ in range(data[0]):
            kind, flags, lo, hi, default = _ENTRY.unpack_from(data, pos)
            pos += _ENTRY.size
            name, unit = text(), text()
            n_choices = data[pos]
            pos += 1
            choices = []
            for _ in range(n_choices):
                if KINDS[kind] == "enum":
                    choices.append(text())
                else:
                    choices.append(struct.unpack_from("<d", data, pos)[0])
                    pos += 8
            params.append(
                TableEntry(
                    name,
                    KINDS[kind],
                    unit,
                    lo,
                    bool(flags & 1),
                    hi,
                    bool(flags & 2),
                    default,
                    tuple(choices),
                )
            )
        if pos != len(data):
            raise ValueError(f"{len(data) - pos} trailing bytes")
        return tuple(params)
    except (IndexError, struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f"malformed schema: {exc}") from None


def schema_hash(schema) -> bytes:
    """8-byte digest (SHA-256 prefix) of the schema's wire encoding and :data:`KERNEL_SPEC`
    (the kernel format and the board's cost model, protocol 3)."""
    return hashlib.sha256(encode_schema(schema) + KERNEL_SPEC).digest()[:8]


def values_hash(schema, values, kernel=None) -> bytes:
    """8-byte digest of a value set and its kernel (with the schema hash, so tables of two
    schemas differ): SHA-256(schema hash ‖ values f64 ‖ kernel kind u8, n u16, values)."""
    packed = struct.pack(f"<{len(values)}d", *values)
    kernel = RigKernel() if kernel is None else kernel
    return hashlib.sha256(schema_hash(schema) + packed + kernel.pack()).digest()[:8]


# -- validation -------------------------------------------------------------------------------


class ParamError(ValueError):
    """A refused value: ``name`` (the parameter, or several joined by '/') and ``reason``."""

    def __init__(self, name: str, reason: str, index: int = 0xFF):
        self.name, self.reason, self.index = name, reason, index
        super().__init__(f"{name} {reason}")


def cross_check(schema, values) -> None:
    """Checks between parameters (run at COMMIT); :class:`ParamError` naming them."""
    v = {p.name: values[i] for i, p in enumerate(schema)}
    if "R" in v and "qdd_max" in v and v["R"] <= v["qdd_max"]:
        raise ParamError(
            "R/qdd_max",
            f"R ({v['R']:g}) must exceed qdd_max ({v['qdd_max']:g}) so that no norm reaches R",
            index_of(schema, "R"),
        )
    if "f_c" in v and "dt" in v and v["f_c"] >= 0.5 / v["dt"]:
        raise ParamError(
            "f_c/dt",
            f"f_c ({v['f_c']:g} Hz) must be below the Nyquist frequency 1/(2 dt) = "
            f"{0.5 / v['dt']:g} Hz",
            index_of(schema, "f_c"),
        )


def check_all(schema, values, kernel=None) -> None:
    """Every value and the cross-checks (with ``kernel``, default the paper's: the board's
    cycle); :class:`ParamError` on the first problem."""
    for i, (p, x) in enumerate(zip(schema, values, strict=True)):
        reason = p.check(x)
        if reason:
            raise ParamError(p.name, reason, i)
    cross_check(schema, values)
    check_kernel(schema, values, RigKernel() if kernel is None else kernel)


class ParamTable:
    """Applied and staged values and kernel. SET and KERNEL write the staging copy; COMMIT
    swaps both in atomically."""

    def __init__(self, schema=SCHEMA, values=None):
        self.schema = tuple(schema)
        self.applied = (
            tuple(float(p.default) for p in self.schema) if values is None else tuple(values)
        )
        check_all(self.schema, self.applied)
        self.staged = list(self.applied)
        self.kernel = RigKernel()  #: the applied kernel
        self.staged_kernel: KernelStaging | None = None  #: None: the applied one

    def stage_kernel(self, kind: int, n: int, offset: int, values) -> int:
        """Stage one KERNEL chunk (``values``: wire tuples); returns the values received.
        :class:`ParamError` (nothing staged) on a bad kind, n, offset or value."""
        if kind >= len(KERNEL_KINDS):
            raise ParamError("kernel", f"kind must be 0 (paper), 1 (soe) or 2 (taps), got {kind}")
        name = KERNEL_KINDS[kind]
        if name == "paper" and (n != 0 or offset != 0):
            raise ParamError("kernel", f"paper takes no values, got n = {n}")
        check_kernel_size(name, n)
        st = self.staged_kernel
        if offset > 0:
            same = st is not None and (st.kind, st.n) == (name, n)
            expected = len(st.values) if same else 0
            if offset != expected:
                raise ParamError("kernel", f"chunk at offset {offset} does not continue the "
                                 f"staged {name} kernel of n = {n} (next offset {expected})")
        if offset + len(values) > n:
            raise ParamError("kernel", f"chunk of {len(values)} values at offset {offset} "
                             f"passes n = {n}")
        for i, v in enumerate(values):
            why = check_kernel_value(name, offset + i, v)
            if why:
                raise ParamError("kernel", why[len("kernel "):])
        if offset == 0:
            st = self.staged_kernel = KernelStaging(name, n)
        st.values += [tuple(v) for v in values]
        return len(st.values)

    def stage(self, index: int, value: float) -> None:
        if not 0 <= index < len(self.schema):
            raise ParamError(f"#{index}", f"is not a parameter (the table has {len(self.schema)})")
        p = self.schema[index]
        reason = p.check(value)
        if reason:
            raise ParamError(p.name, reason, index)
        self.staged[index] = float(value)

    def discard(self) -> None:
        """Drop staged changes (a new session starts from the applied set and kernel)."""
        self.staged = list(self.applied)
        self.staged_kernel = None

    def commit(self) -> None:
        """Apply the staged set and kernel as a whole, or nothing (cross-checks first)."""
        cross_check(self.schema, self.staged)
        st = self.staged_kernel
        if st is not None and not st.complete:
            raise ParamError("kernel", f"incomplete: {len(st.values)} of {st.n} {st.kind} "
                             "values staged")
        kernel = self.kernel if st is None else st.kernel()
        check_kernel(self.schema, self.staged, kernel)
        self.applied = tuple(self.staged)
        self.kernel, self.staged_kernel = kernel, None

    def replace(self, values, kernel=None) -> None:
        """Apply a complete set and kernel (LOAD), validated like a commit."""
        values = tuple(float(x) for x in values)
        kernel = RigKernel() if kernel is None else kernel
        check_all(self.schema, values, kernel)
        self.applied = values
        self.staged = list(values)
        self.kernel, self.staged_kernel = kernel, None

    def as_dict(self) -> dict[str, float]:
        return {p.name: v for p, v in zip(self.schema, self.applied, strict=True)}

    def hash(self) -> bytes:
        return values_hash(self.schema, self.applied, self.kernel)


# -- the weighted sum's kernel (protocol 3; core/kernel.hpp) -----------------------------------

#: Kernel kinds, by wire index: the paper's forgetting weights of (p, ε, H) over the exact
#: window, a sum of exponentials (K rates and weights, exactly windowed), free taps.
KERNEL_KINDS = fj.GAINS_KERNEL_KINDS  # the gains record's kinds, one definition
MAX_SOE = 64  #: K ≤ MAX_SOE (kernel.hpp kMaxSoe; fpic_jax.Soe defaults to K = 56)
MAX_TAPS = 2000  #: M ≤ H ≤ MAX_TAPS (kernel.hpp kMaxTaps = the ring's kMaxHistory)
#: The board's cost model (kernel.hpp; measured by bench/bench_firmware_timing.py): one WSPD
#: tick takes TICK_BASE + TICK_PER_TAP × (H, or M taps) or TICK_BASE + TICK_PER_TERM × K
#: instructions, CYCLES_PER_INSTRUCTION cycles each at CPU_HZ, and must fit TICK_BUDGET × dt.
TICK_BASE = 19000.0
TICK_PER_TAP = 11.0
TICK_PER_TERM = 720.0
CYCLES_PER_INSTRUCTION = 2.0
CPU_HZ = 84e6
TICK_BUDGET = 0.6
#: The kernel format and the cost model, hashed with the schema (not sent in HELLO: a rig
#: whose firmware has another cost model or limits has another schema hash).
KERNEL_SPEC = struct.pack("<HH6d", MAX_SOE, MAX_TAPS, TICK_BASE, TICK_PER_TAP, TICK_PER_TERM,
                          CYCLES_PER_INSTRUCTION, CPU_HZ, TICK_BUDGET)


class RigKernel(NamedTuple):
    """A kernel as the rig holds it: ``kind`` (:data:`KERNEL_KINDS`); soe: ``rates`` in (0, 1]
    and ``weights`` (f64); taps: ``taps`` (f32-valued, ≥ 0; the board normalises them)."""

    kind: str = "paper"
    rates: tuple = ()
    weights: tuple = ()
    taps: tuple = ()

    @property
    def n(self) -> int:
        return len(self.rates) if self.kind == "soe" else len(self.taps)

    def values(self) -> list[tuple]:
        """Per wire value: ``(rate, weight)`` (soe) or ``(tap,)`` (taps)."""
        if self.kind == "soe":
            return list(zip(self.rates, self.weights, strict=True))
        return [(t,) for t in self.taps]

    def pack_values(self, offset: int = 0, count: int | None = None) -> bytes:
        vals = self.values()[offset : None if count is None else offset + count]
        fmt = VALUE_FORMATS[self.kind]
        return b"".join(struct.pack(fmt, *v) for v in vals)

    def pack(self) -> bytes:
        """``kind u8, n u16, values`` (the hash's and the storage's bytes)."""
        return struct.pack("<BH", KERNEL_KINDS.index(self.kind), self.n) + self.pack_values()

    def describe(self) -> str:
        if self.kind == "soe":
            return f"soe K = {self.n}"
        if self.kind == "taps":
            return f"taps M = {self.n}"
        return "the paper kernel"

    @classmethod
    def make(cls, kind: str, values=()) -> RigKernel:
        """From wire values (``[(rate, weight), ...]`` or ``[(tap,), ...]``); taps are rounded
        to f32, as the wire carries them."""
        if kind == "soe":
            return cls("soe", tuple(float(v[0]) for v in values),
                       tuple(float(v[1]) for v in values))
        if kind == "taps":
            return cls("taps", taps=tuple(_f32(v[0]) for v in values))
        return cls()


#: struct format of one wire value per kind (paper: none).
VALUE_FORMATS = {"paper": "", "soe": "<dd", "taps": "<f"}
VALUE_SIZES = {k: struct.calcsize(f) if f else 0 for k, f in VALUE_FORMATS.items()}


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", float(x)))[0]


def unpack_kernel(data: bytes) -> tuple[RigKernel, int]:
    """Inverse of :meth:`RigKernel.pack`: ``(kernel, bytes read)``; ``ValueError`` when
    malformed."""
    if len(data) < 3:
        raise ValueError("kernel bytes truncated")
    kind, n = struct.unpack_from("<BH", data)
    if kind >= len(KERNEL_KINDS):
        raise ValueError(f"kernel kind {kind} unknown")
    name = KERNEL_KINDS[kind]
    size = VALUE_SIZES[name]
    if name == "paper" and n != 0 or 3 + n * size > len(data):
        raise ValueError("kernel bytes truncated")
    fmt = VALUE_FORMATS[name]
    values = [struct.unpack_from(fmt, data, 3 + i * size) for i in range(n)] if size else []
    return RigKernel.make(name, values), 3 + n * size


def tick_seconds(kernel: RigKernel, H: int) -> float:
    """The board's tick with this kernel and memory length [s] (kernel.hpp tick_seconds)."""
    if kernel.kind == "soe":
        instructions = TICK_BASE + TICK_PER_TERM * float(kernel.n)
    else:
        instructions = TICK_BASE + TICK_PER_TAP * float(kernel.n if kernel.kind == "taps" else H)
    return instructions * CYCLES_PER_INSTRUCTION / CPU_HZ


#: The largest finite float32 [1]: the board's float build normalises and sums in it.
F32_MAX = 3.4028234663852886e38


def _soe_sums(rates, weights, H: int) -> tuple[float, float]:
    """``(Z, S)``: the normaliser Z = Σ_k w_k G_k and S = Σ_k |w_k| G_k, G_k = Σ_{ℓ<H} r_k^ℓ,
    as kernel.hpp check_kernel computes them (in this order, in double)."""
    Z = S = 0.0
    for r, w in zip(rates, weights, strict=True):
        d = r - 1.0
        if d == -1.0:  # r < 2^-53: log1p(-1) = -inf in C, expm1(-inf)/-1 = 1
            G = 1.0
        else:
            G = float(H) if r == 1.0 else math.expm1(math.log1p(d) * float(H)) / d
        Z += w * G
        S += abs(w) * G
    return Z, S


def check_kernel_value(kind: str, i: int, value: tuple) -> str | None:
    """Why wire value ``i`` of a ``kind`` kernel is not acceptable (the message), or ``None``."""
    if kind == "soe":
        r, w = value
        if not (r > 0.0 and r <= 1.0):
            return f"kernel rate[{i}] must be in (0, 1], got {r:g}"
        if not math.isfinite(w):
            return f"kernel weight[{i}] must be finite, got {w:g}"
    elif kind == "taps":
        (t,) = value
        if not (math.isfinite(t) and t >= 0.0):
            return f"kernel tap[{i}] must be finite and ≥ 0, got {t:g}"
    return None


def check_kernel_size(kind: str, n: int) -> None:
    """K ∈ [1, MAX_SOE] (soe), M ∈ [1, MAX_TAPS] (taps); :class:`ParamError` otherwise."""
    limit = {"soe": MAX_SOE, "taps": MAX_TAPS}.get(kind)
    if limit is not None and not 1 <= n <= limit:
        label = "K" if kind == "soe" else "M"
        raise ParamError("kernel", f"{kind} {label} must be in [1, {limit}], got {n}")


def check_kernel_values(kernel: RigKernel) -> None:
    """The kernel's size and each of its values, as KERNEL checks them on the wire (the n
    limits, then :func:`check_kernel_value` per value): :class:`ParamError` "kernel …"."""
    check_kernel_size(kernel.kind, kernel.n)
    for i, value in enumerate(kernel.values() if kernel.kind != "paper" else ()):
        why = check_kernel_value(kernel.kind, i, value)
        if why:
            raise ParamError("kernel", why[len("kernel "):])


def check_kernel(schema, values, kernel: RigKernel) -> None:
    """The kernel against the set it is applied with (at COMMIT, LOAD and boot, and on the host
    before sending): its size and values (:func:`check_kernel_values`), taps M ≤ H, a
    normalisable kernel whose derived sums are finite (taps: 0 < Σ taps < the float range;
    soe: Σ |w_k| G_k finite, so that Z and every partial sum are, and Z = Σ w_k G_k > 0), and
    the board's cycle (WSPD only: the tick of the cost model within
    TICK_BUDGET × dt). :class:`ParamError` naming the limit."""
    check_kernel_values(kernel)
    v = {p.name: values[i] for i, p in enumerate(schema)}
    if "H" not in v or "dt" not in v:
        return
    H, dt = int(v["H"]), float(v["dt"])
    if kernel.kind == "taps":
        if kernel.n > H:
            raise ParamError("kernel/H", f"taps M = {kernel.n} exceed H = {H}",
                             index_of(schema, "H"))
        total = 0.0
        for t in kernel.taps:
            total += t
        if not total > 0.0:
            raise ParamError("kernel", "taps sum to 0 (no normalisable kernel)")
        if not total < F32_MAX:
            raise ParamError("kernel", "taps sum beyond the float range (Σ taps ≥ 3.4e38: no "
                             "normalisable kernel)")
    if kernel.kind == "soe":
        Z, S = _soe_sums(kernel.rates, kernel.weights, H)
        if not S < math.inf:
            raise ParamError("kernel", "soe weights overflow (Σ |w_k| G_k is not finite: no "
                             "normalisable kernel)")
        if not Z > 0.0:
            raise ParamError("kernel", "soe weights give Z = Σ w_k G_k ≤ 0 (no normalisable "
                             "kernel)")
    wspd = "controller" in v and CONTROLLERS[int(v["controller"])] == "wspd"
    tick = tick_seconds(kernel, H)
    limit = TICK_BUDGET * dt
    if wspd and tick > limit:
        what = kernel.describe() + (f" (H = {H})" if kernel.kind == "paper" else "")
        raise ParamError(
            "kernel/dt",
            f"the WSPD tick with {what} takes {int(tick * 1e6 + 0.5)} µs (cost model, 84 MHz), "
            f"over {int(TICK_BUDGET * 100 + 0.5)} % of dt = "
            f"{int(limit * 1e6 + 0.5)} µs: the board would miss its cycle",
            index_of(schema, "dt"),
        )


class KernelStaging:
    """A kernel being staged in chunks: kind, n and the values received so far (in order)."""

    def __init__(self, kind: str, n: int):
        self.kind, self.n, self.values = kind, n, []

    @property
    def complete(self) -> bool:
        return len(self.values) == self.n

    def kernel(self) -> RigKernel:
        return RigKernel.make(self.kind, self.values)


def kernel_chunks(kernel: RigKernel, max_payload: int) -> list[tuple[int, int]]:
    """``(offset, count)`` of the KERNEL chunks that carry ``kernel`` in payloads of at most
    ``max_payload`` bytes (at most 255 values each)."""
    size = VALUE_SIZES[kernel.kind]
    if size == 0:
        return [(0, 0)]
    per = min(255, (max_payload - 6) // size)
    return [(o, min(per, kernel.n - o)) for o in range(0, kernel.n, per)]
