"""Run a pycolmap call in a forked child, so that a crash in native code ends the child only.

COLMAP 4's two-view verification segfaulted inside PoseLib's shared-focal 6-point solver on
one frame set of the demo (the multi scene's car, 67 raw frames): every time, with the same
RANSAC seed, taking the whole workflow down with it. In a child the crash is an exit status
the stage can answer (another seed, or an NA result) instead of the end of the run.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
from collections.abc import Callable
from typing import Any

logger = logging.getLogger(__name__)


class ChildCrashed(RuntimeError):
    """The child died of a signal (``signal_name``) or failed (``exitcode`` > 0)."""

    def __init__(self, what: str, exitcode: int) -> None:
        self.exitcode = exitcode
        self.signal_name = signal.Signals(-exitcode).name if exitcode < 0 else None
        how = (f"crashed ({self.signal_name})" if self.signal_name
               else f"failed (exit status {exitcode}; its error is in the log above)")
        super().__init__(f"{what} {how}")


def _child(fn: Callable[..., Any], args: tuple) -> None:
    try:
        fn(*args)
    except BaseException:  # noqa: BLE001 - reported through the exit status
        logger.exception("%s failed in the child process", getattr(fn, "__name__", fn))
        os._exit(1)
    os._exit(0)


def run_forked(what: str, fn: Callable[..., Any], *args: Any) -> None:
    """``fn(*args)`` in a forked child (its effects must be on disk); raise ChildCrashed when it
    does not exit cleanly. Fork keeps pycolmap's option objects as they are, unpickled."""
    ctx = multiprocessing.get_context("fork")
    # daemon: a cancelled job (SIGTERM on the parent) takes the child with it
    child = ctx.Process(target=_child, args=(fn, args), daemon=True)
    child.start()
    child.join()
    if child.exitcode != 0:
        raise ChildCrashed(what, int(child.exitcode or 0))
