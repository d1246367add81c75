"""Resumable long work: checkpoints of sweeps and tuners, and a clean stop on Ctrl-C.

A :class:`Checkpointer` keeps one file (a pickle, format ``fpic-checkpoint/1``) holding a
``key`` (what the run is: its options, so a checkpoint is never resumed into another run) and
one state per *part* (``"sweep"``, ``"cmaes"``, ``"gradient"``, ``"lm"``, ...). A loop calls
``save(part, step, state_fn)`` after each step; the state is written every ``every_s`` seconds
or every ``every_steps`` steps (and always when forced: at a stop), atomically (temporary file
and rename: a ``kill -9`` leaves the previous checkpoint whole), by process 0 only. On resume
``restore(part)`` gives the state back on every process (read by process 0, broadcast).
The key (:func:`args_key`) holds the options, an input file's content hash and the software
version; a part's state is checked before it is used (:func:`check_state`, :func:`malformed`).
A command holds its checkpoint's lock for the run (:func:`locked`, :func:`session`): a second
run given the same file is refused instead of overwriting it.

:class:`StopFlag` turns the first SIGINT (Ctrl-C) or SIGTERM into a request the loops honour
between steps (all processes agreeing on the step: :func:`tuning._distributed.any_process`); a
second one interrupts at once. The command then exits :func:`partial_status` (130 after Ctrl-C,
143 after SIGTERM).
"""

from __future__ import annotations

import contextlib
import contextvars
import fcntl
import functools
import hashlib
import os
import pickle
import signal
import time
from collections.abc import Callable, Mapping
from typing import Any

import fpic_jax as fj
from fpic_jax.command_line import handling_signals, raise_for_signal, signal_status
from fpic_jax.files import atomic_open, check_output_path

from . import _distributed as dist

FORMAT = "fpic-checkpoint/1"


def parse_every(text: str) -> tuple[float | None, int | None]:
    """``"30"`` / ``"30s"`` -> every 30 s; ``"5steps"`` -> every 5 steps; ``"0"`` every step."""
    t = str(text).strip()
    try:
        if t.endswith("steps"):
            n = int(t[:-5])
            if n < 1:
                raise ValueError
            return None, n
        v = float(t[:-1] if t.endswith("s") else t)
        if not (v >= 0 and v < float("inf")):
            raise ValueError
        return v, None
    except ValueError:
        raise ValueError(f"--checkpoint-every: expected seconds ≥ 0 (e.g. 60) or N steps "
                         f"(e.g. 10steps); got {text!r}") from None


class Checkpointer:
    """One checkpoint file: ``key`` (a mapping of plain values), states by part."""

    def __init__(self, path: str, *, key: Mapping[str, Any] | None = None,
                 every_s: float | None = 60.0, every_steps: int | None = None,
                 resume: bool = False):
        check_output_path(path, "--checkpoint")
        self.path = str(path)
        self.key = dict(key or {})
        self.every_s, self.every_steps = every_s, every_steps
        self.parts: dict[str, Any] = {}
        self._last = time.monotonic()
        self.writes = 0
        if resume:
            self._load()

    def _load(self) -> None:
        data = b""
        if dist.is_primary():
            if not os.path.exists(self.path):
                raise ValueError(f"--resume: no checkpoint {self.path}")
            with open(self.path, "rb") as f:
                data = f.read()
        data = dist.broadcast_bytes(data)
        try:
            doc = pickle.loads(data)
        except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
            raise ValueError(f"--resume: {self.path} is not a readable checkpoint ({exc})") \
                from None
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise ValueError(f"--resume: {self.path} is not an {FORMAT} checkpoint")
        saved, parts = doc.get("key", {}), doc.get("parts", {})
        if not (isinstance(saved, dict) and isinstance(parts, dict)):
            raise malformed(self.path, "its key and parts must be mappings")
        for k in sorted(set(saved) | set(self.key)):
            if saved.get(k) != self.key.get(k):
                raise ValueError(f"--resume: {self.path} is from another run: {k} was "
                                 f"{saved.get(k)!r}, now {self.key.get(k)!r}")
        self.parts = dict(parts)

    def restore(self, part: str) -> Any | None:
        """The state saved for ``part`` (None when there is none)."""
        return self.parts.get(part)

    def save(self, part: str, step: int, state_fn: Callable[[], Any], *,
             force: bool = False) -> bool:
        """Keep ``state_fn()`` for ``part`` and write the file if it is due (or ``force``)."""
        due = force
        if self.every_steps is not None:
            due = due or step % self.every_steps == 0
        if self.every_s is not None:
            due = due or time.monotonic() - self._last >= self.every_s
        if not due:
            return False
        self.parts[part] = state_fn()
        self._write()
        return True

    def _write(self) -> None:
        self._last = time.monotonic()
        if not dist.is_primary():
            return
        blob = pickle.dumps({"format": FORMAT, "key": self.key, "parts": self.parts},
                            protocol=pickle.HIGHEST_PROTOCOL)
        with atomic_open(self.path, "wb") as f:
            f.write(blob)
        self.writes += 1


