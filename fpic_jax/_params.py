"""Parameter pytrees of a closed loop: every field is traced, so jit, grad and vmap reach it."""

from __future__ import annotations

import collections
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ._spec import PARAMS


def _attribute_doc(p) -> str:
    unit = f" [{p.unit}]" if p.unit not in ("", "1") else ""
    symbol = f"{p.symbol}, " if p.symbol and p.symbol != p.name else ""
    valid = "integer-valued float, " if p.kind == "integer" else ""
    return f"    {p.name}: {symbol}{p.meaning}{unit} ({valid}valid {p.interval_text()})."


def params_tuple(class_name: str, group: str, part: str | None = None, doc: str = "",
                 with_defaults: bool = True):
    """A NamedTuple class whose fields are the registry's ``group`` parameters (of ``part``).

    Field order, defaults (``with_defaults``: the registry's generic defaults) and the
    attribute docs all come from :data:`fpic_jax.PARAMS`; JAX treats the class as a pytree.
    """
    entries = PARAMS.group(group, part)
    defaults = [p.default for p in entries] if with_defaults else None
    cls = collections.namedtuple(class_name, [p.name for p in entries], defaults=defaults)
    lines = [doc, "", "Attributes (from fpic_jax.PARAMS):"] + [_attribute_doc(p) for p in entries]
    cls.__doc__ = "\n".join(lines)
    cls.__module__ = "fpic_jax"
    return cls


#: Controller parameters (kinematic block + deformation), all real scalars, traced.
ControlParams = params_tuple(
    "ControlParams",
    "control",
    doc="Controller parameters (kinematic block + deformation), all real scalars (traced).",
)
#: Sensing parameters (noise, filters, encoder), traced.
SensingParams = params_tuple("SensingParams", "sensing", doc="Sensing parameters (traced).")


class LoopParams(NamedTuple):
    """All traced parameters of a closed loop.

    Attributes:
        control: :class:`ControlParams`.
        plant: the exact plant's parameter pytree.
        model: the controller model's parameter pytree (approximate dynamics, affine or empty).
        sensing: :class:`SensingParams`.
        reference: the nominal trajectory's parameter pytree.
        q0, qd0: initial state ``(n,)`` [rad, rad/s].
        kernel: the weighted-sum kernel's traced parameters: ``()`` (exact, soe) or
            :class:`TapsParams` ``(M,)`` logits (taps; ``fj.default_kernel_params``).
    """

    control: ControlParams
    plant: Any
    model: Any
    sensing: SensingParams
    reference: Any
    q0: Any
    qd0: Any
    kernel: Any = ()


def as_dtype(tree, dtype):
    """Cast every floating leaf of ``tree`` to ``dtype`` (python scalars included)."""

    def cast(x):
        x = jnp.asarray(x)
        numeric = jnp.issubdtype(x.dtype, jnp.floating) or jnp.issubdtype(x.dtype, jnp.integer)
        return x.astype(dtype) if numeric else x

    return jax.tree_util.tree_map(cast, tree)
