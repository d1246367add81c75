"""The rig's storage and the checks of what it holds (issue 23, items 1-4), on the Python side
(the emulator and the host; app.hpp against them: tests/test_firmware_app.py): generations
that wrap mod 2³², stored sets that must pass the checks a wire request passes, slot choice by
usability (never a newer unusable slot hiding an older good one, never a SAVE over the last
good set) with HELLO saying when the latest save was lost, kernels whose derived sums are
finite. No pty, no experiment: the emulator's frame handler is driven directly."""

from __future__ import annotations

import math

import pytest

from hardware import frames, messages
from hardware import gains as rig_gains
from hardware.emulator import RigEmulator
from hardware.frames import FrameType as T
from hardware.messages import ErrorCode, StorageState
from hardware.params_table import (
    SCHEMA,
    ParamError,
    RigKernel,
    check_all,
    index_of,
    schema_hash,
)
from hardware.storage import SlotStorage, newer, next_generation, pack_slot, slot_size

N = len(SCHEMA)
DEFAULTS = tuple(float(p.default) for p in SCHEMA)
BLANK = b"\xff" * slot_size(N)


def _set(**changes):
    v = list(DEFAULTS)
    for k, x in changes.items():
        v[index_of(SCHEMA, k)] = x
    return tuple(v)


def _slot(gen, values=DEFAULTS, kernel=None, shash=None, corrupt=False):
    image = bytearray(pack_slot(gen, shash or schema_hash(SCHEMA), values, kernel))
    if corrupt:
        image[30] ^= 0x01  # a value byte: the CRC fails
    return bytes(image)


def _emulator(tmp_path, image):
    path = tmp_path / "e.bin"
    path.write_bytes(image)
    return RigEmulator(str(path))


def _request(emu, type_, payload=b"", seq=1):
    for f in emu.reader.feed(b"\x00" + frames.make(seq, type_, payload)):
        emu.handle(f)
    out = bytes(emu._out)
    emu._out.clear()
    (reply,) = frames.FrameReader().feed(out)
    return reply


def _error(reply):
    assert reply.type == T.ERROR, reply
    return messages.ErrorReply.unpack(reply.payload)


def test_generations_wrap_in_serial_order():
    assert next_generation(0xFFFFFFFF) == 0 and next_generation(7) == 8
    assert newer(0, 0xFFFFFFFF) and not newer(0xFFFFFFFF, 0)
    assert newer(5, 4) and not newer(4, 5) and not newer(4, 4)


@pytest.mark.parametrize("old", [0xFFFFFFFF, 0xFFFFFFFE, 0x7FFFFFFF, 0x80000000])
def test_save_after_any_generation_and_a_reboot_takes_it(tmp_path, old, capsys):
    """Item 1: a stored generation 0xFFFFFFFF killed the emulator at the next SAVE
    (struct.error; the client saw "outcome unknown"). Now the generation wraps, and the new
    slot is the one a reboot takes."""
    emu = _emulator(tmp_path, _slot(old, _set(Lambda=30.0)) + BLANK)
    try:
        assert emu.storage_state == StorageState.OK and emu.table.applied == _set(Lambda=30.0)
        r = _request(emu, T.SAVE)
        assert r.type == T.ACK and emu.error is None
        gen = messages.STORED.unpack(r.payload[1:])[0]
        assert gen == (old + 1) % 2**32
        _request(emu, T.SET, messages.SET.pack(index_of(SCHEMA, "Lambda"), 31.0), seq=2)
        _request(emu, T.COMMIT, messages.COMMIT.pack(0, 1), seq=3)
        gen2 = messages.STORED.unpack(_request(emu, T.SAVE, seq=4).payload[1:])[0]
        assert gen2 == (old + 2) % 2**32
    finally:
        emu.close()
    again = RigEmulator(str(tmp_path / "e.bin"))
    try:
        assert again.table.applied == _set(Lambda=31.0)  # the newest save, after the wrap
    finally:
        again.close()


