"""Which controller parameters are tuned, and their bijections to an unconstrained vector.

A :class:`ParamSpace` names a subset of the real :class:`fpic_jax.ControlParams` fields and of the
tunable :class:`fpic_jax.SensingParams` fields (the IIR cut-off ``f_c``, the Eq. 35 pole
``Lambda_f``) with an interval each; :class:`Knobs` carries both parts. The tuner works on an
unconstrained vector ``u`` of shape ``(k,)``; a bijection per parameter maps it into its
interval, so bounds hold by construction (no clipping):

* ``"log"``: ``x = lo + exp(u)`` on ``(lo, inf)`` (``lo = 0``: plain ``exp``, positivity);
* ``"sigmoid"``: ``x = lo + (hi - lo)·σ(u)`` on ``(lo, hi)``;
* ``"logsigmoid"``: ``log x = log lo + (log hi - log lo)·σ(u)`` on ``(lo, hi)``, ``lo > 0``
  (scale-free: the default for rates such as Λ, λ);
* ``"identity"``: ``x = u`` (unbounded).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import fpic_jax as fj
from fpic_jax import ControlParams, SensingParams

from ._bijection import logit_np, logsigmoid, sigmoid

#: Integer-valued fields: swept (masked), never tuned by gradients (SPEC §1).
INTEGER_FIELDS = tuple(p.name for p in fj.PARAMS.group("control") if p.kind == "integer")
#: Default tuning intervals of the tunable parameters (fpic_jax.PARAMS: control and sensing).
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {p.name: p.bounds for p in fj.PARAMS.tunable()}
#: Tunable sensing fields (the rest of the tunable parameters are ControlParams fields).
SENSING_TUNABLE = tuple(p.name for p in fj.PARAMS.tunable() if p.group == "sensing")
#: The hard validity limits (the registry's intervals) that tuning bounds must respect.
VALID = {p.name: (p.lo, p.hi) for p in fj.PARAMS.tunable()}
KINDS = ("log", "sigmoid", "logsigmoid", "identity")
#: Gains that may differ per joint (registry ``per_joint``): tuned as ``Lambda@0``, ``Lambda@1``.
PER_JOINT = tuple(p.name for p in fj.PARAMS.tunable() if p.per_joint)


#: The free kernel's logits (a ``taps(M)`` kernel): tuned as ``taps@0`` ... ``taps@{M-1}``.
TAPS = "taps"


def split_joint(name: str) -> tuple[str, int | None]:
    """``"Lambda@2"`` -> ``("Lambda", 2)``; ``"Lambda"`` -> ``("Lambda", None)``; ``"taps@5"``
    -> ``("taps", 5)`` (logit 5 of a free kernel)."""
    base, sep, j = name.partition("@")
    if not sep:
        return name, None
    if base not in PER_JOINT and base != TAPS:
        raise ValueError(f"{name!r}: only {', '.join(PER_JOINT)} may be tuned per joint (and "
                         f"{TAPS}@j, a free kernel's logits)")
    if not (j.isdigit() and str(int(j)) == j):
        raise ValueError(f"{name!r}: the joint after '@' must be an index 0, 1, ...")
    return base, int(j)


def expand_joints(names: Sequence[str], n: int, taps: int | None = None) -> tuple[str, ...]:
    """``"Lambda@*"`` -> ``("Lambda@0", ..., "Lambda@{n-1}")``, ``"taps@*"`` -> the ``taps``
    logits ``("taps@0", ...)`` (``ValueError`` without a ``taps(M)`` kernel); others unchanged."""
    out = []
    for name in names:
        base, sep, j = name.partition("@")
        if not (sep and j == "*"):
            out.append(name)
        elif base == TAPS:
            if not taps:
                raise ValueError("taps@* tunes a free kernel's logits: select the kernel with "
                                 "--set kernel=taps (and taps_M=M)")
            out.extend(f"{TAPS}@{i}" for i in range(taps))
        else:
            out.extend(f"{base}@{i}" for i in range(n))
    return tuple(out)


class Knobs(NamedTuple):
    """What a tuner may turn: the controller's parameters, the sensing's and the kernel's traced
    parameters (``fj.TapsParams`` of a ``taps(M)`` kernel, else None), unbatched."""

    control: ControlParams
    sensing: SensingParams
    kernel: Any = None


def replace_knobs(knobs: Knobs, updates: Mapping) -> Knobs:
    """``knobs`` with fields replaced by name (sensing fields in ``sensing``, the rest in
    ``control``)."""
    sens = {n: v for n, v in updates.items() if n in SENSING_TUNABLE}
    ctrl = {n: v for n, v in updates.items() if n not in SENSING_TUNABLE}
    return Knobs(knobs.control._replace(**ctrl), knobs.sensing._replace(**sens))


def _part(knobs: Knobs, name: str):
    return knobs.sensing if name in SENSING_TUNABLE else knobs.control


def _logits(knobs: Knobs, name: str):
    if knobs.kernel is None or not hasattr(knobs.kernel, "logits"):
        raise ValueError(f"{name!r} tunes a free kernel's logits, but the loop's kernel has none: "
                         "select kernel='taps' (fj.Taps(M))")
    return knobs.kernel.logits


def _initial_value(knobs: Knobs, name: str, joints: int) -> float:
    base, j = split_joint(name)
    if base == TAPS:
        logits = np.asarray(_logits(knobs, name))
        if j >= logits.shape[-1]:
            raise ValueError(f"{name!r}: the free kernel has {logits.shape[-1]} taps "
                             f"(taps@0..taps@{logits.shape[-1] - 1})")
        return float(logits[j])
    x = np.asarray(getattr(_part(knobs, base), base), dtype=np.float64)
    return float(x if j is None else np.broadcast_to(x, (joints,))[j])


def _default_kind(lo: float, hi: float) -> str:
    if math.isinf(lo) and math.isinf(hi):
        return "identity"
    if math.isinf(hi):
        return "log"
    if math.isinf(lo):
        raise ValueError("an interval (-inf, hi) is not supported: give a finite lower bound")
    return "logsigmoid" if lo > 0 else "sigmoid"


@dataclasses.dataclass(frozen=True)
class ParamSpace:
    """Tuned parameter names, intervals and bijections (static, hashable).

    Attributes:
        names: tuned ``ControlParams`` fields, in the order of ``u`` (``Lambda@j``: joint j's
            entry of a per-joint gain).
        lo, hi: interval ends per name (open; ``hi`` may be ``inf``).
        kinds: bijection per name (see module docstring).
    """

    names: tuple[str, ...]
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    kinds: tuple[str, ...]
    #: joints of the plant when a name is per joint (``Lambda@j``), else 0
    joints: int = 0

    @property
    def size(self) -> int:
        return len(self.names)

    def to_values(self, u) -> jax.Array:
        """Unconstrained ``u`` ``(..., k)`` -> parameter values ``(..., k)`` (in their units)."""
        u = jnp.asarray(u)
        cols = []
        for j, (lo, hi, kind) in enumerate(zip(self.lo, self.hi, self.kinds, strict=True)):
            uj = u[..., j]
            if kind == "log":
                cols.append(lo + jnp.exp(uj))
            elif kind == "sigmoid":
                cols.append(sigmoid(uj, lo, hi))
            elif kind == "logsigmoid":
                cols.append(logsigmoid(uj, math.log(lo), math.log(hi)))
            else:
                cols.append(uj)
        return jnp.stack(cols, axis=-1)

    def to_unconstrained(self, values) -> np.ndarray:
        """Parameter values ``(..., k)`` strictly inside their intervals -> ``u`` (numpy)."""
        x = np.asarray(values, dtype=np.float64)
        if x.shape[-1:] != (self.size,):
            raise ValueError(f"values must have a last axis of size {self.size}; got {x.shape}")
        cols = []
        for j, (name, lo, hi, kind) in enumerate(self._rows()):
            xj = x[..., j]
            inside = (xj > lo) & (xj < hi)
            if not np.all(inside):
                bad = np.ravel(xj[~inside])[0] if xj.ndim else float(xj)
                raise ValueError(
                    f"{name} = {bad:g} is outside its tuning interval ({lo:g}, {hi:g}): "
                    "start strictly inside, or widen the bounds"
                )
            if kind == "log":
                cols.append(np.log(xj - lo))
            elif kind == "sigmoid":
                cols.append(logit_np(xj, lo, hi))
            elif kind == "logsigmoid":
                cols.append(logit_np(np.log(xj), math.log(lo), math.log(hi)))
            else:
                cols.append(xj)
        return np.stack(cols, axis=-1)

    def _rows(self):
        return zip(self.names, self.lo, self.hi, self.kinds, strict=True)

    def as_dict(self, values) -> dict[str, float]:
        """``{name: float}`` from a ``(k,)`` vector of values."""
        v = np.asarray(values, dtype=np.float64)
        return {n: float(v[j]) for j, n in enumerate(self.names)}

    def apply(self, knobs: Knobs, values) -> Knobs:
        """``knobs`` with the tuned fields replaced by ``values`` ``(k,)`` (may be traced); a
        per-joint name sets one entry of its gain, made a ``(joints,)`` vector."""
        updates, vectors, logits = {}, {}, None
        for i, name in enumerate(self.names):
            base, j = split_joint(name)
            if j is None:
                updates[name] = values[i]
                continue
            if base == TAPS:
                if logits is None:
                    logits = jnp.asarray(_logits(knobs, name), jnp.result_type(values))
                logits = logits.at[j].set(values[i])
                continue
            if base not in vectors:
                vectors[base] = jnp.broadcast_to(
                    jnp.asarray(getattr(_part(knobs, base), base), jnp.result_type(values)),
                    (self.joints,))
            vectors[base] = vectors[base].at[j].set(values[i])
        out = replace_knobs(knobs, {**updates, **vectors})
        return out if logits is None else out._replace(kernel=knobs.kernel._replace(logits=logits))

    def initial(self, knobs: Knobs) -> np.ndarray:
        """The current values ``(k,)`` of the tuned fields in ``knobs``."""
        return np.array([_initial_value(knobs, n, self.joints) for n in self.names])

    def for_joints(self, n: int) -> ParamSpace:
        """This space on a plant of ``n`` joints (``ValueError`` for a joint index ≥ n)."""
        for name in self.names:
            base, j = split_joint(name)
            if j is not None and j >= n and base != TAPS:
                raise ValueError(f"{name!r}: joint {j} does not exist (the plant has {n}: "
                                 f"0..{n - 1})")
        has = any(split_joint(name)[1] is not None and split_joint(name)[0] != TAPS
                  for name in self.names)
        return dataclasses.replace(self, joints=n if has else 0)

    def gains(self, values, knobs: Knobs) -> dict[str, float | list[float]]:
        """The tuned values for a gains record: ``{name: float}``, a per-joint gain as the full
        ``(joints,)`` list (joints not tuned keep their value in ``knobs``)."""
        applied = self.apply(knobs, jnp.asarray(values, jnp.float64))
        out: dict[str, float | list[float]] = {}
        for name in self.names:
            base, j = split_joint(name)
            if base == TAPS:  # the kernel goes in the record's own ``kernel`` field
                continue
            x = np.asarray(getattr(_part(applied, base), base))
            out[base] = float(x) if j is None else [float(v) for v in x]
        return out

    @property
    def taps(self) -> tuple[int, ...]:
        """Indices of the free kernel's logits this space tunes (``taps@j``)."""
        return tuple(j for n in self.names for b, j in [split_joint(n)] if b == TAPS)

    def initial_u(self, values, margin: float = 0.01) -> tuple[np.ndarray, tuple[str, ...]]:
        """``u`` for starting values ``(k,)``, moving any on (or beyond) a bound inside.

        A bijection never reaches its bounds (λ_a = 1 is valid but is σ(∞)), so a start on a bound
        is moved to a fraction ``margin`` of the interval inside it (in the bijection's own
        coordinate). Returns ``(u, names moved)``.
        """
        x = np.array(values, dtype=np.float64)
        moved = []
        for j, (name, lo, hi, kind) in enumerate(self._rows()):
            if kind in ("sigmoid", "logsigmoid"):
                f = (lambda v: np.log(v)) if kind == "logsigmoid" else (lambda v: v)
                a, b = f(lo), f(hi)
                s = (f(max(x[j], 1e-300)) - a) / (b - a) if x[j] > 0 or kind == "sigmoid" else 0
                if not (margin <= s <= 1 - margin) and not (lo < x[j] < hi):
                    s = min(max(s, margin), 1 - margin)
                    x[j] = a + s * (b - a) if kind == "sigmoid" else np.exp(a + s * (b - a))
                    moved.append(name)
            elif kind == "log" and not x[j] > lo:
                x[j] = lo + margin * max(abs(lo), 1.0)
                moved.append(name)
        return self.to_unconstrained(x), tuple(moved)

    def describe(self) -> str:
        return ", ".join(
            f"{n} in ({lo:g}, {hi:g}) [{kind}]" for n, lo, hi, kind in self._rows()
        )


