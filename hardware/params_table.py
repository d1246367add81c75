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
#: Control periods the board's timer supports [s] (the paper: 1.5 ms PID, 4 ms WSPD).
DT_CHOICES = fj.PARAMS["dt"].rig_choices

KINDS = ("float", "int", "enum", "choice")


class Param(NamedTuple):
    """One entry of the table. ``choices``: names (enum) or allowed values (choice)."""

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


def rig_param(p: fj.Param) -> Param:
    """The table entry of the registry's parameter ``p`` (as the rig states it)."""
    default = float(p.default_for("dc-motor"))
    unit = p.rig_unit or p.unit
    if p.rig_choices:
        choices = tuple(p.rig_choices)
        return Param(
            p.name, "choice", unit, min(choices), True, max(choices), True, default, choices
        )
    hi, hi_inc = (p.hi, p.hi_inc) if p.rig_hi is None else (p.rig_hi, True)
    return Param(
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


def default_schema() -> tuple[Param, ...]:
    """The table of firmware 1.0 (order = parameter index on the wire)."""
    return tuple(rig_param(p) for p in fj.PARAMS.rig_table())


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


def decode_schema(data: bytes) -> tuple[Param, ...]:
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
                Param(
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
    """8-byte digest (SHA-256 prefix) of the schema's wire encoding."""
    return hashlib.sha256(encode_schema(schema)).digest()[:8]


def values_hash(schema, values) -> bytes:
    """8-byte digest of a value set (with the schema hash, so tables of two schemas differ)."""
    packed = struct.pack(f"<{len(values)}d", *values)
    return hashlib.sha256(schema_hash(schema) + packed).digest()[:8]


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


def check_all(schema, values) -> None:
    """Every value and the cross-checks; :class:`ParamError` on the first problem."""
    for i, (p, x) in enumerate(zip(schema, values, strict=True)):
        reason = p.check(x)
        if reason:
            raise ParamError(p.name, reason, i)
    cross_check(schema, values)


class ParamTable:
    """Applied and staged values. SET writes the staging copy; COMMIT swaps it in atomically."""

    def __init__(self, schema=SCHEMA, values=None):
        self.schema = tuple(schema)
        self.applied = (
            tuple(float(p.default) for p in self.schema) if values is None else tuple(values)
        )
        check_all(self.schema, self.applied)
        self.staged = list(self.applied)

    def stage(self, index: int, value: float) -> None:
        if not 0 <= index < len(self.schema):
            raise ParamError(f"#{index}", f"is not a parameter (the table has {len(self.schema)})")
        p = self.schema[index]
        reason = p.check(value)
        if reason:
            raise ParamError(p.name, reason, index)
        self.staged[index] = float(value)

    def discard(self) -> None:
        """Drop staged changes (a new session starts from the applied set)."""
        self.staged = list(self.applied)

    def commit(self) -> None:
        """Apply the staged set as a whole, or nothing (cross-checks first)."""
        cross_check(self.schema, self.staged)
        self.applied = tuple(self.staged)

    def replace(self, values) -> None:
        """Apply a complete set (LOAD), validated like a commit."""
        values = tuple(float(x) for x in values)
        check_all(self.schema, values)
        self.applied = values
        self.staged = list(values)

    def as_dict(self) -> dict[str, float]:
        return {p.name: v for p, v in zip(self.schema, self.applied, strict=True)}

    def hash(self) -> bytes:
        return values_hash(self.schema, self.applied)
