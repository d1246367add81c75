"""CMA-ES on the batched objective: box coordinates, restarts that keep the basin (IPOP from the
best point). Two engines behind one ask/tell: the ``cmaes`` package (default; optuna's CMA-ES
backend) and pycma (the ``cma`` package)."""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Any

import numpy as np

from .._blackbox import finite_losses, sample_uniform
from ._populations import evaluate_in_chunks, evaluate_start, population_step
from ._quadratic_model import model_candidate
from ._solver import AbstractSolver

#: The legacy restart rule's patience: generations without a new best.
CMA_PATIENCE = 12
COORDINATES = ("box", "u")
RESTARTS = ("ipop", "halve")
ENGINES = ("cmaes", "pycma")
#: The default initial step in box coordinates: a third of every box. Measured on fpic tune's
#: default objective (docs/tuning.md, "issue 21"): with pycma, 1/6 (optuna's min range / 6)
#: stayed at the start for 10 s on one seed of three, 1/3 left it on every seed and ended level;
#: the cmaes package alone (round B's engine experiment, no restarts, 5 seeds, 10 s) reached a
#: median 0.271 at 1/6 and 0.212 at 1/3.
BOX_SIGMA0 = 1.0 / 3.0
#: Search-coordinate fractions kept off a bound (u = logit(s) must stay finite).
_EDGE = 1e-9
#: The evaluated points a model step keeps (the latest; the model fits those nearest the mean).
ARCHIVE = 1000


class _CmaesEngine:
    """The ``cmaes`` package's ``CMA`` (``SepCMA`` when diagonal) behind pycma's ask/tell/stop:
    ``ask() -> (popsize, n)``, ``tell(X, f)``, ``stop() -> {condition: bool}`` (pickles whole)."""

    def __init__(self, x, sigma, popsize, seed, lower, upper, diagonal):
        import cmaes

        bounds = None if lower is None else np.stack([lower, upper], axis=1)
        cls = cmaes.SepCMA if diagonal else cmaes.CMA
        with warnings.catch_warnings():
            # a population under 4 has μ = 1 and c_μ = 0: the package's negative weights
            # divide by it (an infinity it then clips; the strategy stays finite)
            warnings.simplefilter("ignore", RuntimeWarning)
            self.opt = cls(mean=np.asarray(x, np.float64), sigma=float(sigma), bounds=bounds,
                           population_size=int(popsize), seed=int(seed))

    def ask(self) -> np.ndarray:
        return np.array([self.opt.ask() for _ in range(self.opt.population_size)])

    def tell(self, X, f) -> None:
        self.opt.tell([(np.asarray(x), float(y)) for x, y in zip(X, f, strict=True)])

    def stop(self) -> dict:
        return {"tolfun": bool(self.opt.should_stop())}

    def distribution(self):
        """``(mean (k,), σ, B (k, k), D (k,))`` of the sampling distribution N(m, σ² B D² Bᵀ)."""
        B, D = self.opt._eigen_decomposition()
        return np.array(self.opt._mean), float(self.opt._sigma), np.array(B), np.array(D)

    # the package leaves its RandomState out of a pickle (and draws a fresh one) and stores the
    # covariance as a symmetrised triangle (not bit for bit): keep both as they are, so that a
    # resumed run samples exactly what the uninterrupted one would
    def __getstate__(self) -> dict:
        return {"opt": self.opt, "rng": self.opt._rng.get_state(),
                "C": getattr(self.opt, "_C", None)}

    def __setstate__(self, state: dict) -> None:
        self.opt = state["opt"]
        self.opt._rng.set_state(state["rng"])
        if state["C"] is not None:
            self.opt._C = state["C"]


@dataclasses.dataclass
class CMAState:
    """The engine's strategy (``cma.CMAEvolutionStrategy`` or :class:`_CmaesEngine`) and the
    restart bookkeeping (pickles whole)."""

    es: Any
    seed: int
    u0: np.ndarray
    start_loss: float
    popsize: int
    restarts: int = 0
    since: int = 0
    best: float = math.inf
    best_u: np.ndarray | None = None
    archive_x: list = dataclasses.field(default_factory=list)
    archive_f: list = dataclasses.field(default_factory=list)


def _bounded(space) -> np.ndarray:
    return np.array([k in ("sigmoid", "logsigmoid") for k in space.kinds])


def to_search(space, coordinates: str, u) -> np.ndarray:
    """Unconstrained ``u (..., k)`` -> the search coordinates: a bounded parameter's fraction
    of its box, σ(u) ∈ (0, 1) (of its log box for a log-sigmoid one), with ``"box"``; else u."""
    u = np.asarray(u, np.float64)
    if coordinates == "u":
        return u
    return np.where(_bounded(space), 1.0 / (1.0 + np.exp(-u)), u)


