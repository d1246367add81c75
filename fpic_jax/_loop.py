"""The closed loop: one pure step composing the parts, scanned over the horizon (brax-style).

``ClosedLoop`` holds the static structure (which parts, δt, horizon, buffer length); ``LoopParams``
holds every traced value. ``rollout(loop, params, key)`` is pure and jit/grad/vmap-able, and
resumable: ``rollout(loop, params, state=r.state, start=i)`` goes on from a carried state.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax.ad_checkpoint import checkpoint_name
from jax.flatten_util import ravel_pytree

from ._adjoint import RING_SUM, STEP_FLAGS, ProbedWeights, weights_adjoint
from ._kernel_soe import Soe, SoeState, probed_soe
from ._kinematic import BlockInput, block_kernel, block_weights, prepare_block, ramp_gains
from ._params import LoopParams, as_dtype
from ._parts import CONTRACTS, Block, Deformation, Model, Plant, Reference, Sensing, check_part
from ._plant import PlantState, integrate, plant_state
from ._reference import sample
from ._sensing import measure, prepare_sensing
from ._status import ERROR_MASK, Status
from ._trig import TRIG
from ._trig import using as trig_using
from ._weights import Ring, ring_weights


@dataclasses.dataclass(frozen=True)
class ClosedLoop:
    """Static structure of a closed loop (hashable: a ``jit`` static argument).

    Each part is checked against its contract (a ``typing.Protocol``, named below) when the loop
    is built: a ``TypeError`` names a part and the members it lacks.

    Attributes:
        plant: the exact plant (:class:`Plant`: ``accel``, ``saturated``, ``n``).
        block: kinematic block (:class:`Block`: PID, WS, WSPD, FOCTC).
        deformation: :class:`Deformation`: Rotation, LinearFPI or NoDeformation.
        model: controller model (:class:`Model`: InverseDynamics, Affine, Identity).
        sensing: :class:`Sensing`: ExactSensing, NoisySensing or EncoderSensing.
        reference: nominal trajectory (:class:`Reference`).
        dt: control period δt [s].
        n_steps: number of control steps N.
        substeps: plant integration steps per control period.
        h_max: static history buffer length (≥ every H used).
        max_error: |e| [rad] above which the run is declared diverged.
        checkpoint: steps per rematerialised chunk for reverse mode (0 = plain scan).
        truncate: gradient truncation window [steps]: every ``truncate`` steps the derivative
            of the carried state is cut (``stop_gradient``), so a gradient sees each window's
            own sensitivity and not the chaotic growth over the whole horizon (truncated
            backpropagation through time; biased, lower variance). Values are unchanged.
            0 = the exact gradient.
        dtype: "float64" (default) or "float32".
        weights_adjoint: reverse mode through the block's weighted sum (exact, taps, soe) and
            its weights without storing the history per step (``fpic_jax._adjoint``): the
            weights' gradient by a probe and one FFT correlation, the history's by a ring of
            pending cotangents, each step rematerialised from its packed carry. Reverse mode
            only (``jax.grad``, ``vjp``; ``jacfwd`` raises), a whole run from step 0, the final
            state's history without a derivative. Values unchanged; gradients equal plain
            autodiff's to rounding.
        trig: the parts' sin and cos inside :func:`rollout`: ``"libm"`` (the C library's,
            bit for bit as before) or ``"poly"`` (``fpic_jax._trig.sincos``: range reduction
            and polynomials compiled inline, within 2 ulp of libm; a lone PUMA rollout 1.35×
            faster, a batch not). Opt-in: results change in the last bits.
    """

    plant: Plant
    block: Block
    deformation: Deformation
    model: Model
    sensing: Sensing
    reference: Reference
    dt: float
    n_steps: int
    substeps: int = 1
    h_max: int = 200
    max_error: float = 100.0
    checkpoint: int = 0
    truncate: int = 0
    dtype: str = "float64"
    weights_adjoint: bool = False
    trig: str = "libm"

    def __post_init__(self):
        if self.trig not in TRIG:
            raise ValueError(f"trig must be one of {', '.join(TRIG)}; got {self.trig!r}")
        for role in CONTRACTS:
            check_part(role, getattr(self, role))
        if self.weights_adjoint and not hasattr(self.block, "kernel"):
            raise ValueError(f"weights_adjoint applies to a block with a weighted sum (ws, wspd, "
                             f"foctc); the block {self.block.name} has none")

    @property
    def n(self) -> int:
        return self.plant.n

    def replace(self, **changes) -> ClosedLoop:
        return dataclasses.replace(self, **changes)


class Trajectory(NamedTuple):
    """Per-step records, time-major. Row i holds control step i (see docs/choices.md)."""

    t: Any  #: (N,) [s]
    q_nom: Any  #: (N, n) q^N(t_i) [rad]
    q: Any  #: (N, n) plant position at t_i [rad]
    qd: Any  #: (N, n) plant velocity at t_i [rad/s]
    e: Any  #: (N, n) q^N − q at t_i [rad]
    e_meas: Any  #: (N, n) error the controller saw [rad]
    qd_meas: Any  #: (N, n) velocity the controller saw (filtered on the rig) [rad/s]
    qdd_meas: Any  #: (N, n) q̈^S(t_{i−1}) the deformation saw (filtered on the rig) [rad/s²]
    Q: Any  #: (N, n) control force / PWM of step i
    qdd_des: Any  #: (N, n) q̈^Des(t_i) [rad/s²]
    qdd_def: Any  #: (N, n) q̈^Def(t_i)
    qdd: Any  #: (N, n) acceleration realised in step i [rad/s²]
    angle: Any  #: (N,) abstract-rotation angle λ_a·φ [rad]


class Rollout(NamedTuple):
    """A run's records and outcome, and the state to resume it from."""

    trajectory: Trajectory
    status: Any  #: int32 bit flags (Status)
    status_step: Any  #: int32 first step with an error flag, −1 if none
    #: :class:`LoopState` after the last step: ``rollout(..., state=r.state, start=...)`` resumes
    state: Any = None


