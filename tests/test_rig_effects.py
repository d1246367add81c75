"""The bench's actuator effects of the DC-motor plant (issue 24): off = today's model bit for
bit, each smooth effect converges to its hard form, gradients through them are right, the
physics each one adds, and the loud checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
from tests.helpers import TodaysMotor

#: Every effect on, at bench-like magnitudes (rigid or two-mass plant as backlash says).
EFFECTS = dict(deadband=12.0, tau_st=0.024, v_st=0.5, sag=0.1, i_lim=0.8, backlash=0.02)


def _same(a, b) -> bool:
    return all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
               for x, y in zip(a.trajectory, b.trajectory, strict=True))


@pytest.mark.parametrize("controller, deformation, experiment", [
    ("wspd", "rotation", "trajectory"),
    pytest.param("pid", "none", "setpoints", marks=pytest.mark.slow)])
def test_effects_off_is_todays_model_bit_for_bit(controller, deformation, experiment):
    loop, params = fj.motor_scenario(controller, deformation, load="1", experiment=experiment,
                                     T=0.5)
    assert loop.plant == fj.dc_motor
    today = fj.simulate(loop.replace(plant=TodaysMotor()), params)
    assert _same(fj.simulate(loop, params), today)
    # the plant that runs the effects, every magnitude a traced 0 (other smoothing constants):
    # the same arithmetic, so a batch may mix effects on and off in it
    off = fj.with_overrides(params, deadband=0.0, tau_st=0.0, sag=0.0, i_lim=0.0,
                            sharpness=3.0, v_st=0.1)
    assert _same(fj.simulate(loop.replace(plant=fj.dc_motor_effects), off), today)


def test_soft_clip_and_deadzone_converge_to_the_hard_ones():
    x = jnp.linspace(-40.0, 40.0, 801)
    d = 12.0
    errors = []
    for kappa in (5.0, 50.0, 500.0, 5000.0):
        err = float(jnp.max(jnp.abs(fj.soft_clip(x, d, kappa) - jnp.clip(x, -d, d))))
        assert err <= d / kappa * 1.0001
        errors.append(err)
        dz = fj.soft_deadzone(x, d, kappa)
        assert float(jnp.max(jnp.abs(dz - (x - jnp.clip(x, -d, d))))) == pytest.approx(err)
    assert errors[-1] < 3e-3 and errors == sorted(errors, reverse=True)
    assert float(jnp.max(jnp.abs(fj.soft_clip(x, 0.0, 20.0)))) == 0.0  # off: exactly 0
    c = fj.contact(x, d, 5000.0)
    assert np.all(np.asarray(c)[np.abs(np.asarray(x)) < d - 0.1] < 1e-3)
    assert np.all(np.asarray(c)[np.abs(np.asarray(x)) > d + 0.1] > 1 - 1e-3)


def test_stribeck_friction_converges_to_the_hard_breakaway_law():
    P = fj.motor_params(tau_st=0.024, v_st=0.5)
    qd = jnp.array([-2.0, -0.3, -0.05, 0.05, 0.3, 2.0])
    hard = jnp.sign(qd) * (P.tau_c + P.tau_st * jnp.exp(-(qd / P.v_st) ** 2)) + P.b * qd
    gaps = [float(jnp.max(jnp.abs(fj.friction(P._replace(v_s=v), qd) - hard)))
            for v in (0.05, 5e-3, 5e-4, 5e-5)]
    assert gaps == sorted(gaps, reverse=True) and gaps[-1] < 1e-12
    # the breakaway torque is τ_c + τ_st near rest, Coulomb beyond v_st
    near = float(fj.friction(P._replace(v_s=1e-4), jnp.array(1e-2)))
    assert near == pytest.approx(P.tau_c + P.tau_st, rel=2e-3)
    assert float(fj.friction(P, jnp.array(3.0))) == pytest.approx(P.tau_c + 3 * P.b, rel=1e-6)


def test_drive_current_deadband_sag_and_limit():
    P = fj.motor_params()
    u = jnp.array([-255.0, -100.0, -5.0, 0.0, 5.0, 100.0, 255.0])
    assert np.array_equal(fj.drive_current(P, u, 0.0), u / P.u_max)
    db = fj.drive_current(P._replace(deadband=12.0, sharpness=1e4), u, 0.0)
    np.testing.assert_allclose(db, jnp.sign(u) * jnp.maximum(jnp.abs(u) - 12.0, 0) / 255.0,
                               atol=1e-5)
    sag = fj.drive_current(P._replace(sag=0.2), u, 0.0)
    assert float(sag[-1]) == pytest.approx(0.8) and float(sag[3]) == 0.0
    lim = fj.drive_current(P._replace(i_lim=0.5), u, 0.0)
    assert float(jnp.max(jnp.abs(lim))) == 0.5 and float(lim[-2]) == pytest.approx(100 / 255)


def _open_loop_jax(P, plant, u, dt=0.004, substeps=8):
    """Output angle and the mesh's gap ``q_m − q`` (0 for the rigid plant) per step."""
    state = fj.plant_state(plant, P, jnp.zeros(1), jnp.zeros(1))

    def body(s, ui):
        s = fj.integrate(plant, P, s, ui[None], dt, substeps)
        gap = s.internal.q[0] - s.q[0] if s.internal else 0.0 * s.q[0]
        return s, (s.q[0], gap)

    return jax.lax.scan(body, state, u)[1]


