"""Serial protocol codec (hardware/PROTOCOL.md): CRC, COBS, golden frames, parser fuzzing,
the rig's parameter table and its two-slot storage. No pty, no JAX compile: fast."""

import itertools
import math
import struct
import tempfile

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fpic_jax as fj
from hardware import cobs, frames, messages
from hardware.crc import CHECK_VALUE, crc16
from hardware.emulator import RigEmulator
from hardware.frames import Frame, FrameType
from hardware.params_table import (
    BUFFER,
    SCHEMA,
    ParamError,
    ParamTable,
    RigKernel,
    decode_schema,
    encode_schema,
    index_of,
    schema_hash,
)
from hardware.storage import SlotStorage, pack_slot
from tests.helpers import GOLDEN, bad_payloads

T = FrameType


def _crc_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE by the definition (poly 0x1021, init 0xFFFF, MSB first)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def test_crc_check_value():
    assert CHECK_VALUE == 0x29B1
    assert crc16(b"123456789") == 0x29B1
    assert _crc_bitwise(b"123456789") == 0x29B1


@given(st.binary(max_size=300))
@settings(max_examples=100, deadline=None)
def test_crc_matches_definition(data):
    assert crc16(data) == _crc_bitwise(data)


@pytest.mark.parametrize("frame,wire", GOLDEN)
def test_golden_frames_both_ways(frame, wire):
    data = bytes.fromhex(wire)
    assert frames.encode(frame) == data
    assert frames.decode(data[:-1]) == frame
    assert frames.FrameReader().feed(data) == [frame]


def test_golden_payload_encodings():
    assert messages.SET.pack(4, 30.0) == bytes.fromhex("04") + struct.pack("<d", 30.0)
    assert messages.error(4, T.SET, "x", 3) == bytes([4, 2, 3]) + b"x"
    assert messages.START.size == 7 and messages.TELEMETRY.size == 46
    assert messages.COMMIT.pack(1, 2) == bytes([1, 0, 2, 0]) and messages.HELLO.size == 20


@given(st.binary(max_size=600))
@settings(max_examples=200, deadline=None)
def test_cobs_roundtrip_and_no_zero(data):
    enc = cobs.encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + len(data) // 254 + 1
    assert cobs.decode(enc) == data


def test_resync_after_garbage_and_truncation():
    good = frames.make(3, T.HASH)
    stream = b"\x17\xff\x42" + good[:4] + b"\x00" + b"\x01" * 3000 + b"\x00" + good + good
    reader = frames.FrameReader()
    out = []
    for k in range(0, len(stream), 7):  # arbitrary chunking
        out += reader.feed(stream[k : k + 7])
    assert out == [Frame(3, T.HASH)] * 2
    assert reader.errors.get("oversized") == 1


def test_wrong_crc_is_dropped():
    body = bytearray(cobs.decode(frames.make(1, T.GET)[:-1]))
    body[-1] ^= 0x01
    reader = frames.FrameReader()
    assert reader.feed(cobs.encode(bytes(body)) + b"\x00") == []
    assert reader.errors == {"crc": 1}


def test_oversized_payload_refused_by_encoder():
    with pytest.raises(ValueError):
        frames.make(1, T.SET, b"\x01" * (frames.MAX_PAYLOAD + 1))


@given(st.lists(st.binary(max_size=80), max_size=20))
@settings(max_examples=150, deadline=None)
def test_reader_random_streams_never_raise(chunks):
    reader = frames.FrameReader()
    for c in chunks:
        for f in reader.feed(c):
            assert isinstance(f, Frame)
    assert len(reader._buf) <= frames.MAX_ENCODED


# -- the rig's side of the parser: random and mutated streams change no parameter -----------

_DIR = tempfile.mkdtemp(prefix="fpic-hw-test-")
_FILES = itertools.count()


def _emulator():
    """An emulator on a storage file of its own (each locks its file); no pty: frames go
    through reader + handle."""
    return RigEmulator(f"{_DIR}/fuzz-{next(_FILES)}.bin")


def _feed(emu, data):
    for f in emu.reader.feed(data):
        emu.handle(f)


@given(st.binary(max_size=400))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_emulator_survives_random_bytes(data):
    emu = _emulator()
    before = emu.table.applied
    _feed(emu, data)
    assert emu.table.applied == before
    assert emu.experiment is None


_L, _H = index_of(SCHEMA, "Lambda"), index_of(SCHEMA, "H")
_STREAM = (  # a fresh rig's first session is 1
    frames.make(9, T.HELLO)
    + frames.make(10, T.SET, messages.SET.pack(_L, 33.0))
    + frames.make(11, T.SET, messages.SET.pack(_H, 120.0))
    + frames.make(12, T.COMMIT, messages.COMMIT.pack(1, 2))
)


