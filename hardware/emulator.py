"""The emulated rig: a board on a pseudo-terminal speaking PROTOCOL.md.

:class:`RigEmulator` opens a pty in raw mode and serves it from one thread: frames in, replies
and telemetry out, the core's motor scenario stepped a chunk at a time (:mod:`.rig_model`),
the watchdog, and the parameter storage file. ``realtime=False`` runs the experiment in virtual
time, as fast as the host reads the telemetry. ``controller="firmware"`` runs the C++ firmware
core as the emulated motor's controller (firmware in the loop) instead of the JAX core.

Connection ownership (PROTOCOL.md): each HELLO opens a session (its token in the reply), and a
COMMIT applies the staged set only when it names the current session and the number of values
staged in it; START's ACK carries a run token and only HEARTBEATs carrying it feed the
watchdog; every request's payload length is checked; ESTOP acts whatever else the frame says.
The storage file is locked for the emulator's life.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import math
import os
import select
import struct
import sys
import threading
import time
import tty
from collections.abc import Iterator
from typing import Any, NamedTuple

import fpic_jax as fj

from . import frames, messages
from .frames import Frame, FrameType
from .messages import ErrorCode, Flag, StorageState
from .params_table import (
    BUFFER,
    SCHEMA,
    ParamError,
    ParamTable,
    encode_schema,
    index_of,
    schema_hash,
)
from .rig_log import EventLog
from .storage import SlotStorage, StorageError

#: Output bytes held before fast mode waits for the host (and realtime mode drops telemetry).
OUT_HIGH_WATER = 64 * 1024
MAX_DURATION = 3600.0
#: Requests refused as BUSY while an experiment runs.
BUSY_TYPES = (FrameType.COMMIT, FrameType.LOAD, FrameType.START)
#: START's refusal while the ESTOP latch is set (app.hpp kEstoppedMessage).
ESTOPPED_MESSAGE = ("emergency stop latched: START refused until RESET (fpic rig reset), "
                    "after checking the rig")
#: Who computes the PWM: the JAX core, or the C++ firmware core through its C ABI.
CONTROLLERS = ("jax", "firmware", "firmware-due")


def check_plant_constants(plant) -> dict[str, float]:
    """``{name: value}`` of the emulated motor's constants, each a ``MotorParams`` field inside
    its registry interval; ``ValueError`` naming the bad one."""
    names = fj.PARAMS.names("plant", "dc-motor")
    out = {}
    for name, value in dict(plant or {}).items():
        if name not in names:
            raise ValueError(f"plant constant {name!r} is not one of the motor's: "
                             f"{', '.join(names)}")
        fj.check_param(name, float(value), f"plant.{name}")
        out[name] = float(value)
    return out


class EmulatedRig(NamedTuple):
    """What :func:`emulated_rig` yields."""

    emulator: RigEmulator  #: the board (its ``error``, ``ended``, ``table``, ... for tests)
    port: str  #: the pseudo-terminal's device path, for :class:`~.client.RigClient`
    client: Any  #: a :class:`~.client.RigClient` connected to ``port``, or None


@contextlib.contextmanager
def emulated_rig(storage: str, *, fresh: bool = False, timeout: float | None = None,
                 **options) -> Iterator[EmulatedRig]:
    """An emulated rig served from a thread on a pseudo-terminal, for the ``with`` block.

    ``storage``: the emulated EEPROM's file (``fresh``: removed first, a board on its factory
    gains); ``options``: the rest of :class:`RigEmulator`'s arguments (``load``,
    ``controller``, ``plant``, ...; its ``RuntimeError`` when a firmware controller cannot be
    built). ``timeout`` [s]: also connect a :class:`~.client.RigClient` with it (HELLO done);
    None: no client. On exit the client and the emulator are closed (the storage unlocked,
    the pty released); the emulator thread's failure, if any, is then in ``emulator.error``.
    """
    if fresh and os.path.exists(storage):
        os.remove(storage)
    emu = RigEmulator(storage, **options)
    try:
        port = emu.start()
        if timeout is None:
            yield EmulatedRig(emu, port, None)
            return
        from .client import RigClient

        with RigClient(port, timeout=timeout) as client:
            yield EmulatedRig(emu, port, client)
    finally:
        emu.close()


class RigEmulator:
    """The board. ``start()`` returns the device path; ``close()`` stops and releases the pty.

    Args:
        storage: path of the emulated EEPROM (created when missing), locked until ``close()``
            (``StorageLocked`` when another emulator holds it).
        load: spring load "none", "1" or "2".
        realtime: pace experiments by the wall clock (default: virtual time).
        schema: the parameter table's schema (tests pass a different one).
        controller: "jax" (the JAX core, default), "firmware" (the C++ core in double) or
            "firmware-due" (what the DUE sketch runs: float with the integer weighted sum);
            the C++ builds are made with g++ when first used (``RuntimeError`` naming the fix
            when they cannot be).
        plant: the emulated motor's physical constants that differ from the defaults, by name
            (``{"J": 0.026, "tau_c": 0.045}``: ``fpic_jax.MotorParams`` fields, checked against
            their registry intervals here): a rig that is not ours, to identify and tune on.
        log: a text stream for the event log (:mod:`.rig_log`: requests, START/END, ESTOP,
            the watchdog, stamped with rig time), or None.
    """

    def __init__(
        self,
        storage: str,
        load: str = "none",
        realtime: bool = False,
        schema=SCHEMA,
        controller: str = "jax",
        plant=None,
        log=None,
    ):
        if controller not in CONTROLLERS:
            raise ValueError(
                f"controller must be one of {', '.join(CONTROLLERS)}; got {controller!r}"
            )
        self.controller = controller
        self.plant = check_plant_constants(plant)
        self._firmware = None
        if controller == "firmware":
            from .firmware.bindings import load_library

            self._firmware = load_library()  # fail here, at start, not at the first START
        elif controller == "firmware-due":
            from .firmware.bindings import load_library

            self._firmware = load_library(variant="due")
        self.events = EventLog(log)  #: the event log (rig time: since this line)
        self._run_t0 = 0.0  # wall clock [s] at START
        self._next_report = 0.0  # experiment time [s] of the next RUN line
        self._dropped = 0  # telemetry frames the run dropped (realtime, a full output queue)
        self.load, self.realtime, self.schema = str(load), realtime, tuple(schema)
        self.table = ParamTable(self.schema)
        self.storage = SlotStorage(storage, len(self.schema))
        self.storage.lock()
        self._hash = schema_hash(self.schema)
        self._schema_bytes = encode_schema(self.schema)
        self.storage_state = self._boot_storage()
        self.estop_latched = False  #: set by every ESTOP; START refused until RESET clears it
        self.session = 0  #: the current session's token (0: none since boot)
        self._staged = 0  #: SETs staged since the session's HELLO, its last COMMIT or a LOAD
        self._run_token = 0  #: the running experiment's token
        self._tokens = 0
        self.reader = frames.FrameReader()
        self.experiment = None
        self.decimation = 1
        self.last_sample = None
        self._pending: list = []
        self.drop_replies = 0
        self.drop_telemetry: set[int] = set()  #: tests: steps whose samples the link loses
        self.received: collections.Counter = collections.Counter()  #: frames by type (tests)
        self._watchdog = 0.5
        self.ended: list[int] = []  #: end flags of each finished experiment (for tests)
        self._out = bytearray()
        self._last_reply: tuple[int, int, bytes] | None = None
        self._tx_seq = 0
        self._last_rx = time.monotonic()
        self._next_chunk = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.master = self.slave = -1
        self.path = ""
        self.error: BaseException | None = None

    def _boot_storage(self) -> StorageState:
        """Apply the usable stored set (:meth:`SlotStorage.choose`: this schema, passing the
        checks a wire request passes, the newest such), else keep the defaults, saying why on
        stderr; returns the :class:`StorageState` HELLO reports."""
        try:
            choice = self.storage.choose(self._hash, self.schema)
            state = StorageState(choice.state)
            if choice.stored is not None:
                self.table.replace(choice.stored.values, choice.stored.kernel)
        except StorageError:
            state = StorageState.CORRUPT
        if state in messages.STORAGE_WARNINGS:
            print(
                f"rig emulator: warning: storage {self.storage.path}: "
                f"{messages.STORAGE_WARNINGS[state]}; booted on {messages.booted_on(state)}",
                file=sys.stderr,
            )
        return state

    def _hello(self) -> bytes:
        """HELLO's payload: versions, the schema, the session and the storage state."""
        return messages.Hello(
            messages.FIRMWARE_VERSION,
            frames.PROTOCOL_VERSION,
            self._hash,
            frames.MAX_PAYLOAD,
            BUFFER,
            self._schema_bytes,
            self.session,
            self.storage_state,
            int(self.estop_latched),
        ).pack()

    def _next_token(self) -> int:
        """Session and run tokens: 1, 2, … 65535, 1, … (one counter since boot; never 0)."""
        self._tokens = self._tokens % 0xFFFF + 1
        return self._tokens

    # -- lifecycle -----------------------------------------------------------------------------

    def open(self) -> str:
        """Open the pty (raw mode) and queue the boot HELLO; returns the device path."""
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self._send(FrameType.HELLO, self._hello(), seq=0)
        return self.path

    def start(self) -> str:
        """Open the pty and serve it from a daemon thread; returns the device path."""
        path = self.open()
        self._thread = threading.Thread(target=self.serve, name="rig-emulator", daemon=True)
        self._thread.start()
        return path

    def close(self, timeout: float = 10.0) -> None:
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout)
        if self.experiment is not None and not (thread is not None and thread.is_alive()):
            self.experiment.close()  # free the firmware controller's slot
            self.experiment = None
        for fd in (self.master, self.slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self.slave = -1
        self.storage.close()

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.close()

    # -- main loop -----------------------------------------------------------------------------

    def serve(self) -> None:
        try:
            while not self._stop.is_set():
                self.poll()
        except BaseException as exc:  # noqa: BLE001 - kept for the test/CLI to report
            self.error = exc
            raise

    def _timeout(self) -> float:
        if self.experiment is None:
            return 0.05
        if not self.realtime:
            return 0.0 if len(self._out) < OUT_HIGH_WATER else 0.05
        return max(0.0, min(0.05, self._next_chunk - time.monotonic()))

    def poll(self) -> None:
        """One turn: read, answer, write, step the experiment, watch the host."""
        wlist = [self.master] if self._out else []
        readable, writable, _ = select.select([self.master], wlist, [], self._timeout())
        if readable:
            try:
                data = os.read(self.master, 4096)
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EIO):
                    raise
                data = b""
            if data:
                for frame in self.reader.feed(data):
                    self.handle(frame)
        if writable or self._out:
            self._flush()
        if self.experiment is not None:
            self._run()

    def _flush(self) -> None:
        try:
            n = os.write(self.master, self._out[:4096])
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EIO):
                raise
            n = 0
        del self._out[:n]

    def _send(self, type_: int, payload: bytes = b"", seq: int | None = None) -> bytes:
        if seq is None:
            seq, self._tx_seq = self._tx_seq, (self._tx_seq + 1) & 0xFFFF
        data = frames.make(seq, type_, payload)
        self._out += data
        return data

    # -- requests ------------------------------------------------------------------------------

    def handle(self, frame: Frame) -> None:
        """Answer one frame (every request gets an ACK or an ERROR echoing its seq)."""
        self.received[frame.type] += 1
        ours = frame.version == frames.PROTOCOL_VERSION
        if frame.type == FrameType.ESTOP and ours:
            self.events.event("ESTOP", seq=frame.seq, running=self.experiment is not None,
                              latched=self.estop_latched)
            self._end(Flag.ESTOP)  # at once, whatever else: a repeat, a bad payload
            self.estop_latched = True  # and it latches: START refused until RESET
        if frame.type == FrameType.HEARTBEAT:
            self._heartbeat(frame, ours)
            return
        if frame.type == FrameType.HELLO:
            self._last_reply = None  # a new session: never answer it from the old one's cache
        elif self._last_reply is not None and self._last_reply[:2] == (frame.seq, frame.type):
            if not self._drop():
                self._out += self._last_reply[2]  # a retry: same answer, no second effect
            self.events.event("REQUEST", type=frames.type_name(frame.type), seq=frame.seq,
                              reply="(repeat)")
            return
        kind, payload = self._answer(frame)
        if self.events:
            code = ErrorCode(payload[0]).name if kind == FrameType.ERROR else None
            self.events.event("REQUEST", type=frames.type_name(frame.type), seq=frame.seq,
                              reply=frames.type_name(kind), code=code)
        data = frames.make(frame.seq, kind, payload)
        if not self._drop():
            self._out += data
        self._last_reply = (frame.seq, frame.type, data)

    def _drop(self) -> bool:
        """Tests: lose the next ``drop_replies`` replies on the line (the rig still acts)."""
        if self.drop_replies > 0:
            self.drop_replies -= 1
            return True
        return False

    def _error(self, frame, code, message, index=messages.NO_PARAM):
        return FrameType.ERROR, messages.error(code, frame.type, message, index)

    def _heartbeat(self, frame: Frame, ours: bool) -> None:
        """Feed the watchdog, only from the run's owner: the token of START's ACK (no reply)."""
        if ours and self.experiment is not None and frame.payload == self._run_token_bytes():
            self._last_rx = time.monotonic()

    def _run_token_bytes(self) -> bytes:
        return messages.TOKEN.pack(self._run_token)

    def _answer(self, frame: Frame) -> tuple[int, bytes]:
        T = FrameType
        if frame.version != frames.PROTOCOL_VERSION:
            return self._error(
                frame,
                ErrorCode.BAD_VERSION,
                f"protocol version {frame.version} not supported "
                f"(this rig speaks {frames.PROTOCOL_VERSION})",
            )
        handlers = {
            T.HELLO: self._on_hello,
            T.SET: self._on_set,
            T.COMMIT: self._on_commit,
            T.GET: self._on_get,
            T.HASH: self._on_hash,
            T.SAVE: self._on_save,
            T.LOAD: self._on_load,
            T.START: self._on_start,
            T.STOP: self._on_stop,
            T.ESTOP: self._on_estop,
            T.KERNEL: self._on_kernel,
            T.KERNEL_GET: self._on_kernel_get,
            T.RESET: self._on_reset,
        }
        handler = handlers.get(frame.type)
        if handler is None:
            return self._error(
                frame,
                ErrorCode.UNKNOWN_TYPE,
                f"frame type {frames.type_name(frame.type)} is not a request",
            )
        size = messages.PAYLOAD_SIZES[frame.type]
        if frame.type == FrameType.KERNEL:
            why = messages.kernel_payload_error(frame.payload)
            if why:
                return self._error(frame, ErrorCode.BAD_PAYLOAD, why)
        elif len(frame.payload) != size:
            return self._error(
                frame,
                ErrorCode.BAD_PAYLOAD,
                f"{frames.type_name(frame.type)} payload must be {size} bytes, "
                f"got {len(frame.payload)}",
            )
        if frame.type in BUSY_TYPES and self.experiment is not None:
            return self._error(frame, ErrorCode.BUSY, "an experiment is running: STOP it first")
        try:
            return handler(frame)
        except ParamError as exc:
            code = ErrorCode.CROSS_CHECK if "/" in exc.name else ErrorCode.BAD_PARAM
            return self._error(frame, code, str(exc), exc.index)
        except StorageError as exc:
            return self._error(frame, ErrorCode.STORAGE, str(exc))

    def _on_hello(self, frame):
        """A new session: its token, the staging discarded."""
        self.session, self._staged = self._next_token(), 0
        self.table.discard()
        return FrameType.HELLO, self._hello()

    def _on_set(self, frame):
        index, value = messages.SET.unpack(frame.payload)
        self.table.stage(index, value)
        self._staged = (self._staged + 1) & 0xFFFF
        return FrameType.ACK, messages.ack(frame.type, frame.payload)

    def _session_error(self, frame, session: int, staged: int):
        """ERROR SESSION unless the COMMIT names the current session and its staged count."""
        if session != self.session:
            why = (f"COMMIT of session {session}, but session {self.session} holds the staged "
                   "values (another client said HELLO)")
        elif staged != self._staged:
            why = (f"COMMIT of {staged} staged value(s), but session {self.session} holds "
                   f"{self._staged} staged (another client's SETs)")
        else:
            return None
        return self._error(frame, ErrorCode.SESSION, why + ": nothing applied; reconnect")

    def _on_commit(self, frame):
        refused = self._session_error(frame, *messages.COMMIT.unpack(frame.payload))
        if refused:
            return refused
        try:
            self.table.commit()
        except ParamError as exc:  # every check at COMMIT is a cross-check (the kernel's too)
            return self._error(frame, ErrorCode.CROSS_CHECK, str(exc), exc.index)
        self._staged = 0
        return FrameType.ACK, messages.ack(frame.type, self.table.hash())

    def _on_kernel(self, frame):
        """Stage one chunk of a kernel (counted as one staged value: COMMIT applies it with
        the SETs of the session, or nothing)."""
        kind, n, offset, _ = messages.KERNEL.unpack_from(frame.payload)
        received = self.table.stage_kernel(kind, n, offset,
                                           messages.kernel_chunk_values(frame.payload))
        self._staged = (self._staged + 1) & 0xFFFF
        return FrameType.ACK, messages.ack(frame.type, messages.KERNEL_ACK.pack(kind, n, received))

    def _on_kernel_get(self, frame):
        """A chunk of the applied kernel from the requested offset."""
        (offset,) = messages.KERNEL_GET.unpack(frame.payload)
        kernel = self.table.kernel
        if offset > kernel.n:
            raise ParamError("kernel", f"offset {offset} beyond n = {kernel.n}")
        count = messages.kernel_get_count(kernel, offset, frames.MAX_PAYLOAD)
        return FrameType.ACK, messages.ack(frame.type, messages.kernel_chunk(kernel, offset, count))

    def _on_get(self, frame):
        values = self.table.applied
        data = bytes([len(values)]) + struct.pack(f"<{len(values)}d", *values)
        return FrameType.ACK, messages.ack(frame.type, data)

    def _on_hash(self, frame):
        return FrameType.ACK, messages.ack(frame.type, self.table.hash())

    def _on_save(self, frame):
        generation = self.storage.save(self._hash, self.table.applied, self.table.kernel,
                                       self.schema)
        self.storage_state = StorageState.OK
        return FrameType.ACK, messages.ack(
            frame.type, messages.STORED.pack(generation, self.table.hash())
        )

    def _on_load(self, frame):
        choice = self.storage.choose(self._hash, self.schema)
        stored = choice.stored
        if stored is None:
            raise StorageError(choice.why)
        self.table.replace(stored.values, stored.kernel)
        self._staged, self.storage_state = 0, StorageState.OK
        return FrameType.ACK, messages.ack(
            frame.type, messages.STORED.pack(stored.generation, self.table.hash())
        )

    def _experiment(self, kind: int, duration: float):
        """The experiment of the applied table, run by this rig's controller."""
        from .firmware.bindings import UnsupportedParameter
        from .rig_model import Experiment, FirmwareExperiment

        values, name = self.table.as_dict(), messages.EXPERIMENTS[kind]
        try:
            if name in fj.EXCITATIONS:  # open loop: no controller (the JAX plant and encoder)
                from .rig_model import OpenLoopExperiment

                return OpenLoopExperiment(values, name, duration, self.load, plant=self.plant)
            kernel = self.table.kernel  # the WSPD sum's (protocol 3)
            if self._firmware is not None:
                return FirmwareExperiment(values, name, duration, self.load, self._firmware,
                                          plant=self.plant, kernel=kernel)
            return Experiment(values, name, duration, self.load, plant=self.plant, kernel=kernel)
        except UnsupportedParameter as exc:
            try:
                index = index_of(self.schema, exc.name)
            except KeyError:
                index = messages.NO_PARAM
            raise ParamError(exc.name, exc.reason, index) from None
        except ValueError as exc:
            raise ParamError("experiment", f"cannot start: {exc}") from None

    def _on_start(self, frame):
        if self.estop_latched:
            return self._error(frame, ErrorCode.ESTOPPED, ESTOPPED_MESSAGE)
        kind, duration, decimation = messages.START.unpack(frame.payload)
        if kind >= len(messages.EXPERIMENTS):
            names = [f"{i} ({n})" for i, n in enumerate(messages.EXPERIMENTS)]
            raise ParamError("experiment", f"must be {', '.join(names[:-1])} or {names[-1]}, "
                                           f"got {kind}")
        if not (math.isfinite(duration) and 0 < duration <= MAX_DURATION):
            raise ParamError("duration", f"must be in (0, {MAX_DURATION:g}] s, got {duration:g}")
        if decimation < 1:
            raise ParamError("decimation", "must be ≥ 1")
        exp = self._experiment(kind, duration)
        try:
            self._pending = exp.advance()  # compiles here, before the ACK
        except BaseException:
            exp.close()
            raise
        self.experiment, self.decimation, self.last_sample = exp, decimation, None
        self._watchdog = self.table.as_dict()["watchdog_ms"] / 1000.0  # fixed while it runs
        self._next_chunk = time.monotonic()
        self._last_rx = time.monotonic()
        self._run_token = self._next_token()
        self._run_t0, self._next_report, self._dropped = time.monotonic(), 1.0, 0
        self.events.event("START", run=self._run_token, experiment=messages.EXPERIMENTS[kind],
                          duration=float(duration), decimation=decimation, steps=exp.n_steps,
                          mode="realtime" if self.realtime else "virtual")
        return FrameType.ACK, messages.ack(frame.type, self._run_token_bytes())

    def _on_stop(self, frame):
        self._end(Flag.STOPPED)
        return FrameType.ACK, messages.ack(frame.type)

    def _on_estop(self, frame):
        return FrameType.ACK, messages.ack(frame.type)  # handle() stopped the motor, latched

    def _on_reset(self, frame):
        """Clear the ESTOP latch (the ACK says whether it was set)."""
        was, self.estop_latched = self.estop_latched, False
        return FrameType.ACK, messages.ack(frame.type, messages.LATCH.pack(int(was)))

    # -- experiment ----------------------------------------------------------------------------

    def _end(self, reason: int) -> None:
        """Motor off; the last sample goes out with END and the reason."""
        if self.experiment is None:
            return
        last = self.last_sample or (self._pending[0] if self._pending else None)
        if last is None:  # stopped before the first step: report step 0 at rest
            last = messages.Sample(0, *([0.0] * 10), 0)
        last = last._replace(flags=last.flags | int(reason) | Flag.END)
        self._send(FrameType.TELEMETRY, last.pack())
        if self.events:
            self.events.event("END", reason=messages.flag_names(int(reason)), step=last.step,
                              t=float(last.t), rig_behind=self._rig_behind(last),
                              queued=len(self._out), dropped=self._dropped)
        self.ended.append(int(reason) | int(Flag.END))
        self.experiment.close()
        self.experiment = None
        self._pending = []

    def _report_progress(self) -> None:
        """The event log's RUN line, once per second of experiment time."""
        s = self.last_sample
        if not self.events or s is None or s.t < self._next_report:
            return
        self._next_report = math.floor(s.t) + 1.0
        self.events.event("RUN", step=s.step, t=float(s.t), rig_behind=self._rig_behind(s),
                          queued=len(self._out), dropped=self._dropped)

    def _rig_behind(self, sample) -> float | None:
        """Realtime: wall time since START minus the experiment time of ``sample`` [s]
        (negative: computed ahead); virtual time: None."""
        return time.monotonic() - self._run_t0 - float(sample.t) if self.realtime else None

    def _run(self) -> None:
        exp = self.experiment
        now = time.monotonic()
        if now - self._last_rx > self._watchdog:
            self.events.event("WATCHDOG", silent=now - self._last_rx, limit=self._watchdog)
            self._end(Flag.WATCHDOG)
            return
        if self.realtime:
            if now < self._next_chunk:
                return
        elif len(self._out) >= OUT_HIGH_WATER:
            return
        samples = self._pending or exp.advance()
        self._pending = []
        if self.realtime:
            self._next_chunk += len(samples) * exp.dt
        for s in samples:
            self.last_sample = s
            fault = s.flags & messages.FAULTS
            if fault:
                self._end(fault)
                return
            if s.step == exp.n_steps - 1:
                break  # the last sample goes out with END
            if s.step % self.decimation or s.step in self.drop_telemetry:
                continue
            if len(self._out) < 4 * OUT_HIGH_WATER:
                self._send(FrameType.TELEMETRY, s.pack())
            else:
                self._dropped += 1
        self._report_progress()
        if exp.done:
            self._end(0)
