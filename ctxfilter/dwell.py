r"""A dwell-aware discrete phase: symbols paired with how long they have held.

The continuous models' phase is ``(ε, ε̇)``: a controller error and its rate.  For
symbols, the analogue of the rate is *how long the current symbol has held*.  This
module encodes a symbol sequence exactly into composite symbols

.. math:: c_t = s_t \cdot B + \min(d_t, B) - 1,

where ``d_t`` is the number of consecutive observations (up to and including ``t``)
that read ``s_t`` — 1 right after a change — and ``B = n_buckets`` the number of dwell
buckets (dwell ``1, 2, …, B − 1`` and ``≥ B``).  A first-order Markov chain over the
composite alphabet (``n_symbols × B`` symbols) is a chain over (symbol, dwell bucket):
it can tell a symbol that repeats for long (turning on the spot, hopping through an
empty pond) from one that changes soon.  ``MarkovModel``, the fitting and the filter are
used unchanged on the encoded symbols, so the semantics stay exact — a transition a
trial never showed, e.g. a symbol held longer than in the model's trial, rules the model
out (an exact 0).  This is this project's adaptation of the method to discrete
observations (the paper says adaptations were made, not which); the first-order chain
(``n_buckets=None`` / ``1``) stays the ablation.

Missing observations (NaN) stay missing and do not interrupt a dwell: the next observed
symbol is compared with the last observed one, as the filter bridges gaps.

:func:`dwell_encode` / :func:`dwell_decode` work on whole sequences (fitting);
:class:`DwellEncoder` encodes on line (the adapters feed it one observation at a time).
"""

from __future__ import annotations

import numbers

import numpy as np
from numpy.typing import ArrayLike

from .errors import ParameterTypeError, ValidationError

__all__ = ["dwell_encode", "dwell_decode", "dwell_counts", "DwellEncoder", "check_buckets"]


def check_buckets(n_buckets: int | None, owner: str, name: str = "dwell") -> int | None:
    """Validate a number of dwell buckets: ``None`` (no dwell encoding) or an integer ``>= 1``.

    Parameters
    ----------
    n_buckets : int or None
        The value to check.
    owner : str
        The caller's name, for the error message.
    name : str, default "dwell"
        The parameter's name, for the error message.

    Returns
    -------
    int or None
        ``n_buckets`` as a Python int, or ``None``.

    Raises
    ------
    ParameterTypeError
        If it is neither ``None`` nor an integer.
    ValidationError
        If it is below 1.
    """
    if n_buckets is None:
        return None
    if isinstance(n_buckets, bool) or not isinstance(n_buckets, (numbers.Integral, np.integer)):
        raise ParameterTypeError(f"The {name!r} parameter of {owner} must be None or a positive integer number of "
                                 f"dwell buckets; got {n_buckets!r} ({type(n_buckets).__name__}).")
    if n_buckets < 1:
        raise ValidationError(f"The {name!r} parameter of {owner} must be None or a positive integer number of "
                              f"dwell buckets; got {n_buckets}.")
    return int(n_buckets)


def _sequence(symbols, owner):
    arr = np.asarray(symbols)
    if arr.ndim != 1:
        raise ValidationError(f"The 'symbols' parameter of {owner} must be a 1-D sequence of symbols; got shape "
                              f"{arr.shape}.")
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ParameterTypeError(f"The 'symbols' parameter of {owner} must hold integer symbols (NaN for missing); "
                                 f"got dtype {arr.dtype}.")
    if np.issubdtype(arr.dtype, np.floating):
        ok = ~np.isnan(arr)
        if np.any(~np.isfinite(arr[ok])) or np.any(arr[ok] != np.round(arr[ok])):
            raise ValidationError(f"The 'symbols' parameter of {owner} must hold integer symbols (NaN for missing).")
    else:
        ok = np.ones(arr.shape[0], dtype=bool)
    if np.any(arr[ok] < 0):
        raise ValidationError(f"The 'symbols' parameter of {owner} must hold non-negative symbols.")
    return arr, ok


def dwell_counts(symbols: ArrayLike) -> np.ndarray:
    """For each observed position, how many consecutive observed symbols (up to it) equal it.

    Parameters
    ----------
    symbols : array_like, shape (n,)
        Integer symbols; NaN (float input) marks a missing one, which does not
        interrupt a dwell.

    Returns
    -------
    numpy.ndarray, shape (n,)
        The dwell ``d_t`` (float), 0 at missing positions.

    Raises
    ------
    ValidationError
        If ``symbols`` is not 1-D or holds negative or non-integer values.
    ParameterTypeError
        If it is not numeric.

    Examples
    --------
    >>> from ctxfilter.dwell import dwell_counts
    >>> dwell_counts([3, 3, 3, 1, 1, 3])
    array([1., 2., 3., 1., 2., 1.])
    """
    arr, ok = _sequence(symbols, "dwell_counts")
    out = np.zeros(arr.shape[0])
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return out
    x = arr[idx].astype(np.int64)
    new_run = np.ones(x.size, dtype=bool)
    new_run[1:] = x[1:] != x[:-1]
    pos = np.arange(x.size)
    start = np.maximum.accumulate(np.where(new_run, pos, 0))
    out[idx] = pos - start + 1
    return out


