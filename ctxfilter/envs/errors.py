"""The exception both simulators raise when a trial must be (re)started.

:class:`ResetNeededError` derives from :class:`ctxfilter.ValidationError` (so
``except ctxfilter.CtxfilterError`` catches it, as it catches every other mistake the
package reports) and from ``gymnasium.error.ResetNeeded`` (so Gymnasium-based code that
catches that keeps working).
"""

from __future__ import annotations

import gymnasium as gym

from ..errors import ValidationError

__all__ = ["ResetNeededError"]


class ResetNeededError(ValidationError, gym.error.ResetNeeded):
    """``step`` was called before ``reset`` or after the trial ended (both envs)."""
