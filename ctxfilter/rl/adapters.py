"""Gymnasium adapters: a context filter beside any environment, and controllers as options.

:class:`ContextWrapper` runs a :class:`~ctxfilter.ContextFilter` alongside an
environment driven by primitive actions and adds the context (id and set) to what the
agent observes.

:class:`OptionsWrapper` turns a set of controllers into the actions of a semi-Markov
decision problem: one step runs the chosen controller until the next *choice point* and
returns the accumulated discounted reward and the duration (``info["duration"]``, so an
SMDP learner discounts by ``γ^τ``).  Choice points (SPEC §1, step 4):

* ``"tick"`` — every primitive step;
* ``"context"`` — whenever the context set changes (the paper's proposal);
* ``"termination"`` — when the controller terminates (its ``terminated(obs)`` method
  says so) or the episode ends.

Switching controller resets the filter to the new controller's models at the current
observation (the controller is part of the state); continuing with the same controller
does not.  With ``window=W`` the filter's context is the *windowed* one (the models
consistent with the last ``W`` transitions, :class:`~ctxfilter.ContextFilter`'s
``window``) and ``"context"`` means a change of that set.  The agent's state is the context alone (``state="context"``) or the raw
observation together with the context (``state="observation+context"``, the paper's
"observations + context information"), or the raw observation alone
(``state="observation"``, the ablation without context).

Every state space is of a kind the common RL libraries take (Stable-Baselines3 among
them: ``Box``, ``Discrete``, ``MultiDiscrete``, ``MultiBinary`` or a flat ``Dict`` of
them).  ``"observation+context"`` over a ``Discrete`` (or ``MultiDiscrete``) env is a
``MultiDiscrete`` whose state is the int64 array ``[observation..., context id]``; the
tabular learners of :mod:`ctxfilter.rl` key such an array by its tuple of integers, so
the state they see is the pair ``(observation, context id)`` as before.  Over any other
env space it is a flat ``Dict`` (``"observation"`` — or the env's own Dict entries —
and ``"context_id"``).

Both wrappers check at construction that the env's observations (through ``phase``)
fit the bank: a ``Discrete`` space within a symbol bank's alphabet, points of the bank's
dimension.

Context ids come from a :class:`~ctxfilter.ContextRegistry`; they are dense integers in
order of first appearance, bounded by ``max_contexts`` (the size of the observation
space; exceeding it raises a clear error).  ``info["context_set"]`` holds the frozenset
and ``info["policy"]`` the controller the filter follows.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .. import _validate as V
from .._optional import require
from ..bank import ModelBank
from ..dwell import DwellEncoder, check_buckets
from ..errors import ParameterTypeError, ValidationError
from ..filter import ContextFilter, ContextRegistry

__all__ = ["ContextWrapper", "OptionsWrapper", "CHOICE_POINTS", "STATES"]

CHOICE_POINTS = ("tick", "context", "termination")
STATES = ("context", "observation+context", "observation")

gym: Any = require("gymnasium", "the Gymnasium adapters (ctxfilter.rl)")
spaces = require("gymnasium.spaces", "the Gymnasium adapters (ctxfilter.rl)")



def _identity(obs):
    return obs


def _probe_values(space):
    """A few observations of ``space`` to try the phase maps on, without touching its RNG."""
    if isinstance(space, spaces.Discrete):
        n = int(space.n)
        start = int(space.start)
        if n <= 65536:
            return list(range(start, start + n))
        return [start, start + n - 1]
    probe = copy.deepcopy(space)
    probe.seed(0)
    return [probe.sample()]


def _check_fit(env, bank, phases, owner):
    """The env's observations, through each policy's phase map, must be observations of the bank."""
    space = env.observation_space
    identity = all(f is _identity for f in phases.values())
    if identity:
        if bank.kind == "markov":
            if not isinstance(space, spaces.Discrete):
                raise ValidationError(f"The 'env' of {owner} must have a Discrete observation space for a symbol bank "
                                      f"(or give 'phase', an observation -> symbol map); got {space}.")
            lo, hi = int(space.start), int(space.start) + int(space.n) - 1
            if lo < 0 or hi >= bank.n_symbols:
                raise ValidationError(f"The 'env' of {owner} has observations {lo}..{hi} ({space}), outside the bank's "
                                      f"alphabet of {bank.n_symbols} symbols [0, {bank.n_symbols}); a bank fitted on "
                                      "another env, or give 'phase'.")
            return
        shape = getattr(space, "shape", None)
        if not isinstance(space, spaces.Box) or shape not in ((bank.dim,),) + (((), (1,)) if bank.dim == 1 else ()):
            raise ValidationError(f"The 'env' of {owner} must have a Box observation space of shape ({bank.dim},) for "
                                  f"this bank of {bank.dim}-D phase-space models (or give 'phase', an observation -> "
                                  f"phase point map); got {space}.")
        return
    try:
        samples = _probe_values(space)
    except Exception:           # noqa: BLE001 - a space we cannot sample: checked at reset instead
        return
    for p, f in phases.items():
        for obs in samples:
            try:
                z = f(obs)
            except Exception:   # noqa: BLE001 - a phase map that needs more than the observation
                break
            try:
                V.observation(z, owner, dim=bank.dim, n_symbols=bank.n_symbols, name="phase(observation)")
            except (ValidationError, ParameterTypeError) as exc:
                raise ValidationError(f"The 'phase' map of policy {p} in {owner} turns the env's observation "
                                      f"{V.fmt(obs)} into {V.fmt(z)}, which is not an observation of the bank "
                                      f"({bank!r}): {exc}") from None


class _ContextTracker:
    """The filter plus the registry bound, shared by both wrappers."""

    def __init__(self, bank, on_empty, registry, max_contexts, phase, owner="ContextWrapper", dwell=None, env=None,
                 window=None):
        self.owner = owner
        if not isinstance(bank, ModelBank):
            raise ParameterTypeError(f"The 'bank' parameter must be a ModelBank; got {type(bank).__name__}.")
        if isinstance(max_contexts, bool) or not isinstance(max_contexts, (int, np.integer)) or max_contexts < 1:
            raise ValidationError(f"The 'max_contexts' parameter must be a positive integer; got {max_contexts!r}.")
        self.bank = bank
        self.registry = registry if registry is not None else ContextRegistry()
        self.filter = ContextFilter(bank, on_empty=on_empty, registry=self.registry, window=window)
        self.max_contexts = int(max_contexts)
        if isinstance(phase, dict):
            # one observation -> phase map per controller (controllers with different phase spaces)
            for k, f in phase.items():
                if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or int(k) not in bank.policies:
                    raise ValidationError(f"The 'phase' parameter maps policy {k!r}, which is not a policy of the bank "
                                          f"(policies {list(bank.policies)}).")
                if not callable(f):
                    raise ParameterTypeError(f"The 'phase' parameter must map policies to callables obs -> phase "
                                             f"point; got {type(f).__name__} for policy {k!r}.")
            missing = [p for p in bank.policies if p not in phase]
            if missing:
                raise ValidationError(f"The 'phase' parameter has no map for the bank's policies {missing}.")
            self._phases = {int(k): f for k, f in phase.items()}
        elif phase is None or callable(phase):
            f = phase or _identity
            self._phases = {p: f for p in bank.policies}
        else:
            raise ParameterTypeError(f"The 'phase' parameter must be a callable obs -> phase point or a dict "
                                     f"{{policy: callable}}; got {type(phase).__name__}.")
        B = check_buckets(dwell, owner)
        self.encoder = None
        if B is not None:
            if bank.kind != "markov":
                raise ValidationError(f"The 'dwell' parameter of {owner} applies to banks of Markov models (symbols); "
                                      f"got a bank of {bank.kind} models.")
            if bank.n_symbols % B:
                raise ValidationError(f"The 'dwell' parameter of {owner} ({B} buckets) does not divide the bank's "
                                      f"alphabet ({bank.n_symbols} symbols): the bank was not fitted with dwell={B}.")
            space = getattr(env, "observation_space", None)
            if phase is None and isinstance(space, spaces.Discrete) and int(space.n) * B != bank.n_symbols:
                raise ValidationError(f"The 'dwell' parameter of {owner} ({B} buckets) and the environment's "
                                      f"{int(space.n)} observations make {int(space.n) * B} composite symbols, but "
                                      f"the bank's models have {bank.n_symbols}: fit the bank with dwell={B} "
                                      f"(n_symbols={int(space.n)}).")
            self.encoder = DwellEncoder(B)

    def _phase(self, policy, obs, owner):
        z = self._phases[policy](obs)
        try:
            return z, V.observation(z, owner, dim=self.bank.dim, n_symbols=self.bank.n_symbols,
                                    name="phase(observation)")
        except (ValidationError, ParameterTypeError) as exc:
            raise ValidationError(f"{owner}: the env's observation {V.fmt(obs)}, mapped by the phase of policy "
                                  f"{policy}, is {V.fmt(z)}, which does not fit the bank ({self.bank!r}): "
                                  f"{exc}") from None

    def start(self, policy, obs):
        """A new trial: the filter starts at ``obs`` (a dwell count starts at 1)."""
        z, _ = self._phase(policy, obs, self.owner + ".reset")
        if self.encoder is not None:
            z = self.encoder.start(z)
        self.filter.reset(policy, z)
        return self._id()

    def reset(self, policy, obs):
        """Follow ``policy``'s models from the current observation ``obs`` (a controller switch:
        the symbol has held as long as it has, whichever controller runs)."""
        z, _ = self._phase(policy, obs, self.owner + ".reset")
        if self.encoder is not None:
            z = self.encoder.code if z == self.encoder.symbol else self.encoder.start(z)
        self.filter.reset(policy, z)
        return self._id()

    def update(self, obs):
        z, _ = self._phase(self.filter.policy, obs, self.owner + ".step")
        if self.encoder is not None:
            z = self.encoder.step(z)
        self.filter.update(z)
        # an unchanged set keeps its id: no registry lookup on the hot path
        return self._id() if self.filter.changed else self.cid

    def _id(self):
        cid = self.filter.context_id
        if cid >= self.max_contexts:
            raise ValidationError(f"More distinct context sets ({cid + 1}) than max_contexts={self.max_contexts}; "
                                  "pass a larger max_contexts.")
        self.cid = cid
        return cid

    def info(self):
        return {"context_id": self.cid, "context_set": self.filter.context,
                "policy": self.filter.policy, "context_changed": self.filter.changed,
                "restarted": self.filter.restarted}


def _joint_space(obs_space, ctx):
    """The ``observation+context`` space and the function that forms a state in it.

    ``Discrete`` / ``MultiDiscrete`` env spaces: ``MultiDiscrete`` (observation entries then
    the context id) with int64 array states; anything else: a flat ``Dict``.
    """
    if isinstance(obs_space, spaces.Discrete):
        space = spaces.MultiDiscrete(np.array([obs_space.n, ctx.n], dtype=np.int64),
                                     start=np.array([obs_space.start, 0], dtype=np.int64))
        return space, lambda obs, cid: np.array([obs, cid], dtype=np.int64)
    if isinstance(obs_space, spaces.MultiDiscrete) and obs_space.nvec.ndim == 1:
        space = spaces.MultiDiscrete(np.append(obs_space.nvec, ctx.n).astype(np.int64),
                                     start=np.append(obs_space.start, 0).astype(np.int64))
        return space, lambda obs, cid: np.append(np.asarray(obs, dtype=np.int64), np.int64(cid))
    if isinstance(obs_space, spaces.Dict):
        if "context_id" in obs_space.spaces:
            raise ValidationError("The env's Dict observation space already has a 'context_id' entry; "
                                  "OptionsWrapper(state='observation+context') adds one.")
        space = spaces.Dict({**obs_space.spaces, "context_id": ctx})
        return space, lambda obs, cid: {**obs, "context_id": cid}
    return spaces.Dict({"observation": obs_space, "context_id": ctx}), \
        lambda obs, cid: {"observation": obs, "context_id": cid}


def _check_env(env, owner: str) -> None:
    if not isinstance(env, gym.Env):        # gymnasium's own TypeError does not name the parameter
        raise ParameterTypeError(f"The 'env' parameter of {owner} must be a gymnasium.Env (e.g. gymnasium.make(...) "
                                 f"or ctxfilter.envs.GraspEnv()); got {V.fmt(env)} ({type(env).__name__}).")


class ContextWrapper(gym.Wrapper):
    """Adds the context of a :class:`ContextFilter` to the observations of ``env``.

    Observations become a ``Dict`` with ``"observation"`` (the env's own, unless
    ``include_observation=False``), ``"context_id"`` (``Discrete(max_contexts)``) and
    ``"context_set"`` (``MultiBinary(n)``: 1 for the models in the context set).

    Parameters
    ----------
    env : gymnasium.Env
        The environment (driven by primitive actions).
    bank : ModelBank
        The models of the env's controllers.
    policy : int
        The controller whose models the filter follows (change it with
        :meth:`set_policy`, which resets the filter).
    phase : callable or dict, optional
        Observation -> the filter's observation (a phase point or symbol); a dict
        ``{policy: callable}`` when the controllers have phase spaces of their own.
    include_observation : bool
        Keep the env's own observation in the ``Dict`` (default).
    max_contexts : int
        Size of the context part of the observation space.
    on_empty, registry : as for :class:`ContextFilter`.
    dwell : int, optional
        The bank is dwell-aware (fitted with ``fit_bank(..., dwell=B)``): the filter is fed
        the composite symbols (symbol, dwell bucket) of :mod:`ctxfilter.dwell`, encoded on
        line from the (phase-mapped) observations.
    window : int, optional
        The filter's context is the *windowed* one (``ContextFilter(bank, window=W)``: the
        models consistent with the last ``W`` transitions) instead of the since-reset one
        (None, the default); context ids and ``info["context_changed"]`` are then those of
        the windowed set.

    Raises
    ------
    ParameterTypeError
        If ``env`` is not a ``gymnasium.Env`` or ``bank`` not a ModelBank.
    ValidationError
        If ``policy`` is unknown or the env's observations (through ``phase``) do not
        fit the bank.

    See Also
    --------
    OptionsWrapper : controllers as options, choosing at context changes.
    """

    def __init__(self, env: Any, bank: ModelBank, policy: int, *, phase: Callable | dict | None = None,
                 include_observation: bool = True,
                 max_contexts: int = 4096, on_empty: str = "reset", registry: ContextRegistry | None = None,
                 dwell: int | None = None, window: int | None = None) -> None:
        _check_env(env, "ContextWrapper")
        super().__init__(env)
        self.tracker = _ContextTracker(bank, on_empty, registry, max_contexts, phase, "ContextWrapper", dwell, env,
                                       window)
        self.policy = bank.check_policy(policy, "ContextWrapper")
        _check_fit(env, bank, self.tracker._phases, "ContextWrapper")
        self.include_observation = V.flag(include_observation, "include_observation", "ContextWrapper")
        parts = {"context_id": spaces.Discrete(self.tracker.max_contexts),
                 "context_set": spaces.MultiBinary(len(bank))}
        if include_observation:
            parts["observation"] = env.observation_space
        self.observation_space = spaces.Dict(parts)
        self._last_obs = None

    def _out(self, obs, cid):
        mask = np.zeros(len(self.tracker.bank), dtype=np.int8)
        mask[list(self.tracker.filter.context)] = 1
        out = {"context_id": cid, "context_set": mask}
        if self.include_observation:
            out["observation"] = obs
        return out

    def set_policy(self, policy: int) -> None:
        """Follow another controller's models from now on (resets the filter at the last observation).

        Parameters
        ----------
        policy : int
            One of the bank's policies.

        Raises
        ------
        ValidationError
            If ``policy`` is unknown.
        """
        self.policy = self.tracker.bank.check_policy(policy, "ContextWrapper.set_policy")
        if self._last_obs is not None:
            self.tracker.reset(self.policy, self._last_obs)

    def reset(self, *, seed=None, options=None):
        """Reset the env and start the filter at its first observation.

        Parameters
        ----------
        seed : int, optional
            Passed to the env's ``reset``.
        options : dict, optional
            Passed to the env's ``reset``.

        Returns
        -------
        observation : dict
            ``observation`` (unless excluded), ``context_id``, ``context_set``.
        info : dict
            The env's info, plus ``context_id``, ``context_set`` and ``policy``.
        """
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = obs
        cid = self.tracker.start(self.policy, obs)
        info = dict(info)
        info.update(self.tracker.info())
        return self._out(obs, cid), info

    def step(self, action):
        """One primitive step of the env, then one filter update.

        Parameters
        ----------
        action : object
            A primitive action of the env.

        Returns
        -------
        observation : dict
            As for :meth:`reset`.
        reward : float
            The env's reward.
        terminated, truncated : bool
            The env's flags.
        info : dict
            The env's info, plus ``context_id``, ``context_set`` and ``policy``.

        Raises
        ------
        ValidationError
            If more distinct contexts appear than ``max_contexts``.
        """
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._last_obs = obs
        cid = self.tracker.update(obs)
        info = dict(info)
        info.update(self.tracker.info())
        return self._out(obs, cid), reward, terminated, truncated, info


class OptionsWrapper(gym.Wrapper):
    r"""Controllers as options of a semi-Markov decision problem over context states.

    Parameters
    ----------
    env : gymnasium.Env
        Driven by primitive actions.
    controllers : sequence of callables ``obs -> primitive action``
        Controller ``i`` is the bank's policy ``i``.  A controller may have a
        ``terminated(obs) -> bool`` method (used by ``choice="termination"``).
    bank : ModelBank
        Models of every controller (policy ids ``0 … len(controllers) - 1``).
    choice : {"tick", "context", "termination"}
        When the agent may choose again.
    state : {"context", "observation+context", "observation"}
        What the agent observes.
    gamma : float
        Discount of the accumulated reward inside an option.
    max_option_steps : int, optional
        Safety cap on one option's duration (the choice point is then forced).
    phase : callable or dict, optional
        Observation -> the filter's observation; a dict ``{policy: callable}`` when the
        controllers have phase spaces of their own (the filter follows the running
        controller's).
    max_contexts, on_empty, registry, dwell
        See :class:`ContextWrapper`.
    window : int, optional
        The state's context is the windowed one (:class:`ContextWrapper`'s ``window``);
        with ``choice="context"`` the agent then chooses at every change of the
        *windowed* context set.

    Raises
    ------
    ParameterTypeError
        If ``env`` is not a ``gymnasium.Env``, ``bank`` not a ModelBank or a controller not callable.
    ValidationError
        If ``choice`` or ``state`` is unknown, a controller has no policy in the bank,
        ``gamma`` is outside ``(0, 1]``, or the observations do not fit the bank.

    See Also
    --------
    run_options : the SMDP loop over such an environment.

    Notes
    -----
    ``step(a)`` runs controller ``a`` for ``τ = info["duration"]`` primitive steps,
    until the next choice point, and returns ``(state, R, terminated, truncated, info)``
    with

    .. math:: R = \sum_{i<τ} γ^i r_i, \qquad \texttt{info["discount"]} = γ^τ .
    """

    def __init__(self, env: Any, controllers: Sequence[Callable], bank: ModelBank, *, choice: str = "context",
                 state: str = "context",
                 gamma: float = 0.99, max_option_steps: int | None = None, phase: Callable | dict | None = None,
                 max_contexts: int = 4096, on_empty: str = "reset", registry: ContextRegistry | None = None,
                 dwell: int | None = None, window: int | None = None) -> None:
        _check_env(env, "OptionsWrapper")
        super().__init__(env)
        if not isinstance(bank, ModelBank):
            raise ParameterTypeError(f"The 'bank' parameter of OptionsWrapper must be a ModelBank; got "
                                     f"{type(bank).__name__}.")
        if choice not in CHOICE_POINTS:
            raise ValidationError(f"The 'choice' parameter of OptionsWrapper must be one of {CHOICE_POINTS}; "
                                  f"got {choice!r}.")
        if state not in STATES:
            raise ValidationError(f"The 'state' parameter of OptionsWrapper must be one of {STATES}; got {state!r}.")
        controllers = list(controllers)
        if not controllers or not all(callable(c) for c in controllers):
            raise ParameterTypeError("The 'controllers' parameter of OptionsWrapper must be a non-empty sequence of "
                                     "callables obs -> action.")
        for i in range(len(controllers)):
            bank.check_policy(i, "OptionsWrapper")
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float, np.integer, np.floating)) \
                or not 0.0 < float(gamma) <= 1.0:
            raise ValidationError(f"The 'gamma' parameter of OptionsWrapper must be a number in (0, 1]; got {gamma!r}.")
        if max_option_steps is not None and (isinstance(max_option_steps, bool) or not isinstance(
                max_option_steps, (int, np.integer)) or max_option_steps < 1):
            raise ValidationError(f"The 'max_option_steps' parameter of OptionsWrapper must be a positive integer or "
                                  f"None; got {max_option_steps!r}.")
        self.controllers = controllers
        self.tracker = _ContextTracker(bank, on_empty, registry, max_contexts, phase, "OptionsWrapper", dwell, env,
                                       window)
        _check_fit(env, bank, self.tracker._phases, "OptionsWrapper")
        self.choice, self.state_kind, self.gamma = choice, state, float(gamma)
        self.max_option_steps = max_option_steps
        self.action_space = spaces.Discrete(len(controllers))
        ctx = spaces.Discrete(self.tracker.max_contexts)
        if state == "context":
            self.observation_space = ctx
        elif state == "observation":
            self.observation_space = env.observation_space
        else:
            self.observation_space, self._join = _joint_space(env.observation_space, ctx)
        self.current = None      # controller running (None before the first choice)
        self._obs = None
        self._cid = None

    def _state(self):
        if self.state_kind == "context":
            return self._cid
        if self.state_kind == "observation":
            return self._obs
        return self._join(self._obs, self._cid)

    def reset(self, *, seed=None, options=None):
        """Reset the env and start the filter at its first observation.

        Parameters
        ----------
        seed : int, optional
            Passed to the env's ``reset``.
        options : dict, optional
            Passed to the env's ``reset``.

        Returns
        -------
        observation : object
            The agent's state (see ``state``).
        info : dict
            The env's info, plus ``context_id``, ``context_set`` and ``policy``.
        """
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        self.current = None
        # before the first choice the context is that of controller 0's models (a
        # convention: the first choice immediately resets to the chosen controller)
        self._cid = self.tracker.start(0, obs)
        info = dict(info)
        info.update(self.tracker.info())
        return self._state(), info

    def step(self, action):
        """Run one controller until the next choice point (one SMDP decision).

        Parameters
        ----------
        action : int
            The controller, ``0 … len(controllers) - 1``.

        Returns
        -------
        state : object
            The agent's state at the choice point.
        reward : float
            The discounted reward ``R`` accumulated over the decision.
        terminated, truncated : bool
            The env's flags.
        info : dict
            The env's info, plus ``context_id``, ``context_set``, ``policy``,
            ``duration`` (τ), ``discount`` (γ^τ) and ``controller``.

        Raises
        ------
        ValidationError
            If ``action`` is not a controller index.
        """
        a = int(action)
        if not self.action_space.contains(a):
            raise ValidationError(f"OptionsWrapper.step expects a controller index in [0, {self.action_space.n}); "
                                  f"got {action!r}.")
        if a != self.current:
            self._cid = self.tracker.reset(a, self._obs)    # switching controller resets inference
            self.current = a
        ctrl = self.controllers[a]
        total, disc, tau = 0.0, 1.0, 0
        terminated = truncated = False
        info = {}
        while True:
            obs, r, terminated, truncated, info = self.env.step(ctrl(self._obs))
            total += disc * float(r)
            disc *= self.gamma
            tau += 1
            self._obs = obs
            self._cid = self.tracker.update(obs)
            if terminated or truncated:
                break
            if self.choice == "tick":
                break
            if self.choice == "context" and self.tracker.filter.changed:
                break
            if self.choice == "termination":
                term = getattr(ctrl, "terminated", None)
                if callable(term) and term(obs):
                    break
            if self.max_option_steps is not None and tau >= self.max_option_steps:
                break
        info = dict(info)
        info.update(self.tracker.info())
        info.update({"duration": tau, "discount": disc, "controller": a})
        return self._state(), total, terminated, truncated, info
