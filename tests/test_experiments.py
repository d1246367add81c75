"""Identification experiments on the rig (issue 15): the excitation generator in Python and C++
(the same samples, bit for bit), the open-loop experiment of the emulator replayed by the C++
firmware app (telemetry and END reasons alike), the rig's limits and position envelope in open
loop, ``fpic rig run --experiment chirp`` end to end, and the emulated rig's plant constants."""

from __future__ import annotations

import math
import shutil
import struct
import subprocess

import numpy as np
import pytest

import fpic_jax as fj
from fpic_jax import cli as core_cli
from hardware import messages
from hardware.emulator import check_plant_constants, emulated_rig
from hardware.excitation import PRBS_SEED, PRBS_TAPS, Excitation, prbs_bit_steps
from hardware.messages import Flag
from hardware.params_table import SCHEMA
from hardware.rig_model import OpenLoopExperiment
from hardware.telemetry import read_csv
from tests.helpers_firmware import (
    App,
    commit_msg,
    load_app,
    read_frames,
    set_msg,
    start_run,
    telemetry_samples,
)

HAVE_GXX = shutil.which("g++") is not None
CORE = "hardware/firmware/core"
NAMES = [p.name for p in SCHEMA]
DEFAULTS = {p.name: float(p.default) for p in SCHEMA}
RESOLUTION = 2 * math.pi / 2096

#: (kind, A, f0, f1, dt, N): every generator, PRBS with long and 1-step bits.
CASES = [
    ("chirp", 60.0, 0.2, 8.0, 0.004, 3000),
    ("chirp", 200.0, 1.0, 120.0, 0.001, 2000),
    ("prbs", 60.0, 0.2, 8.0, 0.004, 3000),
    ("prbs", 90.0, 0.2, 300.0, 0.001, 3000),
    ("steps", 60.0, 0.3, 8.0, 0.004, 3000),
    ("steps", 10.0, 7.0, 8.0, 0.0015, 3000),
    ("ramp", 60.0, 0.05, 8.0, 0.004, 6000),
    ("ramp", 37.5, 3.3, 8.0, 0.0015, 3000),
    ("reversals", 40.0, 0.5, 8.0, 0.004, 3000),
    ("reversals", 25.0, 7.0, 8.0, 0.0015, 3000),
]

_HARNESS = r"""
#include <cstdio>
#include <cstdlib>
#include "excitation.hpp"
int main(int, char** argv) {
    fpic::Excitation x;
    const unsigned n = unsigned(std::atol(argv[6]));
    x.configure(std::uint8_t(std::atoi(argv[1])), std::atof(argv[2]), std::atof(argv[3]),
                std::atof(argv[4]), std::atof(argv[5]), n);
    for (unsigned i = 0; i < n; ++i) std::printf("%a\n", x.next());
    return 0;
}
"""


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    if not HAVE_GXX:
        pytest.skip("no host g++")
    d = tmp_path_factory.mktemp("excitation")
    (d / "h.cpp").write_text(_HARNESS)
    exe = d / "h"
    subprocess.run(["g++", "-std=c++17", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{CORE}",
                    str(d / "h.cpp"), "-o", str(exe)], check=True)
    return exe


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}-{c[3]:g}Hz-{c[4]:g}s")
@pytest.mark.slow
def test_the_board_generates_the_same_samples(harness, case):
    kind, A, f0, f1, dt, n = case
    args = [str(fj.EXCITATIONS.index(kind)), repr(A), repr(f0), repr(f1), repr(dt), str(n)]
    out = subprocess.run([str(harness), *args], check=True, capture_output=True, text=True)
    cpp = np.array([float.fromhex(line) for line in out.stdout.split()])
    py = Excitation(kind, A, f0, f1, dt, n).next(n)
    assert cpp.shape == py.shape == (n,)
    assert np.array_equal(cpp, py)  # bit for bit
    assert np.max(np.abs(py)) <= A
    if kind == "prbs":
        levels = py.reshape(-1)[:: prbs_bit_steps(f1, dt)]
        assert set(np.unique(levels)) == {A, -A}
        assert abs(np.mean(levels)) < 0.2 * A  # balanced


