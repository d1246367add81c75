"""The result of an identification (:class:`Identification`) and its ``fpic-model/1`` record."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

import fpic_jax as fj

from ._specs import PlantSpec


@dataclasses.dataclass(frozen=True, eq=False)
class Identification:
    """The result of :func:`identify`.

    Attributes:
        spec: the :class:`PlantSpec`; ``params`` the identified plant parameters (the held ones
            at their start values), a pytree of ``spec.params``' type.
        fitted: the names fitted; ``values``/``std_errors``/``rel_std`` for them (std in the
            parameter's unit; rel = std/value); ``correlation`` ``(k, k)`` in ``fitted`` order.
        held: ``{name: reason}`` of what was not fitted (held, tied, or found unidentifiable).
        combinations: ``[{"name", "text", "value", "std_error"}]``: identifiable combinations.
        directions: the invisible directions found (:class:`tuning.identification.Direction`).
        statements: the identifiability statement, plain sentences.
        logs: per log ``{"name", "sha256", "samples", "dt", "duration", "segments",
            "fit": metrics of the multiple-shooting fit, "simulation": metrics of one free run
            from the log's first fitted state}``.
        fit: ``{"cost", "steps", "seconds", "problems", "converged", "residual_std" (in units
            of the noise σ), "correlation_time", "at_bounds", "held_sensitivity": {held:
            {fitted: d log p̂/d log held}}}``; ``problems`` (:attr:`problems`) the sentences
            saying the fit did not converge or does not explain its data (``[]`` when it
            does), also the first ``statements``.
        traces: per log ``{"t", "q", "q_fit", "q_sim"}`` arrays (N, n): measured, the fit
            (re-anchored per segment) and the free run (plots); ``"starts"`` the segments'
            start times.
        segment_states: per log the fitted initial states ``(q, q̇)`` of its segments
            ``(S, 2n)`` (the multiple-shooting unknowns, at ``traces[i]["starts"]``). With the
            log of ``values`` (``fitted`` order) they are the point ``z`` of
            :func:`tuning.identification.residual_problem`, where ``½‖r(z)‖²`` is
            ``fit["cost"]``.
    """

    spec: PlantSpec
    params: Any
    fitted: tuple[str, ...]
    values: dict
    std_errors: dict
    rel_std: dict
    correlation: np.ndarray
    held: dict
    combinations: list
    directions: list
    statements: list
    logs: list
    fit: dict
    traces: list = dataclasses.field(default_factory=list)
    segment_states: list = dataclasses.field(default_factory=list)

    @property
    def problems(self) -> list[str]:
        """What is wrong with the fit (not converged, residuals far above the noise), plain
        sentences; ``[]`` for a fit whose standard errors mean what they say."""
        return list(self.fit.get("problems", []))

    def overrides(self) -> dict:
        """Every plant parameter as ``{name: float}`` (``motor_scenario(**overrides)``)."""
        items = self.params.items() if isinstance(self.params, Mapping) else \
            self.params._asdict().items()
        return {k: float(v) for k, v in items}

    def model_record(self, notes: str = "") -> dict:
        """The ``fpic-model/1`` record (:func:`fpic_jax.make_model_record`)."""
        return fj.make_model_record(
            plant=self.spec.name, params=self.overrides(), std_errors=self.std_errors,
            fitted=list(self.fitted), held=self.held,
            correlation={"names": list(self.fitted), "matrix": self.correlation.tolist()},
            combinations=self.combinations, identifiability=self.statements,
            logs=self.logs, fit=self.fit, extras=dict(self.spec.extras), notes=notes)
