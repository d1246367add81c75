"""The link going away at the worst moment (issue 23, item 5): between the port's open and the
handshake, `termios.error` (not an OSError) escaped `fpic rig set` as a traceback."""

from __future__ import annotations

import pytest

from fpic_jax import cli as core_cli
from hardware import client as rig_client
from hardware.client import RigClient, RigError
from hardware.emulator import RigEmulator


@pytest.fixture
def vanishing(tmp_path, monkeypatch):
    """A rig that disappears right after the client opened its port (before the handshake)."""
    emu = RigEmulator(str(tmp_path / "e.bin"))
    port = emu.start()
    real_open = rig_client.open_port

    def open_then_vanish(*args, **kw):
        link = real_open(*args, **kw)
        emu.close()  # the pty's other end goes: tcflush/tcdrain now raise termios.error
        return link

    monkeypatch.setattr(rig_client, "open_port", open_then_vanish)
    yield port
    emu.close()


def test_handshake_on_a_vanished_rig_is_a_rig_error(vanishing):
    with pytest.raises(RigError, match="link to .* lost"):
        RigClient(vanishing, timeout=0.2, retries=0)


@pytest.mark.parametrize("argv", [["set", "Lambda=30"], ["get"], ["info"]])
def test_cli_on_a_vanished_rig_exits_1_with_one_line(vanishing, capsys, argv):
    code = core_cli.main(["rig", *argv, "--port", vanishing, "--timeout", "0.2",
                          "--retries", "0"])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err
    assert err.count("\n") == 1 and "fpic rig: error: link to" in err
