"""Resumable tuners and sweeps (issue 14): a run stopped at step k and resumed from its
checkpoint ends exactly where an uninterrupted run ends; a checkpoint of another run is refused.
The kill -9 case runs the real command in a subprocess."""

import os
import pickle
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import tuning
from sims import cache
from tests.helpers import StopAfter
from tuning._checkpoint import Checkpointer, interruptible, parse_every, using

ENV = dict(os.environ)


@pytest.fixture(scope="module", autouse=True)
def xla_cache(pytestconfig):
    """Each tune() call compiles its own closures, and a resumed command compiles what the
    killed one did: a persistent cache (shared with the subprocesses) makes the repeats loads."""
    path = str(pytestconfig.cache.mkdir("fpic-jax-xla"))  # as tests/test_sims.py
    ENV.update(JAX_COMPILATION_CACHE_DIR=path, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    previous = cache.enable(path)
    yield
    cache.restore(previous)


@pytest.fixture(scope="module")
def objective():
    s = tuning.motor_scenarios(loads=("1",), T=0.1)
    space = tuning.param_space(("Lambda",))
    return tuning.make_objective(space, [tuning.Task(s, {"mu_e": 1.0, "e_max": 1.0})])


#: method: (options, the budget checks before the stop request). The hybrid is stopped in its
#: least-squares phase (its global phase then comes from the checkpoint); the CMA-ES and random
#: search loops are checked on a cheap numpy loss below.
CASES = {
    "adam": ({}, 2),
    "hybrid": ({"popsize": 4}, 4),
}



@pytest.mark.slow
@pytest.mark.parametrize("method", list(CASES))
def test_a_resumed_tuner_ends_as_an_uninterrupted_one(objective, method, tmp_path):
    options, stop = CASES[method]
    kw = dict(method=method, steps=8, progress=False, seed=3, **options)
    ref = tuning.tune(objective, **kw)
    path = str(tmp_path / "ck.pkl")
    with using(None, stop=StopAfter(stop)):
        part = tuning.tune(objective, checkpointer=Checkpointer(path, every_s=None,
                                                                every_steps=1), **kw)
    assert part.partial and len(part.history["loss"]) < len(ref.history["loss"])
    assert np.isfinite(part.loss) and part.loss >= ref.loss  # the best so far
    again = tuning.tune(objective, checkpointer=Checkpointer(path, every_s=3600, resume=True),
                        **kw)
    assert not again.partial
    assert again.values == ref.values and again.loss == ref.loss
    assert again.history["best_loss"] == ref.history["best_loss"]
    assert again.history["evals"] == ref.history["evals"]


class _CopyAt:
    """A progress meter that copies the checkpoint file as it is when step ``n`` is done (the
    file then holds step n − 1's state: what a kill -9 during step n leaves)."""

    def __init__(self, n, src, dst):
        self.n, self.src, self.dst, self.k = n, src, dst, 0

    def start(self, total, desc):
        pass

    def update(self, text):
        self.k += 1
        if self.k == self.n:
            shutil.copy(self.src, self.dst)

    def close(self):
        pass


@pytest.mark.parametrize("solver", [tuning.CMAES(popsize=5), tuning.RandomSearch(popsize=5)])
def test_black_box_searches_resume_bit_for_bit(solver, tmp_path):
    space = tuning.param_space(("Lambda", "lam", "p"))
    loss = lambda U: np.sum((np.asarray(U) - 0.3) ** 2, axis=1) + np.sin(7 * U[:, 0])
    problem = lambda: tuning.HostProblem(loss, space, np.asarray(space.to_values(np.zeros(3))))
    run = lambda steps, **kw: tuning.minimise(problem(), solver, budget=tuning.Budget(steps),
                                              seed=4, progress=kw.pop("progress", False), **kw)
    ref = run(12)
    path = str(tmp_path / "ck.pkl")
    run(5, checkpointer=Checkpointer(path, every_s=None, every_steps=1))  # stopped at 5
    np.random.seed(99)  # another user of numpy's global RNG in between
    again = run(12, checkpointer=Checkpointer(path, every_s=None, every_steps=1, resume=True))
    done = run(12, checkpointer=Checkpointer(path, every_s=None, every_steps=1, resume=True))
    assert again.history["best_loss"] == ref.history["best_loss"]
    assert again.history["loss"] == ref.history["loss"]
    np.testing.assert_array_equal(again.u, ref.u)
    assert done.stats["evals"] == ref.stats["evals"] and len(done.history["loss"]) == 12
    # a kill -9 leaves the last periodic checkpoint (taken mid-run, not at a stop): keep the
    # file as it is while step 7 runs, then resume from it
    kept = str(tmp_path / "at-kill.pkl")
    run(12, checkpointer=Checkpointer(path, every_s=None, every_steps=1),
        progress=_CopyAt(7, path, kept))
    after_kill = run(12, checkpointer=Checkpointer(kept, every_s=None, every_steps=1,
                                                   resume=True))
    assert after_kill.history["best_loss"] == ref.history["best_loss"]
    np.testing.assert_array_equal(after_kill.u, ref.u)


def test_checkpoint_of_another_run_and_bad_values_are_refused(tmp_path):
    path = str(tmp_path / "ck.pkl")
    Checkpointer(path, key={"method": "cmaes"}).save("x", 1, lambda: 1, force=True)
    with pytest.raises(ValueError, match="from another run: method was 'cmaes', now 'adam'"):
        Checkpointer(path, key={"method": "adam"}, resume=True)
    with pytest.raises(ValueError, match="no checkpoint"):
        Checkpointer(str(tmp_path / "none.pkl"), resume=True)
    (tmp_path / "junk.pkl").write_bytes(b"not a pickle")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        Checkpointer(str(tmp_path / "junk.pkl"), resume=True)
    with pytest.raises(ValueError, match="does not exist"):
        Checkpointer(str(tmp_path / "no" / "ck.pkl"))
    assert parse_every("30") == (30.0, None) and parse_every("5steps") == (None, 5)
    with pytest.raises(ValueError, match="--checkpoint-every"):
        parse_every("-1")


def test_first_sigint_requests_a_stop_second_interrupts():
    with interruptible() as flag:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        assert flag.requested
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)