def _open_loop(P, plant, u, dt=0.004, substeps=8):
    return tuple(np.asarray(a) for a in _open_loop_jax(P, plant, u, dt, substeps))


def test_deadband_holds_the_shaft_below_it_and_backlash_opens_on_reversals():
    P = fj.motor_params(deadband=12.0)
    assert fj.motor_plant(P) == fj.dc_motor_effects
    q, _ = _open_loop(P, fj.dc_motor_effects, jnp.full(250, 10.0))
    q_free, _ = _open_loop(fj.motor_params(), fj.dc_motor, jnp.full(250, 10.0))
    assert abs(q[-1]) < 0.05 * abs(q_free[-1])
    # backlash: the motor side pushes the output at +β/2 while accelerating it and brakes it
    # at −β/2 after a reversal (less the smooth contact's width β/(2κ), plus the mesh's
    # compliance τ_g/k_g)
    beta = 0.05
    u = jnp.concatenate([jnp.full(100, 60.0), jnp.full(150, -60.0)])
    _, gap = _open_loop(fj.motor_params(backlash=beta), fj.dc_motor_backlash, u)
    assert 0.9 * beta < gap.max() - gap.min() < 1.2 * beta
    assert gap.max() > 0.4 * beta and gap.min() < -0.4 * beta
    # the smooth two-mass plant with a tiny play follows the rigid one within a count
    qr, _ = _open_loop(fj.motor_params(), fj.dc_motor, u)
    qt, _ = _open_loop(fj.motor_params(backlash=1e-6, k_g=6000.0), fj.dc_motor_backlash, u)
    assert np.max(np.abs(qt - qr)) < fj.SensingParams().resolution


def test_grad_through_the_plant_with_every_effect_matches_finite_differences():
    """Fast: 60 open-loop periods of the backlash plant with every effect on."""
    u = 90.0 * jnp.sin(jnp.arange(60) * 0.25)
    names = ("deadband", "tau_st", "sag", "i_lim", "backlash")
    x0 = jnp.array([12.0, 0.024, 0.1, 0.5, 0.02])

    def cost(x):
        P = fj.motor_params("1", **dict(zip(names, x, strict=True)))
        q, _ = _open_loop_jax(P, fj.dc_motor_backlash, u)
        return jnp.mean(q ** 2)

    f = jax.jit(cost)
    g = np.asarray(jax.jit(jax.grad(cost))(x0))
    for j, name in enumerate(names):
        h = 1e-6 * max(1.0, float(x0[j]))
        e = jnp.zeros_like(x0).at[j].set(h)
        fd = (float(f(x0 + e)) - float(f(x0 - e))) / (2 * h)
        assert np.isfinite(g[j]) and g[j] == pytest.approx(fd, rel=1e-3, abs=1e-9), name