def from_search(space, coordinates: str, x) -> np.ndarray:
    """The inverse of :func:`to_search` (a fraction on a bound is moved just inside)."""
    x = np.asarray(x, np.float64)
    if coordinates == "u":
        return x
    s = np.clip(x, _EDGE, 1 - _EDGE)
    return np.where(_bounded(space), np.log(s) - np.log1p(-s), x)


@dataclasses.dataclass(frozen=True)
class CMAES(AbstractSolver):
    """CMA-ES from the start, the start the first mean.

    Attributes:
        popsize: candidates per generation (≥ 2), evaluated in one vmapped batch (a grown
            IPOP population in batches of this size: one compilation).
        sigma0: the initial step in the search coordinates (> 0); default
            :data:`BOX_SIGMA0` (a third of each box) with ``coordinates="box"``, 1 in u.
        coordinates: "box" (default): a bounded parameter is searched as its fraction of its
            box (of its log box for a log-scaled one), the box a hard bound of the search, so
            one σ means the same share of every range; "u": the unconstrained coordinates of
            the objective (a logistic squeeze of each box: one σ is a wide step at the box's
            middle and a tiny one near its ends).
        diagonal: sep-CMA-ES (a diagonal covariance, O(k) per sample: for many parameters).
        restarts: "ipop" (default): when cma stops (tolfun, tolx, stagnation) or after
            ``patience`` generations without a new best, a fresh strategy starts from the best
            point so far with ``sigma0`` and the population doubled (IPOP's growth, from the
            incumbent, so the basin next to a good start is kept); "halve": from the best
            point with half the previous step at the same population, or, while nothing has
            beaten the start, from a uniform point (the rule before IPOP).
        patience: generations without a new best before a restart (≥ 1); default
            ``10 + ⌈30 k / popsize⌉`` for "ipop" (k parameters), 12 for "halve".
        max_popsize_factor: IPOP's population grows to at most this multiple of ``popsize``.
        model_step: replace one candidate of each generation by the minimiser of a quadratic
            model of the loss fitted to the evaluated points nearest the mean, inside a trust
            region of the distribution (:mod:`tuning.solvers._quadratic_model`; lq-CMA-ES's
            surrogate used to propose, not to rank); needs ``engine="cmaes"``, not diagonal.
            Off by default: it reaches the floor of a smooth ellipsoid many times sooner, but on
            ``fpic tune``'s default objective it measured worse after 200 evaluations (median
            0.237 over ten seeds, against 0.19–0.23 without) and level after 400
            (docs/tuning.md, issue 21's round C).
        engine: "cmaes" (default): the ``cmaes`` package (optuna's backend; its box handling
            resamples a candidate outside the box and clips it at last); "pycma": the ``cma``
            package (a smooth transformation onto the box). Measured on ``fpic tune``'s default
            objective, 5 seeds, 10 s, σ₀ = 1/3 of the box (docs/tuning.md, issue 21's "Round
            B"): median best 0.218 with "cmaes", 0.294 with "pycma".
    """

    popsize: int = 8
    sigma0: float | None = None
    coordinates: str = "box"
    diagonal: bool = False
    restarts: str = "ipop"
    patience: int | None = None
    max_popsize_factor: int = 16
    engine: str = "cmaes"
    model_step: bool = False

    def __post_init__(self):
        if not (isinstance(self.popsize, int) and self.popsize >= 2):
            raise ValueError(f"popsize must be an integer ≥ 2; got {self.popsize!r}")
        if self.sigma0 is not None and not (isinstance(self.sigma0, (int, float))
                                            and math.isfinite(self.sigma0) and self.sigma0 > 0):
            raise ValueError(f"sigma0 must be > 0 (in the search coordinates) or None; got "
                             f"{self.sigma0!r}")
        if self.coordinates not in COORDINATES:
            raise ValueError(f"coordinates must be one of {', '.join(COORDINATES)}; got "
                             f"{self.coordinates!r}")
        if self.restarts not in RESTARTS:
            raise ValueError(f"restarts must be one of {', '.join(RESTARTS)}; got "
                             f"{self.restarts!r}")
        if self.patience is not None and not (isinstance(self.patience, int)
                                              and self.patience >= 1):
            raise ValueError(f"patience must be an integer ≥ 1 or None; got {self.patience!r}")
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {', '.join(ENGINES)}; got {self.engine!r}")
        if not isinstance(self.model_step, bool):
            raise ValueError(f"model_step must be True or False; got {self.model_step!r}")
        if self.model_step and (self.engine != "cmaes" or self.diagonal):
            raise ValueError("model_step needs engine='cmaes' with a full covariance "
                             "(diagonal=False)")
        if not (isinstance(self.max_popsize_factor, int) and self.max_popsize_factor >= 1):
            raise ValueError(f"max_popsize_factor must be an integer ≥ 1; got "
                             f"{self.max_popsize_factor!r}")

    @property
    def name(self) -> str:
        return "sep-cmaes" if self.diagonal else "cmaes"

    def _sigma0(self) -> float:
        if self.sigma0 is not None:
            return float(self.sigma0)
        return BOX_SIGMA0 if self.coordinates == "box" else 1.0

    def _patience(self, k: int) -> int:
        if self.patience is not None:
            return self.patience
        return CMA_PATIENCE if self.restarts == "halve" else 10 + math.ceil(30 * k / self.popsize)

    def _strategy(self, space, u, sigma, popsize, seed, restarts):
        x = to_search(space, self.coordinates, u)
        seed = int(seed) + 1 + 1000 * restarts
        b = _bounded(space) if self.coordinates == "box" else np.zeros(x.size, bool)
        if x.size == 1:  # both engines need ≥ 2 dimensions: pad with a dummy coordinate
            x, b = np.concatenate([x, [0.5]]), np.concatenate([b, [False]])
        if self.engine == "cmaes":
            lower = np.where(b, 0.0, -np.inf) if b.any() else None
            return _CmaesEngine(x, sigma, popsize, seed, lower, np.where(b, 1.0, np.inf),
                                self.diagonal)
        import cma

        opts: dict[str, Any] = {"popsize": int(popsize), "verbose": -9, "seed": seed}
        if self.diagonal:
            opts["CMA_diagonal"] = True
        if b.any():
            opts["bounds"] = [[0.0 if bj else None for bj in b], [1.0 if bj else None for bj in b]]
        return cma.CMAEvolutionStrategy(x, sigma, opts)

    def init(self, problem, u0, seed, budget):
        start = evaluate_start(problem, u0, self.popsize)
        es = self._strategy(problem.space, u0, self._sigma0(), self.popsize, seed, 0)
        return CMAState(es, seed, np.asarray(u0), start.loss, self.popsize), start

    def step(self, problem, state, clock):
        X = np.asarray(state.es.ask())
        k = state.u0.size
        if self.model_step:
            X[-1] = self._model_candidate(problem, state, X)
        U = from_search(problem.space, self.coordinates, X[:, :k])
        f = evaluate_in_chunks(problem.batch(self.popsize), U, self.popsize)
        state.es.tell(list(X), list(finite_losses(f)))
        if self.model_step:
            state.archive_x = (state.archive_x + list(X))[-ARCHIVE:]
            state.archive_f = (state.archive_f + list(np.asarray(f, np.float64)))[-ARCHIVE:]
        s = population_step(U, f)
        if np.isfinite(s.loss) and s.loss < state.best:
            state.best, state.best_u, state.since = s.loss, s.u, 0
        else:
            state.since += 1
        stop = state.es.stop()
        if state.since >= self._patience(k) or any(stop.get(c) for c in
                                                   ("tolfun", "tolx", "tolstagnation",
                                                    "tolflatfitness", "tolupsigma")):
            self._restart(problem, state)
        return state, s._replace(info={"restarts": state.restarts, "popsize": state.popsize})

    def _model_candidate(self, problem, state, X) -> np.ndarray:
        """The model's proposal in the search coordinates (the width of the generation ``X``,
        a padded dummy coordinate included), clipped into the box; ``X``'s last sample while
        the archive is too small for a model."""
        mean, sigma, B, D = state.es.distribution()
        x = model_candidate(state.archive_x, state.archive_f, mean, sigma, B, D)
        if x is None:
            return X[-1]
        k = state.u0.size
        if self.coordinates == "box":
            x[:k] = np.where(_bounded(problem.space), np.clip(x[:k], 0.0, 1.0), x[:k])
        return x

    def _restart(self, problem, state):
        state.restarts, state.since = state.restarts + 1, 0
        if self.restarts == "ipop":  # from the incumbent, the population doubled
            start = state.best_u if state.best_u is not None and state.best <= state.start_loss \
                else state.u0
            state.popsize = min(2 * state.popsize, self.max_popsize_factor * self.popsize)
            state.es = self._strategy(problem.space, start, self._sigma0(), state.popsize,
                                      state.seed, state.restarts)
        elif state.best < state.start_loss:  # "halve": the best point with a finer step
            state.es = self._strategy(problem.space, state.best_u,
                                      self._sigma0() * 0.5 ** state.restarts, state.popsize,
                                      state.seed, state.restarts)
        else:  # nothing has beaten the start: a uniform point of the space
            rng = np.random.default_rng([int(state.seed), state.restarts])
            x = sample_uniform(problem.space, state.u0, 1, rng)[0]
            state.es = self._strategy(problem.space, x, self._sigma0(), state.popsize,
                                      state.seed, state.restarts)

    def stats(self, state):
        return {"restarts": state.restarts, "popsize": state.popsize}
