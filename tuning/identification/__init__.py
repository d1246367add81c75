"""Identification: fit a plant's physical parameters to logged experiments (sim-to-real).

Method (simulation error, open loop, multiple shooting):

* Each log (:class:`tuning.ExperimentLog`: time, encoder position, applied input) is cut into
  segments of ``segment`` seconds. Every segment's initial state ``(q, q̇)`` is an extra unknown,
  started from a local quadratic fit of the encoder; the plant is simulated from it **driven by
  the logged input** (``u[i]`` held over a period, :func:`fpic_jax.integrate` with the log's
  period and ``plant_dt`` sub-steps), so a long log never diverges: errors cannot accumulate
  past a segment.
* Residuals: simulated minus measured position, divided by the measurement's standard deviation
  (the encoder's quantisation, ``count/√12``, unless ``noise`` is given).
* Unknowns: ``log p`` of the fitted parameters inside bounds (a logistic map of the box
  ``[p₀/10, 10·p₀]`` ∩ the registry's interval unless given: :mod:`tuning._bijection`), plus the
  segment states. Solved by the one driver and LM solver (:func:`tuning.minimise`,
  :class:`tuning.LevenbergMarquardt` over :class:`tuning.LMKernel`), with the Jacobian
  assembled from its structure (``jac=``): one forward-mode pass per segment with ``k + 2n``
  tangents (the parameters and the segment's own state; the state columns block
  diagonal). Compiled once per structure (plant, fitted names, each log's period and shape);
  data are arguments.
* Uncertainty: ``Cov(log p) = s²·τ·(J⊥ᵀJ⊥)⁻¹`` with ``J⊥`` the parameter columns with the segment
  states profiled out, ``s²`` the residual variance and ``τ`` the residuals' integrated
  correlation time (quantisation and model errors are correlated in time; τ counts the
  independent samples). Standard errors by the delta method; correlations from the same matrix.
* Identifiability: before the fit, the SVD of ``J⊥/σ`` at the start finds directions the logs
  cannot see (structural, or a standard error > ``max_rel_std``): each is named
  (:func:`describe_direction`) and one of its parameters is held (the plant's ``fix_priority``);
  after the fit the same test on the fitted Jacobian, refitting without what is still
  undetermined. A value is never reported for what the data cannot tell.
* Held-parameter sensitivities ``d log p̂/d log h`` (``fit["held_sensitivity"]``): how far each
  estimate moves when a held value is wrong, i.e. what it is relative to.
* Whether the fit explains its data (``_quality``): a fit that stopped at its step budget or
  whose residuals exceed :data:`MAX_RESIDUAL_RATIO` times the noise says so first
  (``result.problems``, the first ``statements``; ``fpic identify`` exits 1 unless
  ``--accept-poor-fit``): its standard errors are then not the parameters' errors.

Modules, one concept each: ``_specs`` (:class:`PlantSpec`, :func:`motor_spec`,
:func:`puma_spec`: what is identified, and why the motor's torques are anchored), ``_shooting``
(segments, the compiled residuals, Jacobian and update of one problem), ``_fit``
(:func:`identify`, its Levenberg–Marquardt runs, :func:`residual_problem`), ``_quality``
(:func:`fit_problems`: converged? residuals at the noise?), ``_result``
(:class:`Identification`, the model record), ``_report`` (combinations, sensitivities,
statements, per-log metrics), ``_predict`` (:func:`predict`, :func:`simulate_log`,
:func:`fit_metrics`), ``_identifiability`` (NumPy: profiled Jacobian, weak directions, their
names) and ``cli`` (``fpic identify``).

Python API (published for ``fpic demo --identify`` and the command ``fpic identify``; the names
are re-exported by :mod:`tuning`)::

    import tuning
    logs = [tuning.load_log("chirp.csv", u_limit=255), tuning.load_log("traj.csv", u_limit=255)]
    result = tuning.identify(logs, tuning.motor_spec(load="1"))   # fit J, omega0, tau_c, D_s
    result.values, result.std_errors, result.combinations, result.statements
    record = result.model_record()           # fpic-model/1 (fpic_jax.save_model)
    overrides = result.overrides()           # {"J": ..., ...}: motor_scenario(**overrides)

The same residuals for another solver (scipy, lmfit): :func:`residual_problem` gives
``(residuals, z0, bounds, jacobian)`` in ``z = (log p, segment states)``; the fit's segment
states are ``result.segment_states``.

A user's plant (any :class:`fpic_jax.Plant`, e.g. a :class:`fpic_jax.LagrangianPlant`)::

    spec = tuning.PlantSpec(my_plant, {"m": 1.0, "l": 0.5, "g": 9.81}, name="pendulum")
    result = tuning.identify(logs, spec, fit=("m", "l"))   # params: a NamedTuple or a dict

(a runnable example: docs/identify.md, tests/test_identify_lagrangian.py).
"""

from ._fit import SCAN, ResidualProblem, Scan, identify, residual_problem
from ._identifiability import (
    Direction,
    choose_to_fix,
    correlation_time,
    describe_direction,
    profile_out,
    weak_directions,
)
from ._predict import Prediction, fit_metrics, predict, simulate_log
from ._quality import MAX_RESIDUAL_RATIO, fit_problems, problem_summary
from ._result import Identification
from ._specs import Combination, PlantSpec, motor_spec, puma_spec

__all__ = [
    "MAX_RESIDUAL_RATIO",
    "SCAN",
    "Combination",
    "Direction",
    "Identification",
    "PlantSpec",
    "Prediction",
    "ResidualProblem",
    "Scan",
    "choose_to_fix",
    "correlation_time",
    "describe_direction",
    "fit_metrics",
    "fit_problems",
    "identify",
    "motor_spec",
    "predict",
    "problem_summary",
    "profile_out",
    "puma_spec",
    "residual_problem",
    "simulate_log",
    "weak_directions",
]
