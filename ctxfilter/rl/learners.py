r"""Tabular Q-learning, Watkins's Q(λ) and Sarsa(λ), SMDP form, and frozen greedy policies.

The learners work over any discrete state and action sets: give a count ``n`` (labels
``0 … n-1``), a sequence of hashable labels, or ``states=None`` to let the state set
grow as new states are seen (context sets are discovered on line, so their number is
not known in advance).  Labels are mapped to rows / columns of a NumPy Q-table.

Update (one decision that lasted ``τ`` primitive steps)::

    δ = R + γ^τ · max_a' Q(s', a') − Q(s, a)        (R: the reward already discounted
                                                      and summed over those τ steps;
                                                      the max term is 0 if s' is terminal)

* :class:`QLearning` — one-step:  ``Q(s, a) += α δ``.
* :class:`WatkinsQLambda` — with eligibility traces ``e``: ``e(s, ·) = 0, e(s, a) = 1``
  (replacing, default) or ``e(s, a) += 1`` (accumulating); ``Q += α δ e``; then
  ``e *= γ^τ λ`` (λ weights decisions, not primitive steps); ``e = 0`` at a terminal
  state, at :meth:`~WatkinsQLambda.end_episode`, and whenever :meth:`WatkinsQLambda.act` takes an
  exploratory action — one that is not greedy — so that no return is credited through
  a non-greedy choice (Watkins 1989; Sutton & Barto 1998, §7.6).
* :class:`SarsaLambda` — on-policy, with the same traces, never cut: the target is
  ``R + γ^τ · Q(s', a')`` with ``a'`` the action the learner takes next (drawn ε-greedily
  in :meth:`~SarsaLambda.update` and returned by the next :meth:`~SarsaLambda.act` of
  ``s'``; Rummery & Niranjan 1994; Sutton & Barto 1998, §7.5).  Over states that are not
  Markov (context sets that alias hidden causes) its targets lean on the returns actually
  observed rather than on the next state's maximum (Loch & Singh 1998).

Exploration is ε-greedy: with probability ε a uniformly random action (it counts as
exploratory only if it is not a greedy one), otherwise a greedy action with ties broken
uniformly at random.  All randomness comes from a ``numpy.random.Generator``.

The update rules are ``@njit`` kernels (:func:`q_update`, :func:`qlambda_update`,
:func:`sarsa_lambda_update`) shared
by the Python classes and by the jitted training loop
:func:`ctxfilter.rl.foraging.train_foraging`, which trains on the raw observations of
:class:`~ctxfilter.envs.ForagingEnv` in seconds.

Frozen policies (:class:`GreedyPolicy`) save to ``.npz`` + JSON metadata (no pickle),
atomically (temporary file, fsync, ``os.replace``).
"""

from __future__ import annotations

import json
import math
import numbers
import os
from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .. import _validate as V
from .._files import load_archive, save_archive
from ..errors import FileFormatError, ParameterTypeError, ValidationError
from ._tabular import q_update_kernel, qlambda_update_kernel, sarsa_lambda_update_kernel

__all__ = ["QLearning", "WatkinsQLambda", "SarsaLambda", "GreedyPolicy", "q_update", "qlambda_update",
           "sarsa_lambda_update"]

POLICY_FORMAT_NAME = "ctxfilter.GreedyPolicy"
POLICY_FORMAT_VERSION = 1


# ----------------------------------------------------------------------------- checked kernels
def _traces_table(E, Q, owner: str) -> np.ndarray:
    """``E`` checked as the eligibility traces of ``Q``: a table of its own, of ``Q``'s shape, finite and
    non-negative (review 16 #2: a NaN or infinite trace wrote NaN / inf into ``Q``)."""
    E = _table(E, "E", owner, shape=Q.shape)
    if np.shares_memory(Q, E):
        raise ValidationError(f"The 'E' parameter of {owner} must be a table of its own (the eligibility traces); "
                              "got an array that shares memory with Q.")
    if not np.isfinite(E).all() or (E < 0).any():
        bad = E[~np.isfinite(E) | (E < 0)].flat[0]
        raise ValidationError(f"The 'E' parameter of {owner} must hold finite, non-negative eligibility traces; "
                              f"got {bad!r}.")
    return E


def _table(Q, name: str, owner: str, shape=None) -> np.ndarray:
    if not isinstance(Q, np.ndarray) or Q.dtype != np.float64:
        got = type(Q).__name__ if not isinstance(Q, np.ndarray) else f"dtype {Q.dtype}"
        raise ParameterTypeError(f"The {name!r} parameter of {owner} must be a float64 NumPy array (updated in "
                                 f"place); got {got}.")
    if Q.ndim != 2 or not Q.flags.c_contiguous or not Q.flags.writeable or 0 in Q.shape:
        raise ValidationError(f"The {name!r} parameter of {owner} must be a writable C-contiguous (n_states, "
                              f"n_actions) table with at least one state and one action; got shape {Q.shape}, "
                              f"C-contiguous {Q.flags.c_contiguous}, writable {Q.flags.writeable}.")
    if shape is not None and Q.shape != shape:
        raise ValidationError(f"The {name!r} parameter of {owner} must have the Q-table's shape {shape}; "
                              f"got {Q.shape}.")
    return Q


def _common(Q, s, a, reward, discount, s_next, done, alpha, owner):
    n, m = Q.shape
    s = V.integer(s, "s", owner, minimum=0, maximum=n - 1)
    a = V.integer(a, "a", owner, minimum=0, maximum=m - 1)
    s_next = V.integer(s_next, "s_next", owner, minimum=0, maximum=n - 1)
    done = V.flag(done, "done", owner)
    vals = [_number(x, name, owner) for x, name in ((reward, "reward"), (discount, "discount"), (alpha, "alpha"))]
    if not 0.0 <= vals[1] <= 1.0:
        raise ValidationError(f"The 'discount' parameter of {owner} must be in [0, 1] (γ^τ); got {vals[1]!r}.")
    if not 0.0 < vals[2] <= 1.0:
        raise ValidationError(f"The 'alpha' parameter of {owner} must be in (0, 1]; got {vals[2]!r}.")
    # the entries the update reads (not the whole table: O(n_actions) per call)
    if not (np.isfinite(Q[s, a]) and np.isfinite(Q[s_next]).all()):
        raise ValidationError(f"The 'Q' parameter of {owner} must hold finite values where the update reads them; "
                              f"got Q[{s}, {a}] = {Q[s, a]!r} and row {s_next} = {V.fmt(Q[s_next])}.")
    return s, a, s_next, done, vals


