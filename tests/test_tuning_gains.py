"""The gains JSON (schema fpic-gains/1): builds, validates, round-trips, names bad fields."""

import copy
import json

import pytest

import fpic_jax as fj
from fpic_jax import (
    GAINS_SCHEMA_VERSION,
    control_params_from_gains,
    load_gains,
    make_gains_record,
    save_gains,
    validate_gains,
)


def _record(**kw):
    args = dict(
        controller="wspd",
        deformation="rotation",
        plant="dc-motor",
        loads=["none", "1", "2"],
        dt=4e-3,
        params=fj.MOTOR_CONTROL,
        tuned=["Lambda", "lam"],
        scenario={"experiments": ["trajectory"], "T": {"trajectory": 45.0}, "window": [10, 45]},
        objective={"name": "tracking", "terms": ["mu_e"], "weights": {"mu_e": 1.0},
                   "aggregation": "mean"},
        metrics_before={"load none": {"mu_e": 0.01, "e_max": float("nan")}},
        metrics_after={"load none": {"mu_e": 0.005, "e_max": 0.02}},
        method="adam",
        git_commit_sha=None,
    )
    args.update(kw)
    return make_gains_record(**args)


def test_round_trip(tmp_path):
    rec = _record()
    assert rec["schema"] == GAINS_SCHEMA_VERSION
    assert rec["H"] == 350 and rec["params"]["H"] == 350
    assert rec["metrics_before"]["load none"]["e_max"] is None  # NaN -> null
    path = tmp_path / "g.json"
    save_gains(str(path), rec)
    back = load_gains(str(path))
    assert back == json.loads(json.dumps(rec))
    cp = control_params_from_gains(back)
    assert cp.Lambda == fj.MOTOR_CONTROL.Lambda and cp.H == 350.0


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda r: r.update(dt=0.0), "dt"),
        (lambda r: r.pop("controller"), "controller"),
        (lambda r: r.update(schema="fpic-gains/0"), "schema"),
        (lambda r: r.update(controller="pd"), "controller"),
        (lambda r: r["params"].update(lambda_a=1.5), "params.lambda_a"),
        (lambda r: r["params"].update(Lambda=None), "params.Lambda"),
        (lambda r: r["params"].update(eps=0.0), "params.eps"),
        (lambda r: r["params"].update(Lambda=10**400), "params.Lambda"),
        (lambda r: r.update(dt=1e400), "dt"),
        (lambda r: r["params"].update(bogus=1.0), "params.bogus"),
        (lambda r: r.update(H=351), "H"),
        (lambda r: r.update(tuned=["Lamda"]), "tuned[0]"),
        (lambda r: r["scenario"].update(window=[45, 10]), "scenario.window"),
        (lambda r: r["objective"].update(aggregation="median"), "objective.aggregation"),
        (lambda r: r.update(timestamp="yesterday"), "timestamp"),
        (lambda r: r.update(git_commit="abc"), "git_commit"),
        (lambda r: r.update(extra=1), "extra"),
        (lambda r: r["metrics_after"].pop("load none"), "metrics_after"),
        (lambda r: r.update(sensing={"f_c": 0.0}), "sensing.f_c"),
        (lambda r: r.update(sensing={"fc": 30.0}), "sensing.fc"),
        (lambda r: r.update(sensing=[30.0]), "sensing"),
        (lambda r: r.update(tuned=["Lambda", "f_c"]), "tuned[1]"),  # f_c tuned but not stored
    ],
)
def test_bad_field_named(mutate, field):
    rec = copy.deepcopy(_record())
    mutate(rec)
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        validate_gains(rec)


def test_sensing_is_stored_and_exported_to_the_rig(tmp_path):
    from hardware.gains import plan
    from hardware.params_table import SCHEMA, ParamTable

    rec = _record(sensing=fj.SensingParams(f_c=42.0, resolution=1e-3), tuned=["Lambda", "f_c"])
    assert rec["sensing"]["f_c"] == 42.0
    save_gains(str(tmp_path / "g.json"), rec)
    assert load_gains(str(tmp_path / "g.json"))["sensing"] == rec["sensing"]
    current = ParamTable(SCHEMA).as_dict()
    target, changes = plan(rec, current, SCHEMA)
    assert target["f_c"] == 42.0 and "f_c" in {c.name for c in changes}
    if "resolution" in current:  # the encoder quantum is the rig's, never the record's
        assert target["resolution"] == current["resolution"]


def test_load_rejects_invalid_json(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_gains(str(p))
    # strict JSON only, the same reader as model files: no NaN, no key twice, a named file
    p.write_text('{"controller": "wspd", "params": {"Lambda": NaN}}')
    with pytest.raises(ValueError, match=r"gains file .*bad\.json: holds NaN"):
        load_gains(str(p))
    p.write_text('{"controller": "wspd", "controller": "pid", "params": {}}')
    with pytest.raises(ValueError, match="'controller' appears twice"):
        load_gains(str(p))
    with pytest.raises(ValueError, match="gains file .*absent.json: cannot be read"):
        load_gains(str(tmp_path / "absent.json"))


def test_a_hand_written_record_takes_its_scenario_defaults():
    """Only controller and params are required: the rest from the scenario (fpic_jax._gains)."""
    rec = {"controller": "pid", "plant": "puma3", "params": {"Lambda": 9.0}}
    validate_gains(rec)
    cp = control_params_from_gains(rec)
    defaults = fj.PARAMS.defaults("control", "puma3", variant="pid")
    assert cp == fj.ControlParams(**{**defaults, "Lambda": 9.0})
    with pytest.raises(ValueError, match="dt is missing .* plant 'arm'"):
        validate_gains({"controller": "pid", "plant": "arm", "params": {}})
    # what the tuner writes is complete, and reads back as it was written
    full = _record()
    assert {k: v for k, v in full.items() if k in ("dt", "H", "params")} == {
        "dt": 4e-3, "H": 350, "params": {**fj.MOTOR_CONTROL._asdict(), "H": 350}}
