"""REPORT.md, generated from the computed metrics (nothing in it is typed by hand but prose).

:func:`render` is a pure function of the metrics, claims and settings, so a test can change a
number and see it change in the report.
"""

from __future__ import annotations

import numpy as np

import fpic_jax as fj

from . import paper, tables
from .claims import CONDITIONAL, FAILS, HOLDS, Claim
from .measures import first, worst
from .tables import fmt

VERDICT_MARK = {HOLDS: "✅ holds", FAILS: "❌ does not hold", CONDITIONAL: "⚠️ conditional"}


def claims_markdown(claims: list[Claim]) -> str:
    rows = [{"#": str(i + 1), "claim": c.statement, "paper": c.source,
             "verdict": VERDICT_MARK[c.verdict] + (f": only if {c.condition}" if c.condition
                                                   else ""),
             "evidence": c.evidence} for i, c in enumerate(claims)]
    return tables.markdown(rows)


def _counts(claims):
    return {v: sum(c.verdict == v for c in claims) for v in (HOLDS, CONDITIONAL, FAILS)}


def _rig_differences(M) -> str:
    """Why the rig's numbers differ from the bench's, each reason with the number that shows it."""
    w = M["motor_wspd_rotation"]
    p = M["motor_pid_rotation"]
    fast = M["motor_wspd_rotation_1p5ms"]["No load"]
    rig, ref = fj.motor_params("1"), fj.RIG_TRAJECTORY
    peak = float(ref.amplitude[0] * ref.omega[0])
    spring = float(np.max(np.abs(fj.spring_torque(rig, np.linspace(-np.pi, np.pi, 721)))))
    mu = lambda m: first(m["mu_e"])
    lines = [
        f"- **Our errors are larger than the bench's.** With deformation and no load, μ_e is "
        f"{fmt(mu(p['No load']), 3)} rad (PID) and {fmt(mu(w['No load']), 3)} rad (WSPD) here, "
        f"against {paper.TABLE_IV[('pid', 'none')][0][1]} and "
        f"{paper.TABLE_IV[('wspd', 'none')][0][1]} rad on the bench. Our rig is a model "
        "(docs/choices.md), not the paper's motor: its friction, inertia and spring geometry are "
        "our choices, and nothing was fitted to the bench.",
        f"- **Filter delay.** The 15 Hz Butterworth on q̇ and q̈ delays the feedback. With "
        f"f_c = 60 Hz, μ_e becomes {fmt(mu(p['f_c=60 Hz']), 3)} rad (PID) and "
        f"{fmt(mu(w['f_c=60 Hz']), 3)} rad (WSPD).",
        f"- **Encoder quantisation** (2096 counts/rev ≈ {fmt(paper.ENCODER_RESOLUTION, 3)} rad). "
        f"With an ideal encoder, μ_e is {fmt(mu(p['fine encoder']), 3)} rad (PID) and "
        f"{fmt(mu(w['fine encoder']), 3)} rad (WSPD).",
        f"- **Cycle time.** WSPD at PID's 1.5 ms cycle: μ_e {fmt(mu(fast), 3)} rad (4 ms: "
        f"{fmt(mu(w['No load']), 3)} rad).",
        f"- **Near the PWM limit.** The trajectory's peak speed 0.8π² ≈ {fmt(peak, 3)} rad/s is "
        f"{fmt(100 * peak / rig.omega0, 2)} % of the no-load speed, so back-EMF alone takes that "
        f"share of the duty there. The largest duty commanded is "
        f"{fmt(first(p['No load']['Q_max']), 3)} (PID) and {fmt(first(w['No load']['Q_max']), 3)} "
        f"(WSPD) of {fmt(rig.u_max)}, so the error peaks where the drive has little left. At half "
        f"the amplitude (2π, peak speed {fmt(50 * peak / rig.omega0, 2)} %), μ_e is "
        f"{fmt(mu(p['amplitude 2π']), 3)} rad (PID) and {fmt(mu(w['amplitude 2π']), 3)} rad "
        "(WSPD).",
        _ablation_gap(M),
        f"- **Loads are small for this motor.** The Eq. 37 spring with our geometry gives at most "
        f"{fmt(spring, 2)} N m (Load 1) against the {fmt(rig.tau_s, 3)} N m stall torque, so the "
        "loads change little here.",
    ]
    return "\n".join(lines)


