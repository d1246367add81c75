"""Non-volatile storage of the parameter table, emulated as a file with two slots.

Each slot: ``magic "FPRS" | format u16 = 2 | generation u32 | schema hash 8s | count u16 |
count × f64 | kernel (kind u8, n u16, values) | CRC-32`` (format 1, firmware ≤ 1.1, had no
kernel: it reads as the paper kernel); slot k starts at k × :func:`slot_size` (room for the
largest kernel, 2000 f32 taps). Generations count mod 2³² (:func:`newer`: 0 follows
0xFFFFFFFF). Boot and LOAD take the **usable** slot (CRC valid, this schema, values and kernel
passing the checks a wire request passes) with the newest generation (:meth:`SlotStorage.choose`);
SAVE overwrites the other slot, with the generation after the newest valid one, so that a cut at
any byte leaves the last good set of this schema readable. An emulator holds its file with
:meth:`SlotStorage.lock`, so that two emulated rigs never share one (one rig's LOAD returned the
other's gains).
"""

from __future__ import annotations

import os
import struct
import zlib
from typing import NamedTuple

from .messages import StorageState
from .params_table import MAX_SOE, MAX_TAPS, ParamError, RigKernel, check_all, unpack_kernel

MAGIC = b"FPRS"
FORMAT = 2
_HEAD = struct.Struct("<4sHI8sH")
#: Bytes of the largest kernel (kind, n, then 2000 f32 taps or 32 × 2 f64).
MAX_KERNEL = 3 + max(4 * MAX_TAPS, 16 * MAX_SOE)


class Stored(NamedTuple):
    generation: int
    schema_hash: bytes
    values: tuple[float, ...]
    kernel: RigKernel = RigKernel()


class Choice(NamedTuple):
    """What :meth:`SlotStorage.choose` found: the usable set (or None), its slot (-1: none),
    the :class:`~.messages.StorageState` HELLO reports, and, when nothing is usable, why
    (LOAD's refusal)."""

    stored: Stored | None
    slot: int
    state: int
    why: str


NOTHING_STORED = "nothing valid is stored (SAVE first)"
OTHER_SCHEMA = "the stored set was written for another parameter schema"
ERASED = b"\xff"
GENERATIONS = 1 << 32  #: generations count mod 2^32 (u32 on the wire and in the slot)


def newer(a: int, b: int) -> bool:
    """Whether generation ``a`` is newer than ``b``: serial-number order mod 2³² (RFC 1982),
    so that 0 follows 0xFFFFFFFF (storage.hpp newer)."""
    d = (a - b) % GENERATIONS
    return 0 < d < GENERATIONS // 2


def next_generation(g: int) -> int:
    """The generation after ``g``: g + 1 mod 2³² (0xFFFFFFFF is followed by 0)."""
    return (g + 1) % GENERATIONS


class StorageError(OSError):
    """Nothing valid stored, or the file cannot be written."""


class StorageLocked(StorageError):
    """Another emulator holds the storage file."""


def slot_size(count: int) -> int:
    """Bytes reserved per slot for ``count`` values (and the largest kernel)."""
    return _HEAD.size + 8 * count + MAX_KERNEL + 4


def pack_slot(generation: int, schema_hash: bytes, values,
              kernel: RigKernel | None = None) -> bytes:
    """One slot's :func:`slot_size` bytes (0xFF after the CRC, as erased flash)."""
    body = _HEAD.pack(MAGIC, FORMAT, generation, schema_hash, len(values))
    body += struct.pack(f"<{len(values)}d", *values)
    body += (RigKernel() if kernel is None else kernel).pack()
    return (body + struct.pack("<I", zlib.crc32(body))).ljust(slot_size(len(values)), b"\xff")


def unpack_slot(data: bytes) -> Stored | None:
    """The slot's content, or ``None`` if it is blank, torn or corrupt."""
    if len(data) < _HEAD.size + 4:
        return None
    magic, fmt, gen, shash, count = _HEAD.unpack_from(data)
    end = _HEAD.size + 8 * count
    if magic != MAGIC or fmt not in (1, FORMAT) or len(data) < end + 4:
        return None
    kernel, n = RigKernel(), 0
    if fmt == FORMAT:
        try:
            kernel, n = unpack_kernel(data[end : len(data) - 4])
        except ValueError:
            return None
    size = end + n + 4
    body, (crc,) = data[: size - 4], struct.unpack_from("<I", data, size - 4)
    if zlib.crc32(body) != crc:
        return None
    return Stored(gen, shash, struct.unpack_from(f"<{count}d", data, _HEAD.size), kernel)