@given(
    st.lists(
        st.tuples(st.integers(0, len(_STREAM) - 1), st.integers(0, 255)), min_size=1, max_size=4
    ),
    st.integers(0, len(_STREAM)),
)
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_mutated_frames_never_half_apply(mutations, cut):
    data = bytearray(_STREAM)
    for pos, value in mutations:
        data[pos] = value
    emu = _emulator()
    before = emu.table.as_dict()
    _feed(emu, bytes(data[:cut]))
    after = emu.table.as_dict()
    changed = {k for k in after if after[k] != before[k]}
    # Either nothing applied, or exactly what the intact frames asked for, never anything else.
    assert changed <= {"Lambda", "H"}
    assert after["Lambda"] in (before["Lambda"], 33.0)
    assert after["H"] in (before["H"], 120.0)


def _replies(emu):
    out = frames.FrameReader().feed(bytes(emu._out))
    emu._out.clear()
    return out


def test_rig_rejects_unknown_type_bad_payload_and_version():
    emu = _emulator()
    emu._out.clear()
    _feed(
        emu,
        frames.make(1, 0x7E)
        + frames.make(2, T.SET, b"\x01")
        + frames.encode(Frame(3, T.GET, b"", version=9)),
    )
    codes = [messages.ErrorReply.unpack(f.payload).code for f in _replies(emu)]
    assert codes == [
        messages.ErrorCode.UNKNOWN_TYPE,
        messages.ErrorCode.BAD_PAYLOAD,
        messages.ErrorCode.BAD_VERSION,
    ]


@pytest.mark.parametrize(
    "name,value,needle",
    [
        ("H", 2400.0, "H must be in [1, 2000]"),
        ("H", 12.5, "H must be an integer"),
        ("Lambda", math.nan, "Lambda must be finite"),
        ("Lambda", -1.0, "Lambda must be in (0, inf)"),
        ("lambda_a", 1.5, "lambda_a must be in (0, 1]"),
        ("dt", 0.003, "dt must be one of"),
        ("controller", 7.0, "controller must be one of {pid, ws, wspd, foctc}"),
    ],
)
def test_set_error_names_parameter_and_reason(name, value, needle):
    emu = _emulator()
    emu._out.clear()
    idx = index_of(SCHEMA, name)
    _feed(emu, frames.make(40, T.SET, messages.SET.pack(idx, value)))
    (reply,) = _replies(emu)
    err = messages.ErrorReply.unpack(reply.payload)
    assert reply.type == T.ERROR and reply.seq == 40
    assert err.code == messages.ErrorCode.BAD_PARAM and err.index == idx
    assert needle in err.message


def test_retry_gets_the_same_reply_without_acting_twice():
    emu = _emulator()
    emu._out.clear()
    req = frames.make(50, T.SET, messages.SET.pack(_L, 31.0))
    _feed(emu, req + req)
    a, b = _replies(emu)
    assert a == b and a.type == T.ACK and a.seq == 50


# -- parameter table -----------------------------------------------------------------------


def test_schema_ranges_come_from_the_core():
    for p in SCHEMA:
        if p.name in fj.PARAMS.names("control") and p.name != "H":
            lo, lo_inc, hi, hi_inc = fj.PARAMS[p.name].interval
            assert (p.lo, p.lo_inc, p.hi, p.hi_inc) == (lo, lo_inc, hi, hi_inc), p.name
    H = SCHEMA[index_of(SCHEMA, "H")]
    assert (H.lo, H.hi, H.kind) == (1.0, BUFFER, "int")


def test_schema_wire_roundtrip_and_hash():
    data = encode_schema(SCHEMA)
    assert decode_schema(data) == SCHEMA
    assert len(data) + messages.HELLO.size <= frames.MAX_PAYLOAD
    other = SCHEMA[:-1] + (SCHEMA[-1]._replace(hi=120000.0),)
    assert schema_hash(other) != schema_hash(SCHEMA)
    with pytest.raises(ValueError):
        decode_schema(data[:-3])


def test_staging_commit_is_atomic_and_cross_checked():
    table = ParamTable()
    old, old_hash = table.applied, table.hash()
    table.stage(index_of(SCHEMA, "R"), 100.0)  # below qdd_max = 255
    table.stage(_L, 40.0)
    assert table.applied == old
    with pytest.raises(ParamError, match="R/qdd_max"):
        table.commit()
    assert table.applied == old and table.hash() == old_hash
    table.stage(index_of(SCHEMA, "R"), 1e6)
    table.commit()
    assert table.as_dict()["Lambda"] == 40.0 and table.hash() != old_hash


