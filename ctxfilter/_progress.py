"""Progress bars for long runs: tqdm on a terminal, nothing otherwise.

One rule for every long-running entry point: a bar is drawn only when it was asked for
(``True``, or ``None`` = "when useful") *and* stderr is a terminal, so logs and CI
output never fill with carriage returns.  Where no bar is drawn and the caller has a
``log(text)`` callback, a few plain progress lines go there instead (about five per
phase), so a long phase is never silent in a log.
"""

from __future__ import annotations

import sys
import time

from tqdm import tqdm

__all__ = ["NoBar", "LogProgress", "progress_bar"]


class NoBar:
    """Stands in for a tqdm bar that is off."""

    disable = True

    def update(self, n=1):
        pass

    def set_postfix(self, **kw):
        pass

    def close(self):
        pass


class LogProgress(NoBar):
    """Progress as plain lines through ``log(text)``: one each time another ``1/parts`` of
    ``total`` is done (and at the end), with the elapsed time."""

    def __init__(self, total: int, desc: str, log, *, unit: str = "it", parts: int = 5):
        self.total, self.desc, self.log, self.unit = int(total), desc, log, unit
        self.step = max(1, -(-self.total // parts))
        self.n = 0
        self.next = self.step
        self.t0 = time.perf_counter()

    def update(self, n=1):
        self.n += n
        if self.n >= self.next or self.n >= self.total:
            self.log(f"  {self.desc}: {self.n}/{self.total} {self.unit} [{time.perf_counter() - self.t0:.1f} s]")
            while self.next <= self.n:
                self.next += self.step


def progress_bar(total: int, enabled: bool | None, desc: str, *, unit: str = "it", log=None):
    """A tqdm bar on stderr when ``enabled`` is not False and stderr is a terminal; otherwise
    :class:`LogProgress` lines through ``log`` when given, else a :class:`NoBar`."""
    if enabled is not False and sys.stderr.isatty():
        return tqdm(total=total, desc=desc, unit=unit, leave=False)
    if log is not None:
        return LogProgress(total, desc, log, unit=unit)
    return NoBar()