def _number(x, name: str, owner: str) -> float:
    if isinstance(x, (bool, np.bool_)):        # True would be read as 1.0 (the flags refuse 1 likewise)
        raise ParameterTypeError(f"The {name!r} parameter of {owner} must be a real number, not a boolean; "
                                 f"got {x!r}.")
    return float(V.float_array(x, name, owner, ndim=0))


def q_update(Q: np.ndarray, s: int, a: int, reward: float, discount: float, s_next: int, done: bool,
             alpha: float) -> float:
    """One-step (SMDP) Q-learning update in place (checked, then a numba kernel).

    Parameters
    ----------
    Q : numpy.ndarray, shape (n_states, n_actions)
        The Q-table, updated in place.
    s, a : int
        Row and column of the decision.
    reward : float
        The reward summed over the decision, discounted within it.
    discount : float
        ``γ^τ`` for a decision of ``τ`` primitive steps.
    s_next : int
        Row of the next choice point (ignored if ``done``).
    done : bool
        ``s_next`` is terminal (no bootstrap).
    alpha : float
        Step size α.

    Returns
    -------
    float
        The TD error ``δ = reward + discount · max_a' Q[s_next, a'] − Q[s, a]`` (no
        bootstrap if ``done``); ``Q[s, a]`` moves by ``α δ``.

    Raises
    ------
    ParameterTypeError
        If ``Q`` is not a float64 NumPy array, or a number is not a real number (booleans included).
    ValidationError
        If ``Q`` is not a writable C-contiguous 2-D table, ``s``, ``a`` or ``s_next``
        is outside it, a number (or an entry of ``Q`` the update reads) is not finite,
        or ``alpha`` is outside ``(0, 1]`` or ``discount`` outside ``[0, 1]``.

    See Also
    --------
    QLearning : the learner built on it.

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter.rl import q_update
    >>> Q = np.zeros((2, 2))
    >>> Q[1] = [0.0, 2.0]
    >>> q_update(Q, 0, 1, 1.0, 0.5, 1, False, 0.1)      # δ = 1 + 0.5 · 2 − 0
    2.0
    >>> Q[0]
    array([0. , 0.2])
    """
    owner = "q_update"
    Q = _table(Q, "Q", owner)
    s, a, s_next, done, (reward, discount, alpha) = _common(Q, s, a, reward, discount, s_next, done, alpha, owner)
    return float(q_update_kernel(Q, s, a, reward, discount, s_next, done, alpha))


def qlambda_update(Q: np.ndarray, E: np.ndarray, s: int, a: int, reward: float, discount: float, s_next: int,
                   done: bool, alpha: float, lam: float, replacing: bool) -> float:
    """Watkins Q(λ) update in place (checked, then a numba kernel).

    δ is computed before any change; the trace of ``(s, a)`` is set (replacing: the
    other actions of ``s`` are cleared) or incremented (accumulating); every entry
    moves by ``α δ e``; traces then decay by ``discount · λ`` (cleared if ``done``).

    Parameters
    ----------
    Q : numpy.ndarray, shape (n_states, n_actions)
        The Q-table, updated in place.
    E : numpy.ndarray, shape (n_states, n_actions)
        The eligibility traces, updated in place.
    s, a : int
        Row and column of the decision.
    reward : float
        The reward summed over the decision, discounted within it.
    discount : float
        ``γ^τ`` for a decision of ``τ`` primitive steps.
    s_next : int
        Row of the next choice point (ignored if ``done``).
    done : bool
        ``s_next`` is terminal (no bootstrap).
    alpha : float
        Step size α.
    lam : float
        Trace decay λ.
    replacing : bool
        Replacing traces (True: the decision clears the traces of the state's other
        actions and sets its own to 1, as Singh & Sutton (1996) propose for control) or
        accumulating ones (its own trace grows by 1).

    Returns
    -------
    float
        The TD error δ, as for :func:`q_update`.

    Raises
    ------
    ParameterTypeError
        If ``Q`` is not a float64 NumPy array, or a number is not a real number (booleans included).
    ValidationError
        If ``Q`` is not a writable C-contiguous 2-D table, ``s``, ``a`` or ``s_next``
        is outside it, a number (or an entry of ``Q`` the update reads) is not finite,
        ``E`` shares memory with ``Q`` or holds a negative or non-finite trace, or
        ``alpha`` is outside ``(0, 1]`` or
        ``discount`` (and ``lam``) outside ``[0, 1]``.

    See Also
    --------
    WatkinsQLambda : the learner built on it.
    """
    owner = "qlambda_update"
    Q = _table(Q, "Q", owner)
    E = _traces_table(E, Q, owner)
    s, a, s_next, done, (reward, discount, alpha) = _common(Q, s, a, reward, discount, s_next, done, alpha, owner)
    lam = _number(lam, "lam", owner)
    if not 0.0 <= lam <= 1.0:
        raise ValidationError(f"The 'lam' parameter of {owner} must be in [0, 1]; got {lam!r}.")
    replacing = V.flag(replacing, "replacing", owner)
    return float(qlambda_update_kernel(Q, E, s, a, reward, discount, s_next, done, alpha, lam, replacing))


