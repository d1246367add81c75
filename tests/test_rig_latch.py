"""The ESTOP latch (issue 23, item 6; protocol 4): an ESTOP that arrived while no run was active
(a `fpic rig run` still starting up, 5-10 s on a loaded machine) was forgotten and the run then
started the motor. Now every ESTOP latches as an industrial e-stop does: START is refused
(ERROR ESTOPPED) until an explicit RESET (`fpic rig reset`), and HELLO shows the latch. (The
same against app.hpp byte for byte: tests/test_firmware_app.py.)"""

from __future__ import annotations

import warnings

import pytest

from fpic_jax import cli as core_cli
from hardware import frames, messages
from hardware.client import RigClient, RigRefused, send_estop
from hardware.emulator import emulated_rig
from hardware.messages import ErrorCode


@pytest.fixture
def emu(tmp_path):
    with emulated_rig(str(tmp_path / "e.bin"), fresh=True) as rig:
        yield rig.emulator
    assert rig.emulator.error is None


def _client(emu) -> RigClient:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return RigClient(emu.path, timeout=2.0)


def test_protocol_version_bumped():
    assert frames.PROTOCOL_VERSION == 4 and messages.HELLO.size == 20
    assert frames.FrameType.RESET == 0x0E and messages.PAYLOAD_SIZES[frames.FrameType.RESET] == 0


def test_an_estop_before_start_is_not_forgotten(emu):
    """The issue's race: the run client has its session, an ESTOP from another shell comes
    before its START: the START is refused, the motor never starts."""
    with _client(emu) as c:
        assert c.hello.estop == 0
        send_estop(emu.path)  # from another shell, while c holds the port
        with pytest.raises(RigRefused, match=r"START \(ESTOPPED\): emergency stop latched") as e:
            c.start("setpoints", 1.0, 10)
        assert e.value.code == ErrorCode.ESTOPPED
        assert emu.experiment is None and emu.ended == []
    with _client(emu) as c:  # a new session sees the latch; RESET clears it
        assert c.hello.estop == 1
        assert c.reset() is True and c.reset() is False
    with _client(emu) as c:
        assert c.hello.estop == 0


def test_cli_reset_info_and_a_refused_run(emu, tmp_path, capsys):
    assert core_cli.main(["rig", "estop", "--port", emu.path]) == 0
    assert "refuses START until fpic rig reset" in capsys.readouterr().out
    assert core_cli.main(["rig", "info", "--port", emu.path]) == 0
    assert "estop      LATCHED" in capsys.readouterr().out
    code = core_cli.main(["rig", "run", "--port", emu.path, "--experiment", "setpoints",
                          "--duration", "1", "--csv", str(tmp_path / "run.csv"),
                          "--no-progress"])
    err = capsys.readouterr().err
    assert code == 1 and "ESTOPPED" in err and "fpic rig reset" in err
    assert "Traceback" not in err and err.count("\n") == 1
    assert not (tmp_path / "run.csv").exists() and emu.ended == []
    assert core_cli.main(["rig", "reset", "--port", emu.path]) == 0
    assert "cleared (it was set)" in capsys.readouterr().out
    assert core_cli.main(["rig", "info", "--port", emu.path]) == 0
    assert "estop      clear" in capsys.readouterr().out
