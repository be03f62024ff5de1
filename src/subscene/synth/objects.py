"""Procedural meshes of the paper's objects, in millimetres, object frame with the origin at the
bottom centre, z up and x along the object's length.

Each builder assembles a few finely tessellated primitives and is then stretched onto the paper's
bounding box, so the ground-truth size is exact by construction. Geometry does not depend on the
scene seed (the objects are the same physical toys in every video); only textures do.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from subscene.core.errors import ConfigError

# Target edge length of the tessellation: fine enough that vertex colours sampled from the
# texture volume give a useful coloured PLY, coarse enough to stay a few 10k triangles.
STEP_MM = 1.5
_TOL = 1e-6  # mm; faces exactly on another primitive's boundary (touching boxes) count as buried


@dataclass
class Mesh:
    vertices: np.ndarray  # (N, 3) float64, mm
    faces: np.ndarray  # (M, 3) int64
    normals: np.ndarray  # (N, 3) float64, unit
    uvs: np.ndarray  # (N, 2) float64 (used by 2D-textured scenery only)
    # Inside test of the primitive's solid (points (N, 3) -> bool (N,)); lets ``union`` drop
    # the faces that one primitive buries inside another.
    solid: Callable[[np.ndarray], np.ndarray] | None = None

    @staticmethod
    def concat(parts: list[Mesh]) -> Mesh:
        offs = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
        return Mesh(
            vertices=np.concatenate([p.vertices for p in parts]),
            faces=np.concatenate([p.faces + o for p, o in zip(parts, offs, strict=True)]),
            normals=np.concatenate([p.normals for p in parts]),
            uvs=np.concatenate([p.uvs for p in parts]),
        )

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    @property
    def size(self) -> np.ndarray:
        lo, hi = self.bounds
        return hi - lo


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _grid_faces(nu: int, nv: int) -> np.ndarray:
    """Two triangles per cell of an (nu+1) x (nv+1) vertex grid laid out row-major in v."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = (i * (nv + 1) + j).ravel()
    b, c, d = a + (nv + 1), a + 1, a + nv + 2
    return np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])


def _n(length: float, step: float = STEP_MM) -> int:
    return max(1, int(np.ceil(length / step)))


def box(lo: tuple[float, float, float], hi: tuple[float, float, float],
        step: float = STEP_MM) -> Mesh:
    """Axis-aligned box with each face a separate grid (so normals stay flat)."""
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    parts = []
    for axis in range(3):
        u_ax, v_ax = [a for a in range(3) if a != axis]
        nu, nv = _n(hi_a[u_ax] - lo_a[u_ax], step), _n(hi_a[v_ax] - lo_a[v_ax], step)
        uu, vv = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
        for side in (0, 1):
            pts = np.zeros((uu.size, 3))
            pts[:, u_ax] = lo_a[u_ax] + uu.ravel() * (hi_a[u_ax] - lo_a[u_ax])
            pts[:, v_ax] = lo_a[v_ax] + vv.ravel() * (hi_a[v_ax] - lo_a[v_ax])
            pts[:, axis] = hi_a[axis] if side else lo_a[axis]
            nrm = np.zeros_like(pts)
            nrm[:, axis] = 1.0 if side else -1.0
            uv = np.stack([uu.ravel(), vv.ravel()], 1)
            parts.append(Mesh(pts, _grid_faces(nu, nv), nrm, uv))
    m = Mesh.concat(parts)
    m.solid = lambda p: np.all((p >= lo_a - _TOL) & (p <= hi_a + _TOL), axis=1)
    return m


