r"""Stochastic observation models: the elements of a model bank.

:class:`LinearPhaseModel` — a locally linear phase-space model

.. math:: y_{t+1} = A y_t + b + w_t, \qquad w_t \sim \text{noise (bounded)}, \quad y_t, y_{t+1} \in D

:class:`MarkovModel` — a Markov chain over observation symbols with a domain of allowed
symbols.

Both are immutable values, validated at construction, with ``logpdf(y, y_next)``
(``-inf`` when the transition is impossible under the model), ``contains(y)`` (domain
membership), ``sample(y0, n_steps, rng)``, and a ``policy`` (the controller whose
behaviour the model describes) and ``label``.
"""

from __future__ import annotations

import numbers
from types import EllipsisType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:                     # for the annotations only: scipy.sparse is imported on first use
    from scipy import sparse

from . import _kernels as K
from . import _validate as V
from ._packing import pack_linear
from .domains import Domain, domain_from_state
from .errors import ParameterTypeError, ValidationError
from .noise import Noise, noise_from_state

_KAPPA_MAX = 1e150

__all__ = ["LinearPhaseModel", "MarkovModel"]


def _check_policy(policy, owner):
    if isinstance(policy, bool) or not isinstance(policy, numbers.Integral):
        raise ParameterTypeError(f"The 'policy' parameter of {owner} must be a non-negative integer; "
                                 f"got {policy!r} ({type(policy).__name__}).")
    if not 0 <= policy < 2 ** 63:
        raise ValidationError(f"The 'policy' parameter of {owner} must be a non-negative integer below 2**63; "
                              f"got {policy}.")
    return int(policy)


def _check_label(label, owner):
    if label is not None and not isinstance(label, str):
        raise ParameterTypeError(f"The 'label' parameter of {owner} must be a string or None; got {type(label).__name__}.")
    return label


