"""The oscillation measure (issue 21): the share of the control signal's power above a
frequency, in the shared metrics, every run's metrics and a tuning term."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
import tuning

DT = 1e-3
T = np.arange(10_000) * DT  # 10 s: whole periods of 0.1 Hz and 12 Hz (exact FFT bins)


def test_the_share_of_a_slow_wave_plus_a_limit_cycle_is_its_power_ratio():
    slow, fast = np.sin(2 * np.pi * 0.5 * T), 0.5 * np.sin(2 * np.pi * 12 * T)
    share = float(fj.oscillation_share(slow + fast + 3.0, DT))  # the offset is removed
    assert share == pytest.approx(0.25 / 1.25, rel=1e-6)
    assert float(fj.oscillation_share(slow, DT)) < 1e-7
    assert float(fj.oscillation_share(slow + fast, DT, f_cut=15.0)) < 1e-7
    two = fj.oscillation_share(np.stack([slow, slow + fast], axis=1), DT)
    assert two.shape == (2,) and float(two[1]) == pytest.approx(0.2, rel=1e-6)
    assert np.isnan(float(fj.oscillation_share(np.ones(100), DT)))  # no power at all


def test_a_window_keeps_only_its_samples():
    q = np.where(T < 5.0, 0.5 * np.sin(2 * np.pi * 12 * T), np.sin(2 * np.pi * 0.1 * T))
    late = float(fj.oscillation_share(q, DT, where=T >= 5.0))
    early = float(fj.oscillation_share(q, DT, where=T < 5.0))
    assert late < 0.01 and early > 0.99


def test_its_gradient_matches_finite_differences():
    base = np.sin(2 * np.pi * 0.1 * T)
    fast = np.sin(2 * np.pi * 12 * T)
    f = lambda a: fj.oscillation_share(base + a * fast, DT)
    g = float(jax.grad(f)(0.3))
    h = 1e-6
    assert g == pytest.approx((float(f(0.3 + h)) - float(f(0.3 - h))) / (2 * h), rel=1e-6)


def test_every_run_reports_it_and_the_paper_gains_limit_cycle_on_the_rig_model():
    loop, params = fj.motor_scenario("wspd", "rotation", load="1", T=12.0)
    tr = fj.simulate(loop, params).trajectory
    m = fj.run_metrics(tr, loop.dt, (10.0, 12.0))
    assert m.oscillation.shape == (1,)
    pooled = m.pooled()
    assert pooled["oscillation"] == pytest.approx(float(m.oscillation[0]))
    assert float(pooled["oscillation"]) > 0.2  # the rig model's 12-Hz PWM cycle
    assert "oscillation" in m.as_dict()


def test_the_tuning_terms_are_the_share_and_an_absolute_constraint_on_it():
    s = tuning.motor_scenarios(loads=("1",), T=0.3, window=(0.1, 0.3))
    opts = tuning.TermOptions(oscillation_limit=0.05)
    ctx = tuning.term_context(s, opts)
    from tuning._terms import run_view

    tr = jax.tree_util.tree_map(lambda x: x[0], s.rollout(s.knobs).trajectory)
    view = run_view(ctx, ctx.ideal[0])
    share = float(tuning.TERMS["oscillation"](tr, view))
    direct = float(jnp.max(fj.oscillation_share(tr.Q, ctx.dt, where=ctx.mask)))
    assert share == pytest.approx(direct, rel=1e-12)
    excess = float(tuning.TERMS["oscillation_excess"](tr, view))
    assert excess == pytest.approx(max(share - 0.05, 0.0) ** 2, rel=1e-12, abs=1e-300)
    assert "oscillation_excess" in tuning.PENALTIES  # absolute: never normalised by the start
    assert "oscillation_excess" in tuning.DEFAULT_TERMS["dc-motor"]
