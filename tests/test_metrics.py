"""Tracking metrics vs ground truth through py-motmetrics, before and after merging."""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd
import pytest

from subscene.core.errors import ConfigError, InputError
from subscene.core.mot import write_gt, write_mot
from subscene.tracking import metrics
from subscene.tracking.merge import MergeOptions, merge_dataframe
from subscene.tracking.metrics import accumulate, compute_metrics, parse_named, tracking_metrics


def boxes(tid: int, frames, y: float = 0.0) -> list[dict]:
    return [dict(frame=f, id=tid, left=10.0 + 3 * f, top=y, width=40.0, height=30.0)
            for f in frames]


def gt_frame() -> pd.DataFrame:
    rows = boxes(1, range(1, 101)) + boxes(2, range(1, 101), y=200)
    return pd.DataFrame(rows).assign(flag=1, **{"class": 1}, visibility=1.0)


def as_tracks(df: pd.DataFrame) -> pd.DataFrame:
    return df[["frame", "id", "left", "top", "width", "height"]].assign(
        conf=1.0, x=-1.0, y=-1.0, z=-1.0)


@pytest.fixture
def gt_path(tmp_path):
    return write_gt(gt_frame(), tmp_path / "gt.txt")


def test_perfect_tracker_scores_one(tmp_path, gt_path) -> None:
    # different ID numbers than the gt: identity is about consistency, not numbering
    tracks = as_tracks(gt_frame()).assign(id=lambda d: d["id"] + 10)
    m = compute_metrics(gt_path, write_mot(tracks, tmp_path / "t.txt"))
    assert m["idf1"] == pytest.approx(1.0) and m["mota"] == pytest.approx(1.0)
    assert m["motp_iou"] == pytest.approx(1.0)
    assert (m["num_switches"], m["num_false_positives"], m["num_misses"]) == (0, 0, 0)
    assert m["num_ids"] == 2 and m["mostly_tracked"] == 2


def test_an_id_switch_costs_idf1_and_merging_it_recovers(tmp_path, gt_path) -> None:
    tracks = as_tracks(gt_frame())
    # object 1 is re-identified as ID 9 from frame 51 on, and missed at frame 50
    tracks.loc[(tracks["id"] == 1) & (tracks["frame"] > 50), "id"] = 9
    tracks = tracks.loc[~((tracks["id"] == 1) & (tracks["frame"] == 50))]
    before = write_mot(tracks, tmp_path / "before.txt")
    merged, log = merge_dataframe(tracks, MergeOptions(gaps=(0, 1, 2)))
    assert log["old_id"].tolist() == [9]
    after = write_mot(merged, tmp_path / "after.txt")
    mb, ma = compute_metrics(gt_path, before), compute_metrics(gt_path, after)
    assert mb["num_switches"] == 1 and ma["num_switches"] == 0
    assert mb["idf1"] < ma["idf1"]
    # IDF1 = 2 IDTP / (gt boxes + track boxes); before, ID 9 (50 frames) is object 1's identity
    assert mb["idf1"] == pytest.approx(2 * (50 + 100) / (200 + 199))
    assert ma["idf1"] == pytest.approx(2 * 199 / (200 + 199))
    assert (mb["num_ids"], ma["num_ids"]) == (3, 2)


@pytest.mark.filterwarnings("ignore:Operation with tuple")
def test_accumulator_matches_motmetrics_compare_to_groundtruth(tmp_path, gt_path,
                                                               monkeypatch) -> None:
    import motmetrics as mm

    tracks = as_tracks(gt_frame())
    tracks.loc[tracks["id"] == 2, "left"] += 14  # IoU ~0.48: unmatched at 0.5
    tracks.loc[(tracks["id"] == 1) & (tracks["frame"] % 7 == 0), "id"] = 4
    path = write_mot(tracks, tmp_path / "t.txt")
    gt = mm.io.loadtxt(str(gt_path), fmt="mot15-2D", min_confidence=1)
    ts = mm.io.loadtxt(str(path), fmt="mot15-2D")
    # the library's own loop, with the numpy function it still calls put back for this test
    monkeypatch.setattr(np, "asfarray", lambda a, dtype=float: np.asarray(a, dtype=dtype),
                        raising=False)
    ref = mm.utils.compare_to_groundtruth(gt, ts, "iou", distth=0.5)
    mh = mm.metrics.create()
    names = ["idf1", "mota", "motp", "num_switches", "num_misses", "num_false_positives"]
    want = mh.compute(ref, metrics=names, name="x")
    got = mh.compute(accumulate(gt, ts, 0.5), metrics=names, name="x")
    pd.testing.assert_frame_equal(got, want)
    assert want.loc["x", "num_misses"] == 100


