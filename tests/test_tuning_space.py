"""Parameter selection and bijections: round trips, bounds by construction, loud errors."""

import math

import numpy as np
import pytest

import fpic_jax as fj
import tuning


@pytest.mark.parametrize(
    "bounds, kind",
    [((0.5, 500.0), "logsigmoid"), ((0.0, 4.0), "sigmoid"), ((0.0, math.inf), "log"),
     ((2.0, math.inf), "log")],
)
def test_round_trip_and_bounds(bounds, kind):
    name = "Lambda"
    space = tuning.param_space([name], {name: bounds})
    assert space.kinds == (kind,)
    lo, hi = bounds
    x = np.array([[lo + 0.3 if math.isinf(hi) else lo + 0.37 * (hi - lo)], [lo + 1.0]])
    u = space.to_unconstrained(x)
    np.testing.assert_allclose(np.asarray(space.to_values(u)), x, rtol=1e-12)
    # any unconstrained value lands inside the interval: no clipping needed
    v = np.asarray(space.to_values(np.array([[-30.0], [0.0], [30.0]])))
    assert np.all(v >= lo) and np.all(v <= hi)


def test_kinds_and_several_names():
    with pytest.raises(ValueError, match="kind log for Lambda needs hi = inf"):
        tuning.param_space(["Lambda"], kinds={"Lambda": "log"})
    space = tuning.param_space(["p", "lambda_a"], {"p": (0.0, 3.0)})
    x = np.array([1.2, 0.4])
    np.testing.assert_allclose(np.asarray(space.to_values(space.to_unconstrained(x))), x)
    knobs = tuning.Knobs(fj.MOTOR_CONTROL, fj.SensingParams())
    c = space.apply(knobs, x).control
    assert (c.p, c.lambda_a, c.Lambda) == (1.2, 0.4, fj.MOTOR_CONTROL.Lambda)


def test_sensing_fields_are_tuned_in_the_sensing_part():
    space = tuning.param_space(["Lambda", "f_c"])
    knobs = tuning.Knobs(fj.MOTOR_CONTROL, fj.SensingParams(f_c=15.0))
    np.testing.assert_array_equal(space.initial(knobs), [fj.MOTOR_CONTROL.Lambda, 15.0])
    new = space.apply(knobs, np.array([40.0, 30.0]))
    assert (new.control.Lambda, new.sensing.f_c) == (40.0, 30.0)
    assert new.sensing.Lambda_f == knobs.sensing.Lambda_f and new.control.lam == knobs.control.lam
    lo, hi = tuning.DEFAULT_BOUNDS["f_c"]
    assert space.lo[1] == lo and space.hi[1] == hi and space.kinds[1] == "logsigmoid"


def test_start_on_a_bound_is_moved_inside():
    space = tuning.param_space(["lambda_a", "Lambda"])
    u, moved = space.initial_u(np.array([1.0, 25.0]))
    v = np.asarray(space.to_values(u))
    assert moved == ("lambda_a",)
    assert 0.95 < v[0] < 1.0 and v[1] == pytest.approx(25.0)
    with pytest.raises(ValueError, match="lambda_a = 1 is outside"):
        space.to_unconstrained(np.array([1.0, 25.0]))


@pytest.mark.parametrize(
    "names, bounds, match",
    [
        ([], None, "no parameters to tune"),
        (["Lamda"], None, "unknown parameter 'Lamda'"),
        (["H"], None, "H is an integer"),
        (["lam", "lam"], None, "distinct"),
        (["lam"], {"lam": (100.0, 10.0)}, "need lo < hi"),
        (["lambda_a"], {"lambda_a": (0.1, 2.0)}, "valid range"),
        (["lam"], {"Lambda": (1.0, 2.0)}, "not tuned"),
        (["p@0"], None, "only Lambda, lam, Lambda2 may be tuned per joint"),
        (["Lambda@x"], None, "the joint after '@' must be an index"),
        (["Lambda", "Lambda@1"], None, "both as one gain and per joint"),
    ],
)
def test_bad_selection(names, bounds, match):
    with pytest.raises(ValueError, match=match):
        tuning.param_space(names, bounds)


def test_parse_bounds():
    assert tuning.parse_bounds(["Lambda=1:200", "p=0:inf"]) == {
        "Lambda": (1.0, 200.0), "p": (0.0, math.inf)}
    with pytest.raises(ValueError, match="NAME=LO:HI"):
        tuning.parse_bounds(["Lambda=1"])


def test_per_joint_gains_set_one_entry_each():
    names = tuning.expand_joints(["Lambda@*", "p", "lam@2"], 3)
    assert names == ("Lambda@0", "Lambda@1", "Lambda@2", "p", "lam@2")
    space = tuning.param_space(names, {"Lambda@1": (2.0, 50.0)}).for_joints(3)
    assert space.joints == 3 and space.lo[1] == 2.0 and space.lo[0] == tuning.DEFAULT_BOUNDS[
        "Lambda"][0]
    knobs = tuning.Knobs(fj.PUMA_CONTROL, fj.SensingParams())
    x0 = space.initial(knobs)
    np.testing.assert_array_equal(x0, [12.0, 12.0, 12.0, 2.0, 25.0])
    c = space.apply(knobs, np.array([10.0, 20.0, 30.0, 1.5, 40.0])).control
    np.testing.assert_array_equal(c.Lambda, [10.0, 20.0, 30.0])
    np.testing.assert_array_equal(c.lam, [25.0, 25.0, 40.0])  # the joints not tuned keep theirs
    assert float(c.p) == 1.5
    assert space.gains(np.array([10.0, 20.0, 30.0, 1.5, 40.0]), knobs)["lam"] == [25.0, 25.0,
                                                                                 40.0]
    with pytest.raises(ValueError, match="joint 2 does not exist"):
        space.for_joints(2)


def test_per_joint_gains_in_a_gains_record():
    rec = {"controller": "wspd", "plant": "puma3", "params": {"Lambda": [10.0, 20.0, 30.0]},
           "tuned": ["Lambda@0", "Lambda@1", "Lambda@2"]}
    fj.validate_gains(rec)
    np.testing.assert_array_equal(fj.control_params_from_gains(rec).Lambda, [10.0, 20.0, 30.0])
    with pytest.raises(ValueError, match=r"params.Lambda must be one number or a list of 3"):
        fj.validate_gains({**rec, "params": {"Lambda": [10.0, 20.0]}})
    with pytest.raises(ValueError, match=r"params.Lambda\[1\] must be a finite number in"):
        fj.validate_gains({**rec, "params": {"Lambda": [10.0, -1.0, 3.0]}})
