"""Our tuners against the peers a user would reach for (issue 21): optuna's CMA-ES and TPE
samplers and nevergrad's NGOpt, side by side on one compiled objective, in one run.

    pip install -e '.[peers]'          # optuna, nevergrad (and cmaes, optuna's CMA-ES backend)
    python bench/bench_peers.py run --quick                                   # a smoke run
    python bench/bench_peers.py run --seeds 0,1,2,3,4 --budgets 10,40,120 --shard 0/2 --cpu 0 \\
        --out bench/out/peers_0.json &
    python bench/bench_peers.py run --seeds 0,1,2,3,4 --budgets 10,40,120 --shard 1/2 --cpu 1 \\
        --out bench/out/peers_1.json
    python bench/bench_peers.py merge bench/out/peers_0.json bench/out/peers_1.json \\
        --out bench/out/peers.json --md bench/out/peers.md

The rules, and the choices made where the issue left one:

* **Objective**: ``fpic tune``'s default (:func:`tuning.default_objective`: 7 parameters Λ, λ,
  p, λ_a, f_c, ε, q̈_max; dc-motor, loads none, 1, 2; 20 s trajectory + set-points), or with
  ``--objective rig5`` the 5-parameter rig objective of docs/tuning.md (Λ, λ, p, λ_a, f_c; the
  trajectory only: ``bench_tuning._objective``).
* **One compiled objective**: ``jax.jit(jax.vmap(objective.value))`` over the unconstrained
  vector u, compiled for batches of 8 and of 1 and run once each before any clock starts. Our
  methods go through ``tuning.tune``, which compiles the same function before its own clock
  (``compile_time``, reported apart). Nobody's clock includes compilation.
* **Search box and transform**: the peers search the *values*, each parameter in its interval
  (lo, hi) of ``objective.space``, on a **log scale where the space's bijection is logsigmoid**
  (every rate here) and linear where it is sigmoid: ``suggest_float(name, lo, hi, log=...)``
  in optuna, ``ng.p.Log``/``ng.p.Scalar`` in nevergrad, what a user writes. The box is the
  space's: in the normalised coordinate s = (log x − log lo)/(log hi − log lo) it is [0, 1]^k,
  and u = logit(s) is the same box stretched onto R^k, where our CMA-ES searches (σ₀ = 1 in u).
  A peer's point is mapped to u by that inverse (s clipped 1e-12 inside, as a bijection never
  reaches its ends) and evaluated by the compiled function above.
* **Start**: the paper's gains moved inside the box (``space.initial_u``), the same for all.
  optuna's CmaEsSampler gets it as ``x0`` (deprecated since optuna 4.9, still honoured); for
  every peer it is also the first point (``enqueue_trial``, nevergrad's ``suggest``), evaluated
  alone, then batches follow. Every curve starts at the start's loss at t = 0 (ours evaluate it
  before their clock).
* **Batches**: the optuna samplers ask 8 trials, evaluate them in one vmapped batch and tell 8
  (CmaEsSampler with popsize 8, as our CMA-ES; TPE with its defaults, constant liar on).
  NGOpt runs one point at a time (``ngopt``, batch of 1) and batched (``ngopt8``,
  ``num_workers=8``). NGOpt chooses its algorithm from a budget in evaluations: it gets the
  throughput measured in the warm-up times the largest time budget.
* **nevergrad 1.0.12 with numpy ≥ 2.4**: NGOpt's quadratic metamodel calls ``float()`` on a
  1-element array, a ``TypeError`` there; the bench turns it into nevergrad's own
  ``MetaModelFailure``, after which NGOpt goes on with its underlying optimiser (recorded in
  the output as ``nevergrad_shim``).
* **Budgets**: one run per (method, seed) to the largest budget; the best loss at every budget
  is read from its loss-vs-time record. Median and [min, max] over the seeds.
* **Held out**: every final point re-evaluated on 3 loads × (nominal + ``--heldout-draws``
  unseen mismatch draws, seed 1), 45 s runs, window 10–45 s (``bench_tuning._heldout``): the
  worst μ_e or e_max ratio to the paper's gains.
* **Overhead**: each peer's own ask/tell time per point (the objective's time apart).
* **Fairness**: each process on one JAX device with ``OMP_NUM_THREADS`` etc. = 1 (set before
  jax and numpy are imported; an environment variable already set wins, and the output records
  them) and, with ``--cpu C``, pinned to core C (XLA's ``--xla_cpu_multi_thread_eigen=false``
  is not set: it doubled the objective's cost here); ``--shard I/N`` runs every N-th (method,
  seed) run, so that N processes split the work, one per core. The load average at start and
  end is recorded.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
import warnings

HERE = os.path.dirname(os.path.abspath(__file__))
#: Our methods' labels are tuning.tune's method names; the peers'.
PEERS = ("optuna-cmaes", "optuna-tpe", "ngopt", "ngopt8")
#: Points per batch where a peer's API allows it.
BATCH = 8
#: What a peer is told for a failed (non-finite) evaluation (tuning's CMA-ES ranks it so too).
FAILED = 1e30
#: Points kept of each run's curve in the output.
CURVE_POINTS = 200
#: The environment of a single-threaded process (set before jax and numpy are imported). Not
#: XLA's --xla_cpu_multi_thread_eigen=false: measured here, it doubles the objective's cost
#: (67 against 33 ms a point, both pinned to one core); one device and ``--cpu`` pin the work.
SINGLE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                 # one JAX CPU device: no population sharded over several cores (fpic_jax's
                 # host-devices setting, where the checkout has it)
                 "FPIC_JAX_HOST_DEVICES": "1"}
#: The settings of a real run, and of ``--quick`` (a smoke run); an option given wins.
DEFAULTS = {"T": 20.0, "seeds": "0,1,2,3,4", "budgets": "10,40,120", "heldout_draws": 3}
QUICK = {"T": 11.0, "seeds": "0", "budgets": "3", "heldout_draws": 1}


# ------------------------------------------------------------------------------------------
# pure helpers (no jax, no peers: tested in tests/test_bench_peers.py)


def parse_shard(text: str) -> tuple[int, int]:
    """``"1/2"`` -> ``(1, 2)``: this process runs the runs whose index is 1 modulo 2."""
    i, sep, n = str(text).partition("/")
    try:
        i, n = int(i), int(n)
    except ValueError:
        i, n = -1, 0
    if not (sep and n >= 1 and 0 <= i < n):
        raise ValueError(f"--shard expects I/N with 0 ≤ I < N; got {text!r}")
    return i, n


def plan(methods, seeds, shard=(0, 1)) -> list[tuple[str, int]]:
    """Every (method, seed) in a fixed order, this shard's share (every N-th from I)."""
    i, n = shard
    runs = [(m, s) for m in methods for s in seeds]
    return [r for k, r in enumerate(runs) if k % n == i]


