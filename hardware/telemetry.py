"""Rig experiments and their telemetry: run one, stream it to CSV, read it back, metrics, plots.

The library behind ``fpic rig run`` and ``fpic demo`` (their CLIs parse arguments and print).
A telemetry CSV has a header row, :data:`~.messages.CSV_COLUMNS` (the fields of
:class:`~.messages.Sample`, in that order), then one row per control step kept (every
``decimation``-th step), each column ``(N,)``:

=============  ==================================================================================
``step``       control step index (0, d, 2d, ... for decimation d, then the last one)
``t``          time [s] (float32 on the wire)
``q_nom``      reference q^N(t) [rad]
``q``          encoder position [rad]
``e``          tracking error the controller saw, q^N − q [rad] (open loop: −q)
``pwm``        duty applied, in [−255, 255] after the rig's ``pwm_limit``
``qdd_des``    q̈^des of the kinematic block [rad/s²] (open loop: the generator's duty)
``qdd_def``    q̈^Def after the deformation: the output stage's input (open loop: the duty)
``qd``         filtered rate estimate [rad/s]
``qdd``        filtered acceleration estimate [rad/s²]
``angle``      λ_a·φ of the deformation [rad] (open loop: 0)
``flags``      the sample's :class:`~.messages.Flag` bits (limits hit, end reasons)
=============  ==================================================================================

The same file is an identification log for :func:`tuning.load_log` (it reads ``t``, ``q``,
``pwm``, ``q_nom`` and ``step`` and checks them); :func:`read_csv` here keeps every column, for
the metrics (``e``, ``angle``) and the plots, and reads decimated or short runs too.
"""

from __future__ import annotations

import csv
import sys

import fpic_jax as fj
from fpic_jax.files import atomic_open

from .client import RigError

__all__ = [
    "apply_sets",
    "format_excitation",
    "format_metrics",
    "metric_row",
    "metrics_from_csv",
    "plot_csv",
    "read_csv",
    "run_experiment",
    "write_csv_stream",
]


def run_experiment(client, experiment: str, duration: float, csv_path: str, *,
                   decimation: int = 1, progress: bool = True) -> int:
    """Run ``experiment`` (one of :data:`fpic_jax.RIG_EXPERIMENTS`) for ``duration`` [s] on the
    rig of ``client`` (a connected :class:`~.client.RigClient`): START, stream its telemetry to
    ``csv_path`` (:func:`write_csv_stream`; the client heartbeats meanwhile), return the END
    flags (:class:`~.messages.Flag` bits). Keeps every ``decimation``-th control step. On any
    exception (Ctrl-C included) the run is STOPped, then the exception propagates."""
    client.start(experiment, duration, decimation)
    try:
        return write_csv_stream(client.telemetry(), csv_path, duration, progress)
    except BaseException:
        try:
            client.stop()
        except RigError:
            pass
        raise


def write_csv_stream(samples, path: str, duration: float, progress: bool = True) -> int:
    """Write telemetry ``samples`` (an iterable of :class:`~.messages.Sample`) to ``path``:
    the header, then one row each (floats by ``repr``: no digit lost), atomically (the file is
    whole or absent). A sample whose step does not advance (the END frame of a STOP, an ESTOP
    or the watchdog repeats the last one) is not written again. ``duration`` [s]: the
    progress bar's length (on stderr, when ``progress``). Returns the last sample's flags."""
    from .messages import CSV_COLUMNS

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=round(duration, 3),
            unit="s",
            desc="experiment",
            file=sys.stderr,
            disable=None,  # no bar when stderr is not a terminal (a log gets no redraws)
            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]",
        )
    flags, shown = 0, 0.0
    with atomic_open(path, "w", newline="", encoding="utf-8") as f:  # whole or absent
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        last_step = -1
        for s in samples:
            flags = s.flags
            if s.step <= last_step:
                continue  # the END frame of a STOP/ESTOP/watchdog repeats the last sample
            last_step = s.step
            w.writerow([repr(float(v)) if isinstance(v, float) else int(v) for v in s])
            if bar is not None and s.t - shown >= 0.1:
                bar.update(s.t - shown)
                shown = s.t
    if bar is not None:
        bar.close()
    return flags


def read_csv(path: str) -> dict:
    """A telemetry CSV -> ``{column: (N,) float array}`` (every column of the header; see the
    module docstring). :class:`~.client.RigError` when it holds no sample."""
    import numpy as np

    data = np.genfromtxt(path, delimiter=",", names=True, dtype=float)
    if data.size == 0:
        raise RigError(f"{path} holds no telemetry sample")
    data = np.atleast_1d(data)
    return {name: np.asarray(data[name]) for name in data.dtype.names}


def sample_time(t) -> float:
    """A telemetry stream's sample time [s]: the median step of its times ``t`` (n,) [s] (1 for
    fewer than two samples)."""
    import numpy as np

    return float(np.median(np.diff(t))) if len(t) > 1 else 1.0


