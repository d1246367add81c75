"""The shared layer's record files: one atomic writer, each enumeration defined once, and no
committed file over 1 MB."""

import argparse
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import fpic_jax as fj
import tuning
from fpic_jax.files import atomic_open, write_json

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _log():
    t = np.arange(300) * 0.004
    return tuning.make_log(t, np.round(np.sin(t) / 1e-3) * 1e-3, 100 * np.sin(3 * t), name="x")


#: The atomic writer and the writers of the file formats built on it.
WRITERS = ("atomic_open", "write_json", "write_log")


def _write_atomic(path, how):
    if how == "atomic_open":
        with atomic_open(path, "w") as f:
            f.write("new")
    elif how == "write_json":
        write_json(path, {"a": 1.5})
    else:
        tuning.write_log(path, _log())


@pytest.mark.parametrize("how", WRITERS)
@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_written_files_take_the_umask_mode(tmp_path, how, umask):
    path = str(tmp_path / "out.csv")
    old = os.umask(umask)
    try:
        _write_atomic(path, how)
    finally:
        os.umask(old)
    assert os.stat(path).st_mode & 0o777 == 0o666 & ~umask
    assert os.listdir(tmp_path) == ["out.csv"]


@pytest.mark.parametrize("how", WRITERS)
def test_a_failed_write_leaves_the_old_file_whole(tmp_path, how, monkeypatch):
    path = tmp_path / "out.csv"
    path.write_text("old, whole")

    def full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space"):
        _write_atomic(str(path), how)
    assert path.read_text() == "old, whole"
    assert os.listdir(tmp_path) == ["out.csv"]  # no temporary file left behind


def test_gains_and_model_files_are_written_by_the_one_writer(tmp_path, monkeypatch):
    calls = []
    real = atomic_open

    def spy(path, *args, **kwargs):
        calls.append(os.path.basename(path))
        return real(path, *args, **kwargs)

    import fpic_jax._json as json_module

    monkeypatch.setattr(json_module, "atomic_open", spy)
    fj.save_gains(str(tmp_path / "g.json"), {"controller": "wspd", "params": {"Lambda": 30}})
    fj.save_model(str(tmp_path / "m.json"), {"schema": fj.MODEL_SCHEMA_VERSION,
                                             "plant": "dc-motor", "params": {"J": 0.03}})
    assert calls == ["g.json", "m.json"]


def test_each_enumeration_is_defined_once():
    from hardware import params_table
    from tuning import _aggregate
    from tuning.tune_cli import _add_tune_arguments

    assert tuning.AGGREGATIONS is fj.AGGREGATIONS is _aggregate.AGGREGATIONS
    assert params_table.KERNEL_KINDS is fj.GAINS_KERNEL_KINDS
    parser = argparse.ArgumentParser()
    _add_tune_arguments(parser)
    (action,) = [a for a in parser._actions if a.dest == "aggregation"]
    assert tuple(action.choices) == fj.AGGREGATIONS
    assert action.default in fj.AGGREGATIONS
    # the copies in prose: the gains file's table names every aggregation and kernel kind
    import fpic_jax._gains as gains

    for name in fj.AGGREGATIONS:
        assert f'``"{name}"``' in gains.__doc__, name
    for kind in fj.GAINS_KERNEL_KINDS:
        assert f'"kind": "{kind}"' in gains.__doc__, kind
        assert kind in gains._KERNEL_KEYS  # the validator knows its fields


def test_the_log_file_is_a_shared_layer_format():
    for name in ("ExperimentLog", "LogError", "load_log", "make_log", "write_log"):
        assert getattr(tuning, name) is getattr(fj, name), name  # tuning re-exports the core's
    assert issubclass(fj.LogError, ValueError)
    with pytest.raises(fj.LogError, match=r"^log nowhere\.csv: cannot be read"):
        fj.load_log("nowhere.csv")


def test_compacted_records_keep_summaries_and_parameters(tmp_path):
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import compact_records
    finally:
        sys.path.remove(str(ROOT / "bench"))
    loss = [1.0 / (k + 1) + (0.5 if k == 700 else 0.0) for k in range(1000)]
    loss[333] = 1e-4  # the best point is kept
    record = {"summary": {"adam": {"median": 0.123456789}},
              "runs": {"adam": [{"values": {"Lambda": 25.123456789}, "loss": 0.5,
                                 "history": {"time": [0.1 * k for k in range(1000)],
                                             "loss": loss, "accepted": [True] * 1000}}]}}
    path = tmp_path / "compare.json"
    path.write_text(json.dumps(record))
    compact_records.compact_file(str(path))
    out = json.loads(path.read_text())
    run = out["runs"]["adam"][0]
    assert out["summary"]["adam"]["median"] == 0.123457
    assert run["values"] == {"Lambda": 25.123456789}  # parameters exactly
    h = run["history"]
    assert len(h["time"]) == len(h["loss"]) == len(h["accepted"]) <= 200
    assert h["time"][0] == 0.0 and h["time"][-1] == 99.9 and min(h["loss"]) == 1e-4
    assert out["compacted"]["history_points"] == 200
    text = path.read_text()
    compact_records.compact_file(str(path))  # idempotent
    assert path.read_text() == text


MAX_COMMITTED_BYTES = 1_000_000


def test_no_committed_file_exceeds_1_mb():
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                             timeout=30, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        pytest.skip("not a git checkout")
    files = [f for f in out.decode("utf-8", "replace").split("\0") if f]
    if not files:
        pytest.skip("not a git checkout")
    big = {}
    for f in files:
        p = ROOT / f
        if p.is_file() and not p.is_symlink() and p.stat().st_size > MAX_COMMITTED_BYTES:
            big[f] = p.stat().st_size
    assert not big, f"committed files over 1 MB (compact them: bench/compact_records.py): {big}"