def param_space(
    names: Sequence[str],
    bounds: Mapping[str, tuple[float, float]] | None = None,
    kinds: Mapping[str, str] | None = None,
) -> ParamSpace:
    """Select parameters to tune by name; the others stay frozen.

    Args:
        names: non-empty, distinct real ``ControlParams`` fields or ``f_c``, ``Lambda_f`` (sensing)
            (``H`` is an integer: sweep it); ``Lambda@j`` is joint j's entry of a per-joint gain
            (:data:`PER_JOINT`; :func:`make_objective` sets the plant's joint count).
        bounds: optional ``{name: (lo, hi)}`` overriding :data:`DEFAULT_BOUNDS` (``lo < hi``,
            inside the field's valid range; ``hi`` may be ``inf``).
        kinds: optional ``{name: kind}`` choosing the bijection (default: ``logsigmoid`` for
            ``0 < lo < hi < inf``, ``sigmoid`` for ``lo = 0``, ``log`` for ``hi = inf``).

    Raises ``ValueError`` naming the bad name, interval or kind.
    """
    names = tuple(names)
    bounds, kinds = dict(bounds or {}), dict(kinds or {})
    if not names:
        raise ValueError("no parameters to tune: name at least one of " + ", ".join(VALID))
    if len(set(names)) != len(names):
        raise ValueError(f"parameter names must be distinct; got {', '.join(names)}")
    for name in (split_joint(n)[0] for n in names):
        if name == TAPS:
            continue
        if name in INTEGER_FIELDS:
            raise ValueError(f"{name} is an integer (memory length): sweep it, do not tune it")
        if name not in VALID:
            raise ValueError(f"unknown parameter {name!r}; tunable: {', '.join(VALID)}")
    bases = {split_joint(n)[0] for n in names}
    for base in bases & set(names):
        if any(split_joint(n) != (base, None) and split_joint(n)[0] == base for n in names):
            raise ValueError(f"{base} is tuned both as one gain and per joint: name one form")
    for name in list(bounds) + list(kinds):
        if name not in names and name not in bases:
            raise ValueError(f"bounds/kinds given for {name!r}, which is not tuned ({names})")
    lo_, hi_, kind_ = [], [], []
    for full in names:  # a per-joint name takes its own bounds, else its gain's
        name = split_joint(full)[0]
        free = (-math.inf, math.inf)  # a logit: any real number
        lo, hi = (float(b) for b in bounds.get(full, bounds.get(
            name, free if name == TAPS else DEFAULT_BOUNDS[name])))
        vlo, vhi = free if name == TAPS else VALID[name]
        if math.isnan(lo) or math.isnan(hi) or not lo < hi:
            raise ValueError(f"bounds of {name}: need lo < hi; got ({lo:g}, {hi:g})")
        if lo < vlo or hi > vhi:
            raise ValueError(
                f"bounds of {name} ({lo:g}, {hi:g}) leave its valid range [{vlo:g}, {vhi:g}]"
            )
        kind = kinds.get(full) or kinds.get(name) or _default_kind(lo, hi)
        if kind not in KINDS:
            raise ValueError(f"kind of {name} must be one of {', '.join(KINDS)}; got {kind!r}")
        if kind == "logsigmoid" and not (lo > 0 and math.isfinite(hi)):
            raise ValueError(f"kind logsigmoid for {name} needs 0 < lo < hi < inf")
        if kind == "sigmoid" and not math.isfinite(hi):
            raise ValueError(f"kind sigmoid for {name} needs a finite upper bound")
        if kind == "log" and math.isfinite(hi):
            raise ValueError(f"kind log for {name} needs hi = inf (use sigmoid or logsigmoid)")
        lo_.append(lo)
        hi_.append(hi)
        kind_.append(kind)
    return ParamSpace(names, tuple(lo_), tuple(hi_), tuple(kind_))


def parse_bounds(items: Sequence[str]) -> dict[str, tuple[float, float]]:
    """``["Lambda=1:200", ...]`` -> ``{"Lambda": (1.0, 200.0)}`` (CLI syntax; ``inf`` allowed)."""
    out = {}
    for item in items:
        name, sep, rest = item.partition("=")
        lo, sep2, hi = rest.partition(":")
        try:
            if not (sep and sep2):
                raise ValueError
            out[name.strip()] = (float(lo), float(hi))
        except ValueError:
            raise ValueError(f"--bounds expects NAME=LO:HI; got {item!r}") from None
    return out


def kernel_record(space: ParamSpace, knobs: Knobs) -> dict | None:
    """A gains record's ``kernel`` field for a tuned free kernel (``taps@j`` names in
    ``space``): ``{"kind": "taps", "taps": [C_ℓ for ℓ < min(H, M)]}``, the taps the rig runs;
    None when no kernel was tuned (the paper's)."""
    if not space.taps:
        return None
    H = int(round(float(np.asarray(knobs.control.H))))
    taps = np.asarray(fj.taps_from_logits(knobs.kernel.logits, H))
    return {"kind": "taps", "taps": [float(c) for c in taps[: min(H, taps.shape[-1])]]}
