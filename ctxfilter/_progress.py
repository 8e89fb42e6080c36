"""Progress bars for long runs: tqdm on a terminal, nothing otherwise.

One rule for every long-running entry point: a bar is drawn only when it was asked for
(``True``, or ``None`` = "when useful") *and* stderr is a terminal, so logs and CI
output never fill with carriage returns.
"""

from __future__ import annotations

import sys

from tqdm import tqdm

__all__ = ["NoBar", "progress_bar"]


class NoBar:
    """Stands in for a tqdm bar that is off."""

    disable = True

    def update(self, n=1):
        pass

    def set_postfix(self, **kw):
        pass

    def close(self):
        pass


def progress_bar(total: int, enabled: bool | None, desc: str, *, unit: str = "it"):
    """A tqdm bar on stderr when ``enabled`` is not False and stderr is a terminal, else a :class:`NoBar`."""
    if enabled is False or not sys.stderr.isatty():
        return NoBar()
    return tqdm(total=total, desc=desc, unit=unit, leave=False)
