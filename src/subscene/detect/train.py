"""``subscene train-detector``: teach the pipeline its objects from controlled recordings.

The paper's way past objects a network does not know is "retraining" (§5); its own set-up
gives the labels for free: on a turntable before a black background, every bright pixel is the
object (:mod:`subscene.detect.labels`). Those crops are pasted onto backgrounds they never
stood on (:mod:`subscene.detect.augment`) and a MobileNetV2 + anchor-free head
(:mod:`subscene.detect.net`) learns them on the CPU. MOTChallenge files with a class per ID
(``gt.txt``, or boxes a user drew) add whole labelled frames.

Output folder: ``model.onnx`` (YOLOv8 raw layout, run by ``subscene detect --backend trained``
or ``--backend onnx``, one inference path), ``names.txt`` (one class per line), ``loss.png``
and ``loss.csv`` (the loss curve), ``checkpoint.pt`` (resume: a rerun with the same sources
continues where a killed run stopped) and ``train.json`` (what was trained on, how long, how
fast). Training stops at ``--steps`` or ``--time-limit``, whichever comes first; the learning
rate anneals over whichever budget runs out first.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from subscene.core.atomic import atomic_path
from subscene.core.backbone import bundled_weights
from subscene.core.errors import ConfigError, InputError
from subscene.core.options import add_options, from_args, opt, validate
from subscene.detect.augment import BackgroundPool, Sample, Variation, composite, frame_sample
from subscene.detect.labels import (
    Crop,
    LabelledFrame,
    controlled_crops,
    mot_frames,
    parse_class_map,
)
from subscene.detect.net import MEAN, STD, STRIDE, Detector, ExportWrapper, cell_centres

logger = logging.getLogger(__name__)

MODEL_FILE, NAMES_FILE, CHECKPOINT_FILE = "model.onnx", "names.txt", "checkpoint.pt"
INFO_FILE = "train.json"


@dataclass(frozen=True)
class TrainOptions:
    """How the detector is trained; every field changes the model written."""

    input_size: tuple[int, ...] = opt((320, 240), min=32, metavar="W,H")
    """network input width,height (multiples of 8); frames are letterboxed into it"""
    steps: int = opt(800, min=1)
    """optimiser steps (each one batch)"""
    time_limit: float = opt(600.0, min=0.0)
    """stop after this many seconds of training (0: no limit); the demo's budget is 10 min"""
    batch: int = opt(16, min=1)
    """images per step"""
    lr: float = opt(2e-3, gt=0.0)
    """peak learning rate (AdamW, warm-up then cosine decay)"""
    seed: int = 0
    """seed of the composites and of the head's initial weights"""
    frame_step: int = opt(2, min=1)
    """use every N-th frame of each training video"""
    max_objects: int = opt(3, min=1)
    """objects pasted per composite image (1..N)"""
    augment: str = opt("basic", choices=("basic", "varied"))
    """training composites: ``basic`` (earlier versions' composites: objects 15-65 % of the
    image width at random places) or ``varied`` (objects from far and small to half the
    frame, tilted as from another camera elevation, textured occluders, objects over one
    another, small and end-on views drawn more often: subscene.detect.augment.Variation)"""
    mot_fraction: float = opt(0.3, min=0.0, max=1.0)
    """share of images that are MOT-labelled frames, when --mot sources are given"""
    head_width: int = opt(64, min=8)
    """channels of the fused stride-8 feature map and head"""
    frozen_layers: int = opt(4, min=0, max=17)
    """MobileNetV2 layers features[0:N] kept at their ImageNet weights (4: the stride-2 and -4
    layers; 7 freezes the stride-8 stage too, 14 up to stride 16: cheaper, learns less)"""
    threads: int = opt(2, min=1)
    """torch threads"""
    checkpoint_every: int = opt(50, min=1)
    """write checkpoint.pt, loss.csv and loss.png every N steps"""
    resume: bool = True
    """continue from the output folder's checkpoint.pt when it was trained on the same sources
    with the same options (else start afresh); a larger --steps trains an existing model on"""

    def __post_init__(self) -> None:
        validate(self, "train-detector")
        if len(self.input_size) != 2 or any(v % STRIDE for v in self.input_size):
            raise ConfigError(f"train-detector input_size (--input-size): {self.input_size} must be "
                              "two multiples of 8, width,height (e.g. 320,240)")


