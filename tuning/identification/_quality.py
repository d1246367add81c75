"""Whether a fit explains its data: the problems of a fit, said before any standard error.

A fit's standard errors (Gauss–Newton, scaled by the residual variance) describe the estimates
only when the fit converged and the model explains the logs, i.e. the residuals are about the
measurement noise. :func:`fit_problems` lists what fails of the two, in plain sentences that
:func:`tuning.identify` puts first in its statements and ``fpic identify`` prints first (and
exits 1 on, unless ``--accept-poor-fit``).
"""

from __future__ import annotations

#: Residual standard deviation, in units of the stated noise σ, above which a fit does not
#: explain its data (a right model leaves ≈ 1: the encoder's quantisation or the given noise).
MAX_RESIDUAL_RATIO = 5.0


def fit_problems(*, residual_std: float, converged: bool, steps: int, sigmas,
                 free_run_nrmse) -> list[str]:
    """The problems of a fit, most important first, and what they mean (``[]``: none).

    Args:
        residual_std: the residuals' standard deviation in units of the noise σ.
        converged: whether the last fit met its stopping rule (not the step budget).
        steps: Levenberg–Marquardt steps taken (all fits).
        sigmas: the noise σ [rad] of each log.
        free_run_nrmse: each log's free-run NRMSE of the position (context only).
    """
    out = []
    if not residual_std <= MAX_RESIDUAL_RATIO:  # NaN too
        noise = ", ".join(f"{s:.3g}" for s in sorted(set(float(x) for x in sigmas)))
        free = ", ".join(f"{x:.3g}" for x in free_run_nrmse)
        out.append(f"POOR FIT: the residuals are {residual_std:.3g}× the noise σ = {noise} rad "
                   f"(more than {MAX_RESIDUAL_RATIO:g}×; free-run NRMSE {free}): the model does "
                   "not explain these logs (a wrong plant or load, wrong held values, or logs "
                   "with other units or a fault)")
    if not converged:
        out.append(f"NOT CONVERGED: the fit stopped at its step budget ({steps} Levenberg–"
                   "Marquardt steps) before its stopping rule: the estimates are not a minimum "
                   "(raise max_steps / --max-steps, or start closer)")
    if out:
        out.append("the standard errors assume a converged fit of a model that explains the "
                   "data: here they are not the parameters' errors")
    return out


def problem_summary(fit: dict) -> str:
    """One line of a fit's problems (``Identification.fit``), e.g. ``residuals 103× the noise
    σ, not converged in 60 steps``; ``""`` when it has none."""
    out = []
    if not fit["residual_std"] <= MAX_RESIDUAL_RATIO:
        out.append(f"residuals {fit['residual_std']:.3g}× the noise σ")
    if not fit["converged"]:
        out.append(f"not converged in {fit['steps']} steps")
    return ", ".join(out)
