"""The context filter: set membership plus Bayes belief over a model bank.

State after the observations ``z_0 … z_t`` since the last reset with policy ``p``:

* the **context set** ``K_t`` — the models of ``p`` whose domain held ``z_0`` and that
  gave every later transition a non-zero density (domain and bounded noise);
* the **belief** ``mu_t[k] ∝ prior_k ∏_s p_k(z_s | z_{s-1})`` on ``K_t``, exactly 0 outside.

Beliefs are kept as normalised log values, so a million steps neither underflow nor
drift; ``K_t`` is exactly the set of finite log beliefs.  (``run(return_mu=False)``
normalises lazily inside a trajectory — see docs/design.md — and leaves them normalised.)

Conventions
-----------
* **Missing observations** (``None``, or NaN anywhere in an observation): nothing
  changes — neither ``K`` nor ``mu`` — and the next transition is scored from the last
  observation seen (one step of the model, even across the gap).  A missing reset
  observation keeps every model of the policy; the first real observation then plays
  the part of the reset observation (domain check only).
* **Empty context** (``on_empty``): ``"reset"`` restarts from the policy's models whose
  domain holds the current observation — if none does the set stays empty and the
  restart is retried at each later observation; ``"keep"`` keeps the empty set as a
  state (``mu`` all zeros) until the next explicit reset; ``"raise"`` raises
  :class:`~ctxfilter.EmptyContextError` and leaves the filter as it was before the
  offending observation.  ``"skip"`` treats an observation that would empty a non-empty
  set as an **outlier**: the set, the beliefs and the previous observation stay as they
  were and the step is reported (``FilterResult.skipped``, ``ContextFilter.skipped``);
  the next transition is scored from the last accepted observation with the model
  iterated once per step in between (``A^k``, ``b_k`` and the ``k``-step noise bound of
  :mod:`ctxfilter.effective`).  After ``max_skips`` skipped in a row the next emptying
  observation restarts the filter as ``"reset"`` does.  ``carry`` (``"reset"`` and
  ``"skip"``) makes a restart keep evidence: its prior is ``(1 - carry) ×`` the priors
  plus ``carry ×`` the beliefs just before the restart (see docs/design.md).
* **Observation noise** (``obs_noise``): observations are ``z = y + v`` with ``v`` from
  a bounded noise object; the filter runs on the effective bank of
  :func:`ctxfilter.effective.effective_bank` (noise bounds enlarged by the propagated
  observation noise, domains by the observation bound).
* **Log-likelihood** of an observation: ``log Σ_k mu_{t-1}[k] p_k(z_t | z_{t-1})``; 0 for
  the reset observation (models carry no initial density) and for missing ones;
  ``-inf`` when the observation emptied the set (even if a restart followed) or arrived
  while the set was empty.
"""

from __future__ import annotations

import copy
import math
import numbers
import threading
import weakref
from concurrent.futures import Executor, ProcessPoolExecutor
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import _jit
from . import _kernels as K
from . import _validate as V
from ._compare import fields_equal
from ._packing import bank_bytes, decode_symbol, frozen, kernel_arrays, writable
from ._window import WindowState, ring_rows, window_run
from .bank import ModelBank
from .effective import check_obs_noise, effective_bank
from .errors import CtxfilterError, EmptyContextError, ParameterTypeError, ValidationError
from .noise import Noise
from .trials import Trial

__all__ = ["ContextFilter", "FilterResult", "ContextRegistry", "filter_batch", "Prediction"]

_ON_EMPTY = {"reset": K.EMPTY_RESET, "keep": K.EMPTY_KEEP, "raise": K.EMPTY_RAISE, "skip": K.EMPTY_SKIP}
_NO_SKIPS = np.zeros(0, dtype=np.int64)
_NO_SKIPS.setflags(write=False)
_F64 = np.dtype(np.float64)
_NDARRAY = np.ndarray


# ----------------------------------------------------------------------------- helpers

MAX_SKIPS = 64
"""The largest ``max_skips``: the filter keeps one effective bank per step count (``max_skips + 1``)."""


def _on_empty_code(on_empty, owner):
    if not isinstance(on_empty, str) or on_empty not in _ON_EMPTY:
        raise ValidationError(f"The 'on_empty' parameter of {owner} must be one of {sorted(_ON_EMPTY)}; got {on_empty!r}.")
    return _ON_EMPTY[on_empty]


def _skip_options(bank, on_empty, obs_noise, max_skips, carry, owner):
    """Validate the outlier and observation-noise options; returns (obs_noise, max_skips, carry, skipping)."""
    obs_noise = check_obs_noise(obs_noise, bank.dim, owner)
    max_skips = V.integer(max_skips, "max_skips", owner, minimum=0, maximum=MAX_SKIPS)
    if isinstance(carry, bool) or not isinstance(carry, (int, float, np.integer, np.floating)):
        raise ParameterTypeError(f"The 'carry' parameter of {owner} must be a number in [0, 1); got {carry!r}.")
    carry = float(carry)
    if not 0.0 <= carry < 1.0:
        raise ValidationError(f"The 'carry' parameter of {owner} must be in [0, 1); got {carry!r}.")
    if carry > 0 and on_empty not in ("reset", "skip"):
        raise ValidationError(f"The 'carry' parameter of {owner} applies to on-empty restarts (on_empty 'reset' or "
                              f"'skip'); got carry={carry!r} with on_empty={on_empty!r}.")
    skipping = on_empty == "skip" or carry > 0
    if on_empty != "skip":
        max_skips = 0
    if bank.kind == "linear" and any(mdl.step_scale > 0.0 for mdl in bank.models):
        # the k-step and observation-noise models of step-scaled noise have no closed form
        # (the scale depends on the unobserved intermediate states): refused, not approximated
        if obs_noise is not None:
            raise ValidationError(f"The 'obs_noise' parameter of {owner} is not defined for a bank with step-scaled "
                                  f"noise (some model has step_scale > 0); got obs_noise={obs_noise!r}.")
        if max_skips > 0:
            raise ValidationError(f"The 'max_skips' parameter of {owner} must be 0 for a bank with step-scaled noise "
                                  f"(the k-step model of step-scaled noise is not defined); got max_skips={max_skips} "
                                  f"with on_empty='skip'.")
    return obs_noise, max_skips, carry, skipping


def _log_matmul(A, B):
    """``log(exp(A) @ exp(B))`` for log-probability matrices, exact where a plain product would
    underflow: a row/column-scaled product, with every structurally possible entry that comes out
    below ``1e-280`` (or zero) in the scaled product recomputed by a log-sum-exp over its paths."""
    fa, fb = np.isfinite(A), np.isfinite(B)
    a = np.where(fa.any(axis=1), np.max(np.where(fa, A, -np.inf), axis=1), 0.0)
    b = np.where(fb.any(axis=0), np.max(np.where(fb, B, -np.inf), axis=0), 0.0)
    with np.errstate(under="ignore", divide="ignore"):
        S = np.exp(A - a[:, None]) @ np.exp(B - b[None, :])
        C = np.log(S) + a[:, None] + b[None, :]
    possible = (fa.astype(np.float64) @ fb.astype(np.float64)) > 0
    for i, j in np.argwhere(possible & (S < 1e-280)):
        terms = A[i, :] + B[:, j]
        terms = terms[np.isfinite(terms)]
        top = terms.max()
        C[i, j] = top + np.log(np.sum(np.exp(terms - top)))
    C[~possible] = -np.inf
    return C


def _markov_steps(logT, steps):
    """``log`` of every model's 2-, 3-, ..., ``steps``-step transition matrices, in the packed symbol codes of
    ``logT`` (a list of (S', S', n) arrays), computed in log space (a k-step probability such as 1e-400 stays
    finite: it is possible).  Each power is the previous one times one step: ``steps - 1`` products per model."""
    out = [np.empty_like(logT) for _ in range(steps - 1)]
    for k in range(logT.shape[2]):
        L = logT[:, :, k]
        acc = L
        for j in range(steps - 1):
            acc = _log_matmul(acc, L)
            out[j][:, :, k] = acc
    return out


