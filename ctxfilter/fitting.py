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
the most reliable fits to seed the groups — then by a hash of their observations), so the result does not depend on the order the trials are given in.
Pass 1 assigns each trial to the most compatible existing group (largest p-value above
``alpha``) or opens a new group; pass 2 repeatedly merges the most compatible pair of
groups while the test allows.  Each group is then refitted on all of its transitions
(the ML fit of all its trials together), its prior is the number of its trials, and
``ModelBank.sources`` records which trials (indices into the input) it came from.
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from . import _validate as V
from .bank import ModelBank
from .dwell import check_buckets, dwell_encode
from .domains import Box, Polytope
from .errors import OutlierWarning, ParameterTypeError, ValidationError
from .models import LinearPhaseModel, MarkovModel
from .noise import BoxTruncatedGaussian, TruncatedGaussian
from .trials import Trial, TrialSet

__all__ = ["DegenerateTrialError", "fit_model", "fit_bank", "equivalence_pvalue"]


class DegenerateTrialError(ValidationError):
    """A trial cannot be fitted: too short, constant, or rank-deficient."""


# ----------------------------------------------------------------------------- data of a trial

@dataclass
class _Data:
    """The fit-relevant data of one or more trials of one policy."""

    policy: int
    kind: str                      # "linear" | "markov"
    X: np.ndarray | None = None    # (N, d+1) design [y_t, 1]
    Y: np.ndarray | None = None    # (N, d) targets y_{t+1}
    points: np.ndarray | None = None   # (M, d) every observed point
    counts: np.ndarray | None = None   # (U, U) transition counts over the symbols of ``alphabet``
    visited: np.ndarray | None = None  # (U,) bool
    alphabet: np.ndarray | None = None  # symbol trials: the symbols seen (sorted); None: 0 … S-1 all seen
    n_symbols: int | None = None        # symbol trials: the alphabet size S

    def join(self, other: "_Data") -> "_Data":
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
    spread = float(np.std(rest))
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

def _lstsq(X, Y):
    theta, _, rank, _ = np.linalg.lstsq(X, Y, rcond=None)
    return theta, rank


def _fit_data(data: _Data, *, domain="hull", inflate=0.05, noise="ellipsoid", radius_margin=1.5,
              min_std=0.0, smoothing=0.0, label=None, where="fit_model") -> LinearPhaseModel | MarkovModel:
    if data.kind == "markov":
        C = data.counts
        if C.sum() == 0:
            raise DegenerateTrialError(f"{where}: the trial has no transition between two observed symbols.")
        W = np.where(C > 0, C + smoothing, 0.0)
        rows = W.sum(axis=1, keepdims=True)
        P = np.divide(W, rows, out=np.zeros_like(W), where=rows > 0)
        if data.alphabet is not None:       # back from the symbols seen to the whole alphabet, as sparse rows
            a = data.alphabet
            i, j = np.nonzero(P)
            full = sparse.csr_array((P[i, j], (a[i], a[j])), shape=(data.n_symbols, data.n_symbols))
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
    A = theta[:d].T
    b = theta[d]
    R = Y - X @ theta
    cov = R.T @ R / N
    if min_std > 0:
        cov = cov + np.eye(d) * min_std ** 2
    eig = np.linalg.eigvalsh(0.5 * (cov + cov.T))
    if not eig.min() > 1e-14 * max(1.0, eig.max()):
        raise DegenerateTrialError(f"{where}: the residuals are (numerically) noise-free or confined to a subspace "
                                   f"(covariance eigenvalues {eig}); pass min_std > 0 to fit a noise floor.")
    cov = 0.5 * (cov + cov.T)
    if noise == "ellipsoid":
        L = np.linalg.cholesky(cov)
        Z = np.linalg.solve(L, R.T)
        maha = float(np.sqrt(np.max(np.sum(Z * Z, axis=0))))
        nz = TruncatedGaussian(cov, max(maha, 1e-3) * radius_margin)
    elif noise == "box":
        std = np.sqrt(np.diag(cov))
        half = np.maximum(np.max(np.abs(R), axis=0), 1e-3 * std) * radius_margin
        nz = BoxTruncatedGaussian(std, half)
    else:
        raise ValidationError(f"The 'noise' parameter of {where} must be 'ellipsoid' or 'box'; got {noise!r}.")
    pts = data.points
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = inflate * float(np.linalg.norm(hi - lo))
    if domain == "hull":
        dom = Polytope.from_points(pts, inflate=pad)
    elif domain == "box":
        dom = Box(lo - pad, hi + pad)
    else:
        raise ValidationError(f"The 'domain' parameter of {where} must be 'hull' or 'box'; got {domain!r}.")
    model = LinearPhaseModel(A, b, nz, dom, policy=data.policy, label=label)
    # the fit must explain its own data: guard against rounding at the noise boundary
    bad = ~np.isfinite(model.logpdf(X[:, :d], Y))
    if bad.any():
        grow = 1.0 + 1e-9
        for _ in range(60):
            nz = TruncatedGaussian(cov, nz.radius * grow) if noise == "ellipsoid" else \
                BoxTruncatedGaussian(nz.std, nz.half_width * grow)
            model = LinearPhaseModel(A, b, nz, dom, policy=data.policy, label=label)
            if np.all(np.isfinite(model.logpdf(X[:, :d], Y))):
                break
            grow *= 2.0
    return model