def best_at(curve: dict, budget: float) -> float:
    """Best-so-far loss at ``budget`` s from a curve ``{"time", "best_loss"}`` (inf before its
    first point)."""
    best = [b for t, b in zip(curve["time"], curve["best_loss"], strict=True) if t <= budget]
    return min(best) if best else math.inf


def downsample(curve: dict, n: int = CURVE_POINTS) -> dict:
    """At most ``n`` points of a curve (lists of equal length), the first and last kept."""
    size = len(next(iter(curve.values())))
    if size <= n:
        return {k: list(v) for k, v in curve.items()}
    idx = sorted({round(j * (size - 1) / (n - 1)) for j in range(n)})
    return {k: [v[j] for j in idx] for k, v in curve.items()}


def spread(values) -> dict:
    """``{"median", "min", "max", "n"}`` of the finite values (NaN where none is)."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if not v:
        return {"median": math.nan, "min": math.nan, "max": math.nan, "n": 0}
    return {"median": statistics.median(v), "min": min(v), "max": max(v), "n": len(v)}


def summarize(runs: list[dict], budgets) -> dict:
    """Per method: the best loss at every budget, the held-out ratio and the peers' overhead per
    point, each as :func:`spread` over the seeds."""
    out = {}
    for method in dict.fromkeys(r["method"] for r in runs):
        rs = [r for r in runs if r["method"] == method and not r.get("error")]
        out[method] = {
            "seeds": [r["seed"] for r in rs],
            "failed": [r["seed"] for r in runs if r["method"] == method and r.get("error")],
            "cost_at": {f"{b:g}": spread([best_at(r["curve"], b) for r in rs]) for b in budgets},
            "worst_seed_at": {f"{b:g}": max((best_at(r["curve"], b) for r in rs),
                                            default=math.nan) for b in budgets},
            "heldout": spread([r.get("heldout_ratio") for r in rs]),
            "evals": spread([r["curve"]["evals"][-1] for r in rs]),
            "overhead_s_per_point": spread([r.get("overhead_s_per_point") for r in rs]),
        }
    return out


def _ratio(a, b) -> float:
    return a / b if b and math.isfinite(a) and math.isfinite(b) else math.nan


def targets(summary: dict, ours: str = "cmaes", at=(10.0, 40.0)) -> dict:
    """The issue's targets as ratios (< 1: ours better): our median over optuna CMA-ES's and
    TPE's at ``at`` s (those of the budgets run; all budgets if none is), our worst seed over
    optuna CMA-ES's median, and the held-out medians."""
    out = {}
    if ours not in summary:
        return out
    me = summary[ours]
    at = [b for b in at if f"{b:g}" in me["cost_at"]] or [float(b) for b in me["cost_at"]]
    for peer in ("optuna-cmaes", "optuna-tpe"):
        if peer not in summary:
            continue
        other = summary[peer]
        for b in at:
            key = f"{b:g}"
            out[f"{ours}/{peer} median at {key} s"] = _ratio(me["cost_at"][key]["median"],
                                                            other["cost_at"][key]["median"])
            if peer == "optuna-cmaes":
                out[f"{ours} worst seed/{peer} median at {key} s"] = _ratio(
                    me["worst_seed_at"][key], other["cost_at"][key]["median"])
        out[f"{ours}/{peer} held-out median"] = _ratio(me["heldout"]["median"],
                                                       other["heldout"]["median"])
    return out