class LoopState(NamedTuple):
    """The scan carry: plant, sensing, block and deformation states, status and its step."""

    plant: PlantState
    sensing: Any
    block: Any
    deformation: Any
    status: Any
    status_step: Any


class StepInputs(NamedTuple):
    """Per-step inputs (leading axis = steps): index, time, q^N, q̇^N, q̈^N, q^N(t_{i+1}), noise."""

    i: Any
    t: Any
    q_nom: Any
    qd_nom: Any
    qdd_nom: Any
    q_nom_next: Any
    noise: Any


def initial_state(loop: ClosedLoop, params: LoopParams) -> LoopState:
    """The state before step 0 (plant at ``q0``, ``qd0``; empty histories; status OK)."""
    dtype = jnp.dtype(loop.dtype)
    n = loop.n
    q0 = jnp.broadcast_to(jnp.asarray(params.q0, dtype), (n,))
    qd0 = jnp.broadcast_to(jnp.asarray(params.qd0, dtype), (n,))
    return LoopState(
        plant=plant_state(loop.plant, params.plant, q0, qd0),
        sensing=loop.sensing.init(params.sensing, n, dtype),
        block=loop.block.init(n, loop.h_max, dtype),
        deformation=loop.deformation.init(n, dtype),
        status=jnp.zeros((), jnp.int32),
        status_step=jnp.full((), -1, jnp.int32),
    )


def step_inputs(loop: ClosedLoop, params: LoopParams, key=None, start=0, length=None) -> StepInputs:
    """Inputs of steps ``start … start+length−1`` (default: the whole horizon).

    ``start`` may be traced (streaming a run chunk by chunk). The noise of a chunk (``length``
    given) is drawn from ``fold_in(key, start)``, else from ``key``.
    """
    if loop.sensing.needs_noise and key is None:
        raise ValueError(
            "key: noisy sensing needs an explicit jax.random key (jax.random.key(0)); "
            "a batch needs one key per element"
        )
    dtype = jnp.dtype(loop.dtype)
    N, n = (loop.n_steps if length is None else length), loop.n
    i = jnp.asarray(start, jnp.int32) + jnp.arange(N, dtype=jnp.int32)
    times = jnp.concatenate([i, i[-1:] + 1]).astype(dtype) * loop.dt
    q_nom, qd_nom, qdd_nom = sample(loop.reference, params.reference, times)
    noise = None
    if loop.sensing.needs_noise:
        chunk_key = key if length is None else jax.random.fold_in(key, start)
        noise = jax.random.normal(chunk_key, (N, n), dtype)
    return StepInputs(i, times[:N], q_nom[:N], qd_nom[:N], qdd_nom[:N], q_nom[1:], noise)


