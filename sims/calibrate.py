"""The paper's rig, calibrated as far as its tables allow (issue 15; docs/calibration.md).

Fits the rig model's free parameters so that, with the paper's gains, simulated Table III
(set-points: settling time t_s and overshoot σ% per set-point, PID and WSPD without
deformation) and Table IV (trajectory: e_max, μ_e, σ_e, PID and WSPD with and without the
rotation, three loads) come as close as possible to the published rows. The residuals are log
ratios ``log((ours + floor)/(paper + floor))`` (a floor per metric: half an encoder count for
the errors, 20 ms for t_s, 1 % for σ%; e_ss is left out: the paper's are ±1–6 counts of either
sign, below what a model of its quantisation can be asked to match).

Free parameters: the plant's constants (``J``, ``tau_s``, ``omega0``, ``tau_c``), the encoder
chain's cut-off ``f_c`` and the deformation's output limit ``qdd_max`` (which the paper does not
give: our default 255 = the PWM full scale), continuous, in log space; and the sensing path's
structure (``iir_order`` 1 or 2, ``delay`` 0–2 steps), discrete. Every candidate of every
structure runs in one vmapped batch per loop (the structure options are traced registry values),
so a search is a few compiles. Search: a stratified random start over the box × every structure,
then CMA-ES (``tuning.cmaes``' engine, the ``cma`` package) in the continuous parameters of the
best structures. Only the public fpic_jax API is used.

Issue 24 (``--effects grid|all|full``): the bench's effects (deadband, τ_st, sag, i_lim,
backlash; :data:`EFFECT_BOUNDS`) are structure choices too, each on or off with its magnitude
a traced value (0 = off, bit for bit), and ``spring`` scales both loads' springs. The fit, its
cost by table part (:func:`cost_parts`), the ±35 % check (:func:`outside_band`), PID's
without-deformation gap (:func:`pid_gap`), each effect added alone (:func:`effect_scan`,
``--scan``) and removed alone (:func:`ablations`), and the preset (``--preset``:
:func:`preset_record`, the package's ``paper-rig``) are written with the rest.

``python -m sims.calibrate --out DIR`` writes ``calibration.json`` (the fit, the residual table,
the sensitivities) and ``table_iv_calibrated.md``/``table_iii_calibrated.md``; ``--quick`` is
a smoke run (short horizons, a few candidates) for the tests.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib
import sys
import time

import jax.numpy as jnp
import numpy as np

import fpic_jax as fj
from fpic_jax.files import check_output_path, write_json

from . import paper, rig_reference
from .scenarios import SETPOINT_GAINS, gains_label

#: The continuous free parameters and their search box (log-uniform).
BOUNDS: dict[str, tuple[float, float]] = {
    "J": (0.005, 0.15),
    "tau_s": (2.0, 12.0),
    "omega0": (6.0, 20.0),
    "tau_c": (0.003, 3.0),
    "f_c": (6.0, 45.0),
    "qdd_max": (200.0, 3000.0),
    # the spring's torque scale: both loads' D_s times ``spring`` (the paper gives the springs
    # in N/mm; the lever geometry l_e, l_t, l_r0 that turns them into a torque is ours; 1 =
    # today's)
    "spring": (0.5, 5.0),
}
#: The bench's effects (issue 24; registry plant parameters, 0 = off, today's model bit for
#: bit) and the box of each when on (log-uniform): deadband [PWM], static friction above
#: Coulomb τ_st [N·m], supply sag s_V, driver current limit i_lim (fraction of the stall
#: current), gearbox backlash β [rad] (the two-mass plant).
EFFECT_BOUNDS: dict[str, tuple[float, float]] = {
    "deadband": (1.0, 60.0),
    "tau_st": (0.01, 2.0),
    "sag": (0.01, 0.5),
    "i_lim": (0.2, 3.0),
    "backlash": (0.002, 0.08),
}
EFFECTS = tuple(EFFECT_BOUNDS)
PLANT = ("J", "tau_s", "omega0", "tau_c") + EFFECTS
FREE = tuple(BOUNDS) + EFFECTS
_BOX = {**BOUNDS, **EFFECT_BOUNDS}
#: Where an anchor's effect starts when its structure turns it on (unit-box coordinate): gentle
#: (a current limit is gentle high in its box, the others low).
#: (The first joint search started them at 0.25 (0.75 for i_lim): a backlash of 0.005 rad
#: and a deadband of 2.8 PWM alone already cost more than the effects could win back in 8
#: CMA-ES generations; docs/calibration.md.)
EFFECT_START = {"deadband": 0.05, "tau_st": 0.05, "sag": 0.05, "i_lim": 1.0, "backlash": 0.05}
#: The discrete structure choices (registry sensing parameters iir_order and delay).
STRUCTURES: tuple[tuple[int, int], ...] = tuple((o, d) for o in (2, 1) for d in (0, 1, 2))
LOADS = ("none", "1", "2")
CONTROLLERS = ("pid", "wspd")
DEFORMATIONS = ("rotation", "none")
IV_KEYS = ("e_max", "mu_e", "sigma_e")
#: Floors of the log ratios (metric -> floor).
FLOORS = {"e": 0.5 * paper.ENCODER_RESOLUTION, "t_s": 0.02, "sigma": 1.0}
#: Residual of a failed run (an error status): e^4 ≈ 55 × off.
FAILED = 4.0


@dataclasses.dataclass(frozen=True)
class Horizon:
    """Run lengths [s]: trajectory horizon and metrics window; set-point hold (Table III)."""

    T: float = 20.0
    window: tuple[float, float] = (10.0, 20.0)
    hold: float = 5.0

    @classmethod
    def paper(cls) -> Horizon:
        return cls(45.0, fj.PAPER_TRACKING_WINDOW, 5.0)

    @classmethod
    def quick(cls) -> Horizon:
        return cls(6.0, (3.0, 6.0), 2.0)


def nominal() -> dict[str, float]:
    """Today's rig model: the registry's defaults of the free parameters and structure."""
    plant = fj.MotorParams()
    out = {k: float(getattr(plant, k)) for k in ("J", "tau_s", "omega0", "tau_c")}
    out["f_c"] = float(fj.SensingParams().f_c)
    out["qdd_max"] = float(fj.MOTOR_CONTROL.qdd_max)
    out.update({k: float(getattr(plant, k)) for k in EFFECTS})
    out["spring"] = 1.0
    out["iir_order"], out["delay"] = 2.0, 0.0
    return out


def structure_of(x: dict) -> tuple:
    """A candidate's structure ``(iir_order, delay, effects on)`` (the effects whose magnitude
    is non-zero, in :data:`EFFECTS` order)."""
    return (int(x["iir_order"]), int(x["delay"]),
            tuple(k for k in EFFECTS if x.get(k, 0.0) > 0))


def structure_label(s: tuple) -> str:
    on = "+".join(s[2]) if len(s) > 2 and s[2] else "no effects"
    return f"iir_order={s[0]} delay={s[1]} {on}"


def _loop(controller: str, deformation: str, h: Horizon, backlash: bool = False):
    """The loop of one table row group; the plant with the bench's effects (their magnitudes
    traced: 0 = off, bit for bit), the two-mass plant when ``backlash``."""
    T = max(h.T, 3 * h.hold)
    loop, p = fj.motor_scenario(controller, deformation, T=T)
    plant = fj.dc_motor_backlash if backlash else fj.dc_motor_effects
    return loop.replace(reference=rig_reference.RIG_REFERENCE, plant=plant), p


def _variant(p, cand: dict, load: str, reference, q0, gains=None):
    plant = {k: cand.get(k, 0.0) for k in PLANT}
    sens = {k: cand[k] for k in ("f_c", "iir_order", "delay")}
    ctrl = {"qdd_max": cand["qdd_max"], **(gains or {})}
    spring = fj.motor_params(load).D_s * cand.get("spring", 1.0)
    base = p._replace(plant=fj.motor_params(load)._replace(D_s=spring), reference=reference,
                      q0=q0)
    out = fj.with_overrides(base, **plant, **sens, **ctrl)
    as_arr = lambda t: t._replace(**{k: jnp.asarray(getattr(t, k), jnp.float64)  # noqa: E731
                                     for k in t._fields})
    return out._replace(control=as_arr(out.control), sensing=as_arr(out.sensing),
                        plant=as_arr(out.plant))


def _run(loop, params: list, chunk: int = 64):
    """``(e, q, q_nom, t, status)`` numpy arrays of a batch, simulated in chunks."""
    es, qs, qn, st = [], [], [], []
    for i in range(0, len(params), chunk):
        part = params[i:i + chunk]
        out = fj.simulate_batch(loop, fj.stack_params(part))
        tr = out.trajectory
        es.append(np.asarray(tr.e)[:, :, 0])
        qs.append(np.asarray(tr.q)[:, :, 0])
        qn.append(np.asarray(tr.q_nom)[:, :, 0])
        st.append(np.asarray(out.status))
        t = np.asarray(tr.t)[0]
    return np.concatenate(es), np.concatenate(qs), np.concatenate(qn), t, np.concatenate(st)


def _tracking(e, t, window):
    w = (t >= window[0]) & (t <= window[1])
    a = np.abs(e[:, w])
    return {"e_max": a.max(1), "mu_e": a.mean(1), "sigma_e": a.std(1)}


def _setpoint_metrics(e, q, q_nom, t, dt, hold):
    """t_s and σ% per set-point ``(B, 3)`` of the first 3·hold seconds (fj.run_metrics)."""
    rows = t < 3 * hold
    ts, os_ = [], []
    for k in range(e.shape[0]):
        tr = fj.Trajectory(t=t[rows], q_nom=q_nom[k, rows, None], q=q[k, rows, None],
                           qd=None, e=e[k, rows, None], e_meas=e[k, rows, None], qd_meas=None,
                           qdd_meas=None, Q=np.zeros((rows.sum(), 1)), qdd_des=None,
                           qdd_def=None, qdd=None, angle=np.zeros(rows.sum()))
        sp = fj.run_metrics(tr, dt, None, setpoints=True).setpoints
        ts.append(np.asarray(sp.t_s, float)[:3])
        os_.append(np.asarray(sp.overshoot_pct, float)[:3])
    return np.asarray(ts), np.asarray(os_)


def simulate_tables(cands: list[dict], h: Horizon, progress=None) -> list[dict]:
    """Table IV and Table III metrics of each candidate (a dict of FREE + iir_order, delay).

    Returns per candidate ``{"iv": {(c, d, load): {e_max, mu_e, sigma_e, ok}},
    "iii": {label: {"t_s": (3,), "sigma": (3,), "ok"}}}``.
    """
    groups: dict[bool, list[int]] = {}
    for i, x in enumerate(cands):
        groups.setdefault(x.get("backlash", 0.0) > 0, []).append(i)
    out: list = [None] * len(cands)
    for backlash, idx in sorted(groups.items()):
        part = _simulate_group([cands[i] for i in idx], h, backlash, progress)
        for i, tb in zip(idx, part, strict=True):
            out[i] = tb
    return out


def _simulate_group(cands: list[dict], h: Horizon, backlash: bool, progress=None) -> list[dict]:
    """:func:`simulate_tables` of candidates that share one plant structure."""
    out = [{"iv": {}, "iii": {}} for _ in cands]
    for c in CONTROLLERS:
        for d in DEFORMATIONS:
            loop, p = _loop(c, d, h, backlash)
            cos = rig_reference.cosine(hold=h.hold)
            q0 = jnp.full((1,), 4 * math.pi)
            params = [_variant(p, x, load, cos, q0) for x in cands for load in LOADS]
            sp_gains = SETPOINT_GAINS[c] if d == "none" else []
            spr = rig_reference.setpoints(h.hold)
            params += [_variant(p, x, "none", spr, jnp.zeros(1), g) for x in cands
                       for g in sp_gains]
            e, q, qn, t, st = _run(loop, params)
            n_iv = len(cands) * len(LOADS)
            m = _tracking(e[:n_iv], t, h.window)
            ok = ~np.asarray(fj.is_error(st), bool)
            for i in range(len(cands)):
                for j, load in enumerate(LOADS):
                    k = i * len(LOADS) + j
                    out[i]["iv"][(c, d, load)] = {**{key: float(m[key][k]) for key in IV_KEYS},
                                                  "ok": bool(ok[k])}
            if sp_gains:
                ts, os_ = _setpoint_metrics(e[n_iv:], q[n_iv:], qn[n_iv:], t, loop.dt, h.hold)
                for i in range(len(cands)):
                    for j, g in enumerate(sp_gains):
                        k = i * len(sp_gains) + j
                        out[i]["iii"][gains_label(c, g)] = {
                            "t_s": ts[k], "sigma": os_[k], "ok": bool(ok[n_iv + k])}
            if progress:
                progress(f"{c}/{d}")
    return out


def residuals(tables: dict, iii_weight: float = 0.5) -> np.ndarray:
    """The log-ratio residual vector of one candidate's tables (Table IV, then Table III)."""
    r = []
    for (c, load), (with_, without) in paper.TABLE_IV.items():
        for d, row in (("rotation", with_), ("none", without)):
            m = tables["iv"][(c, d, load)]
            for key, pv in zip(IV_KEYS, row, strict=True):
                f = FLOORS["e"]
                r.append(math.log((m[key] + f) / (pv + f)) if m["ok"] else FAILED)
    for label, rows in paper.TABLE_III.items():
        m = tables["iii"][label]
        for j, (ts, _ess, sigma) in enumerate(rows):
            for key, pv in (("t_s", ts), ("sigma", sigma)):
                f, x = FLOORS[key], float(m[key][j])
                good = m["ok"] and math.isfinite(x)
                r.append(iii_weight * math.log((x + f) / (pv + f)) if good else FAILED)
    return np.asarray(r)