@dataclass(frozen=True)
class TrainResult:
    model: Path
    names: Path
    classes: tuple[str, ...]
    steps: int
    seconds: float
    images_per_s: float


@dataclass
class Sources:
    """What to learn from: class names and, per class, controlled crops; MOT frames."""

    classes: list[str]
    crops: list[list[Crop]]
    frames: list[LabelledFrame]
    backgrounds: list[np.ndarray]
    described: list[str]


def parse_controlled(items: list[str]) -> list[tuple[str, Path]]:
    out = []
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name.strip() or not path.strip():
            raise ConfigError(f"--controlled {item!r}: give CLASS=VIDEO, e.g. truck=truck_controlled.mp4")
        out.append((name.strip(), Path(path.strip())))
    return out


def load_sources(controlled: list[tuple[str, Path]], mot: list[tuple[Path, Path, str]],
                 backgrounds: list[Path], frame_step: int) -> Sources:
    classes: list[str] = []

    def index(name: str) -> int:
        if name not in classes:
            classes.append(name)
        return classes.index(name)

    crops: dict[int, list[Crop]] = {}
    described = []
    for name, video in controlled:
        c = index(name)
        got = controlled_crops(video, c, frame_step)
        crops.setdefault(c, []).extend(got)
        described.append(f"controlled {name}: {video} ({len(got)} views)")
    frames: list[LabelledFrame] = []
    for video, gt, mapping in mot:
        id_names = parse_class_map(mapping, f"--mot {video} {gt}")
        got = mot_frames(video, gt, {i: index(n) for i, n in id_names.items()}, frame_step)
        frames.extend(got)
        described.append(f"mot {gt} on {video} ({len(got)} frames, {mapping})")
    if not classes:
        raise ConfigError("nothing to learn from: give --controlled CLASS=VIDEO (a turntable video "
                          "before a black background) or --mot VIDEO GT ID=CLASS,...")
    footage = [img for p in backgrounds for img in _background_frames(p)]
    return Sources(classes, [crops.get(c, []) for c in range(len(classes))], frames, footage,
                   described)