def _sparse_steps(model, s: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``steps``-step transition probabilities out of symbol ``s`` by propagating the sparse
    rows (next symbols, probabilities): memory grows with the symbols reached, not with ``S``."""
    v = {int(s): 1.0}
    for _ in range(steps):
        nxt: dict[int, float] = {}
        for u, pu in v.items():
            cols, p = model.row(u)
            for c, pc in zip(cols.tolist(), p.tolist()):
                nxt[c] = nxt.get(c, 0.0) + pu * pc
        v = nxt
    keys = np.array(sorted(v), dtype=np.int64)
    return keys, np.array([v[k] for k in keys.tolist()], dtype=np.float64)


# per bank (weakly: the tables go with the bank), up to _STEP_CACHE_PER_BANK (obs_noise, max_skips) entries
_STEP_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_STEP_CACHE_PER_BANK = 8
_STEP_LOCK = threading.Lock()


def _step_banks(bank, obs_noise, max_skips):
    """The effective banks of 1 … max_skips + 1 steps and their stacked kernel arrays (Pk, logTk, flags).

    Cached per bank (banks and noise objects are immutable values), so repeated ``filter_batch``
    calls do not rebuild them; the cache holds the bank weakly, so its k-step tables (8 S² n k bytes
    for a symbol bank) are released with it.
    """
    key = (obs_noise, max_skips)
    with _STEP_LOCK:
        hit = _STEP_CACHE.get(bank, {}).get(key)
    if hit is not None:
        banks, Pk, logTk, flags = hit
        return [bank if b is None else b for b in banks], Pk, logTk, flags
    banks, Pk, logTk, flags = _build_step_banks(bank, obs_noise, max_skips)
    with _STEP_LOCK:
        per = _STEP_CACHE.setdefault(bank, {})
        if len(per) >= _STEP_CACHE_PER_BANK:
            per.pop(next(iter(per)))
        # the bank itself is kept out of its own entry (a strong reference would keep it alive)
        per[key] = ([None if b is bank else b for b in banks], Pk, logTk, flags)
    return banks, Pk, logTk, flags


def _per_bank(cache: weakref.WeakKeyDictionary, bank, sources: tuple, make):
    """``make()``, cached in ``cache`` per bank (held weakly) while its ``sources`` stay the same objects."""
    with _STEP_LOCK:
        hit = cache.get(bank)
    if hit is not None and all(a is b for a, b in zip(hit[0], sources)):
        return hit[1]
    value = make()
    with _STEP_LOCK:
        cache[bank] = (sources, value)
    return value


_KARRAYS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _bank_kernel_arrays(bank):
    """:func:`kernel_arrays` of ``bank.packed``, cached per bank (held weakly) while its packed arrays stay the same."""
    pk = bank.packed
    return _per_bank(_KARRAYS, bank, (pk,), lambda: kernel_arrays(pk))


_KBYTES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _bank_bytes(bank, pk):
    """:func:`~ctxfilter._packing.bank_bytes` of ``pk`` (``bank``'s kernel arrays), cached per bank (held weakly)."""
    return _per_bank(_KBYTES, bank, (pk.P, pk.logT, pk.dom), lambda: bank_bytes(pk.P, pk.logT, pk.dom))


def _build_step_banks(bank, obs_noise, max_skips):
    steps = max_skips + 1
    if bank.kind == "linear":
        banks = [effective_bank(bank, obs_noise, k) for k in range(1, steps + 1)]
        pk = banks[0].packed
        Pk = np.ascontiguousarray(np.stack([b.packed.P for b in banks]))
        flags = np.array(np.bitwise_or.reduce(np.stack([b.packed.flags for b in banks]), axis=0), dtype=np.int64)
        logTk = np.ascontiguousarray(np.stack([pk.logT] * steps))
    else:
        banks = [bank] * steps
        pk = bank.packed
        Pk = np.ascontiguousarray(np.stack([pk.P] * steps))
        flags = np.array(pk.flags, dtype=np.int64)
        logTk = np.ascontiguousarray(np.stack([pk.logT] + _markov_steps(pk.logT, steps)))
    return banks, frozen(Pk), frozen(logTk), frozen(flags)    # read-only views (the kernels get writable(...))


def _unpack_mask(words: np.ndarray, n: int) -> frozenset:
    """The model indices ``< n`` whose bits are set in ``words`` (little-endian ``uint64`` words)."""
    if words.shape[0] == 1:                  # one word (n <= 64): its set bits, lowest first, in Python
        w = int(words[0]) & ((1 << n) - 1)
        out = []
        while w:
            low = w & -w
            out.append(low.bit_length() - 1)
            w ^= low
        return frozenset(out)
    bits = np.unpackbits(words.astype("<u8").view(np.uint8), bitorder="little")[:n]
    return frozenset(np.flatnonzero(bits).tolist())


class ContextRegistry:
    """Gives each distinct (policy, context set) a small integer id, in order of first appearance.

    One registry can be shared by many filters and runs so that ids agree across them.
    ``registry[id]`` gives ``(policy, frozenset)``; ``registry.id(policy, ctx)`` the id.
    It takes no lock: filters in several threads may share one under CPython's GIL (a new
    id is one dict store and one list append), not on a free-threaded build without a lock
    of the caller's around them.

    Examples
    --------
    >>> from ctxfilter import ContextRegistry
    >>> reg = ContextRegistry()
    >>> reg.id(0, {1, 2}), reg.id(1, {1, 2}), reg.id(0, [2, 1])
    (0, 1, 0)
    >>> reg[1]
    (1, frozenset({1, 2}))
    """

    def __init__(self) -> None:
        self._ids: dict[tuple[int, frozenset], int] = {}
        self._items: list[tuple[int, frozenset]] = []

    def id(self, policy: int, ctx: Iterable[int]) -> int:
        """The id of ``(policy, ctx)``, a new one if it was not seen before.

        Parameters
        ----------
        policy : int
            The policy.
        ctx : iterable of int
            The context set (model indices).

        Returns
        -------
        int
            Its id: ids are ``0, 1, …`` in order of first appearance.

        Raises
        ------
        ParameterTypeError
            If ``policy`` is not an integer or ``ctx`` not an iterable.
        """
        if type(policy) is not int or policy < 0:       # (the filter's own calls pass ints >= 0)
            policy = V.integer(policy, "policy", "ContextRegistry.id", minimum=0)
        if isinstance(ctx, (str, bytes)):               # an iterable, but of characters (review 13 #10)
            raise ParameterTypeError(f"The 'ctx' parameter of ContextRegistry.id must be an iterable of model "
                                     f"indices; got {V.fmt(ctx)} ({type(ctx).__name__}).")
        try:
            key = (policy, frozenset(ctx))
        except TypeError:
            raise ParameterTypeError(f"The 'ctx' parameter of ContextRegistry.id must be an iterable of model "
                                     f"indices; got {V.fmt(ctx)} ({type(ctx).__name__}).") from None
        i = self._ids.get(key)
        if i is None:
            i = len(self._items)
            self._ids[key] = i
            self._items.append(key)
        return i

    def __getitem__(self, i: int) -> tuple[int, frozenset]:
        return self._items[i]

    def __len__(self) -> int:
        return len(self._items)

    def __iter__(self):
        return iter(self._items)

    def __contains__(self, key) -> bool:
        return (int(key[0]), frozenset(key[1])) in self._ids


@dataclass(frozen=True, eq=False)
class Prediction:
    """Belief-weighted mixture prediction of the next observation (:meth:`ContextFilter.predict`).

    Parameters
    ----------
    mean : numpy.ndarray, shape (d,) or (S,)
        Continuous banks: the mean of the next observation.  Symbol banks: the
        probability of each next symbol (sums to 1, or less if a model of the context
        set is at a terminal symbol).
    cov : numpy.ndarray, shape (d, d), or None
        Continuous banks: the covariance of the next observation (symmetric).  ``None``
        for symbol banks.
    """

    mean: np.ndarray
    cov: np.ndarray | None

    __eq__ = fields_equal                 # arrays compared by value (the generated __eq__ raises on them)
    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False, repr=False)
class FilterResult:
    r"""Result of filtering one trajectory (:meth:`ContextFilter.run`, :func:`filter_batch`).

    Built by the filter, not by hand; every parameter is kept as the attribute of the
    same name.  ``len(result)`` is the number ``T`` of observations.  Results of
    :func:`filter_batch` (and, on :meth:`ContextFilter.run`'s few-argument path — a float64
    ``(T, d)`` trajectory with nothing missing, no ``"skip"``, ``carry`` or window — every
    per-step field but ``mu`` and ``skipped``) are made on first access from the kernel's
    outputs, as ``final_log_mu`` is: the same values, and a pickled result holds its own
    fields.

    Parameters
    ----------
    policy : int
        The policy the trajectory was filtered with.
    context_ids : numpy.ndarray of int64, shape (T,)
        Registry id of the context set after each observation.
    context_sets : dict
        Id -> frozenset of model indices, for the sets this run visited.
    mu : numpy.ndarray, shape (T, n), or None
        Beliefs after each observation (exactly 0 outside the context set); ``None``
        with ``return_mu=False``.
    change_points : numpy.ndarray of int64, shape (c,)
        Steps ``t >= 1`` whose observation changed the context set.
    restarts : numpy.ndarray of int64, shape (r,)
        Steps at which an on-empty restart happened.
    log_likelihoods : numpy.ndarray, shape (T,), or None
        Per-observation log-likelihood :math:`\ell_t` (see the Notes of
        :class:`ContextFilter`); ``None`` with ``return_mu=False``, whose kernel
        normalises the beliefs only when it must and so never forms the per-step values.
    log_likelihood : float
        The total, :math:`\log p(z_1 … z_T \mid z_0) = \sum_t \ell_t` (with
        ``return_mu=False`` computed from telescoping log-normalisers, the same number
        to rounding).
    registry : ContextRegistry, optional
        The registry the ids come from.
    final_log_mu : numpy.ndarray, shape (n,), optional
        Normalised log beliefs after the last observation, ``-inf`` exactly outside the
        final context set.  After a long run a model in the context set can have
        ``mu == 0.0`` by underflow while its log belief is finite: the context set
        (``isfinite(final_log_mu)``), not ``mu == 0``, is what "ruled out" means.
    skipped : numpy.ndarray of int64, shape (s,)
        Steps whose observation was skipped as an outlier (``on_empty="skip"``; empty
        otherwise).

    See Also
    --------
    ContextGraph : the diagram of the context sets of many results.

    Examples
    --------
    >>> from ctxfilter import ContextFilter
    >>> from ctxfilter.systems import figure1
    >>> system = figure1()
    >>> trial = system.sample_trial(policy=0, rng=3)
    >>> res = ContextFilter(system.bank).run(trial.observations, policy=0)
    >>> len(res) == len(trial), res.mu.shape == (len(trial), len(system.bank))
    (True, True)
    >>> start, stop, final = res.segments()[-1]     # the final context
    >>> stop == len(trial), sorted(final) == [trial.annotations["model"]]
    (True, True)
    >>> bool(abs(res.log_likelihood - res.log_likelihoods.sum()) < 1e-9)
    True
    """

    policy: int
    context_ids: np.ndarray
    context_sets: dict
    mu: np.ndarray | None
    change_points: np.ndarray
    restarts: np.ndarray
    log_likelihoods: np.ndarray | None
    log_likelihood: float
    registry: ContextRegistry | None = field(repr=False, compare=False, default=None)
    final_log_mu: np.ndarray | None = field(repr=False, compare=False, default=None)
    skipped: np.ndarray = field(default_factory=lambda: _NO_SKIPS)

    __eq__ = fields_equal                 # arrays compared by value (the generated __eq__ raises on them)
    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        T = len(self)
        final = sorted(self.context_sets[int(self.context_ids[-1])]) if T else []
        shown = "{" + ", ".join(map(str, final[:8])) + (", ..." if len(final) > 8 else "") + "}"
        return (f"FilterResult(policy={self.policy}, T={T}, n_contexts={len(set(self.context_ids.tolist()))}, "
                f"changes={self.change_points.size}, restarts={self.restarts.size}, skipped={self.skipped.size}, "
                f"final={shown}, log_likelihood={self.log_likelihood:.6g})")

    def __len__(self) -> int:
        return self.context_ids.shape[0]

    def __getstate__(self):
        # a filter_batch result pickles its own fields, not the whole batch it slices them from
        d = self.__dict__
        batch = d.get("_batch")
        if batch is None:
            return d
        state = {k: v for k, v in d.items() if k not in ("_batch", "_i")}
        for name in _BATCH_FIELDS:
            state[name] = getattr(self, name)
        if "final_log_mu" not in state and "_raw_log_b" not in state:
            state["_raw_log_b"] = batch.log_b[d["_i"]]
        return state

    def contexts(self) -> list[frozenset]:
        """The context set after each observation.

        Returns
        -------
        list of frozenset of int
            ``T`` sets of model indices.
        """
        return [self.context_sets[i] for i in self.context_ids.tolist()]

    def segments(self) -> list[tuple[int, int, frozenset]]:
        """Maximal runs of one context.

        Returns
        -------
        list of tuple (int, int, frozenset of int)
            ``(start, stop, set)`` per run, ``stop`` exclusive, in order; they tile
            ``0 … T``.
        """
        ids = self.context_ids
        bounds = np.concatenate([[0], np.flatnonzero(ids[1:] != ids[:-1]) + 1, [ids.shape[0]]])
        return [(int(a), int(b), self.context_sets[int(ids[a])]) for a, b in zip(bounds[:-1], bounds[1:])]


class _FinalLogMu:
    """``FilterResult.final_log_mu`` computed on first access from the kernel's final log beliefs.

    A non-data descriptor: a value given to ``__init__`` (or computed once) lives in the
    instance's ``__dict__`` and wins.  :meth:`ContextFilter.run` stores the raw beliefs
    (``_raw_log_b``, a copy of its own) instead of normalising them per call, a
    :func:`filter_batch` result finds them in its :class:`_Batch`; the value is
    :func:`_normalised_row` of them, the same bits as when it was computed eagerly.
    """

    def __get__(self, obj, cls=None):
        if obj is None:
            return None                      # the field's default, as the dataclass had it
        d = obj.__dict__
        raw = d.get("_raw_log_b")
        if raw is None and "_batch" in d:    # a filter_batch result: its row of the batch's final log beliefs
            # (run()'s results have their _raw_log_b)
            raw = d["_batch"].log_b[d["_i"]]
        value = None if raw is None else _normalised_row(raw)
        d["final_log_mu"] = value
        return value


FilterResult.final_log_mu = _FinalLogMu()      # type: ignore[assignment]


_ZERO = np.zeros(1, dtype=np.int64)
_NONFINITE = K.STATUS_NONFINITE
# run()'s few-argument kernel for trajectories of at most this many model-steps: its outputs are slices of one
# buffer, and its hot loop measured ≈ 4.5 % slower than run_one's on separate arrays (d = 2, n = 64, 20,000
# steps; LLVM cannot tell the slices apart) — less than its ≈ 3 µs saved per call up to about this size
_DENSE_MAX = 32768
# run_plane (the phase plane's kernel, its outputs in the same buffers) measured no slower than run_one's
# separate arrays: n = 64, d = 2, 20,000 steps 1.03x / 1.04x (beliefs off / on; 500 steps, against run_dense,
# 1.23x / 1.10x; ab_inprocess, README): a plane trajectory of any length goes there
_PLANE_MAX = 2 ** 62


def _stack_rows(T):
    """``K.pairwise_stack(T)`` (the pairwise sum's stack rows the few-argument kernels take for ``T`` steps)
    without a compiled call: what :meth:`ContextFilter._run_dense` / ``_run_skip_dense`` allocate."""
    return T.bit_length() + 4


# run_skip_dense's compiled copies (K.skip_kernels_for), by the name _first_call keeps their entry under
_SKIP_DENSE_NAMES = {**{(d, False): f"run_skip_dense_d{d}" for d in K.FUSED_DIMS}, (2, True): "run_skip_plane"}
_EMPTY_RAISE = K.EMPTY_RAISE
# run()'s kernels called through their compiled entry points (the dispatcher's typing of every argument skipped):
# resolved at the first call from the types of its arguments, which the callers keep fixed (their own buffers
# and a trajectory checked to be a C-contiguous, aligned, writable float64 array); the dispatcher if numba's
# compiled overloads are not where they are expected
_ENTRIES: dict = {}


def _first_call(name, args, disp=None):
    """Call kernel ``K.<name>`` (or ``disp``) through numba's dispatcher, then keep its compiled entry point for
    ``args``' types under ``name``.  Returns ``(the call's result, that entry point)``: a caller keeping the entry
    takes it from here, not back from ``_ENTRIES``, where another thread's first call may have put its own
    (review 17 #3)."""
    disp = getattr(K, name) if disp is None else disp
    out = disp(*args)
    numba = _jit.load()
    entry = _jit.compiled_entry(disp, tuple(numba.typeof(a) for a in args))
    entry = disp if entry is None else entry
    _ENTRIES[name] = entry
    return out, entry


_NO_STEPS = np.zeros(0, dtype=np.int64)     # shared by every result without change points: read-only
_NO_STEPS.setflags(write=False)


def _one_result(registry, unpacked, policy, n, nseg, seg, masks, ll, rs, mu, log_b, skipped=None) -> FilterResult:
    """The :class:`FilterResult` of one kernel run: what :func:`_build_results` gives, built without its batch machinery.

    ``unpacked`` caches ``mask bytes -> frozenset`` (a filter's own, so each set is
    unpacked once per filter); ids are registered in order of first appearance, as there.
    ``log_b`` (the run's final log beliefs, owned by the result) is normalised into
    ``final_log_mu`` on first access only.
    """
    sets = {}
    ids = []
    for j in range(nseg):
        row = masks[j]
        key = row.tobytes()
        ctx = unpacked.get(key)
        if ctx is None:
            ctx = _unpack_mask(row, n)
            if len(unpacked) < 4096:
                unpacked[key] = ctx
        i = registry.id(policy, ctx)
        ids.append(i)
        sets[i] = ctx
    if nseg == 1:
        change_points = _NO_STEPS
        seg.fill(ids[0])                     # seg is the run's own array: it becomes the ids
        context_ids = seg
    else:
        change_points = seg.searchsorted(np.arange(1, nseg))   # seg steps up by one at each change
        context_ids = np.array(ids, dtype=np.int64)[seg]
    context_ids.setflags(write=False)
    res = object.__new__(FilterResult)
    res.__dict__.update(policy=policy, context_ids=context_ids, context_sets=sets, mu=mu,
                        change_points=change_points, restarts=rs.nonzero()[0],
                        log_likelihoods=None if mu is None else ll,
                        log_likelihood=float(np.add.reduceat(ll, _ZERO)[0]), registry=registry, _raw_log_b=log_b,
                        skipped=_NO_SKIPS if skipped is None else skipped.nonzero()[0])
    return res


def _normalised_log(log_b: np.ndarray) -> np.ndarray:
    """Rows of log beliefs shifted so that each row's exp sums to 1 (``-inf`` stays ``-inf``).

    Rows with every entry finite are done together (the same operations on each row, so
    the same bits as one row at a time); the others one by one, on their finite entries.
    """
    log_b = np.atleast_2d(log_b)
    out = np.full(log_b.shape, -np.inf)
    fin = np.isfinite(log_b)
    full = fin.all(axis=1)
    if full.any():
        rows = log_b[full]
        mx = rows.max(axis=1)
        out[full] = rows - (mx + np.log(np.sum(np.exp(rows - mx[:, None]), axis=1)))[:, None]
    for i in np.flatnonzero(~full).tolist():
        _normalise_finite(log_b[i], fin[i], out[i])
    out.setflags(write=False)
    return out


def _normalise_finite(row: np.ndarray, fin: np.ndarray, out: np.ndarray) -> None:
    """``out[fin]`` = the finite entries ``row[fin]`` shifted so that their exp sums to 1 (a row with ``-inf``)."""
    if fin.any():
        r = row[fin]
        mx = r.max()
        out[fin] = r - (mx + np.log(np.sum(np.exp(r - mx))))


def _normalised_row(row: np.ndarray) -> np.ndarray:
    """:func:`_normalised_log` of one row (the same bits), with fewer calls: its operations on this row only."""
    if not math.isfinite(np.add.reduce(row)):          # some entry -inf (or a sum that overflows)
        fin = np.isfinite(row)
        if fin.all():                                  # an overflowing sum: the batch's rows-at-once branch
            return _normalised_log(row)[0]
        out = np.full(row.shape, -np.inf)
        _normalise_finite(row, fin, out)               # (its row-by-row branch, on this row)
        out.setflags(write=False)
        return out
    mx = row.max()
    out = row - (mx + np.log(np.add.reduce(np.exp(row - mx))))    # (np.sum is np.add.reduce behind a wrapper)
    out.setflags(write=False)
    return out


def _build_results(bank, registry, policies, offsets, nsegs, seg, masks, ll, restarts, mu, log_b,
                   skipped=None) -> list:
    """The :class:`FilterResult` of every trajectory of a kernel run, built with whole-batch array operations.

    Trajectory ``i`` has rows ``offsets[i]:offsets[i+1]`` of the kernel outputs and
    ``nsegs[i]`` context segments, whose bit masks are the first ``nsegs[i]`` of its rows
    of ``masks``.  Each distinct (policy, set) is unpacked and registered once, here, in
    order of first appearance.  The results share one :class:`_Batch` of the whole-batch
    arrays and slice their per-trajectory fields from it on first access (the same
    values, and the same bits, as slicing them here: most callers read few fields of few
    results, and a result of a few scalars is cheaper to build and to collect).
    """
    n = len(bank)
    N = len(policies)
    offsets = np.asarray(offsets, dtype=np.int64)
    starts = offsets[:-1]
    nsegs = np.asarray(nsegs, dtype=np.int64)
    seg_base = np.zeros(N, dtype=np.int64)                 # first segment of each trajectory
    np.cumsum(nsegs[:-1], out=seg_base[1:])
    traj_of_seg = np.repeat(np.arange(N), nsegs)
    seg_rows = starts[traj_of_seg] + (np.arange(traj_of_seg.shape[0]) - seg_base[traj_of_seg])
    pol = np.asarray(policies, dtype=np.int64)
    keys = _set_keys(pol, traj_of_seg, masks[seg_rows], n)
    uniq, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    uid_ids = np.empty(len(uniq), dtype=np.int64)
    uid_set = {}
    for u in np.argsort(first, kind="stable").tolist():   # in order of first appearance: ids stay as before
        f = int(first[u])
        ctx = _unpack_mask(masks[seg_rows[f]], n)
        i = registry.id(int(pol[traj_of_seg[f]]), ctx)
        uid_ids[u] = i
        uid_set[i] = ctx
    seg_id = uid_ids[inverse.ravel()]
    batch = _Batch(offsets, seg_base, nsegs, seg_id, uid_set, seg, mu, ll, restarts, skipped, log_b)
    totals = (np.add.reduceat(ll, starts) if N else np.zeros(0)).tolist()
    new = object.__new__
    out: list[FilterResult] = []
    append = out.append
    for i, (p, total) in enumerate(zip(pol.tolist(), totals)):
        res = new(FilterResult)
        d = res.__dict__                     # the other fields: _FromBatch, on first access
        d["policy"] = p
        d["log_likelihood"] = total
        d["registry"] = registry
        d["_batch"] = batch
        d["_i"] = i
        append(res)
    return out


def _set_keys(pol, traj_of_seg, seg_masks, n):
    """One key per segment, equal exactly when (policy, context set) is: for ``np.unique``.

    A bank of fewer than 64 models whose policies' indices fit above its mask bits: one
    ``uint64`` (``mask | policy index << n``; sorting it is several times faster than
    sorting the void rows); otherwise the (policy, mask words) row as one void item.
    """
    if seg_masks.shape[1] == 1 and n < 64:
        ps, pi = np.unique(pol, return_inverse=True)
        words = seg_masks[:, 0]
        if ps.shape[0] <= 1 << (64 - n) and (words.shape[0] == 0 or int(words.max()) >> n == 0):
            return words | (pi[traj_of_seg].astype(np.uint64) << np.uint64(n))
    keys = np.column_stack([pol[traj_of_seg].astype(np.uint64), seg_masks])
    return np.ascontiguousarray(keys).view(np.dtype((np.void, keys.shape[1] * 8))).ravel()


_BLOCK_BITS = 12
BATCH_BLOCK = 1 << _BLOCK_BITS       # results whose lazy fields are made together (see _Batch)


class _Batch:
    """The whole-batch kernel outputs behind the results of one :func:`_build_results` call.

    Read-only once built: a result's fields are taken from it the first time one of them
    is read (:class:`_FromBatch`) and kept in the result's ``__dict__``.  The first such
    request of any result makes the fields of its block of ``BATCH_BLOCK`` results at once,
    one list per field (:meth:`_columns`: slices of the shared arrays and small dicts, the
    per-step lists found for the whole batch; about a microsecond per result, a third of
    making them one result at a time) — a block, not the whole batch, so that reading a
    few results of a huge batch costs a few blocks (review 14 #4: 0.76 s and 150 MiB for
    one field of one result of 200,000).  A race between threads makes equal values twice.
    """

    __slots__ = ("offsets", "seg_base", "nsegs", "seg_id", "sets", "seg", "mu", "ll", "restarts", "skipped",
                 "log_b", "_ids", "_steps", "_rows")

    def __init__(self, offsets, seg_base, nsegs, seg_id, sets, seg, mu, ll, restarts, skipped, log_b):
        self.offsets = offsets.tolist()
        self.seg_base = seg_base.tolist()
        self.nsegs = nsegs.tolist()
        self.seg_id = seg_id
        self.sets = sets
        self.seg = seg
        self.mu = mu
        self.ll = ll
        self.restarts = restarts
        self.skipped = skipped
        self.log_b = log_b
        self._ids = None
        self._steps = {}
        self._rows = {}

    def columns(self, block):
        """The lazy fields of the results of ``block`` (:meth:`_columns`), made at the first request."""
        cols = self._rows.get(block)
        if cols is None:
            lo = block * BATCH_BLOCK
            cols = self._rows[block] = self._columns(lo, min(lo + BATCH_BLOCK, len(self.nsegs)))
        return cols

    def _all_ids(self):
        ids = self._ids
        if ids is None:                      # every row's id, at once
            traj_of_row = np.repeat(np.arange(len(self.nsegs)), np.diff(self.offsets))
            ids = self.seg_id[np.asarray(self.seg_base, dtype=np.int64)[traj_of_row] + self.seg]
            ids.setflags(write=False)
            self._ids = ids
        return ids

    def _columns(self, lo, hi):
        """The lazy fields of results ``lo`` to ``hi - 1``, one list per field in the order of
        ``_BATCH_FIELDS``: context ids, beliefs and per-step log-likelihoods (slices of the batch's arrays,
        made by C loops: ``map`` over one list of ``slice`` objects), sets, and change points, restarts and
        skipped steps (slices of the batch's step lists; the shared empty array for skipped steps without "skip")."""
        offs = self.offsets[lo:hi + 1]
        cuts = list(map(slice, offs, offs[1:]))
        N = len(cuts)
        ids = list(map(self._all_ids().__getitem__, cuts))
        mu = self.mu
        if mu is None:
            mus = lls = [None] * N
        else:
            mus = list(map(mu.__getitem__, cuts))
            lls = list(map(self.ll.__getitem__, cuts))
        sets = self.sets
        seg_id = self.seg_id.tolist()
        css = []
        append = css.append
        for sb, ns in zip(self.seg_base[lo:hi], self.nsegs[lo:hi]):
            if ns == 1:
                k = seg_id[sb]
                append({k: sets[k]})
            else:
                cs = {}
                for k in seg_id[sb:sb + ns]:      # (a loop: cheaper than a comprehension's function here)
                    cs[k] = sets[k]
                append(cs)
        cpl = self._step_slices("change_points", lo, hi)
        rsl = self._step_slices("restarts", lo, hi)
        skl = [_NO_SKIPS] * N if self.skipped is None else self._step_slices("skipped", lo, hi)
        return ids, css, mus, lls, cpl, rsl, skl

    def _step_slices(self, what, lo, hi):
        """Results ``lo`` to ``hi - 1``'s slices of the batch's ``what`` steps (views, writable as a result's
        other per-step arrays but ``context_ids``; a C loop, as the other columns: ``map`` over ``slice`` objects)."""
        steps, cut = self._step_lists(what)
        cut = cut[lo:hi + 1]
        return list(map(steps.__getitem__, map(slice, cut, cut[1:])))

    def _step_lists(self, what):
        """``(positions within their trajectory, cut per trajectory)`` of the batch's ``what`` steps."""
        got = self._steps.get(what)
        if got is None:
            offsets = np.asarray(self.offsets, dtype=np.int64)
            starts = offsets[:-1]
            if what == "change_points":
                seg = self.seg
                flags = np.zeros(seg.shape[0], dtype=bool)
                flags[1:] = seg[1:] != seg[:-1]
                flags[starts] = False
            else:
                flags = self.restarts if what == "restarts" else self.skipped
            pos = np.flatnonzero(flags)
            cut = np.searchsorted(pos, offsets).tolist()
            pos -= starts[np.searchsorted(offsets, pos, side="right") - 1]     # steps within their trajectory
            got = self._steps[what] = (pos, cut)
        return got


def _run_fields(d, batch):
    """The per-step fields of a :meth:`ContextFilter.run` result of the few-argument path, made on first access.

    ``batch`` is ``(ibuf, fbuf, T, ids, sets, nseg, nr, llo)``: the kernel's buffers (``ibuf``: the segment of
    each step in its first ``T`` entries, then the restart steps, then the change points; ``fbuf``: the
    per-step log-likelihoods from ``llo``, ``-1`` with ``return_mu=False``), the id of the one segment or the
    array of them, the filter's cached id -> set dict (copied here: the cache's is shared), the number of
    segments and of restarts.  Fills ``context_ids``, ``context_sets``, ``change_points``, ``restarts`` and
    ``log_likelihoods`` into ``d`` (``mu`` and ``skipped`` are set when the result is made)."""
    ibuf, fbuf, T, ids, sets, nseg, nr, llo = batch
    seg = ibuf[:T]
    if type(ids) is int:
        seg.fill(ids)                        # the buffer's own rows (the result's only): they become the ids
        context_ids = seg
    else:
        context_ids = ids[seg]               # (ids: the cached segment -> id array of this mask sequence)
    context_ids.setflags(write=False)
    d["context_ids"] = context_ids
    d["context_sets"] = sets.copy()
    d["change_points"] = ibuf[2 * T:2 * T + nseg - 1] if nseg > 1 else _NO_STEPS
    d["restarts"] = ibuf[T:T + nr] if nr else _NO_STEPS
    d["log_likelihoods"] = fbuf[llo:llo + T] if llo >= 0 else None


# the fields made on first access (in the order in which a pickled result holds them)
_BATCH_FIELDS = ("context_ids", "context_sets", "mu", "log_likelihoods", "change_points", "restarts", "skipped")


class _FromBatch:
    """A :class:`FilterResult` field of a :func:`filter_batch` result, sliced from its :class:`_Batch` on first access.

    A non-data descriptor, as :class:`_FinalLogMu`: a value in the instance's ``__dict__``
    (given to ``__init__``, or computed once) wins.  The first access of one of them makes
    them all (:meth:`_Batch.columns`).  Without a value and without a batch the attribute
    does not exist, as for the dataclass without this descriptor.
    :meth:`ContextFilter.run`'s few-argument path (``_i = -1``) leaves its per-step fields
    but ``mu`` and ``skipped`` to it (see :func:`_run_fields`).
    """

    def __init__(self, name):
        self.name = name
        self.__doc__ = None                  # not a member of its own in the API pages (the class documents it)

    def __get__(self, obj, cls=None):
        if obj is None:
            raise AttributeError(self.name)
        d = obj.__dict__
        batch = d.get("_batch")
        if batch is None:
            raise AttributeError(f"'FilterResult' object has no attribute {self.name!r}")
        i = d["_i"]
        if i < 0:
            _run_fields(d, batch)
        else:
            b = i >> _BLOCK_BITS
            cols = batch._rows.get(b)
            ids, css, mus, lls, cpl, rsl, skl = cols if cols is not None else batch.columns(b)
            i -= b << _BLOCK_BITS
            d["context_ids"] = ids[i]
            d["context_sets"] = css[i]
            d["mu"] = mus[i]
            d["log_likelihoods"] = lls[i]
            d["change_points"] = cpl[i]
            d["restarts"] = rsl[i]
            d["skipped"] = skl[i]
        return d[self.name]


for _name in _BATCH_FIELDS:
    setattr(FilterResult, _name, _FromBatch(_name))


# ----------------------------------------------------------------------------- the filter

class _Fixed:
    """A :class:`ContextFilter` option fixed at construction: read-only (the kernels' tables, the effective
    banks and the skip state are built from it; setting it raised nothing and left them out of step — with
    ``max_skips`` raised, the kernels read past the step banks built for it)."""

    def __init__(self, name):
        self.name = name

    def __get__(self, obj, cls=None):
        if obj is None:
            return self
        return obj._fixed[self.name]

    def __set__(self, obj, value):
        raise AttributeError(f"ContextFilter.{self.name} is fixed when the filter is made (its kernels' tables are "
                             f"built from it); make a new ContextFilter(..., {self.name}={value!r}) instead.")


class ContextFilter:
    r"""Set-membership and Bayes-belief filter over a :class:`ModelBank` (filterpy-style).

    Parameters
    ----------
    bank : ModelBank
        The models of every controller (continuous or symbol models).
    on_empty : {"reset", "keep", "raise", "skip"}
        What happens when every model is ruled out (see the module notes).
    registry : ContextRegistry, optional
        Where context ids come from; share one to compare ids across filters.
    obs_noise : Noise, optional
        Bounded observation noise (``z = y + v``); the filter then runs on
        :func:`~ctxfilter.effective.effective_bank` ``(bank, obs_noise)``.
    max_skips : int, default 2
        ``on_empty="skip"``: how many emptying observations in a row are skipped as
        outliers before the filter restarts (at most 64: the filter keeps an effective bank
        per step count).
    carry : float, default 0.0
        ``on_empty`` ``"reset"`` / ``"skip"``: weight in ``[0, 1)`` of the beliefs before
        a restart in the restart's prior (0: the priors).
    window : int, optional
        None (default): the paper's context, the models consistent *since the reset*.
        ``W >= 1``: the **windowed context** of :func:`filter_batch` ``(..., window=W)``
        instead — after each observation, the policy's models consistent with the last
        ``W`` observed transitions (the longest shorter window if none is; ``restarted``
        says so), beliefs over the same window; ids from the same registry.  ``update``,
        ``reset`` and ``run`` give what ``filter_batch(window=W)`` gives, step for step;
        a step costs O(n) whatever ``W`` and the points seen, and memory is
        ``min(W + 1, 2 t)`` rows of n (so ``W = 10**12`` is cheap).
        ``on_empty`` ``"reset"`` (the window shrinks, down to the models whose domain
        holds the observation) or ``"raise"`` (an observation no model's domain holds
        raises and changes nothing); not with ``"keep"``, ``"skip"``, ``carry`` or
        ``obs_noise``.  See docs/design.md, "The windowed context".

    Attributes
    ----------
    bank : ModelBank
        The bank given.
    effective_bank : ModelBank
        The bank the kernels run on (``bank`` itself without ``obs_noise``).
    on_empty, obs_noise, max_skips, carry, window
        The options given (``max_skips`` 0 unless ``on_empty="skip"``); read-only: a
        filter with other options is a new ``ContextFilter``.
    registry : ContextRegistry
        Where the context ids come from.
    policy : int or None
        The policy of the last reset (``None`` before the first).
    changed : bool
        Did the last ``update`` (or ``reset``) change the context set.
    restarted : bool
        Did the last ``update`` restart the filter (``on_empty`` ``"reset"`` / ``"skip"``).
    skipped : bool
        Was the last observation skipped as an outlier (``on_empty="skip"``).
    log_likelihood : float
        :math:`\ell_t` of the last observation (see the Notes).

    Raises
    ------
    ParameterTypeError
        If ``bank`` is not a ModelBank or ``registry`` not a ContextRegistry.
    ValidationError
        If ``on_empty`` is unknown, ``obs_noise`` does not fit the bank, or
        ``max_skips`` / ``carry`` is out of range.

    See Also
    --------
    filter_batch : many trajectories at once, in parallel.
    FilterResult : what :meth:`run` returns.

    Notes
    -----
    After a reset with policy :math:`π` at observation :math:`z_0` the context set and
    the beliefs are

    .. math:: K_0 = \{k : π_k = π,\ p_k > 0,\ z_0 \in D_k\}, \qquad
              μ_0(k) = \frac{p_k}{\sum_{j \in K_0} p_j}\,[k \in K_0],

    (:math:`p_k` the bank's priors, :math:`D_k` the domains), and each observation
    :math:`z_t` updates them by set membership and Bayes' rule:

    .. math:: K_t = \{k \in K_{t-1} : p_k(z_t \mid z_{t-1}) > 0\}, \qquad
              μ_t(k) = \frac{μ_{t-1}(k)\, p_k(z_t \mid z_{t-1})}
                            {\sum_j μ_{t-1}(j)\, p_j(z_t \mid z_{t-1})},

    with the log-likelihood of the observation
    :math:`\ell_t = \log \sum_k μ_{t-1}(k)\, p_k(z_t \mid z_{t-1})`.  Since
    :math:`p_k` is zero outside the model's domain and bounded noise support, a model
    leaves the context set exactly when it cannot have produced the transition;
    :math:`K_t` is the set of finite log beliefs, which are kept normalised.  When
    :math:`K_t` would be empty, ``on_empty`` decides (module notes).

    A filter holds one state and is not safe to use from two threads at once (one
    filter per thread; :func:`filter_batch` for many trajectories in parallel).

    Examples
    --------
    >>> from ctxfilter.systems import figure1
    >>> system = figure1()
    >>> f = ContextFilter(system.bank)
    >>> trial = system.sample_trial(policy=0, rng=1)
    >>> f.reset(0, trial.observations[0])
    >>> for z in trial.observations[1:]:
    ...     f.update(z)
    >>> sorted(f.context) == [trial.annotations["model"]]
    True
    """

    # the options fixed at construction (review of session 13: mutating max_skips / carry went unnoticed)
    on_empty = _Fixed("on_empty")
    obs_noise = _Fixed("obs_noise")
    max_skips = _Fixed("max_skips")
    carry = _Fixed("carry")
    window = _Fixed("window")

    def __init__(self, bank: ModelBank, on_empty: str = "reset", registry: ContextRegistry | None = None, *,
                 obs_noise: Noise | None = None, max_skips: int = 2, carry: float = 0.0,
                 window: int | None = None) -> None:
        if not isinstance(bank, ModelBank):
            raise ParameterTypeError(f"The 'bank' parameter of ContextFilter must be a ModelBank; got {type(bank).__name__}.")
        self.bank = bank
        self._on_empty = _on_empty_code(on_empty, "ContextFilter")
        self._fixed: dict[str, Any] = {"on_empty": on_empty}
        if registry is not None and not isinstance(registry, ContextRegistry):
            raise ParameterTypeError("The 'registry' parameter of ContextFilter must be a ContextRegistry or None.")
        self.registry = registry if registry is not None else ContextRegistry()
        obs_noise, max_skips, carry, self._skipping = _skip_options(bank, on_empty, obs_noise, max_skips, carry,
                                                                   "ContextFilter")
        self._fixed.update(obs_noise=obs_noise, max_skips=max_skips, carry=carry)
        self.effective_bank = effective_bank(bank, self.obs_noise)
        n = len(bank)
        pk = kernel_arrays(self.effective_bank.packed)
        self._pk = pk
        self._pmask_rows = list(pk.pmasks)     # one view per policy, made once
        self._policy_rows = {int(p): bank.policy_row(int(p)) for p in bank.policies}   # run()'s fast policy check
        self._n = n
        self._nw = (n + 63) // 64
        self._dim = bank.dim if bank.kind == "linear" else None
        self._fused = self._dim in K.FUSED_DIMS      # run()'s kernels: K.kernels_for(d) (fused hot loop)
        self._n_symbols = bank.n_symbols if bank.kind != "linear" else None
        self._encode = bank.kind != "linear" and pk.symbols is not None
        code = K.EMPTY_SKIP if self._skipping else self._on_empty
        self._cfg = np.array([pk.kind, pk.d, pk.m, code], dtype=np.int64)
        self.skipped = False
        if self._skipping:
            self._banks, Pk, logTk, flags = _step_banks(bank, self.obs_noise, self.max_skips)
            self._Pk, self._logTk, self._flags = writable(Pk), writable(logTk), writable(flags)
            self._sstate = np.array([0, self.max_skips], dtype=np.int64)
            self._saved = (np.empty(n), np.empty((n + 63) // 64, dtype=np.uint64), np.empty(max(pk.d, 1)))
        self._log_b = np.full(n, -np.inf)
        d = pk.d
        self._zprev = np.zeros(max(d, 1))
        self._zshape = (bank.dim,) if bank.kind == "linear" else None
        self._sprev = np.zeros(1, dtype=np.int64)
        self._has_prev = False
        self._work = np.empty(K.scratch_shape(d, n))
        self._ll = np.empty(n)
        self._dom_ok = np.empty(n, dtype=np.bool_)
        self._words = np.zeros((n + 63) // 64, dtype=np.uint64)
        self._pmask = None
        self._unpacked: dict = {}       # mask bytes -> frozenset, for run()'s results
        self._plain = False             # no window, no outliers: update() and run() take the dense kernels
        self._id_cache: tuple = (None, {})   # (registry, {policy: {mask: (id, set)}}), for run()'s fast path
        self._step_head: tuple | None = None
        self._fast: tuple | None = None     # update()'s inline call: (compiled step_dense, bank bytes, state bytes)
        self._no_mu = np.empty((0, n))  # run(return_mu=False)'s beliefs output: none (the kernel never writes it)
        self.policy: int | None = None
        self.changed = False
        self.restarted = False
        self.log_likelihood = 0.0
        self._context: frozenset | None = None
        # ---- the windowed context (window=W): its own state, ctxfilter/_window.py
        self._fixed["window"] = None if window is None else V.integer(window, "window", "ContextFilter", minimum=1,
                                                              maximum=2 ** 62)
        self._win = None
        if self.window is not None:
            if on_empty not in ("reset", "raise") or self._skipping or self.obs_noise is not None:
                raise ValidationError(f"The 'window' parameter of ContextFilter needs on_empty 'reset' or 'raise' and "
                                      f"no carry or obs_noise; got window={self.window} with on_empty={on_empty!r}, "
                                      f"carry={self.carry!r}, obs_noise={self.obs_noise!r}.")
            self._win = WindowState(pk, self.window)
        self._plain = not self._skipping and self._win is None
        # run_dense's leading arguments and the buffer sizes, bound once
        self._dense_head = (n, self._nw, self._zprev.shape[0], (self._cfg, pk.P, pk.flags, pk.logT, pk.dom,
                                                               pk.log_prior))
        # the phase plane's whole-run kernel (run_plane: no general step, nothing missing) and its arguments
        self._plane_head = (self._cfg, pk.P, pk.flags, pk.log_prior) \
            if self._dim == 2 and not pk.flags[K.F_NOISE_SCALE] else None
        self._dense_max = _DENSE_MAX if self._plane_head is None else _PLANE_MAX
        # on_empty="skip" / carry: run()'s few-argument kernel (K.run_skip_dense; phase-space banks, any length)
        self._skip_head = None
        self._skip_entry = None         # its compiled entry point (_first_call), once called
        if self._skipping and self._dim is not None:
            icfg = np.concatenate([self._cfg, self._flags, [self.max_skips]]).astype(np.int64)
            fcfg = np.concatenate([[float(self.carry)], pk.log_prior]).astype(np.float64)
            self._skip_head = (n, self._nw, self._zprev.shape[0], icfg, fcfg, self._Pk)
            self._skip_kind = (self._dim, self._dim == 2 and not self._flags[K.F_NOISE_SCALE])   # skip_kernels_for's
            self._skip_sprev = np.zeros(1, dtype=np.int64)    # (a phase-space bank's previous symbol: always 0)
            self._dense_max = _PLANE_MAX

    # ------------------------------------------------------------------ the windowed context
    def _window_reset(self, policy, missing, zarr, s, z):
        win = self._win
        pmask = self._pmask_rows[self.bank.policy_row(policy)]
        old = self._log_b
        saved = (win.run, win.ring, win.t, win.pmask)
        prior_row = win.start(pmask)
        if missing:
            log_b, alive = prior_row, 1
        else:
            log_b, _, _, _, alive, _ = win.observe(zarr, s, prior_row)
            if alive == 0 and self._on_empty == K.EMPTY_RAISE:
                win.run, win.ring, win.t, win.pmask = saved
                raise EmptyContextError(f"No model of policy {policy} has a domain that holds the observation {z!r}.")
            win.commit()
        first = self.policy is None
        self._window_state(log_b, not missing)
        self.policy = policy
        self._pmask = pmask
        self.changed = first or bool(np.any(np.isfinite(old) != np.isfinite(log_b)))
        self.restarted = False
        self.skipped = False
        self.log_likelihood = 0.0          # a reset point is not a transition (as in run and filter_batch)

    def _window_update(self, missing, zarr, s, z):
        self.skipped = False
        if missing:
            self.changed = self.restarted = False
            self.log_likelihood = 0.0
            return
        win = self._win
        log_b, _, ll, restarted, alive, changed = win.observe(zarr, s, self._log_b)
        if alive == 0 and self._on_empty == K.EMPTY_RAISE:
            raise EmptyContextError(f"No model of the policy has a domain that holds the observation {z!r} "
                                    f"(window={self.window}).")
        win.commit()
        self.changed = changed
        self._window_state(log_b, True)
        self.restarted = restarted
        self.log_likelihood = ll

    def _window_state(self, log_b, observed):
        log_b.setflags(write=False)
        self._log_b = log_b
        self._context = None
        if observed:
            win = self._win
            self._zprev = win.zbuf[1].copy()
            self._sprev = win.sbuf[1:].copy()
            self._has_prev = True
        else:
            self._has_prev = False

    def _window_run(self, zs, policy, return_mu):
        part = V.bank_observations(self.bank, zs, "ContextFilter.run", "zs")
        # on_empty="raise": checked before any id is registered, so a raise changes nothing
        raise_empty = self._on_empty == K.EMPTY_RAISE
        state: list = []
        res = _windowed_batch(self.bank, [part], [policy], self.window, self.registry, return_mu,
                              raise_empty=raise_empty, state=state)[0]
        # the final state from the kernel's own: where reset + updates would leave the filter, without a replay
        Z, S, miss = part
        T = miss.shape[0]
        first = self.policy is None
        old = self._log_b
        t, run, ring, zlast, slast, ll_last, final = state[0]
        pmask = self._pmask_rows[self.bank.policy_row(policy)]
        if t < 0:                              # no observed point: a reset with a missing observation
            self.reset(policy, None)
        else:
            self._win.adopt(t, run, ring, zlast, slast, pmask)
            self._window_state(final, True)
            self.policy = policy
            self._pmask = pmask
            self.skipped = False
        if T == 1:
            self.changed = first or bool(np.any(np.isfinite(old) != np.isfinite(self._log_b)))
        else:
            self.changed = bool(res.context_ids[-1] != res.context_ids[-2])
        self.restarted = bool(res.restarts.size) and int(res.restarts[-1]) == T - 1
        # as filter_batch: 0 for a missing observation and the first one seen
        self.log_likelihood = 0.0 if miss[-1] or t <= 0 else ll_last
        return res

    # ------------------------------------------------------------------ observation checks
    def _one(self, z, owner):
        """Validate one observation; returns (missing, z array (d,), symbol)."""
        bank = self.bank
        missing, arr, sym = V.observation(z, owner, dim=bank.dim, n_symbols=bank.n_symbols)
        if bank.kind != "linear" and not missing:
            arr = self._zprev
            if self._pk.symbols is not None:
                sym = int(self._pk.encode(np.array([sym]))[0])
        return missing, arr, sym

    # ------------------------------------------------------------------ state
    @property
    def context(self) -> frozenset:
        """Indices of the models in the context set :math:`K_t` (a frozenset of int); refused before the
        first reset."""
        if self.policy is None:
            self._need_reset("ContextFilter.context")
        if self._context is None:
            self._context = frozenset(int(k) for k in np.flatnonzero(np.isfinite(self._log_b)))
        return self._context

    @property
    def context_id(self) -> int:
        """The registry id of ``(policy, context)``; refused before the first reset."""
        if self.policy is None:
            raise ValidationError("The filter has no context yet: call reset(policy, z) first.")
        return self.registry.id(self.policy, self.context)

    @property
    def mu(self) -> np.ndarray:
        """Model probabilities :math:`μ_t`, shape ``(n,)``, exactly 0 outside the context set (read-only);
        refused before the first reset."""
        if self.policy is None:
            self._need_reset("ContextFilter.mu")
        out = np.empty((1, self._log_b.shape[0]))
        K.beliefs(self._log_b, out)      # the exp that run() records, bit for bit
        out = out[0]
        out.setflags(write=False)
        return out

    @property
    def log_mu(self) -> np.ndarray:
        """Log beliefs (``-inf`` outside the context set); refused before the first reset."""
        if self.policy is None:
            self._need_reset("ContextFilter.log_mu")
        out = self._log_b.copy()
        out.setflags(write=False)
        return out

    @property
    def likelihood(self) -> float:
        """``exp(log_likelihood)``: the predictive density of the last observation."""
        return float(np.exp(self.log_likelihood))

    def _need_reset(self, owner):
        if self.policy is None:
            raise ValidationError(f"{owner} needs a context: call reset(policy, z) first.")

    # ------------------------------------------------------------------ API
    def reset(self, policy: int, z: ArrayLike | None = None) -> None:
        """Start over with ``policy``: the context set becomes its models whose domain holds ``z``.

        Parameters
        ----------
        policy : int
            The controller now running (one of the bank's policies).
        z : array_like, shape (d,), or int for a symbol bank, optional
            The current observation; ``None`` (or NaN) keeps every model of the policy,
            and the next real observation then plays the part of the reset observation.

        Raises
        ------
        ValidationError
            If ``policy`` is not one of the bank's or ``z`` is of the wrong shape.
        EmptyContextError
            Under ``on_empty="raise"``, if no model's domain holds ``z``.
        """
        owner = "ContextFilter.reset"
        try:
            policy = self.bank.check_policy(policy, owner)
        except ParameterTypeError:
            if _is_sequence(policy) and isinstance(z, (int, np.integer)) and not isinstance(z, bool):
                raise ParameterTypeError(f"{owner} takes (policy, z) — the policy first; got {_what(policy)} for "
                                         f"'policy' and the integer {z!r} for 'z' (note: run takes (zs, policy)).") \
                    from None
            raise
        missing, zarr, s = self._one(z, owner)
        if self._win is not None:
            self._window_reset(policy, missing, zarr, s, z)
            return
        pk = self._pk
        log_b = np.empty_like(self._log_b)
        zbuf = self._zprev.copy()
        sbuf = self._sprev.copy()
        words = self._words.copy()
        pmask = pk.pmasks[self.bank.policy_row(policy)]
        alive, has_prev, changed = K.start(self._cfg, pk.P, pk.flags, pk.dom, pk.log_prior, pmask, log_b, zbuf, sbuf,
                                           missing, zarr if zarr is not None else self._zprev, s, self._dom_ok, words,
                                           self._work)
        if alive == 0 and self._on_empty == K.EMPTY_RAISE:
            raise EmptyContextError(f"No model of policy {policy} has a domain that holds the observation {z!r}.")
        first = self.policy is None
        self._log_b, self._zprev, self._sprev, self._has_prev, self._words = log_b, zbuf, sbuf, has_prev, words
        self.policy = policy
        self._pmask = pmask
        self._step_head = self._fast = None  # update() binds step's arguments when it next runs
        self._context = None
        self.changed = bool(changed) or first
        self.restarted = False
        self.skipped = False
        if self._skipping:
            self._sstate[K.S_RUN] = 0
        self.log_likelihood = 0.0 if alive > 0 else -np.inf

    def _bind_step(self) -> tuple:
        """:func:`~ctxfilter._kernels.step_dense`'s arguments but the observation, bound once per state (update()'s fast call).

        The state (beliefs, previous point and symbol, context words) moves into the
        kernel's state buffer, copied, and the filter's state arrays become views of it;
        ``step_dense`` changes them in place.  Called by ``update`` when the state was
        replaced (``reset`` and ``run`` set ``_step_head`` to None).  Also sets ``_fast``,
        update()'s inline call (:meth:`_fast_entry`).
        """
        pk = self._pk
        n = self._n
        dz = self._zprev.shape[0]
        of, ob, ou, size = K.state_layout(n, pk.d)
        sb = np.empty(size, dtype=np.uint8)
        ist = sb[:of].view(np.int64)
        ist[:K.N_CFG] = self._cfg
        ist[K.I_FLAGS:K.I_FLAGS + K.N_FLAGS] = pk.flags
        ist[K.I_SPREV] = self._sprev[0]
        ist[K.I_HAS_PREV] = 1 if self._has_prev else 0
        fst = sb[of:ob].view(np.float64)
        fst[:n] = pk.log_prior
        fst[n:2 * n] = self._log_b
        fst[3 * n:3 * n + dz] = self._zprev
        bst = sb[ob:ob + 2 * n].view(np.bool_)
        bst[:n] = self._pmask
        ust = sb[ou:].view(np.uint64)
        ust[:] = self._words
        self._log_b = fst[n:2 * n]
        self._zprev = fst[3 * n:3 * n + dz]
        self._sprev = ist[K.I_SPREV:K.I_SPREV + 1]
        self._words = ust
        self._step_head = (_bank_bytes(self.effective_bank, pk), sb)
        self._fast = None
        self._fast_entry()
        return self._step_head

    def _fast_entry(self) -> None:
        """Set ``_fast`` (update()'s inline call) once step_dense's entry point exists: for a phase-space bank not under
        ``on_empty="raise"`` (which saves the state first).  Until numba has compiled the kernel the entry
        point does not exist, and the dispatcher would compile another specialisation for an array the inline
        call takes (a read-only one): the general path's ``_step`` calls this again after each call."""
        if self._on_empty != _EMPTY_RAISE and self._zshape is not None:
            entry = K.step_entry()
            if entry is not K.step_dense:
                self._fast = (entry,) + self._step_head     # type: ignore[operator]

    def _step(self, zarr, s, z) -> int:
        """One step of the plain filter (no window, no outliers) through ``step_dense``; returns its status."""
        head = self._step_head
        if head is None:
            head = self._bind_step()
        if not zarr.flags.aligned or zarr.strides[0] != 8:
            # (an unaligned array is another type to numba: a compilation; and numpy calls a (1,) array of any
            # stride C-contiguous, which the kernel refuses: review 14 #1 — a copy has the plain layout)
            zarr = zarr.copy()
        if self._on_empty == K.EMPTY_RAISE:
            saved = (self._log_b.copy(), self._zprev.copy(), self._sprev.copy(), self._words.copy())
            st, lik, restarted, changed = K.step_dense(*head, zarr, s)
            if st == K.STATUS_EMPTY:
                self._log_b[:] = saved[0]
                self._zprev[:] = saved[1]
                self._sprev[:] = saved[2]
                self._words[:] = saved[3]
                raise EmptyContextError(f"The observation {z!r} ruled out every model of the context set "
                                        f"{self.bank.format_set(self.context)}.")
        else:
            st, lik, restarted, changed = K.step_dense(*head, zarr, s)
        if self._fast is None:
            self._fast_entry()
        if st == K.STATUS_OTHER:          # cannot happen after the copy above: never a silently ignored step
            raise RuntimeError(f"ContextFilter.update: the kernel refused the layout of {zarr!r} "
                               f"(strides {zarr.strides}); please report this")
        if st >= K.STATUS_NONFINITE:
            return st
        self._has_prev = True
        self.changed = changed
        if changed:
            self._context = None
        self.log_likelihood = lik
        self.restarted = restarted
        return st

    def update(self, z: ArrayLike | None) -> None:
        """Incorporate the next observation (the recursion in the class Notes).

        Parameters
        ----------
        z : array_like, shape (d,), or int for a symbol bank
            The observation; ``None`` or NaN marks it missing (nothing changes, and the
            next transition is scored from the last observation seen).

        Raises
        ------
        ValidationError
            If the filter was never reset or ``z`` is of the wrong shape.
        EmptyContextError
            Under ``on_empty="raise"``, if ``z`` rules out every model; the filter
            then stays as it was before the call.
        """
        fast = self._fast
        if fast is not None and type(z) is _NDARRAY and z.dtype is _F64 and z.ndim == 1:
            # _step's common case, inline: step's arguments are bound (so the filter was reset, and is plain:
            # no window, no outliers; a phase-space bank, not under "raise").  The compiled call (fast[0],
            # K.step_entry) trusts its arguments' types: a float64 1-D ndarray here; the kernel checks the
            # rest (shape (d,), contiguous, aligned, finite) before it writes anything
            fn, kb, sb = fast
            st, lik, restarted, changed = fn(kb, sb, z, 0)
            if st < _NONFINITE:
                self._has_prev = True
                self.changed = changed
                if changed:
                    self._context = None
                self.log_likelihood = lik
                self.restarted = restarted
                return
            # not finite or not the kernel's array: the general way below (a missing observation, a bad one,
            # a read-only or strided one)
        else:
            if self.policy is None:
                self._need_reset("ContextFilter.update")
            if self._plain and type(z) is _NDARRAY and z.dtype is _F64 and z.shape == self._zshape \
                    and (fl := z.flags).c_contiguous and fl.writeable:
                # (a read-only array is another type to numba: it goes the general way, which copies it)
                # V.observation's common case: the kernel checks the values (finite) before it writes anything
                if self._step(z, 0, z) < _NONFINITE:
                    return
        missing, zarr, s = self._one(z, "ContextFilter.update")
        if self._win is not None:
            self._window_update(missing, zarr, s, z)
            return
        if missing:
            self.changed = False
            self.restarted = False
            self.skipped = False
            self.log_likelihood = 0.0
            return
        if self._skipping:
            pk = self._pk
            st, lik, restarted, changed, sk = K.step_skip(
                self._cfg, self._Pk, self._flags, self._logTk, pk.dom, pk.log_prior, self._pmask, self._log_b,
                self._zprev, self._sprev, self._has_prev, zarr, s, self._work, self._ll, self._dom_ok, self._words,
                *self._saved, self._sstate, self.carry)
            self._has_prev = self._has_prev or not sk
            self.skipped = bool(sk)
            self.changed = bool(changed)
            if changed:
                self._context = None
            self.log_likelihood = lik
            self.restarted = restarted
            return
        self._step(zarr, s, z)

    def predict(self) -> Prediction:
        r"""Mixture prediction of the next observation from the current belief.

        Continuous banks: mean ``Σ mu_k (A_k y + b_k)`` and covariance
        ``Σ mu_k (C_k + m_k m_kᵀ) − m mᵀ`` with ``C_k`` the exact covariance of model
        ``k``'s truncated noise (times ``s_k(y)²`` for step-scaled noise,
        :meth:`LinearPhaseModel.noise_scale`) — of the effective bank under ``obs_noise``, and of the
        ``k``-step models after ``k - 1`` skipped outliers.  Symbol banks: the
        probability of each next symbol.

        Returns
        -------
        Prediction
            ``mean`` (and ``cov`` for continuous banks) of the next observation.

        Raises
        ------
        EmptyContextError
            If the context set is empty.
        ValidationError
            If the filter was never reset, has seen no observation, or the alphabet is
            too large for a dense vector.

        Notes
        -----
        With :math:`m_k = A_k z_t + b_k` and :math:`C_k` the exact covariance of model
        :math:`k`'s truncated noise,

        .. math:: \hat z = \sum_{k \in K_t} μ_t(k)\, m_k, \qquad
                  \hat C = \sum_{k \in K_t} μ_t(k) \bigl(s_k(z_t)^2 C_k + (m_k - \hat z)(m_k - \hat z)ᵀ\bigr),

        with :math:`s_k(z) = 1 + κ_k \lVert m_k - z \rVert_2` the noise scale of a model
        with step-scaled noise (``step_scale`` :math:`κ_k`; 1 without).
        """
        self._need_reset("ContextFilter.predict")
        ctx = sorted(self.context)
        if not ctx:
            raise EmptyContextError("predict() needs a non-empty context set; every model has been ruled out.")
        if not self._has_prev:
            raise ValidationError("predict() needs an observation: the reset observation was missing and none has "
                                  "arrived since.")
        mu = np.exp(self._log_b[ctx])
        mu = mu / mu.sum()
        run = int(self._sstate[K.S_RUN]) if self._skipping else 0
        if self.bank.kind == "markov":
            if self.bank.n_symbols > self.bank.models[0].DENSE_LIMIT:
                raise ValidationError(f"predict() returns a dense vector over the alphabet; {self.bank.n_symbols} "
                                      "symbols are too many. Use the models' row(s) (sparse) with mu.")
            prev = decode_symbol(self._pk.symbols, self._sprev[0])
            probs = np.zeros(self.bank.n_symbols)
            for wk, k in zip(mu, ctx):
                if run == 0:
                    nxt, p = self.bank.models[k].row(prev)
                    probs[nxt] += wk * p
                else:      # run + 1 steps after the last accepted symbol (skipped outliers between)
                    nxt, p = _sparse_steps(self.bank.models[k], prev, run + 1)
                    probs[nxt] += wk * p
            return Prediction(probs, None)
        # the next observation is run + 1 steps after the last accepted one (skipped outliers between)
        models = (self._banks[run] if self._skipping else self.effective_bank).models
        y = self._zprev
        means = np.array([models[k].A @ y + models[k].b for k in ctx])
        mean = mu @ means
        cov = np.zeros((self.bank.dim, self.bank.dim))
        for wk, k, mk in zip(mu, ctx, means):
            dm = mk - mean
            ck = models[k].noise.cov
            if models[k].step_scale > 0.0:
                sk = float(models[k]._scales(y[None, :])[0])
                if not sk < 1e150:          # its square, the covariance's factor, would overflow (review 12 #2)
                    raise ValidationError(f"ContextFilter.predict: model {k}'s noise scale at the last observation "
                                          f"is {sk:.3g} (1 + step_scale * |predicted step|); the predicted "
                                          "covariance is not representable in float64.")
                ck = ck * (sk * sk)
            cov += wk * (ck + np.outer(dm, dm))

        return Prediction(mean, 0.5 * (cov + cov.T))

    def run(self, zs: ArrayLike, policy: int, *, return_mu: bool = True) -> FilterResult:
        """Filter a whole trajectory in one jitted call.

        Same semantics as ``reset(policy, zs[0])`` followed by ``update(z)`` for the
        rest; the filter is left in the final state (``update`` can continue).  Under
        ``on_empty="raise"`` an emptying observation raises :class:`EmptyContextError`
        (with ``.step``) and the filter stays as it was before the call.

        With ``on_empty="skip"`` (or ``carry > 0``) kernels of their own run (a phase-space
        trajectory with nothing missing: the fused update of the ``(j + 1)``-step models and
        double-buffered beliefs; the rest step by step the general way; the same results,
        bit for bit — and no lazy normalisation either way), and ``result.skipped`` lists
        the outliers.

        ``return_mu=False`` is the fast path for context sets: no beliefs per step
        (``result.mu`` and ``result.log_likelihoods`` are None), and the kernel skips the
        per-step normalisation wherever the context set stays the same.  The final state,
        ``result.log_likelihood`` and ``self.log_likelihood`` (of the last observation)
        are those of the ``True`` path to rounding: the two round in different orders, so
        log beliefs agree to about ``1e-16 × Σ|log-density|`` (see docs/design.md).

        Parameters
        ----------
        zs : array_like, shape (T, d), or (T,) of int for a symbol bank
            The trajectory (NaN rows / entries: missing observations).
        policy : int
            The controller that produced it.
        return_mu : bool, default True
            Record the beliefs and per-step log-likelihoods.

        Returns
        -------
        FilterResult
            The context sets (and beliefs) after each observation.

        Raises
        ------
        ValidationError
            If ``policy`` is unknown or ``zs`` is of the wrong shape.
        EmptyContextError
            Under ``on_empty="raise"``, at the first observation that empties the set.
        """
        owner = "ContextFilter.run"
        if return_mu is not True and return_mu is not False:
            return_mu = V.flag(return_mu, "return_mu", owner)
        row = self._policy_rows.get(policy) if type(policy) is int else None
        if row is None:                          # not a plain int of the bank: the full check (and its message)
            if isinstance(zs, (int, np.integer)) and not isinstance(zs, bool) and _is_sequence(policy):
                raise ParameterTypeError(f"{owner} takes (zs, policy) — the trajectory first; got the integer {zs!r} "
                                         f"for 'zs' and {_what(policy)} for 'policy' (note: reset takes (policy, z)).")
            policy = self.bank.check_policy(policy, owner)
            row = self.bank.policy_row(policy)
        if self._win is not None:
            return self._window_run(zs, policy, return_mu)
        if type(zs) is np.ndarray and zs.dtype is _F64 and len(sh := zs.shape) == 2 and sh[1] == self._dim \
                and 0 < sh[0] * self._n <= self._dense_max:
            # the common case: a float64 (T, d) array; run_dense checks its values (finite) before it
            # writes anything, and takes few arguments (see run_dense); anything else goes the general way.
            # The compiled kernels take one array type, C-contiguous, aligned and writable (carray): a
            # read-only array (every Trial's observations), a Fortran-ordered or an unaligned one is copied
            # into one (review 15 #1: read-only trials went the general way, 2.8-3.1x slower per call)
            # on_empty="skip" / carry: run_skip_dense (_run_skip_dense), the same way
            Zc = zs if zs.flags.carray else zs.copy()
            res = self._run_dense(Zc, policy, row, return_mu) if self._skip_head is None \
                else self._run_skip_dense(Zc, policy, row, return_mu)
            if res is not None:
                return res
        Z, S, missing = V.observations(zs, owner, "zs", dim=self._dim, n_symbols=self._n_symbols)
        if self._encode:
            S = self._pk.encode(S)
        T = missing.shape[0]
        n = self._n
        pk = self._pk
        log_b = np.empty(n)
        zprev = np.zeros(self._zprev.shape[0])
        sprev = np.zeros(1, dtype=np.int64)
        nw = self._nw
        words = np.zeros(nw, dtype=np.uint64)
        mu = np.empty((T, n)) if return_mu else self._no_mu
        seg = np.empty(T, dtype=np.int64)
        masks = np.empty((T, nw), dtype=np.uint64)
        ll = np.empty(T)
        rs = np.empty(T, dtype=np.bool_)
        pmask = self._pmask_rows[row]
        sk = None
        if self._skipping:
            sk = np.empty(T, dtype=np.bool_)
            sstate = np.array([0, self.max_skips], dtype=np.int64)
            st, at, nseg, has_prev = K.run_skip(self._cfg, self._Pk, self._flags, self._logTk, pk.dom, pk.log_prior,
                                                pmask, Z, S, missing, log_b, zprev, sprev, words, sstate, self.carry,
                                                return_mu, mu, seg, masks, ll, rs, sk)
            self._sstate[:] = sstate
        else:
            kernel = K.kernels_for(self.bank.dim)[0] if self._fused else K.run_one
            st, at, nseg, has_prev = kernel(self._cfg, pk.P, pk.flags, pk.logT, pk.dom, pk.log_prior, pmask, Z,
                                            S, missing, log_b, zprev, sprev, words, return_mu, mu, seg,
                                            masks, ll, rs)
        if st == K.STATUS_EMPTY:
            raise EmptyContextError(f"Observation {at} of the trajectory ruled out every model (on_empty='raise').",
                                    step=int(at))
        # leave the filter in the final state; with one observation run() is a reset, and
        # "changed" means what reset() means by it (first context, or a different set)
        if T == 1:
            changed = self.policy is None or words.tobytes() != self._words.tobytes()
        else:
            changed = bool(seg[T - 1] != seg[T - 2])
        res = _one_result(self.registry, self._unpacked, policy, n, nseg, seg, masks, ll, rs,
                          mu if return_mu else None, log_b, sk)
        # the result keeps log_b (its final_log_mu, on demand); the filter's state is a copy update() may change
        self._log_b, self._zprev, self._sprev, self._has_prev = log_b.copy(), zprev, sprev, has_prev
        self._words = words
        self.policy = policy
        self._pmask = pmask
        self._step_head = self._fast = None  # update() binds step's arguments when it next runs
        self._context = None
        self.changed = changed
        self.restarted = bool(rs[T - 1])
        self.skipped = bool(sk[T - 1]) if sk is not None else False
        self.log_likelihood = float(ll[T - 1])
        return res

    def _run_dense(self, Z, policy, row, return_mu):
        """:meth:`run` on a checked-shape float64 trajectory through :func:`~ctxfilter._kernels.run_dense`.

        Returns None (nothing changed) when a value of ``Z`` is not finite: the general
        path then checks it.  The same result and final state as the general path, bit
        for bit (the same kernel, :func:`~ctxfilter._kernels.run_one`, behind it).
        """
        T = Z.shape[0]
        n, nw, dz, head = self._dense_head
        pmask = self._pmask_rows[row]
        ubuf = np.empty(T * nw + nw, dtype=np.uint64)
        mu = np.empty((T, n)) if return_mu else self._no_mu
        plane = self._plane_head
        if plane is not None:                # the phase plane: run_plane (its scratch after the outputs)
            S = _stack_rows(T)
            fbuf = np.empty(5 * n + dz + T + S)
            ibuf = np.empty(3 * T + 1 + 3 * S, dtype=np.int64)
            args = (*plane, pmask, Z, return_mu, mu, fbuf, ibuf, ubuf)
            entry = _ENTRIES.get("run_plane")
            st, at, nseg, has_prev, nr, total = entry(*args) if entry is not None else _first_call("run_plane", args)[0]
        else:
            fbuf = np.empty(n + dz + T)
            ibuf = np.empty(3 * T + 1, dtype=np.int64)
            kernel = K.kernels_for(self.bank.dim)[2] if self._fused else K.run_dense
            st, at, nseg, has_prev, nr, total = kernel(*head, pmask, Z, return_mu, mu, fbuf, ibuf, ubuf)
        if st == K.STATUS_NONFINITE:
            return None
        if st == K.STATUS_EMPTY:
            raise EmptyContextError(f"Observation {at} of the trajectory ruled out every model (on_empty='raise').",
                                    step=int(at))
        words = ubuf[T * nw:]
        if T == 1:
            changed = self.policy is None or words.tobytes() != self._words.tobytes()
        else:
            changed = nseg > 1 and ibuf.item(T - 1) != ibuf.item(T - 2)
        # context ids: mask -> (id, set) cached per filter, registry and policy
        log_b = fbuf[:n]
        res = self._lazy_result(policy, ubuf, ibuf, fbuf, T, nseg, nr, n + dz if return_mu else -1, mu, total,
                                log_b, _NO_SKIPS)
        # the filter's final state: views of the buffers — log_b is the result's too: nothing writes the
        # state's arrays in place before _bind_step has copied them into step_dense's buffers (a plain filter)
        self._log_b, self._zprev, self._sprev, self._has_prev = log_b, fbuf[n:n + dz], ibuf[3 * T:3 * T + 1], has_prev
        self._words = words
        self.policy = policy
        self._pmask = pmask
        self._step_head = self._fast = None  # update() binds step's arguments when it next runs
        self._context = None
        self.changed = changed
        self.restarted = nr > 0 and ibuf.item(T + nr - 1) == T - 1
        self.skipped = False
        self.log_likelihood = fbuf.item(n + dz + T - 1)
        return res

    def _run_skip_dense(self, Z, policy, row, return_mu):
        """:meth:`run` under ``on_empty="skip"`` / ``carry`` through :func:`~ctxfilter._kernels.run_skip_dense`.

        Returns None (nothing changed) when a value of ``Z`` is not finite (the general path then
        checks it, and reads NaN rows as missing).  The same result and final state as the
        general path (:func:`~ctxfilter._kernels.run_skip`), bit for bit.
        """
        T = Z.shape[0]
        n, nw, dz, icfg, fcfg, Pk = self._skip_head
        pmask = self._pmask_rows[row]
        S = _stack_rows(T)
        fbuf = np.empty((dz + 6) * n + dz + T + S)
        ibuf = np.empty(4 * T + 1 + 3 * S + (2 * T + n + 7) // 8, dtype=np.int64)
        ubuf = np.empty(T * nw + nw, dtype=np.uint64)
        mu = np.empty((T, n)) if return_mu else self._no_mu
        entry = self._skip_entry
        if entry is not None:
            st, at, nseg, has_prev, nr, total, ns, run, changed, restarted, skipped, lik = entry(
                icfg, fcfg, Pk, pmask, Z, return_mu, mu, fbuf, ibuf, ubuf)
        else:
            name = _SKIP_DENSE_NAMES.get(self._skip_kind, "run_skip_dense")
            out, self._skip_entry = _first_call(name, (icfg, fcfg, Pk, pmask, Z, return_mu, mu, fbuf, ibuf, ubuf),
                                                K.skip_kernels_for(*self._skip_kind)[0])
            st, at, nseg, has_prev, nr, total, ns, run, changed, restarted, skipped, lik = out
        if st == K.STATUS_NONFINITE:
            return None
        words = ubuf[T * nw:]
        if T == 1:
            changed = self.policy is None or words.tobytes() != self._words.tobytes()
        res = self._lazy_result(policy, ubuf, ibuf, fbuf, T, nseg, nr, n + dz if return_mu else -1, mu, total,
                                fbuf[:n], ibuf[3 * T + 1:3 * T + 1 + ns] if ns else _NO_SKIPS)
        # the filter's final state: parts of the buffers no result field shows (update()'s step_skip writes them in
        # place): the kernel's second copy of the final beliefs, the last accepted point, the words
        o = (dz + 5) * n + dz + T + S
        self._log_b, self._zprev, self._sprev, self._has_prev = fbuf[o:o + n], fbuf[n:n + dz], self._skip_sprev, \
            has_prev
        self._words = words
        self._sstate[K.S_RUN] = run
        self.policy = policy
        self._pmask = pmask                  # (_step_head, _fast: None for good in an outlier filter)
        self._context = None
        self.changed = changed
        self.restarted = restarted
        self.skipped = skipped
        self.log_likelihood = lik
        return res

    def _lazy_result(self, policy, ubuf, ibuf, fbuf, T, nseg, nr, llo, mu, total, log_b, skipped):
        """The :class:`FilterResult` of a few-argument kernel's run (:meth:`_run_dense`, :meth:`_run_skip_dense`):
        its context ids registered now (ids of ``self.registry``, :meth:`_dense_ids`), its per-step fields but
        ``mu`` and ``skipped`` made on first access from the kernel's buffers (:func:`_run_fields`; ``llo``: where
        the per-step log-likelihoods start in ``fbuf``, -1 without them)."""
        registry = self.registry
        ids, sets = self._dense_ids(registry, ubuf, nseg, policy)
        res = object.__new__(FilterResult)
        d = res.__dict__                     # (item by item: cheaper than update() with keywords)
        d["policy"] = policy
        d["_batch"] = (ibuf, fbuf, T, ids, sets, nseg, nr, llo)
        d["_i"] = -1
        d["mu"] = None if llo < 0 else mu
        d["log_likelihood"] = total
        d["registry"] = registry
        d["_raw_log_b"] = log_b
        d["skipped"] = skipped
        return res

    def _dense_ids(self, registry, ubuf, nseg, policy):
        """The context ids (one int, or a read-only int64 array of one per segment) and the cached id -> set dict (shared: copied on
        access) of a few-argument kernel's run (:meth:`_run_dense`, :meth:`_run_skip_dense`), ids of ``registry``."""
        nw = self._nw
        cache = self._id_cache
        if cache[0] is not registry:
            cache = self._id_cache = (registry, {})
        ids_of = cache[1].get(policy)
        if ids_of is None:
            ids_of = cache[1][policy] = {}
        if nseg == 1:
            key = ubuf.item(0) if nw == 1 else ubuf[:nw].tobytes()
            hit = ids_of.get(key)
            if hit is None:
                hit = self._new_id(registry, ids_of, key, ubuf[:nw], policy)
            return hit[0], {hit[0]: hit[1]}
        seq = ubuf[:nseg * nw].tobytes()        # the run's masks in order: (ids, sets) cached as a single mask's
        hit = ids_of.get(seq)
        if hit is not None:
            return hit
        keys = ubuf[:nseg].tolist() if nw == 1 else [ubuf[j * nw:(j + 1) * nw].tobytes() for j in range(nseg)]
        sets = {}
        ids = []
        for j, key in enumerate(keys):
            one = ids_of.get(key)
            if one is None:
                one = self._new_id(registry, ids_of, key, ubuf[j * nw:(j + 1) * nw], policy)
            ids.append(one[0])
            sets[one[0]] = one[1]
        ids = np.array(ids, dtype=np.int64)   # (read-only: shared by every result of this sequence)
        ids.setflags(write=False)
        out = (ids, sets)
        if len(ids_of) < 4096:
            ids_of[seq] = out
        return out

    def _new_id(self, registry, ids_of, key, row, policy):
        """Register the set of the mask ``row`` under ``policy`` in ``registry`` (the one the cache ``ids_of``
        belongs to: review 15 #4); cache ``(id, set)`` under ``key`` (bounded)."""
        ctx = _unpack_mask(row, self._n)
        hit = (registry.id(policy, ctx), ctx)
        if len(ids_of) < 4096:
            ids_of[key] = hit
        return hit

    def __getstate__(self):
        # the state arrays are views of step_dense's buffers, and views do not survive pickling (or
        # deepcopy) as views: the copy rebinds from its state arrays on its next update()
        state = self.__dict__.copy()
        state["_step_head"] = state["_fast"] = None
        if "_skip_entry" in state:
            state["_skip_entry"] = None      # (a compiled entry point: found again at the next run())
        return state

    def __copy__(self):
        """An independent filter in the same state (review 12 #6: a shallow copy shared the state arrays,
        the window's ring and the skip state, which ``update`` writes in place).  The bank, the
        effective banks and the registry stay shared, as a copy's are expected to be."""
        shared = [self.bank, self.effective_bank, self._pk, self.registry, *self.__dict__.get("_banks", ())]
        return copy.deepcopy(self, {id(x): x for x in shared})

    def __repr__(self):
        if self.policy is None:
            return f"ContextFilter({self.bank!r}, on_empty={self.on_empty!r}; not reset)"
        return (f"ContextFilter(policy={self.policy}, context={self.bank.format_set(self.context)}, "
                f"on_empty={self.on_empty!r})")


def _policy_item_error(exc: CtxfilterError, i: int, p, owner: str) -> CtxfilterError:
    """``exc`` (of check_policy) restated for item ``i`` of the 'policies' parameter."""
    why = str(exc).split("; got ")[0].replace(f"The 'policy' parameter of {owner} must be", "must be")
    return type(exc)(f"The 'policies' parameter of {owner}: item {i} is {p!r}; a policy {why}.")


def _is_sequence(x) -> bool:
    """An array or a (possibly ragged) list / tuple: what a trajectory passed for the policy looks like."""
    return isinstance(x, (list, tuple)) or (isinstance(x, np.ndarray) and x.ndim >= 1)


def _what(x) -> str:
    try:
        return f"an array of shape {np.shape(x)}"
    except ValueError:
        return f"a ragged {type(x).__name__} of {len(x)} items"


def filter_batch(bank: ModelBank, trajectories: Sequence[ArrayLike] | Iterable[Trial],
                 policies: int | Sequence[int] | None = None, *,
                 on_empty: str = "reset", return_mu: bool = True,
                 registry: ContextRegistry | None = None, n_threads: int | None = None,
                 executor: Executor | None = None, chunk_size: int | None = None,
                 window: int | None = None, obs_noise: Noise | None = None, max_skips: int = 2,
                 carry: float = 0.0) -> list[FilterResult]:
    """Filter many trajectories of different lengths at once, in parallel over trajectories.

    Parameters
    ----------
    bank : ModelBank
    trajectories : sequence of arrays, or of Trial (e.g. a TrialSet)
        Each as accepted by :meth:`ContextFilter.run`; a :class:`~ctxfilter.Trial`
        gives its observations.
    policies : int or sequence of int, optional
        One policy for all, or one per trajectory; by default each Trial's own policy
        (required for plain arrays).
    on_empty, return_mu, obs_noise, max_skips, carry : as for :class:`ContextFilter`
        (``on_empty="skip"`` and ``carry`` run locally: not with an ``executor``).
    registry : ContextRegistry, optional
        Shared id space (a new one by default, shared by all results).
    n_threads : int, optional
        numba threads to use (default: numba's current setting), in this process or, with
        an executor, in each task.
    executor : concurrent.futures.Executor, optional
        Runs the kernel on chunks of the trajectories elsewhere: any ``concurrent.futures``
        executor (``ProcessPoolExecutor``, ``ThreadPoolExecutor``, Dask's
        ``distributed.Client(...).get_executor()``, ...).  The inputs are validated here,
        and the results are built here from the tasks' raw kernel outputs, so they are
        the local call's: ids from one registry, in the same order.  On Dask the packed
        bank is scattered to every worker once (``broadcast=True``); other executors get
        it with each task, so by default there is one chunk per worker.
    chunk_size : int, optional
        Trajectories per task with an executor (default: as many chunks as workers).
    window : int, optional
        None (default): the paper's context, every model consistent *since the reset*.
        ``W >= 1``: the **windowed context** instead — see below; ``on_empty``,
        ``n_threads``, ``executor`` and ``chunk_size`` do not apply.

    Returns
    -------
    list of FilterResult
        One per trajectory, in order: the same as ``ContextFilter(bank).run(z, p)`` on
        each (ids from one registry).

    Raises
    ------
    ValidationError
        If a trajectory or policy is invalid, ``policies`` has not one entry per
        trajectory, or an option does not apply (e.g. ``on_empty="skip"`` with an
        executor, a forking ``ProcessPoolExecutor``).
    ParameterTypeError
        If ``bank`` is not a ModelBank or ``executor`` not an Executor.

    See Also
    --------
    ContextFilter.run : one trajectory.

    Notes
    -----
    **Windowed context.** With ``window=W`` the context after observation ``t`` is the set of the policy's
    models (prior > 0) that gave each of the last ``j = min(W, t)`` observed transitions
    a non-zero density (the domain of each transition's first point included) — the
    models that explain the *recent* behaviour, whatever happened before.  If no model
    explains all ``j``, the longest shorter window that some model explains is used
    (down to window 0: the models whose domain holds ``z_t``); such steps are listed in
    ``restarts``.  The belief is ``mu_t[k] ∝ prior_k ∏ p_k`` over the same window.
    As a state it is a function of the last ``W + 1`` observations only (a finite
    memory), where the since-reset set is a function of the whole trial: it can grow
    again (a model ruled out ``W`` steps ago comes back), so it forgets the transient
    and keeps what the recent dynamics (e.g. an attractor) tell.  ``window >= T`` on a
    trajectory no model leaves gives the since-reset context.  Missing observations
    change nothing (the state is carried over; before the first observation: every
    model of the policy) and the window counts observed transitions.  ``log_likelihoods``
    are the one-step predictive values under the previous windowed belief.

    Examples
    --------
    >>> from ctxfilter import filter_batch, sample_behavior
    >>> from ctxfilter.systems import figure1
    >>> system = figure1()
    >>> trials = sample_behavior(system, None, 2, seed=0, progress=False)    # 2 trials per controller
    >>> results = filter_batch(system.bank, trials)                           # each Trial's own policy
    >>> [r.policy for r in results], [system.bank.format_set(r.contexts()[-1]) for r in results]
    ([0, 0, 1, 1], ['{C}', '{B}', '{IV}', '{III}'])
    """
    owner = "filter_batch"
    if not isinstance(bank, ModelBank):
        raise ParameterTypeError(f"The 'bank' parameter of {owner} must be a ModelBank; got {type(bank).__name__}.")
    code = _on_empty_code(on_empty, owner)
    return_mu = V.flag(return_mu, "return_mu", owner)
    if registry is not None and not isinstance(registry, ContextRegistry):
        raise ParameterTypeError(f"The 'registry' parameter of {owner} must be a ContextRegistry or None; got "
                                 f"{type(registry).__name__}.")
    obs_noise, max_skips, carry, skipping = _skip_options(bank, on_empty, obs_noise, max_skips, carry, owner)
    if skipping and executor is not None:
        raise ValidationError(f"The 'executor' parameter of {owner} cannot be used with on_empty='skip' or carry > 0 "
                              "(those run locally); got an executor.")
    if isinstance(trajectories, (str, bytes)) or not hasattr(trajectories, "__iter__") \
            or (isinstance(trajectories, np.ndarray) and trajectories.ndim == 0):
        raise ParameterTypeError(f"The 'trajectories' parameter of {owner} must be a sequence of trajectories; "
                                 f"got {V.fmt(trajectories)} ({type(trajectories).__name__}).")
    if isinstance(trajectories, np.ndarray) and trajectories.dtype != object and bank.kind == "linear" \
            and trajectories.ndim == 3:
        trajectories = list(trajectories)
    if isinstance(trajectories, np.ndarray) and trajectories.ndim == 2 and trajectories.shape[1] == 1 \
            and (bank.kind == "markov" or bank.dim == 1):
        # a (T, 1) array is one trajectory of a 1-D (or symbol) bank, not T one-observation ones
        raise ValidationError(f"The 'trajectories' parameter of {owner} must be a sequence of trajectories; got one "
                              f"array of shape {trajectories.shape}, which looks like one trajectory. Wrap it in a "
                              f"list: filter_batch(bank, [z], policy), or use ContextFilter(bank).run(z, policy); "
                              f"for one-observation trajectories pass a list of arrays.")
    trajectories = list(trajectories)
    N = len(trajectories)
    if N == 0:
        return []
    # (the types first: a list of arrays, the common case, then needs no isinstance per item)
    is_trial = [isinstance(z, Trial) for z in trajectories] \
        if any(issubclass(t, Trial) for t in set(map(type, trajectories))) else None
    if policies is None:
        if is_trial is None or not all(is_trial):
            j = 0 if is_trial is None else is_trial.index(False)
            raise ValidationError(f"The 'policies' parameter of {owner} is required for trajectories that are not "
                                  f"Trials (item {j} is {type(trajectories[j]).__name__}); give one policy or one per "
                                  "trajectory.")
        policies = [t.policy for t in trajectories]
    if is_trial is not None:
        trajectories = [z.observations if t else z for z, t in zip(trajectories, is_trial)]
    # one trajectory given where a list of them is expected: its items are points or symbols
    first = trajectories[0]
    point_ndim = 0 if bank.kind == "markov" or bank.dim == 1 else 1
    try:
        single = first is None or np.ndim(first) < point_ndim or (
            np.ndim(first) == point_ndim and (point_ndim == 0 or (
                np.shape(first) == (bank.dim,)
                and not (isinstance(first, (list, tuple)) and any(x is None for x in first)))))
    except ValueError:                  # a ragged first item (e.g. points with a None among them): not one point
        single = False
    if single and bank.kind == "linear" and isinstance(policies, (list, tuple)) and policies \
            and all(isinstance(z, (int, np.integer)) and not isinstance(z, bool) for z in trajectories) \
            and all(isinstance(p, (list, tuple, np.ndarray)) for p in policies):
        raise ParameterTypeError(f"{owner} takes (bank, trajectories, policies) — the trajectories first; got "
                                 f"integers for 'trajectories' and arrays for 'policies'.")
    if single:
        what = "(T,) sequence of symbols" if bank.kind == "markov" else f"(T, {bank.dim}) array of points"
        raise ValidationError(f"The 'trajectories' parameter of {owner} must be a sequence of trajectories; got "
                              f"what looks like one {what} (item 0 is {V.fmt(first)}). Wrap one trajectory in a "
                              f"list: filter_batch(bank, [z], policy), or use ContextFilter(bank).run(z, policy).")
    pol_arr: np.ndarray | list | None = None
    traj_policy = None
    if isinstance(policies, np.ndarray) and policies.ndim == 0:
        policies = policies[()]              # a 0-d array: its one value (a policy, or refused below)
    if isinstance(policies, (int, numbers.Integral, np.integer)) and not isinstance(policies, bool):
        p = int(policies)                    # one policy for all: checked once, its arrays without a loop
        bank.check_policy(p, owner, "policies")
        policies = [p] * N
        pol_arr = np.full(N, p, dtype=np.int64)
        traj_policy = np.full(N, bank.policy_row(p), dtype=np.int64)
    if isinstance(policies, (bool, np.bool_, str, bytes, int, dict)) or not hasattr(policies, "__iter__"):
        raise ParameterTypeError(f"The 'policies' parameter of {owner} must be a policy id or a sequence of them; "
                                 f"got {policies!r}.")
    if pol_arr is None:
        policies = list(policies)
        if len(policies) != N:
            raise ValidationError(f"The 'policies' parameter of {owner} must be one policy or one per trajectory "
                                  f"({N}); got {len(policies)}.")
        if all(type(p) is int for p in policies):
            for p in set(policies):          # each distinct policy checked once
                try:
                    bank.check_policy(p, owner)
                except CtxfilterError as exc:
                    raise _policy_item_error(exc, policies.index(p), p, owner) from None
            rows = {p: bank.policy_row(p) for p in set(policies)}
        else:
            checked = []
            for i, p in enumerate(policies):
                try:
                    checked.append(bank.check_policy(p, owner))
                except CtxfilterError as exc:
                    raise _policy_item_error(exc, i, p, owner) from None
            policies = checked
            rows = {p: bank.policy_row(p) for p in policies}
        traj_policy = np.array([rows[p] for p in policies], dtype=np.int64)
        pol_arr = policies
    registry = registry if registry is not None else ContextRegistry()
    if window is not None:
        window = V.integer(window, "window", owner, minimum=1, maximum=2 ** 62)
        if skipping or obs_noise is not None:
            raise ValidationError(f"The 'window' parameter of {owner} cannot be combined with on_empty='skip', carry "
                                  "or obs_noise; got a window.")
        parts = [V.bank_observations(bank, z, owner, f"trajectories[{i}]") for i, z in enumerate(trajectories)]
        return _windowed_batch(bank, parts, policies, window, registry, return_mu)
    pk = _bank_kernel_arrays(bank if obs_noise is None else _step_banks(bank, obs_noise, 0)[0][0])
    stacked = V.stacked_observations(trajectories, bank.dim) if bank.kind == "linear" else None
    if stacked is not None:                  # the common case: every check in one pass over the stacked data
        Z, lengths = stacked
        lengths = np.array(lengths, dtype=np.int64)
        S = np.zeros(1, dtype=np.int64)
        missing = np.zeros(Z.shape[0], dtype=np.bool_)
    else:
        parts = [V.bank_observations(bank, z, owner, f"trajectories[{i}]") for i, z in enumerate(trajectories)]
        lengths = np.array([p[2].shape[0] for p in parts], dtype=np.int64)
        if bank.kind == "linear":
            Z = np.ascontiguousarray(np.concatenate([p[0] for p in parts]))
            S = np.zeros(1, dtype=np.int64)
        else:
            Z = np.zeros((1, 1))
            S = np.ascontiguousarray(pk.encode(np.concatenate([p[1] for p in parts])))
        missing = np.concatenate([p[2] for p in parts])
    offsets = np.zeros(N + 1, dtype=np.int64)
    np.cumsum(lengths, out=offsets[1:])
    cfg = np.array([pk.kind, pk.d, pk.m, K.EMPTY_SKIP if skipping else code], dtype=np.int64)
    if n_threads is not None:
        n_threads = V.integer(n_threads, "n_threads", owner, minimum=1)
    sk = None
    if skipping:
        seg, masks, ll, rs, status, mu, log_b, sk = _run_chunk_skip(bank, obs_noise, max_skips, carry, pk, cfg, Z, S,
                                                                    missing, offsets, traj_policy, bool(return_mu),
                                                                    n_threads)
    elif executor is None:
        seg, masks, ll, rs, status, mu, log_b = _run_chunk(pk, cfg, Z, S, missing, offsets, traj_policy,
                                                           bool(return_mu), n_threads, True)
    else:
        seg, masks, ll, rs, status, mu, log_b = _on_executor(executor, chunk_size, owner, pk, cfg, Z, S, missing,
                                                             offsets, traj_policy, bool(return_mu), n_threads)
    bad = np.flatnonzero(status[:, 0] != K.STATUS_OK)
    if bad.size:
        i = int(bad[0])
        raise EmptyContextError(f"Observation {int(status[i, 1])} of trajectory {i} ruled out every model "
                                "(on_empty='raise').", step=int(status[i, 1]))
    return _build_results(bank, registry, pol_arr, offsets, status[:, 2], seg, masks, ll, rs,
                          mu if return_mu else None, log_b, sk)


def _batch_outputs(pk, offsets, record_mu):
    """The state and output arrays of a batch kernel (:func:`_run_chunk`, :func:`_run_chunk_skip`).

    ``(log_b, zprev, sprev, words)`` hold each trajectory's state, ``(mu, seg, masks, ll,
    restarts)`` the per-step outputs (``mu`` ``(0, n)`` when not recorded), ``status``
    ``(N, 4)`` the kernel's (status, step, segments, has_prev) per trajectory.
    """
    N = offsets.shape[0] - 1
    Ttot = int(offsets[-1])
    n = pk.log_prior.shape[0]
    nw = (n + 63) // 64
    return (np.empty((N, n)), np.zeros((N, max(pk.d, 1))), np.zeros((N, 1), dtype=np.int64),
            np.zeros((N, nw), dtype=np.uint64), np.empty((Ttot, n)) if record_mu else np.empty((0, n)),
            np.empty(Ttot, dtype=np.int64), np.empty((Ttot, nw), dtype=np.uint64), np.empty(Ttot),
            np.empty(Ttot, dtype=np.bool_), np.zeros((N, 4), dtype=np.int64))


def _run_chunk_skip(bank, obs_noise, max_skips, carry, pk, cfg, Z, S, missing, offsets, traj_policy, record_mu,
                    n_threads):
    """:func:`_run_chunk` for ``on_empty="skip"`` / ``carry``: the skip kernels; also returns the skip flags."""
    _, Pk, logTk, flags = _step_banks(bank, obs_noise, max_skips)
    Pk, logTk, flags = writable(Pk), writable(logTk), writable(flags)
    log_b, zprev, sprev, words, mu, seg, masks, ll, rs, status = _batch_outputs(pk, offsets, record_mu)
    sk = np.empty(seg.shape[0], dtype=np.bool_)
    old_threads = _jit.num_threads()
    if n_threads is not None:
        _jit.set_num_threads(min(n_threads, _jit.max_threads()))
    try:
        if pk.kind == K.KIND_LINEAR and not missing.any():
            # phase-space trajectories with nothing missing: run_batch_skip_dense (the fast core, the same results)
            d = int(pk.d)
            kernel = K.skip_kernels_for(d, d == 2 and not flags[K.F_NOISE_SCALE])[1]
            kernel(cfg, Pk, flags, pk.log_prior, pk.pmasks, Z, offsets, traj_policy, log_b, zprev, words, carry,
                   max_skips, record_mu, mu, seg, masks, ll, rs, sk, status)
        else:
            K.run_batch_skip(cfg, Pk, flags, logTk, pk.dom, pk.log_prior, pk.pmasks, Z, S, missing, offsets,
                             traj_policy, log_b, zprev, sprev, words, carry, max_skips, record_mu, mu, seg, masks, ll,
                             rs, sk, status)
    finally:
        _jit.set_num_threads(old_threads)
    return seg, masks, ll, rs, status, (mu if record_mu else None), log_b, sk


def _windowed_batch(bank, parts, policies, window, registry, return_mu, raise_empty=False, state=None):
    """``filter_batch(..., window=W)``: per-model log-densities, then the window kernel per trajectory.

    ``raise_empty``: raise EmptyContextError (``step`` = the first empty row) before any id
    is registered.  ``state``: a list that receives, per trajectory, the kernel's final
    state ``(t, run, ring, last point, last symbol code, last log-likelihood, final log
    beliefs)`` (``t = -1``: no observed point) — what ``ContextFilter.run`` continues from.
    """
    pk = bank.packed          # (read-only views: the same types as the models' own calls of these kernels)
    n = len(bank)
    nw = (n + 63) // 64
    lengths = [p[2].shape[0] for p in parts]
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    Ttot = int(offsets[-1])
    mu = np.empty((Ttot, n)) if return_mu else None
    seg = np.empty(Ttot, dtype=np.int64)
    masks = np.zeros((Ttot, nw), dtype=np.uint64)
    ll = np.zeros(Ttot)
    rs = np.zeros(Ttot, dtype=np.bool_)
    nsegs = np.empty(len(parts), dtype=np.int64)
    finals = np.full((len(parts), n), -np.inf)
    for i, ((Z, S, missing), policy) in enumerate(zip(parts, policies)):
        pmask = np.ascontiguousarray(pk.pmasks[bank.policy_row(policy)].astype(np.bool_))
        seen = np.flatnonzero(~missing)
        T = missing.shape[0]
        m = seen.shape[0]
        L = np.empty((max(m - 1, 0), n))
        D = np.zeros((m, n), dtype=np.bool_)
        if m:
            if bank.kind == "linear":
                Zs = np.ascontiguousarray(Z[seen])
                K.linear_loglik_pairs(pk.P, pk.d, pk.m, pk.flags, Zs[:-1], Zs[1:], L)
                K.domain_contains(pk.P, pk.d, pk.m, pk.flags, Zs, D)
            else:
                Ss = np.ascontiguousarray(pk.encode(S[seen]))
                K.markov_loglik_pairs(pk.logT, Ss[:-1], Ss[1:], L)
                L[~pk.dom[Ss[:-1]]] = -np.inf
                D[:] = pk.dom[Ss]
        lb = np.empty((m, n))
        jlen = np.empty(m, dtype=np.int64)
        lls = np.empty(m)
        run = np.zeros(n, dtype=np.int64)
        ring = np.zeros((ring_rows(window, m), 2, n))
        window_run(L, D, np.ascontiguousarray(pk.log_prior), pmask, window, lb, jlen, lls, run, ring)
        # every row of the trajectory: the state of the last observed row (before any: all the policy's models)
        if m == T:                          # nothing missing: the kernel's rows are the trajectory's
            rows = lb
        else:
            src = np.searchsorted(seen, np.arange(T), side="right") - 1
            prior_row = np.where(pmask, pk.log_prior, -np.inf)
            fin = prior_row[np.isfinite(prior_row)]
            if fin.size:
                prior_row = prior_row - (fin.max() + np.log(np.sum(np.exp(fin - fin.max()))))
            rows = np.vstack([prior_row[None, :], lb])[src + 1]
        a = offsets[i]
        finals[i] = rows[-1]
        bits = np.isfinite(rows)
        if raise_empty:
            empty = np.flatnonzero(~bits.any(axis=1))
            if empty.size:
                raise EmptyContextError(f"Observation {int(empty[0])} of the trajectory ruled out every model "
                                        f"(on_empty='raise', window={window}).", step=int(empty[0]))
        if state is not None:
            state.append((m - 1, run, ring, Zs[-1].copy() if m and bank.kind == "linear" else None,
                          int(Ss[-1]) if m and bank.kind != "linear" else 0, float(lls[-1]) if m else 0.0,
                          rows[-1].copy()))
        if return_mu:
            K.beliefs_rows(np.ascontiguousarray(rows), mu[a:a + T])     # the exp of the streaming filter
        ll[a + seen] = lls
        rs[a + seen] = jlen < np.minimum(window, np.arange(m))
        change = np.ones(T, dtype=bool)
        change[1:] = np.any(bits[1:] != bits[:-1], axis=1)
        seg[a:a + T] = np.cumsum(change) - 1
        first = np.flatnonzero(change)
        nsegs[i] = first.size
        packed = np.zeros((first.size, nw * 8), dtype=np.uint8)
        pb = np.packbits(bits[first], axis=1, bitorder="little")
        packed[:, :pb.shape[1]] = pb
        masks[a:a + first.size] = packed.view("<u8")
    return _build_results(bank, registry, policies, offsets, nsegs, seg, masks, ll, rs, mu, finals)


def _run_chunk(pk, cfg, Z, S, missing, offsets, traj_policy, record_mu, n_threads, local=False):
    """The kernel on the trajectories ``offsets`` delimits; its raw outputs (one task of an executor, or all).

    Returns ``(seg, masks, ll, restarts, status, mu or None, final log beliefs)``.  ``pk`` holds the
    kernels' writable arrays (:func:`kernel_arrays`); in another process it may arrive
    unpickled read-only, and is then copied, so that the kernels see the types they were
    compiled for (no second specialisation on the workers).  ``local``: ``pk`` comes
    straight from :func:`kernel_arrays` in this process (no second pass).
    """
    if not local:
        pk = kernel_arrays(pk)
    log_b, zprev, sprev, words, mu, seg, masks, ll, rs, status = _batch_outputs(pk, offsets, record_mu)
    old_threads = _jit.num_threads()
    if n_threads is not None:
        _jit.set_num_threads(min(n_threads, _jit.max_threads()))
    try:
        K.kernels_for(cfg[K.C_D])[1](cfg, pk.P, pk.flags, pk.logT, pk.dom, pk.log_prior, pk.pmasks, Z, S, missing, offsets,
                    traj_policy, log_b, zprev, sprev, words, record_mu, mu, seg, masks, ll, rs, status)
    finally:
        _jit.set_num_threads(old_threads)
    return seg, masks, ll, rs, status, (mu if record_mu else None), log_b


def _dask_client(executor):
    """The ``distributed.Client`` behind a Dask executor (``client.get_executor()``), or None."""
    client = getattr(executor, "_client", None)
    return client if type(executor).__module__.startswith("distributed") and hasattr(client, "scatter") else None


def _on_executor(executor, chunk_size, owner, pk, cfg, Z, S, missing, offsets, traj_policy, record_mu, n_threads):
    """:func:`_run_chunk` on chunks of the trajectories, on ``executor``; the outputs put back together in order."""
    if not isinstance(executor, Executor):
        raise ParameterTypeError(f"The 'executor' parameter of {owner} must be a concurrent.futures.Executor or None; "
                                 f"got {type(executor).__name__}.")
    if isinstance(executor, ProcessPoolExecutor):
        ctx = getattr(executor, "_mp_context", None)
        if ctx is not None and ctx.get_start_method() == "fork":
            raise ValidationError(f"The 'executor' parameter of {owner} must not be a ProcessPoolExecutor that forks: "
                                  f"numba's OpenMP threads do not survive fork() (the workers abort). Use "
                                  f"ProcessPoolExecutor(mp_context=multiprocessing.get_context('spawn')) or "
                                  f"'forkserver', a thread pool, or a Dask executor.")
    N = offsets.shape[0] - 1
    client = _dask_client(executor)
    if chunk_size is not None:
        size = V.integer(chunk_size, "chunk_size", owner, minimum=1)
    else:
        if client is not None:
            workers = len(client.scheduler_info().get("workers", ())) or 1
        else:
            workers = getattr(executor, "_max_workers", None) or 2
        size = -(-N // workers)
    linear = pk.kind == K.KIND_LINEAR
    # on Dask: the packed bank once per worker, the tasks get a reference to it
    # hash=False: a key of its own per call — a content-hashed key is shared by every call on the
    # same bank, and releasing one call's future could drop the data another call still needs
    bank_arg = client.scatter([pk], broadcast=True, hash=False)[0] if client is not None else pk
    futures = []
    for i0 in range(0, N, size):
        i1 = min(i0 + size, N)
        a, b = int(offsets[i0]), int(offsets[i1])
        futures.append(executor.submit(_run_chunk, bank_arg, cfg, Z[a:b] if linear else Z,
                                       S if linear else S[a:b], missing[a:b], offsets[i0:i1 + 1] - a,
                                       traj_policy[i0:i1], record_mu, n_threads))
    parts = [f.result() for f in futures]
    mu = np.concatenate([p[5] for p in parts]) if record_mu else None
    return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]), np.concatenate([p[3] for p in parts]),
            np.concatenate([p[4] for p in parts]), mu, np.concatenate([p[6] for p in parts]))
