"""The model bank: an ordered, immutable collection of models, grouped by policy.

A bank holds either continuous :class:`~ctxfilter.LinearPhaseModel` s of one dimension
``d`` or :class:`~ctxfilter.MarkovModel` s over one alphabet of ``S`` symbols.  Index
``k`` is model ``k`` everywhere (``mu[k]``, context sets, saved files).  The bank packs
itself once into the arrays the kernels read.

File format (``save`` / ``load``)
---------------------------------
A NumPy ``.npz`` archive (a zip of ``.npy`` arrays) read with ``allow_pickle=False``:

* ``__meta__`` — UTF-8 JSON as a ``uint8`` array: ``{"format": "ctxfilter.ModelBank",
  "version": 1, "n_models": n, "models": [per-model metadata: kind, policy, label, noise
  and domain kinds], "arrays": [names], "sha256": digest}``;
* ``priors`` — ``(n,)`` float64;
* ``m{k}.{name}`` — model ``k``'s parameter arrays (``A``, ``b``, ``noise.cov``, ...).

Symbol models over at most 512 symbols store a dense ``m{k}.P`` and a boolean
``m{k}.domain``; larger alphabets store the transitions of the domain rows instead
(``m{k}.P.rows``, ``P.cols``, ``P.data`` — one entry per transition, sorted by row then
column — and ``m{k}.domain.symbols``; model metadata ``"storage": "domain-rows"`` and
``"n_symbols"``), so a file's size grows with the transitions, never with the alphabet;
such a file is written as version 3.  Version 2 files (CSR rows over the whole alphabet:
``P.indptr``, ``P.indices``, ``P.data``, ``"storage": "sparse"``) and version 1 files (the
dense ones) are still read.  A continuous model with step-scaled noise
(``step_scale > 0``) adds a scalar ``m{k}.step_scale``; a file with one is written as
version 4 (older readers would drop the array and misread the model, so they refuse
it); files without are written as before.

The digest covers the metadata and every array's name, dtype, shape and bytes, so a
truncated or edited file is refused.  A file of a newer ``version`` is refused with a message saying so.
Saves are atomic (see :mod:`ctxfilter._files`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from . import _kernels as K
from . import _validate as V
from ._files import load_archive, save_archive
from ._packing import PackedLinear, encode_symbols, frozen, pack_linear, pack_markov
from .errors import FileFormatError, ParameterTypeError, ValidationError
from .models import LinearPhaseModel, MarkovModel, model_from_state

__all__ = ["ModelBank", "FORMAT_VERSION"]

FORMAT_NAME = "ctxfilter.ModelBank"
FORMAT_VERSION = 4


class PackedBank(NamedTuple):
    """Everything the filter kernels read (private)."""

    kind: int
    P: np.ndarray          # (n, R) continuous parameters (one row per model), or (n, 0)
    d: int
    m: int
    flags: np.ndarray      # (N_FLAGS,) int64
    logT: np.ndarray       # (S', S', n) log transition matrices (-inf = impossible), or (1, 1, n)
    dom: np.ndarray        # (S', n) symbol domains, or (1, n); S' = S or the used symbols + 1
    log_prior: np.ndarray  # (n,) log of the priors (-inf for zero priors)
    pmasks: np.ndarray     # (n_policies, n) bool: models of each policy
    symbols: np.ndarray | None = None   # symbol banks: the symbols the tables cover (None: all, codes = symbols)

    def encode(self, S: np.ndarray) -> np.ndarray:
        """Kernel codes of validated symbols (the identity when the tables cover the alphabet)."""
        return encode_symbols(self.symbols, S)


class ModelBank:
    r"""Ordered, immutable collection of models; index ``k`` is model ``k``.

    Parameters
    ----------
    models : sequence of LinearPhaseModel or of MarkovModel
        All of one kind; continuous models of one dimension, symbol models over one
        alphabet.
    priors : array_like, shape (n,), optional
        Non-negative weights (e.g. how many trials produced each model); default 1 each.
        They are normalised within the models a reset admits.  A model with prior 0 is
        possible in no context: it never enters a context set.  Each policy needs a
        positive total prior.
    sources : sequence of sequence of int, optional
        For fitted banks: the indices of the trials behind each model (one entry per
        model; kept in saved files).

    Attributes
    ----------
    models : tuple of LinearPhaseModel or of MarkovModel
        The ``n`` models, in bank order.
    priors : numpy.ndarray, shape (n,)
        The prior weights (not normalised).
    kind : {"linear", "markov"}
        The kind of the models.
    dim : int or None
        ``d`` for continuous banks, ``None`` for symbol banks.
    n_symbols : int or None
        ``S`` for symbol banks, ``None`` for continuous banks.
    policies : tuple of int
        The policies present, sorted.
    policy_of : numpy.ndarray of int64, shape (n,)
        The policy of each model.
    sources : tuple of tuple of int, or None
        For fitted banks: the indices of the trials behind each model.

    Raises
    ------
    ParameterTypeError
        If ``models`` is not a sequence of models (a single model included).
    ValidationError
        If ``models`` is empty or mixes kinds, dimensions or alphabets, ``priors`` is
        of the wrong shape or negative, a policy has total prior 0, or ``sources`` has
        not one entry per model.

    See Also
    --------
    ContextFilter : runs the bank on a stream of observations.
    fit_bank : learns a bank from trials.

    Notes
    -----
    Under policy :math:`π` the filter starts from the models of :math:`π` weighted by
    their normalised priors,

    .. math:: μ_0(k) = \frac{p_k\,[π_k = π]}{\sum_j p_j\,[π_j = π]} .

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter import Box, LinearPhaseModel, ModelBank, UniformNoise
    >>> def model(b, lo, policy, label):
    ...     return LinearPhaseModel(0.5 * np.eye(1), [b], UniformNoise([0.2]), Box([lo], [lo + 10]),
    ...                             policy=policy, label=label)
    >>> bank = ModelBank([model(1.0, -5, 0, "A"), model(3.0, 0, 0, "B"), model(-1.0, -10, 1, "C")])
    >>> bank
    ModelBank(3 linear models, d=1; policy 0: 2, policy 1: 1)
    >>> bank.indices(policy=0), bank.labels
    (array([0, 1]), ('A', 'B', 'C'))
    >>> bank.domain_membership([[-2.0], [4.0]])      # (T, n): which domains hold each point
    array([[ True, False,  True],
           [ True,  True, False]])
    """

    models: tuple[Any, ...]          # LinearPhaseModel s or MarkovModel s, all of one kind
    # int for one kind of bank and None for the other: typed Any, since only ``kind`` tells which
    dim: Any                         # d of a continuous bank; None for a symbol bank
    n_symbols: Any                   # S of a symbol bank; None for a continuous bank
    sources: tuple[tuple[int, ...], ...] | None

    def __init__(self, models: Iterable[LinearPhaseModel | MarkovModel], priors: ArrayLike | None = None, *,
                 sources: Iterable[Iterable[int]] | None = None) -> None:
        owner = "ModelBank"
        if isinstance(models, (LinearPhaseModel, MarkovModel)):
            raise ParameterTypeError("The 'models' parameter of ModelBank must be a sequence of models; got a single model "
                                     "(wrap it in a list).")
        try:
            models = tuple(models)
        except TypeError:
            raise ParameterTypeError(f"The 'models' parameter of ModelBank must be a sequence of models; "
                                     f"got {type(models).__name__}.") from None
        if not models:
            raise ValidationError("The 'models' parameter of ModelBank must hold at least one model; got an empty sequence.")
        for k, mdl in enumerate(models):
            if not isinstance(mdl, (LinearPhaseModel, MarkovModel)):
                raise ParameterTypeError(f"The 'models' parameter of ModelBank must hold LinearPhaseModel or MarkovModel "
                                         f"objects; item {k} is {type(mdl).__name__}.")
        kinds = {type(mdl) for mdl in models}
        if len(kinds) > 1:
            raise ValidationError("The 'models' parameter of ModelBank must hold models of one kind; got both "
                                  "LinearPhaseModel and MarkovModel.")
        self.models = models
        self.kind = models[0].kind
        if self.kind == "linear":
            dims = [mdl.dim for mdl in models if isinstance(mdl, LinearPhaseModel)]
            if len(set(dims)) > 1:
                k = next(i for i, x in enumerate(dims) if x != dims[0])
                raise ValidationError(f"The 'models' parameter of ModelBank must hold models of one dimension; model 0 has "
                                      f"d={dims[0]} but model {k} has d={dims[k]}.")
            self.dim, self.n_symbols = dims[0], None
        else:
            sizes = [mdl.n_symbols for mdl in models if isinstance(mdl, MarkovModel)]
            if len(set(sizes)) > 1:
                k = next(i for i, x in enumerate(sizes) if x != sizes[0])
                raise ValidationError(f"The 'models' parameter of ModelBank must hold models over one alphabet; model 0 has "
                                      f"{sizes[0]} symbols but model {k} has {sizes[k]}.")
            self.dim, self.n_symbols = None, sizes[0]
        n = len(models)
        if priors is None:
            pri = np.ones(n)
            pri.setflags(write=False)
        else:
            pri = V.float_array(priors, "priors", owner, shape=(n,))
            if np.any(pri < 0):
                raise ValidationError(f"The 'priors' parameter of ModelBank must be non-negative; got {V.fmt(pri)}.")
        self.priors = pri
        pol = np.array([mdl.policy for mdl in models], dtype=np.int64)
        pol.setflags(write=False)
        self.policy_of = pol
        self.policies = tuple(int(p) for p in np.unique(pol))
        for p in self.policies:
            if not np.any(pri[pol == p] > 0):       # (a sum could overflow for huge priors)
                raise ValidationError(f"The 'priors' parameter of ModelBank gives policy {p} a total prior of 0: "
                                      "no context could ever hold one of its models.")
        self._policy_row = {p: i for i, p in enumerate(self.policies)}
        if sources is not None:
            try:
                sources = tuple(tuple(V.integer(i, "sources", "ModelBank", minimum=0) for i in src) for src in sources)
            except TypeError:
                raise ParameterTypeError("The 'sources' parameter of ModelBank must be a sequence of sequences of "
                                         "trial indices, one per model.") from None
            if len(sources) != n:
                raise ValidationError(f"The 'sources' parameter of ModelBank must have one entry per model ({n}); "
                                      f"got {len(sources)}.")
        self.sources = sources

    # ----------------------------------------------------------------- collection
    def __len__(self) -> int:
        return len(self.models)

    def __getitem__(self, k):
        return self.models[k]

    def __iter__(self):
        return iter(self.models)

    @property
    def labels(self) -> tuple[str, ...]:
        """Display names: each model's label, or ``"M{k}"``."""
        return tuple(mdl.label if mdl.label is not None else f"M{k}" for k, mdl in enumerate(self.models))

    def indices(self, policy: int) -> np.ndarray:
        """Indices of the models of one policy.

        Parameters
        ----------
        policy : int
            One of ``policies``.

        Returns
        -------
        numpy.ndarray of int64, shape (k,)
            The models of ``policy``, in bank order.

        Raises
        ------
        ValidationError
            If ``policy`` is not one of the bank's policies.
        """
        return np.flatnonzero(self.policy_of == self.check_policy(policy))

    def check_policy(self, policy: Any, owner: str = "ModelBank", name: str = "policy") -> int:
        """Validate a policy against the bank.

        Parameters
        ----------
        policy : int
            The policy to check.
        owner : str, default "ModelBank"
            The name of the caller, for the error message.
        name : str, default "policy"
            The caller's name of the parameter, for the error message.

        Returns
        -------
        int
            ``policy`` as a Python int.

        Raises
        ------
        ParameterTypeError
            If ``policy`` is not an integer.
        ValidationError
            If it is not one of the bank's policies.
        """
        if isinstance(policy, bool) or not isinstance(policy, (int, np.integer)):
            raise ParameterTypeError(f"The {name!r} parameter of {owner} must be an integer; got {policy!r}.")
        if int(policy) not in self._policy_row:
            raise ValidationError(f"The {name!r} parameter of {owner} must be one of the bank's policies "
                                  f"{list(self.policies)}; got {policy!r}.")
        return int(policy)

    def policy_row(self, policy: int) -> int:
        """Position of a (validated) policy in ``policies``.

        Parameters
        ----------
        policy : int
            One of ``policies``.

        Returns
        -------
        int
            Its index in the sorted tuple of policies.
        """
        return self._policy_row[policy]

    def permuted(self, order: ArrayLike) -> ModelBank:
        """A bank with the models (and priors, and sources) in another order.

        Parameters
        ----------
        order : array_like of int, shape (n,)
            A permutation of ``0 … n-1``: model ``k`` of the result is model
            ``order[k]`` of this bank.

        Returns
        -------
        ModelBank
            The permuted bank.

        Raises
        ------
        ParameterTypeError
            If ``order`` is not a flat sequence of integers.
        ValidationError
            If ``order`` is not a permutation.
        """
        owner = "ModelBank.permuted"
        if isinstance(order, (str, bytes)) or order is None or np.ndim(order) != 1:
            raise ParameterTypeError(f"The 'order' parameter of {owner} must be a sequence of model indices; got "
                                     f"{order!r}.")
        raw = np.asarray(order)
        if raw.size and (raw.dtype == bool or not np.issubdtype(raw.dtype, np.integer)):
            raise ParameterTypeError(f"The 'order' parameter of {owner} must hold integer model indices; got "
                                     f"{V.fmt(raw)} ({raw.dtype}).")
        order = raw.astype(np.int64)
        if sorted(order.tolist()) != list(range(len(self))):
            raise ValidationError(f"The 'order' parameter of {owner} must be a permutation of 0..{len(self) - 1}; "
                                  f"got {order.tolist()}.")
        src = None if self.sources is None else [self.sources[k] for k in order]
        return ModelBank([self.models[k] for k in order], self.priors[order], sources=src)

    def format_set(self, ctx: Iterable[int]) -> str:
        """A context set as text, e.g. ``{A, B}``.

        Parameters
        ----------
        ctx : iterable of int
            Model indices.

        Returns
        -------
        str
            The models' labels, sorted by index, in braces.
        """
        labels = self.labels
        return "{" + ", ".join(labels[k] for k in sorted(ctx)) + "}"

    def __repr__(self):
        what = f"d={self.dim}" if self.kind == "linear" else f"S={self.n_symbols}"
        per = ", ".join(f"policy {p}: {int(np.sum(self.policy_of == p))}" for p in self.policies)
        return f"ModelBank({len(self)} {self.kind} models, {what}; {per})"

    # ----------------------------------------------------------------- packing
    @cached_property
    def packed(self) -> PackedBank:
        """The kernels' arrays, built once."""
        n = len(self)
        with np.errstate(divide="ignore"):
            log_prior = np.log(self.priors)
        pmasks = np.zeros((len(self.policies), n), dtype=np.bool_)
        for p, row in self._policy_row.items():
            pmasks[row] = self.policy_of == p
        if self.kind == "linear":
            pk: PackedLinear = pack_linear([mdl._entry() for mdl in self.models], self.dim)
            P, d, m, flags = pk
            logT = np.zeros((1, 1, n))
            dom = np.zeros((1, n), dtype=np.bool_)
            kind = K.KIND_LINEAR
        else:
            P = np.zeros((n, 0))
            d, m = 1, 0
            flags = np.zeros(K.N_FLAGS, dtype=np.int64)
            assert self.n_symbols is not None          # a symbol bank
            logT, dom, symbols = pack_markov(self.models, self.n_symbols)
            kind = K.KIND_MARKOV
        if self.kind == "linear":
            symbols = None
        if symbols is not None:
            symbols.setflags(write=False)
        # read-only views of writable arrays: the filter hands the kernels the arrays behind them (kernel_arrays)
        def ro(a):
            return a if not a.flags.writeable else frozen(a)
        return PackedBank(kind, ro(P), d, m, ro(flags), ro(logT), ro(dom), ro(log_prior), ro(pmasks), symbols)

    # ----------------------------------------------------------------- stage 1, public
    def transition_loglik(self, observations: ArrayLike) -> np.ndarray:
        """Per-model log-density of each transition of a trajectory.

        Parameters
        ----------
        observations : array_like, shape (T, d), or (T,) of int for a symbol bank
            The trajectory; missing observations are not allowed here.

        Returns
        -------
        numpy.ndarray, shape (T - 1, n)
            ``log p_k(z_{t+1} | z_t)``; ``-inf`` marks a model that cannot have
            produced the transition (a point outside its domain, or zero noise density).

        Raises
        ------
        ValidationError
            If the observations are of the wrong shape or have missing values.
        """
        Z, S, missing = V.bank_observations(self, observations, "ModelBank.transition_loglik", "observations")
        if missing.any():
            raise ValidationError("The 'observations' parameter of ModelBank.transition_loglik must have no missing "
                                  "values; got NaN/None at steps " + str(np.flatnonzero(missing)[:10].tolist()) + ".")
        pk = self.packed
        T = missing.shape[0]
        out = np.empty((max(T - 1, 0), len(self)))
        if self.kind == "linear":
            K.linear_loglik_pairs(pk.P, pk.d, pk.m, pk.flags, Z[:-1], Z[1:], out)
        else:
            S = pk.encode(S)
            K.markov_loglik_pairs(pk.logT, S[:-1], S[1:], out)
            # the domain of the first symbol too, as in MarkovModel.logpdf
            out[~pk.dom[S[:-1]]] = -np.inf
        return out

    def domain_membership(self, observations: ArrayLike) -> np.ndarray:
        """Which models' domains hold each observation.

        Parameters
        ----------
        observations : array_like, shape (T, d), or (T,) of int for a symbol bank
            The trajectory; a missing observation (``None`` or NaN, as for the
            filter) is in no domain.

        Returns
        -------
        numpy.ndarray of bool, shape (T, n)
            Entry ``[t, k]``: does model ``k``'s domain hold observation ``t``.

        Raises
        ------
        ValidationError
            If the observations are of the wrong shape.
        """
        Z, S, missing = V.bank_observations(self, observations, "ModelBank.domain_membership", "observations")
        pk = self.packed
        T = missing.shape[0]
        out = np.zeros((T, len(self)), dtype=np.bool_)
        if self.kind == "linear":
            K.domain_contains(pk.P, pk.d, pk.m, pk.flags, np.where(missing[:, None], 0.0, Z), out)
        else:
            out[:] = pk.dom[pk.encode(np.where(missing, 0, S))]
        out[missing] = False
        return out

    def __getstate__(self):
        # the kernels' arrays are rebuilt on first use after unpickling: a pickled cache would come
        # back writable (and could then drift from the models and priors it was built from)
        state = dict(self.__dict__)
        state.pop("packed", None)
        return state

    # ----------------------------------------------------------------- files
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the bank to a file (see the module docstring for the format); atomic.

        Parameters
        ----------
        path : str or os.PathLike
            Destination (an ``.npz`` archive).

        See Also
        --------
        load : read it back.
        """
        arrays = {"priors": np.asarray(self.priors, dtype=np.float64)}
        metas = []
        for k, mdl in enumerate(self.models):
            meta, arrs = mdl._state()
            metas.append(meta)
            for name, arr in arrs.items():
                arrays[f"m{k}.{name}"] = np.array(arr, order="C")
        # version 1 readers know dense symbol models only, version 2 readers CSR rows over the whole
        # alphabet: a file with domain-row storage is version 3
        version = 3 if any(meta.get("storage") == "domain-rows" for meta in metas) else 1
        # a model with step-scaled noise stores ``m{k}.step_scale``, which older readers would ignore
        # (and so misread the model): such a file is version 4
        if any(f"m{k}.step_scale" in arrays for k in range(len(self.models))):
            version = 4
        save_archive(path, FORMAT_NAME, version, arrays, owner="ModelBank.save", n_models=len(self), models=metas,
                     sources=None if self.sources is None else [list(s) for s in self.sources])

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ModelBank:
        """Read a bank written by :meth:`save`.

        Parameters
        ----------
        path : str or os.PathLike
            The file.

        Returns
        -------
        ModelBank
            The bank, equal to the one saved.

        Raises
        ------
        FileFormatError
            If the file is damaged, edited (digest mismatch) or of a newer version.
        """
        arrays, meta = load_archive(path, FORMAT_NAME, FORMAT_VERSION, owner="ModelBank.load")
        try:
            n = int(meta["n_models"])
            models = []
            for k in range(n):
                prefix = f"m{k}."
                arrs = {name[len(prefix):]: arrays[name] for name in arrays if name.startswith(prefix)}
                models.append(model_from_state(meta["models"][k], arrs))
            return cls(models, arrays["priors"], sources=meta.get("sources"))
        except (KeyError, IndexError, TypeError, ValueError, OverflowError) as exc:
            raise FileFormatError(f"{path}: the file's contents do not describe a valid model bank ({exc}).") from exc
