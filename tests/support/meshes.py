"""A small asymmetric truck made of boxes: points on its surface and its triangle mesh (mm)."""

from __future__ import annotations

import numpy as np

# (low corner, high corner) of each box: body, cab, and two wheels at opposite corners. No
# mirror or rotation symmetry, so a registration has one right answer.
TRUCK_BOXES = [((-35, -15, 5), (35, 15, 20)), ((10, -14, 20), (35, 14, 32)),
               ((30, 8, 0), (37, 15, 8)), ((-30, -16, 0), (-20, -12, 6))]


def box_faces(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The 8 corners and 12 outward triangles of the axis-aligned box ``lo``..``hi``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    f = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
         (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    return v, np.array(f)


def toy_truck_mesh(shift: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of the toy truck's surface, moved along x by ``shift``."""
    verts, faces = [], []
    for lo, hi in TRUCK_BOXES:
        v, f = box_faces(lo, hi)
        faces.append(f + sum(len(x) for x in verts))
        verts.append(v + [shift, 0, 0])
    return np.concatenate(verts), np.concatenate(faces)


def toy_truck(n: int, rng: np.random.Generator) -> np.ndarray:
    """Points on a truck-like union of boxes (no symmetry), mm, z up."""
    verts, faces = toy_truck_mesh()
    tri = verts[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    pick = rng.choice(len(tri), n, p=area / area.sum())
    u, v = rng.random((2, n))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[pick]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