#: Per-joint columns of a step's record, in order; the angle follows them.
RECORDED_FIELDS = (
    "q",
    "qd",
    "e",
    "e_meas",
    "qd_meas",
    "qdd_meas",
    "Q",
    "qdd_des",
    "qdd_def",
    "qdd",
)


def step(
    loop: ClosedLoop, params: LoopParams, aux, carry: LoopState, x: StepInputs, sensing_aux=None
):
    """One control step: measure → kinematic block → deformation → model → plant.

    Pure: ``(carry, inputs) -> (carry, record)``; the record is one flat vector (one write per
    step) unpacked by :func:`rollout`. From the first error flag on, the records are NaN and
    ``status``/``status_step`` say why and where. ``aux``: the block's per-run constants;
    ``sensing_aux``: the sensing's (``prepare_sensing``; None = computed here, every step).
    """
    first = x.i == 0
    sens_state, meas = measure(
        loop.sensing, params.sensing, sensing_aux, carry.sensing, carry.plant, x.noise, first,
        loop.dt,
    )
    e_meas = x.q_nom - meas.q
    gains = ramp_gains(params.control, x.i)
    block_state, qdd_des = loop.block.step(
        gains,
        aux,
        carry.block,
        BlockInput(e_meas, x.qd_nom - meas.qd, meas.q, x.q_nom_next, x.qdd_nom, x.i, first),
        loop.dt,
    )
    def_state, qdd_def, angle, r_exceeded = loop.deformation.step(
        gains, carry.deformation, qdd_des, meas.qdd_prev, first
    )
    Q = loop.model.force(params.model, meas.q, meas.qd, qdd_def)
    plant = integrate(loop.plant, params.plant, carry.plant, Q, loop.dt, loop.substeps)
    e = x.q_nom - carry.plant.q

    fields = dict(
        q=carry.plant.q,
        qd=carry.plant.qd,
        e=e,
        e_meas=e_meas,
        qd_meas=meas.qd,
        qdd_meas=meas.qdd_prev,
        Q=Q,
        qdd_des=qdd_des,
        qdd_def=qdd_def,
        qdd=plant.qdd,
    )
    columns = [fields[k] for k in RECORDED_FIELDS]
    record = jnp.concatenate(columns + [angle[None], plant.q, plant.qd])
    flags = (
        jnp.where(jnp.all(jnp.isfinite(record)), 0, int(Status.NONFINITE))
        | jnp.where(jnp.any(jnp.abs(e) > loop.max_error), int(Status.DIVERGED), 0)
        | jnp.where(r_exceeded, int(Status.R_EXCEEDED), 0)
        | jnp.where(loop.plant.saturated(params.plant, Q), int(Status.SATURATED), 0)
    ).astype(jnp.int32)
    flags = checkpoint_name(flags, STEP_FLAGS)  # saved, not recomputed, by weights_adjoint
    was_stopped = (carry.status & ERROR_MASK) != 0
    stop = was_stopped | ((flags & ERROR_MASK) != 0)
    status = carry.status | jnp.where(was_stopped, 0, flags)
    status_step = jnp.where(stop & ~was_stopped, x.i, carry.status_step).astype(jnp.int32)
    record = jnp.where(stop, jnp.nan, record[: len(RECORDED_FIELDS) * loop.n + 1])
    return LoopState(plant, sens_state, block_state, def_state, status, status_step), record


def unpack_records(records, xs: StepInputs, n: int) -> Trajectory:
    """Split the ``(N, len(RECORDED_FIELDS)·n + 1)`` records of :func:`step` into a Trajectory."""
    cols = {k: records[:, j * n : (j + 1) * n] for j, k in enumerate(RECORDED_FIELDS)}
    return Trajectory(t=xs.t, q_nom=xs.q_nom, angle=records[:, -1], **cols)


