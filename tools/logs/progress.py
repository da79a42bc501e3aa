"""A small text progress bar for long reads (stderr, only on a terminal unless forced)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """Callable ``bar(fraction)`` drawing ``label [#####.....]  45%  3.2 s`` in place.

    Parameters
    ----------
    label : str
        Text before the bar.
    stream : TextIO
        Where to draw (default stderr).
    width : int
        Bar width in characters.
    min_interval_s : float
        Minimum time between redraws, seconds.
    """

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 30,
                 min_interval_s: float = 0.1) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.min_interval_s = min_interval_s
        self._t0 = time.perf_counter()
        self._last = -1.0
        self._drawn = False

    def __call__(self, fraction: float) -> None:
        now = time.perf_counter()
        if fraction < 1.0 and now - self._last < self.min_interval_s:
            return
        self._last = now
        f = min(max(fraction, 0.0), 1.0)
        fill = round(f * self.width)
        bar = "#" * fill + "." * (self.width - fill)
        self.stream.write(f"\r{self.label} [{bar}] {100 * f:5.1f}%  {now - self._t0:5.1f} s")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        """End the bar's line."""
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False
