"""Identification through the backlash plant's hidden state (issue 24): each multiple-shooting
segment starts with the motor side where its history left it in the play (carried from the
segment before, then fitted), not centred; a segment that starts at a change of the input (the
motor on the flank the last drive pressed) is otherwise mispredicted by the whole play."""

from __future__ import annotations

import numpy as np
import pytest

import tuning
from tuning.identification._shooting import _hidden_run_fn, _prepare

#: The emulated truth: Load 1's spring, every effect of the bench.
TRUTH = {"deadband": 12.0, "tau_st": 0.024, "backlash": 0.02}
DT = 0.004


def _steps(seconds: float = 3.0, level: float = 60.0) -> np.ndarray:
    """+A, 0, −A, 0, … each held 0.5 s: every 1-s segment starts at a change of the drive."""
    k = (np.arange(int(round(seconds / DT))) * DT * 2.0).astype(int) % 4
    return np.array([level, 0.0, -level, 0.0])[k]


@pytest.fixture(scope="module")
def case():
    spec = tuning.motor_spec(load="1", **TRUTH)
    u = _steps()
    log = tuning.simulate_log(spec, u, DT)
    return spec, u, log


def test_segments_start_on_the_flank_their_history_pressed(case):
    spec, u, log = case
    data = _prepare(log, 1.0, spec.plant_dt, None, spec.plant, spec.params)
    assert data.x0.shape == (3, 3)  # (q, q̇, the motor's place in the play) per segment
    run = _hidden_run_fn(spec.plant, DT, data.substeps)
    true = np.asarray(run(spec.params, np.zeros(2), u[:, None]))[data.starts - 1, 0]
    guess, true = data.x0[1:, 2], true[1:]
    assert np.all(np.abs(true) > 0.1)  # the segments start off centre (in half-plays)
    # much nearer than the centred start (0): the fit refines the rest
    assert np.sum(np.abs(guess - true)) < 0.5 * np.sum(np.abs(true)), (guess, true)
    # the rigid plant has no hidden coordinates
    rigid = tuning.motor_spec(load="1")
    assert _prepare(log, 1.0, rigid.plant_dt, None, rigid.plant, rigid.params).x0.shape == (3, 2)


@pytest.mark.slow
def test_a_backlash_start_off_by_40_percent_is_found(case):
    """The cost's valley in β is ±15 % wide: the scan of starts finds it (one start: 0.0089,
    residuals 4.3σ), and with the play carried the residuals are the noise's (centred
    segment starts: 1.5σ at the truth on this log)."""
    spec, _, log = case
    start = tuning.motor_spec(load="1", **{**TRUTH, "backlash": 0.012})
    res = tuning.identify([log], start, fit=["backlash"], segment=1.0, max_steps=30)
    assert abs(res.values["backlash"] / TRUTH["backlash"] - 1) < 0.03, res.values
    assert len(res.fit["scan"]["backlash"]["grid"]) == tuning.identification.SCAN.points
    assert res.fit["residual_std"] < 1.3
    assert res.segment_states[0].shape == (3, 3)  # (q, q̇, the place in the play)