def sarsa_lambda_update(Q: np.ndarray, E: np.ndarray, s: int, a: int, reward: float, discount: float, s_next: int,
                        a_next: int, done: bool, alpha: float, lam: float, replacing: bool) -> float:
    """Sarsa(λ) update in place (checked, then a numba kernel).

    As :func:`qlambda_update`, but the target bootstraps on ``Q[s_next, a_next]`` — the
    action taken at the next choice point — instead of the row's maximum.

    Parameters
    ----------
    Q : numpy.ndarray, shape (n_states, n_actions)
        The Q-table, updated in place.
    E : numpy.ndarray, shape (n_states, n_actions)
        The eligibility traces, updated in place.
    s, a : int
        Row and column of the decision.
    reward : float
        The reward summed over the decision, discounted within it.
    discount : float
        ``γ^τ`` for a decision of ``τ`` primitive steps.
    s_next, a_next : int
        Row and column of the next decision (not used if ``done``, but still a row and a
        column of ``Q``).
    done : bool
        ``s_next`` is terminal (no bootstrap).
    alpha : float
        Step size α.
    lam : float
        Trace decay λ.
    replacing : bool
        Replacing traces (True: the decision clears the traces of the state's other
        actions and sets its own to 1, as Singh & Sutton (1996) propose for control) or
        accumulating ones (its own trace grows by 1).

    Returns
    -------
    float
        The TD error ``δ = reward + discount · Q[s_next, a_next] − Q[s, a]`` (no bootstrap
        if ``done``).

    Raises
    ------
    ParameterTypeError
        If ``Q`` is not a float64 NumPy array, or a number is not a real number (booleans included).
    ValidationError
        As :func:`qlambda_update`, and if ``a_next`` is not a column of ``Q``.

    See Also
    --------
    SarsaLambda : the learner built on it.

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter.rl import sarsa_lambda_update
    >>> Q, E = np.zeros((2, 2)), np.zeros((2, 2))
    >>> Q[1] = [3.0, 2.0]
    >>> sarsa_lambda_update(Q, E, 0, 1, 1.0, 0.5, 1, 1, False, 0.1, 0.9, True)   # δ = 1 + 0.5 · Q[1, 1]
    2.0
    """
    owner = "sarsa_lambda_update"
    Q = _table(Q, "Q", owner)
    E = _traces_table(E, Q, owner)
    s, a, s_next, done, (reward, discount, alpha) = _common(Q, s, a, reward, discount, s_next, done, alpha, owner)
    a_next = V.integer(a_next, "a_next", owner, minimum=0, maximum=Q.shape[1] - 1)
    lam = _number(lam, "lam", owner)
    if not 0.0 <= lam <= 1.0:
        raise ValidationError(f"The 'lam' parameter of {owner} must be in [0, 1]; got {lam!r}.")
    replacing = V.flag(replacing, "replacing", owner)
    return float(sarsa_lambda_update_kernel(Q, E, s, a, reward, discount, s_next, a_next, done, alpha, lam,
                                            replacing))


# ----------------------------------------------------------------------------- labels
class _Labels:
    """Hashable labels <-> contiguous indices: ``range(n)``, a fixed list, or a growing list."""

    def __init__(self, spec, what: str, owner: str, growable: bool):
        self.what = what
        self.owner = owner
        self.identity = 0
        self.labels: list = []
        self.index: dict = {}
        self.growing = False
        if spec is None:
            if not growable:
                raise ParameterTypeError(f"The {what!r} parameter of {owner} must be a count or a sequence of labels; "
                                         "got None.")
            self.growing = True
        elif isinstance(spec, (numbers.Integral, np.integer)) and not isinstance(spec, (bool, np.bool_)):
            self.identity = V.integer(int(spec), what, owner, minimum=1)
        elif isinstance(spec, (str, bytes)) or not hasattr(spec, "__iter__"):
            raise ParameterTypeError(f"The {what!r} parameter of {owner} must be a count, a sequence of hashable "
                                     f"labels{' or None' if growable else ''}; got {spec!r}.")
        else:
            for lab in spec:
                lab = _plain(lab)
                try:
                    if lab in self.index:
                        raise ValidationError(f"The {what!r} parameter of {owner} has a duplicate label {lab!r}.")
                except TypeError:
                    raise ParameterTypeError(f"The {what!r} parameter of {owner} must hold hashable labels; "
                                             f"got {lab!r} ({type(lab).__name__}).") from None
                self.index[lab] = len(self.labels)
                self.labels.append(lab)
            if not self.labels:
                raise ValidationError(f"The {what!r} parameter of {owner} must not be empty.")

    def __len__(self):
        return self.identity if self.identity else len(self.labels)

    def tuple(self) -> tuple:
        return tuple(range(self.identity)) if self.identity else tuple(self.labels)

    def find(self, lab, add: bool = False, param: str | None = None, where: str | None = None) -> int:
        """Index of ``lab``; ``param`` / ``where`` name the argument and method in the error."""
        if type(lab) is np.ndarray:
            lab = _plain(lab)
        if self.identity:
            if isinstance(lab, (int, np.integer)) and not isinstance(lab, (bool, np.bool_)) and 0 <= lab < self.identity:
                return int(lab)
            raise ValidationError(self._unknown(lab, param, where, f"0..{self.identity - 1}"))
        try:
            return self.index[lab]
        except KeyError:
            pass
        except TypeError:
            raise ParameterTypeError(f"{self.owner}: {self.what[:-1]} labels must be hashable; got {lab!r} "
                                     f"({type(lab).__name__}).") from None
        if add and self.growing:
            lab = _plain(lab)
            self.index[lab] = len(self.labels)
            self.labels.append(lab)
            return len(self.labels) - 1
        raise ValidationError(self._unknown(lab, param, where, ""))

    def _unknown(self, lab, param, where, labels) -> str:
        if param is None:
            return f"Unknown {self.what[:-1]} {lab!r} in {self.owner}" + (f": labels are {labels}." if labels else ".")
        return (f"The {param!r} parameter of {where or self.owner} must be a known {self.what[:-1]}"
                + (f" (labels {labels})" if labels else "") + f"; got {lab!r}.")


def _plain(lab):
    """NumPy scalars -> Python scalars, so labels compare, hash and serialise as users expect.

    A 1-D integer array (e.g. a ``MultiDiscrete`` state ``[observation, context id]``) is
    keyed by its tuple of integers: the learner sees the state's identity, not its container.
    """
    if isinstance(lab, np.generic):
        return lab.item()
    if isinstance(lab, np.ndarray) and lab.ndim == 1 and lab.dtype.kind in "iub":
        return tuple(lab.tolist())
    return lab


