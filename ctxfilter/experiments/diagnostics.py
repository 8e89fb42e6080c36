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

import numpy as np

from .. import _validate as V
from .._optional import require
from .._progress import progress_bar
from ..envs import ForagingEnv
from ..envs.foraging import F_H, F_X, F_Y, Q_ALIVE, Q_X, Q_Y, episode_seeds
from ..errors import ValidationError
from ..rl.adapters import ContextWrapper, OptionsWrapper
from ..rl.learners import QLearning
from ..rl.options import apply_schedule, run_options

__all__ = ["HIDDEN_NAMES", "hidden_feature", "selector_ceiling", "context_information"]

HIDDEN_NAMES = ("no prey in range", "closest prey ahead", "closest prey to the left", "closest prey to the right")

gym = require("gymnasium", "ctxfilter.experiments")



def hidden_feature(env, state=None) -> int:
    """What the frog's observation hides, as one of four values (see :data:`HIDDEN_NAMES`).

    0: no living prey within range (the observation reads "far, off-centre" either way);
    1: the closest prey in range is in the centre zone; 2 / 3: it is off-centre to the
    frog's left / right (the observation gives only ``|bearing|``).  ``env`` is a
    :class:`~ctxfilter.envs.ForagingEnv` (for its parameters); ``state`` a
    :class:`~ctxfilter.envs.foraging.ForagingState` (default: the env's current state).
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
    if world not in ("static", "dynamic"):
        raise ValidationError(f"The 'world' parameter of {owner} must be 'static' or 'dynamic'; got {world!r}.")


def selector_ceiling(world, controllers, bank, *, n_learning: int = 3000, test_seeds, seed: int = 0,
                     gamma: float = 0.95, alpha=(0.1, 0.01), epsilon=(0.2, 0.0), extra: str = "hidden",
                     progress: bool = False) -> np.ndarray:
    """Per-test-trial performance of a selector of ``controllers`` that sees more than the observation.

    The same SMDP Q-learner and schedules as the composite of :func:`ctxfilter.experiments.foraging.reproduce_foraging`,
    a choice at every tick, state = (observation, extra) with ``extra="hidden"`` the
    :func:`hidden_feature` (an upper reference: no history-based state can know more)
    or ``extra="previous"`` the previous observation (one step of memory, no filter — a
    reference for what a little history buys).  Evaluated greedily (unseen states run
    controller 0) on ``test_seeds``.
    """
    owner = "selector_ceiling"
    _check_world(world, owner)
    n_learning = V.integer(n_learning, "n_learning", owner, minimum=0)
    seed = V.integer(seed, "seed", owner, minimum=0)
    if extra not in ("hidden", "previous"):
        raise ValidationError(f"The 'extra' parameter of {owner} must be 'hidden' or 'previous'; got {extra!r}.")
    env = _WithExtra(OptionsWrapper(ForagingEnv(world), controllers, bank, choice="tick", state="observation",
                                    gamma=gamma, max_contexts=1 << 20), extra)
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
    ``(observation, extra)``: the :func:`hidden_feature` of the world state, or the previous
    observation (-1 at the start)."""

    def __init__(self, env, extra):
        super().__init__(env)
        self.extra = extra
        self._obs = None

    def _state(self, obs, info, prev):
        return obs, (hidden_feature(self.env.unwrapped, info["state"]) if self.extra == "hidden" else prev)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        return self._state(obs, info, -1), info

    def step(self, action):
        prev = self._obs
        obs, R, term, trunc, info = self.env.step(action)
        self._obs = obs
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


