"""Sampling and masking: the subscene a user hands to COLMAP."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from subscene.core.errors import ConfigError, InputError
from subscene.core.mot import write_mot
from subscene.objects.mask import MaskOptions, sample_and_mask, sample_frames


def _video(path: Path, n: int = 30, size=(160, 120)) -> list[tuple[int, int, int, int]]:
    """A textured square moving right over a textured background; returns its true boxes."""
    rng = np.random.default_rng(0)
    bg = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    tex = rng.integers(0, 255, (30, 30, 3), dtype=np.uint8)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, size)
    boxes = []
    for i in range(n):
        img = bg.copy()
        x, y = 10 + 3 * i, 40
        img[y:y + 30, x:x + 30] = tex
        writer.write(img)
        boxes.append((x, y, 30, 30))
    writer.release()
    return boxes


def _tracks(boxes, track_id: int = 7, frames=None) -> pd.DataFrame:
    frames = frames or range(1, len(boxes) + 1)
    return pd.DataFrame([
        {"frame": f, "id": track_id, "left": boxes[f - 1][0], "top": boxes[f - 1][1],
         "width": boxes[f - 1][2], "height": boxes[f - 1][3], "conf": 1.0, "x": -1, "y": -1, "z": -1}
        for f in frames
    ])


def test_sample_frames_is_uniform_and_keeps_ends():
    got = sample_frames(np.arange(1, 101), 5)
    assert len(got) == 5 and got[0] == 1 and got[-1] == 100
    assert np.ptp(np.diff(got)) <= 1  # evenly spaced to within rounding
    # Uniform over the frames where the object is present, not over the video.
    assert set(sample_frames(np.r_[1:11, 91:101], 4).tolist()) <= set(np.r_[1:11, 91:101])
    assert sample_frames(np.array([3, 1, 2]), 10).tolist() == [1, 2, 3]


def test_mask_blackens_outside_padded_box_and_writes_colmap_masks(tmp_path):
    video = tmp_path / "v.mp4"
    boxes = _video(video)
    merged = write_mot(_tracks(boxes), tmp_path / "merged.txt")
    res = sample_and_mask(video, merged, 7, tmp_path / "obj", MaskOptions(n_samples=6, pad=0.2))
    names = sorted(p.name for p in res.images.iterdir())
    assert len(names) == 6 and names[0] == "000001.jpg" and names[-1] == "000030.jpg"
    assert sorted(p.name for p in res.masks.iterdir()) == [n + ".png" for n in names]
    assert sorted(p.name for p in res.raw.iterdir()) == names
    frames = pd.read_csv(res.frames_csv)
    for row in frames.itertuples():
        img = cv2.imread(str(res.images / row.image))
        mask = cv2.imread(str(res.masks / f"{row.image}.png"), cv2.IMREAD_GRAYSCALE)
        x, y, w, h = boxes[row.frame - 1]
        # The object (with its padding) survives, everything else is black (JPEG: near black).
        assert mask[y + 2:y + h - 2, x + 2:x + w - 2].min() == 255
        assert (mask == 255).sum() == row.width * row.height
        outside = img[mask == 0]
        assert outside.mean() < 3
        raw = cv2.imread(str(res.raw / row.image))
        assert raw[mask == 0].mean() > 50  # the raw variant keeps the background


def test_mask_unknown_id_and_missing_video_are_clear_errors(tmp_path):
    video = tmp_path / "v.mp4"
    boxes = _video(video, n=5)
    merged = write_mot(_tracks(boxes), tmp_path / "merged.txt")
    with pytest.raises(InputError, match="no track with id 3"):
        sample_and_mask(video, merged, 3, tmp_path / "obj", MaskOptions(n_samples=3))
    with pytest.raises(InputError, match="video not found"):
        sample_and_mask(tmp_path / "nope.mp4", merged, 7, tmp_path / "obj", MaskOptions(n_samples=3))
    assert not (tmp_path / "obj").exists()
    with pytest.raises(ConfigError, match="refine"):
        MaskOptions(refine="magic")


def test_grabcut_refinement_keeps_the_object(tmp_path):
    video = tmp_path / "v.mp4"
    boxes = _video(video, n=4)
    merged = write_mot(_tracks(boxes), tmp_path / "merged.txt")
    res = sample_and_mask(video, merged, 7, tmp_path / "obj",
                          MaskOptions(n_samples=4, pad=0.5, refine="grabcut"))
    mask = cv2.imread(str(res.masks / "000001.jpg.png"), cv2.IMREAD_GRAYSCALE)
    x, y, w, h = boxes[0]
    assert (mask[y:y + h, x:x + w] == 255).mean() > 0.9


def test_static_refinement_drops_background_inside_the_box(tmp_path):
    """A fixed camera: background pixels inside the padded box are blacked out too."""
    video = tmp_path / "v.mp4"
    boxes = _video(video, n=30)
    merged = write_mot(_tracks(boxes), tmp_path / "merged.txt")
    res = sample_and_mask(video, merged, 7, tmp_path / "obj",
                          MaskOptions(n_samples=5, pad=0.5, refine="static"))
    for row in pd.read_csv(res.frames_csv).itertuples():
        mask = cv2.imread(str(res.masks / f"{row.image}.png"), cv2.IMREAD_GRAYSCALE)
        x, y, w, h = boxes[row.frame - 1]
        assert (mask[y + 3:y + h - 3, x + 3:x + w - 3] == 255).mean() > 0.95
        pad_region = np.zeros_like(mask, bool)
        pad_region[row.top:row.top + row.height, row.left:row.left + row.width] = True
        pad_region[max(y - 4, 0):y + h + 4, max(x - 4, 0):x + w + 4] = False
        # The padding is background seen in other frames: (almost) all of it is dropped.
        assert (mask[pad_region] == 255).mean() < 0.05
