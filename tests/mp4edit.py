"""Edit the boxes of a small mp4 so tests can make the files phones and webcams write.

OpenCV writes plain constant-rate mp4s with the ``moov`` box after ``mdat``, so boxes of the
movie header can change size without moving any sample. Three edits, each reproducing a
real-world oddity: a last frame that does not decode (header count one too many),
rotation metadata (portrait phone video) and a variable frame rate. A fourth,
:func:`repeat_video`, makes a long video for the price of a short one (bench_video.py).
"""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np

CONTAINERS = {b"moov", b"trak", b"mdia", b"minf", b"stbl", b"dinf"}
STBL = (b"moov", b"trak", b"mdia", b"minf", b"stbl")


def parse(buf: bytes, start: int = 0, end: int | None = None) -> list[list]:
    """[[type, payload bytes or child list, offset], ...]"""
    end = len(buf) if end is None else end
    boxes, i = [], start
    while i + 8 <= end:
        size, typ = struct.unpack(">I4s", buf[i:i + 8])
        head = 8
        if size == 1:
            size, head = struct.unpack(">Q", buf[i + 8:i + 16])[0], 16
        elif size == 0:
            size = end - i
        body = parse(buf, i + head, i + size) if typ in CONTAINERS else bytes(buf[i + head:i + size])
        boxes.append([typ, body, i])
        i += size
    return boxes


def serialize(boxes: list[list]) -> bytes:
    out = b""
    for typ, body, _ in boxes:
        data = serialize(body) if isinstance(body, list) else body
        out += struct.pack(">I4s", len(data) + 8, typ) + data
    return out


def _find(boxes: list[list], path: tuple[bytes, ...]) -> list:
    for box in boxes:
        if box[0] == path[0]:
            return box if len(path) == 1 else _find(box[1], path[1:])
    raise KeyError(path)


def _check_layout(boxes: list[list]) -> None:
    order = [b[0] for b in boxes]
    assert order.index(b"moov") > order.index(b"mdat"), "expects moov after mdat (OpenCV's mp4)"


def write_video(path: Path, frames: list[np.ndarray], fps: float = 30.0) -> Path:
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    for f in frames:
        writer.write(f)
    writer.release()
    return path


