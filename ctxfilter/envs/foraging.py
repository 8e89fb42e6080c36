r"""The foraging world of Coelho & Grupen (1998, §4), after Araujo & Grupen (1996).

A frog with a limited store of energy finds, approaches and strikes at prey on a 2-D
pond.  It perceives only the closest prey within its neighbourhood, coarsely:

* distance level ``dist`` — 0 *near* (within tongue reach), 1 *mid*, 2 *far*;
* angular zone ``zone`` — 0 *centre* (the frontal sector the tongue is aimed along),
  1 *off-centre* (anywhere else: the frog cannot tell left from right);
* ``second`` — 1 if a second prey is also within range;
* ``energy`` — its own energy store in 3 levels (0 low, 1 mid, 2 high);
* in the dynamic world also ``type`` — the closest prey's type (0, 1, 2).

The observation is the integer

    obs = dist + 3 * zone + 6 * second + 12 * energy + 36 * type      (0 <= obs < 36 * n_types)

so the static world has ``Discrete(36)`` and the dynamic world ``Discrete(108)``.
**No prey in range** has no symbol of its own: it reads as *far, off-centre, no second
prey, type 0* (``dist=2, zone=1, second=0, type=0``) — the frog cannot tell an empty
neighbourhood from a distant prey at its side.  Every design choice and its reason is in
``docs/foraging.md``.

Two layers (like Gymnasium's functional environments):

* a **functional core** on arrays — :class:`ForagingState` (``frog``, ``prey``,
  ``rng``), :func:`initial_state`, :func:`make_state`, :func:`observe`, :func:`step` —
  whose physics and perception are ``@njit`` kernels.  Randomness inside the kernels
  comes from an explicit splitmix64 generator whose 64-bit state is part of the world
  state (``state.rng``), so a state can be copied, stored and replayed exactly, and a
  whole batch of episodes can run inside one jitted loop (:func:`rollout_greedy`);
* the stateful :class:`ForagingEnv` (``gymnasium.Env``), a thin shell that seeds the
  core's generator from ``self.np_random`` at every ``reset``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from functools import cached_property
import os
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike
from gymnasium.utils import seeding

from .. import _validate as V
from .._files import atomic_write
from .._jit import njit
from .._optional import require
from ..errors import ParameterTypeError, ValidationError
from .errors import ResetNeededError

__all__ = [
    "ACTIONS", "TURN_LEFT", "TURN_RIGHT", "HOP", "STRIKE", "REST", "BEHAVIOURS", "WORLDS",
    "PreyType", "ForagingParams", "ForagingState", "Percept", "PerformanceSummary",
    "ForagingEnv", "initial_state", "make_state", "observe", "step", "encode_observation",
    "decode_observation", "performance_index", "summarize_performance", "episode_seeds",
    "rollout_greedy", "rollout_table", "RolloutResult", "greedy_table", "render_frame", "record_trial",
    "save_trial_png", "save_frame_png", "N_ACTIONS", "STATUS", "EVENTS", "PRESETS", "DEFAULT_PRESET",
    "oracle_action", "rollout_oracle",
]

# ----------------------------------------------------------------------------- constants
ACTIONS = ("turn_left", "turn_right", "hop", "strike", "rest")
TURN_LEFT, TURN_RIGHT, HOP, STRIKE, REST = 0, 1, 2, 3, 4
N_ACTIONS = len(ACTIONS)

BEHAVIOURS = ("stationary", "crawl_freeze", "erratic", "flee")
B_STATIONARY, B_CRAWL, B_ERRATIC, B_FLEE = 0, 1, 2, 3

WORLDS = ("static", "dynamic")

# frog vector layout
F_X, F_Y, F_H, F_E, F_T, F_EATEN, F_TOTAL, F_STATUS, F_EVENT, F_ATE = range(10)
N_FROG = 10
# prey matrix columns
Q_X, Q_Y, Q_TYPE, Q_ALIVE, Q_DIR = range(5)
N_PREY_COLS = 5
# parameter vector layout
(P_ARENA, P_RANGE, P_NEAR, P_MID, P_HALF, P_NH, P_HOP, P_C_TURN, P_C_HOP, P_C_STRIKE, P_C_REST,
 P_E0, P_EMAX, P_GAIN, P_MAX_STEPS, P_OBS_TYPES, P_E_LOW, P_E_HIGH) = range(18)
N_PAR = 18
# prey-type table columns
T_VALUE, T_BEH, T_SPEED, T_RADIUS, T_PROB, T_JUMP, T_WANDER, T_COUNT = range(8)
N_TYPE_COLS = 8

STATUS = ("running", "starved", "cleared", "truncated")
S_RUNNING, S_STARVED, S_CLEARED, S_TRUNCATED = 0, 1, 2, 3
EVENTS = ("none", "ate", "missed", "dodged")
EV_NONE, EV_ATE, EV_MISSED, EV_DODGED = 0, 1, 2, 3

_TWO_PI = 2.0 * math.pi
_tuple_new = tuple.__new__
_SM_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_SM_M1 = np.uint64(0xBF58476D1CE4E5B9)
_SM_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV_2_53 = 1.0 / 9007199254740992.0


# ----------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class PreyType:
    """One kind of prey.

    Parameters
    ----------
    name : str
        Display name (``"beetle"``, ...).
    value : float
        Reward and nutrition units of one prey (energy gained = ``value *
        ForagingParams.energy_per_value``).
    count : int
        How many of this type each trial starts with.
    behaviour : {"stationary", "crawl_freeze", "erratic", "flee"}
        ``crawl_freeze``: crawls ``speed`` per step along its own heading, which turns
        by up to ``±wander`` rad per step, and freezes while the frog is within
        ``react_radius``.  ``erratic``: moves ``speed`` per step in a fresh uniformly
        random direction; a strike at it is dodged with probability ``react_prob`` (it
        then jumps ``jump`` in a random direction).  ``flee``: sits still; whenever the
        frog *hops* to within ``react_radius`` it jumps ``jump`` directly away from the
        frog (± ``wander`` rad) with probability ``react_prob``.
    speed : float, default 0.0
        Distance moved per step (``crawl_freeze``, ``erratic``).
    react_radius : float, default 0.0
        Distance to the frog at which the prey reacts.
    react_prob : float, default 0.0
        Probability of a dodge (``erratic``) or a flight (``flee``).
    jump : float, default 0.0
        Length of a dodge or flight jump.
    wander : float, default 0.0
        Heading noise in radians (``crawl_freeze``, ``flee``).

    Raises
    ------
    ValidationError
        If a number is negative or ``behaviour`` unknown.
    """

    name: str
    value: float
    count: int
    behaviour: str = "stationary"
    speed: float = 0.0
    react_radius: float = 0.0
    react_prob: float = 0.0
    jump: float = 0.0
    wander: float = 0.0

    def __post_init__(self):
        owner = "PreyType"
        if not isinstance(self.name, str) or not self.name:
            raise ParameterTypeError(f"The 'name' parameter of {owner} must be a non-empty string; got {self.name!r}.")
        object.__setattr__(self, "value", V.positive_float(self.value, "value", owner))
        object.__setattr__(self, "count", V.integer(self.count, "count", owner, minimum=0))
        if self.behaviour not in BEHAVIOURS:
            raise ValidationError(f"The 'behaviour' parameter of {owner} must be one of {BEHAVIOURS}; "
                                  f"got {self.behaviour!r}.")
        for name in ("speed", "react_radius", "jump", "wander"):
            object.__setattr__(self, name, V.positive_float(getattr(self, name), name, owner, allow_zero=True))
        p = V.positive_float(self.react_prob, "react_prob", owner, allow_zero=True)
        if p > 1.0:
            raise ValidationError(f"The 'react_prob' parameter of {owner} must be in [0, 1]; got {self.react_prob!r}.")
        object.__setattr__(self, "react_prob", p)


def _static_prey() -> tuple[PreyType, ...]:
    return (PreyType("bug", value=1.0, count=6, behaviour="stationary"),)


def _dynamic_prey() -> tuple[PreyType, ...]:
    return (
        PreyType("beetle", value=1.0, count=2, behaviour="crawl_freeze", speed=0.15, react_radius=3.5,
                 wander=math.pi / 6),
        PreyType("fly", value=2.0, count=2, behaviour="erratic", speed=0.5, react_prob=0.3, jump=1.5),
        PreyType("cricket", value=3.0, count=2, behaviour="flee", react_radius=2.5, react_prob=0.5, jump=3.0,
                 wander=math.pi / 4),
    )


_DEFAULT_PARAMS: dict = {}

#: Named worlds.  ``"v1"`` is the first reconstruction (pond side 20 in both worlds);
#: ``"calibrated"`` (the default) changes only the pond side, calibrated to the paper's
#: component figures as declared in ``docs/foraging_protocol.md`` (§1 and §6).
PRESETS: dict = {
    "v1": {"static": {}, "dynamic": {}},
    "calibrated": {"static": {"arena": 15.0}, "dynamic": {"arena": 13.0}},
}
DEFAULT_PRESET = "calibrated"


def _preset(preset, world, owner) -> dict:
    if preset is None:
        preset = DEFAULT_PRESET
    if not isinstance(preset, str) or preset not in PRESETS:
        raise ValidationError(f"The 'preset' parameter of {owner} must be one of {sorted(PRESETS)}; got {preset!r}.")
    return dict(PRESETS[preset][world])


@dataclass(frozen=True)
class ForagingParams:
    """All parameters of a foraging world (lengths in frog hops, energy in stores).

    Use :meth:`static` / :meth:`dynamic` (or :meth:`for_world`) for the documented
    worlds — the ``preset`` ``"calibrated"`` (default) or ``"v1"`` (the first
    reconstruction, see :data:`PRESETS`) — and :meth:`ForagingParams.replace` to change
    some of them.  The field defaults are those of ``"v1"``.  See ``docs/foraging.md`` for
    the reason behind every default.

    Parameters
    ----------
    world : str, default "static"
        The world's name.
    arena : float, default 20.0
        Side of the square, toroidal pond.
    perception : float, default 6.0
        Radius of the neighbourhood the frog perceives (below ``arena / 2``).
    near : float, default 1.5
        Tongue reach = outer edge of the "near" level.
    mid : float, default 3.5
        Outer edge of the "mid" level (``near < mid < perception``).
    n_headings : int, default 8
        Headings; a turn rotates by ``2π / n_headings``.
    centre_half_angle : float, default π/8
        Half-width of the centre zone (and of the strike cone).
    hop : float, default 1.0
        Length of a hop.
    cost_turn, cost_hop, cost_strike, cost_rest : float
        Energy cost of each action (defaults 0.010, 0.020, 0.015, 0.005).
    energy_start : float, default 0.5
        Energy at the start of a trial (``<= energy_max``).
    energy_max : float, default 1.0
        The energy store's capacity.
    energy_per_value : float, default 0.15
        Energy gained per value unit eaten.
    max_steps : int, default 300
        Step cap of a trial (then truncated).
    prey : tuple of PreyType
        The prey of a trial (default: the static world's 6 stationary prey).
    observe_type : bool, default False
        The observation includes the closest prey's type (the dynamic world).

    Raises
    ------
    ValidationError
        If a number is out of range or the lengths are inconsistent.
    ParameterTypeError
        If ``world``, ``prey`` or ``observe_type`` is of the wrong type.

    Examples
    --------
    >>> from ctxfilter.envs import ForagingParams
    >>> p = ForagingParams.static()
    >>> p.n_observations, p.n_prey, ForagingParams.dynamic().n_observations
    (36, 6, 108)
    >>> p.replace(max_steps=50).max_steps
    50
    """

    world: str = "static"
    arena: float = 20.0
    perception: float = 6.0
    near: float = 1.5
    mid: float = 3.5
    n_headings: int = 8
    centre_half_angle: float = math.pi / 8
    hop: float = 1.0
    cost_turn: float = 0.010
    cost_hop: float = 0.020
    cost_strike: float = 0.015
    cost_rest: float = 0.005
    energy_start: float = 0.5
    energy_max: float = 1.0
    energy_per_value: float = 0.15
    max_steps: int = 300
    prey: tuple = dataclasses.field(default_factory=_static_prey)
    observe_type: bool = False

    def __post_init__(self):
        owner = "ForagingParams"
        if not isinstance(self.world, str):
            raise ParameterTypeError(f"The 'world' parameter of {owner} must be a string; got {self.world!r}.")
        for name in ("arena", "perception", "near", "mid", "centre_half_angle", "hop", "energy_start",
                     "energy_max", "energy_per_value"):
            object.__setattr__(self, name, V.positive_float(getattr(self, name), name, owner))
        for name in ("cost_turn", "cost_hop", "cost_strike", "cost_rest"):
            object.__setattr__(self, name, V.positive_float(getattr(self, name), name, owner))
        object.__setattr__(self, "n_headings", V.integer(self.n_headings, "n_headings", owner, minimum=2))
        object.__setattr__(self, "max_steps", V.integer(self.max_steps, "max_steps", owner, minimum=1))
        if not (self.near < self.mid < self.perception):
            raise ValidationError(f"The 'near', 'mid' and 'perception' parameters of {owner} must satisfy "
                                  f"near < mid < perception; got {self.near}, {self.mid}, {self.perception}.")
        if not self.perception < self.arena / 2:
            raise ValidationError(f"The 'perception' parameter of {owner} must be below half the arena side "
                                  f"({self.arena / 2}) so that distances on the torus are unambiguous; "
                                  f"got {self.perception}.")
        if not self.centre_half_angle < math.pi:
            raise ValidationError(f"The 'centre_half_angle' parameter of {owner} must be below pi; "
                                  f"got {self.centre_half_angle}.")
        if self.energy_start > self.energy_max:
            raise ValidationError(f"The 'energy_start' parameter of {owner} must be <= energy_max "
                                  f"({self.energy_max}); got {self.energy_start}.")
        if not isinstance(self.observe_type, (bool, np.bool_)):
            raise ParameterTypeError(f"The 'observe_type' parameter of {owner} must be a bool; "
                                     f"got {self.observe_type!r}.")
        prey = tuple(self.prey) if isinstance(self.prey, (list, tuple)) else None
        if not prey or not all(isinstance(p, PreyType) for p in prey):
            raise ParameterTypeError(f"The 'prey' parameter of {owner} must be a non-empty sequence of PreyType; "
                                     f"got {self.prey!r}.")
        if sum(p.count for p in prey) < 1:
            raise ValidationError(f"The 'prey' parameter of {owner} must describe at least one prey; "
                                  "every count is 0.")
        object.__setattr__(self, "prey", prey)

    # ------------------------------------------------------------- constructors
    @classmethod
    def static(cls, preset: str | None = None, **changes) -> ForagingParams:
        """The static world: 6 identical stationary prey; ``Discrete(36)``.

        Parameters
        ----------
        preset : {"calibrated", "v1"}, optional
            The parameter set (:data:`PRESETS`; default ``"calibrated"``).
        **changes
            Single fields overridden on top of it.

        Returns
        -------
        ForagingParams
            The parameters.
        """
        base = {**_preset(preset, "static", "ForagingParams.static"), **changes}
        return dataclasses.replace(cls(world="static", prey=_static_prey(), observe_type=False), **base)

    @classmethod
    def dynamic(cls, preset: str | None = None, **changes) -> ForagingParams:
        """The dynamic world: beetles, flies, crickets (2 each); ``Discrete(108)``.

        ``energy_per_value`` is halved (0.075) so that the pond holds the same total food
        energy as the static one (12 value units x 0.075 = 6 x 0.15 = 0.9 stores).

        Parameters
        ----------
        preset : {"calibrated", "v1"}, optional
            As for :meth:`static`.
        **changes
            Single fields overridden on top of it.

        Returns
        -------
        ForagingParams
            The parameters.
        """
        base = {**_preset(preset, "dynamic", "ForagingParams.dynamic"), **changes}
        return dataclasses.replace(cls(world="dynamic", prey=_dynamic_prey(), observe_type=True,
                                       energy_per_value=0.075), **base)

    @classmethod
    def for_world(cls, world: str | ForagingParams, preset: str | None = None) -> ForagingParams:
        """The parameters of a world given by name or as parameters.

        Parameters
        ----------
        world : {"static", "dynamic"} or ForagingParams
            A world name, or parameters (returned as they are).
        preset : {"calibrated", "v1"}, optional
            The preset of a named world (default ``"calibrated"``); must be None with
            a ForagingParams.

        Returns
        -------
        ForagingParams
            The parameters (one cached object per named world and preset).

        Raises
        ------
        ValidationError
            If ``world`` is unknown or ``preset`` is given with a ForagingParams.
        """
        if isinstance(world, ForagingParams):
            if preset is not None:
                raise ValidationError("The 'preset' parameter of ForagingParams.for_world applies to a world name "
                                      f"('static' / 'dynamic'), not to a ForagingParams; got preset {preset!r}.")
            return world
        if isinstance(world, str) and world in WORLDS:
            key = (world, DEFAULT_PRESET if preset is None else preset)
            if key not in _DEFAULT_PARAMS:      # built once: the packed arrays are cached on it
                _DEFAULT_PARAMS[key] = cls.static(key[1]) if world == "static" else cls.dynamic(key[1])
            return _DEFAULT_PARAMS[key]
        raise ValidationError(f"The 'world' parameter of ForagingEnv must be 'static', 'dynamic' or a "
                              f"ForagingParams; got {world!r}.")

    def replace(self, **changes) -> ForagingParams:
        """A copy with some parameters changed (validated like the constructor).

        Parameters
        ----------
        **changes
            Fields and their new values.

        Returns
        -------
        ForagingParams
            The copy.
        """
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------- derived
    @property
    def n_types(self) -> int:
        """Number of prey types."""
        return len(self.prey)

    @property
    def n_prey(self) -> int:
        """Number of prey in a trial."""
        return int(sum(p.count for p in self.prey))

    @property
    def n_observations(self) -> int:
        """Size of the observation space (36, or 36 per type when types are observed)."""
        return 36 * (self.n_types if self.observe_type else 1)

    @property
    def total_value(self) -> float:
        """Value of all the prey of a trial."""
        return float(sum(p.value * p.count for p in self.prey))

    @cached_property
    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """``(par, types)``: the ``(N_PAR,)`` parameter vector and ``(n_types, 8)`` type table."""
        par = np.zeros(N_PAR)
        par[P_ARENA] = self.arena
        par[P_RANGE] = self.perception
        par[P_NEAR] = self.near
        par[P_MID] = self.mid
        par[P_HALF] = self.centre_half_angle
        par[P_NH] = self.n_headings
        par[P_HOP] = self.hop
        par[P_C_TURN] = self.cost_turn
        par[P_C_HOP] = self.cost_hop
        par[P_C_STRIKE] = self.cost_strike
        par[P_C_REST] = self.cost_rest
        par[P_E0] = self.energy_start
        par[P_EMAX] = self.energy_max
        par[P_GAIN] = self.energy_per_value
        par[P_MAX_STEPS] = self.max_steps
        par[P_OBS_TYPES] = self.n_types if self.observe_type else 1
        par[P_E_LOW] = self.energy_max / 3.0
        par[P_E_HIGH] = 2.0 * self.energy_max / 3.0
        types = np.zeros((self.n_types, N_TYPE_COLS))
        for t, p in enumerate(self.prey):
            types[t] = (p.value, BEHAVIOURS.index(p.behaviour), p.speed, p.react_radius, p.react_prob, p.jump,
                        p.wander, p.count)
        par.setflags(write=False)
        types.setflags(write=False)
        return par, types


# ----------------------------------------------------------------------------- kernels
@njit
def _next_u64(rng):
    """splitmix64 (Steele, Lea & Flood 2014): advance the 64-bit state, return 64 bits."""
    z = rng[0] + _SM_GAMMA
    rng[0] = z
    z = (z ^ (z >> _S30)) * _SM_M1
    z = (z ^ (z >> _S27)) * _SM_M2
    return z ^ (z >> _S31)


@njit
def uniform01(rng):
    """A float in [0, 1) from the 53 high bits of the next splitmix64 output."""
    return float(_next_u64(rng) >> _S11) * _INV_2_53


@njit
def _wrap(v, L):
    r = v - L * math.floor(v / L)
    if r >= L:
        r -= L
    if r < 0.0:
        r = 0.0
    return r


@njit
def _mi(d, L):
    """Minimum-image difference on a torus of side L, for ``d`` = the difference of two
    coordinates in [0, L) (so |d| < L)."""
    if d > 0.5 * L:
        return d - L
    if d < -0.5 * L:
        return d + L
    return d


@njit
def _heading_angle(par, frog):
    return _TWO_PI * frog[F_H] / par[P_NH]


@njit
def _polar(par, frog, px, py):
    """Distance and |bearing| (rad, in [0, pi]) of a point seen from the frog."""
    th = _heading_angle(par, frog)
    return _polar_cs(par[P_ARENA], frog, math.cos(th), math.sin(th), px, py)


@njit
def _distance(L, frog, px, py):
    dx = _mi(px - frog[F_X], L)
    dy = _mi(py - frog[F_Y], L)
    return math.sqrt(dx * dx + dy * dy)


@njit
def _polar_cs(L, frog, c, s, px, py):
    """:func:`_polar` with the heading's cosine and sine given (hoisted out of loops)."""
    dx = _mi(px - frog[F_X], L)
    dy = _mi(py - frog[F_Y], L)
    fx = dx * c + dy * s           # along the heading
    fy = -dx * s + dy * c          # to the left of it
    return math.sqrt(dx * dx + dy * dy), math.atan2(abs(fy), fx)


@njit
def observe_kernel(par, types, frog, prey):
    """The observation symbol of a state (see the module docstring for the layout)."""
    R = par[P_RANGE]
    L = par[P_ARENA]
    best = -1
    best_d = np.inf
    n_in = 0
    for i in range(prey.shape[0]):
        if prey[i, Q_ALIVE] == 0.0:
            continue
        d = _distance(L, frog, prey[i, Q_X], prey[i, Q_Y])
        if d <= R:
            n_in += 1
            if d < best_d:
                best = i
                best_d = d
    e = frog[F_E]
    elev = 0 if e < par[P_E_LOW] else (1 if e < par[P_E_HIGH] else 2)
    if best < 0:
        dist, zone, second, ptype = 2, 1, 0, 0
    else:
        _, best_b = _polar(par, frog, prey[best, Q_X], prey[best, Q_Y])
        dist = 0 if best_d <= par[P_NEAR] else (1 if best_d <= par[P_MID] else 2)
        zone = 0 if best_b <= par[P_HALF] else 1
        second = 1 if n_in >= 2 else 0
        ptype = int(prey[best, Q_TYPE]) if par[P_OBS_TYPES] > 1.0 else 0
    return dist + 3 * zone + 6 * second + 12 * elev + 36 * ptype


@njit
def reset_kernel(par, types, rng, frog, prey):
    """Draw a fresh trial from ``rng``: frog and prey uniform on the pond, random headings."""
    L = par[P_ARENA]
    nh = int(par[P_NH])
    frog[F_X] = uniform01(rng) * L
    frog[F_Y] = uniform01(rng) * L
    h = int(uniform01(rng) * nh)
    frog[F_H] = float(min(h, nh - 1))
    frog[F_E] = par[P_E0]
    frog[F_T] = 0.0
    frog[F_EATEN] = 0.0
    frog[F_STATUS] = S_RUNNING
    frog[F_EVENT] = EV_NONE
    frog[F_ATE] = -1.0
    total = 0.0
    i = 0
    for t in range(types.shape[0]):
        for _ in range(int(types[t, T_COUNT])):
            prey[i, Q_X] = uniform01(rng) * L
            prey[i, Q_Y] = uniform01(rng) * L
            prey[i, Q_TYPE] = t
            prey[i, Q_ALIVE] = 1.0
            prey[i, Q_DIR] = uniform01(rng) * _TWO_PI
            total += types[t, T_VALUE]
            i += 1
    frog[F_TOTAL] = total


@njit
def _move(prey, i, ang, dist, L):
    prey[i, Q_X] = _wrap(prey[i, Q_X] + dist * math.cos(ang), L)
    prey[i, Q_Y] = _wrap(prey[i, Q_Y] + dist * math.sin(ang), L)


@njit
def step_kernel(par, types, rng, frog, prey, action):
    """Advance the world one primitive step in place; return the reward.

    Order within a step: the action's energy cost is paid; the action acts (turn, hop,
    strike — a meal adds energy at once —, rest); every living prey reacts to the frog's
    new position; the trial ends if every prey is eaten (``cleared``), else if energy is
    exhausted (``starved``), else at the step cap (``truncated``).  The reward is the
    eaten prey's value over the trial's total prey value, so a trial's undiscounted
    return is its performance index.
    """
    L = par[P_ARENA]
    nh = par[P_NH]
    frog[F_T] += 1.0
    frog[F_EVENT] = EV_NONE
    frog[F_ATE] = -1.0
    reward = 0.0
    if action == TURN_LEFT:
        frog[F_E] -= par[P_C_TURN]
        frog[F_H] = (frog[F_H] + 1.0) % nh
    elif action == TURN_RIGHT:
        frog[F_E] -= par[P_C_TURN]
        frog[F_H] = (frog[F_H] - 1.0 + nh) % nh
    elif action == HOP:
        frog[F_E] -= par[P_C_HOP]
        th = _heading_angle(par, frog)
        frog[F_X] = _wrap(frog[F_X] + par[P_HOP] * math.cos(th), L)
        frog[F_Y] = _wrap(frog[F_Y] + par[P_HOP] * math.sin(th), L)
    elif action == STRIKE:
        frog[F_E] -= par[P_C_STRIKE]
        target = -1
        td = np.inf
        th = _heading_angle(par, frog)
        c = math.cos(th)
        s = math.sin(th)
        for i in range(prey.shape[0]):
            if prey[i, Q_ALIVE] == 0.0:
                continue
            d, b = _polar_cs(L, frog, c, s, prey[i, Q_X], prey[i, Q_Y])
            if d <= par[P_NEAR] and b <= par[P_HALF] and d < td:
                target = i
                td = d
        if target < 0:
            frog[F_EVENT] = EV_MISSED
        else:
            t = int(prey[target, Q_TYPE])
            if types[t, T_BEH] == B_ERRATIC and uniform01(rng) < types[t, T_PROB]:
                _move(prey, target, uniform01(rng) * _TWO_PI, types[t, T_JUMP], L)
                frog[F_EVENT] = EV_DODGED
            else:
                v = types[t, T_VALUE]
                prey[target, Q_ALIVE] = 0.0
                frog[F_E] = min(par[P_EMAX], frog[F_E] + par[P_GAIN] * v)
                frog[F_EATEN] += v
                frog[F_EVENT] = EV_ATE
                frog[F_ATE] = target
                reward = v / frog[F_TOTAL]
    else:  # REST
        frog[F_E] -= par[P_C_REST]

    hopped = action == HOP
    n_alive = 0
    for i in range(prey.shape[0]):
        if prey[i, Q_ALIVE] == 0.0:
            continue
        n_alive += 1
        t = int(prey[i, Q_TYPE])
        beh = types[t, T_BEH]
        if beh == B_STATIONARY:
            continue
        if beh == B_ERRATIC:
            _move(prey, i, uniform01(rng) * _TWO_PI, types[t, T_SPEED], L)
            continue
        dx = _mi(prey[i, Q_X] - frog[F_X], L)
        dy = _mi(prey[i, Q_Y] - frog[F_Y], L)
        d = math.sqrt(dx * dx + dy * dy)
        if beh == B_CRAWL:
            if d > types[t, T_RADIUS]:
                prey[i, Q_DIR] = _wrap(prey[i, Q_DIR] + (2.0 * uniform01(rng) - 1.0) * types[t, T_WANDER], _TWO_PI)
                _move(prey, i, prey[i, Q_DIR], types[t, T_SPEED], L)
        elif beh == B_FLEE:
            if hopped and d <= types[t, T_RADIUS] and uniform01(rng) < types[t, T_PROB]:
                away = math.atan2(dy, dx) + (2.0 * uniform01(rng) - 1.0) * types[t, T_WANDER]
                _move(prey, i, away, types[t, T_JUMP], L)

    if n_alive == 0:
        frog[F_STATUS] = S_CLEARED
    elif frog[F_E] <= 0.0:
        frog[F_E] = 0.0
        frog[F_STATUS] = S_STARVED
    elif frog[F_T] >= par[P_MAX_STEPS]:
        frog[F_STATUS] = S_TRUNCATED
    return reward


@njit
def env_step_kernel(par, types, rng, frog, prey, action):
    """:func:`step_kernel` then :func:`observe_kernel` in one call: ``(reward, obs)``."""
    r = step_kernel(par, types, rng, frog, prey, action)
    return r, observe_kernel(par, types, frog, prey)


@njit
def _rollout_kernel(par, types, seeds, table, frog, prey, rng, out_perf, out_len, out_status):
    """Run one episode per seed with a fixed observation -> action table."""
    for ep in range(seeds.shape[0]):
        rng[0] = seeds[ep]
        reset_kernel(par, types, rng, frog, prey)
        while frog[F_STATUS] == S_RUNNING:
            obs = observe_kernel(par, types, frog, prey)
            step_kernel(par, types, rng, frog, prey, table[obs])
        out_perf[ep] = frog[F_EATEN] / frog[F_TOTAL]
        out_len[ep] = int(frog[F_T])
        out_status[ep] = int(frog[F_STATUS])


@njit
def oracle_kernel(par, frog, prey, empty_hops, search_every):
    """The full-state oracle's action (see :func:`rollout_oracle`).

    The closest living prey within range: strike if it is near and in the centre zone,
    hop if it is in the centre zone, else turn the short way towards it (left on a tie).
    Nothing in range: hop, or — with ``search_every > 0`` — turn left once when
    ``empty_hops`` consecutive empty hops have reached ``search_every``.
    """
    L = par[P_ARENA]
    th = _heading_angle(par, frog)
    c = math.cos(th)
    s = math.sin(th)
    best = -1
    best_d = np.inf
    bl = 0.0
    ba = 0.0
    for i in range(prey.shape[0]):
        if prey[i, Q_ALIVE] == 0.0:
            continue
        dx = _mi(prey[i, Q_X] - frog[F_X], L)
        dy = _mi(prey[i, Q_Y] - frog[F_Y], L)
        d = math.sqrt(dx * dx + dy * dy)
        if d <= par[P_RANGE] and d < best_d:
            best = i
            best_d = d
            ba = dx * c + dy * s
            bl = -dx * s + dy * c
    if best < 0:
        if search_every > 0 and empty_hops >= search_every:
            return TURN_LEFT
        return HOP
    if math.atan2(abs(bl), ba) <= par[P_HALF]:
        return STRIKE if best_d <= par[P_NEAR] else HOP
    return TURN_RIGHT if bl < 0.0 else TURN_LEFT


@njit
def _oracle_rollout_kernel(par, types, seeds, search_every, frog, prey, rng, out_perf, out_len, out_status):
    """One episode of the oracle per core seed; counts consecutive empty hops for the search rule."""
    for ep in range(seeds.shape[0]):
        rng[0] = seeds[ep]
        reset_kernel(par, types, rng, frog, prey)
        empty = 0
        while frog[F_STATUS] == S_RUNNING:
            a = oracle_kernel(par, frog, prey, empty, search_every)
            if _none_in_range(par, frog, prey):
                empty = empty + 1 if a == HOP else 0
            else:
                empty = 0
            step_kernel(par, types, rng, frog, prey, a)
        out_perf[ep] = frog[F_EATEN] / frog[F_TOTAL]
        out_len[ep] = int(frog[F_T])
        out_status[ep] = int(frog[F_STATUS])


@njit
def _none_in_range(par, frog, prey):
    L = par[P_ARENA]
    for i in range(prey.shape[0]):
        if prey[i, Q_ALIVE] != 0.0 and _distance(L, frog, prey[i, Q_X], prey[i, Q_Y]) <= par[P_RANGE]:
            return False
    return True


# ----------------------------------------------------------------------------- functional core
class ForagingState(NamedTuple):
    """The complete world state (for evaluation and replay; never the agent's observation).

    Parameters
    ----------
    frog : numpy.ndarray, shape (10,)
        ``x, y, heading index, energy, steps, eaten value, total value, status, event,
        index of the prey eaten this step (-1 if none)``.
    prey : numpy.ndarray, shape (n_prey, 5)
        One row per prey: ``x, y, type, alive (1/0), crawl heading (rad)``.
    rng : numpy.ndarray of uint64, shape (1,)
        The splitmix64 state the next random draw starts from.
    """

    frog: np.ndarray
    prey: np.ndarray
    rng: np.ndarray

    @property
    def position(self) -> np.ndarray:
        """The frog's ``(x, y)``."""
        return self.frog[[F_X, F_Y]].copy()

    @property
    def heading(self) -> int:
        """The frog's heading index."""
        return int(self.frog[F_H])

    @property
    def energy(self) -> float:
        """The frog's energy."""
        return float(self.frog[F_E])

    @property
    def steps(self) -> int:
        """Steps taken in the trial."""
        return int(self.frog[F_T])

    @property
    def eaten_value(self) -> float:
        """Value eaten so far."""
        return float(self.frog[F_EATEN])

    @property
    def total_value(self) -> float:
        """Value of all the trial's prey."""
        return float(self.frog[F_TOTAL])

    @property
    def status(self) -> str:
        """The trial's status (``"running"``, ``"starved"``, ``"cleared"``, ``"truncated"``)."""
        return STATUS[int(self.frog[F_STATUS])]

    @property
    def event(self) -> str:
        """What the last step did (``"none"``, ``"ate"``, ``"missed"``, ``"dodged"``)."""
        return EVENTS[int(self.frog[F_EVENT])]

    @property
    def prey_positions(self) -> np.ndarray:
        """The prey's ``(x, y)``, shape ``(n_prey, 2)``."""
        return self.prey[:, [Q_X, Q_Y]].copy()

    @property
    def prey_types(self) -> np.ndarray:
        """The prey's types, shape ``(n_prey,)`` int64."""
        return self.prey[:, Q_TYPE].astype(np.int64)

    @property
    def prey_alive(self) -> np.ndarray:
        """Which prey are still alive, shape ``(n_prey,)`` bool."""
        return self.prey[:, Q_ALIVE] != 0.0

    def copy(self) -> ForagingState:
        """A deep copy (the arrays copied).

        Returns
        -------
        ForagingState
            The copy.
        """
        return ForagingState(self.frog.copy(), self.prey.copy(), self.rng.copy())


class Percept(NamedTuple):
    """An observation symbol decoded into its fields.

    Parameters
    ----------
    dist : int
        0 near, 1 mid, 2 far (also: no prey in range).
    zone : int
        0 centre, 1 off-centre (also: no prey in range).
    second : int
        1 if a second prey is in range.
    energy : int
        0 low, 1 mid, 2 high.
    prey_type : int, default 0
        The closest prey's type (dynamic world).
    """

    dist: int     # 0 near, 1 mid, 2 far (also: no prey in range)
    zone: int     # 0 centre, 1 off-centre (also: no prey in range)
    second: int   # 1 if a second prey is in range
    energy: int   # 0 low, 1 mid, 2 high
    prey_type: int = 0


def encode_observation(dist: int, zone: int, second: int, energy: int, prey_type: int = 0) -> int:
    """``dist + 3 zone + 6 second + 12 energy + 36 prey_type``.

    Parameters
    ----------
    dist, zone, second, energy, prey_type : int
        The fields of :class:`Percept` (``dist < 3``, ``zone < 2``, ``second < 2``,
        ``energy < 3``).

    Returns
    -------
    int
        The observation symbol.

    Raises
    ------
    ValidationError
        If a field is out of range.

    Examples
    --------
    >>> from ctxfilter.envs.foraging import decode_observation, encode_observation
    >>> encode_observation(dist=0, zone=0, second=1, energy=2)
    30
    >>> decode_observation(30)
    Percept(dist=0, zone=0, second=1, energy=2, prey_type=0)
    """
    for name, v, hi in (("dist", dist, 3), ("zone", zone, 2), ("second", second, 2), ("energy", energy, 3)):
        v = V.integer(v, name, "encode_observation", minimum=0)
        if v >= hi:
            raise ValidationError(f"The {name!r} parameter of encode_observation must be < {hi}; got {v}.")
    prey_type = V.integer(prey_type, "prey_type", "encode_observation", minimum=0)
    return int(dist + 3 * zone + 6 * second + 12 * energy + 36 * prey_type)


def decode_observation(obs: int) -> Percept:
    """The inverse of :func:`encode_observation`.

    Parameters
    ----------
    obs : int
        An observation symbol (``>= 0``).

    Returns
    -------
    Percept
        Its fields.
    """
    o = V.integer(obs, "obs", "decode_observation", minimum=0)
    return Percept(o % 3, (o // 3) % 2, (o // 6) % 2, (o // 12) % 3, o // 36)


def _params(world) -> ForagingParams:
    return ForagingParams.for_world(world)


def empty_state(p: ForagingParams) -> ForagingState:
    return ForagingState(np.zeros(N_FROG), np.zeros((p.n_prey, N_PREY_COLS)), np.zeros(1, dtype=np.uint64))


def _u64(seed, name, owner) -> np.uint64:
    s = V.integer(seed, name, owner, minimum=0)
    if s >= 2 ** 64:
        raise ValidationError(f"The {name!r} parameter of {owner} must be < 2**64; got {s}.")
    return np.uint64(s)


def initial_state(world: str | ForagingParams, rng_seed: int) -> ForagingState:
    """A fresh trial drawn by the core's generator started at ``rng_seed`` (an int < 2**64).

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The world.
    rng_seed : int
        Start state of the world core's splitmix64 generator.

    Returns
    -------
    ForagingState
        The state after the reset.
    """
    p = _params(world)
    st = empty_state(p)
    st.rng[0] = _u64(rng_seed, "rng_seed", "initial_state")
    par, types = p.packed
    reset_kernel(par, types, st.rng, st.frog, st.prey)
    return st


def make_state(world: str | ForagingParams, *, frog_xy: ArrayLike, heading: int = 0, energy: float | None = None, prey_xy: ArrayLike,
               prey_types: ArrayLike | None = None, prey_alive: ArrayLike | None = None, steps: int = 0,
               eaten_value: float = 0.0, rng_seed: int = 0) -> ForagingState:
    """Construct a state by hand (tests, figures, what-if analyses).

    ``prey_xy`` is ``(n_prey, 2)`` with ``n_prey`` = the world's prey count; give
    ``prey_alive`` to place fewer living prey.  ``prey_types`` defaults to the world's
    own type layout (``count`` prey of type 0, then type 1, ...).  Positions are wrapped
    onto the torus.

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The world.
    frog_xy : array_like, shape (2,)
        The frog's position.
    heading : int, default 0
        Its heading index.
    energy : float, optional
        Its energy (default: the world's ``energy_start``).
    prey_xy : array_like, shape (n_prey, 2)
        The prey's positions.
    prey_types : array_like of int, shape (n_prey,), optional
        Their types.
    prey_alive : array_like of bool, shape (n_prey,), optional
        Which prey are alive (default: all).
    steps : int, default 0
        Steps already taken.
    eaten_value : float, default 0.0
        Value already eaten.
    rng_seed : int, default 0
        Start state of the core's generator.

    Returns
    -------
    ForagingState
        The state.

    Raises
    ------
    ValidationError
        If a shape or value does not fit the world.
    """
    p = _params(world)
    owner = "make_state"
    st = empty_state(p)
    xy = V.float_array(frog_xy, "frog_xy", owner, shape=(2,))
    pxy = V.float_array(prey_xy, "prey_xy", owner, shape=(p.n_prey, 2))
    h = V.integer(heading, "heading", owner, minimum=0)
    if h >= p.n_headings:
        raise ValidationError(f"The 'heading' parameter of {owner} must be < n_headings ({p.n_headings}); got {h}.")
    e = p.energy_start if energy is None else V.positive_float(energy, "energy", owner, allow_zero=True)
    if e > p.energy_max:
        raise ValidationError(f"The 'energy' parameter of {owner} must be <= energy_max ({p.energy_max}); got {e}.")
    default_types = np.repeat(np.arange(p.n_types), [t.count for t in p.prey])
    if prey_types is None:
        types = default_types
    else:
        types = np.asarray(prey_types)
        if types.shape != (p.n_prey,) or not np.issubdtype(types.dtype, np.integer) or \
                types.min() < 0 or types.max() >= p.n_types:
            raise ValidationError(f"The 'prey_types' parameter of {owner} must be {p.n_prey} integers in "
                                  f"[0, {p.n_types}); got {types!r}.")
    alive = np.ones(p.n_prey, bool) if prey_alive is None else np.asarray(prey_alive, dtype=bool)
    if alive.shape != (p.n_prey,):
        raise ValidationError(f"The 'prey_alive' parameter of {owner} must have shape ({p.n_prey},); "
                              f"got {alive.shape}.")
    L = p.arena
    st.frog[F_X], st.frog[F_Y] = _wrap_array(xy, L)
    st.frog[F_H] = h
    st.frog[F_E] = e
    st.frog[F_T] = V.integer(steps, "steps", owner, minimum=0)
    st.frog[F_EATEN] = V.positive_float(eaten_value, "eaten_value", owner, allow_zero=True)
    st.frog[F_TOTAL] = p.total_value
    st.frog[F_ATE] = -1.0
    st.prey[:, Q_X] = _wrap_array(pxy[:, 0], L)
    st.prey[:, Q_Y] = _wrap_array(pxy[:, 1], L)
    st.prey[:, Q_TYPE] = types
    st.prey[:, Q_ALIVE] = alive
    st.rng[0] = _u64(rng_seed, "rng_seed", owner)
    return st


def _wrap_array(x, L) -> np.ndarray:
    """``x mod L`` in [0, L) (``np.mod`` of a tiny negative number rounds to ``L``)."""
    v = np.mod(x, L)
    return np.where(v >= L, v - L, v)


def _check_state(p: ForagingParams, state, owner: str) -> None:
    """``state`` is a ForagingState of this world: its arrays' shapes and its prey types."""
    if not isinstance(state, ForagingState):
        raise ParameterTypeError(f"The 'state' parameter of {owner} must be a ForagingState; got "
                                 f"{type(state).__name__}.")
    ok = (isinstance(state.frog, np.ndarray) and state.frog.shape == (10,) and state.frog.dtype == np.float64
          and isinstance(state.prey, np.ndarray) and state.prey.shape == (p.n_prey, 5)
          and state.prey.dtype == np.float64 and isinstance(state.rng, np.ndarray) and state.rng.shape == (1,)
          and state.rng.dtype == np.uint64)
    if not ok:
        raise ValidationError(f"The 'state' parameter of {owner} is not a state of the {p.world!r} world (frog (10,), "
                              f"prey ({p.n_prey}, 5), rng (1,) uint64); got frog {np.shape(state.frog)}, prey "
                              f"{np.shape(state.prey)}, rng {np.shape(state.rng)}.")
    types = state.prey[:, Q_TYPE]
    if not (np.all(types >= 0) and np.all(types < p.n_types) and np.all(types == np.round(types))):
        raise ValidationError(f"The 'state' parameter of {owner} holds prey types {sorted(set(types.tolist()))}; "
                              f"the {p.world!r} world has {p.n_types} (a state of another world?).")


def observe(world: str | ForagingParams, state: ForagingState) -> int:
    """The observation symbol the frog receives in ``state``.

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The world.
    state : ForagingState
        The state.

    Returns
    -------
    int
        The observation symbol.
    """
    p = _params(world)
    _check_state(p, state, "observe")
    par, types = p.packed
    return int(observe_kernel(par, types, state.frog, state.prey))


def step(world: str | ForagingParams, state: ForagingState, action: int) -> tuple[ForagingState, float, bool, bool]:
    """Pure transition: ``(new_state, reward, terminated, truncated)``; ``state`` is not changed.

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The world.
    state : ForagingState
        A running state.
    action : int
        0 turn left, 1 turn right, 2 hop, 3 strike, 4 rest.

    Returns
    -------
    new_state : ForagingState
        The state after the step.
    reward : float
        The value eaten.
    terminated, truncated : bool
        The trial ended (starved or cleared) / hit ``max_steps``.

    Raises
    ------
    ValidationError
        If the state is not running or the action is out of range.
    """
    p = _params(world)
    _check_state(p, state, "step")
    a = _action(action, "step")
    if int(state.frog[F_STATUS]) != S_RUNNING:
        raise ValidationError(f"The 'state' parameter of step must be a running state; got status "
                              f"{state.status!r} (the trial is over).")
    new = state.copy()
    par, types = p.packed
    r = step_kernel(par, types, new.rng, new.frog, new.prey, a)
    status = int(new.frog[F_STATUS])
    return new, float(r), status in (S_STARVED, S_CLEARED), status == S_TRUNCATED


def _action(action, owner) -> int:
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (numbers.Integral, np.integer)):
        if isinstance(action, np.ndarray) and action.shape == () and np.issubdtype(action.dtype, np.integer):
            action = int(action)
        else:
            raise ParameterTypeError(f"The 'action' parameter of {owner} must be an integer in [0, {N_ACTIONS}); "
                                     f"got {action!r} ({type(action).__name__}).")
    a = int(action)
    if not 0 <= a < N_ACTIONS:
        raise ValidationError(f"The 'action' parameter of {owner} must be in [0, {N_ACTIONS}) "
                              f"({', '.join(ACTIONS)}); got {a}.")
    return a


# ----------------------------------------------------------------------------- performance
def performance_index(eaten_value: Any, total_value: float | None = None) -> float:
    """A trial's performance: the fraction of the prey value present at the start that was eaten.

    Accepts numbers, or an ``info`` dict / :class:`ForagingState` as the first argument
    (then ``total_value`` may be omitted).

    Parameters
    ----------
    eaten_value : float or dict or ForagingState
        The value eaten, or an ``info`` dict / state holding it.
    total_value : float, optional
        The value present at the start (read from the first argument when omitted).

    Returns
    -------
    float
        ``eaten_value / total_value`` in ``[0, 1]``.
    """
    if isinstance(eaten_value, dict):
        if "state" in eaten_value:
            eaten_value = eaten_value["state"]
        else:
            return performance_index(eaten_value["eaten_value"], eaten_value["total_value"])
    if isinstance(eaten_value, ForagingState):
        return performance_index(eaten_value.eaten_value, eaten_value.total_value)
    e = V.positive_float(eaten_value, "eaten_value", "performance_index", allow_zero=True)
    t = V.positive_float(total_value, "total_value", "performance_index")
    if e > t * (1 + 1e-12):
        raise ValidationError(f"The 'eaten_value' parameter of performance_index must be <= total_value ({t}); "
                              f"got {e}.")
    return min(1.0, e / t)


class PerformanceSummary(NamedTuple):
    """Mean performance of ``n`` trials with a two-sided Student-t confidence interval.

    Parameters
    ----------
    mean : float
        Mean performance.
    ci_low, ci_high : float
        The confidence interval.
    std : float
        Sample standard deviation.
    n : int
        Number of trials.
    level : float, default 0.95
        Confidence level.
    """

    mean: float
    ci_low: float
    ci_high: float
    std: float
    n: int
    level: float = 0.95

    def __str__(self):
        return (f"{self.mean:.3f} (95% CI {self.ci_low:.3f}-{self.ci_high:.3f}, sd {self.std:.3f}, n={self.n})"
                if self.level == 0.95 else
                f"{self.mean:.3f} ({100 * self.level:g}% CI {self.ci_low:.3f}-{self.ci_high:.3f}, n={self.n})")


def summarize_performance(perf: ArrayLike, level: float = 0.95) -> PerformanceSummary:
    """Mean and ``level`` confidence interval (mean ± t·sd/√n) of per-trial performances.

    Parameters
    ----------
    perf : array_like, shape (n,)
        Per-trial performances (``n >= 2``).
    level : float, default 0.95
        Confidence level in ``(0, 1)``.

    Returns
    -------
    PerformanceSummary
        Mean, interval, standard deviation, ``n`` and level.

    Raises
    ------
    ValidationError
        If there are fewer than two trials or ``level`` is out of range.
    """
    x = V.float_array(perf, "perf", "summarize_performance", ndim=1)
    if x.size < 2:
        raise ValidationError(f"The 'perf' parameter of summarize_performance needs at least 2 trials; got {x.size}.")
    lv = V.positive_float(level, "level", "summarize_performance")
    if lv >= 1:
        raise ValidationError(f"The 'level' parameter of summarize_performance must be in (0, 1); got {level!r}.")
    from scipy import stats

    m = float(x.mean())
    sd = float(x.std(ddof=1))
    half = float(stats.t.ppf(0.5 + lv / 2, x.size - 1)) * sd / math.sqrt(x.size)
    return PerformanceSummary(m, m - half, m + half, sd, int(x.size), lv)


# ----------------------------------------------------------------------------- batched evaluation
def episode_seeds(seed: int | np.random.Generator, n_episodes: int) -> np.ndarray:
    """``n_episodes`` reset seeds drawn from ``numpy.random.default_rng(seed)`` (int64 in [0, 2**31)).

    Parameters
    ----------
    seed : int or numpy.random.Generator
        Root seed.
    n_episodes : int
        Number of seeds (``>= 0``).

    Returns
    -------
    numpy.ndarray of int64, shape (n_episodes,)
        The reset seeds.
    """
    n = V.integer(n_episodes, "n_episodes", "episode_seeds", minimum=0)
    return V.rng_from(seed, "seed", "episode_seeds").integers(0, 2 ** 31, size=n, dtype=np.int64)


def _core_seed(np_random: np.random.Generator) -> np.uint64:
    """The core generator's start state for a trial, drawn from the env's ``np_random``."""
    return np.uint64(np_random.integers(0, 2 ** 63, dtype=np.int64))


def _core_seeds_for(reset_seeds) -> np.ndarray:
    out = np.empty(len(reset_seeds), dtype=np.uint64)
    for i, s in enumerate(reset_seeds):
        out[i] = _core_seed(seeding.np_random(int(s))[0])
    return out


class RolloutResult(NamedTuple):
    """Per-episode results of :func:`rollout_table` / :func:`rollout_greedy`.

    Parameters
    ----------
    performance : numpy.ndarray, shape (n,)
        Performance of each episode, in ``[0, 1]``.
    length : numpy.ndarray of int64, shape (n,)
        Primitive steps of each episode.
    status : numpy.ndarray of int64, shape (n,)
        Final status, an index into ``STATUS``.
    seeds : numpy.ndarray of int64, shape (n,)
        The reset seeds (``env.reset(seed=s)`` reproduces episode ``i``).
    """

    performance: np.ndarray   # (n,) float64 in [0, 1]
    length: np.ndarray        # (n,) int64 primitive steps
    status: np.ndarray        # (n,) int64 index into STATUS
    seeds: np.ndarray         # (n,) the reset seeds (env.reset(seed=s) reproduces episode i)

    def summary(self, level: float = 0.95) -> PerformanceSummary:
        """Mean performance with its confidence interval.

        Parameters
        ----------
        level : float, default 0.95
            Confidence level.

        Returns
        -------
        PerformanceSummary
            :func:`summarize_performance` of the episodes' performances.
        """
        return summarize_performance(self.performance, level)


def rollout_table(action_table: ArrayLike, world: str | ForagingParams, n_episodes: int | None = None,
                  seed: int | np.random.Generator = 0, *, seeds: ArrayLike | None = None) -> RolloutResult:
    """Run a fixed observation -> action table for many episodes in one jitted loop.

    Episode ``i`` is exactly what ``ForagingEnv(world).reset(seed=seeds[i])`` followed
    by ``env.step(action_table[obs])`` until the end would produce.  ``seeds`` defaults
    to :func:`episode_seeds` ``(seed, n_episodes)``.

    Parameters
    ----------
    action_table : array_like of int, shape (n_observations,)
        The action of each observation symbol.
    world : {"static", "dynamic"} or ForagingParams
        The world.
    n_episodes : int, optional
        Number of episodes (with ``seed``; not with ``seeds``).
    seed : int or numpy.random.Generator, default 0
        Root of :func:`episode_seeds`.
    seeds : array_like of int, shape (n,), optional
        The reset seeds themselves (episode ``i`` is ``env.reset(seed=seeds[i])``).

    Returns
    -------
    RolloutResult
        Per-episode performance, length, status and seeds.
    """
    p = _params(world)
    owner = "rollout_table"
    table = np.asarray(action_table)
    if table.shape != (p.n_observations,) or not np.issubdtype(table.dtype, np.integer):
        raise ValidationError(f"The 'action_table' parameter of {owner} must be {p.n_observations} integer actions; "
                              f"got shape {table.shape} and dtype {table.dtype}.")
    if table.min() < 0 or table.max() >= N_ACTIONS:
        raise ValidationError(f"The 'action_table' parameter of {owner} must hold actions in [0, {N_ACTIONS}); "
                              f"got values from {table.min()} to {table.max()}.")
    if seeds is None:
        if n_episodes is None:
            raise ValidationError(f"{owner} needs 'n_episodes' (or explicit 'seeds').")
        seeds = episode_seeds(seed, n_episodes)
    seeds = np.asarray(seeds, dtype=np.int64)
    core = _core_seeds_for(seeds)
    n = seeds.size
    st = empty_state(p)
    par, types = p.packed
    perf = np.empty(n)
    length = np.empty(n, np.int64)
    status = np.empty(n, np.int64)
    _rollout_kernel(par, types, core, np.ascontiguousarray(table, dtype=np.int64), st.frog, st.prey, st.rng,
                    perf, length, status)
    return RolloutResult(perf, length, status, seeds)


def oracle_action(world: str | ForagingParams, state: ForagingState, empty_hops: int = 0, search_every: int = 5) -> int:
    """The action of the full-state oracle in ``state`` (the jitted ``oracle_kernel``): not a policy the
    frog can run — it sees every prey's position — but the upper reference of the tables.

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The world.
    state : ForagingState
        The full state.
    empty_hops : int, default 0
        Consecutive hops with nothing in range so far.
    search_every : int, default 5
        Turn after this many empty hops (0: never).

    Returns
    -------
    int
        The action.
    """
    p = _params(world)
    e = V.integer(empty_hops, "empty_hops", "oracle_action", minimum=0)
    k = V.integer(search_every, "search_every", "oracle_action", minimum=0)
    par, _ = p.packed
    return int(oracle_kernel(par, state.frog, state.prey, e, k))


def rollout_oracle(world: str | ForagingParams, n_episodes: int | None = None, seed: int | np.random.Generator = 0, *,
                   seeds: ArrayLike | None = None, search_every: int = 5) -> RolloutResult:
    """Run the full-state oracle for many trials (same trials as :func:`rollout_table` for the same seeds).

    It turns the short way towards the closest prey in range, hops towards it when it is
    centred, strikes when it is also near.  With nothing in range it hops and, with
    ``search_every = k > 0`` (default 5; the *searching* oracle), turns left once after
    every ``k`` consecutive empty hops; ``search_every=0`` hops straight on (the first
    reconstruction's oracle, which starves on a straight line through an empty pond).

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The world.
    n_episodes : int, optional
        Number of episodes (with ``seed``; not with ``seeds``).
    seed : int or numpy.random.Generator, default 0
        Root of :func:`episode_seeds`.
    seeds : array_like of int, shape (n,), optional
        The reset seeds themselves (episode ``i`` is ``env.reset(seed=seeds[i])``).
    search_every : int, default 5
        See above.

    Returns
    -------
    RolloutResult
        Per-episode results.
    """
    p = _params(world)
    owner = "rollout_oracle"
    k = V.integer(search_every, "search_every", owner, minimum=0)
    if seeds is None:
        if n_episodes is None:
            raise ValidationError(f"{owner} needs 'n_episodes' (or explicit 'seeds').")
        seeds = episode_seeds(seed, n_episodes)
    seeds = np.asarray(seeds, dtype=np.int64)
    core = _core_seeds_for(seeds)
    n = seeds.size
    st = empty_state(p)
    par, types = p.packed
    perf = np.empty(n)
    length = np.empty(n, np.int64)
    status = np.empty(n, np.int64)
    _oracle_rollout_kernel(par, types, core, k, st.frog, st.prey, st.rng, perf, length, status)
    return RolloutResult(perf, length, status, seeds)


def greedy_table(q_table: ArrayLike) -> np.ndarray:
    """Greedy action per state of a Q-table (ties: the lowest action index).

    Parameters
    ----------
    q_table : array_like, shape (n_states, n_actions)
        The Q-table.

    Returns
    -------
    numpy.ndarray of int64, shape (n_states,)
        ``argmax_a Q[s, a]``.
    """
    q = V.float_array(q_table, "q_table", "greedy_table", ndim=2)
    return np.argmax(q, axis=1).astype(np.int64)


def rollout_greedy(q_table: Any, world: str | ForagingParams, n_episodes: int | None = None,
                   seed: int | np.random.Generator = 0, *, seeds: ArrayLike | None = None) -> RolloutResult:
    """Evaluate the greedy policy of ``q_table`` (no exploration) over many trials.

    ``q_table`` is an ``(n_observations, 5)`` array, or any object with an
    ``action_table(n_states)`` method (e.g. :class:`ctxfilter.rl.GreedyPolicy`).

    Parameters
    ----------
    q_table : array_like, shape (n_observations, 5), or GreedyPolicy
        The Q-table (or an object with ``action_table``).
    world : {"static", "dynamic"} or ForagingParams
        The world.
    n_episodes : int, optional
        Number of episodes (with ``seed``; not with ``seeds``).
    seed : int or numpy.random.Generator, default 0
        Root of :func:`episode_seeds`.
    seeds : array_like of int, shape (n,), optional
        The reset seeds themselves (episode ``i`` is ``env.reset(seed=seeds[i])``).

    Returns
    -------
    RolloutResult
        Per-episode results.
    """
    p = _params(world)
    if hasattr(q_table, "action_table"):
        table = q_table.action_table(p.n_observations)
    else:
        q = V.float_array(q_table, "q_table", "rollout_greedy", shape=(p.n_observations, N_ACTIONS))
        table = greedy_table(q)
    return rollout_table(table, p, n_episodes, seed, seeds=seeds)


# ----------------------------------------------------------------------------- rendering
_TYPE_COLOURS = np.array([[120, 60, 20], [40, 40, 40], [200, 140, 0], [150, 0, 150], [0, 90, 200]], np.uint8)
_TYPE_MPL = ["#783c14", "#282828", "#c88c00", "#960096", "#005ac8"]


def render_frame(world: str | ForagingParams, state: ForagingState, size: int = 384) -> np.ndarray:
    """A top-down ``(size, size + bar, 3)`` uint8 picture of ``state``.

    Pond (pale blue), the frog's neighbourhood shaded by distance level with the centre
    sector lighter, prey as discs coloured by type, the frog as a green disc with a
    line along its heading, and an energy bar along the top (red/amber/green by level).

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The world.
    state : ForagingState
        The state to draw.
    size : int, default 384
        Side of the pond in pixels.

    Returns
    -------
    numpy.ndarray of uint8, shape (size, size + bar, 3)
        The RGB picture.
    """
    p = _params(world)
    size = V.integer(size, "size", "render_frame", minimum=32)
    L = p.arena
    bar = max(4, size // 40)
    scale = size / L
    c = (np.arange(size) + 0.5) / scale
    X = c[None, :]
    Y = (L - c)[:, None]          # row 0 is the top of the pond
    img = np.empty((size + bar, size, 3), np.uint8)
    img[:] = (205, 228, 240)
    pond = img[bar:]
    fx, fy = state.frog[F_X], state.frog[F_Y]
    dx = (X - fx + L / 2) % L - L / 2
    dy = (Y - fy + L / 2) % L - L / 2
    r = np.hypot(dx, dy)
    th = 2 * math.pi * state.frog[F_H] / p.n_headings
    along = dx * math.cos(th) + dy * math.sin(th)
    side = -dx * math.sin(th) + dy * math.cos(th)
    bearing = np.arctan2(np.abs(side), along)
    centre = bearing <= p.centre_half_angle
    for radius, shade in ((p.perception, (180, 215, 190)), (p.mid, (160, 205, 170)), (p.near, (140, 195, 150))):
        m = r <= radius
        pond[m] = shade
        pond[m & centre] = np.minimum(np.array(shade) + 30, 255)
    px = 1.0 / scale
    for radius in (p.near, p.mid, p.perception):
        pond[np.abs(r - radius) < 0.6 * px] = (90, 130, 100)
    edge = (r <= p.perception) & (np.abs(bearing - p.centre_half_angle) * np.maximum(r, px) < 0.6 * px)
    pond[edge] = (90, 130, 100)
    for i in range(state.prey.shape[0]):
        if state.prey[i, Q_ALIVE] == 0.0:
            continue
        qx = (X - state.prey[i, Q_X] + L / 2) % L - L / 2
        qy = (Y - state.prey[i, Q_Y] + L / 2) % L - L / 2
        colour = _TYPE_COLOURS[int(state.prey[i, Q_TYPE]) % len(_TYPE_COLOURS)]
        pond[qx * qx + qy * qy <= 0.35 ** 2] = colour
    pond[r <= 0.5] = (30, 140, 40)
    t = np.clip(along, 0.0, 1.1)
    seg = (along >= 0) & (along <= 1.1) & (np.hypot(along - t, side) <= 0.12)
    pond[seg] = (10, 60, 15)
    frac = min(1.0, max(0.0, state.frog[F_E] / p.energy_max))
    lev = 0 if state.frog[F_E] < p.energy_max / 3 else (1 if state.frog[F_E] < 2 * p.energy_max / 3 else 2)
    img[:bar] = (60, 60, 60)
    img[:bar, : int(round(frac * size))] = [(200, 40, 30), (230, 160, 0), (40, 170, 60)][lev]
    return img


def _atomic_png(path, write) -> None:
    atomic_write(path, write, ".png")


def save_frame_png(path: str | os.PathLike[str], world: str | ForagingParams, state: ForagingState, size: int = 384) -> None:
    """Write :func:`render_frame` of ``state`` to a PNG file.

    Parameters
    ----------
    path : str or os.PathLike
        Destination (written atomically).
    world : {"static", "dynamic"} or ForagingParams
        The world.
    state : ForagingState
        The state to draw.
    size : int, default 384
        Side of the pond in pixels.
    """
    img = render_frame(world, state, size)

    def write(tmp):
        require("matplotlib.image", "save_frame_png").imsave(tmp, img, format="png")
    _atomic_png(path, write)


def record_trial(world: str | ForagingParams, policy: Callable[[int], int], seed: int | None = None, *,
                 max_steps: int | None = None) -> list[ForagingState]:
    """Run one trial with ``policy`` (a callable obs -> action) and return every state.

    ``seed`` is the reset seed (as in ``env.reset(seed=...)``).  The list holds the
    state after the reset and after each step.

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The world.
    policy : callable
        ``policy(obs) -> action``.
    seed : int, optional
        The reset seed.
    max_steps : int, optional
        Step cap (default: the world's).

    Returns
    -------
    list of ForagingState
        The states, the reset state first.
    """
    p = _params(world)
    if not callable(policy):
        raise ParameterTypeError(f"The 'policy' parameter of record_trial must be callable (obs -> action); "
                                 f"got {type(policy).__name__}.")
    env = ForagingEnv(p)
    obs, info = env.reset(seed=seed)
    states = [info["state"]]
    limit = p.max_steps if max_steps is None else V.integer(max_steps, "max_steps", "record_trial", minimum=1)
    for _ in range(limit):
        obs, _, term, trunc, info = env.step(policy(obs))
        states.append(info["state"])
        if term or trunc:
            break
    return states


def _unwrapped_path(xy: np.ndarray, L: float) -> list[np.ndarray]:
    """Split a torus trajectory into segments that do not jump across the pond."""
    if len(xy) == 0:
        return []
    jumps = np.nonzero(np.any(np.abs(np.diff(xy, axis=0)) > L / 2, axis=1))[0]
    return np.split(xy, jumps + 1)


def save_trial_png(path: str | os.PathLike[str], world: str | ForagingParams, states: Sequence[ForagingState], *,
                   title: str | None = None, frames: int = 4, dpi: int = 100) -> None:
    """Save a figure of a whole trial: a trajectory plot plus a strip of ``frames`` rendered frames.

    Left panel: the pond with the frog's path (wrapping on the torus is drawn as breaks),
    the start (o) and end (>) of the path, every prey's path coloured by type, and a
    cross where a prey was eaten.  Right: energy over time with the level thresholds and
    a mark at every meal.  Bottom row: frames at evenly spaced times.

    Parameters
    ----------
    path : str or os.PathLike
        Destination (written atomically).
    world : {"static", "dynamic"} or ForagingParams
        The world.
    states : sequence of ForagingState
        The trial (from :func:`record_trial`).
    title : str, optional
        The figure's title.
    frames : int, default 4
        Number of rendered frames in the bottom row.
    dpi : int, default 100
        Resolution.
    """
    p = _params(world)
    states = list(states)
    if not states or not all(isinstance(s, ForagingState) for s in states):
        raise ParameterTypeError("The 'states' parameter of save_trial_png must be a non-empty list of "
                                 "ForagingState (e.g. from record_trial).")
    frames = V.integer(frames, "frames", "save_trial_png", minimum=0)
    FigureCanvasAgg = require("matplotlib.backends.backend_agg", "save_trial_png").FigureCanvasAgg
    Figure = require("matplotlib.figure", "save_trial_png").Figure

    L = p.arena
    rows = 2 if frames else 1
    fig = Figure(figsize=(10, 7.6 if frames else 4.6), dpi=dpi)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(rows, max(frames, 2), height_ratios=[1.3, 1][:rows])
    ax = fig.add_subplot(gs[0, : max(frames, 2) // 2])
    ax2 = fig.add_subplot(gs[0, max(frames, 2) // 2:])
    frog = np.array([s.frog for s in states])
    prey = np.array([s.prey for s in states])
    for i in range(prey.shape[1]):
        alive = prey[:, i, Q_ALIVE] != 0
        col = _TYPE_MPL[int(prey[0, i, Q_TYPE]) % len(_TYPE_MPL)]
        idx = np.nonzero(alive)[0]
        for segm in _unwrapped_path(prey[idx][:, i, :2], L):
            ax.plot(segm[:, 0], segm[:, 1], "-", color=col, lw=1, alpha=0.6)
        ax.plot(prey[0, i, 0], prey[0, i, 1], "o", color=col, ms=6)
        if not alive[-1] and alive.any():
            last = idx[-1]
            ax.plot(prey[last, i, 0], prey[last, i, 1], "x", color="red", ms=9, mew=2)
    for segm in _unwrapped_path(frog[:, :2], L):
        ax.plot(segm[:, 0], segm[:, 1], "-", color="green", lw=1.5)
    ax.plot(frog[0, 0], frog[0, 1], "o", mfc="none", mec="green", ms=9, mew=2)
    th = 2 * math.pi * frog[-1, F_H] / p.n_headings
    ax.plot(frog[-1, 0], frog[-1, 1], marker=(3, 0, math.degrees(th) - 90), color="green", ms=10)
    ax.set_xlim(0, L)
    ax.set_ylim(0, L)
    ax.set_aspect("equal")
    names = ", ".join(f"{t.name} ({_TYPE_MPL[k % len(_TYPE_MPL)]})" for k, t in enumerate(p.prey))
    last = states[-1]
    ax.set_title(title or f"{p.world} world: {last.steps} steps, {last.status}, "
                          f"performance {performance_index(last):.2f}", fontsize=9)
    ax.set_xlabel(f"prey: {names}; x = eaten", fontsize=7)
    t = frog[:, F_T]
    ax2.plot(t, frog[:, F_E], color="black")
    for lv in (p.energy_max / 3, 2 * p.energy_max / 3):
        ax2.axhline(lv, color="grey", ls=":", lw=1)
    meals = frog[:, F_EVENT] == EV_ATE
    ax2.plot(t[meals], frog[meals, F_E], "v", color="red", label="meal")
    ax2.set_xlabel("step")
    ax2.set_ylabel("energy")
    ax2.set_ylim(0, p.energy_max * 1.05)
    ax2.legend(fontsize=7, loc="upper right")
    if frames:
        picks = np.unique(np.linspace(0, len(states) - 1, frames).round().astype(int))
        for k, j in enumerate(picks):
            a = fig.add_subplot(gs[1, k])
            a.imshow(render_frame(p, states[j], 192))
            a.set_title(f"step {states[j].steps}", fontsize=8)
            a.set_xticks([])
            a.set_yticks([])
    fig.tight_layout()
    _atomic_png(path, lambda tmp: fig.savefig(tmp, format="png"))


# ----------------------------------------------------------------------------- the environment
class ForagingEnv(gym.Env):
    """The foraging world as a ``gymnasium.Env``.

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        ``"static"``: 6 stationary prey, ``Discrete(36)`` observations.  ``"dynamic"``:
        2 beetles (crawl, freeze near the frog; value 1), 2 flies (erratic, dodge strikes;
        value 2), 2 crickets (flee a hopping frog; value 3), ``Discrete(108)``.
    render_mode : {None, "rgb_array"}
        What :meth:`render` returns.

    Attributes
    ----------
    action_space : Discrete(5)
        0 turn left, 1 turn right, 2 hop, 3 strike, 4 rest.
    observation_space : Discrete(36) or Discrete(108)
        See the module docstring.

    ``info`` (every step): ``energy``, ``energy_level``, ``steps``, ``event`` ("none",
    "ate", "missed", "dodged"), ``eaten`` (prey type eaten this step, or -1),
    ``eaten_value``, ``total_value``, ``status`` and ``state`` (a copy of the full
    :class:`ForagingState`, for evaluation only); at the end of a trial also
    ``performance`` (the performance index in [0, 1]).

    Raises
    ------
    ValidationError
        If ``world`` or ``render_mode`` is unknown.

    Examples
    --------
    >>> from ctxfilter.envs import ForagingEnv
    >>> env = ForagingEnv("static")
    >>> obs, info = env.reset(seed=0)
    >>> int(env.observation_space.n), 0 <= obs < 36
    (36, True)
    >>> obs, reward, terminated, truncated, info = env.step(2)     # hop
    >>> sorted(k for k in info if k != "state")[:4]
    ['eaten', 'eaten_value', 'energy', 'energy_level']
    """

    observation_space: spaces.Discrete

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}

    def __init__(self, world: str | ForagingParams = "static", *, render_mode: str | None = None) -> None:
        self.params = _params(world)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValidationError(f"The 'render_mode' parameter of ForagingEnv must be None or 'rgb_array'; "
                                  f"got {render_mode!r}.")
        self.render_mode = render_mode
        self.world = self.params.world
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = spaces.Discrete(self.params.n_observations)
        self._par, self._types = self.params.packed
        self._e_low = float(self._par[P_E_LOW])
        self._e_high = float(self._par[P_E_HIGH])
        self._state = empty_state(self.params)
        self._running = False

    # ------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[int, dict]:
        """Start a trial in a new random world.

        Parameters
        ----------
        seed : int, optional
            Seeds the env's ``np_random`` (Gymnasium's rule: only when given).
        options : dict, optional
            Unused (Gymnasium's signature).

        Returns
        -------
        observation : int
            The first observation.
        info : dict
            See the class docstring.
        """
        if seed is not None:      # gymnasium's own error is less clear (and it refuses NumPy integers)
            seed = V.integer(seed, "seed", "ForagingEnv.reset", minimum=0)
        super().reset(seed=seed)
        st = self._state
        st.rng[0] = _core_seed(self.np_random)
        reset_kernel(self._par, self._types, st.rng, st.frog, st.prey)
        self._running = True
        return int(observe_kernel(self._par, self._types, st.frog, st.prey)), self._info()

    def step(self, action: int) -> tuple[int, float, bool, bool, dict]:
        """One primitive step of the frog.

        Parameters
        ----------
        action : int
            0 turn left, 1 turn right, 2 hop, 3 strike, 4 rest.

        Returns
        -------
        observation : int
            The next observation.
        reward : float
            The value eaten this step.
        terminated : bool
            The frog starved or the pond is cleared.
        truncated : bool
            ``max_steps`` reached.
        info : dict
            See the class docstring (``performance`` at the end of a trial).

        Raises
        ------
        ValidationError
            If ``action`` is not in ``[0, 5)``.
        ResetNeededError
            Before :meth:`reset` or after the trial ended (a :class:`~ctxfilter.ValidationError`
            and a ``gymnasium.error.ResetNeeded``).
        """
        if not self._running:
            raise ResetNeededError("ForagingEnv.step was called before reset or after the trial ended; "
                                   "call reset() first.")
        if type(action) is not int:
            action = _action(action, "ForagingEnv.step")
        elif not 0 <= action < N_ACTIONS:
            raise ValidationError(f"The 'action' parameter of ForagingEnv.step must be in [0, {N_ACTIONS}) "
                                  f"({', '.join(ACTIONS)}); got {action}.")
        st = self._state
        reward, obs = env_step_kernel(self._par, self._types, st.rng, st.frog, st.prey, action)
        info = self._info()
        status = info["status"]
        terminated = status == "starved" or status == "cleared"
        truncated = status == "truncated"
        if terminated or truncated:
            self._running = False
            info["performance"] = info["eaten_value"] / info["total_value"]
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """Draw the current state.

        Returns
        -------
        numpy.ndarray of uint8, shape (H, W, 3), or None
            An RGB frame with ``render_mode="rgb_array"``, else ``None``.
        """
        if self.render_mode == "rgb_array":
            return render_frame(self.params, self._state)
        return None

    # ------------------------------------------------------------ helpers
    def _info(self) -> dict:
        st = self._state
        f = st.frog
        fl = f.tolist()
        e = fl[F_E]
        ate = int(fl[F_ATE])
        return {
            "energy": e,
            "energy_level": 0 if e < self._e_low else (1 if e < self._e_high else 2),
            "steps": int(fl[F_T]),
            "event": EVENTS[int(fl[F_EVENT])],
            "eaten": int(st.prey[ate, Q_TYPE]) if ate >= 0 else -1,
            "eaten_value": fl[F_EATEN],
            "total_value": fl[F_TOTAL],
            "status": STATUS[int(fl[F_STATUS])],
            # tuple.__new__ skips the NamedTuple's Python-level __new__ (a third of the cost).
            "state": _tuple_new(ForagingState, (f.copy(), st.prey.copy(), st.rng.copy())),
        }

    @property
    def state(self) -> ForagingState:
        """A copy of the current full world state."""
        return self._state.copy()

    def set_state(self, state: ForagingState) -> None:
        """Continue from a given state; the next ``step`` acts on it.

        Parameters
        ----------
        state : ForagingState
            A state of this world (e.g. one built with ``make_state``).

        Raises
        ------
        ValidationError
            If it is not a state of this world.
        """
        if not isinstance(state, ForagingState) or state.frog.shape != (N_FROG,) or \
                state.prey.shape != (self.params.n_prey, N_PREY_COLS) or state.rng.shape != (1,):
            raise ValidationError(f"The 'state' parameter of ForagingEnv.set_state must be a ForagingState of this "
                                  f"world ({self.params.n_prey} prey); got {type(state).__name__}.")
        self._state = ForagingState(np.array(state.frog, np.float64), np.array(state.prey, np.float64),
                                    np.array(state.rng, np.uint64))
        self._running = int(self._state.frog[F_STATUS]) == S_RUNNING

    def observe(self) -> int:
        """The current observation (without stepping).

        Returns
        -------
        int
            The observation symbol.
        """
        return int(observe_kernel(self._par, self._types, self._state.frog, self._state.prey))

    def __repr__(self):
        return f"ForagingEnv(world={self.world!r}, n_observations={self.params.n_observations})"