@pytest.mark.slow
def test_grad_through_a_rollout_with_every_effect_matches_finite_differences():
    # a fine encoder: its quantisation (straight-through gradient) would make the finite
    # differences steps of a count; no deformation: the rotation's cost is rough at this scale
    # (its finite differences change with the step below 1e-6)
    loop, params = fj.motor_scenario("wspd", "none", load="1", T=0.4, resolution=1e-10,
                                     **EFFECTS)
    assert loop.plant == fj.dc_motor_backlash
    names = ("deadband", "tau_st", "sag", "backlash", "Lambda")

    def cost(x):
        plant = params.plant._replace(deadband=x[0], tau_st=x[1], sag=x[2], backlash=x[3])
        p = params._replace(plant=plant, control=params.control._replace(Lambda=x[4]))
        r = fj.rollout(loop, p)
        return jnp.mean(r.trajectory.e ** 2)

    x0 = jnp.array([EFFECTS[k] for k in names[:4]] + [float(params.control.Lambda)])
    f = jax.jit(cost)
    g = np.asarray(jax.jit(jax.grad(cost))(x0))
    assert np.all(np.isfinite(g))
    fds = []
    for j in range(len(names)):
        h = 1e-6 * max(1.0, float(x0[j]))  # the cost curves in β below 1e-5 (a stiff mesh)
        e = jnp.zeros_like(x0).at[j].set(h)
        fds.append((float(f(x0 + e)) - float(f(x0 - e))) / (2 * h))
    # d cost/d log x: within 1 % of each, or 0.1 % of the largest (a small one, deadband's)
    x, fd = np.asarray(x0), np.asarray(fds)
    scale = np.max(np.abs(fd * x))
    for j, name in enumerate(names):
        assert abs(g[j] - fd[j]) * x[j] <= 1e-2 * abs(fd[j] * x[j]) + 1e-3 * scale, name


def test_loud_checks_of_the_effects():
    loop, params = fj.motor_scenario("wspd", "rotation", T=0.1)
    with pytest.raises(ValueError, match="backlash .* needs the two-mass plant"):
        fj.simulate(loop, fj.with_overrides(params, backlash=0.01))
    with pytest.raises(ValueError, match="tau_st = 0.02 needs the plant with the bench's effects"):
        fj.simulate(loop, fj.with_overrides(params, tau_st=0.02))
    with pytest.raises(ValueError, match=r"deadband .*must be in \[0, 254\]"):
        fj.simulate(loop, fj.with_overrides(params, deadband=300.0))
    with pytest.raises(ValueError, match=r"sag .*must be in \[0, 0.95\]"):
        fj.simulate(loop, fj.with_overrides(params, sag=1.0))
    loop_b, params_b = fj.motor_scenario("wspd", "rotation", T=0.1, backlash=0.01)
    with pytest.raises(ValueError, match=r"k_g \(gear mesh stiffness .*must be in \(0, "):
        fj.simulate(loop_b, fj.with_overrides(params_b, k_g=1e5))
    with pytest.raises(ValueError, match=r"theta_w .* must be in \(0, inf\) in the backlash"):
        fj.simulate(loop_b, fj.with_overrides(params_b, theta_w=0.0))


def test_scenario_sets_draw_the_effects_over_their_ranges(capsys):
    import tuning
    from fpic_jax import cli as core_cli

    s = tuning.motor_scenarios("wspd", "rotation", loads=("none", "1"), T=0.1, effect_draws=3,
                               seed=4)
    assert s.size == 8 and s.labels[1] == "load none / effects 1"
    assert s.loop.plant == fj.dc_motor_backlash  # backlash is drawn
    P = s.params.plant
    for name, hi in tuning.EFFECT_RANGES.items():
        v = np.asarray(getattr(P, name))
        assert v[0] == 0 and v[4] == 0  # the loads' own rigs: effects off
        assert np.all((v >= 0) & (v <= hi)) and len(set(v.tolist())) == 7, name
    rigid = tuning.motor_scenarios("wspd", "rotation", loads=("1",), T=0.1, effect_draws=1,
                                   effect_ranges={"deadband": 20.0, "tau_st": 0.03})
    assert rigid.loop.plant == fj.dc_motor_effects
    with pytest.raises(ValueError, match="'k_g' is not a drawn effect"):
        tuning.motor_scenarios(loads=("1",), T=0.1, effect_draws=1, effect_ranges={"k_g": 1.0})
    with pytest.raises(ValueError, match=r"sag.* must be in \[0, 0.95\]"):
        tuning.motor_scenarios(loads=("1",), T=0.1, effect_draws=1, effect_ranges={"sag": 2.0})
    assert core_cli.main(["tune", "--plant", "puma3", "--effect-draws", "1"]) == 2
    err = capsys.readouterr().err
    assert "--effect-draws must be ≥ 0, and applies to --plant dc-motor only" in err
    assert len(err.strip().splitlines()) == 1
