"""Parameter sweeps: grids or random samples, vmapped, chunked and sharded across devices.

Every point runs every scenario of a :class:`ScenarioSet`; each (point, scenario) keeps its own
status, so a diverging corner is reported and the rest kept. Points are processed in chunks of a
fixed size per process (one compilation, bounded memory); each is padded to a multiple of the
process's device count and sharded over a 1-D ``jax.sharding.Mesh`` (axis ``"points"``) with
``NamedSharding``: the same code runs on one CPU, several GPUs, or several processes / hosts
under ``jax.distributed`` (:mod:`tuning._distributed`: each process runs its chunk, every
process gets the whole result, process 0 writes it). Completed chunks are checkpointed
(:mod:`tuning._checkpoint`) and a stop request (Ctrl-C) ends the sweep after the running chunk
with a result marked ``partial``.
"""

from __future__ import annotations

import csv
import hashlib
import math
import sys
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import jax
import numpy as np

import fpic_jax as fj
from fpic_jax.files import atomic_open

from . import _checkpoint as ckpt
from . import _distributed as dist
from ._scenarios import ScenarioSet
from ._space import SENSING_TUNABLE, replace_knobs
from ._terms import TermOptions, run_view, term_context, true_metrics

#: Sweepable parameters: every ControlParams field (H included: masked inside h_max) and the
#: tunable sensing fields (f_c, Lambda_f).
SWEEPABLE = tuple(fj.ControlParams._fields) + SENSING_TUNABLE
#: Bytes of one float64 value.
_FLOAT = 8
#: Values kept per (point, scenario), a bound: the metrics (10 for set-points), status, status_step.
_VALUES_PER_RUN = 16


class SweepResult(NamedTuple):
    """Sweep output.

    Attributes:
        names: swept parameters ``(k,)``; axes: grid values per name (None for random samples).
        points: ``(P, k)`` parameter values [their units]; labels: the B scenario labels.
        metrics: ``{name: (P, B)}`` exact metrics (NaN where a run failed).
        status, status_step: ``(P, B)`` int flags (:class:`fpic_jax.Status`) and first bad step.
        partial: the sweep was stopped early: only the first P of ``total`` points ran.
        total: points of the whole sweep (P when it ran to the end).
    """

    names: tuple[str, ...]
    axes: tuple[np.ndarray, ...] | None
    points: np.ndarray
    labels: tuple[str, ...]
    metrics: dict[str, np.ndarray]
    status: np.ndarray
    status_step: np.ndarray
    partial: bool = False
    total: int | None = None

    @property
    def failed(self) -> np.ndarray:
        """``(P, B)`` bool: the run stopped on an error."""
        return fj.is_error(self.status)

    def reduced(self, metric: str, how: str = "max") -> np.ndarray:
        """``(P,)`` metric over scenarios ("max" or "mean"); NaN where any scenario failed."""
        if metric not in self.metrics:
            raise ValueError(f"unknown metric {metric!r}; swept: {', '.join(self.metrics)}")
        m = self.metrics[metric]
        r = np.max(m, axis=1) if how == "max" else np.mean(m, axis=1)
        return np.where(self.failed.any(axis=1), np.nan, r)


def _check_name(name: str):
    if name not in SWEEPABLE:
        raise ValueError(f"unknown parameter {name!r}; sweepable: {', '.join(SWEEPABLE)}")


