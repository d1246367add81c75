"""Issue 23, items 8-12 (CLI, processes, checkpoints), each fault reproduced: unbounded
--processes, plant sub-steps the step limit did not count, SIGTERM, shared and stale
checkpoints, outputs that failed after the work.

The fast tests refuse before anything is compiled; the subprocess ones (SIGTERM) are slow."""

import errno
import json
import os
import pickle
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import fpic_jax as fj
import tuning
from fpic_jax.cli import main
from fpic_jax.command_line import handling_signals, raise_for_signal
from fpic_jax.files import atomic_open
from tuning import _checkpoint as ckpt
from tuning import _distributed as dist
from tuning._checkpoint import Checkpointer

ENV = dict(os.environ)


@pytest.fixture(scope="module", autouse=True)
def xla_cache(pytestconfig):
    """The persistent compilation cache of tests/test_interrupt.py, shared with the subprocesses
    (a second run of the suite loads what the first compiled)."""
    from sims import cache

    path = str(pytestconfig.cache.mkdir("fpic-jax-xla"))
    ENV.update(JAX_COMPILATION_CACHE_DIR=path, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    previous = cache.enable(path)
    yield
    cache.restore(previous)
# the few options of a tune that runs in seconds (one load, 0.1 s, 2 random points a step)
TINY_TUNE = ["tune", "--method", "random", "--popsize", "2", "--params", "Lambda", "--T", "0.1",
             "--loads", "1", "--experiments", "trajectory", "--no-plots", "--no-progress"]


def _fpic(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _refused(capsys, argv, pattern, limit=10.0):
    """``fpic argv`` exits 2 with one line matching ``pattern``, within ``limit`` s."""
    t0 = time.monotonic()
    rc, out, err = _fpic(capsys, *argv)
    assert rc == 2, (out, err)
    assert err.startswith("fpic: error: ") and "Traceback" not in err, err
    assert __import__("re").search(pattern, err), err
    assert time.monotonic() - t0 < limit
    return err


# -- 8. --processes is bounded by the cores and the memory of N workers -----------------------


@pytest.fixture
def no_workers(monkeypatch):
    """Fail the test if a worker process is started."""
    def popen(*a, **kw):
        raise AssertionError(f"a worker was started: {a}")

    monkeypatch.setattr(subprocess, "Popen", popen)


@pytest.mark.parametrize("command", [["tune", "--out", "{d}/g.json"],
                                     ["sweep", "--grid", "Lambda=5:80:4", "--out", "{d}/s.npz"]])
@pytest.mark.parametrize("n", ["99999999999", "cores+1"])
def test_processes_beyond_the_cores_are_refused_before_any_worker(capsys, tmp_path, no_workers,
                                                                  monkeypatch, command, n):
    monkeypatch.delenv("FPIC_MAX_PROCESSES", raising=False)
    cores = len(os.sched_getaffinity(0))
    n = str(cores + 1) if n == "cores+1" else n
    argv = [a.format(d=tmp_path) for a in command] + ["--processes", n]
    _refused(capsys, argv, rf"--processes must be in \[1, {cores}\] \(the cores of this host; "
                           rf"\$FPIC_MAX_PROCESSES=N sets another cap.*got {n}")
    assert os.listdir(tmp_path) == []


def test_processes_within_the_cap_need_the_memory_of_n_workers(capsys, tmp_path, monkeypatch,
                                                               no_workers):
    monkeypatch.setenv("FPIC_MAX_PROCESSES", "64")
    monkeypatch.setenv("FPIC_MEMORY_LIMIT", "2e9")
    _refused(capsys, ["sweep", "--grid", "Lambda=5:80:4", "--out", tmp_path / "s.npz",
                      "--processes", "16"],
             r"--processes 16: 16 worker processes .* needs ≈ 6.25 GiB; FPIC_MEMORY_LIMIT "
             r"allows 1.86 GiB: use fewer --processes")
    assert dist.check_processes(4) == 4  # 1.6 GB: within the limit, and the cap set by hand
    monkeypatch.setenv("FPIC_MAX_PROCESSES", "x")
    with pytest.raises(ValueError, match=r"\$FPIC_MAX_PROCESSES must be an integer ≥ 1"):
        dist.check_processes(2)
    with pytest.raises(ValueError, match="--processes must be an integer ≥ 1; got 0"):
        dist.launch(["true"], 0)


# -- 9. plant sub-steps count: N × substeps plant steps at most 2³¹ - 1 ------------------------


@pytest.mark.parametrize("plant_dt", ["1e-20", "1e-9", "5e-324", "3e-9"])
def test_simulate_counts_plant_sub_steps_before_running(capsys, plant_dt):
    _refused(capsys, ["simulate", "--plant", "dc-motor", "--set", f"plant_dt={plant_dt}"],
             r"plant_dt = .*plant integration steps; at most 2147483647: plant_dt must be ≥ "
             r"2.1e-08 s")


def test_tune_and_library_loops_count_sub_steps(capsys, tmp_path):
    _refused(capsys, [*TINY_TUNE, "--set", "plant_dt=1e-16", "--out", tmp_path / "g.json"],
             r"plant_dt = .*at most 2147483647")
    loop, _ = fj.motor_scenario("wspd", "rotation", T=1.0)
    with pytest.raises(ValueError, match=r"250 × 1e\+10 = 2.5e\+12 plant integration steps"):
        fj.check_memory(loop.replace(substeps=10**10))
    fj.check_memory(loop.replace(substeps=1000))  # 250 000 plant steps: fine
    # a gradient through the sub-steps keeps each one's state
    grad = lambda k: fj.estimate_memory(loop.replace(substeps=k), grad=True)
    assert grad(100) - grad(1) == 250 * 99 * 3 * 8  # N × (substeps - 1) × (q, q̇, q̈) × 8 B


# -- 10. SIGTERM as Ctrl-C: partial results, exit 143, no temporary file ----------------------


def test_sigterm_requests_a_stop_then_raises_terminated(tmp_path):
    with ckpt.interruptible() as flag:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
        assert flag.requested and ckpt.partial_status() == 143
        with pytest.raises(fj.Terminated):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
    with ckpt.interruptible():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        assert ckpt.partial_status() == 130
    # anywhere else in a command SIGTERM raises, and an atomic output leaves no temporary file
    with pytest.raises(fj.Terminated), handling_signals(
            (signal.SIGTERM,), lambda s, f: raise_for_signal(s)):
        with atomic_open(str(tmp_path / "r.csv"), "w") as f:
            f.write("t,q\n")
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
    assert os.listdir(tmp_path) == []


_WORKER = r"""
import os, pathlib, signal, sys, time
i, d, hits = int(os.environ["FPIC_PROCESS_ID"]), pathlib.Path(sys.argv[1]), []
def handler(signum, frame):
    hits.append(signum)
    if len(hits) > 1:
        os._exit(1)  # a second signal: at once, nothing written
signal.signal(signal.SIGTERM, handler)
(d / f"ready-{i}").touch()
while not hits:
    time.sleep(0.01)
time.sleep(0.5 if i == 0 else 0.0)  # process 0 writes what is done meanwhile
(d / f"wrote-{i}").touch()
sys.exit(143)
"""


def test_launcher_lets_every_worker_finish_after_sigterm(tmp_path, capsys, monkeypatch):
    """A worker that stopped on the forwarded SIGTERM (143) is not a dead one: the others are
    not sent another SIGTERM (which would cut process 0's writing short)."""
    monkeypatch.setenv("FPIC_MAX_PROCESSES", "2")  # also on a 1-core machine
    def terminate_when_ready():
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and len(list(tmp_path.glob("ready-*"))) < 2:
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGTERM)  # the launcher forwards it to the workers

    threading.Thread(target=terminate_when_ready, daemon=True).start()
    rc = dist.launch([sys.executable, "-c", _WORKER, str(tmp_path)], 2)
    assert rc == 143
    assert (tmp_path / "wrote-0").exists() and (tmp_path / "wrote-1").exists()
    assert "died" not in capsys.readouterr().err


def _terminate_when(proc, path, timeout=120):
    """SIGTERM to ``proc`` as soon as ``path`` exists (the work is under way)."""
    deadline = time.monotonic() + timeout
    while not os.path.exists(path) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    return proc.communicate(timeout=timeout)


@pytest.mark.slow
def test_sigterm_stops_fpic_tune_with_the_best_so_far(tmp_path):
    out, ck = tmp_path / "g.json", tmp_path / "ck"
    proc = subprocess.Popen(
        [sys.executable, "-m", "fpic_jax", *TINY_TUNE, "--steps", "1000000", "--out", str(out),
         "--checkpoint", str(ck), "--checkpoint-every", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    _, err = _terminate_when(proc, ck)
    assert proc.returncode == 143, err
    record = json.loads(out.read_text())
    assert record["partial"] is True and record["step"] >= 1
    assert sorted(os.listdir(tmp_path)) == ["ck", "g.json"]  # no temporary file, no lock


@pytest.mark.slow
def test_sigterm_stops_a_two_process_sweep_partial(tmp_path):
    out, ck = tmp_path / "s.npz", tmp_path / "ck"
    proc = subprocess.Popen(
        [sys.executable, "-m", "fpic_jax", "sweep", "--grid", "Lambda=5:80:400", "--T", "0.5",
         "--loads", "none", "--chunk", "1", "--out", str(out), "--no-progress", "--checkpoint",
         str(ck), "--checkpoint-every", "0", "--processes", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(ENV, FPIC_MAX_PROCESSES="2"))  # also on a 1-core machine
    _, err = _terminate_when(proc, ck)
    assert proc.returncode == 143, err
    z = np.load(out)
    assert bool(z["partial"]) and 0 < z["points"].shape[0] < 400
    assert sorted(os.listdir(tmp_path)) == ["ck", "s.csv", "s.npz"]


@pytest.mark.slow
def test_sigterm_during_rig_run_leaves_no_temporary_csv(tmp_path):
    from hardware.emulator import emulated_rig

    folder = tmp_path / "out"
    folder.mkdir()
    with emulated_rig(str(tmp_path / "eeprom.bin")) as (emu, port, _):
        proc = subprocess.Popen(
            [sys.executable, "-m", "fpic_jax", "rig", "run", "--port", port, "--experiment",
             "trajectory", "--duration", "60", "--csv", str(folder / "r.csv"), "--no-progress"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
        deadline = time.monotonic() + 60
        while not os.listdir(folder) and time.monotonic() < deadline:
            time.sleep(0.01)  # the temporary CSV exists: the telemetry streams
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "terminated" in err and "Traceback" not in err
    assert os.listdir(folder) == []


# -- 11. checkpoints: locked, keyed by content and version, checked on resume -----------------


def test_a_checkpoint_in_use_is_refused_before_any_work(capsys, tmp_path):
    ck = tmp_path / "same.ckpt"
    ck.write_bytes(b"the first run's checkpoint")
    with ckpt.locked(str(ck)):  # another run holds it
        err = _refused(capsys, [*TINY_TUNE, "--out", tmp_path / "g.json", "--checkpoint", ck],
                       r"--checkpoint .*same.ckpt: in use by another run \(pid \d+")
        assert str(os.getpid()) in err
        _refused(capsys, ["sweep", "--grid", "Lambda=5:80:4", "--out", tmp_path / "s.npz",
                          "--checkpoint", ck], r"in use by another run")
    assert ck.read_bytes() == b"the first run's checkpoint"
    _refused(capsys, ["sweep", "--grid", "Lambda=5:80:4", "--out", tmp_path / "s.npz",
                      "--checkpoint", tmp_path / ("c" * 253)],
             r"cannot create its lock .*\.lock \(File name too long\)")
    assert sorted(os.listdir(tmp_path)) == ["same.ckpt"]  # the lock file went with the lock
    with ckpt.locked(str(ck)):  # free again
        pass


def test_the_key_holds_the_model_hash_and_the_version(tmp_path):
    import argparse

    model = tmp_path / "model.json"
    model.write_text('{"a": 1}')
    args = argparse.Namespace(model=str(model), steps=80, seed=0)
    key = ckpt.args_key(args, "tune")
    assert key["version"] == fj.__version__ and key["model"].startswith("sha256:")
    path = str(tmp_path / "ck")
    Checkpointer(path, key=key).save("x", 1, lambda: 1, force=True)
    model.write_text('{"a": 2}')  # the same path, another model
    with pytest.raises(ValueError, match=r"from another run: model was 'sha256:"):
        Checkpointer(path, key=ckpt.args_key(args, "tune"), resume=True)
    with pytest.raises(ValueError, match=r"version was '0.0.0', now"):
        Checkpointer(path, key={**key, "version": "0.0.0"}).save("x", 1, lambda: 1, force=True)
        Checkpointer(path, key=key, resume=True)


def _run(steps, path, resume=False):
    space = tuning.param_space(("Lambda", "lam"))
    loss = lambda U: np.sum((np.asarray(U) - 0.3) ** 2, axis=1)
    problem = tuning.HostProblem(loss, space, np.asarray(space.to_values(np.zeros(2))))
    return tuning.minimise(problem, tuning.RandomSearch(popsize=3), budget=tuning.Budget(steps),
                           seed=1, progress=False,
                           checkpointer=Checkpointer(path, every_s=None, every_steps=1,
                                                     resume=resume))


def test_resuming_with_fewer_steps_than_done_is_refused(tmp_path):
    path = str(tmp_path / "ck")
    _run(8, path)
    with pytest.raises(ValueError, match=r"holds 8 steps done, more than the 3 asked \(--steps"):
        _run(3, path, resume=True)
    assert len(_run(8, path, resume=True).history["loss"]) == 8  # the same budget: as it was


def _write_parts(path, parts):
    with open(path, "wb") as f:
        pickle.dump({"format": ckpt.FORMAT, "key": {}, "parts": parts}, f)


@pytest.mark.parametrize("parts, why", [
    ({"minimise": "garbage"}, r"a str, not a mapping"),
    ({"minimise": {"state": None, "record": 5, "time": 1.0, "np_random": ()}}, r"record is int"),
    ("not a dict", r"key and parts must be mappings"),
    ({"minimise": "full"}, r"np_random: "),
    ({"minimise": "state"}, r"a NoneType where random keeps"),
    ({"minimise": "rng"}, r"its first step failed: AttributeError"),  # the right type, not inside
])
def test_a_checkpoint_with_a_malformed_state_is_a_value_error(tmp_path, parts, why):
    path = str(tmp_path / "ck")
    field = parts.get("minimise") if isinstance(parts, dict) else None
    if field in ("full", "rng", "state"):
        # a real checkpoint, then one field made bad
        _run(2, path)
        with open(path, "rb") as f:
            doc = pickle.load(f)
        saved = doc["parts"]["minimise"]
        if parts["minimise"] == "full":
            saved["np_random"] = ("MT19937", "junk")
        elif parts["minimise"] == "rng":
            saved["state"] = saved["state"]._replace(rng=None)
        else:
            saved["state"] = None
        parts = doc["parts"]
    _write_parts(path, parts)
    with pytest.raises(ValueError, match=r"checkpoint but .* is malformed \(.*" + why):
        _run(4, path, resume=True)


def test_a_sweep_checkpoint_with_a_malformed_state_is_a_value_error(tmp_path):
    s = tuning.motor_scenarios(loads=("none",), T=0.02)
    names, points = tuning.grid_points({"Lambda": np.linspace(5, 80, 3)})
    import jax

    from tuning._sweep import _fingerprint

    chunk = len(jax.devices())  # chunk=1 rounded up to the devices (several on a CPU host)
    path, tag = str(tmp_path / "ck"), _fingerprint(names, points, chunk, s)
    for bad in ({"done": "x"}, {"fingerprint": tag, "done": 1, "pieces": [1]},
                {"fingerprint": tag, "done": 7, "pieces": []}):
        _write_parts(path, {"sweep": bad})
        with pytest.raises(ValueError, match="malformed"):
            tuning.sweep(s, names, points, chunk=1,
                         checkpointer=Checkpointer(path, resume=True))


# -- 12. outputs: checked before the work, the gains kept when the disk is full --------------


def _read_only_folder(tmp_path):
    if os.geteuid() == 0:  # root writes through any mode: a folder no one can create files in
        return "/proc/self"
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    return str(folder)


def test_demo_refuses_a_read_only_out_before_starting(capsys, tmp_path):
    folder = _read_only_folder(tmp_path)
    _refused(capsys, ["demo", "--no-tune", "--out", folder], r"--out .*: (cannot create a file "
             r"in|the folder (.* )?is not writable)")


@pytest.mark.parametrize("argv", [
    [*TINY_TUNE, "--out", "{d}/{long}.json"],
    [*TINY_TUNE[:-2], "--out", "{d}/{a250}.json"],  # gains file fine, its _response.png not
    ["sweep", "--grid", "Lambda=5:80:4", "--out", "{d}/{long}.npz"],
    ["simulate", "--json", "{d}/{long}.json"],
    ["demo", "--no-tune", "--out", "{d}/{long}"],
    ["reproduce", "--out", "{d}/{a240}"],  # fine, its staging folder .NAME.partial-XXXXXXXX not
])
def test_a_file_name_longer_than_the_file_system_allows_is_refused(capsys, tmp_path, argv):
    argv = [a.format(d=tmp_path, long="n" * 300, a250="a" * 250, a240="a" * 240) for a in argv]
    _refused(capsys, argv, r"the name is too long \(\d+ bytes[^;]*; this file system allows")
    assert os.listdir(tmp_path) == []


def test_a_full_file_system_is_refused_before_the_work(capsys, tmp_path, monkeypatch):
    real = os.statvfs

    def full(path):
        st = real(path)
        return os.statvfs_result((st.f_bsize, st.f_frsize, st.f_blocks, 0, 0, *tuple(st)[5:]))

    monkeypatch.setattr(os, "statvfs", full)
    _refused(capsys, [*TINY_TUNE, "--out", tmp_path / "g.json"],
             r"--out .*g.json: the file system of .* has 0 bytes free")


def _disk_full(monkeypatch):
    def fsync(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", fsync)


def test_a_write_that_fails_names_the_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    _disk_full(monkeypatch)
    path = tmp_path / "x.json"
    with pytest.raises(OSError) as info, atomic_open(str(path), "w") as f:
        f.write("{}")
    assert info.value.errno == errno.ENOSPC and str(path) in str(info.value)
    assert os.listdir(tmp_path) == []


def test_fpic_tune_prints_the_gains_when_the_disk_fills_up(capsys, tmp_path, monkeypatch):
    """What ``fpic tune`` does with its record once tuned (checked end to end by hand: exit 1,
    the record on stdout): the gains file that cannot be written is printed first."""
    from tests.helpers import write_gains

    record = fj.load_gains(write_gains(tmp_path / "made.json", Lambda=31.0))
    out = tmp_path / "g.json"
    _disk_full(monkeypatch)  # the pre-check passed; the disk fills during the work
    with pytest.raises(OSError, match=rf"No space left on device: '{out}'"):
        fj.save_gains_or_print(str(out), record)
    stdout, err = capsys.readouterr()
    assert f"cannot write {out}" in err and "follows on stdout" in err
    printed = json.loads(stdout)
    fj.validate_gains(printed)
    assert printed["params"]["Lambda"] == 31.0 and not out.exists()
