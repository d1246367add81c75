"""The contracts of a closed loop's parts, as ``typing.Protocol`` classes.

A part is any static (hashable, e.g. a frozen dataclass) object with the members below; nothing
has to subclass anything. :class:`~fpic_jax.ClosedLoop` checks each part against its protocol
when it is built. All arrays are traced JAX arrays of the loop's dtype; ``n`` is the number of
joints; ``params`` is the part's own slice of :class:`~fpic_jax.LoopParams` (a traced pytree).

Every part may also define ``validate(params, loop, batch_dims=0)``: it checks its own
``params`` (``batch_dims`` leading batch axes) against ``loop`` (the :class:`ClosedLoop`) before
anything runs and raises ``ValueError`` naming the parameter and its valid range.
:func:`fpic_jax.validate` calls it after the generic checks (registry ranges, finiteness), so a
user's part is validated like a built-in one. It is optional: the generic checks still apply.
"""

from __future__ import annotations

import functools
import inspect
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:  # no import at run time: the parts' modules may import this one
    from ._deformation import DeformationStep
    from ._kinematic import BlockInput
    from ._plant import PlantState
    from ._sensing import Measurement


@runtime_checkable
class Plant(Protocol):
    """The exact plant ``M(q)·q̈ + h(q, q̇) = Q`` (params: ``LoopParams.plant``).

    Optional: ``inverse(params, q, qd, qdd) -> Q`` ``(n,)``, the inverse dynamics that
    :class:`~fpic_jax.InverseDynamics` uses when this plant is the controller's model; and
    ``check_state(params, q, batch_dims=0)``, the plant's physical plausibility at a state
    (``ValueError`` naming what is wrong; :class:`~fpic_jax.LagrangianPlant`: a symmetric
    positive definite ``M(q)``), which ``validate`` calls at the start state ``q0`` and
    identification at each log's first position.
    Optional, for a plant with hidden state (the backlash plant's motor side):
    ``init_internal(params, q, qd) -> internal`` (a pytree; ``()`` = none) and
    ``substep(params, q, qd, internal, Q, h) -> (q, qd, internal)``, one integration step
    ``h`` [s]; :func:`fpic_jax.integrate` then steps it instead of calling ``accel``, and the
    state travels in ``PlantState.internal`` (:func:`fpic_jax.plant_state` starts it).
    For identification to estimate that state per segment: ``n_hidden`` (its number of
    coordinates), ``init_internal(params, q, qd, hidden)`` and ``hidden_of(params, q,
    internal) -> hidden`` (the inverse, for start values carried from segment to segment).
    """

    n: int  #: number of joints (static)
    name: str  #: label; also the registry part whose plant parameters are range-checked

    def accel(self, params, q, qd, Q) -> Any:
        """Forward dynamics: ``q̈`` ``(n,)`` [rad/s²] at ``q`` [rad], ``qd`` [rad/s] ``(n,)``
        under the control force / PWM ``Q`` ``(n,)``."""

    def saturated(self, params, Q) -> Any:
        """Scalar bool: whether ``Q`` ``(n,)`` is beyond the actuator's limit."""


@runtime_checkable
class Block(Protocol):
    """Kinematic block: measured error → desired acceleration q̈^Des (params: ``ControlParams``,
    after the gain ramp)."""

    name: str

    def prepare(self, params, dt, h_max) -> Any:
        """Per-run constants (e.g. forgetting weights), computed once outside the scan.

        ``dt`` [s] and ``h_max`` [steps] are static; returns any pytree (``aux``).
        """

    def init(self, n, h_max, dtype) -> Any:
        """The state before step 0 (a pytree; histories of ``h_max`` rows)."""

    def step(self, params, aux, state, inp: BlockInput, dt) -> Any:
        """``(state, qdd_des)``: the next state and q̈^Des(t_i) ``(n,)`` [rad/s²]."""


@runtime_checkable
class Deformation(Protocol):
    """Adaptive deformation q̈^Des → q̈^Def (params: ``ControlParams``, after the gain ramp)."""

    name: str

    def init(self, n, dtype) -> Any:
        """The state before step 0 (a pytree)."""

    def step(self, params, state, A, B, first) -> DeformationStep:
        """One step from ``A`` = q̈^Des(t_i) and ``B`` = q̈^S(t_{i−1}) ``(n,)``; ``first``: step 0.

        Returns a :class:`~fpic_jax.DeformationStep` ``(state, qdd_def (n,), angle () [rad],
        r_exceeded () bool)``.
        """


