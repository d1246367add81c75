"""Cost of one control step on a Cortex-M3: the firmware core's timing image under qemu.

    python bench/bench_firmware_timing.py [--json out.json] [--build-dir DIR] [--kernels-only]

Builds hardware/firmware/timing for qemu's mps2-an385 (Cortex-M3, no FPU: soft float) with -O2
and with -Os (the Arduino SAM core's level), runs it under ``-icount shift=0`` and prints, per
variant (reference: float weighted sum; fixed: FixedSumController; App.tick: the whole
application tick of core/app.hpp on a fake board) × scalar × block × H, the
INSTRUCTIONS of one steady step (the 350-slot history full; mean and worst step), converted to
µs at the DUE's 84 MHz for a range of cycles per instruction, and the ratio to the paper's 4 ms
cycle and to the 0.5 ms target. qemu counts instructions, not cycles: the CPI range stands for
the Cortex-M3 pipeline (1 cycle for most ALU ops, 2 for loads, 3+ for taken branches, 3–7 for
SMLAL) and the SAM3X8E's flash at 84 MHz (4 wait states behind a 128-bit prefetch buffer: near
1 for straight code, more for the branchy soft-float routines). Needs arm-none-eabi-g++ and
qemu-system-arm.

Kernels (issue 12; ``timing/kernels_main.cpp``): the DUE's controller (FixedSumController<float>)
with the paper's exact kernel and with soe kernels of K = 8, 16, 32 terms at H = 350 and 2000:
instructions of a steady step, the whole tick at 84 MHz (the step plus the App.tick overhead
measured at H = 350: App.fixed − fixed controller, same -O level), its ratio to the 0.1 ms
target, and the board's cost model (core/kernel.hpp) next to the measurement (the model must
not be below it). Timed runs: under ``flock /tmp/fpic-bench.lock`` (instruction counts under
qemu -icount do not depend on the machine's load).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import sys
import tempfile

from hardware.firmware import build, timing

F_CPU = 84e6  # the DUE's SAM3X8E [Hz]
CPI = (1.0, 1.5, 2.0)  # cycles per instruction: best, middle, pessimistic
PAPER_S = 4e-3  # the paper's WSPD + rotation cycle on the DUE
TARGET_S = 0.5e-3  # issue 6's target
KERNEL_TARGET_S = 0.1e-3  # issue 12's target: the tick at H = 350, and H = 2000 at the same cost


def row(opt, variant, scalar, block, H, n, worst, per_tick) -> dict:
    us = {f"{c:g}": n * c / F_CPU * 1e6 for c in CPI}
    return {
        "opt": opt,
        "variant": variant,
        "scalar": scalar,
        "block": block,
        "H": H,
        "instructions_per_step": n,
        "max_instructions": worst,
        "us_at_84MHz": us,
        "ratio_to_paper_4ms": {c: v * 1e-6 / PAPER_S for c, v in us.items()},
        "ratio_to_target_0.5ms": {c: v * 1e-6 / TARGET_S for c, v in us.items()},
        "instructions_per_tick": per_tick,
    }


def measure(build_dir, only_h350: bool = False) -> list[dict]:
    """Rows for the controller variants, then for App::tick (core/app.hpp: WSPD, H = 350,
    telemetry at every tick) with the float weighted sum and with the integer one (the DUE
    sketch's). ``only_h350``: of the controllers, only the fixed float WSPD at H = 350."""
    rows = []
    for opt in build.IMAGE_OPTS:
        t = timing.parse(timing.run_image(build.build_timing_image(build_dir, opt=opt)))
        per_tick = t.instructions_per_tick
        for (variant, scalar, block, H), run in sorted(t.runs.items()):
            if only_h350 and (variant, scalar, block, H) != ("fixed", "float", "wspd", 350):
                continue
            n, worst = run.instructions_per_step(per_tick), run.max_instructions(per_tick)
            rows.append(row(opt, variant, scalar, block, H, n, worst, per_tick))
        for program, variant in (("app", "App.tick"), ("app_fixed", "App.fixed")):
            elf = build.build_timing_image(build_dir, opt=opt, program=program)
            a = timing.parse(timing.run_image(elf))
            per_tick = a.instructions_per_tick
            n = a.app.tick_instructions(per_tick)
            worst = float(a.app.tick_ticks.max()) * per_tick
            rows.append(row(opt, variant, "float", "wspd", 350, n, worst, per_tick))
    return rows


def measure_kernels(build_dir, app_overhead: dict[str, float]) -> list[dict]:
    """Rows of the kernels program (exact vs soe, H = 350 and 2000) per -O level; the tick =
    the controller's step + ``app_overhead[opt]`` (instructions)."""
    from hardware.firmware.bindings import load_library

    lib = load_library(build_dir)
    lib.fpic_tick_seconds.argtypes = [ctypes.c_int] * 3
    lib.fpic_tick_seconds.restype = ctypes.c_double
    rows = []
    for opt in build.IMAGE_OPTS:
        t = timing.parse(timing.run_image(build.build_timing_image(build_dir, opt, "kernels")))
        per_tick = t.instructions_per_tick
        for (variant, _, _, H), run in sorted(t.runs.items(), key=lambda kv: (kv[0][3], kv[0][0])):
            n = run.instructions_per_step(per_tick)
            tick = n + app_overhead[opt]
            kind, K = (0, 0) if variant == "exact" else (1, int(variant[3:]))
            us = {f"{c:g}": tick * c / F_CPU * 1e6 for c in CPI}
            rows.append({
                "opt": opt, "kernel": variant, "K": K, "H": H,
                "instructions_per_step": n, "max_instructions": run.max_instructions(per_tick),
                "tick_instructions": tick, "tick_us_at_84MHz": us,
                "ratio_to_target_0.1ms": {c: v * 1e-6 / KERNEL_TARGET_S for c, v in us.items()},
                "cost_model_us": lib.fpic_tick_seconds(kind, K, H) * 1e6,
            })
    return rows


def kernel_accuracy(Ks=(8, 16, 32, 48), Hs=(350, 2000), T: float = 20.0) -> list[dict]:
    """max |Δe| [rad] and max |ΔPWM| of the soe kernel (fpic_jax.Soe(K) on the rig's p, ε, H:
    what the host sends) against the exact kernel, the rig's trajectory on Load 1 in closed loop
    for T s, each controller: the double core, and the DUE's build (float, integer ring)."""
    import numpy as np

    from hardware.firmware.bindings import load_library
    from hardware.gains import soe_fit
    from hardware.params_table import SCHEMA, RigKernel
    from hardware.rig_model import FirmwareExperiment

    base = {p.name: float(p.default) for p in SCHEMA}
    libs = {"double": load_library(), "due": load_library(variant="due")}
    out = []
    for H in Hs:
        values = {**base, "H": float(H)}
        runs = {}
        for name, lib in libs.items():
            for K in (0, *Ks):
                k = RigKernel() if K == 0 else soe_fit(values["p"], values["eps"], H, K)
                exp = FirmwareExperiment(values, "trajectory", T, "1", lib, kernel=k)
                rows = []
                while not exp.done:
                    rows += exp.advance()
                exp.close()
                runs[name, K] = (np.array([r.e for r in rows]), np.array([r.pwm for r in rows]))
        for name in libs:
            e0, u0 = runs[name, 0]
            for K in Ks:
                e, u = runs[name, K]
                out.append({"controller": name, "H": H, "K": K, "T_s": T,
                            "max_abs_de_rad": float(np.max(np.abs(e - e0))),
                            "max_abs_dpwm": float(np.max(np.abs(u - u0))),
                            "max_abs_e_rad": float(np.max(np.abs(e0)))})
    return out


def kernel_table(rows: list[dict]) -> str:
    cpi = "/".join(f"{c:g}" for c in CPI)
    head = (f"{'opt':4} {'kernel':7} {'H':>5} {'instr/step':>10} {'tick instr':>10}  "
            f"{'tick µs @84MHz, CPI ' + cpi:>28}  {'/0.1 ms':>11}  {'model µs':>8}")
    lines = [head, "-" * len(head)]
    for r in rows:
        us = list(r["tick_us_at_84MHz"].values())
        lines.append(
            f"{r['opt']:4} {r['kernel']:7} {r['H']:>5} {r['instructions_per_step']:>10.0f} "
            f"{r['tick_instructions']:>10.0f}  {'/'.join(f'{u:.0f}' for u in us):>28}  "
            f"{us[0] / 100:>4.2f}–{us[-1] / 100:<5.2f}  {r['cost_model_us']:>8.0f}"
        )
    return "\n".join(lines)


def table(rows: list[dict]) -> str:
    cpi = "/".join(f"{c:g}" for c in CPI)
    head = (
        f"{'opt':4} {'variant':9} {'scalar':6} {'block':5} {'H':>4} {'instr/step':>10} "
        f"{'max':>7}  {'µs @84MHz, CPI ' + cpi:>27}  {'/4 ms':>11}  {'/0.5 ms':>14}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        us = list(r["us_at_84MHz"].values())
        lines.append(
            f"{r['opt']:4} {r['variant']:9} {r['scalar']:6} {r['block']:5} {r['H']:>4} "
            f"{r['instructions_per_step']:>10.0f} {r['max_instructions']:>7.0f}  "
            f"{'/'.join(f'{u:.0f}' for u in us):>27}  "
            f"{us[0] * 1e-6 / PAPER_S:>4.2f}–{us[-1] * 1e-6 / PAPER_S:<4.2f}  "
            f"{us[0] * 1e-6 / TARGET_S:>5.2f}–{us[-1] * 1e-6 / TARGET_S:<5.2f}"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", default=None, help="write the rows to this JSON file")
    ap.add_argument("--build-dir", default=None, help="where to build (default: a temp dir)")
    ap.add_argument("--kernels-only", action="store_true",
                    help="only the App.tick overhead and the kernels (exact vs soe) rows")
    ap.add_argument("--accuracy-T", type=float, default=20.0,
                    help="seconds of the closed-loop soe-vs-exact accuracy runs (0: skip)")
    args = ap.parse_args(argv)
    if build.arm_compiler() is None or timing.qemu() is None:
        print("needs arm-none-eabi-g++ and qemu-system-arm on PATH", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        rows = measure(args.build_dir or tmp, only_h350=args.kernels_only)
        overhead = {
            opt: app_row["instructions_per_step"] - fixed_row["instructions_per_step"]
            for opt in build.IMAGE_OPTS
            for app_row in rows if (app_row["opt"], app_row["variant"]) == (opt, "App.fixed")
            for fixed_row in rows
            if (fixed_row["opt"], fixed_row["variant"], fixed_row["scalar"], fixed_row["block"],
                fixed_row["H"]) == (opt, "fixed", "float", "wspd", 350)
        }
        kernels = measure_kernels(args.build_dir or tmp, overhead)
    accuracy = kernel_accuracy(T=args.accuracy_T) if args.accuracy_T > 0 else []
    print(table(rows))
    print()
    print("kernels: the DUE's controller (FixedSumController<float>); tick = step + App.tick "
          "overhead (" + ", ".join(f"{o} {v:.0f}" for o, v in overhead.items()) + " instr)")
    print(kernel_table(kernels))
    if accuracy:
        print(f"\nsoe (fpic_jax.Soe(K) on p, ε, H) vs exact, same controller, closed loop on "
              f"Load 1, {args.accuracy_T:g} s of the trajectory:")
        print(f"{'controller':10} {'H':>5} {'K':>3} {'max|Δe| rad':>12} {'max|ΔPWM|':>10} "
              f"{'max|e| rad':>10}")
        for a in accuracy:
            print(f"{a['controller']:10} {a['H']:>5} {a['K']:>3} {a['max_abs_de_rad']:>12.3e} "
                  f"{a['max_abs_dpwm']:>10.3e} {a['max_abs_e_rad']:>10.3e}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"f_cpu_hz": F_CPU, "cpi": CPI, "rows": rows, "app_overhead": overhead,
                       "kernels": kernels, "accuracy": accuracy}, f, indent=1)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