def malformed(path, why: str, part: str | None = None) -> ValueError:
    """The error of a checkpoint whose header is right but whose content is not (``raise
    malformed(...)``): a command exits 2 with it, no traceback."""
    what = f"the state of {part!r}" if part else "its content"
    return ValueError(f"--resume: {path} is an {FORMAT} checkpoint but {what} is malformed "
                      f"({why}); start afresh without --resume (or remove the file)")


def check_state(path, part: str, saved, fields: Mapping[str, type | tuple]) -> dict:
    """``saved`` (a part's state) when it is a dict holding each of ``fields`` with its type;
    else :func:`malformed`."""
    if not isinstance(saved, dict):
        raise malformed(path, f"a {type(saved).__name__}, not a mapping", part)
    for name, kind in fields.items():
        if not isinstance(saved.get(name), kind):
            raise malformed(path, f"{name} is {type(saved.get(name)).__name__}", part)
    return saved


class _Null:
    """No checkpoint: nothing restored, nothing written."""

    path = None

    def restore(self, part):
        return None

    def save(self, part, step, state_fn, *, force=False):
        return False


NULL = _Null()
_current: contextvars.ContextVar = contextvars.ContextVar("fpic_checkpointer", default=NULL)
_stop: contextvars.ContextVar = contextvars.ContextVar("fpic_stop", default=None)


def current() -> Checkpointer | _Null:
    """The checkpointer of the running tuner or sweep (a no-op one by default)."""
    return _current.get()


@contextlib.contextmanager
def using(checkpointer: Checkpointer | None, stop: StopFlag | None = None):
    """Make ``checkpointer`` (and ``stop``) the current ones inside the block (None: keep)."""
    t1 = _current.set(checkpointer if checkpointer is not None else _current.get())
    t2 = _stop.set(stop if stop is not None else _stop.get())
    try:
        yield
    finally:
        _current.reset(t1)
        _stop.reset(t2)


class StopFlag:
    """A request to stop between steps; ``requested`` is this process's, :meth:`agreed` is
    every process's (a collective)."""

    def __init__(self):
        self.requested = False
        self.stopped = False  # a loop ended early because of it
        self.signum = signal.SIGINT  # what asked (a request without a signal reads as Ctrl-C)

    def request(self, signum: int = signal.SIGINT) -> None:
        self.requested = True
        self.signum = signum

    def agreed(self) -> bool:
        stop = dist.any_process(self.requested)
        self.stopped = self.stopped or stop
        return stop


def stopped() -> bool:
    """Whether a stop request has ended a loop of the running command."""
    s = _stop.get()
    return s is not None and s.stopped


def should_stop() -> bool:
    """Whether every process is to stop now (False without a stop flag; a collective with one
    on several processes)."""
    s = _stop.get()
    return s.agreed() if s is not None else False


def agreed_budget(budget: Callable[[int, float], bool]) -> Callable[[int, float], bool]:
    """``budget(step, now)`` that every process agrees on (go on only if all would), False
    too once a stop is requested (the stop flag then records that it ended the loop)."""

    def go_on(step: int, now: float) -> bool:
        s = _stop.get()
        asked = s is not None and s.requested
        if dist.process_count() == 1 and s is None:
            return bool(budget(step, now))
        done, asked = dist.any_process(not budget(step, now), asked)
        if asked and s is not None:
            s.stopped = True
        return not (done or asked)

    return go_on


#: The signal of the last stop request :func:`interruptible` saw (None: none yet).
_last_signal: list[int | None] = [None]


def partial_status() -> int:
    """The exit status of a command that stopped early and wrote partial results: 128 + the
    signal that asked (130 for Ctrl-C, also without a signal; 143 for SIGTERM)."""
    return signal_status(_last_signal[0] or signal.SIGINT)


