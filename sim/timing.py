"""Where an episode's wall time goes: seconds and calls per stage.

The stages are the loop's: ``render`` (the camera), ``physics`` (``stepSimulation``),
``perception``, ``ik`` (the executor's joint targets), ``http`` (decision round trips),
``reach`` (ring_transfer: each arm's workspace for the observation's ``reach`` lists);
``surgkb bench episode`` adds ``report``. What is left of the episode's wall time is the
rest of the loop (DMP steps, bookkeeping).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager


class StageTimes:
    """Accumulates wall-clock seconds and calls per named stage."""

    def __init__(self) -> None:
        self.seconds: Counter[str] = Counter()
        self.calls: Counter[str] = Counter()

    @contextmanager
    def measure(self, stage: str) -> Iterator[None]:
        started = time.perf_counter()
        try:
            yield
        finally:
            self.add(stage, time.perf_counter() - started)

    def add(self, stage: str, seconds: float, calls: int = 1) -> None:
        self.seconds[stage] += seconds
        self.calls[stage] += calls

    def to_json(self) -> dict[str, dict[str, float]]:
        """``{stage: {"seconds", "calls"}}``."""
        return {
            stage: {"seconds": round(self.seconds[stage], 6), "calls": self.calls[stage]}
            for stage in self.seconds
        }