def _ablation_gap(M) -> str:
    """How much of the gap to the bench the best single ablation closes (no load, rotation)."""
    parts = []
    for c in ("pid", "wspd"):
        ms = M[f"motor_{c}_rotation"]
        cands = {lab: first(m["mu_e"]) for lab, m in ms.items()
                 if m["sweep"] in ("f_c", "resolution") or lab == "No load"}
        if c == "wspd":
            cands["1.5 ms cycle"] = first(M["motor_wspd_rotation_1p5ms"]["No load"]["mu_e"])
        best = min(cands, key=cands.get)
        bench = paper.TABLE_IV[(c, "none")][0][1]
        parts.append(f"{c.upper()} {best}: μ_e {fmt(cands[best], 3)} rad, "
                     f"×{fmt(cands[best] / bench, 3)} the bench's")
    ours = [first(M[f"motor_{c}_none"][paper.LOAD_NAMES[lo]]["mu_e"])
            / first(M[f"motor_{c}_rotation"][paper.LOAD_NAMES[lo]]["mu_e"])
            for c in ("pid", "wspd") for lo in ("none", "1", "2")]
    bench = [v[1][1] / v[0][1] for v in paper.TABLE_IV.values()]
    return ("- **No single ablation closes the gap.** The best of them, with deformation and no "
            "load: " + "; ".join(parts) + ". The rest is the model's (the rig parameters are "
            "our stand-in, not an identification of the paper's motor), and how little the "
            f"fixed-point iteration gains on it: the deformation improves μ_e "
            f"{fmt(min(ours), 2)}–{fmt(max(ours), 2)}× here against "
            f"{fmt(min(bench), 2)}–{fmt(max(bench), 2)}× on the bench (Table IV above).")


def _findings(M) -> str:
    ws = M["puma_ws_rotation"]
    lin = M["motor_wspd_linear"]["No load"]
    pid_off = M["motor_pid_rotation"]["start at q=0"]
    ok_R = [m["value"] for m in ws.values() if m["sweep"] == "R" and m["ok"]]
    bad_R = [m for m in ws.values() if m["sweep"] == "R" and not m["ok"]]
    lines = [
        f"- **WS + rotation needs a large R.** Its initial |q̈^Des| reaches "
        f"{fmt(ws['nominal']['qdd_des_max_initial'], 3)} rad/s². "
        + "; ".join(f"{m['variant']}: {m['status_text']} at step {m['status_step']}"
                    for m in bad_R)
        + f"; it runs with R = 1e6 (the default) and {', '.join(fmt(r, 2) for r in ok_R)}.",
        f"- **The linear FPI (Eq. 31) winds up on the rig.** It has no limiter, so under PWM "
        f"saturation q̈^Def keeps growing: max |q̈^Def| {fmt(first(lin['Q_max']), 3)} (the bridge "
        f"saturates at 255), {fmt(lin['saturated_pct'], 3)} % of the steps beyond ±255, μ_e "
        f"{fmt(first(lin['mu_e']), 3)} rad (rotation: "
        f"{fmt(first(M['motor_wspd_rotation']['No load']['mu_e']), 3)} rad). Reported, not "
        "patched: the abstract rotation's tanh limit is what keeps it bounded.",
        f"- **PID + rotation does not recover from a start 4π off the trajectory** (max |e| in "
        f"the window {fmt(first(pid_off['e_max']), 3)} rad): the integral winds up while the "
        f"PWM is saturated. WSPD + rotation does "
        f"({fmt(first(M['motor_wspd_rotation']['start at q=0']['e_max']), 3)} rad). The default "
        "runs therefore start on the trajectory, as a bench run homes the shaft first.",
        _filter_finding(M),
        _rig_chatter_finding(M),
    ]
    return "\n".join(lines)


def _rig_chatter_finding(M) -> str:
    """The rotation's PWM limit cycle on the rig, and what λ_a does to it."""
    tv = lambda s, lab: first(M[s][lab]["chattering"])
    mu = lambda s, lab: first(M[s][lab]["mu_e"])
    parts = []
    for c in ("pid", "wspd"):
        rot, none = f"motor_{c}_rotation", f"motor_{c}_none"
        lam = [lab for lab, m in M[rot].items() if m["sweep"] == "lambda_a"]
        parts.append(
            f"{c.upper()}: {fmt(tv(rot, 'No load'), 3)} with rotation (λ_a = 1) vs "
            f"{fmt(tv(none, 'No load'), 3)} without, μ_e {fmt(mu(rot, 'No load'), 3)} vs "
            f"{fmt(mu(none, 'No load'), 3)} rad; "
            + ", ".join(f"{lab}: {fmt(tv(rot, lab), 3)}, μ_e {fmt(mu(rot, lab), 3)} rad"
                        for lab in lam))
    return ("- **On the rig the abstract rotation makes the PWM chatter** (Fig. 13 analogue): "
            "with λ_a = 1 the one-step iteration, fed the 15 Hz-filtered (delayed) q̈ as its "
            "response B, falls into a limit cycle around the velocity reversals. PWM variation "
            "in the window [duty/s], no load: " + "; ".join(parts) + ".")


