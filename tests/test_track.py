"""Deep SORT tracking and the bundled appearance embedder on tiny generated scenes."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import motmetrics as mm
import numpy as np
import pandas as pd
import pytest
from support.scenes import make_scene

from subscene.core.errors import ConfigError, InputError
from subscene.core.geometry import pairwise_iou
from subscene.core.mot import labels_path, read_mot, write_mot
from subscene.core.video import iter_frames
from subscene.detect import DetectOptions, run_detect
from subscene.tracking import track
from subscene.tracking.appearance import ENDS, embeddings_path, read_embeddings
from subscene.tracking.embedder import Embedder
from subscene.tracking.track import TrackOptions, infer_stride, run_track


@pytest.fixture(scope="module")
def two_objects(wall_scene, tmp_path_factory) -> tuple[Path, Path, pd.DataFrame]:
    video, gt = wall_scene
    det = run_detect(video, tmp_path_factory.mktemp("two") / "det.txt",
                     DetectOptions(backend="motion")).detections
    return video, det, gt


@pytest.fixture(scope="module")
def embedder() -> Embedder:
    return Embedder()


def gt_id_of(tracks: pd.DataFrame, gt: pd.DataFrame) -> dict[int, set[int]]:
    """Ground-truth objects each track id overlaps (IoU > 0.5) over its frames."""
    out: dict[int, set[int]] = {}
    for r in tracks.itertuples():
        g = gt[gt["frame"] == r.frame]
        iou = pairwise_iou(np.array([[r.left, r.top, r.width, r.height]]),
                       g[["left", "top", "width", "height"]].to_numpy())[0]
        out.setdefault(int(r.id), set()).update(g["id"].to_numpy()[iou > 0.5].tolist())
    return out


def test_single_object_keeps_one_id(tmp_path):
    make_scene(tmp_path / "one.mp4", n=20, objects=("slide",))
    det = run_detect(tmp_path / "one.mp4", tmp_path / "det.txt", DetectOptions(backend="motion")).detections
    res = run_track(tmp_path / "one.mp4", det, tmp_path / "tracks.txt")
    tracks = read_mot(res.tracks)
    assert res.n_tracks == 1 and tracks["id"].unique().tolist() == [1]
    # every frame written, including the n_init frames before confirmation
    assert tracks["frame"].tolist() == list(range(1, 21))
    # boxes are the matched detections, not Kalman predictions
    dets = read_mot(det)
    pd.testing.assert_frame_equal(tracks[["frame", "left", "top", "width", "height", "conf"]],
                                  dets[["frame", "left", "top", "width", "height", "conf"]])
    lab = pd.read_csv(res.labels)
    assert lab.to_dict("records") == [{"id": 1, "label": "object", "n_frames": 20}]
    assert len(mm.io.loadtxt(str(res.tracks), fmt="mot15-2D")) == 20  # evaluation reads it as is


@pytest.mark.parametrize("appearance", [True, False])
def test_two_objects_two_consistent_ids(two_objects, tmp_path, appearance):
    video, det, gt = two_objects
    res = run_track(video, det, tmp_path / "tracks.txt", TrackOptions(appearance=appearance))
    tracks = read_mot(res.tracks)
    assert res.n_tracks == 2
    ids = gt_id_of(tracks, gt)
    assert sorted(ids) == [1, 2]
    assert sorted(tuple(v) for v in ids.values()) == [(1,), (2,)]
    assert (tracks.groupby("id").size() == 24).all()


def test_appearance_sidecar_holds_each_tracks_first_and_last_embeddings(two_objects, tmp_path,
                                                                         embedder):
    video, det, _ = two_objects
    res = run_track(video, det, tmp_path / "tracks.txt")
    assert res.embeddings == embeddings_path(res.tracks) == tmp_path / "tracks.embeddings.npz"
    tracks = read_mot(res.tracks)
    emb = read_embeddings(res.embeddings)
    assert emb is not None and emb.ids.tolist() == [1, 2]
    assert emb.first.shape == emb.last.shape == (2, 1280)
    assert np.allclose(np.linalg.norm(emb.first, axis=1), 1.0, atol=1e-5)
    # the mean of the track's first ENDS crops, as the embedder sees them
    frame_of = dict(iter_frames(video, 1))
    for tid in (1, 2):
        rows = tracks[tracks["id"] == tid].sort_values("frame").head(ENDS)
        feats = np.stack([embedder.embed(frame_of[int(r.frame)],
                                         np.array([[r.left, r.top, r.width, r.height]]))[0]
                          for r in rows.itertuples()])
        mean = feats.mean(axis=0)
        assert np.allclose(emb.first[tid - 1], mean / np.linalg.norm(mean), atol=1e-4)
    # one object looks like itself at both ends more than like the other one
    dist = 1 - emb.last @ emb.first.T
    assert dist[0, 0] < dist[0, 1] and dist[1, 1] < dist[1, 0]
    with np.load(res.embeddings) as z:
        assert z["n_first"].tolist() == z["n_last"].tolist() == [ENDS, ENDS]
    # without appearance features the sidecar is there but empty: merge reads it as none
    res = run_track(video, det, tmp_path / "plain.txt", TrackOptions(appearance=False))
    assert res.embeddings.is_file() and read_embeddings(res.embeddings) is None


def test_tracker_steps_at_the_detection_stride(two_objects, tmp_path):
    video, _, _ = two_objects
    det = run_detect(video, tmp_path / "det.txt", DetectOptions(backend="motion", stride=3)).detections
    assert infer_stride(read_mot(det)["frame"].to_numpy()) == 3
    res = run_track(video, det, tmp_path / "tracks.txt", TrackOptions(n_init=3))
    tracks = read_mot(res.tracks)
    # stepping every frame would count 2 misses between detections and kill tentative tracks
    assert res.n_tracks == 2
    assert sorted(tracks["frame"].unique()) == list(range(1, 25, 3))


def test_track_survives_missed_detections(two_objects, tmp_path):
    """A few frames without detections (occlusion, detector miss) do not change the ids."""
    video, det, gt = two_objects
    dets = read_mot(det)
    holed = tmp_path / "holed.txt"
    write_mot(dets[(dets["frame"] < 10) | (dets["frame"] > 13)], holed)
    tracks = read_mot(run_track(video, holed, tmp_path / "t.txt", TrackOptions(max_age=10)).tracks)
    ids = gt_id_of(tracks, gt)
    assert sorted(tuple(v) for v in ids.values()) == [(1,), (2,)]
    assert not set(tracks["frame"]) & {10, 11, 12, 13}  # coasted frames are not written


def test_embedder_same_object_close_different_far(embedder):
    rng = np.random.default_rng(0)
    noise = cv2.normalize(cv2.GaussianBlur(rng.integers(0, 255, (200, 200, 3), dtype=np.uint8), (0, 0), 4),
                          None, 0, 255, cv2.NORM_MINMAX)
    shapes = np.zeros((200, 200, 3), np.uint8)
    cv2.circle(shapes, (100, 100), 60, (0, 200, 255), -1)
    cv2.rectangle(shapes, (20, 20), (60, 180), (255, 0, 0), -1)
    frame = np.zeros((240, 480, 3), np.uint8)
    frame[20:220, 20:220] = noise
    frame[20:220, 260:460] = shapes
    # two slightly different crops of each object, all embedded in one batch
    boxes = np.array([[20, 20, 200, 200], [30, 25, 185, 190], [260, 20, 200, 200], [270, 30, 190, 185]])
    f = embedder.embed(frame, boxes)
    assert f.shape == (4, 1280)
    assert np.allclose(np.linalg.norm(f, axis=1), 1.0, atol=1e-5)
    sim = f @ f.T
    assert sim[0, 1] > 0.9 and sim[2, 3] > 0.9
    assert sim[0, 2] < 0.6 and sim[1, 3] < 0.6


def test_embedder_rejects_wrong_weights(tmp_path):
    with pytest.raises(InputError, match="missing.pt"):
        Embedder(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    import torch

    torch.save({"features.0.0.weight": torch.zeros(1)}, bad)
    with pytest.raises(InputError, match="bad.pt"):
        Embedder(bad)


def test_empty_detections_give_empty_tracks(two_objects, tmp_path):
    video, _, _ = two_objects
    (tmp_path / "det.txt").write_text("")
    res = run_track(video, tmp_path / "det.txt", tmp_path / "tracks.txt", TrackOptions(appearance=False))
    assert res.n_tracks == 0 and res.tracks.read_text() == ""
    assert pd.read_csv(res.labels).columns.tolist() == ["id", "label", "n_frames"]


def test_bad_inputs_leave_no_output(two_objects, tmp_path):
    video, det, _ = two_objects
    out = tmp_path / "tracks.txt"
    with pytest.raises(InputError, match="MOT file not found"):
        run_track(video, tmp_path / "missing.txt", out)
    late = tmp_path / "late.txt"
    late.write_text("500,-1,1,1,20,20,1,-1,-1,-1\n")
    with pytest.raises(InputError, match="frame 500"):
        run_track(video, late, out)
    with pytest.raises(InputError, match="video not found"):
        run_track(tmp_path / "nope.mp4", det, out)
    for bad_row, field in (("2,-1,nan,1,20,20,0.9", "left"), ("2,-1,1,1,20,20,NaN", "conf"),
                           ("nan,-1,1,1,20,20,0.9", "frame"), ("2,-1,1,1,inf,20,1", "width")):
        holed = tmp_path / "nan.txt"
        holed.write_text(f"1,-1,1,1,20,20,0.9,-1,-1,-1\n{bad_row}\n")
        with pytest.raises(InputError, match=rf"nan.txt:2: {field} not a finite number"):
            run_track(video, holed, out)
    assert not out.exists() and not labels_path(out).exists()
    assert not embeddings_path(out).exists()


def test_cli(two_objects, tmp_path):
    video, det, _ = two_objects
    p = argparse.ArgumentParser()
    track.configure_parser(p)
    args = p.parse_args([str(video), "--detections", str(det), "--out", str(tmp_path / "t.txt"),
                         "--no-appearance", "--n-init", "2", "--nn-budget", "0"])
    assert track.run_cli(args) == 0
    assert read_mot(tmp_path / "t.txt")["id"].nunique() == 2
    opts = track.from_args(TrackOptions, args)
    assert (opts.appearance, opts.n_init, opts.nn_budget) == (False, 2, None)  # 0 keeps all
    with pytest.raises(ConfigError, match=r"track max_age \(--max-age\)"):
        track.from_args(TrackOptions, p.parse_args([str(video), "--detections", str(det),
                                                    "--out", "x", "--max-age", "0"]))


def test_track_and_merge_defaults_are_the_configs():
    import yaml

    from subscene.tracking.merge import MergeOptions

    config = yaml.safe_load((Path(__file__).parents[1] / "config" / "config.yaml").read_text())
    d = TrackOptions()
    assert config["track"] == {"max_age": d.max_age, "n_init": d.n_init,
                               "max_iou_distance": d.max_iou_distance,
                               "max_cosine_distance": d.max_cosine_distance,
                               "nn_budget": d.nn_budget, "appearance": d.appearance}
    m = MergeOptions()
    # the demo runs predict (chosen on the held-out benchmark's tuning half, docs/track.md);
    # every other key is the stage's own
    assert config["merge"] == {"mode": "predict", "gaps": list(m.gaps), "iou": m.iou,
                               "reid_gap": m.reid_gap}
