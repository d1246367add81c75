"""Scenario sets: one shared :class:`fpic_jax.ClosedLoop` and a batch of :class:`LoopParams`.

Loads differ only in the plant's ``D_s``, model-mismatch draws only in plant parameters, noise
seeds only in the PRNG key: all share one loop, so a set is evaluated with one ``vmap``. The
set-point and trajectory experiments have different references and horizons: separate sets.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import fpic_jax as fj

from ._space import Knobs

#: Plant fields perturbed by a model-mismatch draw (relative log-normal spread).
MISMATCH_FIELDS = {
    "dc-motor": ("J", "tau_s", "omega0", "b", "tau_c"),
    "puma3": ("Theta1", "L2", "L3", "m2", "m3"),
}


#: Plausible magnitudes of the bench's effects (issue 24) for a tuner's draws: each drawn
#: uniformly in [0, hi] (deadband [PWM], τ_st [N·m]: a breakaway up to 2× the default τ_c,
#: supply sag [1], backlash [rad]); the current limit is a datasheet value, not drawn.
EFFECT_RANGES = {"deadband": 20.0, "tau_st": 0.03, "sag": 0.1, "backlash": 0.03}


@dataclasses.dataclass(frozen=True, eq=False)
class ScenarioSet:
    """A batch of B scenarios sharing one closed loop.

    Attributes:
        loop: the shared static structure.
        params: :class:`LoopParams` with a leading batch axis B on every leaf.
        labels: B names (``"load 1"``, ``"load 1 / draw 2"``, ...).
        experiment: ``"trajectory"`` or ``"setpoints"``.
        window: ``(t0, t1)`` [s] of the tracking terms and metrics (None = whole run).
        keys: ``(B,)`` PRNG keys for noisy sensing, or None.
        plant: ``"dc-motor"``, ``"puma3"`` (for reports).
    """

    loop: fj.ClosedLoop
    params: fj.LoopParams
    labels: tuple[str, ...]
    experiment: str = "trajectory"
    window: tuple[float | None, float | None] | None = None
    keys: Any = None
    plant: str = "dc-motor"

    @property
    def size(self) -> int:
        return len(self.labels)

    @property
    def knobs(self) -> Knobs:
        """The (unbatched) controller, sensing and kernel parameters of the first element."""
        first = lambda a: np.asarray(a)[0]  # noqa: E731
        p = self.params
        return Knobs(*jax.tree_util.tree_map(first, (p.control, p.sensing, p.kernel)))

    def take(self, indices) -> ScenarioSet:
        """The scenarios at ``indices`` (a sequence of distinct ints in [0, B)), in that order:
        the same loop, each element's plant, controller and key as they are here."""
        idx = _scenario_indices(indices, self.size)
        params = jax.tree_util.tree_map(lambda a: np.asarray(a)[idx], self.params)
        keys = None if self.keys is None else jnp.asarray(self.keys)[idx]
        return dataclasses.replace(self, params=params, labels=tuple(self.labels[i] for i in idx),
                                   keys=keys)

    def with_loop(self, **changes) -> ScenarioSet:
        return dataclasses.replace(self, loop=self.loop.replace(**changes))

    def with_control(self, **overrides) -> ScenarioSet:
        """Every element's controller parameters replaced by name (broadcast over the batch)."""
        c = self.params.control._replace(
            **{k: np.full((self.size,), float(v)) for k, v in overrides.items()}
        )
        return dataclasses.replace(self, params=self.params._replace(control=c))

    def rollout(self, knobs: Knobs | None = None) -> fj.Rollout:
        """vmapped rollout of every element; ``knobs`` (unbatched, may be traced) replaces every
        element's controller and sensing parameters (the batch keeps its plants and keys)."""

        params = self.params
        if knobs is not None:
            # batched like the rest (broadcast, the same values): a vmapped loop that mixes
            # unbatched gains with batched plants compiles to a step twice as slow on CPU
            batch = lambda a: jnp.broadcast_to(jnp.asarray(a), (self.size,) + jnp.shape(a))
            params = params._replace(
                control=jax.tree_util.tree_map(batch, knobs.control),
                sensing=jax.tree_util.tree_map(batch, knobs.sensing),
                kernel=params.kernel if knobs.kernel is None else jax.tree_util.tree_map(
                    batch, knobs.kernel))

        def one(p, k):
            return fj.rollout(self.loop, p, k)

        if self.size == 1:  # no batch of one (XLA drops its axis, and the mix with it)
            first = lambda tree: jax.tree_util.tree_map(lambda a: a[0], tree)
            r = one(first(params), None if self.keys is None else self.keys[0])
            return jax.tree_util.tree_map(lambda a: a[None], r)
        return jax.vmap(one, in_axes=(0, None if self.keys is None else 0))(params, self.keys)


