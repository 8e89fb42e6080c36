"""Jitted training of tabular learners on the foraging world's raw observations.

:func:`train_foraging` runs whole learning episodes inside one ``@njit`` loop on the
world's own core (:mod:`ctxfilter.envs.foraging`), with the update kernels of the
general learners (:mod:`ctxfilter.rl.learners`) and the same ε-greedy rule;
:func:`foraging_component_policies` trains the paper's component policies P1–P4.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from .. import _validate as V
from .._jit import njit
from .._progress import progress_bar
from ..envs.foraging import (F_EATEN, F_STATUS, F_T, F_TOTAL, N_ACTIONS, S_CLEARED, S_RUNNING, S_STARVED,
                             ForagingParams, empty_state, observe_kernel, reset_kernel, step_kernel, uniform01)
from ..errors import ValidationError
from ._tabular import q_update_kernel, qlambda_update_kernel, row_max
from .learners import GreedyPolicy, QLearning, WatkinsQLambda
from .options import schedule_pair

__all__ = ["train_foraging", "foraging_component_policies", "TrainingResult", "COMPONENT_SETTINGS"]


@njit
def eps_greedy(Q, s, epsilon, rng):
    """(action, exploratory) with the same rule as the Python learners, on the core's splitmix64."""
    n = Q.shape[1]
    m = row_max(Q, s)
    if uniform01(rng) < epsilon:
        a = min(int(uniform01(rng) * n), n - 1)
        return a, Q[s, a] < m
    ties = 0
    for j in range(n):
        if Q[s, j] == m:
            ties += 1
    k = 0 if ties == 1 else min(int(uniform01(rng) * ties), ties - 1)
    for j in range(n):
        if Q[s, j] == m:
            if k == 0:
                return j, False
            k -= 1
    return n - 1, False


@njit
def _train_kernel(par, types, rng, frog, prey, Q, E, n_episodes, alpha, gamma, epsilon, lam, use_traces,
                  replacing, out_perf, out_len):
    """``n_episodes`` learning episodes on the foraging core (one decision per primitive step)."""
    for ep in range(n_episodes):
        reset_kernel(par, types, rng, frog, prey)
        if use_traces:
            E[:, :] = 0.0
        s = observe_kernel(par, types, frog, prey)
        a, expl = eps_greedy(Q, s, epsilon, rng)
        while True:
            r = step_kernel(par, types, rng, frog, prey, a)
            s2 = observe_kernel(par, types, frog, prey)
            status = frog[F_STATUS]
            done = status == S_STARVED or status == S_CLEARED
            if use_traces:
                qlambda_update_kernel(Q, E, s, a, r, gamma, s2, done, alpha, lam, replacing)
            else:
                q_update_kernel(Q, s, a, r, gamma, s2, done, alpha)
            if status != S_RUNNING:
                break
            a2, expl = eps_greedy(Q, s2, epsilon, rng)
            if use_traces and expl:
                E[:, :] = 0.0
            s = s2
            a = a2
        out_perf[ep] = frog[F_EATEN] / frog[F_TOTAL]
        out_len[ep] = int(frog[F_T])


class TrainingResult(NamedTuple):
    """What :func:`train_foraging` returns.

    Parameters
    ----------
    learner : QLearning or WatkinsQLambda
        The trained learner: states ``0 … n_observations - 1``, actions ``0 … 4``.
    policy : GreedyPolicy
        Its frozen greedy policy.
    performance : numpy.ndarray, shape (n_episodes,)
        Performance (value eaten / value present) of each training episode, with
        exploration.
    length : numpy.ndarray of int64, shape (n_episodes,)
        Primitive steps of each training episode.
    world : str
        ``"static"`` or ``"dynamic"``.
    """

    learner: object
    policy: GreedyPolicy
    performance: np.ndarray
    length: np.ndarray
    world: str


