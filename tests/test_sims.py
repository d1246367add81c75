"""sims/ (issue 3): one quick reproduction (module fixture), then checks on what it wrote.

The quick run compiles each loop structure once (13 of them) and runs every scenario end to end
on shortened horizons; everything below reads its outputs, so the file costs one run.
"""

from __future__ import annotations

import copy
import csv
import json

import numpy as np
import pytest

import fpic_jax as fj
from fpic_jax import cli
from sims import cache, paper, report, reproduce, runner, scenarios
from sims import claims as C

#: Claims the report states as holding (full run) that the quick horizons can show too: a
#: regression that breaks one of them fails here.
HOLDING = (
    "puma-pid-overshoot",
    "puma-ws-overshoot",
    "puma-ws-forces",
    "puma-wspd-start",
    "puma-ws-rotation-smooths",
    "puma-wspd-none",
    "puma-ramp",
    "puma-deformation",
    "rig-setpoint-overshoot",
    "rig-setpoint-settling",
    "rig-pid-gain",
    "rig-wspd-60-85",
    "rig-pid-unloaded",
    "rig-initial-transient",
    "rig-cycle-time",
)
#: Claims the report states as not holding, for a reason the short horizon shows as well.
NOT_HOLDING = ("puma-noisy-tracks", "rig-deformation-gain", "puma-foctc")


@pytest.fixture(scope="module")
def run(tmp_path_factory, pytestconfig):
    """One quick reproduction; compiled loops persist in pytest's cache between test runs."""
    out = tmp_path_factory.mktemp("reproduce")
    previous = cache.enable(pytestconfig.cache.mkdir("fpic-jax-xla"))
    try:
        res = reproduce.reproduce(out, quick=True, progress=False, preset=None)  # preset: below
    finally:
        cache.restore(previous)
    return out, res


def _claims(res):
    return {c.id: c for c in res["claims"]}


@pytest.mark.slow
def test_every_scenario_runs_end_to_end(run):
    _, res = run
    names = [s.name for s in scenarios.all_scenarios(quick=True)]
    assert list(res["results"]) == names
    for name, r in res["results"].items():
        assert r.status.shape == (len(r.scenario.variants),), name
        assert r.trajectory.e.shape[:2] == (len(r.scenario.variants), len(r.trajectory.t[0]))
    assert res["failures"] == []  # every run expected to work did


def test_set_point_runs_share_the_trajectory_loops():
    groups = runner.group_by_loop(scenarios.all_scenarios(quick=True))
    assert len(groups) == 13
    by_name = {s.name: g for g in groups for s in g}
    assert [s.name for s in by_name["motor_setpoints_pid"]] == [
        "motor_setpoints_pid", "motor_pid_none"]


@pytest.mark.slow
def test_set_point_rows_are_cut_at_their_horizon(run):
    _, res = run
    r = res["results"]["motor_setpoints_wspd"]
    h = scenarios.Horizons.quick()
    assert r.trajectory.t[0][-1] < 3 * h.setpoint_hold
    levels = np.unique(r.trajectory.q_nom[0][:, 0])
    np.testing.assert_allclose(np.sort(levels), np.sort(np.ravel(fj.RIG_SETPOINTS.levels)))


@pytest.mark.slow
def test_claims_stated_as_holding_hold(run):
    _, res = run
    got = _claims(res)
    assert set(got) == {check(res["measures"]).id for check in C.CHECKS}
    wrong = {i: (got[i].verdict, got[i].evidence) for i in HOLDING if got[i].verdict != C.HOLDS}
    assert not wrong
    for i in NOT_HOLDING:
        assert got[i].verdict == C.FAILS, got[i].evidence


@pytest.mark.slow
def test_ws_without_deformation_diverges_on_table_i_and_chatters_near_the_limit(run):
    _, res = run
    ms = res["measures"]["puma_ws_none"]
    assert ms["nominal"]["status"] & fj.Status.DIVERGED
    assert 0 < ms["nominal"]["status_step"] < 50
    assert ms["nominal"]["eig_max"] > 2.0 and ms["mismatch=0"]["ok"]
    chat, smooth, failed = C.chatter_variants(res["measures"])
    assert chat and "nominal" in failed and "mismatch=0" in smooth
    assert all(ms[lab]["eig_max"] < 2.0 for lab in chat)
    assert all(ms[lab]["eig_max"] > 2.0 for lab in failed)
    assert _claims(res)["puma-ws-chatter"].verdict == C.CONDITIONAL


