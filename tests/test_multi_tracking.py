"""End to end on a small generated `multi` scene: motion detector -> Deep SORT -> merge.

What background subtraction achieves on the two-object scene (the demo itself detects with
the trained detector, measured in bench/bench_trackers.py). Also checks the scene still is what the spec asks for (the car
leaves the view and comes back, a panel hides it for a moment, something hides part of the
truck) and that the detector joins
the truck's halves on either side of the pillar into one box.
"""

from __future__ import annotations

import numpy as np
import pytest

from subscene.core.mot import read_gt, read_mot
from subscene.detect import DetectOptions, run_detect
from subscene.detect.motion import join_split, merge_touching
from subscene.synth.generate import SynthOptions, generate
from subscene.tracking.gantt import id_table
from subscene.tracking.merge import MergeOptions, merge_tracks
from subscene.tracking.metrics import compute_metrics
from subscene.tracking.track import TrackOptions, run_track

# Half the default demo's size, the demo's frame count: the choreography is timed in fractions
# of the video, so fewer frames would make every motion faster than the demo's.
SIZE, FRAMES = (480, 270), 180


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("multi")
    scene = generate("multi", d / "scene", SynthOptions(seed=0, width=SIZE[0], height=SIZE[1],
                                                        frames=FRAMES))
    det = run_detect(scene.video, d / "detections.txt", DetectOptions(backend="motion")).detections
    # the workflow's defaults (config/config.yaml)
    tracks = run_track(scene.video, det, d / "tracks.txt", TrackOptions()).tracks
    merged = merge_tracks(tracks, d / "merged.txt", MergeOptions(), d / "merges.csv")
    gt = read_gt(scene.gt_txt)
    return {"gt_path": scene.gt_txt, "gt": gt, "tracks": tracks, "merged": merged}


@pytest.mark.filterwarnings("ignore:Operation with tuple is deprecated")  # inside motmetrics
def test_motion_pipeline_on_the_multi_scene(pipeline: dict):
    """Background subtraction keeps the truck whole behind the pillar and the car through its
    exit, but the sliding panel is a moving object too: the car's track follows the panel
    while it hides the car and the car comes back under a new ID whose first box does not
    overlap the panel's (no merge). The demo detects with the trained detector, which does
    not see the panel; this is the motion backend's known limit, measured here."""
    gt, merged = pipeline["gt"], pipeline["merged"]
    before, after = read_mot(pipeline["tracks"]), read_mot(merged.tracks)
    n_objects = gt["id"].nunique()
    assert n_objects == 2
    assert after["id"].nunique() <= n_objects + 1
    table = id_table(before, after, gt, {1: "truck", 2: "car"}).set_index("object")
    assert table.loc["truck", "best_id_coverage"] >= 0.9
    assert table.loc["truck", "n_ids_after"] == 1
    # the car keeps one ID up to the panel (through its exit): more than half of its frames
    assert table.loc["car", "best_id_coverage"] >= 0.5
    m_before = compute_metrics(pipeline["gt_path"], pipeline["tracks"])
    m_after = compute_metrics(pipeline["gt_path"], merged.tracks)
    assert m_after["idf1"] >= m_before["idf1"]
    assert m_after["idf1"] > 0.7


def test_scene_has_an_exit_and_an_occluded_truck(pipeline: dict):
    gt = pipeline["gt"]
    car = set(gt.loc[gt["id"] == 2, "frame"])
    gone = sorted(set(range(1, FRAMES + 1)) - car)
    # out of view briefly, then back; later hidden by the panel briefly: two short losses
    runs = np.split(np.array(gone), np.flatnonzero(np.diff(gone) > 1) + 1)
    assert len(runs) == 2 and all(3 <= len(r) <= 10 for r in runs), runs
    assert min(car) < gone[0] and max(car) > gone[-1]
    truck = gt[gt["id"] == 1]
    assert len(truck) == FRAMES and truck["visibility"].min() < 0.7  # the pillar hides part


def test_join_split_rejoins_halves_but_not_neighbours():
    # x1, y1, x2, y2, moving area: two halves of one object on either side of a post ...
    halves = [[100, 50, 150, 110, 2000], [180, 40, 240, 100, 2500]]
    assert [b[:4] for b in join_split(halves, max_gap=40, min_overlap=0.5)] == [[100, 40, 240, 110]]
    assert join_split(halves, max_gap=40, min_overlap=0.5)[0][4] == 4500
    # ... but not two objects side by side farther apart, nor one above the other's level
    apart = [[100, 50, 150, 110, 2000], [220, 50, 280, 110, 2000]]
    assert len(join_split(apart, max_gap=40, min_overlap=0.5)) == 2
    offset = [[100, 50, 150, 110, 2000], [170, 95, 230, 150, 2000]]
    assert len(join_split(offset, max_gap=40, min_overlap=0.5)) == 2
    # touching fragments add up their areas
    frags = merge_touching([[0, 0, 10, 10, 50], [12, 0, 20, 10, 40]], margin=5)
    assert np.allclose(frags, [[0, 0, 20, 10, 90]])
