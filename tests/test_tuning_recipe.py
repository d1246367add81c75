"""tuning.default_objective: fpic tune's recipe built once. fpic tune's objective and fpic demo's
are the builder's, with the values the recipe each assembled by hand gave before."""

import argparse

import numpy as np
import pytest

import tuning
from tuning._cli_common import parse_weights, scenario_sets
from tuning.tune_cli import DEFAULT_TERMS, TUNE, _tune_objective

T, WINDOW = 1.2, (0.6, 1.2)  # short: CI size


def _old_recipe(sets, terms, setpoint_terms, aggregation="smooth_max"):
    """The objective as fpic tune (and, with one task and the mean, fpic demo) built it by hand
    before tuning._recipe: q̈_max below 0.9·R, TermOptions(0.5, 0.95), one task a set."""
    names = tuning.DEFAULT_PARAMS["dc-motor"]
    R = float(np.asarray(next(iter(sets.values())).knobs.control.R))
    space = tuning.param_space(names, tuning.qdd_max_bounds({}, names, R))
    options = tuning.TermOptions(overshoot_limit=0.5, rise_limit=tuning.DEFAULT_RISE_LIMIT)
    weights = {"trajectory": terms, "setpoints": setpoint_terms}
    return tuning.make_objective(space, [tuning.Task(s, weights[e], aggregation, 0.05, 0.5,
                                                     options) for e, s in sets.items()])


def _same_values(new, old, draws=2):
    """The same space and description, and the same loss at the start and at random points."""
    assert new.space == old.space and new.describe() == old.describe()
    start = new.space.initial(new.base_knobs[0])
    u0, _ = new.space.initial_u(start)
    rng = np.random.default_rng(0)
    for u in [u0, *(u0 + 0.5 * rng.standard_normal(u0.shape) for _ in range(draws))]:
        values = np.asarray(new.space.to_values(u))
        a, b = (float(o.jit_evaluate_values(values)[0]) for o in (new, old))
        assert np.isfinite(a) and a == b, (values, a, b)


def _tune_args(*extra):
    parser = argparse.ArgumentParser()
    TUNE.add_arguments(parser)
    return parser.parse_args(["--T", str(T), "--window", f"{WINDOW[0]}:{WINDOW[1]}", *extra])


@pytest.mark.slow
def test_fpic_tune_objective_is_the_recipe_it_built_before():
    args = _tune_args()
    experiments = ("trajectory", "setpoints")
    sets = scenario_sets(args, experiments)
    terms = parse_weights(DEFAULT_TERMS["dc-motor"], "--terms")
    setpoint_terms = parse_weights(args.setpoint_terms, "--setpoint-terms")
    new = _tune_objective(args, sets, tuning.DEFAULT_PARAMS["dc-motor"],
                          {"trajectory": terms, "setpoints": setpoint_terms}, {})
    old_sets = {e: tuning.motor_scenarios("wspd", "rotation", loads=("none", "1", "2"),
                                          experiment=e, T=T if e == "trajectory" else None,
                                          window=WINDOW if e == "trajectory" else None,
                                          mismatch_spread=0.1, seed=0) for e in experiments}
    _same_values(new, _old_recipe(old_sets, terms, setpoint_terms))
    # the builder's own defaults are fpic tune's (not normalised here: nothing to compile)
    built = tuning.default_objective(T=T, window=WINDOW, normalize=False)
    assert built.space == new.space
    assert {**built.describe(), "normalized_by_initial": True} == new.describe()
    for a, b in zip(built.tasks, new.tasks, strict=True):
        assert (a.scenarios.labels, a.scenarios.window) == (b.scenarios.labels, b.scenarios.window)
        assert a.scenarios.loop.n_steps == b.scenarios.loop.n_steps


def test_demo_objective_is_the_recipe_on_one_load():
    from hardware import demo

    new = demo.tuning_objective("1", T)
    scen = tuning.motor_scenarios("wspd", "rotation", loads=("1",), T=T, h_max=350)
    old = _old_recipe({"trajectory": scen}, dict(demo.TERMS), {}, aggregation="mean")
    _same_values(new, old)


def test_recipe_refuses_scenarios_with_scenario_options():
    sets = tuning.default_scenarios(loads=("1",), experiments=("trajectory",), T=T)
    try:
        tuning.default_objective(scenarios=sets, loads=("1",), normalize=False)
    except ValueError as exc:
        assert "loads" in str(exc)
    else:
        raise AssertionError("scenarios and loads together were accepted")


def test_default_solver_is_fpic_tunes_and_takes_tunes_options():
    from tuning.solvers._table import DEFAULT_OPTIONS

    solver = tuning.default_solver()
    assert solver.name == tuning.DEFAULT_METHOD
    size = DEFAULT_OPTIONS["popsize"]
    assert solver == tuning.Staged(
        tuning.CMAES(popsize=size), tuning.CMAES(popsize=size, sigma0=tuning.MF_FINE_SIGMA0),
        share=tuning.MF_SHARE, first_evals_per_param=tuning.MF_FIRST_EVALS_PER_PARAM,
        coarse=tuning.ScenarioSubset(), label="mf-cmaes")
    wide = tuning.default_solver(popsize=12)
    assert wide.first.popsize == wide.then.popsize == 12
    assert tuning.default_solver("sep-cmaes").diagonal
    with pytest.raises(ValueError, match="unknown option"):
        tuning.default_solver(popsise=12)
