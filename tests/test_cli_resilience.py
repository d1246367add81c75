"""Issue 13: the faults found when the rig and the CLI were tried adversarially, each reproduced.

Nothing here runs a long simulation: every refusal happens before anything is compiled, and the
rig tests start an emulator without an experiment.
"""

import json
import pathlib
import re
import shlex
import subprocess
import sys
import time
import warnings

import jax.numpy as jnp
import pytest

import fpic_jax as fj
from fpic_jax import cli
from fpic_jax._loop import RECORDED_FIELDS
from fpic_jax._memory import MEMORY_FRACTION

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _fpic(capsys, *argv):
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


# -- 1. runs that cannot fit are refused, with the estimate -----------------------------------


@pytest.mark.parametrize(
    "sets, pattern",
    [
        (["T=1e6"], r"needs ≈ \d.* GiB; this machine allows .*: shorten T or raise dt"),
        (["H=1e9"], r"h_max = 1000000000\) needs ≈ .*lower H"),
        (["dt=1e-300"], r"T/dt = 10 s / 1e-300 s .* at most 2147483647 .*shorten T or raise dt"),
        (["T=1e10", "dt=1e-300"], r"T/dt = 1e\+10 s / 1e-300 s = inf"),
        (["T=3e6"], r"T/dt = 3e\+06 s / 0.001 s = 3e\+09 control steps"),
    ],
)
def test_simulate_refuses_a_run_that_cannot_fit(capsys, sets, pattern):
    t0 = time.monotonic()
    rc, _, err = _fpic(capsys, "simulate", *(x for s in sets for x in ("--set", s)))
    assert rc == 2, err
    assert err.startswith("fpic: error: ") and "Traceback" not in err
    assert re.search(pattern, err), err
    assert time.monotonic() - t0 < 20  # refused up front, nothing allocated


def test_estimate_memory_is_public_and_scales():
    loop, _ = fj.puma_scenario("wspd", "rotation", T=10.0)
    one = fj.estimate_memory(loop)
    records = loop.n_steps * (len(RECORDED_FIELDS) * loop.n + 1) * 8
    assert records < one < 3 * records  # the records, the trajectory, the inputs, the buffers
    assert fj.estimate_memory(loop, batch=4) == 4 * one
    assert fj.estimate_memory(loop.replace(h_max=10**6)) > one + 10**6 * 6 * 8  # the history


def test_simulate_and_batch_refuse_beyond_the_limit(monkeypatch):
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.01)
    need = fj.estimate_memory(loop)
    monkeypatch.setenv("FPIC_MEMORY_LIMIT", str(need - 1))
    with pytest.raises(ValueError, match=r"needs ≈ .*FPIC_MEMORY_LIMIT allows"):
        fj.simulate(loop, params)
    monkeypatch.setenv("FPIC_MEMORY_LIMIT", str(2 * need - 1))
    batch = fj.stack_params([params, params])
    with pytest.raises(ValueError, match=r"batch 2\) needs .*run fewer elements at once"):
        fj.simulate_batch(loop, batch)
    monkeypatch.setenv("FPIC_MEMORY_LIMIT", "lots")
    with pytest.raises(ValueError, match="FPIC_MEMORY_LIMIT='lots': must be a number of bytes"):
        fj.memory_limit()


def test_memory_limit_is_a_fraction_of_the_machine(monkeypatch):
    import os

    monkeypatch.delenv("FPIC_MEMORY_LIMIT", raising=False)
    phys = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    assert fj.memory_limit() <= phys * MEMORY_FRACTION
    # an accelerator's own memory, when it reports a smaller one (no GPU here: simulated)
    monkeypatch.setattr("fpic_jax._memory._device_limit", lambda: 2**30)
    assert fj.memory_limit() == 2**30
    with pytest.raises(ValueError, match=r"needs ≈ 2 GiB; the [A-Z]+ holds 1 GiB: x"):
        fj.require_memory(2**31, "it", "x")


