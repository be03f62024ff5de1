"""Headless rasterisation with moderngl (EGL, Mesa llvmpipe on CPU machines).

One GL context per process: creating EGL contexts repeatedly is slow and leaks. Each pass
writes colour, camera-space depth (z in mm, 0 for background) and the instance id, all at the
same pixels, so ground truth is exact for the frame that is written. The projection is built
from pinhole intrinsics in the OpenCV pixel convention (the top-left pixel's centre is (0, 0)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from subscene.core.errors import ConfigError
from subscene.synth.objects import Mesh
from subscene.synth.textures import VolumeTexture

_VERT = """
#version 330
uniform mat4 u_model;
uniform mat4 u_view;
uniform mat4 u_proj;
in vec3 in_pos;
in vec3 in_normal;
in vec2 in_uv;
out vec3 v_obj;
out vec3 v_nw;
out vec2 v_uv;
out float v_z;
void main() {
    vec4 w = u_model * vec4(in_pos, 1.0);
    vec4 c = u_view * w;
    v_obj = in_pos;
    v_nw = mat3(u_model) * in_normal;
    v_uv = in_uv;
    v_z = c.z;
    gl_Position = u_proj * c;
}
"""

_FRAG = """
#version 330
uniform int u_mode;
uniform sampler3D u_vol;
uniform sampler2D u_tex;
uniform vec3 u_vol_origin;
uniform vec3 u_vol_extent;
uniform float u_id;
uniform vec3 u_light;
uniform float u_ambient;
in vec3 v_obj;
in vec3 v_nw;
in vec2 v_uv;
in float v_z;
layout(location = 0) out vec4 f_color;
layout(location = 1) out vec2 f_aux;
void main() {
    vec3 albedo = (u_mode == 0)
        ? texture(u_vol, (v_obj - u_vol_origin) / u_vol_extent).rgb
        : texture(u_tex, v_uv).rgb;
    // Two-sided Lambert: meshes are unions of primitives whose winding is not consistent.
    float lam = abs(dot(normalize(v_nw), u_light));
    f_color = vec4(albedo * (u_ambient + (1.0 - u_ambient) * lam), 1.0);
    f_aux = vec2(v_z, u_id);
}
"""

_CTX = None


def gl_context():
    """The process-wide standalone EGL context (created on first use)."""
    global _CTX
    if _CTX is None:
        try:
            import moderngl

            _CTX = moderngl.create_standalone_context(backend="egl")
        except Exception as exc:  # noqa: BLE001 - any GL/EGL failure means the same to the user
            raise ConfigError(
                "cannot create a headless OpenGL context (moderngl, EGL backend): "
                f"{exc}. Install the Debian packages libegl1 libgl1 libgl1-mesa-dri "
                "(`make system-packages`) and moderngl (requirements.txt)"
            ) from exc
    return _CTX


def projection(fx: float, fy: float, cx: float, cy: float, width: int, height: int,
               near: float, far: float) -> np.ndarray:
    """OpenCV camera coords (x right, y down, z forward) -> GL clip coords, row-major 4x4.

    NDC x = 2 (u + 0.5) / W - 1 and y = 1 - 2 (v + 0.5) / H, so image row 0 is the top row after
    the vertical flip on read-back and pixel centres land on integer (u, v).
    """
    p = np.zeros((4, 4))
    p[0, 0] = 2 * fx / width
    p[0, 2] = 2 * (cx + 0.5) / width - 1
    p[1, 1] = -2 * fy / height
    p[1, 2] = 1 - 2 * (cy + 0.5) / height
    p[2, 2] = (far + near) / (far - near)
    p[2, 3] = -2 * far * near / (far - near)
    p[3, 2] = 1.0
    return p


@dataclass
class Camera:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    near: float = 10.0
    far: float = 20000.0

    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def supersampled(self, factor: int) -> Camera:
        """The same view at ``factor`` times the resolution; averaging each factor x factor block
        gives back pixel (u, v) of this camera."""
        shift = (factor - 1) / 2
        return Camera(self.fx * factor, self.fy * factor, self.cx * factor + shift,
                      self.cy * factor + shift, self.width * factor, self.height * factor,
                      self.near, self.far)

    def widened(self, margin_x: int, margin_y: int) -> Camera:
        """Same rays, bigger canvas: used to count pixels that fall outside the real image."""
        return Camera(self.fx, self.fy, self.cx + margin_x, self.cy + margin_y,
                      self.width + 2 * margin_x, self.height + 2 * margin_y, self.near, self.far)


class Drawable:
    """A mesh on the GPU with its texture (solid volume or 2D image)."""

    def __init__(self, mesh: Mesh, volume: VolumeTexture | None = None,
                 image: np.ndarray | None = None, ambient: float = 0.45):
        if (volume is None) == (image is None):
            raise ValueError("a drawable needs exactly one of volume or image")
        ctx = gl_context()
        data = np.concatenate([mesh.vertices, mesh.normals, mesh.uvs], axis=1).astype("f4")
        self.vbo = ctx.buffer(data.tobytes())
        self.ibo = ctx.buffer(mesh.faces.astype("i4").tobytes())
        self.prog = _program()
        self.vao = ctx.vertex_array(self.prog, [(self.vbo, "3f 3f 2f", "in_pos", "in_normal",
                                                 "in_uv")], self.ibo)
        self.ambient = ambient
        if volume is not None:
            nz, ny, nx, _ = volume.rgb.shape
            self.tex = ctx.texture3d((nx, ny, nz), 3, volume.rgb.tobytes(), alignment=1)
            self.mode = 0
            self.origin = tuple(float(v) for v in volume.origin)
            self.extent = tuple(float(v) for v in volume.extent)
        else:
            assert image is not None
            h, w, _ = image.shape
            # Row 0 of the image is v = 0 in texture space (GL uploads bottom-up, no flip needed
            # because our UVs are defined in the same row-0-first convention).
            self.tex = ctx.texture((w, h), 3, np.ascontiguousarray(image).tobytes(), alignment=1)
            self.tex.build_mipmaps()
            import moderngl

            self.tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
            self.tex.repeat_x = self.tex.repeat_y = True
            self.mode = 1
            self.origin = (0.0, 0.0, 0.0)
            self.extent = (1.0, 1.0, 1.0)
        if self.mode == 0:
            import moderngl

            self.tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            self.tex.repeat_x = self.tex.repeat_y = self.tex.repeat_z = False

    def release(self) -> None:
        for obj in (self.vao, self.vbo, self.ibo, self.tex):
            obj.release()


_PROG = None


def _program():
    global _PROG
    if _PROG is None:
        _PROG = gl_context().program(vertex_shader=_VERT, fragment_shader=_FRAG)
    return _PROG


def _mat(m: np.ndarray) -> bytes:
    return np.asarray(m, dtype="f4").T.tobytes()  # GL is column-major


@dataclass
class Frame:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32, camera z in mm, 0 = nothing
    ids: np.ndarray  # (H, W) uint8 instance ids


@dataclass
class Instance:
    drawable: Drawable
    model: np.ndarray  # 4x4 object -> world
    obj_id: int = 0


class Renderer:
    def __init__(self, light_dir: np.ndarray):
        self.ctx = gl_context()
        self._fbos: dict[tuple[int, int], object] = {}
        self.light = np.asarray(light_dir, float) / np.linalg.norm(light_dir)

    def release(self) -> None:
        for fbo in self._fbos.values():
            for att in (*fbo.color_attachments, fbo.depth_attachment):
                att.release()
            fbo.release()
        self._fbos.clear()

    def _fbo(self, w: int, h: int):
        key = (w, h)
        if key not in self._fbos:
            ctx = self.ctx
            col = ctx.renderbuffer((w, h), 4)
            aux = ctx.renderbuffer((w, h), 2, dtype="f4")
            depth = ctx.depth_renderbuffer((w, h))
            self._fbos[key] = ctx.framebuffer(color_attachments=[col, aux], depth_attachment=depth)
        return self._fbos[key]

    def render(self, instances: list[Instance], view: np.ndarray, cam: Camera,
               colour: bool = True) -> Frame:
        ctx = self.ctx
        fbo = self._fbo(cam.width, cam.height)
        fbo.use()
        ctx.viewport = (0, 0, cam.width, cam.height)
        ctx.enable(ctx.DEPTH_TEST)
        ctx.disable(ctx.CULL_FACE)
        fbo.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
        prog = _program()
        prog["u_view"].write(_mat(view))
        prog["u_proj"].write(_mat(projection(cam.fx, cam.fy, cam.cx, cam.cy, cam.width,
                                              cam.height, cam.near, cam.far)))
        prog["u_light"].value = tuple(self.light)
        prog["u_vol"].value = 0
        prog["u_tex"].value = 1
        for inst in instances:
            d = inst.drawable
            prog["u_model"].write(_mat(inst.model))
            prog["u_mode"].value = d.mode
            prog["u_vol_origin"].value = d.origin
            prog["u_vol_extent"].value = d.extent
            prog["u_id"].value = float(inst.obj_id)
            prog["u_ambient"].value = d.ambient
            d.tex.use(location=0 if d.mode == 0 else 1)
            d.vao.render()
        # Clearing to black also clears aux to (z 0, id 0): the background needs no depth read.
        h, w = cam.height, cam.width
        aux = np.frombuffer(fbo.read(components=2, attachment=1, dtype="f4"), "f4")
        aux = aux.reshape(h, w, 2)[::-1]
        depth = aux[..., 0]
        ids = np.rint(aux[..., 1]).astype(np.uint8)
        if colour:
            rgb = np.frombuffer(fbo.read(components=3, attachment=0), np.uint8)
            rgb = np.ascontiguousarray(rgb.reshape(h, w, 3)[::-1])
        else:
            rgb = np.zeros((0, 0, 3), np.uint8)
        return Frame(rgb=rgb, depth=np.ascontiguousarray(depth), ids=np.ascontiguousarray(ids))
