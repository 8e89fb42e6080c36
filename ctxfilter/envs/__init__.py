"""Simulators as ``gymnasium.Env`` s.

* :class:`ForagingEnv` — the frog foraging world of Coelho & Grupen (1998, §4), static
  (``Discrete(36)``) and dynamic (``Discrete(108)``).  Also registered with Gymnasium as
  ``"ctxfilter/Foraging-v0"`` (``gymnasium.make("ctxfilter/Foraging-v0", world="dynamic")``).
"""

from __future__ import annotations

import gymnasium as _gym

from .foraging import ForagingEnv, ForagingParams, ForagingState, PreyType

__all__ = ["ForagingEnv", "ForagingParams", "ForagingState", "PreyType"]

FORAGING_ID = "ctxfilter/Foraging-v0"

if FORAGING_ID not in _gym.registry:
    # The episode cap is part of the world (ForagingParams.max_steps, reported as
    # truncation by the env itself), so no TimeLimit wrapper is added.
    _gym.register(id=FORAGING_ID, entry_point="ctxfilter.envs.foraging:ForagingEnv",
                  kwargs={"world": "static"})
