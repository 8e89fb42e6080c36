"""Statistics shared by the reproductions: means with Student-t intervals, Wilson intervals
of proportions, and paired differences on shared test trials."""

from __future__ import annotations

import math

import numpy as np

from ..envs.foraging import summarize_performance
from ..errors import ValidationError

__all__ = ["summarize", "wilson_interval", "paired_difference"]


def summarize(perf) -> dict:
    """Mean, 95% CI (``mean ± t·s/√n``, Student t), standard deviation and count of performances.

    The same statistic as :func:`ctxfilter.envs.foraging.summarize_performance`, as a dict.
    """
    x = np.asarray(perf, dtype=float)
    if x.size < 2:
        mean = float(x.mean()) if x.size else float("nan")
        return {"mean": mean, "ci95": [mean, mean], "std": 0.0, "n_trials": int(x.size)}
    s = summarize_performance(x, 0.95)
    return {"mean": s.mean, "ci95": [s.ci_low, s.ci_high], "std": s.std, "n_trials": s.n}


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> list:
    """95% Wilson score interval of a proportion ``successes / n``."""
    if isinstance(n, bool) or isinstance(successes, bool) or not 0 <= successes <= n:
        raise ValidationError(f"wilson_interval needs 0 <= successes <= n; got successes={successes!r}, n={n!r}.")
    if n == 0:
        return [float("nan"), float("nan")]
    p = successes / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [max(0.0, mid - half), min(1.0, mid + half)]


def paired_difference(a, b) -> dict:
    """Mean and 95% Student-t interval of the per-trial difference ``a - b`` on shared trials.

    ``a`` and ``b`` are per-trial values of two policies on the *same* test trials (same
    reset seeds), so the interval answers "is ``a`` better than ``b``" without the
    trial-to-trial spread that two separate intervals carry.
    """
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValidationError(f"paired_difference needs two 1-D arrays of the same length (per-trial values on "
                              f"shared trials); got shapes {x.shape} and {y.shape}.")
    s = summarize(x - y)
    return {"mean": s["mean"], "ci95": s["ci95"]}
