"""Diagnostics of the foraging reproduction: where could a composite policy gain?

The composite of the paper chooses, per context, which of two component controllers to
run.  Two things bound what it can win:

* **the components** — however well it knows the world, a selector can only switch
  between what the two controllers would do.  :func:`selector_ceiling` learns the same
  SMDP Q-learner as the composite, with a choice at every tick, on the observation
  *plus the hidden state the frog cannot see* (:func:`hidden_feature`: is a prey in
  range, is it ahead, to the left or to the right).  That is an upper reference for any
  context-based selector of these components: the context can at best recover this
  information.
* **the context** — how much it tells about that hidden state beyond the observation.
  :func:`context_information` follows one controller with its context filter over many
  trials and measures, on held-out trials, the cross-entropy of the hidden feature given
  the observation and given the observation and context: the difference is the
  information (bits per step) the context adds.

Both read the full world state from ``info["state"]``, for evaluation only — nothing
here feeds the world state to the composite itself.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from .. import _validate as V
from .._optional import require
from .._progress import progress_bar
from ..dwell import DwellEncoder, dwell_encode
from ..envs import ForagingEnv
from ..envs.foraging import F_H, F_X, F_Y, Q_ALIVE, Q_X, Q_Y, ForagingParams, ForagingState, episode_seeds
from ..bank import ModelBank
from ..errors import ValidationError
from ..filter import ContextFilter
from ..rl.adapters import ContextWrapper, OptionsWrapper
from ..rl.learners import QLearning
from ..rl.options import apply_schedule, run_options, schedule_pair

__all__ = ["HIDDEN_NAMES", "hidden_feature", "selector_ceiling", "context_information", "component_disagreement",
           "filter_statistics", "MIRROR_ACTIONS"]

#: Actions the mirror symmetry of the world exchanges (turn left <-> turn right): the
#: observation cannot tell left from right, so two policies that differ only by these
#: are mirror images of equal value.
MIRROR_ACTIONS = {0: 0, 1: 0, 2: 2, 3: 3, 4: 4}

HIDDEN_NAMES = ("no prey in range", "closest prey ahead", "closest prey to the left", "closest prey to the right")

gym: Any = require("gymnasium", "ctxfilter.experiments")



def hidden_feature(env: ForagingEnv, state: ForagingState | None = None) -> int:
    """What the frog's observation hides, as one of four values (see :data:`HIDDEN_NAMES`).

    0: no living prey within range (the observation reads "far, off-centre" either way);
    1: the closest prey in range is in the centre zone; 2 / 3: it is off-centre to the
    frog's left / right (the observation gives only ``|bearing|``).  ``env`` is a
    :class:`~ctxfilter.envs.ForagingEnv` (for its parameters); ``state`` a
    :class:`~ctxfilter.envs.foraging.ForagingState` (default: the env's current state).

    Parameters
    ----------
    env : ForagingEnv
        The environment (for its parameters).
    state : ForagingState, optional
        The state (default: the env's current state).

    Returns
    -------
    int
        0, 1, 2 or 3.
    """
    p = env.params
    st = env.state if state is None else state
    frog, prey = st.frog, st.prey
    L = p.arena
    best, best_d = -1, math.inf
    for i in range(prey.shape[0]):
        if prey[i, Q_ALIVE] == 0.0:
            continue
        dx = (prey[i, Q_X] - frog[F_X] + 0.5 * L) % L - 0.5 * L
        dy = (prey[i, Q_Y] - frog[F_Y] + 0.5 * L) % L - 0.5 * L
        d = math.hypot(dx, dy)
        if d <= p.perception and d < best_d:
            best, best_d, bdx, bdy = i, d, dx, dy
    if best < 0:
        return 0
    th = 2.0 * math.pi * frog[F_H] / p.n_headings
    c, s = math.cos(th), math.sin(th)
    ahead = bdx * c + bdy * s
    left = -bdx * s + bdy * c
    if math.atan2(abs(left), ahead) <= p.centre_half_angle:
        return 1
    return 2 if left > 0 else 3


def _check_world(world, owner):
    if not isinstance(world, ForagingParams) and world not in ("static", "dynamic"):
        raise ValidationError(f"The 'world' parameter of {owner} must be 'static', 'dynamic' or a ForagingParams; "
                              f"got {world!r}.")


def selector_ceiling(world: str | ForagingParams, controllers: Sequence[Callable], bank: ModelBank, *, n_learning: int = 3000,
                     test_seeds: Sequence[int] | np.ndarray, seed: int = 0, gamma: float = 0.95,
                     alpha: float | tuple[float, float] = (0.1, 0.01),
                     epsilon: float | tuple[float, float] = (0.2, 0.0), extra: str = "hidden",
                     progress: bool = False, dwell: int = 4) -> np.ndarray:
    """Per-test-trial performance of a selector of ``controllers`` that sees more than the observation.

    The same SMDP Q-learner and schedules as the composite of :func:`ctxfilter.experiments.foraging.reproduce_foraging`,
    a choice at every tick, state = (observation, extra) with ``extra="hidden"`` the
    :func:`hidden_feature` (an upper reference: no history-based state can know more)
    or ``extra="previous"`` the previous observation (one step of memory, no filter — a
    reference for what a little history buys), or ``extra="dwell"`` the dwell bucket
    ``min(d, dwell) − 1`` of the current observation (:mod:`ctxfilter.dwell`: how long
    it has held — what the dwell count buys without the models).  Evaluated greedily
    (unseen states run controller 0) on ``test_seeds``.  ``bank`` only has to be a bank
    of the controllers (the filter runs beside but is not read).

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The foraging world.
    controllers : sequence of callable
        The component controllers (obs -> action).
    bank : ModelBank
        A bank of the controllers (the filter runs beside, unread).
    n_learning : int, default 3000
        Learning trials.
    test_seeds : sequence of int
        Reset seeds of the test trials.
    seed : int, default 0
        Seed of the learning trials and the learner.
    gamma : float, default 0.95
        Discount per primitive step.
    alpha, epsilon : float or (start, end)
        The learner's schedules.
    extra : {"hidden", "previous", "dwell"}
        What the selector sees besides the observation.
    progress : bool, default False
        A progress bar.
    dwell : int, default 4
        Dwell buckets for ``extra="dwell"``.

    Returns
    -------
    numpy.ndarray, shape (n_test,)
        Performance of each test trial.
    """
    owner = "selector_ceiling"
    _check_world(world, owner)
    n_learning = V.integer(n_learning, "n_learning", owner, minimum=0)
    seed = V.integer(seed, "seed", owner, minimum=0)
    if extra not in ("hidden", "previous", "dwell"):
        raise ValidationError(f"The 'extra' parameter of {owner} must be 'hidden', 'previous' or 'dwell'; "
                              f"got {extra!r}.")
    dwell = V.integer(dwell, "dwell", owner, minimum=1)
    alpha = schedule_pair(alpha, "alpha", owner, allow_zero=False)
    epsilon = schedule_pair(epsilon, "epsilon", owner)
    bank_dwell = bank.n_symbols // ForagingEnv(world).observation_space.n
    env = _WithExtra(OptionsWrapper(ForagingEnv(world), controllers, bank, choice="tick", state="observation",
                                    gamma=gamma, max_contexts=1 << 20,
                                    dwell=bank_dwell if bank_dwell > 1 else None), extra, dwell)
    learner = QLearning(None, len(controllers), alpha=alpha[0], gamma=gamma, epsilon=epsilon[0], seed=seed)
    progress = V.flag(progress, "progress", owner, allow_none=True)
    bar = progress_bar(n_learning, progress, f"learning the {extra}-observation selector ({world})")
    try:
        for j, s in enumerate(episode_seeds(seed, n_learning)):
            apply_schedule(learner, alpha, epsilon, j, n_learning)
            run_options(env, learner, [s], learn=True)
            bar.update(1)
    finally:
        bar.close()
    return run_options(env, learner, test_seeds, learn=False)


class _WithExtra(gym.Wrapper):
    """An :class:`~ctxfilter.rl.OptionsWrapper` (state = observation) whose state becomes
    ``(observation, extra)``: the :func:`hidden_feature` of the world state, the previous
    observation (-1 at the start), or the dwell bucket of the observation."""

    def __init__(self, env, extra, dwell=4):

        super().__init__(env)
        self.extra = extra
        self._obs = None
        self._dwell = DwellEncoder(dwell)

    def _state(self, obs, info, prev):
        if self.extra == "hidden":
            return obs, hidden_feature(self.env.unwrapped, info["state"])
        if self.extra == "dwell":
            return obs, self._dwell.code % self._dwell.n_buckets
        return obs, prev

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        self._dwell.start(int(obs))
        return self._state(obs, info, -1), info

    def step(self, action):
        # the options env runs one primitive step per decision (choice every tick)
        prev = self._obs
        obs, R, term, trunc, info = self.env.step(action)
        self._obs = obs
        self._dwell.step(int(obs))
        return self._state(obs, info, prev), R, term, trunc, info


def _fit(pairs, n_h, backoff, weight):
    """``key -> p(h | key)``: counts smoothed towards ``backoff(key)`` (a distribution) with ``weight`` pseudo-counts."""
    counts = defaultdict(lambda: np.zeros(n_h))
    for k, h in pairs:
        counts[k][h] += 1.0

    def prob(key):
        c = counts.get(key)
        base = backoff(key)
        if c is None:
            return base
        return (c + weight * base) / (c.sum() + weight)
    return prob


def _cross_entropy(prob, test):
    """Mean of ``-log2 prob(key)[h]`` over the held-out ``(key, h)`` pairs."""
    return float(-np.mean([math.log2(prob(k)[h]) for k, h in test])) if test else float("nan")


def context_information(world: str | ForagingParams, controller: Callable, bank: ModelBank, policy: int,
                        seeds: Sequence[int] | np.ndarray, *,
                        holdout: float = 0.5,
                        dwell: int | None = None, dwell_cap: int = 8) -> dict:
    """How much the context tells about the hidden state beyond the observation, and how the filter behaves.

    Runs ``controller`` (the bank's policy ``policy``) on the trials of ``seeds`` with a
    :class:`~ctxfilter.ContextFilter` beside it (``on_empty="reset"``, as in the
    reproduction; ``dwell=B`` for a dwell-aware bank fitted with ``fit_bank(..., dwell=B)``),
    records at every step the observation ``o``, the context id ``c`` and
    :func:`hidden_feature` ``h``, and returns the held-out cross-entropies (bits per
    step) ``H(h)``, ``H(h | o)``, ``H(h | o, c)`` — fitted on the first trials, measured
    on the last ``holdout`` share — together with ``info_bits = H(h | o) - H(h | o, c)``,
    the number of steps and of distinct contexts.  For comparison, ``info_bits_previous_obs``
    and ``info_bits_last_three_obs`` are what one and two remembered observations add, and
    ``info_bits_dwell`` what the dwell count of the current observation (capped at
    ``dwell_cap``) adds, measured the same way (the controllers are deterministic, so the
    observations are the whole history).  Cross-entropy on held-out trials is
    used instead of plug-in entropies, which would credit every rare context with
    information it does not have; each estimate is smoothed towards the coarser one
    (context -> observation -> marginal, one pseudo-count), so a context met rarely in
    training costs little against the observation alone.

    How the filter behaves, over all trials: ``restarts_per_trial`` (mean number of steps
    on which the filter restarted because every model was ruled out),
    ``empty_context_share`` (steps whose context set is empty), and
    ``symbol_function_share`` — steps whose context set equals the *restart set* of the
    current filter symbol (the policy's models whose domain holds it): on those steps
    the context is a function of the current symbol alone and carries no memory.

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The foraging world.
    controller : callable
        The controller run (obs -> action).
    bank : ModelBank
        The bank the filter runs on.
    policy : int
        The controller's policy in the bank.
    seeds : sequence of int
        Reset seeds of the trials.
    holdout : float, default 0.5
        Share of the trials the cross-entropies are measured on.
    dwell : int, optional
        Dwell buckets of a dwell-aware bank.
    dwell_cap : int, default 8
        Cap of the dwell count in ``info_bits_dwell``.

    Returns
    -------
    dict
        The entropies, information and filter statistics named above.
    """
    owner = "context_information"
    _check_world(world, owner)
    seeds = list(seeds)
    if len(seeds) < 2:
        raise ValidationError(f"The 'seeds' parameter of {owner} must hold at least 2 trial seeds; got {len(seeds)}.")
    if not 0.0 < float(holdout) < 1.0:
        raise ValidationError(f"The 'holdout' parameter of {owner} must be in (0, 1); got {holdout!r}.")
    dwell_cap = V.integer(dwell_cap, "dwell_cap", owner, minimum=1)
    base = ForagingEnv(world)
    env = ContextWrapper(base, bank, policy, max_contexts=1 << 20, dwell=dwell)
    per_trial, sequences = [], []
    counter = DwellEncoder(dwell_cap)
    for s in seeds:
        out, info = env.reset(seed=int(s))
        rows = []
        done = False
        prev = (-1, -1)            # the two observations before this one
        counter.start(int(out["observation"]))
        while not done:
            obs = int(out["observation"])
            code = counter.code
            assert code is not None        # set by start()
            rows.append((obs, int(out["context_id"]), hidden_feature(base, info["state"]), prev,
                         code % dwell_cap))
            prev = (obs, prev[0])
            out, _, term, trunc, info = env.step(controller(obs))
            done = term or trunc
            if not done:
                counter.step(int(out["observation"]))
        per_trial.append(rows)
        sequences.append([r[0] for r in rows])
    stats = filter_statistics(bank, policy, sequences, dwell=dwell)
    n_train = max(1, min(len(seeds) - 1, int(round(len(seeds) * (1.0 - holdout)))))
    train = [r for rows in per_trial[:n_train] for r in rows]
    test = [r for rows in per_trial[n_train:] for r in rows]
    n_h = len(HIDDEN_NAMES)
    # each level backs off to the one below it (context -> observation -> nothing -> uniform),
    # so that a context met rarely or never in training costs nothing against the observation alone
    marg = _fit([(0, r[2]) for r in train], n_h, lambda k: np.full(n_h, 1.0 / n_h), 1.0)
    p_obs = _fit([(r[0], r[2]) for r in train], n_h, lambda k: marg(0), 1.0)
    p_ctx = _fit([((r[0], r[1]), r[2]) for r in train], n_h, lambda k: p_obs(k[0]), 1.0)
    p_prev = _fit([((r[0], r[3][0]), r[2]) for r in train], n_h, lambda k: p_obs(k[0]), 1.0)
    p_hist = _fit([((r[0], r[3]), r[2]) for r in train], n_h, lambda k: p_prev((k[0], k[1][0])), 1.0)
    p_dwell = _fit([((r[0], r[4]), r[2]) for r in train], n_h, lambda k: p_obs(k[0]), 1.0)
    h_none = _cross_entropy(lambda k: marg(0), [(0, r[2]) for r in test])
    h_obs = _cross_entropy(p_obs, [(r[0], r[2]) for r in test])
    h_ctx = _cross_entropy(p_ctx, [((r[0], r[1]), r[2]) for r in test])
    h_prev = _cross_entropy(p_prev, [((r[0], r[3][0]), r[2]) for r in test])
    h_hist = _cross_entropy(p_hist, [((r[0], r[3]), r[2]) for r in test])
    h_dwell = _cross_entropy(p_dwell, [((r[0], r[4]), r[2]) for r in test])
    return {"H_h": h_none, "H_h_given_obs": h_obs, "H_h_given_obs_context": h_ctx, "info_bits": h_obs - h_ctx,
            "H_h_given_obs_previous_obs": h_prev, "info_bits_previous_obs": h_obs - h_prev,
            "H_h_given_last_three_obs": h_hist, "info_bits_last_three_obs": h_obs - h_hist,
            "H_h_given_obs_dwell": h_dwell, "info_bits_dwell": h_obs - h_dwell, "dwell_cap": dwell_cap,
            "steps_train": len(train), "steps_test": len(test),
            "contexts": len({r[1] for rows in per_trial for r in rows}),
            **stats}


def filter_statistics(bank: ModelBank, policy: int, sequences: Iterable[Any], *, dwell: int | None = None) -> dict:
    """How a :class:`~ctxfilter.ContextFilter` (``on_empty="reset"``) behaves on symbol sequences.

    Each sequence is one trial of raw symbols; with ``dwell=B`` (a bank fitted with
    ``fit_bank(..., dwell=B)``) the filter is fed their :func:`~ctxfilter.dwell.dwell_encode`
    composite symbols.  Returns ``restarts_per_trial`` (mean count of steps on which every
    model had been ruled out and the filter restarted), ``empty_context_share`` (share of
    steps whose context set is empty: no model of ``policy`` holds the symbol),
    ``symbol_function_share`` (share of steps whose context set equals the restart set of
    the current filter symbol — the models of ``policy`` whose domain holds it: there the
    context is a function of the current symbol alone and carries no memory),
    ``mean_trial_steps`` and ``steps``.  The first step of a trial counts as a step (its
    context is the restart set by definition).

    Parameters
    ----------
    bank : ModelBank
        A symbol bank.
    policy : int
        The policy whose models the filter follows.
    sequences : iterable of array_like of int
        One raw symbol sequence per trial.
    dwell : int, optional
        Dwell buckets of a dwell-aware bank.

    Returns
    -------
    dict
        The statistics named above.
    """
    owner = "filter_statistics"
    policy = bank.check_policy(policy, owner)
    seqs = [np.asarray(x, dtype=np.int64) for x in sequences]
    if not seqs or any(x.ndim != 1 or x.size == 0 for x in seqs):
        raise ValidationError(f"The 'sequences' parameter of {owner} must hold at least one non-empty 1-D sequence "
                              "of symbols.")
    mine = list(bank.indices(policy))
    domains = np.array([bank.models[k].domain_mask for k in mine])
    filt = ContextFilter(bank, on_empty="reset")
    restart_sets = {}
    n_steps = n_restarts = n_empty = n_function = 0
    for x in seqs:
        z = dwell_encode(x, dwell) if dwell is not None else x
        for t, zt in enumerate(z.tolist()):
            if t == 0:
                filt.reset(policy, zt)
            else:
                filt.update(zt)
                n_restarts += bool(filt.restarted)
            if zt not in restart_sets:
                restart_sets[zt] = frozenset(mine[j] for j in np.flatnonzero(domains[:, zt]))
            ctx = filt.context
            n_steps += 1
            n_empty += len(ctx) == 0
            n_function += ctx == restart_sets[zt]
    return {"restarts_per_trial": n_restarts / len(seqs), "empty_context_share": n_empty / n_steps,
            "symbol_function_share": n_function / n_steps, "mean_trial_steps": n_steps / len(seqs),
            "steps": n_steps}


def component_disagreement(world: str | ForagingParams, controllers: Sequence[Callable], seeds: Sequence[int] | np.ndarray) -> dict:
    """On which share of visited steps two controllers choose different actions.

    Each controller runs its own trials (the reset seeds ``seeds``); every step either
    visits is counted (``steps``).  ``raw``: the share of visited steps whose observation
    the two controllers map to different actions; ``mirror_merged``: the same with
    turn-left and turn-right counted as one action (:data:`MIRROR_ACTIONS`) — the world is
    mirror-symmetric and the observation cannot tell left from right, so policies that
    differ only there are mirror images of equal value.

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The foraging world.
    controllers : sequence of callable
        Two controllers (obs -> action).
    seeds : sequence of int
        Reset seeds of the trials.

    Returns
    -------
    dict
        ``steps``, ``raw`` and ``mirror_merged``.
    """
    owner = "component_disagreement"
    _check_world(world, owner)
    controllers = list(controllers)
    if len(controllers) != 2 or not all(callable(c) for c in controllers):
        raise ValidationError(f"The 'controllers' parameter of {owner} must be two callables obs -> action; "
                              f"got {len(controllers)} items.")
    seeds = list(seeds)
    if not seeds:
        raise ValidationError(f"The 'seeds' parameter of {owner} must hold at least one trial seed.")
    env = ForagingEnv(world)
    n_obs = env.observation_space.n
    visits = np.zeros(n_obs)
    for ctrl in controllers:
        for s in seeds:
            obs, _ = env.reset(seed=int(s))
            done = False
            while not done:
                visits[obs] += 1
                obs, _, term, trunc, _ = env.step(ctrl(obs))
                done = term or trunc
    acts = np.array([[int(c(o)) for o in range(n_obs)] for c in controllers])
    merged = np.vectorize(MIRROR_ACTIONS.__getitem__)(acts)
    total = visits.sum()
    return {"raw": float(visits[acts[0] != acts[1]].sum() / total),
            "mirror_merged": float(visits[merged[0] != merged[1]].sum() / total),
            "observations_differing_raw": int((acts[0] != acts[1]).sum()),
            "observations_differing_mirror_merged": int((merged[0] != merged[1]).sum()),
            "steps": int(total)}
