"""Offscreen rendering of the face with moderngl over EGL (Mesa llvmpipe on this machine).

One `Renderer` owns one GL context, its program, buffers and framebuffers, all made
once; a frame only writes the vertex buffer (positions + normals), draws and reads
back.  GL is touched only from the thread that built the renderer (an EGL context is
current in one thread): build it inside the worker thread that uses it.

Shading: Blinn-Phong with a warm key light, a cool fill and a rim light, "wrapped"
diffuse for skin (a cheap stand-in for light bleeding under the skin), per-vertex
colour and specular strength.  Anti-aliasing: FXAA by default (a post pass over the
drawn image; on llvmpipe an MSAA framebuffer makes the frame 3-4x slower), or an MSAA
framebuffer resolved into a plain one (``antialias="msaa"``), or none.  The projection flips y so the read-back rows are already
top-down (no copy to flip the image), which is why the front face is clockwise.

Waiting for the rasterizer: on llvmpipe the "GPU" is threads of this process, and moderngl
holds the GIL in every call, also while a call waits for them.  A frame therefore waits in
`gl_finish` (glFinish through ctypes, which lets go of the GIL) before the calls that would
wait: other threads of the process (the video encoder, `engine`) run meanwhile.

A frame in flight: `Renderer.draw` flushes the scene to the rasterizer and returns, `Renderer.finish`
waits for it, runs the FXAA pass and reads the image back. A caller with the next frame at hand
poses it in between (`engine.RenderEngine.submit`), so the CPU's half of a frame overlaps the
rasterizer's half of the one before: 95-103 -> 127-135 fps at 640x480 with FXAA, one frame after
another, on this machine's 2 cores.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import math

import moderngl
import numpy as np
import scipy.sparse as sp

from . import defaults

VERTEX_SHADER = """
#version 330
uniform mat4 mvp;
in vec3 in_pos;
in vec3 in_normal;
in vec4 in_color;
out vec3 v_pos;
out vec3 v_normal;
out vec4 v_color;
void main() {
    v_pos = in_pos;
    v_normal = in_normal;
    v_color = in_color;
    gl_Position = mvp * vec4(in_pos, 1.0);
}
"""

FRAGMENT_SHADER = """
#version 330
uniform vec3 eye_pos;
uniform int bgr;
in vec3 v_pos;
in vec3 v_normal;
in vec4 v_color;
out vec4 f_color;

const vec3 KEY = vec3(-0.4319, 0.5279, 0.7198);   // normalize(-0.45, 0.55, 0.75): warm key, upper left
const vec3 FILL = vec3(0.7328, 0.0564, 0.6765);  // normalize(0.65, 0.05, 0.60): cool fill, right
const float WRAP = 0.25;  // "wrapped" diffuse: light bleeding past the terminator, as skin does