def _filter_finding(M) -> str:
    ms = M["puma_wspd_noisy"]
    f200, s0 = ms["Λ_f=200"], ms["σ=0, Λ_f=200"]
    state = lambda m: (f"{m['status_text']} at {fmt(m['t_fail'], 3)} s" if not m["ok"]
                       else f"max |e| {fmt(worst(m['e_max']), 3)} rad")
    return (f"- **The Eq. 35 filter, not the noise, limits Fig. 8.** At Λ_f = 200 1/s the noisy "
            f"run ends {state(f200)}; without noise, with the same filter, {state(s0)}. At "
            f"Λ_f = 400 (our default): noisy {state(ms['Λ_f=400'])}, noise-free "
            f"{state(ms['σ=0, Λ_f=400'])}; exact sensing: "
            f"{fmt(worst(M['puma_wspd_rotation']['nominal']['e_max']), 3)} rad. The filter's "
            "lag (3/Λ_f) in q, q̇ and in the rotation's response B is what costs the precision; "
            "Λ_f above ≈ 500 1/s is unstable at δt = 1 ms with Euler integration.")


def _sensitivity(M) -> str:
    out = []
    pid, wspd = M["puma_pid_rotation"], M["puma_wspd_rotation"]
    traj = [lab for lab, m in pid.items() if m["sweep"] == "trajectory"]
    keep = sum(worst(pid[lab]["overshoot_pct"]) > worst(wspd[lab]["overshoot_pct"])
               for lab in traj)
    out.append("**R** (rotation radius; default 1e6). WSPD + rotation's steady max |e| over "
               "R = 1e4 … 1e7: " + ", ".join(
                   f"{lab}: {fmt(worst(m['e_max']), 3)} rad ({m['status_text']})"
                   for lab, m in wspd.items() if m["sweep"] in ("nominal", "R"))
               + ". WS + rotation: see the findings above.")
    out.append("**q̈_max** (tanh limit; default 1e5 rad/s²). WSPD + rotation: " + ", ".join(
        f"{lab}: max |e| {fmt(worst(m['e_max']), 3)} rad, initial overshoot "
        f"{fmt(worst(m['overshoot_pct']), 3)} % ({m['status_text']})"
        for lab, m in wspd.items() if m["sweep"] in ("nominal", "qdd_max")) + ".")
    noisy = M["puma_wspd_noisy"]
    out.append("**Λ_f** (Eq. 35 filter pole; default 400 1/s). Noisy WSPD + rotation, steady "
               "max |e|: " + ", ".join(
                   f"{lab}: {fmt(worst(m['e_max']), 3)} rad ({m['status_text']})"
                   for lab, m in noisy.items() if m["sweep"] in ("nominal", "Lambda_f")) + ".")
    out.append(f"**Trajectory** (the paper gives only 'a sinusoid with increasing amplitude'). "
               f"PID's initial overshoot exceeds WSPD's on {keep} of {len(traj)} other "
               "trajectories: " + ", ".join(
                   f"{lab}: PID {fmt(worst(pid[lab]['overshoot_pct']), 3)} % vs WSPD "
                   f"{fmt(worst(wspd[lab]['overshoot_pct']), 3)} %, steady max |e| PID "
                   f"{fmt(worst(pid[lab]['e_max']), 3)} vs WSPD "
                   f"{fmt(worst(wspd[lab]['e_max']), 3)} rad" for lab in traj) + ".")
    fo = M["puma_foctc_rotation"]
    out.append("**FO-CTC order α** (our peer; α = 1 is PID): " + ", ".join(
        f"{lab}: overshoot {fmt(worst(m['overshoot_pct']), 3)} %, steady max |e| "
        f"{fmt(worst(m['e_max']), 3)} rad" for lab, m in fo.items()) + ".")
    return "\n\n".join(out)


