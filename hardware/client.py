"""Host side: :class:`RigClient` talks to the board (or the emulator) over pyserial.

Usable as a context manager on a port path or any ``serial_for_url`` URL. Opening locks the
port (one client per port: another gets :class:`PortBusy`) and performs the handshake: flush
stale input, ask for HELLO (which opens this client's session), check the protocol version and
the parameter schema's hash against this host's. Every read and write has a timeout; a request
whose reply is lost or corrupt is resent with the same ``seq`` (the rig answers a repeat without
acting twice), at most ``retries`` times. Failures raise :class:`RigError` subclasses with
readable messages. :func:`send_estop` stops the motor from anywhere, lock or no lock.
"""

from __future__ import annotations

import collections
import errno
import os
import struct
import time
import warnings
from collections.abc import Iterator

import serial

try:
    import termios
except ImportError:  # not POSIX
    termios = None

from . import frames, messages
from .frames import FrameType
from .messages import ErrorCode, ErrorReply, Hello, Sample
from .params_table import SCHEMA, TableEntry, decode_schema, schema_hash


class RigError(RuntimeError):
    """Anything that went wrong talking to the rig."""


class RigTimeout(RigError):
    """No (valid) reply in time, after the retries."""


class RigRefused(RigError):
    """The rig answered ERROR: ``code``, ``param`` (name or None) and its ``message``."""

    def __init__(self, reply: ErrorReply, param: str | None):
        self.code, self.param, self.reason = reply.code, param, reply.message
        try:
            code = ErrorCode(reply.code).name
        except ValueError:
            code = f"error {reply.code}"
        what = frames.type_name(reply.request_type)
        super().__init__(f"rig refused {what} ({code}): {reply.message}")


class SchemaMismatch(RigError):
    """The rig's parameter table differs from the one this host was built for."""


class PortBusy(RigError):
    """Another client holds the port's lock."""


class OutcomeUnknown(RigError):
    """A request with an effect was sent but its reply never came: it may have acted."""


class RigWarning(UserWarning):
    """The rig works but says something is wrong (e.g. it booted on its defaults)."""


#: What a link that went away raises: pyserial's errors, the OS's, and on POSIX the termios
#: calls' own error (tcflush/tcdrain on a tty whose other end vanished: not an OSError).
_TERMIOS_ERRORS = (termios.error,) if termios else ()
LINK_ERRORS = (serial.SerialException, OSError, *_TERMIOS_ERRORS)


def _busy(exc: serial.SerialException) -> bool:
    """Whether opening failed on the port's lock (pyserial's ``exclusive``)."""
    return getattr(exc, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK)


def open_port(port: str, *, baudrate: int = 115200, write_timeout: float = 1.0):
    """The port opened and locked for this client alone; :class:`PortBusy` if another holds it."""
    try:
        return serial.serial_for_url(
            port, baudrate=baudrate, timeout=0.05, write_timeout=write_timeout, exclusive=True
        )
    except serial.SerialException as exc:
        if _busy(exc):
            raise PortBusy(f"port busy: another fpic client holds {port}") from None
        raise RigError(f"cannot open {port}: {exc}") from None
    except (OSError, ValueError, *_TERMIOS_ERRORS) as exc:
        raise RigError(f"cannot open {port}: {exc}") from None


class StepGaps:
    """Continuity of one run's telemetry: every ``decimation``-th step is sent, then the END
    sample; counts the gaps and the samples lost in them (a lossy or shared link)."""

    def __init__(self, decimation: int = 1):
        self.decimation, self.last, self.gaps, self.lost = int(decimation), -1, 0, 0

    def see(self, step: int) -> None:
        """Account for the sample of ``step`` (a repeated step, the END of a STOP, is fine)."""
        d = self.decimation
        missing = (step - 1) // d - self.last // d if step > self.last else 0
        if missing > 0:
            self.gaps += 1
            self.lost += missing
        self.last = max(self.last, step)

    def __bool__(self) -> bool:
        return self.lost > 0

    def __str__(self) -> str:
        return f"{self.lost} sample(s) lost in {self.gaps} gap(s)"