# ----------------------------------------------------------------------------- learners
def _hyper(name: str, doc: str, *, allow_zero: bool) -> property:
    """A learner hyper-parameter stored as ``_<name>``, checked to lie in the unit interval on every set."""
    attr = "_" + name

    def fget(self) -> float:
        return getattr(self, attr)

    def fset(self, v) -> None:
        setattr(self, attr, V.unit_interval(v, name, self._owner, allow_zero=allow_zero))

    return property(fget, fset, doc=doc)


class _TabularQ:
    _owner = "QLearning"
    _traces = False
    _cuts_on_exploration = True     # Watkins: an exploratory action cuts the traces (a no-op without traces)
    # set through the validating properties below (and by WatkinsQLambda for the last two)
    _alpha: float
    _gamma: float
    _epsilon: float
    _lam: float
    _trace_kind: str
    _E: np.ndarray | None

    def __init__(self, states: int | Sequence[Hashable] | None, actions: int | Sequence[Hashable], *,
                 alpha: float = 0.1, gamma: float = 0.95, epsilon: float = 0.1,
                 initial_q: float = 0.0, seed: np.random.Generator | int | None = None) -> None:
        owner = self._owner
        self._states = _Labels(states, "states", owner, growable=True)
        self._actions = _Labels(actions, "actions", owner, growable=False)
        self.alpha = alpha
        self.gamma = gamma
        self.epsilon = epsilon
        self.initial_q = float(V.float_array(initial_q, "initial_q", owner, ndim=0))
        self.rng = V.rng_from(seed, "seed", owner)
        cap = max(len(self._states), 16)
        self._Q = np.full((cap, len(self._actions)), self.initial_q)
        self._E = np.zeros_like(self._Q) if self._traces else None
        self.n_updates = 0

    # ------------------------------------------------------------------ hyper-parameters
    alpha = _hyper("alpha", "Step size α in (0, 1].", allow_zero=False)
    gamma = _hyper("gamma", "Discount per primitive step γ in [0, 1].", allow_zero=True)
    epsilon = _hyper("epsilon", "Exploration probability ε in [0, 1].", allow_zero=True)

    # ------------------------------------------------------------------ tables
    @property
    def states(self) -> tuple:
        """State labels in row order (grows if the learner was built with ``states=None``)."""
        return self._states.tuple()

    @property
    def actions(self) -> tuple:
        """Action labels in column order."""
        return self._actions.tuple()

    @property
    def n_states(self) -> int:
        """Number of states (rows) so far."""
        return len(self._states)

    @property
    def q_table(self) -> np.ndarray:
        """A copy of the ``(n_states, n_actions)`` Q-table."""
        return self._Q[: self.n_states].copy()

    def set_q_table(self, q: ArrayLike) -> None:
        """Overwrite the Q-table (e.g. to warm-start).

        Parameters
        ----------
        q : array_like, shape (n_states, n_actions)
            The new values.

        Raises
        ------
        ValidationError
            If the shape is wrong or a value is not finite.
        """
        arr = V.float_array(q, "q", f"{self._owner}.set_q_table", shape=(self.n_states, len(self._actions)))
        self._Q[: self.n_states] = arr

    def _row(self, s, add: bool = True, param: str | None = None, where: str | None = None) -> int:
        i = self._states.find(s, add=add, param=param, where=where)
        if i >= self._Q.shape[0]:
            cap = max(2 * self._Q.shape[0], i + 1)
            Q = np.full((cap, self._Q.shape[1]), self.initial_q)
            Q[: self._Q.shape[0]] = self._Q
            self._Q = Q
            if self._E is not None:
                E = np.zeros_like(Q)
                E[: self._E.shape[0]] = self._E
                self._E = E
        return i

    def q_values(self, s: Hashable) -> np.ndarray:
        """Q-values of one state.

        Parameters
        ----------
        s : hashable
            The state label.

        Returns
        -------
        numpy.ndarray, shape (n_actions,)
            A copy of its row; an unseen state of a growing learner reads ``initial_q``.

        Raises
        ------
        ValidationError
            If ``s`` is unknown to a learner with a fixed state set.
        """
        if self._states.growing and not self._known(s):
            return np.full(len(self._actions), self.initial_q)
        return self._Q[self._row(s, add=False, param="s", where=f"{self._owner}.q_values")].copy()

    def value(self, s: Hashable) -> float:
        """The state's value ``max_a Q(s, a)``.

        Parameters
        ----------
        s : hashable
            The state label.

        Returns
        -------
        float
            The largest Q-value of ``s``.
        """
        return float(np.max(self.q_values(s)))

    def _known(self, s) -> bool:
        try:
            self._states.find(s)
            return True
        except ValidationError:
            return False

    # ------------------------------------------------------------------ acting
    def greedy_action(self, s: Hashable) -> Any:
        """The greedy action of a state (ties: the first action in label order).

        Parameters
        ----------
        s : hashable
            The state label.

        Returns
        -------
        hashable
            The action label ``argmax_a Q(s, a)``.
        """
        return self._actions.tuple()[int(np.argmax(self.q_values(s)))]

    def act(self, s: Hashable, *, greedy: bool = False) -> Any:
        """ε-greedy action for a state.

        A non-greedy action taken while exploring cuts the eligibility traces (Q(λ)).

        Parameters
        ----------
        s : hashable
            The state label (a growing learner adds it).
        greedy : bool, default False
            No exploration (ties still broken at random).

        Returns
        -------
        hashable
            The action label (an int for ``actions=n``).
        """
        i = self._row(s)
        if not isinstance(greedy, (bool, np.bool_)):
            greedy = V.flag(greedy, "greedy", f"{type(self).__name__}.act")
        a, exploratory = self._draw(i, greedy)
        if exploratory and self._cuts_on_exploration:
            self.cut_traces()
        return self._label(a)

    def _label(self, a: int) -> Any:
        return self._actions.tuple()[a] if not self._actions.identity else a

    def _draw(self, i: int, greedy: bool) -> tuple[int, bool]:
        """ε-greedy column of row ``i`` and whether it is exploratory (a non-greedy action)."""
        row = self._Q[i]
        n = row.shape[0]
        best = np.flatnonzero(row == row.max())
        if not greedy and self.rng.random() < self._epsilon:
            a = int(self.rng.integers(n))
            return a, bool(row[a] < row[best[0]])
        return int(best[0] if best.size == 1 else best[self.rng.integers(best.size)]), False

    def cut_traces(self) -> None:
        """Clear the eligibility traces (no-op for one-step Q-learning)."""
        if self._E is not None:
            self._E[:] = 0.0

    def end_episode(self) -> None:
        """Call at the end of every episode (clears traces; needed after a truncation)."""
        self.cut_traces()

    # ------------------------------------------------------------------ learning
    def _check_update(self, s, a, reward, tau, s_next, done):
        owner = f"{self._owner}.update"
        r = V.float_array(reward, "reward", owner, ndim=0)
        if isinstance(tau, (bool, np.bool_)) or not isinstance(tau, (numbers.Real, np.number)) or \
                not (tau >= 1 or math.isclose(tau, 1.0)) or not math.isfinite(tau):
            raise ValidationError(f"The 'tau' parameter of {owner} must be a number of primitive steps >= 1; "
                                  f"got {tau!r}.")
        if not isinstance(done, (bool, np.bool_)):
            raise ParameterTypeError(f"The 'done' parameter of {owner} must be a bool; got {done!r}.")
        if s_next is None and not done:
            raise ValidationError(f"The 's_next' parameter of {owner} may be None only when done=True.")
        i = self._row(s, param="s", where=owner)
        j = self._actions.find(_plain(a), param="a", where=owner)
        k = i if s_next is None else self._row(s_next, param="s_next", where=owner)
        return i, j, float(r), float(self._gamma ** float(tau)), k, bool(done)

    def update(self, s: Hashable, a: Hashable, reward: float, tau: float = 1, s_next: Hashable | None = None,
               done: bool = False) -> float:
        """Learn from one decision; returns the TD error δ.

        Parameters
        ----------
        s : hashable
            The state of the decision.
        a : hashable
            The action (or controller) chosen in it.
        reward : float
            The reward accumulated over the decision, already discounted within it:
            ``r_1 + γ r_2 + … + γ^(τ-1) r_τ``.
        tau : float, default 1
            How many primitive steps the decision lasted (``>= 1``); the bootstrap is
            discounted by ``γ^τ``.
        s_next : hashable, optional
            The state at the next choice point (ignored and may be None if ``done``).
        done : bool, default False
            True only if ``s_next`` is terminal (no bootstrap).  For a time-limit
            truncation pass ``done=False`` and then call :meth:`end_episode`.

        Returns
        -------
        float
            The TD error ``δ = R + γ^τ max_a' Q(s', a') − Q(s, a)``.

        Raises
        ------
        ValidationError
            If ``tau < 1``, ``s_next`` is None while not ``done``, or a label is unknown.
        ParameterTypeError
            If ``done`` is not a bool.
        """
        i, j, r, disc, k, d = self._check_update(s, a, reward, tau, s_next, done)
        self.n_updates += 1
        return float(self._kernel_update(i, j, r, disc, k, d))

    def _kernel_update(self, i, j, r, disc, k, d):
        n = self.n_states
        return q_update_kernel(self._Q[:n], i, j, r, disc, k, d, self._alpha)

    # ------------------------------------------------------------------ freezing
    def freeze(self, default: Hashable | None = None) -> GreedyPolicy:
        """A frozen greedy policy (obs -> action) with a copy of the current Q-table.

        Parameters
        ----------
        default : hashable, optional
            The action for states absent from the table (default: refuse them).

        Returns
        -------
        GreedyPolicy
            The policy; its ``meta`` records the learner and its hyper-parameters.
        """
        meta = {"learner": type(self).__name__, "alpha": self._alpha, "gamma": self._gamma,
                "epsilon": self._epsilon, "n_updates": self.n_updates}
        if self._traces:
            meta.update(lam=self._lam, traces=self._trace_kind)
        return GreedyPolicy(self.q_table, self.states, self.actions, default=default, meta=meta)

    def __repr__(self):
        return (f"{type(self).__name__}(n_states={self.n_states}{'+' if self._states.growing else ''}, "
                f"n_actions={len(self._actions)}, alpha={self._alpha}, gamma={self._gamma}, epsilon={self._epsilon})")


