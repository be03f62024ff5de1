"""``file``: precomputed MOT detections (any detector's output), validated and re-written.

Rows keep their boxes and scores (a negative "unknown" score becomes 1). Labels come from the
input's own ``<name>.labels.csv`` sidecar when it has one, else every box is ``object``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from subscene.core.errors import InputError
from subscene.core.mot import labels_path, read_mot
from subscene.core.video import require_frames
from subscene.detect.common import Backend, DetectOptions, FrameDetections, existing_file


class FileBackend(Backend):
    name = "file"
    default_threshold = 0.0

    def __init__(self, opts: DetectOptions) -> None:
        super().__init__(opts)
        self.path = existing_file(opts.detections, "detections file", "--detections")
        self.df = read_mot(self.path)
        self.labels = self._read_labels()

    def _read_labels(self) -> dict[tuple[int, int], str]:
        side = labels_path(self.path)
        if not side.is_file():
            return {}
        try:
            lab = pd.read_csv(side)
        except Exception as exc:
            raise InputError(f"cannot read labels sidecar {side}: {exc}") from exc
        if not {"frame", "det", "label"} <= set(lab.columns):
            raise InputError(f"{side}: expected columns frame,det,label[,score]")
        return {(int(f), int(d)): str(lb) for f, d, lb in zip(lab["frame"], lab["det"], lab["label"], strict=True)}

    def run(self, video: Path) -> Iterator[tuple[int, FrameDetections]]:
        df = self.df
        if len(df):
            require_frames(video, int(df["frame"].max()), f"{self.path}: detections")
        # File order within a frame defines the sidecar's det index; read_mot sorted stably.
        for frame, g in df.groupby("frame", sort=True):
            frame = int(frame)
            if (frame - 1) % self.opts.stride:
                continue
            boxes = g[["left", "top", "width", "height"]].to_numpy(float)
            conf = g["conf"].to_numpy(float)
            conf = np.where(conf < 0, 1.0, conf)
            labels = [self.labels.get((frame, j), "object") for j in range(len(g))]
            yield frame, FrameDetections(boxes, conf, np.zeros(len(g), dtype=int), labels)
