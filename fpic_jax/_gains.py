"""The gains file: JSON schema ``"fpic-gains/1"``, owned by the core; ``fpic tune`` writes it,
the rig export reads it, ``fpic_jax`` validates it (ranges from :data:`fpic_jax.PARAMS`).

Pure stdlib (``json``): the schema is small and fixed, so a hand-written validator gives better
messages (each names the bad field by its dotted path) than a ``jsonschema`` dependency would.

A record is one JSON object. Units: seconds for times, rad for angles and errors, 1/s for
rates; the control signal on ``dc-motor`` is the PWM duty in [-255, 255].

Only ``controller`` and ``params`` are required, so that gains can be written by hand
(``{"controller": "wspd", "params": {"Lambda": 30}}``). A field left out takes the default in
the third column: the structural ones from the scenario (:data:`fpic_jax.PARAMS`' defaults of
``plant`` and ``controller``); the provenance ones (``tuned`` and below) stay absent.
:func:`load_gains` returns the record with the structural defaults filled in, so a reader always
finds every structural field. ``fpic tune`` writes every field.

======================  ===============================================  ======================
field                   meaning                                          when left out
======================  ===============================================  ======================
``schema``              ``"fpic-gains/1"`` (:data:`GAINS_SCHEMA_VERSION`)  that
``controller``          kinematic block: ``"pid"``, ``"ws"``, ``"wspd"``,  required
                        ``"foctc"``
``deformation``         ``"rotation"``, ``"linear"``, ``"none"``          the registry's
                                                                         (``"rotation"``)
``plant``               ``"dc-motor"``, ``"puma3"`` or a user plant's     ``"dc-motor"``
                        name (non-empty string)
``loads``               load names the gains were tuned on (``["none",    ``[]``
                        "1", "2"]``; ``[]`` for plants without loads)
``dt``                  control period δt [s], > 0                       the scenario's (4 ms;
                                                                         1.5 ms for pid on the
                                                                         rig); required for a
                                                                         user plant
``H``                   memory length [steps], integer ≥ 1 (also         ``params.H``
                        ``params.H``, must agree)
``params``              :class:`fpic_jax.ControlParams` fields, each a    required; a missing
                        finite number inside its valid interval          field takes the
                        (``fpic_jax.PARAMS[name].interval_text()``;      scenario's default
                        ``H`` an integer). No other keys.                (``PARAMS.defaults``)
``sensing``             object of :class:`fpic_jax.SensingParams`         absent
                        fields the gains were tuned with, each inside
                        its interval (any subset). The rig export
                        applies those on the rig's table (``f_c``),
                        never the encoder quantum.
``kernel``              the weighted sum's kernel on the rig (issue 12):  the paper's
                        ``{"kind": "paper"}`` (Eq. 34 of p, ε, H);        (``paper``)
                        ``{"kind": "soe", "rates": [r_k ∈ (0, 1]],
                        "weights": [w_k finite]}`` (C_ℓ ∝ Σ w_k r_k^ℓ,
                        ℓ < H) or ``{"kind": "soe", "K": K}`` (the
                        host fits K terms to p, ε, H at export);
                        ``{"kind": "taps", "taps": [C_ℓ ≥ 0]}`` (at most
                        H, not all 0; normalised where applied)
``tuned``               names of the ``params`` (or ``sensing`` fields)  absent
                        that were tuned (the others were frozen)
``scenario``            object: ``experiments`` (list of                  absent
                        ``"trajectory"`` / ``"setpoints"``), ``T``
                        (object experiment -> horizon [s] > 0),
                        ``window`` ([t0, t1] [s] of the tracking
                        metrics, either may be null), optional extras
``objective``           object: ``name`` (str), ``terms`` (list of        absent
                        str), ``weights`` (object term -> number),
                        ``aggregation`` (``"mean"``, ``"smooth_max"``,
                        ``"cvar"``, ``"max"``), optional extras
``metrics_before``      object scenario name -> object metric name ->     absent
                        number or null
``metrics_after``       same shape as ``metrics_before`` (same scenario   absent
                        names when both are given)
``method``              ``"adam"``, ``"sgd"``, ``"cmaes"``, ``"random"``,  absent
                        ``"grid"``, ``"manual"`` or another optimiser
                        name (non-empty string)
``package_version``     fpic-jax version string                          absent
``git_commit``          40-hex commit of the code that tuned, or null    absent
``timestamp``           ISO 8601 UTC time, e.g. ``"2026-12-12T15:40:00Z"``  absent
``notes``               free text                                        absent
``partial``, ``step``    a tuning stopped early: true, and the step reached absent
======================  ===============================================  ======================

Metrics are null where they are not finite (strict JSON has no NaN); a ``null`` in ``params`` is
an error, and so is a number too large for a float (``1e400``, a 400-digit integer). Unknown
top-level keys are an error (so a typo does not pass silently); extras go in ``notes`` or inside
``scenario`` / ``objective``. A file whose object names a key twice is an error naming the key
(JSON readers would otherwise keep the last one silently), and so is one nested too deeply.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from . import _provenance
from ._json import read_json, to_json, write_json
from ._provenance import git_commit, utc_timestamp
from ._records import Fields, finite, is_number, shown
from ._spec import (  # GAINS_KERNEL_KINDS: the optional kernel field's (absent: "paper")
    AGGREGATIONS,
    CONTROLLERS,
    DEFORMATIONS,
    EXPERIMENTS,
    GAINS_KERNEL_KINDS,
    PARAMS,
    PLANT_JOINTS,
)

GAINS_SCHEMA_VERSION = "fpic-gains/1"

REQUIRED = ("controller", "params")
#: Structural fields a record may leave out: defaulted from the scenario.
STRUCTURAL = ("schema", "deformation", "plant", "loads", "dt", "H")
#: A tuning stopped early (Ctrl-C) writes its best so far with ``partial: true`` and the step.
PARTIAL = ("partial", "step")
#: Where the gains came from: optional, validated when present.
PROVENANCE = ("tuned", "scenario", "objective", "metrics_before", "metrics_after", "method",
              "package_version", "git_commit", "timestamp")
OPTIONAL = STRUCTURAL + ("sensing", "kernel") + PROVENANCE + ("notes",) + PARTIAL
_KERNEL_KEYS = {"paper": ("kind",), "soe": ("kind", "K", "rates", "weights"),
                "taps": ("kind", "taps")}
#: The plant a record without ``plant`` is for: the rig.
DEFAULT_PLANT = "dc-motor"
_F = Fields("gains record: {field} {msg}")


def _check_ranges(field, values, names):
    for name in names:
        x, p = values[name], PARAMS[name]
        if p.per_joint and isinstance(x, list) and x:  # one value per joint
            for j, xj in enumerate(x):
                v = finite(xj)
                if v is None or not p.contains(v):
                    _F.fail(f"{field}.{name}[{j}]", f"must be a finite number in "
                                                    f"{p.interval_text()}; got {shown(xj)}")
            continue
        v = finite(x)
        if v is None or not p.contains(v):
            what = "an integer" if p.kind == "integer" else "a finite number"
            _F.fail(f"{field}.{name}",
                    f"must be {what} in {p.interval_text()}; got {shown(values[name])}")


def _check_memory_length(field, H):
    v = finite(H)
    if v is None or v != int(v) or v < 1:
        _F.fail(field, f"must be an integer ≥ 1 [steps]; got {shown(H)}")


def _check_metrics(field, m):
    if not isinstance(m, dict):
        _F.fail(field, f"must be an object scenario -> {{metric: number}}; got {type(m).__name__}")
    for scen, vals in m.items():
        _F.metrics(f"{field}.{scen}", vals)


def _check_kernel(k, H: int) -> None:
    """The optional ``kernel`` field (see the module's table); ``H``: the record's."""
    if not isinstance(k, dict):
        _F.fail("kernel", f"must be an object with a kind ({', '.join(GAINS_KERNEL_KINDS)})")
    kind = k.get("kind")
    if kind not in GAINS_KERNEL_KINDS:
        _F.fail("kernel.kind", f"must be one of {', '.join(GAINS_KERNEL_KINDS)}; got {shown(kind)}")
    unknown = sorted(set(k) - set(_KERNEL_KEYS[kind]))
    if unknown:
        _F.fail(f"kernel.{unknown[0]}", f"is not a field of a {kind} kernel; valid: "
                                        f"{', '.join(_KERNEL_KEYS[kind])}")
    if kind == "soe":
        if "K" in k:
            if "rates" in k or "weights" in k:
                _F.fail("kernel.K", "and rates/weights exclude each other (K: the host fits them)")
            K = k["K"]
            if not (is_number(K) and K == int(K) and 1 <= K <= 1024):
                _F.fail("kernel.K", f"must be an integer in [1, 1024]; got {shown(K)}")
            return
        for name in ("rates", "weights"):
            if name not in k:
                _F.fail(f"kernel.{name}", "is missing (or give K)")
        _F.numbers("kernel.rates", k["rates"], lambda r: 0.0 < r <= 1.0,
                   "a number in (0, 1]")
        _F.numbers("kernel.weights", k["weights"], lambda w: True, "a finite number")
        if len(k["rates"]) != len(k["weights"]):
            _F.fail("kernel.weights", f"must have one weight per rate ({len(k['rates'])}); got "
                                      f"{len(k['weights'])}")
    elif kind == "taps":
        if "taps" not in k:
            _F.fail("kernel.taps", "is missing")
        _F.numbers("kernel.taps", k["taps"], lambda t: t >= 0.0, "a finite number ≥ 0")
        if len(k["taps"]) > H:
            _F.fail("kernel.taps", f"has {len(k['taps'])} taps, more than H = {H}")
        if not sum(float(t) for t in k["taps"]) > 0.0:
            _F.fail("kernel.taps", "must not all be 0")


def _check_fields(record) -> None:
    if not isinstance(record, Mapping):
        raise ValueError(f"gains record must be a JSON object; got {type(record).__name__}")
    for key in REQUIRED:
        if key not in record:
            _F.fail(key, "is missing")
    extra = sorted(set(record) - set(REQUIRED) - set(OPTIONAL))
    if extra:
        _F.fail(", ".join(extra), f"unknown field(s); valid: {', '.join(REQUIRED + OPTIONAL)}")


def _check_known(field: str, values, group: str, what: str) -> None:
    """``values`` must be an object of the registry's ``group`` fields, each inside its
    interval."""
    if not isinstance(values, dict):
        _F.fail(field, f"must be an object of {what} fields")
    names = PARAMS.names(group)
    unknown = sorted(set(values) - set(names))
    if unknown:
        _F.fail(f"{field}.{unknown[0]}", f"is not a {what} field; valid: {', '.join(names)}")
    _check_ranges(field, values, list(values))


def _complete_params(record, plant: str, controller: str) -> dict[str, Any]:
    """``params`` with the scenario's defaults for the fields left out, each range-checked."""
    params = record["params"]
    _check_known("params", params, "control", "ControlParams")
    full = {**PARAMS.defaults("control", plant, variant=controller), **params}
    H = record.get("H", full["H"])
    _check_memory_length("H", H)
    if full["H"] != H:
        _F.fail("H", f"({shown(H)}) must equal params.H ({shown(full['H'])})")
    full["H"] = int(H)
    return full


def _complete_dt(record, plant: str, controller: str) -> float:
    if "dt" not in record:
        dt = PARAMS["dt"].default_for(plant, controller)
        if dt is None:
            _F.fail("dt", f"is missing (no default control period for plant {plant!r})")
        return dt
    _F.positive("dt", record["dt"])
    return record["dt"]


def complete_gains(record: Mapping[str, Any]) -> dict[str, Any]:
    """Validate ``record`` (schema ``"fpic-gains/1"``) and return a copy with every structural
    field present: the ones left out from the scenario's defaults (see the module's table).
    ``ValueError`` naming the bad field."""
    _check_fields(record)
    if record.get("schema", GAINS_SCHEMA_VERSION) != GAINS_SCHEMA_VERSION:
        _F.fail("schema", f"must be {GAINS_SCHEMA_VERSION!r}; got {shown(record['schema'])}")
    _F.text("controller", record["controller"], CONTROLLERS)
    plant = record.get("plant", DEFAULT_PLANT)
    _F.text("plant", plant)
    default = PARAMS["deformation"]
    deformation = record.get("deformation", default.choices[int(default.default_for(plant))])
    _F.text("deformation", deformation, DEFORMATIONS)
    loads = record.get("loads", [])
    _F.texts("loads", loads)
    controller = record["controller"]
    out = dict(record)
    out.update(schema=GAINS_SCHEMA_VERSION, deformation=deformation, plant=plant, loads=loads,
               dt=_complete_dt(record, plant, controller),
               params=_complete_params(record, plant, controller))
    if "kernel" in record:  # absent: the paper kernel (records before issue 12)
        _check_kernel(record["kernel"], out["params"]["H"])
    out["H"] = out["params"]["H"]
    sensing = record.get("sensing", {})
    _check_known("sensing", sensing, "sensing", "SensingParams")
    per_joint = tuple(p.name for p in PARAMS.group("control") if p.per_joint)
    n = PLANT_JOINTS.get(plant)
    for name in per_joint:
        x = out["params"].get(name)
        if isinstance(x, list) and n is not None and len(x) != n:
            _F.fail(f"params.{name}", f"must be one number or a list of {n} (one per joint of "
                                      f"{plant}); got {len(x)}")
    tuned_names = PARAMS.names("control") + tuple(sensing) + tuple(
        f"{name}@{j}" for name in per_joint for j in range(n or 0))
    _check_provenance(record, tuned_names)
    return out


def _check_scenario(scen) -> None:
    if not isinstance(scen, dict):
        _F.fail("scenario", "must be an object")
    for key in ("experiments", "T", "window"):
        if key not in scen:
            _F.fail(f"scenario.{key}", "is missing")
    _F.texts("scenario.experiments", scen["experiments"], EXPERIMENTS, allow_empty=False)
    if not isinstance(scen["T"], dict) or not scen["T"]:
        _F.fail("scenario.T", "must be a non-empty object experiment -> horizon [s]")
    for k, v in scen["T"].items():
        _F.positive(f"scenario.T.{k}", v)
    w = scen["window"]
    if not (isinstance(w, list) and len(w) == 2):
        _F.fail("scenario.window", f"must be [t0, t1] [s] (either may be null); got {shown(w)}")
    for i, b in enumerate(w):
        if b is not None and finite(b) is None:
            _F.fail(f"scenario.window[{i}]", f"must be a finite number or null; got {shown(b)}")
    if w[0] is not None and w[1] is not None and w[0] > w[1]:
        _F.fail("scenario.window", f"t0 must not exceed t1; got {w!r}")


def _check_objective(obj) -> None:
    if not isinstance(obj, dict):
        _F.fail("objective", "must be an object")
    for key in ("name", "terms", "weights", "aggregation"):
        if key not in obj:
            _F.fail(f"objective.{key}", "is missing")
    _F.text("objective.name", obj["name"])
    _F.texts("objective.terms", obj["terms"], allow_empty=False)
    if not isinstance(obj["weights"], dict):
        _F.fail("objective.weights", "must be an object term -> number")
    for k, v in obj["weights"].items():
        if finite(v) is None:
            _F.fail(f"objective.weights.{k}", f"must be a finite number; got {shown(v)}")
    _F.text("objective.aggregation", obj["aggregation"], AGGREGATIONS)


def _check_provenance(record, tunable) -> None:
    """The optional fields saying where the gains came from, each when present."""
    if "tuned" in record:
        _F.texts("tuned", record["tuned"], tunable)
    if "scenario" in record:
        _check_scenario(record["scenario"])
    if "objective" in record:
        _check_objective(record["objective"])
    for key in ("metrics_before", "metrics_after"):
        if key in record:
            _check_metrics(key, record[key])
    if "metrics_before" in record and "metrics_after" in record and (
            set(record["metrics_before"]) != set(record["metrics_after"])):
        _F.fail("metrics_after", "must name the same scenarios as metrics_before")
    for key in ("method", "package_version"):
        if key in record:
            _F.text(key, record[key])
    _F.provenance(record)  # git_commit, timestamp, notes
    if "partial" in record and not isinstance(record["partial"], bool):
        _F.fail("partial", f"must be true or false; got {shown(record['partial'])}")
    step = record.get("step")
    if "step" in record and not (isinstance(step, int) and not isinstance(step, bool)
                                 and step >= 0):
        _F.fail("step", f"must be an integer ≥ 0; got {shown(step)}")


def validate_gains(record: Mapping[str, Any]) -> None:
    """Check ``record`` against schema ``"fpic-gains/1"``; ``ValueError`` naming the bad field."""
    complete_gains(record)


def make_gains_record(
    *,
    controller: str,
    deformation: str,
    plant: str,
    dt: float,
    params: Mapping[str, Any],
    tuned: Sequence[str] | None = None,
    scenario: Mapping[str, Any] | None = None,
    objective: Mapping[str, Any] | None = None,
    metrics_before: Mapping[str, Mapping[str, Any]] | None = None,
    metrics_after: Mapping[str, Mapping[str, Any]] | None = None,
    method: str | None = None,
    loads: Sequence[str] = (),
    package_version: str | None = None,
    git_commit_sha: str | None | bool = True,
    timestamp: str | None = None,
    notes: str | None = None,
    sensing: Mapping[str, Any] | None = None,
    kernel: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Build and validate a ``"fpic-gains/1"`` record.

    ``params`` is a :class:`fpic_jax.ControlParams` or a mapping of all its fields (numbers,
    0-d arrays). ``H`` is taken from ``params.H`` (rounded; it must be integer-valued).
    ``sensing`` (a :class:`fpic_jax.SensingParams` or a mapping of some of its fields) is
    stored when given, and so is each of ``tuned`` ... ``method`` (the tuning's provenance: a
    record of gains read off a rig has none). ``git_commit_sha=True`` looks the commit up with
    git (None if that fails);
    pass a string or None to set it. ``package_version``/``timestamp`` default to the installed
    version and now.
    Raises ``ValueError`` naming the bad field.
    """
    p = to_json(params)
    if not isinstance(p, dict):
        raise ValueError("gains record: params must be a ControlParams or a mapping")
    for k, v in p.items():  # a per-joint gain of a one-joint plant is that one number
        if isinstance(v, list) and len(v) == 1:
            p[k] = v[0]
    H = p.get("H")
    if is_number(H) and math.isfinite(H) and H == round(H):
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
    }
    given = {"tuned": None if tuned is None else list(tuned), "scenario": scenario,
             "objective": objective, "metrics_before": metrics_before,
             "metrics_after": metrics_after, "method": method}
    record.update({k: to_json(v) for k, v in given.items() if v is not None})
    record.update({
        "package_version": package_version or _provenance.package_version(),
        "git_commit": git_commit() if git_commit_sha is True else (git_commit_sha or None),
        "timestamp": timestamp or utc_timestamp(),
    })
    if sensing is not None:
        record["sensing"] = to_json(sensing)
    if kernel is not None:  # the weighted sum's kernel (the module's table); None: the paper's
        record["kernel"] = to_json(kernel)
    if notes is not None:
        record["notes"] = notes
    validate_gains(record)
    return record


def save_gains(path: str, record: Mapping[str, Any]) -> None:
    """Validate ``record`` and write it to ``path`` as indented strict JSON (no NaN),
    atomically."""
    validate_gains(record)
    write_json(path, record)


def save_gains_or_print(path: str, record: Mapping[str, Any], prog: str = "fpic") -> None:
    """:func:`save_gains`; when writing fails (``OSError``: a full disk, the folder gone), the
    record is printed on stdout first (indented JSON: the tuned gains are not lost) with a line
    on stderr saying so, then the ``OSError`` (naming ``path``) is raised again."""
    try:
        save_gains(path, record)
    except OSError as exc:
        import sys

        print(f"{prog}: error: cannot write {path} ({exc}); the gains file it should hold "
              "follows on stdout", file=sys.stderr)
        print(json.dumps(to_json(record), indent=2), flush=True)
        raise


def load_gains(path: str) -> dict[str, Any]:
    """Read a gains file and validate it (``ValueError`` naming the bad field); returns the
    record with every structural field present (defaults filled in, see the module's table)."""
    return complete_gains(read_json(path, "gains file"))


def control_params_from_gains(record: Mapping[str, Any]):
    """The record's ``params`` as a :class:`fpic_jax.ControlParams` (floats; H as a float), the
    fields it leaves out from the scenario's defaults."""
    from ._params import ControlParams

    return ControlParams(**{k: np.asarray(v, dtype=np.float64) if isinstance(v, list) else float(v)
                            for k, v in complete_gains(record)["params"].items()})
