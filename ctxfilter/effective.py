r"""Observation noise and multi-step transitions as an *effective* model bank.

Measured data are ``z_t = y_t + v_t``: the model's state ``y`` plus observation noise
``v`` drawn independently at every step from a bounded noise object ``V``.  A model
``y' = A y + b + w`` then predicts, for two observations ``k`` steps apart,

.. math:: z_{t+k} - A^k z_t - b_k \;=\; \sum_{j<k} A^j w_{t+k-1-j} \;+\; v_{t+k} \;-\; A^k v_t,
          \qquad b_k = \sum_{j<k} A^j b,

and an observation lies in the domain ``D`` enlarged by the observation bound,
``D ⊕ V``.  :func:`effective_model` turns a model into the model of that observed
transition: ``A^k``, ``b_k``, a noise whose support is an **outer bound** of the
Minkowski sum on the right and whose density matches its covariance, and the enlarged
domain.  The filter's kernels then run unchanged on the effective bank
(:func:`effective_bank`): ``ContextFilter(bank, obs_noise=V)`` and the ``k``-step
transitions after skipped outliers (``on_empty="skip"``) both go through here.

Bounds (all outer: a transition the true model can produce is never ruled out)
------------------------------------------------------------------------------
The effective noise has the *family* of the model's own noise:

* box family (:class:`BoxTruncatedGaussian`, :class:`UniformNoise`): half-widths
  ``Σ_i`` (half-widths of the bounding box of term ``i``) — for a box term ``M w`` with
  ``|w| <= h`` that is ``|M| h``, for an ellipsoid term ``M E(Q)`` ``sqrt(diag(M Q Mᵀ))``.
  The bounding box of a Minkowski sum is the sum of the bounding boxes, so this is the
  *tightest* box (exact for boxes: ``h_w + h_v + |A| h_v`` at ``k = 1``);
* ellipsoid family (:class:`TruncatedGaussian`): each term as an ellipsoid (a box
  ``|w| <= h`` inside ``E(d · diag(h²))``, ``M E(Q) = E(M Q Mᵀ)``), their sum inside
  ``E((Σ c_i)(Σ Q_i / c_i))`` with ``c_i = sqrt(tr Q_i)`` (the trace-minimal member of
  the classical family of outer ellipsoids of a sum), then the smallest ellipsoid of the
  density's shape that holds it.

Domains: a box grows by the observation bound's bounding box (exact), a polytope's
offsets by the support function of the bound (``|H_r| h_v`` or ``sqrt(H_r Q H_rᵀ)``:
exact facet by facet), an ellipsoid by the outer ellipsoid of its sum with the bound.
Every bound is grown by a relative ``SLACK`` (1e-9) so the rounding of the kernels'
residual arithmetic cannot push a transition of the true model outside.

Density (an approximation, documented)
--------------------------------------
The residual's density is the convolution of the terms' truncated densities, which has
no closed form.  The effective noise is a Gaussian with the residual's **exact
covariance** ``Σ_j A^j C_w A^{jᵀ} + C_v + A^k C_v A^{kᵀ}`` (``C`` the exact covariances of
the truncated noises) truncated to the outer bound above: per coordinate
(``BoxTruncatedGaussian``, correlations dropped) in the box family, with its full
covariance in the ellipsoid family.  Successive residuals share an observation noise
term (``v_t`` appears in two of them); the filter scores them as independent, as an
IMM/MMAE bank of Kalman filters with ``H = I`` and no observation noise would.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from . import _validate as V
from .bank import ModelBank
from .domains import Box, Domain, Ellipsoid, Polytope
from .errors import ParameterTypeError, ValidationError
from .models import LinearPhaseModel, MarkovModel
from .noise import BoxTruncatedGaussian, Noise, TruncatedGaussian, UniformNoise

__all__ = ["SLACK", "effective_noise", "enlarge_domain", "effective_model", "effective_bank", "check_obs_noise"]

SLACK = 1e-9


def check_obs_noise(obs_noise: Noise | None, dim: int | None, owner: str) -> Noise | None:
    """Validate an observation-noise object for a bank of dimension ``dim`` (``None`` passes).

    Parameters
    ----------
    obs_noise : Noise or None
        The observation noise ``V`` (bounded).
    dim : int or None
        The bank's dimension ``d`` (``None`` for a symbol bank).
    owner : str
        The caller's name, for the error message.

    Returns
    -------
    Noise or None
        ``obs_noise`` unchanged.

    Raises
    ------
    ParameterTypeError
        If ``obs_noise`` is not a Noise.
    ValidationError
        If the bank holds symbol models, the dimensions differ, or the noise is
        unbounded (``radius=inf``).
    """
    if obs_noise is None:
        return None
    if not isinstance(obs_noise, Noise):
        raise ParameterTypeError(f"The 'obs_noise' parameter of {owner} must be a TruncatedGaussian, "
                                 f"BoxTruncatedGaussian or UniformNoise (or None); got {type(obs_noise).__name__}.")
    if dim is None:
        raise ValidationError(f"The 'obs_noise' parameter of {owner} applies to continuous banks only; the bank holds "
                              "symbol models.")
    if obs_noise.dim != dim:
        raise ValidationError(f"The 'obs_noise' parameter of {owner} must have dimension {dim} (that of the bank); "
                              f"got dimension {obs_noise.dim}.")
    if isinstance(obs_noise, TruncatedGaussian) and not np.isfinite(obs_noise.radius):
        raise ValidationError(f"The 'obs_noise' parameter of {owner} must be bounded (a finite radius); got "
                              f"{obs_noise!r}.")
    return obs_noise


class _Overflow(Exception):
    """Internal: a k-step model or residual that float64 cannot hold; the public functions turn it into a
    ValidationError that names the cause."""


def _overflow_error(name, A, steps, obs_noise, owner):
    causes, advice = [], []
    if steps > 1:
        rho = float(np.max(np.abs(np.linalg.eigvals(A))))
        causes.append(f"A^k for k <= {steps} (the spectral radius of A is {rho:.3g})")
        advice.append("use fewer 'steps' (with on_empty='skip' the filter needs max_skips + 1 steps, so a smaller "
                      "'max_skips')")
    if obs_noise is not None:
        causes.append(f"the observation noise ({obs_noise!r})")
        advice.append("give an 'obs_noise' of the size the data's errors can have")
    return ValidationError(f"The {steps}-step model of {name} overflows float64 in {owner}: "
                           + " or ".join(causes) + " makes its offset or its residual's bound infinite; "
                           + ", or ".join(advice) + ".")


def _name(model, index=None):
    if index is None:
        return repr(model.label) if model.label is not None else "the model"
    return f"model {index}" + (f" ({model.label!r})" if model.label is not None else "")


def _support(noise):
    """``("box", h)`` or ``("ellipsoid", Q)`` (support ``wᵀ Q⁻¹ w <= 1``), or ``None`` if unbounded."""
    if isinstance(noise, TruncatedGaussian):
        if not np.isfinite(noise.radius):
            return None
        return "ellipsoid", noise.cov_matrix * noise.radius ** 2
    return "box", np.asarray(noise.half_width, dtype=float)


def _box_of(support, M):
    """Half-widths of the bounding box of ``M S``."""
    kind, par = support
    if kind == "box":
        return np.abs(M) @ par
    return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", M, par, M), 0.0))


def _ellipsoid_of(support, M):
    """Shape matrix of an ellipsoid holding ``M S``."""
    kind, par = support
    Q = par.shape[0] * np.diag(par ** 2) if kind == "box" else par
    return M @ Q @ M.T


def _sum_ellipsoids(shapes):
    """An outer ellipsoid of the Minkowski sum of ellipsoids ``E(Q_i)`` (``(Σ c)(Σ Q/c)``, ``c = sqrt(tr Q)``)."""
    cs = [float(np.sqrt(max(np.trace(Q), 0.0))) for Q in shapes]
    keep = [(Q, c) for Q, c in zip(shapes, cs) if c > 0]
    total = sum(c for _, c in keep)
    out = sum(Q / c for Q, c in keep) * total
    return 0.5 * (out + out.T)


def _terms(noise, A, obs_noise, steps):
    """The terms of the ``steps``-step observed residual: ``[(support, M, C)]`` (``C`` the covariance)."""
    d = A.shape[0]
    terms = []
    Aj = np.eye(d)
    for _ in range(steps):
        terms.append((_support(noise), Aj, noise.cov))
        Aj = A @ Aj
    if obs_noise is not None:
        terms.append((_support(obs_noise), np.eye(d), obs_noise.cov))
        terms.append((_support(obs_noise), -Aj, obs_noise.cov))
    return terms, Aj


def effective_noise(noise: Noise, A: ArrayLike, obs_noise: Noise | None = None, steps: int = 1) -> Noise:
    r"""The noise of the observed ``k``-step residual ``z_{t+k} − A^k z_t − b_k`` (see the module notes).

    Parameters
    ----------
    noise : Noise
        The model's process noise ``w``, of dimension ``d``.
    A : array_like, shape (d, d)
        The model's transition matrix.
    obs_noise : Noise, optional
        The observation noise ``v`` (bounded), of dimension ``d``.
    steps : int, default 1
        The number of steps ``k`` between the two observations (``>= 1``).

    Returns
    -------
    Noise
        ``noise`` itself for one step without ``obs_noise``; otherwise a
        :class:`BoxTruncatedGaussian` (box family) or :class:`TruncatedGaussian`
        (ellipsoid family) with the residual's exact covariance, truncated to an outer
        bound of its support.

    Raises
    ------
    ParameterTypeError
        If ``noise`` is not a Noise.
    ValidationError
        If the dimensions disagree, ``obs_noise`` is unbounded or ``steps < 1``.

    Notes
    -----
    The residual is :math:`\sum_{j<k} A^j w_{t+k-1-j} + v_{t+k} - A^k v_t`; its covariance

    .. math:: C = \sum_{j<k} A^j C_w A^{jᵀ} + C_v + A^k C_v A^{kᵀ}

    is exact, and the support holds every residual the model can produce (an outer
    bound, grown by ``SLACK``).

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter import UniformNoise
    >>> from ctxfilter.effective import effective_noise
    >>> w = effective_noise(UniformNoise([0.1]), A=[[0.5]], obs_noise=UniformNoise([0.02]))
    >>> np.round(w.half_width, 6)                    # 0.1 + 0.02 + 0.5 * 0.02
    array([0.13])
    """
    owner = "effective_noise"
    if not isinstance(noise, Noise):
        raise ParameterTypeError(f"The 'noise' parameter of {owner} must be a Noise; got {type(noise).__name__}.")
    d = noise.dim
    A = V.float_array(np.atleast_2d(A), "A", owner, shape=(d, d))
    obs_noise = check_obs_noise(obs_noise, d, owner)
    steps = V.integer(steps, "steps", owner, minimum=1)
    if steps == 1 and obs_noise is None:
        return noise
    try:
        return _effective_noise(noise, A, obs_noise, steps)
    except _Overflow:
        raise _overflow_error("the noise", A, steps, obs_noise, owner) from None


def _effective_noise(noise, A, obs_noise, steps):
    with np.errstate(over="ignore", invalid="ignore"):
        terms, _ = _terms(noise, A, obs_noise, steps)
        cov = sum(M @ C @ M.T for _, M, C in terms)
        cov = 0.5 * (cov + cov.T)
        ok = all(np.isfinite(M).all() for _, M, _ in terms) and np.isfinite(cov).all()
        if ok and _support(noise) is not None:
            if isinstance(noise, (BoxTruncatedGaussian, UniformNoise)):
                half = sum(_box_of(s, M) for s, M, _ in terms) * (1.0 + SLACK)
                ok = bool(np.isfinite(half).all())
            else:
                Q = _sum_ellipsoids([_ellipsoid_of(s, M) for s, M, _ in terms])
                ok = bool(np.isfinite(Q).all())
    if not ok:
        raise _Overflow
    if _support(noise) is None:                       # an unbounded model noise stays unbounded
        return TruncatedGaussian(cov, np.inf)
    if isinstance(noise, (BoxTruncatedGaussian, UniformNoise)):
        return BoxTruncatedGaussian(np.sqrt(np.diag(cov)), half)
    with np.errstate(over="ignore", invalid="ignore"):
        L = np.linalg.cholesky(cov)
        Li = np.linalg.inv(L)
        r2 = float(np.max(np.linalg.eigvalsh(Li @ Q @ Li.T)))
    if not np.isfinite(r2):
        raise _Overflow
    return TruncatedGaussian(cov, np.sqrt(r2) * (1.0 + SLACK))


def enlarge_domain(domain: Domain, obs_noise: Noise | None) -> Domain:
    """``domain ⊕ support(obs_noise)``, bounded from outside (see the module notes).

    Parameters
    ----------
    domain : Domain
        The model's domain ``D``.
    obs_noise : Noise or None
        The observation noise ``V``; ``None`` returns ``domain`` itself.

    Returns
    -------
    Domain
        A domain of the same type holding the Minkowski sum ``D ⊕ V`` (exact for
        boxes and, facet by facet, for polytopes; an outer ellipsoid for ellipsoids).

    Raises
    ------
    ParameterTypeError
        If ``domain`` is not a Domain.
    ValidationError
        If ``obs_noise`` is of another dimension or unbounded.
    """
    owner = "enlarge_domain"
    if not isinstance(domain, Domain):
        raise ParameterTypeError(f"The 'domain' parameter of {owner} must be a Domain; got {type(domain).__name__}.")
    obs_noise = check_obs_noise(obs_noise, domain.dim, owner)
    if obs_noise is None:
        return domain
    sup = _support(obs_noise)
    d = domain.dim
    if isinstance(domain, Box):
        e = _box_of(sup, np.eye(d)) * (1.0 + SLACK)
        return Box(domain.lo - e, domain.hi + e)
    if isinstance(domain, Polytope):
        H = domain.H
        if sup[0] == "box":
            s = np.abs(H) @ sup[1]
        else:
            s = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", H, sup[1], H), 0.0))
        h = domain.h + s * (1.0 + SLACK) + SLACK * np.abs(domain.h)
        return Polytope(H, h)
    if isinstance(domain, Ellipsoid):
        Q = _sum_ellipsoids([domain.shape, _ellipsoid_of(sup, np.eye(d))])
        return Ellipsoid(domain.center, Q * (1.0 + SLACK) ** 2)
    raise ParameterTypeError(f"Unknown domain type {type(domain).__name__}.")  # pragma: no cover


def effective_model(model: LinearPhaseModel | MarkovModel, obs_noise: Noise | None = None,
                    steps: int = 1) -> LinearPhaseModel | MarkovModel:
    r"""The model of observations ``steps`` apart under observation noise ``obs_noise`` (see the module notes).

    Continuous models: ``A^k``, ``b_k``, :func:`effective_noise`, :func:`enlarge_domain`.
    Symbol models take no observation noise and are returned as they are (the filter
    forms their ``P^k`` in its packed tables).  One step without observation noise
    returns ``model`` itself.

    Parameters
    ----------
    model : LinearPhaseModel or MarkovModel
        The model.
    obs_noise : Noise, optional
        The observation noise (continuous models only).
    steps : int, default 1
        Steps ``k`` between the observations (``>= 1``).

    Returns
    -------
    LinearPhaseModel or MarkovModel
        The effective model (same policy and label).

    Raises
    ------
    ParameterTypeError
        If ``model`` is not a model.
    ValidationError
        If ``obs_noise`` is given for a symbol model, or is of another dimension.

    Notes
    -----
    .. math:: z_{t+k} = A^k z_t + b_k + e_t, \qquad b_k = \sum_{j<k} A^j b,
              \qquad z_t \in D \oplus V,

    with :math:`e_t` distributed as :func:`effective_noise`.
    """
    owner = "effective_model"
    steps = V.integer(steps, "steps", owner, minimum=1)
    if isinstance(model, MarkovModel):
        if obs_noise is not None:
            raise ValidationError(f"The 'obs_noise' parameter of {owner} applies to continuous models only.")
        return model
    if not isinstance(model, LinearPhaseModel):
        raise ParameterTypeError(f"The 'model' parameter of {owner} must be a LinearPhaseModel; "
                                 f"got {type(model).__name__}.")
    obs_noise = check_obs_noise(obs_noise, model.dim, owner)
    if steps == 1 and obs_noise is None:
        return model
    return _effective_checked(model, obs_noise, steps, owner, _name(model), "model")


def _effective_checked(model, obs_noise, steps, owner, name, param):
    """:func:`_effective_model` of a validated linear model, its refusals named after ``name`` / ``param``."""
    if model.step_scale > 0.0:
        raise ValidationError(f"The {param!r} parameter of {owner}: {name} has step-scaled noise (step_scale="
                              f"{model.step_scale!r}), which has no closed-form k-step or observation-noise model; "
                              f"got steps={steps}, obs_noise={obs_noise!r}.")
    try:
        return _effective_model(model, obs_noise, steps)
    except _Overflow:
        raise _overflow_error(name, model.A, steps, obs_noise, owner) from None


def _effective_model(model, obs_noise, steps):
    d = model.dim
    with np.errstate(over="ignore", invalid="ignore"):
        Ak = np.linalg.matrix_power(model.A, steps)
        bk = np.zeros(d)
        Aj = np.eye(d)
        for _ in range(steps):
            bk = bk + Aj @ model.b
            Aj = model.A @ Aj
    if not (np.isfinite(Ak).all() and np.isfinite(bk).all()):
        raise _Overflow
    noise = _effective_noise(model.noise, model.A, obs_noise, steps)
    return LinearPhaseModel(Ak, bk, noise, enlarge_domain(model.domain, obs_noise), policy=model.policy,
                            label=model.label)


def effective_bank(bank: ModelBank, obs_noise: Noise | None = None, steps: int = 1) -> ModelBank:
    r"""The bank of :func:`effective_model` s (same order, priors, policies, labels and sources).

    Continuous banks only when ``steps > 1`` or ``obs_noise`` is given; with neither the
    bank itself is returned.

    Parameters
    ----------
    bank : ModelBank
        The bank.
    obs_noise : Noise, optional
        The observation noise (bounded), of the bank's dimension.
    steps : int, default 1
        Steps ``k`` between the observations (``>= 1``).

    Returns
    -------
    ModelBank
        The effective bank (``bank`` itself for one step without observation noise).

    Raises
    ------
    ParameterTypeError
        If ``bank`` is not a ModelBank.
    ValidationError
        If a symbol bank is asked for ``steps > 1`` or observation noise.

    See Also
    --------
    ContextFilter : ``ContextFilter(bank, obs_noise=V)`` filters with this bank.

    Notes
    -----
    Every bound is an outer one: a transition that a model of ``bank`` can produce,
    observed through ``obs_noise``, is never ruled out by the model's effective twin
    (the effective noise support holds the Minkowski sum of the residual's terms, the
    effective domain holds :math:`D \oplus V`).

    Examples
    --------
    >>> from ctxfilter import UniformNoise, effective_bank
    >>> from ctxfilter.systems import figure1
    >>> bank = figure1().bank
    >>> eff = effective_bank(bank, obs_noise=UniformNoise([0.01, 0.01]))
    >>> len(eff) == len(bank), eff.labels == bank.labels
    (True, True)
    >>> effective_bank(bank) is bank
    True
    """
    owner = "effective_bank"
    if not isinstance(bank, ModelBank):
        raise ParameterTypeError(f"The 'bank' parameter of {owner} must be a ModelBank; got {type(bank).__name__}.")
    obs_noise = check_obs_noise(obs_noise, bank.dim, owner)
    steps = V.integer(steps, "steps", owner, minimum=1)
    if steps == 1 and obs_noise is None:
        return bank
    if bank.kind != "linear":
        raise ValidationError(f"{owner}: multi-step symbol banks are not ModelBanks (the filter forms P^k itself).")
    # a linear bank, and steps > 1 or obs_noise: every model has an effective twin
    out = [_effective_checked(m, obs_noise, steps, owner, _name(m, i), "bank") for i, m in enumerate(bank.models)]
    return ModelBank(out, bank.priors, sources=bank.sources)