@pytest.mark.parametrize(
    "grids",
    [
        ["Lambda=1:2:1000000", "lam=1:2:1000000"],  # 10¹² points from small axes
        ["Lambda=1:2:1000000000000"],  # one axis of 10¹² values
    ],
)
def test_sweep_refuses_a_grid_that_cannot_fit_before_building_it(capsys, tmp_path, grids):
    t0 = time.monotonic()
    argv = ["sweep", "--loads", "none", "--out", tmp_path / "s.npz", "--no-progress"]
    rc, out, err = _fpic(capsys, *argv, *(x for g in grids for x in ("--grid", g)))
    assert rc == 2 and "needs ≈" in err and "Traceback" not in err, err
    assert time.monotonic() - t0 < 20 and not (tmp_path / "s.npz").exists()


def test_tune_refuses_a_batch_that_cannot_fit(capsys, tmp_path):
    t0 = time.monotonic()
    rc, _, err = _fpic(capsys, "tune", "--T", "1e5", "--steps", "1", "--no-progress",
                       "--no-plots", "--out", tmp_path / "g.json")
    assert rc == 2 and "needs ≈" in err and "shorten T" in err, err
    assert time.monotonic() - t0 < 20


BIG = "1" + "0" * 40


@pytest.mark.parametrize(
    "argv, pattern",
    [
        (["simulate", "--seed", BIG, "--noise-sigma", "1e-6"], r"--seed must be an integer in"),
        (["simulate", "--set", "H=1e400"], r"H must be finite; got inf"),
        (["tune", "--mismatch-draws", BIG, "--T", "0.1"], r"3e\+40 scenario runs .* needs ≈"),
        (["tune", "--plant", "puma3", "--noise-sigma", "1e-6", "--noise-seeds", BIG],
         r"--noise-seeds: .1000.* is not an"),
        (["sweep", "--random", BIG, "--bounds", "Lambda=1:2"], r"1e\+40 points .* needs ≈"),
    ],
)
def test_absurd_numbers_exit_2(capsys, argv, pattern):
    t0 = time.monotonic()
    rc, _, err = _fpic(capsys, *argv)
    assert rc == 2 and re.search(pattern, err), err
    assert time.monotonic() - t0 < 20


@pytest.mark.slow
def test_sweep_chunk_larger_than_the_grid_is_clamped(capsys, tmp_path):
    rc, out, err = _fpic(capsys, "sweep", "--grid", "Lambda=20:30:2", "--chunk", BIG, "--T", "0.05",
                         "--loads", "none", "--out", tmp_path / "s.npz", "--no-progress")
    assert rc == 0 and "0 of 2 points failed" in out, err


# -- 2. tracebacks instead of exit 2 ------------------------------------------------------------


def _write(tmp_path, text, name="g.json"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "text, pattern",
    [
        ('{"controller": "wspd", "params": {"H": 1%s}}' % ("0" * 400), r"params\.H must be"),
        ('{"controller": "wspd", "params": {"Lambda": 1%s}}' % ("0" * 400),
         r"params\.Lambda must be a finite number"),
        ('{"controller": "wspd", "H": 1%s, "params": {}}' % ("0" * 400), r"H must be"),
        ("[" * 200_000 + "]" * 200_000, r"nested too deeply"),
        ('{"controller": "wspd", "params": {"Lambda": 30, "Lambda": 40}}',
         r"key 'Lambda' appears twice"),
        ('{"controller": "wspd", "controller": "pid", "params": {}}',
         r"key 'controller' appears twice"),
    ],
)
def test_bad_gains_files_exit_2_naming_the_field(capsys, tmp_path, text, pattern):
    path = _write(tmp_path, text)
    with pytest.raises(ValueError, match=pattern):
        fj.load_gains(str(path))
    rc, _, err = _fpic(capsys, "rig", "export", path, "--port", tmp_path / "no-such-port")
    assert rc == 2 and "Traceback" not in err, err