def residual_labels() -> list[tuple]:
    """What each entry of :func:`residuals` is: ``("iv", controller, deformation, load, key)``
    or ``("iii", gains label, set-point index, key)``, in the same order."""
    out = [("iv", c, d, load, key) for (c, load) in paper.TABLE_IV
           for d in ("rotation", "none") for key in IV_KEYS]
    out += [("iii", label, j, key) for label, rows in paper.TABLE_III.items()
            for j in range(len(rows)) for key in ("t_s", "sigma")]
    return out


def cost_parts(tables: dict) -> dict[str, float]:
    """:func:`cost` split by table row group (its parts add up to it): Table IV by controller
    and with/without deformation, Table III by controller and metric."""
    r = residuals(tables)
    out: dict[str, float] = {}
    for ri, lab in zip(r, residual_labels(), strict=True):
        group = (f"IV {lab[1].upper()} {'with' if lab[2] == 'rotation' else 'without'}"
                 if lab[0] == "iv" else f"III {lab[1].split()[0]} {lab[3]}")
        out[group] = out.get(group, 0.0) + 0.5 * float(ri * ri) / len(r)
    return out


def outside_band(tables: dict, tol: float = 0.35) -> list[str]:
    """The μ_e, e_max (Table IV) and t_s (Table III) figures more than ``tol`` off the paper's,
    of those where the paper's value is above one encoder count (the target's set)."""
    out = []
    for lab in residual_labels():
        if lab[0] == "iv" and lab[4] in ("mu_e", "e_max"):
            c, d, load, key = lab[1:]
            pv = paper.TABLE_IV[(c, load)][0 if d == "rotation" else 1][IV_KEYS.index(key)]
            m = tables["iv"][(c, d, load)]
            x = m[key] if m["ok"] else math.inf
            name = f"{c.upper()} {d} load {load} {key}"
        elif lab[0] == "iii" and lab[3] == "t_s":
            label, j = lab[1], lab[2]
            pv, x = paper.TABLE_III[label][j][0], float(tables["iii"][label]["t_s"][j])
            name = f"{label} set-point {j + 1} t_s"
        else:
            continue
        if pv > paper.ENCODER_RESOLUTION and not abs(x / pv - 1.0) <= tol:
            out.append(f"{name}: {x:.4g} vs {pv:.4g}")
    return out


