"""From a gains file (``"fpic-gains/1"``, written by ``fpic tune``) to the rig's table.

:func:`plan` maps the record onto the rig's parameters, keeps the rig's own settings (limits,
watchdog, filter) and validates the result against the rig's schema, listing every problem.
:func:`export` stages, commits, reads back and compares, then saves; on a mismatch it puts the
previous set back and says what the rig holds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import fpic_jax as fj

from .client import RigError
from .params_table import CONTROLLERS, DEFORMATIONS, ParamError, check_all

RIG_PLANT = "dc-motor"
#: Sensing fields a gains record may set on the rig: the sensing parameters in its table.
RIG_SENSING = tuple(p.name for p in fj.PARAMS.group("sensing") if p.rig_index is not None)


def load_record(path: str) -> dict:
    """Read and validate a gains file (``ValueError`` naming the bad field)."""
    return fj.load_gains(path)


def _dt_choice(dt: float, choices) -> float:
    for c in choices:
        if math.isclose(dt, c, rel_tol=1e-9):
            return c
    return dt


class Change(NamedTuple):
    name: str
    old: float
    new: float


def plan(record: dict, current: dict[str, float], schema) -> tuple[dict[str, float], list[Change]]:
    """The complete table to apply and what changes; ``ValueError`` listing every problem."""
    fj.validate_gains(record)
    if record["plant"] != RIG_PLANT:
        raise ValueError(f"gains record: plant is {record['plant']!r}; the rig is {RIG_PLANT!r}")
    by_name = {p.name: p for p in schema}
    target = dict(current)
    target["controller"] = float(CONTROLLERS.index(record["controller"]))
    target["deformation"] = float(DEFORMATIONS.index(record["deformation"]))
    target["dt"] = _dt_choice(float(record["dt"]), by_name["dt"].choices)
    for name, value in record["params"].items():
        if name in by_name:
            target[name] = float(value)
    for name in RIG_SENSING:  # the encoder's resolution is the rig's own, not the record's
        if name in record.get("sensing", {}) and name in by_name:
            target[name] = float(record["sensing"][name])
    problems = []
    for name, p in by_name.items():
        reason = p.check(target[name])
        if reason:
            problems.append(f"{name} {reason}")
    if not problems:
        try:
            check_all(schema, [target[p.name] for p in schema])
        except ParamError as exc:
            problems.append(str(exc))
    if problems:
        raise ValueError("the gains do not fit the rig: " + "; ".join(problems))
    changes = [Change(n, current[n], target[n]) for n in by_name if current[n] != target[n]]
    return target, changes


def format_changes(changes, schema) -> str:
    from fpic_jax import format_table

    if not changes:
        return "no change: the rig already holds these values"
    by_name = {p.name: p for p in schema}
    rows = {
        c.name: {
            "unit": by_name[c.name].unit or "-",
            "rig now": by_name[c.name].show(c.old),
            "new": by_name[c.name].show(c.new),
        }
        for c in changes
    }
    return format_table(rows, name_header="parameter")


class ExportMismatch(RigError):
    """The read-back differs from what was sent."""


def _apply(client, values: dict[str, float]) -> list[str]:
    """Stage every value, commit (this session's whole set or nothing), read back; returns
    the differences (``name: sent …, rig holds …``), empty when the rig holds ``values``."""
    for p in client.schema:
        client.set(p.name, values[p.name])
    client.commit()
    back = client.get()
    return [
        f"{n}: sent {values[n]!r}, rig holds {back[n]!r}" for n in values if back[n] != values[n]
    ]


def _restore(client, previous: dict[str, float]) -> str:
    """Put ``previous`` back after a failed export; says what the rig holds."""
    try:
        wrong = _apply(client, previous)
    except RigError as exc:
        return f"restoring the previous set failed ({exc}): check `fpic rig get`"
    if wrong:
        return "restoring the previous set failed too: " + "; ".join(wrong)
    return "restored the previous set: the rig holds it again (nothing saved)"


def export(client, target: dict[str, float], *, save: bool = True) -> int | None:
    """Stage every value, commit, read back and compare each, then save (returns generation).
    A read-back that differs restores the set the rig held before (:class:`ExportMismatch`)."""
    previous = client.get()
    wrong = _apply(client, target)
    if wrong:
        held = _restore(client, previous)
        raise ExportMismatch(f"read-back differs from the export: {'; '.join(wrong)}; {held}")
    return client.save() if save else None
