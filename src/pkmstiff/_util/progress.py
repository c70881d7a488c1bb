"""Progress on standard error for work that takes more than a few seconds (leaf module).

:class:`ProgressBar` draws ``done/total`` with an ETA (maps, sweeps, FEA solves, identification);
:func:`status` prints one line for a stage whose length is not known in advance ("meshing ...").
Both write to stderr, never to stdout, so that piped results stay clean.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

__all__ = ["ProgressBar", "status"]


class ProgressBar:
    """A small progress bar with ETA on a text stream (stderr by default).

    Call it as ``bar(done, total)`` (the signature of :func:`stiffness_map`'s ``progress``); it
    redraws at most every ``interval`` seconds on a terminal (every ``interval_file`` seconds, one
    line each, when the stream is not a terminal) and finishes the line when ``done == total`` or
    :meth:`close` is called.
    """

    def __init__(self, stream=None, label: str = "map", width: int = 30, interval: float = 0.2,
                 interval_file: float = 10.0):
        self.stream = sys.stderr if stream is None else stream
        self.label, self.width = label, width
        isatty = getattr(self.stream, "isatty", lambda: False)
        self.tty = bool(isatty())
        self.interval = interval if self.tty else interval_file
        self.start = None
        self._last = -math.inf
        self._open = False

    @staticmethod
    def _clock(seconds: float) -> str:
        if not np.isfinite(seconds):
            return "--:--"
        s = int(round(seconds))
        h, rem = divmod(s, 3600)
        return f"{h}:{rem // 60:02d}:{rem % 60:02d}" if h else f"{rem // 60:02d}:{rem % 60:02d}"

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if self.start is None:
            self.start = now
        finished = done >= total
        if not finished and now - self._last < self.interval:
            return
        self._last = now
        elapsed = now - self.start
        frac = done / total if total else 1.0
        eta = elapsed / done * (total - done) if done else math.inf
        filled = int(round(self.width * frac))
        bar = "#" * filled + "-" * (self.width - filled)
        text = (f"{self.label} [{bar}] {done}/{total} ({100 * frac:5.1f}%) "
                f"elapsed {self._clock(elapsed)} ETA {self._clock(eta)}")
        if self.tty:
            self.stream.write("\r" + text)
            self._open = True
            if finished:
                self.close()
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False


def status(message: str, stream=None) -> None:
    """Print one progress line ``pkmstiff: <message>`` on stderr (or ``stream``) and flush it."""
    stream = sys.stderr if stream is None else stream
    stream.write(f"pkmstiff: {message}\n")
    stream.flush()