def cost(tables: dict) -> float:
    """½‖r‖² / len(r): the mean squared log ratio (0 = every figure the paper's)."""
    r = residuals(tables)
    return float(0.5 * np.mean(r**2))


def _to_u(x: dict) -> np.ndarray:
    """The unit-box coordinates of a candidate (an effect that is off: 0)."""
    out = []
    for k in FREE:
        lo, hi = _BOX[k]
        v = x.get(k, 0.0)
        out.append(0.0 if k in EFFECT_BOUNDS and v <= 0 else
                   (math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo)))
    return np.array(out)


def _from_u(u, structure) -> dict:
    """The candidate at unit-box coordinates ``u`` of :data:`FREE` in ``structure``
    ``(iir_order, delay[, effects on])``: an effect not on is 0 whatever its coordinate."""
    u = np.clip(np.asarray(u, float), 0.0, 1.0)
    on = set(structure[2]) if len(structure) > 2 else set()
    x = {}
    for ui, k in zip(u, FREE, strict=True):
        lo, hi = _BOX[k]
        x[k] = (0.0 if k in EFFECT_BOUNDS and k not in on else
                float(math.exp(math.log(lo) + ui * (math.log(hi) - math.log(lo)))))
    x["iir_order"], x["delay"] = float(structure[0]), float(structure[1])
    return x