BAD_KERNELS = [
    RigKernel.make("taps", [(1.0,), (-1.0,), (0.5,)]),  # the issue's: a negative tap
    RigKernel.make("taps", [(math.inf,), (1.0,)]),
    RigKernel.make("taps", [(3e38,), (3e38,)]),  # each f32, the sum beyond the float range
    RigKernel.make("soe", [(1.5, 1.0)]),  # a rate > 1
    RigKernel.make("soe", [(0.0, 1.0)]),
    RigKernel.make("soe", [(0.9, math.nan)]),
    RigKernel.make("soe", [(0.9, 1e308), (0.5, 1e308)]),  # item 4: Z overflows
    RigKernel.make("soe", [(0.5, 1.0)] * 65),  # K > 64
    RigKernel.make("taps", [(1.0,)] * 351),  # M > H
]


@pytest.mark.parametrize("kernel", BAD_KERNELS, ids=lambda k: f"{k.kind}{k.n}")
def test_a_stored_kernel_must_pass_the_wires_checks(tmp_path, kernel, capsys):
    """Item 2: a CRC-valid slot whose kernel KERNEL would refuse booted as "storage OK" (then
    `fpic rig get --json` exited 2 and a run ended NONFINITE). Now boot keeps the defaults
    and says CORRUPT, LOAD refuses naming the check."""
    emu = _emulator(tmp_path, _slot(3, _set(Lambda=30.0), kernel) + BLANK)
    try:
        assert emu.storage_state == StorageState.CORRUPT
        assert emu.table.applied == DEFAULTS and emu.table.kernel == RigKernel()
        err = _error(_request(emu, T.LOAD))
        assert err.code == ErrorCode.STORAGE
        assert err.message.startswith("the stored set fails the rig's checks: kernel")
    finally:
        emu.close()
    assert "booted on the defaults" in capsys.readouterr().err


def test_stored_values_out_of_range_are_refused(tmp_path, capsys):
    emu = _emulator(tmp_path, _slot(3, _set(H=5000.0)) + BLANK)
    try:
        assert emu.storage_state == StorageState.CORRUPT and emu.table.applied == DEFAULTS
        assert _error(_request(emu, T.LOAD)).message == (
            "the stored set fails the rig's checks: H must be in [1, 2000] steps, got 5000")
    finally:
        emu.close()


def _newer_unusable():
    return {
        "other schema": _slot(6, shash=b"\x01" * 8),
        "out of range": _slot(6, _set(H=5000.0)),
        "bad kernel": _slot(6, kernel=RigKernel.make("taps", [(1.0,), (-1.0,)])),
        "crc fails": _slot(6, _set(Lambda=40.0), corrupt=True),
        "torn": _slot(6, _set(Lambda=40.0))[:100] + b"\xff" * (slot_size(N) - 100),
    }


@pytest.mark.parametrize("name", list(_newer_unusable()))
@pytest.mark.parametrize("order", ["good first", "good second"])
def test_a_newer_unusable_slot_never_hides_the_last_good_set(tmp_path, name, order, capsys):
    """Item 3: a newer slot of another schema, out of range or corrupt hid an older good set
    (defaults booted, LOAD refused, the next SAVE overwrote the good set), and a newest slot
    whose CRC failed booted the older set with HELLO saying OK. Now the older good set is
    taken, HELLO says PREVIOUS (the host warns), LOAD takes it, and SAVE writes over the
    unusable slot."""
    good = _slot(5, _set(Lambda=30.0))
    bad = _newer_unusable()[name]
    emu = _emulator(tmp_path, good + bad if order == "good first" else bad + good)
    try:
        assert emu.storage_state == StorageState.PREVIOUS, name
        assert emu.table.applied == _set(Lambda=30.0)
        hello = messages.Hello.unpack(_request(emu, T.HELLO).payload)
        assert hello.storage == StorageState.PREVIOUS
        r = _request(emu, T.LOAD, seq=2)
        assert r.type == T.ACK and messages.STORED.unpack(r.payload[1:])[0] == 5
        r = _request(emu, T.SAVE, seq=3)
        assert messages.STORED.unpack(r.payload[1:])[0] in (6, 7)
    finally:
        emu.close()
    assert "the latest save was lost" in capsys.readouterr().err
    store = SlotStorage(tmp_path / "e.bin", N)
    data = (tmp_path / "e.bin").read_bytes()
    kept = good == data[: slot_size(N)] or good == data[slot_size(N):]
    assert kept, "SAVE overwrote the last good set"
    assert store.choose(schema_hash(SCHEMA), SCHEMA).state == StorageState.OK


