"""``fpic demo`` end to end with a tiny budget: tune, emulated rig on a pty, export, runs."""

import json

from fpic_jax import cli as core_cli
from hardware.cli import read_csv

FILES = (
    "gains.json",
    "before.csv",
    "after.csv",
    "before.png",
    "after.png",
    "compare.png",
    "summary.json",
)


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
    assert "tuned Lambda, lam, f_c with adam" in text and "read back and verified" in text
    assert "before (paper)" in text and "after (tuned)" in text
    gains = json.loads((out / "gains.json").read_text())
    assert gains["method"] == "adam" and gains["tuned"] == ["Lambda", "lam", "f_c"]
    assert "f_c" in gains["sensing"]
    assert len(read_csv(str(out / "after.csv"))["t"]) == 500
    summary = json.loads((out / "summary.json").read_text())
    assert summary["gains"]["Lambda"] == gains["params"]["Lambda"]
    assert summary["gains"]["f_c"] == gains["sensing"]["f_c"]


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