def fit_model(trial: Trial, *, domain: str = "hull", inflate: float = 0.05, noise: str = "ellipsoid",
              radius_margin: float = 1.5, min_std: float = 0.0, smoothing: float = 0.0,
              n_symbols: int | None = None, label: str | None = None, dwell: int | None = None):
    """The maximum-likelihood model of one trial (see the module notes).

    Parameters
    ----------
    trial : Trial
    domain : {"hull", "box"}
    inflate : float
        Domain margin as a fraction of the diagonal of the points' bounding box.
    noise : {"ellipsoid", "box"}
    radius_margin : float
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

    Raises
    ------
    DegenerateTrialError
        Too few transitions, rank-deficient design, noise-free residuals.
    """
    if not isinstance(trial, Trial):
        raise ParameterTypeError(f"The 'trial' parameter of fit_model must be a Trial; got {type(trial).__name__}.")
    inflate = V.positive_float(inflate, "inflate", "fit_model", allow_zero=True)
    radius_margin = V.positive_float(radius_margin, "radius_margin", "fit_model")
    if radius_margin < 1.0:
        raise ValidationError(f"The 'radius_margin' parameter of fit_model must be >= 1 (the trial must explain "
                              f"itself); got {radius_margin}.")
    min_std = V.positive_float(min_std, "min_std", "fit_model", allow_zero=True)
    smoothing = V.positive_float(smoothing, "smoothing", "fit_model", allow_zero=True)
    if n_symbols is not None:
        n_symbols = V.integer(n_symbols, "n_symbols", "fit_model", minimum=1, maximum=V.MAX_SYMBOLS)
    if domain not in ("hull", "box"):
        raise ValidationError(f"The 'domain' parameter of fit_model must be 'hull' or 'box'; got {domain!r}.")
    if noise not in ("ellipsoid", "box"):
        raise ValidationError(f"The 'noise' parameter of fit_model must be 'ellipsoid' or 'box'; got {noise!r}.")
    dwell = check_buckets(dwell, "fit_model")
    if dwell is not None and trial.observations.ndim != 1:
        raise ValidationError("The 'dwell' parameter of fit_model applies to symbol trials only; got a continuous "
                              "trial.")
    alphabet = _seen_symbols([trial], dwell) if trial.observations.ndim == 1 else None
    _warn_outliers(trial, "fit_model")
    return _fit_data(_trial_data(trial, n_symbols, alphabet, dwell), domain=domain, inflate=inflate, noise=noise,
                     radius_margin=radius_margin, min_std=min_std, smoothing=smoothing, label=label)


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
    """p-value of the test that one model produced both trials (see the module notes)."""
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