void main() {
    vec3 n = normalize(v_normal);
    vec3 base = v_color.rgb;
    bool inside = !gl_FrontFacing;  // the face is a mask: its back side shows when turned
    if (inside) n = -n;
    vec3 v = normalize(eye_pos - v_pos);
    float key = max((dot(n, KEY) + WRAP) / (1.0 + WRAP), 0.0);
    float fill = max((dot(n, FILL) + WRAP) / (1.0 + WRAP), 0.0);
    float rim = 1.0 - max(dot(n, v), 0.0);  // a soft edge light instead of a third lamp
    rim = rim * rim * rim;
    vec3 h = normalize(KEY + v);
    // Blinn-Phong exponent 40 by squaring (x^32 * x^8): pow() costs llvmpipe ~10% of the frame
    float s1 = max(dot(n, h), 0.0);
    float s8 = s1 * s1;
    s8 *= s8;
    s8 *= s8;
    float s32 = s8 * s8;
    s32 *= s32;
    float spec = s32 * s8 * v_color.a * step(0.0, dot(n, KEY));
    vec3 c = base * (0.20 + key * vec3(1.08, 1.03, 0.95) + fill * vec3(0.34, 0.37, 0.45) + 0.25 * rim)
             + spec * vec3(1.0, 0.97, 0.92);
    if (inside) c = 0.35 * base;
    c = clamp(c, 0.0, 1.0);
    f_color = vec4(bgr == 1 ? c.bgr : c, 1.0);
}
"""

# FXAA (after T. Lottes' FXAA 2): blur only across edges the luma says are there, along
# the edge.  On llvmpipe an MSAA framebuffer costs 3-4x the frame; this pass costs a fraction.
FULLSCREEN_VERTEX_SHADER = """
#version 330
out vec2 uv;
void main() {
    vec2 p = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);  // one triangle covering the screen
    uv = p;
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
"""

FXAA_SHADER = """
#version 330
uniform sampler2D scene;
uniform vec2 texel;
uniform int bgr;
in vec2 uv;
out vec4 f_color;
const float REDUCE_MIN = 1.0 / 128.0;
const float REDUCE_MUL = 1.0 / 8.0;
const float SPAN_MAX = 8.0;
float luma(vec3 c) { return dot(c, vec3(0.299, 0.587, 0.114)); }
void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    ivec2 last = textureSize(scene, 0) - 1;
    vec3 m = texelFetch(scene, px, 0).rgb;  // unfiltered fetches for the edge test: cheap on llvmpipe
    float lnw = luma(texelFetch(scene, clamp(px + ivec2(-1, -1), ivec2(0), last), 0).rgb);
    float lne = luma(texelFetch(scene, clamp(px + ivec2(1, -1), ivec2(0), last), 0).rgb);
    float lsw = luma(texelFetch(scene, clamp(px + ivec2(-1, 1), ivec2(0), last), 0).rgb);
    float lse = luma(texelFetch(scene, clamp(px + ivec2(1, 1), ivec2(0), last), 0).rgb);
    float lm = luma(m);
    float lmin = min(lm, min(min(lnw, lne), min(lsw, lse)));
    float lmax = max(lm, max(max(lnw, lne), max(lsw, lse)));
    vec3 c = m;
    if (lmax - lmin > 0.03) {
        vec2 dir = vec2(-((lnw + lne) - (lsw + lse)), (lnw + lsw) - (lne + lse));
        float reduce = max((lnw + lne + lsw + lse) * 0.25 * REDUCE_MUL, REDUCE_MIN);
        float rcp = 1.0 / (min(abs(dir.x), abs(dir.y)) + reduce);
        dir = clamp(dir * rcp, -SPAN_MAX, SPAN_MAX) * texel;
        vec3 a = 0.5 * (texture(scene, uv + dir * (1.0 / 3.0 - 0.5)).rgb + texture(scene, uv + dir * (2.0 / 3.0 - 0.5)).rgb);
        vec3 b = a * 0.5 + 0.25 * (texture(scene, uv - dir * 0.5).rgb + texture(scene, uv + dir * 0.5).rgb);
        float lb = luma(b);
        c = (lb < lmin || lb > lmax) ? a : b;
    }
    f_color = vec4(bgr == 1 ? c.bgr : c, 1.0);
}
"""

BACKGROUND = (0.20, 0.23, 0.27)
ANTIALIASING = ("fxaa", "msaa", "none")


def look_at_perspective(eye: np.ndarray, target: np.ndarray, fov_y_deg: float, aspect: float,
                        near: float = 1.0, far: float = 200.0, flip_y: bool = True) -> np.ndarray:
    """(4, 4) float32 model-view-projection, column vectors, row-major numpy."""
    f = target - eye
    f = f / np.linalg.norm(f)
    up = np.array([0.0, 1.0, 0.0])
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = s, u, -f
    view[:3, 3] = -view[:3, :3] @ eye
    t = 1.0 / math.tan(math.radians(fov_y_deg) / 2)
    proj = np.zeros((4, 4))
    proj[0, 0] = t / aspect
    proj[1, 1] = -t if flip_y else t
    proj[2, 2] = (far + near) / (near - far)
    proj[2, 3] = 2 * far * near / (near - far)
    proj[3, 2] = -1.0
    return (proj @ view).astype(np.float32)


@functools.lru_cache(maxsize=2)
def _gl_call(name: str):
    """``name`` (glFinish, glFlush) of the GL library moderngl's EGL context uses, called through ctypes
    (which releases the GIL for the call); None where it cannot be loaded."""
    try:
        call = getattr(ctypes.CDLL(ctypes.util.find_library("GL") or "libGL.so.1"), name)
    except (OSError, AttributeError):
        return None
    call.restype, call.argtypes = None, []
    return call


def gl_finish() -> None:
    """Wait until the current context has drawn everything asked of it, without holding the GIL
    (where glFinish cannot be loaded, the calls that need the drawing wait inside moderngl)."""
    finish = _gl_call("glFinish")
    if finish is not None:
        finish()


def gl_flush() -> None:
    """Hand what the current context was asked to draw to the rasterizer now, without waiting for it
    (where glFlush cannot be loaded, the drawing starts when it is next waited for)."""
    flush = _gl_call("glFlush")
    if flush is not None:
        flush()


def incidence_matrix(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(n_vertices, n_faces) sparse 0/1: vertex normal = incidence @ face normals."""
    rows = faces.ravel()
    cols = np.repeat(np.arange(len(faces)), 3)
    return sp.csr_matrix((np.ones(len(rows), np.float32), (rows, cols)), shape=(n_vertices, len(faces)))


