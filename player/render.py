"""Rendering geometry images with moderngl, straight from an RGB32F texture.

The vertex shader (``shaders/geometry_image.vert``) fetches grid vertex ``gl_VertexID``'s
position from the texture and derives its normal from the neighbouring texels, so a frame
costs one texture upload; the index buffer says how pixels are joined (the shorter-diagonal
split, recomputed per frame, or any triangulation given). The camera orbits the centre of
the clip's bounding box at a distance that fits the box's bounding sphere in view.

The source mesh (``upload_source``) is drawn from the positions the decoder gave its
vertices, one vertex buffer per frame (``shaders/source_mesh.vert``); its index buffer is
the source's faces, uploaded once. A closed, consistently oriented source is drawn with its
back faces culled (``front_winding``): they are hidden anyway, and rasterizing them is
much of what a software renderer spends on it.

``Renderer`` owns its GL objects; the context is passed in (``headless_context`` makes one
through EGL, a glfw window provides its own).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources

import numpy as np

from geovideo.codec.mesh import collapsed, half_edges, split_quads
from geovideo.codec.remesh import charts

MODES = {"shaded": 0, "normals": 1, "wireframe": 2}
BACKGROUND = (0.1, 0.1, 0.12)


def shader(name: str) -> str:
    return resources.files("geovideo.shaders").joinpath(name).read_text()


def headless_context():
    """A standalone OpenGL 3.3 context through EGL (no display needed); ``RuntimeError`` if none."""
    import moderngl

    try:
        return moderngl.create_context(standalone=True, backend="egl", require=330)
    except Exception as e:
        raise RuntimeError(f"no headless OpenGL 3.3 context through EGL: {e}") from None


@dataclass
class Camera:
    """A perspective camera looking at ``target`` from ``eye``; ``fov`` vertical, in degrees."""

    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov: float = 35.0
    near: float = 0.01
    far: float = 100.0

    def view(self) -> np.ndarray:
        f = self.target - self.eye
        f = f / np.linalg.norm(f)
        s = np.cross(f, self.up)
        s = s / np.linalg.norm(s)
        u = np.cross(s, f)
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = s, u, -f
        m[:3, 3] = -m[:3, :3] @ self.eye
        return m

    def projection(self, aspect: float) -> np.ndarray:
        t = 1.0 / math.tan(math.radians(self.fov) / 2)
        n, f = self.near, self.far
        return np.array(
            [[t / aspect, 0, 0, 0], [0, t, 0, 0], [0, 0, (f + n) / (n - f), 2 * f * n / (n - f)], [0, 0, -1, 0]]
        )


def orbit_camera(
    lo, hi, azimuth: float = 30.0, elevation: float = 20.0, up: str = "z", fov: float = 35.0, margin: float = 1.1
) -> Camera:
    """A camera on a sphere around the box ``lo..hi``, far enough that the box's bounding
    sphere (times ``margin``) fits the vertical field of view; angles in degrees about the
    ``up`` axis ("x", "y" or "z")."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    center, radius = (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)) / 2, 1e-9)
    dist = margin * radius / math.sin(math.radians(fov) / 2)
    a, e = math.radians(azimuth), math.radians(elevation)
    k = "xyz".index(up)
    h1, h2, vertical = np.eye(3)[[(k + 1) % 3, (k + 2) % 3, k]]  # a right-handed frame with ``up`` last
    direction = math.cos(e) * (math.cos(a) * h1 + math.sin(a) * h2) + math.sin(e) * vertical
    return Camera(center + dist * direction, center, vertical, fov, dist / 100, dist * 3)


