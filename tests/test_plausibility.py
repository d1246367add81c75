"""Issue 23 item 15: physically implausible plants are refused, naming what is wrong: plant
constants outside what such a plant can have (the registry's intervals, for every entry point:
a model file, ``--set``, ``simulate``, identification) and a ``LagrangianPlant`` whose mass
matrix is not positive definite at the start state."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
import tuning
from fpic_jax.cli import main


def _record(**params):
    return {"schema": fj.MODEL_SCHEMA_VERSION, "plant": "dc-motor", "params": params}


@pytest.mark.parametrize("name, value", [
    ("J", 1e-300), ("J", 1e300), ("u_max", 1e-9), ("tau_s", 1e12), ("omega0", 1e-9),
    ("D_s", 1e15), ("l_e", 1e3),
])
def test_a_model_file_with_an_implausible_motor_is_refused_naming_it(name, value, tmp_path,
                                                                   capsys):
    with pytest.raises(ValueError, match=rf"params\.{name} \(.*\) must be in"):
        fj.validate_model(_record(**{name: value}))
    path = tmp_path / "model.json"
    path.write_text(__import__("json").dumps(_record(**{name: value})))
    assert main(["simulate", "--plant", "dc-motor", "--model", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"params.{name}" in err and len(err.strip().splitlines()) == 1


def test_implausible_motor_constants_are_refused_by_set_and_by_identification():
    with pytest.raises(ValueError, match=r"J \(reflected rotor.*\) must be in"):
        fj.validate(*fj.motor_scenario(J=1e300))
    spec = tuning.motor_spec(u_max=1e-9)
    with pytest.raises(ValueError, match=r"u_max \(PWM full scale\) must be in \[1"):
        tuning.simulate_log(spec, np.ones(300), 4e-3)
    good = tuning.simulate_log(tuning.motor_spec(), 100 * np.sin(np.arange(300) * 0.05), 4e-3)
    with pytest.raises(ValueError, match=r"J \(reflected rotor.*\) must be in"):
        tuning.identify([good], tuning.motor_spec(), start={"J": 1e-300})


def test_every_plant_constant_has_a_finite_plausible_interval():
    """The check is the registry's: a plant parameter added later must say what a plant can
    have (``_plant(..., valid=(lo, hi))``), or nothing refuses J = 1e300."""
    for p in fj.PARAMS.group("plant"):
        assert math.isfinite(p.hi), f"{p.name}: give it valid=(lo, hi) in fpic_jax/_spec.py"
        assert p.contains(float(p.default_for(p.parts[0]))), p.name


def _arm(sign_at_pi: bool = False):
    """Two unit links whose second inertia is cos q₀ (negative beyond ±π/2) when
    ``sign_at_pi``, else −m·I (negative definite everywhere)."""
    if sign_at_pi:
        M = lambda P, q: jnp.diag(jnp.stack([P["m"], P["m"] * jnp.cos(q[0])]))
    else:
        M = lambda P, q: -P["m"] * jnp.eye(2)
    return fj.LagrangianPlant(2, M, lambda P, q, qd: jnp.zeros(2), "arm")


def _loop(plant, q0):
    loop = fj.ClosedLoop(plant=plant, block=fj.BLOCKS["wspd"], deformation=fj.NoDeformation(),
                         model=fj.InverseDynamics(plant), sensing=fj.ExactSensing(),
                         reference=fj.CustomReference(2, lambda P, t: jnp.zeros(2) * t),
                         dt=1e-3, n_steps=10, h_max=1)
    params = fj.LoopParams(fj.ControlParams(H=1.0), {"m": 1.0}, {"m": 1.0}, fj.SensingParams(),
                           (), jnp.asarray(q0), jnp.zeros(2))
    return loop, params


def test_a_lagrangian_plant_whose_mass_matrix_is_not_positive_definite_is_refused():
    with pytest.raises(ValueError, match=r"arm: the mass matrix M\(q\) at q = \[0, 0\] rad is "
                                         r"not positive definite \(eigenvalues -1, -1\)"):
        fj.validate(*_loop(_arm(), [0.0, 0.0]))
    # positive definite at q = 0 but not at the start state
    fj.validate(*_loop(_arm(sign_at_pi=True), [0.0, 0.0]))
    with pytest.raises(ValueError, match=r"at q = \[3, 0\] rad is not positive definite"):
        fj.validate(*_loop(_arm(sign_at_pi=True), [3.0, 0.0]))
    with pytest.raises(ValueError, match="not positive definite"):
        fj.simulate(*_loop(_arm(), [0.0, 0.0]))
    # identification too, before any work: simulate_log at its start, identify at each log's
    spec = tuning.PlantSpec(_arm(sign_at_pi=True), {"m": 1.0}, name="arm", default_fit=("m",))
    with pytest.raises(ValueError, match="not positive definite"):
        tuning.simulate_log(spec, np.ones((300, 2)), 1e-3, q0=[3.0, 0.0])
    log = fj.make_log(np.arange(300) * 1e-3, np.stack([3.0 + 1e-3 * np.sin(np.arange(300)),
                                                        np.zeros(300)], 1),
                      np.ones((300, 2)) * np.arange(300)[:, None])
    with pytest.raises(ValueError, match=r"at q = \[3, 0\] rad is not positive definite"):
        tuning.identify([log], spec)