def fit_bank(trials, *, merge: bool = True, alpha: float = 1e-3, on_degenerate: str = "raise",
             n_symbols: int | None = None, dwell: int | None = None, **fit_kwargs) -> ModelBank:
    """One model per trial, redundant models merged; returns a :class:`ModelBank`.

    Parameters
    ----------
    trials : TrialSet or sequence of Trial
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
    **fit_kwargs
        Passed to the model fit (``domain``, ``inflate``, ``noise``, ``radius_margin``,
        ``min_std``, ``smoothing``).

    The bank's ``priors`` are the numbers of trials behind each model and
    ``sources[k]`` the indices (into ``trials``) of model ``k``'s trials.
    """
    owner = "fit_bank"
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
    kinds = {t.observations.ndim for t in trials}
    if len(kinds) > 1:
        raise ValidationError(f"The 'trials' parameter of {owner} mixes continuous and symbol trials.")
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
    alphabet = _seen_symbols(trials, dwell) if kinds == {1} else None
    fit_opts = dict(domain=fit_kwargs.pop("domain", "hull"), inflate=fit_kwargs.pop("inflate", 0.05),
                    noise=fit_kwargs.pop("noise", "ellipsoid"), radius_margin=fit_kwargs.pop("radius_margin", 1.5),
                    min_std=fit_kwargs.pop("min_std", 0.0), smoothing=fit_kwargs.pop("smoothing", 0.0))
    if fit_kwargs:
        raise ParameterTypeError(f"{owner} got unexpected keyword arguments {sorted(fit_kwargs)}.")
    for key in ("inflate", "min_std", "smoothing"):
        fit_opts[key] = V.positive_float(fit_opts[key], key, owner, allow_zero=True)
    fit_opts["radius_margin"] = V.positive_float(fit_opts["radius_margin"], "radius_margin", owner)
    if fit_opts["radius_margin"] < 1.0:
        raise ValidationError(f"The 'radius_margin' parameter of {owner} must be >= 1 (the trial must explain "
                              f"itself); got {fit_opts['radius_margin']}.")
    if fit_opts["domain"] not in ("hull", "box"):
        raise ValidationError(f"The 'domain' parameter of {owner} must be 'hull' or 'box'; got {fit_opts['domain']!r}.")
    if fit_opts["noise"] not in ("ellipsoid", "box"):
        raise ValidationError(f"The 'noise' parameter of {owner} must be 'ellipsoid' or 'box'; got {fit_opts['noise']!r}.")
    order = sorted(range(len(trials)), key=lambda i: _canonical_key(trials[i]))
    data = {}
    for i in order:
        _warn_outliers(trials[i], f"{owner}: trial {i}")
        d = _trial_data(trials[i], n_symbols, alphabet, dwell)
        try:
            _fit_data(d, where=f"trial {i}", **fit_opts)
        except DegenerateTrialError:
            if on_degenerate == "raise":
                raise
            continue
        data[i] = d
    if not data:
        raise DegenerateTrialError(f"{owner}: no trial could be fitted.")
    groups: list[list[int]] = []
    pooled: list[_Data] = []
    for i in (j for j in order if j in data):
        best, best_p = -1, -1.0
        if merge:
            for g, pd in enumerate(pooled):
                if pd.policy != data[i].policy:
                    continue
                p = _pvalue(pd, data[i])
                if p > best_p:
                    best, best_p = g, p
        if best >= 0 and best_p > alpha:
            groups[best].append(i)
            pooled[best] = pooled[best].join(data[i])
        else:
            groups.append([i])
            pooled.append(data[i])
    if merge:
        groups, pooled = _merge_pass(groups, pooled, alpha)
    models, priors, sources = [], [], []
    # canonical model order: by policy, then by the canonical position of the first trial
    rank = {i: r for r, i in enumerate(order)}
    order_g = sorted(range(len(groups)), key=lambda g: (pooled[g].policy, min(rank[i] for i in groups[g])))
    count = {}
    for g in order_g:
        p = pooled[g].policy
        count[p] = count.get(p, 0) + 1
        models.append(_fit_data(pooled[g], label=f"{p}.{count[p]}", where=f"group of trials {sorted(groups[g])}",
                                **fit_opts))
        priors.append(len(groups[g]))
        sources.append(sorted(groups[g]))
    return ModelBank(models, priors, sources=sources)


def _merge_pass(groups, pooled, alpha):
    """Merge the most compatible pair of groups while the test allows (cached p-values)."""
    n = len(groups)
    alive = list(range(n))
    P = {}
    for ai, a in enumerate(alive):
        for b in alive[ai + 1:]:
            if pooled[a].policy == pooled[b].policy:
                P[(a, b)] = _pvalue(pooled[a], pooled[b])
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
                P[(min(a, c), max(a, c))] = _pvalue(pooled[min(a, c)], pooled[max(a, c)])
    return [groups[g] for g in alive], [pooled[g] for g in alive]