def _active(structure) -> np.ndarray:
    """Indices into :data:`FREE` of a structure's free coordinates (the continuous parameters
    and its effects that are on)."""
    on = set(structure[2]) if len(structure) > 2 else set()
    return np.array([i for i, k in enumerate(FREE) if k in BOUNDS or k in on])


def effect_structures(which: str = "grid", iir_order: int = 1,
                      delay: int = 0) -> tuple[tuple, ...]:
    """The joint search's structures ``(iir_order, delay, effects on)``: ``"grid"``: no
    effect, each effect alone, every effect but one, every effect (12 of the 32 subsets);
    ``"all"``: no effect and every effect (each effect's box reaches down to where it is under
    an encoder count or a PWM step, so the full structure nests the near-absence of each);
    ``"full"``: every effect only."""
    if which == "all":
        return tuple((iir_order, delay, on) for on in [(), EFFECTS])
    if which == "full":
        return ((iir_order, delay, EFFECTS),)
    one = [(k,) for k in EFFECTS]
    but_one = [tuple(e for e in EFFECTS if e != k) for k in EFFECTS]
    return tuple((iir_order, delay, on) for on in [(), *one, *but_one, EFFECTS])


def _say(msg: str) -> None:
    print(msg, flush=True)


def search(h: Horizon, n_random: int, generations: int, popsize: int, top: int, seed: int = 0,
           say=_say, structures=STRUCTURES, anchors=()):
    """Random start over the box × ``structures``, then CMA-ES per best structure.

    ``anchors``: candidates (e.g. an earlier fit) added to every structure's start, their
    effects (those off in it) started at :data:`EFFECT_START` when the structure has them.
    Returns ``(best candidate, its cost, history list, best per structure)``."""
    rng = np.random.default_rng(seed)
    history = []
    # stratified (Latin hypercube) samples of u, the nominal point first
    U = (rng.permuted(np.tile(np.arange(n_random), (len(FREE), 1)), axis=1).T
         + rng.random((n_random, len(FREE)))) / n_random
    starts = [_to_u({**nominal(), **a}) for a in (nominal(), *anchors)]
    for u, a in zip(starts, (nominal(), *anchors), strict=True):
        for k in EFFECTS:
            if a.get(k, 0.0) <= 0:
                u[FREE.index(k)] = EFFECT_START[k]
    U = np.concatenate([np.stack(starts).clip(0, 1), U])
    cands = [_from_u(u, s) for s in structures for u in U]
    t0 = time.perf_counter()
    costs = [cost(tb) for tb in simulate_tables(cands, h)]
    say(f"random start: {len(cands)} candidates in {time.perf_counter() - t0:.0f} s")
    for x, c in zip(cands, costs, strict=True):
        history.append({"stage": "random", **x, "cost": c})
    per_structure = {}
    for x, c in zip(cands, costs, strict=True):
        s = structure_of(x)
        if s not in per_structure or c < per_structure[s][1]:
            per_structure[s] = (x, c)
    for s, (_x, c) in sorted(per_structure.items(), key=lambda kv: kv[1][1]):
        say(f"  structure {structure_label(s)}: best random cost {c:.4f}")
    best_x, best_c = min(per_structure.values(), key=lambda v: v[1])
    if generations <= 0:
        return best_x, best_c, history, per_structure
    for s, (x, c) in sorted(per_structure.items(), key=lambda kv: kv[1][1])[:top]:
        per_structure[s] = refine(x, c, h, generations, popsize, seed, history, say)
        if per_structure[s][1] < best_c:
            best_x, best_c = per_structure[s]
    return best_x, best_c, history, per_structure


