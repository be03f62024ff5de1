"""Training images for the detector: object crops pasted onto backgrounds they never stood on.

Transfer from the black background of the controlled videos to clutter is the whole point, so
every image is a new composite: a background (a random crop of other footage, a generated
clutter texture, a smooth colour field with speckle, or plain black), warped in perspective
like a table or wall; then 1-3 object crops at a random scale, flipped, with their own
brightness/contrast (no hue change: colour is what tells the truck from the car), some cut by
the image border; then occluders (poles, rectangles, blobs) in front of some objects; then
blur, noise and JPEG compression over the whole image. A box is the tight box of the object's
*visible* pixels, as in the generator's ground truth; an object hidden below
``min_visible`` of its pixels is dropped from the labels and its remaining pixels are marked
"ignore" so the network is neither taught nor punished there.

:class:`Variation` (``train-detector --augment varied``) widens what the composites show, for
scenes unlike the demo's: object sizes from a small far object to half the frame (small sizes
drawn more often), views scaled as one object (an end-on view stays as small as it is beside
the side views instead of being blown up to the same size), a homography that tilts the object
as a higher or lower camera would, textured occluders over part of an object, objects pushed
against and over one another, and the thin or small views a detector misses drawn more often.
Each is one OpenCV call on the small resized crop, never a per-pixel loop.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from subscene.detect.labels import Crop, LabelledFrame, mask_box
from subscene.synth.textures import clutter_image


@dataclass
class Sample:
    """One composite: image (BGR uint8, input size), boxes (N, 4) left/top/w/h, classes (N,),
    ignore (H, W) bool: pixels of objects dropped from the labels."""

    image: np.ndarray
    boxes: np.ndarray
    classes: np.ndarray
    ignore: np.ndarray


@dataclass(frozen=True)
class Variation:
    """How much wider than the demo's the composites vary (see the module doc)."""

    scale: tuple[float, float] = (0.07, 0.55)
    """the object's longer side as a share of the image width, drawn log-uniformly"""
    small: float = 0.3
    """share of objects drawn from the lowest fifth of ``scale`` (far, small objects)"""
    as_object: float = 0.5
    """share of objects whose size is that of their widest view, so that a thin or end-on
    view is as much smaller than the side views as it is on the turntable"""
    hard_views: float = 2.0
    """extra weight of a class's smallest, thinnest views when a view is drawn (0: uniform)"""
    tilt: float = 0.5
    """share of objects tilted by a homography (foreshortened and keystoned like a view from
    another elevation)"""
    occlude: float = 0.5
    """share of objects with an occluder over part of them"""
    overlap: float = 0.4
    """share of second and third objects pushed against or over one already placed"""
    border: float = 0.2
    """share of objects allowed to hang out of the image"""


class BackgroundPool:
    """Backgrounds to crop from: user footage frames plus generated clutter textures."""

    def __init__(self, footage: Sequence[np.ndarray], rng: np.random.Generator,
                 n_textures: int = 10, texture_px: int = 512) -> None:
        self.footage = list(footage)
        # Seeds far from the scene generator's small demo seeds: the textures are of the same
        # kind as the demo's wall and table, never the same pictures.
        seeds = rng.integers(10_000, 2**31 - 1, n_textures)
        self.textures = [clutter_image(int(s), 97, (texture_px, texture_px),
                                       int(rng.uniform(0.5, 3.0) * texture_px ** 2 / 1000),
                                       dark=bool(rng.random() < 0.25))[:, :, ::-1].copy()
                         for s in seeds]

    def sample(self, rng: np.random.Generator, w: int, h: int) -> np.ndarray:
        r = rng.random()
        if r < 0.08:
            img = np.full((h, w, 3), rng.integers(0, 30), np.uint8)  # the controlled set-up
        elif r < 0.25:
            img = _colour_field(rng, w, h)
        else:
            pool = self.footage if self.footage and rng.random() < 0.5 else self.textures
            img = _random_view(pool[int(rng.integers(len(pool)))], rng, w, h)
        return _jitter(img, rng, 0.6, 1.3, 40)


