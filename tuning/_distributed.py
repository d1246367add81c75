"""Several processes under ``jax.distributed``: start-up, a launcher, and the few collectives
the sweeps and the tuners need.

Three ways to start a run on several processes (hosts or GPUs):

* ``fpic sweep ... --processes N`` (or ``fpic tune``): :func:`launch` spawns N copies of the
  same command on this host, each with ``FPIC_COORDINATOR`` / ``FPIC_NUM_PROCESSES`` /
  ``FPIC_PROCESS_ID`` set and a free port of 127.0.0.1; it waits for all of them and, when one
  dies, stops the others and names the dead one.
* those three variables set by hand (or a script) on each host: ``FPIC_COORDINATOR=host:port``.
* ``--distributed`` under SLURM or Open MPI (``srun``/``mpirun``): ``jax.distributed.initialize()``
  without arguments detects the cluster.

Every process computes the same points (or the same population) from the same arguments; each
evaluates its block of the batch (on its own devices) and the results are gathered
(``process_allgather``) so every process holds the whole; a block runs the very program a
single process runs, so a sweep's results are bit for bit those of one process. Only process 0
writes files and prints. A process that dies is detected by the coordination service's
heartbeat (``FPIC_HEARTBEAT_TIMEOUT`` seconds, default 30): the others stop with JAX's error
naming the task, and under the launcher they are stopped at once.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

ENV_COORDINATOR = "FPIC_COORDINATOR"
ENV_NUM_PROCESSES = "FPIC_NUM_PROCESSES"
ENV_PROCESS_ID = "FPIC_PROCESS_ID"
ENV_HEARTBEAT = "FPIC_HEARTBEAT_TIMEOUT"
#: "all": the launcher shows every worker's stdout (default: process 0's only).
ENV_WORKER_OUTPUT = "FPIC_WORKER_OUTPUT"
#: Seconds a process may miss heartbeats before the others treat it as dead.
HEARTBEAT_TIMEOUT = 30
#: Seconds the processes wait for each other at start-up.
INIT_TIMEOUT = 120
#: Exit statuses of a worker stopped by Ctrl-C (130) or SIGTERM (143), partial results written.
INTERRUPTED = (130, 143)
#: Environment variable: the most ``--processes`` a launcher on this host may start (default:
#: the cores this process may run on). A cluster's processes are started by its own launcher
#: (``--distributed`` under srun / mpirun), which this cap does not limit.
ENV_MAX_PROCESSES = "FPIC_MAX_PROCESSES"
#: Bytes one worker process holds before its share of the batch: Python, JAX and XLA's
#: runtime and one compiled closed loop (measured: 390 MB peak RSS of ``fpic simulate --set
#: T=1`` on CPU).
WORKER_BYTES = 400 * 2**20

_initialized = False


def _env_int(name: str, lo: int) -> int:
    text = os.environ[name]
    try:
        v = int(text)
    except ValueError:
        v = lo - 1
    if v < lo:
        raise ValueError(f"${name} must be an integer ≥ {lo}; got {text!r}")
    return v


def worker_env() -> bool:
    """Whether this process was started as one of several (``FPIC_PROCESS_ID`` is set)."""
    return ENV_PROCESS_ID in os.environ


def initialize(distributed: bool = False) -> int:
    """Join the processes of this run, before any JAX computation; returns their number.

    With ``FPIC_PROCESS_ID`` set (the launcher, or by hand): ``FPIC_COORDINATOR`` (host:port of
    process 0) and ``FPIC_NUM_PROCESSES`` are required. Else with ``distributed=True``:
    ``jax.distributed.initialize()`` detects SLURM / Open MPI. Else nothing (one process).
    CPU collectives go through gloo.
    """
    global _initialized
    if _initialized:
        import jax

        return jax.process_count()
    manual = worker_env()
    if not (manual or distributed):
        return 1
    import jax

    heartbeat = _env_int(ENV_HEARTBEAT, 1) if ENV_HEARTBEAT in os.environ else HEARTBEAT_TIMEOUT
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    kw = {"initialization_timeout": INIT_TIMEOUT, "heartbeat_timeout_seconds": heartbeat}
    if manual:
        for name in (ENV_COORDINATOR, ENV_NUM_PROCESSES):
            if name not in os.environ:
                raise ValueError(f"${ENV_PROCESS_ID} is set but ${name} is not")
        n = _env_int(ENV_NUM_PROCESSES, 1)
        i = _env_int(ENV_PROCESS_ID, 0)
        if i >= n:
            raise ValueError(f"${ENV_PROCESS_ID} ({i}) must be < ${ENV_NUM_PROCESSES} ({n})")
        jax.distributed.initialize(coordinator_address=os.environ[ENV_COORDINATOR],
                                   num_processes=n, process_id=i, **kw)
    else:
        try:
            jax.distributed.initialize(**kw)
        except (ValueError, RuntimeError) as exc:
            raise ValueError(f"--distributed: no cluster found to join ({exc}); under SLURM "
                             f"run with srun, under Open MPI with mpirun, or set "
                             f"${ENV_COORDINATOR}, ${ENV_NUM_PROCESSES} and "
                             f"${ENV_PROCESS_ID}") from None
    _initialized = True
    return jax.process_count()


def process_index() -> int:
    """This process's index (0 when alone)."""
    if not _initialized:
        return 0
    import jax

    return jax.process_index()


