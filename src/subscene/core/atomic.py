"""Write outputs so that a failure never leaves a half-written file or folder behind."""

from __future__ import annotations

import logging
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

logger = logging.getLogger(__name__)


@contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` only on success.

    Works for files and folders: the caller writes whatever it likes at the yielded path.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp_dir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    tmp = tmp_dir / target.name
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"nothing was written for {target}")
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        elif target.exists():
            target.unlink()
        os.replace(tmp, target)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)


def remove_stale_temps(target: str | Path) -> list[Path]:
    """Remove the hidden ``.<name>.*`` folders that a killed run of ``target`` left beside it.

    Only :func:`atomic_path` makes folders of that name, and one output is written by one job
    at a time, so whatever matches is left over from an earlier run of the same output.
    """
    target = Path(target)
    if not target.parent.is_dir():
        return []
    stale = [p for p in target.parent.glob(f".{target.name}.*") if p.is_dir()]
    for p in stale:
        shutil.rmtree(p, ignore_errors=True)
        logger.info("removed %s, left by an interrupted run", p)
    return stale


@contextmanager
def exit_on_sigterm() -> Iterator[None]:
    """Turn SIGTERM into ``SystemExit`` so ``finally`` blocks (temporary folders) still run.

    Snakemake and slurm stop a job with SIGTERM, which by default ends Python at once and
    leaves every temporary folder behind. Only the main thread can install a handler; elsewhere
    this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
