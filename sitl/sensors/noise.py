"""Standard-normal draws in blocks: one numpy call per few thousand samples, floats per sample."""

from __future__ import annotations

import numpy as np


class GaussianBlocks:
    """Rows of ``width`` independent N(0, 1) floats from a seeded Generator, drawn in blocks.

    The hot path takes one Python list per sample (no tiny numpy arrays); the stream is a pure
    function of the Generator's seed, whatever the block size. Blocks are small because a refill
    happens inside a control tick of the real-time vehicle (its rotor-failure detector's IMU
    model): 4096 rows took 4-20 ms per refill (the draw, then 4096 lists), the stall the loop
    watchdog found as the process's own in a 10-minute ``bench loop``; 256 rows take <= 0.2 ms
    and cost less per sample.
    """

    def __init__(self, rng: np.random.Generator, width: int, rows: int = 256) -> None:
        self._rng = rng
        self._width = width
        self._rows = rows
        self._block: list[list[float]] = []
        self._i = 0

    def next(self) -> list[float]:
        if self._i >= len(self._block):
            self._block = self._rng.standard_normal((self._rows, self._width)).tolist()
            self._i = 0
        row = self._block[self._i]
        self._i += 1
        return row
