"""Event counters for batch loops, numpy only."""

from __future__ import annotations

import numpy as np


class ByteCounts:
    """Per-element counts of boolean events (at most one per element and :meth:`add`).

    Added in bytes, a quarter of the memory traffic of int32 in a loop that runs
    at every step of thousands of runs, and flushed into int64 totals before a
    byte can overflow.

    Parameters
    ----------
    shape : tuple of int
    """

    FLUSH_EVERY = 255

    def __init__(self, shape: tuple[int, ...]):
        self.totals = np.zeros(shape, np.int64)
        self._recent = np.zeros(shape, np.uint8)
        self._adds = 0

    def add(self, events: np.ndarray) -> None:
        """Count the true elements of the boolean array ``events``."""
        np.add(self._recent, events.view(np.uint8), out=self._recent)
        self._adds += 1
        if self._adds == self.FLUSH_EVERY:
            self.flush()

    def flush(self) -> None:
        """Add the recent counts to the totals (uint8 buffers would overflow past 255)."""
        self.totals += self._recent
        self._recent[:] = 0
        self._adds = 0

    def current(self) -> np.ndarray:
        """The counts so far (a new array)."""
        return self.totals + self._recent
