"""Payload encodings of each frame type (little-endian ``struct``; see PROTOCOL.md)."""

from __future__ import annotations

import enum
import struct
from typing import NamedTuple

import fpic_jax as fj

from .frames import FrameType

FIRMWARE_VERSION = (1, 3, 0)

#: fw major, minor, patch, protocol, schema hash, max payload, buffer, session, storage state,
#: ESTOP latch (protocol 4: 1 = latched, START refused until RESET)
HELLO = struct.Struct("<BBBB8sHHHBB")
SET = struct.Struct("<Bd")  # index, value (ACK echoes the same)
COMMIT = struct.Struct("<HH")  # session, values it staged
HASH = struct.Struct("<8s")
STORED = struct.Struct("<I8s")  # SAVE/LOAD ACK: slot generation, table hash
LATCH = struct.Struct("<B")  # RESET's ACK: whether the ESTOP latch was set (1) or not (0)
START = struct.Struct("<BfH")  # experiment, duration [s], decimation
TOKEN = struct.Struct("<H")  # START's ACK: the run token; HEARTBEAT: the same
ERROR = struct.Struct("<BBB")  # code, request type, parameter index (0xFF: none)
TELEMETRY = struct.Struct("<I10fH")
#: KERNEL request and KERNEL_GET's ACK: kind, n (K or M), offset, count, then count values
#: (soe: rate f64, weight f64; taps: f32). KERNEL's ACK: kind, n, values received.
KERNEL = struct.Struct("<BHHB")
KERNEL_ACK = struct.Struct("<BHH")
KERNEL_GET = struct.Struct("<H")  # offset
NO_PARAM = 0xFF
MAX_MESSAGE = 200

#: The exact payload length of every request (anything else: BAD_PAYLOAD; HEARTBEAT: ignored).
PAYLOAD_SIZES = {
    FrameType.HELLO: 0,
    FrameType.SET: SET.size,
    FrameType.COMMIT: COMMIT.size,
    FrameType.GET: 0,
    FrameType.SAVE: 0,
    FrameType.LOAD: 0,
    FrameType.HASH: 0,
    FrameType.START: START.size,
    FrameType.STOP: 0,
    FrameType.ESTOP: 0,
    FrameType.HEARTBEAT: TOKEN.size,
    FrameType.KERNEL: KERNEL.size,  # the header; then count values (kernel_payload_error)
    FrameType.KERNEL_GET: KERNEL_GET.size,
    FrameType.RESET: 0,
}


def kernel_value_size(kind: int) -> int:
    """Bytes of one KERNEL value of wire kind ``kind`` (0 for paper and unknown kinds)."""
    from .params_table import KERNEL_KINDS, VALUE_SIZES

    return VALUE_SIZES[KERNEL_KINDS[kind]] if kind < len(KERNEL_KINDS) else 0


def kernel_payload_error(payload: bytes) -> str | None:
    """Why a KERNEL payload has the wrong length (the BAD_PAYLOAD message), or ``None``."""
    if len(payload) < KERNEL.size:
        return f"KERNEL payload must be at least {KERNEL.size} bytes, got {len(payload)}"
    kind, _, _, count = KERNEL.unpack_from(payload)
    size = KERNEL.size + count * kernel_value_size(kind)
    if len(payload) != size:
        return f"KERNEL payload must be {size} bytes, got {len(payload)}"
    return None


def kernel_chunk_values(payload: bytes) -> list[tuple]:
    """The values of a (length-checked) KERNEL payload, as wire tuples."""
    from .params_table import KERNEL_KINDS, VALUE_FORMATS

    kind, _, _, count = KERNEL.unpack_from(payload)
    if kind >= len(KERNEL_KINDS) or not VALUE_FORMATS[KERNEL_KINDS[kind]]:
        return []
    fmt = struct.Struct(VALUE_FORMATS[KERNEL_KINDS[kind]])
    return [fmt.unpack_from(payload, KERNEL.size + i * fmt.size) for i in range(count)]


def kernel_chunk(kernel, offset: int, count: int) -> bytes:
    """A KERNEL payload (and KERNEL_GET's ACK data): ``count`` values of ``kernel`` (a
    :class:`hardware.params_table.RigKernel`) from ``offset``."""
    from .params_table import KERNEL_KINDS

    head = KERNEL.pack(KERNEL_KINDS.index(kernel.kind), kernel.n, offset, count)
    return head + kernel.pack_values(offset, count)


