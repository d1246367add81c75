"""Part contracts: every built-in part satisfies its Protocol, a user's own part is validated
like a built-in one, and a part that lacks a member is refused by name."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj

PARTS = {
    fj.Plant: [fj.puma3, fj.dc_motor],
    fj.Block: list(fj.BLOCKS.values()),
    fj.Deformation: list(fj.DEFORMATIONS.values()),
    fj.Model: [fj.InverseDynamics(fj.puma3), fj.Affine(), fj.Identity()],
    fj.Sensing: list(fj.SENSING.values()),
    fj.Reference: [
        fj.GrowingSinusoid(),
        fj.Cosine(),
        fj.Setpoints(),
        fj.CustomReference(1, lambda P, t: jnp.zeros(1) * t),
    ],
}


def _part_id(x) -> str:
    """A test id that is the same in every process (a part's repr holds function addresses)."""
    return x.__name__ if isinstance(x, type) else f"{type(x).__name__}:{getattr(x, 'name', '')}"


@pytest.mark.parametrize(
    "contract,part", [(c, p) for c, parts in PARTS.items() for p in parts], ids=_part_id
)
def test_every_builtin_part_satisfies_its_protocol(contract, part):
    assert isinstance(part, contract)


def test_scenario_loops_are_built_from_contract_parts():
    for loop, _ in (fj.puma_scenario(), fj.motor_scenario()):
        for role, contract in [("plant", fj.Plant), ("sensing", fj.Sensing)]:
            assert isinstance(getattr(loop, role), contract)


@pytest.mark.parametrize("deformation", list(fj.DEFORMATIONS.values()), ids=repr)
def test_deformation_step_is_a_named_result(deformation):
    control = fj.PUMA_CONTROL
    state = deformation.init(3, jnp.float64)
    A, B = jnp.array([1.0, 2.0, 3.0]), jnp.array([0.5, 1.5, 2.0])
    out = deformation.step(control, state, A, B, False)
    assert isinstance(out, fj.DeformationStep)
    new_state, qdd_def, angle, r_exceeded = out  # still four values
    assert new_state is out.state and qdd_def is out.qdd_def
    assert out.qdd_def.shape == (3,) and np.shape(angle) == () and np.shape(r_exceeded) == ()


SEEN = []  # (method, value) of the user sensing below, in call order


@dataclasses.dataclass(frozen=True)
class BiasedSensing:
    """A user's sensing part: the exact state plus a constant position bias ``sigma`` [rad]
    (borrowing the field), which it refuses above 0.1 rad."""

    name: str = "biased"
    needs_noise: bool = False

    def validate(self, params, loop, batch_dims=0):
        SEEN.append(("validate", float(np.max(params.sigma))))
        if np.any(np.asarray(params.sigma) > 0.1):
            raise ValueError(f"sigma (bias) must be in [0, 0.1] rad; got {params.sigma:g}")

    def init(self, params, n, dtype):
        return ()

    def measure(self, params, state, plant_state, noise, first, dt):
        SEEN.append(("measure", None))
        q = plant_state.q + params.sigma
        return state, fj.Measurement(q, plant_state.qd, plant_state.qdd)


@dataclasses.dataclass(frozen=True)
class SubclassedSensing(BiasedSensing, fj.Sensing):
    """The same, declaring the contract by subclassing the Protocol."""

    name: str = "subclassed"


@pytest.mark.parametrize("sensing", [BiasedSensing(), SubclassedSensing()], ids=repr)
def test_user_sensing_part_validates_its_own_parameters(sensing):
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.01)
    loop = loop.replace(sensing=sensing)
    SEEN.clear()
    with pytest.raises(ValueError, match=r"sigma \(bias\) must be in \[0, 0.1\] rad; got 0.5"):
        fj.simulate(loop, fj.with_overrides(params, sigma=0.5))
    assert SEEN == [("validate", 0.5)]  # refused before anything ran
    SEEN.clear()
    out = fj.simulate(loop, fj.with_overrides(params, sigma=0.01))
    assert SEEN[0] == ("validate", 0.01) and ("measure", None) in SEEN
    np.testing.assert_allclose(out.trajectory.e_meas, out.trajectory.e - 0.01, atol=1e-12)


def test_builtin_checks_follow_the_part_not_its_name():
    """A renamed NoisySensing still refuses an unstable Eq. 35 filter (no branching on .name)."""
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.01, noise_sigma=1e-6)
    loop = loop.replace(sensing=dataclasses.replace(loop.sensing, name="my-noisy"))
    with pytest.raises(ValueError, match=r"Lambda_f .* unstable at dt = 0.001"):
        fj.simulate(loop, fj.with_overrides(params, Lambda_f=5000.0), jnp.zeros(2, jnp.uint32))


def test_affine_model_checks_the_shape_of_A_per_batch_element():
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.01)
    loop = loop.replace(model=fj.Affine())
    good = params._replace(model=fj.AffineParams(A=jnp.ones(3), B=jnp.zeros(3)))
    bad = params._replace(model=fj.AffineParams(A=jnp.ones((2, 3)), B=jnp.zeros(3)))
    fj.validate(loop, good)
    with pytest.raises(ValueError, match=r"model.A must be a scalar, \(3,\) or \(3, 3\)"):
        fj.validate(loop, bad)
    fj.validate(loop, fj.stack_params([good, good]), batch_dims=1)
    with pytest.raises(ValueError, match=r"got \(2, 3\)"):
        fj.validate(loop, fj.stack_params([bad, bad]), batch_dims=1)


@dataclasses.dataclass(frozen=True)
class NoMeasure:
    name: str = "no-measure"
    needs_noise: bool = False

    def init(self, params, n, dtype):
        return ()


@dataclasses.dataclass(frozen=True)
class NoSaturated:
    n: int = 3
    name: str = "no-saturated"

    def accel(self, params, q, qd, Q):
        return Q


def test_a_part_lacking_a_member_is_refused_by_name():
    loop, _ = fj.puma_scenario("wspd", "rotation", T=0.01)
    with pytest.raises(
        TypeError,
        match=r"sensing part NoMeasure lacks measure\(params, state, plant_state, noise, "
        r"first, dt\)",
    ):
        loop.replace(sensing=NoMeasure())
    with pytest.raises(TypeError, match=r"plant part NoSaturated lacks saturated\(params, Q\)"):
        dataclasses.replace(loop, plant=NoSaturated())
    with pytest.raises(TypeError, match=r"model part object lacks name: str, force\("):
        fj.ClosedLoop(
            loop.plant,
            loop.block,
            loop.deformation,
            object(),
            loop.sensing,
            loop.reference,
            dt=1e-3,
            n_steps=10,
        )
