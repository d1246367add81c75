"""The model file: JSON schema ``"fpic-model/1"``, an identified plant (``fpic identify`` writes
it; ``fpic simulate/tune/rig emulate --model`` read it). Validated like the gains record,
with the same field checks (:mod:`fpic_jax._records`): stdlib only, every error names the field by
its dotted path.

======================  ===============================================  =================
field                   meaning                                          when left out
======================  ===============================================  =================
``schema``              ``"fpic-model/1"`` (:data:`MODEL_SCHEMA_VERSION`)  required
``plant``               ``"dc-motor"``, ``"puma3"`` or a user plant's     required
                        name (non-empty string)
``params``              object name -> finite number: the identified     required
                        plant's parameters (for a registered plant:
                        its ``PARAMS`` plant fields, each inside its
                        valid interval; a missing one takes the
                        registry's default)
``std_errors``          object name -> standard error (≥ 0, same unit)   ``{}``
                        of the ``fitted`` ones; null = undetermined
``fitted``              names of ``params`` that were fitted              ``[]``
``held``                object name -> why it was not fitted (held at    ``{}``
                        its start, tied into another, unidentifiable)
``correlation``         ``{"names": [...fitted], "matrix": k×k}``,       absent
                        symmetric, unit diagonal, entries in [−1, 1]
``combinations``        list of ``{"name", "text", "value",              ``[]``
                        "std_error"}``: identifiable combinations
``identifiability``     list of sentences: what the logs cannot tell     ``[]``
                        apart, and what was held or tied
``logs``                list of ``{"name", "sha256" (64 hex), "samples",  ``[]``
                        "dt", "duration", "segments", "fit": metrics,
                        "simulation": metrics}``; metrics are numbers
                        or null (``nrmse_q``, ``vaf_q`` [%], ``nrmse_qd``,
                        ``vaf_qd``, ``rms_q`` [rad])
``fit``                 object: ``cost``, ``steps``, ``seconds``,         absent
                        ``converged``, ``residual_std``,
                        ``correlation_time``, ... (numbers, booleans,
                        lists of names)
``loop``                object name -> finite number: registry           absent (none)
                        ``sensing``/``control`` parameters the plant
                        was calibrated with (a calibrated preset: the
                        encoder chain's ``iir_order``, ``f_c``, the
                        deformation limit ``qdd_max``), each inside its
                        valid interval; applied as the plant's are
                        (:func:`model_loop_overrides`; ``--set`` wins)
``load``                the rig's load the logs were taken with          absent
                        (``"none"``, ``"1"``, ``"2"``)
``package_version``     fpic-jax version string                          absent
``git_commit``          40-hex commit of the code that identified, or    absent
                        null
``timestamp``           ISO 8601 UTC time                                absent
``notes``               free text                                        absent
======================  ===============================================  =================

Unknown top-level keys are an error (a typo does not pass silently); a key named twice is an
error; NaN/inf are not JSON (null where a metric is not finite).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ._json import read_json, to_json, write_json
from ._model_presets import resolve_model
from ._provenance import git_commit, package_version, utc_timestamp
from ._records import HEX64_PATTERN, Fields
from ._spec import LOAD_NAMES, PARAMS

__all__ = ["MODEL_SCHEMA_VERSION", "load_model", "make_model_record", "model_loop_overrides",
           "model_overrides", "save_model", "spring_ratio", "validate_model"]

MODEL_SCHEMA_VERSION = "fpic-model/1"
REQUIRED = ("schema", "plant", "params")
OPTIONAL = ("std_errors", "fitted", "held", "correlation", "combinations", "identifiability",
            "logs", "fit", "loop", "load", "package_version", "git_commit", "timestamp", "notes")
_F = Fields("model file: {field} {msg}")


def _registered(plant: str) -> tuple[str, ...]:
    return PARAMS.names("plant", plant)


def _check_range(field: str, name: str, value: float) -> None:
    """``value`` of the registered parameter ``name`` inside its valid interval, or the
    model-file error naming ``field`` and the interval."""
    p = PARAMS[name]
    if not p.contains(value):
        _F.fail(field, f"({p.label}) must be in {p.interval_text()}; got {value:g}")


def validate_model(record: Any) -> dict:
    """``record`` checked (``ValueError`` naming the field), with defaults filled in."""
    if not isinstance(record, Mapping):
        _F.fail("record", f"must be a JSON object; got {type(record).__name__}")
    unknown = sorted(set(record) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        _F.fail(unknown[0], f"is not a field of {MODEL_SCHEMA_VERSION} (fields: "
                            f"{', '.join(REQUIRED + OPTIONAL)})")
    for k in REQUIRED:
        if k not in record:
            _F.fail(k, "is required")
    if record["schema"] != MODEL_SCHEMA_VERSION:
        _F.fail("schema", f"must be {MODEL_SCHEMA_VERSION!r}; got {record['schema']!r}")
    plant = _F.text("plant", record["plant"])
    out = dict(record)
    params = record["params"]
    if not isinstance(params, Mapping) or not params:
        _F.fail("params", "must be a non-empty object name -> number")
    known = _registered(plant)
    for name, value in params.items():
        v = _F.number(f"params.{name}", value)
        if known:
            if name not in known:
                _F.fail(f"params.{name}", f"is not a parameter of {plant} (its parameters: "
                                          f"{', '.join(known)})")
            _check_range(f"params.{name}", name, v)
    out["params"] = dict(params)
    fitted = _F.names("fitted", record.get("fitted", []))
    for n in fitted:
        if n not in params:
            _F.fail("fitted", f"names {n!r}, which is not in params")
    out["fitted"] = fitted
    std = record.get("std_errors", {})
    if not isinstance(std, Mapping):
        _F.fail("std_errors", "must be an object name -> number")
    for n, s in std.items():
        if n not in fitted:
            _F.fail(f"std_errors.{n}", "is given for a parameter that was not fitted")
        v = _F.number(f"std_errors.{n}", s, null=True)
        if v is not None and v < 0:
            _F.fail(f"std_errors.{n}", f"must be ≥ 0; got {v:g}")
    out["std_errors"] = dict(std)
    held = record.get("held", {})
    if not isinstance(held, Mapping) or not all(isinstance(v, str) for v in held.values()):
        _F.fail("held", "must be an object name -> reason (text)")
    both = sorted(set(held) & set(fitted))
    if both:
        _F.fail("held", f"names {both[0]!r}, which is also fitted")
    out["held"] = dict(held)
    if "correlation" in record:
        c = record["correlation"]
        if not isinstance(c, Mapping) or set(c) != {"names", "matrix"}:
            _F.fail("correlation", "must be an object with names and matrix")
        names = _F.names("correlation.names", c["names"])
        if sorted(names) != sorted(fitted):
            _F.fail("correlation.names", "must be the fitted names")
        m = c["matrix"]
        k = len(names)
        if not (isinstance(m, list) and len(m) == k and all(isinstance(r, list) and len(r) == k
                                                            for r in m)):
            _F.fail("correlation.matrix", f"must be {k}×{k}")
        for i in range(k):
            for j in range(k):
                v = _F.number(f"correlation.matrix[{i}][{j}]", m[i][j])
                if not -1 - 1e-9 <= v <= 1 + 1e-9:
                    _F.fail(f"correlation.matrix[{i}][{j}]", f"must be in [-1, 1]; got {v:g}")
                if abs(v - float(m[j][i])) > 1e-9:
                    _F.fail("correlation.matrix", "must be symmetric")
            if abs(float(m[i][i]) - 1.0) > 1e-6:
                _F.fail(f"correlation.matrix[{i}][{i}]", "must be 1")
    combos = record.get("combinations", [])
    if not isinstance(combos, list):
        _F.fail("combinations", "must be a list")
    for i, c in enumerate(combos):
        f = f"combinations[{i}]"
        if not isinstance(c, Mapping) or not {"name", "value"} <= set(c):
            _F.fail(f, "must be an object with at least name and value")
        if not (isinstance(c["name"], str) and c["name"]):
            _F.fail(f"{f}.name", "must be a non-empty string")
        _F.number(f"{f}.value", c["value"])
        _F.number(f"{f}.std_error", c.get("std_error"), null=True)
    out["combinations"] = list(combos)
    stmts = record.get("identifiability", [])
    if not isinstance(stmts, list) or not all(isinstance(s, str) for s in stmts):
        _F.fail("identifiability", "must be a list of sentences")
    out["identifiability"] = list(stmts)
    logs = record.get("logs", [])
    if not isinstance(logs, list):
        _F.fail("logs", "must be a list")
    for i, log in enumerate(logs):
        f = f"logs[{i}]"
        if not isinstance(log, Mapping) or "sha256" not in log:
            _F.fail(f, "must be an object with at least sha256")
        if not (isinstance(log["sha256"], str) and HEX64_PATTERN.match(log["sha256"])):
            _F.fail(f"{f}.sha256", "must be 64 lower-case hex digits")
        for key in ("fit", "simulation"):
            if key in log:
                _F.metrics(f"{f}.{key}", log[key])
    out["logs"] = list(logs)
    loop = record.get("loop", {})
    if not isinstance(loop, Mapping):
        _F.fail("loop", "must be an object name -> number")
    for name, value in loop.items():
        v = _F.number(f"loop.{name}", value)
        if name not in PARAMS or PARAMS[name].group not in ("sensing", "control"):
            _F.fail(f"loop.{name}", "is not a registered sensing or control parameter")
        _check_range(f"loop.{name}", name, v)
    if "loop" in record:  # left out of a record that has none (an identified model's)
        out["loop"] = dict(loop)
    if "fit" in record and not isinstance(record["fit"], Mapping):
        _F.fail("fit", "must be an object")
    if "load" in record and record["load"] not in LOAD_NAMES:
        _F.fail("load", f"must be one of {', '.join(LOAD_NAMES)}; got {record['load']!r}")
    _F.provenance(record)  # git_commit, timestamp, notes
    if "package_version" in record and not isinstance(record["package_version"], str):
        _F.fail("package_version", "must be a string")
    return out


def make_model_record(*, plant: str, params: Mapping[str, float], std_errors=None,
                      fitted=(), held=None, correlation=None, combinations=(),
                      identifiability=(), logs=(), fit=None, extras=None,
                      notes: str = "") -> dict:
    """A validated ``fpic-model/1`` record with the provenance (version, commit, time)."""
    rec = {"schema": MODEL_SCHEMA_VERSION, "plant": plant,
           "params": {k: float(v) for k, v in params.items()},
           "std_errors": dict(std_errors or {}), "fitted": list(fitted),
           "held": dict(held or {}), "combinations": list(combinations),
           "identifiability": list(identifiability), "logs": list(logs)}
    if correlation is not None:
        rec["correlation"] = correlation
    if fit is not None:
        rec["fit"] = dict(fit)
    for k, v in (extras or {}).items():
        rec[k] = v
    rec.update(package_version=package_version(), git_commit=git_commit(),
               timestamp=utc_timestamp())
    if notes:
        rec["notes"] = notes
    rec = to_json(rec)
    return validate_model(rec)


def load_model(path: str) -> dict:
    """Read and validate a model file (``ValueError`` naming the file and the field); ``path``
    may name a preset shipped with the package (``"paper-rig"``,
    :data:`fpic_jax._model_presets.MODEL_PRESETS`; another bare name is a ``ValueError``
    naming the valid presets)."""
    path = resolve_model(path)
    record = read_json(path, "model file")
    try:
        return validate_model(record)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc


def save_model(path: str, record: Mapping) -> None:
    """Validate ``record`` and write it atomically."""
    write_json(path, validate_model(dict(record)))


def spring_ratio(record: Mapping) -> float:
    """dc-motor: the identified spring constant over the nominal one of the load it was
    identified with (1 when the logs had no spring): applied to another load's nominal
    constant, it assumes both springs (and the torque anchor) err alike."""
    from ._dc_motor import LOADS

    load = record.get("load")
    nominal = LOADS.get(str(load), 0.0) if load is not None else 0.0
    d_s = float(record["params"].get("D_s", 0.0))
    return d_s / nominal if nominal > 0 and d_s > 0 else 1.0


def model_overrides(record: Mapping, plant: str | None = None,
                    load: str | None = None) -> dict[str, float]:
    """The plant parameters of a record as ``{name: float}`` for ``motor_scenario(**overrides)``
    / ``--set``; ``ValueError`` if ``plant`` is given and the record is for another.

    ``load`` (dc-motor): the load to simulate. When it differs from the record's, ``D_s`` is
    that load's nominal spring constant times :func:`spring_ratio` (0 for ``"none"``)."""
    rec = validate_model(dict(record))
    if plant is not None and rec["plant"] != plant:
        raise ValueError(f"model file: identified for plant {rec['plant']!r}, not {plant!r}")
    out = {k: float(v) for k, v in rec["params"].items()}
    if rec["plant"] == "dc-motor" and load is not None and str(load) != str(rec.get("load")):
        from ._dc_motor import LOADS

        if str(load) not in LOADS:
            raise ValueError(f"load must be one of {', '.join(LOADS)}; got {load!r}")
        out["D_s"] = LOADS[str(load)] * spring_ratio(rec)
    return out


def model_loop_overrides(record: Mapping) -> dict[str, float]:
    """The record's ``loop`` values (sensing/control parameters it was calibrated with) as
    ``{name: float}`` for ``motor_scenario(**overrides)`` / ``--set``; ``{}`` when it has none
    (an identified model's)."""
    return {k: float(v) for k, v in validate_model(dict(record)).get("loop", {}).items()}