class QLearning(_TabularQ):
    r"""Tabular one-step Q-learning (Watkins 1989) in SMDP form.

    Parameters
    ----------
    states : int, sequence of hashables, or None
        ``n`` for labels ``0 … n-1``; a sequence of labels; or ``None`` to grow the
        table as new states are seen (unseen states start at ``initial_q``).
    actions : int or sequence of hashables
        ``n`` for actions ``0 … n-1``, or a sequence of labels (e.g. controllers).
    alpha, gamma, epsilon : float
        Step size, discount per primitive step, exploration probability (all may be
        changed between episodes, e.g. for a schedule); defaults 0.1, 0.95, 0.1.
    initial_q : float, default 0.0
        The initial value of every entry.
    seed : None, int or numpy.random.Generator
        Source of the exploration's randomness.

    Attributes
    ----------
    rng : numpy.random.Generator
        The learner's generator.
    n_updates : int
        Number of updates so far.

    Raises
    ------
    ValidationError
        If a hyper-parameter is out of range or the labels repeat.

    See Also
    --------
    WatkinsQLambda : with eligibility traces.
    run_options : runs a learner over options in a gymnasium environment.

    Notes
    -----
    A decision that took action :math:`a` in state :math:`s` and lasted :math:`τ`
    primitive steps with discounted reward :math:`R = \sum_{i=1}^{τ} γ^{i-1} r_i`
    (the SMDP form, Bradtke & Duff 1995) updates

    .. math:: δ = R + γ^τ \max_{a'} Q(s', a') - Q(s, a), \qquad Q(s, a) \leftarrow Q(s, a) + α δ,

    with the max term 0 when :math:`s'` is terminal.

    Examples
    --------
    >>> from ctxfilter.rl import QLearning
    >>> q = QLearning(states=2, actions=["left", "right"], alpha=0.5, gamma=0.9, seed=0)
    >>> q.update(0, "right", reward=1.0, s_next=1)       # δ = 1 + 0.9 · 0 − 0
    1.0
    >>> q.q_values(0), q.greedy_action(0)
    (array([0. , 0.5]), 'right')
    """

    _owner = "QLearning"