def refine(x: dict, c: float, h: Horizon, generations: int, popsize: int, seed: int = 0,
           history=None, say=_say, sigma0: float = 0.15) -> tuple[dict, float]:
    """CMA-ES (the ``cma`` package) in the continuous parameters and the effects that are on,
    from ``x`` (cost ``c``), its structure fixed; returns the best ``(candidate, cost)``."""
    import cma

    s = structure_of(x)
    idx = _active(s)
    u0 = _to_u(x)
    best = (dict(x), float(c))

    def full(v):
        u = u0.copy()
        u[idx] = v
        return _from_u(u, s)

    es = cma.CMAEvolutionStrategy(u0[idx], sigma0, {"popsize": popsize, "seed": seed + 1,
                                                    "verbose": -9, "bounds": [0, 1]})
    for g in range(generations):
        X = es.ask()
        cs = [cost(tb) for tb in simulate_tables([full(v) for v in X], h)]
        es.tell(X, cs)
        k = int(np.argmin(cs))
        if cs[k] < best[1]:
            best = (full(X[k]), float(cs[k]))
        if history is not None:
            history.append({"stage": f"cmaes {structure_label(s)}", "generation": g,
                            "cost": float(min(cs))})
        say(f"  cma-es {structure_label(s)} gen {g + 1}/{generations}: best {best[1]:.4f}")
    return best


def sensitivity(x: dict, h: Horizon, rel: float = 0.05) -> dict:
    """Which parameters the tables pin down: the Jacobian of the residuals in log parameters
    (central differences, ±``rel``), its singular values and each parameter's share of them.

    Returns ``{"jacobian": (m, k), "singular_values", "directions" (k, k rows = right singular
    vectors), "se_log": the 1-σ log-parameter uncertainty of a Gauss–Newton fit with the
    residual variance, "names"}``: over the continuous parameters and the effects that are on
    (an effect that is off has no log to perturb)."""
    names = [k for k in FREE if k in BOUNDS or x.get(k, 0.0) > 0]
    cands = []
    for k in names:
        for sgn in (1, -1):
            y = dict(x)
            y[k] = x[k] * math.exp(sgn * rel)
            cands.append(y)
    tabs = simulate_tables([x] + cands, h)
    r0 = residuals(tabs[0])
    J = np.stack([(residuals(tabs[1 + 2 * i]) - residuals(tabs[2 + 2 * i])) / (2 * rel)
                  for i in range(len(names))], axis=1)
    _, s, vt = np.linalg.svd(J, full_matrices=False)
    dof = max(1, len(r0) - len(names))
    s2 = float(r0 @ r0) / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    return {"names": names, "jacobian": J, "singular_values": s, "directions": vt,
            "se_log": np.sqrt(np.maximum(np.diag(cov), 0.0)), "residual_variance": s2}


def _gap(mu: dict, rot: dict) -> dict:
    return {"PID none μ_e": mu, "load-1 / no-load": mu["1"] / mu["none"],
            "without / with": float(np.mean([mu[k] / rot[k] for k in LOADS]))}


def pid_gap(tables: dict) -> dict:
    """PID without deformation: μ_e per load, Load 1 / no load (the paper: 0.225/0.066 = 3.4)
    and the mean without / with deformation (the paper: 3–10×)."""
    return _gap({k: tables["iv"][("pid", "none", k)]["mu_e"] for k in LOADS},
                {k: tables["iv"][("pid", "rotation", k)]["mu_e"] for k in LOADS})


def paper_pid_gap() -> dict:
    """:func:`pid_gap` of the paper's Table IV."""
    return _gap({k: paper.TABLE_IV[("pid", k)][1][1] for k in LOADS},
                {k: paper.TABLE_IV[("pid", k)][0][1] for k in LOADS})


