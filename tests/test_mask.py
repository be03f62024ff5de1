"""Sampling and masking: the subscene a user hands to COLMAP."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from support.scenes import moving_square
from support.tracks import one_track

from subscene.core.errors import ConfigError, InputError
from subscene.core.mot import write_mot
from subscene.objects.mask import MaskOptions, sample_and_mask, sample_frames
from subscene.objects.views import added_frames
from subscene.synth import SynthOptions, generate


def _video(path: Path, n: int = 30, size=(160, 120)) -> list[tuple[int, int, int, int]]:
    """A textured square moving right over a textured background; returns its true boxes."""
    frames, boxes = moving_square(n, size)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, size)
    for img in frames:
        writer.write(img)
    writer.release()
    return boxes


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
    merged = write_mot(one_track(boxes), tmp_path / "merged.txt")
    res = sample_and_mask(video, merged, 7, tmp_path / "obj",
                          MaskOptions(samples=6, pad=0.2, refine="none"))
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
    # without the static refinement nothing is known to be a static occluder
    assert not cv2.imread(str(res.occluders), cv2.IMREAD_GRAYSCALE).any()


def test_mask_unknown_id_and_missing_video_are_clear_errors(tmp_path):
    video = tmp_path / "v.mp4"
    boxes = _video(video, n=5)
    merged = write_mot(one_track(boxes), tmp_path / "merged.txt")
    with pytest.raises(InputError, match="no track with id 3"):
        sample_and_mask(video, merged, 3, tmp_path / "obj", MaskOptions(samples=3))
    with pytest.raises(InputError, match="video not found"):
        sample_and_mask(tmp_path / "nope.mp4", merged, 7, tmp_path / "obj", MaskOptions(samples=3))
    assert not (tmp_path / "obj").exists()
    with pytest.raises(ConfigError, match="refine"):
        MaskOptions(refine="magic")


def test_grabcut_refinement_keeps_the_object(tmp_path):
    video = tmp_path / "v.mp4"
    boxes = _video(video, n=4)
    merged = write_mot(one_track(boxes), tmp_path / "merged.txt")
    res = sample_and_mask(video, merged, 7, tmp_path / "obj",
                          MaskOptions(samples=4, pad=0.5, refine="grabcut"))
    mask = cv2.imread(str(res.masks / "000001.jpg.png"), cv2.IMREAD_GRAYSCALE)
    x, y, w, h = boxes[0]
    assert (mask[y:y + h, x:x + w] == 255).mean() > 0.9


def test_static_refinement_drops_background_inside_the_box(tmp_path):
    """A fixed camera: background pixels inside the padded box are blacked out too."""
    video = tmp_path / "v.mp4"
    boxes = _video(video, n=30)
    merged = write_mot(one_track(boxes), tmp_path / "merged.txt")
    res = sample_and_mask(video, merged, 7, tmp_path / "obj",
                          MaskOptions(samples=5, pad=0.5, refine="static"))
    for row in pd.read_csv(res.frames_csv).itertuples():
        mask = cv2.imread(str(res.masks / f"{row.image}.png"), cv2.IMREAD_GRAYSCALE)
        x, y, w, h = boxes[row.frame - 1]
        assert (mask[y + 3:y + h - 3, x + 3:x + w - 3] == 255).mean() > 0.95
        pad_region = np.zeros_like(mask, bool)
        pad_region[row.top:row.top + row.height, row.left:row.left + row.width] = True
        pad_region[max(y - 4, 0):y + h + 4, max(x - 4, 0):x + w + 4] = False
        # The padding is background seen in other frames: (almost) all of it is dropped.
        assert (mask[pad_region] == 255).mean() < 0.05


def _turning_behind_a_post(path: Path, n: int = 40, size=(160, 120)):
    """An object that stays in its box and changes every frame (it turns), with a static post
    in front of it; the object's box always covers the post."""
    rng = np.random.default_rng(1)
    bg = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, size)
    box = (50, 30, 60, 60)
    post = (slice(25, 100), slice(74, 86))
    for _ in range(n):
        img = bg.copy()
        img[30:90, 50:110] = cv2.resize(rng.integers(0, 255, (6, 6, 3), dtype=np.uint8), (60, 60),
                                        interpolation=cv2.INTER_NEAREST)
        img[post] = (40, 160, 220)
        writer.write(img)
    writer.release()
    return [box] * n, post