def tube(centres: np.ndarray, radii: np.ndarray, segments: int = 48,
         radial: Callable[[np.ndarray], np.ndarray] | None = None,
         up: tuple[float, float, float] = (0.0, 0.0, 1.0), caps: bool = True) -> Mesh:
    """Swept circle along a polyline (cylinders, fuselage, banana); ``radial(phi)`` modulates the
    cross-section. Caps close the ends with a flat disc."""
    centres = np.asarray(centres, float)
    radii = np.asarray(radii, float)
    tang = np.gradient(centres, axis=0)
    tang = _unit(tang)
    ref = np.broadcast_to(np.asarray(up, float), tang.shape)
    # Fall back to another reference where the path runs along ``up``.
    par = np.abs((tang * ref).sum(1)) > 0.95
    ref = np.where(par[:, None], np.array([0.0, 1.0, 0.0]), ref)
    b1 = _unit(np.cross(tang, ref))
    b2 = np.cross(b1, tang)
    phi = np.linspace(0, 2 * np.pi, segments + 1)
    mod = np.ones_like(phi) if radial is None else radial(phi)
    ring = np.cos(phi)[None, :, None] * b1[:, None] + np.sin(phi)[None, :, None] * b2[:, None]
    pts = centres[:, None] + ring * (radii[:, None] * mod[None, :])[..., None]
    # Normals ignore the radius taper and modulation: shading only, and both are gentle.
    nrm = ring
    n_along = len(centres) - 1
    uv = np.stack(np.meshgrid(np.linspace(0, 1, n_along + 1), phi / (2 * np.pi), indexing="ij"),
                  -1).reshape(-1, 2)
    parts = [Mesh(pts.reshape(-1, 3), _grid_faces(n_along, segments), nrm.reshape(-1, 3), uv)]
    if caps:
        for end, sign in ((0, -1.0), (-1, 1.0)):
            if radii[end] <= 1e-6:
                continue
            rim = pts[end, :-1]
            centre = centres[end][None]
            v = np.concatenate([centre, rim])
            k = np.arange(segments)
            f = np.stack([np.zeros(segments, int), 1 + k, 1 + (k + 1) % segments], 1)
            parts.append(Mesh(v, f, np.repeat(sign * tang[end][None], len(v), 0),
                              np.zeros((len(v), 2))))
    m = Mesh.concat(parts)
    # The cross-section modulation dips below the radius by at most its amplitude.
    r_in = radii * float(mod.min())
    m.solid = lambda p: _inside_tube(p, centres, r_in)
    return m


