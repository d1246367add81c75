"""Batches on CPU: sharded over host devices == unsharded bit for bit, only the varying leaves
vmapped (== the full vmap), per-run constants (the sensing's filter coefficients) computed once,
outside the scan."""

import dataclasses
import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.extend
import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj

_SHARDED = textwrap.dedent(
    """
    import json
    import jax
    import numpy as np
    import fpic_jax as fj

    loop, params = fj.motor_scenario("wspd", "rotation", load="1", T=0.08)
    items = [fj.with_overrides(params, Lambda=20.0 + 3 * b, p=1.0 + 0.4 * b, f_c=40.0 + 5 * b)
             for b in range(5)]  # 5 sets on 2 devices: padded to 6
    stacked = fj.stack_params(items)
    one = fj.simulate_batch(loop, stacked, devices=jax.devices()[:1])
    two = fj.simulate_batch(loop, stacked)
    noisy, nparams = fj.puma_scenario("wspd", "rotation", T=0.05, noise_sigma=1e-4)
    nstack = fj.stack_params([fj.with_overrides(nparams, Lambda=10.0 + b) for b in range(3)])
    keys = jax.random.split(jax.random.key(0), 3)
    n1 = fj.simulate_batch(noisy, nstack, keys, devices=jax.devices()[:1])
    n2 = fj.simulate_batch(noisy, nstack, keys)
    same = lambda a, b: all(
        np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))
    print(json.dumps({
        "devices": len(jax.devices()),
        "shards": len(two.trajectory.e.sharding.device_set) if hasattr(two.trajectory.e,
                                                                       "sharding") else 0,
        "shape": list(np.shape(two.trajectory.e)),
        "same": same(one, two), "same_noisy": same(n1, n2),
        "ok": int(np.sum(np.asarray(one.status) & int(fj.ERROR_MASK) == 0)),
    }))
    """
)


def _run(script, **env):
    full = {**os.environ, **env}
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=full, timeout=300
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_sharded_batch_equals_unsharded_bit_for_bit_on_two_host_devices():
    flags = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    r = _run(_SHARDED, XLA_FLAGS=flags)
    assert r["devices"] == 2 and r["shape"][0] == 5
    assert r["same"] and r["same_noisy"]
    assert r["ok"] == 5


@pytest.mark.slow
def test_host_devices_from_the_environment_variable():
    script = "import jax, fpic_jax; print(len(jax.devices()))"
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
        env={**os.environ, fj.HOST_DEVICES_ENV: "3"},
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "3"


def test_use_host_devices_after_jax_started():
    n = len(jax.devices("cpu"))  # JAX has started in this process
    assert fj.use_host_devices(n) == n  # the count in force: a no-op
    with pytest.raises(RuntimeError, match=r"already started with .* before any JAX"):
        fj.use_host_devices(n + 1)
    for bad in (0, -2, 1.5, "two", True):
        with pytest.raises(ValueError, match="host devices must be an integer ≥ 1"):
            fj.use_host_devices(bad)


@pytest.mark.slow
def test_only_the_varying_leaves_are_vmapped_and_equal_the_full_vmap():
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.05)
    items = [fj.with_overrides(params, Lambda=9.0 + b, p=1.5 + 0.5 * b) for b in range(3)]
    stacked = fj.stack_params(items)
    shared, axes = fj.split_varying(stacked)
    varying = {k for k, a in axes.control._asdict().items() if a == 0}
    assert varying == {"Lambda", "p"}
    assert axes.plant.m2 is None and np.shape(shared.control.lam) == ()
    assert all(a is None for a in jax.tree_util.tree_leaves(axes.reference, is_leaf=lambda x:
                                                            x is None))
    full = jax.jit(jax.vmap(lambda p: fj.rollout(loop, p)))(stacked)
    out = fj.simulate_batch(loop, stacked)  # control kept batched, the rest split
    np.testing.assert_allclose(out.trajectory.e, full.trajectory.e, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out.status, full.status)


