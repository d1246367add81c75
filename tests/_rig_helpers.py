"""Helpers shared by the rig tests (tests/test_hardware_rig.py, tests/test_firmware_in_loop.py)."""

import fpic_jax as fj
from tuning.gains_schema import make_gains_record, save_gains


def write_gains(path, **changes) -> str:
    """An fpic-gains/1 file at ``path`` (WSPD + rotation, 4 ms, trajectory): MOTOR_CONTROL with
    ``changes``; returns the path as a string."""
    params = fj.MOTOR_CONTROL._replace(**changes)
    record = make_gains_record(
        controller="wspd",
        deformation="rotation",
        plant="dc-motor",
        dt=0.004,
        params=params,
        tuned=sorted(changes),
        scenario={"experiments": ["trajectory"], "T": {"trajectory": 45.0}, "window": [10, 45]},
        objective={
            "name": "mu_e",
            "terms": ["mu_e"],
            "weights": {"mu_e": 1.0},
            "aggregation": "mean",
        },
        metrics_before={"trajectory": {"mu_e": None}},
        metrics_after={"trajectory": {"mu_e": None}},
        method="manual",
        loads=["none"],
        git_commit_sha=None,
    )
    save_gains(str(path), record)
    return str(path)