def test_static_refinement_drops_a_static_occluder_inside_the_box(tmp_path):
    """Issue 8: a pillar in front of a turning object is static, hence background, although
    the object's box covers it in every frame (no frame shows the background there)."""
    video = tmp_path / "v.mp4"
    boxes, post = _turning_behind_a_post(video)
    merged = write_mot(one_track(boxes), tmp_path / "merged.txt")
    res = sample_and_mask(video, merged, 7, tmp_path / "obj",
                          MaskOptions(samples=8, pad=0.1, refine="static"))
    for row in pd.read_csv(res.frames_csv).itertuples():
        mask = cv2.imread(str(res.masks / f"{row.image}.png"), cv2.IMREAD_GRAYSCALE) > 0
        in_box = np.zeros_like(mask)
        in_box[30:90, 50:110] = True
        occluder = np.zeros_like(mask)
        occluder[post] = True
        assert mask[occluder & in_box].mean() < 0.05
        assert mask[in_box & ~occluder].mean() > 0.95  # the object itself stays
    # densification is told where the post hides the object: the post, not the background
    marked = cv2.imread(str(res.occluders), cv2.IMREAD_GRAYSCALE) > 0
    assert marked.shape == occluder.shape
    assert marked[occluder & in_box].mean() > 0.9 and marked[~occluder].mean() < 0.02