@runtime_checkable
class Model(Protocol):
    """Controller model: q̈^Def → control force / PWM ``Q`` (params: ``LoopParams.model``)."""

    name: str

    def force(self, params, q, qd, qdd_def) -> Any:
        """``Q`` ``(n,)`` for the measured ``q`` [rad], ``qd`` [rad/s] and ``qdd_def`` ``(n,)``."""


@runtime_checkable
class Sensing(Protocol):
    """What the controller measures of the plant each step (params: ``SensingParams``).

    Optional: ``prepare(params, dt) -> aux``, per-run constants (filter coefficients) computed
    once outside the scan, as a :class:`Block`'s; a part that defines it is called as
    ``measure(params, state, plant_state, noise, first, dt, aux)``. Without it, ``measure``
    takes the six arguments below.
    """

    name: str
    needs_noise: bool  #: whether ``measure`` consumes a standard-normal ``(n,)`` sample per step

    def init(self, params, n, dtype) -> Any:
        """The state before step 0 (a pytree)."""

    def measure(
        self, params, state, plant_state: PlantState, noise, first, dt
    ) -> tuple[Any, Measurement]:
        """``(state, Measurement)`` at t_i from the plant state (``noise`` ``(n,)`` or None;
        ``first``: step 0; ``dt`` [s] static)."""


@runtime_checkable
class Reference(Protocol):
    """Nominal trajectory q^N(t), q̇^N and q̈^N by forward mode (``LoopParams.reference``)."""

    n: int  #: number of joints (static)
    name: str

    def position(self, params, t) -> Any:
        """q^N(t) ``(n,)`` [rad] at a scalar time ``t`` [s] (twice differentiable in ``t``)."""


#: Each part of a ClosedLoop and its contract, in field order.
CONTRACTS = {
    "plant": Plant,
    "block": Block,
    "deformation": Deformation,
    "model": Model,
    "sensing": Sensing,
    "reference": Reference,
}
_VALIDATE_DOC = """

    Optional: ``validate(params, loop, batch_dims=0)`` checks the part's own ``params``
    (``batch_dims`` leading batch axes) before anything runs: a ``ValueError`` naming the
    parameter and its valid range. :func:`fpic_jax.validate` calls it after the generic checks.
    """
for _contract in CONTRACTS.values():
    _contract.__doc__ = _contract.__doc__.rstrip() + _VALIDATE_DOC

#: The field of LoopParams that each part reads.
PARAMS_FIELD = {
    "plant": "plant",
    "block": "control",
    "deformation": "control",
    "model": "model",
    "sensing": "sensing",
    "reference": "reference",
}


@functools.cache
def _members(protocol) -> tuple[tuple[str, bool, str], ...]:
    """``(name, is a method, how it reads in a message)`` of each member of ``protocol``."""
    out = [(k, False, f"{k}: {v}") for k, v in vars(protocol).get("__annotations__", {}).items()]
    for k, f in vars(protocol).items():
        if inspect.isfunction(f) and not k.startswith("_"):
            args = list(inspect.signature(f).parameters)[1:]
            out.append((k, True, f"{k}({', '.join(args)})"))
    return tuple(out)


def _provides(part, name: str, method: bool) -> bool:
    return hasattr(part, name) and (not method or callable(getattr(part, name)))


def check_part(role: str, part) -> None:
    """``TypeError`` naming the part and the members of its contract that it lacks."""
    protocol = CONTRACTS[role]
    lacking = [
        text for name, method, text in _members(protocol) if not _provides(part, name, method)
    ]
    if lacking or not isinstance(part, protocol):
        raise TypeError(
            f"{role} part {type(part).__name__} lacks {', '.join(lacking) or 'its contract'} "
            f"(see fpic_jax.{protocol.__name__})"
        )


def validate_part(part, params, loop, batch_dims: int = 0) -> None:
    """``part.validate(params, loop, batch_dims=batch_dims)``, if the part defines it."""
    check = getattr(part, "validate", None)
    if check is not None:
        check(params, loop, batch_dims=batch_dims)


def validate_parts(loop, params, batch_dims: int = 0) -> None:
    """Each part of ``loop`` validates its own slice of ``params`` (:class:`LoopParams`)."""
    for role, field in PARAMS_FIELD.items():
        validate_part(getattr(loop, role), getattr(params, field), loop, batch_dims)
