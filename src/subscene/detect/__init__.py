"""``subscene detect``: detect objects frame by frame with a backend chosen by name.

Backends are plugins looked up in :data:`BACKENDS` (name -> ``module:Class``) and imported
only when used, so a missing optional runtime (e.g. onnxruntime) only matters to its users.
Output: MOT text with ``id = -1`` plus the ``<name>.labels.csv`` sidecar (``frame,det,label,
score``), both written atomically. A video with no detection at all still gets valid (empty)
files and a warning; ``subscene track`` then writes empty tracks.
"""

from __future__ import annotations

import argparse
import importlib
import logging
from dataclasses import dataclass
from pathlib import Path

from subscene.core.errors import ConfigError
from subscene.core.progress import Progress
from subscene.core.video import probe
from subscene.detect.common import (
    Backend,
    DetectOptions,
    FrameDetections,
    format_rows,
    postprocess,
    write_detections,
)

__all__ = ["BACKENDS", "DetectOptions", "DetectResult", "FrameDetections", "get_backend",
           "run_detect", "configure_parser", "run_cli"]

logger = logging.getLogger(__name__)

BACKENDS: dict[str, str] = {
    "coco-ssd": "subscene.detect.coco_ssd:CocoSsdBackend",
    "tf-zoo": "subscene.detect.tf_zoo:TfZooBackend",
    "onnx": "subscene.detect.onnx:OnnxBackend",
    "motion": "subscene.detect.motion:MotionBackend",
    "file": "subscene.detect.file:FileBackend",
    "trained": "subscene.detect.onnx:TrainedBackend",
}


@dataclass(frozen=True)
class DetectResult:
    detections: Path
    labels: Path
    n_frames: int
    n_detections: int
    fps: float


def get_backend(opts: DetectOptions) -> Backend:
    """Instantiate the backend named by ``opts.backend`` (loads its model)."""
    target = BACKENDS.get(opts.backend)
    if target is None:
        raise ConfigError(f"unknown detection backend {opts.backend!r}; known backends: "
                          f"{', '.join(BACKENDS)}")
    module_name, cls_name = target.split(":")
    cls = getattr(importlib.import_module(module_name), cls_name)
    return cls(opts)


def run_detect(video: str | Path, out: str | Path, opts: DetectOptions | None = None) -> DetectResult:
    """Detect objects in ``video`` and write MOT detections to ``out`` (+ labels sidecar)."""
    opts = opts or DetectOptions()
    opts.validate()
    video, out = Path(video), Path(out)
    # A missing or undecodable video fails before any model is loaded. The header's frame
    # count is only an estimate for progress messages: backends number frames as they decode.
    info = probe(video, exact=False)
    if out.resolve() == video.resolve():
        raise ConfigError(f"--out {out} would overwrite the input video")
    if opts.detections is not None and Path(opts.detections).resolve() == out.resolve():
        raise ConfigError(f"--out {out} is the --detections input; write to another path")
    backend = get_backend(opts)
    logger.info("detect %s with %s (%dx%d, about %d frames, stride %d)", video, backend.name,
                info.width, info.height, info.n_frames, opts.stride)
    progress = Progress(f"detect[{backend.name}]", info.n_frames, opts.log_every)
    results: list[tuple[int, FrameDetections]] = []
    for frame, raw in backend.run(video):
        results.append((frame, postprocess(raw, opts, info.width, info.height,
                                           backend.default_threshold)))
        progress.step(frame)
    results.sort(key=lambda r: r[0])  # backends may decide frames out of order
    mot, lab = format_rows(results)
    if not mot:
        logger.warning("no detections in %s with backend %s (threshold/classes too strict, or "
                       "the detector does not know these objects; try --backend motion for "
                       "static-camera turntable footage); writing an empty %s",
                       video, backend.name, out)
    det_path, lab_path = write_detections(out, mot, lab)
    logger.info("wrote %d detections on %d frames to %s (%.1f frames/s)", len(mot), len(results),
                det_path, progress.fps)
    return DetectResult(det_path, lab_path, len(results), len(mot), progress.fps)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().replace(",", "x").split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 640x640, got {text!r}") from None
    return w, h


def configure_parser(p: argparse.ArgumentParser) -> None:
    d = DetectOptions()
    p.add_argument("video", type=Path, help="input video")
    p.add_argument("--out", type=Path, required=True, help="output MOT detections (e.g. detections.txt)")
    p.add_argument("--backend", default=d.backend, help=f"detector: {', '.join(BACKENDS)} (default {d.backend})")
    p.add_argument("--model", type=Path, help="tf-zoo: frozen_inference_graph.pb; onnx: model.onnx; "
                   "trained: the train-detector folder")
    p.add_argument("--config", type=Path, help="tf-zoo: graph description .pbtxt")
    p.add_argument("--detections", type=Path, help="file backend: MOT detections to re-use")
    p.add_argument("--names", type=Path, help="class names, one per line (non-COCO models)")
    p.add_argument("--classes", default="", help="comma-separated class names or ids to keep (default all)")
    p.add_argument("--score-threshold", type=float, default=None,
                   help="minimum score (default 0.5 tf-zoo/coco-ssd, 0.25 onnx, 0.3 trained, 0 motion/file)")
    p.add_argument("--nms-iou", type=float, default=d.nms_iou, help="NMS IoU; 1 disables (default %(default)s)")
    p.add_argument("--class-agnostic-nms", action="store_true", help="NMS across classes too")
    p.add_argument("--stride", type=int, default=d.stride, help="process every N-th frame (default 1)")
    p.add_argument("--min-size", type=float, default=d.min_size, help="minimum box side in pixels (default %(default)s)")
    p.add_argument("--max-detections", type=int, default=d.max_detections, help="per frame (default %(default)s)")
    p.add_argument("--input-size", type=_size, default=None, help="network input WxH (default from the model)")
    p.add_argument("--onnx-layout", default=d.onnx_layout, choices=["auto", "yolov5", "yolov8"],
                   help="onnx output layout (default auto)")
    p.add_argument("--motion-threshold", type=float, default=d.motion_threshold,
                   help="motion: grey-level change that counts as moving (default %(default)s)")
    p.add_argument("--motion-gap", type=int, default=d.motion_gap,
                   help="motion: frame offset of the difference images, 0 = from the video (default 0)")
    p.add_argument("--motion-min-area", type=float, default=d.motion_min_area,
                   help="motion: smallest blob kept, fraction of the image (default %(default)s)")


def options_from_args(args: argparse.Namespace) -> DetectOptions:
    return DetectOptions(
        backend=args.backend, model=args.model, config=args.config, detections=args.detections,
        names=args.names, classes=[c for c in args.classes.split(",") if c.strip()],
        score_threshold=args.score_threshold, nms_iou=args.nms_iou,
        class_agnostic_nms=args.class_agnostic_nms, stride=args.stride, min_size=args.min_size,
        max_detections=args.max_detections, input_size=args.input_size,
        onnx_layout=args.onnx_layout, motion_threshold=args.motion_threshold,
        motion_gap=args.motion_gap, motion_min_area=args.motion_min_area,
    )


def run_cli(args: argparse.Namespace) -> int:
    res = run_detect(args.video, args.out, options_from_args(args))
    print(f"{res.detections}: {res.n_detections} detections on {res.n_frames} frames")
    return 0

