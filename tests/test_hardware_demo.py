"""``fpic demo`` end to end with a tiny budget: tune, emulated rig on a pty, export, runs."""

import json

import pytest

import fpic_jax as fj
import tuning
from fpic_jax import cli as core_cli
from hardware import demo
from hardware.telemetry import read_csv

FILES = (
    "gains.json",
    "before.csv",
    "after.csv",
    "before.png",
    "after.png",
    "compare.png",
    "summary.json",
)


@pytest.mark.slow
def test_demo_tunes_exports_and_runs(tmp_path, capsys):
    out = tmp_path / "demo"
    rc = core_cli.main(
        [
            "demo",
            "--out",
            str(out),
            "--steps",
            "2",
            "--budget",
            "20",
            "--tune-horizon",
            "1",
            "--duration",
            "2",
            "--load",
            "none",
            "--no-progress",
        ]
    )
    text = capsys.readouterr().out
    assert rc == 0, text
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    tuned = ", ".join(demo.TUNED)
    assert f"tuned {tuned} with {tuning.DEFAULT_METHOD}" in text
    assert "read back and verified" in text
    assert "before (paper)" in text and "after (tuned)" in text
    gains = json.loads((out / "gains.json").read_text())
    assert gains["method"] == tuning.DEFAULT_METHOD and gains["tuned"] == list(demo.TUNED)
    assert "f_c" in gains["sensing"]
    assert len(read_csv(str(out / "after.csv"))["t"]) == 500
    summary = json.loads((out / "summary.json").read_text())
    assert summary["gains"]["Lambda"] == gains["params"]["Lambda"]
    assert summary["gains"]["f_c"] == gains["sensing"]["f_c"]


@pytest.mark.slow
def test_demo_without_tuning_says_so(tmp_path, capsys):
    rc = core_cli.main(
        [
            "demo",
            "--out",
            str(tmp_path),
            "--no-tune",
            "--duration",
            "1",
            "--no-progress",
            "--load",
            "none",
        ]
    )
    text = capsys.readouterr().out
    assert rc == 0
    assert "exporting the paper's gains" in text and "no change" in text


def _tuning_raises(monkeypatch, exc):
    import tuning

    def minimise(*args, **kwargs):
        raise exc

    monkeypatch.setattr(tuning, "minimise", minimise)


@pytest.mark.slow
def test_a_bug_in_tuning_propagates(monkeypatch):
    _tuning_raises(monkeypatch, TypeError("a bug in the tuner"))
    with pytest.raises(TypeError, match="a bug in the tuner"):
        demo.tune_gains("none", 1, 1.0, 0.5, False)


@pytest.mark.parametrize(
    "exc",
    [ValueError("learning_rate must be > 0; got -1"), fj.SimulationError(2, 7, 0.004)],
    ids=["bad-setting", "failing-run"],
)
@pytest.mark.slow
def test_an_expected_tuning_failure_falls_back_loudly(monkeypatch, capsys, tmp_path, exc):
    _tuning_raises(monkeypatch, exc)
    values, note, before, after = demo.tune_gains("none", 1, 1.0, 0.5, False)
    assert (values, before, after) == (None, None, None)
    reason = f"tuning failed ({type(exc).__name__}: {exc})"
    assert note == reason and f"fpic demo: warning: {reason}" in capsys.readouterr().err