def _colour_field(rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    coarse = rng.integers(0, 256, (int(rng.integers(2, 6)), int(rng.integers(2, 6)), 3)).astype(np.uint8)
    img = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC).astype(np.float32)
    img += rng.normal(0, rng.uniform(2, 25), (h, w, 1)).astype(np.float32)
    for _ in range(int(rng.integers(0, 12))):  # a few shapes and strokes
        c = rng.integers(0, 256, 3).tolist()
        p1 = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        p2 = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        if rng.random() < 0.5:
            cv2.rectangle(img, p1, p2, c, -1 if rng.random() < 0.6 else 2)
        else:
            cv2.line(img, p1, p2, c, int(rng.integers(1, 6)), cv2.LINE_AA)
    return np.clip(img, 0, 255).astype(np.uint8)


def _random_view(src: np.ndarray, rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    """A random quadrilateral of ``src`` warped onto w x h: crop, scale, tilt like a plane."""
    sh, sw = src.shape[:2]
    cw = rng.uniform(0.3, 1.0) * sw
    ch = min(sh, cw * h / w * rng.uniform(0.7, 1.4))
    x0, y0 = rng.uniform(0, sw - cw), rng.uniform(0, max(1e-3, sh - ch))
    quad = np.array([[x0, y0], [x0 + cw, y0], [x0 + cw, y0 + ch], [x0, y0 + ch]], np.float32)
    quad += rng.uniform(-0.15, 0.15, (4, 2)).astype(np.float32) * [cw, ch]
    dst = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
    m = cv2.getPerspectiveTransform(quad, dst)
    out = cv2.warpPerspective(src, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return out[:, ::-1].copy() if rng.random() < 0.5 else out


def _jitter(img: np.ndarray, rng: np.random.Generator, lo: float, hi: float, shift: float) -> np.ndarray:
    a = rng.uniform(lo, hi)
    b = rng.uniform(-shift, shift)
    return cv2.convertScaleAbs(img, alpha=a, beta=b)


def _occluder(rng: np.random.Generator, h: int, w: int, box: tuple[int, int, int, int],
              textures: list[np.ndarray], polygons: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """A pole, rectangle or blob over part of ``box``: (mask bool [h, w], colour image);
    ``polygons``: or, half the time, a textured polygon covering one side of the box."""
    left, top, bw, bh = box
    mask = np.zeros((h, w), np.uint8)
    if polygons and rng.random() < 0.5:
        _side_polygon(mask, rng, box)
        return mask.astype(bool), _random_view(textures[int(rng.integers(len(textures)))], rng, w, h)
    kind = rng.random()
    if kind < 0.5:  # a pole through the whole image height, like the demo's pillar
        pw = max(2, int(bw * rng.uniform(0.08, 0.4)))
        x = int(left + rng.uniform(0.1, 0.9) * bw - pw / 2)
        cv2.rectangle(mask, (x, 0), (x + pw, h), 1, -1)
    elif kind < 0.8:
        rw, rh = int(bw * rng.uniform(0.2, 0.6)), int(bh * rng.uniform(0.3, 1.2))
        x = int(left + rng.uniform(-0.2, 0.9) * bw)
        y = int(top + rng.uniform(-0.2, 0.9) * bh)
        cv2.rectangle(mask, (x, y), (x + rw, y + rh), 1, -1)
    else:
        cx, cy = int(left + rng.uniform(0, 1) * bw), int(top + rng.uniform(0, 1) * bh)
        axes = (max(2, int(bw * rng.uniform(0.1, 0.35))), max(2, int(bh * rng.uniform(0.1, 0.5))))
        cv2.ellipse(mask, (cx, cy), axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    if rng.random() < 0.5:
        colour = np.empty((h, w, 3), np.uint8)
        colour[:] = rng.integers(0, 256, 3)
    else:
        colour = _random_view(textures[int(rng.integers(len(textures)))], rng, w, h)
    return mask.astype(bool), colour


def _side_polygon(mask: np.ndarray, rng: np.random.Generator, box: tuple[int, int, int, int]) -> None:
    """A quadrilateral in from one side of ``box`` over 20-55 % of it (a box or a wall's edge
    in front of the object), its inner edge slanted."""
    left, top, bw, bh = box
    f = rng.uniform(0.2, 0.55, 2)
    side = int(rng.integers(4))
    far = 4 * max(bw, bh)  # the occluder reaches well past the object on its own side
    if side < 2:  # from the left or the right
        xa, xb = left + f * bw if side == 0 else left + (1 - f) * bw
        edge = -far if side == 0 else far
        pts = [(xa, top - far), (xb, top + bh + far), (xb + edge, top + bh + far), (xa + edge, top - far)]
    else:  # from above or below
        ya, yb = top + f * bh if side == 2 else top + (1 - f) * bh
        edge = -far if side == 2 else far
        pts = [(left - far, ya), (left + bw + far, yb), (left + bw + far, yb + edge), (left - far, ya + edge)]
    cv2.fillConvexPoly(mask, np.round(np.array(pts)).astype(np.int32), 1)


def _place(crop: Crop, rng: np.random.Generator, w: int, h: int, scale_range: tuple[float, float]
           ) -> tuple[np.ndarray, np.ndarray, int, int, float]:
    """Resized, maybe flipped crop and mask, its top-left corner (may hang out of the image)
    and the input pixels per pixel of the crop's source frame."""
    ch, cw = crop.mask.shape
    side = rng.uniform(*scale_range) * w  # the object's longer side, in input pixels
    s = side / max(cw, ch)
    size = (max(2, round(cw * s)), max(2, round(ch * s)))
    rgb = cv2.resize(crop.rgb, size, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    mask = cv2.resize(crop.mask, size, interpolation=cv2.INTER_LINEAR)
    if rng.random() < 0.5:
        rgb, mask = rgb[:, ::-1], mask[:, ::-1]
    rgb = _jitter(rgb, rng, 0.7, 1.3, 25)
    nw, nh = size
    # Mostly inside; sometimes cut by the border (objects leaving the view).
    out = 0.5 if rng.random() < 0.15 else 0.0
    x = int(rng.uniform(-out * nw, w - nw + out * nw)) if w > nw else int(rng.uniform(w - nw, 0))
    y = int(rng.uniform(-out * nh, h - nh + out * nh)) if h > nh else int(rng.uniform(h - nh, 0))
    return rgb, mask, x, y, s * crop.frame_scale


def _draw_view(group: Sequence[Crop], rng: np.random.Generator, weight: float
               ) -> tuple[Crop, float]:
    """A view of one object, its small and thin views ``weight`` times more likely at most,
    and the object's longest side over all its views (source-frame pixels)."""
    sides = np.array([max(c.mask.shape) / c.frame_scale for c in group])
    thin = np.array([min(c.mask.shape) / max(c.mask.shape) for c in group])
    largest = float(sides.max())
    hard = 0.5 * ((1 - sides / largest) + (1 - thin))
    p = 1 + weight * hard
    i = int(np.searchsorted(np.cumsum(p), rng.random() * p.sum(), side="right"))
    return group[min(i, len(group) - 1)], largest


def _tilt(rgb: np.ndarray, mask: np.ndarray, rng: np.random.Generator
          ) -> tuple[np.ndarray, np.ndarray]:
    """The crop seen from another elevation, roughly: squashed or stretched vertically, its top
    edge narrower or wider than its bottom, one side a little lower (one homography)."""
    h, w = mask.shape
    fy, key, drop = rng.uniform(0.7, 1.25), rng.uniform(-0.15, 0.15) * w, rng.uniform(-0.1, 0.1) * h
    src = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
    dst = np.array([[key, drop], [w - key, -drop], [w, h * fy - drop], [0, h * fy + drop]], np.float32)
    dst -= dst.min(axis=0)
    size = (max(2, int(np.ceil(dst[:, 0].max()))), max(2, int(np.ceil(dst[:, 1].max()))))
    m = cv2.getPerspectiveTransform(src, dst)
    both = cv2.warpPerspective(np.dstack([rgb, mask]), m, size, flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return np.ascontiguousarray(both[:, :, :3]), np.ascontiguousarray(both[:, :, 3])


def _place_varied(group: Sequence[Crop], rng: np.random.Generator, w: int, h: int, var: Variation,
                  placed: list[tuple[int, int, int, int]]
                  ) -> tuple[np.ndarray, np.ndarray, int, int, float]:
    """:func:`_place` under a :class:`Variation`; ``placed``: boxes (x, y, w, h) of the objects
    already pasted, which this one may be pushed against."""
    crop, largest = _draw_view(group, rng, var.hard_views)
    lo, hi = np.log(var.scale[0]), np.log(var.scale[1])
    top = lo + (hi - lo) * (0.2 if rng.random() < var.small else 1.0)
    side = float(np.exp(rng.uniform(lo, top))) * w
    ch, cw = crop.mask.shape
    s = (side / largest / crop.frame_scale if rng.random() < var.as_object else side / max(cw, ch))
    s = max(s, 6.0 / max(cw, ch))  # never below a few pixels: nothing left to learn
    size = (max(2, round(cw * s)), max(2, round(ch * s)))
    # Video frames reach the network through a linear resize (the onnx letterbox), which
    # aliases where it shrinks a lot; the area filter is the clean case.
    interp = cv2.INTER_LINEAR if s >= 1 or rng.random() < 0.3 else cv2.INTER_AREA
    rgb = cv2.resize(crop.rgb, size, interpolation=interp)
    mask = cv2.resize(crop.mask, size, interpolation=cv2.INTER_LINEAR)
    if rng.random() < 0.5:
        rgb, mask = rgb[:, ::-1], mask[:, ::-1]
    if rng.random() < var.tilt:
        rgb, mask = _tilt(rgb, mask, rng)
    rgb = _jitter(rgb, rng, 0.7, 1.3, 25)
    nh, nw = mask.shape
    if placed and rng.random() < var.overlap:
        ax, ay, aw, ah = placed[int(rng.integers(len(placed)))]
        angle, reach = rng.uniform(0, 2 * np.pi), rng.uniform(0.3, 0.9)
        x = int(ax + aw / 2 + np.cos(angle) * reach * (aw + nw) / 2 - nw / 2)
        y = int(ay + ah / 2 + np.sin(angle) * reach * (ah + nh) / 2 - nh / 2)
    else:
        out = 0.5 if rng.random() < var.border else 0.0
        x = int(rng.uniform(-out * nw, w - nw + out * nw)) if w > nw else int(rng.uniform(w - nw, 0))
        y = int(rng.uniform(-out * nh, h - nh + out * nh)) if h > nh else int(rng.uniform(h - nh, 0))
    return rgb, mask, x, y, s * crop.frame_scale


def _paste(canvas: np.ndarray, owner: np.ndarray, rgb: np.ndarray, mask: np.ndarray,
           x: int, y: int, k: int) -> None:
    """Alpha-blend ``rgb`` at (x, y); pixels where the mask is over half become object ``k``."""
    h, w = owner.shape
    nh, nw = mask.shape
    x0, y0, x1, y1 = max(0, x), max(0, y), min(w, x + nw), min(h, y + nh)
    if x1 <= x0 or y1 <= y0:
        return
    sub_m = mask[y0 - y:y1 - y, x0 - x:x1 - x].astype(np.float32) / 255.0
    sub_rgb = rgb[y0 - y:y1 - y, x0 - x:x1 - x].astype(np.float32)
    region = canvas[y0:y1, x0:x1].astype(np.float32)
    a = sub_m[..., None]
    canvas[y0:y1, x0:x1] = np.clip(a * sub_rgb + (1 - a) * region, 0, 255).astype(np.uint8)
    owner[y0:y1, x0:x1][sub_m > 0.5] = k


def letterbox_into(img: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, float, int, int]:
    """Like the onnx backend: keep aspect, pad with grey 114; returns image, scale, pad x, y."""
    h, w = img.shape[:2]
    tw, th = size
    s = min(tw / w, th / h)
    nw, nh = round(w * s), round(h * s)
    x0, y0 = (tw - nw) // 2, (th - nh) // 2
    out = np.full((th, tw, 3), 114, np.uint8)
    out[y0:y0 + nh, x0:x0 + nw] = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA)
    return out, s, x0, y0


def composite(crops_by_class: Sequence[Sequence[Crop]], backgrounds: BackgroundPool,
              rng: np.random.Generator, size: tuple[int, int],
              scale_range: tuple[float, float] = (0.15, 0.65), max_objects: int = 3,
              min_visible: float = 0.3, variation: Variation | None = None) -> Sample:
    """A fresh training image of ``size`` (w, h) with its labels (see the module doc);
    ``variation`` replaces ``scale_range`` and today's placement by its wider one."""
    tw, th = size
    # A wide frame letterboxed into the input, as a 16:9 video reaches the network.
    wide = rng.random() < 0.3
    w, h = (tw, round(tw * 9 / 16)) if wide else (tw, th)
    canvas = backgrounds.sample(rng, w, h)
    owner = np.zeros((h, w), np.int16)  # 0 background, k = k-th pasted object
    n = int(rng.integers(1, max_objects + 1))
    classes, full = [], []
    present = [c for c in range(len(crops_by_class)) if crops_by_class[c]]
    placed: list[tuple[int, int, int, int]] = []
    for k in range(1, n + 1):
        c = present[int(rng.integers(len(present)))]
        group = crops_by_class[c]
        if variation is None:
            rgb, mask, x, y, px_per_frame_px = _place(group[int(rng.integers(len(group)))], rng,
                                                      w, h, scale_range)
        else:
            rgb, mask, x, y, px_per_frame_px = _place_varied(group, rng, w, h, variation, placed)
            placed.append((x, y, mask.shape[1], mask.shape[0]))
        if rng.random() < 0.5:
            _turntable(canvas, owner, rng, x, y, mask.shape[1], mask.shape[0],
                       _widest(group) * px_per_frame_px)
        _paste(canvas, owner, rgb, mask, x, y, k)
        classes.append(c)
        full.append(int((mask > 127).sum()))
    p_occlude = 0.35 if variation is None else variation.occlude
    for k in range(1, n + 1):
        if rng.random() < p_occlude:
            box = mask_box((owner == k).astype(np.uint8))
            if box is None:
                continue
            occ, colour = _occluder(rng, h, w, box, backgrounds.textures, variation is not None)
            canvas[occ] = colour[occ]
            owner[occ] = 0
    canvas = _finish(canvas, rng)
    boxes, keep_cls = [], []
    ignore = np.zeros((h, w), bool)
    for k in range(1, n + 1):
        vis = owner == k
        nvis = int(vis.sum())
        box = mask_box(vis.astype(np.uint8)) if nvis else None
        if box is None:
            continue
        if nvis < min_visible * max(1, full[k - 1]) or min(box[2], box[3]) < 4:
            ignore |= vis
            continue
        boxes.append(box)
        keep_cls.append(classes[k - 1])
    boxes_a = np.asarray(boxes, float).reshape(-1, 4)
    if wide:
        canvas, s, px, py = letterbox_into(canvas, size)
        boxes_a = boxes_a * s + [px, py, 0, 0]
        ig = np.zeros((th, tw), bool)
        ig[py:py + round(h * s), px:px + round(w * s)] = cv2.resize(
            ignore.astype(np.uint8), (round(w * s), round(h * s)), interpolation=cv2.INTER_NEAREST) > 0
        ignore = ig
    return Sample(canvas, boxes_a, np.asarray(keep_cls, int), ignore)


def _widest(group: Sequence[Crop]) -> float:
    """The object's widest view in its source frames' pixels (its turntable is wider still)."""
    return max(c.mask.shape[1] / c.frame_scale for c in group)


def _turntable(canvas: np.ndarray, owner: np.ndarray, rng: np.random.Generator, x: int, y: int,
               nw: int, nh: int, widest: float) -> None:
    """A dark disc with a visible rim under the object, as wide as a turntable that carries
    every view of it: seen end-on, the object is far narrower than its disc, and a detector
    that never saw that learns the disc as part of the object."""
    a = max(2, int(0.5 * widest * rng.uniform(1.0, 1.35)))
    b = max(1, int(a * rng.uniform(0.12, 0.6)))  # from a low to a high camera
    cx = int(x + nw / 2 + rng.uniform(-0.08, 0.08) * nw)
    cy = int(y + nh - b * rng.uniform(0.3, 1.0))
    rim = max(1, int(a * rng.uniform(0.02, 0.1)))
    side = [int(v) for v in rng.integers(3, 25, 3)]
    top = [int(v) for v in rng.integers(5, 35, 3)]
    disc = np.zeros(owner.shape, np.uint8)
    cv2.ellipse(disc, (cx, cy + rim), (a, b), 0, 0, 180, 1, -1)
    cv2.rectangle(disc, (cx - a, cy), (cx + a, cy + rim), 1, -1)
    cv2.ellipse(disc, (cx, cy), (a, b), 0, 0, 360, 2, -1)
    canvas[disc == 1] = side
    canvas[disc == 2] = top
    owner[disc > 0] = 0  # it hides what was pasted before it


def _finish(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    img = _jitter(img, rng, 0.8, 1.2, 15)
    if rng.random() < 0.35:
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.4, 1.4))
    if rng.random() < 0.3:
        noise = rng.normal(0, rng.uniform(2, 8), img.shape).astype(np.float32)
        img = np.clip(img.astype(np.float32) + noise, 0, 255).astype(np.uint8)
    if rng.random() < 0.5:  # video compression
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(35, 95))])
        if ok:
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return img


def frame_sample(frame: LabelledFrame, backgrounds: BackgroundPool, rng: np.random.Generator,
                 size: tuple[int, int]) -> Sample:
    """A MOT-labelled frame as a training image: random zoom/shift/flip, then letterboxed."""
    img, boxes = frame.bgr, frame.boxes.astype(float).copy()
    h, w = img.shape[:2]
    z = rng.uniform(0.6, 1.0)
    cw, ch = w * z, h * z
    x0, y0 = rng.uniform(0, w - cw), rng.uniform(0, h - ch)
    crop = img[int(y0):int(y0 + ch), int(x0):int(x0 + cw)]
    b = boxes.copy()
    b[:, 0] -= int(x0)
    b[:, 1] -= int(y0)
    x1 = np.clip(b[:, 0], 0, crop.shape[1])
    y1 = np.clip(b[:, 1], 0, crop.shape[0])
    x2 = np.clip(b[:, 0] + b[:, 2], 0, crop.shape[1])
    y2 = np.clip(b[:, 1] + b[:, 3], 0, crop.shape[0])
    keep = ((x2 - x1) * (y2 - y1)) >= 0.3 * b[:, 2] * b[:, 3]
    ignore_boxes = np.stack([x1, y1, x2 - x1, y2 - y1], 1)[~keep]
    b = np.stack([x1, y1, x2 - x1, y2 - y1], 1)[keep]
    if rng.random() < 0.5:
        crop = crop[:, ::-1]
        b[:, 0] = crop.shape[1] - b[:, 0] - b[:, 2]
        ignore_boxes[:, 0] = crop.shape[1] - ignore_boxes[:, 0] - ignore_boxes[:, 2]
    crop = _finish(np.ascontiguousarray(crop), rng)
    out, s, px, py = letterbox_into(crop, size)
    ignore = np.zeros(out.shape[:2], bool)
    for ib in ignore_boxes * s + [px, py, 0, 0]:
        ignore[int(ib[1]):int(ib[1] + ib[3]) + 1, int(ib[0]):int(ib[0] + ib[2]) + 1] = True
    return Sample(out, b * s + [px, py, 0, 0], frame.classes[keep], ignore)
