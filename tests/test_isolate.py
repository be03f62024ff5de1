"""A native crash in pycolmap ends a child process, not the stage."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from subscene.reconstruction.isolate import ChildCrashed, run_forked
from subscene.reconstruction.options import ReconstructOptions
from subscene.reconstruction.sfm import features
from subscene.reconstruction.sfm.features import match_guarded
from subscene.reconstruction.sfm.settings import colmap_settings


def _segfault() -> None:
    os.kill(os.getpid(), signal.SIGSEGV)


def _raise() -> None:
    raise ValueError("bad input")


def _write(path: Path) -> None:
    path.write_text("done")


def test_a_crash_or_an_error_in_the_child_is_an_exception_in_the_parent(tmp_path):
    with pytest.raises(ChildCrashed, match=r"matching crashed \(SIGSEGV\)") as crash:
        run_forked("matching", _segfault)
    assert crash.value.signal_name == "SIGSEGV"
    with pytest.raises(ChildCrashed, match="exit status 1") as error:
        run_forked("matching", _raise)
    assert error.value.signal_name is None
    run_forked("writing", _write, tmp_path / "out.txt")
    assert (tmp_path / "out.txt").read_text() == "done"


def test_matching_that_crashes_runs_again_with_the_next_seed(tmp_path, monkeypatch):
    pycolmap = pytest.importorskip("pycolmap")
    db = tmp_path / "database.db"
    db.write_text("features")

    def fake_match(path: Path, matcher: str, settings, pairs: Path | None = None) -> None:
        seed = settings.verification.ransac.random_seed
        # a crashed try may leave half-written matches: the next starts from the features
        assert path.read_text() == "features"
        if seed == 0:
            path.write_text("half")
            _segfault()
        path.write_text(f"matched with seed {seed}")

    monkeypatch.setattr(features, "match_features", fake_match)
    settings = colmap_settings(ReconstructOptions(), None, None)
    assert isinstance(settings.verification, pycolmap.TwoViewGeometryOptions)
    match_guarded(db, "exhaustive", settings)
    assert db.read_text() == "matched with seed 1"
    assert settings.verification.ransac.random_seed == 0  # the settings are left as given
    assert sorted(p.name for p in tmp_path.iterdir()) == ["database.db"]

    def always(path: Path, matcher: str, settings, pairs: Path | None = None) -> None:
        _segfault()

    monkeypatch.setattr(features, "match_features", always)
    with pytest.raises(ChildCrashed, match="SIGSEGV"):
        match_guarded(db, "exhaustive", settings)
