"""``fpic identify`` end to end on a short simulated chirp log, and its refusals (exit 2)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fpic_jax as fj
import tuning
from fpic_jax.cli import main

DT = 4e-3


@pytest.fixture(scope="module")
def chirp_csv(tmp_path_factory):
    spec = tuning.motor_spec(load="1")
    P = spec.params
    truth = P._replace(J=P.J * 1.3, tau_c=P.tau_c * 1.5, tau_s=P.tau_s * 0.9, D_s=P.D_s * 1.2)
    t = np.arange(int(8.0 / DT)) * DT  # the shape of test_identify's log: shared compiles
    u = 150 * np.sin(2 * np.pi * (0.2 * t + 0.2375 * t * t))
    path = tmp_path_factory.mktemp("logs") / "chirp.csv"
    tuning.write_log(str(path), tuning.simulate_log(spec, u, DT, params=truth))
    return path, truth


class _Ran(Exception):
    pass


@pytest.mark.slow
def test_identify_writes_a_model_and_the_table(chirp_csv, tmp_path, capsys, monkeypatch):
    path, truth = chirp_csv
    out, png = tmp_path / "model.json", tmp_path / "fit.png"
    argv = ["identify", str(path), "--load", "1", "--out", str(out), "--plot", str(png),
            "--no-progress"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    for needle in ("std err", "correlation", "τ_s/(J+θ_w)", "NRMSE q", "tau_s held"):
        assert needle in text
    record = fj.load_model(str(out))
    assert record["plant"] == "dc-motor" and record["load"] == "1"
    assert set(record["fitted"]) == {"J", "omega0", "tau_c", "D_s"}
    ratio = record["params"]["tau_s"] / (record["params"]["J"] + record["params"]["theta_w"])
    assert ratio == pytest.approx(truth.tau_s / (truth.J + truth.theta_w), rel=0.03)
    assert png.stat().st_size > 10_000
    # the identified model drives fpic simulate (--model), and --set still wins over it
    seen = {}

    def fake_simulate(loop, params, *a, **k):
        seen["plant"] = params.plant
        raise _Ran

    monkeypatch.setattr("fpic_jax._simulate.simulate", fake_simulate)
    with pytest.raises(_Ran):
        main(["simulate", "--plant", "dc-motor", "--model", str(out), "--load", "1",
              "--set", "tau_c=0.04"])
    assert float(seen["plant"].J) == pytest.approx(record["params"]["J"])
    assert float(seen["plant"].D_s) == pytest.approx(record["params"]["D_s"])
    assert float(seen["plant"].tau_c) == 0.04
    with pytest.raises(_Ran):  # another load: its nominal spring times the identified ratio
        main(["simulate", "--plant", "dc-motor", "--model", str(out), "--load", "2"])
    ratio = record["params"]["D_s"] / fj.LOADS["1"]
    assert float(seen["plant"].D_s) == pytest.approx(fj.LOADS["2"] * ratio)


@pytest.mark.slow
def test_a_fit_that_does_not_explain_its_log_says_so_first_and_exits_1(chirp_csv, tmp_path,
                                                                        capsys):
    """Issue 23 item 13: a load-1 chirp identified as --load none (no spring) leaves residuals
    far above the noise: the warning comes before the standard errors, the model is not
    written and the exit status is 1, unless --accept-poor-fit."""
    path, _ = chirp_csv
    out = tmp_path / "model.json"
    argv = ["identify", str(path), "--load", "none", "--out", str(out), "--no-progress"]
    assert main(argv) == 1
    captured = capsys.readouterr()
    text = captured.out
    assert text.startswith("WARNING: this fit does not support its estimates")
    assert "POOR FIT: the residuals are" in text
    assert text.index("POOR FIT") < text.index("std err")
    assert "NOT the errors of this poor fit" in text
    assert "a poor fit (residuals" in captured.err and "--accept-poor-fit" in captured.err
    said = [s for s in captured.err.strip().splitlines() if "CPU device(s)" not in s]
    assert len(said) == 1 and not out.exists()  # one line (beside the device count)
    assert main(argv + ["--accept-poor-fit"]) == 0
    record = fj.load_model(str(out))
    assert record["identifiability"][0].startswith("POOR FIT")
    assert record["fit"]["problems"] and record["fit"]["residual_std"] > 5
    assert capsys.readouterr().out.startswith("WARNING")


def test_refusals_before_any_fit(chirp_csv, tmp_path, capsys):
    path, _ = chirp_csv
    out = tmp_path / "m.json"
    bad = tmp_path / "bad.csv"
    bad.write_text("t,q\n0,0\n")
    assert main(["identify", str(bad), "--out", str(out)]) == 2
    assert "missing column" in capsys.readouterr().err
    assert main(["identify", str(path), "--out", str(tmp_path / "no" / "m.json")]) == 2
    assert main(["identify", str(path), "--out", str(out), "--params", "J,nope"]) == 2
    assert main(["identify", str(path), "--out", str(out), "--segment", "-1"]) == 2
    assert not out.exists()
    # a model for another plant is refused by the simulate command
    record = json.loads(json.dumps({"schema": "fpic-model/1", "plant": "puma3",
                                    "params": {"m2": 10.0}}))
    fj.save_model(str(out), record)
    assert main(["simulate", "--plant", "dc-motor", "--model", str(out)]) == 2
    assert "not 'dc-motor'" in capsys.readouterr().err


def _model_file(tmp_path):
    record = fj.make_model_record(plant="dc-motor", params={"J": 0.03, "D_s": 1611.0 * 1.5},
                                  fitted=["J", "D_s"], extras={"load": "1"})
    path = tmp_path / "model.json"
    fj.save_model(str(path), record)
    return str(path)


def test_tune_model_sets_every_load(tmp_path):
    """fpic tune --model: the model's constants on every load, each spring scaled alike."""
    import argparse

    from tuning._cli_common import scenario_sets
    from tuning.tune_cli import TUNE

    parser = argparse.ArgumentParser()
    TUNE.add_arguments(parser)
    args = parser.parse_args(["--model", _model_file(tmp_path), "--loads", "none,1,2",
                              "--T", "1", "--out", str(tmp_path / "g.json")])
    (s,) = scenario_sets(args, ("trajectory",)).values()
    np.testing.assert_allclose(np.asarray(s.params.plant.J), 0.03)
    np.testing.assert_allclose(np.asarray(s.params.plant.D_s),
                               [0.0, 1.5 * fj.LOADS["1"], 1.5 * fj.LOADS["2"]])


def test_rig_emulate_model(tmp_path, monkeypatch):
    """fpic rig emulate --model: the emulated motor gets the model's constants (--set wins)."""
    seen = {}

    class FakeEmulator:
        def __init__(self, *a, plant=None, **k):
            seen.update(plant)
            raise RuntimeError("not started in this test")

    monkeypatch.setattr("hardware.emulator.RigEmulator", FakeEmulator)
    assert main(["rig", "emulate", "--model", _model_file(tmp_path), "--load", "2",
                 "--set", "tau_c=0.04", "--storage", str(tmp_path / "s.bin")]) == 1
    assert seen["J"] == 0.03 and seen["tau_c"] == 0.04
    assert seen["D_s"] == pytest.approx(1.5 * fj.LOADS["2"])