def _turning_in_a_loose_box(path: Path, n: int = 40, size=(160, 120)):
    """A turning object whose width changes (side on: 60 px, end on: 30 px) inside a box
    that stays 60 px wide, as a loose detector box does: the background beside the narrow
    object is never outside the box, and the wide object hides it most of the time. A
    plain patch in the object's middle changes shade slowly, as it turns under the light."""
    rng = np.random.default_rng(2)
    bg = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, size)
    narrow = [(k // 8) % 3 == 2 for k in range(n)]  # a third of the frames, 8 at a time
    for k in range(n):
        img = bg.copy()
        x0, x1 = (65, 95) if narrow[k] else (50, 110)
        img[30:90, x0:x1] = cv2.resize(rng.integers(0, 255, (6, 6, 3), dtype=np.uint8),
                                       (x1 - x0, 60), interpolation=cv2.INTER_NEAREST)
        img[50:70, 72:88] = (30 + 3 * k, 200 - 2 * k, 120)
        writer.write(img)
    writer.release()
    return [(50, 30, 60, 60)] * n, narrow


def test_static_refinement_drops_background_a_loose_box_always_covers(tmp_path):
    """Background beside a narrow view of the object goes although no frame shows it
    outside the box: it does not change between neighbouring frames. The object's plain
    patch barely changes between them either, but the object encloses it, so it stays."""
    video = tmp_path / "v.mp4"
    boxes, narrow = _turning_in_a_loose_box(video)
    merged = write_mot(one_track(boxes), tmp_path / "merged.txt")
    res = sample_and_mask(video, merged, 7, tmp_path / "obj",
                          MaskOptions(samples=20, pad=0.0, refine="static"))
    flanks = np.zeros((120, 160), bool)
    flanks[34:86, 52:62] = flanks[34:86, 98:108] = True
    patch = np.zeros_like(flanks)
    patch[52:68, 74:86] = True
    seen = 0
    for row in pd.read_csv(res.frames_csv).itertuples():
        mask = cv2.imread(str(res.masks / f"{row.image}.png"), cv2.IMREAD_GRAYSCALE) > 0
        object_px = np.zeros_like(mask)
        if narrow[row.frame - 1]:
            object_px[33:87, 68:92] = True
            if narrow[row.frame - 3] and narrow[row.frame + 1]:  # its neighbours too: still
                seen += 1
                assert mask[flanks].mean() < 0.1, row.frame
        else:
            object_px[33:87, 53:107] = True
        assert mask[object_px].mean() > 0.95, row.frame
        assert mask[patch].all(), row.frame
    assert seen >= 2  # frames 19 and 22 of the 20 sampled


def test_multi_demo_pillar_leaves_the_truck_images(tmp_path):
    """The generated multi scene: the pillar's pixels inside the truck's box are blacked out
    (from 77 % kept to 4 % at 480x270 before/after), the truck's own pixels are kept."""
    from subscene.core.mot import read_gt
    from subscene.synth.generate import SynthOptions, generate
    from subscene.synth.render import Instance, Renderer
    from subscene.synth.scenes import build_scene

    w, h, n = 320, 180, 48
    scene_dir = generate("multi", tmp_path / "multi",
                         SynthOptions(seed=0, width=w, height=h, frames=n)).root
    scene = build_scene("multi", ["truck", "car"], 0, n, w, h, 1.0, 0.5, None)
    post = scene.parts[-1]  # the pillar: scenery (id 0) in the generator's instance masks
    renderer = Renderer(scene.light)
    try:
        pillar = renderer.render([Instance(post.drawable, post.models[0], 9)], scene.views[0],
                                 scene.camera, colour=False).ids == 9
    finally:
        renderer.release()
        scene.release()
    gt = read_gt(scene_dir / "gt" / "gt.txt")
    tracks = gt.assign(conf=1.0, x=-1, y=-1, z=-1)[
        ["frame", "id", "left", "top", "width", "height", "conf", "x", "y", "z"]]
    merged = write_mot(tracks, tmp_path / "merged.txt")
    res = sample_and_mask(scene_dir / "video.mp4", merged, 1, tmp_path / "truck",
                          MaskOptions(samples=12, refine="static"))
    kept = {"pillar": [0, 0], "truck": [0, 0]}
    for row in pd.read_csv(res.frames_csv).itertuples():
        mask = cv2.imread(str(res.masks / f"{row.image}.png"), cv2.IMREAD_GRAYSCALE) > 0
        ids = cv2.imread(str(scene_dir / "gt" / "masks" / f"{row.frame:06d}.png"),
                         cv2.IMREAD_UNCHANGED)
        box = np.zeros_like(mask)
        box[row.top:row.top + row.height, row.left:row.left + row.width] = True
        for name, where in (("pillar", pillar & box & (ids == 0)), ("truck", ids == 1)):
            kept[name][0] += int((mask & where).sum())
            kept[name][1] += int(where.sum())
    assert kept["pillar"][1] > 0
    assert kept["pillar"][0] / kept["pillar"][1] < 0.15, kept
    assert kept["truck"][0] / kept["truck"][1] > 0.98, kept
    marked = cv2.imread(str(res.occluders), cv2.IMREAD_GRAYSCALE) > 0
    assert marked[pillar & box & (ids == 0)].mean() > 0.7 and not marked[ids == 1].any()


def test_added_frames_fill_the_weak_gaps_only():
    samples = [1, 5, 9, 13, 17, 21]
    frames = np.arange(1, 22)
    # gap 9-13 shares a fifth of the median: its middle frame
    assert added_frames(samples, frames, [100, 100, 20, 100, 100], 0.5) == [11]
    assert added_frames(samples, frames, [100, 100, 60, 100, 100], 0.5) == []
    assert added_frames(samples, frames, [100, 100, 20, 100, 100], 0.0) == []
    # a gap the object is not tracked in keeps its two samples
    tracked = np.r_[1:10, 13:22]  # 9 and 13 tracked, 10-12 not
    assert added_frames(samples, tracked, [100, 100, 20, 100, 100], 0.5) == []
    assert added_frames(samples, frames, [5, 30, 10, 20, 100], 1.0) == [3, 11]


def test_adaptive_sampling_adds_views_where_the_banana_is_seen_end_on(tmp_path):
    """Neighbouring views of a thin object seen end-on share few features: frames go there."""
    scene = generate("uncontrolled", tmp_path / "scene",
                     SynthOptions(objects=("banana",), width=320, height=240, frames=48))
    uniform = sample_and_mask(scene.video, scene.gt_txt, 1, tmp_path / "uniform",
                              MaskOptions(samples=16, adaptive=0.0))
    adaptive = sample_and_mask(scene.video, scene.gt_txt, 1, tmp_path / "adaptive",
                               MaskOptions(samples=16, adaptive=0.5))
    base, both = pd.read_csv(uniform.frames_csv), pd.read_csv(adaptive.frames_csv)
    assert not base["added"].any() and len(base) == 16
    added = both[both["added"] == 1]
    assert 1 <= len(added) <= 8
    # one frame inside a gap, never two side by side
    assert not set(added["frame"] + 1) & set(added["frame"])
    assert both[both["added"] == 0]["frame"].tolist() == base["frame"].tolist()
    # end-on: the banana's box is at its narrowest there
    assert added["width"].mean() < 0.75 * base["width"].mean()
    for sub, suffix in (("images", ""), ("masks", ".png"), ("raw", "")):
        names = sorted(p.name for p in (tmp_path / "adaptive" / sub).iterdir())
        assert names == sorted(f"{n}{suffix}" for n in both["image"])
    # the uniform samples are the same views, masked alike
    for name in base["image"]:
        a = cv2.imread(str(uniform.masks / f"{name}.png"), cv2.IMREAD_GRAYSCALE)
        b = cv2.imread(str(adaptive.masks / f"{name}.png"), cv2.IMREAD_GRAYSCALE)
        assert a is not None and a.any(), name  # two missing (None) or blank masks are equal too
        assert np.array_equal(a, b)


def test_tracks_on_frames_the_video_lacks_are_a_clear_error(tmp_path):
    video = tmp_path / "v.mp4"
    boxes = _video(video, n=6)
    boxes += [boxes[-1]] * 4  # the tracks claim frames 7-10 too
    merged = write_mot(one_track(boxes), tmp_path / "merged.txt")
    with pytest.raises(InputError, match=r"tracked on frames \[.*10\] .*no such frames"):
        sample_and_mask(video, merged, 7, tmp_path / "obj", MaskOptions(samples=3))
    assert not (tmp_path / "obj").exists()
