"""How much of a frame set's matched content stands still: the test for a set SfM cannot map.

Structure from Motion needs one rigid scene seen by a moving camera. Raw frames of an object
on a turntable, filmed by a fixed camera, hold two motions: the object turns, and the
background does not move at all. Its features match across every pair of frames at the same
pixel, and they outnumber the object's (the demo's raw sets: 89-99.6 % of all verified
matches; its cut-out and controlled sets: 1-14 %). Mapping such a set either finds no initial
pair with parallax or registers the views on a smeared model, after minutes of trying; the
paper's answer is to cut the object out, not to map harder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def stationary_share(db: Path, max_error_px: float) -> float | None:
    """Share of the verified (inlier) matches of ``db`` whose two keypoints lie within
    ``max_error_px`` of each other (COLMAP's test for a stationary match) -> None when the
    database holds no verified match."""
    import pycolmap

    database = pycolmap.Database.open(db)
    try:
        pair_ids, geometries = database.read_two_view_geometries()
        keypoints: dict[int, np.ndarray] = {}

        def xy(image_id: int) -> np.ndarray:
            if image_id not in keypoints:
                keypoints[image_id] = database.read_keypoints(image_id)[:, :2]
            return keypoints[image_id]

        total = still = 0
        for pair_id, geometry in zip(pair_ids, geometries, strict=True):
            matches = geometry.inlier_matches
            if len(matches) == 0:
                continue
            id1, id2 = pycolmap.pair_id_to_image_pair(pair_id)
            moved = np.linalg.norm(xy(id1)[matches[:, 0]] - xy(id2)[matches[:, 1]], axis=1)
            total += len(matches)
            still += int(np.count_nonzero(moved <= max_error_px))
    finally:
        database.close()
    return still / total if total else None


def sample_pairs(names: list[str], k: int, seed: int) -> list[tuple[str, str]]:
    """``k`` of the image pairs that exhaustive matching would match (all of them when there
    are fewer), drawn evenly at random with ``seed``, in name order."""
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    if len(pairs) <= k:
        return pairs
    rng = np.random.default_rng(max(seed, 0))
    return [pairs[i] for i in sorted(rng.choice(len(pairs), size=k, replace=False))]
