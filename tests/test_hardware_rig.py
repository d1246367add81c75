"""The emulated rig through a real pseudo-terminal: handshake, export, storage, experiments,
watchdog, limits, schema refusal. Every emulator runs in a thread and is closed by a fixture;
every read has a timeout. One controller configuration (WSPD + rotation, 4 ms, trajectory)
is used throughout so that the chunk function compiles once."""

import contextlib
import os
import time

import numpy as np
import pytest
import serial

import fpic_jax as fj
from fpic_jax import cli as core_cli
from hardware import frames
from hardware.client import RigClient, RigError, RigRefused, RigTimeout, SchemaMismatch
from hardware.emulator import RigEmulator, emulated_rig
from hardware.messages import Flag
from hardware.params_table import SCHEMA
from hardware.telemetry import metrics_from_csv, read_csv
from tests.helpers import write_gains

TIMEOUT = 2.0


@pytest.fixture
def rig(tmp_path):
    """Factory of running emulators on ``tmp_path/eeprom.bin``; all closed at teardown."""
    made = []
    with contextlib.ExitStack() as stack:

        def start(**kw):
            kw.setdefault("storage", str(tmp_path / "eeprom.bin"))
            made.append(stack.enter_context(emulated_rig(**kw)).emulator)
            return made[-1]

        yield start
    for emu in made:
        assert emu.error is None, emu.error


def _client(emu, **kw):
    return RigClient(emu.path, timeout=TIMEOUT, **kw)


def _fpic(*argv):
    return core_cli.main(["rig", *map(str, argv)])


