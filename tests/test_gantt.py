"""Track profiles: the Gantt chart (Figure 10) and the ID table against ground truth (Table 9)."""

from __future__ import annotations

import argparse
import json

import pandas as pd
import pytest

from subscene.core.mot import write_gt, write_mot
from subscene.tracking import gantt as profiles
from subscene.tracking.gantt import (
    GanttOptions,
    assign_ids,
    frame_runs,
    gantt,
    id_table,
    table_markdown,
    track_profiles,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def track(tid: int, frames, x0: float = 0.0, y: float = 0.0, vx: float = 2.0) -> list[dict]:
    return [dict(frame=f, id=tid, left=x0 + vx * f, top=y, width=40.0, height=30.0, conf=1.0,
                 x=-1.0, y=-1.0, z=-1.0) for f in frames]


def df_of(*rows: list[dict]) -> pd.DataFrame:
    return pd.DataFrame([r for rs in rows for r in rs])


def scene() -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Truck (gt 1) along y=0 and car (gt 2) along y=200, frames 1-100."""
    gt = df_of(track(1, range(1, 101)), track(2, range(1, 101), y=200)).assign(
        flag=1, **{"class": 1}, visibility=1.0)
    before = df_of(
        track(7, range(1, 51)), track(3, range(53, 101)),           # truck, re-identified
        track(4, range(1, 101), y=200), track(5, range(30, 60), y=200, x0=1),  # car + duplicate
        track(9, range(10, 20), y=500),                              # false positive
        track(8, [*range(1, 4), *range(60, 67)], y=100),             # touches the truck rarely
    )
    # rows 1-3 of id 8 sit on the truck, the rest far away: 3/10 of its frames -> "Other"
    before.loc[(before["id"] == 8) & (before["frame"] < 4), "top"] = 0.0
    after = before.copy()
    after.loc[after["id"] == 3, "id"] = 7
    after = after.loc[after["id"] != 5]
    return gt, before, after


def test_frame_runs() -> None:
    assert frame_runs([3, 1, 2, 7, 9, 8, 12]) == [(1, 3), (7, 3), (12, 1)]
    assert frame_runs([]) == []


def test_ids_are_assigned_to_the_object_they_mostly_overlap() -> None:
    gt, before, _ = scene()
    a = assign_ids(before, gt)
    assert a == {3: 1, 4: 2, 5: 2, 7: 1, 8: None, 9: None}
    # a stricter overlap requirement drops IDs that overlap loosely
    shifted = df_of(track(6, range(1, 101), x0=15))  # IoU ~0.45 with the truck
    assert assign_ids(shifted, gt) == {6: None}
    assert assign_ids(shifted, gt, GanttOptions(iou=0.4)) == {6: 1}


def test_table9_lists_ids_before_and_after_and_coverage() -> None:
    gt, before, after = scene()
    tab = id_table(before, after, gt, {1: "truck", 2: "car"})
    assert tab["object"].tolist() == ["truck", "car", "Other"]
    truck, car, other = (tab.iloc[i] for i in range(3))
    assert (truck["ids_before"], truck["ids_after"]) == ("3, 7", "7")
    assert (truck["n_ids_before"], truck["n_ids_after"]) == (2, 1)
    assert (car["ids_before"], car["ids_after"]) == ("4, 5", "4")
    assert other["ids_before"] == "8, 9" and other["ids_after"] == "8, 9"
    assert truck["frames_visible"] == 100
    assert truck["best_id_coverage_before"] == pytest.approx(0.50)
    assert truck["best_id"] == 7 and truck["best_id_coverage"] == pytest.approx(0.98)
    assert car["best_id_coverage"] == pytest.approx(1.0)
    md = table_markdown(tab)
    assert md.splitlines()[:5] == ["| Object | Correct IDs | Merged IDs |", "|---|---|---|",
                                   "| truck | 3, 7 | 7 |", "| car | 4, 5 | 4 |",
                                   "| Other | 8, 9 | 8, 9 |"]
    assert "| truck | 100 | 7 | 50.0 % | 7 | 98.0 % |" in md


def test_object_never_tracked_has_zero_coverage() -> None:
    gt, before, after = scene()
    tab = id_table(before.loc[before["top"] != 200], after.loc[after["top"] != 200], gt)
    car = tab.loc[tab["gt_id"] == 2].iloc[0]
    assert car["object"] == "object 2"
    assert car["ids_after"] == "" and car["best_id_coverage"] == 0.0
    assert pd.isna(car["best_id"])


def test_gantt_png_with_and_without_gt(tmp_path) -> None:
    gt, before, after = scene()
    plain = gantt(before, after, tmp_path / "plain.png")
    coloured = gantt(before, after, tmp_path / "gt.png",
                     (assign_ids(before, gt), assign_ids(after, gt)), {1: "truck"})
    for p in (plain, coloured):
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 5000
    assert not list(tmp_path.glob(".*"))  # no temporary leftovers
    # empty tracks still give a chart
    empty = before.iloc[:0]
    assert gantt(empty, empty, tmp_path / "empty.png").read_bytes()[:8] == PNG_MAGIC


def run(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    profiles.configure_parser(p)
    return profiles.run_cli(p.parse_args(argv))


def test_cli_writes_png_csv_markdown_with_names_beside_gt(tmp_path) -> None:
    gt, before, after = scene()
    (tmp_path / "gt").mkdir()
    write_gt(gt, tmp_path / "gt" / "gt.txt")
    (tmp_path / "gt" / "objects.json").write_text(json.dumps(
        {"1": {"name": "truck", "mesh": "meshes/truck.ply"}, "2": {"name": "car"}}))
    write_mot(before, tmp_path / "tracks.txt")
    write_mot(after, tmp_path / "merged.txt")
    out, table = tmp_path / "gantt.png", tmp_path / "ids.csv"
    assert run(["--before", str(tmp_path / "tracks.txt"), "--after", str(tmp_path / "merged.txt"),
                "--out", str(out), "--gt", str(tmp_path / "gt" / "gt.txt"),
                "--table", str(table)]) == 0
    assert out.read_bytes()[:8] == PNG_MAGIC
    tab = pd.read_csv(table)
    assert tab.columns.tolist()[:7] == ["object", "gt_id", "ids_before", "ids_after",
                                        "n_ids_before", "n_ids_after", "frames_visible"]
    assert "best_id_coverage" in tab.columns
    assert tab["object"].tolist() == ["truck", "car", "Other"]
    assert (tmp_path / "ids.md").read_text().startswith("| Object | Correct IDs | Merged IDs |")


def test_table_without_gt_lists_the_ids_each_merged_id_gathers(tmp_path) -> None:
    _, before, after = scene()
    write_mot(before, tmp_path / "t.txt")
    write_mot(after, tmp_path / "m.txt")
    res = track_profiles(tmp_path / "t.txt", tmp_path / "m.txt", tmp_path / "g.png",
                         table=tmp_path / "ids.csv")
    tab = pd.read_csv(res.table)
    got = dict(zip(tab["object"], tab["ids_before"].fillna(""), strict=True))
    assert got == {"id4": "4, 5", "id7": "3, 7", "id8": "8", "id9": "9", "Other": ""}
    assert tab["best_id_coverage"].isna().all()
    md = res.markdown.read_text()
    assert "| id7 | 3, 7 | 7 |" in md and "Coverage" not in md
    assert res.gantt.read_bytes()[:8] == PNG_MAGIC


def test_coverage_counts_only_the_objects_own_ids() -> None:
    # the car passes right behind the truck for 20 frames: truck's ID 7 overlaps both there
    gt = df_of(track(1, range(1, 101)), track(2, range(1, 21))).assign(
        flag=1, **{"class": 1}, visibility=1.0)
    tracks = df_of(track(7, range(1, 101)))
    tab = id_table(tracks, tracks, gt)
    assert tab["ids_after"].tolist() == ["7", "", ""]
    assert tab["best_id_coverage"].tolist()[:2] == [1.0, 0.0]


def test_merging_a_fragmented_tracker_output_reaches_90_percent_coverage() -> None:
    import numpy as np

    from subscene.tracking.merge import MergeOptions, merge_dataframe

    rng = np.random.default_rng(7)
    gt = df_of(track(1, range(1, 201), vx=2), track(2, range(1, 201), x0=600, y=150, vx=-2.5)
               ).assign(flag=1, **{"class": 1}, visibility=1.0)
    t = gt[["frame", "id", "left", "top", "width", "height"]].copy()
    t[["left", "top"]] += rng.normal(0, 1.0, (len(t), 2))
    t = t.loc[rng.random(len(t)) > 0.04].copy()  # missed detections
    # the tracker gives a new ID after every miss (worst case re-identification)
    ids, nid = [], 100
    for _, g in t.groupby("id", sort=True):
        frames = g["frame"].to_numpy()
        piece = np.r_[0, np.cumsum(np.diff(frames) > 1)]
        ids.append(pd.Series(nid + piece, index=g.index))
        nid += int(piece[-1]) + 1
    t["id"] = pd.concat(ids)
    # and a duplicate detection of object 1 for 30 frames
    dup = t.loc[(t["frame"].between(60, 90)) & (t["top"] < 100)].assign(id=999)
    dup["left"] += 2.0
    before = pd.concat([t, dup]).assign(conf=1.0, x=-1.0, y=-1.0, z=-1.0)
    after, _ = merge_dataframe(before, MergeOptions(gaps=(0, 1, 2, 5)))
    tab = id_table(before, after, gt).set_index("gt_id")
    assert before["id"].nunique() > 10 and after["id"].nunique() == 2
    for gid in (1, 2):
        assert tab.loc[gid, "best_id_coverage_before"] < 0.5
        assert tab.loc[gid, "best_id_coverage"] >= 0.9


def test_each_row_shows_the_ids_class(tmp_path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, before, _ = scene()
    fig, ax = plt.subplots()
    try:
        colours = dict.fromkeys(before["id"].unique().tolist(), (0.5, 0.5, 0.5, 1.0))
        profiles._panel(ax, before, colours, "t", (0.0, 101.0), {3: "truck", 4: "car"})
        labels = [t.get_text() for t in ax.get_yticklabels()]
    finally:
        plt.close(fig)
    assert labels == ["3 truck", "4 car", "5", "7", "8", "9"]
    assert ax.get_ylabel() == "track ID (class)"
    # the CLI reads the classes from the tracks' labels sidecar
    write_mot(before, tmp_path / "t.txt")
    pd.DataFrame({"id": [3, 4], "label": ["truck", "car"], "n_frames": [48, 100]}).to_csv(
        tmp_path / "t.labels.csv", index=False)
    calls = []
    real = profiles._panel
    try:
        profiles._panel = lambda ax, tracks, colours, title, xlim, classes=None: calls.append(
            classes) or real(ax, tracks, colours, title, xlim, classes)
        track_profiles(tmp_path / "t.txt", tmp_path / "t.txt", tmp_path / "g.png")
    finally:
        profiles._panel = real
    assert calls == [{3: "truck", 4: "car"}] * 2


def test_duplicate_rows_are_rejected_not_counted_twice(tmp_path) -> None:
    from subscene.core.errors import InputError

    gt, before, after = scene()
    write_mot(pd.concat([before, before.iloc[[5]]]), tmp_path / "t.txt")
    write_mot(after, tmp_path / "m.txt")
    with pytest.raises(InputError, match=r"t.txt: id \d+ has more than one box in frame \d+"):
        track_profiles(tmp_path / "t.txt", tmp_path / "m.txt", tmp_path / "g.png")
    write_mot(before, tmp_path / "t.txt")
    (tmp_path / "gt").mkdir()
    write_gt(pd.concat([gt, gt]), tmp_path / "gt" / "gt.txt")
    with pytest.raises(InputError, match=r"gt.*200 repeated"):
        track_profiles(tmp_path / "t.txt", tmp_path / "m.txt", tmp_path / "g.png",
                       gt=tmp_path / "gt")
    assert not (tmp_path / "g.png").exists()
