"""The gains file: JSON schema ``"fpic-gains/1"``, owned by the core; ``fpic tune`` writes it,
the rig export reads it, ``fpic_jax`` validates it (ranges from :data:`fpic_jax.PARAMS`).

Pure stdlib (``json``): the schema is small and fixed, so a hand-written validator gives better
messages (each names the bad field by its dotted path) than a ``jsonschema`` dependency would.

A record is one JSON object. Units: seconds for times, rad for angles and errors, 1/s for
rates; the control signal on ``dc-motor`` is the PWM duty in [-255, 255].

======================  ===========================================================================
field                   meaning
======================  ===========================================================================
``schema``              ``"fpic-gains/1"`` (:data:`GAINS_SCHEMA_VERSION`)
``controller``          kinematic block: ``"pid"``, ``"ws"``, ``"wspd"``, ``"foctc"``
``deformation``         ``"rotation"``, ``"linear"``, ``"none"``
``plant``               ``"dc-motor"``, ``"puma3"`` or a user plant's name (non-empty string)
``loads``               list of load names the gains were tuned on (``["none", "1", "2"]``;
                        ``[]`` for plants without loads)
``dt``                  control period δt [s], > 0
``H``                   memory length [steps], integer ≥ 1 (also ``params.H``, must agree)
``params``              every :class:`fpic_jax.ControlParams` field, a finite number inside its
                        valid interval (``fpic_jax.PARAMS[name].interval_text()``; ``H`` an
                        integer). No other keys.
``sensing``             optional object of :class:`fpic_jax.SensingParams` fields the gains were
                        tuned with, each inside its interval (any subset). The rig export
                        applies those on the rig's table (``f_c``), never the encoder quantum.
``tuned``               names of the ``params`` (or ``sensing`` fields) that were tuned (the
                        others were frozen)
``scenario``            object: ``experiments`` (list of ``"trajectory"`` / ``"setpoints"``),
                        ``T`` (object experiment -> horizon [s] > 0), ``window`` ([t0, t1] [s]
                        of the tracking metrics, either may be null), optional extras
``objective``           object: ``name`` (str), ``terms`` (list of str), ``weights`` (object
                        term -> number), ``aggregation`` (``"mean"``, ``"smooth_max"``,
                        ``"cvar"``, ``"max"``), optional extras
``metrics_before``      object scenario name -> object metric name -> number or null
``metrics_after``       same shape as ``metrics_before`` (same scenario names)
``method``              ``"adam"``, ``"sgd"``, ``"cmaes"``, ``"random"``, ``"grid"``, ``"manual"``
                        or another optimiser name (non-empty string)
``package_version``     fpic-jax version string
``git_commit``          40-hex commit of the code that tuned, or null when unknown
``timestamp``           ISO 8601 UTC time, e.g. ``"2026-12-12T15:40:00Z"``
``notes``               optional free text
======================  ===========================================================================

Metrics are null where they are not finite (strict JSON has no NaN); a ``null`` in ``params`` is
an error. Unknown top-level keys are an error (so a typo does not pass silently); extras go in
``notes`` or inside ``scenario`` / ``objective``.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

from . import _provenance
from ._json import to_json, write_json
from ._provenance import COMMIT_PATTERN, git_commit, utc_timestamp
from ._spec import CONTROLLERS, DEFORMATIONS, EXPERIMENTS, PARAMS

GAINS_SCHEMA_VERSION = "fpic-gains/1"

AGGREGATIONS = ("mean", "smooth_max", "cvar", "max")
REQUIRED = (
    "schema",
    "controller",
    "deformation",
    "plant",
    "loads",
    "dt",
    "H",
    "params",
    "tuned",
    "scenario",
    "objective",
    "metrics_before",
    "metrics_after",
    "method",
    "package_version",
    "git_commit",
    "timestamp",
)
OPTIONAL = ("sensing", "notes")
_TIMESTAMP = re.compile(r"^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d+)?(Z|[+-]\d{2}:\d{2})$")


def _fail(field: str, msg: str):
    raise ValueError(f"gains record: {field} {msg}")


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _check_str(field, x, choices=None):
    if not isinstance(x, str) or not x:
        _fail(field, f"must be a non-empty string; got {x!r}")
    if choices is not None and x not in choices:
        _fail(field, f"must be one of {', '.join(choices)}; got {x!r}")


def _check_str_list(field, x, choices=None, allow_empty=True):
    if not isinstance(x, list) or (not allow_empty and not x):
        what = "a non-empty list" if not allow_empty else "a list"
        _fail(field, f"must be {what} of strings; got {x!r}")
    for i, v in enumerate(x):
        _check_str(f"{field}[{i}]", v, choices)


def _check_positive(field, x):
    if not _is_number(x) or not math.isfinite(x) or x <= 0:
        _fail(field, f"must be a finite number > 0; got {x!r}")


def _check_ranges(field, values, names):
    for name in names:
        v, p = values[name], PARAMS[name]
        if not (_is_number(v) and math.isfinite(v) and p.contains(float(v))):
            what = "an integer" if p.kind == "integer" else "a finite number"
            _fail(f"{field}.{name}", f"must be {what} in {p.interval_text()}; got {v!r}")


def _check_metrics(field, m):
    if not isinstance(m, dict):
        _fail(field, f"must be an object scenario -> {{metric: number}}; got {type(m).__name__}")
    for scen, vals in m.items():
        if not isinstance(vals, dict):
            _fail(f"{field}.{scen}", "must be an object metric -> number or null")
        for k, v in vals.items():
            if v is not None and not (_is_number(v) and math.isfinite(v)):
                _fail(f"{field}.{scen}.{k}", f"must be a finite number or null; got {v!r}")


def validate_gains(record: Mapping[str, Any]) -> None:
    """Check ``record`` against schema ``"fpic-gains/1"``; ``ValueError`` naming the bad field."""
    if not isinstance(record, Mapping):
        raise ValueError(f"gains record must be a JSON object; got {type(record).__name__}")
    for key in REQUIRED:
        if key not in record:
            _fail(key, "is missing")
    extra = sorted(set(record) - set(REQUIRED) - set(OPTIONAL))
    if extra:
        _fail(", ".join(extra), f"unknown field(s); valid: {', '.join(REQUIRED + OPTIONAL)}")
    if record["schema"] != GAINS_SCHEMA_VERSION:
        _fail("schema", f"must be {GAINS_SCHEMA_VERSION!r}; got {record['schema']!r}")
    _check_str("controller", record["controller"], CONTROLLERS)
    _check_str("deformation", record["deformation"], DEFORMATIONS)
    _check_str("plant", record["plant"])
    _check_str_list("loads", record["loads"])
    _check_positive("dt", record["dt"])
    H = record["H"]
    if not _is_number(H) or not math.isfinite(H) or H != int(H) or H < 1:
        _fail("H", f"must be an integer ≥ 1 [steps]; got {H!r}")

    params = record["params"]
    if not isinstance(params, dict):
        _fail("params", "must be an object of ControlParams fields")
    control = PARAMS.names("control")
    for name in control:
        if name not in params:
            _fail(f"params.{name}", "is missing")
    unknown = sorted(set(params) - set(control))
    if unknown:
        _fail(f"params.{unknown[0]}", f"is not a ControlParams field; valid: {', '.join(control)}")
    _check_ranges("params", params, control)
    if params["H"] != H:
        _fail("H", f"({H!r}) must equal params.H ({params['H']!r})")
    sensing = record.get("sensing", {})
    if not isinstance(sensing, dict):
        _fail("sensing", "must be an object of SensingParams fields")
    sensing_names = PARAMS.names("sensing")
    unknown = sorted(set(sensing) - set(sensing_names))
    if unknown:
        valid = ", ".join(sensing_names)
        _fail(f"sensing.{unknown[0]}", f"is not a SensingParams field; valid: {valid}")
    _check_ranges("sensing", sensing, list(sensing))
    _check_str_list("tuned", record["tuned"], control + tuple(sensing))

    scen = record["scenario"]
    if not isinstance(scen, dict):
        _fail("scenario", "must be an object")
    for key in ("experiments", "T", "window"):
        if key not in scen:
            _fail(f"scenario.{key}", "is missing")
    _check_str_list("scenario.experiments", scen["experiments"], EXPERIMENTS, allow_empty=False)
    if not isinstance(scen["T"], dict) or not scen["T"]:
        _fail("scenario.T", "must be a non-empty object experiment -> horizon [s]")
    for k, v in scen["T"].items():
        _check_positive(f"scenario.T.{k}", v)
    w = scen["window"]
    if not (isinstance(w, list) and len(w) == 2):
        _fail("scenario.window", f"must be [t0, t1] [s] (either may be null); got {w!r}")
    for i, b in enumerate(w):
        if b is not None and not (_is_number(b) and math.isfinite(b)):
            _fail(f"scenario.window[{i}]", f"must be a finite number or null; got {b!r}")
    if w[0] is not None and w[1] is not None and w[0] > w[1]:
        _fail("scenario.window", f"t0 must not exceed t1; got {w!r}")

    obj = record["objective"]
    if not isinstance(obj, dict):
        _fail("objective", "must be an object")
    for key in ("name", "terms", "weights", "aggregation"):
        if key not in obj:
            _fail(f"objective.{key}", "is missing")
    _check_str("objective.name", obj["name"])
    _check_str_list("objective.terms", obj["terms"], allow_empty=False)
    if not isinstance(obj["weights"], dict):
        _fail("objective.weights", "must be an object term -> number")
    for k, v in obj["weights"].items():
        if not (_is_number(v) and math.isfinite(v)):
            _fail(f"objective.weights.{k}", f"must be a finite number; got {v!r}")
    _check_str("objective.aggregation", obj["aggregation"], AGGREGATIONS)

    _check_metrics("metrics_before", record["metrics_before"])
    _check_metrics("metrics_after", record["metrics_after"])
    if set(record["metrics_before"]) != set(record["metrics_after"]):
        _fail("metrics_after", "must name the same scenarios as metrics_before")
    _check_str("method", record["method"])
    _check_str("package_version", record["package_version"])
    gc = record["git_commit"]
    if gc is not None and not (isinstance(gc, str) and COMMIT_PATTERN.match(gc)):
        _fail("git_commit", f"must be a 40-hex commit or null; got {gc!r}")
    ts = record["timestamp"]
    if not (isinstance(ts, str) and _TIMESTAMP.match(ts)):
        _fail("timestamp", f"must be an ISO 8601 time such as 2026-12-12T15:40:00Z; got {ts!r}")
    if "notes" in record and not isinstance(record["notes"], str):
        _fail("notes", "must be a string")


def make_gains_record(
    *,
    controller: str,
    deformation: str,
    plant: str,
    dt: float,
    params: Mapping[str, Any],
    tuned: Sequence[str],
    scenario: Mapping[str, Any],
    objective: Mapping[str, Any],
    metrics_before: Mapping[str, Mapping[str, Any]],
    metrics_after: Mapping[str, Mapping[str, Any]],
    method: str,
    loads: Sequence[str] = (),
    package_version: str | None = None,
    git_commit_sha: str | None | bool = True,
    timestamp: str | None = None,
    notes: str | None = None,
    sensing: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Build and validate a ``"fpic-gains/1"`` record.

    ``params`` is a :class:`fpic_jax.ControlParams` or a mapping of all its fields (numbers,
    0-d arrays). ``H`` is taken from ``params.H`` (rounded; it must be integer-valued).
    ``sensing`` (a :class:`fpic_jax.SensingParams` or a mapping of some of its fields) is
    stored when given. ``git_commit_sha=True`` looks the commit up with git (None if that fails);
    pass a string or None to set it. ``package_version``/``timestamp`` default to the installed
    version and now.
    Raises ``ValueError`` naming the bad field.
    """
    p = to_json(params)
    if not isinstance(p, dict):
        raise ValueError("gains record: params must be a ControlParams or a mapping")
    H = p.get("H")
    if _is_number(H) and math.isfinite(H) and H == round(H):
        p["H"] = int(round(H))
        H = p["H"]
    record: dict[str, Any] = {
        "schema": GAINS_SCHEMA_VERSION,
        "controller": controller,
        "deformation": deformation,
        "plant": plant,
        "loads": [str(x) for x in loads],
        "dt": to_json(dt),
        "H": H,
        "params": p,
        "tuned": list(tuned),
        "scenario": to_json(scenario),
        "objective": to_json(objective),
        "metrics_before": to_json(metrics_before),
        "metrics_after": to_json(metrics_after),
        "method": method,
        "package_version": package_version or _provenance.package_version(),
        "git_commit": git_commit() if git_commit_sha is True else (git_commit_sha or None),
        "timestamp": timestamp or utc_timestamp(),
    }
    if sensing is not None:
        record["sensing"] = to_json(sensing)
    if notes is not None:
        record["notes"] = notes
    validate_gains(record)
    return record


def save_gains(path: str, record: Mapping[str, Any]) -> None:
    """Validate ``record`` and write it to ``path`` as indented strict JSON (no NaN),
    atomically."""
    validate_gains(record)
    write_json(path, record)


def load_gains(path: str) -> dict[str, Any]:
    """Read a gains file and validate it (``ValueError`` naming the bad field)."""
    with open(path, encoding="utf-8") as f:
        try:
            record = json.load(f)
        except json.JSONDecodeError as exc:
            raise ValueError(f"gains file {path}: not valid JSON ({exc})") from None
    validate_gains(record)
    return record


def control_params_from_gains(record: Mapping[str, Any]):
    """The record's ``params`` as a :class:`fpic_jax.ControlParams` (floats; H as a float)."""
    from ._params import ControlParams

    validate_gains(record)
    return ControlParams(**{k: float(v) for k, v in record["params"].items()})