def _sweep_cmd(out, ck, extra=()):
    return [sys.executable, "-m", "fpic_jax", "sweep", "--grid", "Lambda=5:80:40", "--T", "5",
            "--loads", "none", "--chunk", "1", "--out", str(out), "--no-progress",
            "--checkpoint", str(ck), "--checkpoint-every", "0", *extra]


@pytest.mark.slow
def test_a_sweep_killed_by_sigkill_resumes_to_the_same_result(tmp_path):
    ck, out = tmp_path / "sweep.ck", tmp_path / "s.npz"
    proc = subprocess.Popen(_sweep_cmd(out, ck), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=ENV)
    deadline = time.monotonic() + 60
    while not ck.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert ck.exists(), "the sweep wrote no checkpoint before it was killed"
    with open(ck, "rb") as f:  # whole (atomic), and part of the work
        done = pickle.load(f)["parts"]["sweep"]["done"]
    assert 0 < done < 40 and not out.exists()
    r = subprocess.run(_sweep_cmd(out, ck, ["--resume"]), capture_output=True, text=True,
                       timeout=120, env=ENV)
    assert r.returncode == 0, r.stderr
    got = np.load(out)
    s = tuning.motor_scenarios(loads=("none",), T=5.0)
    names, points = tuning.grid_points({"Lambda": np.linspace(5, 80, 40)})
    ref = tuning.sweep(s, names, points, chunk=1)
    assert not bool(got["partial"]) and int(got["points_total"]) == 40
    np.testing.assert_array_equal(got["points"], ref.points)
    for k, v in ref.metrics.items():
        np.testing.assert_array_equal(got[f"metric_{k}"], v)
    np.testing.assert_array_equal(got["status"], ref.status)