def test_generators_have_their_band():
    g = Excitation("chirp", 1.0, 0.5, 10.0, 0.004, 5000)
    u = g.next(5000)
    t = (np.flatnonzero(np.diff(np.sign(u[1:])) != 0) + 1.5) * 0.004  # u[0] = 0
    f_seen = 1.0 / (2.0 * np.diff(t))  # half a period between zero crossings
    f_sweep = 0.5 + (10.0 - 0.5) * (t[1:] + t[:-1]) / 2 / 20.0  # linear from f0 to f1
    assert np.allclose(f_seen, f_sweep, rtol=0.1)
    assert f_seen[0] < 1.2 and f_seen[-1] > 9.0
    s = Excitation("steps", 5.0, 0.25, 1.0, 0.004, 2000).next(2000)
    assert list(s[[0, 250, 500, 750, 1000]]) == [5.0, 0.0, -5.0, 0.0, 5.0]  # 1 s levels
    # ramp: a triangle 0 → A → −A → 0 of period 1/f0 (here 4 s), slope 4·A·f0
    r = Excitation("ramp", 8.0, 0.25, 1.0, 0.004, 2000).next(2000)
    assert np.allclose(r[[0, 125, 250, 500, 750, 875, 1000]], [0, 4, 8, 0, -8, -4, 0])
    assert np.allclose(np.abs(np.diff(r)), 4 * 8.0 * 0.25 * 0.004)
    # reversals: ±A each held 1/(2·f0)
    v = Excitation("reversals", 3.0, 0.5, 1.0, 0.004, 2000).next(2000)
    assert list(v[[0, 249, 250, 499, 500]]) == [3.0, 3.0, -3.0, -3.0, 3.0]  # 1 s levels
    assert prbs_bit_steps(8.0, 0.004) == 14 and prbs_bit_steps(1e3, 0.004) == 1
    # the LFSR is maximal: period 65535
    s, k = PRBS_SEED, 0
    while True:
        lsb = s & 1
        s = (s >> 1) ^ (PRBS_TAPS if lsb else 0)
        k += 1
        if s == PRBS_SEED:
            break
    assert k == 65535
    with pytest.raises(ValueError, match="excitation must be one of chirp, prbs, steps, ramp, "
                       "reversals"):
        Excitation("sine", 1.0, 1.0, 2.0, 0.004, 10)
    with pytest.raises(ValueError, match="exc_f1 must be > 0"):
        Excitation("chirp", 1.0, 1.0, 0.0, 0.004, 10)


def _values(**changes):
    return {**DEFAULTS, **changes}


def _emulated(kind, duration, load, plant=None, **changes):
    exp = OpenLoopExperiment(_values(**changes), kind, duration, load, plant)
    out = []
    while not exp.done:
        out += exp.advance()
        faults = [k for k, s in enumerate(out) if s.flags & messages.FAULTS]
        if faults:  # the rig ends the run at the first fault (the emulator's _run)
            return out[: faults[0] + 1]
    return out


#: Replays: (kind, duration, load, table changes, flags that must occur).
REPLAYS = {
    "chirp-load1": ("chirp", 3.0, "1", {"exc_amp": 120.0, "exc_f0": 0.5, "exc_f1": 6.0}, 0),
    "prbs-limited": ("prbs", 2.0, "2", {"exc_amp": 200.0, "pwm_limit": 90.0, "exc_f1": 4.0},
                     Flag.PWM_LIMITED),
    "steps-envelope": ("steps", 6.0, "none", {"exc_amp": 120.0, "exc_f0": 0.2,
                                              "pos_limit": 1.5}, Flag.POS_LIMIT),
    "reversals-load1": ("reversals", 2.0, "1", {"exc_amp": 40.0, "exc_f0": 1.0}, 0),
    "ramp-load1": ("ramp", 3.0, "1", {"exc_amp": 80.0, "exc_f0": 0.5}, 0),
}


@pytest.fixture(scope="module")
def lib():
    if not HAVE_GXX:
        pytest.skip("no host g++")
    from hardware.firmware.bindings import cache_dir
    from hardware.firmware.build import build_host_library

    # the firmware's cache (rebuilt only when the core's sources change)
    return load_app(build_host_library(cache_dir()))


@pytest.mark.parametrize("name", sorted(REPLAYS))
@pytest.mark.slow
def test_open_loop_replays_on_the_firmware_app(lib, name):
    """The emulator's open-loop run; the C++ app, fed each step's encoder count, sends the same
    telemetry: steps and flags identical, every f32 field within 1e-6 of its scale; the
    envelope (pos_limit) ends both with END | POS_LIMIT at the same step."""
    kind, duration, load, changes, occur = REPLAYS[name]
    want = _emulated(kind, duration, load, **changes)
    values = _values(**changes)
    with App(lib) as app:
        for k, n in enumerate(NAMES):
            app.request(k, 0x02, set_msg(k, values[n]))
        assert app.request(len(NAMES), 0x03, commit_msg(len(NAMES)))[0].type == 0x20
        (ack,) = start_run(app, len(NAMES) + 1, kind=fj.RIG_EXPERIMENTS.index(kind),
                           duration=duration, decimation=1)
        assert ack.type == 0x20, ack
        got = []
        for s in want:
            running, pwm = app.tick(round(s.q / RESOLUTION))
            got += telemetry_samples(read_frames(app.take()))
        assert running == 0
    assert [s.step for s in got] == [s.step for s in want]
    end = [s.flags for s in want]
    end[-1] |= Flag.END
    assert [s.flags for s in got] == end
    if occur:
        assert any(s.flags & occur for s in want)
    if occur & Flag.POS_LIMIT:
        assert len(want) < round(duration / 0.004) and want[-1].flags & Flag.POS_LIMIT
        assert abs(want[-1].q) > changes["pos_limit"]
    for field in messages.Sample._fields[1:-1]:
        a = np.array([getattr(s, field) for s in got])
        b = np.array([getattr(s, field) for s in want])
        scale = max(1e-9, float(np.max(np.abs(b))))
        assert float(np.max(np.abs(a - b))) <= 1e-6 * scale, field
    pwm = np.array([s.pwm for s in want])
    assert np.max(np.abs(pwm)) <= values["pwm_limit"]
    gen = Excitation(kind, values["exc_amp"], values["exc_f0"], values["exc_f1"], 0.004,
                     round(duration / 0.004))
    assert np.array_equal([s.qdd_des for s in want], gen.next(len(want)))  # the generator's


