"""Loading and checking identification logs (tuning.load_log): every bad log a clear error."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import tuning

RES = 2 * np.pi / 2096
DT = 4e-3
N = 500


def rig_rows(n=N, q=None, pwm=None):
    t = np.arange(n) * DT
    q = np.round(np.sin(t) / RES) * RES if q is None else q
    pwm = 100 * np.sin(3 * t) if pwm is None else pwm
    return {"step": np.arange(n), "t": t, "q_nom": np.zeros(n), "q": q, "e": np.zeros(n),
            "pwm": pwm, "qd": np.zeros(n), "flags": np.zeros(n, int)}


def write(path, cols):
    names = list(cols)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for i in range(len(cols[names[0]])):
            w.writerow([repr(float(cols[c][i])) if c != "flags" and c != "step"
                        else int(cols[c][i]) for c in names])
    return str(path)


def test_rig_csv_loads(tmp_path):
    log = tuning.load_log(write(tmp_path / "ok.csv", rig_rows()), u_limit=255, resolution=RES)
    assert log.q.shape == (N, 1) and log.u.shape == (N, 1)
    assert log.dt == pytest.approx(DT) and log.quantum == pytest.approx(RES)
    assert log.q_ref is not None and len(log.sha256) == 64


def test_written_log_round_trips(tmp_path):
    log = tuning.load_log(write(tmp_path / "ok.csv", rig_rows()), u_limit=255)
    path = tmp_path / "again.csv"
    tuning.write_log(str(path), log)
    back = tuning.load_log(str(path), u_limit=255)
    np.testing.assert_array_equal(back.q, log.q)
    np.testing.assert_array_equal(back.u, log.u)


@pytest.mark.parametrize("change, match", [
    (lambda c: c.pop("pwm"), "missing column"),
    (lambda c: c["q"].__setitem__(100, np.nan), "not finite .* from row 101"),
    (lambda c: c["t"].__setitem__(200, c["t"][198]), "not increasing"),
    (lambda c: c["t"].__setitem__(slice(300, None), c["t"][300:] + 0.02), "irregular time"),
    (lambda c: c["pwm"].__setitem__(slice(None), 80.0), "no excitation"),
    (lambda c: c["pwm"].__setitem__(slice(None), c["pwm"] * 10), "beyond the full scale"),
    (lambda c: c["pwm"].__setitem__(slice(None), c["pwm"] / 255), "a duty fraction"),
    (lambda c: c["q"].__setitem__(slice(None), np.round(c["q"] / RES)), "encoder counts"),
    (lambda c: c["q"].__setitem__(slice(None), np.degrees(c["q"])), "degrees"),
    (lambda c: c["step"].__setitem__(slice(None), np.arange(N) * 2), "decimated"),
    (lambda c: c["q"].__setitem__(slice(None), 0.5), "never moves"),
    (lambda c: c["t"].__setitem__(slice(None), c["t"] * 1000), "milliseconds"),
])
def test_bad_logs_are_named(tmp_path, change, match):
    cols = rig_rows()
    change(cols)
    path = write(tmp_path / "bad.csv", cols)
    with pytest.raises(tuning.LogError, match=match):
        tuning.load_log(path, u_limit=255, resolution=RES)


def test_too_short_and_counts(tmp_path):
    with pytest.raises(tuning.LogError, match="too short"):
        tuning.load_log(write(tmp_path / "short.csv", rig_rows(50)), u_limit=255)
    cols = rig_rows()
    cols["q"] = np.round(cols["q"] / RES)
    log = tuning.load_log(write(tmp_path / "counts.csv", cols), units="counts", resolution=RES)
    assert log.quantum == pytest.approx(RES)


def _glitch(rows, value, length=1):
    def change(c):
        c["q"][rows:rows + length] += value
    return change


@pytest.mark.parametrize("change, row", [
    (_glitch(234, 1000.0), 235),          # issue 23 item 14: one 1000-rad glitch
    (_glitch(100, -50.0), 101),
    (_glitch(300, 10.0, length=2), 301),  # two rows off, then back
    (_glitch(0, 1000.0), 1),              # the first row
    (_glitch(N - 1, 30.0), N),            # the last row
    (_glitch(300, 100.0, length=N), 301),  # a jump that stays (lost counts)
])
def test_an_outlier_is_found_and_its_row_named(tmp_path, capsys, change, row):
    from fpic_jax.cli import main

    cols = rig_rows()
    change(cols)
    path = write(tmp_path / "glitch.csv", cols)
    with pytest.raises(tuning.LogError, match=rf"column q, row {row}: an outlier"):
        tuning.load_log(path, u_limit=255, resolution=RES)
    assert main(["identify", path, "--out", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err
    assert f"row {row}: an outlier" in err and len(err.strip().splitlines()) == 1


def test_fast_but_physical_motion_is_not_an_outlier(tmp_path):
    """A set-point log: still for most of it, then a 1-rad move in ~50 ms (its fastest steps
    are rare) and a hard reversal: no outlier."""
    t = np.arange(N) * DT
    q = 0.5 * (1 + np.tanh((t - 1.0) / 0.02)) - 0.3 * np.abs(np.sin(4 * t)) * (t > 1.5)
    cols = rig_rows(q=np.round(q / RES) * RES)
    log = tuning.load_log(write(tmp_path / "steps.csv", cols), u_limit=255, resolution=RES)
    assert log.n_samples == N
