"""The ``fpic`` command line (fpic_jax.cli), called in-process through ``main(argv)``.

Short horizons (``--set T=0.05``) keep every run fast; each distinct configuration compiles
once, so the runs below share configurations where they can (one module-scoped PUMA run).
"""

import json
import subprocess
import sys

import numpy as np
import pytest

import fpic_jax as fj
from fpic_jax import cli
from fpic_jax._metrics import tracking_metrics
from fpic_jax._params import ControlParams
from fpic_jax._scenarios import PUMA_CONTROL

REQUIRED = {
    "t",
    "q_nom",
    "q",
    "e",
    "Q",
    "qdd_des",
    "qdd_def",
    "qdd",
    "angle",
    "status",
    "status_step",
    "e_meas",
    "qd",
    "config",
}
PER_JOINT = ("q_nom", "q", "e", "Q", "qdd_des", "qdd_def", "qdd", "e_meas", "qd")
T_SHORT = 0.05
DT_PUMA = 1e-3


def _run(capsys, *argv):
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def puma_run(tmp_path_factory):
    """One puma3 wspd + rotation run writing both outputs (shared by several tests)."""
    d = tmp_path_factory.mktemp("puma")
    npz, js = d / "run.npz", d / "metrics.json"
    argv = [
        "simulate",
        "--plant",
        "puma3",
        "--controller",
        "wspd",
        "--deformation",
        "rotation",
        "--set",
        f"T={T_SHORT}",
        "--out",
        str(npz),
        "--json",
        str(js),
    ]
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(argv)
    return {"rc": rc, "npz": npz, "json": js, "out": out.getvalue(), "err": err.getvalue()}


# --------------------------------------------------------------------------------------------
# help


def test_top_level_help_lists_simulate(capsys):
    rc, out, _ = _run(capsys, "--help")
    assert rc == 0
    assert "simulate" in out and "COMMAND" in out


def test_simulate_help_documents_units_and_set_keys(capsys):
    rc, out, _ = _run(capsys, "simulate", "--help")
    assert rc == 0
    for unit in ("rad", "1/s", "rad/s²", "Hz"):
        assert unit in out
    lines = {
        ln.split()[0]: ln
        for ln in out.splitlines()
        if ln.strip() and ln.startswith("  ") and not ln.strip().startswith("-")
    }
    for key in (
        "Lambda",
        "lam",
        "p",
        "H",
        "eps",
        "lambda_a",
        "R",
        "qdd_max",
        "alpha",
        "Lambda_f",
        "ramp_steps",
        "dt",
        "T",
    ):
        assert key in lines, key
    # the defaults come from the scenario constants
    assert "1/s" in lines["Lambda"] and f"{PUMA_CONTROL.Lambda:g}" in lines["Lambda"].split()
    assert f"{PUMA_CONTROL.H:g}" in lines["H"].split()
    assert set(ControlParams._fields) <= set(cli.set_keys())


def test_no_command_is_a_usage_error(capsys):
    rc, _, err = _run(capsys)
    assert rc == 2 and "command is required" in err


