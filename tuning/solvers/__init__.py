"""Solver objects and the one driver that runs them: ``minimise(objective, solver, budget=…)``.

::

    import tuning
    result = tuning.minimise(objective, tuning.CMAES(popsize=8), budget=tuning.Budget(seconds=30))
    result = tuning.minimise(objective, tuning.Staged(tuning.CMAES(), tuning.Adam(0.05)),
                             budget=tuning.Budget(steps=200))

Modules: ``_budget`` (steps and seconds), ``_progress`` (meters), ``_problem`` (an objective's
compiled functions, compile time counted), ``_lsq_problem`` (residuals without an objective,
for the LM solver), ``_solver`` (the protocol and a step's record),
``_driver`` (:func:`minimise`, :class:`TuneResult`), one file per solver, ``_gradients`` (how
gradients are taken), ``_table`` (``tune``'s method names).
"""

from ._adabelief import AdaBelief
from ._budget import Budget, Clock
from ._cmaes import CMAES
from ._driver import TuneResult, minimise
from ._fidelity import ScenarioSubset
from ._gradient_descent import LBFGS, SGD, Adam, GradientDescent
from ._gradients import AutoGradients, Forward, Reverse
from ._least_squares import LevenbergMarquardt
from ._lsq_problem import LeastSquaresProblem
from ._multistart import MultiStart
from ._problem import HostProblem, Problem
from ._progress import AutoProgress, LineProgress, NoProgress, TqdmProgress
from ._random_search import RandomSearch
from ._solver import AbstractSolver, Step
from ._staged import Staged

__all__ = [
    "AbstractSolver",
    "AdaBelief",
    "Adam",
    "AutoGradients",
    "AutoProgress",
    "Budget",
    "CMAES",
    "Clock",
    "Forward",
    "GradientDescent",
    "HostProblem",
    "LBFGS",
    "LeastSquaresProblem",
    "LevenbergMarquardt",
    "LineProgress",
    "MultiStart",
    "NoProgress",
    "Problem",
    "RandomSearch",
    "Reverse",
    "SGD",
    "ScenarioSubset",
    "Staged",
    "Step",
    "TqdmProgress",
    "TuneResult",
    "minimise",
]