@pytest.mark.slow
def test_end_to_end(rig, tmp_path, capsys):
    emu = rig()
    # garbage, a truncated and an oversized frame, a wrong CRC, an unknown type: all survived
    with serial.serial_for_url(emu.path, timeout=0.2) as raw:
        bad_crc = bytearray(frames.make(1, frames.FrameType.COMMIT))
        bad_crc[-2] ^= 0x55
        raw.write(
            os.urandom(300)
            + b"\x00"
            + frames.make(2, frames.FrameType.SET)[:5]
            + b"\x00"
            + b"\x07" * 5000
            + b"\x00"
            + bytes(bad_crc)
            + frames.make(3, 0x66)
        )
    defaults = RigClient(emu.path, timeout=TIMEOUT).get()
    assert defaults == {p.name: p.default for p in SCHEMA}

    gains = write_gains(tmp_path / "gains.json", Lambda=30.0, lam=80.0, H=200.0)
    assert _fpic("export", gains, "--port", emu.path, "--dry-run") == 0
    assert "Lambda" in capsys.readouterr().out
    with _client(emu) as c:
        assert c.get() == defaults  # dry run wrote nothing
    assert _fpic("export", gains, "--port", emu.path) == 0
    out = capsys.readouterr().out
    assert "read back and verified, saved" in out and "80" in out
    with _client(emu) as c:
        got = c.get()
        exported_hash = c.table_hash()
    assert (got["Lambda"], got["lam"], got["H"]) == (30.0, 80.0, 200.0)

    emu.close()  # restart on the same storage: boots on the saved set
    emu = rig()
    with _client(emu) as c:
        assert c.get() == got
        c.set("Lambda", 5.0)
        c.commit()
        assert c.get()["Lambda"] == 5.0
        c.load()
        assert c.get() == got and c.table_hash() == exported_hash

    csv = tmp_path / "run.csv"
    assert (
        _fpic(
            "run",
            "--port",
            emu.path,
            "--experiment",
            "trajectory",
            "--duration",
            2,
            "--csv",
            csv,
            "--no-progress",
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "tracking metrics (Table IV)" in out and "experiment ended: OK" in out
    d = read_csv(str(csv))
    assert len(d["t"]) == 500 and d["step"][-1] == 499
    m = metrics_from_csv(str(csv), "trajectory")
    # fj.default_window: a run of 10 s or less is measured over its second half
    assert m["window"] == [1.0, 2.0] and m["samples"] == 250 and np.isfinite(m["e_max"][0])

    # One control law: the rig's telemetry is the core's own rollout (float32 on the wire).
    loop, params = fj.motor_scenario(
        "wspd", "rotation", T=2.0, h_max=350, Lambda=30.0, lam=80.0, H=200.0
    )
    ref = fj.simulate(loop, params).trajectory
    np.testing.assert_allclose(d["e"], np.asarray(ref.e_meas)[:, 0], atol=2e-6)
    np.testing.assert_allclose(d["pwm"], np.asarray(ref.Q)[:, 0], rtol=1e-5, atol=1e-3)


def test_link_cut_mid_export_leaves_previous_set(rig):
    emu = rig()
    with _client(emu) as c:
        before = c.get()
        c.set("Lambda", 99.0)
        c.set("lam", 11.0)
        c.link.write(frames.make(c._seq + 1, frames.FrameType.SET, bytes(9))[:6])  # torn SET
    # the link is gone before COMMIT
    with _client(emu) as c:
        assert c.get() == before
        c.commit()  # a new session commits nothing of the old one
        assert c.get() == before


def test_cut_during_save_leaves_last_good_set(rig):
    emu = rig()
    with _client(emu) as c:
        c.set("Lambda", 21.0)
        c.commit()
        c.save()
        good = c.get()
        c.set("Lambda", 22.0)
        c.commit()
        emu.storage.write_limit = 40  # the power goes mid-write
        with pytest.raises(RigRefused, match="write cut"):
            c.save()
    emu.close()
    emu = rig()
    from hardware.client import RigWarning
    from hardware.messages import StorageState

    with pytest.warns(RigWarning, match="the latest save was lost"):
        c = _client(emu)
    with c:
        assert c.hello.storage == StorageState.PREVIOUS  # booted on the last good set
        assert c.get() == good
        c.load()
        assert c.get()["Lambda"] == 21.0


def _set(c, **values):
    for k, v in values.items():
        c.set(k, v)
    c.commit()


@pytest.mark.slow
def test_watchdog_stops_the_motor(rig):
    emu = rig()
    with _client(emu) as c:
        _set(c, watchdog_ms=200)
        c.start("trajectory", 600.0, 50)
        last = list(c.telemetry(heartbeat=False, idle_timeout=10.0))[-1]
    assert last.flags & Flag.WATCHDOG and last.flags & Flag.END
    assert last.t < 600.0 and emu.experiment is None


def test_heartbeats_keep_a_realtime_run_alive(rig):
    emu = rig(realtime=True)
    with _client(emu) as c:
        _set(c, watchdog_ms=150)
        c.start("trajectory", 0.8, 25)
        samples = list(c.telemetry(heartbeat_s=0.05))
    assert samples[-1].flags == Flag.END  # ran to the end, no fault
    assert len(samples) == 200 // 25 + 1


def test_limits_hold_with_absurd_gains(rig):
    emu = rig()
    with _client(emu) as c:
        _set(c, Lambda=1e6, lam=1e6, R=1e100, pwm_limit=100.0, vel_limit=3.0, ramp_steps=0)
        c.start("trajectory", 3.0, 1)
        s = list(c.telemetry())
        pwm = np.array([x.pwm for x in s])
        qd = np.array([x.qd for x in s])
        assert np.all(np.abs(pwm) <= 100.0) and np.max(np.abs(pwm)) == 100.0
        assert np.max(np.abs(qd)) < 3.0 * 1.2  # filtered rate; drive cut above 3 rad/s
        assert any(x.flags & Flag.PWM_LIMITED for x in s)
        _set(c, pos_limit=12.0)  # the trajectory starts at 4π > 12 rad: stopped at once
        c.start("trajectory", 3.0, 1)
        s = list(c.telemetry())
    assert s[-1].flags & Flag.POS_LIMIT and s[-1].flags & Flag.END and len(s) <= 2


def test_busy_and_bad_start_refused(rig):
    emu = rig()
    with _client(emu) as c:
        with pytest.raises(RigRefused, match="duration"):
            c.request(frames.FrameType.START, b"\x00" + bytes(4) + b"\x01\x00")
        c.start("trajectory", 600.0, 100)
        with pytest.raises(RigRefused, match="BUSY"):
            c.commit()
        c.estop()
        s = list(c.telemetry())
        assert s[-1].flags & Flag.ESTOP
        with pytest.raises(RigRefused, match="ESTOPPED"):  # latched (issue 23)
            c.start("trajectory", 600.0, 100)
        assert c.reset() is True
        c.start("trajectory", 600.0, 100)
        c.stop()
        s = list(c.telemetry())
        assert s[-1].flags & Flag.STOPPED and s[-1].t < 600.0
        assert all(x.step <= s[-1].step for x in s[:-1])  # a fresh run: the END is its last
    assert emu.experiment is None and emu.ended[-2:] == [
        Flag.ESTOP | Flag.END,
        Flag.STOPPED | Flag.END,
    ]


def test_schema_mismatch_refused_by_host(rig, capsys):
    other = SCHEMA[:-1] + (SCHEMA[-1]._replace(hi=120000.0),)
    emu = rig(schema=other)
    with pytest.raises(SchemaMismatch, match="differs from this host"):
        _client(emu)
    assert _fpic("info", "--port", emu.path) == 1
    assert "parameter schema" in capsys.readouterr().err


def test_readable_errors_without_a_rig(tmp_path):
    with pytest.raises(RigError, match="cannot open"):
        RigClient(str(tmp_path / "no-such-port"))
    # A pyserial URL opens too; loop:// echoes our own HELLO request, which is no HELLO reply.
    with pytest.raises(RigError, match="malformed HELLO"):
        RigClient("loop://", timeout=0.2, retries=0)
    master, slave = os.openpty()  # a port nobody answers on
    try:
        with pytest.raises(RigTimeout, match="no reply to HELLO"):
            RigClient(os.ttyname(slave), timeout=0.2, retries=1)
    finally:
        os.close(master)
        os.close(slave)


def test_bad_gains_file_exit_2(rig, tmp_path, capsys):
    emu = rig()
    path = tmp_path / "bad.json"
    path.write_text('{"schema": "fpic-gains/1"}')
    assert _fpic("export", path, "--port", emu.path) == 2
    assert "gains record" in capsys.readouterr().err
    gains = write_gains(tmp_path / "g.json", H=350.0, R=100.0)  # R < qdd_max on the rig
    assert _fpic("export", gains, "--port", emu.path) == 2
    assert "R/qdd_max" in capsys.readouterr().err


def test_lost_replies_are_retried_without_acting_twice(rig):
    emu = rig()
    with RigClient(emu.path, timeout=0.3, retries=2) as c:
        emu.drop_replies = 2  # the rig acts on SET, its reply (and the repeat's) are lost
        c.set("Lambda", 44.0)
        c.commit()
        assert c.get()["Lambda"] == 44.0
        emu.drop_replies = 3  # more losses than retries: a readable timeout
        with pytest.raises(RigTimeout, match="no reply to GET .* after 3 tries"):
            c.get()


@pytest.mark.slow
def test_setpoint_metrics_from_csv(tmp_path):
    """Table III from a telemetry CSV equals the core's metric on the same samples."""
    from hardware.messages import Sample
    from hardware.telemetry import write_csv_stream

    t = np.arange(0, 15, 0.004)
    levels = np.where(t < 5, np.pi / 4, np.where(t < 10, np.pi / 2, -np.pi / 2))
    q = np.zeros_like(t)
    for k in range(1, len(t)):  # a first-order lag behind the set-points
        q[k] = q[k - 1] + 0.004 * 8.0 * (levels[k - 1] - q[k - 1])
    samples = [
        Sample(k, t[k], levels[k], q[k], levels[k] - q[k], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0)
        for k in range(len(t))
    ]
    write_csv_stream(samples, str(tmp_path / "sp.csv"), 15.0, progress=False)
    m = metrics_from_csv(str(tmp_path / "sp.csv"), "setpoints")
    ref = fj.setpoint_metrics(t, q, levels)
    np.testing.assert_allclose(m["setpoints"]["t_s"], np.asarray(ref.t_s), rtol=1e-9)
    np.testing.assert_allclose(m["setpoints"]["e_ss"], np.asarray(ref.e_ss), atol=1e-12)
    assert np.all(np.asarray(ref.t_s) > 0.1)


def test_emulated_plant_constants_differ_from_the_default_and_follow_the_core(tmp_path, capsys):
    from hardware.params_table import ParamTable
    from hardware.rig_model import Experiment

    def run(**plant):
        exp = Experiment(ParamTable().as_dict(), "trajectory", 0.4, "1", plant=plant)
        samples = []
        while not exp.done:
            samples += exp.advance()
        return np.array([s.e for s in samples])

    heavy = run(J=0.026, tau_c=0.045)
    assert not np.allclose(heavy, run())  # another rig
    loop, params = fj.motor_scenario("wspd", "rotation", load="1", T=0.4, h_max=350,
                                     J=0.026, tau_c=0.045)
    ref = np.asarray(fj.simulate(loop, params).trajectory.e_meas)[:, 0]
    np.testing.assert_allclose(heavy, ref, atol=1e-12)
    with pytest.raises(ValueError, match=r"plant.J .* must be in \(1e-10, 100\]"):
        RigEmulator(str(tmp_path / "e.bin"), plant={"J": -1.0})
    with pytest.raises(ValueError, match="'Lambda' is not one of the motor's"):
        RigEmulator(str(tmp_path / "e.bin"), plant={"Lambda": 3.0})
    assert _fpic("emulate", "--set", "Lambda=3") == 2
    assert "gains and filters are the rig's table" in capsys.readouterr().err


# -- resilience (issue 13): each fault reproduced, then made impossible or loud ---------------


def _raw_writer(path):
    """Another process's view of the port, write-only and lock-free (no flush, no reads)."""
    fd = os.open(path, os.O_WRONLY | os.O_NOCTTY)
    return open(fd, "wb", buffering=0)


def test_a_second_client_gets_port_busy(rig, capsys):
    emu = rig()
    with _client(emu) as a:
        with pytest.raises(RigError, match=f"port busy: another fpic client holds {emu.path}"):
            _client(emu)
        assert _fpic("get", "--port", emu.path) == 1
        assert "port busy" in capsys.readouterr().err
        assert a.get()["Lambda"] == 25.0  # the holder is undisturbed
    with _client(emu) as b:  # released on close
        assert b.get()["Lambda"] == 25.0


def test_estop_from_another_shell_gets_through_without_a_handshake(rig, capsys):
    from hardware.frames import FrameType as T

    emu = rig()
    with _client(emu) as a:
        a.start("trajectory", 3600.0, 10)
        stream = a.telemetry()
        first = [next(stream) for _ in range(3)]
        hellos = emu.received[T.HELLO]
        assert _fpic("estop", "--port", emu.path) == 0  # while `a` holds the port
        assert "ESTOP sent" in capsys.readouterr().out
        rest = list(stream)
        assert rest[-1].flags & Flag.ESTOP and rest[-1].flags & Flag.END
        assert [s.step for s in first] == [0, 10, 20]
        assert emu.received[T.HELLO] == hellos and emu.received[T.ESTOP] >= 3  # no handshake
        a.set("Lambda", 31.0)  # a's session and its replies are intact
        a.commit()
        assert a.get()["Lambda"] == 31.0


def test_a_hello_from_another_client_never_half_applies(rig):
    from hardware.frames import FrameType as T

    emu = rig()
    with _client(emu) as a:
        before = a.get()
        a.set("f_c", 20.0)
        with _raw_writer(emu.path) as other:  # another client's HELLO discards a's staging
            other.write(frames.DELIMITER + frames.make(4242, T.HELLO))
        deadline = time.monotonic() + 2.0
        while emu.received[T.HELLO] < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        for name in ("Lambda", "lam", "p"):
            a.set(name, 31.0)
        with pytest.raises(RigRefused, match="SESSION") as exc:
            a.commit()
        assert "nothing applied" in str(exc.value)
        assert a.get() == before  # neither the new f_c nor the rest
    with _client(emu) as b:  # a fresh session commits its own set whole
        b.set("f_c", 20.0)
        b.set("Lambda", 31.0)
        b.commit()
        assert (b.get()["f_c"], b.get()["Lambda"]) == (20.0, 31.0)


class _LossyTable:
    """A client double whose first COMMIT applies all but ``lost``: a half-applied set."""

    def __init__(self, lost):
        from hardware.params_table import ParamTable

        self.table, self.lost, self.schema = ParamTable(), lost, SCHEMA

    def set(self, name, value):
        self.table.stage([p.name for p in SCHEMA].index(name), value)

    def commit(self):
        if self.lost:
            i = [p.name for p in SCHEMA].index(self.lost)
            self.table.staged[i], self.lost = self.table.applied[i], None
        self.table.commit()

    def get(self):
        return self.table.as_dict()

    def save(self):
        raise AssertionError("a mismatched export must not be saved")


def test_export_restores_the_previous_set_on_a_readback_mismatch():
    from hardware.gains import ExportMismatch, export

    client = _LossyTable(lost="Lambda")
    before = client.get()
    target = dict(before, f_c=20.0, Lambda=31.0, lam=70.0)
    with pytest.raises(ExportMismatch, match="Lambda: sent 31.0, rig holds 25.0") as exc:
        export(client, target)
    assert "restored the previous set" in str(exc.value)
    assert client.get() == before


@pytest.mark.slow
def test_telemetry_gaps_fail_the_run(rig, tmp_path, capsys):
    emu = rig()
    emu.drop_telemetry = set(range(10, 250, 25))  # the link loses 10 samples, one at a time
    csv = tmp_path / "run.csv"
    argv = ["--experiment", "trajectory", "--duration", 1, "--csv", csv, "--no-progress"]
    assert _fpic("run", "--port", emu.path, *argv) == 1
    captured = capsys.readouterr()
    assert "telemetry incomplete: 10 sample(s) lost in 10 gap(s)" in captured.err
    assert "experiment ended: OK" in captured.out  # the motor's side went fine
    assert len(read_csv(str(csv))["t"]) == 240
    with _client(emu) as c:  # the client's own count, for scripts
        emu.drop_telemetry = {0, 1, 2, 50, 51}
        c.start("trajectory", 0.4, 1)
        samples = list(c.telemetry())
        assert (c.gaps.gaps, c.gaps.lost) == (2, 5) and len(samples) == 95


def test_watchdog_is_fed_only_by_the_run_owner(rig):
    import threading

    from hardware.frames import FrameType as T

    emu = rig()
    stop = threading.Event()

    def foreign_heartbeats():
        with _raw_writer(emu.path) as other:
            k = 0
            while not stop.is_set():  # another process's heartbeats: none, or a stale token
                payload = b"" if k % 2 else bytes(2)
                other.write(frames.DELIMITER + frames.make(k, T.HEARTBEAT, payload))
                k += 1
                time.sleep(0.03)

    with _client(emu) as c:
        _set(c, watchdog_ms=200)
        c.start("trajectory", 3600.0, 50)
        feeder = threading.Thread(target=foreign_heartbeats, daemon=True)
        feeder.start()
        try:
            last = list(c.telemetry(heartbeat=False, idle_timeout=10.0))[-1]
        finally:
            stop.set()
            feeder.join(2)
    assert last.flags & Flag.WATCHDOG and last.flags & Flag.END and last.t < 100.0


def test_two_emulators_on_one_storage_file(rig, tmp_path):
    from hardware.storage import StorageError

    a = rig()
    with pytest.raises(StorageError, match="in use by another rig emulator"):
        RigEmulator(str(tmp_path / "eeprom.bin"))
    a.close()
    b = rig()  # free again once the first is closed
    with _client(b) as c:
        assert c.get()["Lambda"] == 25.0


def test_corrupt_storage_boots_on_defaults_loudly(rig, tmp_path, capsys):
    from hardware.client import RigWarning
    from hardware.messages import StorageState

    (tmp_path / "eeprom.bin").write_bytes(os.urandom(400))
    emu = rig()
    capsys.readouterr()  # the emulator's warning: test_corrupt_storage_is_logged_on_stderr
    with pytest.warns(RigWarning, match="booted on its defaults: the storage holds no valid"):
        c = _client(emu)
    with c:
        assert c.hello.storage == StorageState.CORRUPT
        assert c.get() == {p.name: p.default for p in SCHEMA}
        c.save()  # repaired
    with _client(emu) as c:
        assert c.hello.storage == StorageState.OK


def test_corrupt_storage_is_logged_on_stderr(tmp_path, capsys):
    (tmp_path / "e.bin").write_bytes(b"\x00" * 400)
    RigEmulator(str(tmp_path / "e.bin")).close()
    err = capsys.readouterr().err
    assert "rig emulator: warning: storage" in err and "booted on the defaults" in err


@pytest.mark.slow
def test_link_lost_during_save_says_outcome_unknown(rig):
    emu = rig()
    with RigClient(emu.path, timeout=0.3, retries=1) as c:
        emu.drop_replies = 2  # the rig saves; every reply to it is lost
        with pytest.raises(RigError, match="SAVE outcome unknown.*fpic rig get") as exc:
            c.save()
        assert "link lost" not in str(exc.value)
    assert emu.storage.load().generation == 0  # the save did happen