def ablations(x: dict, h: Horizon, base: dict | None = None) -> list[dict]:
    """Which choice closes the gap: each of the calibrated values put back to today's model
    alone, and each added alone to today's model; each effect of ``x`` removed alone, and
    added alone (at ``x``'s magnitude) to ``base`` (the best fit without effects, default
    ``x`` without its effects). Cost, WSPD + rotation μ_e and e_max (Load 1), PID + rotation
    μ_e (Load 1) and PID without deformation's Load-1/no-load ratio of each (``h``)."""
    start = nominal()
    groups = {"qdd_max": ("qdd_max",), "iir_order": ("iir_order",), "f_c": ("f_c",),
              "plant (J, tau_s, omega0, tau_c)": ("J", "tau_s", "omega0", "tau_c"),
              "spring": ("spring",)}
    off = {k: 0.0 for k in EFFECTS}
    base = {**x, **off} if base is None else {**base, **off}
    cands = [("calibrated", dict(x)), ("today's model", dict(start))]
    for label, keys in groups.items():
        cands.append((f"calibrated, {label} as today", {**x, **{k: start[k] for k in keys}}))
    for label, keys in groups.items():
        cands.append((f"today's, {label} as calibrated", {**start, **{k: x[k] for k in keys}}))
    on = [k for k in EFFECTS if x.get(k, 0.0) > 0]
    if on:
        cands.append(("calibrated, every effect removed", {**x, **off}))
        for k in on:
            cands.append((f"calibrated, without {k}", {**x, k: 0.0}))
        cands.append(("best fit without effects", dict(base)))
        for k in on:
            cands.append((f"best fit without effects, with {k} only", {**base, k: x[k]}))
    tabs = simulate_tables([c for _, c in cands], h)
    rows = []
    for (label, _c), tb in zip(cands, tabs, strict=True):
        w, p_ = tb["iv"][("wspd", "rotation", "1")], tb["iv"][("pid", "rotation", "1")]
        rows.append({"model": label, "cost": cost(tb), "WSPD+rot μ_e L1": w["mu_e"],
                     "WSPD+rot e_max L1": w["e_max"], "PID+rot μ_e L1": p_["mu_e"],
                     "WSPD none μ_e L1": tb["iv"][("wspd", "none", "1")]["mu_e"],
                     "PID none μ_e L1/NL": pid_gap(tb)["load-1 / no-load"],
                     "PID none/rot": pid_gap(tb)["without / with"]})
    return rows


def effect_scan(x: dict, h: Horizon, us=(0.1, 0.4, 0.7), springs=(1.5, 2.0, 3.0)) -> list[dict]:
    """Each effect added alone to ``x`` at the unit-box coordinates ``us`` of its box (and the
    spring's torque scale at ``springs``): cost, its Table IV and Table III parts, PID without
    deformation per load and its Load-1/no-load ratio, WSPD + rotation μ_e per load."""
    cands = [("as fitted", dict(x))]
    for k in EFFECTS:
        lo, hi = EFFECT_BOUNDS[k]
        for u in us:
            v = float(math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo))))
            cands.append((f"{k} = {v:.4g}", {**x, k: v}))
    cands += [(f"spring x{sp:g}", {**x, "spring": sp}) for sp in springs]
    rows = []
    for (label, _c), tb in zip(cands, simulate_tables([c for _, c in cands], h), strict=True):
        r, g = residuals(tb), pid_gap(tb)
        rows.append({"added alone": label, "cost": cost(tb),
                     "Table IV part": 0.5 * float(r[:36] @ r[:36]) / len(r),
                     "Table III part": 0.5 * float(r[36:] @ r[36:]) / len(r),
                     **{f"PID none μ_e {k}": v for k, v in g["PID none μ_e"].items()},
                     "PID none L1/NL": g["load-1 / no-load"],
                     **{f"WSPD+rot μ_e {k}": tb["iv"][("wspd", "rotation", k)]["mu_e"]
                        for k in LOADS}})
    return rows


def calibrated_scenarios(x: dict, quick: bool = False):
    """The reproduction's motor-rig scenarios (Tables III-IV and our ablations) on the
    calibrated model: every variant gets the calibrated values, but a variant's own swept
    value (its ``sweep``, e.g. ``f_c = 60 Hz``) is kept."""
    from .scenarios import Horizons, Variant, motor_scenarios

    h = Horizons.quick() if quick else Horizons.full()
    out = []
    for sc in motor_scenarios(h):
        variants = []
        for v in sc.variants:
            p = v.params
            keep = {v.sweep} if v.sweep in x else set()
            plant = {k: x.get(k, 0.0) for k in PLANT if k not in keep}
            plant["D_s"] = float(p.plant.D_s) * x.get("spring", 1.0)
            other = {k: x[k] for k in ("f_c", "iir_order", "delay", "qdd_max") if k not in keep}
            variants.append(Variant(v.label, fj.with_overrides(p, **plant, **other), v.sweep,
                                    v.value, v.seed, v.expect_ok))
        loop = sc.loop
        if sc.plant == "dc-motor":  # the plant that runs the calibrated effects
            loop = loop.replace(plant=fj.motor_plant(variants[0].params.plant))
        out.append(dataclasses.replace(sc, variants=tuple(variants), loop=loop))
    return out, h


def preset_point(record: dict) -> dict:
    """The calibration's candidate (:func:`nominal`'s keys) of an ``fpic-model/1`` record made
    by :func:`preset_record`: its plant constants and effects, the spring scale from its
    ``D_s`` (:func:`fpic_jax.spring_ratio`), its ``loop`` values."""
    rec = fj.validate_model(dict(record))
    x = nominal()
    x.update({k: float(v) for k, v in rec["params"].items() if k in x})
    x["spring"] = fj.spring_ratio(rec)
    x.update({k: float(v) for k, v in rec.get("loop", {}).items() if k in x})
    return x


def rig_claims(x: dict, quick: bool = False, progress: bool = False, workers: int = 2) -> list:
    """The reproduction's rig verdicts (claims ``rig-*`` of sims/claims.py) on the
    calibrated model."""
    from . import claims as claims_mod
    from .measures import all_measures
    from .runner import run_all

    scenarios, h = calibrated_scenarios(x, quick)
    results = run_all(scenarios, workers=workers, progress=progress)
    M = all_measures(results, h.puma_steady)
    out = []
    for check in claims_mod.CHECKS:
        try:
            c = check(M)
        except KeyError:  # a claim on the PUMA arm's scenarios
            continue
        if c.id.startswith("rig-"):
            out.append(c)
    return out


