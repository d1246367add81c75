"""A search's cheap first phase on a subset of the scenarios (issue 21, round D):
``Objective.take`` keeps each kept scenario's cost as it is, :class:`tuning.ScenarioSubset`
picks the subset at the start, and ``Staged(..., coarse=rule, first_evals_per_param=n)``
switches after the same evaluations whatever the budget."""

import numpy as np
import pytest

import tuning
from tests.test_solvers import _check_resumed, _runs
from tuning.solvers import Problem
from tuning.solvers._table import solver_for


@pytest.fixture(scope="module")
def objective():
    """Two loads in the first task; in the second, loads 1 and 2, each nominal and with a
    mismatch draw (four scenarios); 2 parameters."""
    space = tuning.param_space(("Lambda", "lam"))
    a = tuning.motor_scenarios(loads=("none", "1"), T=0.1)
    b = tuning.motor_scenarios(loads=("1", "2"), T=0.1, mismatch_draws=1, seed=4)
    return tuning.make_objective(space, [
        tuning.Task(a, {"mu_e": 1.0, "e_max": 1.0}, aggregation="mean"),
        tuning.Task(b, {"mu_e": 1.0}, aggregation="smooth_max")])


def _start(objective):
    return objective.space.initial(objective.base_knobs[0])


def test_a_kept_scenario_costs_what_it_cost_in_the_whole_objective(objective):
    v = np.asarray(_start(objective)) * np.array([1.3, 0.8])  # away from the normalising start
    _, full = objective.jit_evaluate_values(v)
    keep = ((1,), (2, 0))
    sub = objective.take(keep)
    assert [t.scenarios.labels for t in sub.tasks] == [
        (objective.tasks[0].scenarios.labels[1],),
        tuple(objective.tasks[1].scenarios.labels[i] for i in (2, 0))]
    loss, part = sub.jit_evaluate_values(v)
    for i, idx in enumerate(keep):
        np.testing.assert_allclose(np.asarray(part.costs[i]), np.asarray(full.costs[i])[list(idx)],
                                   rtol=1e-12)
    # a one-scenario mean is that scenario's cost; the loss is the sum of the tasks'
    expected = float(np.asarray(full.costs[0])[1]) + float(tuning.aggregate(
        np.asarray(full.costs[1])[[2, 0]], "smooth_max", temperature=0.05))
    assert float(loss) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("keep, match", [
    (((0,),), "one index list per task"),
    (((0, 0), (1,)), "distinct integers in \\[0, 2\\)"),
    (((2,), (1,)), "distinct integers in \\[0, 2\\)"),
    (((0,), (4,)), "distinct integers in \\[0, 4\\)"),
    (((), (1,)), "distinct integers"),
    (((0.5,), (1,)), "distinct integers"),
])
def test_bad_subsets_are_refused(objective, keep, match):
    with pytest.raises(ValueError, match=match):
        objective.take(keep)


def test_the_rule_picks_the_first_the_worst_or_the_best_scenario_at_the_start(objective):
    u0 = objective.space.initial_u(_start(objective))[0]
    v = np.asarray(_start(objective)) * np.array([1.5, 0.6])
    u = objective.space.initial_u(v)[0]
    _, ev = objective.jit_evaluate_values(v)
    costs = [np.asarray(c) for c in ev.costs]
    assert tuning.ScenarioSubset().keep(objective, u) == ((0,), (0,))
    assert tuning.ScenarioSubset(pick="worst").keep(objective, u) == tuple(
        (int(np.argmax(c)),) for c in costs)
    assert tuning.ScenarioSubset(pick="best").keep(objective, u) == tuple(
        (int(np.argmin(c)),) for c in costs)
    assert tuning.ScenarioSubset(count=2, pick="worst").keep(objective, u)[1] == tuple(
        sorted(int(i) for i in np.argsort(-costs[1])[:2]))
    whole = tuning.ScenarioSubset(count=5)
    assert whole.keep(objective, u0) == ((0, 1), (0, 1, 2, 3)) and whole.covers(objective)
    assert not tuning.ScenarioSubset(count=2).covers(objective)


