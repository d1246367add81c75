"""Non-volatile storage of the parameter table, emulated as a file with two slots.

Each slot: ``magic "FPRS" | format u16 = 2 | generation u32 | schema hash 8s | count u16 |
count × f64 | kernel (kind u8, n u16, values) | CRC-32`` (format 1, firmware ≤ 1.1, had no
kernel: it reads as the paper kernel); slot k starts at k × :func:`slot_size` (room for the
largest kernel, 2000 f32 taps). SAVE overwrites the slot that does not hold the newest valid
set, with generation + 1, so a cut at any byte leaves the other slot, the last good set, readable.
LOAD returns the valid slot with the highest generation. An emulator holds its file with
:meth:`SlotStorage.lock`, so that two emulated rigs never share one (one rig's LOAD returned the
other's gains).
"""

from __future__ import annotations

import os
import struct
import zlib
from typing import NamedTuple

from .params_table import MAX_SOE, MAX_TAPS, RigKernel, unpack_kernel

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
        """The newest valid set, or ``None`` if nothing valid is stored."""
        valid = [s for s in self._slots() if s is not None and len(s.values) == self.count]
        return max(valid, key=lambda s: s.generation) if valid else None

    def save(self, schema_hash: bytes, values, kernel: RigKernel | None = None) -> int:
        """Write ``values`` and ``kernel`` into the older slot; returns the new generation."""
        slots = self._slots()
        gens = [s.generation if s is not None else -1 for s in slots]
        target = 0 if gens[0] < gens[1] else 1
        if gens[0] < 0 and gens[1] < 0:
            target = 0
        generation = max(gens) + 1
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