def _fmt(s: dict) -> str:
    if not s["n"]:
        return "—"
    return f"{s['median']:.4g} [{s['min']:.4g}, {s['max']:.4g}]"


def markdown(report: dict) -> str:
    """The report's table (method × budget: median [min, max]; held-out; overhead) and targets."""
    budgets = report["settings"]["budgets"]
    summary = report["summary"]
    head = ("| method | " + " | ".join(f"best at {b:g} s" for b in budgets)
            + " | held-out worst ratio | evaluations | overhead [ms/point] |")
    lines = [head, "|" + "---|" * (4 + len(budgets))]
    for method, s in summary.items():
        over = s["overhead_s_per_point"]
        over = "—" if not over["n"] else f"{1e3 * over['median']:.3g}"
        lines.append(f"| {method} | " + " | ".join(_fmt(s["cost_at"][f"{b:g}"]) for b in budgets)
                     + f" | {_fmt(s['heldout'])} | {s['evals']['median']:.0f} | {over} |")
    load = report.get("loadavg", {})
    lines += ["", f"Seeds {report['settings']['seeds']}; objective "
              f"{report['settings']['objective']}; load average (1, 5, 15 min) at start "
              f"{load.get('start')}, at end {load.get('end')}.", ""]
    if report.get("targets"):
        lines += ["| target (ratio, < 1: ours better) | value |", "|---|---|"]
        lines += [f"| {k} | {v:.3g} |" for k, v in report["targets"].items()]
    return "\n".join(lines) + "\n"


def build_report(runs: list[dict], settings: dict, loadavg: dict, extra=None) -> dict:
    ours = [m for m in settings["methods"] if m not in PEERS] or ["cmaes"]
    summary = summarize(runs, settings["budgets"])
    return {"settings": settings, "loadavg": loadavg, "summary": summary,
            "targets": {k: v for m in ours for k, v in targets(summary, m).items()},
            "runs": runs, **(extra or {})}


