r"""Bounded noise distributions for the phase-space models.

Each class is an immutable value with ``logpdf(w)`` (``-inf`` outside the support),
``contains(w)``, ``sample(size, rng)``, and the exact ``mean`` and ``cov`` of the
truncated distribution.  Supports are closed.  Normalising constants are computed once,
in log space, at construction.

* :class:`TruncatedGaussian` — ``N(0, cov)`` restricted to the ellipsoid
  ``wᵀ cov⁻¹ w <= radius²``; its mass is the chi-square CDF ``F_d(radius²)``:

  .. math:: \log p(w) = -\tfrac12 wᵀΣ^{-1}w - \tfrac d2\log 2π - \tfrac12\log|Σ| - \log F_d(r^2)

* :class:`BoxTruncatedGaussian` — independent ``N(0, std_i²)`` truncated to
  ``|w_i| <= half_width_i``.
* :class:`UniformNoise` — uniform on the box ``|w_i| <= half_width_i``.

Each is additive noise of one scale.  Noise whose scale grows with the step (the
residual ``w = s u`` with ``u`` from one of these and ``s = 1 + κ ‖(A − I) y + b‖``) is a
property of the model, since ``s`` depends on where it is applied:
:class:`~ctxfilter.LinearPhaseModel` ``(..., step_scale=κ)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from . import _kernels as K
from . import _validate as V
from ._packing import pack_linear
from .errors import ValidationError

__all__ = ["Noise", "TruncatedGaussian", "BoxTruncatedGaussian", "UniformNoise"]

_LOG2PI = float(np.log(2.0 * np.pi))


def _log_chi2_cdf(x: float, d: int) -> float:
    """log F_d(x) for the chi-square distribution, accurate in both tails."""
    from scipy import special      # loaded on first use: it costs more than a third of `import ctxfilter`

    a, y = d / 2.0, x / 2.0
    p = special.gammainc(a, y)
    if p < 0.5:
        if p > 1e-280:
            return float(np.log(p))
        # deep lower tail (p subnormal or 0): the series of the regularised lower incomplete gamma,
        # P(a, y) = y^a e^{-y} / Γ(a + 1) · Σ_k y^k / ((a + 1) … (a + k)), summed in log space
        # (here y < a + 1 by far, so the terms fall at once)
        term, tot = 1.0, 1.0
        for k in range(1, 200):
            term *= y / (a + k)
            tot += term
            if term < 1e-17 * tot:
                break
        return float(a * np.log(y) - y - special.gammaln(a + 1.0) + np.log(tot)) if y > 0 else -np.inf
    return float(np.log1p(-special.gammaincc(a, y)))


def _log_sym_mass(a: np.ndarray) -> np.ndarray:
    """log(Φ(a) − Φ(−a)) for a > 0, accurate for small and large a."""
    from scipy import special

    a = np.asarray(a, dtype=float)
    small = a < 1.0
    out = np.empty_like(a)
    out[small] = np.log(special.erf(a[small] / np.sqrt(2.0)))
    out[~small] = np.log1p(-special.erfc(a[~small] / np.sqrt(2.0)))
    return out


class Noise(V.ArrayValue):
    """Base class of bounded noise distributions.

    Not instantiated directly: use :class:`TruncatedGaussian`,
    :class:`BoxTruncatedGaussian` or :class:`UniformNoise`.  Every subclass is an
    immutable value with a closed, bounded (or, for ``radius=inf``, unbounded) support.

    Attributes
    ----------
    dim : int
        Dimension ``d`` of the noise vectors.
    kind : str
        Tag of the distribution in saved files (``"ellipsoid"``, ``"box_gaussian"``,
        ``"uniform"``).
    log_norm : float
        Log normalising constant of the truncated density (computed once).

    See Also
    --------
    LinearPhaseModel : the model whose additive noise this is.
    """

    kind: str = ""
    dim: int

    def _sample(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """``count`` draws as a ``(count, d)`` array (each subclass has its own sampler)."""
        raise NotImplementedError

    @property
    def mean(self) -> np.ndarray:
        """Mean of the noise (zero: every support here is symmetric)."""
        return np.zeros(self.dim)

    @property
    def cov(self) -> np.ndarray:
        """Covariance of the truncated distribution (exact)."""
        raise NotImplementedError

    def _packed(self):
        if getattr(self, "_packed_cache", None) is None:
            d = self.dim
            object.__setattr__(self, "_packed_cache",
                               pack_linear([(np.zeros((d, d)), np.zeros(d), self, None)], d))
        return self._packed_cache

    def logpdf(self, w: ArrayLike) -> float | np.ndarray:
        """Log-density of the truncated distribution.

        Parameters
        ----------
        w : array_like, shape (d,) or (N, d)
            One noise vector or ``N`` of them.

        Returns
        -------
        float or numpy.ndarray, shape (N,)
            ``log p(w)``; ``-inf`` outside the (closed) support.

        Raises
        ------
        ValidationError
            If ``w`` is not of shape ``(d,)`` or ``(N, d)`` or is not finite.
        """
        return self._logpdf(w, f"{type(self).__name__}.logpdf")

    def _logpdf(self, w, owner: str) -> float | np.ndarray:
        W, single = V.points(w, self.dim, owner, "w")
        pk = self._packed()
        out = np.empty((W.shape[0], 1))
        K.linear_loglik_pairs(pk.P, pk.d, pk.m, pk.flags, np.zeros_like(W), W, out)
        return float(out[0, 0]) if single else out[:, 0]

    def contains(self, w: ArrayLike) -> bool | np.ndarray:
        """Whether ``w`` lies in the (closed) support.

        Parameters
        ----------
        w : array_like, shape (d,) or (N, d)
            One noise vector or ``N`` of them.

        Returns
        -------
        bool or numpy.ndarray of bool, shape (N,)
            ``True`` where ``log p(w) > -inf``.
        """
        lp = self._logpdf(w, f"{type(self).__name__}.contains")
        return bool(np.isfinite(lp)) if np.ndim(lp) == 0 else np.isfinite(lp)

    def sample(self, size: int | tuple[int, ...] | None = None, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """Draw noise vectors from the truncated distribution (exact, no rejection loop).

        Parameters
        ----------
        size : int or tuple of int, optional
            Number (or shape) of draws; ``None`` draws one vector.
        rng : numpy.random.Generator or int, optional
            Source of randomness, or a seed for a new Generator.

        Returns
        -------
        numpy.ndarray, shape (d,) or size + (d,)
            The draws; every one lies in the support.

        Raises
        ------
        ParameterTypeError
            If ``rng`` is neither a Generator, an int nor ``None``, or ``size`` is not
            an int or tuple of ints.
        """
        rng = V.rng_from(rng, owner=f"{type(self).__name__}.sample")
        shape = V.size_tuple(size, f"{type(self).__name__}.sample")
        count = int(np.prod(shape)) if shape else 1
        out = self._sample(count, rng)
        # samples land in the support under the kernel's own arithmetic
        bad = ~np.isfinite(self.logpdf(out))
        if bad.any():
            out[bad] = 0.0
        return out.reshape(shape + (self.dim,)) if shape else out[0]



class TruncatedGaussian(Noise):
    r"""Gaussian ``N(0, cov)`` truncated to the ellipsoid ``wᵀ cov⁻¹ w <= radius²``.

    Parameters
    ----------
    cov : array_like, shape (d, d)
        Symmetric positive definite covariance of the untruncated Gaussian.
    radius : float
        Mahalanobis radius of the support (``> 0``; ``inf`` gives the plain Gaussian,
        which is unbounded and then never rules a model out by itself).

    Attributes
    ----------
    cov_matrix : numpy.ndarray, shape (d, d)
        The ``cov`` given (that of the untruncated Gaussian).
    radius : float
        Mahalanobis radius ``r`` of the support.
    log_mass : float
        ``log F_d(r²)``, the log of the Gaussian mass inside the support.

    Raises
    ------
    ValidationError
        If ``cov`` is not a finite symmetric positive definite matrix with eigenvalues
        in ``[1e-300, 1e300]``, ``radius`` is not positive, or the truncated mass
        underflows.

    See Also
    --------
    BoxTruncatedGaussian, UniformNoise

    Notes
    -----
    With :math:`Σ` = ``cov`` and :math:`r` = ``radius``, the density on the support
    :math:`\{w : wᵀΣ^{-1}w \le r^2\}` is

    .. math:: p(w) = \frac{\mathcal N(w; 0, Σ)}{F_d(r^2)},

    where :math:`F_d` is the chi-square CDF with :math:`d` degrees of freedom, and the
    covariance of the truncated distribution (property :attr:`cov`) is
    :math:`Σ\, F_{d+2}(r^2) / F_d(r^2)`.

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter import TruncatedGaussian
    >>> w = TruncatedGaussian(np.eye(2), radius=2.0)
    >>> bool(w.contains([1.0, 1.0])), bool(w.contains([2.0, 1.0]))
    (True, False)
    >>> w.sample(3, rng=0).shape
    (3, 2)
    """

    kind = "ellipsoid"

    def __init__(self, cov: ArrayLike, radius: float) -> None:
        owner = "TruncatedGaussian"
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):   # 1e308 entries: refused below, by name
            cov_arr, L = V.spd_matrix(cov, "cov", owner, scalar_ok=True)
            Linv = np.tril(np.linalg.inv(L))
            # the eigenvalues lie in [1 / ||L^-1||_F^2, trace]: only near the limits are they computed
            inside = float(np.trace(cov_arr)) <= VAR_MAX and float(np.sum(Linv * Linv)) * VAR_MIN <= 1.0
            ev = None if inside else np.linalg.eigvalsh(cov_arr)
        if ev is not None and (ev.min() < VAR_MIN or ev.max() > VAR_MAX):
            raise ValidationError(f"The 'cov' parameter of {owner} must have eigenvalues in [{VAR_MIN:g}, "
                                  f"{VAR_MAX:g}] (standard deviations in [{SCALE_MIN:g}, {SCALE_MAX:g}]); got "
                                  f"{ev.min():.3g} to {ev.max():.3g}.")
        r = V.positive_float(radius, "radius", owner, allow_inf=True)
        self.cov_matrix, self.radius, self.dim = cov_arr, r, cov_arr.shape[0]
        Linv.setflags(write=False)
        self._L, self._Linv = L, Linv
        d = self.dim
        self.log_mass = 0.0 if np.isinf(r) else _log_chi2_cdf(r * r, d)
        if not np.isfinite(self.log_mass):
            raise ValidationError(f"The 'radius' parameter of TruncatedGaussian is too small: the truncated mass "
                                  f"underflows (radius={r!r}, d={d}).")
        self.log_norm = -0.5 * d * _LOG2PI - float(np.sum(np.log(np.diag(L)))) - self.log_mass

    @property
    def cov(self) -> np.ndarray:
        """Covariance of the truncated distribution, shape ``(d, d)`` (exact)."""
        d, r = self.dim, self.radius
        if np.isinf(r):
            return self.cov_matrix.copy()
        # E[R² | R² <= r²] / d with R² ~ chi²_d:  F_{d+2}(r²) / F_d(r²)
        ratio = np.exp(_log_chi2_cdf(r * r, d + 2) - self.log_mass)
        return self.cov_matrix * ratio

    def _pack(self):
        d = self.dim
        return {"Linv": self._Linv, "r2": self.radius ** 2, "nh": np.full(d, np.inf), "logc": self.log_norm}

    def _state(self):
        return {"kind": self.kind}, {"cov": self.cov_matrix, "radius": np.array(self.radius)}

    def _sample(self, count, rng):
        d, r = self.dim, self.radius
        g = rng.standard_normal((count, d))
        if not np.isinf(r):
            # exact: direction uniform, squared radius from chi²_d truncated at r²
            from scipy import special

            g /= np.linalg.norm(g, axis=1, keepdims=True)
            top = special.gammainc(d / 2.0, r * r / 2.0)
            u = rng.uniform(0.0, top, size=count)
            r2 = 2.0 * special.gammaincinv(d / 2.0, u)
            g *= np.sqrt(np.minimum(r2, r * r))[:, None]
        return g @ self._L.T

    def __repr__(self):
        return f"TruncatedGaussian(cov={self.cov_matrix.tolist()}, radius={self.radius!r})"

    def __str__(self):
        return f"N(0, Σ) truncated to Mahalanobis radius {self.radius:.4g} (d={self.dim})"


SCALE_MIN, SCALE_MAX = 1e-150, 1e150     # noise scales whose squares (the variances) are normal float64
VAR_MIN, VAR_MAX = 1e-300, 1e300


def _check_scale(values: np.ndarray, name: str, owner: str) -> None:
    bad = (values < SCALE_MIN) | (values > SCALE_MAX)
    if np.any(bad):
        raise ValidationError(f"The {name!r} parameter of {owner} must lie in [{SCALE_MIN:g}, {SCALE_MAX:g}] "
                              f"(its square, a variance, must be a normal float64); got "
                              f"{values[bad].tolist()[:4]}.")


def _box_var_series(a: np.ndarray) -> np.ndarray:
    """``Var / h²`` of a standard normal truncated to ``[−a, a]``, for ``a < 1``, by its power series in ``a²``
    (the terms fall factorially; 24 reach below one ulp for ``a < 1``)."""
    with np.errstate(under="ignore"):
        u = a * a
    num = np.zeros_like(a)
    den = np.zeros_like(a)
    c = np.ones_like(a)
    for k in range(24):
        num += c / (2 * k + 3)
        den += c / (2 * k + 1)
        with np.errstate(under="ignore"):
            c = c * (-0.5 * u) / (k + 1)
    return num / den


class BoxTruncatedGaussian(Noise):
    r"""Independent ``N(0, std_i²)`` coordinates, each truncated to ``[-half_width_i, half_width_i]``.

    Parameters
    ----------
    std : array_like, shape (d,)
        Standard deviations (``> 0``).
    half_width : array_like, shape (d,)
        Half-widths of the box support (``> 0``).

    Raises
    ------
    ValidationError
        If ``std`` and ``half_width`` are empty, of different shapes, outside
        ``[1e-150, 1e150]`` (their squares must be normal floats), ``half_width`` is more
        than 1e150 standard deviations, or the truncated mass underflows.

    See Also
    --------
    TruncatedGaussian, UniformNoise

    Notes
    -----
    With :math:`σ_i` = ``std[i]`` and :math:`h_i` = ``half_width[i]``,

    .. math:: p(w) = \prod_{i=1}^d \frac{\mathcal N(w_i; 0, σ_i^2)}{Φ(h_i/σ_i) - Φ(-h_i/σ_i)},
              \qquad |w_i| \le h_i,

    and the variance of coordinate :math:`i` (diagonal of :attr:`cov`) is
    :math:`σ_i^2 \bigl(1 - 2 a_i φ(a_i) / (Φ(a_i) - Φ(-a_i))\bigr)` with :math:`a_i = h_i/σ_i`.

    Examples
    --------
    >>> from ctxfilter import BoxTruncatedGaussian
    >>> w = BoxTruncatedGaussian(std=[1.0, 0.5], half_width=[2.0, 1.0])
    >>> bool(w.contains([1.9, -0.9])), bool(w.contains([0.0, 1.1]))
    (True, False)
    """

    kind = "box_gaussian"

    def __init__(self, std: ArrayLike, half_width: ArrayLike) -> None:
        owner = "BoxTruncatedGaussian"
        s = V.float_array(std, "std", owner, ndim=1, scalar_ok=True)
        h = V.float_array(half_width, "half_width", owner, ndim=1, scalar_ok=True)
        if s.size == 0 or s.shape != h.shape:
            raise ValidationError(f"The 'std' and 'half_width' parameters of {owner} must be non-empty and of the same "
                                  f"shape; got {s.shape} and {h.shape}.")
        if np.any(s <= 0):
            raise ValidationError(f"The 'std' parameter of {owner} must be positive; got {s}.")
        if np.any(h <= 0):
            raise ValidationError(f"The 'half_width' parameter of {owner} must be positive; got {h}.")
        _check_scale(s, "std", owner)
        _check_scale(h, "half_width", owner)
        self.std, self.half_width, self.dim = s, h, s.size
        a = h / s
        if np.any(a > SCALE_MAX):      # (w / std)^2 must stay finite inside the box (review 12 #4)
            raise ValidationError(f"The 'half_width' parameter of {owner} must be at most {SCALE_MAX:g} standard "
                                  f"deviations ('half_width' / 'std'); got {a[a > SCALE_MAX].tolist()[:4]}.")
        self._log_masses = _log_sym_mass(a)
        if not np.all(np.isfinite(self._log_masses)):
            raise ValidationError(f"The 'half_width' parameter of {owner} is too small relative to 'std': "
                                  "the truncated mass underflows.")
        self.log_norm = float(np.sum(-0.5 * _LOG2PI - np.log(s) - self._log_masses))

    @property
    def cov(self) -> np.ndarray:
        r"""Covariance of the truncated distribution, shape ``(d, d)`` (diagonal, exact).

        Per coordinate :math:`\sigma^2 \bigl(1 - 2 a \varphi(a) / (2\Phi(a) - 1)\bigr)` with
        :math:`a = h / \sigma`; for :math:`a < 1` the power series
        :math:`h^2 \sum_k c_k a^{2k} / (2k + 3) \big/ \sum_k c_k a^{2k} / (2k + 1)`,
        :math:`c_k = (-1/2)^k / k!`, which keeps every bit where the closed form cancels (it
        tends to the uniform :math:`h^2 / 3`).
        """
        a = self.half_width / self.std
        small = a < 1.0
        var = np.empty_like(a)
        big = ~small
        with np.errstate(under="ignore", over="ignore"):
            phi = np.exp(-0.5 * a[big] ** 2) / np.sqrt(2 * np.pi)
            aphi = np.where(phi > 0, a[big] * phi, 0.0)      # a = 1e300: phi is 0, a φ(a) too
        var[big] = self.std[big] ** 2 * (1.0 - 2.0 * aphi / np.exp(self._log_masses[big]))
        var[small] = self.half_width[small] ** 2 * _box_var_series(a[small])
        return np.diag(var)

    def _pack(self):
        return {"Linv": np.diag(1.0 / self.std), "r2": np.inf, "nh": self.half_width, "logc": self.log_norm}

    def _state(self):
        return {"kind": self.kind}, {"std": self.std, "half_width": self.half_width}

    def _sample(self, count, rng):
        from scipy import stats

        a = self.half_width / self.std
        z = stats.truncnorm.rvs(-a, a, size=(count, self.dim), random_state=rng)
        return z * self.std

    def __repr__(self):
        return f"BoxTruncatedGaussian(std={self.std.tolist()}, half_width={self.half_width.tolist()})"

    def __str__(self):
        return f"N(0, diag(std²)) truncated to |w_i| ≤ {np.array2string(self.half_width, precision=4)}"


class UniformNoise(Noise):
    r"""Uniform noise on the box ``|w_i| <= half_width_i``.

    Parameters
    ----------
    half_width : array_like, shape (d,)
        Half-widths of the box support (``> 0``).

    Raises
    ------
    ValidationError
        If ``half_width`` is empty, not finite, or outside ``[1e-150, 1e150]``.

    See Also
    --------
    TruncatedGaussian, BoxTruncatedGaussian

    Notes
    -----
    .. math:: p(w) = \prod_{i=1}^d \frac{1}{2 h_i}, \qquad |w_i| \le h_i,
              \qquad \operatorname{Cov}(w) = \operatorname{diag}(h_i^2 / 3).

    Examples
    --------
    >>> from ctxfilter import UniformNoise
    >>> w = UniformNoise([0.5, 0.5])
    >>> round(float(w.logpdf([0.1, -0.2])), 6)   # log(1 / (1 * 1))
    0.0
    """

    kind = "uniform"

    def __init__(self, half_width: ArrayLike) -> None:
        owner = "UniformNoise"
        h = V.float_array(half_width, "half_width", owner, ndim=1, scalar_ok=True)
        if h.size == 0 or np.any(h <= 0):
            raise ValidationError(f"The 'half_width' parameter of {owner} must be non-empty and positive; got {h}.")
        _check_scale(h, "half_width", owner)
        self.half_width, self.dim = h, h.size
        self.log_norm = -float(np.sum(np.log(2.0 * h)))

    @property
    def cov(self) -> np.ndarray:
        """Covariance ``diag(half_width² / 3)``, shape ``(d, d)``."""
        return np.diag(self.half_width ** 2 / 3.0)

    def _pack(self):
        d = self.dim
        return {"Linv": np.zeros((d, d)), "r2": np.inf, "nh": self.half_width, "logc": self.log_norm}

    def _state(self):
        return {"kind": self.kind}, {"half_width": self.half_width}

    def _sample(self, count, rng):
        return rng.uniform(-self.half_width, self.half_width, size=(count, self.dim))

    def __repr__(self):
        return f"UniformNoise(half_width={self.half_width.tolist()})"

    def __str__(self):
        return f"uniform on |w_i| ≤ {np.array2string(self.half_width, precision=4)}"


def noise_from_state(meta: dict, arrays: dict) -> Noise:
    kind = meta.get("kind")
    if kind == "ellipsoid":
        return TruncatedGaussian(arrays["cov"], float(np.asarray(arrays["radius"]).reshape(())))
    if kind == "box_gaussian":
        return BoxTruncatedGaussian(arrays["std"], arrays["half_width"])
    if kind == "uniform":
        return UniformNoise(arrays["half_width"])
    raise ValidationError(f"Unknown noise kind {kind!r}.")