def _inside_tube(p: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    a, b = centres[:-1], centres[1:]
    ab = b - a
    ll = np.maximum((ab ** 2).sum(1), 1e-12)
    inside = np.zeros(len(p), bool)
    for k in range(0, len(p), 4096):  # chunks bound the (points x segments) temporaries
        q = p[k:k + 4096, None, :]
        t = ((q - a) * ab).sum(-1) / ll
        tc = np.clip(t, 0, 1)
        d = np.linalg.norm(q - (a + tc[..., None] * ab), axis=-1)
        r = radii[:-1] + tc * (radii[1:] - radii[:-1])
        # Beyond an end cap the point is outside even when close to the axis.
        ok = (d <= r + _TOL) & (t >= -1e-9) & (t <= 1 + 1e-9)
        inside[k:k + 4096] = ok.any(axis=1)
    return inside


def cylinder(centre: tuple[float, float, float], radius: float, length: float,
             axis: int = 2, segments: int = 48) -> Mesh:
    c = np.asarray(centre, float)
    d = np.zeros(3)
    d[axis] = 1.0
    n = _n(length)
    t = np.linspace(-length / 2, length / 2, n + 1)
    return tube(c + t[:, None] * d, np.full(n + 1, radius), segments=segments)


def blob(centre: tuple[float, float, float], radii: tuple[float, float, float],
         bump: Callable[[np.ndarray], np.ndarray] | None = None, n_lat: int = 64,
         n_lon: int = 128) -> Mesh:
    """Ellipsoid, optionally with a radial displacement ``bump(unit_dirs) -> factor``."""
    lat = np.linspace(0, np.pi, n_lat + 1)
    lon = np.linspace(0, 2 * np.pi, n_lon + 1)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    dirs = np.stack([np.sin(la) * np.cos(lo), np.sin(la) * np.sin(lo), np.cos(la)], -1)
    dirs = dirs.reshape(-1, 3)
    f = np.ones(len(dirs)) if bump is None else bump(dirs)
    pts = np.asarray(centre) + dirs * np.asarray(radii) * f[:, None]
    nrm = _unit(dirs / np.asarray(radii))
    uv = np.stack([lo.ravel() / (2 * np.pi), la.ravel() / np.pi], 1)
    m = Mesh(pts, _grid_faces(n_lat, n_lon), nrm, uv)
    c, rad, fmin = np.asarray(centre), np.asarray(radii), float(f.min())
    m.solid = lambda p: (((p - c) / rad) ** 2).sum(1) <= (fmin + _TOL) ** 2
    return m


def union(parts: list[Mesh]) -> Mesh:
    """Concatenate primitives, dropping each one's faces buried inside another's solid (they
    are never seen and are no part of the object's surface, e.g. for sampling a reference)."""
    kept = []
    for i, m in enumerate(parts):
        centroid = m.vertices[m.faces].mean(axis=1)
        buried = np.zeros(len(m.faces), bool)
        for j, other in enumerate(parts):
            if j != i and other.solid is not None:
                buried |= other.solid(centroid)
        faces = m.faces[~buried]
        used = np.unique(faces)
        remap = np.full(len(m.vertices), -1)
        remap[used] = np.arange(len(used))
        kept.append(Mesh(m.vertices[used], remap[faces], m.normals[used], m.uvs[used]))
    return Mesh.concat(kept)


def fit_to_size(mesh: Mesh, size: tuple[float, float, float],
                like: Mesh | None = None) -> Mesh:
    """Stretch onto exactly ``size`` (L, W, H) with the origin at the bottom centre; with
    ``like``, use the transform that does so for ``like`` instead."""
    lo, hi = (like or mesh).bounds
    scale = np.asarray(size, float) / (hi - lo)
    offset = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    v = (mesh.vertices - offset) * scale
    # Normals transform with the inverse scale (shading stays right after stretching).
    n = _unit(mesh.normals / scale)
    return Mesh(v, mesh.faces.copy(), n, mesh.uvs.copy())


@dataclass
class Built:
    """An object's two meshes: the surface (buried faces removed: the ground truth) and the
    raw union of primitives, which renders without slits where primitives meet."""

    surface: Mesh
    render: Mesh


def _finish(parts: list[Mesh], size: tuple[float, float, float]) -> Built:
    raw = Mesh.concat(parts)
    return Built(surface=fit_to_size(union(parts), size, like=raw), render=fit_to_size(raw, size))


def _wheels(x: float, y: float, r: float, w: float) -> list[Mesh]:
    return [cylinder((sx * x, sy * y, r), r, w, axis=1) for sx in (-1, 1) for sy in (-1, 1)]


def build_truck() -> Built:
    parts = _wheels(22.0, 13.0, 6.0, 5.0)
    parts += [
        box((-35.5, -12.0, 5.0), (35.5, 12.0, 11.0)),  # chassis
        box((19.0, -14.5, 11.0), (35.5, 14.5, 26.0)),  # cab
        box((-35.5, -15.0, 11.0), (17.0, 15.0, 24.0)),  # cargo box
        box((33.0, -10.0, 13.0), (36.5, 10.0, 17.0)),  # bumper/grille
    ]
    return _finish(parts, (71.0, 31.0, 26.0))


def build_car() -> Built:
    parts = _wheels(24.0, 12.0, 6.5, 5.0)
    parts += [
        box((-36.5, -13.5, 5.0), (36.5, 13.5, 18.0)),  # body
        box((-22.0, -12.5, 18.0), (15.0, 12.5, 31.0)),  # cabin
        box((15.0, -11.5, 18.0), (24.0, 11.5, 22.0)),  # bonnet step
    ]
    return _finish(parts, (73.0, 29.0, 31.0))


def build_airplane() -> Built:
    n = 90
    t = np.linspace(0.0, 1.0, n + 1)
    x = -45.5 + 91.0 * t
    # Round nose at +x, slender tail boom at -x that rises towards the fin.
    r = 6.0 * np.sqrt(np.clip(1.0 - ((t - 0.62) / 0.38) ** 2, 0.0, 1.0)) * (t >= 0.62) \
        + (2.2 + 3.8 * np.clip((t - 0.0) / 0.62, 0, 1) ** 0.7) * (t < 0.62)
    r = np.maximum(r, 0.0)
    r[-1] = 0.0
    z = 6.0 + 2.0 * np.clip(1.0 - t / 0.35, 0, 1) ** 2
    fus = tube(np.stack([x, np.zeros_like(x), z], 1), r, segments=48)
    parts = [
        fus,
        box((-6.0, -46.5, 5.0), (12.0, 46.5, 7.0)),  # wings
        box((-45.0, -16.0, 8.0), (-36.0, 16.0, 9.5)),  # horizontal stabiliser
        box((-45.5, -1.2, 9.0), (-35.0, 1.2, 27.0)),  # fin
    ]
    return _finish(parts, (91.0, 93.0, 27.0))


def build_banana() -> Built:
    n = 120
    t = np.linspace(0.0, 1.0, n + 1)
    x = -90.0 + 180.0 * t
    z = 14.0 * (2 * t - 1) ** 2  # ends curve up
    r = 15.5 * np.sin(np.pi * np.clip(t, 0, 1)) ** 0.55 + 1.0
    r[0], r[-1] = 1.5, 2.5  # blunt tip, cut stalk
    body = tube(np.stack([x, np.zeros_like(x), z], 1), r, segments=60,
                radial=lambda phi: 1.0 + 0.05 * np.cos(5 * phi), up=(0.0, 1.0, 0.0))
    stalk = tube(np.stack([np.linspace(88.0, 97.0, 8), np.zeros(8), np.linspace(13.0, 17.0, 8)], 1),
                 np.full(8, 2.8), segments=24)
    return _finish([body, stalk], (180.0, 35.0, 35.0))


def build_broccoli() -> Built:
    # Floret positions are part of the object's shape, not of the scene: fixed seed.
    rng = np.random.default_rng(20211)
    florets = _unit(rng.normal(size=(70, 3)) * [1, 1, 0.6] + [0, 0, 0.5])
    amp = rng.uniform(0.06, 0.14, len(florets))
    width = rng.uniform(0.10, 0.22, len(florets))

    def bump(d: np.ndarray) -> np.ndarray:
        cosang = d @ florets.T
        ang2 = 2.0 * (1.0 - np.clip(cosang, -1, 1))
        return 1.0 + (amp * np.exp(-ang2 / width**2)).max(axis=1) - 0.06

    crown = blob((0.0, 0.0, 62.0), (45.0, 45.0, 36.0), bump=bump, n_lat=96, n_lon=192)
    stem = tube(np.stack([np.zeros(40), np.zeros(40), np.linspace(0.0, 52.0, 40)], 1),
                np.linspace(15.0, 11.0, 40), segments=48, up=(1.0, 0.0, 0.0))
    return _finish([stem, crown], (90.0, 90.0, 100.0))


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    size_mm: tuple[float, float, float]  # L, W, H (the paper's measurements)
    builder: Callable[[], Built]
    tint: tuple[float, float, float] = (0.6, 0.6, 0.6)  # dominant colour of the texture

    def mesh(self) -> Mesh:
        """Ground-truth surface in mm (object frame): what gt/meshes/<name>.ply holds."""
        return _copy(_built(self.name).surface)

    def render_mesh(self) -> Mesh:
        """Same object as overlapping primitives (what the renderer draws)."""
        return _copy(_built(self.name).render)


OBJECTS: dict[str, ObjectSpec] = {
    "truck": ObjectSpec("truck", (71.0, 31.0, 26.0), build_truck, (0.85, 0.25, 0.15)),
    "car": ObjectSpec("car", (73.0, 29.0, 31.0), build_car, (0.15, 0.35, 0.85)),
    "airplane": ObjectSpec("airplane", (91.0, 93.0, 27.0), build_airplane, (0.8, 0.8, 0.75)),
    "banana": ObjectSpec("banana", (180.0, 35.0, 35.0), build_banana, (0.95, 0.8, 0.15)),
    "broccoli": ObjectSpec("broccoli", (90.0, 90.0, 100.0), build_broccoli, (0.25, 0.6, 0.15)),
}

_BUILT: dict[str, Built] = {}


def _built(name: str) -> Built:
    if name not in _BUILT:
        _BUILT[name] = OBJECTS[name].builder()
    return _BUILT[name]


def _copy(m: Mesh) -> Mesh:
    return Mesh(m.vertices.copy(), m.faces.copy(), m.normals.copy(), m.uvs.copy())


def get_object(name: str) -> ObjectSpec:
    try:
        return OBJECTS[name]
    except KeyError:
        raise ConfigError(
            f"unknown object {name!r}; choose one of {', '.join(OBJECTS)}"
        ) from None
