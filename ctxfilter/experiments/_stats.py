"""Statistics shared by the reproductions: means with Student-t intervals, Wilson intervals
of proportions, and paired differences on shared test trials."""

from __future__ import annotations

import math

import numpy as np

from .. import _validate as V
from ..envs.foraging import summarize_performance
from ..errors import ValidationError

__all__ = ["summarize", "wilson_interval", "paired_difference"]


def summarize(perf) -> dict:
    r"""Mean, 95% CI (``mean ± t·s/√n``, Student t), standard deviation and count of performances.

    The same statistic as ``ctxfilter.envs.foraging.summarize_performance``, as a dict.

    Parameters
    ----------
    perf : array_like, shape (n,)
        Per-trial performances.

    Returns
    -------
    dict
        ``mean``, ``ci95`` (``[low, high]``), ``std`` (sample standard deviation) and
        ``n_trials``; with one value the interval is the value itself (and ``std`` 0),
        with none every statistic is NaN.

    Raises
    ------
    ValidationError
        If ``perf`` is not a finite 1-D sequence of numbers.

    Notes
    -----
    .. math:: \bar x \pm t_{0.975,\,n-1}\, s / \sqrt n

    Examples
    --------
    >>> from ctxfilter.experiments import summarize
    >>> s = summarize([0.5, 0.7, 0.6, 0.8])
    >>> round(s["mean"], 3), [round(v, 3) for v in s["ci95"]], s["n_trials"]
    (0.65, [0.445, 0.855], 4)
    """
    x = V.float_array(np.ravel(perf) if np.ndim(perf) == 0 else perf, "perf", "summarize", ndim=1)
    if x.size < 2:      # no trial: every statistic is undefined (NaN); one trial: the interval is the value
        mean = float(x.mean()) if x.size else float("nan")
        return {"mean": mean, "ci95": [mean, mean], "std": 0.0 if x.size else float("nan"), "n_trials": int(x.size)}
    s = summarize_performance(x, 0.95)
    return {"mean": s.mean, "ci95": [s.ci_low, s.ci_high], "std": s.std, "n_trials": s.n}


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> list:
    r"""95% Wilson score interval of a proportion ``successes / n``.

    Parameters
    ----------
    successes : int
        Number of successes, ``0 <= successes <= n``.
    n : int
        Number of trials.
    z : float, default 1.959963984540054
        The normal quantile (the default gives 95%).

    Returns
    -------
    list of float
        ``[low, high]``, clipped to ``[0, 1]``; NaN for ``n = 0``.

    Raises
    ------
    ValidationError
        If not ``0 <= successes <= n``.

    Notes
    -----
    With :math:`\hat p = \text{successes}/n`,

    .. math:: \frac{\hat p + z^2/2n}{1 + z^2/n} \pm
              \frac{z}{1 + z^2/n}\sqrt{\frac{\hat p(1-\hat p)}{n} + \frac{z^2}{4n^2}} .

    Examples
    --------
    >>> from ctxfilter.experiments import wilson_interval
    >>> [round(v, 4) for v in wilson_interval(8, 10)]
    [0.4902, 0.9433]
    """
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

    Parameters
    ----------
    a, b : array_like, shape (n,)
        Per-trial values of the two policies, trial ``i`` of each on the same seed.

    Returns
    -------
    dict
        ``mean`` and ``ci95`` (``[low, high]``) of ``a - b``.

    Raises
    ------
    ValidationError
        If the arrays are not 1-D of one length.

    See Also
    --------
    summarize : the interval used.

    Examples
    --------
    >>> from ctxfilter.experiments import paired_difference
    >>> d = paired_difference([0.6, 0.7, 0.8], [0.5, 0.6, 0.8])
    >>> round(d["mean"], 4)
    0.0667
    """
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValidationError(f"paired_difference needs two 1-D arrays of the same length (per-trial values on "
                              f"shared trials); got shapes {x.shape} and {y.shape}.")
    s = summarize(x - y)
    return {"mean": s["mean"], "ci95": s["ci95"]}
