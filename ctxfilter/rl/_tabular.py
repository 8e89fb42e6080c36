"""Jitted tabular update kernels (SMDP form), shared by the Python learners and the jitted
foraging training loop."""

from __future__ import annotations

from .._jit import njit

__all__ = ["row_max", "q_update", "qlambda_update"]


# ----------------------------------------------------------------------------- kernels
@njit
def row_max(Q, s):
    m = Q[s, 0]
    for j in range(1, Q.shape[1]):
        if Q[s, j] > m:
            m = Q[s, j]
    return m


@njit
def q_update(Q, s, a, reward, discount, s_next, done, alpha):
    """One-step (SMDP) Q-learning update in place (a numba kernel).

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
    target = reward
    if not done:
        target += discount * row_max(Q, s_next)
    delta = target - Q[s, a]
    Q[s, a] += alpha * delta
    return delta


@njit
def qlambda_update(Q, E, s, a, reward, discount, s_next, done, alpha, lam, replacing):
    """Watkins Q(λ) update in place (a numba kernel).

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
        Replacing (True) or accumulating traces.

    Returns
    -------
    float
        The TD error δ, as for :func:`q_update`.

    See Also
    --------
    WatkinsQLambda : the learner built on it.
    """
    target = reward
    if not done:
        target += discount * row_max(Q, s_next)
    delta = target - Q[s, a]
    if replacing:
        for j in range(E.shape[1]):
            E[s, j] = 0.0
        E[s, a] = 1.0
    else:
        E[s, a] += 1.0
    decay = 0.0 if done else discount * lam
    step = alpha * delta
    for i in range(Q.shape[0]):
        for j in range(Q.shape[1]):
            e = E[i, j]
            if e != 0.0:
                Q[i, j] += step * e
                E[i, j] = e * decay
    return delta
