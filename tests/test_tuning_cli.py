"""`fpic tune` end to end at CI size: a short rig run, the gains record it writes, and the rig
export's reading of it."""

import pytest

from fpic_jax import load_gains
from fpic_jax.cli import main
from hardware.gains import plan
from hardware.params_table import SCHEMA, ParamTable
from tuning.tune_cli import default_method


@pytest.mark.slow
def test_fpic_tune_writes_a_record_the_rig_export_accepts(tmp_path, capsys):
    out = tmp_path / "gains.json"
    argv = ["tune", "--plant", "dc-motor", "--experiments", "trajectory", "--loads", "1",
            "--T", "1.2", "--window", "0.6:1.2", "--params", "Lambda,f_c", "--steps", "3",
            # the tracking terms without the oscillation constraint, which a 0.6-s window
            # cannot judge (its lowest bins are 1.7 Hz apart) and 3 adam steps cannot meet
            "--terms", "mu_e=1,e_max=1,chattering_rise=100",
            "--method", "adam", "--no-progress", "--no-plots", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    rec = load_gains(str(out))  # validates against fpic-gains/1
    assert rec["tuned"] == ["Lambda", "f_c"] and rec["method"] == "adam"
    assert rec["sensing"]["f_c"] != 15.0 and rec["params"]["Lambda"] != 25.0  # both moved
    assert "trajectory/load 1" in rec["metrics_after"] and "f_c" in printed
    loss0, loss1 = (float(x) for x in rec["notes"].split(";")[0].split()[1::2])  # "loss a -> b"
    assert loss1 < 0.9 * loss0, (loss0, loss1)  # lowered from the defaults (measured 0.81 ×)
    target, changes = plan(rec, ParamTable(SCHEMA).as_dict(), SCHEMA)
    assert target["f_c"] == rec["sensing"]["f_c"] and target["Lambda"] == rec["params"]["Lambda"]
    assert {"f_c", "Lambda"} <= {c.name for c in changes}


@pytest.mark.slow
def test_fpic_tune_least_squares(tmp_path):
    out = tmp_path / "gains_lm.json"
    argv = ["tune", "--plant", "dc-motor", "--experiments", "trajectory", "--loads", "1",
            "--T", "1.2", "--window", "0.6:1.2", "--params", "Lambda,lam", "--steps", "2",
            "--method", "lm", "--starts", "2", "--no-progress", "--no-plots", "--out", str(out)]
    assert main(argv) == 0
    rec = load_gains(str(out))
    assert rec["method"] == "lm"
    loss0, loss1 = (float(x) for x in rec["notes"].split(";")[0].split()[1::2])
    assert loss1 < 0.85 * loss0, (loss0, loss1)  # measured 0.75 ×
    assert main(argv[:-2] + ["--starts", "0", "--out", str(out)]) == 2


@pytest.mark.slow
def test_fpic_tune_staged_lifts_the_parametric_search_into_a_free_kernel(tmp_path, capsys):
    out = tmp_path / "gains_staged.json"
    argv = ["tune", "--plant", "dc-motor", "--experiments", "trajectory", "--loads", "1",
            "--T", "1.2", "--window", "0.6:1.2", "--set", "kernel=taps", "--set", "taps_M=8",
            "--set", "H=20", "--params", "Lambda,taps@*", "--steps", "4", "--popsize", "4",
            "--global-share", "0.5", "--no-progress", "--no-plots", "--out", str(out)]
    assert main(argv) == 0
    rec = load_gains(str(out))  # staged is the default method when the taps are tuned
    assert rec["method"] == "staged" and rec["tuned"] == ["Lambda"]
    assert rec["kernel"]["kind"] == "taps" and len(rec["kernel"]["taps"]) == 8
    assert abs(sum(rec["kernel"]["taps"]) - 1.0) < 1e-9 and min(rec["kernel"]["taps"]) > 0
    for bad, match in ((["--global-share", "1"], "--global-share must be in (0, 1)"),
                       (["--smoothing", "0.1"], "--smoothing applies to --method adam or sgd")):
        capsys.readouterr()
        assert main(argv + bad) == 2
        assert match in capsys.readouterr().err


def test_default_method_is_the_measured_winner_for_the_family():
    names = ("Lambda", "lam", "p", "lambda_a", "f_c", "eps", "qdd_max")
    assert default_method(names) == "mf-cmaes"
    assert default_method(("Lambda@*", "lam@0")) == "mf-cmaes"
    assert default_method(("Lambda", "taps@*")) == "staged"
    assert default_method(("taps@3",)) == "staged"
