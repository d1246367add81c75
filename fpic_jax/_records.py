"""The field checks of the shared layer's record files: the gains file (fpic-gains/1,
:mod:`fpic_jax._gains`), the model file (fpic-model/1, :mod:`fpic_jax._model_file`) and the
experiment log (:mod:`fpic_jax._log_file`).

Each format makes one :class:`Fields` with its message form and error type; every failed check
raises that error with the message naming the field (``"gains record: dt must be a finite
number > 0; got 0.0"``, ``"model file: params.J must be finite; got nan"``, ``"log run.csv: too
short: ..."``). Stdlib only.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from typing import Any, NoReturn

from ._provenance import COMMIT_PATTERN

__all__ = ["HEX64_PATTERN", "TIMESTAMP_PATTERN", "Fields", "finite", "is_number", "shown"]

#: An ISO 8601 time with seconds and a zone: ``2026-12-12T15:40:00Z`` (fractions, ``+01:00``).
TIMESTAMP_PATTERN = re.compile(r"^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d+)?(Z|[+-]\d{2}:\d{2})$")
#: A SHA-256 digest in lower-case hex.
HEX64_PATTERN = re.compile(r"^[0-9a-f]{64}$")


def is_number(x) -> bool:
    """An int or float, not a bool."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def finite(x) -> float | None:
    """``x`` as a finite float, or None (not a number, NaN, inf, or too large for a float)."""
    if not is_number(x):
        return None
    try:
        v = float(x)
    except OverflowError:
        return None
    return v if math.isfinite(v) else None


def shown(x) -> str:
    """``x`` for a message (a 400-digit integer cut short)."""
    text = repr(x)
    return text if len(text) <= 40 else f"{text[:20]}...({len(text)} characters)"


class Fields:
    """The checks of one format's fields; a failed one raises ``error(template.format(field=...,
    msg=...))``.

    ``template``: the format's message, e.g. ``"gains record: {field} {msg}"``.
    """

    def __init__(self, template: str, error: type[Exception] = ValueError):
        self.template = template
        self.error = error

    def fail(self, field: str, msg: str) -> NoReturn:
        raise self.error(self.template.format(field=field, msg=msg))

    def text(self, field: str, x, choices=None) -> str:
        """A non-empty string (one of ``choices`` when given)."""
        if not isinstance(x, str) or not x:
            self.fail(field, f"must be a non-empty string; got {shown(x)}")
        if choices is not None and x not in choices:
            self.fail(field, f"must be one of {', '.join(choices)}; got {x!r}")
        return x

    def texts(self, field: str, x, choices=None, allow_empty: bool = True) -> list[str]:
        """A list of non-empty strings (each one of ``choices`` when given)."""
        if not isinstance(x, list) or (not allow_empty and not x):
            what = "a non-empty list" if not allow_empty else "a list"
            self.fail(field, f"must be {what} of strings; got {shown(x)}")
        for i, v in enumerate(x):
            self.text(f"{field}[{i}]", v, choices)
        return list(x)

    def names(self, field: str, x) -> list[str]:
        """A list of distinct names (non-empty strings)."""
        if not isinstance(x, list) or not all(isinstance(n, str) and n for n in x):
            self.fail(field, f"must be a list of names; got {x!r}")
        if len(set(x)) != len(x):
            self.fail(field, "names a parameter twice")
        return list(x)

    def number(self, field: str, x, *, null: bool = False) -> float | None:
        """A finite number (or None with ``null``), each failure said apart."""
        if x is None and null:
            return None
        if not is_number(x):
            self.fail(field, f"must be a number; got {x!r}")
        try:
            v = float(x)
        except OverflowError:
            self.fail(field, "is too large for a float")
        if not math.isfinite(v):
            self.fail(field, f"must be finite; got {x!r}")
        return v

    def positive(self, field: str, x) -> float:
        """A finite number > 0."""
        v = finite(x)
        if v is None or v <= 0:
            self.fail(field, f"must be a finite number > 0; got {shown(x)}")
        return v

    def numbers(self, field: str, x, ok: Callable[[float], bool], what: str) -> list[float]:
        """A non-empty list of finite numbers, each passing ``ok`` (``what`` says how)."""
        if not isinstance(x, list) or not x:
            self.fail(field, f"must be a non-empty list of numbers; got {shown(x)}")
        out = []
        for i, v in enumerate(x):
            f = finite(v)
            if f is None or not ok(f):
                self.fail(f"{field}[{i}]", f"must be {what}; got {shown(v)}")
            out.append(f)
        return out

    def metrics(self, field: str, x) -> None:
        """An object metric name -> number or null."""
        if not isinstance(x, Mapping):
            self.fail(field, "must be an object metric -> number or null")
        for k, v in x.items():
            if v is not None and finite(v) is None:
                self.fail(f"{field}.{k}", f"must be a finite number or null; got {shown(v)}")

    def provenance(self, record: Mapping[str, Any]) -> None:
        """Where a record came from, each field when present: ``git_commit`` (40 hex or null),
        ``timestamp`` (ISO 8601), ``notes`` (text)."""
        gc = record.get("git_commit")
        if gc is not None and not (isinstance(gc, str) and COMMIT_PATTERN.match(gc)):
            self.fail("git_commit", f"must be a 40-hex commit or null; got {shown(gc)}")
        ts = record.get("timestamp")
        if "timestamp" in record and not (isinstance(ts, str) and TIMESTAMP_PATTERN.match(ts)):
            self.fail("timestamp", f"must be an ISO 8601 time such as 2026-12-12T15:40:00Z; got "
                                   f"{shown(ts)}")
        if "notes" in record and not isinstance(record["notes"], str):
            self.fail("notes", "must be a string")