class Lag:
    """How far behind the rig this host reads a run's telemetry [s] (issue 23, item 7): per
    sample, the wall time since START's ACK minus the sample's experiment time ``t``, clamped
    at 0 (a rig in virtual time, or a chunk sent ahead, is not behind). ``max`` and ``at`` (its
    ``t``), ``last`` (at the END: how late the END, an ESTOP's included, reached this host)."""

    def __init__(self, clock=time.monotonic):
        self.clock, self.t0 = clock, clock()
        self.max = self.at = self.last = 0.0

    def see(self, t: float) -> float:
        """Account for a sample of experiment time ``t`` [s] read now; returns its lag."""
        lag = max(0.0, self.clock() - self.t0 - float(t))
        if lag > self.max:
            self.max, self.at = lag, float(t)
        self.last = lag
        return lag

    def __str__(self) -> str:
        return (f"up to {self.max:.2f} s behind the rig (at t = {self.at:.1f} s), "
                f"{self.last:.2f} s at the END")


#: ESTOP frames :func:`send_estop` sends, and the pause between them [s] (≈ 100 ms in all).
ESTOP_REPEAT, ESTOP_INTERVAL = 5, 0.025


def _estop_link(port: str, baudrate: int):
    """The port for sending only: locked and configured when free; when a client holds it, a
    plain write-only descriptor (no reconfiguration, no flush of the holder's input)."""
    try:
        return open_port(port, baudrate=baudrate)
    except PortBusy:
        try:
            return open(os.open(port, os.O_WRONLY | os.O_NOCTTY | os.O_NONBLOCK), "wb", 0)
        except OSError as exc:
            raise RigError(f"cannot open {port}: {exc}") from None


def send_estop(
    port: str, *, baudrate: int = 115200, repeat: int = ESTOP_REPEAT,
    interval: float = ESTOP_INTERVAL,
) -> int:
    """ESTOP at once, ``repeat`` times ``interval`` s apart: no handshake, no need of the port's
    lock (another client may hold it), no reply read (so it never eats that client's replies).
    Returns the frames sent."""
    frame = frames.DELIMITER + frames.make(_first_seq(), FrameType.ESTOP)
    link = _estop_link(port, baudrate)
    try:
        for k in range(repeat):
            if k:
                time.sleep(interval)
            try:
                link.write(frame)
            except LINK_ERRORS as exc:
                raise RigError(f"ESTOP to {port} failed: {exc}") from None
    finally:
        link.close()
    return repeat


def _first_seq() -> int:
    return int(time.monotonic() * 1000) & 0x7FFF


