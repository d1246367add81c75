"""Tuning benchmarks (not tests): the headline robust WSPD result, and gradient vs CMA-ES vs
random search at equal wall time.

    python bench/bench_tuning.py headline --steps 60 --out bench/out/headline.json
    python bench/bench_tuning.py compare --budgets 10,40,120 --out bench/out/compare.json

``headline`` tunes Λ, λ, p, λ_a of WSPD + abstract rotation on the rig, robustly (smooth max)
over no load / Load 1 / Load 2, on a 20 s trajectory (window 10-20 s: one period after the
transient) plus the Table III set-points with the constraint "overshoot ≤ limit", then reports
μ_e and e_max over the paper's full 10-45 s window and the set-point metrics for the paper's
gains (Λ = 25, λ = 95, p = 1, λ_a = 1) and the tuned ones. ``compare`` runs each method (adam, least
squares, hybrid, CMA-ES, random search) over several seeds on one objective with the same
wall-time budget, reports median and spread, and plots best cost vs time.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

import fpic_jax as fj
import tuning
from fpic_jax.files import to_json
from tuning._plots import plot_loss_curves

#: The paper's hand tuning (Table III/IV) and the rig model's defaults of f_c [Hz], ε, q̈_max.
PAPER = {"Lambda": 25.0, "lam": 95.0, "p": 1.0, "lambda_a": 1.0, "f_c": 15.0, "eps": 0.1,
         "qdd_max": 255.0}
GAINS = ("Lambda", "lam", "p", "lambda_a")


def _scenarios(plant: str, T: float, window, kernel: dict, noise=(0.0, (0,)), **kw):
    """The rig's loads (window ``window``) or the arm (its Table II trajectory, window 1 s..T;
    ``noise`` = (σ [rad], seeds) of its sensor noise)."""
    if plant == "puma3":
        sigma, seeds = noise
        return tuning.puma_scenarios(T=T, window=(min(1.0, 0.5 * T), T), noise_sigma=sigma,
                                     noise_seeds=seeds,
                                     **{k: v for k, v in kw.items() if k != "dither_draws"},
                                     **kernel)
    return tuning.motor_scenarios(T=T, window=window, **kw, **kernel)


def _kernel(args) -> dict:
    return {} if not getattr(args, "taps_M", 0) else {"kernel": "taps", "taps_M": args.taps_M}


def _start(args) -> dict[str, float]:
    """``--start Lambda=50.6 --start p=3.5`` -> ``{"Lambda": 50.6, "p": 3.5}``."""
    out = {}
    for item in getattr(args, "start", None) or []:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--start: expected NAME=VALUE; got {item!r}")
        out[name] = float(value)
    return out


def _names(args) -> tuple[str, ...]:
    return tuning.expand_joints(args.params.split(","),
                                fj.PLANT_JOINTS[getattr(args, "plant", "dc-motor")],
                                getattr(args, "taps_M", 0) or None)


def _objective(names, T_train, with_setpoints, limit, args_w=1.0, settle_w=0.2, normalize=True,
               bounds=None, dither=0, plant="dc-motor", kernel=None, regularization=None,
               effort=0.0, noise=(0.0, (0,)), start=None, train_draws=0):
    """The training objective; ``start`` = {name: value} overrides of the scenarios' parameters
    (the tuner's start: a free kernel's taps then start from that p and ε); ``train_draws``
    model-mismatch draws per load (seed 0; the held-out check draws with seed 1)."""
    overrides = {**(kernel or {}), **(start or {})}  # scenario keywords
    sets = {"trajectory": _scenarios(plant, T_train, (10.0, T_train), overrides, noise,
                                     dither_draws=dither, mismatch_draws=train_draws)}
    if with_setpoints:
        sets["setpoints"] = tuning.motor_scenarios(experiment="setpoints", **overrides)
    terms = {"mu_e": 1.0, "e_max": 1.0}
    if effort:  # the arm: the effort beyond the ideal force; the rig: the PWM's variation
        terms["effort_excess" if plant == "puma3" else "chattering"] = effort
    # fpic tune's recipe (q̈_max below the share of R the rig accepts) with this bench's terms
    return tuning.default_objective(
        plant, scenarios=sets, params=names, terms=terms,
        setpoint_terms={"overshoot_excess": args_w, "settle": settle_w}, overshoot_limit=limit,
        term_options={"overshoot_temp": 5e-5}, bounds=bounds, regularization=regularization,
        normalize=normalize)


def _evaluate(values: dict, limit: float, draws: int = 0, kernel=None) -> dict:
    """Full 45 s trajectory (window 10-45 s) and set-points, per load (and per model-mismatch
    draw, ``draws`` per load, seed 1: plants the tuner never saw), exact metrics."""
    names = tuple(values)
    space = tuning.param_space(names)
    opts = tuning.TermOptions(overshoot_limit=limit)
    tr = tuning.motor_scenarios(T=45.0, mismatch_draws=draws, seed=1, **(kernel or {}))
    sp = tuning.motor_scenarios(experiment="setpoints", mismatch_draws=draws, seed=1,
                                **(kernel or {}))
    obj = tuning.make_objective(space, [tuning.Task(tr, {"mu_e": 1.0}, options=opts),
                                        tuning.Task(sp, {"overshoot": 1.0}, options=opts)],
                                normalize=False)
    _, ev = jax.jit(obj.evaluate_values)(np.array([values[n] for n in names]))
    out = {}
    for task, m, st in zip(obj.tasks, ev.metrics, ev.status, strict=True):
        for b, lab in enumerate(task.scenarios.labels):
            key = f"{task.scenarios.experiment}/{lab}"
            out[key] = {k: float(np.asarray(v)[b]) for k, v in m.items()}
            out[key]["status"] = fj.describe(int(np.asarray(st)[b]))
    return out


def _for_rig(values: dict) -> tuple[dict, str]:
    """The tuned values the rig accepts: q̈_max capped at 0.9·R (its check R > q̈_max). A q̈_max
    that large leaves the tanh limit inactive at PWM scale, so the cap changes the response by
    at most rounding (the evaluation runs on the capped values)."""
    R = float(fj.MOTOR_CONTROL.R)
    if values.get("qdd_max", 0.0) >= R:
        cap = tuning.QDD_MAX_SHARE_OF_R * R
        return dict(values, qdd_max=cap), f"qdd_max {values['qdd_max']:.4g} -> {cap:g}"
    return dict(values), ""


def _save_gains(path, args, obj, names, values, before, after):
    """The tuned set as an ``fpic-gains/1`` record (what ``fpic rig export`` reads)."""
    knobs = obj.space.apply(obj.tasks[0].scenarios.knobs,
                            np.array([values[n] for n in obj.space.names]))
    numeric = lambda m: {k: {n: v for n, v in d.items() if not isinstance(v, str)}  # noqa: E731
                         for k, d in m.items()}
    record = fj.make_gains_record(
        controller="wspd", deformation="rotation", plant="dc-motor", loads=["none", "1", "2"],
        dt=obj.tasks[0].scenarios.loop.dt, params=knobs.control, sensing=knobs.sensing,
        tuned=[n for n in names if not n.startswith("taps@")],  # the kernel: its own field
        scenario={"experiments": ["trajectory", "setpoints"],
                  "T": {"trajectory": 45.0, "setpoints": 15.0}, "window": [10.0, 45.0],
                  "training_T": args.T_train, "mismatch_draws_evaluated": args.draws},
        objective=obj.describe(), metrics_before=numeric(before), metrics_after=numeric(after),
        method=args.method, kernel=tuning.kernel_record(obj.space, knobs),
        notes="python bench/bench_tuning.py headline "
        + " ".join(f"--{k.replace('_', '-')}={v}" for k, v in vars(args).items()
                   if k not in ("cmd", "out", "gains_out", "no_progress")))
    fj.save_gains(path, record)


def _run(method: str, obj, coarse, args, **kw):
    """``tuning.tune`` with ``method``, or for "staged" ``tuning.tune_staged`` from the global
    objective ``coarse``; ``--lr`` and ``--backtrack`` (gradient methods only) from ``args``."""
    backtrack = args.backtrack if method in ("adam", "sgd", "staged") else None
    if method == "staged":
        return tuning.tune_staged(coarse, obj, global_share=args.staged_share,
                                  learning_rate=args.lr, backtrack=backtrack, **kw)
    return tuning.tune(obj, method=method, learning_rate=args.lr, backtrack=backtrack, **kw)


def headline(args):
    t0 = time.perf_counter()
    names = _names(args)
    paper = {n: PAPER[n] for n in GAINS}  # the paper's controller, its exact kernel
    reg = {"taps_roughness": args.roughness} if args.taps_M and args.roughness else None
    obj = _objective(names, args.T_train, True, args.limit, args.os_weight, args.settle_weight,
                     bounds=tuning.parse_bounds(args.bounds), kernel=_kernel(args),
                     regularization=reg)
    coarse = None
    if args.method == "staged":  # CMA-ES on the parametric family, then adam on --params
        coarse = _objective(tuning.parametric_names(names), args.T_train, True, args.limit,
                            args.os_weight, args.settle_weight,
                            bounds=tuning.parse_bounds(args.bounds))
    res = _run(args.method, obj, coarse, args, steps=args.steps or None,
               time_budget=args.time_budget, seed=args.seed, progress=not args.no_progress)
    values, capped = _for_rig(res.values)
    before = _evaluate(paper, args.limit, args.draws)
    after = _evaluate(values, args.limit, args.draws, _kernel(args))
    rows = {}
    for k in before:
        for m in ("mu_e", "e_max", "overshoot_pct", "overshoot_meas_pct", "t_s"):
            if m in before[k]:
                rows.setdefault(k, {})[f"{m} paper"] = before[k][m]
                rows[k][f"{m} tuned"] = after[k][m]
                if m in ("mu_e", "e_max"):
                    rows[k][f"{m} gain %"] = 100 * (1 - after[k][m] / before[k][m])
    print(f"tuned: {res.values}  loss {res.initial_loss:.4g} -> {res.loss:.4g}; "
          f"{res.stats.get('rejected', 0)} rejected; {time.perf_counter() - t0:.0f} s in all")
    if capped:
        print(f"evaluated and exported with {capped}")
    print(fj.format_table(rows))
    report = {"tuned": res.values, "exported": values, "capped": capped, "paper": paper,
              "before": before, "after": after, "loss": [res.initial_loss, res.loss],
              "history": _curves(res), "compile_s": res.compile_time, "settings": vars(args),
              "wall_s": time.perf_counter() - t0, **_stages(res)}
    if "stages" in res.stats:  # where adam started: the global best lifted, same metrics
        lifted = tuning.lift_values(res.stats["stages"][0]["values"], obj)
        lifted, _ = _for_rig(dict(zip(obj.space.names, map(float, lifted), strict=True)))
        report["global"]["after"] = _evaluate(lifted, args.limit, args.draws, _kernel(args))
    _save(args.out, report)
    if args.gains_out:
        _save_gains(args.gains_out, args, obj, names, values, before, after)
        print(f"wrote {args.gains_out}")
    plot_loss_curves(os.path.splitext(args.out)[0] + "_loss.png", {args.method: res.history})


#: ``compare``'s methods: tuning.tune's and "staged" (tuning.tune_staged: CMA-ES on the
#: parametric family with the paper's kernel, then adam on the free kernel from its best).
COMPARE_METHODS = (*tuning.METHODS, "staged")


def _method_spec(item: str, popsize: int) -> tuple[str, str, int]:
    """``"cmaes:16"`` -> (label, method, popsize); a bare name takes ``--popsize``."""
    name, _, pop = item.partition(":")
    if name not in COMPARE_METHODS:
        raise SystemExit(f"--methods: unknown method {name!r}; valid: "
                         f"{', '.join(COMPARE_METHODS)}")
    return item, name, int(pop) if pop else popsize


def _heldout(names, limit: float, draws: int, plant: str = "dc-motor", kernel=None,
             T_arm: float = 10.0, noise=(0.0, (0,)), seed: int = 1):
    """One compiled evaluator of held-out scenarios (the rig: 45 s, window 10-45 s, every load;
    the arm: its trajectory over T_arm, with unseen noise seeds when ``noise`` has σ > 0; and
    ``draws`` unseen mismatch draws each, of ``seed``): ``values -> {scenario: metrics}``."""
    space = tuning.param_space(names)
    opts = tuning.TermOptions(overshoot_limit=limit)
    T = T_arm if plant == "puma3" else 45.0
    unseen = (noise[0], tuple(1000 + int(s) for s in noise[1]))
    tr = _scenarios(plant, T, (10.0, 45.0), kernel or {}, unseen, mismatch_draws=draws, seed=seed)
    obj = tuning.make_objective(space, [tuning.Task(tr, {"mu_e": 1.0}, options=opts)],
                                normalize=False)
    f = jax.jit(obj.evaluate_values)

    def evaluate(values):
        _, ev = f(np.array([values[n] for n in names]))
        return {lab: {k: float(np.asarray(v)[b]) for k, v in ev.metrics[0].items()}
                for b, lab in enumerate(tr.labels)}

    space = obj.space  # with the plant's joint count (per-joint gains)
    evaluate.defaults = space.as_dict(space.initial(obj.base_knobs[0]))  # the paper's values
    return evaluate


def _curves(result) -> dict:
    """A run's history without the parameter vector at every step (353 numbers a step for the
    350-tap kernel: the bulk of a record, read by nothing; the final values are kept apart)."""
    return {k: v for k, v in result.history.items() if k != "values"}


def _stages(result) -> dict:
    """A staged run's global phase: its values, time [s], evaluations and the cost of its best
    point lifted into the fine objective (what the refinement started from)."""
    if "stages" not in result.stats:
        return {}
    g, local = result.stats["stages"]
    return {"global": {"values": g["values"], "loss": g["loss"], "time_s": g["time"],
                       "evals": g["evals"], "lifted_loss": local["lifted_loss"]}}


def _best_at(history, budget: float) -> float:
    """Best-so-far cost at ``budget`` s after compilation (inf before the first evaluation)."""
    best = [b for t, b in zip(history["time"], history["best_loss"], strict=True) if t <= budget]
    return float(best[-1]) if best else float("inf")


def compare(args):
    """Each method × seed on one objective, run for the largest budget; the best-so-far cost at
    every budget (10/40/120 s after compilation by default, compile time apart), the time each
    first reaches CMA-ES's median at each budget, and every tuned set on held-out loads and
    unseen model-mismatch draws, median and spread: the worst μ_e, e_max ratio to the paper's
    gains (``heldout_worst_ratio``; with a free kernel: the paper's kernel in M taps) and to the
    paper's controller itself, exact kernel (``heldout_worst_ratio_to_paper_controller``).
    ``--start`` moves the tuners' start, not these references."""
    names = _names(args)
    noise = (args.noise_sigma, tuple(int(s) for s in args.noise_seeds.split(",")))
    reg = {"taps_roughness": args.roughness} if args.taps_M and args.roughness else None
    obj = _objective(names, args.T_train, False, args.limit,
                     bounds=tuning.parse_bounds(args.bounds), dither=args.dither,
                     plant=args.plant, kernel=_kernel(args), regularization=reg,
                     effort=args.effort, noise=noise, start=_start(args),
                     train_draws=args.train_draws)
    budgets = sorted(float(b) for b in args.budgets.split(","))
    specs = [_method_spec(m, args.popsize) for m in args.methods.split(",")]
    heldout = _heldout(names, args.limit, args.heldout_draws, args.plant, _kernel(args),
                       args.T_train, noise)
    paper = heldout(heldout.defaults)  # the paper's gains (and kernel: M taps of it)
    # the paper's controller itself (its exact kernel), the reference across kernel families
    plain = tuple(n for n in names if not n.startswith("taps@"))
    exact = (_heldout(plain, args.limit, args.heldout_draws, args.plant, None, args.T_train,
                      noise) if args.taps_M else heldout)
    paper_exact = exact(exact.defaults)
    worst = lambda held, ref: max(held[k][m] / ref[k][m]  # noqa: E731
                                  for k in held for m in ("mu_e", "e_max"))
    coarse = None
    if any(method == "staged" for _, method, _ in specs):  # its global phase: the parametric
        # family (p and ε in place of the taps) with the paper's kernel
        coarse = _objective(tuning.parametric_names(names), args.T_train, False, args.limit,
                            bounds=tuning.parse_bounds(args.bounds), dither=args.dither,
                            plant=args.plant, effort=args.effort, noise=noise,
                            start=_start(args), train_draws=args.train_draws)
    runs = {label: [] for label, _, _ in specs}
    for label, method, pop in specs:
        for seed in range(args.seeds):
            r = _run(method, obj, coarse, args, steps=None, time_budget=budgets[-1],
                     popsize=pop, seed=seed, starts=args.starts if method == "lm" else 1,
                     progress=not args.no_progress)
            held = heldout(r.values)
            w = (worst(held, paper), worst(held, paper_exact))
            runs[label].append((r, w))
            print(f"{label} seed {seed}: best {r.loss:.5g} after {r.history['time'][-1]:.1f} s, "
                  f"{r.history['evals'][-1]} evals (compile {r.compile_time:.1f} s); held-out "
                  f"worst ratio to the paper's gains {w[0]:.3f} (to its controller, exact "
                  f"kernel: {w[1]:.3f})",
                  flush=True)
            if "stages" in r.stats:
                g = _stages(r)["global"]
                print(f"{'':10s} global phase {g['time_s']:.1f} s, {g['evals']} evals: its best "
                      f"{g['loss']:.4g} lifted into --params costs {g['lifted_loss']:.4g}",
                      flush=True)
    ref = {b: float(np.median([_best_at(r.history, b) for r, _ in runs["cmaes"]]))
           for b in budgets} if "cmaes" in runs else {}
    spread = lambda v: {"median": float(np.median(v)), "min": float(np.min(v)),  # noqa: E731
                        "max": float(np.max(v))}
    summary = {}
    for label, rs in runs.items():
        at = {b: np.array([_best_at(r.history, b) for r, _ in rs]) for b in budgets}
        held = np.array([w for _, w in rs])
        reach = {f"{b:g}s": [next((t for t, c in zip(r.history["time"], r.history["best_loss"],
                                                      strict=True) if c <= goal), None)
                             for r, _ in rs] for b, goal in ref.items()}
        summary[label] = {
            "cost_at": {f"{b:g}s": spread(v) for b, v in at.items()},
            "heldout_worst_ratio": spread(held[:, 0]),
            "heldout_worst_ratio_to_paper_controller": spread(held[:, 1]),
            "compile_s": [r.compile_time for r, _ in rs],
            "cmaes_median_at": {f"{b:g}s": g for b, g in ref.items()},
            "reaches_cmaes_median_at_s": reach,
        }
        line = "  ".join(f"{b:g}s {np.median(v):.4g} [{v.min():.4g}, {v.max():.4g}]"
                         for b, v in at.items())
        print(f"{label:10s} {line}  held-out {np.median(held[:, 0]):.3f} (to the paper's "
              f"controller {np.median(held[:, 1]):.3f})", flush=True)
        for b, goal in ref.items():
            print(f"{'':10s} reaches CMA-ES's {b:g}-s median {goal:.4g} at {reach[f'{b:g}s']} s",
                  flush=True)
    _save(args.out, {"summary": summary, "settings": vars(args), "paper_heldout": paper,
                     "paper_controller_heldout": paper_exact,
                     "runs": {m: [{"values": r.values, "loss": r.loss, "history": _curves(r),
                                   "compile_s": r.compile_time, "heldout_worst_ratio": w[0],
                                   "heldout_worst_ratio_to_paper_controller": w[1],
                                   **_stages(r)}
                                  for r, w in rs] for m, rs in runs.items()}})
    plot_loss_curves(os.path.splitext(args.out)[0] + ".png",
                     {f"{m} (seed {i})": r.history for m, rs in runs.items()
                      for i, (r, _) in enumerate(rs)})


def heldout_metrics(args):
    """Every run of ``compare`` records re-evaluated on their held-out scenarios: per metric
    (μ_e, e_max, σ_e) the worst ratio to the paper's controller over the scenarios, median and
    spread per method. μ_e and σ_e average over the window, so they resolve below the one
    encoder count that bounds e_max."""
    metrics = ("mu_e", "e_max", "sigma_e")
    out = {}
    for path in args.records:
        with open(path) as f:
            rec = json.load(f)
        st = argparse.Namespace(**{"noise_sigma": 0.0, "noise_seeds": "0", "plant": "dc-motor",
                                   "taps_M": 0, **rec["settings"]})
        noise = (st.noise_sigma, tuple(int(x) for x in str(st.noise_seeds).split(",")))
        ref = rec["paper_controller_heldout"]
        evaluators, summary = {}, {}
        for method, runs in rec["runs"].items():
            ratios = []
            for run in runs:
                names = tuple(run["values"])
                if names not in evaluators:  # one compilation per parameter set
                    evaluators[names] = _heldout(names, st.limit, st.heldout_draws, st.plant,
                                                 _kernel(st), st.T_train, noise)
                held = evaluators[names](run["values"])
                ratios.append({m: max(held[k][m] / ref[k][m] for k in held) for m in metrics})
            summary[method] = {m: {"median": float(np.median([r[m] for r in ratios])),
                                   "min": float(min(r[m] for r in ratios)),
                                   "max": float(max(r[m] for r in ratios)),
                                   "runs": [r[m] for r in ratios]} for m in metrics}
            print(f"{os.path.basename(path)} {method:10s} " + "  ".join(
                f"{m} {summary[method][m]['median']:.4f} [{summary[method][m]['min']:.4f}, "
                f"{summary[method][m]['max']:.4f}]" for m in metrics), flush=True)
        out[path] = summary
    _save(args.out, out)


def gradcost(args):
    """The cost of a gradient against the free kernel's size M: on the rig's trajectory
    objective (3 loads, ``--T-train`` s), the wall time of one value and of one reverse-mode
    value-and-gradient, checkpointed (⌈√N⌉) and with ``weights_adjoint``, after compilation,
    best of ``--repeats``."""
    rows = {}
    for M in (int(m) for m in args.M.split(",")):
        names = tuning.expand_joints(["Lambda", "lam", "lambda_a", "taps@*"], 1, M)
        obj = _objective(names, args.T_train, False, 0.5, kernel={"kernel": "taps",
                                                                  "taps_M": M})
        u, _ = obj.space.initial_u(obj.space.initial(obj.base_knobs[0]))
        u = jax.numpy.asarray(u)
        f = jax.jit(obj.value).lower(u).compile()
        g = jax.jit(jax.value_and_grad(tuning.with_checkpoint(obj).value)).lower(u).compile()
        a = jax.jit(jax.value_and_grad(tuning.with_weights_adjoint(obj).value)).lower(u).compile()

        def best(fn, u=u):
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(fn(u))
                times.append(time.perf_counter() - t0)
            return min(times)

        tf, tg, ta = best(f), best(g), best(a)
        rows[f"M = {M}"] = {"parameters": len(names), "value [s]": tf,
                            "value_and_grad [s]": tg, "ratio": tg / tf,
                            "with weights_adjoint [s]": ta, "adjoint ratio": ta / tf}
        print(f"M = {M}: {len(names)} parameters, value {tf:.3f} s, value_and_grad {tg:.3f} s "
              f"(checkpointed), ratio {tg / tf:.2f}; weights_adjoint {ta:.3f} s, ratio "
              f"{ta / tf:.2f}", flush=True)
    print(fj.format_table(rows))
    _save(args.out, {"rows": rows, "settings": vars(args)})


def horizon(args):
    """The gradient against the horizon: at the paper's gains, for each training horizon T
    (window 10..T s, 3 loads), the norms of the first- and zeroth-order estimates of the
    σ-smoothed loss's gradient, their cosine and the inverse-variance weight α
    (tuning.smoothed_gradient, S antithetic pairs)."""
    rows = {}
    names = tuple(args.params.split(","))
    for T in (float(t) for t in args.horizons.split(",")):
        obj = _objective(names, T, False, 0.5, dither=args.dither)
        u, _ = obj.space.initial_u(obj.space.initial(obj.base_knobs[0]))
        lg = tuning.loss_and_grad(obj, "forward")
        est = jax.jit(lambda u, k, lg=lg: tuning.smoothed_gradient(
            lg, u, k, sigma=args.sigma, samples=args.samples))(jax.numpy.asarray(u),
                                                               jax.random.key(0))
        rows[f"T = {T:g} s"] = {
            "|g1| (AD)": float(np.linalg.norm(est.first_order)),
            "|g0| (zeroth order)": float(np.linalg.norm(est.zeroth_order)),
            "cosine": float(est.cosine), "alpha (AD weight)": float(est.weight),
            "sd g1": float(np.sqrt(est.var_first)), "sd g0": float(np.sqrt(est.var_zero))}
        print(f"T = {T:g} s: {rows[f'T = {T:g} s']}", flush=True)
    print(fj.format_table(rows))
    _save(args.out, {"rows": rows, "settings": vars(args)})


def _save(path, obj):
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with open(path, "w") as f:
        json.dump(to_json(obj), f, indent=1)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    h = sub.add_parser("headline")
    h.add_argument("--steps", type=int, default=60,
                   help="tuning steps (generations for CMA-ES); 0 with --time-budget: no limit")
    h.add_argument("--time-budget", type=float, default=None, dest="time_budget",
                   help="wall seconds after compilation (the run stops at whichever comes first)")
    h.add_argument("--out", default="bench/out/headline.json")
    h.add_argument("--method", default="adam", choices=COMPARE_METHODS)
    h.add_argument("--draws", type=int, default=0,
                   help="also evaluate on this many model-mismatch draws per load (unseen)")
    h.add_argument("--gains-out", default=None, help="write the tuned set as fpic-gains/1")
    h.add_argument("--seed", type=int, default=0, help="of CMA-ES / random search (default: 0)")
    c = sub.add_parser("compare")
    c.add_argument("--budgets", default="10,40,120",
                   help="wall seconds after compilation at which the best cost is read; each run "
                        "lasts the largest (default: 10,40,120)")
    c.add_argument("--heldout-draws", type=int, default=3,
                   help="unseen model-mismatch draws per load of the held-out check (default: 3)")
    c.add_argument("--popsize", type=int, default=8)
    c.add_argument("--methods", default="adam,lm,hybrid,cmaes,cmaes:16,random",
                   help="comma-separated tuning methods, NAME or NAME:POPSIZE (default: "
                        "adam,lm,hybrid,cmaes,cmaes:16,random; add sep-cmaes for many "
                        "parameters, staged for CMA-ES on the parametric family then adam)")
    c.add_argument("--seeds", type=int, default=5, help="seeds per method (default: 5)")
    c.add_argument("--starts", type=int, default=8, help="starts of lm's multi-start batch")
    c.add_argument("--dither", type=int, default=0,
                   help="encoder grid phases per scenario (tuning.motor_scenarios dither_draws)")
    c.add_argument("--out", default="bench/out/compare.json")
    c.add_argument("--plant", choices=("dc-motor", "puma3"), default="dc-motor",
                   help="the rig (default) or the arm (per-joint gains: --params 'Lambda@*,lam@*')")

    c.add_argument("--effort", type=float, default=0.0,
                   help="weight of an effort term (the arm: effort_excess, RMS of Q - Q*; the rig: "
                        "chattering), so that the optimum is not at the gains' upper bounds")
    c.add_argument("--start", action="append", default=[], metavar="NAME=VALUE",
                   help="start from these values (repeatable; e.g. a parametric result, whose p "
                        "and ε then shape a free kernel's first taps); the held-out ratios stay "
                        "to the paper's values")
    c.add_argument("--train-draws", type=int, default=0, dest="train_draws",
                   help="model-mismatch draws per load in the training scenarios (seed 0; the "
                        "held-out draws use seed 1)")
    c.add_argument("--noise-sigma", type=float, default=0.0, dest="noise_sigma",
                   help="the arm's sensor noise σ [rad] (the held-out check draws unseen seeds)")
    c.add_argument("--noise-seeds", default="0", dest="noise_seeds",
                   help="comma-separated noise seeds of the training scenarios (default: 0)")
    for q in (h, c):
        q.add_argument("--staged-share", type=float, default=tuning.HYBRID_GLOBAL_SHARE,
                       dest="staged_share",
                       help="staged: the share of the budget its global phase (CMA-ES on the "
                            "parametric family, the paper's kernel) takes before adam on "
                            "--params")
        q.add_argument("--taps-M", type=int, default=0, dest="taps_M",
                       help="a free kernel of M taps (then --params ...,taps@*)")
        q.add_argument("--roughness", type=float, default=1e-3,
                       help="weight of the free kernel's smoothness regulariser (default: 1e-3)")
        q.add_argument("--T-train", type=float, default=20.0, dest="T_train")
        q.add_argument("--lr", type=float, default=0.1)
        q.add_argument("--backtrack", type=float, default=None,
                       help="adam/sgd: reject points above this multiple of the best loss "
                            "(tuning.tune backtrack)")
        q.add_argument("--limit", type=float, default=0.5, help="overshoot limit [%%]")
        q.add_argument("--os-weight", type=float, default=0.01,
                       help="weight of the overshoot penalty (overshoot - limit)^2")
        q.add_argument("--settle-weight", type=float, default=0.2,
                       help="weight of the smooth settling time (normalised by the start's)")
        q.add_argument("--params", default=",".join(GAINS),
                       help="tuned names (default: the gains; add f_c for the IIR cut-off)")
        q.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI",
                       help="tuning interval of a parameter (repeatable)")
        q.add_argument("--no-progress", action="store_true")
    hm = sub.add_parser("heldout", help="compare records' runs re-evaluated held-out, per metric")
    hm.add_argument("records", nargs="+", help="compare records (JSON)")
    hm.add_argument("--out", default="bench/out/heldout_metrics.json")
    gc = sub.add_parser("gradcost", help="the cost of a gradient against the free kernel's M")
    gc.add_argument("--M", default="16,64,350")
    gc.add_argument("--T-train", type=float, default=20.0, dest="T_train")
    gc.add_argument("--repeats", type=int, default=3)
    gc.add_argument("--out", default="bench/out/gradcost.json")
    hz = sub.add_parser("horizon", help="first/zeroth-order gradient estimates against T")
    hz.add_argument("--horizons", default="11,12.5,15,20")
    hz.add_argument("--params", default=",".join(GAINS))
    hz.add_argument("--sigma", type=float, default=0.05)
    hz.add_argument("--samples", type=int, default=8)
    hz.add_argument("--dither", type=int, default=0)
    hz.add_argument("--out", default="bench/out/horizon.json")
    args = p.parse_args(argv)
    # one compilation per objective across the many runs: the persistent cache serves repeats
    jax.config.update("jax_compilation_cache_dir", os.path.join("bench", "out", "jax_cache"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    {"headline": headline, "compare": compare, "gradcost": gradcost, "horizon": horizon,
     "heldout": heldout_metrics}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
