"""Frames on the serial link: COBS around ``[version, seq, type, payload, CRC]``, 0x00-delimited.

Body layout (little-endian): ``version u8 | seq u16 | type u8 | payload | crc u16``, the CRC
(CRC-16/CCITT-FALSE) taken over everything before it. :class:`FrameReader` splits a byte stream
at 0x00, drops whatever does not decode (counting why) and so resynchronises after garbage.
"""

from __future__ import annotations

import enum
import struct
from typing import NamedTuple

from . import cobs
from .crc import crc16

PROTOCOL_VERSION = 4  # 2: sessions, run tokens, storage state in HELLO; 3: kernels;
#: 4: the ESTOP latch (RESET, HELLO's estop byte), storage state PREVIOUS (PROTOCOL.md)
DELIMITER = b"\x00"
HEADER = struct.Struct("<BHB")
CRC = struct.Struct("<H")
#: Largest payload either side may send [bytes].
MAX_PAYLOAD = 1024
MAX_BODY = HEADER.size + MAX_PAYLOAD + CRC.size
#: Largest COBS encoding of a body (one overhead byte per 254, plus one) [bytes, no delimiter].
MAX_ENCODED = MAX_BODY + MAX_BODY // 254 + 1


class FrameType(enum.IntEnum):
    """Frame types (the ``type`` byte)."""

    HELLO = 0x01
    SET = 0x02
    COMMIT = 0x03
    GET = 0x04
    SAVE = 0x05
    LOAD = 0x06
    HASH = 0x07
    START = 0x08
    STOP = 0x09
    ESTOP = 0x0A
    KERNEL = 0x0C  #: protocol 3: stage a chunk of the weighted sum's kernel
    KERNEL_GET = 0x0D  #: protocol 3: read a chunk of the applied kernel
    RESET = 0x0E  #: protocol 4: clear the ESTOP latch
    TELEMETRY = 0x10
    HEARTBEAT = 0x11
    ACK = 0x20
    ERROR = 0x21


def type_name(t: int) -> str:
    try:
        return FrameType(t).name
    except ValueError:
        return f"0x{t:02x}"


class Frame(NamedTuple):
    """A decoded frame; ``type`` is an int (unknown types decode too, for an ERROR reply)."""

    seq: int
    type: int
    payload: bytes = b""
    version: int = PROTOCOL_VERSION


def encode(frame: Frame) -> bytes:
    """Bytes on the wire for ``frame``: COBS(body + CRC) + 0x00."""
    if len(frame.payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(frame.payload)} bytes exceeds {MAX_PAYLOAD}")
    body = HEADER.pack(frame.version, frame.seq & 0xFFFF, frame.type) + bytes(frame.payload)
    return cobs.encode(body + CRC.pack(crc16(body))) + DELIMITER


def make(seq: int, type_: int, payload: bytes = b"") -> bytes:
    """Shorthand: ``encode(Frame(seq, type_, payload))``."""
    return encode(Frame(seq, int(type_), bytes(payload)))


class FrameError(ValueError):
    """Why a chunk between delimiters is not a frame (``reason`` is a short tag)."""

    def __init__(self, reason: str, detail: str = ""):
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


def decode(chunk: bytes) -> Frame:
    """The frame in one delimiter-free chunk; :class:`FrameError` if it is not one."""
    if len(chunk) > MAX_ENCODED:
        raise FrameError("oversized", f"{len(chunk)} bytes > {MAX_ENCODED}")
    try:
        body = cobs.decode(chunk)
    except cobs.CobsError as exc:
        raise FrameError("cobs", str(exc)) from None
    if len(body) < HEADER.size + CRC.size:
        raise FrameError("short", f"{len(body)} bytes")
    data, (crc,) = body[: -CRC.size], CRC.unpack(body[-CRC.size :])
    if crc16(data) != crc:
        raise FrameError("crc", f"got 0x{crc:04x}, expected 0x{crc16(data):04x}")
    version, seq, type_ = HEADER.unpack(data[: HEADER.size])
    return Frame(seq, type_, data[HEADER.size :], version)


class FrameReader:
    """Incremental splitter: ``feed(bytes) -> [Frame]``; bad chunks are counted in ``errors``.

    A run of bytes longer than :data:`MAX_ENCODED` without a delimiter is discarded up to the
    next delimiter, so memory stays bounded whatever arrives.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._discarding = False
        self.errors: dict[str, int] = {}

    def _count(self, reason: str) -> None:
        self.errors[reason] = self.errors.get(reason, 0) + 1

    def reset(self) -> None:
        """Forget any partial frame (after flushing the port)."""
        self._buf.clear()
        self._discarding = False

    def feed(self, data: bytes) -> list[Frame]:
        frames: list[Frame] = []
        start = 0
        while True:
            end = data.find(0, start)
            piece = data[start:] if end < 0 else data[start:end]
            if not self._discarding:
                self._buf += piece
                if len(self._buf) > MAX_ENCODED:
                    self._count("oversized")
                    self._buf.clear()
                    self._discarding = True
            if end < 0:
                return frames
            if self._discarding:
                self._discarding = False
            elif self._buf:
                try:
                    frames.append(decode(bytes(self._buf)))
                except FrameError as exc:
                    self._count(exc.reason)
            self._buf.clear()
            start = end + 1