def numbered_frames(n: int, size: tuple[int, int] = (160, 120)) -> list[np.ndarray]:
    """Frames whose grey level tells their number (10 * (i - 1)) and a red top-left corner,
    so that a test can read back which frame it got and which way up it is."""
    w, h = size
    out = []
    for i in range(1, n + 1):
        img = np.full((h, w, 3), 10 * (i - 1) % 250, np.uint8)
        img[: h // 3, : w // 3] = (0, 0, 255)
        out.append(img)
    return out


def _sample_spans(boxes: list[list]) -> list[tuple[int, int]]:
    """(offset, size) of every video sample, from the chunk and size tables."""
    stbl = {b[0]: b[1] for b in _find(boxes, STBL)[1]}
    n_chunks = struct.unpack(">I", stbl[b"stco"][4:8])[0]
    chunks = struct.unpack(f">{n_chunks}I", stbl[b"stco"][8:8 + 4 * n_chunks])
    n_stsc = struct.unpack(">I", stbl[b"stsc"][4:8])[0]
    stsc = [struct.unpack(">III", stbl[b"stsc"][8 + 12 * i:20 + 12 * i]) for i in range(n_stsc)]
    uniform, n = struct.unpack(">II", stbl[b"stsz"][4:12])
    sizes = [uniform] * n if uniform else list(struct.unpack(f">{n}I", stbl[b"stsz"][12:12 + 4 * n]))
    spans, s = [], 0
    for ci, off in enumerate(chunks, start=1):
        per = [spc for first, spc, _ in stsc if first <= ci][-1]
        for _ in range(per):
            spans.append((off, sizes[s]))
            off += sizes[s]
            s += 1
    return spans


def break_last_frame(path: Path) -> Path:
    """Zero the last sample's bytes: the header still counts it, the decoder drops it."""
    buf = bytearray(path.read_bytes())
    off, size = _sample_spans(parse(buf))[-1]
    buf[off:off + size] = bytes(size)
    path.write_bytes(bytes(buf))
    return path


def set_rotation(path: Path, degrees: int) -> Path:
    """Write the track matrix that phones write for a clockwise display rotation."""
    boxes = parse(path.read_bytes())
    _check_layout(boxes)
    tkhd = _find(boxes, (b"moov", b"trak", b"tkhd"))
    body = bytearray(tkhd[1])
    assert body[0] == 0, "tkhd version 0 expected"
    w, h = (struct.unpack(">I", body[76 + 4 * i:80 + 4 * i])[0] >> 16 for i in range(2))
    one, w30 = 0x10000, 0x40000000
    matrix = {90: (0, one, 0, -one, 0, 0, h << 16, 0, w30),
              180: (-one, 0, 0, 0, -one, 0, w << 16, h << 16, w30),
              270: (0, -one, 0, one, 0, 0, 0, w << 16, w30)}[degrees % 360]
    body[40:76] = struct.pack(">9i", *matrix)
    tkhd[1] = bytes(body)
    path.write_bytes(serialize(boxes))
    return path


def set_frame_durations(path: Path, durations: list[int]) -> Path:
    """Variable frame rate: sample i lasts ``durations[i]`` units of the media timescale.

    The edit list is dropped (it would cut the longer movie at the old duration) and the media
    duration updated.
    """
    boxes = parse(path.read_bytes())
    _check_layout(boxes)
    trak = _find(boxes, (b"moov", b"trak"))
    trak[1] = [b for b in trak[1] if b[0] != b"edts"]
    runs: list[list[int]] = []
    for d in durations:
        if runs and runs[-1][1] == d:
            runs[-1][0] += 1
        else:
            runs.append([1, d])
    stts = _find(boxes, (*STBL, b"stts"))
    stts[1] = struct.pack(">II", 0, len(runs)) + b"".join(struct.pack(">II", *r) for r in runs)
    mdhd = _find(boxes, (b"moov", b"trak", b"mdia", b"mdhd"))
    body = bytearray(mdhd[1])
    assert body[0] == 0, "mdhd version 0 expected"
    body[16:20] = struct.pack(">I", sum(durations))
    mdhd[1] = bytes(body)
    path.write_bytes(serialize(boxes))
    return path


def media_timescale(path: Path) -> int:
    mdhd = _find(parse(path.read_bytes()), (b"moov", b"trak", b"mdia", b"mdhd"))[1]
    return struct.unpack(">I", mdhd[12:16])[0]


def _u32s(body: bytes, start: int, n: int) -> list[int]:
    return list(struct.unpack(f">{n}I", body[start:start + 4 * n]))


def repeat_video(src: Path, dst: Path, times: int) -> Path:
    """``dst`` plays the frames of ``src`` ``times`` times over.

    Its sample tables list the same encoded frames again (each repetition starts on the first
    frame, a keyframe), so a 10-minute video costs the encoding of one minute and little disk,
    while a reader still decodes every frame of the 10 minutes.
    """
    boxes = parse(src.read_bytes())
    _check_layout(boxes)
    trak = _find(boxes, (b"moov", b"trak"))
    trak[1] = [b for b in trak[1] if b[0] != b"edts"]
    stbl = {b[0]: b for b in _find(boxes, STBL)[1]}
    uniform, n = struct.unpack(">II", stbl[b"stsz"][1][4:12])
    head = stbl[b"stsz"][1][:4]
    if uniform:
        stbl[b"stsz"][1] = head + struct.pack(">II", uniform, n * times)
    else:
        sizes = _u32s(stbl[b"stsz"][1], 12, n)
        stbl[b"stsz"][1] = head + struct.pack(f">II{n * times}I", 0, n * times, *(sizes * times))
    n_runs = struct.unpack(">I", stbl[b"stts"][1][4:8])[0]
    runs = stbl[b"stts"][1][8:8 + 8 * n_runs]
    stbl[b"stts"][1] = stbl[b"stts"][1][:4] + struct.pack(">I", n_runs * times) + runs * times
    n_chunks = struct.unpack(">I", stbl[b"stco"][1][4:8])[0]
    chunks = _u32s(stbl[b"stco"][1], 8, n_chunks)
    stbl[b"stco"][1] = stbl[b"stco"][1][:4] + struct.pack(f">I{n_chunks * times}I",
                                                            n_chunks * times, *(chunks * times))
    n_stsc = struct.unpack(">I", stbl[b"stsc"][1][4:8])[0]
    stsc = [struct.unpack(">III", stbl[b"stsc"][1][8 + 12 * i:20 + 12 * i]) for i in range(n_stsc)]
    entries = [(first + k * n_chunks, spc, sdi) for k in range(times) for first, spc, sdi in stsc]
    stbl[b"stsc"][1] = stbl[b"stsc"][1][:4] + struct.pack(">I", len(entries)) + b"".join(
        struct.pack(">III", *e) for e in entries)
    if b"stss" in stbl:
        n_key = struct.unpack(">I", stbl[b"stss"][1][4:8])[0]
        keys = _u32s(stbl[b"stss"][1], 8, n_key)
        assert keys[0] == 1, "the first frame must be a keyframe"
        allk = [k + r * n for r in range(times) for k in keys]
        stbl[b"stss"][1] = stbl[b"stss"][1][:4] + struct.pack(f">I{len(allk)}I", len(allk), *allk)
    for path, at in (((b"moov", b"mvhd"), 16), ((b"moov", b"trak", b"tkhd"), 20),
                     ((b"moov", b"trak", b"mdia", b"mdhd"), 16)):
        box = _find(boxes, path)
        body = bytearray(box[1])
        assert body[0] == 0, f"{path[-1]!r} version 0 expected"
        body[at:at + 4] = struct.pack(">I", struct.unpack(">I", body[at:at + 4])[0] * times)
        box[1] = bytes(body)
    data = bytearray(src.read_bytes())
    moov_at = next(b[2] for b in boxes if b[0] == b"moov")
    dst.write_bytes(bytes(data[:moov_at]) + serialize([b for b in boxes if b[0] == b"moov"]))
    return dst
