"""``tf-zoo``: a TF1 model-zoo frozen graph (SSD, Faster R-CNN) run through OpenCV's dnn module.

Both graph families give one ``[1, 1, N, 7]`` output of ``image, class, score, x1, y1, x2, y2``
with normalised corners, so one parser serves every such model. Class ids are the model's
label-map ids (the 90-id COCO map for zoo models trained on COCO).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from subscene.core.errors import InputError
from subscene.detect.common import (
    COCO90,
    Backend,
    DetectOptions,
    FrameDetections,
    existing_file,
    read_names,
)


def load_tf_net(model: Path, config: Path) -> cv2.dnn.Net:
    try:
        net = cv2.dnn.readNetFromTensorflow(str(model), str(config))
    except cv2.error as exc:
        raise InputError(
            f"OpenCV could not load the TensorFlow graph {model} with {config}: "
            f"{str(exc).strip().splitlines()[-1]} (is it a TF1 frozen_inference_graph.pb with "
            "its matching .pbtxt?)"
        ) from exc
    net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)
    net.setPreferableTarget(cv2.dnn.DNN_TARGET_CPU)
    return net


def parse_dnn_output(out: np.ndarray, width: int, height: int,
                     names: dict[int, str]) -> FrameDetections:
    rows = np.asarray(out).reshape(-1, 7)
    if not len(rows):
        return FrameDetections.empty()
    cls = rows[:, 1].astype(int)
    x1 = rows[:, 3] * width
    y1 = rows[:, 4] * height
    x2 = rows[:, 5] * width
    y2 = rows[:, 6] * height
    boxes = np.stack([x1, y1, x2 - x1, y2 - y1], 1)
    labels = [names.get(int(c), f"class{int(c)}") for c in cls]
    return FrameDetections(boxes, rows[:, 2].astype(float), cls, labels)


class TfZooBackend(Backend):
    name = "tf-zoo"
    default_threshold = 0.5
    default_input = (300, 300)

    def __init__(self, opts: DetectOptions) -> None:
        super().__init__(opts)
        model, config = self.model_files()
        self.net = load_tf_net(model, config)
        self.input_size = tuple(opts.input_size) if opts.input_size else self.default_input
        names = read_names(opts.names)
        # A names file lists the label map from id 1 (id 0 is the background class).
        self.names = {i + 1: n for i, n in enumerate(names)} if names else COCO90

    def model_files(self) -> tuple[Path, Path]:
        model = existing_file(self.opts.model, "TensorFlow frozen graph", "--model")
        config = existing_file(self.opts.config, "TensorFlow graph description (.pbtxt)", "--config")
        return model, config

    def detect(self, bgr: np.ndarray) -> FrameDetections:
        h, w = bgr.shape[:2]
        # The zoo graphs normalise pixels themselves; they want RGB at the training size.
        blob = cv2.dnn.blobFromImage(bgr, size=self.input_size, swapRB=True, crop=False)
        self.net.setInput(blob)
        return parse_dnn_output(self.net.forward(), w, h, self.names)