@pytest.mark.slow
def test_console_script_help_does_not_load_commands():
    code = (
        "import sys; from fpic_jax.cli import main; rc = main(['--help']); "
        "assert 'tuning.tune_cli' not in sys.modules and 'matplotlib' not in sys.modules; "
        "sys.exit(rc)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "simulate" in r.stdout


def test_registry_lists_only_available_commands(monkeypatch):
    monkeypatch.setattr(cli, "COMMANDS", list(cli.COMMANDS))
    cli.register(cli.Command("ghost", "no_such_package_xyz.cli", "missing"))
    names = [c.name for c in cli.available_commands()]
    assert "simulate" in names and "ghost" not in names


# --------------------------------------------------------------------------------------------
# a good run


@pytest.mark.slow
def test_puma_run_succeeds_and_prints_report(puma_run):
    assert puma_run["rc"] == 0, puma_run["err"]
    out = puma_run["out"]
    for text in (
        "puma3",
        "wspd",
        "rotation",
        "0.001 s",
        "50",
        "OK",
        "joint 1",
        "joint 3",
        "e_max",
        "mu_e",
        "sigma_e",
        "rms Q",
        "chatter",
        "lambda_a*phi",
    ):
        assert text in out, text
    assert "joint 4" not in out


@pytest.mark.slow
def test_npz_keys_shapes_status(puma_run):
    N, n = round(T_SHORT / DT_PUMA), 3
    with np.load(puma_run["npz"], allow_pickle=False) as z:
        assert set(z.files) == REQUIRED
        assert z["t"].shape == (N,)
        assert z["angle"].shape == (N,)
        for k in PER_JOINT:
            assert z[k].shape == (N, n), k
        assert z["status"].shape == () and z["status"].dtype.kind == "i"
        assert int(z["status"]) == 0 and int(z["status_step"]) == -1
        np.testing.assert_allclose(z["t"], np.arange(N) * DT_PUMA)
        assert np.all(np.isfinite(z["q"]))
        config = json.loads(str(z["config"]))
    assert config["plant"] == "puma3" and config["controller"] == "wspd"
    assert config["deformation"] == "rotation" and config["N"] == N
    assert config["control"]["Lambda"] == PUMA_CONTROL.Lambda


@pytest.mark.slow
def test_npz_error_is_nominal_minus_position(puma_run):
    with np.load(puma_run["npz"]) as z:
        np.testing.assert_allclose(z["e"], z["q_nom"] - z["q"], rtol=0, atol=1e-15)
        assert np.max(np.abs(z["e"])) > 0.1  # the run starts off the trajectory


@pytest.mark.slow
def test_json_metrics_match_the_trajectory(puma_run):
    data = json.loads(puma_run["json"].read_text())
    m = data["metrics"]
    for k in ("e_max", "mu_e", "sigma_e", "rms_Q", "chattering"):
        assert len(m[k]) == 3 and all(np.isfinite(m[k])), k
    assert np.isfinite(m["angle_max"]) and m["angle_max"] > 0
    with np.load(puma_run["npz"]) as z:
        ref = tracking_metrics(z["t"], z["e"])
        np.testing.assert_allclose(m["e_max"], ref.e_max, rtol=1e-12)
        np.testing.assert_allclose(m["mu_e"], ref.mu_e, rtol=1e-12)
        np.testing.assert_allclose(m["rms_Q"], np.sqrt(np.mean(z["Q"] ** 2, axis=0)), rtol=1e-12)
        tv = np.sum(np.abs(np.diff(z["Q"], axis=0)), axis=0) / ((len(z["t"]) - 1) * DT_PUMA)
        np.testing.assert_allclose(m["chattering"], tv, rtol=1e-12)
    assert data["config"]["status"] == 0


@pytest.mark.slow
def test_window_restricts_the_metrics(capsys, tmp_path, puma_run):
    js = tmp_path / "w.json"
    rc, out, _ = _run(
        capsys, "simulate", "--set", f"T={T_SHORT}", "--window", "0.02:", "--json", str(js)
    )
    assert rc == 0 and "0.02: s" in out
    m = json.loads(js.read_text())["metrics"]
    assert m["window"] == [0.02, None] and m["samples"] == 30
    with np.load(puma_run["npz"]) as z:
        sel = z["t"] >= 0.02
        np.testing.assert_allclose(m["e_max"], np.max(np.abs(z["e"][sel]), axis=0), rtol=1e-12)


# --------------------------------------------------------------------------------------------
# the motor rig


@pytest.mark.slow
def test_dc_motor_load_1_setpoints_runs_and_reports_table_iii(capsys, tmp_path):
    npz, js = tmp_path / "m.npz", tmp_path / "m.json"
    rc, out, err = _run(
        capsys,
        "simulate",
        "--plant",
        "dc-motor",
        "--load",
        "1",
        "--experiment",
        "setpoints",
        "--set",
        "T=0.4",
        "--out",
        str(npz),
        "--json",
        str(js),
    )
    assert rc == 0, err
    assert "dc-motor" in out and "load 1" in out
    assert "set-point 1" in out and "overshoot" in out
    with np.load(npz) as z:
        N = z["t"].shape[0]
        assert N == 100 and z["q"].shape == (N, 1) and z["Q"].shape == (N, 1)
        assert not (int(z["status"]) & 7)  # no error flag (SATURATED is allowed)
        config = json.loads(str(z["config"]))
    assert config["load"] == "1" and config["plant_params"]["D_s"] == 1611.0
    assert config["experiment"] == "setpoints" and config["window"] is None
    sp = json.loads(js.read_text())["metrics"]["setpoints"]
    assert len(sp["t_s"]) == 1 and sp["step_time"] == [0.0]
    np.testing.assert_allclose(sp["level"], [np.pi / 4])
    np.testing.assert_allclose(sp["step_size"], [np.pi / 4])  # from rest at q = 0
    assert sp["overshoot_pct"][0] is not None and sp["overshoot_pct"][0] >= 0


def test_default_windows():
    assert fj.default_window("dc-motor", "trajectory") == (10.0, 45.0)  # Table IV
    assert fj.default_window("dc-motor", "trajectory", 45.0) == (10.0, 45.0)
    assert fj.default_window("dc-motor", "trajectory", 20.0) == (10.0, 20.0)  # cut at T
    assert fj.default_window("dc-motor", "trajectory", 4.0) == (2.0, 4.0)  # second half
    assert fj.default_window("dc-motor", "setpoints") is None
    assert fj.default_window("puma3") is None
    assert fj.default_window("puma3", horizon=10.0) == (1.0, 10.0)  # past the start transient
    assert fj.default_window("puma3", horizon=2.0) is None


# --------------------------------------------------------------------------------------------
# bad values: exit 2, one readable line, no traceback


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["--set", "Lambda=-1"], ["Lambda", "(0, inf)"]),
        (["--set", "foo=1"], ["foo", "valid keys", "Lambda", "lam", "H", "dt", "T"]),
        (["--set", "H=abc"], ["H", "abc", "not a number"]),
        (["--set", "Lambda"], ["KEY=VALUE"]),
        (["--load", "1"], ["--load", "dc-motor"]),
        (["--experiment", "setpoints"], ["--experiment"]),
        (["--plant", "dc-motor", "--noise-sigma", "1e-6"], ["--noise-sigma"]),
        (["--window", "abc"], ["--window"]),
    ],
)
def test_bad_values_exit_2(capsys, tmp_path, argv, needles):
    npz = tmp_path / "x.npz"
    rc, _, err = _run(capsys, "simulate", "--set", f"T={T_SHORT}", *argv, "--out", str(npz))
    assert rc == 2
    assert err.startswith("fpic: error: ") and "Traceback" not in err
    for needle in needles:
        assert needle in err, needle
    assert not npz.exists()