@pytest.mark.parametrize(
    "argv, pattern",
    [
        (["run", "--duration", "1e40"], r"--duration: must be a number in \(0, 3600\] s"),
        (["run", "--duration", "nan"], r"--duration: must be a number in \(0, 3600\] s"),
        (["run", "--decimation", "70000"], r"--decimation: must be an integer in \[1, 65535\]"),
        (["run", "--decimation", "0"], r"--decimation: must be an integer in \[1, 65535\]"),
        (["info", "--timeout", "0"], r"--timeout: must be a number in \(0, "),
        (["info", "--timeout", "-1"], r"--timeout: must be a number in \(0, "),
        (["info", "--timeout", "nan"], r"--timeout: must be a number in \(0, "),
        (["info", "--retries", "-1"], r"--retries: must be an integer in \[0, "),
        (["info", "--baud", "0"], r"--baud: must be an integer in \[1, "),
    ],
)
def test_rig_options_are_checked_up_front(capsys, tmp_path, argv, pattern):
    full = {"run": ["--experiment", "trajectory", "--duration", "1", "--csv", tmp_path / "r.csv"],
            "info": []}[argv[0]]
    rc, _, err = _fpic(capsys, "rig", argv[0], "--port", tmp_path / "no-such-port", *full,
                       *argv[1:])
    assert rc == 2, err
    assert re.search(pattern, err), err


# -- 3. a user plant with wrong shapes ------------------------------------------------------------


def _pendulum(mass_matrix=None, bias=None, plant=None):
    m = mass_matrix or (lambda P, q: jnp.array([[P["m"] * P["l"] ** 2]]))
    b = bias or (lambda P, q, qd: P["m"] * 9.81 * P["l"] * jnp.sin(q))
    pendulum = fj.LagrangianPlant(n=1, mass_matrix=m, bias=b, name="pendulum")
    good = fj.LagrangianPlant(n=1, mass_matrix=lambda P, q: jnp.array([[P["m"] * P["l"] ** 2]]),
                              bias=lambda P, q, qd: P["m"] * 9.81 * P["l"] * jnp.sin(q))
    loop = fj.ClosedLoop(
        plant=pendulum, block=fj.WSPD(), deformation=fj.Rotation(),
        model=fj.InverseDynamics(good), sensing=fj.ExactSensing(),
        reference=fj.Cosine(), dt=1e-3, n_steps=20, h_max=10,
    )
    params = fj.LoopParams(
        control=fj.ControlParams(Lambda=10.0, lam=40.0, H=10.0, lambda_a=0.1, R=1e5),
        plant=plant or {"m": 1.0, "l": 0.5}, model={"m": 1.2, "l": 0.45},
        sensing=fj.SensingParams(), reference=fj.CosineParams((0.5,), (2.0,), (0.0,)),
        q0=jnp.zeros(1), qd0=jnp.zeros(1),
    )
    return loop, params


@pytest.mark.parametrize(
    "kw, pattern",
    [
        ({"mass_matrix": lambda P, q: jnp.eye(2)},
         r"mass_matrix returned shape \(2, 2\); expected \(1, 1\) for n = 1"),
        ({"mass_matrix": lambda P, q: jnp.asarray(P["m"])},
         r"mass_matrix returned shape \(\); expected \(1, 1\) for n = 1"),
        ({"bias": lambda P, q, qd: jnp.zeros((2, 2))},
         r"bias returned shape \(2, 2\); expected \(1,\) for n = 1"),
        ({"plant": {"m": 1.0}}, r"mass_matrix\(params, q\) raised KeyError 'l'"),
        ({"mass_matrix": lambda P, q: jnp.array([[P["m"] / q[0]]])},
         r"mass_matrix returned non-finite values"),
        ({"mass_matrix": lambda P, q: jnp.array([[1j]])}, r"mass_matrix returned complex"),
    ],
)
def test_user_plant_outputs_checked_before_running(kw, pattern):
    loop, params = _pendulum(**kw)
    with pytest.raises(ValueError, match=pattern):
        fj.validate(loop, params)
    with pytest.raises(ValueError, match=pattern):
        fj.simulate(loop, params)


def test_good_user_plant_validates_alone_and_in_a_batch():
    loop, params = _pendulum()
    fj.validate(loop, params)
    fj.validate(loop, fj.stack_params([params, params]), batch_dims=1)


# -- 4. hand-setting a gain --


@pytest.fixture
def emu(tmp_path):
    from hardware.emulator import emulated_rig

    with emulated_rig(str(tmp_path / "eeprom.bin")) as (e, _, _):
        yield e
    assert e.error is None, e.error


def _values(emu):
    from hardware.client import RigClient

    with RigClient(emu.path, timeout=2.0) as c:
        return c.get()


