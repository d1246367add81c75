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
from .params_table import CONTROLLERS, DEFORMATIONS, ParamError, RigKernel, check_all

RIG_PLANT = "dc-motor"
#: Sensing fields a gains record may set on the rig: the sensing parameters in its table.
RIG_SENSING = tuple(p.name for p in fj.PARAMS.group("sensing") if p.rig_index is not None)
#: The encoder chain's structure, fixed in the firmware (not in its table): the rig runs each at
#: its registry default (the 2nd-order Butterworth, no delay). A record tuned on another chain
#: (``fpic tune --model paper-rig``: a 1st-order IIR) is refused, not exported onto this one.
RIG_CHAIN = {name: float(fj.PARAMS[name].default) for name in ("iir_order", "delay")}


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


def soe_fit(p: float, eps: float, H: int, K: int) -> RigKernel:
    """The soe kernel of K terms for the paper's (p, ε, H) (fpic_jax's ``Soe(K)`` rates and
    weights, float64): what the host sends for a record's ``{"kind": "soe", "K": K}``."""
    r, w, _ = fj.Soe(int(K)).terms(fj.PowerLaw(float(p), float(eps), float(H)))
    return RigKernel("soe", tuple(float(x) for x in r), tuple(float(x) for x in w))


def plan_kernel(record: dict, target: dict[str, float]) -> RigKernel:
    """The rig kernel of a (validated) record's ``kernel`` field for the table ``target`` (a
    record without one: the paper's, as records before issue 12 meant)."""
    k = record.get("kernel")
    if k is None or k["kind"] == "paper":
        return RigKernel()
    if k["kind"] == "taps":
        return RigKernel.make("taps", [(float(t),) for t in k["taps"]])
    if "K" in k:
        return soe_fit(target["p"], target["eps"], int(target["H"]), int(k["K"]))
    return RigKernel("soe", tuple(float(r) for r in k["rates"]),
                     tuple(float(w) for w in k["weights"]))


def check_rig_kernel(schema, target: dict[str, float], kernel: RigKernel) -> None:
    """The rig's checks of a kernel, on the host before anything is sent: :func:`check_all`,
    the one check the rig runs at COMMIT, LOAD and boot (the board's limits K ≤ MAX_SOE,
    M ≤ MAX_TAPS, each value, taps M ≤ H, the derived sums, the board's cycle);
    ``ParamError`` naming the limit."""
    check_all(schema, [target[p.name] for p in schema], kernel)


def kernel_record(kernel: RigKernel) -> dict:
    """The gains record's ``kernel`` field of a rig kernel."""
    if kernel.kind == "soe":
        return {"kind": "soe", "rates": list(kernel.rates), "weights": list(kernel.weights)}
    if kernel.kind == "taps":
        return {"kind": "taps", "taps": list(kernel.taps)}
    return {"kind": "paper"}


def gains_record(values: dict[str, float], port: str, kernel=None) -> dict:
    """The gains record (``"fpic-gains/1"``) of a rig's applied table ``values`` (``{name:
    table value}``, as :meth:`~.client.RigClient.get` reads it) and kernel (a
    :class:`~.params_table.RigKernel`; the paper's, or ``None``: no ``kernel`` field), read
    from the rig on ``port`` (said in its notes): what :func:`plan` takes back."""
    return fj.make_gains_record(
        controller=CONTROLLERS[int(values["controller"])],
        deformation=DEFORMATIONS[int(values["deformation"])],
        plant=RIG_PLANT,
        dt=values["dt"],
        params={n: values[n] for n in fj.PARAMS.names("control") if n in values},
        sensing={n: values[n] for n in RIG_SENSING if n in values},
        git_commit_sha=None,
        notes=f"read from the rig on {port}",
        kernel=None if kernel is None or kernel.kind == "paper" else kernel_record(kernel),
    )


def plan(record: dict, current: dict[str, float], schema) -> tuple[dict[str, float], list[Change]]:
    """The complete table to apply and what changes; ``ValueError`` listing every problem
    (the record's kernel, :func:`plan_kernel`, is checked with it: the board's cycle)."""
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
    for name, fixed in RIG_CHAIN.items():
        value = record.get("sensing", {}).get(name)
        if value is not None and name not in by_name and float(value) != fixed:
            problems.append(f"{name} is {float(value):g} in the record, but the rig's firmware "
                            f"runs {name} {fixed:g} (not in its table): tune with --set "
                            f"{name}={fixed:g}")
    for name, p in by_name.items():
        reason = p.check(target[name])
        if reason:
            problems.append(f"{name} {reason}")
    if not problems:
        try:
            check_rig_kernel(schema, target, plan_kernel(record, target))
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


def _apply(client, values: dict[str, float], kernel: RigKernel | None = None) -> list[str]:
    """Stage every value (and ``kernel``, in chunks), commit (this session's whole set or
    nothing), read back; returns the differences (``name: sent …, rig holds …``), empty when
    the rig holds ``values`` (and ``kernel``)."""
    for p in client.schema:
        client.set(p.name, values[p.name])
    if kernel is not None:
        client.set_kernel(kernel)
    client.commit()
    back = client.get()
    wrong = [
        f"{n}: sent {values[n]!r}, rig holds {back[n]!r}" for n in values if back[n] != values[n]
    ]
    if kernel is not None and (held := client.get_kernel()) != kernel:
        wrong.append(f"kernel: sent {kernel.describe()}, rig holds {held.describe()}"
                     + (" (other values)" if held.kind == kernel.kind else ""))
    return wrong


def _restore(client, previous: dict[str, float], kernel: RigKernel | None = None) -> str:
    """Put ``previous`` (and ``kernel``) back after a failed export; says what the rig
    holds."""
    try:
        wrong = _apply(client, previous, kernel)
    except RigError as exc:
        return f"restoring the previous set failed ({exc}): check `fpic rig get`"
    if wrong:
        return "restoring the previous set failed too: " + "; ".join(wrong)
    return "restored the previous set: the rig holds it again (nothing saved)"


def export(client, target: dict[str, float], *, save: bool = True,
           kernel: RigKernel | None = None) -> int | None:
    """Stage every value (and ``kernel``; ``None``: the rig's kernel unchanged), commit, read
    back and compare each, then save (returns generation). A read-back that differs restores
    the set the rig held before (:class:`ExportMismatch`)."""
    previous = client.get()
    previous_kernel = client.get_kernel() if kernel is not None else None
    wrong = _apply(client, target, kernel)
    if wrong:
        held = _restore(client, previous, previous_kernel)
        raise ExportMismatch(f"read-back differs from the export: {'; '.join(wrong)}; {held}")
    return client.save() if save else None