class _TracedQ(_TabularQ):
    """What the two learners with eligibility traces share: ``lam``, ``traces`` and their checks."""

    _traces = True
    _E: np.ndarray

    def __init__(self, states: int | Sequence[Hashable] | None, actions: int | Sequence[Hashable], *, lam: float = 0.9,
                 traces: str = "replacing", **kwargs: Any) -> None:
        self._lam, self._trace_kind = _trace_settings(lam, traces, self._owner)
        super().__init__(states, actions, **kwargs)

    @property
    def lam(self) -> float:
        """The trace decay λ."""
        return self._lam

    @property
    def traces(self) -> np.ndarray:
        """A copy of the eligibility traces."""
        return self._E[: self.n_states].copy()

    def __repr__(self):
        return super().__repr__()[:-1] + f", lam={self._lam}, traces={self._trace_kind!r})"


class WatkinsQLambda(_TracedQ):
    r"""Watkins's Q(λ) with eligibility traces cut on exploratory actions, SMDP form.

    ``lam=0`` is one-step Q-learning.

    Parameters
    ----------
    states : int, sequence of hashables, or None
        As for :class:`QLearning`.
    actions : int or sequence of hashables
        As for :class:`QLearning`.
    lam : float, default 0.9
        λ in ``[0, 1]``; it weights decisions, not primitive steps.
    traces : {"replacing", "accumulating"}
        How the trace of the chosen pair is set: replacing (the state's other actions'
        traces cleared, its own set to 1; Singh & Sutton 1996) or accumulating (+1).
    **kwargs
        ``alpha``, ``gamma``, ``epsilon``, ``initial_q``, ``seed`` as for
        :class:`QLearning`.

    Raises
    ------
    ValidationError
        If ``lam`` is outside ``[0, 1]`` or ``traces`` unknown.

    See Also
    --------
    QLearning : the one-step learner.
    qlambda_update : the kernel.

    Notes
    -----
    With :math:`δ` as for :class:`QLearning`, each decision sets the trace of
    :math:`(s, a)` — :math:`e(s, \cdot) = 0,\ e(s, a) = 1` (replacing) or
    :math:`e(s, a) \mathrel{+}= 1` (accumulating) — then

    .. math:: Q \leftarrow Q + α δ\, e, \qquad e \leftarrow γ^τ λ\, e,

    and :math:`e = 0` at a terminal state, at :meth:`end_episode` and whenever
    :meth:`act` takes an exploratory (non-greedy) action (Watkins 1989).

    Examples
    --------
    >>> from ctxfilter.rl import WatkinsQLambda
    >>> q = WatkinsQLambda(states=3, actions=2, lam=0.5, alpha=1.0, gamma=1.0, seed=0)
    >>> q.update(0, 1, reward=0.0, s_next=1)
    0.0
    >>> q.update(1, 0, reward=1.0, s_next=2, done=True)   # the trace carries δ back to (0, 1)
    1.0
    >>> q.q_table
    array([[0. , 0.5],
           [1. , 0. ],
           [0. , 0. ]])
    """

    _owner = "WatkinsQLambda"

    def _kernel_update(self, i, j, r, disc, k, d):
        n = self.n_states
        return qlambda_update_kernel(self._Q[:n], self._E[:n], i, j, r, disc, k, d, self._alpha, self._lam,
                              self._trace_kind == "replacing")


