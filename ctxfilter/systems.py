r"""Synthetic systems with known ground truth.

:func:`figure1` builds a system in the spirit of Figure 1 of Coelho & Grupen (1998): two
controllers acting on a phase space ``(ε, ε̇)`` — a controller error and its rate — one
eliciting five modes (A–E), the other four (I–IV), with overlapping domains.

Controller 0 (modes A–E) is a first-order convergence to a residual error ``ε*``:

.. math:: ε_{t+1} - ε^* = a (ε_t - ε^*) + w_1, \qquad \dot ε_{t+1} = (a - 1)(ε_t - ε^*) + w_2

— trajectories run along lines of slope ``a - 1`` into ``(ε*, 0)``.  Noise is a
box-truncated Gaussian; each domain is the box that the dynamics provably never leave
from its start region (``ε* - h_1/(1-a) <= ε <= ε_max``, ``ε̇`` between
``(a-1)(ε_max-ε*) - h_2`` and ``h_1 + h_2``).

Controller 1 (modes I–IV) is a damped second-order convergence (``ε̇`` is the change of
``ε``), a spiral into ``(ε*, 0)``:

.. math:: \dot ε_{t+1} = -κ(ε_t - ε^*) + c\,\dot ε_t + w_2, \qquad ε_{t+1} = ε_t + \dot ε_{t+1} + w_1

Noise is Gaussian truncated to an ellipse; each domain is the smallest sub-level ellipse
of the mode's Lyapunov function (``AᵀQA − Q = −I``) that the noisy dynamics cannot
leave, enlarged to a chosen size so that neighbouring modes overlap.

Each trial follows one mode (the hidden context, e.g. which object is grasped), chosen
with the mode's prevalence, which is also its prior in the ground-truth bank.  A trial
ends when the error has converged (within one stationary noise standard deviation of
``ε*`` for three steps), or after ``max_steps``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import _validate as V
from .bank import ModelBank
from .domains import Box, Ellipsoid
from .errors import ValidationError
from .models import LinearPhaseModel
from .noise import BoxTruncatedGaussian, TruncatedGaussian
from .trials import Trial

__all__ = ["PhaseSystem", "figure1", "switched4d"]


@dataclass(frozen=True)
class _Mode:
    model: LinearPhaseModel
    equilibrium: np.ndarray
    start_lo: np.ndarray      # start region: uniform box (intersected with the domain)
    start_hi: np.ndarray
    tol: float                # convergence radius (in the ε coordinate)


class PhaseSystem:
    """A switched linear system with one hidden mode per trial and its ground-truth bank.

    Built by :func:`figure1` and :func:`switched4d`; not meant to be constructed by hand.

    Parameters
    ----------
    modes : list
        The modes (private records: model, equilibrium, start region, convergence
        radius).
    prevalence : array_like, shape (n,)
        How often each mode is drawn (within its controller); the bank's priors.
    names : dict
        Policy -> controller name.
    max_steps : int, default 60
        Step cap of a trial.

    Attributes
    ----------
    bank : ModelBank
        The true models, priors = prevalences.
    policies : tuple of int
        The controllers.
    names : dict
        Policy -> controller name.
    max_steps : int
        Step cap of a trial.

    See Also
    --------
    sample_behavior : samples a system's trials, seeded per trial.
    """

    def __init__(self, modes: list[_Mode], prevalence: np.ndarray, names: dict[int, str], max_steps: int = 60):
        self._modes = modes
        self.bank = ModelBank([m.model for m in modes], prevalence)
        self.policies = self.bank.policies
        self.names = dict(names)
        self.max_steps = int(max_steps)

    @property
    def dim(self) -> int:
        """Dimension ``d`` of the phase space."""
        return self.bank.dim

    def modes_of(self, policy: int) -> np.ndarray:
        """The modes (bank indices) a controller can elicit.

        Parameters
        ----------
        policy : int
            The controller.

        Returns
        -------
        numpy.ndarray of int64, shape (k,)
            Its modes' indices in ``bank``.
        """
        return self.bank.indices(policy)

    def sample_trial(self, policy: int, rng: np.random.Generator | int | None = None, *,
                     mode: int | None = None, max_steps: int | None = None) -> Trial:
        """Run controller ``policy`` from a random initial configuration until it terminates.

        Parameters
        ----------
        policy : int
            The controller.
        rng : numpy.random.Generator or int, optional
            Source of randomness, or a seed.
        mode : int, optional
            Force the hidden mode (an index into the bank, of this policy); by default
            it is drawn with the modes' prevalences.
        max_steps : int, optional
            Step cap (default: the system's).

        Returns
        -------
        Trial
            The run; annotations ``model`` (bank index), ``mode`` (label),
            ``converged`` (bool) and ``steps``.

        Raises
        ------
        ValidationError
            If ``policy`` is unknown or ``mode`` is not one of its modes.
        """
        owner = "PhaseSystem.sample_trial"
        rng = V.rng_from(rng, owner=owner)
        policy = self.bank.check_policy(policy, owner)
        idx = self.modes_of(policy)
        if mode is None:
            p = self.bank.priors[idx] / self.bank.priors[idx].sum()
            k = int(idx[rng.choice(idx.size, p=p)])
        else:
            k = V.integer(mode, "mode", owner, minimum=0)
            if k not in idx:
                raise ValidationError(f"The 'mode' parameter of {owner} must be a model of policy {policy} "
                                      f"({idx.tolist()}); got {k}.")
        md = self._modes[k]
        T = self.max_steps if max_steps is None else V.integer(max_steps, "max_steps", owner, minimum=1)
        y = None
        for _ in range(1000):
            cand = rng.uniform(md.start_lo, md.start_hi)
            if md.model.contains(cand):
                y = cand
                break
        if y is None:  # pragma: no cover - start regions are chosen inside the domains
            y = md.equilibrium.copy()
        obs = [y]
        noise = md.model.noise.sample(T, rng)
        calm = 0
        converged = False
        for t in range(T):
            scale = md.model.noise_scale(y) if md.model.step_scale > 0.0 else 1.0
            y = md.model.A @ y + md.model.b + scale * noise[t]
            obs.append(y)
            calm = calm + 1 if abs(y[0] - md.equilibrium[0]) <= md.tol else 0
            if calm >= 3:
                converged = True
                break
        return Trial(np.array(obs), policy, {"model": k, "mode": md.model.label, "converged": converged,
                                            "steps": len(obs) - 1})

    def sample_trials(self, policy: int, n_trials: int, rng: np.random.Generator | int | None = None, **kw: Any) -> list[Trial]:
        """Independent trials of one controller (one generator, drawn in order).

        Parameters
        ----------
        policy : int
            The controller.
        n_trials : int
            Number of trials (``>= 0``).
        rng : numpy.random.Generator or int, optional
            Source of randomness, or a seed.
        **kw
            ``mode`` and ``max_steps``, as for :meth:`sample_trial`.

        Returns
        -------
        list of Trial
            The trials.
        """
        rng = V.rng_from(rng, owner="PhaseSystem.sample_trials")
        return [self.sample_trial(policy, rng, **kw) for _ in range(V.integer(n_trials, "n_trials",
                                                                               "PhaseSystem.sample_trials", minimum=0))]

    def __repr__(self):
        return f"PhaseSystem({self.bank!r})"


def _first_order_mode(label, eps_star, a, eps_max, start_min, h, std):
    h = np.asarray(h, dtype=float)
    A = np.array([[a, 0.0], [a - 1.0, 0.0]])
    b = np.array([(1.0 - a) * eps_star, (1.0 - a) * eps_star])
    lo = np.array([eps_star - h[0] / (1.0 - a), (a - 1.0) * (eps_max - eps_star) - h[1]])
    hi = np.array([eps_max, h[0] + h[1]])
    model = LinearPhaseModel(A, b, BoxTruncatedGaussian(std, h), Box(lo, hi), policy=0, label=label)
    return _Mode(model, np.array([eps_star, 0.0]), np.array([start_min, 0.0]), np.array([eps_max, 0.0]),
                 tol=float(np.asarray(std, dtype=float)[0]) / np.sqrt(1.0 - a * a))


def _second_order_mode(label, eps_star, kappa, c, sigma, radius, size):
    A = np.array([[1.0 - kappa, c], [-kappa, c]])
    e = np.array([eps_star, 0.0])
    b = e - A @ e
    cov = np.diag(sigma) ** 2
    noise = TruncatedGaussian(cov, radius)
    from scipy.linalg import solve_discrete_lyapunov     # loaded on first use (import ctxfilter stays light)

    Q = solve_discrete_lyapunov(A.T, np.eye(2))          # AᵀQA − Q = −I
    Qi_half = np.linalg.cholesky(np.linalg.inv(Q))
    lam = np.max(np.linalg.eigvalsh(Qi_half.T @ A.T @ Q @ A @ Qi_half))
    L = np.linalg.cholesky(cov)
    wmax = radius * np.sqrt(np.max(np.linalg.eigvalsh(L.T @ Q @ L)))   # largest noise in the Q-norm
    level_min = (wmax / (1.0 - np.sqrt(lam))) ** 2
    # size: half-extent wanted along ε; scale the level set to it (never below the invariant minimum)
    level = max(level_min, size ** 2 / np.linalg.inv(Q)[0, 0])
    domain = Ellipsoid(e, np.linalg.inv(Q) * level)
    model = LinearPhaseModel(A, b, noise, domain, policy=1, label=label)
    blo, bhi = domain.bounding_box()
    return _Mode(model, e, blo, bhi, tol=float(sigma[0]))


def figure1(max_steps: int = 60) -> PhaseSystem:
    r"""The two-controller synthetic system of the tutorial (see the module docstring).

    Controller 0 elicits modes A–E (box domains, box noise), controller 1 modes I–IV
    (ellipse domains, ellipsoidal noise).  Deterministic: no randomness is used to
    build it.

    Parameters
    ----------
    max_steps : int, default 60
        Step cap of a trial.

    Returns
    -------
    PhaseSystem
        The system, with its ground-truth bank of 9 models over ``(ε, ε̇)``.

    Notes
    -----
    Controller 0: :math:`ε_{t+1} - ε^* = a (ε_t - ε^*) + w_1`,
    :math:`\dot ε_{t+1} = (a - 1)(ε_t - ε^*) + w_2`.
    Controller 1: :math:`\dot ε_{t+1} = -κ(ε_t - ε^*) + c\,\dot ε_t + w_2`,
    :math:`ε_{t+1} = ε_t + \dot ε_{t+1} + w_1`.

    Examples
    --------
    >>> from ctxfilter.systems import figure1
    >>> system = figure1()
    >>> system.bank.labels
    ('A', 'B', 'C', 'D', 'E', 'I', 'II', 'III', 'IV')
    >>> trial = system.sample_trial(policy=1, rng=0)
    >>> trial.observations.shape[1], trial.annotations["mode"] in {"I", "II", "III", "IV"}
    (2, True)
    """
    h, std = (0.03, 0.03), (0.015, 0.015)
    p0 = [
        _first_order_mode("A", 0.05, 0.80, 1.00, 0.55, h, std),
        _first_order_mode("B", 0.20, 0.65, 1.00, 0.55, h, std),
        _first_order_mode("C", 0.12, 0.50, 0.65, 0.40, h, std),
        _first_order_mode("D", 0.35, 0.85, 0.90, 0.60, h, std),
        _first_order_mode("E", 0.50, 0.72, 1.00, 0.70, h, std),
    ]
    sig, r = (0.02, 0.02), 3.0
    p1 = [
        _second_order_mode("I", 0.15, 0.30, 0.55, sig, r, 0.16),
        _second_order_mode("II", 0.38, 0.45, 0.40, sig, r, 0.17),
        _second_order_mode("III", 0.60, 0.25, 0.65, sig, r, 0.17),
        _second_order_mode("IV", 0.82, 0.55, 0.30, sig, r, 0.15),
    ]
    prevalence = np.array([0.25, 0.2, 0.15, 0.2, 0.2, 0.3, 0.25, 0.25, 0.2])
    return PhaseSystem(p0 + p1, prevalence, {0: "π1", 1: "π2"}, max_steps=max_steps)


def _rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def switched4d(max_steps: int = 40) -> PhaseSystem:
    """A 4-D switched linear system with 8 modes of one controller (policy 0): a hard case for identification.

    Mode ``k`` is ``y' - e_k = A_k (y - e_k) + w`` with ``A_k`` block-diagonal, two damped
    rotations ``ρ R(θ)`` (so ``‖A_k‖₂ = ρ_k < 1``).  Modes come in pairs that **share a
    fixed point** ``e_k`` (four fixed points) and have **close gains** (the pair's ``ρ``
    differ by 0.05, the rotation angles by 0.1 rad).  Noise: independent ``N(0, 0.02²)``
    per coordinate truncated at 3σ.  Domain: the ball around ``e_k`` that the noisy
    dynamics never leave from the start region (``e_k ± 1`` per coordinate): radius
    ``max(2, w_max / (1 - ρ))`` with ``w_max = 3σ√4``, since ``‖A_k‖₂ = ρ``.
    Prevalences equal.  Trials never stop early: each runs ``max_steps`` (40) steps.
    Deterministic: no randomness is used to build it.

    Parameters
    ----------
    max_steps : int, default 40
        Length of every trial.

    Returns
    -------
    PhaseSystem
        The system, with its ground-truth bank of 8 models in 4-D.
    """
    std = np.full(4, 0.02)
    h = 3.0 * std
    wmax = float(np.linalg.norm(h))
    centres = [np.array(c, dtype=float) for c in ([0.0, 0.0, 0.0, 0.0], [0.6, -0.4, 0.3, 0.0],
                                                  [-0.5, 0.5, 0.0, 0.4], [0.3, 0.3, -0.6, -0.3])]
    params = [(0.85, 0.30, 0.90, 0.20), (0.80, 0.40, 0.85, 0.30)]   # (ρ1, θ1, ρ2, θ2) of the two modes of a pair
    modes = []
    for j, e in enumerate(centres):
        for q, (r1, t1, r2, t2) in enumerate(params):
            A = np.zeros((4, 4))
            A[:2, :2] = r1 * _rotation(t1 + 0.15 * j)
            A[2:, 2:] = r2 * _rotation(t2 - 0.1 * j)
            b = e - A @ e
            rho = max(r1, r2)
            radius = max(2.0, wmax / (1.0 - rho))
            model = LinearPhaseModel(A, b, BoxTruncatedGaussian(std, h), Ellipsoid.ball(e, radius), policy=0,
                                     label=f"{j}{'ab'[q]}")
            modes.append(_Mode(model, e.copy(), e - 1.0, e + 1.0, tol=-1.0))   # tol < 0: no early stop
    return PhaseSystem(modes, np.ones(len(modes)), {0: "π"}, max_steps=max_steps)
