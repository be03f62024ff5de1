"""How many threads a stage's ``threads`` setting means on this machine."""

from __future__ import annotations

import os


def thread_count(threads: int) -> int:
    """``threads``, or the cores this process may run on when it is 0 (all cores; -1, scipy's
    spelling, means the same)."""
    if threads > 0:
        return threads
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)