class LinearPhaseModel:
    r"""Locally linear stochastic phase-space model ``y' = A y + b + w`` on a domain.

    Parameters
    ----------
    A : array_like, shape (d, d)
        Transition matrix.
    b : array_like, shape (d,)
        Offset; the model's fixed point (when ``I - A`` is invertible) is
        ``(I - A)⁻¹ b``.
    noise : Noise
        Bounded noise: :class:`TruncatedGaussian`, :class:`BoxTruncatedGaussian` or
        :class:`UniformNoise`, of dimension ``d``.
    domain : Domain
        :class:`Box`, :class:`Polytope` or :class:`Ellipsoid` of dimension ``d``.
    policy : int
        The controller this model belongs to.
    label : str, optional
        A name for displays (e.g. ``"A"``).
    step_scale : float, default 0.0
        Slope ``κ >= 0`` of step-scaled (heteroscedastic) noise: the residual is
        ``w = s u`` with ``u`` from ``noise`` and ``s = 1 + κ ‖(A − I) y + b‖``, the
        noise grows with the length of the model's predicted step (see Notes).  ``0``
        (default) is the additive noise of the paper, unchanged.

    Raises
    ------
    ParameterTypeError
        If ``noise`` or ``domain`` is of the wrong type, ``policy`` is not a
        non-negative integer, ``label`` not a string, or ``step_scale`` not a number.
    ValidationError
        If ``A``, ``b``, the noise and the domain do not share one dimension ``d``, an
        array is not finite, or ``step_scale`` is negative or above 1e150.

    See Also
    --------
    MarkovModel : the model of a symbol stream.
    ModelBank : the models of all controllers, the input of the filter.

    Notes
    -----
    The model describes the closed-loop phase-space behaviour of one controller in one
    context (Coelho & Grupen 1998):

    .. math:: y_{t+1} = A y_t + b + w_t, \qquad w_t \sim p_w \text{ (bounded support } W),
              \qquad y_t, y_{t+1} \in D .

    ``logpdf(y, y_next)`` is the noise log-density of the residual,

    .. math:: \log p(y_{t+1} \mid y_t) = \begin{cases}
              \log p_w(y_{t+1} - A y_t - b) & y_t, y_{t+1} \in D,\ y_{t+1} - A y_t - b \in W \\
              -\infty & \text{otherwise,} \end{cases}

    so a transition the model cannot produce rules it out (the set-membership test of
    :class:`ContextFilter`).

    With ``step_scale`` :math:`κ > 0` the noise is heteroscedastic: its scale grows with
    the predicted step :math:`g(y) = (A - I) y + b`,

    .. math:: w_t = s(y_t)\, u_t, \qquad s(y) = 1 + κ \lVert g(y) \rVert_2, \qquad
              u_t \sim p_w,

    so the transition density is the proper density

    .. math:: \log p(y_{t+1} \mid y_t) = \log p_w\!\left(\frac{y_{t+1} - A y_t - b}{s(y_t)}\right)
              - d \log s(y_t)

    on :math:`y_{t+1} \in D` and :math:`(y_{t+1} - A y_t - b) / s(y_t) \in W`
    (membership: the residual divided by the scale lies in the bound), and
    :math:`-\infty` otherwise.  A large step gets a wide bound, a step near the fixed
    point a narrow one: one model's bound is no longer set by its largest step alone.

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter import Box, LinearPhaseModel, UniformNoise
    >>> m = LinearPhaseModel(A=0.5 * np.eye(2), b=[1.0, 0.0], noise=UniformNoise([0.1, 0.1]),
    ...                      domain=Box([-5, -5], [5, 5]), label="A")
    >>> m.mean_next([2.0, 2.0])
    array([2., 1.])
    >>> bool(np.isfinite(m.logpdf([2.0, 2.0], [2.05, 1.0])))   # residual inside the noise box
    True
    >>> m.logpdf([2.0, 2.0], [2.5, 1.0])                      # residual 0.5 > 0.1: impossible
    -inf
    >>> m.sample([2.0, 2.0], n_steps=5, rng=0).shape
    (6, 2)
    """

    kind = "linear"

    def __init__(self, A: ArrayLike, b: ArrayLike, noise: Noise, domain: Domain, policy: int = 0,
                 label: str | None = None, *, step_scale: float = 0.0) -> None:
        owner = "LinearPhaseModel"
        if not isinstance(noise, Noise):
            raise ParameterTypeError(f"The 'noise' parameter of {owner} must be a TruncatedGaussian, "
                                     f"BoxTruncatedGaussian or UniformNoise; got {type(noise).__name__}.")
        if not isinstance(domain, Domain):
            raise ParameterTypeError(f"The 'domain' parameter of {owner} must be a Box, Polytope or Ellipsoid; "
                                     f"got {type(domain).__name__}.")
        d = noise.dim
        A_arr = V.float_array(A, "A", owner, shape=(d, d), scalar_ok=True)
        b_arr = V.float_array(b, "b", owner, shape=(d,), scalar_ok=True)
        if domain.dim != d:
            raise ValidationError(f"The 'domain' parameter of {owner} must have dimension {d} (that of the noise); "
                                  f"got dimension {domain.dim}.")
        self.A, self.b, self.noise, self.domain = A_arr, b_arr, noise, domain
        self.dim = d
        self.policy = _check_policy(policy, owner)
        self.label = _check_label(label, owner)
        self.step_scale = V.positive_float(step_scale, "step_scale", owner, allow_zero=True)
        if self.step_scale > _KAPPA_MAX:         # s = 1 + κ|g| and its square must stay finite (review 12 #2)
            raise ValidationError(f"The 'step_scale' parameter of {owner} must be at most {_KAPPA_MAX:g}; "
                                  f"got {step_scale!r}.")
        self._packed_cache = None

    def _entry(self):
        return (self.A, self.b, self.noise, self.domain, self.step_scale)

    def noise_scale(self, y: ArrayLike) -> float | np.ndarray:
        r"""The noise scale :math:`s(y) = 1 + κ \lVert (A - I) y + b \rVert_2` at ``y``.

        Parameters
        ----------
        y : array_like, shape (d,) or (N, d)
            Current observation(s).

        Returns
        -------
        float or numpy.ndarray, shape (N,)
            The scale (``1`` everywhere when ``step_scale`` is 0).

        Raises
        ------
        ValidationError
            If ``y`` is not of shape ``(d,)`` or ``(N, d)`` or not finite.
        """
        Y, single = V.points(y, self.dim, "LinearPhaseModel.noise_scale", "y")
        s = self._scales(Y)
        return float(s[0]) if single else s

    def _scales(self, Y: np.ndarray) -> np.ndarray:
        """``s(y)`` for the rows of ``Y`` (the kernels' order of operations)."""
        if self.step_scale == 0.0:
            return np.ones(Y.shape[0])
        d = self.dim
        mean = np.repeat(self.b[None, :], Y.shape[0], axis=0)
        for j in range(d):
            mean = mean + self.A[:, j][None, :] * Y[:, j:j + 1]
        g = mean - Y
        ss = np.zeros(Y.shape[0])
        with np.errstate(over="ignore"):        # |g|^2 beyond 1.8e308: s is inf, as in the kernels
            for i in range(d):
                ss = ss + g[:, i] * g[:, i]
            return 1.0 + self.step_scale * np.sqrt(ss)

    def _packed(self):
        if self._packed_cache is None:
            self._packed_cache = pack_linear([self._entry()], self.dim)
        return self._packed_cache

    def with_policy(self, policy: int, label: str | None | EllipsisType = ...) -> LinearPhaseModel:
        """A copy of the model with another policy (and optionally label).

        Parameters
        ----------
        policy : int
            The controller the copy belongs to.
        label : str or None, optional
            The copy's label; by default the model's own.

        Returns
        -------
        LinearPhaseModel
            The copy (the arrays are shared: models are immutable).
        """
        return LinearPhaseModel(self.A, self.b, self.noise, self.domain, policy,
                                self.label if label is ... else label, step_scale=self.step_scale)

    def contains(self, y: ArrayLike) -> bool | np.ndarray:
        """Whether points lie in the model's domain.

        Parameters
        ----------
        y : array_like, shape (d,) or (N, d)
            One point or ``N`` points.

        Returns
        -------
        bool or numpy.ndarray of bool, shape (N,)
            Membership of each point.
        """
        return self.domain.contains(y)

    def mean_next(self, y: ArrayLike) -> np.ndarray:
        """The mean of the next observation, ``A y + b`` (the noise has zero mean).

        Parameters
        ----------
        y : array_like, shape (d,) or (N, d)
            Current observation(s).

        Returns
        -------
        numpy.ndarray, shape (d,) or (N, d)
            ``A y + b`` for each point.
        """
        Y, single = V.points(y, self.dim, "LinearPhaseModel.mean_next", "y")
        out = Y @ self.A.T + self.b
        return out[0] if single else out

    def logpdf(self, y: ArrayLike, y_next: ArrayLike) -> float | np.ndarray:
        """Transition log-density ``log p(y_next | y)``.

        Parameters
        ----------
        y, y_next : array_like, shape (d,) or (N, d)
            Current and next observation(s), of the same shape.

        Returns
        -------
        float or numpy.ndarray, shape (N,)
            The log-density; ``-inf`` where either point is outside the domain or the
            residual ``y_next - A y - b`` outside the noise support.

        Raises
        ------
        ValidationError
            If the shapes differ or are not ``(d,)`` / ``(N, d)``.
        """
        Y0, s0 = V.points(y, self.dim, "LinearPhaseModel.logpdf", "y")
        Y1, s1 = V.points(y_next, self.dim, "LinearPhaseModel.logpdf", "y_next")
        if Y0.shape != Y1.shape:
            raise ValidationError(f"The 'y' and 'y_next' parameters of LinearPhaseModel.logpdf must have the same "
                                  f"shape; got {Y0.shape} and {Y1.shape}.")
        pk = self._packed()
        out = np.empty((Y0.shape[0], 1))
        K.linear_loglik_pairs(pk.P, pk.d, pk.m, pk.flags, Y0, Y1, out)
        return float(out[0, 0]) if (s0 and s1) else out[:, 0]

    def sample(self, y0: ArrayLike, n_steps: int, rng: np.random.Generator | int | None = None, *, stop_outside: bool = True) -> np.ndarray:
        """Simulate ``n_steps`` transitions from ``y0``.

        Parameters
        ----------
        y0 : array_like, shape (d,)
            Start point, inside the domain.
        n_steps : int
            Number of transitions (``>= 0``).
        rng : numpy.random.Generator or int, optional
            Source of randomness, or a seed.
        stop_outside : bool, default True
            End the trajectory early, before the first point that would leave the
            domain (the model does not apply there), so that every transition returned
            has finite ``logpdf``.

        Returns
        -------
        numpy.ndarray, shape (n + 1, d)
            The trajectory, ``y0`` first; ``n = n_steps`` unless it stopped early.

        Raises
        ------
        ValidationError
            If ``y0`` is outside the domain or ``n_steps`` is negative.
        """
        owner = "LinearPhaseModel.sample"
        stop_outside = V.flag(stop_outside, "stop_outside", owner)
        rng = V.rng_from(rng, owner=owner)
        n_steps = V.integer(n_steps, "n_steps", owner, minimum=0)
        y = V.float_array(y0, "y0", owner, shape=(self.dim,), scalar_ok=True).copy()
        if not self.contains(y):
            raise ValidationError(f"The 'y0' parameter of {owner} must lie in the model's domain ({self.domain}); got {y}.")
        out = [y.copy()]
        noise = self.noise.sample(n_steps, rng) if n_steps else np.zeros((0, self.dim))
        for t in range(n_steps):
            scale = float(self._scales(y[None, :])[0])
            nxt = self.A @ y + self.b + scale * noise[t]
            if stop_outside and not self.contains(nxt):
                break
            y = nxt
            out.append(y.copy())
        return np.array(out)

    # -- values
    def _state(self):
        nm, na = self.noise._state()
        dm, da = self.domain._state()
        meta = {"kind": self.kind, "policy": self.policy, "label": self.label, "noise": nm, "domain": dm}
        arrays = {"A": self.A, "b": self.b}
        if self.step_scale > 0.0:                 # (format version 4; unscaled models are written as before)
            arrays["step_scale"] = np.array(self.step_scale)
        arrays.update({f"noise.{k}": v for k, v in na.items()})
        arrays.update({f"domain.{k}": v for k, v in da.items()})
        return meta, arrays

    def __eq__(self, other):
        if not isinstance(other, LinearPhaseModel):
            return NotImplemented
        return (self.policy == other.policy and self.label == other.label and np.array_equal(self.A, other.A)
                and np.array_equal(self.b, other.b) and self.noise == other.noise and self.domain == other.domain
                and self.step_scale == other.step_scale)

    def __hash__(self):
        return hash((self.A.tobytes(), self.b.tobytes(), hash(self.noise), hash(self.domain), self.policy, self.label,
                     self.step_scale))

    def __repr__(self):
        tail = f", step_scale={self.step_scale!r}" if self.step_scale > 0.0 else ""
        return (f"LinearPhaseModel(A={self.A.tolist()}, b={self.b.tolist()}, noise={self.noise!r}, "
                f"domain={self.domain!r}, policy={self.policy}, label={self.label!r}{tail})")

    def __str__(self):
        name = self.label or "model"
        def fmt(a):
            return np.array2string(np.asarray(a), precision=4, suppress_small=True, separator=", ")
        return (f"{name} (policy {self.policy}): y' = A y + b + w, A={' '.join(fmt(self.A).split())}, "
                f"b={fmt(self.b)}; noise {self.noise}"
                + (f" scaled by 1 + {self.step_scale:.4g}·|step|" if self.step_scale > 0.0 else "")
                + f"; domain {self.domain}")


