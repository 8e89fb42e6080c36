"""Trials: one run of one controller, kept as one unit (SPEC §1, step 1)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validate as V
from .errors import ParameterTypeError, ValidationError

__all__ = ["Trial"]


@dataclass(frozen=True, eq=False)
class Trial:
    """The observation sequence of one run of one controller.

    Parameters
    ----------
    observations : array_like
        ``(T, d)`` floats (phase-space points) or ``(T,)`` integer symbols.
    policy : int
        The controller that ran.
    annotations : dict, optional
        Performance index, reward, ground-truth labels... — kept for evaluation, never
        shown to the filter.
    """

    observations: np.ndarray
    policy: int
    annotations: dict = field(default_factory=dict)

    def __post_init__(self):
        obs = np.asarray(self.observations)
        if obs.ndim not in (1, 2) or obs.shape[0] == 0:
            raise ValidationError(f"The 'observations' parameter of Trial must be a non-empty (T, d) or (T,) array; "
                                  f"got shape {obs.shape}.")
        if np.issubdtype(obs.dtype, np.integer):
            arr = obs.astype(np.int64)
            arr.setflags(write=False)
        else:
            arr = V.float_array(obs, "observations", "Trial", allow_nan=True)
        object.__setattr__(self, "observations", arr)
        if isinstance(self.policy, bool) or not isinstance(self.policy, (int, np.integer)) or self.policy < 0:
            raise ParameterTypeError(f"The 'policy' parameter of Trial must be a non-negative integer; got {self.policy!r}.")
        object.__setattr__(self, "policy", int(self.policy))
        object.__setattr__(self, "annotations", dict(self.annotations or {}))

    def __len__(self) -> int:
        return self.observations.shape[0]

    def __repr__(self):
        return f"Trial(T={len(self)}, policy={self.policy}, annotations={self.annotations!r})"