def _scan(f, carry, xs, length: int, chunk: int):
    """``lax.scan`` of ``length`` steps; ``chunk > 0`` rematerialises chunks in reverse mode."""
    if chunk <= 0 or chunk >= length:
        return jax.lax.scan(f, carry, xs, length=length)
    n_chunks, rest = divmod(length, chunk)
    head = jax.tree_util.tree_map(
        lambda a: a[: n_chunks * chunk].reshape((n_chunks, chunk) + a.shape[1:]), xs
    )

    @functools.partial(jax.checkpoint, prevent_cse=False)
    def run_chunk(c, xs_chunk):
        return jax.lax.scan(f, c, xs_chunk, length=chunk)

    carry, ys = jax.lax.scan(run_chunk, carry, head, length=n_chunks)
    ys = jax.tree_util.tree_map(lambda a: a.reshape((n_chunks * chunk,) + a.shape[2:]), ys)
    if rest:
        tail = jax.tree_util.tree_map(lambda a: a[n_chunks * chunk :], xs)
        carry, ys_tail = jax.lax.scan(f, carry, tail, length=rest)
        ys = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), ys, ys_tail)
    return carry, ys


def _cut_gradient(carry, i, window: int):
    """``carry`` with its derivative cut at steps i = window, 2·window, ... (values unchanged)."""
    cut = (i % window == 0) & (i > 0)

    def one(a):
        if not jnp.issubdtype(jnp.result_type(a), jnp.inexact):
            return a
        return jnp.where(cut, jax.lax.stop_gradient(a), a)

    return jax.tree_util.tree_map(one, carry)


def _body(loop, params, aux, sens):
    """The scan's body ``(carry, inputs) -> (carry, record)`` (gradient cut every
    ``loop.truncate`` steps when > 0)."""
    if loop.truncate > 0:
        return lambda c, x: step(loop, params, aux, _cut_gradient(c, x.i, loop.truncate), x, sens)
    return lambda c, x: step(loop, params, aux, c, x, sens)


def _adjoint_scan(loop, params, sens, xs, carry0):
    """The scan with :func:`fpic_jax._adjoint.weights_adjoint` for the block kernel's weights.

    Each step is rematerialised in the reverse pass (``jax.checkpoint``) from the carry and its
    weighted sum (:data:`~fpic_jax._adjoint.RING_SUM`), so that what a step saves does not grow
    with the history: the carry without its history (the ring buffer; soe's exponential sums
    too), its floats packed as one vector (one saved row a step, not one per leaf). The
    history's primal values are never needed again: a ring's cotangent is a ring of the sums'
    cotangents (:func:`~fpic_jax._adjoint.push_window_sum`) and soe's recursion is linear with
    constant rates; the final history's derivative is cut."""
    kernel = block_kernel(loop.block)
    c = block_weights(loop.block, params, loop.dt, loop.h_max)
    h = c.shape[0]
    width, slots = _pack(carry0)[0][2][0].shape  # the (pushed) ring buffer's
    saved = jax.checkpoint_policies.save_only_these_names(RING_SUM, STEP_FLAGS)

    def run(c, args, probes):
        params, sens, xs, carry0 = args
        start, unpack = _pack(carry0)
        if isinstance(kernel, Soe):
            aux = prepare_block(loop.block, params, loop.dt, loop.h_max)
            probed = lambda probe: probed_soe(aux, probe)
        else:
            w, forward = ring_weights(c), jnp.concatenate([c, c])
            probed = lambda probe: ProbedWeights(w.doubled, w.tail, probe, forward)

        def f(packed, xp):
            x, probe = xp
            cy, rec = _body(loop, params, probed(probe), sens)(unpack(*packed), x)
            packed = _pack(cy)[0]
            pushed = jax.lax.dynamic_slice_in_dim(packed[2][0], x.i % slots, 1, 1)[:, 0]
            return packed, (rec, jax.lax.stop_gradient(pushed))  # read by the correlation only

        f = jax.checkpoint(f, prevent_cse=False, policy=saved)
        packed, (records, pushed) = _scan(f, start, (xs, probes), loop.n_steps, loop.checkpoint)
        history = jax.tree_util.tree_map(jax.lax.stop_gradient, packed[2])
        return (unpack(packed[0], packed[1], history), records), pushed

    g = weights_adjoint(run, (loop.n_steps, width), jnp.dtype(loop.dtype), h)
    return g(c, (params, sens, xs, carry0))


def _is_history(z) -> bool:
    return isinstance(z, (Ring, SoeState))


