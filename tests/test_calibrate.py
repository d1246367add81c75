"""The paper's rig calibration (sims/calibrate.py) and the sensing structure options it turns
(registry ``iir_order``, ``delay``): residuals against the published tables, the parameter map,
the options' defaults bit for bit, and their effect."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
from sims import calibrate, paper


def _tables(scale_iv=1.0, scale_iii=1.0, failed=()):
    """Tables of a model that is the paper times a factor (Table IV, Table III)."""
    iv = {}
    for (c, load), (with_, without) in paper.TABLE_IV.items():
        for d, row in (("rotation", with_), ("none", without)):
            m = {k: v * scale_iv for k, v in zip(calibrate.IV_KEYS, row, strict=True)}
            iv[(c, d, load)] = {**m, "ok": (c, d, load) not in failed}
    iii = {label: {"t_s": np.array([r[0] for r in rows]) * scale_iii,
                   "sigma": np.array([r[2] for r in rows]) * scale_iii, "ok": True}
           for label, rows in paper.TABLE_III.items()}
    return {"iv": iv, "iii": iii}


def test_residuals_are_log_ratios_against_the_paper():
    r = calibrate.residuals(_tables())
    assert r.shape == (36 + 36,) and np.allclose(r, 0.0)  # Table IV 36 figures, III 36
    assert calibrate.cost(_tables()) == pytest.approx(0.0)
    r10 = calibrate.residuals(_tables(scale_iv=10.0))
    e = paper.TABLE_IV[("wspd", "1")][0][1]  # a Table IV figure: log((10x + f)/(x + f))
    f = calibrate.FLOORS["e"]
    assert math.log((10 * e + f) / (e + f)) in [pytest.approx(x) for x in r10[:36]]
    assert np.all(r10[:36] > 0) and np.allclose(r10[36:], 0.0)
    worse = calibrate.cost(_tables(scale_iv=3.0))
    assert worse > calibrate.cost(_tables(scale_iv=1.5)) > 0
    failed = calibrate.residuals(_tables(failed={("pid", "none", "2")}))
    assert np.count_nonzero(failed == calibrate.FAILED) == 3


def test_the_search_space_maps_both_ways():
    x = calibrate.nominal()
    assert x["iir_order"] == 2.0 and x["delay"] == 0.0 and x["qdd_max"] == 255.0
    u = calibrate._to_u(x)
    y = calibrate._from_u(u, (2, 0))
    assert all(y[k] == pytest.approx(x[k]) for k in calibrate.FREE)
    lo = calibrate._from_u(np.zeros(len(calibrate.FREE)), (1, 2))
    assert lo["J"] == pytest.approx(calibrate.BOUNDS["J"][0]) and lo["delay"] == 2.0


def test_calibrated_scenarios_keep_each_variants_sweep():
    x = {**calibrate.nominal(), "J": 0.05, "f_c": 30.0, "qdd_max": 600.0, "iir_order": 1.0}
    scenarios, _ = calibrate.calibrated_scenarios(x, quick=True)
    by = {s.name: s for s in scenarios}
    sc = by["motor_wspd_rotation"]
    for v in sc.variants:
        assert float(v.params.plant.J) == 0.05 and float(v.params.control.qdd_max) == 600.0
        assert float(v.params.sensing.iir_order) == 1.0
        assert float(v.params.sensing.f_c) == (60.0 if v.sweep == "f_c" else 30.0)
    loads = [float(v.params.plant.D_s) for v in sc.variants[:3]]
    assert loads == [float(fj.motor_params(k).D_s) for k in ("none", "1", "2")]


def _run(T=0.6, iir_order=2.0, delay=0.0, traced=True):
    """A short run; ``traced``: the options as arrays (one compile for every value)."""
    loop, p = fj.motor_scenario("wspd", "rotation", load="1", T=T)
    cast = jnp.asarray if traced else float
    p = fj.with_overrides(p, iir_order=cast(iir_order), delay=cast(delay))
    return fj.simulate(loop, p).trajectory


@pytest.mark.slow
def test_sensing_options_default_to_the_chain_as_before_and_act():
    loop, p = fj.motor_scenario("wspd", "rotation", load="1", T=0.6)
    base = fj.simulate(loop, p).trajectory  # the registry's defaults, as Python floats
    traced = _run()
    for a, b in zip(base, traced, strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))  # bit for bit
    first = _run(iir_order=1.0)
    assert not np.array_equal(np.asarray(first.qd_meas), np.asarray(base.qd_meas))
    late = _run(delay=2.0)
    # the controller sees the reading of two steps before (within the encoder's half count)
    q_meas = np.asarray(late.q_nom)[:, 0] - np.asarray(late.e_meas)[:, 0]
    q = np.asarray(late.q)[:, 0]
    assert np.max(np.abs(q_meas[10:] - q[8:-2])) <= 0.51 * paper.ENCODER_RESOLUTION + 1e-12
    with pytest.raises(ValueError, match="iir_order"):
        _run(iir_order=3.0)
    with pytest.raises(ValueError, match="delay"):
        _run(delay=4.0)


def test_cost_parts_add_up_and_the_band_check_names_the_figures():
    tabs = _tables(scale_iv=2.0)
    parts = calibrate.cost_parts(tabs)
    assert sum(parts.values()) == pytest.approx(calibrate.cost(tabs))
    assert set(parts) >= {"IV PID without", "IV WSPD with", "III PID t_s", "III WSPD sigma"}
    assert parts["III PID t_s"] == 0.0 and parts["IV PID without"] > 0
    assert len(calibrate.residual_labels()) == len(calibrate.residuals(tabs))
    assert calibrate.outside_band(_tables()) == []
    off = calibrate.outside_band(tabs)  # every μ_e, e_max above one count is 2× off
    big = [v for (c, load), rows in paper.TABLE_IV.items() for row in rows
           for v in (row[0], row[1]) if v > paper.ENCODER_RESOLUTION]
    assert len(off) == len(big) and all("vs" in line for line in off)
    assert calibrate.outside_band(_tables(scale_iv=1.3)) == []


def test_pid_gap_and_effect_structures():
    g = calibrate.paper_pid_gap()
    assert g["load-1 / no-load"] == pytest.approx(0.2249 / 0.0661)
    assert calibrate.pid_gap(_tables())["load-1 / no-load"] == pytest.approx(g["load-1 / no-load"])
    grid = calibrate.effect_structures("grid")
    assert len(grid) == 12 and grid[0][2] == () and grid[-1][2] == calibrate.EFFECTS
    assert calibrate.effect_structures("full") == ((1, 0, calibrate.EFFECTS),)
    x = calibrate._from_u(np.full(len(calibrate.FREE), 0.5), (1, 0, ("deadband",)))
    assert x["deadband"] > 0 and x["backlash"] == 0.0  # an effect not on is 0
    assert calibrate.structure_of(x) == (1, 0, ("deadband",))
    u = calibrate._to_u(x)
    assert u[calibrate.FREE.index("backlash")] == 0.0
    assert list(calibrate._active((1, 0, ("deadband",)))) == [
        i for i, k in enumerate(calibrate.FREE) if k in calibrate.BOUNDS or k == "deadband"]
