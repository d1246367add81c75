"""tune_staged: a global phase on the parametric family, lifted into a free kernel, refined by a
gradient method; the lift, the history's clock and every bad input."""

import numpy as np
import pytest

import fpic_jax as fj
import tuning

M = 16


def _objectives(normalize: bool):
    kw = dict(T=0.12, window=(0.04, 0.12), loads=("1",), H=40)
    terms = {"mu_e": 1.0, "iae": 0.5}
    coarse = tuning.make_objective(
        tuning.param_space(["Lambda", "p", "eps"]),
        [tuning.Task(tuning.motor_scenarios("wspd", "none", **kw), terms)], normalize=normalize)
    names = tuning.expand_joints(["Lambda", "lambda_a", "taps@*"], 1, taps=M)
    fine = tuning.make_objective(
        tuning.param_space(names),
        [tuning.Task(tuning.motor_scenarios("wspd", "none", kernel="taps", taps_M=M, **kw),
                     terms)], normalize=normalize)
    return coarse, fine


@pytest.fixture(scope="module")
def objectives():
    """The coarse (p, ε) and fine (free taps) objectives, normalised at their starts."""
    return _objectives(True)


@pytest.fixture(scope="module")
def unnormalised():
    """The same, not normalised (nothing compiled: for what is checked before any run)."""
    return _objectives(False)


def test_lift_copies_shared_names_and_makes_the_paper_kernel_of_p_and_eps(unnormalised):
    _, fine = unnormalised
    v = tuning.lift_values({"Lambda": 31.0, "p": 1.7, "eps": 0.23, "lam": 5.0}, fine)
    base = fine.space.initial(fine.base_knobs[0])
    assert v.shape == (fine.space.size,) and v[0] == 31.0
    assert v[1] == base[1]  # lambda_a: not in the coarse values, the fine base value
    np.testing.assert_allclose(v[2:], np.asarray(fj.taps_logits(1.7, 0.23, M)), rtol=1e-14)
    # without p, eps in the values: the fine loop's own p, eps (its base logits)
    np.testing.assert_allclose(tuning.lift_values({}, fine), base, rtol=1e-14)


@pytest.mark.slow
def test_staged_refines_the_lifted_global_best_on_the_fine_clock(objectives):
    coarse, fine = objectives
    r = tuning.tune_staged(coarse, fine, steps=6, global_share=0.34, popsize=4,
                           learning_rate=0.05, progress=False)
    g, local = r.stats["stages"]
    assert r.method == "staged" and g["solver"] == "cmaes" and local["solver"] == "adam"
    stage = r.history["stage"]
    assert stage == [0, 0, 1, 1, 1, 1] and g["steps"] == 2
    # the global phase's losses are the coarse objective's: in the history, not the best
    assert r.history["best_loss"][:2] == [np.inf, np.inf]
    coarse_best = coarse.jit_evaluate_values(
        np.array([g["values"][n] for n in coarse.space.names]))[0]
    assert float(coarse_best) == pytest.approx(g["loss"], rel=1e-12)
    u0c = tuning.solvers.Problem(coarse).start(None)[0]  # the global phase's start
    start = float(coarse.jit_evaluate_values(coarse.space.to_values(u0c))[0])
    assert g["loss"] == min(start, *r.history["loss"][:2])  # the start counts as a point
    # the refinement started from the lift of the global phase's best point
    u, moved = fine.space.initial_u(tuning.lift_values(g["values"], fine))
    assert moved == ("lambda_a",)  # λ_a = 1 is its bound: moved inside, as tune does
    np.testing.assert_allclose(r.history["values"][2], fine.space.to_values(u), rtol=1e-12)
    assert r.initial_loss == r.history["loss"][2] == local["lifted_loss"]
    # one clock and one count of evaluations
    assert np.all(np.diff(r.history["time"]) >= 0)
    assert r.history["evals"] == [4, 8, 9, 10, 11, 12] and g["evals"] == 8
    assert r.loss == min(r.history["best_loss"][-1], r.loss)
    assert np.isfinite(r.loss) and set(r.values) == set(fine.space.names)
    again = fine.jit_evaluate_values(np.array([r.values[n] for n in fine.space.names]))[0]
    assert float(again) == pytest.approx(r.loss, rel=1e-12)


@pytest.mark.parametrize("kw, match", [
    ({"global_method": "adam"}, "global_method must be one of"),
    ({"local_method": "cmaes"}, "local_method must be one of"),
    ({"global_share": 0.0}, r"global_share must be in \(0, 1\)"),
    ({"global_share": 1.0}, r"global_share must be in \(0, 1\)"),
    ({"global_share": float("nan")}, r"global_share must be in \(0, 1\)"),
    ({"steps": None}, "give a budget"),
    ({"values0": [1.0]}, "sets the refinement's 'values0' itself"),
    ({"method": "lm"}, "sets the refinement's 'method' itself"),
    ({"learning_rate": -1.0}, "learning_rate must be > 0"),
    ({"backtrack": 0.5}, "backtrack must be a ratio > 1"),
    ({"local_method": "lm", "backtrack": 2.0}, "backtrack applies to the gradient methods"),
    ({"learning_rat": 0.1}, "unknown keyword.*learning_rat"),
    ({"steps": 0}, "steps must be an integer ≥ 1"),
    ({"steps": None, "time_budget": -5.0}, "time_budget must be a number of seconds > 0"),
])
def test_bad_inputs_are_refused_before_anything_runs(unnormalised, kw, match):
    coarse, fine = unnormalised
    args = {"steps": 4, "progress": False, **kw}
    with pytest.raises(ValueError, match=match):
        tuning.tune_staged(coarse, fine, **args)


def test_parametric_names_put_p_and_eps_in_place_of_the_logits():
    names = ("Lambda", "taps@0", "taps@1", "f_c")
    assert tuning.parametric_names(names) == ("Lambda", "f_c", "p", "eps")
    assert tuning.parametric_names(("Lambda", "p", "taps@0")) == ("Lambda", "p", "eps")
    assert tuning.parametric_names(("Lambda", "lam")) == ("Lambda", "lam")  # no kernel: as is
