"""Phase-space estimation: ``(ε, ε̇)`` from a noisy measurement of ``ε`` alone.

:class:`PhaseEstimator` runs filterpy's ``KalmanFilter`` on a constant-velocity model

.. math:: x_{t+1} = \\begin{pmatrix}1 & Δt\\\\ 0 & 1\\end{pmatrix} x_t + q_t, \\qquad
          z_t = ε_t + r_t

with ``x = (ε, ε̇)``, white-acceleration process noise of variance ``process_var``
(``filterpy.common.Q_discrete_white_noise``) and measurement variance
``measurement_std²``.  Missing measurements (NaN) are skipped (predict only).  With
``smooth=True`` the Rauch–Tung–Striebel smoother gives the estimate from the whole
series (for off-line behavior sampling); the default filter estimate uses only the past
(what an on-line agent has).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from . import _validate as V
from .errors import ValidationError

__all__ = ["PhaseEstimator"]


class PhaseEstimator:
    r"""Estimate ``(ε, ε̇)`` from measured ``ε`` with a constant-velocity Kalman filter.

    Parameters
    ----------
    measurement_std : float
        Standard deviation of the ``ε`` measurement noise.
    process_var : float
        Variance of the white acceleration driving ``ε̇``.
    dt : float
        Time between measurements (``ε̇`` is per unit time; ``dt = 1`` gives per step).
    initial_rate_std : float
        Prior standard deviation of ``ε̇`` at the first measurement.

    Raises
    ------
    ValidationError
        If a parameter is not a positive finite number.

    See Also
    --------
    sample_behavior : records phase points through its ``phase`` argument.

    Notes
    -----
    The state :math:`x_t = (ε_t, \dot ε_t)` follows

    .. math:: x_{t+1} = \begin{pmatrix}1 & Δt\\ 0 & 1\end{pmatrix} x_t + q_t, \qquad
              z_t = ε_t + r_t, \qquad r_t \sim \mathcal N(0, σ_z^2),

    with :math:`q_t` white-acceleration noise of variance ``process_var``; the first
    state is :math:`(z_0, 0)` with covariance :math:`\operatorname{diag}(σ_z^2, σ_{\dot ε}^2)`.
    Needs filterpy (the ``[phase]`` extra).

    Examples
    --------
    >>> import numpy as np
    >>> from ctxfilter import PhaseEstimator
    >>> eps = 1.0 - 0.1 * np.arange(20) + np.random.default_rng(0).normal(0, 0.01, 20)
    >>> y = PhaseEstimator(measurement_std=0.01).estimate(eps, smooth=True)
    >>> y.shape, round(float(y[10, 1]), 2)            # the rate is -0.1 per step
    ((20, 2), -0.1)
    """

    def __init__(self, measurement_std: float, process_var: float = 1e-4, dt: float = 1.0,
                 initial_rate_std: float = 1.0):
        owner = "PhaseEstimator"
        self.measurement_std = V.positive_float(measurement_std, "measurement_std", owner)
        self.process_var = V.positive_float(process_var, "process_var", owner)
        self.dt = V.positive_float(dt, "dt", owner)
        self.initial_rate_std = V.positive_float(initial_rate_std, "initial_rate_std", owner)

    def _filter(self):
        from filterpy.common import Q_discrete_white_noise
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.F = np.array([[1.0, self.dt], [0.0, 1.0]])
        kf.H = np.array([[1.0, 0.0]])
        kf.R = np.array([[self.measurement_std ** 2]])
        kf.Q = Q_discrete_white_noise(dim=2, dt=self.dt, var=self.process_var)
        return kf

    def estimate(self, eps: ArrayLike, *, smooth: bool = False,
                 return_cov: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Phase points ``(ε, ε̇)`` from a series of measured ``ε``.

        Parameters
        ----------
        eps : array_like, shape (T,)
            The measurements; NaN marks a missing one (predict only).
        smooth : bool, default False
            Rauch–Tung–Striebel smoothing (uses the whole series) instead of filtering
            (uses only the past).
        return_cov : bool, default False
            Also return the covariances.

        Returns
        -------
        means : numpy.ndarray, shape (T, 2)
            The filtered (or smoothed) estimates of ``(ε, ε̇)``.  Filtering, the steps
            before the first measurement are NaN (nothing is known yet); smoothing
            carries the first measurement back to them.
        covs : numpy.ndarray, shape (T, 2, 2)
            Their covariances (NaN where the means are); only with ``return_cov``.

        Raises
        ------
        ValidationError
            If ``eps`` is empty or has no measurement at all.
        """
        smooth = V.flag(smooth, "smooth", "PhaseEstimator.estimate")
        return_cov = V.flag(return_cov, "return_cov", "PhaseEstimator.estimate")
        z = V.float_array(np.ravel(eps) if np.ndim(eps) <= 1 else eps, "eps", "PhaseEstimator.estimate", ndim=1,
                          allow_nan=True)
        if z.size == 0:
            raise ValidationError("The 'eps' parameter of PhaseEstimator.estimate must hold at least one measurement.")
        first = np.flatnonzero(~np.isnan(z))
        if first.size == 0:
            raise ValidationError("The 'eps' parameter of PhaseEstimator.estimate has no measurement (all NaN).")
        kf = self._filter()
        kf.x = np.array([[z[first[0]]], [0.0]])
        kf.P = np.diag([self.measurement_std ** 2, self.initial_rate_std ** 2])
        zs = [None if np.isnan(v) else np.array([[v]]) for v in z]
        means, covs, _, _ = kf.batch_filter(zs)
        if smooth:
            means, covs, _, _ = kf.rts_smoother(means, covs)
        out = np.array(means).reshape(-1, 2)
        cov = np.array(covs)
        if not smooth and first[0] > 0:
            # the filter uses only the past: before the first measurement it knows nothing (it was started
            # from that measurement only so that the recursion has a state)
            out[:first[0]] = np.nan
            cov[:first[0]] = np.nan
        return (out, cov) if return_cov else out

    def __repr__(self):
        return (f"PhaseEstimator(measurement_std={self.measurement_std}, process_var={self.process_var}, "
                f"dt={self.dt})")
