"""A tiny constant "detector" written as raw ONNX protobuf (no onnx package needed).

Its output is a fixed array whatever the image, so a test (or bench_detect_track.py) can check
exactly how the onnx backend decodes, letterboxes and filters a given raw head.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b, n = n & 0x7F, n >> 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _pb_int(field: int, v: int) -> bytes:
    return _varint(field << 3) + _varint(v)


def _pb_bytes(field: int, payload: bytes | str) -> bytes:
    payload = payload.encode() if isinstance(payload, str) else payload
    return _varint((field << 3) | 2) + _varint(len(payload)) + payload


def constant_detector_onnx(path: Path, raw: np.ndarray, input_hw: tuple[int, int] | None = (64, 64)
                           ) -> Path:
    """ONNX model (opset 13) with an image input whose output is ``raw`` + 0 x mean(image);
    ``input_hw`` None: the input's height and width are free (named dimensions)."""
    def value_info(name: str, shape: list[int | str]) -> bytes:
        dims = b"".join(_pb_bytes(1, _pb_bytes(2, d) if isinstance(d, str) else _pb_int(1, d))
                        for d in shape)
        return _pb_bytes(1, name) + _pb_bytes(2, _pb_bytes(1, _pb_int(1, 1) + _pb_bytes(2, dims)))

    def tensor(name: str, arr: np.ndarray) -> bytes:
        arr = np.ascontiguousarray(arr, dtype="<f4")
        return (b"".join(_pb_int(1, d) for d in arr.shape) + _pb_int(2, 1) + _pb_bytes(8, name)
                + _pb_bytes(9, arr.tobytes()))

    def node(op: str, inputs: list[str], outputs: list[str], attrs: bytes = b"") -> bytes:
        return (b"".join(_pb_bytes(1, i) for i in inputs) + b"".join(_pb_bytes(2, o) for o in outputs)
                + _pb_bytes(4, op) + attrs)

    keepdims = _pb_bytes(5, _pb_bytes(1, "keepdims") + _pb_int(3, 0) + _pb_int(20, 2))
    graph = (_pb_bytes(1, node("ReduceMean", ["images"], ["m"], keepdims))
             + _pb_bytes(1, node("Mul", ["m", "zero"], ["z"]))
             + _pb_bytes(1, node("Add", ["raw", "z"], ["out"]))
             + _pb_bytes(2, "constant_detector")
             + _pb_bytes(5, tensor("raw", raw)) + _pb_bytes(5, tensor("zero", np.zeros((), np.float32)))
             + _pb_bytes(11, value_info("images", [1, 3, *(input_hw or ("height", "width"))]))
             + _pb_bytes(12, value_info("out", list(raw.shape))))
    path.write_bytes(_pb_int(1, 8) + _pb_bytes(8, _pb_bytes(1, "") + _pb_int(2, 13)) + _pb_bytes(7, graph))
    return path
