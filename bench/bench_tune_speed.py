#!/usr/bin/env python
"""Where ``fpic tune``'s evaluations go (issue 22): its objective against its rollouts alone.

``tuning.default_objective()`` (what ``fpic tune`` with no flags minimises) evaluated on a CMA-ES
population of 8 (its default population here) around the start, ``jax.vmap`` on one device,
against the same population's rollouts alone (every record kept, so nothing is dropped by
XLA), min process CPU time over 5 interleaved rounds. Measured (docs/bench_results/
tune_speed.md): the two cost the same, i.e. the time is the rollouts'.

    python bench/bench_tune_speed.py
"""

import time

import jax
import jax.numpy as jnp
import numpy as np

import tuning
from tuning.solvers._problem import Problem

obj = tuning.default_objective()
steps = sum(t.scenarios.size * t.scenarios.loop.n_steps for t in obj.tasks)
prob = Problem(obj)
u0 = np.asarray(prob.start(None)[0])
pop = 8
rng = np.random.default_rng(0)
def roll_only(u):
    values = obj.space.to_values(u)
    tot = 0.0
    for i, task in enumerate(obj.tasks):
        run = task.scenarios.rollout(obj.space.apply(obj.base_knobs[i], values))
        tot = (tot + sum(jnp.nansum(jnp.asarray(x, float)) for x in run.trajectory)
               + jnp.sum(run.status))
    return tot
fns = {"full objective": jax.jit(jax.vmap(obj.value)),
       "rollouts only (all records kept)": jax.jit(jax.vmap(roll_only))}
U = u0[None] + 0.1 * rng.standard_normal((pop, u0.size))
for f in fns.values():
    jax.block_until_ready(f(U))
res = {k: [] for k in fns}
for _ in range(5):
    for k, f in fns.items():
        c0 = time.process_time()
        jax.block_until_ready(f(U))
        res[k].append(time.process_time() - c0)
for k, v in res.items():
    print(f"{k}: population of {pop} on one device, CPU min {min(v) * 1e3:.0f} ms "
          f"({pop / min(v):.1f} evals per CPU-second, {min(v) / (pop * steps) * 1e9:.0f} ns "
          f"per set-step; {steps} set-steps per evaluation)")
print("load", open("/proc/loadavg").read().split()[:3])