def metrics_from_csv(path: str, experiment: str, window=None) -> dict:
    """Table III/IV metrics of a telemetry CSV: :func:`fpic_jax.run_metrics` of its one joint,
    as :meth:`fpic_jax.RunMetrics.as_dict` (per-joint entries ``(1,)``: ``e_max``, ``mu_e``,
    ``sigma_e`` [rad], ``rms_Q`` [PWM], ``chattering`` [PWM/s]; ``angle_max`` [rad], ``window``,
    ``samples``; for ``experiment == "setpoints"`` also ``setpoints``). ``window``: ``(t0, t1)``
    [s], or None for :func:`fpic_jax.default_window` of the run's length."""
    import types


    d = read_csv(path)
    t = d["t"]
    dt = sample_time(t)
    if window is None:  # the run lasted len(t) periods (t is float32 on the wire: to 1 µs)
        period = (float(t[-1]) - float(t[0])) / (len(t) - 1) if len(t) > 1 else dt
        window = fj.default_window("dc-motor", experiment, round(len(t) * period, 6))
    col = lambda k: d[k][:, None]
    traj = types.SimpleNamespace(
        t=t, e=col("e"), e_meas=col("e"), Q=col("pwm"), angle=d["angle"], q=col("q"),
        q_nom=col("q_nom"),
    )
    m = fj.run_metrics(traj, dt, window, setpoints=experiment == "setpoints")
    return m.as_dict()


def metric_row(m: dict) -> dict[str, float]:
    """The Table IV row of metrics ``m`` (:func:`metrics_from_csv`): ``{"e_max [rad]": ...,
    "mu_e [rad]", "sigma_e [rad]", "rms PWM", "chatter [PWM/s]", "PWM > 5 Hz [%]"}`` (the last:
    the share of the PWM's power above ``fj.OSCILLATION_HZ``), for
    :func:`fpic_jax.format_table`."""
    return {
        "e_max [rad]": float(m["e_max"][0]),
        "mu_e [rad]": float(m["mu_e"][0]),
        "sigma_e [rad]": float(m["sigma_e"][0]),
        "rms PWM": float(m["rms_Q"][0]),
        "chatter [PWM/s]": float(m["chattering"][0]),
        f"PWM > {fj.OSCILLATION_HZ:g} Hz [%]": 100 * float(m["oscillation"][0]),
    }


def format_metrics(m: dict) -> str:
    """Metrics ``m`` (:func:`metrics_from_csv`) as text: the Table IV tracking row and, for a
    set-point run, the Table III row of each set-point (level [deg], t_s [s], overshoot [%],
    e_ss [rad])."""
    import numpy as np

    from fpic_jax import format_table

    w = m["window"]
    wtxt = "whole run" if w == [None, None] else f"{w[0]:g}:{w[1]:g} s"
    lines = [f"tracking metrics (Table IV) over {wtxt}, {m['samples']} samples"]
    lines.append(format_table({"shaft": {**metric_row(m), "max angle [rad]": m["angle_max"]}}))
    sp = m.get("setpoints")
    if sp is not None:
        rows = {
            f"set-point {k + 1}": {
                "level [deg]": float(np.degrees(sp["level"][k])),
                "t_s [s]": float(sp["t_s"][k]),
                "overshoot [%]": float(sp["overshoot_pct"][k]),
                "e_ss [rad]": float(sp["e_ss"][k]),
            }
            for k in range(len(sp["t_s"]))
        }
        lines += ["", "set-point metrics (Table III; 0.05 rad band)", format_table(rows)]
    return "\n".join(lines)


def format_excitation(d: dict) -> str:
    """A summary of an open-loop run's telemetry ``d`` (:func:`read_csv`), what identification
    gets from it: samples, duration [s], PWM rms and max, |q| max and the range of q [rad]."""
    import numpy as np

    from fpic_jax import format_table

    q, u = d["q"], d["pwm"]
    row = {"samples": len(q), "duration [s]": float(d["t"][-1] - d["t"][0]),
           "PWM rms": float(np.sqrt(np.mean(u**2))), "PWM max": float(np.max(np.abs(u))),
           "|q| max [rad]": float(np.max(np.abs(q))),
           "q range [rad]": float(np.max(q) - np.min(q))}
    return "open-loop excitation (for fpic identify)\n" + format_table({"shaft": row})


def plot_csv(path: str, out: str, title: str = "") -> None:
    """Plot a telemetry CSV to the image ``out``: q and q^N [rad], e [rad] and the PWM against
    t [s], three panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = read_csv(path)
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(d["t"], d["q_nom"], "k--", lw=1, label="q^N")
    ax[0].plot(d["t"], d["q"], lw=1, label="q (encoder)")
    ax[0].set_ylabel("q [rad]")
    ax[0].legend(loc="upper right")
    ax[1].plot(d["t"], d["e"], lw=1)
    ax[1].set_ylabel("e [rad]")
    ax[2].plot(d["t"], d["pwm"], lw=0.8)
    ax[2].set_ylabel("PWM")
    ax[2].set_xlabel("t [s]")
    if title:
        ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def apply_sets(client, values: dict[str, float]) -> None:
    """Stage, commit and read back ``values`` (``{name: table value}``, the rig's other entries
    as they are) on the rig of ``client``, not saved, as ``fpic rig set`` does: the whole set
    is cross-checked first (:func:`~.params_table.check_all`, with the rig's kernel)."""
    from .gains import export
    from .params_table import check_all

    target = {**client.get(), **values}
    check_all(client.schema, [target[p.name] for p in client.schema], client.get_kernel())
    export(client, target, save=False)