def front_winding(positions: np.ndarray, faces: np.ndarray, twins: np.ndarray | None = None) -> str | None:
    """The winding ("ccw" or "cw") of the outside of the mesh ``positions (V, 3)`` with
    ``faces`` (welded through ``twins``, see ``connectivity.Connectivity``), where it is
    closed and oriented (each directed edge once, and its reverse once) and its parts all
    face the same way (the sign of each part's volume); else None (back faces may show:
    draw both)."""
    f = np.asarray(faces if twins is None else twins[faces], np.int64)
    f = f[~collapsed(f)]  # a face naming a vertex twice is no triangle
    he, V = half_edges(f), np.int64(len(positions))
    directed, reverse = np.sort(he[:, 0] * V + he[:, 1]), np.sort(he[:, 1] * V + he[:, 0])
    if not len(f) or np.any(directed[1:] == directed[:-1]) or not np.array_equal(directed, reverse):
        return None  # an open edge, or two faces running an edge the same way
    p = np.asarray(positions, np.float64)
    volume = np.einsum("ij,ij->i", p[f[:, 0]], np.cross(p[f[:, 1]], p[f[:, 2]]))  # six times each face's share
    part = np.empty(len(p), np.int64)
    for k, vertices in enumerate(charts.components(f, len(p))):
        part[vertices] = k
    per_part = np.bincount(part[f[:, 0]], volume)
    per_part = per_part[np.unique(part[f[:, 0]])]  # the parts with faces
    if np.all(per_part > 0):
        return "ccw"
    return "cw" if np.all(per_part < 0) else None


