"""Helpers shared by the rig tests (tests/test_hardware_rig.py, tests/test_firmware_in_loop.py,
tests/test_firmware_qemu_rig.py)."""

import fpic_jax as fj
from fpic_jax import cli as core_cli
from fpic_jax import make_gains_record, save_gains
from hardware.telemetry import read_csv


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


#: The gains every export → run round trip exports.
ROUND_TRIP_GAINS = {"Lambda": 30.0, "lam": 80.0, "H": 200.0}


def export_and_run(port: str, tmp_path, capsys, duration: float = 1.0) -> dict:
    """``fpic rig export`` of :data:`ROUND_TRIP_GAINS` to ``port``, then ``fpic rig run`` of the
    trajectory for ``duration`` s; checks both succeed and returns the telemetry CSV's columns."""
    gains = write_gains(tmp_path / "gains.json", **ROUND_TRIP_GAINS)
    assert core_cli.main(["rig", "export", gains, "--port", port]) == 0
    assert "read back and verified, saved" in capsys.readouterr().out
    csv = tmp_path / "run.csv"
    argv = ["--experiment", "trajectory", "--duration", str(duration), "--csv", str(csv),
            "--no-progress"]
    assert core_cli.main(["rig", "run", "--port", port, *argv]) == 0
    assert "experiment ended: OK" in capsys.readouterr().out
    return read_csv(str(csv))
