"""Ctrl-C, output paths and atomic outputs (issue 14): a SIGINT writes what is done, marked
partial; an output path that cannot be written is refused before any work; files and the
reproduction folder are replaced whole or not at all."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import fpic_jax as fj
import tuning
from fpic_jax.cli import main
from fpic_jax.files import atomic_folder, atomic_open
from sims import cache
from tests.helpers import StopAfter
from tuning._checkpoint import using

ENV = dict(os.environ)


@pytest.fixture(scope="module", autouse=True)
def xla_cache(pytestconfig):
    """A persistent compilation cache shared with the subprocesses (a resumed command compiles
    what the interrupted one did)."""
    path = str(pytestconfig.cache.mkdir("fpic-jax-xla"))  # as tests/test_sims.py
    ENV.update(JAX_COMPILATION_CACHE_DIR=path, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    previous = cache.enable(path)
    yield
    cache.restore(previous)


@pytest.mark.parametrize("argv", [
    ["tune", "--out", "{bad}/g.json"],
    ["tune", "--out", "{ok}/g.json", "--checkpoint", "{bad}/ck"],
    ["sweep", "--grid", "Lambda=5:80:64", "--out", "{bad}/s.npz"],
    ["sweep", "--grid", "Lambda=5:80:64", "--out", "{ok}/s.npz", "--plot", "{bad}/s.png"],
    ["simulate", "--json", "{bad}/m.json"],
    ["simulate", "--out", "{ok}"],  # a folder where a file is expected
    ["reproduce", "--out", "{bad}/report"],
    ["rig", "run", "--port", "{ok}/no-port", "--experiment", "trajectory", "--duration", "1",
     "--csv", "{bad}/r.csv"],
])
def test_an_unwritable_output_is_refused_before_any_work(argv, tmp_path, capsys):
    argv = [a.format(bad=tmp_path / "missing", ok=tmp_path) for a in argv]
    t0 = time.perf_counter()
    assert main(argv) == 2
    took = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert "does not exist" in err or "is a folder" in err, err
    assert took < 3.0, f"refused after {took:.1f} s"  # the work itself takes minutes
    assert sorted(os.listdir(tmp_path)) == []


def test_atomic_open_leaves_the_old_file_when_writing_fails(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("old")
    with pytest.raises(RuntimeError), atomic_open(str(path), "w") as f:
        f.write("half of the new one")
        raise RuntimeError("disk full")
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["x.csv"]
    with atomic_open(str(path), "w") as f:
        f.write("new")
    assert path.read_text() == "new" and os.listdir(tmp_path) == ["x.csv"]
    assert oct(path.stat().st_mode & 0o777) != oct(0o600)  # not mkstemp's private mode


def test_an_interrupted_reproduction_never_mixes_old_and_new_results(tmp_path):
    out = tmp_path / "report"
    out.mkdir()
    (out / "REPORT.md").write_text("old")
    (out / "old-only.txt").write_text("old")
    with pytest.raises(KeyboardInterrupt), atomic_folder(out) as folder:
        (folder / "REPORT.md").write_text("new, half")
        raise KeyboardInterrupt
    assert sorted(os.listdir(out)) == ["REPORT.md", "old-only.txt"]
    assert (out / "REPORT.md").read_text() == "old"
    assert os.listdir(tmp_path) == ["report"]  # the staging folder is gone
    with atomic_folder(out) as folder:
        (folder / "REPORT.md").write_text("new")
    assert os.listdir(out) == ["REPORT.md"] and (out / "REPORT.md").read_text() == "new"
    assert os.listdir(tmp_path) == ["report"]


@pytest.mark.slow
def test_a_stopped_sweep_returns_and_writes_the_points_done_marked_partial(tmp_path):
    s = tuning.motor_scenarios(loads=("none",), T=0.2)
    names, points = tuning.grid_points({"Lambda": np.linspace(5, 80, 9)})
    with using(None, stop=StopAfter(2)):
        res = tuning.sweep(s, names, points, chunk=2)
    assert res.partial and res.total == 9 and len(res.points) == 4
    assert res.status.shape == (4, 1)
    tuning.save_npz(str(tmp_path / "s.npz"), res)
    z = np.load(tmp_path / "s.npz")
    assert bool(z["partial"]) and int(z["points_total"]) == 9 and z["points"].shape == (4, 1)


@pytest.mark.slow
def test_sigint_stops_fpic_tune_partial_and_resume_ends_as_an_uninterrupted_run(tmp_path):
    out, ck = tmp_path / "g.json", tmp_path / "ck"
    args = ["tune", "--method", "random", "--popsize", "2", "--params", "Lambda", "--T", "0.1",
            "--loads", "1", "--experiments", "trajectory", "--no-plots", "--no-progress",
            "--seed", "5"]
    cmd = [sys.executable, "-m", "fpic_jax", *args, "--out", str(out), "--checkpoint", str(ck),
           "--checkpoint-every", "0"]
    proc = subprocess.Popen([*cmd, "--steps", "1000000"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)
    deadline = time.monotonic() + 120
    while not ck.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)  # the checkpoint exists: steps are running
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted at step" in err and '"partial": true' in err
    record = json.loads(out.read_text())
    assert record["partial"] is True and 1 <= record["step"] < 1000000
    fj.validate_gains(record)  # still a valid gains file
    steps = str(record["step"] + 5)  # resume with a budget it can finish (--steps may change)
    r = subprocess.run([*cmd, "--steps", steps, "--resume"], capture_output=True, text=True,
                       timeout=120, env=ENV)
    assert r.returncode == 0, r.stderr
    resumed = json.loads(out.read_text())
    assert "partial" not in resumed
    assert main([*args, "--steps", steps, "--out", str(tmp_path / "ref.json")]) == 0
    ref = json.loads((tmp_path / "ref.json").read_text())
    assert resumed["params"] == ref["params"] and resumed["metrics_after"] == ref["metrics_after"]
