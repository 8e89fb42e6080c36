"""Trials: one run of one controller, kept as one unit (SPEC §1, step 1)."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _validate as V
from ._compare import values_equal
from ._files import load_archive, save_archive
from .errors import FileFormatError, ParameterTypeError, ValidationError

__all__ = ["Trial", "TrialSet"]


@dataclass(frozen=True, eq=False)
class Trial:
    """The observation sequence of one run of one controller.

    Parameters
    ----------
    observations : array_like
        ``(T, d)`` floats (phase-space points) or ``(T,)`` integer symbols.
    policy : int
        The controller that ran.
    annotations : dict, optional
        Performance index, reward, ground-truth labels... — kept for evaluation, never
        shown to the filter.  Kept in the form a saved file gives back: string keys,
        tuples and arrays as lists, NumPy scalars as Python numbers (so a loaded trial
        equals the one saved); values JSON cannot hold are kept as given and refused
        by :meth:`TrialSet.save`.

    Raises
    ------
    ValidationError
        If ``observations`` is empty, ragged, not 1-D/2-D, a ``(T,)`` sequence holds
        non-integers or symbols outside ``[0, 2**31)``, or ``policy`` is negative.
    ParameterTypeError
        If ``observations`` holds booleans or ``policy`` is not an integer.

    See Also
    --------
    TrialSet : a collection of trials, with files.

    Notes
    -----
    Missing observations are NaN (a whole row of a ``(T, d)`` array, or one entry of a
    ``(T,)`` symbol sequence given as floats).

    Examples
    --------
    >>> from ctxfilter import Trial
    >>> t = Trial([[1.0, 0.0], [0.6, -0.4], [0.4, -0.2]], policy=0, annotations={"grasp": "good"})
    >>> len(t), t.observations.shape
    (3, (3, 2))
    >>> Trial([0, 2, 2, 1], policy=1).observations.dtype
    dtype('int64')
    """

    observations: np.ndarray
    policy: int
    annotations: dict = field(default_factory=dict)

    def __post_init__(self):
        try:
            obs = np.asarray(self.observations)
        except ValueError:
            lens = sorted({len(r) for r in self.observations if hasattr(r, "__len__")}) \
                if isinstance(self.observations, (list, tuple)) else []
            raise ValidationError("The 'observations' parameter of Trial must be a (T, d) array (every point with d "
                                  f"coordinates) or a (T,) sequence of symbols; got a ragged sequence (rows of "
                                  f"lengths {lens}).") from None
        if obs.dtype == object:
            raise ValidationError("The 'observations' parameter of Trial must be a (T, d) array of numbers or a (T,) "
                                  f"sequence of symbols; got {V.fmt(obs)} (mixed or ragged items).")
        if obs.ndim not in (1, 2) or obs.shape[0] == 0:
            raise ValidationError(f"The 'observations' parameter of Trial must be a non-empty (T, d) or (T,) array; "
                                  f"got shape {obs.shape}.")
        if obs.dtype == bool or (isinstance(self.observations, (list, tuple)) and V.holds_bool(self.observations)):
            raise ParameterTypeError("The 'observations' parameter of Trial must hold numbers or integer symbols; "
                                     "got booleans.")
        if np.issubdtype(obs.dtype, np.integer):
            if obs.ndim == 1:
                self._check_symbols(obs)
            arr = obs.astype(np.int64)
            arr.setflags(write=False)
        else:
            arr = V.float_array(obs, "observations", "Trial", allow_nan=True)
            if arr.ndim == 1:
                seen = arr[~np.isnan(arr)]
                if np.any(seen != np.round(seen)):
                    raise ValidationError("The 'observations' parameter of Trial: a (T,) sequence holds symbols "
                                          "(non-negative integers, NaN for missing); got non-integer values. "
                                          "One-dimensional phase points go in a (T, 1) array.")
                self._check_symbols(arr)          # NaN (missing) compares False: never flagged
        object.__setattr__(self, "observations", arr)
        if isinstance(self.policy, bool) or not isinstance(self.policy, (int, np.integer)):
            raise ParameterTypeError(f"The 'policy' parameter of Trial must be a non-negative integer; got {self.policy!r}.")
        if not 0 <= self.policy < 2 ** 63:
            raise ValidationError(f"The 'policy' parameter of Trial must be a non-negative integer below 2**63; "
                                  f"got {self.policy!r}.")
        object.__setattr__(self, "policy", int(self.policy))
        if self.annotations is not None and not isinstance(self.annotations, Mapping):
            raise ParameterTypeError(f"The 'annotations' parameter of Trial must be a dict (string keys); got "
                                     f"{V.fmt(self.annotations)} ({type(self.annotations).__name__}).")
        ann = dict(self.annotations or {})
        for key in ann:
            if not isinstance(key, str):
                raise ParameterTypeError(f"The 'annotations' parameter of Trial must have string keys (a saved file "
                                         f"keeps only those); got the key {key!r}.")
        object.__setattr__(self, "annotations", {k: _json_form(v) for k, v in ann.items()})

    @staticmethod
    def _check_symbols(seen):
        """Symbols are integers in ``[0, 2**31)``; checked on the values, before any conversion."""
        bad = (seen < 0) | (seen >= V.MAX_SYMBOLS)
        if np.any(bad):
            t = int(np.flatnonzero(bad)[0])
            raise ValidationError(f"The 'observations' parameter of Trial: a (T,) sequence holds symbols, integers in "
                                  f"[0, 2**31) (NaN for missing); got {seen[t]:.0f} at step {t}.")

    def __len__(self) -> int:
        return self.observations.shape[0]

    def __repr__(self):
        return f"Trial(T={len(self)}, policy={self.policy}, annotations={self.annotations!r})"


def _conv(v):
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, dict):
        return {str(k): _conv(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_conv(x) for x in v]
    return v


def _json_form(v):
    """``v`` as a JSON round trip gives it back, when JSON can hold it (else ``v`` unchanged)."""
    out = _conv(v)
    try:
        json.dumps(out, allow_nan=True)
    except (TypeError, ValueError):
        return v
    return out


def _jsonable(value, where: str):
    """Annotations must survive a JSON round trip (the file format has no pickle)."""
    out = _conv(value)
    try:
        json.dumps(out, allow_nan=True)
    except TypeError as exc:
        raise ParameterTypeError(f"The annotations of {where} must be JSON-serialisable (numbers, strings, lists, "
                                 f"dicts) to be saved; {exc}.") from None
    return out


TRIALSET_FORMAT = "ctxfilter.TrialSet"
TRIALSET_VERSION = 1


class TrialSet:
    """An ordered, immutable collection of trials of different lengths.

    Supports ``len``, indexing (an int gives a :class:`Trial`, a slice or index array a
    ``TrialSet``), iteration, ``+`` (concatenation), :meth:`by_policy`,
    :meth:`split`, and :meth:`save` / :meth:`load` (``.npz`` + JSON, no pickle, atomic).
    All trials share one kind: continuous ``(T, d)`` of one ``d``, or symbols.

    Parameters
    ----------
    trials : iterable of Trial, optional
        The trials, in order.

    Raises
    ------
    ParameterTypeError
        If an item is not a :class:`Trial`.
    ValidationError
        If the trials are of different kinds (dimensions, or continuous and symbols).

    Examples
    --------
    >>> from ctxfilter import Trial, TrialSet
    >>> ts = TrialSet([Trial([[0.0], [1.0]], 0), Trial([[2.0], [3.0], [4.0]], 1), Trial([[5.0]], 0)])
    >>> ts
    TrialSet(3 trials; policy 0: 2, policy 1: 1)
    >>> ts.lengths, ts.policies
    (array([2, 3, 1]), (0, 1))
    >>> first, second = ts.split(0.5, rng=0)
    >>> len(first) + len(second)
    3
    """

    def __init__(self, trials: Iterable[Trial] = ()) -> None:
        if isinstance(trials, (str, bytes, np.ndarray)) or not isinstance(trials, Iterable):
            raise ParameterTypeError(f"The 'trials' parameter of TrialSet must be an iterable of Trial objects; got "
                                     f"{V.fmt(trials)} ({type(trials).__name__}).")
        trials = tuple(trials)
        for i, t in enumerate(trials):
            if not isinstance(t, Trial):
                raise ParameterTypeError(f"The 'trials' parameter of TrialSet must hold Trial objects; item {i} is "
                                         f"{type(t).__name__}.")
        if trials:
            kinds = {(t.observations.ndim, t.observations.shape[1] if t.observations.ndim == 2 else None)
                     for t in trials}
            if len(kinds) > 1:
                raise ValidationError("The 'trials' parameter of TrialSet must hold trials of one kind (all (T, d) "
                                      f"floats of one d, or all (T,) symbols); got (ndim, d) = {sorted(map(str, kinds))}.")
        self.trials = trials

    def __len__(self):
        return len(self.trials)

    def __iter__(self):
        return iter(self.trials)

    def __getitem__(self, key):
        if isinstance(key, (int, np.integer)):
            return self.trials[key]
        if isinstance(key, slice):
            return TrialSet(self.trials[key])
        idx = np.asarray(key)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        return TrialSet(self.trials[int(i)] for i in idx)

    def __add__(self, other):
        if isinstance(other, Trial):
            other = TrialSet([other])
        if not isinstance(other, TrialSet):
            return NotImplemented
        return TrialSet(self.trials + other.trials)

    def __eq__(self, other):
        if not isinstance(other, TrialSet) or len(self) != len(other):
            return NotImplemented if not isinstance(other, TrialSet) else False
        return all(a.policy == b.policy and np.array_equal(a.observations, b.observations, equal_nan=True)
                   and values_equal(a.annotations, b.annotations, equal_nan=True) for a, b in zip(self, other))

    __hash__ = None  # type: ignore[assignment]  # mutable: unhashable

    @property
    def policies(self) -> tuple[int, ...]:
        """The policies of the trials, sorted."""
        return tuple(sorted({t.policy for t in self.trials}))

    @property
    def lengths(self) -> np.ndarray:
        """The trials' lengths ``T``, shape ``(n,)`` int64."""
        return np.array([len(t) for t in self.trials], dtype=np.int64)

    def by_policy(self, policy: int) -> TrialSet:
        """The trials of one controller.

        Parameters
        ----------
        policy : int
            The controller.

        Returns
        -------
        TrialSet
            Its trials, in order (empty if there are none).
        """
        return TrialSet(t for t in self.trials if t.policy == policy)

    def split(self, fraction: float = 0.5, rng: np.random.Generator | int | None = None, *,
              stratify: bool = True) -> tuple[TrialSet, TrialSet]:
        """Random split into two sets, ``fraction`` of the trials in the first.

        Parameters
        ----------
        fraction : float, default 0.5
            Share of the trials in the first set, in ``[0, 1]`` (rounded per group).
        rng : numpy.random.Generator or int, optional
            Seed or Generator of the random order; ``None`` keeps the order (the first
            trials go first).
        stratify : bool, default True
            Let the fraction hold within each policy.

        Returns
        -------
        first, second : TrialSet
            The two parts (each in the original order).

        Raises
        ------
        ValidationError
            If ``fraction`` is outside ``[0, 1]``.
        """
        stratify = V.flag(stratify, "stratify", "TrialSet.split")
        fraction = float(fraction)
        if not 0.0 <= fraction <= 1.0:
            raise ValidationError(f"The 'fraction' parameter of TrialSet.split must be in [0, 1]; got {fraction}.")
        groups = [np.array([i for i, t in enumerate(self.trials) if t.policy == p]) for p in self.policies] \
            if stratify else [np.arange(len(self))]
        gen = None if rng is None else V.rng_from(rng, owner="TrialSet.split")
        first = []
        for g in groups:
            if gen is not None:
                g = gen.permutation(g)
            first.extend(g[: int(round(fraction * len(g)))].tolist())
        mask = np.zeros(len(self), dtype=bool)
        mask[first] = True
        return self[mask], self[~mask]

    def annotation(self, key: str, default: Any = None) -> list:
        """One annotation of every trial.

        Parameters
        ----------
        key : str
            The annotation's name.
        default : object, optional
            The value for trials without it.

        Returns
        -------
        list
            One value per trial, in order.
        """
        return [t.annotations.get(key, default) for t in self.trials]

    def __repr__(self):
        per = ", ".join(f"policy {p}: {sum(t.policy == p for t in self.trials)}" for p in self.policies)
        return f"TrialSet({len(self)} trials; {per or 'empty'})"

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the set to a file; atomic, no pickle.

        The file is an ``.npz`` archive with the observations concatenated, the offsets,
        the policies, and the annotations as JSON.

        Parameters
        ----------
        path : str or os.PathLike
            Destination.

        Raises
        ------
        ParameterTypeError
            If an annotation is not JSON-serialisable.
        """
        if self.trials:
            obs = np.concatenate([t.observations for t in self.trials])
        else:
            obs = np.zeros((0,))
        arrays = {
            "observations": obs,
            "offsets": np.concatenate([[0], np.cumsum(self.lengths)]).astype(np.int64),
            "policies": np.array([t.policy for t in self.trials], dtype=np.int64),
        }
        ann = [_jsonable(t.annotations, f"trial {i}") for i, t in enumerate(self.trials)]
        save_archive(path, TRIALSET_FORMAT, TRIALSET_VERSION, arrays, owner="TrialSet.save", annotations=ann)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> TrialSet:
        """Read a file written by :meth:`save`.

        Parameters
        ----------
        path : str or os.PathLike
            The file.

        Returns
        -------
        TrialSet
            The trials, equal to the ones saved.

        Raises
        ------
        FileFormatError
            If the file is damaged, edited or of a newer version.
        """
        arrays, meta = load_archive(path, TRIALSET_FORMAT, TRIALSET_VERSION, owner="TrialSet.load")
        try:
            obs, off, pol = arrays["observations"], arrays["offsets"], arrays["policies"]
            ann = meta["annotations"]
            trials = [Trial(obs[off[i]:off[i + 1]], int(pol[i]), ann[i]) for i in range(pol.shape[0])]
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            raise FileFormatError(f"{path}: the file's contents do not describe a valid trial set ({exc}).") from exc
        return cls(trials)
