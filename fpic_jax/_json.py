"""Plain JSON data from the project's results (numbers, arrays, NamedTuples, mappings)."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["to_json", "write_json"]


def to_json(obj: Any) -> Any:
    """Plain JSON data from numbers, arrays, NamedTuples, mappings and sequences.

    NaN and ±inf become ``null`` (strict JSON has no such numbers); other objects their
    ``str``.
    """
    if obj is None or isinstance(obj, (str, bool)):
        return obj
    if isinstance(obj, Mapping):
        return {str(k): to_json(v) for k, v in obj.items()}
    if hasattr(obj, "_asdict"):
        return {k: to_json(v) for k, v in obj._asdict().items()}
    if isinstance(obj, (list, tuple)):
        return [to_json(v) for v in obj]
    arr = np.asarray(obj)
    if arr.dtype.kind in "iub":
        return arr.tolist()
    if arr.dtype.kind == "f":
        if arr.ndim == 0:
            x = float(arr)
            return x if math.isfinite(x) else None
        return [to_json(v) for v in arr]
    return str(obj)


def write_json(path: str, data: Any) -> None:
    """Write ``to_json(data)`` to ``path`` as indented strict JSON, atomically (a temporary
    file in the same folder, then a rename: never a half-written file)."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(to_json(data), f, indent=2, allow_nan=False)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