def _scenario_indices(indices, size: int) -> np.ndarray:
    """``indices`` checked: a non-empty sequence of distinct integers in [0, size)."""
    idx = list(indices)
    if not idx or not all(isinstance(i, numbers.Integral) and 0 <= i < size for i in idx) \
            or len(set(idx)) != len(idx):
        raise ValueError(f"scenario indices must be distinct integers in [0, {size}); "
                         f"got {idx!r}")
    return np.asarray(idx, dtype=np.int64)


def _mismatch(plant_params, plant: str, spread: float, key):
    fields = MISMATCH_FIELDS[plant]
    z = jax.random.normal(key, (len(fields),))
    scale = np.exp(spread * np.asarray(z))
    pairs = zip(fields, scale, strict=True)
    new = {f: float(getattr(plant_params, f)) * float(s) for f, s in pairs}
    return plant_params._replace(**new)


def _effect_ranges(ranges) -> dict[str, float]:
    """``ranges`` (None: :data:`EFFECT_RANGES`) checked: effect names of the DC motor, each
    upper end a valid value of its parameter (``ValueError`` naming it)."""
    ranges = dict(EFFECT_RANGES if ranges is None else ranges)
    for name, hi in ranges.items():
        if name not in EFFECT_RANGES:
            raise ValueError(f"effect_ranges: {name!r} is not a drawn effect; valid: "
                             f"{', '.join(EFFECT_RANGES)}")
        fj.check_param(name, float(hi), f"effect_ranges[{name!r}]")
    return {k: float(v) for k, v in ranges.items()}


def _effects(plant_params, ranges: dict[str, float], key):
    """``plant_params`` with each effect of ``ranges`` drawn uniformly in ``[0, hi]``."""
    u = np.asarray(jax.random.uniform(key, (len(ranges),)))
    return plant_params._replace(**{k: hi * float(x)
                                    for (k, hi), x in zip(ranges.items(), u, strict=True)})


def _check_draws(mismatch_draws: int, mismatch_spread: float):
    if not (isinstance(mismatch_draws, int) and mismatch_draws >= 0):
        raise ValueError(f"mismatch_draws must be an integer ≥ 0; got {mismatch_draws!r}")
    if not (np.isfinite(mismatch_spread) and mismatch_spread >= 0):
        raise ValueError(f"mismatch_spread must be a finite number ≥ 0; got {mismatch_spread!r}")


