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
from typing import Any

import numpy as np
from scipy import sparse

from . import _kernels as K
from . import _validate as V
from ._packing import pack_linear
from .domains import Domain, domain_from_state
from .errors import ParameterTypeError, ValidationError
from .noise import Noise, noise_from_state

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
    b : array_like, shape (d,)
    noise : Noise
        Bounded noise: :class:`TruncatedGaussian`, :class:`BoxTruncatedGaussian` or
        :class:`UniformNoise`, of dimension ``d``.
    domain : Domain
        :class:`Box`, :class:`Polytope` or :class:`Ellipsoid` of dimension ``d``.
    policy : int
        The controller this model belongs to.
    label : str, optional
        A name for displays (e.g. ``"A"``).

    Notes
    -----
    ``logpdf(y, y_next)`` is the noise log-density of ``w = y_next - A y - b`` when both
    ``y`` and ``y_next`` lie in the domain and ``w`` in the noise support, ``-inf``
    otherwise.
    """

    kind = "linear"

    def __init__(self, A, b, noise, domain, policy: int = 0, label: str | None = None):
        owner = "LinearPhaseModel"
        if not isinstance(noise, Noise):
            raise ParameterTypeError(f"The 'noise' parameter of {owner} must be a TruncatedGaussian, "
                                     f"BoxTruncatedGaussian or UniformNoise; got {type(noise).__name__}.")
        if not isinstance(domain, Domain):
            raise ParameterTypeError(f"The 'domain' parameter of {owner} must be a Box, Polytope or Ellipsoid; "
                                     f"got {type(domain).__name__}.")
        d = noise.dim
        A_arr = V.float_array(np.atleast_2d(A) if np.ndim(A) == 0 else A, "A", owner, shape=(d, d))
        b_arr = V.float_array(np.atleast_1d(b), "b", owner, shape=(d,))
        if domain.dim != d:
            raise ValidationError(f"The 'domain' parameter of {owner} must have dimension {d} (that of the noise); "
                                  f"got dimension {domain.dim}.")
        self.A, self.b, self.noise, self.domain = A_arr, b_arr, noise, domain
        self.dim = d
        self.policy = _check_policy(policy, owner)
        self.label = _check_label(label, owner)
        self._packed_cache = None

    def _entry(self):
        return (self.A, self.b, self.noise, self.domain)

    def _packed(self):
        if self._packed_cache is None:
            self._packed_cache = pack_linear([self._entry()], self.dim)
        return self._packed_cache

    def with_policy(self, policy: int, label: str | None | EllipsisType = ...) -> LinearPhaseModel:
        """A copy with another policy (and optionally label)."""
        return LinearPhaseModel(self.A, self.b, self.noise, self.domain, policy,
                                self.label if label is ... else label)

    def contains(self, y):
        """Whether ``y`` (``(d,)`` or ``(N, d)``) lies in the model's domain."""
        return self.domain.contains(y)

    def mean_next(self, y) -> np.ndarray:
        """``A y + b`` — the mean of the next observation (the noise has zero mean)."""
        Y, single = V.points(y, self.dim, "LinearPhaseModel.mean_next", "y")
        out = Y @ self.A.T + self.b
        return out[0] if single else out

    def logpdf(self, y, y_next):
        """Transition log-density; ``y`` and ``y_next`` of shape ``(d,)`` or ``(N, d)``."""
        Y0, s0 = V.points(y, self.dim, "LinearPhaseModel.logpdf", "y")
        Y1, s1 = V.points(y_next, self.dim, "LinearPhaseModel.logpdf", "y_next")
        if Y0.shape != Y1.shape:
            raise ValidationError(f"The 'y' and 'y_next' parameters of LinearPhaseModel.logpdf must have the same "
                                  f"shape; got {Y0.shape} and {Y1.shape}.")
        pk = self._packed()
        out = np.empty((Y0.shape[0], 1))
        K.linear_loglik_pairs(pk.P, pk.d, pk.m, pk.flags, Y0, Y1, out)
        return float(out[0, 0]) if (s0 and s1) else out[:, 0]

    def sample(self, y0, n_steps: int, rng=None, *, stop_outside: bool = True) -> np.ndarray:
        """Simulate ``n_steps`` transitions from ``y0``; returns ``(n_steps + 1, d)``.

        With ``stop_outside`` (default) the trajectory ends early, before the first point
        that would leave the domain (the model does not apply there), so every
        transition returned has finite ``logpdf``.
        """
        owner = "LinearPhaseModel.sample"
        stop_outside = V.flag(stop_outside, "stop_outside", owner)
        rng = V.rng_from(rng, owner=owner)
        n_steps = V.integer(n_steps, "n_steps", owner, minimum=0)
        y = V.float_array(np.atleast_1d(y0), "y0", owner, shape=(self.dim,)).copy()
        if not self.contains(y):
            raise ValidationError(f"The 'y0' parameter of {owner} must lie in the model's domain ({self.domain}); got {y}.")
        out = [y.copy()]
        noise = self.noise.sample(n_steps, rng) if n_steps else np.zeros((0, self.dim))
        for t in range(n_steps):
            nxt = self.A @ y + self.b + noise[t]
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
        arrays.update({f"noise.{k}": v for k, v in na.items()})
        arrays.update({f"domain.{k}": v for k, v in da.items()})
        return meta, arrays

    def __eq__(self, other):
        if not isinstance(other, LinearPhaseModel):
            return NotImplemented
        return (self.policy == other.policy and self.label == other.label and np.array_equal(self.A, other.A)
                and np.array_equal(self.b, other.b) and self.noise == other.noise and self.domain == other.domain)

    def __hash__(self):
        return hash((self.A.tobytes(), self.b.tobytes(), hash(self.noise), hash(self.domain), self.policy, self.label))

    def __repr__(self):
        return (f"LinearPhaseModel(A={self.A.tolist()}, b={self.b.tolist()}, noise={self.noise!r}, "
                f"domain={self.domain!r}, policy={self.policy}, label={self.label!r})")

    def __str__(self):
        name = self.label or "model"
        def fmt(a):
            return np.array2string(np.asarray(a), precision=4, suppress_small=True, separator=", ")
        return (f"{name} (policy {self.policy}): y' = A y + b + w, A={' '.join(fmt(self.A).split())}, "
                f"b={fmt(self.b)}; noise {self.noise}; domain {self.domain}")


