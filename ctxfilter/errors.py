"""Exceptions raised by ctxfilter.

Every exception ctxfilter raises on purpose derives from :class:`CtxfilterError`, and
also from the built-in class a user would catch for that kind of problem
(``ValueError`` for bad values, ``TypeError`` for bad types, ``RuntimeError`` for an
event such as an empty context set under ``on_empty="raise"``).
"""

from __future__ import annotations

__all__ = [
    "CtxfilterError",
    "ValidationError",
    "ParameterTypeError",
    "FileFormatError",
    "EmptyContextError",
    "MissingDependencyError",
    "CtxfilterWarning",
    "OutlierWarning",
]


class CtxfilterError(Exception):
    """Base class of all ctxfilter errors."""


class ValidationError(CtxfilterError, ValueError):
    """A parameter has the right type but a wrong value, shape or structure."""


class ParameterTypeError(CtxfilterError, TypeError):
    """A parameter has the wrong type (e.g. strings where numbers are expected)."""


class FileFormatError(CtxfilterError, ValueError):
    """A saved file is damaged, edited, of another kind, or of a newer format."""


class EmptyContextError(CtxfilterError, RuntimeError):
    """Every model was ruled out and the filter was built with ``on_empty="raise"``.

    Parameters
    ----------
    message : str
        The error message.
    step : int, optional
        See the attribute.

    Attributes
    ----------
    step : int or None
        Index of the observation (within the trajectory given to ``run``) that ruled
        the last models out; ``None`` for a single ``update``.
    """

    def __init__(self, message: str, step: int | None = None):
        super().__init__(message)
        self.step = step


class MissingDependencyError(CtxfilterError, ImportError):
    """An optional part of ctxfilter was used without its extra installed.

    The message names the extra: ``pip install "ctxfilter[envs]"`` (gymnasium, pymunk),
    ``"ctxfilter[plot]"`` (matplotlib), ``"ctxfilter[dask]"`` or ``"ctxfilter[all]"``.
    """


class CtxfilterWarning(UserWarning):
    """Base class of the warnings ctxfilter issues."""


class OutlierWarning(CtxfilterWarning):
    """A fitted trial holds an isolated point far outside the rest.

    "Far" is more than 1e6 times the spread of the other points from the trial's
    median: the least-squares fit is then dominated by that one point (a 1e12 glitch
    among unit-scale points fits ``A`` entries of ±3e10).  The fit goes on — drop or
    repair the observation (NaN marks it missing) if it is a glitch.
    """
