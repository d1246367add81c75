"""``fpic demo --identify`` in small (issue 15): excite an emulated rig whose true constants
differ from the defaults, identify its plant from the logs (position and PWM only), run the
gain sets on the true rig. Tuning is skipped here (``--no-tune``: its cost is compilation; the
full demo's figures are in README and docs/calibration.md)."""

from __future__ import annotations

import json

import pytest

import fpic_jax as fj
from fpic_jax import cli as core_cli
from hardware.demo import TRUE_SCALES, true_plant


def test_true_plant_scales_the_loads_defaults():
    truth = true_plant("1")
    nominal = fj.motor_params("1")
    assert set(truth) == set(TRUE_SCALES)
    assert truth["J"] == pytest.approx(1.3 * float(nominal.J))
    assert truth["D_s"] == pytest.approx(1.2 * float(nominal.D_s))
    assert "D_s" not in true_plant("none")  # no spring: nothing to scale


@pytest.mark.slow
def test_demo_identify_small(tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", "--identify", "--no-tune", "--out", str(out), "--chirp", "2",
            "--duration", "1", "--no-progress"]
    assert core_cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "identified (the combinations the logs determine)" in text
    assert "tuned on the identified model" in text
    model = fj.load_model(str(out / "model.json"))  # a valid fpic-model/1 record
    assert model["plant"] == "dc-motor" and "J" in model["fitted"]
    # what the logs determine matches the true rig (within 2 % from 3 s of logs)
    truth = fj.motor_params("1")._replace(**true_plant("1"))
    inertia = float(truth.J + truth.theta_w)
    want = {"tau_s/(J+theta_w)": float(truth.tau_s) / inertia,
            "tau_c/(J+theta_w)": float(truth.tau_c) / inertia,
            "D_s/(J+theta_w)": float(truth.D_s) / inertia}
    got = {c["name"]: c["value"] for c in model["combinations"]}
    for name, value in want.items():
        assert got[name] == pytest.approx(value, rel=0.02), name
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["runs"]) == {"factory (paper's gains)", "tuned on the nominal model",
                                    "tuned on the identified model", "tuned on the true model"}
    for row in summary["runs"].values():
        assert row["mu_e [rad]"] > 0 and row["e_max [rad]"] >= row["mu_e [rad]"]
    for name in ("id-chirp.csv", "id-trajectory.csv", "run-identified.csv"):
        assert (out / name).stat().st_size > 0