class MarkovModel:
    r"""Markov chain over observation symbols, with a domain of allowed symbols.

    Parameters
    ----------
    P : array_like, shape (S, S), or a scipy.sparse matrix / array
        ``P[i, j]`` = probability of symbol ``j`` after symbol ``i``.  Rows of symbols in
        the domain must sum to 1 and give zero probability to symbols outside it — or
        be all zero: a *terminal* symbol, from which the model knows no transition (a
        fitted trial that visited a symbol only at its end); leaving it rules the model
        out.  Rows of symbols outside the domain are never used (they must be
        non-negative) and are not kept: the model stores only the transitions of its
        domain's rows, whatever it is given, so memory grows with the transitions and the
        domain — not with ``S²``, nor with ``S`` — and a sparse ``P`` serves large alphabets.
    domain : iterable of int or array_like of bool, shape (S,)
        The symbols the model can produce or start from (a list of symbols or a mask).
    policy : int, default 0
        The controller this model belongs to.
    label : str, optional
        A name for displays.

    Attributes
    ----------
    n_symbols : int
        The alphabet size ``S`` (symbols are ``0 … S-1``; at most ``2**31``).
    domain : frozenset of int
        The domain; ``domain_symbols`` holds the same as a sorted int64 array.
    domain_symbols : numpy.ndarray of int64, shape (k,)
        The domain, sorted.

    Raises
    ------
    ValidationError
        If ``P`` is not square, not finite, negative, a row of a domain symbol does not
        sum to 1 (or 0), a transition leads out of the domain, or ``domain`` holds a
        symbol outside ``[0, S)`` or none at all.
    ParameterTypeError
        If ``P`` is complex or ``domain`` does not hold integers.

    See Also
    --------
    LinearPhaseModel : the model of a continuous phase space.

    Notes
    -----
    The properties ``P``, ``logP`` and ``domain_mask`` are dense views (``(S, S)``,
    ``(S, S)``, ``(S,)``), built on first use and refused with a clear error when the
    alphabet is too large for a dense matrix (more than ``DENSE_LIMIT`` = 2**24
    entries); use :meth:`row`, :meth:`logpdf` and ``transitions`` there.

    With :math:`M` the domain,

    .. math:: \log p(s_{t+1} \mid s_t) = \begin{cases} \log P_{s_t s_{t+1}} & s_t, s_{t+1} \in M \\
              -\infty & \text{otherwise} \end{cases}

    (zero transitions stay exactly zero: :math:`\log 0 = -\infty`).

    Examples
    --------
    >>> from ctxfilter import MarkovModel
    >>> m = MarkovModel([[0.5, 0.5, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]], domain=[0, 1, 2])
    >>> round(m.logpdf(0, 1), 4), m.logpdf(1, 0)
    (-0.6931, -inf)
    >>> int(m.sample(0, n_steps=10, rng=1)[-1])      # symbol 2 is terminal: the chain stops there
    2
    """

    kind = "markov"
    DENSE_LIMIT = 2 ** 24        # largest S * S for which P / logP are built as dense matrices
    SAVE_DENSE_LIMIT = 512       # alphabets up to this are saved as a dense P (format version 1)

    def __init__(self, P: ArrayLike | sparse.sparray | sparse.spmatrix, domain: ArrayLike, policy: int = 0,
                 label: str | None = None) -> None:
        owner = "MarkovModel"
        dense = None
        from scipy import sparse      # loaded on first use (`import ctxfilter` stays light)
        if isinstance(P, (sparse.sparray, sparse.spmatrix)):
            if P.ndim != 2 or P.shape[0] != P.shape[1] or P.shape[0] == 0:
                raise ValidationError(f"The 'P' parameter of {owner} must be a non-empty square matrix; got shape "
                                      f"{P.shape}.")
            S = int(P.shape[0])
            if S > V.MAX_SYMBOLS:
                raise ValidationError(f"The 'P' parameter of {owner} must have at most {V.MAX_SYMBOLS} symbols "
                                      f"(2**31); got {S}.")
            coo = sparse.coo_array(P)           # entries only: no O(S) array for a large alphabet
            if np.iscomplexobj(coo.data):
                raise ParameterTypeError(f"The 'P' parameter of {owner} must be real; got complex values.")
            r, c = coo.row.astype(np.int64), coo.col.astype(np.int64)
            v = np.asarray(coo.data, dtype=np.float64)
            if not np.all(np.isfinite(v)):
                raise ValidationError(f"The 'P' parameter of {owner} must be finite; got {V.fmt(v)}.")
        else:
            dense = V.float_array(P, "P", owner, ndim=2)
            S = dense.shape[0]
            if S == 0 or dense.shape[1] != S:
                raise ValidationError(f"The 'P' parameter of {owner} must be a non-empty square matrix; got shape "
                                      f"{dense.shape}.")
            r, c = np.nonzero(dense)
            r, c = r.astype(np.int64), c.astype(np.int64)
            v = dense[r, c]
        keys = r * S + c                        # int64: S <= 2**31
        order = np.argsort(keys, kind="stable")
        keys, v = keys[order], v[order]
        if keys.size:                           # duplicate entries of sparse input add up, as in scipy
            first = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
            keys, v = keys[first], np.add.reduceat(v, first)
        if np.any(v < 0):
            raise ValidationError(f"The 'P' parameter of {owner} must be non-negative; got "
                                  f"{V.fmt(dense if dense is not None else v)}.")
        dom = self._domain_symbols(domain, S, owner)
        self.domain_symbols = dom
        rows = keys // S
        keep = (v != 0) & self._in_domain(rows)    # only the rows of the domain are ever used: store those
        keys, v, rows = keys[keep], v[keep], rows[keep]
        cols = keys - rows * S
        pos = np.searchsorted(dom, rows)
        sums = np.bincount(pos, weights=v, minlength=dom.size)
        bad = np.flatnonzero((np.abs(sums - 1.0) > 1e-9) & (sums != 0))
        if bad.size:
            raise ValidationError(f"The rows of the 'P' parameter of {owner} must sum to 1 (or be all zero: a terminal "
                                  f"symbol) for every symbol in the domain; row {int(dom[bad[0]])} sums to "
                                  f"{float(sums[bad[0]])!r}.")
        if np.all(sums == 0):
            raise ValidationError(f"The 'P' parameter of {owner} has no transition at all from the symbols of its domain.")
        leak = ~self._in_domain(cols)
        if leak.any():
            at = int(np.flatnonzero(leak)[0])
            raise ValidationError(f"The 'P' parameter of {owner} gives positive probability to the transition "
                                  f"{int(rows[at])} -> {int(cols[at])}, into a symbol outside the domain.")
        ptr = np.zeros(dom.size + 1, dtype=np.int64)
        np.cumsum(np.bincount(pos, minlength=dom.size), out=ptr[1:])
        for arr in (keys, v, cols, ptr):
            arr.setflags(write=False)
        # the transitions of the domain rows, sorted by (s, s'): keys s * S + s', next symbols, probabilities,
        # and row pointers over the domain symbols (compressed rows of the domain only: memory grows with
        # the transitions and the domain, never with S)
        self._keys, self._vals, self._cols, self._ptr = keys, v, cols, ptr
        self._logp = np.log(v)
        self._dense: np.ndarray | None = None    # P is built from the stored rows (the domain's) on first use
        self.domain = frozenset(dom.tolist())
        self.n_symbols = S
        self.policy = _check_policy(policy, owner)
        self.label = _check_label(label, owner)
        self._cache: dict[str, Any] = {}

    @staticmethod
    def _domain_symbols(domain, S, owner):
        if isinstance(domain, (str, bytes)):
            raise ParameterTypeError(f"The 'domain' parameter of {owner} must hold integer symbols; got {domain!r}.")
        try:
            arr = np.asarray(list(domain) if isinstance(domain, (set, frozenset)) else domain)
        except ValueError:
            raise ValidationError(f"The 'domain' parameter of {owner} must be a flat sequence of symbols or a boolean "
                                  f"mask; got {V.fmt(domain)}.") from None
        if arr.dtype == bool:
            if arr.shape != (S,):
                raise ValidationError(f"A boolean 'domain' of {owner} must have length {S}; got shape {arr.shape}.")
            dom = np.flatnonzero(arr).astype(np.int64)
        else:
            if arr.size and not np.issubdtype(arr.dtype, np.integer):
                if np.issubdtype(arr.dtype, np.floating) and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
                    pass
                else:
                    raise ParameterTypeError(f"The 'domain' parameter of {owner} must hold integer symbols; got {arr!r}.")
            arr = arr.ravel()
            if np.any((arr < 0) | (arr >= S)):
                raise ValidationError(f"The 'domain' parameter of {owner} must hold symbols in [0, {S}); got "
                                      f"{V.fmt(arr)}.")
            dom = np.unique(arr.astype(np.int64))
        if not dom.size:
            raise ValidationError(f"The 'domain' parameter of {owner} must hold at least one symbol.")
        dom.setflags(write=False)
        return dom

    # -- storage views
    @property
    def transitions(self) -> sparse.csr_array:
        """The transition probabilities of the domain rows as a ``scipy.sparse.csr_array`` (S, S)
        (built on first use; rows outside the domain are empty; do not modify).  Its row pointers
        take ``8 (S + 1)`` bytes, so it is refused past ``4 * DENSE_LIMIT`` symbols: use
        :meth:`row` or :meth:`log_transitions` there."""
        if "csr" not in self._cache:
            from scipy import sparse
            S = self.n_symbols
            if S > 4 * self.DENSE_LIMIT:
                raise ValidationError(f"MarkovModel.transitions: a sparse {S} x {S} matrix needs {S + 1} row pointers; "
                                      "use MarkovModel.row or log_transitions for an alphabet this large.")
            csr = sparse.csr_array((self._vals, (self._keys // S, self._cols)), shape=(S, S))
            for a in (csr.data, csr.indices, csr.indptr):
                a.setflags(write=False)
            self._cache["csr"] = csr
        return self._cache["csr"]

    def _sparse_input(self):
        """The stored transitions as a COO matrix (no O(S) arrays): a constructor argument."""
        from scipy import sparse
        S = self.n_symbols
        return sparse.coo_array((self._vals, (self._keys // S, self._cols)), shape=(S, S))

    def _dense_ok(self, what):
        if self.n_symbols * self.n_symbols > self.DENSE_LIMIT:
            S = self.n_symbols
            alt = "MarkovModel.transitions (sparse), " if S <= 4 * self.DENSE_LIMIT else ""
            raise ValidationError(f"MarkovModel.{what}: a dense {S} x {S} matrix is too large "
                                  f"(more than {self.DENSE_LIMIT} entries); use {alt}row(s), log_transitions or logpdf.")

    @property
    def P(self) -> np.ndarray:
        """The dense ``(S, S)`` transition matrix, built on first use from the stored rows: the
        domain's rows as given, zero rows for the symbols outside the domain."""
        if self._dense is None:
            self._dense_ok("P")
            flat = np.zeros(self.n_symbols * self.n_symbols)
            flat[self._keys] = self._vals
            dense = flat.reshape(self.n_symbols, self.n_symbols)
            dense.setflags(write=False)
            self._dense = dense
        return self._dense

    @property
    def logP(self) -> np.ndarray:
        """Dense ``(S, S)`` log transition matrix, ``-inf`` for impossible transitions and outside the domain."""
        if "logP" not in self._cache:
            self._dense_ok("logP")
            S = self.n_symbols
            flat = np.full(S * S, -np.inf)
            flat[self._keys] = self._logp
            logT = flat.reshape(S, S)
            logT.setflags(write=False)
            self._cache["logP"] = logT
        return self._cache["logP"]

    @property
    def domain_mask(self) -> np.ndarray:
        """``(S,)`` booleans: the domain as a mask."""
        if "mask" not in self._cache:
            if self.n_symbols > 4 * self.DENSE_LIMIT:
                raise ValidationError(f"MarkovModel.domain_mask: a mask of {self.n_symbols} symbols is too large; use "
                                      "MarkovModel.domain_symbols.")
            mask = np.zeros(self.n_symbols, dtype=bool)
            mask[self.domain_symbols] = True
            mask.setflags(write=False)
            self._cache["mask"] = mask
        return self._cache["mask"]

    def row(self, s: int) -> tuple[np.ndarray, np.ndarray]:
        """The transitions out of one symbol (a sparse row of ``P``).

        Parameters
        ----------
        s : int
            The symbol, in ``[0, S)``.

        Returns
        -------
        next_symbols : numpy.ndarray of int64, shape (k,)
            The symbols reachable from ``s``, sorted; empty for a terminal symbol and for
            a symbol outside the domain (whose row is never used, so it is not stored).
        probabilities : numpy.ndarray, shape (k,)
            Their probabilities ``P[s, next_symbols]``.
        """
        s = self._symbol(s, "s", "MarkovModel.row")
        return self._row(s)

    def _row(self, s: int):
        i = int(np.searchsorted(self.domain_symbols, s))
        if i == self.domain_symbols.size or self.domain_symbols[i] != s:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        a, b = self._ptr[i], self._ptr[i + 1]
        return self._cols[a:b].copy(), self._vals[a:b]

    def log_transitions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every possible transition (the sparse form of ``logP``).

        Returns
        -------
        s, s_next : numpy.ndarray of int64, shape (k,)
            Source and target symbols of the ``k`` transitions with positive probability
            out of the domain's rows, sorted by ``s`` then ``s_next``.
        log_p : numpy.ndarray, shape (k,)
            ``log P[s, s_next]``.
        """
        rows, cols = np.divmod(self._keys, self.n_symbols)
        return rows, cols, self._logp.copy()

    def _symbol(self, s, name, owner):
        return V.symbol(s, self.n_symbols, owner, name)

    def _in_domain(self, arr):
        pos = np.minimum(np.searchsorted(self.domain_symbols, arr), self.domain_symbols.size - 1)
        return self.domain_symbols[pos] == arr

    def _log_pairs(self, s0, s1):
        q = np.asarray(s0, dtype=np.int64) * self.n_symbols + np.asarray(s1, dtype=np.int64)
        if not self._keys.size:
            return np.full(q.shape, -np.inf)
        pos = np.minimum(np.searchsorted(self._keys, q), self._keys.size - 1)
        hit = (self._keys[pos] == q) & self._in_domain(s1)
        return np.where(hit, self._logp[pos], -np.inf)

    def contains(self, s: ArrayLike) -> bool | np.ndarray:
        """Whether symbols are in the domain.

        Parameters
        ----------
        s : int or array_like of int, shape (N,)
            One symbol or many.

        Returns
        -------
        bool or numpy.ndarray of bool, shape (N,)
            Membership of each symbol.

        Raises
        ------
        ValidationError
            If a symbol is outside ``[0, S)``.
        """
        if np.ndim(s) == 0:
            return self._symbol(s, "s", "MarkovModel.contains") in self.domain
        arr = V.symbols(s, self.n_symbols, "MarkovModel.contains", "s")
        return self._in_domain(arr)

    def logpdf(self, y: ArrayLike, y_next: ArrayLike) -> float | np.ndarray:
        """Transition log-probability ``log P[y, y_next]``.

        Parameters
        ----------
        y, y_next : int or array_like of int, shape (N,)
            Current and next symbol(s), scalars or arrays of equal length.

        Returns
        -------
        float or numpy.ndarray, shape (N,)
            ``log P[y, y_next]``; ``-inf`` for an impossible transition or a symbol
            outside the domain.

        Raises
        ------
        ValidationError
            If the shapes differ or a symbol is outside ``[0, S)``.
        """
        owner = "MarkovModel.logpdf"
        if np.ndim(y) == 0 and np.ndim(y_next) == 0:
            a, b = self._symbol(y, "y", owner), self._symbol(y_next, "y_next", owner)
            return float(self._log_pairs(np.array([a]), np.array([b]))[0])
        s0 = V.symbols(y, self.n_symbols, owner, "y")
        s1 = V.symbols(y_next, self.n_symbols, owner, "y_next")
        if s0.shape != s1.shape:
            raise ValidationError(f"The 'y' and 'y_next' parameters of {owner} must have the same shape; got {s0.shape} and {s1.shape}.")
        return self._log_pairs(s0, s1)

    def sample(self, y0: int, n_steps: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """Simulate up to ``n_steps`` transitions from ``y0``.

        Parameters
        ----------
        y0 : int
            Start symbol, in the domain.
        n_steps : int
            Number of transitions (``>= 0``).
        rng : numpy.random.Generator or int, optional
            Source of randomness, or a seed.

        Returns
        -------
        numpy.ndarray of int64, shape (n + 1,)
            The symbol sequence, ``y0`` first; ``n = n_steps`` unless a terminal symbol
            was reached first.

        Raises
        ------
        ValidationError
            If ``y0`` is not in the domain or ``n_steps`` is negative.
        """
        owner = "MarkovModel.sample"
        rng = V.rng_from(rng, owner=owner)
        n_steps = V.integer(n_steps, "n_steps", owner, minimum=0)
        s = self._symbol(y0, "y0", owner)
        if s not in self.domain:
            raise ValidationError(f"The 'y0' parameter of {owner} must be in the model's domain {sorted(self.domain)}; got {s}.")
        out = np.empty(n_steps + 1, dtype=np.int64)
        out[0] = s
        u = rng.uniform(size=n_steps)
        cdfs = {}
        for t in range(n_steps):
            if s not in cdfs:
                nxt, p = self._row(s)
                cdfs[s] = (nxt, np.cumsum(p))            # the dense row's cumsum at its non-zeros
            nxt, cdf = cdfs[s]
            if cdf.size == 0 or cdf[-1] == 0:            # terminal symbol: the chain stops here
                return out[: t + 1]
            j = min(int(np.searchsorted(cdf, u[t] * cdf[-1], side="right")), cdf.size - 1)
            s = int(nxt[j])
            out[t + 1] = s
        return out

    def with_policy(self, policy: int, label: str | None | EllipsisType = ...) -> MarkovModel:
        """A copy of the model with another policy (and optionally label).

        Parameters
        ----------
        policy : int
            The controller the copy belongs to.
        label : str or None, optional
            The copy's label; by default the model's own.

        Returns
        -------
        MarkovModel
            The copy (the arrays are shared: models are immutable).
        """
        return MarkovModel(self._sparse_input(), self.domain_symbols, policy,
                           self.label if label is ... else label)

    def _state(self):
        meta = {"kind": self.kind, "policy": self.policy, "label": self.label}
        if self.n_symbols <= self.SAVE_DENSE_LIMIT:
            return meta, {"P": self.P, "domain": self.domain_mask}
        meta.update(storage="domain-rows", n_symbols=self.n_symbols)
        return meta, {"P.rows": self._keys // self.n_symbols, "P.cols": self._cols, "P.data": self._vals,
                      "domain.symbols": self.domain_symbols}

    def _key(self):
        return (self.n_symbols, self._keys.tobytes(), self._vals.tobytes(), self.domain_symbols.tobytes())

    def __eq__(self, other):
        if not isinstance(other, MarkovModel):
            return NotImplemented
        return self.policy == other.policy and self.label == other.label and self._key() == other._key()

    def __hash__(self):
        return hash(self._key() + (self.policy, self.label))

    def __repr__(self):
        dom = sorted(self.domain) if len(self.domain) <= 50 else f"<{len(self.domain)} symbols>"
        S = self.n_symbols
        return f"MarkovModel(P=<{S}x{S}>, domain={dom}, policy={self.policy}, label={self.label!r})"

    def __str__(self):
        return f"{self.label or 'model'} (policy {self.policy}): Markov chain on {len(self.domain)} of {self.n_symbols} symbols"


def model_from_state(meta: dict, arrays: dict):
    kind = meta.get("kind")
    if kind == "linear":
        noise = noise_from_state(meta["noise"], {k[6:]: v for k, v in arrays.items() if k.startswith("noise.")})
        domain = domain_from_state(meta["domain"], {k[7:]: v for k, v in arrays.items() if k.startswith("domain.")})
        kap = float(np.asarray(arrays["step_scale"]).reshape(())) if "step_scale" in arrays else 0.0
        return LinearPhaseModel(arrays["A"], arrays["b"], noise, domain, meta["policy"], meta["label"], step_scale=kap)
    if kind == "markov":
        from scipy import sparse
        if meta.get("storage") in ("domain-rows", "sparse"):
            S = meta["n_symbols"]
            if isinstance(S, bool) or not isinstance(S, int) or not 1 <= S <= V.MAX_SYMBOLS:
                raise ValueError(f"n_symbols must be an integer in [1, {V.MAX_SYMBOLS}]; got {S!r}")
            names = ("P.rows", "P.cols", "domain.symbols") if meta["storage"] == "domain-rows" else \
                ("P.indptr", "P.indices", "domain.symbols")
            for name in names:
                if not np.issubdtype(arrays[name].dtype, np.integer):
                    raise ValueError(f"{name} must hold integers; got dtype {arrays[name].dtype}")
        if meta.get("storage") == "domain-rows":
            P = sparse.coo_array((arrays["P.data"], (arrays["P.rows"], arrays["P.cols"])), shape=(S, S))
            return MarkovModel(P, arrays["domain.symbols"], meta["policy"], meta["label"])
        if meta.get("storage") == "sparse":
            P = sparse.csr_array((arrays["P.data"], arrays["P.indices"], arrays["P.indptr"]), shape=(S, S))
            return MarkovModel(P, arrays["domain.symbols"], meta["policy"], meta["label"])
        return MarkovModel(arrays["P"], arrays["domain"].astype(bool), meta["policy"], meta["label"])
    raise ValidationError(f"Unknown model kind {kind!r}.")

