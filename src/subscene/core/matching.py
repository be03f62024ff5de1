"""Which true object a track ID follows: the one rule shared by objects, gantt and Table 9.

Rule (per-frame majority): in each frame, a track box matches the gt box it overlaps most,
provided their IoU is at least ``iou`` (0.5, the MOTChallenge match and the ``metrics``
default). The ID belongs to the gt object it matches in more than ``min_fraction`` (half) of
its own frames; otherwise it follows no single object ("Other", ``gt_id`` -1 in objects.csv).

Why this and not the mean IoU over the track's frames: the sampling stage takes views
uniformly over an ID's lifetime, so the object seen in most of its frames is the object its
subscene shows. A mean IoU mixes "how well" with "how often": an ID on object A for 45 % of its
frames with tight boxes and on B for the other 55 % with looser ones has the higher mean IoU
with A, yet most of its views show B.
"""

from __future__ import annotations

import pandas as pd

from subscene.core.geometry import box_iou

MATCH_IOU = 0.5
"""IoU of a track box with a gt box for the frame to count as that object's."""
MATCH_FRACTION = 0.5
"""An ID belongs to an object when it matches it in more than this fraction of its frames."""

BOX = ["left", "top", "width", "height"]
MATCH_COLUMNS = ["id", "gt_id", "n_frames", "n_matched", "fraction", "mean_iou"]


def frame_matches(tracks: pd.DataFrame, gt: pd.DataFrame, iou: float = MATCH_IOU) -> pd.DataFrame:
    """Every (track row, gt box) pair of one frame with IoU >= ``iou``.

    Columns ``row`` (position in ``tracks``), ``frame``, ``id``, ``gt_id``, ``iou``.
    """
    cols = ["frame", "id", *BOX]
    t = tracks[cols].reset_index(drop=True).reset_index(names="row")
    m = t.merge(gt[cols], on="frame", suffixes=("", "_gt"))
    if m.empty:
        return pd.DataFrame({"row": pd.Series(dtype="int64"), "frame": pd.Series(dtype="int64"),
                             "id": pd.Series(dtype="int64"), "gt_id": pd.Series(dtype="int64"),
                             "iou": pd.Series(dtype="float64")})
    m["iou"] = box_iou(m[BOX].to_numpy(float), m[[c + "_gt" for c in BOX]].to_numpy(float))
    m = m.rename(columns={"id_gt": "gt_id"})
    return m.loc[m["iou"] >= iou, ["row", "frame", "id", "gt_id", "iou"]].reset_index(drop=True)


def match_tracks(tracks: pd.DataFrame, gt: pd.DataFrame, iou: float = MATCH_IOU,
                 min_fraction: float = MATCH_FRACTION) -> pd.DataFrame:
    """One row per track ID: the gt object it follows (``gt_id`` -1: none) and the evidence.

    ``n_matched`` frames of its ``n_frames`` matched the best candidate (``fraction``);
    ``mean_iou`` is its IoU with that candidate averaged over all of the ID's frames (0 where
    they do not match). The candidate is kept in ``n_matched``/``mean_iou`` even when the
    fraction is too low, so a user sees how close the ID came.
    """
    n_frames = tracks.groupby("id")["frame"].nunique()
    out = pd.DataFrame({"id": n_frames.index.astype("int64"), "gt_id": -1,
                        "n_frames": n_frames.to_numpy(dtype="int64"), "n_matched": 0,
                        "fraction": 0.0, "mean_iou": 0.0})
    m = frame_matches(tracks, gt, iou)
    if m.empty:
        return out[MATCH_COLUMNS]
    # each track box counts for the gt box it overlaps most (ties: the first gt row)
    best = (m.sort_values(["row", "iou"], ascending=[True, False], kind="stable")
            .drop_duplicates("row"))
    per_pair = best.groupby(["id", "gt_id"]).agg(n=("frame", "nunique"), iou_sum=("iou", "sum"))
    per_pair = per_pair.reset_index().sort_values(["id", "n", "gt_id"],
                                                  ascending=[True, False, True], kind="stable")
    top = per_pair.drop_duplicates("id").set_index("id")
    out = out.set_index("id")
    out.loc[top.index, "n_matched"] = top["n"].astype("int64")
    out.loc[top.index, "mean_iou"] = top["iou_sum"] / out.loc[top.index, "n_frames"]
    out["fraction"] = out["n_matched"] / out["n_frames"]
    owns = out.index.isin(top.index) & (out["n_matched"] > min_fraction * out["n_frames"])
    out.loc[owns, "gt_id"] = top.loc[out.index[owns], "gt_id"].astype("int64")
    return out.reset_index()[MATCH_COLUMNS]


def assign_ids(tracks: pd.DataFrame, gt: pd.DataFrame, iou: float = MATCH_IOU,
               min_fraction: float = MATCH_FRACTION) -> dict[int, int | None]:
    """Track ID -> the gt object ID it follows, or None (no single object)."""
    table = match_tracks(tracks, gt, iou, min_fraction)
    return {int(i): (int(g) if g >= 0 else None)
            for i, g in zip(table["id"], table["gt_id"], strict=True)}


