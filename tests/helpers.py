"""What several test modules share (tests/ is a package: ``from tests.helpers import ...``):
the rig's gains files and export → run round trip, a stop request for the interrupt and resume
tests, and the protocol's golden frames and wrong payload lengths. The firmware's host-library
ABIs are in tests/helpers_firmware.py."""

import dataclasses
import struct

import jax.numpy as jnp

import fpic_jax as fj
from fpic_jax import cli as core_cli
from fpic_jax import make_gains_record, save_gains
from hardware.frames import Frame, FrameType
from hardware.telemetry import read_csv
from tuning._checkpoint import StopFlag

T = FrameType

# -- the rig: a gains file, export → run (test_hardware_rig, test_firmware_in_loop, *_qemu_rig) ----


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


# -- a stop request (test_interrupt, test_resume) --------------------------------------------------


class StopAfter(StopFlag):
    """A stop request that arrives at the loops' (n+1)-th budget check (as a Ctrl-C would)."""

    def __init__(self, n):
        self.n = n
        super().__init__()

    @property
    def requested(self):
        self.n -= 1
        return self.n < 0

    @requested.setter
    def requested(self, value):
        pass


# -- the protocol (test_hardware_protocol, test_firmware_protocol, test_firmware_app) --------------

# Golden frames of protocol 2 (the framing is unchanged in 3: these carry version 2): bytes on
# the wire, written out by hand-checked construction (the CRC by its definition:
# tests/test_hardware_protocol.py's _crc_bitwise).
GOLDEN = [
    # GET, seq 5: body 02 05 00 04, CRC 0xC2DC (LE DC C2) -> COBS 03 02 05 | 04 04 DC C2 | 00
    (Frame(5, T.GET, version=2), "0302050404dcc200"),
    # SET Lambda (index 4) = 30.0, seq 0x1234
    (
        Frame(0x1234, T.SET, struct.pack("<Bd", 4, 30.0), version=2),
        "0602341202040101010101053e405b2f00",
    ),
    # SET H (index 3) = 0.0, seq 7: zeros everywhere in the payload
    (
        Frame(7, T.SET, struct.pack("<Bd", 3, 0.0), version=2),
        "03020703020301010101010101034f5900",
    ),
    # ERROR BAD_PARAM to a SET of H, seq 0x1234
    (
        Frame(0x1234, T.ERROR, bytes([4, 2, 3]) + b"H must be in [1, 350] steps, got 400",
              version=2),
        "2e0234122104020348206d75737420626520696e205b312c203335305d2073746570732c20676f7420"
        "3430302da400",
    ),
    # ACK of COMMIT with a table hash, seq 9
    (
        Frame(9, T.ACK, bytes([3]) + bytes.fromhex("f94bd37bb1fe17ff"), version=2),
        "0302090d2003f94bd37bb1fe17ff164c00",
    ),
    # START trajectory, 45 s, decimation 10, seq 2
    (
        Frame(2, T.START, struct.pack("<BfH", 0, 45.0, 10), version=2),
        "030202020801010434420a03f2ce00",
    ),
    # COMMIT of session 1 with 2 staged values, seq 12: body 02 0C 00 03 01 00 02 00
    (Frame(12, T.COMMIT, struct.pack("<HH", 1, 2), version=2), "03020c030301020203f71200"),
    # ACK of START with run token 7, seq 3; the HEARTBEAT carrying it, seq 4
    (Frame(3, T.ACK, bytes([8]) + struct.pack("<H", 7), version=2), "0302030420080703b55800"),
    (Frame(4, T.HEARTBEAT, struct.pack("<H", 7), version=2), "0302040311070392e100"),
]


#: Every request's payload length (PROTOCOL.md), HEARTBEAT's included (it gets no reply).
PAYLOAD_SIZES = {
    T.HELLO: 0,
    T.SET: 9,
    T.COMMIT: 4,
    T.GET: 0,
    T.SAVE: 0,
    T.LOAD: 0,
    T.HASH: 0,
    T.START: 7,
    T.STOP: 0,
    T.ESTOP: 0,
    T.RESET: 0,
}


def bad_payloads():
    """(type, wrong payload, expected message) for every request: one byte more, one less."""
    for t, n in PAYLOAD_SIZES.items():
        for m in sorted({n + 1, n - 1} - {-1}):
            yield t, bytes(m), f"{T(t).name} payload must be {n} bytes, got {m}"


# -- the DC motor before the bench's effects (test_rig_effects, bench/bench_rig_effects.py) ----


@dataclasses.dataclass(frozen=True)
class TodaysMotor:
    """The DC motor as it was before issue 24's effects (a verbatim copy of its ``accel``): the
    reference that "effects off" must equal bit for bit, and the speed baseline."""

    n: int = 1
    name: str = "dc-motor"

    def accel(self, P, q, qd, u):
        u = jnp.clip(u, -P.u_max, P.u_max)
        torque = (P.tau_s * (u / P.u_max - qd / P.omega0) - P.b * qd
                  - P.tau_c * jnp.tanh(qd / P.v_s) - fj.spring_torque(P, q))
        return torque / (P.J + P.theta_w)

    def inverse(self, P, q, qd, qdd):
        return fj.dc_motor.inverse(P, q, qd, qdd)

    def saturated(self, P, u):
        return jnp.any(jnp.abs(u) > P.u_max)