def parse_grid(spec: str) -> tuple[str, np.ndarray]:
    """``"Lambda=5:80:32"`` (linear), ``"Lambda=5:80:32:log"`` (geometric) or ``"H=50,100"``.

    A range of ``H`` is rounded to integers (duplicates dropped).

    Raises ``ValueError`` on an unknown name, a non-number, fewer than 1 point or ``lo > hi``.
    """
    name, sep, rest = spec.partition("=")
    name, rest = name.strip(), rest.strip()
    if not sep or not name or not rest:
        raise ValueError(f"--grid expects NAME=LO:HI:N[:log] or NAME=V1,V2,...; got {spec!r}")
    _check_name(name)
    try:
        if ":" in rest:
            parts = rest.split(":")
            if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] not in ("log", "lin")):
                raise ValueError
            lo, hi, n = float(parts[0]), float(parts[1]), parts[2]
            n = int(n)
            log = len(parts) == 4 and parts[3] == "log"
        else:
            values = np.array([float(v) for v in rest.split(",") if v.strip()])
            if values.size == 0:
                raise ValueError(f"grid {name}: empty grid")
            return name, values
    except ValueError as exc:
        if "empty" in str(exc):
            raise
        raise ValueError(f"grid {spec!r}: expected NAME=LO:HI:N[:log] or NAME=V1,V2,...") from None
    if n < 1:
        raise ValueError(f"grid {name}: empty grid (N = {n}); need N ≥ 1 points")
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ValueError(f"grid {name}: bounds reversed or not finite (lo = {lo:g}, hi = {hi:g})")
    if log and lo <= 0:
        raise ValueError(f"grid {name}: a log grid needs lo > 0; got {lo:g}")
    fj.require_memory(n * _FLOAT, f"grid {name} ({n} values)", "use fewer points")
    values = np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)
    if name == "H":  # an integer memory length: round, drop duplicates
        values = np.unique(np.round(values))
    return name, values


def grid_points(axes: Mapping[str, Sequence[float]]) -> tuple[tuple[str, ...], np.ndarray]:
    """Cartesian product of the axes: ``(names, points (P, k))``, the last name varying fastest."""
    if not axes:
        raise ValueError("a grid needs at least one axis")
    names = tuple(axes)
    for n in names:
        _check_name(n)
        if len(axes[n]) == 0:
            raise ValueError(f"grid {n}: empty grid")
    P = math.prod(len(axes[n]) for n in names)
    fj.require_memory(2 * P * len(names) * _FLOAT, f"a grid of {P:.3g} points",
                      "use fewer points")
    mesh = np.meshgrid(*(np.asarray(axes[n], float) for n in names), indexing="ij")
    return names, np.stack([m.ravel() for m in mesh], axis=1)


def check_sweep_memory(scenarios: ScenarioSet, n_points: int, n_names: int, chunk: int,
                       devices: int | None = None) -> int:
    """Refuse (``ValueError``) a sweep of ``n_points`` points of ``n_names`` parameters, ``chunk``
    per device and compiled call on ``devices`` devices (default: this process's), that cannot
    fit: the points, the results (held twice while they are joined) and one call's rollouts
    (:func:`fpic_jax.estimate_memory`). Returns the bytes."""
    devices = jax.local_device_count() if devices is None else devices
    at_once = min(chunk, n_points) * devices
    results = 2 * n_points * (n_names + scenarios.size * _VALUES_PER_RUN) * _FLOAT
    runs = fj.estimate_memory(scenarios.loop, batch=at_once * scenarios.size)
    fj.require_memory(
        results + runs,
        f"a sweep of {n_points:.3g} points x {scenarios.size} scenarios "
        f"({at_once:.3g} points at once)",
        "use fewer points, a smaller --chunk, or shorten T",
    )
    return results + runs


def random_points(bounds: Mapping[str, tuple[float, float]], n: int, seed: int = 0,
                  log: Sequence[str] = ()) -> tuple[tuple[str, ...], np.ndarray]:
    """``n`` uniform samples in the box ``bounds`` (log-uniform for names in ``log``)."""
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"number of random samples must be an integer ≥ 1; got {n!r}")
    if not bounds:
        raise ValueError("random samples need at least one parameter with bounds")
    rng = np.random.default_rng(seed)
    names = tuple(bounds)
    cols = []
    for name in names:
        _check_name(name)
        lo, hi = (float(b) for b in bounds[name])
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise ValueError(f"bounds of {name}: reversed or not finite ({lo:g}, {hi:g})")
        if name in log:
            if lo <= 0:
                raise ValueError(f"log-uniform {name} needs lo > 0")
            cols.append(np.exp(rng.uniform(math.log(lo), math.log(hi), n)))
        else:
            cols.append(rng.uniform(lo, hi, n))
    pts = np.stack(cols, axis=1)
    if "H" in names:
        pts[:, names.index("H")] = np.round(pts[:, names.index("H")])
    return names, pts