@contextlib.contextmanager
def interruptible(flag: StopFlag | None = None):
    """Inside the block the first SIGINT or SIGTERM sets ``flag`` (the loops stop at their next
    step and the command writes what is done, marked partial, and exits
    :func:`partial_status`); a second one raises KeyboardInterrupt (``fpic_jax.Terminated`` for
    SIGTERM) at once. Outside the main thread nothing is installed."""
    flag = flag or StopFlag()
    _last_signal[0] = None

    def handler(signum, frame):
        if flag.requested:
            raise_for_signal(signum)
        flag.request(signum)
        _last_signal[0] = signum

    t = _stop.set(flag)
    try:
        with handling_signals((signal.SIGINT, signal.SIGTERM), handler):
            yield flag
    finally:
        _stop.reset(t)


def _lock_path(path: str) -> str:
    return str(path) + ".lock"


def _try_lock(path: str) -> int:
    """A descriptor of ``path``'s lock file, locked (``fcntl.flock``, exclusive) for this
    process; ``ValueError`` naming the holder when another run holds it."""
    lock = _lock_path(path)
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:  # a name at NAME_MAX, with ".lock" one too long; no access
            raise ValueError(f"--checkpoint {path}: cannot create its lock {lock} "
                             f"({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise ValueError(f"--checkpoint {path}: in use by another run (pid {holder}, its "
                             f"lock {lock}); give that run its own --checkpoint file, or wait "
                             "for it to end") from None
        try:  # the holder before us removed the file between our open and flock: again
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


@contextlib.contextmanager
def locked(path: str):
    """Hold ``path``'s checkpoint lock (the file ``<path>.lock``, ``fcntl.flock``) for the block:
    a second run given the same checkpoint is refused (``ValueError``) instead of overwriting
    it. The lock file holds the holder's pid and is removed at the end (a ``kill -9`` leaves it,
    unlocked: the next run takes it)."""
    fd = _try_lock(path)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(_lock_path(path))
        os.close(fd)


def check_unlocked(path: str) -> None:
    """``ValueError`` now, before any work, when another run holds ``path``'s lock."""
    with locked(path):
        pass


#: Options that may change between a run and its resumption.
RESUMABLE_CHANGES = ("steps", "time_budget", "out", "csv", "plot", "no_progress", "no_plots",
                     "checkpoint", "checkpoint_every", "resume", "processes", "distributed")


#: Options naming an input file: the key holds the file's content hash, not its path (a model
#: preset's name: its package file's).
INPUT_FILES = ("model",)


def file_hash(path: str) -> str:
    """``"sha256:<hex>"`` of the file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def args_key(args, command: str) -> dict[str, Any]:
    """A checkpoint key from a command's options: every option but those a resumed run may
    change (:data:`RESUMABLE_CHANGES`), an input file (:data:`INPUT_FILES`) by its content's
    hash, and the software's version (``fpic_jax.__version__``)."""
    out = {"command": command, "version": fj.__version__}
    for k, v in sorted(vars(args).items()):
        if k.startswith("_") or k in RESUMABLE_CHANGES or callable(v):
            continue
        out[k] = file_hash(fj.resolve_model(v)) if k in INPUT_FILES and v else v
    return out


def from_args(args, command: str) -> Checkpointer | None:
    """The :class:`Checkpointer` of ``--checkpoint``/``--checkpoint-every``/``--resume``."""
    if not getattr(args, "checkpoint", None):
        return None
    every_s, every_steps = parse_every(args.checkpoint_every)
    return Checkpointer(args.checkpoint, key=args_key(args, command), every_s=every_s,
                        every_steps=every_steps, resume=args.resume)


@contextlib.contextmanager
def session(args, command: str):
    """The block of a command's long work: :func:`interruptible`, the checkpoint of ``args``
    locked (:func:`locked`, by the process that writes it) and current (:func:`from_args`)."""
    path = getattr(args, "checkpoint", None)
    lock = locked(path) if path and dist.is_primary() else contextlib.nullcontext()
    with lock, interruptible(), using(from_args(args, command)):
        yield


def run_command(args, command: str, fn: Callable) -> Callable:
    """``fn`` to call inside :func:`session`: ``run_command(args, "tune", tune)(objective,
    ...)``."""

    @functools.wraps(fn)
    def call(*a, **kw):
        with session(args, command):
            return fn(*a, **kw)

    return call


def raise_stopped():
    """Raise what the last stop request's signal stands for (KeyboardInterrupt, or
    ``fpic_jax.Terminated`` after SIGTERM): a loop stopped before it had anything to report."""
    raise_for_signal(_last_signal[0] or signal.SIGINT)
