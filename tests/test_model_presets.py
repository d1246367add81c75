"""Model presets (``--model paper-rig``): the shipped file loads and round-trips, every command
that takes ``--model`` takes the name (each stubbed before it compiles), and a misspelt name
is refused naming the valid ones (``ValueError``; exit 2, one line)."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

import fpic_jax as fj
from fpic_jax.cli import main


class _Ran(Exception):
    pass


@pytest.fixture(scope="module")
def preset():
    return fj.load_model("paper-rig")


def test_the_preset_loads_and_round_trips(preset, tmp_path):
    assert set(fj.MODEL_PRESETS) == {"paper-rig"}
    assert preset["plant"] == "dc-motor" and preset["load"] == "1"
    assert fj.load_model(fj.preset_path("paper-rig")) == preset  # the name is the file
    out = tmp_path / "copy.json"
    fj.save_model(str(out), preset)
    assert fj.load_model(str(out)) == preset
    loop = fj.model_loop_overrides(preset)
    assert set(loop) == {"f_c", "iir_order", "delay", "qdd_max"}
    for name, value in loop.items():  # each a registry value inside its interval
        assert fj.PARAMS[name].contains(value)
    assert fj.model_loop_overrides({"schema": "fpic-model/1", "plant": "dc-motor",
                                    "params": {"J": 0.03}}) == {}  # an identified model's


def test_a_bad_loop_value_and_a_misspelt_name_are_refused(preset, capsys):
    with pytest.raises(ValueError, match=r"paper-rgi.*presets: paper-rig"):
        fj.load_model("paper-rgi")
    with pytest.raises(ValueError, match="model preset 'x' is not one of paper-rig"):
        fj.preset_path("x")
    with pytest.raises(ValueError, match=r"loop\.iir_order"):
        fj.validate_model({**preset, "loop": {"iir_order": 3.0}})
    with pytest.raises(ValueError, match=r"loop\.J.*not a registered sensing or control"):
        fj.validate_model({**preset, "loop": {"J": 0.1}})
    assert main(["simulate", "--plant", "dc-motor", "--model", "paper-rgi"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "presets: paper-rig" in err[0]


def test_simulate_takes_the_preset_and_set_wins(preset, monkeypatch):
    seen = {}

    def fake_simulate(loop, params, *a, **k):
        seen["loop"], seen["params"] = loop, params
        raise _Ran

    monkeypatch.setattr("fpic_jax._simulate.simulate", fake_simulate)
    with pytest.raises(_Ran):
        main(["simulate", "--plant", "dc-motor", "--model", "paper-rig", "--load", "2",
              "--set", "qdd_max=300"])
    p, x = seen["params"], preset["params"]
    assert float(p.plant.J) == pytest.approx(x["J"])
    assert float(p.plant.D_s) == pytest.approx(fj.LOADS["2"] * fj.spring_ratio(preset))
    assert float(p.sensing.iir_order) == preset["loop"]["iir_order"]
    assert float(p.sensing.f_c) == pytest.approx(preset["loop"]["f_c"])
    assert float(p.control.qdd_max) == 300.0  # --set wins over the preset's loop value
    assert seen["loop"].plant == fj.motor_plant(p.plant)  # the plant that runs its effects


@pytest.mark.parametrize("command", ["tune", "sweep"])
def test_tune_and_sweep_take_the_preset(preset, command, tmp_path):
    from tuning._cli_common import scenario_sets
    from tuning.sweep_cli import SWEEP
    from tuning.tune_cli import TUNE

    parser = argparse.ArgumentParser()
    (TUNE if command == "tune" else SWEEP).add_arguments(parser)
    extra = ["--out", str(tmp_path / "g.json")] if command == "tune" else []
    args = parser.parse_args(["--model", "paper-rig", "--loads", "none,1,2", "--T", "1",
                              *extra])
    (s,) = scenario_sets(args, ("trajectory",)).values()
    np.testing.assert_allclose(np.asarray(s.params.plant.tau_s), preset["params"]["tau_s"])
    ratio = fj.spring_ratio(preset)
    np.testing.assert_allclose(np.asarray(s.params.plant.D_s),
                               [0.0, ratio * fj.LOADS["1"], ratio * fj.LOADS["2"]])
    np.testing.assert_allclose(np.asarray(s.params.sensing.iir_order),
                               preset["loop"]["iir_order"])


def test_rig_emulate_and_demo_take_the_preset_plant(preset, tmp_path, monkeypatch):
    seen = {}

    class FakeEmulator:
        def __init__(self, *a, plant=None, **k):
            seen["emulate"] = dict(plant)
            raise RuntimeError("not started in this test")

    monkeypatch.setattr("hardware.emulator.RigEmulator", FakeEmulator)
    assert main(["rig", "emulate", "--model", "paper-rig", "--load", "1",
                 "--storage", str(tmp_path / "s.bin")]) == 1
    assert seen["emulate"]["tau_c"] == pytest.approx(preset["params"]["tau_c"])
    assert seen["emulate"]["D_s"] == pytest.approx(preset["params"]["D_s"])

    def fake_rig(storage, **options):
        seen["demo"] = options["plant"]
        raise RuntimeError("not started in this test")

    def fake_tune(load, steps, budget, horizon, progress, plant=None, **k):
        seen["tuned on"] = plant
        return None, "stub", None, None

    monkeypatch.setattr("hardware.emulator.emulated_rig", fake_rig)
    monkeypatch.setattr("hardware.demo.tune_gains", fake_tune)
    assert main(["demo", "--model", "paper-rig", "--out", str(tmp_path / "d"),
                 "--no-progress"]) == 1
    assert seen["demo"]["J"] == pytest.approx(preset["params"]["J"])
    assert seen["tuned on"]["J"] == pytest.approx(preset["params"]["J"])
    assert "D_s" not in seen["tuned on"]  # the tuner's load sets the spring
    assert main(["demo", "--model", "paper-rig", "--identify", "--out",
                 str(tmp_path / "d")]) == 2


def test_the_report_judges_the_rig_claims_on_both_models(preset):
    """fpic reproduce's two columns: a rig claim's verdict on today's model and on the preset,
    the preset's evidence beside; the preset's point is the calibration's candidate."""
    from sims import calibrate, report
    from sims.claims import FAILS, HOLDS, Claim

    today = [Claim("puma-x", "arm", "Fig. 3", HOLDS, "e"),
             Claim("rig-a", "rig claim a", "Table IV", FAILS, "today's evidence"),
             Claim("rig-b", "rig claim b", "Table III", HOLDS, "b")]
    on_preset = [Claim("rig-a", "rig claim a", "Table IV", HOLDS, "the preset's evidence")]
    text = report.rig_models_markdown(today, on_preset, "paper-rig")
    lines = text.strip().splitlines()
    assert "today's model" in lines[0] and "paper-rig" in lines[0]
    assert len(lines) == 2 + 2 and "arm" not in text  # the rig's claims only
    assert FAILS in lines[2] and HOLDS in lines[2] and "the preset's evidence" in lines[2]
    assert "not judged" in lines[3]
    x = calibrate.preset_point(preset)
    assert x["J"] == preset["params"]["J"] and x["qdd_max"] == preset["loop"]["qdd_max"]
    assert x["spring"] == pytest.approx(fj.spring_ratio(preset))
    scenarios, _ = calibrate.calibrated_scenarios(x, quick=True)
    sc = {s.name: s for s in scenarios}["motor_wspd_rotation"]
    assert sc.loop.plant == fj.motor_plant(sc.variants[0].params.plant)
    assert float(sc.variants[1].params.plant.D_s) == pytest.approx(fj.LOADS["1"] * x["spring"])


def test_a_checkpoint_key_hashes_the_presets_file(tmp_path):
    """fpic tune --model paper-rig --checkpoint: the key holds the preset file's hash (the name
    is no file to open)."""
    from tuning._checkpoint import args_key, file_hash

    key = args_key(argparse.Namespace(model="paper-rig", loads="1"), "tune")
    assert key["model"] == file_hash(fj.preset_path("paper-rig"))