def kernel_get_count(kernel, offset: int, max_payload: int) -> int:
    """Values KERNEL_GET's ACK carries from ``offset`` (request byte + header + values within
    ``max_payload``, at most 255)."""
    from .params_table import VALUE_SIZES

    size = VALUE_SIZES[kernel.kind]
    if size == 0:
        return 0
    return min(kernel.n - offset, 255, (max_payload - 1 - KERNEL.size) // size)

#: Every experiment the rig runs (closed loop, then the open-loop excitations of issue 15);
#: wire index = position.
EXPERIMENTS = fj.RIG_EXPERIMENTS


class ErrorCode(enum.IntEnum):
    BAD_VERSION = 1
    UNKNOWN_TYPE = 2
    BAD_PAYLOAD = 3
    BAD_PARAM = 4  #: unknown index, wrong type, out of range, not finite
    CROSS_CHECK = 5
    BUSY = 6  #: an experiment is running
    STORAGE = 7  #: nothing saved, or the storage failed
    SESSION = 8  #: COMMIT of a session that does not hold the whole staged set
    ESTOPPED = 9  #: protocol 4: START while the ESTOP latch is set (RESET clears it)


class StorageState(enum.IntEnum):
    """HELLO's storage byte: where the applied set came from at boot (until SAVE or LOAD)."""

    OK = 0  #: the stored set (or a SAVE/LOAD since boot)
    BLANK = 1  #: nothing stored yet: the defaults
    CORRUPT = 2  #: storage written but no valid set in it, or unreadable: the defaults
    OTHER_SCHEMA = 3  #: the stored set is another parameter schema's: the defaults
    #: protocol 4: the previous stored set, because the newest slot is unusable (corrupt,
    #: another schema's, or failing the checks): the latest save was lost
    PREVIOUS = 4


#: Why the rig did not boot on its latest save, for the storage states that deserve a warning.
STORAGE_WARNINGS = {
    StorageState.CORRUPT: "the storage holds no valid set (corrupt, unreadable, or failing "
                          "the rig's checks)",
    StorageState.OTHER_SCHEMA: "the stored set was written for another parameter schema",
    StorageState.PREVIOUS: "the newest slot is corrupt, another schema's or fails the rig's "
                           "checks: the latest save was lost",
}


def booted_on(state: int) -> str:
    """What the rig booted on in storage state ``state`` (for the warnings)."""
    return "the previous stored set" if state == StorageState.PREVIOUS else "the defaults"


class Flag(enum.IntFlag):
    """Telemetry status bits: the core's (1-8) and the rig's own."""

    NONFINITE = 1
    DIVERGED = 2
    R_EXCEEDED = 4
    SATURATED = 8
    PWM_LIMITED = 16
    VEL_LIMITED = 32
    POS_LIMIT = 64
    WATCHDOG = 128
    ESTOP = 256
    STOPPED = 512
    END = 1024


#: Flags that end an experiment with the motor off.
FAULTS = Flag.NONFINITE | Flag.DIVERGED | Flag.R_EXCEEDED | Flag.POS_LIMIT | Flag.WATCHDOG


def flag_names(flags: int) -> str:
    return "|".join(f.name for f in Flag if flags & f) or "OK"


class Hello(NamedTuple):
    firmware: tuple[int, int, int]
    protocol: int
    schema_hash: bytes
    max_payload: int
    buffer: int
    schema_bytes: bytes
    session: int = 0  #: the session this HELLO opened (0: the boot HELLO)
    storage: int = StorageState.OK  #: a :class:`StorageState`
    estop: int = 0  #: 1: the ESTOP latch is set (START refused until RESET)

    def pack(self) -> bytes:
        head = HELLO.pack(*self.firmware, self.protocol, self.schema_hash, self.max_payload,
                          self.buffer, self.session, self.storage, self.estop)
        return head + self.schema_bytes

    @classmethod
    def unpack(cls, payload: bytes) -> Hello:
        if len(payload) < HELLO.size:
            raise ValueError(f"HELLO payload of {len(payload)} bytes is too short")
        a, b, c, proto, h, mx, buf, session, storage, estop = HELLO.unpack_from(payload)
        return cls((a, b, c), proto, h, mx, buf, payload[HELLO.size :], session, storage, estop)


class Sample(NamedTuple):
    """One telemetry sample (what the board measures and commands at control step ``step``)."""

    step: int
    t: float
    q_nom: float
    q: float
    e: float
    pwm: float
    qdd_des: float
    qdd_def: float
    qd: float
    qdd: float
    angle: float
    flags: int

    def pack(self) -> bytes:
        return TELEMETRY.pack(*self)

    @classmethod
    def unpack(cls, payload: bytes) -> Sample:
        if len(payload) != TELEMETRY.size:
            raise ValueError(
                f"TELEMETRY payload of {len(payload)} bytes, expected {TELEMETRY.size}"
            )
        return cls(*TELEMETRY.unpack(payload))


#: CSV columns (same order as :class:`Sample`).
CSV_COLUMNS = Sample._fields


def ack(request_type: int, data: bytes = b"") -> bytes:
    """ACK payload: the acknowledged type, then the type's data."""
    return bytes([request_type]) + data


def error(code: int, request_type: int, message: str, index: int = NO_PARAM) -> bytes:
    text = message.encode("utf-8")[:MAX_MESSAGE]
    return ERROR.pack(int(code), request_type & 0xFF, index & 0xFF) + text


class ErrorReply(NamedTuple):
    code: int
    request_type: int
    index: int
    message: str

    @classmethod
    def unpack(cls, payload: bytes) -> ErrorReply:
        if len(payload) < ERROR.size:
            return cls(0, 0, NO_PARAM, "malformed ERROR frame")
        code, req, idx = ERROR.unpack_from(payload)
        return cls(code, req, idx, payload[ERROR.size :].decode("utf-8", "replace"))
