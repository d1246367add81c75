"""Command-line options shared by every ``fpic`` command, derived from the registry.

``--set KEY=VALUE`` accepts the registry's parameters that a plant's scenario uses: the
controller's, the sensing's (of that plant's sensing), the plant's physical constants and the
loop keys (δt, horizon, ...). ``--window T0:T1`` selects a metrics window. Pure Python: no JAX
is imported, so ``--help`` stays fast.
"""

from __future__ import annotations

import math
import unicodedata
from typing import Any

from ._spec import PARAMS, PLANT_SENSING, PLANTS, Param

__all__ = ["MAX_SEED", "PROG", "parse_sets", "parse_window", "set_keys", "set_keys_help"]

#: The console script's name.
PROG = "fpic"
#: The largest seed of ``jax.random.key`` (a signed 64-bit integer), for every ``--seed``.
MAX_SEED = 2**63 - 1


def _applies(p: Param, plant: str) -> bool:
    """Whether ``--set p.name`` means something on ``plant``'s scenario."""
    if p.group == "control":
        return True
    if p.group == "sensing":
        # sigma has its own option (--noise-sigma): on the arm it also switches the sensing.
        return p.name != "sigma" and any(s in p.parts for s in PLANT_SENSING[plant])
    if p.group in ("plant", "loop"):
        return not p.parts or plant in p.parts
    return False


def set_keys(plant: str | None = None) -> tuple[str, ...]:
    """Every key ``--set`` accepts (on ``plant``; on any paper plant by default)."""
    plants = PLANTS if plant is None else (plant,)
    return tuple(n for n, p in PARAMS.items() if any(_applies(p, pl) for pl in plants))


def _parse_number(p: Param, text: str):
    if p.group == "loop" and p.kind == "enum":  # a static choice by name (kernel=soe)
        if text not in p.choices:
            raise ValueError(f"--set {p.name}={text}: must be one of {', '.join(p.choices)}")
        return text
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"--set {p.name}={text}: {text!r} is not a number") from None
    if p.group == "loop" and p.kind == "integer":
        if not value.is_integer():
            raise ValueError(f"--set {p.name}={text}: {p.name} must be an integer")
        return int(value)
    return value


def parse_sets(items: list[str], plant: str) -> dict[str, Any]:
    """``["KEY=VALUE", ...]`` -> ``{key: number}`` for ``plant``'s scenario; ``ValueError``
    naming the valid keys (the values' ranges are checked when the scenario is validated)."""
    valid = set_keys(plant)
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key, text = key.strip(), text.strip()
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE; got {item!r}")
        if key not in valid:
            if key in PARAMS and key in set_keys():
                p = PARAMS[key]
                where = p.parts or PLANTS
                raise ValueError(f"--set {key}: not used on {plant} (it applies to "
                                 f"{', '.join(where)})")
            hint = " (use --noise-sigma for sigma)" if key == "sigma" else ""
            raise ValueError(f"unknown --set key {key!r}{hint}; valid keys on {plant}: "
                             f"{', '.join(valid)}")
        if not text:
            raise ValueError(f"--set {key}=: missing value")
        out[key] = _parse_number(PARAMS[key], text)
    return out


def parse_window(text: str | None) -> tuple[float | None, float | None] | None:
    """``"T0:T1"`` (either side may be empty) -> ``(t0, t1)``; ``None`` -> ``None``."""
    if text is None:
        return None
    lo, sep, hi = text.partition(":")
    if not sep:
        raise ValueError(f"--window expects T0:T1 (seconds); got {text!r}")
    bounds = []
    for part in (lo, hi):
        part = part.strip()
        if not part:
            bounds.append(None)
            continue
        try:
            v = float(part)
        except ValueError:
            raise ValueError(f"--window {text}: {part!r} is not a number") from None
        if math.isnan(v):
            raise ValueError(f"--window {text}: bounds must not be NaN")
        bounds.append(v)
    if bounds[0] is not None and bounds[1] is not None and bounds[0] > bounds[1]:
        raise ValueError(f"--window {text}: T0 must not exceed T1")
    return bounds[0], bounds[1]


def _fmt(x) -> str:
    return format(float(x), "g") if x is not None else "-"


def _default_text(p: Param, plant: str) -> str:
    """The default of ``p`` on ``plant``: ``"25 (pid: 15)"``, ``"trajectory 45; setpoints 15"``."""
    if not _applies(p, plant):
        return "-"
    if p.name in ("h_max", "taps_M"):
        return "H"
    if p.kind == "enum" and p.group == "loop":
        return p.choices[int(p.default)]
    variants = {k.split("/", 1)[1]: v for k, v in p.defaults.items() if k.startswith(plant + "/")}
    base = p.defaults.get(plant, p.default)
    if base is None:
        return "; ".join(f"{k} {_fmt(v)}" for k, v in variants.items()) or "-"
    extra = "".join(f" ({k}: {_fmt(v)})" for k, v in variants.items())
    return _fmt(base) + extra


def _width(text: str) -> int:
    """Display width (combining marks, as in q̈, take no column)."""
    return sum(not unicodedata.combining(ch) for ch in text)


def set_key_rows() -> list[tuple[str, ...]]:
    """(key, meaning, unit, valid, puma3 default, dc-motor default) of every ``--set`` key."""
    rows = []
    for name in set_keys():
        p = PARAMS[name]
        meaning = p.meaning + (f" {p.symbol}" if p.symbol not in ("", p.name) else "")
        rows.append((name, meaning, p.unit, p.interval_text(),
                     *(_default_text(p, plant) for plant in PLANTS)))
    return rows


def set_keys_help() -> str:
    """The ``--set`` keys as an aligned table (for a command's ``--help`` epilog)."""
    header = ("key", "meaning", "unit", "valid", *PLANTS)
    rows = [header] + set_key_rows()
    widths = [max(_width(r[j]) for r in rows) for j in range(len(header))]
    lines = [
        "  ".join(c + " " * (w - _width(c)) for c, w in zip(r, widths, strict=True)).rstrip()
        for r in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join("  " + line for line in lines)
