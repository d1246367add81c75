"""Several processes under jax.distributed on this machine (issue 14): CPU collectives (gloo),
the coordinator on 127.0.0.1, started by ``--processes N``. A 2-process sweep equals the
1-process sweep bit for bit; the tuner's population splits across processes with the same
result; a worker that dies stops the run with an error naming it, never a hang."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from fpic_jax.cli import main
from sims import cache
from tuning import _distributed as dist

# FPIC_MAX_PROCESSES: the 2-process runs also on a 1-core machine (the cap is the cores)
ENV = dict(os.environ, FPIC_HEARTBEAT_TIMEOUT="10", FPIC_WORKER_OUTPUT="all",
           FPIC_MAX_PROCESSES="4")


@pytest.fixture(scope="module", autouse=True)
def shared_cache(pytestconfig):
    """One persistent compilation cache for the workers and this process: each block runs the
    one-process program, so the second run of it loads instead of compiling."""
    path = str(pytestconfig.cache.mkdir("fpic-jax-xla"))  # as tests/test_sims.py
    ENV.update(JAX_COMPILATION_CACHE_DIR=path, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    previous = cache.enable(path)
    yield
    cache.restore(previous)

#: A worker: joins, gathers every process's index; with DIE=k, process k kills itself (SIGKILL)
#: while the others wait in a collective for it.
WORKER = """
import os, signal, sys, time
from tuning import _distributed as dist
n = dist.initialize()
me = dist.process_index()
if int(os.environ.get("DIE", "-1")) == me:
    os.kill(os.getpid(), signal.SIGKILL)
from jax.experimental import multihost_utils
import numpy as np
got = multihost_utils.process_allgather(np.array([me]))
if me == 0:
    print("joined", n, sorted(int(v) for v in np.ravel(got)), flush=True)
"""


def _fpic(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "fpic_jax", *args], capture_output=True,
                          text=True, timeout=timeout, env=ENV)


@pytest.mark.slow
def test_four_processes_join_and_a_dead_worker_is_named_not_waited_for(capfd, monkeypatch):
    monkeypatch.setenv("FPIC_HEARTBEAT_TIMEOUT", "60")  # the launcher, not the heartbeat, acts
    monkeypatch.setenv("FPIC_MAX_PROCESSES", "4")  # more than the cores of a small CI machine
    cmd = [sys.executable, "-c", WORKER]
    assert dist.launch(cmd, 4) == 0
    assert "joined 4 [0, 1, 2, 3]" in capfd.readouterr().out
    monkeypatch.setenv("DIE", "1")
    t0 = time.monotonic()
    rc = dist.launch(cmd, 2)
    took = time.monotonic() - t0
    err = capfd.readouterr().err
    assert rc == 1 and took < 30
    assert "worker 1 of 2" in err and "killed by signal SIGKILL" in err
    assert "stopped the other 1 worker(s)" in err


@pytest.mark.slow
def test_two_process_sweep_equals_one_process_bit_for_bit(tmp_path):
    args = ["sweep", "--grid", "Lambda=5:80:5", "--grid", "lam=20:160:2", "--T", "1",
            "--loads", "none,1", "--chunk", "3", "--no-progress"]
    r = _fpic(*args, "--out", str(tmp_path / "s2.npz"), "--processes", "2")
    assert r.returncode == 0, r.stderr
    assert "2 process(es)" in r.stderr
    assert r.stdout.count("wrote") == 1  # every worker's stdout shown: one writer
    assert sorted(os.listdir(tmp_path)) == ["s2.csv", "s2.npz"]
    assert main([*args, "--out", str(tmp_path / "s1.npz")]) == 0
    one, two = np.load(tmp_path / "s1.npz"), np.load(tmp_path / "s2.npz")
    assert sorted(one.files) == sorted(two.files) and "metric_mu_e" in one.files
    for k in one.files:
        assert np.array_equal(one[k], two[k], equal_nan=one[k].dtype.kind == "f"), k
    assert (tmp_path / "s1.csv").read_text() == (tmp_path / "s2.csv").read_text()


@pytest.mark.slow
def test_two_process_population_equals_one_process(tmp_path):
    """The default method (mf-cmaes: its first phase on one of the two loads, then both) over
    two processes gives what one process gives."""
    args = ["tune", "--method", "mf-cmaes", "--steps", "4", "--popsize", "5", "--params",
            "Lambda,lam", "--T", "0.1", "--loads", "none,1", "--experiments", "trajectory",
            "--no-plots", "--no-progress", "--seed", "2"]
    r = _fpic(*args, "--out", str(tmp_path / "g2.json"), "--processes", "2")
    assert r.returncode == 0, r.stderr
    assert main([*args, "--out", str(tmp_path / "g1.json")]) == 0
    g1, g2 = (json.loads((tmp_path / f).read_text()) for f in ("g1.json", "g2.json"))
    assert g1["params"] == g2["params"] and g1["metrics_after"] == g2["metrics_after"]
    assert "partial" not in g2


def test_bad_run_options_are_refused_before_any_work(tmp_path, capsys):
    base = ["sweep", "--grid", "Lambda=5:80:2", "--out", str(tmp_path / "s.npz")]
    for extra, msg in ((["--processes", "0"], "--processes must be an integer ≥ 1"),
                       (["--processes", "2", "--distributed"], "not both"),
                       (["--resume"], "--resume needs --checkpoint"),
                       (["--checkpoint", str(tmp_path / "no" / "c")], "does not exist"),
                       (["--checkpoint-every", "soon"], "--checkpoint-every")):
        assert main([*base, *extra]) == 2
        assert msg in capsys.readouterr().err
    with pytest.raises(ValueError, match="FPIC_PROCESS_ID is set but"):
        os.environ["FPIC_PROCESS_ID"] = "0"
        try:
            dist.initialize()
        finally:
            del os.environ["FPIC_PROCESS_ID"]


def test_the_device_check_script_parses(capsys):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    script = os.path.join(root, "bench", "device_check.sh")
    assert subprocess.run(["bash", "-n", script]).returncode == 0
    sys.path.insert(0, os.path.join(root, "bench"))
    try:
        import device_check
    finally:
        sys.path.pop(0)
    with pytest.raises(SystemExit) as exc:
        device_check.main(["--help"])
    assert exc.value.code == 0 and "--quick" in capsys.readouterr().out
