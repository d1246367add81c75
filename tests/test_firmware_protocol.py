"""The C++ protocol codec (hardware/firmware/core: crc.hpp, cobs.hpp, frames.hpp) against the
Python one (hardware/crc.py, cobs.py, frames.py), through the host build's C ABI.

The golden frames (tests/helpers.py), the CRC check value, random payloads byte for byte, and
random or mutated byte streams fed to both stream readers (the C++ reader must never crash, and
must yield exactly the frames, and drop exactly the chunks, that the Python reader does).
Skipped when there is no host ``g++``.
"""

from __future__ import annotations

import ctypes
import random
import shutil
import struct

import pytest

from hardware import cobs, frames
from hardware.crc import CHECK_VALUE, crc16
from hardware.frames import Frame, FrameType
from tests.helpers import GOLDEN

# slow: each module builds its own host library of the firmware (a few s of g++)
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(shutil.which("g++") is None, reason="no host g++")]

REASONS = ("oversized", "cobs", "short", "crc")  # fpic::FrameStatus 1..4
MAX_DECODED_BODY = frames.MAX_ENCODED - 1


class CFrame(ctypes.Structure):
    _fields_ = [
        ("version", ctypes.c_int),
        ("type", ctypes.c_int),
        ("seq", ctypes.c_int),
        ("payload_len", ctypes.c_int),
        ("payload", ctypes.c_ubyte * MAX_DECODED_BODY),
    ]


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    from hardware.firmware.build import build_host_library

    so = ctypes.CDLL(str(build_host_library(tmp_path_factory.mktemp("firmware_proto"))))
    p, n, i = ctypes.c_char_p, ctypes.c_size_t, ctypes.c_int
    so.fpic_crc16.argtypes = [p, n]
    so.fpic_crc16.restype = ctypes.c_uint
    so.fpic_cobs_encode.argtypes = [p, n, ctypes.c_void_p, n]
    so.fpic_cobs_decode.argtypes = [p, n, ctypes.c_void_p, n]
    so.fpic_frame_encode.argtypes = [i, i, i, p, n, ctypes.c_void_p, n]
    so.fpic_frame_decode.argtypes = [p, n, ctypes.POINTER(CFrame)]
    so.fpic_reader_feed.argtypes = [i, p, n, ctypes.c_void_p, n]
    so.fpic_reader_errors.argtypes = [i, ctypes.POINTER(ctypes.c_uint * 4)]
    assert so.fpic_max_payload() == frames.MAX_PAYLOAD
    assert so.fpic_max_encoded() == frames.MAX_ENCODED
    return so


def c_crc(lib, data: bytes) -> int:
    return lib.fpic_crc16(data, len(data))