class MarkovModel:
    """Markov chain over observation symbols, with a domain of allowed symbols.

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
    domain : iterable of int or boolean mask of length S
        The symbols the model can produce or start from.
    policy : int
    label : str, optional

    Attributes
    ----------
    n_symbols : int — the alphabet size ``S`` (symbols are ``0 … S-1``; at most
        ``2**31``).
    domain : frozenset of int; ``domain_symbols`` the same as a sorted int64 array.
    transitions : scipy.sparse.csr_array (S, S) — the non-zero probabilities of the domain
        rows (built on first use; the model itself stores only the domain's rows).
    P, logP, domain_mask : dense views (``(S, S)``, ``(S, S)``, ``(S,)``), built on first
        use; refused with a clear error when the alphabet is too large for a dense
        matrix (more than ``DENSE_LIMIT`` = 2**24 entries); use :meth:`row`,
        :meth:`logpdf` and ``transitions`` there.

    Notes
    -----
    ``logpdf(s, s_next)`` is ``log P[s, s_next]`` when both symbols are in the domain,
    ``-inf`` otherwise (zero transitions stay exactly zero: ``log 0 = -inf``).
    """

    kind = "markov"
    DENSE_LIMIT = 2 ** 24        # largest S * S for which P / logP are built as dense matrices
    SAVE_DENSE_LIMIT = 512       # alphabets up to this are saved as a dense P (format version 1)

    def __init__(self, P, domain, policy: int = 0, label: str | None = None):
        owner = "MarkovModel"
        dense = None
        if sparse.issparse(P):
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
                                  f"{sums[bad[0]]!r}.")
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
    def transitions(self):
        """The transition probabilities of the domain rows as a ``scipy.sparse.csr_array`` (S, S)
        (built on first use; rows outside the domain are empty; do not modify).  Its row pointers
        take ``8 (S + 1)`` bytes, so it is refused past ``4 * DENSE_LIMIT`` symbols: use
        :meth:`row` or :meth:`log_transitions` there."""
        if "csr" not in self._cache:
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

    def row(self, s):
        """``(next symbols, probabilities)`` of the transitions out of symbol ``s`` (sparse row):
        int64 and float64 arrays, sorted by next symbol; empty for a terminal symbol and for a
        symbol outside the domain (whose row is never used, so it is not stored)."""
        s = self._symbol(s, "s", "MarkovModel.row")
        return self._row(s)

    def _row(self, s: int):
        i = int(np.searchsorted(self.domain_symbols, s))
        if i == self.domain_symbols.size or self.domain_symbols[i] != s:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        a, b = self._ptr[i], self._ptr[i + 1]
        return self._cols[a:b].copy(), self._vals[a:b]

    def log_transitions(self):
        """Every possible transition: ``(s, s_next, log P[s, s_next])`` int64 / int64 / float64
        arrays, sorted by ``s`` then ``s_next`` (rows of the domain; the sparse form of ``logP``)."""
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

    def contains(self, s):
        """Whether symbol ``s`` (or each of an array of symbols) is in the domain."""
        if np.ndim(s) == 0:
            return self._symbol(s, "s", "MarkovModel.contains") in self.domain
        arr = V.symbols(s, self.n_symbols, "MarkovModel.contains", "s")
        return self._in_domain(arr)

    def logpdf(self, y, y_next):
        """``log P[y, y_next]`` (``-inf`` if impossible); scalars or equal-length arrays of symbols."""
        owner = "MarkovModel.logpdf"
        if np.ndim(y) == 0 and np.ndim(y_next) == 0:
            a, b = self._symbol(y, "y", owner), self._symbol(y_next, "y_next", owner)
            return float(self._log_pairs(np.array([a]), np.array([b]))[0])
        s0 = V.symbols(y, self.n_symbols, owner, "y")
        s1 = V.symbols(y_next, self.n_symbols, owner, "y_next")
        if s0.shape != s1.shape:
            raise ValidationError(f"The 'y' and 'y_next' parameters of {owner} must have the same shape; got {s0.shape} and {s1.shape}.")
        return self._log_pairs(s0, s1)

    def sample(self, y0, n_steps: int, rng=None) -> np.ndarray:
        """Simulate up to ``n_steps`` transitions from ``y0``; ``(n_steps + 1,)`` int64 (shorter if a terminal symbol is reached)."""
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
        return LinearPhaseModel(arrays["A"], arrays["b"], noise, domain, meta["policy"], meta["label"])
    if kind == "markov":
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