class SarsaLambda(_TracedQ):
    r"""Sarsa(λ): on-policy eligibility traces, not cut on exploratory actions, SMDP form.

    ``lam=0`` is one-step Sarsa.  With ``lam=1`` and ``traces="accumulating"`` the
    updates of an episode add up to the every-visit Monte-Carlo error of each decision
    (while ``Q`` changes little within the episode); with replacing traces (the default)
    a decision clears the traces of its state's other actions, so ``lam=1`` is
    Monte-Carlo-like only in episodes that never come back to a state to take another
    action there (review 16 #1: with ``alpha=1`` one state revisited this way ends at 51
    where the return was 11).  Tabular
    one-step Q-learning bootstraps on ``max_a' Q(s', a')``, which is biased when the
    states alias hidden causes (Singh, Jaakkola & Jordan 1994); Sarsa(λ) with traces is
    the learner Loch & Singh (1998) found to work in such partially observable problems.

    Parameters
    ----------
    states : int, sequence of hashables, or None
        As for :class:`QLearning`.
    actions : int or sequence of hashables
        As for :class:`QLearning`.
    lam : float, default 0.9
        λ in ``[0, 1]``; it weights decisions, not primitive steps.
    traces : {"replacing", "accumulating"}
        How the trace of the chosen pair is set: replacing (the state's other actions'
        traces cleared, its own set to 1; Singh & Sutton 1996) or accumulating (+1).
    **kwargs
        ``alpha``, ``gamma``, ``epsilon``, ``initial_q``, ``seed`` as for
        :class:`QLearning`.

    Raises
    ------
    ValidationError
        If ``lam`` is outside ``[0, 1]`` or ``traces`` unknown.

    See Also
    --------
    WatkinsQLambda : off-policy traces, cut on exploratory actions.
    sarsa_lambda_update : the kernel.

    Notes
    -----
    :meth:`update` ``(s, a, R, τ, s', done)`` needs the action ``a'`` taken in ``s'``.
    Call order: ``update`` first, then ``act(s')`` — ``update`` draws ``a'`` ε-greedily
    (the draw :meth:`act` would make) and keeps it, and the next ``act(s')`` returns it,
    so the run is an ordinary ε-greedy run and the update on-policy
    (:func:`~ctxfilter.rl.run_options` calls them so).  A caller that picks ``a'`` first
    (``act(s')``, then ``update``) passes it as ``update(..., a_next=a')``: the update
    bootstraps on it and keeps nothing.  ``act(s)`` for another state, ``act(..., greedy=True)`` and
    :meth:`end_episode` discard the kept action — so a time-limit truncation (``done=False``,
    then :meth:`end_episode`) bootstraps on ``Q(s', a')`` for an ``a'`` that is drawn and
    never taken, one draw of the generator more than :class:`QLearning` makes there.  With
    :math:`δ = R + γ^τ Q(s', a') - Q(s, a)` (no bootstrap at a terminal state), each
    decision sets the trace of :math:`(s, a)` — :math:`e(s, \cdot) = 0,\ e(s, a) = 1`
    (replacing) or :math:`e(s, a) \mathrel{+}= 1` (accumulating) — then

    .. math:: Q \leftarrow Q + α δ\, e, \qquad e \leftarrow γ^τ λ\, e,

    and :math:`e = 0` at a terminal state and at :meth:`end_episode`.  Exploratory actions
    do not cut the traces (on-policy); with replacing traces a decision in a state clears
    the traces of that state's other actions, whichever action it takes (in the grasp
    composite 11 % of the updates under ``choice="tick"`` cleared a live trace, 1 % under
    ``"context"``: review 16 #1).

    Examples
    --------
    >>> from ctxfilter.rl import SarsaLambda
    >>> q = SarsaLambda(states=3, actions=2, lam=0.5, alpha=1.0, gamma=1.0, epsilon=0.0, seed=0)
    >>> q.set_q_table([[0.0, 0.0], [1.0, 0.0], [0.0, 4.0]])
    >>> q.update(0, 1, reward=0.0, s_next=1)      # a' = 0 at state 1 is drawn and kept: δ = 0 + Q[1, 0]
    1.0
    >>> q.act(1)
    0
    >>> q.update(1, 0, reward=1.0, s_next=2)      # a' = 1 at state 2: δ = 1 + Q[2, 1] − Q[1, 0]
    4.0
    >>> q.q_table                                  # the trace carries half of δ back to (0, 1)
    array([[0., 3.],
           [5., 0.],
           [0., 4.]])
    """

    _owner = "SarsaLambda"
    _cuts_on_exploration = False

    def __init__(self, states: int | Sequence[Hashable] | None, actions: int | Sequence[Hashable], *, lam: float = 0.9,
                 traces: str = "replacing", **kwargs: Any) -> None:
        self._next: tuple[int, int] | None = None      # (row of s', column of a') drawn by update
        self._given: int | None = None                 # column of update(a_next=...) during that update
        super().__init__(states, actions, lam=lam, traces=traces, **kwargs)

    def act(self, s: Hashable, *, greedy: bool = False) -> Any:
        """ε-greedy action for a state: the one :meth:`update` drew for it, if it was the last update's ``s'``.

        Parameters
        ----------
        s : hashable
            The state label (a growing learner adds it).
        greedy : bool, default False
            No exploration (ties still broken at random); discards a kept action.

        Returns
        -------
        hashable
            The action label (an int for ``actions=n``).
        """
        kept, self._next = self._next, None
        if kept is not None and (greedy is False or greedy is np.False_) and self._row(s) == kept[0]:
            return self._label(kept[1])
        return super().act(s, greedy=greedy)

    def end_episode(self) -> None:
        """Call at the end of every episode (clears the traces and the kept next action)."""
        self._next = None
        super().end_episode()

    def update(self, s: Hashable, a: Hashable, reward: float, tau: float = 1, s_next: Hashable | None = None,
               done: bool = False, *, a_next: Hashable | None = None) -> float:
        """Learn from one decision; returns the TD error δ (see the Notes for the call order).

        Parameters
        ----------
        s, a, reward, tau, s_next, done
            As for :meth:`QLearning.update`.
        a_next : hashable, optional
            The action already chosen in ``s_next`` (``act(s_next)`` called before
            ``update``): the update bootstraps on it and keeps no action for the next
            :meth:`act`.  By default ``update`` draws it and the next ``act(s_next)``
            returns it.  Not used if ``done``.

        Returns
        -------
        float
            The TD error ``δ = R + γ^τ Q(s', a') − Q(s, a)`` (no bootstrap if ``done``).

        Raises
        ------
        ValidationError
            As :meth:`QLearning.update`, and if ``a_next`` is not one of the actions.
        """
        given = None
        if a_next is not None:
            given = self._actions.find(_plain(a_next), param="a_next", where=f"{self._owner}.update")
        self._given = given
        try:
            return super().update(s, a, reward, tau, s_next, done)
        finally:
            self._given = None

    def _kernel_update(self, i, j, r, disc, k, d):
        n = self.n_states
        if d:
            a_next = 0
            self._next = None
        elif self._given is not None:
            a_next = self._given
            self._next = None
        else:
            a_next, _ = self._draw(k, False)
            self._next = (k, a_next)
        return sarsa_lambda_update_kernel(self._Q[:n], self._E[:n], i, j, r, disc, k, a_next, d, self._alpha,
                                          self._lam, self._trace_kind == "replacing")


def _trace_settings(lam, traces, owner) -> tuple[float, str]:
    lam = V.positive_float(lam, "lam", owner, allow_zero=True)
    if lam > 1:
        raise ValidationError(f"The 'lam' parameter of {owner} must be in [0, 1]; got {lam!r}.")
    if traces not in ("replacing", "accumulating"):
        raise ValidationError(f"The 'traces' parameter of {owner} must be 'replacing' or 'accumulating'; "
                              f"got {traces!r}.")
    return lam, traces


# ----------------------------------------------------------------------------- frozen policy
def _encode_label(x):
    x = _plain(x)
    if x is None or isinstance(x, (bool, str)):
        return x
    if isinstance(x, int):
        return x
    if isinstance(x, float):
        if not math.isfinite(x):
            raise ParameterTypeError(f"GreedyPolicy.save: the label {x!r} is not a finite number.")
        return x
    if isinstance(x, tuple):
        return {"tuple": [_encode_label(v) for v in x]}
    if isinstance(x, frozenset):
        items = [_encode_label(v) for v in x]
        return {"frozenset": sorted(items, key=lambda v: json.dumps(v, sort_keys=True))}
    raise ParameterTypeError(f"GreedyPolicy.save can store labels that are None, bool, int, float, str, or "
                             f"tuples / frozensets of those; got {x!r} ({type(x).__name__}).")


def _decode_label(x):
    if isinstance(x, dict):
        if set(x) == {"tuple"}:
            return tuple(_decode_label(v) for v in x["tuple"])
        if set(x) == {"frozenset"}:
            return frozenset(_decode_label(v) for v in x["frozenset"])
        raise ValueError(f"unknown label encoding {x!r}")
    if isinstance(x, list):
        raise ValueError("a bare list is not a label")
    return x