class NormalEstimator:
    """Area-weighted vertex normals, vectorised: cross products, then one sparse product.

    float32 throughout and ``np.take`` rather than fancy indexing (an order of magnitude
    faster for these gathers): about 0.5 ms for the 16k-triangle face.
    """

    def __init__(self, faces: np.ndarray, n_vertices: int):
        faces = np.asarray(faces, dtype=np.int64)
        self.corners = [np.ascontiguousarray(faces[:, i]) for i in range(3)]
        self.incidence = incidence_matrix(faces, n_vertices)
        self._fn = np.empty((len(faces), 3), np.float32)

    def __call__(self, vertices: np.ndarray) -> np.ndarray:
        """(n, 3) positions -> (n, 3) float32 unit normals."""
        v = np.asarray(vertices, dtype=np.float32)
        p0 = np.take(v, self.corners[0], axis=0)
        e1 = np.take(v, self.corners[1], axis=0) - p0
        e2 = np.take(v, self.corners[2], axis=0) - p0
        fn = self._fn  # |fn| = 2 * area: area weighting for free
        fn[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
        fn[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
        fn[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        vn = self.incidence @ fn
        vn /= np.sqrt(np.einsum("ij,ij->i", vn, vn))[:, None] + 1e-12
        return vn


class Renderer:
    """Draws one mesh (fixed topology and colours, moving vertices) to (h, w, 3) uint8 images."""

    def __init__(self, faces: np.ndarray, colors: np.ndarray, n_vertices: int, width: int = defaults.WIDTH,
                 height: int = defaults.HEIGHT, antialias: str = defaults.ANTIALIAS, samples: int = 4, channel_order: str = "rgb",
                 eye: tuple[float, float, float] = (0.0, -0.3, 62.0),
                 target: tuple[float, float, float] = (0.0, -0.3, 1.0), fov_y_deg: float = 22.0):
        if width <= 0 or height <= 0:
            raise ValueError(f"image size {width}x{height} must be positive")
        if channel_order not in ("rgb", "bgr"):
            raise ValueError(f"channel_order must be 'rgb' or 'bgr', not {channel_order!r}")
        if antialias not in ANTIALIASING:
            raise ValueError(f"antialias must be one of {ANTIALIASING}, not {antialias!r}")
        self.width, self.height, self.n_vertices = width, height, n_vertices
        self.antialias = antialias
        self.ctx = moderngl.create_standalone_context(backend="egl")
        ctx = self.ctx
        max_samples = ctx.info.get("GL_MAX_SAMPLES", 4)
        self.samples = int(min(samples, max_samples)) if antialias == "msaa" and samples > 1 else 0
        self.program = ctx.program(vertex_shader=VERTEX_SHADER, fragment_shader=FRAGMENT_SHADER)
        eye_v = np.asarray(eye, float)
        self._mvp = look_at_perspective(eye_v, np.asarray(target, float), fov_y_deg, width / height)
        self._project = np.ascontiguousarray(self._mvp[[0, 1, 3], :3].T)  # (3, 3): x, y, w of clip space
        self._project_offset = self._mvp[[0, 1, 3], 3].copy()
        self.program["mvp"].write(self._mvp.T.tobytes())  # GL wants column-major
        self.program["eye_pos"].value = tuple(eye_v)
        bgr = 1 if channel_order == "bgr" else 0
        self.program["bgr"].value = 0 if antialias == "fxaa" else bgr  # FXAA swaps channels itself
        self.dynamic = ctx.buffer(reserve=n_vertices * 6 * 4, dynamic=True)
        self.static = ctx.buffer(np.ascontiguousarray(colors, dtype="f4").tobytes())
        self.index = ctx.buffer(np.ascontiguousarray(faces, dtype="u4").tobytes())
        self.vao = ctx.vertex_array(self.program, [(self.dynamic, "3f 3f", "in_pos", "in_normal"),
                                                   (self.static, "4f", "in_color")], self.index)
        size = (width, height)
        self.msaa = self.scene = self.fxaa = self.fxaa_vao = None
        if self.samples:  # draw multisampled, resolve into the target
            self.draw_fbo = self.msaa = ctx.framebuffer(
                color_attachments=[ctx.renderbuffer(size, 4, samples=self.samples)],
                depth_attachment=ctx.depth_renderbuffer(size, samples=self.samples))
        elif antialias == "fxaa":  # draw into a texture, FXAA it into the target
            self.scene = ctx.texture(size, 4)
            self.scene.filter = (moderngl.LINEAR, moderngl.LINEAR)
            self.scene.repeat_x = self.scene.repeat_y = False
            self.draw_fbo = ctx.framebuffer(color_attachments=[self.scene], depth_attachment=ctx.depth_renderbuffer(size))
            self.fxaa = ctx.program(vertex_shader=FULLSCREEN_VERTEX_SHADER, fragment_shader=FXAA_SHADER)
            self.fxaa["texel"].value = (1.0 / width, 1.0 / height)
            self.fxaa["bgr"].value = bgr
            self.fxaa["scene"].value = 0
            self.fxaa_vao = ctx.vertex_array(self.fxaa, [])
        self.target = ctx.framebuffer(color_attachments=[ctx.renderbuffer(size, 4)],
                                      depth_attachment=None if self.msaa or self.scene else ctx.depth_renderbuffer(size))
        if antialias == "none":
            self.draw_fbo = self.target
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.front_face = "cw"  # the y-flipped projection mirrors the winding
        self._interleaved = np.empty((n_vertices, 6), np.float32)
        self._in_flight = False  # a frame drawn (`draw`) and not yet read back (`finish`)
        self._box = (0, 0, width, height)  # where the frame in flight's FXAA pass runs
        # The clear colour is not shaded, so it is put in the output's channel order here: the
        # scene FXAA reads stays RGB (FXAA swaps as it writes), every other target is the output.
        self._background = BACKGROUND[::-1] if bgr else BACKGROUND
        self._scene_background = BACKGROUND if self.fxaa else self._background

    def render(self, vertices: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Draw with these (n, 3) positions and normals; return a new (h, w, 3) uint8 image, top row first."""
        self.draw(vertices, normals)
        return self.finish()

    def draw(self, vertices: np.ndarray, normals: np.ndarray) -> None:
        """Start drawing a frame and return at once: the rasterizer's threads draw it while the caller
        prepares the next one. `finish` reads it back; a renderer holds one frame in flight at a time."""
        if self._in_flight:
            raise RuntimeError("a frame is already in flight: finish it before drawing the next")
        with self.ctx:  # make this context current: a thread may own several renderers
            self._interleaved[:, :3] = vertices
            self._interleaved[:, 3:] = normals
            self.dynamic.write(self._interleaved)
            self.draw_fbo.use()
            self.draw_fbo.clear(*self._scene_background, 1.0, depth=1.0)
            self.ctx.enable(moderngl.DEPTH_TEST)
            self.vao.render(moderngl.TRIANGLES)
            gl_flush()  # llvmpipe rasterizes only once the frame is flushed: start it now
        # A full-screen pass is most of FXAA's cost on llvmpipe: it runs only over the face's
        # screen box; the rest of the frame is plain background.
        if self.fxaa_vao:
            self._box = self.screen_box(vertices)
        self._in_flight = True

    def finish(self) -> np.ndarray:
        """The frame `draw` started: a new (h, w, 3) uint8 image, top row first."""
        if not self._in_flight:
            raise RuntimeError("no frame in flight: draw one first")
        self._in_flight = False
        with self.ctx:
            if self.msaa:
                self.ctx.copy_framebuffer(self.target, self.msaa)
            elif self.fxaa_vao:
                gl_finish()  # the pass reads the drawn scene: wait for it here, not inside moderngl
                self.target.use()
                self.target.scissor = None
                self.target.clear(*self._background, 1.0)
                self.target.scissor = self._box
                self.ctx.disable(moderngl.DEPTH_TEST)
                self.scene.use(0)
                self.fxaa_vao.render(moderngl.TRIANGLES, vertices=3)
                self.target.scissor = None
            gl_finish()
            data = self.target.read(components=3, alignment=1)
        return np.frombuffer(data, np.uint8).reshape(self.height, self.width, 3)

    def screen_box(self, vertices: np.ndarray, margin: int = 3) -> tuple[int, int, int, int]:
        """(x, y, w, h) window-space box around the projected vertices (GL rows, as the scissor wants)."""
        clip = vertices @ self._project + self._project_offset  # (n, 3): clip x, y, w
        w = clip[:, 2]
        if w.min() <= 1e-6:  # some vertices behind the eye: only those ahead count
            clip = clip[w > 1e-6]
            if not len(clip):
                return (0, 0, 0, 0)
            w = clip[:, 2]
        x, y = clip[:, 0] / w, clip[:, 1] / w
        size = np.array((self.width, self.height))
        lo = np.floor((np.array((x.min(), y.min())) + 1) * 0.5 * size).astype(int) - margin
        hi = np.ceil((np.array((x.max(), y.max())) + 1) * 0.5 * size).astype(int) + margin
        lo = np.clip(lo, 0, (self.width, self.height))
        hi = np.clip(hi, 0, (self.width, self.height))
        return (int(lo[0]), int(lo[1]), int(hi[0] - lo[0]), int(hi[1] - lo[1]))

    def release(self) -> None:
        """Free the GL objects (call from the owning thread)."""
        self.ctx.__enter__()
        for obj in (self.vao, self.fxaa_vao, self.dynamic, self.static, self.index, self.program, self.fxaa,
                    self.target, self.draw_fbo, self.scene):
            if obj is not None:
                obj.release()
        self.ctx.release()
