"""Firmware in the loop: the emulated rig with the C++ firmware core as its controller.

The firmware experiment (hardware.rig_model.FirmwareExperiment: C++ controller through ctypes,
plain-float motor plant) must give the JAX experiment's telemetry: the same encoder readings
(so the same e and q, exactly) and the same PWM to 1e-9 of its largest value, in double. Then
the real client on the pty: export → run with ``--controller firmware``; unsupported parameters
refused with an ERROR naming them; bad ``--controller`` values refused by argparse; a clear
error without g++. The tests that run the core skip when there is no host g++.
"""

from __future__ import annotations

import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
from fpic_jax import cli as core_cli
from hardware.client import RigClient, RigRefused
from hardware.emulator import RigEmulator, emulated_rig
from hardware.firmware import bindings
from hardware.messages import ErrorCode, Flag
from hardware.params_table import CONTROLLERS, DEFORMATIONS, SCHEMA, ParamTable
from hardware.rig_model import (
    Experiment,
    FirmwareExperiment,
    MotorPlant,
    RigActuator,
    RigLimits,
    rig_output_stage,
)
from tests.helpers import export_and_run

needs_gxx = pytest.mark.skipif(shutil.which("g++") is None, reason="no host g++")
TIMEOUT = 2.0
#: PWM (and q̈^Des, q̈^Def) agreement, relative to the run's largest |value| (measured ~1e-14).
PWM_RTOL = 1e-9


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """Build the core into a fresh directory (not the user's cache) for this module."""
    with pytest.MonkeyPatch.context() as mp:
        path = tmp_path_factory.mktemp("firmware_cache")
        mp.setenv(bindings.CACHE_ENV, str(path))
        yield path


def values(**changes) -> dict[str, float]:
    v = ParamTable(SCHEMA).as_dict()
    for k, x in changes.items():
        if k == "controller":
            x = float(CONTROLLERS.index(x))
        elif k == "deformation":
            x = float(DEFORMATIONS.index(x))
        v[k] = float(x)
    return v


def run_all(exp) -> np.ndarray:
    rows = []
    while not exp.done:
        rows += exp.advance()
    exp.close()
    return np.array([s[:-1] for s in rows]), np.array([s.flags for s in rows])


def test_plant_mirror_matches_fpic_jax():
    rng = np.random.default_rng(0)
    for load, dt in (("1", 0.004), ("2", 0.0015)):
        P = fj.motor_params(load)
        substeps = max(1, round(dt / 5e-4))
        mirror = MotorPlant(P, dt, substeps)
        step = jax.jit(lambda s, u: fj.integrate(fj.dc_motor, P, s, u, dt, substeps))  # noqa: B023
        for _ in range(20):
            q, qd, u = rng.normal(0, 5), rng.normal(0, 5), rng.normal(0, 200)
            state = fj.PlantState(jnp.array([q]), jnp.array([qd]), jnp.zeros(1))
            ref = step(state, jnp.array([u]))
            got = mirror.integrate(q, qd, u)
            for g, r in zip(got, (ref.q, ref.qd, ref.qdd), strict=True):
                assert abs(g - float(r[0])) <= 1e-13 * max(1.0, abs(float(r[0]))), (g, r)


@pytest.mark.parametrize("effects", [
    dict(deadband=12.0, tau_st=0.024, sag=0.1, i_lim=0.6),
    dict(deadband=12.0, tau_st=0.024, sag=0.1, i_lim=0.6, backlash=0.02),
])
def test_plant_mirror_matches_fpic_jax_with_the_effects(effects):
    """The bench's effects (issue 24) in the mirror, the backlash plant's motor side carried
    over 30 periods."""
    rng = np.random.default_rng(1)
    dt, substeps = 0.004, 8
    P = fj.motor_params("1", **effects)
    plant = fj.motor_plant(P)
    mirror = MotorPlant(P, dt, substeps)
    step = jax.jit(lambda s, u: fj.integrate(plant, P, s, u, dt, substeps))
    state = fj.plant_state(plant, P, jnp.array([0.3]), jnp.array([0.0]))
    q, qd = 0.3, 0.0
    mirror.home(q, qd)
    for _ in range(30):
        u = rng.normal(0, 120)
        state = step(state, jnp.array([u]))
        got = mirror.integrate(q, qd, u)
        q, qd = got[0], got[1]
        for g, r in zip(got, (state.q, state.qd, state.qdd), strict=True):
            assert abs(g - float(r[0])) <= 1e-11 * max(1.0, abs(float(r[0]))), (g, r)
    if plant.backlash:
        assert abs(mirror.q_m - float(state.internal.q[0])) <= 1e-11


