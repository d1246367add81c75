#!/usr/bin/env python
"""The bench's actuator effects (issue 24): what a rollout with them costs, and what the
armature inductance (not in the model) would change.

1. **Speed**: the motor rig's closed loop (WSPD + rotation, Load 1, δt = 4 ms, 8 plant
   sub-steps) for T seconds, side by side in one process: today's code (a verbatim copy of
   the plant before the effects, ``tests.helpers.TodaysMotor``), the plant with every effect
   off, the rigid plant with deadband, Stribeck, sag and current limit on, and
   the two-mass backlash plant with every effect on. Warm ``jit(rollout)`` wall-clock, min and
   median over repeats taken round robin; the ratio of the mins to today's (target ≤ 1.5×).
2. **Inductance**: an armature with electrical time constant τ_e = L/R (the current lags its
   steady state ``i_ss = drive_current(u, q̇)``; exact step ``i ← i_ss + (i − i_ss)·e^{−h/τ_e}``)
   through the plant protocol's ``substep`` (a bench-local plant, not shipped), closed loop on
   the paper's gains, Table IV's trajectory and Table III's set-points: μ_e and e_max against
   τ_e = 0, in encoder counts.

3. **Tuning that survives them**: the paper's gains and a default ``fpic tune`` set (stored,
   ``--tuned``: default docs/tuning_results/tune_default_30s_seed0.json) on the trajectory
   (45 s, window 10–45 s), per load, on the idealised rig, on a rig with the effects at
   :data:`BENCH_RIG` (deadband 12 PWM, breakaway 1.8·τ_c, sag 5 %, backlash 0.02 rad) and at
   twice those: μ_e, e_max and the PWM's total variation per second.

Usage::

    python bench/bench_rig_effects.py [--T 10] [--repeats 5] [--json out.json]
        [--no-inductance] [--no-tuning] [--tuned SET.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import fpic_jax as fj
from fpic_jax.files import write_json

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # the repository root: tests.helpers

from tests.helpers import TodaysMotor  # noqa: E402

jax.config.update("jax_enable_x64", True)

MEMORYLESS = dict(deadband=12.0, tau_st=0.024, sag=0.1, i_lim=0.8)
EVERY = dict(MEMORYLESS, backlash=0.02)


def speed(T: float, repeats: int) -> dict:
    """Warm wall-clock of each variant's ``jit(rollout)``, the repeats interleaved (round robin)
    so a shared machine's load falls on every variant alike; min and median."""
    loop, params = fj.motor_scenario("wspd", "rotation", load="1", T=T)
    cases = {"today's code (before the effects)": (loop.replace(plant=TodaysMotor()), params)}
    for name, sets in (("effects off", {}), ("memoryless effects", MEMORYLESS),
                       ("every effect (backlash plant)", EVERY)):
        cases[name] = fj.motor_scenario("wspd", "rotation", load="1", T=T, **sets)
    run = jax.jit(fj.rollout, static_argnums=0)
    compile_s, times = {}, {name: [] for name in cases}
    for name, (lp, pp) in cases.items():
        t0 = time.perf_counter()
        jax.block_until_ready(run(lp, pp))
        compile_s[name] = time.perf_counter() - t0
    for _ in range(repeats):
        for name, (lp, pp) in cases.items():
            t0 = time.perf_counter()
            jax.block_until_ready(run(lp, pp))
            times[name].append(time.perf_counter() - t0)
    base = min(times["today's code (before the effects)"])
    return {name: {"first_call_s": compile_s[name], "min_s": min(t),
                   "median_s": float(np.median(t)), "ratio": min(t) / base}
            for name, t in times.items()}


@dataclasses.dataclass(frozen=True)
class ElectricMotor(fj.DCMotor):
    """The rigid DC motor with an armature time constant ``tau_e`` [s] (static, bench only):
    hidden state the current (a fraction of the stall current)."""

    tau_e: float = 1e-3

    def init_internal(self, P, q, qd):
        return fj.drive_current(P, jnp.zeros_like(q), qd)

    def substep(self, P, q, qd, i, u, h):
        u = jnp.clip(u, -P.u_max, P.u_max)
        i_ss = fj.drive_current(P, u, qd)
        i = i_ss + (i - i_ss) * np.exp(-h / self.tau_e)
        t = jnp.tanh(qd / P.v_s)
        torque = (P.tau_s * i - P.b * qd - P.tau_c * t - fj.stribeck(P, qd, t)
                  - fj.spring_torque(P, q))
        qd = qd + h * torque / (P.J + P.theta_w)
        return q + h * qd, qd, i


