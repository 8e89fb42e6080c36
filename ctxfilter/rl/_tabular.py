"""Jitted tabular update kernels (SMDP form), shared by the Python learners and the jitted
foraging training loop."""

from __future__ import annotations

from .._jit import njit

__all__ = ["row_max", "q_update_kernel", "qlambda_update_kernel", "sarsa_lambda_update_kernel"]


# ----------------------------------------------------------------------------- kernels
@njit
def row_max(Q, s):
    m = Q[s, 0]
    for j in range(1, Q.shape[1]):
        if Q[s, j] > m:
            m = Q[s, j]
    return m


@njit
def q_update_kernel(Q, s, a, reward, discount, s_next, done, alpha):
    """The one-step (SMDP) Q-learning update in place; :func:`ctxfilter.rl.q_update` checks its input."""
    target = reward
    if not done:
        target += discount * row_max(Q, s_next)
    delta = target - Q[s, a]
    Q[s, a] += alpha * delta
    return delta


@njit
def _traced_step(Q, E, s, a, delta, discount, done, alpha, lam, replacing):
    """The trace half of both λ updates, given the TD error ``delta``: mark ``(s, a)`` (replacing: its state's
    other traces cleared, its own set to 1; accumulating: +1), ``Q += alpha delta E``, ``E *= discount lam``
    (0 at a terminal state).  Returns ``delta``."""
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


@njit
def qlambda_update_kernel(Q, E, s, a, reward, discount, s_next, done, alpha, lam, replacing):
    """The Watkins Q(λ) update in place; :func:`ctxfilter.rl.qlambda_update` checks its input."""
    target = reward
    if not done:
        target += discount * row_max(Q, s_next)
    return _traced_step(Q, E, s, a, target - Q[s, a], discount, done, alpha, lam, replacing)


@njit
def sarsa_lambda_update_kernel(Q, E, s, a, reward, discount, s_next, a_next, done, alpha, lam, replacing):
    """The Sarsa(λ) update in place; :func:`ctxfilter.rl.sarsa_lambda_update` checks its input.

    As :func:`qlambda_update_kernel` but the target bootstraps on ``Q[s_next, a_next]``, the
    action taken next (on-policy), not on the row's maximum."""
    target = reward
    if not done:
        target += discount * Q[s_next, a_next]
    return _traced_step(Q, E, s, a, target - Q[s, a], discount, done, alpha, lam, replacing)