class Renderer:
    """Draws N x N geometry images into an offscreen framebuffer of ``width`` x ``height``."""

    def __init__(self, ctx, width: int = 800, height: int = 600):
        self.ctx, self.width, self.height = ctx, width, height
        self.program = ctx.program(
            vertex_shader=shader("geometry_image.vert"), fragment_shader=shader("geometry_image.frag")
        )
        self.fbo = ctx.framebuffer(
            ctx.renderbuffer((width, height), samples=0), ctx.depth_renderbuffer((width, height))
        )
        self.texture = None
        self.ibo = self.vao = self._faces = None
        self.count = 0
        self.source_program = None
        self._source = None  # (positions vbo, ibo, vao, faces) of the source mesh
        self._front: str | None = None  # the source's outside winding (front_winding), None: draw both sides
        self.showing = "grid"

    def _texture(self, frame: np.ndarray) -> int:
        n = frame.shape[0]
        if frame.shape != (n, n, 3):
            raise ValueError(f"a geometry image must be (N, N, 3), got {frame.shape}")
        if self.texture is None or self.texture.size != (n, n):
            if self.texture is not None:
                self.texture.release()
            self.texture = self.ctx.texture((n, n), 3, dtype="f4")
            self.texture.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        self.texture.write(np.ascontiguousarray(frame, dtype="f4").tobytes())
        self.size = n
        return n

    def upload_source(self, positions: np.ndarray, faces: np.ndarray, twins: np.ndarray | None = None) -> None:
        """Make the source mesh current: its vertices at ``positions (V, 3)`` (a frame of
        ``ClipDecoder.decode_source``), joined by the source's ``faces (F, 3)`` (and
        ``twins``, its texture-seam duplicates). Passing the same ``faces`` array again
        uploads only the positions; the winding is found on the first (``front_winding``)."""
        data = np.ascontiguousarray(positions, "f4")
        if self._source is None or self._source[3] is not faces or self._source[0].size != data.nbytes:
            if self._source is not None:
                for obj in self._source[:3]:
                    obj.release()
            if self.source_program is None:
                self.source_program = self.ctx.program(
                    vertex_shader=shader("source_mesh.vert"), fragment_shader=shader("geometry_image.frag")
                )
            vbo = self.ctx.buffer(data)
            ibo = self.ctx.buffer(np.ascontiguousarray(faces, "u4").tobytes())
            vao = self.ctx.vertex_array(self.source_program, [(vbo, "3f", "position")], index_buffer=ibo,
                                        index_element_size=4)  # fmt: skip
            self._source = (vbo, ibo, vao, faces)
            self._front = front_winding(positions, faces, twins)
        else:
            self._source[0].write(data)
        self.showing = "source"

    def upload(self, frame: np.ndarray, faces: np.ndarray | None = None) -> None:
        """Make ``frame (N, N, 3)`` current, joined by ``faces`` (the shorter-diagonal split of
        ``frame`` by default); passing the same ``faces`` array again uploads only the texture."""
        n = self._texture(frame)
        self.showing = "grid"
        if faces is not None and faces is self._faces:  # the same index buffer (a GOF's): only the texture
            return
        self._faces = faces
        faces = split_quads(frame) if faces is None else faces
        indices = np.ascontiguousarray(faces, dtype="u4").tobytes()
        if self.ibo is None or self.ibo.size != len(indices):
            for obj in (self.vao, self.ibo):
                if obj is not None:
                    obj.release()
            self.ibo = self.ctx.buffer(indices)
            self.vao = self.ctx.vertex_array(self.program, [], index_buffer=self.ibo, index_element_size=4)
        else:
            self.ibo.write(indices)
        self.count, self.size = len(faces) * 3, n

    def show(self, d, j: int, source=None) -> None:
        """Upload frame ``j`` of a pipeline's ``Decoded`` ``d``: the source mesh (``source``
        its ``connectivity.Connectivity``) when ``d`` holds positions at its vertices, else the grid."""
        if d.positions is not None:
            self.upload_source(d.positions[j], source.faces, source.twins)
        else:
            self.upload(d.frames[j], d.faces)  # None (a pipeline that made none): this frame's own split

    def render(self, target, camera: Camera, mode: str = "shaded", background=BACKGROUND) -> None:
        """Draw the current frame as seen by ``camera`` into the framebuffer ``target`` (the
        offscreen one, or a window's ``ctx.screen``), over its whole viewport."""
        source = self.showing == "source"
        if (self._source if source else self.vao) is None:
            raise RuntimeError("upload a frame first")
        program = self.source_program if source else self.program
        width, height = target.viewport[2:]
        target.use()
        self.ctx.enable(self.ctx.DEPTH_TEST)
        self.ctx.wireframe = mode == "wireframe"
        target.clear(*background, 1.0, depth=1.0)
        if not source:
            self.texture.use(0)
            program["positions"].value = 0
            program["size"].value = self.size
        program["mode"].value = MODES[mode]
        if "flat_normals" in program:
            program["flat_normals"].value = source
        program["view"].write(camera.view().T.astype("f4").tobytes())
        program["projection"].write(camera.projection(width / max(1, height)).T.astype("f4").tobytes())
        if source:
            cull = self._front is not None and mode != "wireframe"  # a wireframe shows the far side too
            if cull:
                self.ctx.front_face = self._front
                self.ctx.enable(self.ctx.CULL_FACE)
            self._source[2].render(vertices=3 * len(self._source[3]))
            if cull:
                self.ctx.disable(self.ctx.CULL_FACE)
        else:
            self.vao.render(vertices=self.count)
        self.ctx.wireframe = False

    def draw(self, camera: Camera, mode: str = "shaded", background=BACKGROUND) -> np.ndarray:
        """The current frame as seen by ``camera``, offscreen: ``(height, width, 3) uint8``,
        row 0 at the top."""
        self.render(self.fbo, camera, mode, background)
        return read_pixels(self.fbo)

    def release(self) -> None:
        for obj in (self.vao, self.ibo, self.texture, self.fbo, self.program, self.source_program,
                    *(self._source[:3] if self._source else ())):  # fmt: skip
            if obj is not None:
                obj.release()


def read_pixels(target) -> np.ndarray:
    """What ``target`` (a framebuffer) holds: ``(height, width, 3) uint8``, row 0 at the top."""
    width, height = target.viewport[2:]
    raw = target.read(viewport=target.viewport, components=3, alignment=1)
    return np.frombuffer(raw, dtype=np.uint8).reshape(height, width, 3)[::-1].copy()


def save_png(path, image: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(image).save(path)