def merge_reports(reports: list[dict]) -> dict:
    """Shard reports -> one report (runs concatenated, summary and targets recomputed)."""
    if not reports:
        raise ValueError("merge: give at least one shard report")
    settings = dict(reports[0]["settings"])
    order = {m: i for i, m in enumerate(settings["methods"])}
    runs = sorted((r for rep in reports for r in rep["runs"]),
                  key=lambda r: (order.get(r["method"], len(order)), r["seed"]))
    settings["shard"] = [rep["settings"].get("shard") for rep in reports]
    loadavg = {"start": [rep["loadavg"].get("start") for rep in reports],
               "end": [rep["loadavg"].get("end") for rep in reports]}
    extra = {k: [rep.get(k) for rep in reports]
             for k in ("throughput_evals_per_s", "compile_s", "paper_heldout", "nevergrad_shim")}
    return build_report(runs, settings, loadavg, extra)


# ------------------------------------------------------------------------------------------
# the runs (jax, tuning and the peers imported lazily)


def _peers_missing(methods) -> str | None:
    need = {"optuna": any(m.startswith("optuna") for m in methods),
            "nevergrad": any(m.startswith("ngopt") for m in methods)}
    import importlib.util

    missing = [p for p, n in need.items() if n and importlib.util.find_spec(p) is None]
    if missing:
        return (f"bench_peers: {', '.join(missing)} not installed: pip install -e '.[peers]' "
                "(or pip install optuna nevergrad)")
    return None


def _objective(args):
    sys.path.insert(0, HERE)
    import bench_tuning

    import tuning

    if args.objective == "rig5":
        return bench_tuning._objective(("Lambda", "lam", "p", "lambda_a", "f_c"), args.T, False,
                                       0.5)
    return tuning.default_objective(T=args.T)


class Box:
    """The peers' search box: the values of ``space`` on a log scale where its bijection is
    logsigmoid, and the map of a value to u (the inverse bijection, clipped inside)."""

    def __init__(self, space):
        bad = [n for n, k in zip(space.names, space.kinds, strict=True)
               if k not in ("sigmoid", "logsigmoid")]
        if bad:
            raise ValueError(f"the peers need a bounded box; unbounded: {', '.join(bad)}")
        self.space = space
        self.rows = [(n, lo, hi, k == "logsigmoid") for n, lo, hi, k in space._rows()]

    def to_u(self, values):
        """Values ``(n, k)`` -> u (the space's own inverse bijection; a peer's point on a bound
        is moved just inside first)."""
        import numpy as np

        V = np.atleast_2d(np.asarray(values, dtype=np.float64)).copy()
        for j, (_, lo, hi, log) in enumerate(self.rows):
            inset = lo * 1e-12 if log else (hi - lo) * 1e-12
            V[:, j] = np.clip(V[:, j], lo + inset, hi - inset)
        return self.space.to_unconstrained(V)


def _nevergrad_shim() -> str:
    """NGOpt's metamodel on numpy ≥ 2.4 (see the module docstring): its TypeError becomes
    nevergrad's MetaModelFailure, on which NGOpt falls back to its underlying optimiser."""
    from nevergrad.optimization import metamodel, optimizerlib

    if getattr(optimizerlib.learn_on_k_best, "_bench_shim", False):
        return "active"
    learn = optimizerlib.learn_on_k_best

    def shimmed(*a, **k):
        try:
            return learn(*a, **k)
        except TypeError as exc:
            raise metamodel.MetaModelFailure(f"numpy>=2.4 in nevergrad's metamodel: {exc}") \
                from exc

    shimmed._bench_shim = True
    optimizerlib.learn_on_k_best = shimmed
    return "active"


class Evaluator:
    """The compiled batch loss ``f(U (P, k)) -> (P,)`` for P = 1 and 8, warmed; the time spent
    in it is counted, so that a peer's own time is what is left."""

    def __init__(self, objective):
        import jax
        import jax.numpy as jnp
        import numpy as np

        self.space, self.spent = objective.space, 0.0
        u0, self.moved = self.space.initial_u(self.space.initial(objective.base_knobs[0]))
        self.u0 = np.asarray(u0)
        batch = jax.jit(jax.vmap(objective.value))
        t0 = time.perf_counter()
        self.compiled = {P: batch.lower(jnp.asarray(np.repeat(self.u0[None], P, 0))).compile()
                         for P in (1, BATCH)}
        self.compile_s = time.perf_counter() - t0
        self.start_loss = float(self(self.u0[None])[0])
        self.throughput = {}  # evals/s in batches of P
        for P in (1, BATCH):
            t0 = time.perf_counter()
            for _ in range(3):
                self(np.repeat(self.u0[None], P, 0))
            self.throughput[P] = 3 * P / (time.perf_counter() - t0)

    def __call__(self, U):
        import jax.numpy as jnp
        import numpy as np

        U = np.asarray(U, dtype=np.float64)
        t0 = time.perf_counter()
        f = np.asarray(self.compiled[len(U)](jnp.asarray(U)), dtype=np.float64)
        self.spent += time.perf_counter() - t0
        return f