def _pack(carry: LoopState):
    """``((vector, integers, history), unpack)``: the carry's floating-point leaves but its
    kernel's history raveled into one vector, its integer leaves (status, status step) as they
    are, the history apart (``(ring buffer,)``, soe's ``(ring buffer, sums)``: the buffer of
    pushed samples first), and the inverse ``unpack(vector, integers, history)``."""
    def hollow(z):
        empty = lambda a: jnp.zeros(a.shape[:1] + (0,), a.dtype)
        if isinstance(z, SoeState):
            return SoeState(hollow(z.ring), empty(z.s))
        return z._replace(buf=empty(z.buf))

    def history_of(z):
        return (z.ring.buf, z.s) if isinstance(z, SoeState) else (z.buf,)

    def fill(z, history):
        if isinstance(z, SoeState):
            return SoeState(z.ring._replace(buf=history[0]), history[1])
        return z._replace(buf=history[0])

    found = [z for z in jax.tree_util.tree_leaves(carry.block, is_leaf=_is_history)
             if _is_history(z)]
    history = history_of(found[0])
    rest = carry._replace(block=jax.tree_util.tree_map(
        lambda z: hollow(z) if _is_history(z) else z, carry.block, is_leaf=_is_history))
    leaves, tree = jax.tree_util.tree_flatten(rest)
    floating = [jnp.issubdtype(jnp.result_type(a), jnp.inexact) for a in leaves]
    vector, unravel = ravel_pytree([a for a, f in zip(leaves, floating, strict=True) if f])
    integers = tuple(a for a, f in zip(leaves, floating, strict=True) if not f)

    def unpack(vector, integers, history):
        floats, ints = iter(unravel(vector)), iter(integers)
        cy = tree.unflatten([next(floats) if f else next(ints) for f in floating])
        return cy._replace(block=jax.tree_util.tree_map(
            lambda z: fill(z, history) if _is_history(z) else z, cy.block, is_leaf=_is_history))

    return (vector, integers, history), unpack


def rollout(loop: ClosedLoop, params: LoopParams, key=None, *, state=None, start=0) -> Rollout:
    """Simulate ``loop.n_steps`` steps of ``loop`` with ``params``, from step ``start`` (pure).

    Args:
        key: PRNG key, used by noisy sensing.
        state: the :class:`LoopState` before step ``start`` (a previous run's ``Rollout.state``);
            default :func:`initial_state`.
        start: index of the first step (may be traced: one compile serves every chunk).

    Resuming is exact: ``r1 = rollout(loop.replace(n_steps=a), p)`` then
    ``rollout(loop.replace(n_steps=b), p, state=r1.state, start=a)`` gives the records and state
    of one ``a + b`` step rollout, bit for bit where both run alike (both eagerly, or both
    jitted with ``params`` an argument: XLA folds closed-over constants differently in the last
    bit). Noise: without ``state`` the ``(n_steps, n)`` noise is drawn from ``key``; with
    ``state`` (a chunk) from ``fold_in(key, start)``, as :func:`step_inputs` draws a chunk's, so
    a noisy run resumed in chunks sees other draws (of the same distribution) than one rollout.
    No validation here (use :func:`fpic_jax.simulate`).
    """
    if loop.weights_adjoint and (state is not None or not (isinstance(start, int) and start == 0)):
        raise ValueError("weights_adjoint needs a whole run from step 0 (no state=, start=)")
    with trig_using(loop.trig):
        return _rollout(loop, params, key, state, start)


def _rollout(loop, params, key, state, start) -> Rollout:
    dtype = jnp.dtype(loop.dtype)
    params = as_dtype(params, dtype)
    aux = prepare_block(loop.block, params, loop.dt, loop.h_max)
    sens = prepare_sensing(loop.sensing, params.sensing, loop.dt)  # once per run
    xs = step_inputs(loop, params, key, start, None if state is None else loop.n_steps)
    carry = initial_state(loop, params) if state is None else state
    if loop.weights_adjoint:
        carry, records = _adjoint_scan(loop, params, sens, xs, carry)
    else:
        carry, records = _scan(_body(loop, params, aux, sens), carry, xs, loop.n_steps,
                               loop.checkpoint)
    return Rollout(unpack_records(records, xs, loop.n), carry.status, carry.status_step, carry)