def rig_models_markdown(today: list[Claim], preset: list[Claim], name: str) -> str:
    """The rig's claims judged on today's model and on a calibrated preset, two columns (the
    claims of ``today`` that are the rig's, in their order; the preset's evidence beside)."""
    by = {c.id: c for c in preset}
    rows = [{"claim": c.statement, "paper": c.source, "today's model": c.verdict,
             name: by[c.id].verdict if c.id in by else "not judged",
             f"evidence ({name})": by[c.id].evidence if c.id in by else ""}
            for c in today if c.id.startswith("rig-")]
    return tables.markdown(rows)


def _rig_models(claims: list[Claim], preset: tuple[str, list[Claim]] | None) -> list[str]:
    if preset is None:
        return []
    name, judged = preset
    n = _counts(judged)
    return [f"## The rig's claims on two models: today's and the calibrated preset `{name}`",
            "",
            f"The same rig scenarios rerun on `--model {name}` (the plant, any effects, the "
            "encoder chain and the deformation limit fitted to Tables III and IV together, "
            "docs/calibration.md): "
            f"{n[HOLDS]} hold, {n[CONDITIONAL]} conditionally, {n[FAILS]} do not. Which model "
            "the report's verdicts above use: docs/choices.md.",
            "",
            rig_models_markdown(claims, judged, name)]


def render(M: dict, claims: list[Claim], scenarios: dict, settings: dict,
           figures: list[str], tables_md: dict[str, str],
           preset: tuple[str, list[Claim]] | None = None) -> str:
    """The report's Markdown text; ``preset``: ``(name, the rig's claims judged on that
    calibrated model)`` for the two-column section."""
    n = _counts(claims)
    mode = "quick (shortened horizons: a smoke check, not the reproduction)" \
        if settings["quick"] else "full"
    head = [
        "# Reproduction report: Varga, Tar, Horváth (Robotica 2023), Sections 5–6",
        "",
        f"Generated by `fpic reproduce` ({mode}) from the computed numbers; do not edit by hand. "
        f"{len(scenarios)} scenarios, {sum(len(s.variants) for s in scenarios.values())} runs, "
        f"{settings['seconds']:.0f} s wall time. Horizons: PUMA {fmt(settings['puma_T'])} s "
        f"(steady window {fmt(settings['steady'][0])}–{fmt(settings['steady'][1])} s), rig "
        f"trajectory {fmt(settings['motor_T'])} s (window {fmt(settings['motor_window'][0])}–"
        f"{fmt(settings['motor_window'][1])} s), set-points held {fmt(settings['hold'])} s each.",
        "",
        f"**Claims: {n[HOLDS]} hold, {n[CONDITIONAL]} hold only under a stated condition, "
        f"{n[FAILS]} do not hold.** The paper's bench numbers come from a physical rig; ours "
        "from a model of it that was never fitted to them (see 'Why the rig numbers differ').",
        "",
        "## The paper's claims, one by one",
        "",
        claims_markdown(claims),
        "## PUMA arm, Figs. 3–8 and the FO-CTC peer (Table I mismatch, Table II gains)",
        "",
        "Initial overshoot: how far the error goes beyond zero on the other side, in % of the "
        "initial error (worst joint). Steady: over the steady window.",
        "",
        tables_md["puma_summary"],
        "## Table III: set-points on the rig (ours | paper)",
        "",
        tables_md["table_iii"],
        "## Table IV: trajectory tracking on the rig (ours | paper)",
        "",
        tables_md["table_iv"],
        "## Why the rig numbers differ from the bench",
        "",
        _rig_differences(M),
        "",
        *_rig_models(claims, preset),
        "## Findings beyond the paper",
        "",
        _findings(M),
        "",
        "## Sensitivity to the values the paper leaves open",
        "",
        _sensitivity(M),
        "",
        "WS without deformation, by model mismatch (0 = exact model, 1 = Table I), model scale "
        "and Λ:",
        "",
        tables_md["sweep_ws_none"],
        "## Figures",
        "",
    ]
    head += [f"![{f}](figures/{f})" for f in figures]
    head += ["", "## Settings", "", "Scenario definitions: `sims/scenarios.py`; choices: "
             "`docs/choices.md`. Per-run metrics: `results.json`; claims: `claims.json`.", ""]
    head += [f"- `{s.name}` ({s.paper}): {s.title}; δt = {fmt(s.loop.dt)} s, "
             f"{s.loop.n_steps} steps, variants: {', '.join(s.labels)}"
             for s in scenarios.values()]
    return "\n".join(head) + "\n"