@pytest.mark.parametrize("make, match", [
    (lambda: tuning.ScenarioSubset(count=0), "count must be an integer ≥ 1"),
    (lambda: tuning.ScenarioSubset(pick="median"), "pick must be one of first, worst, best"),
    (lambda: tuning.Staged(tuning.CMAES(), tuning.CMAES(), first_evals_per_param=0),
     "first_evals_per_param must be a finite number > 0"),
])
def test_bad_rule_options_are_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_the_first_phase_runs_on_the_subset_and_switches_after_its_evaluations(objective):
    """4 evaluations per parameter × 2 = 8 = two generations of 4, at any budget; the first
    phase's losses are the subset's (kept out of the best), the result the whole objective's."""
    problem = Problem(objective)  # one compilation for both runs
    solver = tuning.Staged(tuning.CMAES(popsize=4), tuning.CMAES(popsize=4, sigma0=0.05),
                           share=0.9, first_evals_per_param=4, coarse=tuning.ScenarioSubset())
    runs = [tuning.minimise(problem, solver, budget=tuning.Budget(n), seed=1, progress=False)
            for n in (5, 9)]
    sub = objective.take(((0,), (0,)))
    for r in runs:
        stage = r.history["stage"]
        assert stage[:2] == [0, 0] and set(stage[2:]) == {1}  # two generations, then the rest
        first = r.stats["stages"][0]
        assert first["evals"] == 8 and first["steps"] == 2
        assert first["scenarios"] == [[t.scenarios.labels[0]] for t in objective.tasks]
        # the first phase's best, re-evaluated on the subset, is its reported loss
        u = objective.space.initial_u(np.array([first["values"][n] for n in
                                                objective.space.names]))[0]
        assert float(sub.jit_evaluate_values(sub.space.to_values(u))[0]) == pytest.approx(
            first["loss"], rel=1e-9)
        v = np.array([r.values[n] for n in objective.space.names])
        assert float(objective.jit_evaluate_values(v)[0]) == pytest.approx(r.loss, rel=1e-9)
        assert r.loss <= r.history["loss"][2]  # not above the second phase's start
    # the switch does not depend on the budget: the shorter run is the longer one's beginning
    n = len(runs[0].history["loss"])
    assert runs[1].history["loss"][:n] == runs[0].history["loss"]


def test_a_run_stopped_across_the_switch_resumes_where_it_would_have_gone(objective, tmp_path):
    solver = tuning.Staged(tuning.CMAES(popsize=4), tuning.CMAES(popsize=4, sigma0=0.05),
                           share=0.9, first_evals_per_param=2, coarse=tuning.ScenarioSubset())
    ref, part, again = _runs(Problem(objective), solver, tmp_path, tuning.Budget(6))
    assert ref.history["stage"][:1] == [0] and ref.history["stage"][-1] == 1
    _check_resumed(ref, part, again)  # stopped after step 3: past the switch at step 1


def test_mf_cmaes_is_a_method_of_tune():
    s = solver_for("mf-cmaes", popsize=6)
    assert s.name == "mf-cmaes" and isinstance(s.coarse, tuning.ScenarioSubset)
    assert s.first.popsize == s.then.popsize == 6 and s.first_evals_per_param > 0


def test_a_rule_that_keeps_every_scenario_leaves_the_first_solver_alone():
    """One scenario per task: nothing is cheaper, so mf-cmaes is its first CMA-ES, step for
    step (no switch, no restart with the small step)."""
    space = tuning.param_space(("Lambda", "lam"))
    s = tuning.motor_scenarios(loads=("1",), T=0.1)
    objective = tuning.make_objective(space, [tuning.Task(s, {"mu_e": 1.0, "e_max": 1.0})])
    problem = Problem(objective)
    staged = tuning.Staged(tuning.CMAES(popsize=4), tuning.CMAES(popsize=4, sigma0=0.05),
                           share=0.5, first_evals_per_param=2, coarse=tuning.ScenarioSubset())
    a, b = (tuning.minimise(problem, solver, budget=tuning.Budget(6), seed=2, progress=False)
            for solver in (staged, tuning.CMAES(popsize=4)))
    assert a.history["loss"] == b.history["loss"] and a.loss == b.loss
    assert set(a.history["stage"]) == {0} and a.stats["stages"][0]["alone"]