def _check_points(names, points, h_max):
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != len(names) or points.shape[0] == 0:
        raise ValueError(f"points must have shape (P ≥ 1, {len(names)}); got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError("points must be finite")
    if "H" in names:
        H = points[:, names.index("H")]
        if np.any(H != np.round(H)) or np.any(H < 1):
            raise ValueError("H (memory length) must be an integer ≥ 1 in every point")
    return points


def sweep(
    scenarios: ScenarioSet,
    names: Sequence[str],
    points,
    *,
    axes=None,
    chunk: int = 64,
    devices=None,
    options: TermOptions | None = None,
    progress: bool = False,
    checkpointer: ckpt.Checkpointer | None = None,
) -> SweepResult:
    """Run every scenario at every point ``(P, k)`` of parameters ``names``.

    ``chunk`` points per device and compiled call, sharded over this process's ``devices``
    (default: all): every device runs the same compiled batch, so the result is bit for bit
    the same on one device or many; several processes (:mod:`tuning._distributed`) each run
    their devices' chunks per call, the same program on the same blocks of points as one
    process: the result is again bit for bit the same. Controller parameters
    are checked first (``ValueError`` naming the first bad one); H > the loop's buffer raises
    the buffer to max H.
    ``checkpointer`` (default: the current one, :func:`tuning._checkpoint.using`) keeps the
    completed chunks and, made with ``resume=True``, skips those it holds. A stop request
    (:func:`tuning._checkpoint.interruptible`) ends it after the running chunk: the result holds
    the points done, ``partial=True``.
    """
    names = tuple(names)
    for n in names:
        _check_name(n)
    if len(set(names)) != len(names):
        raise ValueError(f"swept names must be distinct; got {names}")
    if not (isinstance(chunk, int) and chunk >= 1):
        raise ValueError(f"chunk must be an integer ≥ 1; got {chunk!r}")
    points = _check_points(names, points, scenarios.loop.h_max)
    if "H" in names:
        h_need = int(points[:, names.index("H")].max())
        if h_need > scenarios.loop.h_max:
            scenarios = scenarios.with_loop(h_max=h_need)
    check_sweep_memory(scenarios, points.shape[0], len(names), chunk,
                       len(devices) if devices is not None else None)
    base = scenarios.knobs
    for j, n in enumerate(names):
        fj.check_param(n, points[:, j])
        if n in SENSING_TUNABLE:  # f_c below Nyquist, Λ_f stable, at this loop's δt
            fj.validate_sensing(base.sensing._replace(**{n: points[:, j]}), scenarios.loop.sensing,
                             scenarios.loop.dt)
    ctx = term_context(scenarios, options)
    me = jax.process_index()
    devices = [d for d in (jax.devices() if devices is None else devices)
               if d.process_index == me]  # this process's: each process runs its own block
    if not devices:
        raise ValueError("devices must hold at least one JAX device of this process")
    # ``chunk`` points per device per call, whatever the device count: every device runs the
    # same compiled batch, so the results are bit-identical on 1 or N devices (a batch's size
    # changes how XLA vectorises its reductions: μ_e, σ_e differ in the last bits otherwise).
    chunk = min(chunk, points.shape[0]) * len(devices)  # this process's points per call
    call = chunk * dist.process_count()  # points per call, over all processes

    def one(point):
        out = scenarios.rollout(replace_knobs(base, {n: point[j] for j, n in enumerate(names)}))
        metrics = jax.vmap(lambda tr, q: true_metrics(tr, run_view(ctx, q)))(
            out.trajectory, ctx.ideal
        )
        return metrics, out.status, out.status_step

    P = points.shape[0]
    check = checkpointer if checkpointer is not None else ckpt.current()
    tag = _fingerprint(names, points, chunk, scenarios)
    saved = check.restore("sweep")
    if saved is not None:
        ckpt.check_state(check.path, "sweep", saved, {"fingerprint": object, "done": int,
                                                      "pieces": list})
        if saved["fingerprint"] != tag:
            raise ValueError(f"--resume: checkpoint {check.path} is of another sweep (other "
                             "points, chunk or scenarios)")
        if not (0 <= saved["done"] <= P and len(saved["pieces"]) == -(-saved["done"] // call)
                and all(isinstance(p, tuple) and len(p) == 3 for p in saved["pieces"])):
            raise ckpt.malformed(check.path, f"{saved['done']} points done in "
                                 f"{len(saved['pieces'])} pieces", "sweep")
    pieces = list(saved["pieces"]) if saved is not None else []
    done = int(saved["done"]) if saved is not None else 0
    # compiled once the checkpoint (if any) is known to fit
    run = dist.batch_evaluator(jax.vmap(one), np.zeros((call, len(names))), devices)
    state = lambda: {"fingerprint": tag, "done": done, "pieces": list(pieces)}
    bar = None
    if progress and dist.is_primary():
        from tqdm.auto import tqdm

        bar = tqdm(total=P, initial=done, desc="sweep", file=sys.stderr, dynamic_ncols=True,
                   mininterval=0.1 if sys.stderr.isatty() else 10.0)  # a log: every 10 s
    stopped = False
    for s in range(done, P, call):
        if ckpt.should_stop():
            stopped = True
            break
        block = points[s : s + call]
        n_real = block.shape[0]
        if n_real < call:  # pad with copies of the last point (valid values, dropped below)
            block = np.concatenate([block, np.repeat(block[-1:], call - n_real, axis=0)])
        out = jax.tree_util.tree_map(lambda a, n_real=n_real: np.asarray(a)[:n_real], run(block))
        pieces.append(out)
        done = s + n_real
        check.save("sweep", len(pieces), state)
        if bar is not None:
            bar.update(n_real)
    if bar is not None:
        bar.close()
    check.save("sweep", len(pieces), state, force=True)
    if not pieces:
        ckpt.raise_stopped()  # stopped before the first chunk: nothing to report
    metrics = {k: np.concatenate([p[0][k] for p in pieces]) for k in pieces[0][0]}
    status = np.concatenate([p[1] for p in pieces]).astype(np.int64)
    status_step = np.concatenate([p[2] for p in pieces]).astype(np.int64)
    if axes is not None:
        axes = tuple(np.asarray(a, float) for a in axes)
    return SweepResult(names, axes, points[:done], scenarios.labels, metrics, status, status_step,
                       partial=stopped, total=P)


def _fingerprint(names, points, chunk, scenarios) -> str:
    """What a sweep's checkpoint must match to be resumed: names, points, chunk, scenarios."""
    h = hashlib.sha256()
    h.update(repr((tuple(names), points.shape, int(chunk), tuple(scenarios.labels),
                   scenarios.loop.n_steps, float(scenarios.loop.dt))).encode())
    h.update(np.ascontiguousarray(points).tobytes())
    return h.hexdigest()


def save_npz(path: str, result: SweepResult) -> None:
    """Write ``names``, ``points (P, k)``, ``axis_<name>``, ``labels``, ``metric_<m> (P, B)``,
    ``status``, ``status_step``, ``partial`` (stopped early), ``points_total`` (exactly to
    ``path``, atomically)."""
    arrays: dict[str, Any] = {
        "names": np.array(result.names),
        "points": result.points,
        "labels": np.array(result.labels),
        "status": result.status,
        "status_step": result.status_step,
    }
    if result.axes is not None:
        for n, a in zip(result.names, result.axes, strict=True):
            arrays[f"axis_{n}"] = a
    for k, v in result.metrics.items():
        arrays[f"metric_{k}"] = v
    arrays["partial"] = np.array(bool(result.partial))
    arrays["points_total"] = np.array(result.total if result.total is not None
                                      else result.points.shape[0])
    with atomic_open(path, "wb") as f:
        np.savez(f, **arrays)


def save_csv(path: str, result: SweepResult) -> None:
    """One row per (point, scenario): parameters, scenario, status, status text, metrics."""
    mnames = list(result.metrics)
    with atomic_open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow([*result.names, "scenario", "status", "status_text", "status_step", *mnames])
        for i in range(result.points.shape[0]):
            for b, lab in enumerate(result.labels):
                st = int(result.status[i, b])
                w.writerow(
                    [*(f"{v:.10g}" for v in result.points[i]), lab, st, fj.describe(st),
                     int(result.status_step[i, b]),
                     *(f"{float(result.metrics[m][i, b]):.10g}" for m in mnames)]
                )
