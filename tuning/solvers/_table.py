"""``tune(method=…)`` and ``fpic tune --method``: the names of the solvers, a thin table.

Each entry builds a solver object from ``tune``'s keyword options; the solver checks them.
Adding a solver is one file and one line here.
"""

from __future__ import annotations

from collections.abc import Callable

from .._defaults import HYBRID_GLOBAL_SHARE, MF_FINE_SIGMA0, MF_FIRST_EVALS_PER_PARAM, MF_SHARE
from ._adabelief import AdaBelief
from ._cmaes import CMAES
from ._fidelity import ScenarioSubset
from ._gradient_descent import LBFGS, SGD, Adam, GradientDescent, check_rate
from ._gradients import gradients_from
from ._least_squares import LevenbergMarquardt
from ._multistart import MultiStart
from ._random_search import RandomSearch
from ._solver import AbstractSolver
from ._staged import Staged


def _gradient_options(o) -> dict:
    return dict(clip_norm=o["clip_norm"], gradients=gradients_from(o["mode"], o["checkpoint"]),
                smoothing=o["smoothing"], backtrack=o["backtrack"], fd_check=o["fd_check"])


def _lm(o) -> AbstractSolver:
    lm = LevenbergMarquardt(jacobian=o["jacobian"])
    return lm if o["starts"] == 1 else MultiStart(lm, starts=o["starts"])


def _with_optimizer(default: Callable) -> Callable:
    """A gradient method whose optax transformation ``optimizer=`` may replace."""

    def build(o):
        if o["optimizer"] is not None:
            return GradientDescent(o["optimizer"], label=default(o).label, **_gradient_options(o))
        return default(o)

    return build


#: method name -> builder of its solver from tune's options
METHODS: dict[str, Callable[[dict], AbstractSolver]] = {
    "adam": _with_optimizer(lambda o: Adam(o["learning_rate"], **_gradient_options(o))),
    "sgd": _with_optimizer(lambda o: SGD(o["learning_rate"], **_gradient_options(o))),
    "adabelief": _with_optimizer(lambda o: AdaBelief(o["learning_rate"],
                                                     **_gradient_options(o))),
    "lbfgs": lambda o: LBFGS(gradients=gradients_from(o["mode"], o["checkpoint"]),
                             fd_check=o["fd_check"]),
    "lm": _lm,
    "hybrid": lambda o: Staged(CMAES(o["popsize"], o["sigma0"]),
                               LevenbergMarquardt(jacobian=o["jacobian"]),
                               share=HYBRID_GLOBAL_SHARE, label="hybrid"),
    "cmaes": lambda o: CMAES(o["popsize"], o["sigma0"]),
    "mf-cmaes": lambda o: Staged(CMAES(o["popsize"], o["sigma0"]),
                                 CMAES(o["popsize"], MF_FINE_SIGMA0),
                                 share=MF_SHARE, first_evals_per_param=MF_FIRST_EVALS_PER_PARAM,
                                 coarse=ScenarioSubset(), label="mf-cmaes"),
    "sep-cmaes": lambda o: CMAES(o["popsize"], o["sigma0"], diagonal=True),
    "random": lambda o: RandomSearch(o["popsize"]),
}
#: ``tune``'s options and their defaults (what :func:`solver_for` fills in when not given).
DEFAULT_OPTIONS = dict(learning_rate=0.05, optimizer=None, clip_norm=1.0, mode="auto",
                       checkpoint="auto", fd_check=False, popsize=8, sigma0=None, starts=1,
                       jacobian="auto", smoothing=None, backtrack=None)
#: The methods that take ``smoothing`` and ``backtrack`` (plain first-order optax steps).
SMOOTHABLE = ("adam", "sgd", "adabelief")


def solver_for(method: str, **options) -> AbstractSolver:
    """The solver of ``method`` with ``tune``'s options (``ValueError`` for a bad one; those
    not given: :data:`DEFAULT_OPTIONS`)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    unknown = sorted(set(options) - set(DEFAULT_OPTIONS))
    if unknown:
        raise ValueError(f"unknown option(s) of tune: {', '.join(unknown)}")
    options = {**DEFAULT_OPTIONS, **options}
    for name in ("smoothing", "backtrack"):
        if options.get(name) is not None and method not in SMOOTHABLE:
            raise ValueError(f"{name} applies to the gradient methods "
                             f"{', '.join(SMOOTHABLE)}, not {method!r}")
    # checked for every method, as a mistyped option should not wait for another method
    if not (isinstance(options["popsize"], int) and options["popsize"] >= 2):
        raise ValueError(f"popsize must be an integer ≥ 2; got {options['popsize']!r}")
    check_rate(options["learning_rate"])
    if not (isinstance(options["starts"], int) and options["starts"] >= 1):
        raise ValueError(f"starts must be an integer ≥ 1; got {options['starts']!r}")
    return METHODS[method](options)