def c_cobs_encode(lib, data: bytes) -> bytes:
    out = ctypes.create_string_buffer(len(data) + len(data) // 254 + 1)
    n = lib.fpic_cobs_encode(data, len(data), out, len(out))
    assert n >= 0
    return out.raw[:n]


def c_cobs_decode(lib, data: bytes) -> bytes | None:
    out = ctypes.create_string_buffer(max(len(data), 1))
    n = lib.fpic_cobs_decode(data, len(data), out, len(out))
    return None if n < 0 else out.raw[:n]


def c_encode(lib, frame: Frame) -> bytes | None:
    out = ctypes.create_string_buffer(frames.MAX_ENCODED + 1)
    payload = bytes(frame.payload)
    n = lib.fpic_frame_encode(
        frame.version, frame.seq, int(frame.type), payload, len(payload), out, len(out)
    )
    return None if n < 0 else out.raw[:n]


def c_decode(lib, chunk: bytes) -> Frame | str:
    f = CFrame()
    r = lib.fpic_frame_decode(chunk, len(chunk), ctypes.byref(f))
    if r:
        return REASONS[r - 1]
    return Frame(f.seq, f.type, bytes(f.payload[: f.payload_len]), f.version)


def py_decode(chunk: bytes) -> Frame | str:
    try:
        return frames.decode(chunk)
    except frames.FrameError as exc:
        return exc.reason


class CReader:
    """The C++ FrameReader behind the same ``feed(bytes) -> [Frame]`` / ``errors`` interface."""

    def __init__(self, lib):
        self.lib = lib
        self.h = lib.fpic_reader_create()
        assert self.h >= 0

    def feed(self, data: bytes) -> list[Frame]:
        out = ctypes.create_string_buffer(len(data) + frames.MAX_ENCODED)
        n = self.lib.fpic_reader_feed(self.h, data, len(data), out, len(out))
        assert n >= 0
        raw, k, got = out.raw[:n], 0, []
        while k < n:
            version, seq, type_, length = struct.unpack_from("<BHBH", raw, k)
            got.append(Frame(seq, type_, raw[k + 6 : k + 6 + length], version))
            k += 6 + length
        return got

    @property
    def state(self) -> tuple[dict[str, int], int]:
        counts = (ctypes.c_uint * 4)()
        buffered = self.lib.fpic_reader_errors(self.h, ctypes.byref(counts))
        return {r: c for r, c in zip(REASONS, counts, strict=True) if c}, buffered

    def close(self):
        self.lib.fpic_reader_destroy(self.h)


def feed_both(lib, chunks, dropped: dict[str, int] | None = None) -> list[Frame]:
    py, cc = frames.FrameReader(), CReader(lib)
    try:
        got_py, got_c = [], []
        for chunk in chunks:
            got_py += py.feed(chunk)
            got_c += cc.feed(chunk)
        assert got_c == got_py  # so never a frame Python would reject, nor one fewer
        assert cc.state == (py.errors, len(py._buf))
        if dropped is not None:
            for reason, count in py.errors.items():
                dropped[reason] = dropped.get(reason, 0) + count
        return got_c
    finally:
        cc.close()


def test_crc_check_value(lib):
    assert c_crc(lib, b"123456789") == CHECK_VALUE == 0x29B1
    assert c_crc(lib, b"") == 0xFFFF


@pytest.mark.parametrize("frame,wire", GOLDEN)
def test_golden_frames_both_ways(lib, frame, wire):
    data = bytes.fromhex(wire)
    assert c_encode(lib, frame) == data
    assert c_decode(lib, data[:-1]) == frame
    assert feed_both(lib, [data]) == [frame]
    # byte by byte as on the board, after garbage (the host sends 0x00 before each frame)
    bytewise = [data[k : k + 1] for k in range(len(data))]
    assert feed_both(lib, [b"\x17\xff\x00", *bytewise]) == [frame]


def test_random_payloads_match_python_byte_for_byte(lib):
    rng = random.Random(6)
    sizes = [0, 1, 253, 254, 255, 508, 1019, 1020, 1023, frames.MAX_PAYLOAD]
    sizes += [rng.randrange(frames.MAX_PAYLOAD + 1) for _ in range(290)]
    for k, size in enumerate(sizes):
        mode = k % 3  # dense random, sparse zeros, no zeros (254-byte COBS blocks)
        payload = bytes(
            rng.randrange(256)
            if mode == 0
            else (0 if rng.random() < 0.05 else 0x41)
            if mode == 1
            else rng.randrange(1, 256)
            for _ in range(size)
        )
        frame = Frame(rng.randrange(0x10000), rng.randrange(256), payload, rng.randrange(256))
        wire = frames.encode(frame)
        assert c_encode(lib, frame) == wire
        assert c_decode(lib, wire[:-1]) == frame
        assert c_crc(lib, payload) == crc16(payload)
        assert c_cobs_encode(lib, payload) == cobs.encode(payload)
        assert c_cobs_decode(lib, cobs.encode(payload)) == payload
    # the encoder refuses what frames.encode refuses
    assert c_encode(lib, Frame(1, FrameType.SET, b"\x01" * (frames.MAX_PAYLOAD + 1))) is None


def _mutate(rng: random.Random, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randrange(1, 4)):
        op = rng.randrange(4)
        if op == 0 and b:
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        elif op == 1 and b:
            b[rng.randrange(len(b))] = rng.choice((0, 1, 0xFF, rng.randrange(256)))
        elif op == 2 and b:
            del b[rng.randrange(len(b)) :]
        else:
            b.insert(rng.randrange(len(b) + 1), rng.randrange(256))
    return bytes(b)


def test_chunks_decode_like_python(lib):
    """Random and mutated chunks: same frame or same drop reason, and COBS agrees too."""
    rng = random.Random(16)
    good = [bytes.fromhex(w)[:-1] for _, w in GOLDEN]
    good += [frames.make(rng.randrange(0x10000), 0x10, rng.randbytes(46))[:-1] for _ in range(8)]
    chunks = [b"", b"\x01", b"\xff" * 255, b"\x00" * 1035, b"\x00" * 1036, b"\x01" * 1035]
    chunks += [rng.randbytes(rng.randrange(1, 40)) for _ in range(300)]
    chunks += [_mutate(rng, rng.choice(good)) for _ in range(1500)]
    chunks += [bytes([rng.choice((1, 2, 0xFF))]) * rng.randrange(1030, 1040) for _ in range(20)]
    kept = 0
    for chunk in chunks:
        want = py_decode(chunk)
        assert c_decode(lib, chunk) == want, chunk.hex()
        kept += isinstance(want, Frame)
        try:
            want_cobs = cobs.decode(chunk)
        except cobs.CobsError:
            want_cobs = None
        assert c_cobs_decode(lib, chunk) == want_cobs, chunk.hex()
    assert kept > 0  # the mutations leave some frames intact (e.g. a flipped CRC byte: none)


def test_random_streams_never_crash_and_match_python_reader(lib):
    rng = random.Random(61)
    wire = [bytes.fromhex(w) for _, w in GOLDEN]
    found, dropped = 0, {}
    for _ in range(400):
        parts = []
        for _ in range(rng.randrange(1, 12)):
            kind = rng.randrange(5)
            if kind == 0:
                parts.append(rng.randbytes(rng.randrange(0, 60)))
            elif kind == 1:
                parts.append(rng.choice(wire))
            elif kind == 2:
                parts.append(_mutate(rng, rng.choice(wire)))
            elif kind == 3:
                parts.append(bytes([rng.randrange(1, 256)]) * rng.randrange(1000, 1100))
            else:
                parts.append(
                    frames.make(
                        rng.randrange(0x10000),
                        rng.randrange(256),
                        rng.randbytes(rng.randrange(0, 1025)),
                    )
                )
        stream = b"".join(parts)
        cuts = sorted(rng.sample(range(len(stream) + 1), min(len(stream) + 1, 6)))
        pieces = [stream[a:b] for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True)]
        found += len(feed_both(lib, pieces, dropped))
    assert found > 200 and set(dropped) == set(REASONS)  # every path of the reader was taken