class RigClient:
    """A session with the rig. ``timeout``: seconds per reply; ``retries``: resends."""

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 115200,
        timeout: float = 1.0,
        retries: int = 3,
        schema=SCHEMA,
        handshake: bool = True,
    ):
        self.port, self.timeout, self.retries = port, float(timeout), int(retries)
        self.expected_schema = tuple(schema)
        self.reader = frames.FrameReader()
        self._frames: list[frames.Frame] = []
        self._telemetry: collections.deque = collections.deque(maxlen=100_000)
        self._seq = _first_seq()
        self.hello: Hello | None = None
        self.schema: tuple[TableEntry, ...] = ()
        self._staged = 0  # SETs acknowledged since HELLO, the last COMMIT or a LOAD
        self._run = b""  # the run token of the last START's ACK (HEARTBEATs carry it)
        self.gaps = StepGaps()  #: the telemetry continuity of the last experiment
        self.lag = Lag()  #: how far behind the rig this host read the last experiment
        self.link = open_port(port, baudrate=baudrate, write_timeout=self.timeout)
        try:
            if handshake:
                self.handshake()
        except BaseException:
            self.close()
            raise

    # -- lifecycle -----------------------------------------------------------------------------

    def close(self) -> None:
        try:
            self.link.close()
        except Exception:  # noqa: BLE001 - closing a dead link must not mask the real error
            pass

    def __del__(self):  # a client dropped without close() releases the port's lock
        if getattr(self, "link", None) is not None:
            self.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def handshake(self) -> Hello:
        """Flush stale input, HELLO, check protocol version and schema hash."""
        time.sleep(0.05)
        self._flush_input()
        payload = self.request(FrameType.HELLO, reply_type=FrameType.HELLO)
        try:
            hello = Hello.unpack(payload)
        except ValueError as exc:
            raise RigError(f"malformed HELLO from the rig: {exc}") from None
        if hello.protocol != frames.PROTOCOL_VERSION:
            raise RigError(
                f"the rig speaks protocol {hello.protocol}; this host speaks "
                f"{frames.PROTOCOL_VERSION}"
            )
        try:
            schema = decode_schema(hello.schema_bytes)
        except ValueError as exc:
            raise RigError(f"the rig's HELLO carries {exc}") from None
        if schema_hash(schema) != hello.schema_hash:
            raise RigError("the rig's schema does not match the hash it announces")
        mine = schema_hash(self.expected_schema)
        if hello.schema_hash != mine:
            ours = {p.name for p in self.expected_schema}
            theirs = {p.name for p in schema}
            diff = sorted(ours ^ theirs)
            detail = f" (names differing: {', '.join(diff)})" if diff else " (ranges or units)"
            raise SchemaMismatch(
                f"the rig's parameter schema {hello.schema_hash.hex()} differs from this "
                f"host's {mine.hex()}{detail}: update the firmware or the host software"
            )
        self.hello, self.schema, self._staged = hello, schema, 0
        if hello.storage in messages.STORAGE_WARNINGS:
            warnings.warn(
                f"the rig on {self.port} booted on "
                f"{messages.booted_on(hello.storage).replace('the defaults', 'its defaults')}: "
                f"{messages.STORAGE_WARNINGS[hello.storage]} (SAVE stores the applied set)",
                RigWarning,
                stacklevel=3,
            )
        return hello

    @property
    def session(self) -> int:
        """This client's session token (from its HELLO)."""
        return self.hello.session if self.hello is not None else 0

    # -- framing -------------------------------------------------------------------------------

    def _flush_input(self) -> None:
        try:
            self.link.reset_input_buffer()
        except LINK_ERRORS as exc:
            raise RigError(f"link to {self.port} lost: {exc}") from None
        self.reader.reset()
        self._frames.clear()
        self._telemetry.clear()

    def _write(self, data: bytes) -> None:
        try:
            self.link.write(data)
            self.link.flush()
        except serial.SerialTimeoutException:
            raise RigTimeout(f"writing to {self.port} timed out after {self.timeout:g} s") from None
        except LINK_ERRORS as exc:
            raise RigError(f"link to {self.port} lost: {exc}") from None

    def read_frame(self, timeout: float) -> frames.Frame | None:
        """The next valid frame, or ``None`` after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not self._frames:
            if time.monotonic() > deadline:
                return None
            try:
                data = self.link.read(max(1, self.link.in_waiting or 1))
            except LINK_ERRORS as exc:
                raise RigError(f"link to {self.port} lost: {exc}") from None
            if data:
                self._frames.extend(self.reader.feed(data))
        return self._frames.pop(0)

    def send(self, type_: int, payload: bytes = b"") -> int:
        """Send one frame without waiting; returns its seq."""
        self._seq = (self._seq + 1) & 0xFFFF
        self._write(frames.DELIMITER + frames.make(self._seq, type_, payload))
        return self._seq

    def request(
        self,
        type_: int,
        payload: bytes = b"",
        *,
        reply_type: int = FrameType.ACK,
        timeout: float | None = None,
    ) -> bytes:
        """Send and wait for the reply echoing its seq; resend on silence; raise on ERROR."""
        timeout = self.timeout if timeout is None else timeout
        self._seq = (self._seq + 1) & 0xFFFF
        # A leading delimiter ends any partial frame a cut left on the line.
        data = frames.DELIMITER + frames.make(self._seq, type_, payload)
        for _ in range(self.retries + 1):
            self._write(data)
            deadline = time.monotonic() + timeout
            while (left := deadline - time.monotonic()) > 0:
                f = self.read_frame(left)
                if f is not None and f.type == FrameType.TELEMETRY:
                    self._telemetry.append(f)  # for telemetry(), e.g. the END of an ESTOP
                    continue
                if f is None or f.seq != self._seq:
                    continue  # stale telemetry, an old reply
                if f.type == FrameType.ERROR:
                    reply = ErrorReply.unpack(f.payload)
                    if reply.request_type != type_:
                        continue  # another request's (e.g. another process's) with this seq
                    raise RigRefused(reply, self._param_name(reply.index))
                if f.type == reply_type:
                    if reply_type == FrameType.ACK:
                        if not f.payload or f.payload[0] != type_:
                            continue
                        return f.payload[1:]
                    return f.payload
        name = frames.type_name(type_)
        raise RigTimeout(
            f"no reply to {name} from {self.port} after {self.retries + 1} tries "
            f"of {timeout:g} s (is the rig connected and powered?)"
        )

    def _param_name(self, index: int) -> str | None:
        return self.schema[index].name if index < len(self.schema) else None

    # -- parameters ----------------------------------------------------------------------------

    def index(self, name: str) -> int:
        for i, p in enumerate(self.schema):
            if p.name == name:
                return i
        raise ValueError(
            f"the rig has no parameter {name!r}; it has {', '.join(p.name for p in self.schema)}"
        )

    def set(self, name: str, value: float) -> None:
        """Stage one value (applied only by :meth:`commit`)."""
        payload = messages.SET.pack(self.index(name), float(value))
        echo = self.request(FrameType.SET, payload)
        if echo != payload:
            raise RigError(f"the rig acknowledged SET {name} with a different value")
        self._staged = (self._staged + 1) & 0xFFFF

    def commit(self) -> bytes:
        """Apply this session's staged set, all of it or nothing (ERROR SESSION when another
        client's HELLO or SETs came between); returns the applied table's hash."""
        payload = messages.COMMIT.pack(self.session, self._staged)
        digest = self._acting(FrameType.COMMIT, payload, self.timeout)
        self._staged = 0
        return digest

    def _acting(self, type_: int, payload: bytes, timeout: float) -> bytes:
        """A request with an effect: a lost link or reply means its outcome is unknown."""
        try:
            return self.request(type_, payload, timeout=timeout)
        except RigRefused:
            raise
        except RigError as exc:
            name = frames.type_name(type_)
            raise OutcomeUnknown(
                f"{name} outcome unknown: it was sent to {self.port} but no reply came ({exc}); "
                f"the rig may have acted: check `fpic rig get` (and repeat the {name}: it is "
                "harmless twice)"
            ) from None

    def get(self) -> dict[str, float]:
        """The applied values by name."""
        data = self.request(FrameType.GET)
        n = data[0] if data else 0
        if n != len(self.schema) or len(data) != 1 + 8 * n:
            raise RigError(f"malformed GET reply ({len(data)} bytes)")
        values = struct.unpack(f"<{n}d", data[1:])
        return {p.name: v for p, v in zip(self.schema, values, strict=True)}

    def table_hash(self) -> bytes:
        return self.request(FrameType.HASH)

    def set_kernel(self, kernel) -> None:
        """Stage the WSPD sum's kernel (a :class:`~.params_table.RigKernel`) in KERNEL chunks,
        applied with the staged values by :meth:`commit` (each chunk counts as one staged
        value). Checked here first, as the rig checks it (values, K/M limits)."""
        from .params_table import KERNEL_KINDS, ParamTable, kernel_chunks

        probe = ParamTable(self.schema)
        for offset, count in kernel_chunks(kernel, self.hello.max_payload):
            vals = kernel.values()[offset : offset + count]
            probe.stage_kernel(KERNEL_KINDS.index(kernel.kind), kernel.n, offset, vals)
        for offset, count in kernel_chunks(kernel, self.hello.max_payload):
            payload = messages.kernel_chunk(kernel, offset, count)
            ack = self.request(FrameType.KERNEL, payload)
            if ack != messages.KERNEL_ACK.pack(KERNEL_KINDS.index(kernel.kind), kernel.n,
                                               offset + count):
                raise RigError("the rig acknowledged a KERNEL chunk with other counts")
            self._staged = (self._staged + 1) & 0xFFFF

    def get_kernel(self):
        """The applied kernel (a :class:`~.params_table.RigKernel`), read in chunks."""
        from .params_table import KERNEL_KINDS, RigKernel

        values, offset, kind, n = [], 0, None, None
        while True:
            data = self.request(FrameType.KERNEL_GET, messages.KERNEL_GET.pack(offset))
            if len(data) < messages.KERNEL.size:
                raise RigError(f"malformed KERNEL_GET reply ({len(data)} bytes)")
            k, total, at, count = messages.KERNEL.unpack_from(data)
            if k >= len(KERNEL_KINDS) or at != offset or (kind is not None and
                                                          (k, total) != (kind, n)):
                raise RigError("malformed KERNEL_GET reply (kind, n or offset)")
            kind, n = k, total
            chunk = messages.kernel_chunk_values(data)
            if len(chunk) != count or (count == 0 and offset < n):
                raise RigError("malformed KERNEL_GET reply (values)")
            values += chunk
            offset += count
            if offset >= n:
                return RigKernel.make(KERNEL_KINDS[kind], values)

    def save(self) -> int:
        """Persist the applied set; returns the storage generation."""
        return messages.STORED.unpack(self._acting(FrameType.SAVE, b"", 5 * self.timeout))[0]

    def load(self) -> int:
        """Restore the saved set (the staging too); returns its storage generation."""
        data = self._acting(FrameType.LOAD, b"", 5 * self.timeout)
        self._staged = 0
        return messages.STORED.unpack(data)[0]

    # -- experiments ---------------------------------------------------------------------------

    def start(self, experiment: str, duration: float, decimation: int = 1) -> None:
        if experiment not in messages.EXPERIMENTS:
            raise ValueError(f"experiment must be one of {', '.join(messages.EXPERIMENTS)}")
        payload = messages.START.pack(messages.EXPERIMENTS.index(experiment), duration, decimation)
        # The board builds and compiles the loop before it answers.
        token = self.request(FrameType.START, payload, timeout=max(60.0, self.timeout))
        if len(token) != messages.TOKEN.size:
            raise RigError(f"malformed START reply ({len(token)} bytes of run token)")
        self._run, self.gaps, self.lag = token, StepGaps(decimation), Lag()

    def stop(self) -> None:
        self.request(FrameType.STOP)

    def estop(self) -> None:
        """ESTOP within this session (acknowledged); from elsewhere use :func:`send_estop`."""
        self.request(FrameType.ESTOP)

    def reset(self) -> bool:
        """Clear the rig's ESTOP latch (protocol 4: after an ESTOP, START is refused until
        RESET); returns whether it was set."""
        data = self.request(FrameType.RESET)
        if len(data) != messages.LATCH.size:
            raise RigError(f"malformed RESET reply ({len(data)} bytes)")
        return bool(messages.LATCH.unpack(data)[0])

    def heartbeat(self) -> None:
        """Feed the watchdog of the experiment this client started (its run token)."""
        self.send(FrameType.HEARTBEAT, self._run)

    def telemetry(
        self, *, heartbeat_s: float = 0.1, idle_timeout: float = 5.0, heartbeat: bool = True
    ) -> Iterator[Sample]:
        """Samples until the one flagged END (heartbeats sent meanwhile); the step continuity
        lands in :attr:`gaps` (a :class:`StepGaps`), how late they were read in :attr:`lag`
        (a :class:`Lag`)."""
        last_beat = last_rx = time.monotonic()
        while True:
            now = time.monotonic()
            if heartbeat and now - last_beat >= heartbeat_s:
                self.heartbeat()
                last_beat = now
            if self._telemetry:
                f = self._telemetry.popleft()
            else:
                f = self.read_frame(min(heartbeat_s, 0.05))
            if f is None:
                if time.monotonic() - last_rx > idle_timeout:
                    raise RigTimeout(f"no telemetry from {self.port} for {idle_timeout:g} s")
                continue
            if f.type != FrameType.TELEMETRY:
                continue
            last_rx = time.monotonic()
            try:
                sample = Sample.unpack(f.payload)
            except ValueError:
                continue
            self.gaps.see(sample.step)
            self.lag.see(sample.t)
            yield sample
            if sample.flags & messages.Flag.END:
                return
