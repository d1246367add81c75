"""bench/bench_peers.py: its pure helpers (no optuna needed), and a tiny end-to-end run when the
peers are installed (``pip install -e '.[peers]'``; CI has none: skipped there)."""

import importlib.util
import json
import math
import os
import sys

import pytest

from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))
import bench_peers as bp  # noqa: E402

CURVE = {"time": [0.0, 1.0, 5.0, 12.0, 50.0], "best_loss": [2.0, 1.5, 1.0, 0.8, 0.5],
         "evals": [0, 8, 40, 96, 400]}


def _run(method, seed, scale, held=0.5):
    curve = dict(CURVE, best_loss=[b * scale for b in CURVE["best_loss"]])
    return {"method": method, "seed": seed, "curve": curve, "heldout_ratio": held,
            "overhead_s_per_point": None if method == "cmaes" else 1e-3}


def test_shards_split_every_run_once():
    assert bp.parse_shard("1/2") == (1, 2)
    for bad in ("2/2", "1", "a/b", "0/0"):
        with pytest.raises(ValueError):
            bp.parse_shard(bad)
    runs = [r for i in range(3) for r in bp.plan(["cmaes", "optuna-tpe"], [0, 1, 2], (i, 3))]
    assert sorted(runs) == sorted((m, s) for m in ["cmaes", "optuna-tpe"] for s in [0, 1, 2])


def test_budgets_are_read_from_the_curve():
    assert bp.best_at(CURVE, 10.0) == 1.0 and bp.best_at(CURVE, 40.0) == 0.8
    assert bp.best_at(CURVE, 120.0) == 0.5 and bp.best_at(CURVE, 0.0) == 2.0
    assert bp.best_at({"time": [1.0], "best_loss": [1.0]}, 0.5) == math.inf
    long = {"time": list(range(1000)), "best_loss": list(range(1000, 0, -1))}
    short = bp.downsample(long, 200)
    assert len(short["time"]) <= 200 and short["time"][0] == 0 and short["time"][-1] == 999
    assert bp.downsample(CURVE) == CURVE


def test_median_spread_and_the_targets():
    s = bp.spread([3.0, 1.0, 2.0, float("nan"), None])
    assert s == {"median": 2.0, "min": 1.0, "max": 3.0, "n": 3}
    assert bp.spread([])["n"] == 0
    runs = ([_run("cmaes", i, f) for i, f in enumerate((0.5, 0.6, 0.7))]
            + [_run("optuna-cmaes", i, f, 1.0) for i, f in enumerate((1.0, 1.0, 1.2))]
            + [_run("optuna-tpe", i, 2.0) for i in range(3)])
    summary = bp.summarize(runs, [10.0, 40.0])
    assert summary["cmaes"]["cost_at"]["10"] == {"median": 0.6, "min": 0.5, "max": 0.7, "n": 3}
    t = bp.targets(summary)
    assert t["cmaes/optuna-cmaes median at 10 s"] == pytest.approx(0.6)
    assert t["cmaes worst seed/optuna-cmaes median at 40 s"] == pytest.approx(0.7)
    assert t["cmaes/optuna-tpe median at 40 s"] == pytest.approx(0.3)
    assert t["cmaes/optuna-cmaes held-out median"] == pytest.approx(0.5)
    settings = {"budgets": [10.0, 40.0], "methods": ["cmaes", "optuna-cmaes", "optuna-tpe"],
                "seeds": [0, 1, 2], "objective": "default", "shard": "0/2"}
    halves = [bp.build_report(runs[i::2], dict(settings), {"start": [1], "end": [2]})
              for i in range(2)]
    merged = bp.merge_reports(halves)
    assert merged["summary"] == summary and merged["targets"] == t
    table = bp.markdown(merged)
    assert "| cmaes | 0.6 [0.5, 0.7] | 0.48 [0.4, 0.56] | 0.5 [0.5, 0.5] |" in table
    assert "cmaes/optuna-tpe median at 10 s | 0.3 |" in table


@pytest.mark.slow
@pytest.mark.skipif(any(importlib.util.find_spec(p) is None
                        for p in ("optuna", "nevergrad", "cmaes")),
                    reason="the peers are not installed (pip install -e '.[peers]')")
def test_quick_run_end_to_end(tmp_path, monkeypatch):
    monkeypatch.setattr(os, "environ", dict(os.environ))  # main's single-thread settings
    out = tmp_path / "peers.json"
    assert bp.main(["run", "--quick", "--budgets", "1", "--peers", "optuna-cmaes,ngopt8",
                    "--out", str(out), "--md", str(tmp_path / "t.md")]) == 0
    rep = json.loads(out.read_text())
    assert {r["method"] for r in rep["runs"]} == {"cmaes", "optuna-cmaes", "ngopt8"}
    assert all(not r.get("error") and r["heldout_ratio"] > 0 for r in rep["runs"])
    assert "cmaes/optuna-cmaes median at 1 s" in rep["targets"]  # the budget run
    merged = tmp_path / "merged.json"
    assert bp.main(["merge", str(out), "--out", str(merged)]) == 0
    assert json.loads(merged.read_text())["summary"] == rep["summary"]