class SlotStorage:
    """Two CRC-checked slots in ``path`` (created blank when missing), for ``count`` values.

    ``write_limit`` (tests): the next save writes only that many bytes, then fails, as a power
    cut mid-write would.
    """

    def __init__(self, path: str, count: int):
        self.path, self.count, self.size = str(path), count, slot_size(count)
        self.write_limit: int | None = None
        self._lock = None
        if not os.path.exists(self.path):
            with open(self.path, "wb") as f:
                f.write(b"\xff" * 2 * self.size)

    def lock(self) -> None:
        """Hold the file exclusively until :meth:`close`; :class:`StorageLocked` when another
        holder (an emulator in this or another process) has it."""
        import fcntl

        f = open(self.path, "rb")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.close()
            raise StorageLocked(
                f"storage {self.path} is in use by another rig emulator: give each emulator "
                "its own file (--storage)"
            ) from None
        self._lock = f

    def close(self) -> None:
        """Release the lock (if held)."""
        lock, self._lock = self._lock, None
        if lock is not None:
            lock.close()

    def _read(self) -> bytes:
        try:
            with open(self.path, "rb") as f:
                return f.read()
        except OSError as exc:
            raise StorageError(f"cannot read {self.path}: {exc.strerror}") from None

    def _slots(self) -> list[Stored | None]:
        data = self._read()
        return [unpack_slot(data[k * self.size : (k + 1) * self.size]) for k in (0, 1)]

    def blank(self) -> bool:
        """Whether both slots are erased (every byte 0xFF): nothing was ever saved."""
        return self._read()[: 2 * self.size] == b"\xff" * (2 * self.size)

    def load(self) -> Stored | None:
        """The newest CRC-valid set of ``count`` values whatever its schema, or ``None``."""
        valid = [s for s in self._slots() if s is not None and len(s.values) == self.count]
        best = None
        for s in valid:
            if best is None or newer(s.generation, best.generation):
                best = s
        return best

    def choose(self, schema_hash: bytes, schema) -> Choice:
        """What boot and LOAD take (PROTOCOL.md, *Storage*): the **usable** slot (CRC valid,
        this ``schema_hash`` and count, values and kernel passing :func:`check_all` against
        ``schema``, as a wire request's would) with the newest generation; its state for
        HELLO (``PREVIOUS`` when the other slot is written and newer or corrupt: the latest
        save lost), or why nothing is usable (LOAD's refusal)."""
        data = self._read()
        raw = [data[k * self.size : (k + 1) * self.size] for k in (0, 1)]
        slots = [unpack_slot(r) for r in raw]
        usable, failed = [False, False], [None, None]
        for k, s in enumerate(slots):
            if s is not None and s.schema_hash == schema_hash and len(s.values) == self.count:
                try:
                    check_all(schema, s.values, s.kernel)
                    usable[k] = True
                except ParamError as exc:
                    failed[k] = str(exc)
        if not any(usable):
            return Choice(None, -1, *_refusal(raw, slots, failed))
        best = 1 if usable[1] and (not usable[0] or newer(slots[1].generation,
                                                            slots[0].generation)) else 0
        other, gen = slots[1 - best], slots[best].generation
        if other is None:
            lost = raw[1 - best] != ERASED * self.size and not _header_older(raw[1 - best], gen)
        else:
            lost = newer(other.generation, gen)
        return Choice(slots[best], best, StorageState.PREVIOUS if lost else StorageState.OK, "")

    def save(self, schema_hash: bytes, values, kernel: RigKernel | None = None,
             schema=None) -> int:
        """Write ``values`` and ``kernel`` into the slot that does not hold the usable set (of
        :meth:`choose` with ``schema``; the last good set of this schema is kept), with the
        generation after the newest CRC-valid one (mod 2³²; 0 first); returns it."""
        slots = self._slots()
        keep = self.choose(schema_hash, schema).slot if schema is not None else -1
        gens = [s.generation if s is not None else None for s in slots]
        if gens[0] is None or gens[1] is None:
            newest = 1 if gens[0] is None else 0  # (both blank or corrupt: slot 0 written)
        else:
            newest = 1 if newer(gens[1], gens[0]) else 0
        target = 1 - (keep if keep >= 0 else newest)
        generation = 0 if gens[newest] is None else next_generation(gens[newest])
        image = pack_slot(generation, schema_hash, tuple(values), kernel)
        limit, self.write_limit = self.write_limit, None
        try:
            with open(self.path, "r+b") as f:
                f.seek(target * self.size)
                f.write(image if limit is None else image[:limit])
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            raise StorageError(f"cannot write {self.path}: {exc.strerror}") from None
        if limit is not None:
            raise StorageError(f"write cut after {limit} of {len(image)} bytes")
        return generation


def _header_older(raw: bytes, generation: int) -> bool:
    """Whether a slot that fails its checks still names itself older than ``generation`` in
    its header (rot of the older set, not a lost newer save)."""
    if len(raw) < _HEAD.size:
        return False
    magic, fmt, gen, _, _ = _HEAD.unpack_from(raw)
    return magic == MAGIC and fmt in (1, FORMAT) and newer(generation, gen)


def _refusal(raw, slots, failed) -> tuple[int, str]:
    """The storage state and LOAD's message when no slot is usable."""
    if all(r == ERASED * len(r) for r in raw):
        return StorageState.BLANK, NOTHING_STORED
    if any(s is not None and f is None for s, f in zip(slots, failed, strict=True)):
        return StorageState.OTHER_SCHEMA, OTHER_SCHEMA
    reasons = [(s.generation, k) for k, s in enumerate(slots) if failed[k] is not None]
    if reasons:
        k = reasons[0][1]
        if len(reasons) == 2 and newer(reasons[1][0], reasons[0][0]):
            k = reasons[1][1]
        return StorageState.CORRUPT, f"the stored set fails the rig's checks: {failed[k]}"
    return StorageState.CORRUPT, NOTHING_STORED