def test_rig_set_stages_commits_reads_back(capsys, emu):
    rc, out, err = _fpic(capsys, "rig", "set", "Lambda=30", "controller=pid", "dt=0.0015",
                         "--port", emu.path)
    assert rc == 0, err
    assert "read back and verified" in out and "not saved" in out
    v = _values(emu)
    assert v["Lambda"] == 30.0 and v["controller"] == 0.0 and v["dt"] == 0.0015
    rc, out, _ = _fpic(capsys, "rig", "set", "pwm_limit=200", "--save", "--port", emu.path)
    assert rc == 0 and "saved (generation" in out


@pytest.mark.parametrize(
    "assignments, pattern",
    [
        (["Lambda=-1"], r"Lambda must be in \(0, inf\)"),
        (["bogus=1"], r"the rig has no parameter 'bogus'"),
        (["Lambda"], r"NAME=VALUE"),
        (["controller=pd"], r"controller must be one of \{pid, ws, wspd, foctc\}"),
        (["dt=0.003"], r"dt must be one of \{0.001, 0.0015, 0.002, 0.004\}"),
        (["R=100", "qdd_max=200"], r"R/qdd_max"),
        (["Lambda=1", "Lambda=2"], r"Lambda is set twice"),
    ],
)
def test_rig_set_refuses_bad_values(capsys, emu, assignments, pattern):
    before = _values(emu)
    rc, _, err = _fpic(capsys, "rig", "set", *assignments, "--port", emu.path)
    assert rc == 2, err
    assert re.search(pattern, err), err
    assert _values(emu) == before


def test_rig_get_json_is_a_record_export_accepts(capsys, emu, tmp_path):
    assert _fpic(capsys, "rig", "set", "Lambda=31", "f_c=20", "--port", emu.path)[0] == 0
    rc, out, _ = _fpic(capsys, "rig", "get", "--json", "--port", emu.path)
    assert rc == 0
    rec = json.loads(out)
    fj.validate_gains(rec)
    assert rec["params"]["Lambda"] == 31.0 and rec["sensing"] == {"f_c": 20.0}
    path = _write(tmp_path, out, "rig.json")
    rc, out, err = _fpic(capsys, "rig", "export", path, "--port", emu.path, "--dry-run")
    assert rc == 0 and "no change" in out, err


def test_hand_written_record_takes_the_scenario_defaults(capsys, emu, tmp_path):
    path = _write(tmp_path, '{"controller": "wspd", "params": {"Lambda": 30}}')
    rec = fj.load_gains(str(path))
    defaults = fj.PARAMS.defaults("control", "dc-motor", variant="wspd")
    assert rec["params"] == {**defaults, "Lambda": 30, "H": 350}
    assert (rec["plant"], rec["deformation"], rec["dt"], rec["H"]) == ("dc-motor", "rotation",
                                                                       0.004, 350)
    rc, out, err = _fpic(capsys, "rig", "export", path, "--port", emu.path, "--dry-run")
    assert rc == 0, err
    assert "Lambda" in out and "lam " not in out  # only Lambda differs from the rig's defaults
    assert fj.control_params_from_gains(rec).Lambda == 30.0


# -- 5. a rounded plant_dt warns --


def test_rounded_plant_dt_warns():
    with pytest.warns(UserWarning, match=r"plant_dt = 0.0003 s .* 13 sub-steps of 0.000308 s"):
        loop, _ = fj.motor_scenario(plant_dt=3e-4)
    assert loop.substeps == 13
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fj.motor_scenario()  # 4 ms in 8 sub-steps of the default 0.5 ms: exact
        fj.motor_scenario("pid")  # 1.5 ms in 3


# -- 6. the README's test command prints pytest's summary line --


def _readme_test_command() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("Run the tests", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    return block.strip()


@pytest.mark.slow
def test_readme_test_command_is_ci_and_prints_the_summary(tmp_path):
    command = _readme_test_command()
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").strip().splitlines()[-1]
    assert ci == command
    pytest_args = shlex.split(command.split("&&")[-1])
    assert pytest_args[:3] == ["python3", "-m", "pytest"]
    (tmp_path / "test_one.py").write_text("def test_one():\n    pass\n")
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", *pytest_args[3:], "-p", "no:cacheprovider",
         "-c", str(ROOT / "pyproject.toml"), "--rootdir", str(ROOT), str(tmp_path)],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 passed" in proc.stdout, proc.stdout
