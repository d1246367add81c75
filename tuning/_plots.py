"""Figures (matplotlib, Agg backend): sweep heatmaps / lines / facets, loss curves, responses."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str) -> None:
    """``fig`` as a PNG at ``path``, atomically (a temporary file, then a rename)."""
    from fpic_jax.files import atomic_open

    with atomic_open(path, "wb") as f:
        fig.savefig(f, dpi=110, format="png")


def _norm(values):
    from matplotlib.colors import LogNorm, Normalize

    v = values[np.isfinite(values)]
    if v.size and v.min() > 0 and v.max() / v.min() > 10:
        return LogNorm(v.min(), v.max())
    return Normalize(*(v.min(), v.max()) if v.size else (0, 1))


def _heat(ax, xa, ya, z, xname, yname, norm, title):
    """z (len(xa), len(ya)); failed (NaN) cells grey with a cross."""
    zt = np.ma.masked_invalid(z.T)
    cmap = _plt().get_cmap("viridis").copy()
    cmap.set_bad("0.8")
    im = ax.pcolormesh(xa, ya, zt, cmap=cmap, norm=norm, shading="nearest")
    bad = ~np.isfinite(z)
    if bad.any():
        X, Y = np.meshgrid(xa, ya, indexing="ij")
        ax.plot(X[bad], Y[bad], "x", color="red", ms=4, label="failed run")
        ax.legend(loc="upper right", fontsize=7)
    ok = np.isfinite(z)
    if ok.any():
        i, j = np.unravel_index(np.nanargmin(np.where(ok, z, np.nan)), z.shape)
        ax.plot(xa[i], ya[j], "*", color="white", ms=10, mec="k")
    ax.set_xlabel(xname)
    ax.set_ylabel(yname)
    ax.set_title(title, fontsize=9)
    return im


def plot_sweep(path: str, result, metric: str, reduce: str = "max") -> None:
    """Heatmap (2 grid axes), line (1 axis), facets over the 3rd axis (3 axes; further axes
    reduced by their minimum), or a scatter (random samples). Failed points: grey / red ×."""
    plt = _plt()
    z = result.reduced(metric, reduce)
    label = f"{reduce} over scenarios of {metric}"
    if result.axes is None:
        fig, ax = plt.subplots(figsize=(6, 4.5))
        x = result.points[:, 0]
        y = result.points[:, 1] if result.points.shape[1] > 1 else z
        ok = np.isfinite(z)
        sc = ax.scatter(x[ok], y[ok], c=z[ok], norm=_norm(z), cmap="viridis", s=14)
        ax.scatter(x[~ok], y[~ok], marker="x", color="red", s=14, label="failed run")
        ax.set_xlabel(result.names[0])
        ax.set_ylabel(result.names[1] if result.points.shape[1] > 1 else metric)
        fig.colorbar(sc, ax=ax, label=label)
        ax.legend(fontsize=7)
    else:
        shape = tuple(len(a) for a in result.axes)
        Z = z.reshape(shape)
        if len(shape) == 1:
            fig, ax = plt.subplots(figsize=(6, 4))
            ax.plot(result.axes[0], Z, "o-")
            bad = ~np.isfinite(Z)
            ymin = np.nanmin(Z) if np.isfinite(Z).any() else 0
            ax.plot(result.axes[0][bad], np.full(bad.sum(), ymin), "x", color="red",
                    label="failed run")
            ax.set_xlabel(result.names[0])
            ax.set_ylabel(label)
            if bad.any():
                ax.legend(fontsize=7)
        else:
            if len(shape) > 3:
                Z = np.nanmin(Z.reshape(shape[:3] + (-1,)), axis=-1)
            norm = _norm(Z)
            facets = 1 if len(shape) == 2 else shape[2]
            cols = min(facets, 4)
            rows = int(np.ceil(facets / cols))
            fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.6 * rows), squeeze=False,
                                    constrained_layout=True)
            im = None
            for f in range(rows * cols):
                ax = axs.flat[f]
                if f >= facets:
                    ax.axis("off")
                    continue
                zf = Z if len(shape) == 2 else Z[:, :, f]
                title = label if len(shape) == 2 else f"{result.names[2]} = {result.axes[2][f]:g}"
                im = _heat(ax, result.axes[0], result.axes[1], zf, result.names[0],
                           result.names[1], norm, title)
            fig.colorbar(im, ax=axs, label=label)
    _save(fig, path)
    plt.close(fig)


def plot_loss_curves(path: str, histories: Mapping[str, Mapping[str, Sequence[float]]]) -> None:
    """Best loss vs wall time and vs step, one line per method (``{method: history}``)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    for name, h in histories.items():
        t = np.asarray(h["time"])
        best = np.asarray(h["best_loss"], float)
        (line,) = a1.plot(t, best, label=name)
        steps = np.arange(1, len(best) + 1)
        a2.plot(steps, best, color=line.get_color(), label=name)
        if "loss" in h:  # the loss at each step (the best of each population for black boxes)
            a2.plot(steps, np.asarray(h["loss"], float), color=line.get_color(), alpha=0.25)
    a1.set_xlabel("wall time after compilation [s]")
    a2.set_xlabel("step / population")
    for a in (a1, a2):
        a.set_ylabel("objective (best so far)")
        a.set_yscale("log")
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_responses(path: str, runs: Mapping[str, Mapping[str, tuple]], title: str = "") -> None:
    """Before/after error (trajectory) or position (set-points) per scenario.

    ``runs = {panel: {curve label: (t (N,), y (N,))}}``, one subplot per panel.
    """
    plt = _plt()
    n = len(runs)
    fig, axs = plt.subplots(n, 1, figsize=(9, 2.6 * n), squeeze=False)
    for ax, (panel, curves) in zip(axs[:, 0], runs.items(), strict=True):
        for lab, (t, y) in curves.items():
            ax.plot(t, y, lw=0.8, label=lab)
        ax.set_title(panel, fontsize=9)
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