@pytest.mark.slow
def test_ws_rotation_needs_a_large_R(run):
    _, res = run
    ms = res["measures"]["puma_ws_rotation"]
    assert ms["R=1e+04"]["status"] & fj.Status.R_EXCEEDED
    assert ms["nominal"]["ok"] and ms["R=1e+07"]["ok"]


@pytest.mark.slow
def test_linear_fpi_winds_up_while_rotation_stays_in_the_pwm_range(run):
    _, res = run
    lin = res["measures"]["motor_wspd_linear"]["No load"]
    rot = res["measures"]["motor_wspd_rotation"]["No load"]
    assert lin["Q_max"][0] > 10 * 255
    assert rot["Q_max"][0] <= 255


@pytest.mark.slow
def test_rotation_makes_the_rig_pwm_chatter(run):
    _, res = run
    M = res["measures"]
    for c in ("pid", "wspd"):
        rot = M[f"motor_{c}_rotation"]["No load"]["chattering"][0]
        assert rot > 3 * M[f"motor_{c}_none"]["No load"]["chattering"][0]


@pytest.mark.slow
def test_figures_are_written_and_non_empty(run):
    out, res = run
    assert len(res["figures"]) == 12
    for name in res["figures"]:
        data = (out / "figures" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name


@pytest.mark.slow
def test_tables_hold_ours_beside_the_papers(run):
    out, res = run
    with open(out / "tables" / "table_iii.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert [r["controller"] for r in rows] == list(paper.TABLE_III)
    assert float(rows[0]["45° σ% (paper)"]) == paper.TABLE_III["PID (Λ=20)"][0][2]
    ours = res["measures"]["motor_setpoints_pid"]["PID (Λ=20)"]["setpoints"]["overshoot_pct"][0]
    assert float(rows[0]["45° σ% (ours)"]) == pytest.approx(float(ours))
    with open(out / "tables" / "table_iv.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6 and float(rows[0]["e_max with (paper)"]) == 0.0163
    assert (out / "tables" / "table_iv.md").read_text(encoding="utf-8").startswith("| controller")


@pytest.mark.slow
def test_report_is_generated_from_the_computed_numbers(run):
    out, res = run
    text = (out / "REPORT.md").read_text(encoding="utf-8")
    for c in res["claims"]:
        assert c.evidence in text
    M = copy.deepcopy(res["measures"])
    M["motor_setpoints_pid"]["PID (Λ=20)"]["setpoints"]["overshoot_pct"][0] = 123.456
    sc = {s.name: s for s in scenarios.all_scenarios(quick=True)}
    settings = {"quick": True, "seconds": 1.0, "puma_T": 1.5, "steady": (1.0, 1.5),
                "motor_T": 8.0, "motor_window": (4.0, 8.0), "hold": 2.0}
    tables_md = reproduce.write_tables(M, sc, out / "tables_changed")
    changed = report.render(M, C.evaluate(M), sc, settings, res["figures"], tables_md)
    assert "123.5" in changed and "123.5" not in text


@pytest.mark.slow
def test_machine_readable_outputs(run):
    out, res = run
    results = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert set(results["measures"]) == set(res["results"])
    claims = json.loads((out / "claims.json").read_text(encoding="utf-8"))
    assert {c["verdict"] for c in claims} <= {C.HOLDS, C.FAILS, C.CONDITIONAL}
    with np.load(out / "trajectories.npz") as z:
        assert z["puma_wspd_rotation/e"].shape[1] == 3


def test_fpic_reproduce_is_registered(capsys):
    assert cli.main(["reproduce", "--help"]) == 0
    assert "--quick" in capsys.readouterr().out
    assert cli.main(["reproduce", "--out", "x", "--workers", "0"]) == 2
