"""Compact the tuning result records kept in ``docs/tuning_results/`` (issue 20, item 7).

A record written by ``bench/bench_tuning.py`` holds every step of every run's history (up to
thousands of points per run), which made the committed records 15 MB of JSON. The documents
cite their summaries, so a committed record keeps:

* every summary, metric and setting, each number rounded to ``--digits`` significant digits
  (6: far below the differences the documents discuss);
* each ``history`` (one list per quantity, all of one length) downsampled to at most
  ``--points`` points (200), evenly spaced, the first, the last and the lowest loss among them;
* the parameter values exactly (keys ``values``, ``tuned``, ``exported``, ``params``), so that
  ``bench_tuning.py heldout`` re-evaluates a run as it was.

Gains files (``"schema": "fpic-gains/1"``) are left as they are: they are inputs to
``fpic rig export``. Compacting is idempotent; a record it changed says so
(``"compacted": {...}``).

    python bench/compact_records.py [PATH ...]      # default: docs/tuning_results/*.json
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import sys

from fpic_jax.files import atomic_open

#: Keys whose numbers are kept exactly (a run's parameters: re-evaluated by ``heldout``).
EXACT_KEYS = ("values", "tuned", "exported", "params")
POINTS = 200
DIGITS = 6
DEFAULT_GLOB = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "docs",
                            "tuning_results", "*.json")


def _round(x: float, digits: int) -> float:
    return float(f"{x:.{digits}g}") if math.isfinite(x) else x


def _indices(n: int, points: int, loss=None) -> list[int]:
    """At most ``points`` indices of ``n``: evenly spaced, with 0, n - 1 and the lowest loss."""
    if n <= points:
        return list(range(n))
    keep = {round(k * (n - 1) / (points - 2)) for k in range(points - 1)}
    if loss is not None:
        finite = [(v, i) for i, v in enumerate(loss) if isinstance(v, (int, float))]
        if finite:
            keep.add(min(finite)[1])
    return sorted(keep)


def _history(h: dict, points: int) -> dict:
    lengths = {len(v) for v in h.values() if isinstance(v, list)}
    if len(lengths) != 1 or not all(isinstance(v, list) for v in h.values()):
        return h  # not one list per quantity: left whole
    idx = _indices(lengths.pop(), points, h.get("loss"))
    return {k: [v[i] for i in idx] for k, v in h.items()}


def compact(obj, *, points: int = POINTS, digits: int = DIGITS, _exact: bool = False):
    """``obj`` (a record's JSON data) with its histories downsampled and its numbers rounded
    (see the module's docstring)."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if k == "history" and isinstance(v, dict):
                v = _history(v, points)
            out[k] = compact(v, points=points, digits=digits, _exact=_exact or k in EXACT_KEYS)
        return out
    if isinstance(obj, list):
        return [compact(v, points=points, digits=digits, _exact=_exact) for v in obj]
    if isinstance(obj, float) and not _exact:
        return _round(obj, digits)
    return obj


def compact_file(path: str, *, points: int = POINTS, digits: int = DIGITS) -> tuple[int, int]:
    """Compact the record in ``path`` in place (atomically); returns its sizes before, after."""
    before = os.path.getsize(path)
    with open(path, encoding="utf-8") as f:
        record = json.load(f)
    if isinstance(record, dict) and str(record.get("schema", "")).startswith("fpic-"):
        return before, before  # a gains or model file: an input, kept as it is
    data = compact(record, points=points, digits=digits)
    if data == record:
        return before, before  # already compact
    if isinstance(data, dict):
        data["compacted"] = {"by": "bench/compact_records.py", "history_points": points,
                             "digits": digits, "exact": list(EXACT_KEYS)}
    with atomic_open(path, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=1)  # as bench_tuning writes them (a few hold Infinity)
        f.write("\n")
    return before, os.path.getsize(path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("paths", nargs="*", help="records (default: docs/tuning_results/*.json)")
    p.add_argument("--points", type=int, default=POINTS, help="history points kept (200)")
    p.add_argument("--digits", type=int, default=DIGITS, help="significant digits (6)")
    args = p.parse_args(argv)
    if args.points < 3 or args.digits < 1:
        p.error("--points must be ≥ 3 and --digits ≥ 1")
    paths = args.paths or sorted(glob.glob(os.path.normpath(DEFAULT_GLOB)))
    total = [0, 0]
    for path in paths:
        before, after = compact_file(path, points=args.points, digits=args.digits)
        total[0] += before
        total[1] += after
        print(f"{path}: {before} -> {after} bytes")
    print(f"{len(paths)} records: {total[0]} -> {total[1]} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
