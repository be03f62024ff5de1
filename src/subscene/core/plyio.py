"""Point clouds on disk: binary little-endian PLY with float32 xyz and optional uchar rgb."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from subscene.core.atomic import atomic_path
from subscene.core.errors import InputError

_PLY_TYPES = {
    "char": "i1", "uchar": "u1", "int8": "i1", "uint8": "u1",
    "short": "i2", "ushort": "u2", "int16": "i2", "uint16": "u2",
    "int": "i4", "uint": "u4", "int32": "i4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def write_ply(path: str | Path, xyz: np.ndarray, rgb: np.ndarray | None = None) -> Path:
    xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if rgb is not None:
        rgb = np.asarray(rgb).reshape(-1, 3)
        if rgb.dtype != np.uint8:
            rgb = np.clip(rgb * (255.0 if rgb.max(initial=0) <= 1.0 else 1.0), 0, 255).astype(np.uint8)
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    data = np.empty(len(xyz), dtype=fields)
    data["x"], data["y"], data["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if rgb is not None:
        data["red"], data["green"], data["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(xyz)}"]
    header += [f"property {'float' if t == '<f4' else 'uchar'} {n}" for n, t in fields]
    header += ["end_header"]
    path = Path(path)
    with atomic_path(path) as tmp:
        with tmp.open("wb") as fh:
            fh.write(("\n".join(header) + "\n").encode("ascii"))
            fh.write(data.tobytes())
    return path


def read_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read the vertex element of a PLY (ascii or binary) -> (xyz float64, rgb uint8 or None)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"point cloud not found: {path}")
    with path.open("rb") as fh:
        if fh.readline().strip() != b"ply":
            raise InputError(f"{path} is not a PLY file (no 'ply' magic line)")
        fmt = None
        elements: list[tuple[str, int, list[tuple[str, str]]]] = []
        while True:
            line = fh.readline()
            if not line:
                raise InputError(f"{path}: PLY header has no end_header")
            tok = line.decode("ascii", "replace").split()
            if not tok:
                continue
            if tok[0] == "format":
                fmt = tok[1]
            elif tok[0] == "element":
                elements.append((tok[1], int(tok[2]), []))
            elif tok[0] == "property":
                if tok[1] == "list":
                    elements[-1][2].append((tok[-1], "list:" + tok[2] + ":" + tok[3]))
                else:
                    elements[-1][2].append((tok[2], tok[1]))
            elif tok[0] == "end_header":
                break
        vertex = next((e for e in elements if e[0] == "vertex"), None)
        if vertex is None:
            raise InputError(f"{path}: PLY has no vertex element")
        # Only elements before 'vertex' would need skipping; writers put vertex first.
        if elements[0][0] != "vertex":
            raise InputError(f"{path}: vertex must be the first PLY element")
        _, n, props = vertex
        if any(t.startswith("list:") for _, t in props):
            raise InputError(f"{path}: list properties in the vertex element are not supported")
        if fmt == "ascii":
            rows = [fh.readline().split() for _ in range(n)]
            arr = np.asarray(rows, dtype=float).reshape(n, len(props))
            cols = {name: arr[:, i] for i, (name, _) in enumerate(props)}
        elif fmt in ("binary_little_endian", "binary_big_endian"):
            end = "<" if fmt == "binary_little_endian" else ">"
            dtype = np.dtype([(name, end + _PLY_TYPES[t]) for name, t in props])
            buf = fh.read(dtype.itemsize * n)
            if len(buf) < dtype.itemsize * n:
                raise InputError(f"{path}: truncated PLY ({len(buf)} of {dtype.itemsize * n} bytes)")
            rec = np.frombuffer(buf, dtype=dtype, count=n)
            cols = {name: rec[name] for name, _ in props}
        else:
            raise InputError(f"{path}: unknown PLY format {fmt!r}")
    try:
        xyz = np.stack([cols["x"], cols["y"], cols["z"]], axis=1).astype(np.float64)
    except KeyError as exc:
        raise InputError(f"{path}: PLY vertex lacks property {exc}") from exc
    rgb = None
    if all(c in cols for c in ("red", "green", "blue")):
        rgb = np.stack([cols["red"], cols["green"], cols["blue"]], axis=1).astype(np.uint8)
    return xyz, rgb
