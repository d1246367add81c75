"""The parameter registry is the one source of every parameter's facts, and the layers keep to
the public API (docs/architecture.md)."""

import json
import math
import pathlib
import re

import numpy as np
import pytest

import fpic_jax as fj
import tuning
from fpic_jax import cli
from fpic_jax.command_line import parse_sets, set_keys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_pytrees_are_the_registry_groups():
    assert fj.ControlParams._fields == fj.PARAMS.names("control")
    assert fj.SensingParams._fields == fj.PARAMS.names("sensing")
    assert fj.MotorParams._fields == fj.PARAMS.names("plant", "dc-motor")
    assert fj.PumaParams._fields == fj.PARAMS.names("plant", "puma3")
    assert fj.ControlParams() == fj.ControlParams(**fj.PARAMS.defaults("control"))
    assert fj.PUMA_EXACT == fj.PumaParams(**fj.PARAMS.defaults("plant", "puma3", "puma3"))
    assert "Λ, error decay rate [1/s]" in fj.ControlParams.__doc__


def test_every_default_and_tuning_interval_is_valid():
    for p in fj.PARAMS.values():
        for key, v in [("default", p.default), *p.defaults.items()]:
            if v is not None and p.kind in ("real", "integer") and p.group != "loop":
                assert p.contains(float(v)), (p.name, key, v)
        if p.tunable:
            lo, hi = p.bounds
            assert lo < hi and lo >= p.lo and hi <= p.hi, p.name
            assert p.kind == "real"
    assert {p.name for p in fj.PARAMS.tunable()} == set(tuning.DEFAULT_BOUNDS)


def test_names_are_in_one_place():
    assert fj.CONTROLLERS == fj.PARAMS["controller"].choices == tuple(fj.BLOCKS)
    assert fj.DEFORMATION_NAMES == fj.PARAMS["deformation"].choices == tuple(fj.DEFORMATIONS)
    assert tuple(fj.LOADS) == fj.LOAD_NAMES


def test_a_bad_registry_is_refused():
    good = fj.PARAMS["Lambda"]
    with pytest.raises(ValueError, match="registered twice"):
        fj.Registry([good, good])
    with pytest.raises(ValueError, match="tunable parameter is real with bounds"):
        fj.Registry([fj.Param("x", "control", "", "1", "x", tunable=True)])
    with pytest.raises(ValueError, match="rig indices"):
        fj.Registry([fj.Param("x", "rig", "", "1", "x", rig_index=1)])
    with pytest.raises(KeyError, match="unknown parameter 'nope'"):
        fj.PARAMS["nope"]


@pytest.mark.parametrize(
    "override, message",
    [
        (dict(Lambda=-1.0), r"Lambda \(error decay rate Λ \[1/s\]\) must be in \(0, inf\)"),
        (dict(J=0.0), r"plant.J \(reflected rotor \+ gearbox inertia \[kg·m²\]\) must be in"),
        (dict(tau_c=-0.1), r"plant.tau_c .* must be in \[0, 10000\]"),
        (dict(f_c=-1.0), r"f_c \(IIR cut-off \[Hz\]\) must be in \(0, inf\)"),
    ],
)
def test_validation_messages_come_from_the_registry(override, message):
    loop, params = fj.motor_scenario(T=0.1, **override)
    with pytest.raises(ValueError, match=message):
        fj.validate(loop, params)


def test_plant_parameters_are_set_keys(tmp_path, capsys):
    assert {"J", "tau_s", "D_s"} <= set(set_keys("dc-motor"))
    assert {"m2", "L3"} <= set(set_keys("puma3")) and "J" not in set_keys("puma3")
    with pytest.raises(ValueError, match="not used on puma3"):
        parse_sets(["J=0.1"], "puma3")
    out = tmp_path / "m.json"
    rc = cli.main(["simulate", "--plant", "dc-motor", "--set", "T=0.2", "--set", "J=0.03",
                   "--json", str(out)])
    assert rc == 0
    config = json.loads(out.read_text())["config"]
    assert config["plant_params"]["J"] == 0.03 and config["set"]["J"] == 0.03
    rc = cli.main(["simulate", "--plant", "dc-motor", "--set", "T=0.2", "--set", "J=-1"])
    assert rc == 2 and "plant.J" in capsys.readouterr().err


def test_run_metrics_is_per_joint_and_pools_exactly():
    rng = np.random.default_rng(0)
    N, n, dt = 200, 3, 1e-3
    t = np.arange(N) * dt
    tr = fj.Trajectory(t=t, q_nom=np.zeros((N, n)), q=np.zeros((N, n)), qd=np.zeros((N, n)),
                       e=rng.normal(size=(N, n)), e_meas=np.zeros((N, n)),
                       qd_meas=np.zeros((N, n)), qdd_meas=np.zeros((N, n)),
                       Q=rng.normal(size=(N, n)), qdd_des=np.zeros((N, n)),
                       qdd_def=np.zeros((N, n)), qdd=np.zeros((N, n)), angle=rng.normal(size=N))
    m = fj.run_metrics(tr, dt, (0.05, 0.15))
    inside = (t >= 0.05) & (t <= 0.15)
    a = np.abs(tr.e[inside])
    np.testing.assert_allclose(m.mu_e, a.mean(0), rtol=1e-14)
    np.testing.assert_allclose(m.e_max, a.max(0), rtol=1e-14)
    np.testing.assert_allclose(m.rms_Q, np.sqrt((tr.Q[inside] ** 2).mean(0)), rtol=1e-14)
    tv = np.abs(np.diff(tr.Q[inside], axis=0)).sum(0) / ((inside.sum() - 1) * dt)
    np.testing.assert_allclose(m.chattering, tv, rtol=1e-12)
    pooled = m.pooled()
    np.testing.assert_allclose(pooled["mu_e"], a.mean(), rtol=1e-14)
    np.testing.assert_allclose(pooled["sigma_e"], a.std(), rtol=1e-10)
    np.testing.assert_allclose(pooled["rms_Q"], np.sqrt((tr.Q[inside] ** 2).mean()), rtol=1e-14)
    assert int(m.samples) == inside.sum() and m.window == (0.05, 0.15)
    assert math.isnan(float(fj.run_metrics(tr, dt, (5.0, 6.0)).mu_e[0]))  # empty window


def test_packages_use_only_the_public_core():
    private = re.compile(r"(from|import)\s+fpic_jax\._|from\s+fpic_jax\.cli\s+import|"
                         r"import\s+fpic_jax\.cli")
    offenders = [
        f"{path.relative_to(ROOT)}:{i}"
        for pkg in ("tuning", "sims", "hardware", "bench")
        for path in sorted((ROOT / pkg).rglob("*.py"))
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if private.search(line)
    ]
    assert offenders == []


def test_commands_are_found_through_entry_points():
    names = {c.name for c in cli.available_commands()}
    assert {"simulate", "tune", "sweep", "reproduce", "rig", "demo"} <= names
    from importlib.metadata import entry_points

    declared = {ep.name for ep in entry_points(group="fpic_jax.commands")}
    assert declared == names - {"simulate"}
