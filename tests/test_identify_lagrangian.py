"""A user's LagrangianPlant identified from Python (the README's example, run as written)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
import tuning


@pytest.mark.slow
def test_pendulum_from_python():
    # a damped pendulum M(q)·q̈ + h(q, q̇) = Q: M = m·l², h = m·g·l·sin q + c·q̇
    pendulum = fj.LagrangianPlant(
        n=1,
        mass_matrix=lambda P, q: jnp.reshape(P["m"] * P["l"] ** 2, (1, 1)),
        bias=lambda P, q, qd: P["m"] * P["g"] * P["l"] * jnp.sin(q) + P["c"] * qd,
        name="pendulum",
    )
    start = {"m": 1.0, "l": 0.5, "c": 0.05, "g": 9.81}
    spec = tuning.PlantSpec(pendulum, start, name="pendulum", default_fit=("m", "l", "c"),
                            held={"g": "gravity (known)"})
    dt = 1e-3
    t = np.arange(3000) * dt
    torque = 2.0 * np.sin(2 * np.pi * (0.5 * t + 0.5 * t * t))  # a chirp [N·m]
    truth = {"m": 1.3, "l": 0.45, "c": 0.08, "g": 9.81}
    log = tuning.simulate_log(spec, torque, dt, params=truth, resolution=0, noise_sigma=1e-5)
    result = tuning.identify([log], spec, noise=1e-5, segment=1.0)
    for name in ("m", "l", "c"):
        assert result.values[name] == pytest.approx(truth[name], rel=0.01)
        assert abs(result.values[name] - truth[name]) <= 3 * result.std_errors[name]
    assert result.held["g"] == "gravity (known)"
    assert result.model_record()["plant"] == "pendulum"
