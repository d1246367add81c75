"""Who lagged (issue 23, item 7): a run client exited 9-11 s after an ESTOP, its telemetry
showing seconds of motion after the ESTOP was sent, and nothing told whether the rig or the
client lagged. Now the emulator keeps an event log stamped with rig time (requests, START/END,
ESTOP, the watchdog, a line per second of a run with its own lag and the bytes queued for the
host), and `fpic rig run` measures how far behind the rig it read the telemetry (a warning
past LAG_WARNING_S)."""

from __future__ import annotations

import io
import shutil
import time

import pytest

from fpic_jax import cli as core_cli
from hardware import cli as rig_cli
from hardware import frames
from hardware import telemetry as rig_telemetry
from hardware.client import Lag
from hardware.emulator import RigEmulator, emulated_rig
from hardware.frames import FrameType as T


def _events(text: str) -> list[tuple[float, str, dict]]:
    out = []
    for line in text.splitlines():
        stamp, name, *fields = line.split(" ")
        out.append((float(stamp), name, dict(f.split("=", 1) for f in fields)))
    return out


def test_the_event_log_has_rig_time_requests_estop_and_the_latch(tmp_path):
    log = io.StringIO()
    emu = RigEmulator(str(tmp_path / "e.bin"), log=log)
    try:
        for seq, (t, payload) in enumerate([(T.HELLO, b""), (T.GET, b""), (T.SET, b"\x04"),
                                            (T.ESTOP, b""), (T.START, b"\x01" + bytes(6)),
                                            (T.RESET, b"")], 1):
            for f in emu.reader.feed(b"\x00" + frames.make(seq, t, payload)):
                emu.handle(f)
        for f in emu.reader.feed(b"\x00" + frames.make(6, T.RESET)):  # a retry
            emu.handle(f)
    finally:
        emu.close()
    ev = _events(log.getvalue())
    stamps = [s for s, _, _ in ev]
    assert stamps == sorted(stamps) and 0 <= stamps[0] < 60
    names = [(n, f.get("type"), f.get("reply"), f.get("code")) for _, n, f in ev]
    assert names == [
        ("REQUEST", "HELLO", "HELLO", None),
        ("REQUEST", "GET", "ACK", None),
        ("REQUEST", "SET", "ERROR", "BAD_PAYLOAD"),
        ("ESTOP", None, None, None),
        ("REQUEST", "ESTOP", "ACK", None),
        ("REQUEST", "START", "ERROR", "ESTOPPED"),
        ("REQUEST", "RESET", "ACK", None),
        ("REQUEST", "RESET", "(repeat)", None),
    ]
    assert ev[3][2] == {"seq": "4", "running": "no", "latched": "no"}


def test_lag_meter():
    now = [10.0]
    lag = Lag(clock=lambda: now[0])
    now[0] = 10.5
    assert lag.see(0.4) == pytest.approx(0.1)
    now[0] = 13.0
    assert lag.see(1.0) == pytest.approx(2.0)
    now[0] = 13.1
    assert lag.see(3.1) == 0.0  # ahead (virtual time, a chunk sent early): not behind
    assert (lag.max, lag.at, lag.last) == (pytest.approx(2.0), 1.0, 0.0)
    assert str(lag) == "up to 2.00 s behind the rig (at t = 1.0 s), 0.00 s at the END"


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("g++") is None, reason="no host g++ (firmware controller)")
def test_a_stalled_host_is_measured_warned_and_told_apart_from_the_rig(tmp_path, monkeypatch,
                                                                        capsys):
    """A realtime rig (the firmware controller: no JAX compile) and a host that stalls 1.2 s
    while an ESTOP arrives: the rig's log shows the ESTOP and the END at once, with the bytes
    it still had queued for the host; `fpic rig run` reports the lag and warns."""
    log = io.StringIO()
    real = rig_telemetry.write_csv_stream

    def stalled(samples, *args, **kw):
        def slow():
            for s in samples:
                if s.step == 0:
                    from hardware.client import send_estop

                    time.sleep(0.3)
                    send_estop(rig.port, repeat=1)  # from another shell, while we stall
                    time.sleep(0.9)
                yield s

        return real(slow(), *args, **kw)

    monkeypatch.setattr(rig_telemetry, "write_csv_stream", stalled)
    with emulated_rig(str(tmp_path / "e.bin"), realtime=True, controller="firmware",
                      log=log) as rig:
        code = core_cli.main(["rig", "run", "--port", rig.port, "--experiment", "setpoints",
                              "--duration", "5", "--csv", str(tmp_path / "run.csv"),
                              "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 1  # ended by the ESTOP
    assert "telemetry read up to 1." in out and "behind the rig" in out
    assert "warning: this host read the telemetry up to 1." in err
    ev = _events(log.getvalue())
    start = next(s for s, n, _ in ev if n == "START")
    estop = next(s for s, n, _ in ev if n == "ESTOP")
    end_stamp, _, end = next(e for e in ev if e[1] == "END")
    assert end["reason"] == "ESTOP" and end_stamp - estop < 0.05  # the rig stopped at once
    assert abs(float(end["rig_behind"])) < 0.5  # the rig kept its own time
    assert int(end["queued"]) > 0  # samples the host had not read yet: the host lagged
    assert 0.2 < estop - start < 1.0
    assert rig_cli.LAG_WARNING_S == 0.5
