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

import numpy as np

from . import _validate as V
from .bank import ModelBank
from .domains import Box, Ellipsoid
from .errors import ValidationError
from .models import LinearPhaseModel
from .noise import BoxTruncatedGaussian, TruncatedGaussian
from .trials import Trial

__all__ = ["PhaseSystem", "figure1"]


@dataclass(frozen=True)
class _Mode:
    model: LinearPhaseModel
    equilibrium: np.ndarray
    start_lo: np.ndarray      # start region: uniform box (intersected with the domain)
    start_hi: np.ndarray
    tol: float                # convergence radius (in the ε coordinate)


class PhaseSystem:
    """A switched linear system with one hidden mode per trial and its ground-truth bank.

    Attributes
    ----------
    bank : ModelBank — the true models, priors = prevalences.
    policies : tuple of int
    names : dict policy -> controller name
    """

    def __init__(self, modes: list[_Mode], prevalence: np.ndarray, names: dict[int, str], max_steps: int = 60):
        self._modes = modes
        self.bank = ModelBank([m.model for m in modes], prevalence)
        self.policies = self.bank.policies
        self.names = dict(names)
        self.max_steps = int(max_steps)

    @property
    def dim(self) -> int:
        return self.bank.dim

    def modes_of(self, policy: int) -> np.ndarray:
        return self.bank.indices(policy)

    def sample_trial(self, policy: int, rng=None, *, mode: int | None = None, max_steps: int | None = None) -> Trial:
        """Run controller ``policy`` from a random initial configuration until it terminates.

        ``mode`` forces the hidden mode (an index into the bank); by default it is drawn
        with the modes' prevalences.  Annotations: ``model`` (bank index), ``mode``
        (label), ``converged`` (bool), ``steps``.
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
            y = md.model.A @ y + md.model.b + noise[t]
            obs.append(y)
            calm = calm + 1 if abs(y[0] - md.equilibrium[0]) <= md.tol else 0
            if calm >= 3:
                converged = True
                break
        return Trial(np.array(obs), policy, {"model": k, "mode": md.model.label, "converged": converged,
                                            "steps": len(obs) - 1})

    def sample_trials(self, policy: int, n_trials: int, rng=None, **kw) -> list[Trial]:
        """``n_trials`` independent trials of ``policy`` (one generator, drawn in order)."""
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
    """The two-controller synthetic system of the tutorial (see the module docstring).

    Controller 0 elicits modes A–E (box domains, box noise), controller 1 modes I–IV
    (ellipse domains, ellipsoidal noise).  Deterministic: no randomness is used to
    build it.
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
