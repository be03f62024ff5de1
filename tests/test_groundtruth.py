"""The one IoU and the one ground-truth reader."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from subscene.core.errors import InputError
from subscene.core.geometry import box_iou, pairwise_iou
from subscene.core.groundtruth import (
    gt_files,
    object_names,
    read_gt_boxes,
    read_objects_json,
    true_dimensions,
)
from subscene.core.mot import write_gt


def test_box_iou_values_and_edge_cases():
    assert float(box_iou([0, 0, 10, 10], [0, 0, 10, 10])) == 1.0
    assert float(box_iou([0, 0, 10, 10], [5, 0, 10, 10])) == pytest.approx(50 / 150)
    assert float(box_iou([0, 0, 10, 10], [10, 0, 10, 10])) == 0.0  # touching
    assert float(box_iou([0, 0, 0, 0], [0, 0, 0, 0])) == 0.0  # no area
    a = np.array([[0, 0, 10, 10], [20, 20, 10, 10]])
    b = np.array([[5, 0, 10, 10], [0, 0, 10, 10], [20, 25, 10, 10]])
    m = pairwise_iou(a, b)
    assert m.shape == (2, 3)
    assert m[0, 1] == 1.0 and m[1, 2] == pytest.approx(50 / 150) and m[1, 0] == 0.0
    assert np.array_equal(box_iou(a[:, None], b[None]), m)
    with pytest.raises(ValueError):
        box_iou([0, 0, 1], [0, 0, 1, 1])


def _gt_dir(tmp_path, objects):
    gt = tmp_path / "gt"
    gt.mkdir()
    rows = pd.DataFrame({"frame": [1, 1, 2], "id": [1, 2, 1], "left": 0.0, "top": 0.0,
                         "width": 10.0, "height": 10.0, "flag": [1, 0, 1], "class": 1,
                         "visibility": 1.0})
    write_gt(rows, gt / "gt.txt")
    if objects is not None:
        (gt / "objects.json").write_text(objects if isinstance(objects, str) else json.dumps(objects))
    return gt


def test_gt_boxes_from_the_folder_or_its_gt_txt_drop_ignore_rows(tmp_path):
    gt = _gt_dir(tmp_path, None)
    assert gt_files(gt) == (gt / "gt.txt", gt / "objects.json")
    assert gt_files(gt / "gt.txt") == (gt / "gt.txt", gt / "objects.json")
    for where in (gt, gt / "gt.txt"):
        assert read_gt_boxes(where)[["frame", "id"]].values.tolist() == [[1, 1], [2, 1]]
    with pytest.raises(InputError, match="ground truth not found"):
        read_gt_boxes(tmp_path / "nothing")


def test_true_dimensions_policy(tmp_path):
    gt = _gt_dir(tmp_path, {"1": {"name": "truck", "size_mm": [71, 31, 26]}, "2": "car",
                            "3": {"name": "airplane", "size_mm": [91, 93, 27]}})
    assert true_dimensions(gt, "truck") == {"length": 71.0, "width": 31.0, "height": 26.0}
    # length is the longer side of the footprint, as the measured clouds' is
    assert true_dimensions(gt, "airplane") == {"length": 93.0, "width": 91.0, "height": 27.0}
    assert true_dimensions(gt, "car") is None  # named, but no size
    assert true_dimensions(gt, "banana") is None  # not in this scene
    assert true_dimensions(None, "truck") is None  # real footage: no ground truth
    assert true_dimensions(tmp_path / "elsewhere", "truck") is None  # no objects.json
    assert object_names(gt / "gt.txt") == {1: "truck", 2: "car", 3: "airplane"}


@pytest.mark.parametrize("text, match", [
    ("{not json", "not valid JSON"),
    ('["truck"]', "expected"),
    ('{"one": {"name": "truck"}}', "not a gt ID"),
    ('{"1": {"size_mm": [1, 2, 3]}}', "name"),
    ('{"1": {"name": "truck", "size_mm": [1, 2]}}', "size_mm"),
    ('{"1": {"name": "truck", "size_mm": [1, -2, 3]}}', "size_mm"),
])
def test_malformed_objects_json_names_the_file(tmp_path, text, match):
    gt = _gt_dir(tmp_path, text)
    with pytest.raises(InputError, match=match) as err:
        true_dimensions(gt, "truck")
    assert "objects.json" in str(err.value)
    with pytest.raises(InputError, match="objects.json"):
        read_objects_json(gt / "objects.json")
