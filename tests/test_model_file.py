"""The model file fpic-model/1: validated like the gains record, every error names its field."""

from __future__ import annotations

import json

import pytest

import fpic_jax as fj


def record(**changes):
    rec = {"schema": "fpic-model/1", "plant": "dc-motor",
           "params": {"J": 0.029, "tau_s": 4.41, "D_s": 2000.0},
           "fitted": ["J", "D_s"], "std_errors": {"J": 1e-5, "D_s": 0.5},
           "held": {"tau_s": "anchor"}, "load": "1",
           "correlation": {"names": ["J", "D_s"], "matrix": [[1.0, -0.4], [-0.4, 1.0]]},
           "logs": [{"name": "a.csv", "sha256": "0" * 64, "fit": {"nrmse_q": 0.01}}]}
    rec.update(changes)
    return rec


def test_a_valid_record_round_trips(tmp_path):
    path = tmp_path / "m.json"
    made = fj.make_model_record(plant="dc-motor", params={"J": 0.029}, fitted=["J"],
                                std_errors={"J": 1e-5}, extras={"load": "none"})
    assert made["package_version"] and "timestamp" in made
    fj.save_model(str(path), made)
    assert fj.load_model(str(path))["params"] == {"J": 0.029}
    assert fj.validate_model(record())["fitted"] == ["J", "D_s"]


@pytest.mark.parametrize("changes, match", [
    ({"schema": "fpic-model/2"}, "schema must be 'fpic-model/1'"),
    ({"plant": ""}, "plant must be a non-empty string"),
    ({"params": {"J": -1.0}}, r"params.J .* must be in \(1e-10, 100\]"),
    ({"params": {"nope": 1.0}}, "params.nope is not a parameter of dc-motor"),
    ({"params": {"J": float("nan")}}, "params.J must be finite"),
    ({"fitted": ["J", "J"]}, "fitted names a parameter twice"),
    ({"fitted": ["m2"]}, "fitted names 'm2', which is not in params"),
    ({"std_errors": {"J": -1.0}}, "std_errors.J must be ≥ 0"),
    ({"std_errors": {"tau_s": 1.0}}, "std_errors.tau_s is given for a parameter that was not"),
    ({"held": {"J": "x"}}, "held names 'J', which is also fitted"),
    ({"correlation": {"names": ["J", "D_s"], "matrix": [[1.0, 2.0], [2.0, 1.0]]}},
     r"must be in \[-1, 1\]"),
    ({"correlation": {"names": ["J", "D_s"], "matrix": [[1.0, 0.1], [0.2, 1.0]]}},
     "must be symmetric"),
    ({"logs": [{"sha256": "xyz"}]}, "logs\\[0\\].sha256 must be 64"),
    ({"load": "3"}, "load must be one of"),
    ({"extra": 1}, "extra is not a field of fpic-model/1"),
    ({"git_commit": "abc"}, "git_commit must be a 40-hex commit"),
])
def test_bad_records_name_the_field(changes, match):
    with pytest.raises(ValueError, match=match):
        fj.validate_model(record(**changes))


def test_files_not_json_or_with_duplicate_keys(tmp_path):
    path = tmp_path / "m.json"
    path.write_text('{"schema": "fpic-model/1", "schema": "fpic-model/1"}')
    with pytest.raises(ValueError, match="appears twice"):
        fj.load_model(str(path))
    path.write_text(json.dumps(record()).replace("0.029", "NaN"))
    with pytest.raises(ValueError, match="NaN"):
        fj.load_model(str(path))
    with pytest.raises(ValueError, match="cannot be read"):
        fj.load_model(str(tmp_path / "missing.json"))


def test_overrides_for_another_load():
    rec = record()
    assert fj.spring_ratio(rec) == pytest.approx(2000.0 / fj.LOADS["1"])
    assert fj.model_overrides(rec, "dc-motor")["D_s"] == 2000.0
    assert fj.model_overrides(rec, "dc-motor", "none")["D_s"] == 0.0
    assert fj.model_overrides(rec, "dc-motor", "2")["D_s"] == pytest.approx(
        fj.LOADS["2"] * 2000.0 / fj.LOADS["1"])
    with pytest.raises(ValueError, match="not 'puma3'"):
        fj.model_overrides(rec, "puma3")