def process_count() -> int:
    if not _initialized:
        return 1
    import jax

    return jax.process_count()


def is_primary() -> bool:
    """Whether this process writes files and prints (process 0)."""
    return process_index() == 0


def any_process(*flags: bool):
    """Each flag OR-ed over the processes (a bool, or a tuple for several flags); a collective:
    every process must call it at the same point."""
    out = np.array([bool(f) for f in flags])
    if process_count() > 1:
        from jax.experimental import multihost_utils

        out = np.any(np.asarray(multihost_utils.process_allgather(out)).reshape(-1, out.size),
                     axis=0)
    return bool(out[0]) if out.size == 1 else tuple(bool(v) for v in out)


def broadcast_bytes(data: bytes | None) -> bytes:
    """Process 0's ``data`` on every process (others pass anything)."""
    if process_count() == 1:
        return data or b""
    from jax.experimental import multihost_utils

    raw = np.frombuffer(data or b"", np.uint8) if is_primary() else np.zeros(0, np.uint8)
    n = int(multihost_utils.broadcast_one_to_all(np.array(raw.size, np.int64)))
    buf = np.zeros(n, np.uint8)
    if is_primary():
        buf[:] = raw
    return bytes(np.asarray(multihost_utils.broadcast_one_to_all(buf)))


def batch_evaluator(fn: Callable, example, devices=None) -> Callable:
    """A host function ``f(X (P, ...)) -> outputs`` (numpy pytrees, leading axis P) of the
    batch function ``fn``, compiled once for the shape of ``example``.

    Several processes: each evaluates its block of ``ceil(P / processes)`` rows (the last ones
    padded with copies of the last row) and the outputs are gathered, so every process holds
    them all. A block runs the same program as one process would run on those rows, so results
    are bit for bit those of a one-process run made of blocks of that size (a sweep's
    ``chunk``). Within a process, the block is split over its devices (``devices``: these
    devices, e.g. several GPUs; default its local devices, one: plain ``jax.jit``), each
    running its own copy of the one-device program on its rows: the same bits as one device.
    """
    import jax
    import jax.numpy as jnp

    example = np.asarray(example)
    P, n_proc = example.shape[0], process_count()
    me = process_index()
    if devices is not None:
        devices = [d for d in devices if d.process_index == jax.process_index()]
        if not devices:
            raise ValueError("devices must hold at least one JAX device of this process")
    local = list(devices) if devices is not None else list(jax.local_devices())
    block = int(math.ceil(P / n_proc))
    block = int(math.ceil(block / len(local)) * len(local))
    shape = (block, *example.shape[1:])
    if devices is None and len(local) == 1:
        compiled = jax.jit(fn).lower(jax.ShapeDtypeStruct(shape, example.dtype)).compile()
        put = jnp.asarray
    else:
        from concurrent.futures import ThreadPoolExecutor

        from jax.sharding import SingleDeviceSharding

        # One executable per device, each the program one device runs on its rows (bit for
        # bit; a jit partitioned over the devices by XLA's SPMD pass, or a shard_map, gave
        # metrics differing in the last bits), compiled side by side, run side by side.
        per = block // len(local)

        def build(d):
            rows = jax.ShapeDtypeStruct((per, *example.shape[1:]), example.dtype,
                                        sharding=SingleDeviceSharding(d))
            return jax.jit(fn).lower(rows).compile()

        with ThreadPoolExecutor(len(local)) as pool:
            executables = list(pool.map(build, local))

        def compiled(x):
            outs = [run(jax.device_put(x[k * per:(k + 1) * per], d))  # dispatched async
                    for k, (run, d) in enumerate(zip(executables, local, strict=True))]
            return jax.tree_util.tree_map(lambda *a: np.concatenate([np.asarray(v) for v in a]),
                                          *outs)

        put = np.asarray

    def evaluate(X):
        X = np.asarray(X, dtype=example.dtype)
        n = X.shape[0]
        if n != P:
            raise ValueError(f"batch of {n}; this evaluator was compiled for {P}")
        total = block * n_proc
        if total > n:  # copies of the last row: valid values, dropped below
            X = np.concatenate([X, np.repeat(X[-1:], total - n, axis=0)])
        out = jax.tree_util.tree_map(np.asarray, compiled(put(X[me * block:(me + 1) * block])))
        if n_proc > 1:
            from jax.experimental import multihost_utils

            out = jax.tree_util.tree_map(
                np.asarray, multihost_utils.process_allgather(out, tiled=True))
        return jax.tree_util.tree_map(lambda a: a[:n], out)

    evaluate.block = block  # type: ignore[attr-defined]
    return evaluate