def dwell_encode(symbols: ArrayLike, n_buckets: int) -> np.ndarray:
    r"""The composite symbols ``s · B + min(dwell, B) − 1`` of a sequence (see the module notes).

    Parameters
    ----------
    symbols : array_like, shape (n,)
        Integer symbols (NaN for missing, in float input).
    n_buckets : int
        The number ``B >= 1`` of dwell buckets; ``1`` returns the symbols unchanged.

    Returns
    -------
    numpy.ndarray, shape (n,)
        ``int64`` codes for integer input; ``float64`` with NaN where the input is
        missing for float input.

    Raises
    ------
    ValidationError
        If ``n_buckets`` is not a positive integer or the symbols are invalid.

    See Also
    --------
    dwell_decode : the inverse.
    DwellEncoder : the same, one observation at a time.

    Notes
    -----
    .. math:: c_t = s_t B + \min(d_t, B) - 1

    Examples
    --------
    >>> from ctxfilter.dwell import dwell_decode, dwell_encode
    >>> codes = dwell_encode([3, 3, 3, 1], n_buckets=2)
    >>> codes
    array([6, 7, 7, 2])
    >>> dwell_decode(codes, n_buckets=2)             # (symbols, buckets)
    (array([3, 3, 3, 1]), array([0, 1, 1, 0]))
    """
    B = check_buckets(n_buckets, "dwell_encode", "n_buckets")
    if B is None:
        raise ValidationError("The 'n_buckets' parameter of dwell_encode must be a positive integer; got None.")
    arr, ok = _sequence(symbols, "dwell_encode")
    d = dwell_counts(arr)
    if np.issubdtype(arr.dtype, np.integer):
        return arr.astype(np.int64) * B + np.minimum(d, B).astype(np.int64) - 1
    out = np.full(arr.shape[0], np.nan)
    out[ok] = arr[ok] * B + np.minimum(d[ok], B) - 1
    return out


def dwell_decode(codes: ArrayLike, n_buckets: int) -> tuple[np.ndarray, np.ndarray]:
    """Split composite symbols into symbols and dwell buckets (the inverse of :func:`dwell_encode`).

    Parameters
    ----------
    codes : array_like of int, shape (n,)
        Composite symbols, none missing.
    n_buckets : int
        The number ``B >= 1`` of dwell buckets used to encode them.

    Returns
    -------
    symbols : numpy.ndarray of int64, shape (n,)
        ``codes // B``.
    buckets : numpy.ndarray of int64, shape (n,)
        ``codes % B``: bucket ``0 … B − 1`` is dwell ``1 … ≥ B``.

    Raises
    ------
    ValidationError
        If ``n_buckets`` is not a positive integer or a code is missing.
    """
    B = check_buckets(n_buckets, "dwell_decode", "n_buckets")
    if B is None:
        raise ValidationError("The 'n_buckets' parameter of dwell_decode must be a positive integer; got None.")
    arr, ok = _sequence(codes, "dwell_decode")
    if not ok.all():
        raise ValidationError("The 'codes' parameter of dwell_decode must not hold missing values.")
    c = arr.astype(np.int64)
    return c // B, c % B


class DwellEncoder:
    """On-line :func:`dwell_encode`, one observation at a time.

    ``start(s)`` at the first observation of a trial, then ``step(s)`` at every further
    one; both return the composite symbol, which ``code`` keeps (e.g. to reset a filter
    at the current observation).

    Parameters
    ----------
    n_buckets : int
        The number ``B >= 1`` of dwell buckets.

    Attributes
    ----------
    symbol : int or None
        The current symbol (``None`` before :meth:`start`).
    dwell : int
        How long it has held.
    code : int or None
        The last composite symbol returned.

    Raises
    ------
    ValidationError
        If ``n_buckets`` is not a positive integer.

    Examples
    --------
    >>> from ctxfilter.dwell import DwellEncoder
    >>> enc = DwellEncoder(n_buckets=2)
    >>> [enc.start(3), enc.step(3), enc.step(3), enc.step(1)]    # as dwell_encode([3, 3, 3, 1], 2)
    [6, 7, 7, 2]
    """

    def __init__(self, n_buckets: int):
        B = check_buckets(n_buckets, "DwellEncoder", "n_buckets")
        if B is None:
            raise ValidationError("The 'n_buckets' parameter of DwellEncoder must be a positive integer; got None.")
        self.n_buckets = B
        self.symbol = None
        self.dwell = 0
        self.code: int | None = None

    def _encode(self):
        self.code = self.symbol * self.n_buckets + min(self.dwell, self.n_buckets) - 1
        return self.code

    @staticmethod
    def _check(s):
        if isinstance(s, bool) or not isinstance(s, (numbers.Integral, np.integer)) or s < 0:
            raise ValidationError(f"DwellEncoder expects non-negative integer symbols; got {s!r}.")
        return int(s)

    def start(self, s: int) -> int:
        """Begin a trial at symbol ``s``.

        Parameters
        ----------
        s : int
            The first observed symbol (non-negative).

        Returns
        -------
        int
            Its composite symbol (dwell 1).

        Raises
        ------
        ValidationError
            If ``s`` is not a non-negative integer.
        """
        self.symbol = self._check(s)
        self.dwell = 1
        return self._encode()

    def step(self, s: int) -> int:
        """Encode the next observed symbol (starts the trial if :meth:`start` was not called).

        Parameters
        ----------
        s : int
            The observed symbol (non-negative).

        Returns
        -------
        int
            Its composite symbol.

        Raises
        ------
        ValidationError
            If ``s`` is not a non-negative integer.
        """
        if self.symbol is None:
            return self.start(s)
        s = self._check(s)
        if s == self.symbol:
            self.dwell += 1
        else:
            self.symbol, self.dwell = s, 1
        return self._encode()

    def __repr__(self):
        return f"DwellEncoder(n_buckets={self.n_buckets})"