def residual_tables(tables: dict) -> tuple[list[dict], list[dict]]:
    """Table IV and Table III rows: ours (calibrated) beside the paper's."""
    iv = []
    for (c, load), (with_, without) in paper.TABLE_IV.items():
        row = {"controller": c.upper(), "load": paper.LOAD_NAMES[load]}
        for d, tag, pv in (("rotation", "with", with_), ("none", "without", without)):
            m = tables["iv"][(c, d, load)]
            for key, v in zip(IV_KEYS, pv, strict=True):
                row[f"{key} {tag} (calibrated)"] = m[key] if m["ok"] else float("nan")
                row[f"{key} {tag} (paper)"] = v
        iv.append(row)
    iii = []
    for label, rows in paper.TABLE_III.items():
        m = tables["iii"][label]
        row = {"controller": label}
        for j, name in enumerate(("45°", "90°", "−90°")):
            row[f"{name} t_s (calibrated)"] = float(m["t_s"][j])
            row[f"{name} t_s (paper)"] = rows[j][0]
            row[f"{name} σ% (calibrated)"] = float(m["sigma"][j])
            row[f"{name} σ% (paper)"] = rows[j][2]
        iii.append(row)
    return iv, iii


#: The loop values a preset carries beside the plant (the encoder chain and the deformation's
#: output limit the plant was calibrated with).
LOOP_KEYS = ("f_c", "iir_order", "delay", "qdd_max")


def preset_record(result: dict) -> dict:
    """The ``fpic-model/1`` record of a calibration ``result`` (:func:`main`'s
    ``calibration.json``): the plant's constants and the effects that are on in ``params``
    (the spring scale as Load 1's ``D_s`` with ``load`` "1", so every load's spring scales
    alike), the encoder chain and ``qdd_max`` in ``loop``, the Gauss–Newton standard errors of
    the fitted ones, and what the tables leave open."""
    x = result["calibrated"]
    sens = result["sensitivity"]
    se = dict(zip(sens["names"], sens["se_log"], strict=True))
    params = {k: float(x[k]) for k in ("J", "tau_s", "omega0", "tau_c")}
    params.update({k: float(x[k]) for k in EFFECTS if x.get(k, 0.0) > 0})
    params["D_s"] = fj.motor_params("1").D_s * float(x.get("spring", 1.0))
    fitted = [k for k in params if k in se or (k == "D_s" and "spring" in se)]
    std = {k: float(params[k] * se["spring" if k == "D_s" else k]) for k in fitted}
    off = [k for k in EFFECTS if x.get(k, 0.0) <= 0]
    held = {k: "not fitted: the registry's default" for k in ("b", "v_s", "theta_w")}
    if off:
        held.update({k: "an effect the joint fit left off (0)" for k in off})
    c = result["cost"]["calibrated"]
    open_ = [f"{n}: ±{100 * s:.0f} % (1 σ, log)" for n, s in se.items() if s > 0.2]
    return fj.make_model_record(
        plant="dc-motor", params=params, std_errors=std, fitted=fitted, held=held,
        identifiability=[
            "fitted to the paper's Tables III and IV together with the paper's gains "
            "(python -m sims.calibrate; docs/calibration.md), not identified from logs",
            "D_s is Load 1's spring times the fitted torque scale; another load's spring is "
            "its nominal constant times the same scale",
            *(["left open by the tables: " + "; ".join(open_)] if open_ else []),
        ],
        fit={"cost": c, "cost_nominal": result["cost"]["nominal"],
             "residuals": 72, "horizon": result["horizon_report"]["T"]},
        extras={"load": "1", "loop": {k: float(x[k]) for k in LOOP_KEYS}},
        notes="The paper's rig, calibrated jointly on Tables III and IV (issue 24): the "
              "plant's constants and the bench's effects in params, the encoder chain and "
              "deformation limit it was fitted with in loop.")