def test_cli_writes_tidy_csv_and_markdown(tmp_path, gt_path) -> None:
    tracks = as_tracks(gt_frame())
    write_mot(tracks, tmp_path / "tracks.txt")
    write_mot(tracks.iloc[:0], tmp_path / "none.txt")
    out = tmp_path / "tracking_metrics.csv"
    p = argparse.ArgumentParser()
    metrics.configure_parser(p)
    args = p.parse_args(["--gt", str(gt_path), "--tracks", f"before={tmp_path / 'tracks.txt'}",
                         "--tracks", f"after={tmp_path / 'none.txt'}", "--out", str(out)])
    assert metrics.run_cli(args) == 0
    tidy = pd.read_csv(out)
    assert tidy.columns.tolist() == ["name", "metric", "value"]
    assert tidy["name"].drop_duplicates().tolist() == ["before", "after"]
    value = tidy.set_index(["name", "metric"])["value"]
    assert value["before", "idf1"] == 1.0 and value["after", "num_misses"] == 200
    md = (tmp_path / "tracking_metrics.md").read_text().splitlines()
    assert md[0].startswith("| Tracks | IDs | HOTA | DetA | AssA | IDF1 |")
    assert md[2].startswith("| before | 2 | 100.0 | 100.0 | 100.0 | 100.0 |")
    assert md[3].startswith("| after | 0 | 0.0 | 0.0 | 0.0 | 0.0 | – |")


def test_named_tracks_and_errors(tmp_path, gt_path) -> None:
    assert parse_named(["before=a.txt", "dir/b.txt"]) == {
        "before": tmp_path.__class__("a.txt"), "b": tmp_path.__class__("dir/b.txt")}
    with pytest.raises(ConfigError, match="twice"):
        parse_named(["x=a.txt", "x=b.txt"])
    with pytest.raises(ConfigError, match="NAME=FILE"):
        parse_named(["=a.txt"])
    with pytest.raises(InputError, match="not found"):
        compute_metrics(gt_path, tmp_path / "missing.txt")
    with pytest.raises(ConfigError, match="iou"):
        metrics.MetricsOptions(iou=1.5)
    with pytest.raises(ConfigError):
        tracking_metrics(gt_path, {}, tmp_path / "m.csv")


def test_repeated_rows_are_refused_not_scored_twice(tmp_path, gt_path) -> None:
    tracks = as_tracks(gt_frame())
    path = write_mot(pd.concat([tracks, tracks.iloc[[10, 11]]]), tmp_path / "t.txt")
    with pytest.raises(InputError, match=r"t.txt: id 1 has more than one box in frame 11 "
                                         r"\(2 repeated"):
        compute_metrics(gt_path, path)
    dup_gt = write_gt(pd.concat([gt_frame(), gt_frame().iloc[[0]]]), tmp_path / "gt2.txt")
    with pytest.raises(InputError, match="gt2.txt: id 1 has more than one box in frame 1"):
        compute_metrics(dup_gt, write_mot(tracks, tmp_path / "ok.txt"))
    # the gt folder is accepted as well as its gt.txt
    assert compute_metrics(tmp_path, tmp_path / "ok.txt")["idf1"] == pytest.approx(1.0)


def test_a_non_finite_value_names_file_and_line(tmp_path, gt_path) -> None:
    path = tmp_path / "t.txt"
    path.write_text("1,1,10,0,40,30,1,-1,-1,-1\n2,1,nan,0,40,30,1,-1,-1,-1\n")
    with pytest.raises(InputError, match=r"t.txt:2: left not a finite number"):
        compute_metrics(gt_path, path)


def test_metrics_runs_on_one_thread(tmp_path, gt_path) -> None:
    import os
    import subprocess
    import sys

    tracks = write_mot(as_tracks(gt_frame()), tmp_path / "t.txt")
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    code = ("import sys; from subscene.cli import main; "
            f"assert main(['metrics', '--gt', {str(gt_path)!r}, '--tracks', {str(tracks)!r}, "
            f"'--out', {str(tmp_path / 'm.csv')!r}]) == 0; "
            "print(open('/proc/self/status').read().split('Threads:')[1].split()[0])")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout
    assert out.strip().splitlines()[-1] == "1"  # numpy's BLAS pool did not start a thread per core


