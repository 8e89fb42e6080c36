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

import numpy as np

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
    if policy < 0:
        raise ValidationError(f"The 'policy' parameter of {owner} must be a non-negative integer; got {policy}.")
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

    def with_policy(self, policy: int, label: str | None = ...) -> "LinearPhaseModel":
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
        fmt = lambda a: np.array2string(np.asarray(a), precision=4, suppress_small=True, separator=", ")
        return (f"{name} (policy {self.policy}): y' = A y + b + w, A={' '.join(fmt(self.A).split())}, "
                f"b={fmt(self.b)}; noise {self.noise}; domain {self.domain}")


class MarkovModel:
    """Markov chain over observation symbols, with a domain of allowed symbols.

    Parameters
    ----------
    P : array_like, shape (S, S)
        ``P[i, j]`` = probability of symbol ``j`` after symbol ``i``.  Rows of symbols in
        the domain must sum to 1 and give zero probability to symbols outside it — or
        be all zero: a *terminal* symbol, from which the model knows no transition (a
        fitted trial that visited a symbol only at its end); leaving it rules the model
        out.  Rows of symbols outside the domain are never used (they must be
        non-negative).
    domain : iterable of int or boolean mask of length S
        The symbols the model can produce or start from.
    policy : int
    label : str, optional

    Notes
    -----
    ``logpdf(s, s_next)`` is ``log P[s, s_next]`` when both symbols are in the domain,
    ``-inf`` otherwise (zero transitions stay exactly zero: ``log 0 = -inf``).
    """

    kind = "markov"

    def __init__(self, P, domain, policy: int = 0, label: str | None = None):
        owner = "MarkovModel"
        P_arr = V.float_array(P, "P", owner, ndim=2)
        S = P_arr.shape[0]
        if S == 0 or P_arr.shape[1] != S:
            raise ValidationError(f"The 'P' parameter of {owner} must be a non-empty square matrix; got shape {P_arr.shape}.")
        if np.any(P_arr < 0):
            raise ValidationError(f"The 'P' parameter of {owner} must be non-negative; got {V.fmt(P_arr)}.")
        mask = self._domain_mask(domain, S, owner)
        rows = P_arr[mask]
        sums = rows.sum(axis=1)
        bad = np.flatnonzero((np.abs(sums - 1.0) > 1e-9) & (sums != 0))
        if bad.size:
            i = np.flatnonzero(mask)[bad[0]]
            raise ValidationError(f"The rows of the 'P' parameter of {owner} must sum to 1 (or be all zero: a terminal "
                                  f"symbol) for every symbol in the domain; row {i} sums to {sums[bad[0]]!r}.")
        if np.all(sums == 0):
            raise ValidationError(f"The 'P' parameter of {owner} has no transition at all from the symbols of its domain.")
        leak = rows[:, ~mask]
        if leak.size and np.any(leak > 0):
            i, j = np.argwhere(leak > 0)[0]
            raise ValidationError(f"The 'P' parameter of {owner} gives positive probability to the transition "
                                  f"{np.flatnonzero(mask)[i]} -> {np.flatnonzero(~mask)[j]}, into a symbol outside "
                                  "the domain.")
        self.P = P_arr
        self.domain_mask = mask
        self.domain = frozenset(int(i) for i in np.flatnonzero(mask))
        self.n_symbols = S
        self.policy = _check_policy(policy, owner)
        self.label = _check_label(label, owner)
        with np.errstate(divide="ignore"):
            logT = np.where(mask[None, :] & mask[:, None] & (P_arr > 0), np.log(np.where(P_arr > 0, P_arr, 1.0)), -np.inf)
        logT.setflags(write=False)
        self.logP = logT

    @staticmethod
    def _domain_mask(domain, S, owner):
        arr = np.asarray(list(domain) if isinstance(domain, (set, frozenset)) else domain)
        if arr.dtype == bool:
            if arr.shape != (S,):
                raise ValidationError(f"A boolean 'domain' of {owner} must have length {S}; got shape {arr.shape}.")
            mask = arr.copy()
        else:
            if arr.size and not np.issubdtype(arr.dtype, np.integer):
                if np.issubdtype(arr.dtype, np.floating) and np.all(arr == np.round(arr)):
                    arr = arr.astype(np.int64)
                else:
                    raise ParameterTypeError(f"The 'domain' parameter of {owner} must hold integer symbols; got {arr!r}.")
            arr = arr.astype(np.int64).ravel()
            if np.any((arr < 0) | (arr >= S)):
                raise ValidationError(f"The 'domain' parameter of {owner} must hold symbols in [0, {S}); got {arr.tolist()}.")
            mask = np.zeros(S, dtype=bool)
            mask[arr] = True
        if not mask.any():
            raise ValidationError(f"The 'domain' parameter of {owner} must hold at least one symbol.")
        mask.setflags(write=False)
        return mask

    def _symbol(self, s, name, owner):
        return V.symbol(s, self.n_symbols, owner, name)

    def contains(self, s):
        """Whether symbol ``s`` (or each of an array of symbols) is in the domain."""
        if np.ndim(s) == 0:
            return bool(self.domain_mask[self._symbol(s, "s", "MarkovModel.contains")])
        arr = V.symbols(s, self.n_symbols, "MarkovModel.contains", "s")
        return self.domain_mask[arr]

    def logpdf(self, y, y_next):
        """``log P[y, y_next]`` (``-inf`` if impossible); scalars or equal-length arrays of symbols."""
        owner = "MarkovModel.logpdf"
        if np.ndim(y) == 0 and np.ndim(y_next) == 0:
            return float(self.logP[self._symbol(y, "y", owner), self._symbol(y_next, "y_next", owner)])
        s0 = V.symbols(y, self.n_symbols, owner, "y")
        s1 = V.symbols(y_next, self.n_symbols, owner, "y_next")
        if s0.shape != s1.shape:
            raise ValidationError(f"The 'y' and 'y_next' parameters of {owner} must have the same shape; got {s0.shape} and {s1.shape}.")
        return self.logP[s0, s1]

    def sample(self, y0, n_steps: int, rng=None) -> np.ndarray:
        """Simulate up to ``n_steps`` transitions from ``y0``; ``(n_steps + 1,)`` int64 (shorter if a terminal symbol is reached)."""
        owner = "MarkovModel.sample"
        rng = V.rng_from(rng, owner=owner)
        n_steps = V.integer(n_steps, "n_steps", owner, minimum=0)
        s = self._symbol(y0, "y0", owner)
        if not self.domain_mask[s]:
            raise ValidationError(f"The 'y0' parameter of {owner} must be in the model's domain {sorted(self.domain)}; got {s}.")
        out = np.empty(n_steps + 1, dtype=np.int64)
        out[0] = s
        cdf = np.cumsum(self.P, axis=1)
        u = rng.uniform(size=n_steps)
        for t in range(n_steps):
            row = cdf[s]
            if row[-1] == 0:            # terminal symbol: the chain stops here
                return out[: t + 1]
            nxt = int(np.searchsorted(row, u[t] * row[-1], side="right"))
            nxt = min(nxt, self.n_symbols - 1)
            while self.P[s, nxt] == 0:      # rounding at the top of the CDF: step back to a real symbol
                nxt -= 1
            s = nxt
            out[t + 1] = s
        return out

    def with_policy(self, policy: int, label: str | None = ...) -> "MarkovModel":
        return MarkovModel(self.P, self.domain_mask, policy, self.label if label is ... else label)

    def _state(self):
        return ({"kind": self.kind, "policy": self.policy, "label": self.label},
                {"P": self.P, "domain": self.domain_mask})

    def __eq__(self, other):
        if not isinstance(other, MarkovModel):
            return NotImplemented
        return (self.policy == other.policy and self.label == other.label and np.array_equal(self.P, other.P)
                and np.array_equal(self.domain_mask, other.domain_mask))

    def __hash__(self):
        return hash((self.P.tobytes(), self.domain_mask.tobytes(), self.policy, self.label))

    def __repr__(self):
        return f"MarkovModel(P=<{self.n_symbols}x{self.n_symbols}>, domain={sorted(self.domain)}, policy={self.policy}, label={self.label!r})"

    def __str__(self):
        return f"{self.label or 'model'} (policy {self.policy}): Markov chain on {len(self.domain)} of {self.n_symbols} symbols"


def model_from_state(meta: dict, arrays: dict):
    kind = meta.get("kind")
    if kind == "linear":
        noise = noise_from_state(meta["noise"], {k[6:]: v for k, v in arrays.items() if k.startswith("noise.")})
        domain = domain_from_state(meta["domain"], {k[7:]: v for k, v in arrays.items() if k.startswith("domain.")})
        return LinearPhaseModel(arrays["A"], arrays["b"], noise, domain, meta["policy"], meta["label"])
    if kind == "markov":
        return MarkovModel(arrays["P"], arrays["domain"].astype(bool), meta["policy"], meta["label"])
    raise ValidationError(f"Unknown model kind {kind!r}.")

