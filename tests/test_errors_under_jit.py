"""``SimulationError`` keeps its type under ``fj.jit``, ``jax.grad``, ``jax.vmap`` and
``fj.simulation_errors()``; other errors pass unchanged; no retrace; the plain-jit warning."""

import traceback
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
from fpic_jax import _jit

T = 0.2  # WS without deformation diverges at step 11 (Λ = 12) or 12 (Λ = 5)


@pytest.fixture(scope="module")
def diverging():
    """``(loop, params, eager error)`` of the diverging WS case."""
    loop, params = fj.puma_scenario("ws", "none", T=T)
    with pytest.raises(fj.SimulationError) as info:
        fj.simulate(loop, params)
    assert info.value.status & fj.Status.DIVERGED and info.value.step > 0
    return loop, params, info.value


@pytest.fixture(scope="module")
def stable():
    return fj.puma_scenario("ws", "rotation", T=T)


def _e(loop):
    return lambda p: fj.simulate(loop, p).trajectory.e


def _loss(loop):
    return lambda p: jnp.nansum(fj.simulate(loop, p).trajectory.e ** 2)


def _assert_same(error, expected):
    assert type(error) is fj.SimulationError
    assert (error.status, error.step, str(error)) == (expected.status, expected.step, str(expected))


def test_fj_jit_raises_the_eager_error_with_a_short_traceback(diverging):
    loop, params, expected = diverging
    with pytest.raises(fj.SimulationError) as info:
        fj.jit(_e(loop))(params)
    _assert_same(info.value, expected)
    assert info.value.__suppress_context__ and info.value.__cause__ is None
    assert len(traceback.extract_tb(info.value.__traceback__)) <= 3


@pytest.mark.slow
def test_fj_jit_of_grad_raises(diverging):
    loop, params, expected = diverging
    with pytest.raises(fj.SimulationError) as info:
        fj.jit(jax.grad(_loss(loop)))(params)
    _assert_same(info.value, expected)


@pytest.mark.slow
def test_vmap_in_fj_jit_raises_the_first_failing_elements_error(diverging):
    loop, params, _ = diverging
    first = fj.with_overrides(params, Lambda=5.0)  # fails one step later than Λ = 12
    with pytest.raises(fj.SimulationError) as expected:
        fj.simulate(loop, first)
    assert expected.value.step == 12
    batch = fj.stack_params([first, params])
    batched = jax.vmap(lambda p: fj.simulate(loop, p, check=False).trajectory.e)
    for run in (fj.jit(batched), batched):  # staged, then eager (the callback runs in simulate)
        with pytest.raises(fj.SimulationError) as info:
            run(batch)
        _assert_same(info.value, expected.value)


@pytest.mark.slow
def test_plain_grad_without_jit_raises(diverging):
    loop, params, expected = diverging
    with pytest.raises(fj.SimulationError) as info:
        jax.grad(_loss(loop))(params)
    _assert_same(info.value, expected)


@pytest.mark.filterwarnings("ignore::fpic_jax.ThrowUnderJitWarning")
def test_simulation_errors_translates_plain_jit(diverging):
    loop, params, expected = diverging
    plain = jax.jit(_e(loop))
    with pytest.raises(jax.errors.JaxRuntimeError):  # left alone, a plain jit does this
        plain(params)
    stale = _jit._pending[-1][1]  # recorded, never collected
    with pytest.raises(fj.SimulationError) as info, fj.simulation_errors():
        plain(params)
    _assert_same(info.value, expected)
    assert info.value is not stale and _jit._pending[-1][1] is stale  # this call's own error


@pytest.mark.slow
def test_stable_run_under_fj_jit_matches_and_never_retraces(stable):
    loop, params = stable
    traces = []

    @fj.jit(static_argnums=0)
    def run(loop, p):
        traces.append(1)
        return fj.simulate(loop, p)

    out = run(loop, params)
    ref = fj.simulate(loop, params)
    assert int(out.status) == int(ref.status) == 0
    np.testing.assert_allclose(out.trajectory.Q, ref.trajectory.Q, rtol=1e-9)
    other = run(loop, fj.with_overrides(params, Lambda=8.0))
    assert len(traces) == 1 and not np.allclose(other.trajectory.e, out.trajectory.e)


def test_static_argnames_and_decorator_without_arguments():
    scale = fj.jit(lambda x, n: x * n, static_argnames="n")
    assert float(scale(2.0, n=3)) == 6.0
    assert float(fj.jit(jnp.sin)(0.0)) == 0.0


def test_other_errors_keep_their_type():
    with pytest.raises(TypeError):
        fj.jit(lambda x: x + "not a number")(1.0)

    def host_bug(x):
        raise ZeroDivisionError("a bug in a callback")

    def f(x):
        jax.debug.callback(host_bug, x)
        return x

    with pytest.raises(jax.errors.JaxRuntimeError, match="ZeroDivisionError"):
        fj.jit(f)(1.0)


def test_warns_once_under_plain_jit_and_never_under_the_wrappers(monkeypatch, stable):
    loop, params = stable
    monkeypatch.setattr(_jit, "_warned", False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with fj.simulation_errors():
            jax.jit(_e(loop)).trace(params)
        fj.jit(_e(loop))  # wrapping traces nothing
        assert not caught
        jax.jit(_e(loop)).trace(params)
        jax.jit(_loss(loop)).trace(params)
    assert [w.category for w in caught] == [fj.ThrowUnderJitWarning]
    assert "fpic_jax.jit" in str(caught[0].message) and caught[0].filename == __file__