def test_argparse_choice_error_exits_2(capsys):
    rc, _, err = _run(capsys, "simulate", "--controller", "lqr")
    assert rc == 2 and "invalid choice" in err


# --------------------------------------------------------------------------------------------
# a failing run: exit 1


@pytest.mark.slow
def test_ws_without_deformation_diverges(capsys, tmp_path):
    npz = tmp_path / "ws.npz"
    base = [
        "simulate",
        "--plant",
        "puma3",
        "--controller",
        "ws",
        "--deformation",
        "none",
        "--set",
        f"T={T_SHORT}",
        "--out",
        str(npz),
    ]
    rc, _, err = _run(capsys, *base)
    assert rc == 1
    assert "DIVERGED" in err or "NONFINITE" in err
    assert "Traceback" not in err
    assert not npz.exists()  # without --no-throw nothing is written

    js = tmp_path / "ws.json"
    rc, out, err = _run(capsys, *base, "--no-throw", "--json", str(js))
    assert rc == 1 and ("DIVERGED" in err or "NONFINITE" in err)
    assert "nan" in out
    # no metric of a failed run may pass for a good one (NaN rows -> null, never 0)
    m = json.loads(js.read_text())["metrics"]
    for k in ("e_max", "mu_e", "sigma_e", "rms_Q", "chattering"):
        assert m[k] == [None, None, None], k
    assert m["angle_max"] is None
    with np.load(npz) as z:
        assert set(z.files) == REQUIRED
        status, step = int(z["status"]), int(z["status_step"])
        assert status & 3 and 0 <= step < 25
        assert np.all(np.isnan(z["e"][step:])) and np.all(np.isfinite(z["e"][:step]))


# --------------------------------------------------------------------------------------------
# noise


@pytest.mark.slow
def test_noise_is_reproducible_from_the_seed(capsys, tmp_path):
    def run(seed):
        npz = tmp_path / f"n{seed}_{len(list(tmp_path.iterdir()))}.npz"
        rc, _, err = _run(
            capsys,
            "simulate",
            "--noise-sigma",
            "1e-6",
            "--seed",
            str(seed),
            "--set",
            f"T={T_SHORT}",
            "--out",
            str(npz),
        )
        assert rc == 0, err
        with np.load(npz) as z:
            assert json.loads(str(z["config"]))["sensing"] == "noisy"
            return z["e_meas"] - z["e"]

    a, b, c = run(1), run(1), run(2)
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)
    assert np.any(a != 0)
