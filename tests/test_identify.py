"""Identification of the motor rig from a short open-loop chirp log (tuning.identify)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import fpic_jax as fj
import tuning

DT = 4e-3


def chirp(T: float, amplitude: float = 150.0, f0: float = 0.2, f1: float = 4.0):
    """An open-loop PWM chirp ``(N,)`` sampled at DT."""
    t = np.arange(int(round(T / DT))) * DT
    return amplitude * np.sin(2 * np.pi * (f0 * t + (f1 - f0) / (2 * T) * t * t))


def truth_of(P):
    return P._replace(J=P.J * 1.3, tau_c=P.tau_c * 1.5, tau_s=P.tau_s * 0.9, D_s=P.D_s * 1.2)


@pytest.fixture(scope="module")
def fitted():
    spec = tuning.motor_spec(load="1")
    truth = truth_of(spec.params)
    log = tuning.simulate_log(spec, chirp(8.0), DT, params=truth, name="chirp")
    return spec, truth, log, tuning.identify([log], spec)


@pytest.mark.slow
def test_combinations_within_tolerance_and_3_sigma(fitted):
    spec, truth, _, result = fitted
    assert result.fit["converged"] and result.problems == []
    assert result.fit["residual_std"] < tuning.identification.MAX_RESIDUAL_RATIO
    assert not any(s.startswith(("POOR FIT", "NOT CONVERGED")) for s in result.statements)
    names = {c["name"] for c in result.combinations}
    assert names == {c.name for c in spec.combinations}
    for c in result.combinations:
        true = float(next(x for x in spec.combinations if x.name == c["name"]).fn(truth))
        assert abs(c["value"] - true) <= 0.03 * abs(true), (c, true)
        assert abs(c["value"] - true) <= 3 * c["std_error"] + 1e-12 * abs(true), (c, true)
        assert c["std_error"] > 0


@pytest.mark.slow
def test_held_parameters_and_anchor(fitted):
    spec, truth, _, result = fitted
    assert result.fitted == ("J", "omega0", "tau_c", "D_s")  # the plant's order
    assert "tau_s" in result.held and "anchor" in result.held["tau_s"]
    assert float(result.params.tau_s) == float(spec.params.tau_s)  # held at the start value
    # the identified plant reproduces the truth's dynamics (the anchor scales, not the motion)
    P = result.params
    assert math.isclose(P.tau_s / (P.J + P.theta_w), truth.tau_s / (truth.J + truth.theta_w),
                        rel_tol=1e-2)
    assert any("only" in s or "anchor" in s for s in result.statements)
    # the estimates relative to the anchor: 1 % on tau_s moves tau_c and D_s by 1 %
    sens = result.fit["held_sensitivity"]["tau_s"]
    assert sens["tau_c"] == pytest.approx(1.0, abs=1e-3)
    assert sens["D_s"] == pytest.approx(1.0, abs=1e-3)
    assert any(s.startswith("relative to the held tau_s") for s in result.statements)
    assert not any(s.startswith("relative to the held u_max") for s in result.statements)


@pytest.mark.slow
def test_fit_metrics_and_prediction(fitted):
    spec, truth, log, result = fitted
    (info,) = result.logs
    assert info["sha256"] == log.sha256 and info["segments"] >= 2
    assert info["fit"]["nrmse_q"] < 0.01 and info["fit"]["vaf_q"] > 99.9
    held_out = tuning.simulate_log(spec, chirp(4.0, 120.0, 0.5, 2.0), DT, params=truth)
    assert tuning.predict(result, held_out).metrics["nrmse_q"] < 0.05
    nominal = tuning.predict(spec, held_out).metrics["nrmse_q"]
    assert tuning.predict(result, held_out).metrics["nrmse_q"] < 0.2 * nominal


@pytest.mark.slow
def test_model_record_round_trip(fitted, tmp_path):
    _, _, _, result = fitted
    record = result.model_record()
    assert record["schema"] == fj.MODEL_SCHEMA_VERSION and record["plant"] == "dc-motor"
    path = tmp_path / "model.json"
    fj.save_model(str(path), record)
    back = fj.load_model(str(path))
    assert back["params"] == record["params"]
    assert fj.model_overrides(back, "dc-motor")["J"] == pytest.approx(result.values["J"])
    with pytest.raises(ValueError, match="not 'puma3'"):
        fj.model_overrides(back, "puma3")


@pytest.mark.slow
def test_unidentifiable_directions_are_found_and_held():
    """Asked to fit every torque, both inertias and ω₀, the logs' blind directions are found
    (J + θ_w only as a sum, b against ω₀, the common scale) and one parameter of each held."""
    spec = tuning.motor_spec(load="1")
    log = tuning.simulate_log(spec, chirp(8.0), DT, params=truth_of(spec.params))
    result = tuning.identify([log], spec, max_steps=30,
                             fit=("J", "theta_w", "tau_s", "b", "tau_c", "D_s", "omega0"))
    assert set(result.fitted) == {"J", "tau_c", "D_s", "omega0"}
    assert {"theta_w", "tau_s", "b"} <= set(result.held)
    texts = " | ".join(d.text for d in result.directions)
    assert all(d.structural for d in result.directions) and len(result.directions) == 3
    assert "only the sum J + theta_w" in texts and "scale together" in texts
    assert max(result.rel_std.values()) < 0.05


@pytest.mark.slow
def test_an_unconverged_fit_says_so_before_its_standard_errors(fitted, capsys):
    """Issue 23 item 13: a fit stopped by its step budget (here 2 steps) reports it first in
    its statements, with what its standard errors are not; and the fit's progress goes through
    the driver's meter (a log gets lines, not a redraw per step)."""
    spec, _, log, _ = fitted
    result = tuning.identify([log], spec, max_steps=2, progress=True)
    assert not result.fit["converged"]
    assert any(s.startswith("NOT CONVERGED: the fit stopped at its step budget")
               for s in result.problems)
    assert "not the parameters' errors" in result.statements[len(result.problems) - 1]
    assert result.problems == result.statements[:len(result.problems)]
    assert "not converged in" in tuning.identification.problem_summary(result.fit)
    err = capsys.readouterr().err
    assert err and all(line.startswith("identify: step ") for line in err.splitlines())


def test_bad_arguments_are_value_errors():
    spec = tuning.motor_spec()
    log = tuning.simulate_log(spec, chirp(2.0), DT)
    with pytest.raises(ValueError, match="unknown parameter"):
        tuning.identify([log], spec, fit=("J", "nope"))
    with pytest.raises(ValueError, match="D_s = 0.0 cannot be fitted"):
        tuning.identify([log], spec, fit=("D_s",))
    with pytest.raises(ValueError, match="at least one log"):
        tuning.identify([], spec)
    with pytest.raises(ValueError, match="segment"):
        tuning.identify([log], spec, segment=-1.0)
    # a log too long for one dense Jacobian is refused before any work, saying why
    t = np.arange(400_000) * DT
    long_log = tuning.make_log(t, np.sin(t) + 1e-3 * np.round(t), 100 * np.sin(3 * t))
    with pytest.raises(ValueError, match="too long for one fit.*GiB"):
        tuning.identify([long_log], spec, fit=("J",), segment=0.5)
