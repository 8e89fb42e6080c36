r"""Model derivation (SPEC §1, step 2): one model per trial, then redundant models merged.

Continuous trials
-----------------
:func:`fit_model` fits ``y_{t+1} = A y_t + b + w`` to one trial's transitions by least
squares — the maximum-likelihood ``A, b`` under Gaussian noise — and takes

* the noise covariance ``Σ = RᵀR / N`` (the ML estimate from the ``N`` residuals ``R``),
* the noise bound: a :class:`~ctxfilter.TruncatedGaussian` whose Mahalanobis radius is
  ``radius_margin`` (default 1.5) times the largest Mahalanobis residual of the trial —
  the trial's own transitions are inside by construction and new ones of the same mode
  are unlikely to fall outside (with few transitions the largest residual
  under-estimates the true bound: that is what the margin is for) — or, with
  ``noise="box"``, a :class:`~ctxfilter.BoxTruncatedGaussian` with per-coordinate
  half-widths ``radius_margin × max |residual|``;
* the domain: the convex hull of the trial's points (``domain="hull"``) or their bounding
  box (``"box"``), pushed out by ``inflate`` × the diagonal of the points' bounding box
  (default 0.05).

Missing observations (NaN) are skipped: the transition from the last observation seen
to the next one counts as one step, exactly as the filter scores it, so a trial with
gaps never rules out its own model.

Segmented trials (``max_segments > 1``)
---------------------------------------
One noise bound per trial assumes one noise scale per trial.  When the noise scales
with the size of the step (a controller whose steps shrink as it converges, with
multiplicative actuation noise), the largest residual comes from the first, large steps
and sets the bound for the whole domain, down to the attractor.  With
``max_segments=S`` each continuous trial is first cut into at most ``S`` consecutive
segments of transitions (:func:`segment_trial`): the cut is the change point of largest
Gaussian likelihood ratio for separate ``(A, b, Σ)`` on both sides,

.. math:: Λ(τ) = n \log|Σ̂| - n_1 \log|Σ̂_1| - n_2 \log|Σ̂_2|

(``Σ̂`` the ML residual covariance plus the ``min_std`` floor), accepted when ``Λ``
exceeds the χ² quantile ``1 − split_alpha`` with ``k d + d(d+1)/2`` degrees of freedom
(``k = d + 1``); the cut is applied recursively to the segment with the largest
accepted ``Λ``.  Every segment keeps at least ``2d + 1`` transitions and a full-rank
design.  Each segment is then one *unit* of the bank — its own least-squares fit, its
own noise bound (from its own residuals only) and its own domain (the hull of its own
points): a large early step bounds the model of the transient, never the model of the
convergence.  Units merge like trials; a model's ``sources`` are the trials its units
came from and its prior the number of its units.  ``max_segments=1`` (the default) is the
one-model-per-trial fit above, kept unchanged for comparison.

Step-scaled noise (``noise_scale="step"``)
------------------------------------------
The other remedy for a noise scale that changes within a trial: one model whose noise
bound grows with its predicted step, ``w = s u`` with ``s = 1 + κ ‖(A − I) y + b‖``
(:class:`~ctxfilter.LinearPhaseModel`'s ``step_scale``).  ``A, b`` are the least-squares
fit as above (unweighted: the noise model changes, the mean does not); ``κ`` maximises
the Gaussian log-likelihood of the residuals under the scaled model,

.. math:: \ell(κ) = -d \sum_t \log s_t - \tfrac N2 \log|Σ_κ|
          - \tfrac12 \sum_t u_tᵀ Σ_κ^{-1} u_t, \qquad u_t = r_t / s_t, \quad
          Σ_κ = \tfrac1N \textstyle\sum_t u_t u_tᵀ + σ_{\min}^2 I,

over ``κ ∈ {0} ∪ {10^{-3} … 10^{5}} / max ‖g_t‖`` (81 log-spaced values, then a
golden-section refinement between the best one's neighbours; ``g_t`` the predicted
steps; ``κ = 0`` when no value beats it), and the bound is then found as
above from the *scaled* residuals ``u_t`` (``radius_margin ×`` their largest
Mahalanobis radius, or per coordinate).  The equivalence test of a merge then runs on
the rows of both groups divided by the scale ``s_t`` of the pooled fit's ``κ`` (weighted
least squares; under the hypothesis of one model the divided residuals share one
variance), so merging and the noise model agree.  ``noise_scale="constant"`` (the
default) is the additive noise above, bit for bit.

Robust (trimmed) noise bounds (``bound="quantile"``)
----------------------------------------------------
The third remedy: one model per trial (or segment) as before, but a bound that no single
step sets.  With ``bound="quantile"`` and ``bound_quantile=q`` (``0 < q <= 1``) the fit
is *trimmed least squares* by concentration steps (Rousseeuw & Van Driessen's C-steps):
starting from the least-squares ``θ`` and ``Σ`` of all ``N`` transitions, repeat (at
most ``TRIM_STEPS`` times, until the inliers no longer change):

1. ``ρ_t = \sqrt{r_tᵀ Σ^{-1} r_t}`` for every transition (``r_t = y_{t+1} − θᵀ[y_t, 1]``);
2. the *inliers* ``I = {t : ρ_t <= Q_q(ρ)}`` (``Q_q`` the ``q``-quantile,
   :func:`numpy.quantile` with ``method=quantile_method``: ``"linear"``, the default,
   interpolates between the order statistics ``ρ_(j)`` and ``ρ_(j+1)``,
   ``j = ⌊q (N − 1)⌋`` counted from 0; ``"lower"`` is ``ρ_(j)`` itself — the same inliers,
   the ``j + 1`` smallest radii, either way);
3. ``θ`` the least squares on ``I`` (kept when ``I``'s design is rank-deficient or has
   fewer than ``k + d`` rows), ``Σ = R_Iᵀ R_I / |I| + σ_{\min}^2 I_d``.

The bound is then ``radius_margin × Q_q(ρ)`` (radii under the final ``θ, Σ``, over all
transitions; with ``noise="box"``, per coordinate ``radius_margin × Q_q(|r_{tj}|)``).
With ``quantile_method="lower"`` the bound is ``radius_margin ×`` an order statistic
of the radii, never (for ``q < 1``) the largest one: with the linear rule and few
transitions the largest radius enters the interpolation whenever ``q (N − 1) > N − 2``
(e.g. ``q = 0.9``, ``N ≤ 10``), so one big step still widens a short trial's bound
(docs/grasp.md §10.1); the lower rule closes that.
With ``noise="ellipsoid"`` about ``(1 − q) N`` of the model's own transitions lie outside
its bound — the trial's largest steps; with ``noise="box"`` the quantile is per coordinate
and a transition is outside when any coordinate is, so more do: up to ``d (1 − q) N``
(about ``(1 − q^d) N`` when the coordinates' residuals are independent; at d = 3,
q = 0.9, 27 % rather than 10 %); the filter meets them as outliers (``on_empty="skip"`` skips an
observation that would empty the set; an observation that only *some* models reject
removes those models — see docs/grasp.md §10 for what that means for the context set).
The domain is the hull (or box) of all the points, unchanged.  The merge test then runs
on each group's inlier rows (of the group's own trimmed fit): one trimmed model for both
groups is what is tested, so one huge step neither blocks a merge (it no longer inflates
the variance test) nor lets unrelated groups through (the Chow test keeps its power).  On
the trimmed rows the F-tests are approximate (trimming shrinks the residual variance of
both sides alike).  ``q = 1`` gives the present fit (every transition an inlier);
``bound="max"`` (the default) is the present fit bit for bit.  Not combined with
``noise_scale="step"`` or ``obs_noise``.

Attractor-respecting merges (``fixed_point_tol``)
-------------------------------------------------
The equivalence test compares coefficients and residual variances; two transients that
head for different attractors can pass it.  With ``fixed_point_tol=δ`` two groups of a
continuous bank merge only when, in addition, their fixed points ``y* = (I − A)⁻¹ b``
(of each group's own least-squares fit) agree: both exist and ``‖y*_a − y*_b‖ ≤ δ``
(Euclidean, in phase-space units), or neither exists.  A group has no fixed point when
``I − A`` is singular (smallest singular value ``<= 1e-9``).  A group with a fixed point
never merges with one without (:func:`fixed_point`, :func:`fixed_points_agree`).

Symbol trials
-------------
The ML Markov chain: ``P[i, j] = n_ij / n_i`` from the transition counts; the domain is
the set of symbols visited.  A symbol visited only as the last observation has no
observed way out: its row stays zero (a *terminal* symbol).  ``smoothing=α`` adds ``α``
to the observed (non-zero) counts only: it reweights, it never gives probability to a
transition the trial did not show.

Merging (:func:`fit_bank`)
--------------------------
Two groups of transitions (of one policy) are *equivalent* when a statistical test
does not reject that one model produced both, at level ``alpha`` (default 1e-3):

* continuous: for each output coordinate, the Chow F-test of equal regression
  coefficients (pooled vs separate least squares) and a two-sided F-test of equal
  residual variances; the ``2d`` p-values are combined by Bonferroni;
* symbols: the chi-square test of homogeneity of the transition counts, summed over the
  source symbols both groups left (Anderson & Goodman 1957).  Groups that share no
  source symbol give no evidence against each other and merge.

Trials are visited in a canonical order (by policy, longest first — long trials give
the most reliable fits to seed the groups — then by a hash of their observations), so the
result does not depend on the order the trials are given in.
Pass 1 assigns each trial to the most compatible existing group (largest p-value above
``alpha``) or opens a new group; pass 2 repeatedly merges the most compatible pair of
groups while the test allows.  Each group is then refitted on all of its transitions
(the ML fit of all its trials together), its prior is the number of its trials, and
``ModelBank.sources`` records which trials (indices into the input) it came from.
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, overload

import numpy as np
from numpy.typing import ArrayLike

from . import _validate as V
from .bank import ModelBank
from .dwell import check_buckets, dwell_encode
from .domains import Box, Polytope
from .effective import check_obs_noise, effective_bank, effective_model, enlarge_domain
from .errors import OutlierWarning, ParameterTypeError, ValidationError
from .filter import ContextFilter
from .models import LinearPhaseModel, MarkovModel
from .noise import BoxTruncatedGaussian, Noise, TruncatedGaussian
from .trials import Trial, TrialSet

__all__ = ["DegenerateTrialError", "fit_model", "fit_bank", "equivalence_pvalue", "segment_trial", "fixed_point",
           "fixed_points_agree", "FitReport", "holdout_coverage", "purity", "deflate_for_obs_noise",
           "jackknife_inflate", "fit_step_scale", "trimmed_fit"]


class DegenerateTrialError(ValidationError):
    """A trial cannot be fitted: too short, constant, or rank-deficient.

    A :class:`ValidationError`; :func:`fit_bank` raises it, or skips such trials with
    ``on_degenerate="skip"``.
    """


# ----------------------------------------------------------------------------- data of a trial

def _unused() -> np.ndarray:
    """The value of the arrays of the other kind of data (never read)."""
    return np.zeros((0, 0))


@dataclass
class _Data:
    """The fit-relevant data of one or more trials of one policy.

    Continuous data set ``X``, ``Y`` and ``points``, symbol data ``counts``, ``visited``,
    ``alphabet`` and ``n_symbols``; the arrays of the other kind stay empty.
    """

    policy: int
    kind: str                                             # "linear" | "markov"
    X: np.ndarray = field(default_factory=_unused)        # (N, d+1) design [y_t, 1]
    Y: np.ndarray = field(default_factory=_unused)        # (N, d) targets y_{t+1}
    points: np.ndarray = field(default_factory=_unused)   # (M, d) every observed point
    counts: np.ndarray = field(default_factory=_unused)   # (U, U) transition counts over the symbols of ``alphabet``
    visited: np.ndarray = field(default_factory=_unused)  # (U,) bool
    alphabet: np.ndarray | None = None  # symbol trials: the symbols seen (sorted); None: 0 … S-1 all seen
    n_symbols: int | None = None        # symbol trials: the alphabet size S

    def join(self, other: _Data) -> _Data:
        if self.kind == "linear":
            return _Data(self.policy, "linear", np.vstack([self.X, other.X]), np.vstack([self.Y, other.Y]),
                         np.vstack([self.points, other.points]))
        return _Data(self.policy, "markov", counts=self.counts + other.counts, visited=self.visited | other.visited,
                     alphabet=self.alphabet, n_symbols=self.n_symbols)


def _seen_symbols(trials, dwell: int | None = None) -> np.ndarray:
    """The sorted symbols the symbol trials visit (their observed, non-missing values); with
    ``dwell=B`` the composite (symbol, dwell bucket) symbols of :mod:`ctxfilter.dwell`."""
    seen = [t.observations[~np.isnan(t.observations)] if t.observations.dtype.kind == "f"
            else t.observations for t in trials]
    if dwell is not None:
        seen = [dwell_encode(x.astype(np.int64), dwell) if x.size else x for x in seen]
    seen = [np.unique(x) for x in seen]
    return np.unique(np.concatenate(seen)).astype(np.int64) if seen else np.zeros(0, dtype=np.int64)


OUTLIER_SPREADS = 1e6


def _warn_outliers(trial: Trial, where: str) -> None:
    """Warn (OutlierWarning) when a point of a continuous trial lies more than
    ``OUTLIER_SPREADS`` spreads from the trial's median, the spread being the standard
    deviation of the rest of the trial (all coordinates pooled, the farthest 1% of the
    points left out): such a point decides the least-squares fit on its own.  A trial
    that grows steadily over orders of magnitude has no such gap and gives no warning."""
    obs = trial.observations
    if obs.ndim != 2:
        return
    seen = obs[~np.isnan(obs).any(axis=1)]
    if seen.shape[0] < 3:
        return
    dev = np.abs(seen - np.median(seen, axis=0))
    far = np.max(dev, axis=1)
    m = max(1, seen.shape[0] // 100)
    top = np.argsort(far)[-m:]
    rest = np.delete(dev, top, axis=0)
    with np.errstate(over="ignore", invalid="ignore"):
        spread = float(np.std(rest))
    if not np.isfinite(spread) and rest.size:       # observations near 1e154 or more: squares overflow
        top_dev = float(rest.max())
        spread = float(np.std(rest / top_dev)) * top_dev
    if not spread > 0:
        return                          # (nearly) constant apart from a few points: nothing to compare with
    for t in top[::-1]:
        if far[t] > OUTLIER_SPREADS * spread:
            j = int(np.argmax(dev[t]))
            warnings.warn(f"{where}: observation {int(t)} has coordinate {j} = {seen[t, j]:.6g}, "
                          f"{far[t] / spread:.2g} times the spread of the other points ({spread:.3g}) from the "
                          "trial's median; the least-squares fit is dominated by that one point. Drop it or mark "
                          "it missing (NaN) if it is a glitch.", OutlierWarning, stacklevel=3)
            return


def _trial_data(trial: Trial, n_symbols: int | None, alphabet: np.ndarray | None = None,
                dwell: int | None = None) -> _Data:
    """The fit data of one trial; symbol trials are counted over ``alphabet`` (the symbols
    seen in all trials fitted together) when it is not the whole alphabet, so a stray
    large symbol costs one row, never a dense ``S × S`` table."""
    obs = trial.observations
    if dwell is not None and obs.ndim == 2:
        raise ValidationError("The 'dwell' option applies to symbol trials only; got a continuous trial.")
    # missing observations are skipped and the transition bridges the gap, exactly as the
    # filter scores it (one model step from the last observation seen)
    if obs.ndim == 2:
        ok = ~np.isnan(obs).any(axis=1)
        seen = obs[ok]
        Y0, Y1 = seen[:-1], seen[1:]
        X = np.hstack([Y0, np.ones((Y0.shape[0], 1))])
        return _Data(trial.policy, "linear", X, Y1, seen)
    if np.issubdtype(obs.dtype, np.floating):
        ok = ~np.isnan(obs)
        if np.any(obs[ok] != np.round(obs[ok])):
            raise ValidationError("A symbol trial must hold integer symbols (NaN for missing).")
    else:
        ok = np.ones(obs.shape[0], dtype=bool)
    if not ok.any():
        raise DegenerateTrialError("A symbol trial has no observed symbol (all missing).")
    seen = obs[ok]
    if np.any(seen < 0) or (n_symbols is not None and np.any(seen >= n_symbols)):
        bad = seen[(seen < 0) | (seen >= (n_symbols if n_symbols is not None else np.inf))]
        raise ValidationError(f"The 'n_symbols' parameter (alphabet size) is {n_symbols}: every symbol must be in "
                              f"[0, {n_symbols}); a symbol trial holds {V.fmt(bad[:5])}.")
    sym = seen.astype(np.int64)
    S = n_symbols if n_symbols is not None else int(sym.max()) + 1
    if dwell is not None:
        # exact encoding (symbol, dwell bucket) -> symbol * B + bucket; the chain is fitted on it unchanged
        # (``alphabet`` then holds composite symbols)
        sym = dwell_encode(sym, dwell)
        S = S * dwell
    if alphabet is not None and alphabet.size == S:
        alphabet = None                 # every symbol seen: the plain full-alphabet count table
    if alphabet is not None:
        sym = np.searchsorted(alphabet, sym)
        U = alphabet.size
    else:
        U = S
    counts = np.zeros((U, U))
    np.add.at(counts, (sym[:-1], sym[1:]), 1.0)
    visited = np.zeros(U, dtype=bool)
    visited[sym] = True
    return _Data(trial.policy, "markov", counts=counts, visited=visited, alphabet=alphabet, n_symbols=S)


# ----------------------------------------------------------------------------- fitting

def _noise_free(eig, Y) -> bool:
    """Residual covariance eigenvalues ``eig`` at rounding level, or confined to a subspace.

    Relative to the largest eigenvalue and to the data's own scale (capped at 1, as before for data of
    magnitude >= 1): a trial in micrometres is not noise-free because its residuals are 1e-8."""
    scale2 = min(1.0, float(np.max(np.abs(Y)))) ** 2 if Y.size else 0.0
    return not eig.min() > 1e-14 * max(scale2, eig.max())


_COLUMN_SPREAD = 1e6      # design columns this far apart in size are scaled before the least squares


def _lstsq(X, Y):
    # Data far from unit scale (1e-12, 1e20) puts the constant column far from the others: lstsq loses
    # accuracy (1e-3 at 1e-12) or drops the column below rcond ('do not span').  Such designs are solved with
    # unit-size columns; the others as before (and so with the same bits).
    c = np.max(np.abs(X), axis=0)
    if np.all(c > 0) and np.all(np.isfinite(c)) and c.max() > _COLUMN_SPREAD * c.min():
        theta, _, rank, _ = np.linalg.lstsq(X / c, Y, rcond=None)
        return theta / c[:, None], rank
    theta, _, rank, _ = np.linalg.lstsq(X, Y, rcond=None)
    return theta, rank


NOISE_SCALES = ("constant", "step")


def _step_lengths(X: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """``‖(A − I) y_t + b‖`` at the design rows ``X = [y_t, 1]`` of the fit ``theta``."""
    d = theta.shape[1]
    g = X @ theta - X[:, :d]
    return np.sqrt(np.sum(g * g, axis=1))


def _scaled_loglik(R: np.ndarray, s: np.ndarray, min_std: float) -> float:
    """Gaussian log-likelihood (up to a constant) of residuals ``R`` under ``w = s u``, ``Σ`` the ML one of ``u``."""
    N, d = R.shape
    U = R / s[:, None]
    cov = U.T @ U / N + np.eye(d) * min_std ** 2
    sign, logdet = np.linalg.slogdet(cov)
    if not sign > 0 or not np.isfinite(logdet):
        return -np.inf
    quad = float(np.sum(U * np.linalg.solve(cov, U.T).T))
    return float(-d * np.sum(np.log(s)) - 0.5 * N * logdet - 0.5 * quad)


def fit_step_scale(residuals: ArrayLike, step_lengths: ArrayLike, *, min_std: float = 0.0) -> float:
    r"""The step-scale slope ``κ`` of the largest Gaussian likelihood (see the module notes).

    Parameters
    ----------
    residuals : array_like, shape (N, d)
        The residuals ``r_t = y_{t+1} − A y_t − b`` of a fit.
    step_lengths : array_like, shape (N,)
        The lengths ``‖(A − I) y_t + b‖`` of its predicted steps.
    min_std : float, default 0.0
        Noise floor added to the covariance of the scaled residuals.

    Returns
    -------
    float
        ``κ >= 0`` maximising :math:`\ell(κ)` over the grid ``{0} ∪ 10^{[-3, 5]} / max ‖g_t‖``
        (81 log-spaced values), refined by golden-section search between the best
        value's neighbours; 0 when every step length is 0 or no value beats ``κ = 0``.

    Raises
    ------
    ValidationError
        If the shapes disagree, an entry is not finite or a step length is negative.

    Notes
    -----
    With :math:`s_t = 1 + κ \lVert g_t \rVert`, :math:`u_t = r_t / s_t` and
    :math:`Σ_κ = \frac1N \sum_t u_t u_tᵀ + σ_{\min}^2 I`,

    .. math:: \ell(κ) = -d \sum_t \log s_t - \frac N2 \log\lvert Σ_κ \rvert
              - \frac12 \sum_t u_tᵀ Σ_κ^{-1} u_t .

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter.fitting import fit_step_scale
    >>> rng = np.random.default_rng(0)
    >>> ell = rng.uniform(0.0, 10.0, 2000)
    >>> r = (1.0 + 2.0 * ell)[:, None] * rng.normal(0.0, 0.01, (2000, 2))
    >>> 1.6 < fit_step_scale(r, ell) < 2.5
    True
    """
    owner = "fit_step_scale"
    R = V.float_array(residuals, "residuals", owner, ndim=2)
    ell = V.float_array(step_lengths, "step_lengths", owner, shape=(R.shape[0],), scalar_ok=True)
    if np.any(ell < 0):
        raise ValidationError(f"The 'step_lengths' parameter of {owner} must be non-negative; got minimum {ell.min()!r}.")
    min_std = _length_option(min_std, "min_std", owner)           # (review 12 #11)
    # the likelihood squares the residuals and divides by the largest step: both must stay normal floats
    # (inside fit_model / fit_bank the noise range checks keep them so)
    big = float(np.max(np.abs(R))) if R.size else 0.0
    if big > 1e150 or (0.0 < big < 1e-150):
        raise ValidationError(f"The 'residuals' parameter of {owner} must have entries of size in [1e-150, 1e150] "
                              f"(or be zero); got a largest entry of {big:.3g}.")
    top = float(np.max(ell)) if ell.size else 0.0
    if top > 1e150 or (0.0 < top < 1e-150):
        raise ValidationError(f"The 'step_lengths' parameter of {owner} must have its largest entry in [1e-150, "
                              f"1e150] (or be all zero); got {top:.3g}.")
    return _fit_step_scale(R, ell, min_std)


def _length_option(value, name: str, owner: str) -> float:
    """A non-negative length option (``min_std``, ``inflate``) of at most 1e150: its square (a variance, a
    domain's corner) must stay a finite float."""
    v = V.positive_float(value, name, owner, allow_zero=True)
    if v > 1e150:
        raise ValidationError(f"The {name!r} parameter of {owner} must be at most 1e150; got {value!r}.")
    return v


_KAPPA_GRID = np.logspace(-3.0, 5.0, 81)      # κ · max ‖g_t‖: the largest step's scale 1.001 … 10⁵


def _fit_step_scale(R: np.ndarray, ell: np.ndarray, min_std: float) -> float:
    top = float(np.max(ell)) if ell.size else 0.0
    if not top > 0.0:
        return 0.0
    grid = _KAPPA_GRID / top
    lls = np.array([_scaled_loglik(R, 1.0 + kap * ell, min_std) for kap in grid])
    base = _scaled_loglik(R, np.ones(R.shape[0]), min_std)
    i = int(np.argmax(lls))
    if not lls[i] > base:
        return 0.0
    # refine between the grid neighbours (golden-section search in log κ; the grid step is a factor 1.26)
    lo = np.log(grid[max(i - 1, 0)])
    hi = np.log(grid[min(i + 1, grid.size - 1)])
    g = (np.sqrt(5.0) - 1.0) / 2.0

    def f(x):
        return _scaled_loglik(R, 1.0 + np.exp(x) * ell, min_std)

    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = f(a), f(b)
    for _ in range(20):
        if fa > fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = f(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = f(b)
    cands = [(lls[i], float(grid[i])), (fa, float(np.exp(a))), (fb, float(np.exp(b)))]
    return max(cands)[1]


BOUNDS = ("max", "quantile")
#: ``bound="quantile"``: how the ``q``-quantile of the radii is read (:func:`numpy.quantile`'s ``method``).
QUANTILE_METHODS = ("linear", "lower")
QuantileMethod = Literal["linear", "lower"]
TRIM_STEPS = 10       # concentration steps of the trimmed fit (bound="quantile") at most


def _cholesky(cov: np.ndarray) -> np.ndarray | None:
    """The Cholesky factor of ``cov``, or None when it has none (not finite, or not positive definite in
    floating point — which ``eigvalsh`` reporting a tiny positive eigenvalue does not rule out; review 13 #3)."""
    if not np.isfinite(cov).all():
        return None
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return None


def _radii(R: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Mahalanobis radii of the rows of ``R`` under the covariance ``L Lᵀ``."""
    Z = np.linalg.solve(L, R.T)
    return np.sqrt(np.sum(Z * Z, axis=0))


def _cov_of(R: np.ndarray, min_std: float) -> np.ndarray:
    d = R.shape[1]
    with np.errstate(over="ignore", invalid="ignore"):
        cov = R.T @ R / R.shape[0]
    if min_std > 0:
        cov = cov + np.eye(d) * min_std ** 2
    return 0.5 * (cov + cov.T)


def _trimmed(X: np.ndarray, Y: np.ndarray, theta: np.ndarray, q: float, min_std: float,
             method: QuantileMethod = "linear"):
    """Concentration steps of the trimmed fit (module notes); returns ``(theta, cov, inliers)``.

    ``theta`` and ``cov`` are the fit on ``inliers`` (when the steps did not converge within
    ``TRIM_STEPS``, the last set fitted — not the next one, review 13 #5).  ``cov`` is None
    when a covariance has no Cholesky factor (the caller reports it)."""
    k = X.shape[1]
    d = k - 1
    inl = np.ones(X.shape[0], dtype=bool)
    R = Y - X @ theta
    cov = _cov_of(R, min_std)
    for step in range(TRIM_STEPS):
        L = _cholesky(cov)
        if L is None:
            return theta, None, inl
        rho = _radii(R, L)
        new = rho <= np.quantile(rho, q, method=method)
        if step > 0 and np.array_equal(new, inl):
            return theta, cov, inl          # converged: the set the fit was made on, reproduced by it
        inl = new
        if inl.sum() >= k + d:
            t_i, rank = _lstsq(X[inl], Y[inl])
            if rank == k:
                theta = t_i
        R = Y - X @ theta
        cov = _cov_of(R[inl], min_std)
    return theta, (cov if _cholesky(cov) is not None else None), inl


def trimmed_fit(Y0: ArrayLike, Y1: ArrayLike, q: float, *, min_std: float = 0.0,
                method: QuantileMethod = "linear") -> tuple:
    r"""The trimmed least-squares fit of ``y_{t+1} = A y_t + b + w`` behind ``bound="quantile"``.

    Parameters
    ----------
    Y0, Y1 : array_like, shape (N, d)
        The transitions' start and end points.
    q : float
        The quantile of the Mahalanobis radii that splits inliers from outliers, in ``(0, 1]``.
    min_std : float, default 0.0
        Noise floor added to the inliers' residual covariance.
    method : {"linear", "lower"}, default "linear"
        How the ``q``-quantile is read (:func:`numpy.quantile`'s ``method``): ``"lower"``
        gives the order statistic ``ρ_(⌊q (N − 1)⌋)`` as the radius (the same inliers).

    Returns
    -------
    A : numpy.ndarray, shape (d, d)
    b : numpy.ndarray, shape (d,)
    cov : numpy.ndarray, shape (d, d)
        The inliers' residual covariance plus ``min_std² I``.
    inliers : numpy.ndarray of bool, shape (N,)
        The transitions ``(A, b, cov)`` were fitted on: once the concentration steps have
        converged, exactly those whose radius under ``(A, b, cov)`` is at most the
        ``q``-quantile.  (Steps that have not converged within ``TRIM_STEPS`` — rare, with
        heavy outliers — leave the last set fitted, which may differ from that one.)
    radius : float
        The ``q``-quantile of the radii (the bound before the margin).

    Raises
    ------
    ValidationError
        If the shapes disagree, an entry is not finite, ``q`` is not in ``(0, 1]``, the
        design is rank-deficient or the covariance is not positive definite.

    Notes
    -----
    Concentration steps from the least-squares fit of all transitions (see the module
    notes): :math:`ρ_t = \sqrt{r_tᵀ Σ^{-1} r_t}`, :math:`I = \{t : ρ_t \le Q_q(ρ)\}`,
    :math:`θ` the least squares on :math:`I`, :math:`Σ = R_Iᵀ R_I / |I| + σ_{\min}^2 I`,
    until :math:`I` is stable (at most ``TRIM_STEPS`` times).  With ``q = 1`` it is the
    least-squares fit and the radius the largest one.

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter.fitting import trimmed_fit
    >>> rng = np.random.default_rng(0)
    >>> y0 = rng.normal(size=(200, 1))
    >>> y1 = 0.5 * y0 + rng.normal(0.0, 0.01, (200, 1))
    >>> y1[7] += 10.0                               # one huge step
    >>> A, b, cov, inliers, radius = trimmed_fit(y0, y1, 0.9)
    >>> bool(abs(A[0, 0] - 0.5) < 0.01), bool(inliers[7]), bool(np.sqrt(cov[0, 0]) < 0.02)
    (True, False, True)
    """
    owner = "trimmed_fit"
    Y0 = V.float_array(Y0, "Y0", owner, ndim=2)
    d = Y0.shape[1]
    Y1 = V.float_array(Y1, "Y1", owner, shape=(Y0.shape[0], d))
    q = _bound_quantile(q, owner, "q")
    min_std = _length_option(min_std, "min_std", owner)
    method = _quantile_method(method, "quantile", owner, name="method")
    N = Y0.shape[0]
    if N < 2 * d + 1:          # as fit_model: fewer rows interpolate, and the "radius" is rounding noise
        raise ValidationError(f"The 'Y0' parameter of {owner}: a {d}-D fit needs at least {2 * d + 1} transitions "
                              f"(A, b and a full-rank noise covariance); got {N}.")
    X = np.hstack([Y0, np.ones((N, 1))])
    theta, rank = _lstsq(X, Y1)
    if rank < d + 1:
        raise ValidationError(f"The 'Y0' parameter of {owner}: the design [Y0, 1] has rank {rank} < {d + 1}.")
    with np.errstate(over="ignore", invalid="ignore"):
        finite = bool(np.isfinite(Y1 - X @ theta).all())
    theta, cov, inl = _trimmed(X, Y1, theta, q, min_std, method) if finite else (theta, None, None)
    if cov is None:
        with np.errstate(over="ignore", invalid="ignore"):
            big = not finite or not np.isfinite(_cov_of(Y1 - X @ theta, 0.0)).all()
        if big:
            raise ValidationError(f"{owner}: the residuals' covariance overflows float64 (observations up to "
                                  f"{float(np.max(np.abs(Y1))):.3g}); express the data in smaller units.")
        raise ValidationError(f"{owner}: the inliers' residual covariance is not positive definite"
                              + ("; pass min_std > 0." if min_std == 0 else f" even with min_std={min_std!r}."))
    L = _cholesky(cov)
    assert L is not None      # (_trimmed returns only a covariance that has one)
    rho = _radii(Y1 - X @ theta, L)
    return theta[:d].T.copy(), theta[d].copy(), cov, inl, float(np.quantile(rho, q, method=method))


def _quantile_method(value, bound, owner, name="quantile_method"):
    """Validated ``quantile_method``: one of ``QUANTILE_METHODS``; other than "linear" only with bound="quantile"."""
    if not isinstance(value, str) or value not in QUANTILE_METHODS:
        raise ValidationError(f"The {name!r} parameter of {owner} must be one of {QUANTILE_METHODS}; got {value!r}.")
    if value != "linear" and bound != "quantile":
        raise ValidationError(f"The {name!r} parameter of {owner} applies to bound='quantile'; got "
                              f"{name}={value!r} with bound={bound!r}.")
    return value


def _bound_quantile(value, owner, name="bound_quantile"):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterTypeError(f"The {name!r} parameter of {owner} must be a number in (0, 1]; got {value!r}.")
    value = float(value)
    if not 0.0 < value <= 1.0:
        raise ValidationError(f"The {name!r} parameter of {owner} must be in (0, 1]; got {value!r}.")
    return value


def _bound_options(bound, bound_quantile, owner):
    """Validated ``(bound, q)``: q is None with ``bound="max"``."""
    if not isinstance(bound, str) or bound not in BOUNDS:
        raise ValidationError(f"The 'bound' parameter of {owner} must be 'max' or 'quantile'; got {bound!r}.")
    if bound == "max":
        if bound_quantile is not None:
            raise ValidationError(f"The 'bound_quantile' parameter of {owner} applies to bound='quantile'; got "
                                  f"bound_quantile={bound_quantile!r} with bound='max'.")
        return bound, None
    if bound_quantile is None:
        raise ValidationError(f"The 'bound_quantile' parameter of {owner} must be given with bound='quantile' "
                              "(a number in (0, 1]); got None.")
    return bound, _bound_quantile(bound_quantile, owner)


def _fit_data(data: _Data, *, domain="hull", inflate=0.05, noise="ellipsoid", radius_margin=1.5,
              min_std=0.0, smoothing=0.0, label=None, where="fit_model",
              obs_noise=None, noise_scale="constant", bound="max",
              bound_quantile=None, quantile_method="linear") -> LinearPhaseModel | MarkovModel:
    if data.kind == "markov":
        C = data.counts
        if C.sum() == 0:
            raise DegenerateTrialError(f"{where}: the trial has no transition between two observed symbols.")
        W = np.where(C > 0, C + smoothing, 0.0)
        rows = W.sum(axis=1, keepdims=True)
        P = np.divide(W, rows, out=np.zeros_like(W), where=rows > 0)
        if data.alphabet is not None:       # back from the symbols seen to the whole alphabet, as sparse rows
            from scipy import sparse      # loaded on first use (`import ctxfilter` stays light)
            a = data.alphabet
            i, j = np.nonzero(P)
            full = sparse.coo_array((P[i, j], (a[i], a[j])), shape=(data.n_symbols, data.n_symbols))
            return MarkovModel(full, a[data.visited], policy=data.policy, label=label)
        return MarkovModel(P, data.visited, policy=data.policy, label=label)
    X, Y = data.X, data.Y
    N, k = X.shape
    d = k - 1
    if N < k + d:
        raise DegenerateTrialError(f"{where}: a {d}-D trial needs at least {k + d} transitions to fit A, b and a "
                                   f"full-rank noise covariance; got {N}.")
    theta, rank = _lstsq(X, Y)
    if rank < k:
        raise DegenerateTrialError(f"{where}: the trial's points do not span the phase space (design rank {rank} < "
                                   f"{k}); e.g. constant or collinear observations. Sample longer or more varied "
                                   "trials.")
    inl = None
    if bound == "quantile":
        with np.errstate(over="ignore", invalid="ignore"):
            ok = bool(np.isfinite(Y - X @ theta).all())
        if ok:
            theta, _cov, inl = _trimmed(X, Y, theta, bound_quantile, min_std, quantile_method)
    A = theta[:d].T
    b = theta[d]
    R = Y - X @ theta
    kap = 0.0
    if noise_scale == "step":
        with np.errstate(over="ignore", invalid="ignore"):      # overflowing residuals are refused just below
            ell = _step_lengths(X, theta)
            kap = _fit_step_scale(R, ell, min_std) if np.isfinite(R).all() and np.isfinite(ell).all() else 0.0
        if kap > 0.0:
            R = R / (1.0 + kap * ell)[:, None]      # the bound from the scaled residuals
    Rc = R if inl is None else R[inl]          # the covariance of the inliers (bound="quantile")
    with np.errstate(over="ignore", invalid="ignore"):
        cov = Rc.T @ Rc / Rc.shape[0]
    if min_std > 0:
        cov = cov + np.eye(d) * min_std ** 2
    if not np.isfinite(cov).all():
        raise DegenerateTrialError(f"{where}: the residuals' covariance overflows float64 (observations up to "
                                   f"{float(np.max(np.abs(Y))):.3g}); express the trial in smaller units.")
    eig = np.linalg.eigvalsh(0.5 * (cov + cov.T))
    if _noise_free(eig, Y):
        raise DegenerateTrialError(f"{where}: the residuals are (numerically) noise-free or confined to a subspace "
                                   f"(covariance eigenvalues {eig}); pass min_std > 0 to fit a noise floor.")
    cov = 0.5 * (cov + cov.T)
    nz: TruncatedGaussian | BoxTruncatedGaussian
    own = np.ones(N, dtype=bool)                # the transitions the model must explain
    if noise == "ellipsoid":
        L = _cholesky(cov)
        if L is None:           # eigvalsh saw a tiny positive eigenvalue, Cholesky none (review 13 #3)
            raise DegenerateTrialError(f"{where}: the residuals are (numerically) confined to a subspace (the noise "
                                       "covariance has no Cholesky factor); pass min_std > 0 to fit a noise floor.")
        Z = np.linalg.solve(L, R.T)
        if inl is None:
            maha = float(np.sqrt(np.max(np.sum(Z * Z, axis=0))))
        else:
            rho = np.sqrt(np.sum(Z * Z, axis=0))
            maha = float(np.quantile(rho, bound_quantile, method=quantile_method))
            own = rho <= maha
        nz = TruncatedGaussian(cov, max(maha, 1e-3) * radius_margin)
    elif noise == "box":
        std = np.sqrt(np.diag(cov))
        if inl is None:
            top = np.max(np.abs(R), axis=0)
        else:
            top = np.quantile(np.abs(R), bound_quantile, axis=0, method=quantile_method)
            own = np.all(np.abs(R) <= top, axis=1)
        half = np.maximum(top, 1e-3 * std) * radius_margin
        nz = BoxTruncatedGaussian(std, half)
    else:
        raise ValidationError(f"The 'noise' parameter of {where} must be 'ellipsoid' or 'box'; got {noise!r}.")
    pts = data.points
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = inflate * float(np.linalg.norm(hi - lo))
    dom: Polytope | Box
    if domain == "hull":
        dom = Polytope.from_points(pts, inflate=pad)
    elif domain == "box":
        dom = Box(lo - pad, hi + pad)
    else:
        raise ValidationError(f"The 'domain' parameter of {where} must be 'hull' or 'box'; got {domain!r}.")
    model = LinearPhaseModel(A, b, nz, dom, policy=data.policy, label=label, step_scale=kap)
    # the fit must explain its own data (with bound="quantile": the transitions within the quantile):
    # guard against rounding at the noise boundary
    Xo, Yo = (X, Y) if inl is None else (X[own], Y[own])
    bad = ~np.isfinite(model.logpdf(Xo[:, :d], Yo))
    if bad.any():
        grow = 1.0 + 1e-9
        for _ in range(60):
            nz = TruncatedGaussian(cov, nz.radius * grow) if isinstance(nz, TruncatedGaussian) else \
                BoxTruncatedGaussian(nz.std, nz.half_width * grow)
            model = LinearPhaseModel(A, b, nz, dom, policy=data.policy, label=label, step_scale=kap)
            if np.all(np.isfinite(model.logpdf(Xo[:, :d], Yo))):
                break
            grow *= 2.0
    if obs_noise is not None:
        if kap > 0.0:
            raise ValidationError(f"{where}: the 'obs_noise' option is not defined for step-scaled noise "
                                  "(noise_scale='step').")
        model = deflate_for_obs_noise(model, X[:, :d], Y, obs_noise, radius_margin)
    return model


def deflate_for_obs_noise(model: LinearPhaseModel, Y0: np.ndarray, Y1: np.ndarray, obs_noise: Noise,
                          radius_margin: float = 1.5) -> LinearPhaseModel:
    r"""A model fitted on noisy observations, with the observation noise taken back out of its bounds.

    The residuals of a fit on observations ``z = y + v`` are ``w + v' − A v``; the filter
    with ``obs_noise`` adds the propagated observation noise to a model's noise bound
    itself (:mod:`ctxfilter.effective`), so the fitted bound is deflated to the process
    noise alone: covariance ``Σ_R − C_v − A C_v Aᵀ`` (eigenvalues floored at 1 % of
    ``Σ_R``'s smallest), and the smallest bound (box half-widths, or Mahalanobis radius
    by bisection) whose *effective* bound holds ``radius_margin ×`` every residual of
    ``Y0 → Y1``.  Box and polytope domains shrink by the observation bound, never past the
    centre of the points' box.  ``A`` keeps its least-squares value (noisy regressors bias
    it towards 0; not corrected).

    Parameters
    ----------
    model : LinearPhaseModel
        The model fitted on the noisy observations.
    Y0, Y1 : numpy.ndarray, shape (N, d)
        The fitted transitions' start and end points.
    obs_noise : Noise
        The observation noise ``v`` (bounded).
    radius_margin : float, default 1.5
        The margin on the residuals, as in :func:`fit_model`.

    Returns
    -------
    LinearPhaseModel
        The deflated model (same ``A``, ``b``, policy and label).

    Notes
    -----
    .. math:: Σ_w = Σ_R - C_v - A C_v Aᵀ,

    with :math:`Σ_R` the residual covariance and :math:`C_v` the observation noise's.
    """
    owner = "deflate_for_obs_noise"
    if not isinstance(model, LinearPhaseModel):
        raise ParameterTypeError(f"The 'model' parameter of {owner} must be a LinearPhaseModel; "
                                 f"got {type(model).__name__}.")
    d = model.dim
    if model.step_scale > 0.0:
        raise ValidationError(f"The 'model' parameter of {owner} has step-scaled noise (step_scale="
                              f"{model.step_scale!r}); observation noise is not defined for it.")
    checked = check_obs_noise(obs_noise, d, owner)
    if checked is None:
        raise ValidationError(f"The 'obs_noise' parameter of {owner} must be a bounded Noise of dimension {d}; "
                              "got None.")
    obs_noise = checked
    Y0 = V.float_array(Y0, "Y0", owner, shape=(None, d))
    Y1 = V.float_array(Y1, "Y1", owner, shape=(Y0.shape[0], d))
    radius_margin = float(V.float_array(radius_margin, "radius_margin", owner, ndim=0))
    if not radius_margin > 0:
        raise ValidationError(f"The 'radius_margin' parameter of {owner} must be > 0; got {radius_margin!r}.")
    A, b, nz, dom = model.A, model.b, model.noise, model.domain
    R = Y1 - (Y0 @ A.T + b)
    Cv = obs_noise.cov
    cov_R = nz.cov_matrix if isinstance(nz, TruncatedGaussian) else (
        np.diag(nz.std ** 2) if isinstance(nz, BoxTruncatedGaussian) else nz.cov)
    cov_w = cov_R - Cv - A @ Cv @ A.T
    cov_w = 0.5 * (cov_w + cov_w.T)
    ev, U = np.linalg.eigh(cov_w)
    floor = 0.01 * float(np.min(np.linalg.eigvalsh(cov_R)))
    cov_w = (U * np.maximum(ev, floor)) @ U.T
    cov_w = 0.5 * (cov_w + cov_w.T)
    target = R * radius_margin

    def build(scale):
        if isinstance(nz, TruncatedGaussian):
            w = TruncatedGaussian(cov_w, scale)
        else:
            std = np.sqrt(np.diag(cov_w))
            w = BoxTruncatedGaussian(std, std * scale)
        return LinearPhaseModel(A, b, w, _shrink_domain(dom, obs_noise, model), policy=model.policy,
                                label=model.label)

    def holds(scale):
        eff = effective_model(build(scale), obs_noise)
        return bool(np.all(eff.noise.contains(target)))

    lo, hi = 0.5, 1.0
    while not holds(hi) and hi < 1e4:
        lo, hi = hi, hi * 2.0
    if not holds(hi):
        return build(hi)
    if holds(lo):
        return build(lo)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if holds(mid) else (mid, hi)
    return build(hi)


def _shrink_domain(dom, obs_noise, model):
    """Box / polytope domain shrunk by the observation bound (never past its points' centre)."""
    if isinstance(dom, Box):
        grown = enlarge_domain(dom, obs_noise)
        e = grown.hi - dom.hi
        mid = 0.5 * (dom.lo + dom.hi)
        return Box(np.minimum(dom.lo + e, mid), np.maximum(dom.hi - e, mid))
    if isinstance(dom, Polytope):
        grown = enlarge_domain(dom, obs_noise)
        e = grown.h - dom.h
        lo, hi = dom.bounding_box()
        c = 0.5 * (lo + hi)
        return Polytope(dom.H, np.maximum(dom.h - e, dom.H @ c))
    return dom


def fit_model(trial: Trial, *, domain: str = "hull", inflate: float = 0.05, noise: str = "ellipsoid",
              radius_margin: float = 1.5, min_std: float = 0.0, smoothing: float = 0.0,
              n_symbols: int | None = None, label: str | None = None,
              dwell: int | None = None, noise_scale: str = "constant", bound: str = "max",
              bound_quantile: float | None = None, quantile_method: str = "linear") -> LinearPhaseModel | MarkovModel:
    r"""The maximum-likelihood model of one trial (see the module notes).

    Parameters
    ----------
    trial : Trial
        One trial: ``(T, d)`` points or ``(T,)`` symbols.
    domain : {"hull", "box"}
        The domain: the convex hull of the points or their bounding box.
    inflate : float, default 0.05
        Domain margin as a fraction of the diagonal of the points' bounding box.
    noise : {"ellipsoid", "box"}
        :class:`TruncatedGaussian` or :class:`BoxTruncatedGaussian` noise.
    radius_margin : float, default 1.5
        Noise bound = this × the largest residual (Mahalanobis, or per coordinate).
    min_std : float
        Noise floor added to the covariance (0: noise-free trials are an error).
    smoothing : float
        Symbol trials: added to the observed transition counts only.
    n_symbols : int, optional
        Alphabet size for symbol trials (default: largest symbol + 1).
    dwell : int, optional
        Symbol trials: fit the dwell-aware chain over (symbol, dwell bucket) with this
        many buckets (:mod:`ctxfilter.dwell`); the model's alphabet is then
        ``n_symbols × dwell`` composite symbols.  ``None`` (default): the first-order chain.
    label : str, optional
        The model's label.
    noise_scale : {"constant", "step"}
        Continuous trials: ``"constant"`` (default), additive noise of one scale;
        ``"step"``, noise whose scale grows with the predicted step (the model's
        ``step_scale`` ``κ`` fitted by :func:`fit_step_scale`, the bound from the scaled
        residuals; see the module notes).
    bound : {"max", "quantile"}
        Continuous trials: ``"max"`` (default), the bound from the largest residual
        (least squares; the trial explains itself); ``"quantile"``, the trimmed fit of
        the module notes ("Robust (trimmed) noise bounds"): ``A, b`` and ``Σ`` from the
        transitions within the ``bound_quantile`` of the Mahalanobis radii, the bound
        ``radius_margin`` × that quantile, so no single step sets it.
    bound_quantile : float, optional
        With ``bound="quantile"`` (required there): the quantile ``q`` in ``(0, 1]``;
        about ``(1 − q) N`` of the trial's transitions fall outside the bound with
        ``noise="ellipsoid"``; with ``noise="box"`` the quantile is per coordinate, so up
        to ``d (1 − q) N`` do (module notes).
    quantile_method : {"linear", "lower"}, default "linear"
        With ``bound="quantile"``: how the ``q``-quantile of the radii is read
        (:func:`numpy.quantile`'s ``method``).  ``"lower"``: the order statistic
        ``ρ_(⌊q (N − 1)⌋)``, so for ``q < 1`` the largest step never enters the bound
        (the linear rule interpolates towards it when ``q (N − 1) > N − 2``); the
        inliers, ``A, b`` and ``Σ`` are the same under both.

    Returns
    -------
    LinearPhaseModel or MarkovModel
        The model, of the trial's policy; it explains every transition of the trial
        (with ``bound="quantile"``: those within the quantile).

    Raises
    ------
    DegenerateTrialError
        Too few transitions, rank-deficient design, noise-free residuals.
    ValidationError
        If an option is out of range (e.g. ``radius_margin < 1``).
    ParameterTypeError
        If ``trial`` is not a Trial.

    See Also
    --------
    fit_bank : one model per trial, merged.

    Notes
    -----
    With the design :math:`X = [y_t, 1]` and targets :math:`Y = y_{t+1}` of the
    :math:`N` observed transitions,

    .. math:: [A\ b]ᵀ = \arg\min_θ \lVert Y - Xθ \rVert^2, \qquad
              Σ = \frac{RᵀR}{N} + σ_{\min}^2 I, \qquad R = Y - Xθ,

    and the noise radius is ``radius_margin`` times the largest Mahalanobis residual
    :math:`\max_t \sqrt{r_tᵀ Σ^{-1} r_t}`.  Symbol trials:
    :math:`P_{ij} = n_{ij} / n_i` from the transition counts.

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter import Trial
    >>> def trial(a, seed):              # y' = a y + w, w ~ N(0, 0.01² I)
    ...     rng = np.random.default_rng(seed)
    ...     y = [np.array([1.0, -1.0])]
    ...     for _ in range(100):
    ...         y.append(a * y[-1] + rng.normal(0, 0.01, 2))
    ...     return Trial(np.array(y), policy=0)
    >>> from ctxfilter import fit_model
    >>> m = fit_model(trial(0.8, seed=0))
    >>> bool(np.allclose(m.A, 0.8 * np.eye(2), atol=0.05)), type(m.noise).__name__
    (True, 'TruncatedGaussian')
    >>> y = trial(0.8, seed=0).observations
    >>> bool(np.all(np.isfinite(m.logpdf(y[:-1], y[1:]))))     # the trial explains itself
    True
    """
    if not isinstance(trial, Trial):
        raise ParameterTypeError(f"The 'trial' parameter of fit_model must be a Trial; got {type(trial).__name__}.")
    inflate = _length_option(inflate, "inflate", "fit_model")     # (review 12 #16)
    radius_margin = V.positive_float(radius_margin, "radius_margin", "fit_model")
    if radius_margin < 1.0:
        raise ValidationError(f"The 'radius_margin' parameter of fit_model must be >= 1 (the trial must explain "
                              f"itself); got {radius_margin}.")
    min_std = _length_option(min_std, "min_std", "fit_model")
    smoothing = V.positive_float(smoothing, "smoothing", "fit_model", allow_zero=True)
    if n_symbols is not None:
        n_symbols = V.integer(n_symbols, "n_symbols", "fit_model", minimum=1, maximum=V.MAX_SYMBOLS)
    if not isinstance(domain, str) or domain not in ("hull", "box"):
        raise ValidationError(f"The 'domain' parameter of fit_model must be 'hull' or 'box'; got {domain!r}.")
    if not isinstance(noise, str) or noise not in ("ellipsoid", "box"):
        raise ValidationError(f"The 'noise' parameter of fit_model must be 'ellipsoid' or 'box'; got {noise!r}.")
    noise_scale = _noise_scale_option(noise_scale, "fit_model")
    bound, bound_quantile = _bound_options(bound, bound_quantile, "fit_model")
    quantile_method = _quantile_method(quantile_method, bound, "fit_model")
    _bound_compatible(bound, noise_scale, None, trial.observations.ndim == 1, "fit_model")
    dwell = check_buckets(dwell, "fit_model")
    if dwell is not None and trial.observations.ndim != 1:
        raise ValidationError("The 'dwell' parameter of fit_model applies to symbol trials only; got a continuous "
                              "trial.")
    if noise_scale != "constant" and trial.observations.ndim == 1:       # (review 12 #3: was silently ignored)
        raise ValidationError(f"The 'noise_scale' parameter of fit_model applies to continuous trials only; got "
                              f"noise_scale={noise_scale!r} with a symbol trial.")
    alphabet = _seen_symbols([trial], dwell) if trial.observations.ndim == 1 else None
    _warn_outliers(trial, "fit_model")
    return _fit_data(_trial_data(trial, n_symbols, alphabet, dwell), domain=domain, inflate=inflate, noise=noise,
                     radius_margin=radius_margin, min_std=min_std, smoothing=smoothing, label=label,
                     noise_scale=noise_scale, bound=bound, bound_quantile=bound_quantile,
                     quantile_method=quantile_method)


def _bound_compatible(bound, noise_scale, obs_noise, symbols, owner):
    if bound != "quantile":
        return
    if symbols:
        raise ValidationError(f"The 'bound' parameter of {owner}: bound='quantile' applies to continuous trials "
                              "only; got symbol trials.")
    if noise_scale != "constant":
        raise ValidationError(f"The 'bound' parameter of {owner}: bound='quantile' is not combined with "
                              f"noise_scale={noise_scale!r}; use noise_scale='constant'.")
    if obs_noise is not None:
        raise ValidationError(f"The 'bound' parameter of {owner}: bound='quantile' is not combined with obs_noise "
                              f"(the deflated bound holds every residual); got obs_noise={obs_noise!r}.")


def _noise_scale_option(value, owner):
    if not isinstance(value, str) or value not in NOISE_SCALES:
        raise ValidationError(f"The 'noise_scale' parameter of {owner} must be 'constant' or 'step'; got {value!r}.")
    return value


# ----------------------------------------------------------------------------- segments

def _segment_loglik(X, Y, min_std):
    """``n log|Σ̂|`` of one segment's least-squares fit, or None when it cannot be fitted alone."""
    N, k = X.shape
    d = k - 1
    if N < k + d:
        return None
    theta, rank = _lstsq(X, Y)
    if rank < k:
        return None
    R = Y - X @ theta
    with np.errstate(over="ignore", invalid="ignore"):
        cov = R.T @ R / N + np.eye(d) * min_std ** 2
    sign, logdet = np.linalg.slogdet(0.5 * (cov + cov.T))
    if sign <= 0 or not np.isfinite(logdet):
        return None
    eig = np.linalg.eigvalsh(0.5 * (cov + cov.T))
    if _noise_free(eig, Y):
        return None
    return N * logdet


def _best_cut(X, Y, min_std):
    """(Λ, τ) of the best single cut of transitions ``[0, N)`` into ``[0, τ)`` and ``[τ, N)``; None if none."""
    N, k = X.shape
    d = k - 1
    whole = _segment_loglik(X, Y, min_std)
    if whole is None:
        return None
    best = None
    for tau in range(k + d, N - (k + d) + 1):
        a = _segment_loglik(X[:tau], Y[:tau], min_std)
        if a is None:
            continue
        b = _segment_loglik(X[tau:], Y[tau:], min_std)
        if b is None:
            continue
        lam = whole - a - b
        if best is None or lam > best[0]:
            best = (lam, tau)
    return best


def _cuts(X, Y, max_segments, split_alpha, min_std):
    """Segment bounds ``[0, c_1, …, N]`` of one trial's transitions (see the module notes)."""
    from scipy import stats

    N, k = X.shape
    d = k - 1
    threshold = float(stats.chi2.isf(split_alpha, k * d + d * (d + 1) // 2))
    bounds = [0, N]
    while len(bounds) - 1 < max_segments:
        best = None
        for a, b in zip(bounds[:-1], bounds[1:]):
            cut = _best_cut(X[a:b], Y[a:b], min_std)
            if cut is not None and cut[0] > threshold and (best is None or cut[0] > best[0]):
                best = (cut[0], a + cut[1])
        if best is None:
            break
        bounds = sorted(bounds + [best[1]])
    return bounds


def _split_data(data: _Data, bounds) -> list:
    out = []
    d = data.Y.shape[1]
    for a, b in zip(bounds[:-1], bounds[1:]):
        X, Y = data.X[a:b], data.Y[a:b]
        out.append(_Data(data.policy, "linear", X, Y, np.vstack([X[:, :d], Y[-1:]])))
    return out


def segment_trial(trial: Trial, *, max_segments: int = 2, split_alpha: float = 1e-3, min_std: float = 0.0) -> list:
    """Where a continuous trial is cut into segments with a noise model each (see the module notes).

    Returns the segment bounds ``[0, c_1, …, N]`` in transitions between consecutive
    *observed* points (missing observations skipped, as the fit does): segment ``j`` holds
    transitions ``c_j … c_{j+1} − 1``, i.e. observed points ``c_j … c_{j+1}``.
    ``[0, N]``: no cut.

    Parameters
    ----------
    trial : Trial
        A continuous trial.
    max_segments : int, default 2
        At most this many segments (``>= 1``).
    split_alpha : float, default 1e-3
        Level of the likelihood-ratio test of a cut, in ``(0, 1)``.
    min_std : float, default 0.0
        Noise floor added to each side's residual covariance.

    Returns
    -------
    list of int
        The segment bounds ``[0, c_1, …, N]``.

    Raises
    ------
    ValidationError
        If the trial is not continuous or an option is out of range.
    ParameterTypeError
        If ``trial`` is not a Trial.
    """
    owner = "segment_trial"
    if not isinstance(trial, Trial):
        raise ParameterTypeError(f"The 'trial' parameter of {owner} must be a Trial; got {type(trial).__name__}.")
    if trial.observations.ndim != 2:
        raise ValidationError(f"The 'trial' parameter of {owner} must be a continuous trial (2-D observations); "
                              f"got observations of shape {trial.observations.shape}.")
    max_segments = V.integer(max_segments, "max_segments", owner, minimum=1)
    split_alpha = _level(split_alpha, "split_alpha", owner)
    min_std = V.positive_float(min_std, "min_std", owner, allow_zero=True)
    data = _trial_data(trial, None)
    return _cuts(data.X, data.Y, max_segments, split_alpha, min_std)


def _level(value, name, owner):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterTypeError(f"The {name!r} parameter of {owner} must be a number in (0, 1); got {value!r}.")
    value = float(value)
    if not 0.0 < value < 1.0:
        raise ValidationError(f"The {name!r} parameter of {owner} must be in (0, 1); got {value}.")
    return value


def fixed_point(A: ArrayLike, b: ArrayLike) -> np.ndarray | None:
    """The fixed point ``(I − A)⁻¹ b`` of ``y' = A y + b``, or None when ``I − A`` is singular (σ_min <= 1e-9).

    Parameters
    ----------
    A : array_like, shape (d, d)
        Transition matrix.
    b : array_like, shape (d,)
        Offset.

    Returns
    -------
    numpy.ndarray, shape (d,), or None
        The fixed point.

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter.fitting import fixed_point
    >>> fixed_point([[0.5]], [1.0]), fixed_point(np.eye(2), [0.0, 0.0])
    (array([2.]), None)
    """
    owner = "fixed_point"
    A = np.atleast_2d(V.float_array(A, "A", owner))
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValidationError(f"The 'A' parameter of {owner} must be a square (d, d) matrix; got shape {A.shape}.")
    b = np.atleast_1d(V.float_array(b, "b", owner))
    if b.shape != (A.shape[0],):
        raise ValidationError(f"The 'b' parameter of {owner} must have shape ({A.shape[0]},); got shape {b.shape}.")
    M = np.eye(A.shape[0]) - A
    if np.linalg.svd(M, compute_uv=False).min() <= 1e-9:
        return None
    return np.linalg.solve(M, b)


def fixed_points_agree(p: ArrayLike | None, q: ArrayLike | None, tol: float) -> bool:
    """The merge condition on fixed points: both None, or both present within Euclidean distance ``tol``.

    Parameters
    ----------
    p, q : array_like, shape (d,), or None
        Two fixed points (from :func:`fixed_point`).
    tol : float
        The largest Euclidean distance.

    Returns
    -------
    bool
        Whether the fixed points agree.

    Examples
    --------
    >>> from ctxfilter.fitting import fixed_points_agree
    >>> fixed_points_agree([2.0], [2.05], tol=0.1), fixed_points_agree(None, [2.0], tol=0.1)
    (True, False)
    """
    owner = "fixed_points_agree"
    tol = float(V.float_array(tol, "tol", owner, ndim=0))
    if tol < 0:
        raise ValidationError(f"The 'tol' parameter of {owner} must be >= 0; got {tol!r}.")
    if p is None or q is None:
        return p is None and q is None
    pa = V.float_array(p, "p", owner, ndim=1)
    qa = V.float_array(q, "q", owner, ndim=1)
    if pa.shape != qa.shape:
        raise ValidationError(f"The 'p' and 'q' parameters of {owner} must be points of one dimension; got shapes "
                              f"{pa.shape} and {qa.shape}.")
    return bool(np.linalg.norm(pa - qa) <= tol)


def _data_fixed_point(data: _Data):
    theta, rank = _lstsq(data.X, data.Y)
    d = data.Y.shape[1]
    if rank < data.X.shape[1]:
        return None
    return fixed_point(theta[:d].T, theta[d])


def _group_pvalue(a: _Data, b: _Data, fixed_point_tol, scaled: float | None = None, trim=None) -> float:
    """The equivalence p-value, 0 when the fixed points disagree (``fixed_point_tol`` given).

    ``scaled`` (the ``min_std`` of a ``noise_scale="step"`` fit; None otherwise): the test
    runs on the rows divided by the pooled fit's noise scale (:func:`_scaled_pair`).
    ``trim`` (``(q, min_std, quantile_method)`` of a ``bound="quantile"`` fit; None otherwise): the test runs
    on each group's inlier rows (:func:`_inlier_rows`).
    """
    if fixed_point_tol is not None and a.kind == "linear" and \
            not fixed_points_agree(_data_fixed_point(a), _data_fixed_point(b), fixed_point_tol):
        return 0.0
    if scaled is not None and a.kind == "linear":
        a, b = _scaled_pair(a, b, scaled)
    if trim is not None and a.kind == "linear":
        a, b = _inlier_rows(a, *trim), _inlier_rows(b, *trim)
    return _pvalue(a, b)


def _inlier_rows(data: _Data, q: float, min_std: float, method: QuantileMethod = "linear") -> _Data:
    """``data`` restricted to the inlier transitions of its own trimmed fit (all of them if it cannot be fitted)."""
    theta, rank = _lstsq(data.X, data.Y)
    if rank < data.X.shape[1]:
        return data
    with np.errstate(over="ignore", invalid="ignore"):
        if not np.isfinite(data.Y - data.X @ theta).all():
            return data
    _, cov, inl = _trimmed(data.X, data.Y, theta, q, min_std, method)
    if cov is None or inl.all():
        return data
    return _Data(data.policy, "linear", data.X[inl], data.Y[inl], data.points)


def _scaled_pair(a: _Data, b: _Data, min_std: float) -> tuple[_Data, _Data]:
    """``a`` and ``b`` with every row ``[y_t, 1] → y_{t+1}`` divided by ``s_t = 1 + κ ‖g_t‖`` of the pooled fit.

    Under the hypothesis of one step-scaled model the divided rows are a homoscedastic
    linear regression (weighted least squares), which :func:`_pvalue` tests.
    """
    Xp, Yp = np.vstack([a.X, b.X]), np.vstack([a.Y, b.Y])
    tp, rank = _lstsq(Xp, Yp)
    if rank < Xp.shape[1]:
        return a, b
    ell = _step_lengths(Xp, tp)
    kap = _fit_step_scale(Yp - Xp @ tp, ell, min_std)
    if kap == 0.0:
        return a, b
    s = 1.0 + kap * ell
    na = a.X.shape[0]
    sa, sb = s[:na, None], s[na:, None]
    return (_Data(a.policy, "linear", a.X / sa, a.Y / sa, a.points),
            _Data(b.policy, "linear", b.X / sb, b.Y / sb, b.points))


# ----------------------------------------------------------------------------- equivalence tests

def _pvalue(a: _Data, b: _Data) -> float:
    from scipy import stats

    if a.kind == "markov":
        stat, dof = 0.0, 0
        # only source symbols both groups left can contribute (counts are integers: the row sums are exact)
        shared = np.flatnonzero((a.counts.sum(axis=1) > 0) & (b.counts.sum(axis=1) > 0))
        for i in shared:
            ra, rb = a.counts[i], b.counts[i]
            na, nb = ra.sum(), rb.sum()
            if na == 0 or nb == 0:
                continue
            cols = (ra + rb) > 0
            if cols.sum() < 2:
                continue
            tot = ra[cols] + rb[cols]
            ea, eb = tot * na / (na + nb), tot * nb / (na + nb)
            stat += float(np.sum((ra[cols] - ea) ** 2 / ea + (rb[cols] - eb) ** 2 / eb))
            dof += int(cols.sum()) - 1
        return 1.0 if dof == 0 else float(stats.chi2.sf(stat, dof))
    k = a.X.shape[1]
    n1, n2 = a.X.shape[0], b.X.shape[0]
    if n1 <= k or n2 <= k:
        return 0.0
    t1, _ = _lstsq(a.X, a.Y)
    t2, _ = _lstsq(b.X, b.Y)
    Xp, Yp = np.vstack([a.X, b.X]), np.vstack([a.Y, b.Y])
    tp, _ = _lstsq(Xp, Yp)
    rss1 = np.sum((a.Y - a.X @ t1) ** 2, axis=0)
    rss2 = np.sum((b.Y - b.X @ t2) ** 2, axis=0)
    rssp = np.sum((Yp - Xp @ tp) ** 2, axis=0)
    rss_s = rss1 + rss2
    tiny = np.finfo(float).tiny
    dfd = n1 + n2 - 2 * k
    F = ((rssp - rss_s) / k) / np.maximum(rss_s / dfd, tiny)
    p_coef = stats.f.sf(np.maximum(F, 0.0), k, dfd)
    v1 = np.maximum(rss1 / (n1 - k), tiny)
    v2 = np.maximum(rss2 / (n2 - k), tiny)
    Fv = v1 / v2
    cdf = stats.f.cdf(Fv, n1 - k, n2 - k)
    p_var = 2.0 * np.minimum(cdf, 1.0 - cdf)
    p = np.concatenate([p_coef, p_var])
    return float(min(1.0, p.min() * p.size))


def equivalence_pvalue(trial_a: Trial, trial_b: Trial, *, n_symbols: int | None = None) -> float:
    """p-value of the test that one model produced both trials (see the module notes).

    Parameters
    ----------
    trial_a, trial_b : Trial
        Two trials of one kind.
    n_symbols : int, optional
        Alphabet size for symbol trials (default: largest symbol seen + 1).

    Returns
    -------
    float
        The p-value in ``[0, 1]`` (0 for trials of different policies): the Chow and
        variance F-tests combined by Bonferroni (continuous), or the chi-square test of
        homogeneity (symbols).

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter import Trial
    >>> def trial(a, seed):              # y' = a y + w, w ~ N(0, 0.01² I)
    ...     rng = np.random.default_rng(seed)
    ...     y = [np.array([1.0, -1.0])]
    ...     for _ in range(100):
    ...         y.append(a * y[-1] + rng.normal(0, 0.01, 2))
    ...     return Trial(np.array(y), policy=0)
    >>> from ctxfilter import equivalence_pvalue
    >>> equivalence_pvalue(trial(0.8, 0), trial(0.8, 1)) > 1e-3      # one model
    True
    >>> equivalence_pvalue(trial(0.8, 0), trial(0.3, 2)) < 1e-3      # two
    True
    """
    owner = "equivalence_pvalue"
    for name, t in (("trial_a", trial_a), ("trial_b", trial_b)):
        if not isinstance(t, Trial):
            raise ParameterTypeError(f"The {name!r} parameter of {owner} must be a Trial; got {type(t).__name__}.")
    kinds = ["symbols" if t.observations.ndim == 1 else f"{t.observations.shape[1]}-D points"
             for t in (trial_a, trial_b)]
    if kinds[0] != kinds[1]:
        raise ValidationError(f"The trials of {owner} must be of one kind; got {kinds[0]} and {kinds[1]}.")
    if trial_a.policy != trial_b.policy:
        return 0.0
    S = n_symbols
    alphabet = None
    if trial_a.observations.ndim == 1:
        alphabet = _seen_symbols([trial_a, trial_b])
        if S is None:
            S = int(alphabet.max()) + 1
    return _pvalue(_trial_data(trial_a, S, alphabet), _trial_data(trial_b, S, alphabet))


# ----------------------------------------------------------------------------- banks

def _canonical_key(trial: Trial) -> tuple:
    # longest trials first (they seed the groups with the most reliable fits), then a hash
    h = hashlib.sha256(np.ascontiguousarray(trial.observations).tobytes()).hexdigest()
    return (trial.policy, -trial.observations.shape[0], h)


@overload
def fit_bank(trials: TrialSet | Iterable[Trial], *, report: Literal[False] = False, **options: Any) -> ModelBank: ...


@overload
def fit_bank(trials: TrialSet | Iterable[Trial], *, report: Literal[True], **options: Any) -> tuple[ModelBank, FitReport]: ...


def fit_bank(trials: TrialSet | Iterable[Trial], *, merge: bool = True, alpha: float = 1e-3, on_degenerate: str = "raise",
             n_symbols: int | None = None, dwell: int | None = None, max_segments: int = 1,
             split_alpha: float = 1e-3, fixed_point_tol: float | None = None, obs_noise: Noise | None = None,
             greedy: bool = True, report: bool = False, labels: str | Sequence[Any] | None = None, folds: int = 5, seed: int = 0,
             jackknife: bool | str = False, **fit_kwargs: Any) -> ModelBank | tuple[ModelBank, FitReport]:
    """One model per trial, redundant models merged; returns a :class:`ModelBank`.

    Parameters
    ----------
    trials : TrialSet or sequence of Trial
        The trials, of one kind.
    merge : bool
        Merge equivalent models (default).  ``False`` keeps one model per trial.
    alpha : float
        Level of the equivalence test: groups merge when its p-value exceeds ``alpha``.
    on_degenerate : {"raise", "skip"}
        What to do with trials that cannot be fitted alone (``"skip"`` leaves them out;
        they are not in any model's ``sources``).
    n_symbols : int, optional
        Alphabet size for symbol trials (default: largest symbol seen + 1).
    dwell : int, optional
        Symbol trials: one dwell-aware chain over (symbol, dwell bucket) per trial, with
        this many buckets (:mod:`ctxfilter.dwell`); models then live on
        ``n_symbols × dwell`` composite symbols, and the filter must be fed the encoded
        symbols (the adapters' ``dwell=`` option does it on line).  ``None`` (default):
        first-order chains on the raw symbols.
    max_segments : int
        Continuous trials: cut each trial into at most this many segments with a model
        each (see the module notes, "Segmented trials"); 1 (default): one model per trial.
    split_alpha : float
        Level of the cut test (used with ``max_segments > 1``).
    fixed_point_tol : float, optional
        Continuous banks: merge only groups whose fixed points agree within this distance
        (see the module notes); None (default): the equivalence test alone.
    obs_noise : Noise, optional
        The trials are noisy observations ``z = y + v`` with ``v`` from this bounded noise:
        each fitted model's noise bound and domain are deflated by it
        (:func:`deflate_for_obs_noise`), so a filter run with the same ``obs_noise`` does
        not enlarge them twice.
    greedy : bool
        ``True`` (default): pass 1 assigns each trial to the most compatible group, then
        pass 2 merges groups.  ``False``: no pass 1 — every trial starts as a group of its
        own and pass 2 merges the most compatible pair first (agglomerative), so that two
        close modes are not joined through single short trials, whose tests have little
        power, before their groups are large enough to tell them apart.
    jackknife : bool or "policy"
        Continuous trials: grow each model's domain by at least the margin its own trials
        (its segments, with ``max_segments > 1``) need to cover each other when one is left out (:func:`jackknife_inflate`), so
        held-out trials of the same mode fall inside; a model of one trial gets the
        largest such margin among the models of its policy (``inflate`` when there is
        none).  ``"policy"``: every model of a policy gets the largest such margin among
        *all* the policy's models (each relative to its own points' diagonal) — the
        leave-one-out margins of all the policy's trials pooled, since the largest of a
        group of ``n`` trials is missed by a held-out trial with probability up to about
        ``1/(n + 1)``, and by the pooled one up to about ``1/(N + 1)`` for the policy's
        ``N`` trials (domains grow; see :func:`jackknife_inflate`).  Default ``False``:
        ``inflate`` alone.
    report : bool
        Also return a :class:`FitReport`: leave-trials-out coverage (:func:`holdout_coverage`
        over ``folds`` folds, fold assignment from ``seed``) and, with ``labels``, each
        model's purity.
    labels : str or sequence, optional
        Ground-truth labels of the trials for the report: an annotation key (e.g.
        ``"model"``) or one label per trial.
    folds : int, default 5
        Folds of the report's coverage.
    seed : int, default 0
        Seed of the report's fold assignment.
    **fit_kwargs
        Passed to the model fit (``domain``, ``inflate``, ``noise``, ``radius_margin``,
        ``min_std``, ``smoothing``, ``noise_scale``, ``bound``, ``bound_quantile``,
        ``quantile_method``; see
        :func:`fit_model`).  With ``noise_scale="step"`` the merges test the scale-divided
        rows (module notes, "Step-scaled noise"); it cannot be combined with ``obs_noise``.
        With ``bound="quantile"`` every model is the trimmed fit of its group and the merges
        test each group's inlier rows (module notes, "Robust (trimmed) noise bounds"); not
        with ``obs_noise`` or ``noise_scale="step"``.

    Returns
    -------
    bank : ModelBank
        The bank.  Its ``priors`` are the numbers of trials (segments, with
        ``max_segments > 1``) behind each model and ``sources[k]`` the indices (into
        ``trials``) of model ``k``'s trials.
    report : FitReport
        Only with ``report=True``.

    Raises
    ------
    ValidationError
        If there are no trials or an option is out of range.
    DegenerateTrialError
        If a trial cannot be fitted alone and ``on_degenerate="raise"``.
    ParameterTypeError
        If an item is not a Trial.

    See Also
    --------
    fit_model : the fit of one trial.
    equivalence_pvalue : the test behind a merge.

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter import Trial
    >>> def trial(a, seed):              # y' = a y + w, w ~ N(0, 0.01² I)
    ...     rng = np.random.default_rng(seed)
    ...     y = [np.array([1.0, -1.0])]
    ...     for _ in range(100):
    ...         y.append(a * y[-1] + rng.normal(0, 0.01, 2))
    ...     return Trial(np.array(y), policy=0)
    >>> from ctxfilter import fit_bank
    >>> bank = fit_bank([trial(0.8, 0), trial(0.8, 1), trial(0.3, 2)])
    >>> len(bank), sorted(bank.sources)         # the two trials of a = 0.8 merged
    (2, [(0, 1), (2,)])
    """
    owner = "fit_bank"
    if trials is None or isinstance(trials, (str, bytes)) or not (isinstance(trials, TrialSet)
                                                                 or hasattr(trials, "__iter__")) \
            or (isinstance(trials, np.ndarray) and trials.ndim == 0):
        raise ParameterTypeError(f"The 'trials' parameter of {owner} must be a TrialSet or a sequence of Trial objects; "
                                 f"got {type(trials).__name__}.")
    if V.flag(report, "report", owner):
        folds = V.integer(folds, "folds", owner, minimum=2)
        seed = V.integer(seed, "seed", owner, minimum=0)
        opts = dict(merge=merge, alpha=alpha, on_degenerate=on_degenerate, n_symbols=n_symbols, dwell=dwell,
                    max_segments=max_segments, split_alpha=split_alpha, fixed_point_tol=fixed_point_tol,
                    obs_noise=obs_noise, greedy=greedy, jackknife=jackknife, **fit_kwargs)
        bank = fit_bank(trials, **opts)
        rep_ = holdout_coverage(trials, folds=folds, seed=seed, labels=labels, **opts)
        return bank, rep_.with_purity(purity(bank, trials, labels) if labels is not None else None)
    trials = list(trials.trials if isinstance(trials, TrialSet) else trials)
    if not trials:
        raise ValidationError(f"The 'trials' parameter of {owner} must hold at least one trial.")
    for i, t in enumerate(trials):
        if not isinstance(t, Trial):
            raise ParameterTypeError(f"The 'trials' parameter of {owner} must hold Trial objects; item {i} is "
                                     f"{type(t).__name__}.")
    merge = V.flag(merge, "merge", owner)
    if not isinstance(on_degenerate, str) or on_degenerate not in ("raise", "skip"):
        raise ValidationError(f"The 'on_degenerate' parameter of {owner} must be 'raise' or 'skip'; got {on_degenerate!r}.")
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float, np.floating, np.integer)):
        raise ParameterTypeError(f"The 'alpha' parameter of {owner} must be a number in (0, 1); got {alpha!r}.")
    alpha = float(alpha)
    if not 0.0 < alpha < 1.0:
        raise ValidationError(f"The 'alpha' parameter of {owner} must be in (0, 1); got {alpha}.")
    max_segments = V.integer(max_segments, "max_segments", owner, minimum=1)
    split_alpha = _level(split_alpha, "split_alpha", owner)
    if fixed_point_tol is not None:
        fixed_point_tol = V.positive_float(fixed_point_tol, "fixed_point_tol", owner, allow_zero=True)
    kinds = {t.observations.ndim for t in trials}
    if len(kinds) > 1:
        raise ValidationError(f"The 'trials' parameter of {owner} mixes continuous and symbol trials.")
    trial_dims = sorted({t.observations.shape[1] for t in trials if t.observations.ndim == 2})
    if len(trial_dims) > 1:
        raise ValidationError(f"The 'trials' parameter of {owner} must hold trials of one dimension; got "
                              f"dimensions {trial_dims}.")
    if n_symbols is not None:
        n_symbols = V.integer(n_symbols, "n_symbols", owner, minimum=1, maximum=V.MAX_SYMBOLS)
    dwell = check_buckets(dwell, owner)
    if dwell is not None and kinds != {1}:
        raise ValidationError(f"The 'dwell' parameter of {owner} applies to symbol trials only; got continuous trials.")
    if kinds == {1} and n_symbols is None:
        seen = [t.observations[~np.isnan(t.observations.astype(float))] for t in trials]
        seen = [x for x in seen if x.size]
        if not seen:
            raise DegenerateTrialError(f"{owner}: every symbol trial is entirely missing.")
        n_symbols = int(max(x.max() for x in seen)) + 1
    if dwell is not None and n_symbols is not None and n_symbols * dwell > V.MAX_SYMBOLS:
        raise ValidationError(f"The 'n_symbols' and 'dwell' parameters of {owner}: the dwell-aware alphabet has "
                              f"n_symbols x dwell = {n_symbols} x {dwell} = {n_symbols * dwell} composite symbols, "
                              f"more than {V.MAX_SYMBOLS}.")
    alphabet = _seen_symbols(trials, dwell) if kinds == {1} else None
    fit_opts = dict(domain=fit_kwargs.pop("domain", "hull"), inflate=fit_kwargs.pop("inflate", 0.05),
                    noise=fit_kwargs.pop("noise", "ellipsoid"), radius_margin=fit_kwargs.pop("radius_margin", 1.5),
                    min_std=fit_kwargs.pop("min_std", 0.0), smoothing=fit_kwargs.pop("smoothing", 0.0),
                    noise_scale=fit_kwargs.pop("noise_scale", "constant"), bound=fit_kwargs.pop("bound", "max"),
                    bound_quantile=fit_kwargs.pop("bound_quantile", None),
                    quantile_method=fit_kwargs.pop("quantile_method", "linear"))
    if fit_kwargs:
        raise ParameterTypeError(f"{owner} got unexpected keyword arguments {sorted(fit_kwargs)}.")
    for key in ("inflate", "min_std"):
        fit_opts[key] = _length_option(fit_opts[key], key, owner)
    fit_opts["smoothing"] = V.positive_float(fit_opts["smoothing"], "smoothing", owner, allow_zero=True)
    fit_opts["radius_margin"] = V.positive_float(fit_opts["radius_margin"], "radius_margin", owner)
    if fit_opts["radius_margin"] < 1.0:
        raise ValidationError(f"The 'radius_margin' parameter of {owner} must be >= 1 (the trial must explain "
                              f"itself); got {fit_opts['radius_margin']}.")
    greedy = V.flag(greedy, "greedy", owner)
    jackknife = _jackknife_mode(jackknife, owner)
    fit_opts["noise_scale"] = _noise_scale_option(fit_opts["noise_scale"], owner)
    if fit_opts["noise_scale"] == "step" and kinds == {1}:
        raise ValidationError(f"The 'noise_scale' parameter of {owner} applies to continuous trials only; got "
                              "symbol trials.")
    fit_opts["bound"], fit_opts["bound_quantile"] = _bound_options(fit_opts["bound"], fit_opts["bound_quantile"],
                                                                   owner)
    fit_opts["quantile_method"] = _quantile_method(fit_opts["quantile_method"], fit_opts["bound"], owner)
    _bound_compatible(fit_opts["bound"], fit_opts["noise_scale"], obs_noise, kinds == {1}, owner)
    trim = (fit_opts["bound_quantile"], fit_opts["min_std"], fit_opts["quantile_method"]) \
        if fit_opts["bound"] == "quantile" else None
    scaled = fit_opts["min_std"] if fit_opts["noise_scale"] == "step" else None
    if scaled is not None and obs_noise is not None:
        raise ValidationError(f"The 'obs_noise' parameter of {owner} is not defined with noise_scale='step' "
                              f"(step-scaled noise has no closed-form observation-noise model); got "
                              f"obs_noise={obs_noise!r}.")
    if obs_noise is not None:
        dims = {t.observations.shape[1] for t in trials if t.observations.ndim == 2}
        obs_noise = check_obs_noise(obs_noise, dims.pop() if len(dims) == 1 else None, owner)
    if not isinstance(fit_opts["domain"], str) or fit_opts["domain"] not in ("hull", "box"):
        raise ValidationError(f"The 'domain' parameter of {owner} must be 'hull' or 'box'; got {fit_opts['domain']!r}.")
    if not isinstance(fit_opts["noise"], str) or fit_opts["noise"] not in ("ellipsoid", "box"):
        raise ValidationError(f"The 'noise' parameter of {owner} must be 'ellipsoid' or 'box'; got {fit_opts['noise']!r}.")
    order = sorted(range(len(trials)), key=lambda i: _canonical_key(trials[i]))
    # units: the trials, or with max_segments > 1 their segments, in canonical order
    data: dict[int, _Data] = {}
    unit_trial: list[int] = []
    for i in order:
        _warn_outliers(trials[i], f"{owner}: trial {i}")
        d = _trial_data(trials[i], n_symbols, alphabet, dwell)
        try:
            _fit_data(d, where=f"trial {i}", **fit_opts)
        except DegenerateTrialError:
            if on_degenerate == "raise":
                raise
            continue
        parts = [d]
        if max_segments > 1 and d.kind == "linear":
            parts = _split_data(d, _cuts(d.X, d.Y, max_segments, split_alpha, fit_opts["min_std"]))
        for part in parts:
            data[len(unit_trial)] = part
            unit_trial.append(i)
    if not data:
        raise DegenerateTrialError(f"{owner}: no trial could be fitted.")
    groups: list[list[int]] = []
    pooled: list[_Data] = []
    for i in range(len(unit_trial)):
        best, best_p = -1, -1.0
        if merge and greedy:
            for g, pd in enumerate(pooled):
                if pd.policy != data[i].policy:
                    continue
                p = _group_pvalue(pd, data[i], fixed_point_tol, scaled, trim)
                if p > best_p:
                    best, best_p = g, p
        if best >= 0 and best_p > alpha:
            groups[best].append(i)
            pooled[best] = pooled[best].join(data[i])
        else:
            groups.append([i])
            pooled.append(data[i])
    if merge:
        groups, pooled = _merge_pass(groups, pooled, alpha, fixed_point_tol, scaled, trim)
    models, priors, sources = [], [], []
    # canonical model order: by policy, then by the canonical position of the first unit
    order_g = sorted(range(len(groups)), key=lambda g: (pooled[g].policy, min(groups[g])))
    count: dict[int, int] = {}
    inflates = {g: fit_opts["inflate"] for g in order_g}
    if jackknife and kinds == {2}:
        inflates = _jackknife_inflates(groups, pooled, data, fit_opts, pooled_margin=jackknife == "policy")
    for g in order_g:
        p = pooled[g].policy
        count[p] = count.get(p, 0) + 1
        src = sorted({unit_trial[u] for u in groups[g]})
        opts_g = dict(fit_opts, inflate=inflates[g])
        models.append(_fit_data(pooled[g], label=f"{p}.{count[p]}", where=f"group of trials {src}",
                                obs_noise=obs_noise, **opts_g))
        priors.append(len(groups[g]))
        sources.append(src)
    return ModelBank(models, priors, sources=sources)


def _merge_pass(groups, pooled, alpha, fixed_point_tol=None, scaled=None, trim=None):
    """Merge the most compatible pair of groups while the test allows (cached p-values)."""
    n = len(groups)
    alive = list(range(n))
    P = {}
    for ai, a in enumerate(alive):
        for b in alive[ai + 1:]:
            if pooled[a].policy == pooled[b].policy:
                P[(a, b)] = _group_pvalue(pooled[a], pooled[b], fixed_point_tol, scaled, trim)
    while P:
        (a, b), p = max(P.items(), key=lambda kv: (kv[1], -kv[0][0], -kv[0][1]))
        if p <= alpha:
            break
        groups[a] = groups[a] + groups[b]
        pooled[a] = pooled[a].join(pooled[b])
        alive.remove(b)
        P = {k: v for k, v in P.items() if b not in k and a not in k}
        for c in alive:
            if c != a and pooled[c].policy == pooled[a].policy:
                P[(min(a, c), max(a, c))] = _group_pvalue(pooled[min(a, c)], pooled[max(a, c)], fixed_point_tol,
                                                          scaled, trim)
    return [groups[g] for g in alive], [pooled[g] for g in alive]


# ----------------------------------------------------------------------------- how well a fitted bank generalises

@dataclass(frozen=True)
class FitReport:
    """Leave-trials-out coverage of :func:`fit_bank` (and purity of the final bank).

    Parameters
    ----------
    folds : int
        Number of folds.
    n_heldout : int
        Held-out trials scored (each trial is held out once).
    start_coverage : float
        Share of held-out trials whose first observation lies in the domain of a model
        of their policy — of their own mode (a model whose majority label is the
        trial's label) when labels are given.
    transition_coverage : float
        Share of held-out transitions that such a model explains (both points in its
        domain, residual inside its noise bound).
    trial_coverage : float
        Share of held-out trials the filter follows without emptying its context set
        (no on-empty restart; with ``obs_noise`` when given).
    accuracy : float or None
        With labels: share of held-out trials whose final most probable model has the
        trial's label.
    n_models : tuple of int
        Models of each fold's bank.
    purity : tuple of float or None
        Per model of the final bank, the share of its trials with its majority label.
    """

    folds: int
    n_heldout: int
    start_coverage: float
    transition_coverage: float
    trial_coverage: float
    accuracy: float | None
    n_models: tuple
    purity: tuple | None = None

    def with_purity(self, values: Iterable[float] | None) -> FitReport:
        """The same report with the purity filled in.

        Parameters
        ----------
        values : sequence of float or None
            One purity per model of the final bank (from :func:`purity`).

        Returns
        -------
        FitReport
            A copy with ``purity`` set.
        """
        return FitReport(self.folds, self.n_heldout, self.start_coverage, self.transition_coverage,
                         self.trial_coverage, self.accuracy, self.n_models,
                         None if values is None else tuple(float(v) for v in values))


def _labels_of(trials, labels, owner):
    if labels is None:
        return None
    if isinstance(labels, str):
        try:
            return [t.annotations[labels] for t in trials]
        except KeyError:
            raise ValidationError(f"The 'labels' parameter of {owner} names the annotation {labels!r}, which some "
                                  "trial lacks.") from None
    labels = list(labels)
    if len(labels) != len(trials):
        raise ValidationError(f"The 'labels' parameter of {owner} must give one label per trial ({len(trials)}); "
                              f"got {len(labels)}.")
    return labels


def _majority(bank, labels):
    """Majority label of each model's source trials (labels indexed like the trials the bank was fitted on)."""
    out = []
    for src in bank.sources:
        vals, counts = np.unique(np.array([labels[i] for i in src], dtype=object).astype(str), return_counts=True)
        out.append(vals[np.argmax(counts)])
    return out


def purity(bank: ModelBank, trials: TrialSet | Iterable[Trial], labels: str | Sequence[Any]) -> list[float]:
    """Per model of a fitted ``bank``: the share of its source trials that carry its majority label.

    Parameters
    ----------
    bank : ModelBank
        A bank from :func:`fit_bank` (with ``sources``).
    trials : TrialSet or sequence of Trial
        The trials it was fitted on, in the same order.
    labels : str or sequence
        An annotation key or one label per trial.

    Returns
    -------
    list of float
        One share in ``[0, 1]`` per model.

    Raises
    ------
    ValidationError
        If the bank has no sources or the labels do not fit the trials.
    """
    trials = list(trials.trials if isinstance(trials, TrialSet) else trials)
    if bank.sources is None:
        raise ValidationError("purity needs a fitted bank (one with sources).")
    labs = [str(x) for x in _labels_of(trials, labels, "purity")]
    maj = _majority(bank, labs)
    return [float(np.mean([labs[i] == m for i in src])) for src, m in zip(bank.sources, maj)]


def holdout_coverage(trials: TrialSet | Iterable[Trial], *, folds: int = 5, seed: int = 0, labels: str | Sequence[Any] | None = None,
                     obs_noise: Noise | None = None, **fit_bank_kwargs: Any) -> FitReport:
    """Leave-trials-out coverage of :func:`fit_bank`: fit on all folds but one, score the held-out trials.

    The trials of each policy are shuffled (``numpy.random.default_rng(seed)``) and dealt to
    ``folds`` folds.

    Parameters
    ----------
    trials : TrialSet or sequence of Trial
        The trials.
    folds : int, default 5
        Number of folds (``>= 2``).
    seed : int, default 0
        Seed of the fold assignment.
    labels : str or sequence, optional
        Ground-truth labels (annotation key or one per trial): coverage by the trial's
        own mode, and accuracy.
    obs_noise : Noise, optional
        Observation noise of the trials (fit and filter).
    **fit_bank_kwargs
        Passed to :func:`fit_bank`.

    Returns
    -------
    FitReport
        The coverage (without purity).

    Raises
    ------
    ValidationError
        If no held-out trial could be scored or the labels do not fit.
    """
    owner = "holdout_coverage"
    trials = list(trials.trials if isinstance(trials, TrialSet) else trials)
    folds = V.integer(folds, "folds", owner, minimum=2)
    seed = V.integer(seed, "seed", owner, minimum=0)
    labs = _labels_of(trials, labels, owner)
    labs = None if labs is None else [str(x) for x in labs]
    rng = np.random.default_rng(seed)
    fold_of = np.zeros(len(trials), dtype=np.int64)
    for p in sorted({t.policy for t in trials}):
        idx = np.array([i for i, t in enumerate(trials) if t.policy == p])
        fold_of[rng.permutation(idx)] = np.arange(idx.size) % folds
    starts = trans = trans_ok = covered = right = scored = 0
    n_models = []
    for f in range(folds):
        train = [i for i in range(len(trials)) if fold_of[i] != f]
        test = [i for i in range(len(trials)) if fold_of[i] == f]
        if not test or not train:
            continue
        bank = fit_bank([trials[i] for i in train], obs_noise=obs_noise, **fit_bank_kwargs)
        n_models.append(len(bank))
        eff = effective_bank(bank, obs_noise)
        maj = _majority(bank, [labs[i] for i in train]) if labs is not None else None
        flt = ContextFilter(bank, obs_noise=obs_noise)
        for i in test:
            tr = trials[i]
            if tr.policy not in bank.policies:
                continue
            z = tr.observations
            own = bank.policy_of == tr.policy
            if maj is not None and labs is not None:
                own = own & (np.array(maj) == labs[i])
            scored += 1
            ok = ~np.isnan(np.asarray(z, dtype=float).reshape(z.shape[0], -1)).any(axis=1)
            seen = z[ok]
            if seen.shape[0] == 0:
                continue
            starts += bool(eff.domain_membership(seen[:1])[0][own].any())
            if seen.shape[0] > 1:
                ll = eff.transition_loglik(seen)
                trans += ll.shape[0]
                trans_ok += int(np.isfinite(ll[:, own]).any(axis=1).sum())
            res = flt.run(z, tr.policy)
            covered += res.restarts.size == 0
            if maj is not None and labs is not None and res.mu is not None and res.mu[-1].max() > 0:
                # an empty final context names nothing (argmax of its zeros would credit model 0's label)
                right += maj[int(np.argmax(res.mu[-1]))] == labs[i]
    if scored == 0:
        raise ValidationError(f"{owner}: no held-out trial could be scored.")
    return FitReport(folds, scored, starts / scored, trans_ok / max(trans, 1), covered / scored,
                     None if labs is None else right / scored, tuple(n_models))


def jackknife_inflate(point_sets: Iterable[ArrayLike], domain: str = "box") -> float | None:
    """The ``inflate`` at which every set of points is covered by the others (a fraction of the points' diagonal).

    For each set ``j`` of points (one trial's observations), the domain (``"box"`` or
    ``"hull"``) of the other sets must be pushed out by ``e_j`` to hold set ``j``; returns
    ``max_j e_j / diagonal`` (``None`` for fewer than two sets).

    Parameters
    ----------
    point_sets : sequence of array_like, shape (n_j, d)
        One set of points per trial.
    domain : {"box", "hull"}
        The domain kind the margin is for.

    Returns
    -------
    float or None
        The margin as a fraction of the diagonal of all the points' bounding box.
    """
    owner = "jackknife_inflate"
    if not isinstance(domain, str) or domain not in ("box", "hull"):
        raise ValidationError(f"The 'domain' parameter of {owner} must be 'box' or 'hull'; got {domain!r}.")
    sets: list[np.ndarray] = []
    for j, p in enumerate(point_sets):
        a = V.float_array(p, f"point_sets[{j}]", owner, ndim=2, allow_nan=True)
        a = a[~np.isnan(a).any(axis=1)]                    # missing points (NaN rows) are not points
        if a.size:
            if sets and a.shape[1] != sets[0].shape[1]:
                raise ValidationError(f"The 'point_sets' parameter of {owner} must hold points of one dimension; "
                                      f"set {j} has {a.shape[1]}, the first {sets[0].shape[1]}.")
            sets.append(a)
    if len(sets) < 2:
        return None
    allp = np.vstack(sets)
    diag = float(np.linalg.norm(allp.max(axis=0) - allp.min(axis=0)))
    if diag == 0:
        return None
    need = 0.0
    for j in range(len(sets)):
        rest = np.vstack([sets[i] for i in range(len(sets)) if i != j])
        pts = sets[j]
        if domain == "box":
            lo, hi = rest.min(axis=0), rest.max(axis=0)
            e = float(np.max(np.maximum(np.maximum(lo - pts, pts - hi), 0.0)))
        else:
            try:
                hull = Polytope.from_points(rest, inflate=0.0)
            except ValidationError:
                hull = Polytope.from_points(rest, inflate=1e-9 * diag)
            e = float(max(np.max(pts @ hull.H.T - hull.h), 0.0))
        need = max(need, e)
    return need / diag


# --- issue 11: jackknife="policy" (pooled leave-one-out margins) ---------------------------------------

def _jackknife_mode(value, owner):
    """``jackknife`` is a flag or ``"policy"``; returns False, True or "policy"."""
    if isinstance(value, str):
        if value == "policy":
            return "policy"
        raise ValidationError(f"The 'jackknife' parameter of {owner} must be True, False or 'policy'; got {value!r}.")
    return V.flag(value, "jackknife", owner)


def _jackknife_inflates(groups, pooled, data, fit_opts, pooled_margin=False):
    """Per group: max(inflate, its jackknife inflate); single-trial groups get their policy's largest.

    With ``pooled_margin`` every group gets the largest jackknife inflate among its policy's groups."""
    base = fit_opts["inflate"]
    raw = {}
    for g, members in enumerate(groups):
        raw[g] = jackknife_inflate([data[i].points for i in members], fit_opts["domain"])
    out = {}
    for g in range(len(groups)):
        same = [raw[h] for h in range(len(groups)) if pooled[h].policy == pooled[g].policy and raw[h] is not None]
        if pooled_margin:
            val = max(same) if same else None
        else:
            val = raw[g] if raw[g] is not None else (max(same) if same else None)
        out[g] = base if val is None else max(base, val)
    return out

# --- end issue 11 (jackknife="policy") ------------------------------------------------------------------