def test_every_plant_constant_sets_the_emulated_rig():
    names = fj.PARAMS.names("plant", "dc-motor")
    base = fj.MotorParams()
    for n in names:
        value = float(getattr(base, n)) * 1.1 + (0.01 if n == "D_s" else 0.0)
        assert check_plant_constants({n: value}) == {n: value}
    with pytest.raises(ValueError, match="plant constant 'm2' is not one of the motor's"):
        check_plant_constants({"m2": 1.0})
    with pytest.raises(ValueError, match="J"):
        check_plant_constants({"J": -1.0})
    # the true rig's constants act in the experiments (open and closed loop)
    a = _emulated("chirp", 1.0, "1", exc_amp=120.0)
    b = _emulated("chirp", 1.0, "1", plant={"J": 0.026, "tau_c": 0.045}, exc_amp=120.0)
    qa, qb = (np.array([s.q for s in x]) for x in (a, b))
    assert qa.shape == qb.shape and np.max(np.abs(qa - qb)) > 10 * RESOLUTION


@pytest.mark.slow
def test_fpic_rig_run_chirp_end_to_end(tmp_path, capsys):
    with emulated_rig(str(tmp_path / "e.bin"), load="1", plant={"J": 0.026}) as (emu, port, _):
        csv = tmp_path / "id.csv"
        argv = ["rig", "run", "--port", port, "--experiment", "chirp", "--duration", "2",
                "--amplitude", "80", "--band", "0.5:5", "--csv", str(csv), "--no-progress"]
        assert core_cli.main(argv) == 0
        out = capsys.readouterr().out
        assert "open-loop chirp: amplitude 80 PWM" in out and "experiment ended: OK" in out
        d = read_csv(str(csv))
        assert {"t", "q", "pwm", "qdd_des", "q_nom"} <= set(d)  # what a board measures
        assert len(d["t"]) == 500 and np.max(np.abs(d["pwm"])) > 60
        assert np.max(np.abs(d["q"])) > 0.05
        # the band options are for open-loop runs only; a bad band is refused before the port
        bad = ["rig", "run", "--port", port, "--experiment", "trajectory", "--duration", "1",
               "--band", "1:2", "--csv", str(csv)]
        assert core_cli.main(bad) == 2
        assert "--amplitude and --band are for the open-loop" in capsys.readouterr().err
    assert emu.error is None, emu.error


@pytest.mark.slow
def test_fpic_rig_run_ramp_and_reversals_on_a_rig_with_the_effects(tmp_path, capsys):
    """The excitations the effects need (issue 24), end to end on an emulated rig with a
    deadband and backlash: the triangle and the square wave of the generator, as logged."""
    plant = {"deadband": 12.0, "backlash": 0.02}
    with emulated_rig(str(tmp_path / "e.bin"), load="1", plant=plant) as (emu, port, _):
        for kind, band in (("ramp", "0.5:4"), ("reversals", "1:4")):
            csv = tmp_path / f"{kind}.csv"
            argv = ["rig", "run", "--port", port, "--experiment", kind, "--duration", "2",
                    "--amplitude", "60", "--band", band, "--csv", str(csv), "--no-progress"]
            assert core_cli.main(argv) == 0
            assert f"open-loop {kind}: amplitude 60 PWM" in capsys.readouterr().out
            d = read_csv(str(csv))
            want = Excitation(kind, 60.0, float(band.split(":")[0]), 4.0, 0.004, 500).next(500)
            assert np.allclose(d["qdd_des"], want, atol=1e-4)  # float32 on the wire
            assert np.max(np.abs(d["q"])) > 0.1
    assert emu.error is None, emu.error


@pytest.mark.slow
def test_start_refuses_an_unknown_experiment(lib):
    with App(lib) as app:
        (r,) = app.request(1, 0x08, struct.pack("<BfH", 7, 1.0, 1))
    assert r.type == 0x21
    assert (b"must be 0 (trajectory), 1 (setpoints), 2 (chirp), 3 (prbs), 4 (steps), 5 (ramp) "
            b"or 6 (reversals), got 7") in r.payload