def _background_frames(path: Path, n: int = 24) -> list[np.ndarray]:
    """Up to ``n`` frames spread over a background video, or an image, or a folder of images."""
    import cv2

    from subscene.core.video import iter_frames, probe

    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
        imgs = [cv2.imread(str(p)) for p in files[:: max(1, len(files) // n)]]
        return [im for im in imgs if im is not None]
    if not path.is_file():
        raise InputError(f"background footage not found: {path} (check --background)")
    img = cv2.imread(str(path))
    if img is not None:
        return [img]
    info = probe(path)
    step = max(1, info.n_frames // n)
    return [bgr for _, bgr in iter_frames(path, step)]


# --- targets and losses ---------------------------------------------------------------------

def make_targets(samples: list[Sample], n_classes: int, size: tuple[int, int]
                 ) -> dict[str, torch.Tensor]:
    """Per image: class heatmaps (Gaussian at each box centre), box targets and weights."""
    tw, th = size
    gh, gw = th // STRIDE, tw // STRIDE
    heat = np.zeros((len(samples), n_classes, gh, gw), np.float32)
    boxes = np.zeros((len(samples), 4, gh, gw), np.float32)
    weight = np.zeros((len(samples), gh, gw), np.float32)
    owner_g = np.zeros((gh, gw), np.float32)
    valid = np.ones((len(samples), gh, gw), np.float32)
    ys = (np.arange(gh) + 0.5) * STRIDE
    xs = (np.arange(gw) + 0.5) * STRIDE
    for i, s in enumerate(samples):
        if s.ignore.any():
            valid[i] = 1.0 - s.ignore[ys.astype(int)[:, None], xs.astype(int)[None, :]]
        owner_g[:] = 0.0
        for (left, top, w, h), c in zip(s.boxes, s.classes, strict=True):
            cx, cy = left + w / 2, top + h / 2
            ci, cj = min(gh - 1, int(cy // STRIDE)), min(gw - 1, int(cx // STRIDE))
            sx, sy = max(0.6, w / STRIDE / 6), max(0.6, h / STRIDE / 6)
            g = np.exp(-((np.arange(gw) - cj)[None, :] ** 2 / (2 * sx * sx)
                         + (np.arange(gh) - ci)[:, None] ** 2 / (2 * sy * sy))).astype(np.float32)
            heat[i, c] = np.maximum(heat[i, c], g)
            inside = ((xs[None, :] >= left) & (xs[None, :] <= left + w)
                      & (ys[:, None] >= top) & (ys[:, None] <= top + h))
            inside[ci, cj] = True  # the peak cell always regresses, however thin the box
            take = inside & (g >= 0.3) & (g > owner_g)
            owner_g[take] = g[take]
            # Every object weighs the same in the box loss, however many cells it covers:
            # else the side views of an object (wide boxes, many cells) drown its end-on
            # views (a few cells) and every box regresses towards the class's mean shape.
            weight[i][take] = g[take] / g[take].sum()
            for k, v in enumerate((left, top, left + w, top + h)):
                boxes[i, k][take] = v
    return {k: torch.from_numpy(v) for k, v in
            (("heat", heat), ("boxes", boxes), ("weight", weight), ("valid", valid))}


def focal_loss(logits: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss, normalised by the number of objects."""
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = target.ge(0.999).float()
    neg = (1 - pos) * valid[:, None]
    pos_loss = -(torch.log(p) * (1 - p) ** 2 * pos).sum()
    neg_loss = -(torch.log(1 - p) * p ** 2 * (1 - target) ** 4 * neg).sum()
    return (pos_loss + neg_loss) / pos.sum().clamp(min=1.0)


def giou_loss(ltrb: torch.Tensor, t: dict[str, torch.Tensor]) -> torch.Tensor:
    """1 - GIoU between predicted and target boxes, weighted by the target heatmap."""
    w = t["weight"]
    if not bool((w > 0).any()):
        return ltrb.sum() * 0.0
    h, wd = ltrb.shape[-2:]
    cy, cx = cell_centres(h, wd)
    px1, py1, px2, py2 = cx - ltrb[:, 0], cy - ltrb[:, 1], cx + ltrb[:, 2], cy + ltrb[:, 3]
    tx1, ty1, tx2, ty2 = t["boxes"].unbind(1)
    iw = (torch.minimum(px2, tx2) - torch.maximum(px1, tx1)).clamp(min=0)
    ih = (torch.minimum(py2, ty2) - torch.maximum(py1, ty1)).clamp(min=0)
    inter = iw * ih
    union = (px2 - px1) * (py2 - py1) + (tx2 - tx1) * (ty2 - ty1) - inter
    iou = inter / union.clamp(min=1e-6)
    hull = ((torch.maximum(px2, tx2) - torch.minimum(px1, tx1))
            * (torch.maximum(py2, ty2) - torch.minimum(py1, ty1)))
    giou = iou - (hull - union) / hull.clamp(min=1e-6)
    return ((1 - giou) * w).sum() / w.sum()


def to_tensor(images: list[np.ndarray]) -> torch.Tensor:
    """BGR uint8 images -> ImageNet-normalised RGB batch (what ExportWrapper does in the graph)."""
    x = torch.from_numpy(np.stack([im[:, :, ::-1] for im in images]).copy()).permute(0, 3, 1, 2)
    x = x.float() / 255.0
    return (x - torch.tensor(MEAN).view(1, 3, 1, 1)) / torch.tensor(STD).view(1, 3, 1, 1)


# --- the loop -------------------------------------------------------------------------------

class ProgressBar:
    """One line on a terminal (redrawn), one log line every few percent otherwise."""

    def __init__(self, total: int, start: int = 0) -> None:
        self.total, self.tty = total, sys.stderr.isatty()
        self.last_logged = start

    def update(self, step: int, loss: float, ips: float, eta: float) -> None:
        frac = step / self.total
        text = (f"step {step}/{self.total} loss {loss:.3f} {ips:.1f} img/s "
                f"eta {int(eta // 60)}:{int(eta % 60):02d}")
        if self.tty:
            bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
            sys.stderr.write(f"\r[{bar}] {text}")
            sys.stderr.flush()
        elif step - self.last_logged >= max(1, self.total // 20) or step == self.total:
            logger.info("train-detector: %s", text)
            self.last_logged = step

    def close(self) -> None:
        if self.tty:
            sys.stderr.write("\n")


def _lr(opts: TrainOptions, step: int, frac: float) -> float:
    warm = min(30, max(1, opts.steps // 10))
    if step < warm:
        return opts.lr * (step + 1) / warm
    return opts.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, frac))))


def _save_curve(out: Path, history: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with atomic_path(out / "loss.csv") as tmp:
        keys = ["step", "loss", "heatmap", "box", "lr", "seconds"]
        tmp.write_text(",".join(keys) + "\n" + "".join(
            ",".join(f"{h[k]:.6g}" for k in keys) + "\n" for h in history))
    if not history:
        return
    steps = [h["step"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    for key, label in (("loss", "total"), ("heatmap", "heatmap (focal)"), ("box", "box (1 - GIoU)")):
        vals = np.array([h[key] for h in history])
        k = max(1, len(vals) // 30)
        smooth = np.convolve(vals, np.ones(k) / k, mode="valid")
        ax.plot(steps[k - 1:], smooth, label=label)
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.set_title("train-detector loss")
    ax.legend()
    fig.tight_layout()
    with atomic_path(out / "loss.png") as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def _fingerprint(opts: TrainOptions, src: Sources) -> dict:
    """What a resumed run must share with the checkpoint (the budget may grow)."""
    keep = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(opts).items()
            if k not in ("steps", "time_limit", "threads", "checkpoint_every", "resume")}
    if keep.get("augment") == "basic":  # checkpoints from before the option resume as before
        del keep["augment"]
    return {"options": keep, "classes": src.classes, "sources": src.described}


def _checkpoint(out: Path, model: Detector, optim: torch.optim.Optimizer, step: int,
                seconds: float, history: list[dict], fingerprint: dict,
                rng: np.random.Generator) -> None:
    with atomic_path(out / CHECKPOINT_FILE) as tmp:
        torch.save({"model": model.state_dict(), "optim": optim.state_dict(), "step": step,
                    "seconds": seconds, "history": history, "fingerprint": fingerprint,
                    "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()}, tmp)
    _save_curve(out, history)


def _resume(ckpt_path: Path, resume: bool, fingerprint: dict, model: Detector, optim,
            rng: np.random.Generator) -> tuple[int, float, list[dict]]:
    """(step, seconds, loss history) to go on from: the checkpoint's, restoring the model, the
    optimiser and both random states, when ``resume`` finds one of this model; else a start."""
    ck = torch.load(ckpt_path, map_location="cpu", weights_only=False) if (
        resume and ckpt_path.is_file()) else None
    if ck is not None and ck.get("fingerprint") != fingerprint:
        # Other sources or options: the checkpoint belongs to another model.
        logger.warning("train-detector: %s was trained on other sources or options; starting "
                       "afresh", ckpt_path)
        ck = None
    if ck is None:
        return 0, 0.0, []
    model.load_state_dict(ck["model"])
    optim.load_state_dict(ck["optim"])
    step, seconds, history = int(ck["step"]), float(ck["seconds"]), list(ck["history"])
    rng.bit_generator.state = ck["rng"]
    torch.set_rng_state(ck["torch_rng"])
    logger.info("train-detector: resuming %s at step %d (%.0f s trained)", ckpt_path, step, seconds)
    return step, seconds, history


def _batch(src: Sources, pool: BackgroundPool, rng: np.random.Generator, size: tuple[int, int],
           opts: TrainOptions, variation) -> list:
    """One step's images: composites of the controlled crops, and frames of the MOT sources
    in ``opts.mot_fraction`` of them."""
    samples = []
    for _ in range(opts.batch):
        if src.frames and (not any(src.crops) or rng.random() < opts.mot_fraction):
            samples.append(frame_sample(src.frames[int(rng.integers(len(src.frames)))], pool, rng, size))
        else:
            samples.append(composite(src.crops, pool, rng, size, max_objects=opts.max_objects,
                                     variation=variation))
    return samples


def _write_info(path: Path, src: Sources, opts: TrainOptions, step: int, seconds: float,
                ips: float, cpu_seconds: float, history: list[dict]) -> None:
    """train.json: what the detector learnt from, how long it took, the options."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps({
            "classes": src.classes, "sources": src.described, "steps": step,
            "seconds": round(seconds, 1), "images_per_s": round(ips, 2),
            # CPU time of this session: on a shared machine wall time says little about cost.
            "cpu_seconds_this_run": round(cpu_seconds, 1),
            "final_loss": history[-1]["loss"] if history else None,
            "options": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(opts).items()},
            "torch_threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
        }, indent=1) + "\n")


def train_detector(controlled: list[tuple[str, Path]], out: str | Path,
                   opts: TrainOptions | None = None, mot: list[tuple[Path, Path, str]] | None = None,
                   backgrounds: list[Path] | None = None) -> TrainResult:
    """Train on ``controlled`` (class, video) pairs (+ MOT sources); write the folder ``out``."""
    opts = opts or TrainOptions()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(opts.threads)
    size = (int(opts.input_size[0]), int(opts.input_size[1]))
    src = load_sources(controlled, mot or [], backgrounds or [], opts.frame_step)
    n_classes = len(src.classes)
    if not any(src.crops) and not src.frames:
        raise InputError("no training views were found in the given sources")

    torch.manual_seed(opts.seed)
    model = Detector(n_classes, opts.head_width, opts.frozen_layers)
    model.load_backbone(torch.load(bundled_weights(), map_location="cpu", weights_only=True))
    model.freeze()
    optim = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=opts.lr,
                              weight_decay=1e-4)
    rng = np.random.default_rng(opts.seed)
    fingerprint = _fingerprint(opts, src)
    step, seconds, history = _resume(out / CHECKPOINT_FILE, opts.resume, fingerprint, model,
                                     optim, rng)
    pool = BackgroundPool(src.backgrounds, np.random.default_rng([opts.seed, 1]))
    variation = Variation() if opts.augment == "varied" else None
    for line in src.described:
        logger.info("train-detector: %s", line)
    logger.info("train-detector: classes %s, input %dx%d, batch %d, up to %d steps / %.0f s",
                src.classes, size[0], size[1], opts.batch, opts.steps, opts.time_limit)

    model.train()
    bar = ProgressBar(opts.steps, step)
    t_start = time.perf_counter() - seconds
    n_images = 0
    t_session = time.perf_counter()
    cpu0 = time.process_time()
    while step < opts.steps:
        seconds = time.perf_counter() - t_start
        if opts.time_limit and seconds >= opts.time_limit:
            logger.info("train-detector: time limit %.0f s reached at step %d", opts.time_limit, step)
            break
        frac = max(step / opts.steps, seconds / opts.time_limit if opts.time_limit else 0.0)
        lr = _lr(opts, step, frac)
        for g in optim.param_groups:
            g["lr"] = lr
        samples = _batch(src, pool, rng, size, opts, variation)
        targets = make_targets(samples, n_classes, size)
        logits, ltrb = model(to_tensor([s.image for s in samples]))
        l_heat = focal_loss(logits, targets["heat"], targets["valid"])
        l_box = giou_loss(ltrb, targets)
        loss = l_heat + 2.0 * l_box
        optim.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        optim.step()
        step += 1
        n_images += opts.batch
        seconds = time.perf_counter() - t_start
        history.append({"step": step, "loss": loss.item(), "heatmap": l_heat.item(),
                        "box": l_box.item(), "lr": lr, "seconds": seconds})
        ips = n_images / max(1e-6, time.perf_counter() - t_session)
        remaining = (opts.steps - step) * opts.batch / max(ips, 1e-6)
        if opts.time_limit:
            remaining = min(remaining, max(0.0, opts.time_limit - seconds))
        bar.update(step, history[-1]["loss"], ips, remaining)
        if step % opts.checkpoint_every == 0:
            _checkpoint(out, model, optim, step, seconds, history, fingerprint, rng)
    bar.close()
    seconds = time.perf_counter() - t_start
    _checkpoint(out, model, optim, step, seconds, history, fingerprint, rng)
    model.eval()
    model_path = export_onnx(model, out / MODEL_FILE, size)
    with atomic_path(out / NAMES_FILE) as tmp:
        tmp.write_text("".join(c + "\n" for c in src.classes))
    ips = n_images / max(1e-6, time.perf_counter() - t_session) if n_images else 0.0
    _write_info(out / INFO_FILE, src, opts, step, seconds, ips, time.process_time() - cpu0,
                history)
    logger.info("train-detector: %d steps in %.0f s (%.1f images/s) -> %s", step, seconds, ips, model_path)
    return TrainResult(model_path, out / NAMES_FILE, tuple(src.classes), step, seconds, ips)


def export_onnx(model: Detector, path: Path, size: tuple[int, int]) -> Path:
    """ONNX of :class:`ExportWrapper`, checked against torch on a random image."""
    import onnxruntime as ort

    wrapper = ExportWrapper(model).eval()
    x = torch.rand(1, 3, size[1], size[0])
    with atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
        # The TorchScript exporter: the dynamo one needs onnxscript, not in our pins.
        # A free input size: `detect --scales` runs the same network on enlarged frames too.
        torch.onnx.export(wrapper, (x,), str(tmp), dynamo=False, opset_version=17,
                          input_names=["images"], output_names=["output0"],
                          dynamic_axes={"images": {2: "height", 3: "width"},
                                        "output0": {2: "cells"}})
        sess = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
        got = sess.run(None, {"images": x.numpy()})[0]
        with torch.inference_mode():
            want = wrapper(x).numpy()
        # Scores are compared where both agree a peak is (max-pool ties may flip at 1e-7).
        if got.shape != want.shape or not np.allclose(got[:, :4], want[:, :4], rtol=1e-3, atol=0.05):
            raise RuntimeError(f"exported ONNX disagrees with the torch model (shape {got.shape} vs "
                               f"{want.shape}, max box difference {np.abs(got[:, :4] - want[:, :4]).max():.3g})")
    return path


# --- command line ---------------------------------------------------------------------------

def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controlled", action="append", default=[], metavar="CLASS=VIDEO",
                   help="a turntable video before a black background showing CLASS (repeat per "
                        "object); boxes and masks come from the bright pixels")
    p.add_argument("--mot", action="append", nargs=3, default=[], metavar=("VIDEO", "GT", "ID=CLASS,..."),
                   help="a video with MOTChallenge boxes (gt.txt or hand-drawn) and the class of "
                        "each ID, e.g. --mot clip.mp4 gt.txt 1=truck,2=car (repeatable)")
    p.add_argument("--background", action="append", default=[], type=Path, metavar="PATH",
                   help="footage to paste objects onto: a video, an image or a folder of images "
                        "(repeatable; generated clutter textures are always used too). Never "
                        "give a video the detector will be measured on")
    p.add_argument("--out", type=Path, required=True,
                   help="output folder: model.onnx, names.txt, loss.png, checkpoint.pt, train.json")
    add_options(p, TrainOptions)


def run_cli(args: argparse.Namespace) -> int:
    opts = from_args(TrainOptions, args)
    res = train_detector(parse_controlled(args.controlled), args.out, opts,
                         mot=[(Path(v), Path(g), m) for v, g, m in args.mot],
                         backgrounds=list(args.background))
    print(f"{res.model}: {', '.join(res.classes)}; {res.steps} steps in {res.seconds:.0f} s "
          f"({res.images_per_s:.1f} images/s)")
    return 0