def train_foraging(world: str | ForagingParams = "static", *, algorithm: str = "qlambda", n_episodes: int = 50000,
                   alpha: float | tuple[float, float] = (0.1, 0.01), epsilon: float | tuple[float, float] = (0.2, 0.0), gamma: float = 0.95,
                   lam: float = 0.9, traces: str = "replacing",
                   seed: int | np.random.SeedSequence | np.random.Generator | None = 0,
                   progress: bool | None = None) -> TrainingResult:
    """Train a tabular learner on the raw observations of the foraging world (jitted loop).

    One decision = one primitive step (τ = 1).  Exploration, Watkins trace cutting and
    the updates are exactly those of :class:`QLearning` / :class:`WatkinsQLambda`
    (same kernels); the world's and the agent's random draws come from the world core's
    splitmix64 generator, started from ``numpy.random.default_rng(seed)``.

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The world.
    algorithm : {"q", "qlambda"}
        One-step Q-learning or Watkins Q(λ).
    n_episodes : int, default 50000
        Training episodes.
    alpha, epsilon : float or (start, end)
        Constant, or decayed linearly over the episodes (piecewise constant in at least
        100 pieces).  The defaults decay both so that each run settles on one policy
        instead of chattering between greedy policies (docs/foraging.md).
    gamma : float, default 0.95
        Discount per step.
    lam : float, default 0.9
        λ (Q(λ) only).
    traces : {"replacing", "accumulating"}
        Trace kind (Q(λ) only).
    seed : None, int, SeedSequence or Generator
        Root of the run's randomness.
    progress : bool or None
        tqdm progress bar on stderr; ``None`` shows it only when stderr is a terminal.

    Returns
    -------
    TrainingResult
        The learner (left with the schedules' final α and ε), its frozen greedy policy,
        and per-episode performance and length of the training episodes.

    Raises
    ------
    ValidationError
        If ``algorithm`` is unknown or a schedule value is out of range.

    Examples
    --------
    >>> from ctxfilter.rl import train_foraging
    >>> res = train_foraging("static", algorithm="q", n_episodes=200, seed=0, progress=False)
    >>> res.performance.shape, res.world, res.policy.q_table.shape[1]
    ((200,), 'static', 5)
    """
    p = ForagingParams.for_world(world)
    owner = "train_foraging"
    if algorithm not in ("q", "qlambda"):
        raise ValidationError(f"The 'algorithm' parameter of {owner} must be 'q' or 'qlambda'; got {algorithm!r}.")
    n_episodes = V.integer(n_episodes, "n_episodes", owner, minimum=1)
    a0, a1 = schedule_pair(alpha, "alpha", owner, allow_zero=False)
    e0, e1 = schedule_pair(epsilon, "epsilon", owner)
    progress = V.flag(progress, "progress", owner, allow_none=True)
    rng = V.rng_from(seed, "seed", owner)
    kw: dict[str, Any] = dict(alpha=a0, gamma=gamma, epsilon=e0, seed=rng)
    learner = (QLearning(p.n_observations, N_ACTIONS, **kw) if algorithm == "q" else
               WatkinsQLambda(p.n_observations, N_ACTIONS, lam=lam, traces=traces, **kw))
    use_traces = algorithm == "qlambda"
    st = empty_state(p)
    st.rng[0] = np.uint64(rng.integers(0, 2 ** 63, dtype=np.int64))
    par, types = p.packed
    Q = learner.q_table                     # (n, 5) copy, written back when training ends
    E = np.zeros_like(Q) if use_traces else np.zeros((1, 1))
    perf = np.empty(n_episodes)
    length = np.empty(n_episodes, np.int64)
    chunk = max(1, -(-n_episodes // 100))
    bar = progress_bar(n_episodes, progress, f"{algorithm} on {p.world}", unit="ep")
    try:
        done = 0
        while done < n_episodes:
            m = min(chunk, n_episodes - done)
            f = (done + 0.5 * m) / n_episodes
            al = a0 + (a1 - a0) * f
            ep = e0 + (e1 - e0) * f
            _train_kernel(par, types, st.rng, st.frog, st.prey, Q, E, m, al, learner.gamma, ep,
                          lam if use_traces else 0.0, use_traces, traces == "replacing", perf[done:done + m],
                          length[done:done + m])
            done += m
            bar.update(m)
            if not bar.disable:
                bar.set_postfix(perf=f"{perf[max(0, done - 5 * chunk):done].mean():.3f}", eps=f"{ep:.3f}")
    finally:
        bar.close()
    learner.set_q_table(Q)
    learner.alpha = a1
    learner.epsilon = e1
    learner.n_updates += int(length.sum())
    learner.cut_traces()
    policy = learner.freeze()
    policy.meta.update(world=p.world, algorithm=algorithm, n_episodes=n_episodes, alpha=[a0, a1],
                       epsilon=[e0, e1])
    return TrainingResult(learner, policy, perf, length, p.world)


# Settings of the paper's component policies (docs/foraging.md gives the reasons).
COMPONENT_SETTINGS = {
    "P1": dict(world="static", algorithm="q"),
    "P2": dict(world="static", algorithm="qlambda"),
    "P3": dict(world="dynamic", algorithm="qlambda"),
    "P4": dict(world="dynamic", algorithm="qlambda"),
}


def foraging_component_policies(*, seed: int | np.random.SeedSequence = 0, n_episodes: int = 50000,
                                progress: bool | None = None, names: Sequence[str] | None = None,
                                preset: str | None = None, **settings: Any) -> dict[str, TrainingResult]:
    """Train the paper's component policies.

    P1 (Q-learning) and P2 (Q(λ)) in the static world, P3 and P4 (Q(λ), different seeds)
    in the dynamic world.  Each run gets its own child of
    ``numpy.random.SeedSequence(seed)`` (spawned in the order P1, P2, P3, P4, whichever
    are trained, so each gets the same policy as in the full set); no run is selected
    or discarded.

    Parameters
    ----------
    seed : int or numpy.random.SeedSequence, default 0
        Root seed.
    n_episodes : int, default 50000
        Training episodes per policy.
    progress : bool or None
        Progress bars (``None``: only when stderr is a terminal).
    names : sequence of str, optional
        A subset of ``("P1", "P2", "P3", "P4")`` to train (default: all).
    preset : {"calibrated", "v1"}, optional
        The worlds' preset (:meth:`~ctxfilter.envs.ForagingParams.for_world`; default
        ``"calibrated"``; ``"v1"`` is the first reconstruction, pond side 20).
    **settings
        ``alpha``, ``gamma``, ``epsilon``, ``lam``, ``traces`` for every
        :func:`train_foraging` call.

    Returns
    -------
    dict
        Name -> :class:`TrainingResult`, in the order P1 … P4.

    Raises
    ------
    ValidationError
        If ``names`` holds an unknown name, or ``preset`` is unknown.
    """
    if isinstance(seed, np.random.SeedSequence):
        ss = seed
    else:
        ss = np.random.SeedSequence(V.integer(seed, "seed", "foraging_component_policies", minimum=0))
    children = ss.spawn(len(COMPONENT_SETTINGS))
    if names is not None:
        unknown = [n for n in names if n not in COMPONENT_SETTINGS]
        if unknown:
            raise ValidationError(f"The 'names' parameter of foraging_component_policies must hold names of "
                                  f"{list(COMPONENT_SETTINGS)}; got {unknown}.")
    out = {}
    for child, (name, cfg) in zip(children, COMPONENT_SETTINGS.items()):
        if names is not None and name not in names:
            continue
        world = cfg["world"] if preset is None else ForagingParams.for_world(cfg["world"], preset)
        res = train_foraging(world, algorithm=cfg["algorithm"], n_episodes=n_episodes,
                             seed=np.random.default_rng(child), progress=progress, **settings)
        res.policy.meta.update(name=name)
        out[name] = res
    return out
