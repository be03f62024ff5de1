"""Sources as real cameras write them: counts from decoding, rotation, VFR, image folders."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from mp4edit import (
    break_last_frame,
    media_timescale,
    numbered_frames,
    set_frame_durations,
    set_rotation,
    write_video,
)
from support.scenes import moving_square
from support.tracks import one_track

from subscene.core.errors import InputError
from subscene.core.mot import write_mot
from subscene.core.video import count_frames, iter_frames, list_images, probe, read_frames
from subscene.detect import DetectOptions, run_detect
from subscene.objects.mask import MaskOptions, sample_and_mask


def _grey_number(img: np.ndarray) -> int:
    """Frame number written by numbered_frames (grey level 10 * (n - 1)), read in the
    bottom-right corner, which no rotation moves the red block to."""
    h, w = img.shape[:2]
    return int(round(float(np.median(img[h - 10:, w - 10:])) / 10)) + 1


def test_header_count_one_too_many_decoding_decides(tmp_path: Path):
    video = break_last_frame(write_video(tmp_path / "v.mp4", numbered_frames(12)))
    info = probe(video)
    assert info.header_frames == 12 and info.n_frames == 11 and info.exact
    assert probe(video, exact=False).n_frames == 12  # the estimate, and it says so
    assert not probe(video, exact=False).exact
    assert count_frames(video) == 11
    got = [(f, _grey_number(img)) for f, img in iter_frames(video)]
    assert got == [(i, i) for i in range(1, 12)]
    assert sorted(read_frames(video, [5, 12], missing="skip")) == [5]
    with pytest.raises(InputError, match=r"frames \[12\] are past the end .*11 frames decode"):
        read_frames(video, [5, 12])


def test_motion_detect_and_static_mask_on_a_file_whose_header_overcounts(tmp_path: Path):
    """The phone/webcam case: header 30 frames, 29 decode; detect and mask used to fail with
    'frames [30] are past the end of the video'."""
    frames, boxes = moving_square(30)
    video = break_last_frame(write_video(tmp_path / "v.mp4", frames))
    assert probe(video).header_frames == 30 and count_frames(video) == 29
    det = run_detect(video, tmp_path / "det.txt", DetectOptions(backend="motion"))
    assert det.n_frames == 29 and det.n_detections > 0
    merged = write_mot(one_track(boxes, 1, range(1, 30)), tmp_path / "merged.txt")
    res = sample_and_mask(video, merged, 1, tmp_path / "obj",
                          MaskOptions(samples=6, refine="static"))
    assert res.n_images == 6
    # A track on a frame that does not decode is named, not silently dropped.
    merged = write_mot(one_track(boxes, 1, range(1, 31)), tmp_path / "merged30.txt")
    with pytest.raises(InputError, match=r"frames \[30\]"):
        sample_and_mask(video, merged, 1, tmp_path / "obj30", MaskOptions(samples=30))


def test_file_detections_past_the_decoded_end_are_named(tmp_path: Path):
    video = break_last_frame(write_video(tmp_path / "v.mp4", numbered_frames(12)))
    dets = tmp_path / "given.txt"
    dets.write_text("12,-1,1,1,10,10,1,-1,-1,-1\n")
    with pytest.raises(InputError, match="frame 12, but .* has only 11 frames .*header says 12"):
        run_detect(video, tmp_path / "det.txt", DetectOptions(backend="file", detections=dets))


@pytest.mark.parametrize("degrees", [90, 180, 270])
def test_rotation_metadata_gives_upright_frames(tmp_path: Path, degrees: int):
    video = set_rotation(write_video(tmp_path / "v.mp4", numbered_frames(5)), degrees)
    info = probe(video)
    assert info.rotation == degrees
    upright = (120, 160) if degrees in (90, 270) else (160, 120)
    assert (info.width, info.height) == upright
    # Where the red top-left block of the landscape frames ends up on screen.
    corner = {90: (0, -1), 180: (-1, -1), 270: (-1, 0)}[degrees]
    for f, img in iter_frames(video):
        assert (img.shape[1], img.shape[0]) == upright
        y = 5 if corner[0] == 0 else img.shape[0] - 6
        x = 5 if corner[1] == 0 else img.shape[1] - 6
        assert img[y, x, 2] > 200 and img[y, x, 0] < 50, (f, degrees)
        assert img[img.shape[0] // 2, img.shape[1] // 2, 2] < 200 or degrees == 180


def test_variable_frame_rate_keeps_every_frame_in_order(tmp_path: Path):
    video = write_video(tmp_path / "v.mp4", numbered_frames(20))
    unit = media_timescale(video) // 30
    # 10 frames at 30 fps, 5 at 10 fps, 5 at 60 fps: a phone dropping its rate in dim light.
    set_frame_durations(video, [unit] * 10 + [3 * unit] * 5 + [unit // 2] * 5)
    assert probe(video).n_frames == 20
    assert [_grey_number(img) for _, img in iter_frames(video)] == list(range(1, 21))
    assert [f for f, _ in iter_frames(video, stride=3)] == [1, 4, 7, 10, 13, 16, 19]


def _image_folder(folder: Path, frames: list[np.ndarray], names: list[str]) -> Path:
    folder.mkdir()
    for img, name in zip(frames, names, strict=True):
        cv2.imwrite(str(folder / name), img)
    return folder


def test_folder_of_images_is_a_source_in_natural_name_order(tmp_path: Path):
    frames = numbered_frames(12)
    names = [f"IMG_{i}.png" for i in range(1, 13)]  # IMG_2 before IMG_10
    folder = _image_folder(tmp_path / "photos", frames, names)
    (folder / "notes.txt").write_text("not an image")
    (folder / ".thumb.png").write_bytes(b"")
    assert [p.name for p in list_images(folder)] == names
    info = probe(folder)
    assert (info.width, info.height, info.n_frames, info.exact) == (160, 120, 12, True)
    assert [(f, _grey_number(img)) for f, img in iter_frames(folder, stride=5)] == \
        [(1, 1), (6, 6), (11, 11)]
    assert _grey_number(read_frames(folder, [10])[10]) == 10
    with pytest.raises(InputError, match=r"frames \[13\] are past the end"):
        read_frames(folder, [13])


def test_folder_with_images_of_another_size_names_the_file(tmp_path: Path):
    frames = numbered_frames(3)
    frames[2] = cv2.resize(frames[2], (80, 60))
    folder = _image_folder(tmp_path / "photos", frames, ["a.jpg", "b.jpg", "c.jpg"])
    with pytest.raises(InputError, match=r"c\.jpg: frame 3 is 80x60 .* first image .* 160x120"):
        list(iter_frames(folder))
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="folder without images"):
        probe(tmp_path / "empty")


def test_detect_and_mask_accept_a_folder_of_images(tmp_path: Path):
    frames, boxes = moving_square(24)
    folder = _image_folder(tmp_path / "photos", frames, [f"{i:03d}.png" for i in range(1, 25)])
    det = run_detect(folder, tmp_path / "det.txt", DetectOptions(backend="motion"))
    assert det.n_frames == 24 and det.n_detections > 0
    found = pd.read_csv(det.detections, header=None)
    row = found[found[0] == 12].iloc[0]
    x, y, w, h = boxes[11]
    assert abs(row[2] - x) < 8 and abs(row[3] - y) < 8  # the moving square, frame 12
    merged = write_mot(one_track(boxes, 1, range(1, 25)), tmp_path / "merged.txt")
    res = sample_and_mask(folder, merged, 1, tmp_path / "obj",
                          MaskOptions(samples=5, refine="static"))
    assert res.n_images == 5
    raw = cv2.imread(str(res.raw / "000024.jpg"))
    # Frame 24 is the 24th image (JPEG changes noise a lot, so: the closest of all images).
    errors = [np.abs(raw.astype(int) - f).mean() for f in frames]
    assert int(np.argmin(errors)) == 23