def test_output_stage_matches_rig_actuator():
    limits = RigLimits(100.0, 3.0, 12.0)
    act = RigActuator()
    for q in (-13.0, 0.0, 13.0):
        for qd in (-4.0, 0.5, 4.0):
            for u in (-300.0, -50.0, 0.0, 50.0, 300.0, float("nan"), float("inf")):
                want = float(act.force(limits, jnp.array(q), jnp.array(qd), jnp.array(u)))
                assert rig_output_stage(limits, q, qd, u) == want, (q, qd, u)


@needs_gxx
@pytest.mark.parametrize(
    "changes, experiment, T, load, plant",
    [
        ({}, "trajectory", 2.0, "1", None),  # the rig's defaults: WSPD + rotation, 4 ms
        (
            dict(controller="pid", deformation="none", dt=0.0015, Lambda=15.0),
            "setpoints",
            1.0,
            "2",
            None,
        ),
        # absurd gains: the PWM and velocity limits act (the rig's output stage)
        (dict(Lambda=1e6, lam=1e6, R=1e100, pwm_limit=100.0, vel_limit=3.0), "trajectory", 1, "1",
         None),
        # the bench's effects (issue 24), the two-mass plant: the mirror's physics in the loop
        ({}, "trajectory", 1.0, "1", dict(deadband=12.0, tau_st=0.024, sag=0.05,
                                          backlash=0.02)),
    ],
)
@pytest.mark.slow
def test_firmware_experiment_equals_jax(cache, changes, experiment, T, load, plant):
    v = values(**changes)
    ref, ref_flags = run_all(Experiment(v, experiment, T, load, plant=plant))
    got, flags = run_all(FirmwareExperiment(v, experiment, T, load, plant=plant))
    assert got.shape == ref.shape == (round(T / v["dt"]), 11)
    names = ("step", "t", "q_nom", "q", "e", "pwm", "qdd_des", "qdd_def", "qd", "qdd", "angle")
    col = {k: j for j, k in enumerate(names)}
    for k in ("step", "t", "q_nom", "q", "e"):  # the same encoder counts, step by step
        np.testing.assert_array_equal(got[:, col[k]], ref[:, col[k]], err_msg=k)
    for k in ("pwm", "qdd_des", "qdd_def", "qd", "qdd", "angle"):
        scale = np.max(np.abs(ref[:, col[k]]))
        err = np.max(np.abs(got[:, col[k]] - ref[:, col[k]]))
        assert err <= PWM_RTOL * max(scale, 1e-300), (k, err, scale)
    np.testing.assert_array_equal(flags, ref_flags)
    if "pwm_limit" in changes:
        assert np.max(np.abs(got[:, col["pwm"]])) == 100.0
        assert any(f & Flag.PWM_LIMITED for f in flags)


#: The DUE build (float, integer weighted sum) against the JAX controller in double: step by step
#: over 0.5 s, |Δe| relative to max|e| (measured 9e-7 rad of 0.09: 1e-5); over whole runs the
#: encoder counts drift apart (float rounding moves a count), so max|e| and mean|e| are compared
#: (measured over 45 s: 0.09948 both, mean 0.04749 vs 0.04779).
DUE_STEP_RTOL, DUE_METRIC_RTOL = 1e-3, 0.02


@needs_gxx
@pytest.mark.slow
def test_due_build_in_the_loop_tracks_like_jax(cache):
    v = values()
    lib = bindings.load_library(variant="due")
    ref, _ = run_all(Experiment(v, "trajectory", 3.0, "1"))
    got, _ = run_all(FirmwareExperiment(v, "trajectory", 3.0, "1", lib))
    e_ref, e_got, t = ref[:, 4], got[:, 4], ref[:, 1]
    head = t < 0.5
    scale = np.max(np.abs(e_ref))
    assert np.max(np.abs(e_got - e_ref)[head]) <= DUE_STEP_RTOL * scale
    assert not np.array_equal(e_got, e_ref)  # it is another build: float, fixed-point sum
    for f in (np.max, np.mean):
        a, b = f(np.abs(e_got)), f(np.abs(e_ref))
        assert abs(a - b) <= DUE_METRIC_RTOL * b, (f.__name__, a, b)
    with bindings.FirmwareController(v, float(fj.SensingParams().resolution), lib) as ctl:
        first = [ctl.step(c, 4 * np.pi, 0.0, 0.0).pwm for c in (4192, 4193, 4195)]
        ctl.reset()  # the variant ABI has no reset: a fresh controller
        assert [ctl.step(c, 4 * np.pi, 0.0, 0.0).pwm for c in (4192, 4193, 4195)] == first
    with pytest.raises(ValueError, match="variant"):
        bindings.load_library(variant="uno")


