"""``fpic reproduce --out DIR [--quick]``: run every scenario, write figures, tables, REPORT.md.

Also ``python -m sims.reproduce``. Outputs under DIR: ``REPORT.md``; ``figures/*.png``;
``tables/*.csv`` and ``*.md``; ``results.json`` (every run's metrics), ``claims.json``;
``trajectories.npz`` (variant 0 of each scenario, arrays prefixed by the scenario name).
Exit status 0, or 1 if a run that should have worked failed (the report is written anyway).

The outputs are written into a temporary sibling folder (``.DIR.partial-*``) that replaces DIR
only once everything is written: an interrupted run (Ctrl-C, a crash) leaves DIR as it was, and
DIR never holds old and new results mixed (see :func:`fpic_jax.atomic_folder`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

import numpy as np

import fpic_jax as fj
from fpic_jax.command_line import enable_command_cache, report_devices, use_every_core
from fpic_jax.files import atomic_folder, check_output_path, to_json

from . import cache, figures, report, tables
from . import claims as claims_mod
from .measures import all_measures
from .runner import run_all, unexpected_failures
from .scenarios import Horizons, all_scenarios

#: The calibrated model preset the rig's claims are also judged on (the report's two columns).
DEFAULT_PRESET = "paper-rig"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Reproduce the paper's simulations (Figs. 3-8, PUMA arm) and bench experiments "
        "(Tables III-IV, Figs. 12-15, DC motor rig model), with sensitivity sweeps over the "
        "values the paper leaves open; write figures, tables and REPORT.md under --out.")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--quick", action="store_true",
                        help="shortened horizons for a smoke check (its cost is compilation, "
                        "which the cache skips on a rerun)")
    parser.add_argument("--workers", type=int, default=2, metavar="N",
                        help="threads overlapping the scenarios' compilations (default: 2)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-preset", action="store_true",
                        help=f"skip the rig's claims rerun on the calibrated preset "
                             f"{DEFAULT_PRESET!r} (the report's two-column section)")
    parser.add_argument("--cache-dir", default=None, metavar="DIR",
                        help="JAX persistent compilation cache (default: $FPIC_CACHE_DIR or "
                        "~/.cache/fpic-jax/xla, as every fpic command; FPIC_CACHE_DIR=off for "
                        "none); a rerun then skips the compilations")
    parser.add_argument("--no-cache", action="store_true",
                        help="compile everything afresh and cache nothing")


def _chatter_label(M) -> str:
    chat, _, _ = claims_mod.chatter_variants(M)
    # Prefer the paper's gains (the Λ variants are a sweep of ours).
    chat = [lab for lab in chat if M["puma_ws_none"][lab]["sweep"] != "Lambda"] or chat
    if not chat:
        return "mismatch=0.5"
    return max(chat, key=lambda lab: claims_mod.chatter_ratio(M, lab))


def _shown_variant(res) -> int:
    """Variant 0 if it ran to the end, else the first variant that did (named in the title)."""
    ok = [k for k in range(len(res.scenario.variants)) if res.ok(k)]
    return 0 if not ok or ok[0] == 0 or res.ok(0) else ok[0]


def write_figures(results, M, fig_dir: pathlib.Path) -> list[str]:
    """Every figure; returns the file names in report order."""
    r = results
    out = []
    for name in tables.PUMA_FIGURES:
        if name == "puma_ws_none":
            continue
        fname = f"{r[name].scenario.paper.split()[0].lower()}_{name}.png"
        fname = fname.replace("ours_", "")
        if r[name].scenario.paper.startswith("Fig."):
            fname = "fig" + r[name].scenario.paper.split()[1] + "_" + name + ".png"
        figures.puma_figure(r[name], _shown_variant(r[name]), fig_dir / fname)
        out.append(fname)
    figures.puma_figure(r["puma_ws_none"], _chatter_label(M), fig_dir / "fig6_puma_ws_none.png")
    figures.chattering_figure(r["puma_ws_none"], r["puma_wspd_none"], M, _chatter_label(M),
                              fig_dir / "fig6_chattering.png")
    out[3:3] = ["fig6_puma_ws_none.png", "fig6_chattering.png"]
    figures.setpoint_figure(r["motor_setpoints_pid"], r["motor_setpoints_wspd"],
                            fig_dir / "fig12_setpoints.png")
    figures.motor_figure(r["motor_pid_rotation"], r["motor_wspd_rotation"], "No load",
                         fig_dir / "fig13_rig_deformation.png",
                         "Fig. 13 analogue: with abstract rotation, no load")
    figures.load_error_figure(r["motor_pid_rotation"], r["motor_wspd_rotation"],
                              fig_dir / "fig14_rig_loads.png",
                              "Fig. 14 analogue: tracking error with loads, abstract rotation")
    figures.load_error_figure(r["motor_pid_none"], r["motor_wspd_none"],
                              fig_dir / "fig15_rig_no_deformation.png",
                              "Fig. 15 analogue: tracking error without deformation")
    out += ["fig12_setpoints.png", "fig13_rig_deformation.png", "fig14_rig_loads.png",
            "fig15_rig_no_deformation.png"]
    return out


def write_tables(M, scenarios, table_dir: pathlib.Path) -> dict[str, str]:
    """Every table as CSV + Markdown; returns the Markdown texts by name."""
    built = {
        "puma_summary": tables.puma_summary(M, scenarios),
        "table_iii": tables.table_iii(M),
        "table_iv": tables.table_iv(M),
        "sweep_ws_none": tables.sweep_rows(M, "puma_ws_none", ("eig_min", "eig_max")),
    }
    for name, sc in scenarios.items():
        if len(sc.variants) > 1 and name != "puma_ws_none":
            built[f"sweep_{name}"] = tables.sweep_rows(M, name)
    for name, rows in built.items():
        tables.write(rows, table_dir, name)
    return {name: tables.markdown(rows) for name, rows in built.items()}


def write_npz(results, path: pathlib.Path) -> None:
    arrays = {}
    for name, res in results.items():
        tr = res.variant(0)
        for field in tr._fields:
            arrays[f"{name}/{field}"] = np.asarray(getattr(tr, field))
        arrays[f"{name}/status"] = np.asarray(res.status[0])
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)


def reproduce(out: pathlib.Path, quick: bool = False, workers: int = 2,
              progress: bool = True, preset: str | None = DEFAULT_PRESET) -> dict:
    """Run everything and write the outputs; returns ``{"claims", "measures", "failures", …}``.

    The verdicts are judged on today's rig model (docs/choices.md, "Which model the demo and
    the reproduction use"); ``preset`` (a model preset's name, None: skip) reruns the rig's
    scenarios on that calibrated model for the report's two-column section
    (``claims_<preset>.json``; ``"preset_claims"`` in the result)."""
    check_output_path(out, "--out", directory=True)  # before any work
    start = time.perf_counter()
    h = Horizons.quick() if quick else Horizons.full()
    scenario_list = all_scenarios(quick)
    scenarios = {s.name: s for s in scenario_list}
    stages = {}
    mark = time.perf_counter()

    def stage(name):
        nonlocal mark
        now = time.perf_counter()
        stages[name] = now - mark
        mark = now

    results = run_all(scenario_list, workers=workers, progress=progress)
    stage("simulate")
    M = all_measures(results, h.puma_steady)
    claims = claims_mod.evaluate(M)
    stage("metrics")
    judged = None
    if preset is not None:
        from .calibrate import preset_point, rig_claims

        point = preset_point(fj.load_model(preset))
        judged = (preset, rig_claims(point, quick, progress=progress, workers=workers))
        stage(f"rig on {preset}")
    with atomic_folder(out) as folder:  # out is replaced only when everything is written
        tables_md = write_tables(M, scenarios, folder / "tables")
        fig_names = write_figures(results, M, folder / "figures")
        stage("figures")
        write_npz(results, folder / "trajectories.npz")
        failures = unexpected_failures(results)
        seconds = time.perf_counter() - start
        settings = {"quick": quick, "seconds": seconds, "puma_T": h.puma_T,
                    "steady": h.puma_steady, "motor_T": h.motor_T,
                    "motor_window": h.motor_window, "hold": h.setpoint_hold,
                    "stage_seconds": stages,
                    "scenario_seconds": {n: r.seconds for n, r in results.items()},
                    "unexpected_failures": failures}
        (folder / "results.json").write_text(
            json.dumps(to_json({"settings": settings, "measures": M}), indent=1,
                       allow_nan=False), encoding="utf-8")
        (folder / "claims.json").write_text(
            json.dumps([dataclasses.asdict(c) for c in claims], indent=1, ensure_ascii=False),
            encoding="utf-8")
        if judged is not None:
            (folder / f"claims_{preset}.json").write_text(
                json.dumps([dataclasses.asdict(c) for c in judged[1]], indent=1,
                           ensure_ascii=False), encoding="utf-8")
        text = report.render(M, claims, scenarios, settings, fig_names, tables_md, judged)
        if failures:
            text += ("\n## Unexpected failures\n\n" + "\n".join(f"- {f}" for f in failures)
                     + "\n")
        (folder / "REPORT.md").write_text(text, encoding="utf-8")
    return {"claims": claims, "measures": M, "failures": failures, "seconds": seconds,
            "preset_claims": judged[1] if judged else None,
            "stages": stages,
            "figures": fig_names, "results": results}


def run(args: argparse.Namespace) -> int:
    use_every_core(args)  # one device per core unless told otherwise
    if args.workers < 1:
        raise ValueError(f"--workers must be ≥ 1; got {args.workers}")
    out = pathlib.Path(args.out)
    check_output_path(out, "--out", directory=True)  # before any work
    report_devices("reproduce")
    if args.no_cache:  # the dispatcher turned the default cache on
        cache.restore(None)
    elif args.cache_dir is not None:
        cache.enable(args.cache_dir)
    else:  # the commands' default (python -m sims.reproduce too)
        enable_command_cache()
    res = reproduce(out, quick=args.quick, workers=args.workers, progress=not args.no_progress,
                    preset=None if args.no_preset else DEFAULT_PRESET)
    for c in res["claims"]:
        print(f"{c.verdict:>13}  {c.id}: {c.statement}")
    stages = ", ".join(f"{k} {v:.0f} s" for k, v in res["stages"].items())
    print(f"wrote {out / 'REPORT.md'} ({res['seconds']:.0f} s: {stages})")
    for f in res["failures"]:
        print(f"unexpected failure: {f}", file=sys.stderr)
    return 1 if res["failures"] else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sims.reproduce")
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