def inductance(taus=(0.0, 5e-4, 1e-3, 2e-3)) -> dict:
    res = float(fj.SensingParams().resolution)
    out = {}
    for experiment in ("trajectory", "setpoints"):
        for controller, deformation in (("wspd", "rotation"), ("pid", "none")):
            loop, params = fj.motor_scenario(controller, deformation, load="1",
                                             experiment=experiment)
            rows = {}
            for tau in taus:
                lp = loop if tau == 0 else loop.replace(plant=ElectricMotor(tau_e=tau))
                r = fj.simulate(lp, params)
                m = fj.run_metrics(r.trajectory, loop.dt,
                                   fj.default_window("dc-motor", experiment,
                                                     loop.n_steps * loop.dt))
                rows[f"{tau * 1e3:g} ms"] = {"mu_e": float(m.mu_e[0]), "e_max": float(m.e_max[0])}
            base = rows["0 ms"]
            for row in rows.values():
                row["d_mu_e_counts"] = (row["mu_e"] - base["mu_e"]) / res
                row["d_e_max_counts"] = (row["e_max"] - base["e_max"]) / res
            out[f"{experiment} {controller}"] = rows
    return out


#: A bench-like rig: the identification target's effects (issue 24) and a 5 % supply sag.
BENCH_RIG = dict(deadband=12.0, tau_st=0.024, sag=0.05, backlash=0.02)
DEFAULT_TUNED = os.path.join(os.path.dirname(HERE), "docs", "tuning_results",
                             "tune_default_30s_seed0.json")


def surviving(tuned_path: str) -> dict:
    """μ_e, e_max, PWM TV/s of the paper's gains and the tuned set per load and rig."""
    with open(tuned_path) as f:
        record = json.load(f)
    tuned = {**record["params"], **{k: v for k, v in record["sensing"].items()
                                    if k in ("f_c", "iir_order", "delay")}}
    rigs = {"idealised": {}, "effects": BENCH_RIG,
            "effects ×2": {k: 2 * v for k, v in BENCH_RIG.items()}}
    out = {}
    for rig, effects in rigs.items():
        for load in fj.LOAD_NAMES:
            for name, gains in (("paper", {}), ("tuned", tuned)):
                loop, params = fj.motor_scenario("wspd", "rotation", load=load, **effects,
                                                 **gains)
                r = fj.simulate(loop, params, throw=False)
                m = fj.run_metrics(r.trajectory, loop.dt,
                                   fj.default_window("dc-motor", "trajectory",
                                                     loop.n_steps * loop.dt))
                out[f"{rig} / load {load} / {name}"] = {
                    "mu_e": float(m.mu_e[0]), "e_max": float(m.e_max[0]),
                    "pwm_tv": float(m.chattering[0]), "status": int(r.status)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--T", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-inductance", action="store_true")
    ap.add_argument("--no-tuning", action="store_true")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--tuned", default=DEFAULT_TUNED)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    result = {"speed": {} if args.no_speed else speed(args.T, args.repeats)}
    print(f"rollout, WSPD + rotation, Load 1, T = {args.T:g} s ({round(args.T / 0.004)} steps, "
          f"8 sub-steps), {jax.devices()[0].platform}", flush=True)
    for name, row in result["speed"].items():
        print(f"  {name:32s} min {row['min_s'] * 1e3:8.1f} ms  median "
              f"{row['median_s'] * 1e3:8.1f} ms  first call {row['first_call_s']:5.1f} s  "
              f"{row['ratio']:.2f}×")
    if not args.no_inductance:
        result["inductance"] = inductance()
        print("armature inductance τ_e (closed loop, paper's gains, Load 1): Δ vs τ_e = 0 "
              "in counts")
        for case, rows in result["inductance"].items():
            cells = "  ".join(f"{k}: Δμ_e {v['d_mu_e_counts']:+.3f} "
                              f"Δe_max {v['d_e_max_counts']:+.2f}"
                              for k, v in rows.items() if k != "0 ms")
            print(f"  {case:22s} μ_e {rows['0 ms']['mu_e']:.4f} e_max {rows['0 ms']['e_max']:.4f}  "
                  + cells)
    if not args.no_tuning:
        result["tuning"] = surviving(args.tuned)
        print(f"paper's gains vs {os.path.basename(args.tuned)} (WSPD + rotation, trajectory, "
              "window 10–45 s): μ_e, e_max [rad], PWM TV [PWM/s]; ratio tuned/paper")
        rows = result["tuning"]
        for key in rows:
            if not key.endswith("/ paper"):
                continue
            p, t = rows[key], rows[key[: -len("paper")] + "tuned"]
            print(f"  {key[: -len(' / paper')]:28s} μ_e {p['mu_e']:.4f} → {t['mu_e']:.5f} "
                  f"({t['mu_e'] / p['mu_e']:.3f})  e_max {p['e_max']:.4f} → {t['e_max']:.4f} "
                  f"({t['e_max'] / p['e_max']:.3f})  TV {p['pwm_tv']:.0f} → {t['pwm_tv']:.0f}"
                  f"  status {p['status']}/{t['status']}")
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
