"""Progress lines of the frame-by-frame stages (detect, track): frames done and throughput."""

from __future__ import annotations

import logging
import time

# The name these lines have always been logged under (Progress lived in subscene.detect.common
# until it moved here so that tracking need not import detect). The CLI's log format prints the
# logger name, so it stays, and log output does not change with the move.
logger = logging.getLogger("subscene.detect.common")


class Progress:
    """Logs processed frames and throughput every ``every`` frames."""

    def __init__(self, what: str, total: int, every: int) -> None:
        self.what, self.total, self.every = what, total, max(1, every)
        self.n = 0
        self.t0 = time.perf_counter()

    def step(self, frame: int) -> None:
        self.n += 1
        if self.n % self.every == 0:
            dt = time.perf_counter() - self.t0
            logger.info("%s: frame %d/%d, %.1f frames/s", self.what, frame, self.total,
                        self.n / dt if dt > 0 else float("nan"))

    @property
    def fps(self) -> float:
        dt = time.perf_counter() - self.t0
        return self.n / dt if dt > 0 else float("nan")
