"""Progress of an identification for :func:`identify`'s ``progress``: stage lines and, during
the fit, rate-limited lines with the evaluations so far."""

from __future__ import annotations

import sys
import time

from .._util.progress import status
from ..errors import InputError

__all__ = ["Reporter"]


class Reporter:
    """Progress of a fit for :func:`identify`'s ``progress``.

    With a callable: every stage line at once, and during the fit a line at most every
    ``interval`` seconds (the optimizer may evaluate the model thousands of times). With ``True``
    (status lines on stderr) the same on a terminal; when stderr is not a terminal (a log file,
    a pipe) only a long fit reports: nothing in its first ``quiet`` seconds, then a line every
    ``quiet`` seconds and the remaining stages, so that a fit of a second leaves no noise.
    """

    def __init__(self, progress, label: str = "identify", interval: float = 2.0,
                 quiet: float = 10.0):
        self.delayed = False
        if progress is True:
            progress = status
            isatty = getattr(sys.stderr, "isatty", None)
            if not (isatty and isatty()):
                self.delayed, interval = True, quiet
        elif progress is not None and not callable(progress):
            raise InputError(f"progress must be None, True or a callable taking one message, got "
                             f"{type(progress).__name__}", argument="progress")
        self.progress, self.label, self.interval = progress, label, interval
        self.clock = time.perf_counter
        self.start = self.last = self.clock()
        self.pending = None      # a delayed stage line, shown once the fit turns out to be long
        self.shown = False

    def _emit(self, message: str) -> None:
        self.progress(f"{self.label}: {message}")
        self.last, self.shown = self.clock(), True

    def stage(self, message: str) -> None:
        """Report a stage of the fit (held back off a terminal until the fit turns out long)."""
        if self.progress is None:
            return
        if self.delayed and not self.shown:
            self.pending = message
            return
        self._emit(message)

    def tick(self, evaluations: int, rms: float) -> None:
        """Report the fit's state after a model evaluation, at most every ``interval`` seconds."""
        if self.progress is None:
            return
        now = self.clock()
        if now - self.last >= self.interval:
            if self.pending is not None:
                self._emit(self.pending)
                self.pending = None
            self._emit(f"{evaluations} model evaluations, rms relative residual {rms:.4g}, "
                       f"{now - self.start:.0f} s")