def motor_scenarios(
    controller: str = "wspd",
    deformation: str = "rotation",
    *,
    loads: Sequence[str] = fj.LOAD_NAMES,
    experiment: str = "trajectory",
    T: float | None = None,
    window=None,
    mismatch_draws: int = 0,
    mismatch_spread: float = 0.1,
    seed: int = 0,
    h_max: int | None = None,
    checkpoint: int = 0,
    dither_draws: int = 0,
    effect_draws: int = 0,
    effect_ranges=None,
    **overrides,
) -> ScenarioSet:
    """The rig under each of ``loads`` (and ``mismatch_draws`` perturbed plants per load, and
    ``effect_draws`` rigs with the bench's effects per load).

    ``window`` defaults to :func:`fpic_jax.default_window` (10–45 s cut at the horizon for the
    trajectory, the whole run for set-points). ``mismatch_spread``
    is the std of the log of the relative perturbation of J, τ_s, ω₀, b, τ_c.
    ``dither_draws = K > 0`` runs every scenario K times, at the encoder grid phases
    ``(k + ½)/K − ½`` counts (stratified over one count: where the rig's count boundaries fall
    relative to the shaft is arbitrary), so a mean over the set is an expectation over the
    phase, continuous in the gains where one quantised run is not.
    ``effect_draws = K > 0`` adds, per load, K rigs with the bench's effects (issue 24) drawn
    uniformly in ``[0, hi]`` of ``effect_ranges`` (default :data:`EFFECT_RANGES`); the set's
    one loop then runs the plant those need (:func:`fpic_jax.motor_plant` at the ranges' upper
    ends: the two-mass plant when backlash is drawn, where the other scenarios' β = 0 is the
    stiff mesh without play: open loop within a tenth of an encoder count of the rigid plant).
    """
    loads = tuple(str(x) for x in loads)
    if not loads:
        raise ValueError("loads must name at least one of none, 1, 2")
    _check_draws(mismatch_draws, mismatch_spread)
    if not (isinstance(dither_draws, int) and dither_draws >= 0):
        raise ValueError(f"dither_draws must be an integer ≥ 0; got {dither_draws!r}")
    if not (isinstance(effect_draws, int) and effect_draws >= 0):
        raise ValueError(f"effect_draws must be an integer ≥ 0; got {effect_draws!r}")
    ranges = _effect_ranges(effect_ranges) if effect_draws else {}
    items, labels = [], []
    loop = None
    key = jax.random.key(seed)
    for load in loads:
        loop, params = fj.motor_scenario(
            controller,
            deformation,
            load=load,
            experiment=experiment,
            T=T,
            h_max=h_max,
            checkpoint=checkpoint,
            **overrides,
        )
        items.append(params)
        labels.append(f"load {load}")
        for d in range(mismatch_draws):
            key, sub = jax.random.split(key)
            drawn = _mismatch(params.plant, "dc-motor", mismatch_spread, sub)
            items.append(params._replace(plant=drawn))
            labels.append(f"load {load} / draw {d + 1}")
        for d in range(effect_draws):
            key, sub = jax.random.split(key)
            items.append(params._replace(plant=_effects(params.plant, ranges, sub)))
            labels.append(f"load {load} / effects {d + 1}")
    if effect_draws:
        loop = loop.replace(plant=fj.motor_plant(params.plant._replace(**ranges)))
    if dither_draws:
        items, labels = _dithered(items, labels, dither_draws)
    if window is None:
        window = fj.default_window("dc-motor", experiment, loop.n_steps * loop.dt)
    return ScenarioSet(loop, fj.stack_params(items), tuple(labels), experiment, window, None)


def _dithered(items, labels, K: int):
    """Every scenario at the K stratified encoder grid phases (see :func:`motor_scenarios`)."""
    phases = [(k + 0.5) / K - 0.5 for k in range(K)]
    out = [(p._replace(sensing=p.sensing._replace(dither=d)), f"{lab} / dither {k + 1}")
           for p, lab in zip(items, labels, strict=True) for k, d in enumerate(phases)]
    return [p for p, _ in out], [lab for _, lab in out]


def puma_scenarios(
    controller: str = "wspd",
    deformation: str = "rotation",
    *,
    T: float = 10.0,
    window=None,
    noise_sigma: float = 0.0,
    noise_seeds: Sequence[int] = (0,),
    mismatch_draws: int = 0,
    mismatch_spread: float = 0.1,
    seed: int = 0,
    h_max: int | None = None,
    checkpoint: int = 0,
    **overrides,
) -> ScenarioSet:
    """The PUMA arm: the Table I plant, ``mismatch_draws`` perturbed plants, each per noise seed.

    ``noise_sigma > 0`` uses noisy sensing with one key per seed in ``noise_seeds``.
    ``window`` defaults to :func:`fpic_jax.default_window` (``(1 s, T)``, past the initial
    transient, when T > 2 s).
    """
    _check_draws(mismatch_draws, mismatch_spread)
    loop, params = fj.puma_scenario(
        controller, deformation, T=T, noise_sigma=noise_sigma, h_max=h_max,
        checkpoint=checkpoint, **overrides,
    )
    plants, plabels = [params.plant], ["nominal"]
    key = jax.random.key(seed)
    for d in range(mismatch_draws):
        key, sub = jax.random.split(key)
        plants.append(_mismatch(params.plant, "puma3", mismatch_spread, sub))
        plabels.append(f"draw {d + 1}")
    seeds = tuple(noise_seeds) if noise_sigma > 0 else (None,)
    if not seeds:
        raise ValueError("noise_seeds must hold at least one seed")
    items, labels, keys = [], [], []
    for pl, lab in zip(plants, plabels, strict=True):
        for s in seeds:
            items.append(params._replace(plant=pl))
            labels.append(lab if s is None else f"{lab} / seed {s}")
            if s is not None:
                keys.append(jax.random.key(int(s)))
    if window is None:
        window = fj.default_window("puma3", "trajectory", T)
    stacked_keys = jnp.stack(keys) if keys else None
    return ScenarioSet(
        loop, fj.stack_params(items), tuple(labels), "trajectory", window, stacked_keys, "puma3"
    )