def _largest_chunk(rng: random.Random) -> bytes:
    """A valid chunk of exactly MAX_ENCODED bytes: a 1034-byte body with a zero every 100
    bytes (no full COBS block, so one overhead byte), i.e. a 1028-byte payload, which
    frames.decode accepts although it exceeds MAX_PAYLOAD."""
    payload = bytes(0 if k % 100 == 0 else rng.randrange(1, 256) for k in range(1028))
    data = struct.pack("<BHB", 1, 77, 0x10) + payload
    body = data + struct.pack("<H", crc16(data))
    if 0 in body[-2:] or len(cobs.encode(body)) != frames.MAX_ENCODED:
        return _largest_chunk(rng)
    return cobs.encode(body)


def test_size_limits_at_the_boundary(lib):
    rng = random.Random(1035)
    largest = _largest_chunk(rng)
    assert isinstance(py_decode(largest), Frame)
    assert c_decode(lib, largest) == py_decode(largest)
    for n in range(frames.MAX_ENCODED - 2, frames.MAX_ENCODED + 3):
        for chunk in (largest[:n] + b"\x01" * (n - len(largest)), b"\x05" * n, b"\x01" * n):
            assert c_decode(lib, chunk) == py_decode(chunk)
            got = feed_both(lib, [b"\x00" + chunk[: n // 2], chunk[n // 2 :] + b"\x00", largest])
            assert got == ([frames.decode(largest)] if chunk == largest else [])


def test_resync_after_garbage_and_truncation(lib):
    good = frames.make(3, FrameType.HASH)
    stream = b"\x17\xff\x42" + good[:4] + b"\x00" + b"\x01" * 3000 + b"\x00" + good + good
    reader = CReader(lib)
    try:
        out = []
        for k in range(0, len(stream), 7):
            out += reader.feed(stream[k : k + 7])
        assert out == [Frame(3, FrameType.HASH)] * 2
        py = frames.FrameReader()
        py.feed(stream)
        assert reader.state == (py.errors, 0) == ({"oversized": 1, "cobs": 1}, 0)
    finally:
        reader.close()
