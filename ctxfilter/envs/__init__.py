"""Simulators as ``gymnasium.Env`` s.

* :class:`ForagingEnv` — the frog foraging world of Coelho & Grupen (1998, §4), static
  (``Discrete(36)``) and dynamic (``Discrete(108)``).  Also registered with Gymnasium as
  ``"ctxfilter/Foraging-v0"`` (``gymnasium.make("ctxfilter/Foraging-v0", world="dynamic")``).
* :class:`GraspEnv` — the planar tactile grasp world (§4.3) on pymunk: 2- and 3-contact
  grasp controllers on a square, a disc and a triangle, observations ``(eps, d eps)`` of
  both finger sets.  Registered as ``"ctxfilter/Grasp-v0"``.

Both need the ``[envs]`` extra (gymnasium; pymunk for the grasp world):
``pip install "ctxfilter[envs]"``.
"""

from __future__ import annotations

from .._optional import require

# first: a clear error naming the [envs] extra, before the modules below import gymnasium
_gym = require("gymnasium", "ctxfilter.envs")

from .foraging import ForagingEnv, ForagingParams, ForagingState, PreyType  # noqa: E402
from .errors import ResetNeededError  # noqa: E402
from .grasp import GraspEnv, GraspParams  # noqa: E402

__all__ = ["ForagingEnv", "ForagingParams", "ForagingState", "PreyType", "GraspEnv", "GraspParams", "ResetNeededError"]

FORAGING_ID = "ctxfilter/Foraging-v0"

if FORAGING_ID not in _gym.registry:
    # The episode cap is part of the world (ForagingParams.max_steps, reported as
    # truncation by the env itself), so no TimeLimit wrapper is added.
    _gym.register(id=FORAGING_ID, entry_point="ctxfilter.envs.foraging:ForagingEnv",
                  kwargs={"world": "static"})

GRASP_ID = "ctxfilter/Grasp-v0"

if GRASP_ID not in _gym.registry:
    # likewise: the probe cap is GraspParams.max_probes, reported as truncation by the env
    _gym.register(id=GRASP_ID, entry_point="ctxfilter.envs.grasp:GraspEnv")
