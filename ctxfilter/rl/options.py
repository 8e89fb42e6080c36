"""The SMDP options loop: run episodes of an options environment with a tabular learner.

Every part of ctxfilter that learns or evaluates a composite policy — the foraging and
grasp reproductions, their diagnostics, the tutorials — runs its episodes through
:func:`run_options`, so "one decision", "its duration" and "its reward" mean the same
everywhere.  An *options environment* is any env whose ``step(action)`` runs one
decision (one controller until the next choice point) and reports ``info["duration"]``
(primitive steps, the SMDP τ) and, at the end of an episode, ``info["performance"]``;
:class:`~ctxfilter.rl.OptionsWrapper` is one.

Schedules: :func:`schedule_pair` validates a constant or linear ``(start, end)`` value;
:func:`apply_schedule` sets a learner's α and ε for one trial of a run.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .. import _validate as V
from ..errors import ValidationError

__all__ = ["run_options", "frozen_policy", "apply_schedule", "schedule_pair"]


def frozen_policy(learner: Any) -> Callable[[Any], Any]:
    """The learner's greedy policy, frozen.

    Deterministic ties (first controller), and a state never met while learning runs
    controller 0.  Evaluating it neither draws random numbers nor changes the learner.

    Parameters
    ----------
    learner : QLearning, WatkinsQLambda or SarsaLambda
        The learner (over controller indices as actions).

    Returns
    -------
    callable
        ``policy(state) -> controller`` (a :class:`GreedyPolicy`, or the constant 0
        for a learner that has seen no state).
    """
    if learner.n_states == 0:
        return lambda state: 0
    return learner.freeze(default=0)


def run_options(env: Any, learner: Any, seeds: Sequence[int] | np.ndarray, *, learn: bool, actions: list | None = None,
                durations: list | None = None, states: list | None = None) -> np.ndarray:
    """Episodes of an options environment with an SMDP learner; returns per-episode performance.

    Parameters
    ----------
    env : gymnasium.Env
        An options environment (e.g. :class:`~ctxfilter.rl.OptionsWrapper`): ``step``
        returns ``info["duration"]`` and, at the end, ``info["performance"]``.
    learner : QLearning, WatkinsQLambda or SarsaLambda
        ``learn=True``: ε-greedy actions and an SMDP update after every decision, then
        ``end_episode()``.  ``learn=False``: the frozen greedy policy
        (:func:`frozen_policy`; no exploration, no randomness, the learner unchanged).
    seeds : sequence of int
        One reset seed per episode.
    learn : bool
        Learn (ε-greedy, with updates) or evaluate the frozen greedy policy.
    actions : list, optional
        If given, receives each episode's list of chosen actions.
    durations : list, optional
        If given, receives each episode's list of decision durations (primitive steps).
    states : list, optional
        If given, receives each episode's list of the states at which the decisions were made.

    Returns
    -------
    numpy.ndarray, shape (n_episodes,)
        ``info["performance"]`` at the end of each episode (one per seed).

    Raises
    ------
    ParameterTypeError
        If ``learn`` is not a bool.

    Notes
    -----
    Each decision ``a`` in state ``s`` runs one option until the next choice point;
    ``step`` returns its reward ``R`` (discounted within the option), its duration
    ``τ = info["duration"]`` and the next state ``s'``, and a learning run calls
    ``learner.update(s, a, R, τ, s', terminated)`` — the SMDP update of
    :class:`QLearning` (:class:`SarsaLambda` draws the next action ``a'`` in that
    update, and the next ``act(s')`` returns it).
    """
    learn = V.flag(learn, "learn", "run_options")
    out = np.empty(len(seeds))
    choose = learner.act if learn else frozen_policy(learner)
    for i, s in enumerate(seeds):
        state, info = env.reset(seed=int(s))
        done = False
        if actions is not None:
            actions.append([])
        if durations is not None:
            durations.append([])
        if states is not None:
            states.append([])
        while not done:
            a = choose(state)
            if actions is not None:
                actions[-1].append(a)
            if states is not None:
                states[-1].append(state)
            nxt, R, term, trunc, info = env.step(a)
            done = term or trunc
            if durations is not None:
                durations[-1].append(int(info["duration"]))
            if learn:
                learner.update(state, a, R, info["duration"], nxt, term)
            state = nxt
        if learn:
            learner.end_episode()
        out[i] = info["performance"]
    return out


def apply_schedule(learner: Any, alpha: tuple[float, float], epsilon: tuple[float, float], trial: int,
                   n_trials: int) -> None:
    r"""Set α and ε for one learning trial: linear from each pair's first value to its second.

    Parameters
    ----------
    learner : QLearning, WatkinsQLambda or SarsaLambda
        Its ``alpha`` and ``epsilon`` are set.
    alpha, epsilon : tuple of float
        ``(start, end)`` pairs (from :func:`schedule_pair`).
    trial : int
        The trial, ``0 … n_trials - 1``.
    n_trials : int
        Number of learning trials.

    Notes
    -----
    With :math:`f = \text{trial} / \max(n - 1, 1)`, :math:`α = α_0 + (α_1 - α_0) f`
    and likewise for :math:`ε`.
    """
    frac = trial / max(n_trials - 1, 1)
    learner.alpha = alpha[0] + (alpha[1] - alpha[0]) * frac
    learner.epsilon = epsilon[0] + (epsilon[1] - epsilon[0]) * frac


def schedule_pair(value: float | tuple[float, float], name: str, owner: str, hi: float = 1.0,
                  allow_zero: bool = True) -> tuple[float, float]:
    """Validate a constant or a linear ``(start, end)`` schedule.

    Parameters
    ----------
    value : float or tuple of float
        A constant or a ``(start, end)`` pair.
    name : str
        The parameter's name, for the error message.
    owner : str
        The caller's name, for the error message.
    hi : float, default 1.0
        The largest allowed value.
    allow_zero : bool, default True
        Allow 0 (the range is ``[0, hi]``; else ``(0, hi]``).

    Returns
    -------
    tuple of float
        ``(start, end)``.

    Raises
    ------
    ValidationError
        If ``value`` is not a number or a pair, or a value is out of range.

    Examples
    --------
    >>> from ctxfilter.rl import schedule_pair
    >>> schedule_pair(0.1, "epsilon", "demo"), schedule_pair((0.5, 0.05), "alpha", "demo")
    ((0.1, 0.1), (0.5, 0.05))
    """
    pair = tuple(value) if isinstance(value, (tuple, list)) else (value, value)
    if len(pair) != 2:
        raise ValidationError(f"The {name!r} parameter of {owner} must be a number or a (start, end) pair; "
                              f"got {value!r}.")
    out = []
    for v in pair:
        v = V.positive_float(v, name, owner, allow_zero=allow_zero)
        if v > hi:
            raise ValidationError(f"The {name!r} parameter of {owner} must be in {'[0' if allow_zero else '(0'}, "
                                  f"{hi:g}]; got {value!r}.")
        out.append(v)
    return out[0], out[1]
