"""Behavior sampling (SPEC §1, step 1) and the indirect measures of coverage.

:func:`sample_behavior` starts a system from random initial configurations and runs
each controller until it terminates, recording every run as a :class:`~ctxfilter.Trial`.
It works with

* a synthetic :class:`~ctxfilter.systems.PhaseSystem` (controllers = its policy ids,
  the system's own sampler), and
* any ``gymnasium.Env`` — given as an environment, a zero-argument factory returning
  one, or a registered id string — with controllers = callables ``obs -> action`` and
  an observation-to-phase-space function ``phase`` (default: the observation itself).

Seeds are derived per trial from ``seed`` with ``numpy.random.SeedSequence`` (spawn key
``(policy id, trial number)``), so the same seed gives the same
:class:`~ctxfilter.TrialSet` in process, on a ``ProcessPoolExecutor`` or on a Dask
cluster (``distributed.Client(...).get_executor()``), and the same trials of a
controller whichever other controllers are sampled with it.

:func:`explained_fraction` and :func:`sample_until` implement the paper's indirect
measures of how complete a bank is: the fraction of held-out trials (and of their
observations) that the bank explains — the context set never empties — and the
number of new models each batch of trials adds.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _validate as V
from ._compare import fields_equal
from ._progress import progress_bar
from .bank import ModelBank
from .filter import filter_batch
from .fitting import fit_bank
from .errors import ParameterTypeError, ValidationError
from .systems import PhaseSystem
from .trials import Trial, TrialSet

__all__ = ["sample_behavior", "explained_fraction", "Coverage", "sample_until", "SamplingReport", "trial_seed"]


def trial_seed(seed: int, policy: int, trial_no: int) -> np.random.SeedSequence:
    """The seed sequence of trial ``trial_no`` of controller ``policy``.

    Independent of the executor, of chunking, and of which other controllers are sampled
    in the same call or in what order.

    Parameters
    ----------
    seed : int
        The root seed of the sampling run.
    policy : int
        The controller.
    trial_no : int
        The trial's number among that controller's trials.

    Returns
    -------
    numpy.random.SeedSequence
        ``SeedSequence(entropy=seed, spawn_key=(policy, trial_no))``.

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter import trial_seed
    >>> a = np.random.default_rng(trial_seed(7, policy=1, trial_no=3)).random()
    >>> b = np.random.default_rng(trial_seed(7, policy=1, trial_no=3)).random()
    >>> a == b
    True
    """
    return np.random.SeedSequence(entropy=int(seed), spawn_key=(int(policy), int(trial_no)))


# ----------------------------------------------------------------------------- one trial

def _run_gym(system, controller, policy, ss: np.random.SeedSequence, max_steps, phase, annotate):
    env = _make_env(system)
    try:
        env_seed = int(ss.generate_state(1, dtype=np.uint32)[0])
        obs, info = env.reset(seed=env_seed)
        if hasattr(env.action_space, "seed"):
            env.action_space.seed(int(ss.generate_state(2, dtype=np.uint32)[1]))
        reset_ctrl = getattr(controller, "reset", None)
        if callable(reset_ctrl):
            reset_ctrl(np.random.default_rng(ss.spawn(1)[0]))
        points = [phase(obs)]
        total, steps, terminated, truncated = 0.0, 0, False, False
        while not (terminated or truncated) and (max_steps is None or steps < max_steps):
            action = controller(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            steps += 1
            points.append(phase(obs))
        ann = {"reward": total, "steps": steps, "terminated": bool(terminated), "truncated": bool(truncated),
               "env_seed": env_seed}
        if isinstance(info, dict) and "performance" in info:
            ann["performance"] = float(info["performance"])
        if annotate is not None:
            ann.update(annotate(info))
    finally:
        close = getattr(env, "close", None)
        if callable(close) and not _is_env(system):
            close()
    obs_arr = np.asarray(points)
    if obs_arr.ndim == 1 and np.issubdtype(obs_arr.dtype, np.integer):
        obs_arr = obs_arr.astype(np.int64)
    elif obs_arr.ndim == 1:
        obs_arr = obs_arr.astype(float)[:, None]
    return Trial(obs_arr, policy, ann)


def _is_env(system) -> bool:
    gym = sys.modules.get("gymnasium")     # an Env exists only if gymnasium was imported
    return gym is not None and isinstance(system, gym.Env)


def _make_env(system):
    if _is_env(system):
        return system
    if isinstance(system, str):
        import gymnasium as gym

        return gym.make(system)
    return system()


def _run_chunk(system, controllers, specs, max_steps, phase, annotate, seed):
    """Run trials ``specs = [(controller position, trial number), ...]`` (picklable entry point)."""
    out = []
    for pos, no in specs:
        ctrl = controllers[pos]
        policy = ctrl if isinstance(system, PhaseSystem) else ctrl[0]
        ss = trial_seed(seed, policy, no)
        if isinstance(system, PhaseSystem):
            tr = system.sample_trial(ctrl, np.random.default_rng(ss), max_steps=max_steps)
            ann = dict(tr.annotations)
            ann["seed"] = [int(seed), int(policy), int(no)]
            tr = Trial(tr.observations, tr.policy, ann)
        else:
            tr = _run_gym(system, ctrl[1], policy, ss, max_steps, phase, annotate)
            tr.annotations["seed"] = [int(seed), int(policy), int(no)]
        out.append(tr)
    return out


def _identity(obs):
    return np.asarray(obs)


def sample_behavior(system: Any, controllers: Sequence[Any] | Mapping[int, Callable] | None = None, n_trials: int = 10,
                    *, seed: int, executor: Executor | None = None, progress: bool = True, max_steps: int | None = None,
                    phase: Callable[[Any], Any] | None = None, annotate: Callable[[dict], dict] | None = None,
                    chunk_size: int | None = None, first_trial: int = 0) -> TrialSet:
    """Sample ``n_trials`` trials of each controller from random initial configurations.

    Parameters
    ----------
    system : PhaseSystem, gymnasium.Env, env factory (callable) or registered env id (str)
        For executors that run in other processes pass a picklable factory or an id.
    controllers : sequence or dict
        PhaseSystem: policy ids (default: all of the system's policies).  Environments:
        a dict ``{policy id: callable(obs) -> action}`` or a sequence of callables
        (policy ids 0, 1, ...).  A controller with a ``reset(rng)`` method gets a
        per-trial generator before each trial.
    n_trials : int
        Trials per controller.
    seed : int
        Root seed; trial ``j`` of policy ``p`` uses :func:`trial_seed` ``(seed, p, j)``.
    executor : concurrent.futures.Executor, optional
        Runs chunks of trials in parallel (``ProcessPoolExecutor``, Dask's
        ``client.get_executor()``, ...).  ``None`` runs in process.
    progress : bool
        A tqdm progress bar (only when stderr is a terminal).
    max_steps : int, optional
        Step cap per trial.
    phase : callable, optional
        Environments: maps an observation to the phase-space point recorded (default:
        the observation itself; integer observations are recorded as symbols).
    annotate : callable, optional
        Environments: ``annotate(final info) -> dict`` of extra annotations.
    chunk_size : int, optional
        Trials per task sent to the executor (default: about 4 tasks per worker).
    first_trial : int
        Number of the first trial of each controller (trials ``first_trial …
        first_trial + n_trials - 1``); sampling in batches with increasing
        ``first_trial`` gives exactly the trials of one large call.

    Returns
    -------
    TrialSet
        Ordered by controller, then trial number, whatever the executor.  Each trial's
        annotations hold ``seed = [seed, policy, trial number]`` and, for environments,
        ``reward``, ``steps``, ``terminated``, ``truncated``, ``env_seed`` (and
        ``performance`` when the final ``info`` has it).

    Raises
    ------
    ParameterTypeError
        If a controller is not callable, ``system`` is of an unknown type, or
        ``executor`` is not an Executor.
    ValidationError
        If a policy is unknown or repeated, controllers are missing for an
        environment, an Env instance is given with an executor, or a count is out of
        range.

    See Also
    --------
    sample_until : sample in batches until a bank explains held-out trials.

    Examples
    --------
    >>> from ctxfilter import sample_behavior
    >>> from ctxfilter.systems import figure1
    >>> trials = sample_behavior(figure1(), n_trials=3, seed=0, progress=False)
    >>> trials
    TrialSet(6 trials; policy 0: 3, policy 1: 3)
    >>> trials[4].annotations["seed"]                 # [seed, policy, trial number]
    [0, 1, 1]
    """
    owner = "sample_behavior"
    n_trials = V.integer(n_trials, "n_trials", owner, minimum=0)
    seed = V.integer(seed, "seed", owner, minimum=0)        # a bad type: ParameterTypeError; -1: ValidationError
    progress = V.flag(progress, "progress", owner, allow_none=True)
    if max_steps is not None:
        max_steps = V.integer(max_steps, "max_steps", owner, minimum=1)
    if executor is not None and not isinstance(executor, Executor):
        raise ParameterTypeError(f"The 'executor' parameter of {owner} must be a concurrent.futures.Executor or None; "
                                 f"got {type(executor).__name__}.")
    if controllers is not None and (isinstance(controllers, (str, bytes)) or not isinstance(controllers, Iterable)):
        raise ParameterTypeError(f"The 'controllers' parameter of {owner} must be a sequence of policies (or of "
                                 f"callables), a dict or None; got {V.fmt(controllers)} "
                                 f"({type(controllers).__name__}). The number of trials is 'n_trials'.")
    if isinstance(system, PhaseSystem):
        ctrls = list(system.policies if controllers is None else controllers)
        for c in ctrls:
            system.bank.check_policy(c, owner)
        if len(set(ctrls)) != len(ctrls):
            raise ValidationError(f"The 'controllers' parameter of {owner} must not repeat a policy; got {ctrls}.")
    else:
        if controllers is None:
            raise ValidationError(f"The 'controllers' parameter of {owner} is required for environments.")
        items = list(controllers.items()) if isinstance(controllers, dict) else list(enumerate(controllers))
        for p, fn in items:
            if not callable(fn):
                raise ParameterTypeError(f"The controllers of {owner} must be callables obs -> action; controller "
                                         f"{p!r} is {type(fn).__name__}.")
        ctrls = [(int(p), fn) for p, fn in items]
        if len({p for p, _ in ctrls}) != len(ctrls):
            raise ValidationError(f"The controllers of {owner} must have distinct policy ids; got {[p for p, _ in ctrls]}.")
        if not (_is_env(system) or isinstance(system, str) or callable(system)):
            raise ParameterTypeError(f"The 'system' parameter of {owner} must be a PhaseSystem, a gymnasium.Env, an "
                                     f"env factory or an env id; got {type(system).__name__}.")
        if executor is not None and _is_env(system):
            raise ValidationError(f"{owner}: with an executor, pass an env factory or id, not an Env instance "
                                  "(each worker needs its own environment).")
        phase = _identity if phase is None else phase
    first_trial = V.integer(first_trial, "first_trial", owner, minimum=0)
    specs = [(pos, no) for pos in range(len(ctrls)) for no in range(first_trial, first_trial + n_trials)]
    if not specs:
        return TrialSet()
    if chunk_size is not None:
        size = V.integer(chunk_size, "chunk_size", owner, minimum=1)
    elif executor is not None:       # about 4 tasks per worker
        size = max(1, len(specs) // (4 * (getattr(executor, "_max_workers", None) or 2)))
    else:
        size = 16
    chunks = [specs[i:i + size] for i in range(0, len(specs), size)]
    bar = progress_bar(len(specs), progress, "sampling trials")
    results: list[list[Trial] | None] = [None] * len(chunks)
    try:
        if executor is None:
            for i, ch in enumerate(chunks):
                results[i] = _run_chunk(system, ctrls, ch, max_steps, phase, annotate, int(seed))
                bar.update(len(ch))
        else:
            futs = {executor.submit(_run_chunk, system, ctrls, ch, max_steps, phase, annotate, int(seed)): i
                    for i, ch in enumerate(chunks)}
            for fut in as_completed(futs):
                i = futs[fut]
                results[i] = fut.result()
                bar.update(len(chunks[i]))
    finally:
        bar.close()
    return TrialSet(t for chunk in results for t in (chunk or ()))


# ----------------------------------------------------------------------------- coverage

@dataclass(frozen=True, eq=False)
class Coverage:
    """How much of a set of trials a bank explains (the result of :func:`explained_fraction`).

    Parameters
    ----------
    trials : float
        Fraction of the trials whose context set never empties.
    observations : float
        Fraction of all observations seen before the set emptied.
    per_trial : numpy.ndarray, shape (n,)
        Fraction of each trial's observations explained.
    n_trials : int
        Number ``n`` of trials scored.
    """

    trials: float
    observations: float
    per_trial: np.ndarray
    n_trials: int

    __eq__ = fields_equal                 # arrays compared by value (the generated __eq__ raises on them)
    __hash__ = None  # type: ignore[assignment]


def explained_fraction(bank: ModelBank, trials: TrialSet | Iterable[Trial], *, n_threads: int | None = None) -> Coverage:
    r"""The fraction of ``trials`` (and of their observations) that ``bank`` explains.

    A trial is explained when, filtered with its own controller's models, its context
    set never empties; its explained observations are those up to (not including) the
    first one that emptied the set.  Trials of a controller the bank has no model of
    explain nothing.

    Parameters
    ----------
    bank : ModelBank
        The bank to score.
    trials : TrialSet or iterable of Trial
        Held-out trials (at least one).
    n_threads : int, optional
        Threads of the batch filter (default: all cores).

    Returns
    -------
    Coverage
        The explained fractions of trials and of observations, and per trial.

    Raises
    ------
    ParameterTypeError
        If ``bank`` is not a ModelBank or ``trials`` does not hold Trial objects.
    ValidationError
        If there are no trials.

    Notes
    -----
    With :math:`τ_i` the first step at which trial :math:`i`'s context set is empty
    (:math:`τ_i = T_i` if it never is), the trial explains the fraction
    :math:`τ_i / T_i` of its observations;
    ``observations`` :math:`= \sum_i τ_i / \sum_i T_i` and
    ``trials`` :math:`= \frac1n \#\{i : τ_i = T_i\}`.

    Examples
    --------
    >>> from ctxfilter import explained_fraction, sample_behavior
    >>> from ctxfilter.systems import figure1
    >>> system = figure1()
    >>> cov = explained_fraction(system.bank, sample_behavior(system, n_trials=5, seed=1, progress=False))
    >>> cov.trials, cov.n_trials                      # the true bank explains its own trials
    (1.0, 10)
    """
    if not isinstance(bank, ModelBank):
        raise ParameterTypeError(f"The 'bank' parameter of explained_fraction must be a ModelBank; got "
                                 f"{type(bank).__name__}.")
    if isinstance(trials, (str, bytes, np.ndarray)) or not isinstance(trials, (TrialSet, Iterable)):
        raise ParameterTypeError(f"The 'trials' parameter of explained_fraction must be a TrialSet or an iterable of "
                                 f"Trial objects; got {V.fmt(trials)} ({type(trials).__name__}).")
    trials = list(trials.trials if isinstance(trials, TrialSet) else trials)
    if not trials:
        raise ValidationError("The 'trials' parameter of explained_fraction must hold at least one trial.")
    wrong = next((i for i, t in enumerate(trials) if not isinstance(t, Trial)), None)
    if wrong is not None:
        raise ParameterTypeError(f"The 'trials' parameter of explained_fraction must hold Trial objects (a policy "
                                 f"and observations each); item {wrong} is {type(trials[wrong]).__name__}.")
    frac = np.zeros(len(trials))
    lengths = np.array([len(t) for t in trials], dtype=float)
    known = [i for i, t in enumerate(trials) if t.policy in bank.policies]
    if known:
        res = filter_batch(bank, [trials[i].observations for i in known], [trials[i].policy for i in known],
                           on_empty="keep", return_mu=False, n_threads=n_threads)
        for i, r in zip(known, res):
            empty_id = [cid for cid, s in r.context_sets.items() if not s]
            if not empty_id:
                frac[i] = 1.0
            else:
                first = int(np.flatnonzero(np.isin(r.context_ids, empty_id))[0])
                frac[i] = first / len(r)
    return Coverage(trials=float(np.mean(frac == 1.0)), observations=float(np.sum(frac * lengths) / lengths.sum()),
                    per_trial=frac, n_trials=len(trials))


@dataclass
class SamplingReport:
    """Per batch of :func:`sample_until`: trials so far, models, new models, coverage of the batch.

    Parameters
    ----------
    batches : list of dict, optional
        One row per batch with the keys ``batch``, ``n_trials``, ``n_models``,
        ``new_models``, ``explained_trials`` and ``explained_observations`` (the last two
        ``None`` for the first batch, which has no bank to score it).
    """

    batches: list = field(default_factory=list)

    def add(self, **row) -> None:
        """Append one batch's row.

        Parameters
        ----------
        **row
            The row's values, by key (see the class docstring).
        """
        self.batches.append(row)

    def table(self) -> str:
        """The report as a fixed-width text table.

        Returns
        -------
        str
            A header and one line per batch.
        """
        head = f"{'batch':>5} {'trials':>7} {'models':>7} {'new':>5} {'explained trials':>17} {'explained obs':>14}"
        rows = [head]
        for b in self.batches:
            et = "—" if b["explained_trials"] is None else f"{b['explained_trials']:.3f}"
            eo = "—" if b["explained_observations"] is None else f"{b['explained_observations']:.3f}"
            rows.append(f"{b['batch']:>5} {b['n_trials']:>7} {b['n_models']:>7} {b['new_models']:>5} {et:>17} {eo:>14}")
        return "\n".join(rows)

    def __repr__(self):
        return self.table()


def sample_until(system: Any, controllers: Sequence[Any] | Mapping[int, Callable] | None = None, *,
                 target: float = 0.95, batch_size: int = 20, max_trials: int = 1000,
                 seed: int, executor: Executor | None = None, progress: bool = True, fit_kwargs: dict | None = None,
                 **sample_kwargs: Any) -> tuple[ModelBank, TrialSet, SamplingReport]:
    """Sample batches until a held-out batch is explained well enough, or the budget runs out.

    Each new batch (``batch_size`` trials per controller) is first scored with the bank
    fitted on the trials before it (the explained fraction of a held-out batch), then
    added, and the bank refitted; the report records, per batch, the trials so far, the
    number of models, how many new models the batch added and the batch's explained
    fractions.  Batch ``k`` holds trials ``k·batch_size …`` of :func:`sample_behavior`
    with the same seed.  Stops when the explained fraction of trials reaches ``target`` or the
    total number of trials would exceed ``max_trials``.

    Parameters
    ----------
    system, controllers
        As for :func:`sample_behavior`.
    target : float, default 0.95
        Stop when a held-out batch's explained fraction of trials reaches this, in
        ``(0, 1]``.
    batch_size : int, default 20
        Trials per controller per batch.
    max_trials : int, default 1000
        Budget of trials in total.
    seed : int
        Root seed (as for :func:`sample_behavior`).
    executor : concurrent.futures.Executor, optional
        Runs the sampling in parallel.
    progress : bool, default True
        Progress bars (only when stderr is a terminal).
    fit_kwargs : dict, optional
        Keyword arguments of :func:`fit_bank` (default ``on_degenerate="skip"``).
    **sample_kwargs
        Further keyword arguments of :func:`sample_behavior`.

    Returns
    -------
    bank : ModelBank
        The bank fitted on all trials sampled.
    trials : TrialSet
        Those trials.
    report : SamplingReport
        One row per batch.

    Raises
    ------
    ValidationError
        If ``target``, ``batch_size`` or ``max_trials`` is out of range.
    """
    owner = "sample_until"
    progress = V.flag(progress, "progress", owner, allow_none=True)
    target = float(target)
    if not 0.0 < target <= 1.0:
        raise ValidationError(f"The 'target' parameter of {owner} must be in (0, 1]; got {target}.")
    batch_size = V.integer(batch_size, "batch_size", owner, minimum=1)
    max_trials = V.integer(max_trials, "max_trials", owner, minimum=1)
    fit_kwargs = {"on_degenerate": "skip", **(fit_kwargs or {})}
    trials = TrialSet()
    bank = None
    report = SamplingReport()
    batch = 0
    while True:
        new = sample_behavior(system, controllers, batch_size, seed=seed, executor=executor, progress=progress,
                              first_trial=batch * batch_size, **sample_kwargs)
        if len(trials) + len(new) > max_trials and bank is not None:
            break
        cov = explained_fraction(bank, new) if bank is not None else None
        n_old = len(trials)
        trials = trials + new
        bank = fit_bank(trials, **fit_kwargs)
        # new (unmerged) models: those fitted from this batch's trials alone
        fresh = sum(1 for src in bank.sources if src and min(src) >= n_old)
        report.add(batch=batch, n_trials=len(trials), n_models=len(bank), new_models=fresh,
                   explained_trials=None if cov is None else cov.trials,
                   explained_observations=None if cov is None else cov.observations)
        batch += 1
        if cov is not None and cov.trials >= target:
            break
        if len(trials) >= max_trials:
            break
    return bank, trials, report
