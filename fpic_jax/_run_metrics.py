"""The metrics of one run, as a typed result: one implementation for the CLI, sims, tuning and
the rig.

:func:`run_metrics` reports per joint (shape ``(n,)``) over a window: Table IV tracking, the RMS
and total variation of Q, the abstract-rotation angle, and for set-point runs Table III per
segment. :meth:`RunMetrics.pooled` is the explicit view over joints and set-points that tuning
reports (one scalar each). :func:`default_window` is the one rule for the window a scenario's
metrics use when none is given. Every function is ``jit``/``vmap``-able in the trajectory; the
set-point segments are found from a concrete reference (pass ``q_nom`` when the trajectory is
traced).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._math import safe_sqrt
from ._metrics import (
    OSCILLATION_HZ,
    PAPER_SETPOINT_BAND,
    PAPER_TRACKING_WINDOW,
    _window_bounds,
    oscillation_share,
    segment_bounds,
    setpoint_metrics,
    tracking_metrics,
)

__all__ = ["RunMetrics", "SetpointRun", "default_window", "run_metrics"]


class SetpointRun(NamedTuple):
    """Table III per set-point segment, every field ``(K,)``: the reference ``level`` [rad],
    settling time ``t_s`` [s] (inf: never), overshoot of the true position ``overshoot_pct``
    and of the measured one ``overshoot_meas_pct`` (what the encoder read) [%], ``e_ss`` [rad],
    ``step_time`` [s], ``step_size`` [rad] (0 for a hold: its overshoot is NaN)."""

    level: Any
    t_s: Any
    overshoot_pct: Any
    overshoot_meas_pct: Any
    e_ss: Any
    step_time: Any
    step_size: Any


class RunMetrics(NamedTuple):
    """Metrics of one run over ``window`` (``(t0, t1)`` [s], either may be None).

    Attributes:
        window: the window used (both ends inclusive).
        samples: number of samples in it.
        e_max, mu_e, sigma_e: Table IV per joint ``(n,)`` [rad] (NaN for an empty window).
        rms_Q: RMS of Q per joint ``(n,)`` [N·m or PWM].
        chattering: total variation of Q per second per joint ``(n,)`` [Q units / s].
        angle_max: max |λ_a·φ| [rad].
        oscillation: the share of Q's power above ``OSCILLATION_HZ`` per joint ``(n,)`` in
            [0, 1] (:func:`fpic_jax.oscillation_share`): a limit cycle or chattering.
        setpoints: :class:`SetpointRun` of a set-point run (over the whole run), else None.
    """

    window: tuple
    samples: Any
    e_max: Any
    mu_e: Any
    sigma_e: Any
    rms_Q: Any
    chattering: Any
    angle_max: Any
    oscillation: Any = None
    setpoints: SetpointRun | None = None

    def pooled(self) -> dict[str, jax.Array]:
        """One scalar per metric, pooled over joints (and over the steps of a set-point run):
        μ_e and σ_e of |e| over every joint's samples, the largest e_max, the RMS of Q over
        every joint, the summed chattering, and the worst set-point figures (steps only)."""
        mu = jnp.mean(self.mu_e)
        out = {
            "mu_e": mu,
            "e_max": jnp.max(self.e_max),
            "sigma_e": safe_sqrt(jnp.maximum(jnp.mean(self.sigma_e**2 + self.mu_e**2) - mu**2,
                                             0.0)),
            "rms_Q": safe_sqrt(jnp.mean(self.rms_Q**2)),
            "chattering": jnp.sum(self.chattering),
            "oscillation": jnp.max(self.oscillation),
        }
        sp = self.setpoints
        if sp is not None:
            step = jnp.asarray(sp.step_size) != 0
            worst = lambda x: jnp.max(jnp.where(step, x, -jnp.inf))
            out["overshoot_pct"] = worst(sp.overshoot_pct)
            out["overshoot_meas_pct"] = worst(sp.overshoot_meas_pct)
            out["t_s"] = worst(sp.t_s)
            out["e_ss"] = worst(jnp.abs(sp.e_ss))
        return out

    def as_dict(self) -> dict[str, Any]:
        """Plain ``{name: numpy value}`` (``setpoints`` as a dict), for JSON and tables."""
        out = jax.tree_util.tree_map(np.asarray, self)._asdict()
        out["window"] = [None if w is None else float(w) for w in self.window]
        if self.setpoints is not None:
            out["setpoints"] = out["setpoints"]._asdict()
        else:
            del out["setpoints"]
        return out


def default_window(plant: str, experiment: str = "trajectory", horizon: float | None = None):
    """The metrics window of a scenario when none is given [s]: the one rule of the CLI, the
    tuners, the rig and the demo.

    The motor trajectory uses the paper's Table IV window, 10–45 s, cut at the horizon; a run
    of 10 s or less uses its second half. The arm starts off its trajectory (q(0) = 0 while
    q^N(0) = c), so its window starts past that transient, at 1 s, when the run is longer than
    2 s. Set-point runs use the whole run (``None``), as do other plants.
    """
    if plant == "puma3":
        return (1.0, float(horizon)) if horizon is not None and horizon > 2.0 else None
    if plant != "dc-motor" or experiment != "trajectory":
        return None
    t0, t1 = PAPER_TRACKING_WINDOW
    if horizon is None or horizon >= t1:
        return (t0, t1)
    return (t0, float(horizon)) if horizon > t0 else (float(horizon) / 2, float(horizon))


def _window_weights(t, window):
    lo, hi = _window_bounds(window)
    return (t >= lo) & (t <= hi)


def _masked_effort(Q, inside):
    w = inside[:, None].astype(Q.dtype)
    count = jnp.sum(w, axis=0)
    ms = jnp.sum(jnp.where(inside[:, None], Q * Q, 0.0), axis=0) / jnp.maximum(count, 1.0)
    return jnp.where(count > 0, safe_sqrt(ms), jnp.nan)


def _masked_chattering(Q, inside, dt):
    pairs = (inside[1:] & inside[:-1])[:, None]
    tv = jnp.sum(jnp.where(pairs, jnp.abs(jnp.diff(jnp.where(inside[:, None], Q, 0.0), axis=0)),
                           0.0), axis=0)
    count = jnp.sum(pairs, axis=0).astype(Q.dtype)
    return jnp.where(count > 0, tv / (jnp.maximum(count, 1.0) * dt), jnp.nan)


def _setpoint_run(t, traj, q_nom, band) -> SetpointRun:
    q = jnp.asarray(traj.q)[:, 0]
    q_meas = (jnp.asarray(traj.q_nom) - jnp.asarray(traj.e_meas))[:, 0]
    true = setpoint_metrics(t, q, q_nom, band)
    meas = setpoint_metrics(t, q_meas, q_nom, band, first_level=q[0])
    level = jnp.asarray(q_nom[segment_bounds(q_nom)])
    return SetpointRun(level, true.t_s, true.overshoot_pct, meas.overshoot_pct, true.e_ss,
                       true.step_time, true.step_size)


def run_metrics(traj, dt: float, window=None, *, setpoints: bool = False, q_nom=None,
                band: float = PAPER_SETPOINT_BAND,
                oscillation_hz: float = OSCILLATION_HZ) -> RunMetrics:
    """Metrics of one run (see :class:`RunMetrics`).

    Args:
        traj: a :class:`fpic_jax.Trajectory` (time-major; ``t``, ``e``, ``Q``, ``angle``; for
            set-points also ``q``, ``q_nom``, ``e_meas``), unbatched (``vmap`` for a batch).
        dt: control period [s] (chattering per second).
        window: ``(t0, t1)`` [s] of the tracking, effort and angle figures (either end None:
            open); None: the whole run (see :func:`default_window`).
        setpoints: add Table III per set-point segment (over the whole run).
        q_nom: the concrete ``(N,)`` reference the segments are found from (default:
            ``traj.q_nom[:, 0]``, which must then be concrete).
        band: Table III settling band [rad].
        oscillation_hz: where the oscillation share starts [Hz].
    """
    t = jnp.asarray(traj.t)
    e = jnp.asarray(traj.e)
    Q = jnp.asarray(traj.Q)
    inside = _window_weights(t, window)
    tm = tracking_metrics(t, e, window)
    angle = jnp.abs(jnp.asarray(traj.angle))
    angle_max = jnp.max(jnp.where(inside, angle, -jnp.inf))
    samples = jnp.sum(inside)
    sp = None
    if setpoints:
        ref = np.asarray(traj.q_nom)[:, 0] if q_nom is None else np.asarray(q_nom)
        sp = _setpoint_run(t, traj, ref, band)
    return RunMetrics(
        window=tuple(window) if window is not None else (None, None),
        samples=samples,
        e_max=tm.e_max,
        mu_e=tm.mu_e,
        sigma_e=tm.sigma_e,
        rms_Q=_masked_effort(Q, inside),
        chattering=_masked_chattering(Q, inside, dt),
        angle_max=jnp.where(samples > 0, angle_max, jnp.nan),
        oscillation=oscillation_share(Q, dt, oscillation_hz, inside),
        setpoints=sp,
    )