def test_map_batch_refuses_bad_axes_and_sizes():
    f = lambda t: t["a"] * t["b"]
    tree = {"a": np.ones(3), "b": np.ones(4)}
    with pytest.raises(ValueError, match="share one leading size"):
        fj.map_batch(f, tree)
    with pytest.raises(ValueError, match="0 or None per leaf"):
        fj.map_batch(f, tree, {"a": 0, "b": 1})
    with pytest.raises(ValueError, match="chunk must be an integer"):
        fj.map_batch(f, tree, chunk=-1)
    tree = {"a": np.arange(5.0), "b": np.float64(2.0)}
    for chunk in (0, 2):  # lax.map over chunks of 2 (the last one padded by lax.map)
        out = fj.map_batch(f, tree, {"a": 0, "b": None}, chunk=chunk)
        np.testing.assert_array_equal(out, [0.0, 2.0, 4.0, 6.0, 8.0])


def _primitives_in_scans(jaxpr, inside=False, found=None):
    """{primitive name: whether it occurs inside a scan body}, recursively."""
    found = {} if found is None else found
    for eqn in jaxpr.eqns:
        found[eqn.primitive.name] = found.get(eqn.primitive.name, False) or inside
        for sub in jax.extend.core.jaxprs_in_params(eqn.params):
            _primitives_in_scans(sub, inside or eqn.primitive.name == "scan", found)
    return found


def test_sensing_constants_are_computed_once_per_run_outside_the_scan():
    loop, params = fj.motor_scenario("wspd", "rotation", load="1", T=0.02)
    jaxpr = jax.make_jaxpr(lambda p: fj.rollout(loop, p).trajectory.e)(params).jaxpr
    prims = _primitives_in_scans(jaxpr)
    assert prims.get("tan") is False  # the IIR's tan(π f_c δt): once, before the scan
    assert prims.get("log", False) is False  # the forgetting weights' log(ε + ℓ) too


@dataclasses.dataclass(frozen=True)
class CheckedNoisy(fj.NoisySensing):
    """The Eq. 35 sensing, recording its prepare calls and whether measure got the constants."""

    name: str = "checked-noisy"

    def prepare(self, params, dt):
        COUNT.append("prepare")
        return super().prepare(params, dt)

    def measure(self, params, state, plant_state, noise, first, dt, aux=None):
        COUNT.append("measure" if aux is not None else "measure without aux")
        return super().measure(params, state, plant_state, noise, first, dt, aux)


@pytest.mark.slow
def test_noisy_sensing_prepares_once_and_equals_the_unprepared_filter():
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.05, noise_sigma=1e-4)
    key = jax.random.key(1)
    COUNT.clear()
    checked = fj.rollout(loop.replace(sensing=CheckedNoisy()), params, key).trajectory
    assert COUNT == ["prepare", "measure"]  # traced once: prepare outside, measure in the scan
    plain = fj.rollout(loop, params, key).trajectory
    np.testing.assert_array_equal(checked.e, plain.e)


COUNT = []


@dataclasses.dataclass(frozen=True)
class ScaledSensing:
    """A user's sensing with per-run constants: reads ``q·(1 + sigma)``."""

    name: str = "scaled"
    needs_noise: bool = False

    def init(self, params, n, dtype):
        return ()

    def prepare(self, params, dt):
        COUNT.append(1)
        return 1.0 + params.sigma

    def measure(self, params, state, plant_state, noise, first, dt, aux):
        return state, fj.Measurement(plant_state.q * aux, plant_state.qd, plant_state.qdd)


@pytest.mark.slow
def test_a_users_sensing_prepare_runs_once_and_reaches_measure():
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.05)
    loop = loop.replace(sensing=ScaledSensing())
    COUNT.clear()
    out = fj.rollout(loop, fj.with_overrides(params, sigma=0.01))
    assert len(COUNT) == 1
    tr = out.trajectory
    np.testing.assert_allclose(tr.q_nom - tr.e_meas, 1.01 * tr.q, rtol=1e-12, atol=1e-15)
    # a hand-written step loop without the prepared constants still measures the same
    xs = fj.step_inputs(loop, fj.with_overrides(params, sigma=0.01))
    p = fj.with_overrides(params, sigma=0.01)
    aux = loop.block.prepare(p.control, loop.dt, loop.h_max)
    _, rec = jax.lax.scan(lambda c, x: fj.step(loop, p, aux, c, x), fj.initial_state(loop, p), xs)
    np.testing.assert_allclose(fj.unpack_records(rec, xs, 3).e_meas, tr.e_meas, atol=1e-15)
    assert jnp.isfinite(tr.e).all()