def test_an_older_rotten_slot_is_no_lost_save(tmp_path):
    emu = _emulator(tmp_path, _slot(4, _set(Lambda=29.0), corrupt=True) + _slot(5))
    try:
        assert emu.storage_state == StorageState.OK
    finally:
        emu.close()


@pytest.mark.parametrize("kernel", [
    {"kind": "soe", "rates": [0.9, 0.5], "weights": [1e308, 1e308]},
    {"kind": "soe", "rates": [1.0], "weights": [1.7e308]},
    {"kind": "taps", "taps": [3e38, 3e38]},
], ids=["soe", "soe1", "taps"])
def test_host_refuses_a_kernel_whose_sums_overflow(kernel):
    """Item 4: each value finite, the normaliser not: `fpic rig export --dry-run` (plan) passed
    it and the run ended at step 0 NONFINITE. Now plan refuses it naming the kernel."""
    rec = rig_gains.fj.make_gains_record(controller="wspd", deformation="rotation",
                                         plant="dc-motor", dt=0.004,
                                         params=rig_gains.fj.MOTOR_CONTROL, git_commit_sha=None,
                                         kernel=kernel)
    current = dict(zip((p.name for p in SCHEMA), DEFAULTS, strict=True))
    with pytest.raises(ValueError, match="kernel .*(overflow|float range)"):
        rig_gains.plan(rec, current, SCHEMA)


def test_commit_refuses_an_overflowing_normaliser(tmp_path):
    emu = _emulator(tmp_path, BLANK + BLANK)
    try:
        k = RigKernel.make("soe", [(0.9, 1e308), (0.5, 1e308)])
        assert _request(emu, T.KERNEL, messages.kernel_chunk(k, 0, 2)).type == T.ACK
        err = _error(_request(emu, T.COMMIT, messages.COMMIT.pack(0, 1), seq=2))
        assert err.code == ErrorCode.CROSS_CHECK and "overflow" in err.message
        assert emu.table.kernel == RigKernel()
    finally:
        emu.close()
    with pytest.raises(ParamError, match="overflow"):
        check_all(SCHEMA, DEFAULTS, k)


def test_plan_refuses_gains_tuned_on_another_encoder_chain():
    """A gains record tuned with a 1st-order IIR (fpic tune --model paper-rig applies the
    preset's iir_order 1) was exported silently onto the firmware's 2nd-order chain; plan now
    refuses it, naming iir_order and the fix."""
    def record(**sensing):
        return rig_gains.fj.make_gains_record(
            controller="wspd", deformation="rotation", plant="dc-motor", dt=0.004,
            params=rig_gains.fj.MOTOR_CONTROL, git_commit_sha=None,
            sensing=rig_gains.fj.SensingParams(**sensing))

    current = dict(zip((p.name for p in SCHEMA), DEFAULTS, strict=True))
    with pytest.raises(ValueError, match=r"iir_order is 1 in the record.*--set iir_order=2"):
        rig_gains.plan(record(iir_order=1.0), current, SCHEMA)
    with pytest.raises(ValueError, match="delay is 2"):
        rig_gains.plan(record(delay=2.0), current, SCHEMA)
    rig_gains.plan(record(f_c=30.0), current, SCHEMA)  # the rig's own chain: accepted
