"""`--time-limit`'s rule, for any host loop of units (training chunks, ARS iterations).

A loop stops at the last unit boundary from which the next unit, timed as the longest one so far
after the first (mostly compiling), would end past the limit counted from `Deadline`'s creation;
the first unit always runs, and so does the one being timed when no earlier one was.
"""

from __future__ import annotations

import time
from typing import Callable, Optional


class Deadline:
    """`start()` as each unit begins, `out_of_time()` before its last step (evaluation,
    checkpoint) decides whether the loop ends there, `done()` once the unit is over."""

    def __init__(self, seconds: Optional[float], clock: Optional[Callable[[], float]] = None):
        self.seconds, self._clock = seconds, clock or time.time
        self._t_start = self._t_unit = self._clock()
        self._longest_s, self._units = 0.0, 0

    def start(self) -> None:
        self._t_unit = self._clock()

    def out_of_time(self) -> bool:
        if self.seconds is None:
            return False
        now = self._clock()
        next_s = max(self._longest_s, now - self._t_unit if self._units else 0.0)
        return now - self._t_start + next_s > self.seconds

    def done(self) -> None:
        if self._units:   # the first unit's time is mostly compiling
            self._longest_s = max(self._longest_s, self._clock() - self._t_unit)
        self._units += 1