class Record:
    """A peer's loss-vs-time record and best point."""

    def __init__(self, start_loss):
        self.curve = {"time": [0.0], "best_loss": [start_loss], "evals": [0]}
        self.best, self.best_u, self.evals, self.failed = start_loss, None, 0, 0
        self.t0 = time.perf_counter()

    def clock(self):
        return time.perf_counter() - self.t0

    def add(self, U, f):
        import numpy as np

        self.failed += int((~np.isfinite(f)).sum())
        f = np.where(np.isfinite(f), f, np.inf)
        self.evals += len(f)
        i = int(np.argmin(f))
        if f[i] < self.best:
            self.best, self.best_u = float(f[i]), np.asarray(U[i])
        for k, v in (("time", self.clock()), ("best_loss", self.best), ("evals", self.evals)):
            self.curve[k].append(v)


def _run_optuna(kind, ev, box, seed, budget, max_evals=None):
    import optuna
    from optuna.distributions import FloatDistribution

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    start = dict(zip(box.space.names, map(float, box.space.to_values(ev.u0)), strict=True))
    dists = {n: FloatDistribution(lo, hi, log=log) for n, lo, hi, log in box.rows}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # x0: deprecated, still honoured
        sampler = (optuna.samplers.CmaEsSampler(x0=start, popsize=BATCH, seed=seed)
                   if kind == "cmaes" else optuna.samplers.TPESampler(seed=seed))
    study = optuna.create_study(sampler=sampler)
    study.enqueue_trial(start)
    return _ask_tell(lambda: study.ask(dists), study.tell, lambda t: t.params, ev, box, budget,
                     BATCH, max_evals)


def _ask_tell(ask, tell, point, ev, box, budget, batch, max_evals=None) -> Record:
    """The start alone (the peer's first point), then batches of ``batch`` until ``budget`` s
    (or ``max_evals`` evaluations, when given): ask each point, evaluate them in one compiled
    call, tell each its loss."""
    rec, size = Record(ev.start_loss), 1
    while rec.clock() < budget and (max_evals is None or rec.evals < max_evals):
        asked = [ask() for _ in range(size)]
        U = box.to_u([[point(a)[n] for n in box.space.names] for a in asked])
        f = ev(U)
        for a, y in zip(asked, f, strict=True):
            tell(a, float(y) if math.isfinite(y) else FAILED)
        rec.add(U, f)
        size = batch
    return rec


def _run_ngopt(workers, ev, box, seed, budget):
    import nevergrad as ng
    import numpy as np

    start = dict(zip(box.space.names, map(float, box.space.to_values(ev.u0)), strict=True))
    param = ng.p.Dict(**{n: (ng.p.Log if log else ng.p.Scalar)(init=start[n], lower=lo, upper=hi)
                         for n, lo, hi, log in box.rows})
    param.random_state = np.random.RandomState(seed)
    evals = max(100, int(ev.throughput[workers] * budget))  # NGOpt picks its algorithm by it
    opt = ng.optimizers.NGOpt(parametrization=param, budget=evals, num_workers=workers)
    opt.suggest(start)
    rec = _ask_tell(opt.ask, opt.tell, lambda c: c.value, ev, box, budget, workers)
    rec.choice = str(getattr(getattr(opt, "optim", None), "name", "?"))[:200]  # its pick
    return rec