def context_information(world, controller, bank, policy: int, seeds, *, holdout: float = 0.5) -> dict:
    """How much the context tells about the hidden state beyond the observation.

    Runs ``controller`` (the bank's policy ``policy``) on the trials of ``seeds`` with a
    :class:`~ctxfilter.ContextFilter` beside it (``on_empty="reset"``, as in the
    reproduction), records at every step the observation ``o``, the context id ``c``
    and :func:`hidden_feature` ``h``, and returns the held-out cross-entropies (bits per
    step) ``H(h)``, ``H(h | o)``, ``H(h | o, c)`` — fitted on the first trials, measured
    on the last ``holdout`` share — together with ``info_bits = H(h | o) - H(h | o, c)``,
    the number of steps and of distinct contexts.  For comparison, ``info_bits_previous_obs``
    and ``info_bits_last_three_obs`` are what one and two remembered observations add,
    measured the same way (the controllers are deterministic, so the observations are the
    whole history).  Cross-entropy on held-out trials is
    used instead of plug-in entropies, which would credit every rare context with
    information it does not have; each estimate is smoothed towards the coarser one
    (context -> observation -> marginal, one pseudo-count), so a context met rarely in
    training costs little against the observation alone.
    """
    owner = "context_information"
    _check_world(world, owner)
    seeds = list(seeds)
    if len(seeds) < 2:
        raise ValidationError(f"The 'seeds' parameter of {owner} must hold at least 2 trial seeds; got {len(seeds)}.")
    if not 0.0 < float(holdout) < 1.0:
        raise ValidationError(f"The 'holdout' parameter of {owner} must be in (0, 1); got {holdout!r}.")
    base = ForagingEnv(world)
    env = ContextWrapper(base, bank, policy, max_contexts=1 << 20)
    per_trial = []
    for s in seeds:
        out, info = env.reset(seed=int(s))
        rows = []
        done = False
        prev = (-1, -1)            # the two observations before this one
        while not done:
            obs = int(out["observation"])
            rows.append((obs, int(out["context_id"]), hidden_feature(base, info["state"]), prev))
            prev = (obs, prev[0])
            out, _, term, trunc, info = env.step(controller(obs))
            done = term or trunc
        per_trial.append(rows)
    n_train = max(1, min(len(seeds) - 1, int(round(len(seeds) * (1.0 - holdout)))))
    train = [r for rows in per_trial[:n_train] for r in rows]
    test = [r for rows in per_trial[n_train:] for r in rows]
    n_h = len(HIDDEN_NAMES)
    # each level backs off to the one below it (context -> observation -> nothing -> uniform),
    # so that a context met rarely or never in training costs nothing against the observation alone
    marg = _fit([(0, h) for _, _, h, _ in train], n_h, lambda k: np.full(n_h, 1.0 / n_h), 1.0)
    p_obs = _fit([(o, h) for o, _, h, _ in train], n_h, lambda k: marg(0), 1.0)
    p_ctx = _fit([((o, c), h) for o, c, h, _ in train], n_h, lambda k: p_obs(k[0]), 1.0)
    p_prev = _fit([((o, q[0]), h) for o, _, h, q in train], n_h, lambda k: p_obs(k[0]), 1.0)
    p_hist = _fit([((o, q), h) for o, _, h, q in train], n_h, lambda k: p_prev((k[0], k[1][0])), 1.0)
    h_none = _cross_entropy(lambda k: marg(0), [(0, h) for _, _, h, _ in test])
    h_obs = _cross_entropy(p_obs, [(o, h) for o, _, h, _ in test])
    h_ctx = _cross_entropy(p_ctx, [((o, c), h) for o, c, h, _ in test])
    h_prev = _cross_entropy(p_prev, [((o, q[0]), h) for o, _, h, q in test])
    h_hist = _cross_entropy(p_hist, [((o, q), h) for o, _, h, q in test])
    return {"H_h": h_none, "H_h_given_obs": h_obs, "H_h_given_obs_context": h_ctx, "info_bits": h_obs - h_ctx,
            "H_h_given_obs_previous_obs": h_prev, "info_bits_previous_obs": h_obs - h_prev,
            "H_h_given_last_three_obs": h_hist, "info_bits_last_three_obs": h_obs - h_hist,
            "steps_train": len(train), "steps_test": len(test),
            "contexts": len({c for rows in per_trial for _, c, _, _ in rows})}
