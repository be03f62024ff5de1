"""Fixtures several test modules share. Helper functions live in ``support/``."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from support.scenes import make_scene


@pytest.fixture(scope="session")
def wall_scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, pd.DataFrame]:
    """The two-object wall video of :func:`support.scenes.make_scene` (24 frames, 320x240) and
    its true boxes, written once for detect and track. Read-only: write outputs elsewhere,
    and copy the boxes before changing them."""
    video = tmp_path_factory.mktemp("wall") / "video.mp4"
    return video, make_scene(video)