def _run_peer(method, ev, box, seed, budget) -> dict:
    spent0 = ev.spent
    if method.startswith("optuna-"):
        rec = _run_optuna(method.partition("-")[2], ev, box, seed, budget)
    else:
        rec = _run_ngopt(BATCH if method == "ngopt8" else 1, ev, box, seed, budget)
    wall = rec.curve["time"][-1]
    u = ev.u0 if rec.best_u is None else rec.best_u
    out = {"curve": rec.curve, "final_loss": rec.best, "u": [float(x) for x in u],
           "overhead_s_per_point": (wall - (ev.spent - spent0)) / max(rec.evals, 1),
           "compile_s": 0.0, "failed_evals": rec.failed}
    if getattr(rec, "choice", None):
        out["ngopt_choice"] = rec.choice
    return out


def _run_ours(method, objective, seed, budget, popsize, sigma0=None) -> dict:
    import tuning

    r = tuning.tune(objective, method=method, steps=None, time_budget=budget, seed=seed,
                    popsize=popsize, sigma0=sigma0, progress=False)
    h = r.history
    curve = {"time": [0.0, *map(float, h["time"])],
             "best_loss": [float(r.initial_loss), *(min(float(r.initial_loss), float(b))
                                                     for b in h["best_loss"])],
             "evals": [0, *map(int, h["evals"])]}
    return {"curve": curve, "final_loss": float(r.loss), "u": [float(x) for x in r.u],
            "overhead_s_per_point": None, "compile_s": float(r.compile_time),
            "failed_evals": _failed(r)}


def _failed(result) -> int | None:
    """Evaluations that were not finite (``stats["failed"]``; older: ``n_rejected``)."""
    stats = getattr(result, "stats", None)
    return stats.get("failed") if isinstance(stats, dict) else getattr(result, "n_rejected", None)