def main(argv=None) -> int:
    from .tables import markdown

    ap = argparse.ArgumentParser(prog="python -m sims.calibrate", description=__doc__.split(
        "\n\n")[0])
    ap.add_argument("--out", default="docs/reproduction/calibration", help="output directory")
    ap.add_argument("--quick", action="store_true", help="smoke run (short, few candidates)")
    ap.add_argument("--random", type=int, default=8, help="random candidates per structure")
    ap.add_argument("--generations", type=int, default=8, help="CMA-ES generations")
    ap.add_argument("--popsize", type=int, default=8, help="CMA-ES population")
    ap.add_argument("--top", type=int, default=2, help="structures refined by CMA-ES")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--effects", choices=("grid", "all", "full"), default=None,
                    help="joint search over the bench's effects (effect_structures; iir_order "
                         "1, delay 0): grid = none, each alone, all but one, all; all = none "
                         "and all; full = all only")
    ap.add_argument("--preset", default=None, metavar="FILE",
                    help="also write the fit as an fpic-model/1 file (the package's preset: "
                         "fpic_jax/presets/paper-rig.json)")
    ap.add_argument("--anchor", action="append", default=[], metavar="FILE",
                    help="a calibration.json whose calibrated point joins every structure's "
                         "random start")
    ap.add_argument("--no-claims", action="store_true", help="skip the rig verdicts' rerun")
    ap.add_argument("--scan", action="store_true",
                    help="also scan each effect added alone to the fit (effect-scan.md)")
    ap.add_argument("--from-json", default=None, metavar="FILE",
                    help="skip the search: take the calibrated point of a calibration.json")
    ap.add_argument("--start", action="append", default=[], metavar="NAME=VALUE",
                    help="with --from-json: change the point taken (e.g. f_c=15)")
    ap.add_argument("--refine", type=int, default=0, metavar="G",
                    help="with --from-json: G CMA-ES generations from the point taken")
    args = ap.parse_args(argv)
    out = pathlib.Path(args.out)
    check_output_path(str(out), directory=True)
    if args.preset:
        check_output_path(args.preset, "--preset")
    h = Horizon.quick() if args.quick else Horizon()
    t0 = time.perf_counter()
    if args.from_json:
        import json

        prev = json.loads(pathlib.Path(args.from_json).read_text(encoding="utf-8"))
        best, best_cost, history = prev["calibrated"], prev["cost"]["calibrated"], []
        per_structure = {structure_of(r["best"]): (r["best"], r["cost"])
                         for r in prev["structures"].values()}
        best = {**nominal(), **best}
        for item in args.start:
            name, _, value = item.partition("=")
            if name not in best:
                raise ValueError(f"--start: {name!r} is not one of {', '.join(best)}")
            best = {**best, name: float(value)}
        if args.start or args.refine:
            best_cost = cost(simulate_tables([best], h)[0])
            _say(f"start {best}: cost {best_cost:.4f}")
        if args.refine:
            best, best_cost = refine(best, best_cost, h, args.refine, args.popsize, args.seed,
                                     history)
            s = structure_of(best)
            if best_cost < per_structure.get(s, (None, math.inf))[1]:
                per_structure[s] = (best, best_cost)
    else:
        import json

        anchors = [{**nominal(), **json.loads(pathlib.Path(f).read_text(encoding="utf-8"))[
            "calibrated"]} for f in args.anchor]
        structures = effect_structures(args.effects) if args.effects else STRUCTURES
        best, best_cost, history, per_structure = search(
            h, args.random, args.generations, args.popsize, args.top, args.seed,
            structures=structures, anchors=anchors)
    _say(f"search done in {time.perf_counter() - t0:.0f} s: cost {best_cost:.4f}")
    final_h = Horizon.quick() if args.quick else Horizon.paper()
    start = nominal()
    tabs = simulate_tables([start, best], final_h)
    sens = sensitivity(best, h)
    iv, iii = residual_tables(tabs[1])
    iv0, iii0 = residual_tables(tabs[0])
    result = {
        "horizon_search": dataclasses.asdict(h),
        "horizon_report": dataclasses.asdict(final_h),
        "nominal": start,
        "calibrated": best,
        "cost": {"nominal": cost(tabs[0]), "calibrated": cost(tabs[1])},
        "structures": {structure_label(s): {"cost": c, "best": x}
                       for s, (x, c) in per_structure.items()},
        "pid_gap": {"nominal": pid_gap(tabs[0]), "calibrated": pid_gap(tabs[1]),
                    "paper": paper_pid_gap()},
        "cost_parts": {"nominal": cost_parts(tabs[0]), "calibrated": cost_parts(tabs[1])},
        "outside_35pct": {"nominal": outside_band(tabs[0]), "calibrated": outside_band(tabs[1])},
        "sensitivity": {"names": sens["names"],
                        "singular_values": sens["singular_values"],
                        "directions": sens["directions"],
                        "se_log": sens["se_log"]},
        "table_iv": iv, "table_iii": iii,
        "table_iv_nominal": iv0, "table_iii_nominal": iii0,
        "search_seconds": time.perf_counter() - t0,
        "history": history,
    }
    _say("ablations ...")
    no_effects = [v for s, v in per_structure.items() if len(s) < 3 or not s[2]]
    base = min(no_effects, key=lambda v: v[1])[0] if no_effects else None
    result["ablations"] = ablations(best, h, base)
    if args.scan:
        _say("each effect added alone ...")
        result["effect_scan"] = effect_scan(best, h)
    if not args.no_claims:
        _say("the rig's verdicts on the calibrated model ...")
        result["claims"] = [dataclasses.asdict(c) for c in rig_claims(best, args.quick)]
    out.mkdir(parents=True, exist_ok=True)
    write_json(str(out / "calibration.json"), result)
    if args.preset:
        fj.save_model(args.preset, preset_record(result))
    (out / "ablations.md").write_text(markdown(result["ablations"]), encoding="utf-8")
    if "effect_scan" in result:
        (out / "effect-scan.md").write_text(markdown(result["effect_scan"]), encoding="utf-8")
    (out / "table_iv_calibrated.md").write_text(markdown(iv), encoding="utf-8")
    (out / "table_iii_calibrated.md").write_text(markdown(iii), encoding="utf-8")
    _say(f"calibrated: {best}")
    _say(f"cost nominal {result['cost']['nominal']:.4f} -> calibrated "
         f"{result['cost']['calibrated']:.4f}")
    _say(markdown(iv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
