"""The reinforcement-learning wing: tabular learners, the SMDP options loop, and the
Gymnasium adapters that turn a context filter into a state.

* :class:`QLearning`, :class:`WatkinsQLambda`, :class:`SarsaLambda` (SMDP form), :class:`GreedyPolicy`
  (:mod:`ctxfilter.rl.learners`) — need only the core.
* :func:`run_options`, :func:`apply_schedule`, :func:`frozen_policy`,
  :func:`schedule_pair` (:mod:`ctxfilter.rl.options`) — the loop every composite runs.
* :class:`ContextWrapper`, :class:`OptionsWrapper` (:mod:`ctxfilter.rl.adapters`) and the
  jitted foraging training (:mod:`ctxfilter.rl.foraging`) — need the ``[envs]`` extra
  (gymnasium); they are loaded on first access, so ``import ctxfilter.rl`` does not
  import gymnasium.
"""

from __future__ import annotations

import importlib

from .learners import (GreedyPolicy, QLearning, SarsaLambda, WatkinsQLambda, q_update, qlambda_update,
                       sarsa_lambda_update)
from .options import apply_schedule, frozen_policy, run_options, schedule_pair

__all__ = [
    "QLearning", "WatkinsQLambda", "SarsaLambda", "GreedyPolicy", "q_update", "qlambda_update",
    "sarsa_lambda_update",
    "run_options", "apply_schedule", "frozen_policy", "schedule_pair",
    "ContextWrapper", "OptionsWrapper", "CHOICE_POINTS", "STATES",
    "train_foraging", "foraging_component_policies", "TrainingResult",
]

# names of the parts that need gymnasium: loaded on first access (PEP 562)
_LAZY = {
    "ContextWrapper": "adapters", "OptionsWrapper": "adapters", "CHOICE_POINTS": "adapters", "STATES": "adapters",
    "train_foraging": "foraging", "foraging_component_policies": "foraging", "TrainingResult": "foraging",
}


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