def run(args) -> int:
    for k, v in (QUICK if args.quick else DEFAULTS).items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    ours = [m.strip() for m in args.methods.split(",") if m.strip()]
    peers = [m.strip() for m in args.peers.split(",") if m.strip()]
    bad = [m for m in ours if m in PEERS] + [m for m in peers if m not in PEERS]
    if bad:
        raise SystemExit(f"unknown or misplaced method {', '.join(bad)}: --methods names "
                         f"tuning.tune's methods, --peers some of {', '.join(PEERS)}")
    methods = ours + peers
    missing = _peers_missing(methods)
    if missing:
        print(missing, file=sys.stderr)
        return 2
    seeds = [int(s) for s in str(args.seeds).split(",")]
    budgets = sorted(float(b) for b in str(args.budgets).split(","))
    shard = parse_shard(args.shard)
    loadavg = {"start": list(os.getloadavg())}

    import jax
    import numpy as np

    jax.config.update("jax_compilation_cache_dir", os.path.join(HERE, "out", "jax_cache"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    sys.path.insert(0, HERE)
    import bench_tuning


    t0 = time.perf_counter()
    objective = _objective(args)
    ev = Evaluator(objective)
    box = Box(objective.space)
    shim = _nevergrad_shim() if any(m.startswith("ngopt") for m in methods) else None
    heldout = bench_tuning._heldout(objective.space.names, 0.5, args.heldout_draws)
    paper = heldout(heldout.defaults)
    setup = time.perf_counter() - t0
    print(f"objective {len(objective.space.names)} parameters ({', '.join(objective.space.names)})"
          f", start loss {ev.start_loss:.4g}; compiled in {ev.compile_s:.1f} s, "
          f"{ev.throughput[BATCH]:.0f} evals/s in batches of {BATCH}, {ev.throughput[1]:.0f} "
          f"one at a time; setup {setup:.0f} s", flush=True)

    runs = []
    for method, seed in plan(methods, seeds, shard):
        try:
            if method in PEERS:
                out = _run_peer(method, ev, box, seed, budgets[-1])
            else:
                out = _run_ours(method, objective, seed, budgets[-1], args.popsize,
                                args.sigma0)
            values = objective.space.as_dict(objective.space.to_values(
                jax.numpy.asarray(out["u"])))
            # the same function for all: the final point's loss by the shared evaluator
            out["final_loss_reevaluated"] = float(ev(np.asarray([out["u"]]))[0])
            held = heldout(values)
            out["heldout_ratio"] = max(held[k][m] / paper[k][m] for k in held
                                       for m in ("mu_e", "e_max"))
            out["values"] = values
        except Exception as exc:  # a peer's failure is a result, not the end of the bench
            out = {"error": f"{type(exc).__name__}: {exc}", "curve": {"time": [], "best_loss": [],
                                                                     "evals": [0]}}
        out.update(method=method, seed=seed)
        out["curve"] = downsample(out["curve"])
        runs.append(out)
        if out.get("error"):
            print(f"{method} seed {seed}: FAILED {out['error']}", flush=True)
        else:
            at = "  ".join(f"{b:g}s {best_at(out['curve'], b):.4g}" for b in budgets)
            print(f"{method} seed {seed}: {at}; {out['curve']['evals'][-1]} evals "
                  f"({out['failed_evals']} failed); held-out {out['heldout_ratio']:.3f}",
                  flush=True)
    loadavg["end"] = list(os.getloadavg())
    settings = {"objective": args.objective, "T": args.T, "methods": methods, "seeds": seeds,
                "budgets": budgets, "heldout_draws": args.heldout_draws, "popsize": args.popsize,
                "sigma0": args.sigma0,
                "shard": args.shard, "cpu": args.cpu, "quick": args.quick,
                "env": {k: os.environ.get(k) for k in SINGLE_THREAD},
                "jax_devices": len(jax.devices()),
                "affinity": sorted(os.sched_getaffinity(0))}
    report = build_report(runs, settings, loadavg, {
        "throughput_evals_per_s": ev.throughput, "compile_s": ev.compile_s,
        "start_loss": ev.start_loss, "paper_heldout": paper, "nevergrad_shim": shim,
        "names": list(objective.space.names), "moved": list(ev.moved)})
    _write(report, args.out, args.md)
    return 0


def _write(report, out, md):
    from fpic_jax.files import to_json

    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    with open(out, "w") as f:
        json.dump(to_json(report), f, indent=1)
    table = markdown(report)
    print(table)
    if md:
        with open(md, "w") as f:
            f.write(table)
    print(f"wrote {out}" + (f", {md}" if md else ""))


def merge(args) -> int:
    reports = []
    for path in args.shards:
        with open(path) as f:
            reports.append(json.load(f))
    _write(merge_reports(reports), args.out, args.md)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run this shard's (method, seed) runs")
    r.add_argument("--objective", choices=("default", "rig5"), default="default",
                   help="fpic tune's default objective (7 parameters) or the 5-parameter rig "
                        "objective of docs/tuning.md (default: default)")
    r.add_argument("--T", type=float, default=None, help="training horizon [s] (default: 20)")
    r.add_argument("--methods", default="cmaes",
                   help="our methods (tuning.tune), comma-separated (default: cmaes)")
    r.add_argument("--peers", default=",".join(PEERS),
                   help=f"peers, comma-separated (default: {','.join(PEERS)}; '' for none)")
    r.add_argument("--seeds", default=None, help="comma-separated (default: 0,1,2,3,4)")
    r.add_argument("--budgets", default=None,
                   help="wall seconds after compilation at which the best loss is read; each "
                        "run lasts the largest (default: 10,40,120)")
    r.add_argument("--popsize", type=int, default=BATCH, help="our CMA-ES/random population")
    r.add_argument("--sigma0", type=float, default=None,
                   help="our CMA-ES's initial step (default: the solver's, a third of the box)")
    r.add_argument("--heldout-draws", type=int, default=None, dest="heldout_draws",
                   help="unseen mismatch draws per load of the held-out check (default: 3)")
    r.add_argument("--shard", default="0/1", help="I/N: run every N-th run from the I-th")
    r.add_argument("--cpu", type=int, default=None, help="pin this process to core C")
    r.add_argument("--quick", action="store_true",
                   help="smoke run: T = 11 s, seed 0, a 3-s budget, 1 held-out draw (an "
                        "option given explicitly wins)")
    r.add_argument("--out", default="bench/out/peers.json")
    r.add_argument("--md", default=None, help="also write the Markdown table here")
    m = sub.add_parser("merge", help="combine shard reports into one")
    m.add_argument("shards", nargs="+")
    m.add_argument("--out", default="bench/out/peers.json")
    m.add_argument("--md", default=None)
    args = p.parse_args(argv)
    if args.cmd == "merge":
        return merge(args)
    for k, v in SINGLE_THREAD.items():  # before jax and numpy are imported (run imports them)
        os.environ.setdefault(k, v)
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
