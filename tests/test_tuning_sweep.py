"""Sweeps: grid parsing, sharded == unsharded (4 forced host devices), per-point status kept."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from fpic_jax.cli import main
from tuning._sweep import grid_points, parse_grid, random_points

_SCRIPT = textwrap.dedent(
    """
    import json, os, sys
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
    import jax
    import numpy as np
    import tuning
    from tuning._plots import plot_sweep
    from tuning._sweep import grid_points, save_csv, save_npz, sweep

    out = sys.argv[1]
    sc = tuning.puma_scenarios(T=0.1, H=10.0, mismatch_draws=1)
    axes = {"Lambda": [5.0, 12.0, 1e6], "lam": [25.0, 40.0]}
    names, pts = grid_points(axes)
    kw = dict(axes=tuple(axes.values()), chunk=4)
    one = sweep(sc, names, pts, devices=jax.devices()[:1], **kw)
    four = sweep(sc, names, pts, **kw)
    save_npz(os.path.join(out, "s.npz"), four)
    save_csv(os.path.join(out, "s.csv"), four)
    plot_sweep(os.path.join(out, "s.png"), four, "e_max")
    json.dump({
        "devices": len(jax.devices()),
        "same_status": bool(np.array_equal(one.status, four.status)),
        "max_diff": max(float(np.nanmax(np.abs(one.metrics[k] - four.metrics[k])
                                        / np.maximum(np.abs(one.metrics[k]), 1.0)))
                        for k in one.metrics),
        "nan_same": all(bool(np.array_equal(np.isnan(one.metrics[k]), np.isnan(four.metrics[k])))
                        for k in one.metrics),
        "status": four.status.tolist(),
        "e_max": np.where(np.isnan(four.metrics["e_max"]), -1, four.metrics["e_max"]).tolist(),
    }, open(os.path.join(out, "r.json"), "w"))
    """
)


@pytest.fixture(scope="module")
def sharded(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    proc = subprocess.run([sys.executable, "-c", _SCRIPT, str(out)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, json.loads((out / "r.json").read_text())


@pytest.mark.slow
def test_sharded_equals_unsharded(sharded):
    _, r = sharded
    assert r["devices"] == 4
    assert r["same_status"] and r["nan_same"]
    assert r["max_diff"] == 0.0  # chunk points per device either way: the same XLA program


@pytest.mark.slow
def test_diverging_corner_reported_rest_kept(sharded):
    out, r = sharded
    status = np.array(r["status"])  # (6 points, 2 scenarios); Lambda = 1e6 are points 4, 5
    assert status.shape == (6, 2)
    assert np.all(status[4:] & 7 != 0)  # R_EXCEEDED (or worse) there
    assert np.all(status[:4] & 7 == 0)
    e = np.array(r["e_max"])
    assert np.all(e[:4] > 0) and np.all(e[4:] == -1)  # NaN metrics only where runs failed
    d = np.load(out / "s.npz")
    assert d["points"].shape == (6, 2) and d["metric_e_max"].shape == (6, 2)
    np.testing.assert_array_equal(d["axis_Lambda"], [5.0, 12.0, 1e6])
    lines = (out / "s.csv").read_text().strip().splitlines()
    assert len(lines) == 1 + 12 and "R_EXCEEDED" in lines[-1]
    assert (out / "s.png").stat().st_size > 1000


def test_parse_grid():
    name, v = parse_grid("Lambda=5:80:32")
    assert name == "Lambda" and v.shape == (32,) and v[0] == 5 and v[-1] == 80
    np.testing.assert_allclose(parse_grid("lam=10:1000:3:log")[1], [10, 100, 1000])
    np.testing.assert_array_equal(parse_grid("H=50,100,200")[1], [50, 100, 200])
    np.testing.assert_array_equal(parse_grid("H=1:4:7")[1], [1, 2, 3, 4])
    names, pts = grid_points({"Lambda": [1, 2], "lam": [3, 4, 5]})
    assert names == ("Lambda", "lam") and pts.shape == (6, 2) and tuple(pts[1]) == (1, 4)
    names, pts = random_points({"Lambda": (5, 80), "H": (10, 50)}, 20, seed=1)
    assert pts.shape == (20, 2) and np.all(pts[:, 1] == np.round(pts[:, 1]))
    assert np.all((pts[:, 0] >= 5) & (pts[:, 0] <= 80))


@pytest.mark.parametrize(
    "spec, match",
    [("Lambda=5:80:0", "empty grid"), ("Lambda=80:5:4", "reversed"), ("Lamda=5:80:4", "unknown"),
     ("Lambda", "expects"), ("Lambda=a:b:3", "expected"), ("lam=0:10:3:log", "lo > 0"),
     ("H=,", "empty grid")],
)
def test_bad_grids(spec, match):
    with pytest.raises(ValueError, match=match):
        parse_grid(spec)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["sweep", "--grid", "Lambda=80:5:4"], "reversed"),
        (["sweep", "--grid", "Lambda=5:80:0"], "empty grid"),
        (["sweep"], "either --grid"),
        (["sweep", "--grid", "Lambda=5:80:4", "--metric", "overshoot_pct"], "--metric"),
        (["tune", "--params", "Lamda"], "unknown parameter 'Lamda'"),
        (["tune", "--params", "H"], "H is an integer"),
        (["tune", "--steps", "0"], "--steps"),
        (["tune", "--bounds", "lam=100:10"], "lo < hi"),
        (["tune", "--terms", "mu=1"], "unknown term"),
        (["tune", "--loads", "3"], "--loads"),
        (["sweep", "--grid", "f_c=30,200", "--T", "1"], "Nyquist"),
        (["tune", "--params", "f_c", "--bounds", "f_c=1:200", "--T", "1"],
         "tuning interval of f_c (1, 200)"),
        (["tune", "--plant", "puma3", "--params", "Lambda_f", "--bounds", "Lambda_f=10:5000",
          "--noise-sigma", "1e-6", "--T", "0.2"], "unstable"),
    ],
)
def test_cli_bad_inputs_exit_2_before_running(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def _cli_sweep(out, devices):
    """``fpic sweep`` in a fresh process; ``devices``: FPIC_JAX_HOST_DEVICES, or None for the
    default (one device per core)."""
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "FPIC_JAX_HOST_DEVICES")}
    if devices is not None:
        env["FPIC_JAX_HOST_DEVICES"] = str(devices)
    cmd = [sys.executable, "-m", "fpic_jax.cli", "sweep", "--plant", "puma3", "--T", "0.1",
           "--set", "H=10", "--grid", "Lambda=5:12:3", "--grid", "lam=25:40:2", "--chunk", "2",
           "--no-progress", "--out", str(out)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stderr, np.load(out)


@pytest.mark.slow
def test_cli_sweep_uses_every_core_by_default_bit_identical_to_one_device(tmp_path):
    """fpic sweep shards over one device per core unless FPIC_JAX_HOST_DEVICES says otherwise,
    says so, and its results are bit-identical to one device's."""
    err_all, every = _cli_sweep(tmp_path / "all.npz", None)
    err_one, one = _cli_sweep(tmp_path / "one.npz", 1)
    cores = len(os.sched_getaffinity(0))
    assert f"on {cores} device(s)" in err_all and "on 1 device(s)" in err_one
    assert sorted(every.files) == sorted(one.files)
    for k in every.files:
        np.testing.assert_array_equal(every[k], one[k], err_msg=k)


def test_use_every_core_leaves_an_explicit_choice_alone(monkeypatch):
    """FPIC_JAX_HOST_DEVICES, several processes and a JAX already started are left alone."""
    import argparse

    from fpic_jax.command_line import use_every_core

    calls = []
    monkeypatch.setattr("fpic_jax._batch.use_host_devices", lambda n: calls.append(n) or 2)
    monkeypatch.setenv("FPIC_JAX_HOST_DEVICES", "1")
    assert use_every_core(argparse.Namespace()) is None
    monkeypatch.delenv("FPIC_JAX_HOST_DEVICES")
    monkeypatch.delenv("FPIC_PROCESS_ID", raising=False)
    assert use_every_core(argparse.Namespace(processes=2)) is None
    assert use_every_core(argparse.Namespace(distributed=True)) is None
    assert calls == []
    assert use_every_core(argparse.Namespace(processes=1)) == 2 and calls == ["auto"]