# -- storage: a cut at every byte of a save leaves the last good set -------------------------


def test_cut_at_every_byte_of_a_save(tmp_path):
    path = tmp_path / "eeprom.bin"
    n = len(SCHEMA)
    store = SlotStorage(path, n)
    h = schema_hash(SCHEMA)
    first = tuple(float(i) for i in range(n))
    second = tuple(float(i) + 0.5 for i in range(n))
    store.save(h, first)
    store.save(h, second)  # both slots hold a set now; the next save overwrites `first`'s
    good = path.read_bytes()
    third = tuple(float(i) + 0.25 for i in range(n))
    kernel = RigKernel("soe", (0.9, 0.99, 1.0), (1.0, 2.0, 0.5))  # kept with the values
    used = len(pack_slot(0, h, third, kernel).rstrip(b"\xff"))  # then 0xFF (erased flash)
    for k in range(used + 4):
        path.write_bytes(good)
        store.write_limit = k
        with pytest.raises(OSError):
            store.save(h, third, kernel)
        loaded = store.load()
        want = (third, kernel) if k >= used else (second, RigKernel())
        assert loaded is not None and (loaded.values, loaded.kernel) == want, k
    path.write_bytes(good)
    store.save(h, third, kernel)
    assert store.load().values == third and store.load().generation == 2
    assert store.load().kernel == kernel


def test_blank_and_corrupt_storage(tmp_path):
    store = SlotStorage(tmp_path / "e.bin", 3)
    assert store.load() is None
    store.save(b"x" * 8, (1.0, 2.0, 3.0))
    raw = bytearray((tmp_path / "e.bin").read_bytes())
    raw[10] ^= 0xFF
    (tmp_path / "e.bin").write_bytes(bytes(raw))
    assert store.load() is None


# -- resilience (issue 13): payload lengths, sessions, tokens ---------------------------------

def test_every_request_checks_its_payload_length():
    emu = _emulator()
    image, before = open(emu.storage.path, "rb").read(), emu.table.applied
    emu._out.clear()
    for seq, (t, payload, message) in enumerate(bad_payloads()):
        _feed(emu, frames.make(seq, t, payload))
        (reply,) = _replies(emu)
        err = messages.ErrorReply.unpack(reply.payload)
        assert (reply.seq, reply.type, err.code) == (seq, T.ERROR, messages.ErrorCode.BAD_PAYLOAD)
        assert (err.request_type, err.message) == (t, message)
    assert open(emu.storage.path, "rb").read() == image  # SAVE + 1 byte wrote nothing
    assert emu.table.applied == before


def _hello_session(emu, seq):
    _feed(emu, frames.make(seq, T.HELLO))
    (reply,) = _replies(emu)
    return messages.Hello.unpack(reply.payload).session


def _commit(emu, seq, session, staged):
    _feed(emu, frames.make(seq, T.COMMIT, messages.COMMIT.pack(session, staged)))
    (reply,) = _replies(emu)
    return reply


def test_commit_applies_one_sessions_whole_staged_set_or_nothing():
    emu = _emulator()
    emu._out.clear()
    before = emu.table.applied
    a = _hello_session(emu, 1)
    _feed(emu, frames.make(2, T.SET, messages.SET.pack(_L, 33.0)))
    _replies(emu)
    b = _hello_session(emu, 3)  # another client: a's staging is gone
    assert a != b and 0 not in (a, b)
    _feed(emu, frames.make(4, T.SET, messages.SET.pack(_H, 120.0)))  # a's next SET
    _replies(emu)
    reply = _commit(emu, 5, a, 2)
    err = messages.ErrorReply.unpack(reply.payload)
    assert reply.type == T.ERROR and err.code == messages.ErrorCode.SESSION
    assert f"COMMIT of session {a}, but session {b} holds the staged values" in err.message
    reply = _commit(emu, 6, b, 0)  # b's own commit: a's SET is in b's staging
    err = messages.ErrorReply.unpack(reply.payload)
    assert err.code == messages.ErrorCode.SESSION and "1 staged" in err.message
    assert emu.table.applied == before
    c = _hello_session(emu, 7)
    _feed(emu, frames.make(8, T.SET, messages.SET.pack(_L, 33.0)))
    _feed(emu, frames.make(9, T.SET, messages.SET.pack(_H, 120.0)))
    _replies(emu)
    assert _commit(emu, 10, c, 2).type == T.ACK
    assert emu.table.as_dict()["Lambda"] == 33.0 and emu.table.as_dict()["H"] == 120.0