class GreedyPolicy:
    """A frozen greedy policy: ``policy(obs) -> action``, ``argmax_a Q(obs, a)``.

    Ties go to the first action in label order, so the policy is deterministic.  States
    absent from the table map to ``default`` (an action label), or raise
    :class:`~ctxfilter.ValidationError` if ``default`` is None.

    Parameters
    ----------
    q_table : array_like, shape (n_states, n_actions)
        The frozen values.
    states, actions : int or sequence of hashable
        Labels of the rows and columns (or counts).
    default : hashable, optional
        The action for unknown states (default: refuse them).
    meta : dict, optional
        JSON-serialisable notes kept with the policy (e.g. how it was trained).

    Raises
    ------
    ValidationError
        If ``q_table`` is of the wrong shape or ``default`` is not an action.
    ParameterTypeError
        If ``meta`` is not JSON-serialisable.

    Examples
    --------
    >>> from ctxfilter.rl import GreedyPolicy
    >>> pol = GreedyPolicy([[0.0, 1.0], [2.0, 0.0]], states=["a", "b"], actions=["x", "y"], default="x")
    >>> pol("a"), pol("b"), pol("unseen")
    ('y', 'x', 'x')
    """

    def __init__(self, q_table: ArrayLike, states: int | Sequence[Hashable], actions: int | Sequence[Hashable], *,
                 default: Hashable | None = None, meta: dict | None = None) -> None:
        owner = "GreedyPolicy"
        self._states = _Labels(states, "states", owner, growable=False)
        self._actions = _Labels(actions, "actions", owner, growable=False)
        self._q = V.float_array(q_table, "q_table", owner, shape=(len(self._states), len(self._actions)))
        self._greedy = np.argmax(self._q, axis=1).astype(np.int64)
        self._greedy.setflags(write=False)
        acts = self._actions.tuple()
        self._greedy_labels = [acts[k] for k in self._greedy]
        if default is not None:
            self._actions.find(_plain(default))
        self.default = _plain(default)
        self.meta = dict(meta or {})
        try:
            json.dumps(self.meta)
        except (TypeError, ValueError) as exc:
            raise ParameterTypeError(f"The 'meta' parameter of {owner} must be JSON-serialisable; {exc}.") from None

    @property
    def q_table(self) -> np.ndarray:
        """The frozen Q-table (read-only)."""
        return self._q

    @property
    def states(self) -> tuple:
        """State labels in row order."""
        return self._states.tuple()

    @property
    def actions(self) -> tuple:
        """Action labels in column order."""
        return self._actions.tuple()

    def __call__(self, obs):
        try:
            return self._greedy_labels[self._states.find(_plain(obs))]
        except ValidationError:
            if self.default is None:
                raise ValidationError(f"GreedyPolicy: unknown state {obs!r} (give 'default' to act there).") from None
            return self.default

    def action_table(self, n_states: int) -> np.ndarray:
        """Greedy action *indices* for integer states ``0 … n_states-1`` (for jitted rollouts).

        Parameters
        ----------
        n_states : int
            Number of integer states (``>= 1``).

        Returns
        -------
        numpy.ndarray of int64, shape (n_states,)
            The column index of the greedy action of each state (of ``default`` for
            states absent from the policy).

        Raises
        ------
        ValidationError
            If a state is absent and there is no ``default``.
        """
        n = V.integer(n_states, "n_states", "GreedyPolicy.action_table", minimum=1)
        out = np.empty(n, np.int64)
        d = None if self.default is None else self._actions.find(self.default)
        for s in range(n):
            try:
                out[s] = self._greedy[self._states.find(s)]
            except ValidationError:
                if d is None:
                    raise ValidationError(f"GreedyPolicy.action_table: state {s} is not in the policy and no "
                                          f"'default' action was given.") from None
                out[s] = d
        return out

    def __eq__(self, other):
        if not isinstance(other, GreedyPolicy):
            return NotImplemented
        return (self.states == other.states and self.actions == other.actions and self.default == other.default
                and np.array_equal(self._q, other._q))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self):
        return f"GreedyPolicy(n_states={len(self._states)}, actions={self.actions!r})"

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the policy to a file (``.npz``; atomic, no pickle).

        Arrays ``q`` and ``greedy``; labels and ``meta`` in JSON.

        Parameters
        ----------
        path : str or os.PathLike
            Destination.

        Raises
        ------
        ParameterTypeError
            If a label cannot be stored (only None, bool, int, float, str and tuples /
            frozensets of those can).
        """
        arrays = {"q": np.array(self._q, np.float64, order="C"), "greedy": np.array(self._greedy)}
        save_archive(path, POLICY_FORMAT_NAME, POLICY_FORMAT_VERSION, arrays, owner="GreedyPolicy.save",
                     states=[_encode_label(s) for s in self.states],
                     actions=[_encode_label(a) for a in self.actions],
                     default=None if self.default is None else {"action": _encode_label(self.default)},
                     meta=self.meta)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> GreedyPolicy:
        """Read a policy written by :meth:`save` (no pickle).

        Parameters
        ----------
        path : str or os.PathLike
            The file.

        Returns
        -------
        GreedyPolicy
            The policy, equal to the one saved.

        Raises
        ------
        FileFormatError
            If the file is damaged or edited.
        """
        arrays, meta = load_archive(path, POLICY_FORMAT_NAME, POLICY_FORMAT_VERSION, owner="GreedyPolicy.load")
        try:
            states = [_decode_label(s) for s in meta["states"]]
            actions = [_decode_label(a) for a in meta["actions"]]
            default = None if meta["default"] is None else _decode_label(meta["default"]["action"])
            pol = cls(arrays["q"], states, actions, default=default, meta=meta["meta"])
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"{os.fspath(path)}: the contents do not describe a valid greedy policy "
                                  f"({exc}).") from exc
        if not np.array_equal(pol._greedy, arrays["greedy"]):
            raise FileFormatError(f"{os.fspath(path)}: the stored greedy actions do not match the Q-table.")
        return pol