def _hota_case() -> tuple[pd.DataFrame, pd.DataFrame]:
    """Two objects over 12 frames; object 1's track misses frame 5 and switches ID at frame 8,
    boxes a few pixels off, and a false positive in three frames."""
    gt, tr = [], []
    for f in range(1, 13):
        gt.append(dict(frame=f, id=1, left=10.0 + 4 * f, top=10.0, width=40.0, height=30.0))
        gt.append(dict(frame=f, id=2, left=200.0 - 3 * f, top=20.0, width=30.0, height=40.0))
        if f != 5:
            tr.append(dict(frame=f, id=7 if f < 8 else 8, left=12.0 + 4 * f + (f % 3), top=11.0,
                           width=38.0, height=30.0))
        tr.append(dict(frame=f, id=3, left=201.0 - 3 * f, top=18.0 + (f % 4), width=30.0,
                       height=40.0))
        if f in (3, 4, 9):
            tr.append(dict(frame=f, id=9, left=400.0, top=300.0, width=20.0, height=20.0))
    return pd.DataFrame(gt), pd.DataFrame(tr)


def test_hota_of_simple_cases_by_hand() -> None:
    from subscene.tracking.hota import hota

    gt = pd.DataFrame(boxes(1, range(1, 11)))
    assert hota(gt, gt)["hota"] == pytest.approx(1.0)
    # one ID for the first half, another for the second: DetA 1, AssA (5/10 + 5/10) / 2
    switched = gt.assign(id=[1] * 5 + [2] * 5)
    m = hota(gt, switched)
    assert (m["deta"], m["assa"], m["hota"]) == pytest.approx((1.0, 0.5, 0.5 ** 0.5))
    assert hota(gt, gt.iloc[:0])["hota"] == 0.0 and hota(gt, gt.iloc[:0])["loca"] == 1.0


def test_hota_equals_trackeval_on_a_small_case() -> None:
    from subscene.tracking import hota as hota_module

    gt, tracks = _hota_case()
    mine = hota_module.hota(gt, tracks)
    # TrackEval 1.3 (trackeval.metrics.HOTA) on this case, means over its 19 thresholds
    assert mine["hota"] == pytest.approx(0.69591213052, abs=1e-10)
    assert mine["deta"] == pytest.approx(0.739200566748, abs=1e-10)
    assert mine["assa"] == pytest.approx(0.656949648368, abs=1e-10)
    assert mine["loca"] == pytest.approx(0.883967400621, abs=1e-10)


def test_hota_equals_trackeval_at_every_threshold() -> None:
    from subscene.tracking import hota as hota_module

    # TrackEval pulls in opencv-python 5, which breaks the project's OpenCV 4: not a
    # requirement; where it is installed (pip install --no-deps trackeval) this compares live.
    trackeval = pytest.importorskip("trackeval.metrics", reason="TrackEval not installed")
    gt, tracks = _hota_case()
    frames = hota_module.frames_of(gt, tracks)
    gi = hota_module._dense(g for g, _, _ in frames)
    ti = hota_module._dense(t for _, t, _ in frames)
    ref = trackeval.HOTA().eval_sequence({
        "num_timesteps": len(frames), "num_gt_ids": len(gi), "num_tracker_ids": len(ti),
        "num_gt_dets": len(gt), "num_tracker_dets": len(tracks),
        "gt_ids": [np.array([gi[int(i)] for i in g]) for g, _, _ in frames],
        "tracker_ids": [np.array([ti[int(i)] for i in t]) for _, t, _ in frames],
        "similarity_scores": [iou for _, _, iou in frames]})
    arrays = hota_module.hota_arrays(frames)
    for mine_key, ref_key in (("hota", "HOTA"), ("deta", "DetA"), ("assa", "AssA"),
                              ("loca", "LocA"), ("assre", "AssRe"), ("asspr", "AssPr")):
        assert np.allclose(arrays[mine_key], ref[ref_key], atol=1e-12)


def test_hota_is_in_the_tidy_csv_and_markdown(tmp_path, gt_path) -> None:
    tracks = as_tracks(gt_frame())
    tracks.loc[(tracks["id"] == 1) & (tracks["frame"] > 50), "id"] = 9
    res = tracking_metrics(gt_path, {"before": write_mot(tracks, tmp_path / "t.txt")},
                           tmp_path / "m.csv")
    got = res.table.set_index("metric")["value"]
    # object 1 keeps its ID for half its frames (association 0.5), object 2 throughout (1)
    assert got["deta"] == pytest.approx(1.0) and got["assa"] == pytest.approx(0.75)
    assert got["hota"] == pytest.approx(0.75 ** 0.5)
    header = res.markdown.read_text().splitlines()[0]
    assert header.startswith("| Tracks | IDs | HOTA | DetA | AssA | IDF1 |")