@needs_gxx
@pytest.mark.slow
def test_controller_reset_and_pool(cache):
    v = values()
    res = float(fj.SensingParams().resolution)
    counts = [4000, 4001, 4003, 4002]

    def run(ctl):
        return [ctl.step(c, 4 * np.pi, 0.0, -0.8 * np.pi**2).pwm for c in counts]

    with bindings.FirmwareController(v, res) as ctl:
        first = run(ctl)
        ctl.reset()
        assert run(ctl) == first  # reset restarts the histories
    for _ in range(12):  # more than the core's pool of 8: each slot is given back
        bindings.FirmwareController(v, res).close()


@needs_gxx
@pytest.mark.slow
def test_unsupported_parameters_named(cache):
    for changes, name, choice in (
        (dict(controller="ws"), "controller", "ws"),
        (dict(controller="foctc"), "controller", "foctc"),
        (dict(deformation="linear"), "deformation", "linear"),
    ):
        with pytest.raises(bindings.UnsupportedParameter, match=f"{name} '{choice}' is not in"):
            FirmwareExperiment(values(**changes), "trajectory", 1.0, "none")


@pytest.fixture
def firmware_rig(cache, tmp_path):
    with emulated_rig(str(tmp_path / "eeprom.bin"), controller="firmware") as (emu, _, _):
        yield emu
    assert emu.error is None, emu.error


@needs_gxx
@pytest.mark.slow
def test_export_run_round_trip_on_the_pty(firmware_rig, tmp_path, capsys):
    emu = firmware_rig
    d = export_and_run(emu.path, tmp_path, capsys)
    assert len(d["t"]) == 250 and d["step"][-1] == 249
    # the C++ controller's telemetry is the JAX core's rollout (float32 on the wire)
    loop, params = fj.motor_scenario(
        "wspd", "rotation", T=1.0, h_max=350, Lambda=30.0, lam=80.0, H=200.0
    )
    ref = fj.simulate(loop, params).trajectory
    np.testing.assert_allclose(d["e"], np.asarray(ref.e_meas)[:, 0], atol=2e-6)
    np.testing.assert_allclose(d["pwm"], np.asarray(ref.Q)[:, 0], rtol=1e-5, atol=1e-3)
    assert emu.ended == [int(Flag.END)]


@needs_gxx
@pytest.mark.slow
def test_unsupported_parameter_is_an_error_reply(firmware_rig):
    emu = firmware_rig
    with RigClient(emu.path, timeout=TIMEOUT) as c:
        c.set("deformation", float(DEFORMATIONS.index("linear")))
        c.commit()
        with pytest.raises(RigRefused, match="deformation 'linear' is not in the firmware") as exc:
            c.start("trajectory", 1.0, 10)
        assert exc.value.code == ErrorCode.BAD_PARAM and exc.value.param == "deformation"
        c.set("deformation", float(DEFORMATIONS.index("none")))  # the rig still serves
        c.commit()
        c.start("setpoints", 0.2, 10)
        samples = list(c.telemetry())
    assert samples[-1].flags == Flag.END and emu.experiment is None


def test_bad_controller_rejected_by_argparse(capsys):
    assert core_cli.main(["rig", "emulate", "--controller", "verilog"]) == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'verilog'" in err and "firmware" in err
    assert core_cli.main(["demo", "--controller", "cuda"]) == 2
    with pytest.raises(ValueError, match="controller must be one of jax, firmware"):
        RigEmulator(os.devnull, controller="verilog")
    assert core_cli.main(["rig", "emulate", "--help"]) == 0
    assert "firmware" in capsys.readouterr().out


def test_no_compiler_is_a_clear_error(monkeypatch, tmp_path, capsys):
    from hardware.firmware import build

    monkeypatch.setattr(build, "compiler", lambda: None)
    with pytest.raises(
        RuntimeError, match="no g\\+\\+ .*apt-get install g\\+\\+.*--controller jax"
    ):
        bindings.load_library(tmp_path)
    storage = str(tmp_path / "eeprom.bin")
    argv = ["rig", "emulate", "--controller", "firmware", "--storage", storage]
    assert core_cli.main(argv) == 1
    assert "no g++" in capsys.readouterr().err
