"""Every solver through the one driver (issue 20): on the same small problems each lowers the
loss from a start where it can be lowered, reports the loss the objective gives at its values,
and a run stopped and resumed from its checkpoint ends exactly where an uninterrupted one ends.

A new solver gets these checks by being added to :data:`SOLVERS` (and, when it takes no
gradient, to :data:`BLACK_BOX`)."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import tuning
from tests.helpers import StopAfter
from tuning._checkpoint import Checkpointer, using
from tuning.solvers import Problem

#: id -> solver: every solver of tuning.solvers, and the compositions
SOLVERS = {
    "adam": tuning.Adam(0.1),
    "sgd": tuning.SGD(0.05),
    "adabelief": tuning.AdaBelief(0.1),
    "lbfgs": tuning.LBFGS(),
    "lm": tuning.LevenbergMarquardt(),
    "cmaes": tuning.CMAES(popsize=4),
    "sep-cmaes": tuning.CMAES(popsize=4, diagonal=True),
    "cmaes-pycma": tuning.CMAES(popsize=4, engine="pycma"),
    "cmaes-model": tuning.CMAES(popsize=4, model_step=True),
    "cmaes-u-halve": tuning.CMAES(popsize=4, sigma0=1.0, coordinates="u", restarts="halve"),
    "random": tuning.RandomSearch(popsize=4),
    "hybrid": tuning.Staged(tuning.CMAES(popsize=4), tuning.LevenbergMarquardt(), share=0.3),
    "cmaes-then-adam": tuning.Staged(tuning.CMAES(popsize=4), tuning.Adam(0.1), share=0.5),
    "mf-cmaes": tuning.Staged(tuning.CMAES(popsize=4), tuning.CMAES(popsize=4, sigma0=0.05),
                              share=0.5, first_evals_per_param=4,
                              coarse=tuning.ScenarioSubset()),
    "multistart-lm": tuning.MultiStart(tuning.LevenbergMarquardt(), starts=3),
    "multistart-cmaes": tuning.MultiStart(tuning.CMAES(popsize=4), starts=4, runs=2),
    "random-then-multistart": tuning.Staged(
        tuning.RandomSearch(popsize=4), tuning.MultiStart(tuning.CMAES(popsize=4), starts=3,
                                                          runs=2), share=0.3),
}
BLACK_BOX = ("cmaes", "sep-cmaes", "cmaes-pycma", "cmaes-model", "cmaes-u-halve", "random",
             "multistart-cmaes", "random-then-multistart")
STEPS, STOP = 6, 3


@pytest.fixture(scope="module")
def objective():
    s = tuning.motor_scenarios(loads=("1",), T=0.1)
    space = tuning.param_space(("Lambda", "lam"))
    return tuning.make_objective(space, [tuning.Task(s, {"mu_e": 1.0, "e_max": 1.0})])


def _runs(problem, solver, tmp_path, budget):
    run = lambda **kw: tuning.minimise(problem, solver, budget=budget, seed=3, progress=False,
                                       **kw)
    ref = run()
    path = str(tmp_path / "ck.pkl")
    with using(None, stop=StopAfter(STOP)):
        part = run(checkpointer=Checkpointer(path, every_s=None, every_steps=1))
    again = run(checkpointer=Checkpointer(path, every_s=3600, resume=True))
    return ref, part, again


def _check_resumed(ref, part, again):
    assert part.partial and part.stats["steps"] == STOP < ref.stats["steps"]
    assert not again.partial
    assert again.values == ref.values and again.loss == ref.loss
    assert again.history["best_loss"] == ref.history["best_loss"]
    assert again.history["evals"] == ref.history["evals"]
    assert _untimed(again.stats) == _untimed(ref.stats)


def _untimed(x):
    """``x`` without its wall-clock figures (``time`` keys), which no two runs share."""
    if isinstance(x, dict):
        return {k: _untimed(v) for k, v in x.items() if k != "time"}
    if isinstance(x, list):
        return [_untimed(v) for v in x]
    return x


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SOLVERS))
def test_every_solver_lowers_the_loss_reports_it_truly_and_resumes(objective, name, tmp_path):
    problem = Problem(objective)  # one compilation for the three runs
    ref, part, again = _runs(problem, SOLVERS[name], tmp_path, tuning.Budget(STEPS))
    # lowered from the paper's start by a margin (its loss there is 2: two terms at 1 each)
    assert ref.initial_loss == pytest.approx(2.0, rel=1e-9)
    assert ref.loss < 0.9 * ref.initial_loss, (name, ref.loss)
    # the reported loss is the objective's at the returned values, not a bookkeeping number
    v = np.array([ref.values[n] for n in objective.space.names])
    assert float(objective.jit_evaluate_values(v)[0]) == pytest.approx(ref.loss, rel=1e-9)
    assert ref.method == SOLVERS[name].name and ref.stats["steps"] == STEPS
    assert len(ref.history["loss"]) >= STEPS and ref.history["evals"][-1] == ref.stats["evals"]
    _check_resumed(ref, part, again)


def _rippled_bowl(U):
    U = np.asarray(U)
    return (U[:, 0] - 1) ** 2 + 3 * (U[:, 1] + 0.5) ** 2 + 0.3 * np.sin(5 * U[:, 0]) + np.where(
        U[:, 0] > 2.5, np.nan, 0.0)  # a failing region


@pytest.mark.parametrize("name", BLACK_BOX)
def test_every_black_box_solver_on_a_host_function(name, tmp_path):
    """The same checks on a cheap numpy function (no compilation): fast."""
    space = tuning.ParamSpace(("x", "y"), (-3.0, -3.0), (3.0, 3.0), ("sigmoid", "sigmoid"))
    batch = lambda U: _rippled_bowl(np.asarray(space.to_values(U)))
    v0 = np.array([-2.0, 2.0])
    problem = tuning.HostProblem(batch, space, v0)
    ref, part, again = _runs(problem, SOLVERS[name], tmp_path, tuning.Budget(12))
    assert ref.initial_loss == pytest.approx(float(_rippled_bowl(v0[None])[0]))
    assert ref.loss < 0.5 * ref.initial_loss, (name, ref.loss)
    u = space.to_unconstrained(np.array([ref.values[n] for n in space.names]))
    assert float(batch(u[None])[0]) == pytest.approx(ref.loss, rel=1e-9)
    _check_resumed(ref, part, again)


def test_a_multistart_inside_a_staged_run_splits_what_is_left_of_the_budget():
    space = tuning.ParamSpace(("x", "y"), (-3.0, -3.0), (3.0, 3.0), ("sigmoid", "sigmoid"))
    problem = tuning.HostProblem(lambda U: _rippled_bowl(np.asarray(space.to_values(U))), space,
                                 np.array([-2.0, 2.0]))
    solver = tuning.Staged(tuning.RandomSearch(popsize=4),
                           tuning.MultiStart(tuning.CMAES(popsize=4), starts=3, runs=2),
                           share=0.2)
    r = tuning.minimise(problem, solver, budget=tuning.Budget(20), progress=False)
    stage, run = r.history["stage"], r.history["run"]
    assert stage.count(0) == 4 and r.stats["steps"] == 20  # 20 % of 20 steps
    # the switch (ranking the starts) takes step 5; of the 16 steps left, the first run takes
    # its half (steps 6-13), the second the rest: its start, then steps 15-20
    assert run.count(0) == 8 and run.count(1) == 7


def test_the_method_table_names_every_method_the_cli_offers():
    from tuning._defaults import METHOD_NAMES

    assert tuple(tuning.METHODS) == METHOD_NAMES


@pytest.mark.parametrize("make, match", [
    (lambda: tuning.CMAES(popsize=1), "popsize must be an integer ≥ 2"),
    (lambda: tuning.CMAES(engine="cma"), "engine must be one of cmaes, pycma"),
    (lambda: tuning.CMAES(sigma0=0.0), "sigma0 must be > 0"),
    (lambda: tuning.CMAES(coordinates="x"), "coordinates must be one of box, u"),
    (lambda: tuning.CMAES(restarts="bipop"), "restarts must be one of ipop, halve"),
    (lambda: tuning.CMAES(patience=0), "patience must be an integer ≥ 1"),
    (lambda: tuning.Adam(-1.0), "learning_rate must be > 0"),
    (lambda: tuning.GradientDescent("adam"), "optimizer must be an optax"),
    (lambda: tuning.Adam(0.1, clip_norm=0.0), "clip_norm must be > 0"),
    (lambda: tuning.Adam(0.1, gradients="forward"), "gradients must be tuning.Forward"),
    (lambda: tuning.Reverse(checkpoint=-2), "checkpoint must be 'auto', None or an integer"),
    (lambda: tuning.LevenbergMarquardt(jacobian="exact"), "jacobian must be one of"),
    (lambda: tuning.LevenbergMarquardt(mu0=0.0), "mu0 must be > 0"),
    (lambda: tuning.LevenbergMarquardt(rtol=1.5), r"rtol must be in \[0, 1\)"),
    (lambda: tuning.LevenbergMarquardt(max_refused=0), "max_refused must be an integer ≥ 1"),
    (lambda: tuning.RandomSearch(popsize=0), "popsize must be an integer ≥ 2"),
    (lambda: tuning.Staged(tuning.CMAES(), "adam"), "then must be a solver object"),
    (lambda: tuning.Staged(tuning.CMAES(), tuning.Adam(), share=1.0), r"share must be in \(0, 1\)"),
    (lambda: tuning.MultiStart(tuning.CMAES(), starts=0), "starts must be an integer ≥ 1"),
    (lambda: tuning.Budget(), "give a budget"),
    (lambda: tuning.Budget(steps=0), "steps must be an integer ≥ 1"),
    (lambda: tuning.Budget(seconds=float("inf")), "time_budget must be a number of seconds"),
])
def test_bad_solver_options_are_refused_at_construction(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_minimise_refuses_what_is_not_a_solver_or_a_budget():
    space = tuning.param_space(("Lambda", "lam"))
    problem = tuning.HostProblem(lambda U: np.zeros(len(U)), space, [10.0, 20.0])
    with pytest.raises(ValueError, match="solver must be a tuning solver object"):
        tuning.minimise(problem, "cmaes", budget=tuning.Budget(1))
    with pytest.raises(ValueError, match="budget must be a tuning.Budget"):
        tuning.minimise(problem, tuning.CMAES(), budget=5)
    with pytest.raises(ValueError, match="progress must be True, False or a progress meter"):
        tuning.minimise(problem, tuning.CMAES(), budget=tuning.Budget(1), progress="yes")


def test_a_non_terminal_log_gets_a_line_every_few_seconds_not_a_redraw_per_step(capsys):
    import io

    from tuning.solvers import AutoProgress

    space = tuning.param_space(("Lambda", "lam"))
    problem = tuning.HostProblem(lambda U: np.sum(np.asarray(U) ** 2, axis=1), space,
                                 [10.0, 20.0])
    log = io.StringIO()  # not a terminal
    tuning.minimise(problem, tuning.CMAES(popsize=4), budget=tuning.Budget(50),
                    progress=AutoProgress(every=3600, file=log))
    lines = log.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tune cmaes: step 50/50")


def test_a_least_squares_problem_runs_through_the_driver_and_stops_by_its_rules():
    """Residuals without an objective (identification's fit): the LM solver's rtol stop ends
    the run before the budget (``converged``), the meter carries the problem's label, and the
    other solvers refuse it."""
    import io

    from tuning.solvers import LineProgress

    target = jnp.array([1.0, -2.0, 0.5])
    residuals = lambda u: jnp.concatenate([u - target, 0.1 * u[:1] * u[1:2]])
    problem = tuning.LeastSquaresProblem(residuals, np.zeros(3), label="fit",
                                         values=lambda u: {"a": float(u[0])})
    log = io.StringIO()
    lm = tuning.LevenbergMarquardt(rtol=1e-8, max_refused=10)
    out = tuning.minimise(problem, lm, budget=tuning.Budget(200),
                          progress=LineProgress(every=3600, file=log))
    assert out.stats["converged"] and out.stats["steps"] < 200
    assert out.loss < 1e-2 * out.initial_loss and set(out.values) == {"a"}
    assert log.getvalue().startswith("fit: step ")
    capped = tuning.minimise(problem, lm, budget=tuning.Budget(1), progress=False)
    assert not capped.stats["converged"] and capped.stats["steps"] == 1
    # without rtol only the trust region stops it: more steps for the same problem
    plain = tuning.minimise(problem, tuning.LevenbergMarquardt(), budget=tuning.Budget(200),
                            progress=False)
    assert plain.stats["steps"] > out.stats["steps"]
    with pytest.raises(ValueError, match="solved by tuning.LevenbergMarquardt only"):
        tuning.minimise(problem, tuning.CMAES(), budget=tuning.Budget(1), progress=False)


def test_a_checkpointed_objective_has_its_own_compiled_functions(objective):
    """``with_checkpoint`` derives an objective with other loops: it must not reuse the first
    one's jit cache (which would run the first one's loops)."""
    original = dataclasses.replace(objective, shared={"evaluate": object()})  # as if compiled
    derived = tuning.with_checkpoint(original, 10)
    assert derived.shared == {} and derived.shared is not original.shared
    assert derived.tasks[0].scenarios.loop.checkpoint == 10
    assert original.tasks[0].scenarios.loop.checkpoint != 10