# ------------------------------------------------------------------------------------------
# the launcher


def free_port() -> int:
    """A TCP port of 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def strip_option(argv: Sequence[str], option: str, has_value: bool = True) -> list[str]:
    """``argv`` without ``option`` (``--opt V`` or ``--opt=V``; a flag if not ``has_value``)."""
    out, skip = [], False
    for tok in argv:
        if skip:
            skip = False
            continue
        if tok == option:
            skip = has_value
            continue
        if has_value and tok.startswith(option + "="):
            continue
        out.append(tok)
    return out


def _describe_exit(rc: int) -> str:
    if rc < 0:
        try:
            return f"killed by signal {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit status {rc}"


def max_processes() -> int:
    """The most workers :func:`launch` may start here: ``$FPIC_MAX_PROCESSES`` when set, else
    the cores this process may run on (``os.sched_getaffinity``)."""
    if ENV_MAX_PROCESSES in os.environ:
        return _env_int(ENV_MAX_PROCESSES, 1)
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def check_processes(processes, option: str = "--processes") -> int:
    """``processes`` when this host can run that many workers (``ValueError`` otherwise, naming
    ``option`` and the valid range): an integer in [1, :func:`max_processes`], and ``processes``
    × :data:`WORKER_BYTES` within the memory limit (:func:`fpic_jax.require_memory`)."""
    if not (isinstance(processes, int) and processes >= 1):
        raise ValueError(f"{option} must be an integer ≥ 1; got {processes!r}")
    cap = max_processes()
    if processes > cap:
        where = (f"${ENV_MAX_PROCESSES}" if ENV_MAX_PROCESSES in os.environ
                 else f"the cores of this host; ${ENV_MAX_PROCESSES}=N sets another cap")
        raise ValueError(f"{option} must be in [1, {cap}] ({where}; a cluster's processes: "
                         f"--distributed under srun or mpirun); got {processes}")
    if processes > 1:
        import fpic_jax as fj

        fj.require_memory(processes * WORKER_BYTES,
                          f"{option} {processes}: {processes} worker processes "
                          f"(≈ {WORKER_BYTES / 2**20:.0f} MiB each before their share of the "
                          f"batch)", f"use fewer {option}")
    return processes


def launch(command: Sequence[str], processes: int, *, prog: str = "fpic",
           quiet_workers: bool = True, poll: float = 0.05, grace: float = 3.0) -> int:
    """Run ``command`` (an argv list) as ``processes`` workers joined by ``jax.distributed`` on
    127.0.0.1 (a free port); returns the exit status.

    Worker 0's output is shown; the others' stdout is dropped (their stderr kept; all of it
    with ``FPIC_WORKER_OUTPUT=all``). When a
    worker fails (a non-zero status or a signal) the others are stopped (SIGTERM, then SIGKILL
    after ``grace`` s) and an error naming the worker is printed; the status is the failed
    worker's (1 if it was killed). SIGINT/SIGTERM to the launcher go to every worker once (each
    then stops cleanly and process 0 writes what is done): a worker that exits with
    :data:`INTERRUPTED` is waited for with the others, and the status is worker 0's (130 or
    143).
    """
    check_processes(processes)
    port = free_port()
    base = dict(os.environ)
    base.update({ENV_COORDINATOR: f"127.0.0.1:{port}", ENV_NUM_PROCESSES: str(processes)})
    workers: list[subprocess.Popen] = []

    def forward(signum, _frame):
        for p in workers:
            if p.poll() is None:
                p.send_signal(signum)

    old = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for i in range(processes):
            env = dict(base, **{ENV_PROCESS_ID: str(i)})
            quiet = quiet_workers and os.environ.get(ENV_WORKER_OUTPUT) != "all"
            out = subprocess.DEVNULL if (quiet and i > 0) else None
            # a session of their own: a terminal's Ctrl-C reaches them once, through forward()
            workers.append(subprocess.Popen(list(command), env=env, stdout=out,
                                            start_new_session=True))
        while True:
            codes = [p.poll() for p in workers]
            if any(c in INTERRUPTED for c in codes):
                # stopped by a signal, as the others are (they agreed on the step): each
                # finishes, process 0 writes what is done; no SIGTERM may cut that short
                for p in workers:
                    p.wait()
                first = workers[0].returncode
                return first if first != 0 else next(c for c in codes if c in INTERRUPTED)
            bad = [(i, c) for i, c in enumerate(codes) if c not in (None, 0)]
            if bad:
                i, c = bad[0]
                others = [p for p in workers if p.poll() is None]
                for p in others:
                    p.terminate()
                deadline = time.monotonic() + grace
                for p in others:
                    try:
                        p.wait(max(0.0, deadline - time.monotonic()))
                    except subprocess.TimeoutExpired:
                        p.kill()
                        p.wait()
                print(f"{prog}: error: worker {i} of {processes} (pid {workers[i].pid}) "
                      f"died ({_describe_exit(c)}); stopped the other "
                      f"{len(others)} worker(s)", file=sys.stderr)
                return c if c > 0 else 1
            if all(c == 0 for c in codes):
                return 0
            time.sleep(poll)
    finally:
        for p in workers:
            if p.poll() is None:
                p.kill()
                p.wait()
        for s, h in old.items():
            signal.signal(s, h)


def worker_command(argv: Sequence[str]) -> list[str]:
    """The ``fpic`` command line of a worker: ``argv`` (after ``fpic``) without
    ``--processes``."""
    return [sys.executable, "-m", "fpic_jax", *strip_option(argv, "--processes")]


# ------------------------------------------------------------------------------------------
# command-line options shared by fpic sweep and fpic tune


def add_arguments(a) -> None:
    """``--processes``, ``--distributed``, ``--checkpoint``, ``--checkpoint-every``,
    ``--resume`` (``a`` is ``parser.add_argument``)."""
    a("--processes", type=int, default=1, metavar="N",
      help="run as N processes on this host joined by jax.distributed (CPU collectives: gloo), "
           "the batch split between them; process 0 writes (default: 1; at most the cores, "
           f"${ENV_MAX_PROCESSES} sets another cap)")
    a("--distributed", action="store_true",
      help="join a multi-process run: under SLURM (srun) or Open MPI (mpirun) the cluster is "
           f"detected; else ${ENV_COORDINATOR}=host:port, ${ENV_NUM_PROCESSES}, "
           f"${ENV_PROCESS_ID} on each process")
    a("--checkpoint", default=None, metavar="FILE",
      help="keep the work done in FILE (atomically, process 0) to --resume after a crash, "
           "kill or Ctrl-C")
    a("--checkpoint-every", default="60", metavar="S",
      help="write the checkpoint every S seconds (0: every step) or every N steps ('10steps') "
           "(default: 60)")
    a("--resume", action="store_true",
      help="continue from --checkpoint (same options; a larger --steps continues further)")


def check_arguments(args) -> None:
    """The run options' values, before any work (``ValueError``): ``--processes`` within this
    host (:func:`check_processes`), a ``--checkpoint`` that can be written and that no other
    run holds (its lock, :func:`tuning._checkpoint.locked`)."""
    from ._checkpoint import check_unlocked, parse_every

    check_processes(args.processes)
    if args.processes > 1 and args.distributed:
        raise ValueError("give --processes N (workers on this host) or --distributed (a "
                         "cluster's processes), not both")
    parse_every(args.checkpoint_every)
    if args.resume and not args.checkpoint:
        raise ValueError("--resume needs --checkpoint FILE")
    if args.checkpoint:
        from fpic_jax.files import check_output_path

        check_output_path(args.checkpoint, "--checkpoint")
        check_unlocked(args.checkpoint)


def join(args) -> int:
    """Join the run's processes when this is one of several (before any JAX computation);
    returns their number."""
    return initialize(distributed=bool(getattr(args, "distributed", False)))


def launch_if_asked(args, prog: str = "fpic") -> int | None:
    """With ``--processes N > 1`` in the launching process: run the command as N workers and
    return the exit status; else None (this process does the work)."""
    if getattr(args, "processes", 1) <= 1 or worker_env():
        return None
    argv = getattr(args, "_argv", None)
    if argv is None:
        argv = sys.argv[1:]
    return launch(worker_command(argv), args.processes, prog=prog)
