"""The render layer: the only module that touches moderngl.

Draws a list of `DrawItem`s with two shaders (lit surfaces, eyeballs). Lids morph on the GPU exactly as the paper
interpolates: V = w·W + I with w = (m/n)·D. Eyeballs are shaded procedurally from the angle
to their local +z (the line of sight): pupil, iris with radial fibres, a darker limbal ring,
sclera, and a sharp corneal highlight.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from collections.abc import Callable, Iterable, Sequence
from typing import Any, TypeVar, cast

import cv2
import moderngl
import numpy as np

from gazelink.errors import UserError
from gazelink.models.avatar import EyeSpec
from gazelink.models.geometry import Mesh, Surface
from gazelink.models.skeleton import Skin, bind_space
from gazelink.models.vrm import GAZE_SLOTS, LID_SLOTS
from gazelink.receiver import scene
from gazelink.receiver.scene import MATERIAL_EYE, MATERIAL_LIT, MATERIAL_RIG, DrawItem
from gazelink.receiver.stereo import View

_VERTEX_COMMON = """
#version 330
uniform mat4 u_mvp;
uniform mat4 u_model;
uniform vec2 u_morph;
uniform vec3 u_eye;
uniform vec3 u_light;
in vec3 in_pos;
in vec3 in_normal;
in vec3 in_color;
in vec3 in_delta0;
in vec3 in_ndelta0;
in vec3 in_delta1;
in vec3 in_ndelta1;

vec3 shade(vec3 base, vec3 n, vec3 world, float spec, float shininess) {
    vec3 view = normalize(u_eye - world);
    if (dot(n, view) < 0.0) n = -n;
    vec3 l = normalize(u_light - world);
    vec3 h = normalize(l + view);
    float diffuse = max(dot(n, l), 0.0);
    float fill = 0.5 + 0.5 * n.y;
    return base * (0.30 + 0.18 * fill + 0.62 * diffuse) + vec3(spec * pow(max(dot(n, h), 0.0), shininess));
}
"""

#: Everything but the eyes: lit per vertex (the meshes are dense where it matters), so a
#: full-screen wall costs the software rasteriser next to nothing per pixel.
LIT_VERTEX_SHADER = _VERTEX_COMMON + """
out vec3 v_rgb;
void main() {
    // each lid: V = (m/n)·D·W + I, with w = (m/n)·D per eye in u_morph
    vec3 p = in_pos + u_morph.x * in_delta0 + u_morph.y * in_delta1;
    vec3 n = normalize(mat3(u_model) * (in_normal + u_morph.x * in_ndelta0 + u_morph.y * in_ndelta1));
    vec3 world = (u_model * vec4(p, 1.0)).xyz;
    v_rgb = clamp(shade(in_color, n, world, 0.06, 12.0), 0.0, 1.0);
    gl_Position = u_mvp * vec4(p, 1.0);
}
"""

LIT_FRAGMENT_SHADER = """
#version 330
in vec3 v_rgb;
out vec4 f_color;
void main() { f_color = vec4(v_rgb, 1.0); }
"""

#: A brought avatar's pose, as two GLSL functions (the rig shader draws with them; the capture
#: shader hands their result back to check it): the lids and gaze morphs (read per vertex
#: from a float texture, one band of rows per slot) in bind space, then linear blend skinning
#: by up to four joints of the palette (a float texture, joint k's matrix in row k, a column a
#: texel), so any posed joint — an eye bone, a head — moves what it weighs.
RIG_POSE_GLSL = """
uniform vec2 u_morph;
uniform float u_gaze[GAZE_SLOTS];
uniform sampler2D u_gaze_deltas;
uniform int u_gaze_rows;  // texture rows per slot (0: no gaze morphs)
uniform sampler2D u_palette;
in vec3 in_pos;
in vec3 in_normal;
in vec3 in_delta0;
in vec3 in_ndelta0;
in vec3 in_delta1;
in vec3 in_ndelta1;
in ivec4 in_joints;
in vec4 in_weights;

mat4 palette_joint(int k) {
    return mat4(texelFetch(u_palette, ivec2(0, k), 0), texelFetch(u_palette, ivec2(1, k), 0),
                texelFetch(u_palette, ivec2(2, k), 0), texelFetch(u_palette, ivec2(3, k), 0));
}

mat4 skin_matrix() {
    return in_weights.x * palette_joint(in_joints.x) + in_weights.y * palette_joint(in_joints.y)
         + in_weights.z * palette_joint(in_joints.z) + in_weights.w * palette_joint(in_joints.w);
}

// the vertex in the head frame and its normal (not normalised), morphed and skinned
vec4 posed_vertex(out vec3 normal) {
    vec3 p = in_pos + u_morph.x * in_delta0 + u_morph.y * in_delta1;
    vec3 n = in_normal + u_morph.x * in_ndelta0 + u_morph.y * in_ndelta1;
    for (int k = 0; k < GAZE_SLOTS && u_gaze_rows > 0; k++) {
        if (u_gaze[k] != 0.0) {
            ivec2 at = ivec2(gl_VertexID % MORPH_TEXTURE_WIDTH, k * u_gaze_rows + gl_VertexID / MORPH_TEXTURE_WIDTH);
            p += u_gaze[k] * texelFetch(u_gaze_deltas, at, 0).xyz;
        }
    }
    mat4 skin = skin_matrix();
    normal = mat3(skin) * n;
    return skin * vec4(p, 1.0);
}
"""

#: A brought avatar (VRM, glTF): posed as above, shaded lit, toon (MToon) or unlit.
RIG_VERTEX_SHADER = """
#version 330
uniform mat4 u_mvp;
uniform mat4 u_model;
uniform vec3 u_eye;
uniform vec3 u_light;
uniform int u_shading;  // 0 lit, 1 toon (MToon, approximated), 2 unlit
uniform vec3 u_shade_color;
uniform float u_shade_shift;
uniform float u_toony;
in vec3 in_color;
in vec2 in_uv;
out vec3 v_rgb;
out vec3 v_spec;
out vec2 v_uv;
""" + RIG_POSE_GLSL + """
void main() {
    vec3 sn;
    vec4 skinned = posed_vertex(sn);
    vec3 world = (u_model * skinned).xyz;
    vec3 nw = normalize(mat3(u_model) * sn);
    vec3 view = normalize(u_eye - world);
    if (dot(nw, view) < 0.0) nw = -nw;
    vec3 l = normalize(u_light - world);
    v_uv = in_uv;
    v_spec = vec3(0.0);
    if (u_shading == 2) {
        v_rgb = in_color;
    } else if (u_shading == 1) {
        // MToon's ramp: lit above the shading shift, the shade colour below, edge width by toony
        float edge = max(1.0 - u_toony, 0.02) * 0.5;
        float lit = smoothstep(u_shade_shift - edge, u_shade_shift + edge, dot(nw, l));
        v_rgb = in_color * mix(u_shade_color, vec3(1.0), lit);
    } else {
        vec3 h = normalize(l + view);
        v_rgb = in_color * (0.30 + 0.18 * (0.5 + 0.5 * nw.y) + 0.62 * max(dot(nw, l), 0.0));
        v_spec = vec3(0.06 * pow(max(dot(nw, h), 0.0), 12.0));
    }
    gl_Position = u_mvp * skinned;
}
"""

#: The same pose, read back instead of drawn: vertex i is one point on pixel (i mod W, i div W)
#: of a float target, its colour the posed position (llvmpipe's transform feedback, through
#: moderngl's EGL context, hands back nothing here).
RIG_CAPTURE_SHADER = """
#version 330
uniform ivec2 u_target;
flat out vec3 v_posed;
""" + RIG_POSE_GLSL + """
void main() {
    vec3 n;
    v_posed = posed_vertex(n).xyz;
    vec2 pixel = vec2(gl_VertexID % u_target.x, gl_VertexID / u_target.x) + 0.5;
    gl_Position = vec4(pixel / vec2(u_target) * 2.0 - 1.0, 0.0, 1.0);
    gl_PointSize = 1.0;
}
"""
RIG_CAPTURE_FRAGMENT_SHADER = """
#version 330
flat in vec3 v_posed;
out vec4 f_posed;
void main() { f_posed = vec4(v_posed, 1.0); }
"""
RIG_VERTEX_SHADER, RIG_CAPTURE_SHADER = (
    src.replace("MORPH_TEXTURE_WIDTH", "1024").replace("GAZE_SLOTS", str(GAZE_SLOTS))
    for src in (RIG_VERTEX_SHADER, RIG_CAPTURE_SHADER))
#: the rig's vertex layout: bind-space geometry, colour, uv, four joints and their weights
_RIG_FORMAT = ("3f 3f 3f 3f 3f 3f 3f 2f 4i 4f",
               ("in_pos", "in_normal", "in_color", "in_delta0", "in_ndelta0", "in_delta1", "in_ndelta1", "in_uv",
                "in_joints", "in_weights"))

RIG_FRAGMENT_SHADER = """
#version 330
uniform sampler2D u_base;
uniform float u_alpha;
uniform int u_alpha_mode;  // 0 opaque, 1 mask, 2 blend
uniform float u_cutoff;
in vec3 v_rgb;
in vec3 v_spec;
in vec2 v_uv;
out vec4 f_color;
void main() {
    vec4 t = texture(u_base, v_uv);
    float a = t.a * u_alpha;
    if (u_alpha_mode == 1 && a < u_cutoff) discard;
    f_color = vec4(clamp(t.rgb * v_rgb + v_spec, 0.0, 1.0), u_alpha_mode == 2 ? a : 1.0);
}
"""
_ALPHA_MODES = {"OPAQUE": 0, "MASK": 1, "BLEND": 2}
_SHADINGS = {"lit": 0, "toon": 1, "unlit": 2}
MORPH_TEXTURE_WIDTH = 1024

EYE_VERTEX_SHADER = """
#version 330
uniform mat4 u_mvp;
uniform mat4 u_model;
in vec3 in_pos;
in vec3 in_normal;
out vec3 v_world;
out vec3 v_normal;
out vec3 v_local;
void main() {
    v_world = (u_model * vec4(in_pos, 1.0)).xyz;
    v_normal = mat3(u_model) * in_normal;
    v_local = in_pos;
    gl_Position = u_mvp * vec4(in_pos, 1.0);
}
"""

#: The eyeball, per pixel: pupil, iris with radial fibres, limbal ring, sclera, and a sharp
#: corneal highlight, all from the angle to the eye's local +z (its line of sight).
EYE_FRAGMENT_SHADER = """
#version 330
uniform vec3 u_eye;
uniform vec3 u_light;
uniform vec3 u_iris_color;
uniform float u_iris_angle;
uniform float u_pupil_angle;
in vec3 v_world;
in vec3 v_normal;
in vec3 v_local;
out vec4 f_color;
void main() {
    vec3 d = normalize(v_local);
    float a = acos(clamp(d.z, -1.0, 1.0));
    vec3 base;
    if (a < u_pupil_angle) {
        base = vec3(0.02, 0.02, 0.025);
    } else if (a < u_iris_angle) {
        float r = (a - u_pupil_angle) / (u_iris_angle - u_pupil_angle);
        float phi = atan(d.y, d.x);
        float fibres = 0.82 + 0.18 * sin(phi * 37.0) * sin(phi * 11.0 + r * 9.0);
        float ring = smoothstep(0.70, 1.0, r);
        float collarette = 1.0 - 0.25 * smoothstep(0.0, 0.25, r) * (1.0 - smoothstep(0.25, 0.5, r));
        base = u_iris_color * fibres * collarette * (1.0 - 0.65 * ring);
    } else {
        base = mix(vec3(0.93, 0.91, 0.88), vec3(0.85, 0.70, 0.66), smoothstep(1.2, 1.9, a));
    }
    vec3 n = normalize(v_normal);
    vec3 view = normalize(u_eye - v_world);
    vec3 l = normalize(u_light - v_world);
    vec3 h = normalize(l + view);
    float diffuse = max(dot(n, l), 0.0);
    float fill = 0.5 + 0.5 * n.y;
    vec3 color = base * (0.30 + 0.18 * fill + 0.62 * diffuse) + vec3(0.9 * pow(max(dot(n, h), 0.0), 180.0));
    f_color = vec4(clamp(color, 0.0, 1.0), 1.0);
}
"""

#: The status overlay (receiver.overlay): a textured rectangle in pixels of the frame, blended
#: over it with its straight alpha.
OVERLAY_VERTEX_SHADER = """
#version 330
uniform vec4 u_rect;  // x0, y0, x1, y1 in normalised device coordinates
in vec2 in_corner;    // (0,0) top-left .. (1,1) bottom-right of the panel
out vec2 v_uv;
void main() {
    v_uv = in_corner;
    gl_Position = vec4(mix(u_rect.xy, u_rect.zw, in_corner), 0.0, 1.0);
}
"""

OVERLAY_FRAGMENT_SHADER = """
#version 330
uniform sampler2D u_panel;
in vec2 v_uv;
out vec4 f_color;
void main() { f_color = texture(u_panel, v_uv); }
"""

EGL_PACKAGES = "libegl1 libgl1 libgl1-mesa-dri"


class RenderUnavailable(UserError, RuntimeError):
    pass


def create_headless_context() -> moderngl.Context:
    """An EGL context with no display (Mesa llvmpipe on a machine without a GPU)."""
    try:
        # moderngl's stub types **settings as Dict[str, Any] where it means Any
        return moderngl.create_standalone_context(backend="egl", require=330)  # type: ignore[arg-type]
    except Exception as exc:  # moderngl/glcontext raise plain Exceptions
        raise RenderUnavailable(
            f"headless OpenGL (EGL) is not available ({exc}); on Debian/Ubuntu: "
            f"sudo apt-get install {EGL_PACKAGES}") from None


def create_current_context() -> moderngl.Context:
    """Wrap the GL context a window made current (see receiver.window)."""
    return moderngl.create_context(require=330)


def _uniform(prog: moderngl.Program, name: str) -> moderngl.Uniform:
    """The member `name` of `prog`, which our shaders declare as a uniform (moderngl types
    Program[name] as any kind of member)."""
    member = prog[name]
    if not isinstance(member, moderngl.Uniform):
        raise TypeError(f"{name} is a {type(member).__name__} of the program, not a uniform")
    return member


def _pack(mesh: Mesh) -> np.ndarray:
    return np.hstack([mesh.positions, mesh.normals, mesh.colors, mesh.deltas[0], mesh.normal_deltas[0],
                      mesh.deltas[1], mesh.normal_deltas[1]]).astype("f4")


def _is_rig(mesh: Mesh) -> bool:
    return mesh.skin is not None or mesh.eye_weights is not None or len(mesh.deltas) > LID_SLOTS


def _rig_skin(mesh: Mesh) -> Skin:
    """The mesh's skin; a rigid one is skinned whole to one identity joint."""
    if mesh.skin is not None:
        return mesh.skin
    n = len(mesh.positions)
    return Skin(np.zeros((n, 4), np.int32), np.tile(np.array([1.0, 0, 0, 0], np.float32), (n, 1)),
                np.eye(4)[None])


def _pack_rig(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, Skin]:
    """(interleaved vertices in bind space, gaze deltas in bind space, the skin)."""
    skin = _rig_skin(mesh)
    bind = bind_space(mesh.positions, mesh.normals, mesh.deltas, mesh.normal_deltas, skin)
    n = len(mesh.positions)
    uvs = mesh.uvs if mesh.uvs is not None else np.zeros((n, 2))
    floats = np.hstack([bind.positions, bind.normals, mesh.colors, bind.deltas[0], bind.normal_deltas[0],
                        bind.deltas[1], bind.normal_deltas[1], uvs]).astype("f4")
    joints = skin.joints.astype("i4")
    rows = np.empty(n, dtype=[("f", "f4", floats.shape[1]), ("j", "i4", 4), ("w", "f4", 4)])
    rows["f"], rows["j"], rows["w"] = floats, joints, skin.weights.astype("f4")
    return rows, bind.deltas, skin


def _palette_bytes(palette: np.ndarray) -> bytes:
    """(E, 4, 4) matrices as the palette texture's rows: joint k's columns at texels (0..3, k)."""
    return np.ascontiguousarray(np.asarray(palette).transpose(0, 2, 1), "f4").tobytes()


def _draw_order(mesh: Mesh) -> list[Surface]:
    """Opaque and masked surfaces first, blended ones last (over what they let through)."""
    surfaces = list(mesh.surfaces) or [Surface(0, len(mesh.indices))]
    return sorted(surfaces, key=lambda s: s.alpha_mode == "BLEND")


def _gaze_texture_rows(deltas: np.ndarray) -> tuple[np.ndarray, int]:
    """The gaze slots' position deltas (all slots: (k, n, 3)) as one float RGB image: slot k
    fills rows [k·rows, (k+1)·rows), vertex i at (i mod W, k·rows + i div W)."""
    n = deltas.shape[1]
    rows = -(-n // MORPH_TEXTURE_WIDTH)
    out = np.zeros((GAZE_SLOTS, rows * MORPH_TEXTURE_WIDTH, 3), "f4")
    extra = deltas[LID_SLOTS:LID_SLOTS + GAZE_SLOTS]
    out[:len(extra), :n] = extra
    return out.reshape(GAZE_SLOTS * rows, MORPH_TEXTURE_WIDTH, 3), rows if len(extra) and np.any(extra) else 0


def _depth_layers(views: Sequence[View]) -> list[int]:
    """Each view's depth layer: one for views side by side (their viewports apart), one per
    view where they share pixels (anaglyph: each eye's depth test against its own room)."""
    if len({v.viewport for v in views}) < len(views):
        return list(range(len(views)))
    return [0] * len(views)


@dataclass
class _Background:
    """The room drawn from one viewpoint: one colour buffer, a framebuffer per depth layer."""

    layers: list[moderngl.Framebuffer]
    key: object = None

    def release(self) -> None:
        """Free its GL buffers (moderngl frees nothing when an object is dropped)."""
        color = self.layers[0].color_attachments[0]
        for fbo in self.layers:
            depth = fbo.depth_attachment
            fbo.release()
            if depth is not None:
                depth.release()
        color.release()


F = TypeVar("F", bound=Callable[..., Any])


def _own_context(method: F) -> F:
    """Make the renderer's own GL context current before a Renderer method runs. moderngl sends
    every call to whichever context is current, and a new standalone context becomes current
    when it is made: without this, a second renderer in the process (a camera simulator, a
    test's reference renderer) would take the first one's calls — on the same object names,
    into its own buffers. (Entered, not exited: glcontext's exit unbinds even a nested entry.)
    A window's context (passed in) is left to the window's owner."""

    @functools.wraps(method)
    def run(self: Renderer, *args: Any, **kwargs: Any) -> Any:
        if self._owns_context:
            self.ctx.__enter__()
        return method(self, *args, **kwargs)

    return cast(F, run)  # functools.wraps gives a _Wrapped, which the TypeVar cannot say is F


#: Renderers that rasterise on the CPU: there MSAA multiplies the fragment work the estimator
#: beside it needs the cores for (4x MSAA at 640x360 on llvmpipe: ~12 ms a frame on one core
#: against ~3 ms without), so `samples=None` (auto) turns it off for them.
SOFTWARE_RASTERISERS = ("llvmpipe", "softpipe", "swiftshader", "lavapipe")


def auto_samples(gl_renderer: str, most: int) -> int:
    """The MSAA samples `samples=None` means on this GL: none on a software rasteriser, else 4
    (or as many as it offers)."""
    name = gl_renderer.lower()
    return 0 if any(s in name for s in SOFTWARE_RASTERISERS) else min(4, most)


class Renderer:
    def __init__(self, width: int, height: int, meshes: dict[str, Mesh], *, samples: int | None = 0,
                 eye: EyeSpec | None = None, iris_color: tuple[float, float, float] = (0.33, 0.22, 0.13),
                 ctx: moderngl.Context | None = None) -> None:
        self.width, self.height = width, height
        self._owns_context = ctx is None
        self.ctx = ctx or create_headless_context()
        most = self.ctx.max_samples
        if samples is None:
            samples = auto_samples(self.ctx.info["GL_RENDERER"], most)
        if not 0 <= samples <= most:  # the user's --samples, checked against this GL
            if self._owns_context:
                self.ctx.release()
            raise RenderUnavailable(f"{samples} MSAA samples: this OpenGL offers 0 to {most} (--samples)")
        self._build(meshes, samples, eye or EyeSpec(), iris_color)

    @property
    def samples(self) -> int:
        """The MSAA samples it draws with (an auto choice resolved)."""
        return self._samples

    @_own_context
    def _build(self, meshes: dict[str, Mesh], samples: int, eye: EyeSpec,
               iris_color: tuple[float, float, float]) -> None:
        width, height = self.width, self.height
        self._lit = self.ctx.program(vertex_shader=LIT_VERTEX_SHADER, fragment_shader=LIT_FRAGMENT_SHADER)
        self._eye = self.ctx.program(vertex_shader=EYE_VERTEX_SHADER, fragment_shader=EYE_FRAGMENT_SHADER)
        _uniform(self._eye, "u_iris_angle").value = math.radians(eye.iris_angle_deg)
        _uniform(self._eye, "u_pupil_angle").value = math.radians(eye.pupil_angle_deg)
        _uniform(self._eye, "u_iris_color").value = iris_color
        self._vaos: dict[tuple[str, int], moderngl.VertexArray] = {}
        self._rig: moderngl.Program | None = None
        self._gaze_textures: dict[str, tuple[moderngl.Texture, int]] = {}
        self._base_textures: dict[int, moderngl.Texture] = {}
        self._surfaces: dict[str, list[tuple[Surface, moderngl.Texture]]] = {}
        self._palettes: dict[str, tuple[moderngl.Texture, bytes]] = {}  # the texture, its rest contents
        self._rig_vbos: dict[str, tuple[moderngl.Buffer, int]] = {}
        self._capture: moderngl.Program | None = None
        for name, mesh in meshes.items():
            if len(mesh.indices) == 0:
                continue  # nothing to draw (GL buffers cannot be empty)
            if _is_rig(mesh):
                self._add_rig(name, mesh)
                continue
            vbo = self.ctx.buffer(_pack(mesh).tobytes())
            ibo = self.ctx.buffer(mesh.indices.astype("u4").tobytes())
            self._vaos[(name, MATERIAL_LIT)] = self.ctx.vertex_array(
                self._lit, [(vbo, "3f 3f 3f 3f 3f 3f 3f", "in_pos", "in_normal", "in_color", "in_delta0",
                             "in_ndelta0", "in_delta1", "in_ndelta1")],
                index_buffer=ibo, index_element_size=4)
            self._vaos[(name, MATERIAL_EYE)] = self.ctx.vertex_array(
                self._eye, [(vbo, "3f 3f 60x", "in_pos", "in_normal")],
                index_buffer=ibo, index_element_size=4)
        #: the lit meshes it can draw (a head level the meshes lack is not picked)
        self._lit_meshes = frozenset(name for name, material in self._vaos if material == MATERIAL_LIT)
        self._samples = samples
        self._target = self._new_framebuffer(0)
        self._readback = bytearray(width * height * 4)
        self._msaa = self._new_framebuffer(samples) if samples > 0 else None
        # the frame's drawing targets by depth layer: all share the frame's colour, each has its
        # own depth (views that share pixels, anaglyph's two eyes, draw each on its own layer)
        self._layers: list[moderngl.Framebuffer] = [self._msaa or self._target]
        self._backgrounds: list[_Background] = []  # the room per viewpoint, most recently used last
        self._recent: list[object] = []  # the last frames' background keys, oldest first
        self._prepared: object = None  # the key of the background the frame holds, ready for the avatars
        #: backgrounds copied into the frame so far (each a full-frame copy of colour and depth)
        self.room_copies = 0
        self._overlays: dict[str, _OverlayPass] = {}  # by layer, made on its first draw

    def _add_rig(self, name: str, mesh: Mesh) -> None:
        if self._rig is None:
            self._rig = self.ctx.program(vertex_shader=RIG_VERTEX_SHADER, fragment_shader=RIG_FRAGMENT_SHADER)
            self._white = self.ctx.texture((1, 1), 4, bytes([255, 255, 255, 255]))
        rows, bind_deltas, skin = _pack_rig(mesh)
        vbo = self.ctx.buffer(rows.tobytes())
        ibo = self.ctx.buffer(mesh.indices.astype("u4").tobytes())
        layout, names = _RIG_FORMAT
        self._vaos[(name, MATERIAL_RIG)] = self.ctx.vertex_array(
            self._rig, [(vbo, layout, *names)], index_buffer=ibo, index_element_size=4)
        self._rig_vbos[name] = (vbo, len(mesh.positions))
        surfaces = []
        for surface in _draw_order(mesh):
            texture = self._white
            if surface.image is not None:
                key = id(surface.image)
                if key not in self._base_textures:
                    img = np.ascontiguousarray(surface.image)
                    tex = self.ctx.texture((img.shape[1], img.shape[0]), 4, img.tobytes())
                    tex.build_mipmaps()
                    tex.repeat_x = tex.repeat_y = True
                    self._base_textures[key] = tex
                texture = self._base_textures[key]
            surfaces.append((surface, texture))
        self._surfaces[name] = surfaces
        image, gaze_rows = _gaze_texture_rows(bind_deltas)
        texture = self.ctx.texture((image.shape[1], image.shape[0]), 3, image.tobytes(), dtype="f4")
        texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._gaze_textures[name] = (texture, gaze_rows)
        palette = self.ctx.texture((4, len(skin.palette)), 4, _palette_bytes(skin.palette), dtype="f4")
        palette.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._palettes[name] = (palette, _palette_bytes(skin.palette))

    def _new_framebuffer(self, samples: int, color: moderngl.Renderbuffer | None = None) -> moderngl.Framebuffer:
        """A colour and depth framebuffer of the frame's size: a new colour buffer, or `color`
        shared (another depth layer of the same picture)."""
        size = (self.width, self.height)
        return self.ctx.framebuffer(color_attachments=[color or self.ctx.renderbuffer(size, samples=samples)],
                                    depth_attachment=self.ctx.depth_renderbuffer(size, samples=samples))

    def _layer(self, k: int) -> moderngl.Framebuffer:
        """The frame's depth layer k (made on first use)."""
        while len(self._layers) <= k:
            color = cast(moderngl.Renderbuffer, self._layers[0].color_attachments[0])
            self._layers.append(self._new_framebuffer(self._samples, color))
        return self._layers[k]

    @_own_context
    def render(self, items: Iterable[DrawItem], proj: np.ndarray, view: np.ndarray, eye_room: np.ndarray,
               viewport: tuple[int, int, int, int] | None = None,
               color_mask: tuple[bool, bool, bool] = (True, True, True), *, clear: bool = True,
               fbo: moderngl.Framebuffer | None = None, levels: bool = True) -> None:
        """Draw one view into its viewport of the frame (colour channels limited by `color_mask`,
        for anaglyph); unless `clear` is False the viewport's colour (masked) and depth are
        cleared first. With `levels` the default avatar's heads are drawn at the level of detail
        for their size in this view (scene.at_level)."""
        fbo = fbo or self._msaa or self._target
        if levels:
            items = self._at_level(items, [(proj, view, (viewport or (0, 0, self.width, self.height))[3])])
        # set before use(): moderngl applies a framebuffer's colour mask when it is bound (and
        # when it clears), not when the mask is set on the bound one
        fbo.color_mask = (*color_mask, True)
        fbo.use()
        self.ctx.viewport = viewport or (0, 0, self.width, self.height)
        if clear:
            fbo.clear(0.1, 0.1, 0.12, 1.0, depth=1.0, viewport=self.ctx.viewport)
        self.ctx.enable(moderngl.DEPTH_TEST)
        eye = tuple(np.asarray(eye_room, np.float64))
        light = tuple(np.asarray(eye_room, np.float64) + np.array([0.35, 0.9, 0.0]))
        for prog in (self._lit, self._eye, self._rig):
            if prog is not None:
                _uniform(prog, "u_eye").value = eye
                _uniform(prog, "u_light").value = light
        vp = proj @ view
        if fbo in self._layers:
            self._prepared = None  # drawn on: the frame no longer holds a clean background
        for item in items:
            # Avatars are closed, outward-wound meshes: culling their back faces halves the
            # pixels the software rasteriser shades. The room is seen from inside: no culling.
            if item.static:
                self.ctx.disable(moderngl.CULL_FACE)
            else:
                self.ctx.enable(moderngl.CULL_FACE)
            prog = {MATERIAL_EYE: self._eye, MATERIAL_RIG: self._rig}.get(item.material, self._lit)
            assert prog is not None
            _uniform(prog, "u_mvp").write((vp @ item.model).T.astype("f4").tobytes())
            _uniform(prog, "u_model").write(item.model.T.astype("f4").tobytes())
            if item.material != MATERIAL_EYE:
                _uniform(prog, "u_morph").value = (float(item.morph[0]), float(item.morph[1]))
            if item.material == MATERIAL_RIG:
                self._rig_uniforms(prog, item)
                self._draw_surfaces(prog, item.mesh)
                continue
            self._vaos[(item.mesh, item.material)].render(moderngl.TRIANGLES)
        fbo.color_mask = (True, True, True, True)

    def _at_level(self, items: Iterable[DrawItem],
                  views: Sequence[tuple[np.ndarray, np.ndarray, int]]) -> list[DrawItem]:
        """The items with the default heads at the level for the tallest they appear in `views`
        ((proj, view, viewport height) each): one level per head for all the frame's views, so
        a stereo pair's eyes never see two different meshes."""
        items = list(items)
        pixels = [max(scene.head_pixels(i.model, p, v, h) for p, v, h in views) if i.mesh == "head" else 0.0
                  for i in items]
        return scene.at_level(items, pixels, self._lit_meshes)

    def _rig_uniforms(self, prog: moderngl.Program, item: DrawItem) -> None:
        """The pose's uniforms and textures: lid and gaze weights, the posed palette."""
        palette, rest = self._palettes[item.mesh]
        palette.write(rest if item.joints is None else _palette_bytes(item.joints))
        palette.use(2)
        _uniform(prog, "u_palette").value = 2
        _uniform(prog, "u_morph").value = (float(item.morph[0]), float(item.morph[1]))
        texture, rows = self._gaze_textures[item.mesh]
        gaze = np.zeros(GAZE_SLOTS, "f4")
        gaze[:len(item.morph) - 2] = item.morph[2:2 + GAZE_SLOTS]
        if "u_gaze" in prog:
            _uniform(prog, "u_gaze").write(gaze.tobytes())
            _uniform(prog, "u_gaze_rows").value = rows
            texture.use(0)
            _uniform(prog, "u_gaze_deltas").value = 0

    @_own_context
    def posed_vertices(self, item: DrawItem) -> np.ndarray:
        """A brought avatar's vertices as the GPU poses them for `item` (morphs, then skinning),
        in its head frame, (n, 3): the rig shader's own functions, captured instead of drawn."""
        if self._capture is None:
            self._capture = self.ctx.program(vertex_shader=RIG_CAPTURE_SHADER,
                                             fragment_shader=RIG_CAPTURE_FRAGMENT_SHADER)
        vbo, count = self._rig_vbos[item.mesh]
        layout, names = _RIG_FORMAT
        keep = [n for n in names if n in self._capture]
        parts = layout.split()
        fmt = " ".join(p if n in keep else f"{int(p[0]) * 4}x" for p, n in zip(parts, names, strict=True))
        vao = self.ctx.vertex_array(self._capture, [(vbo, fmt, *keep)])
        width = MORPH_TEXTURE_WIDTH
        height = -(-count // width)
        target = self.ctx.texture((width, height), 4, dtype="f4")
        out = self.ctx.framebuffer(color_attachments=[target])
        try:
            out.use()
            self.ctx.viewport = (0, 0, width, height)
            out.clear(0.0, 0.0, 0.0, 0.0)
            self.ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
            self._rig_uniforms(self._capture, item)
            _uniform(self._capture, "u_target").value = (width, height)
            vao.render(moderngl.POINTS, vertices=count)
            data = np.frombuffer(out.read(components=4, dtype="f4"), "f4").reshape(-1, 4)
            return data[:count, :3].astype(np.float64)
        finally:
            vao.release()
            out.release()
            target.release()

    def _draw_surfaces(self, prog: moderngl.Program, mesh: str) -> None:
        vao = self._vaos[(mesh, MATERIAL_RIG)]
        for surface, texture in self._surfaces[mesh]:
            if surface.double_sided:
                self.ctx.disable(moderngl.CULL_FACE)
            else:
                self.ctx.enable(moderngl.CULL_FACE)
            blend = surface.alpha_mode == "BLEND"
            if blend:
                self.ctx.enable(moderngl.BLEND)
                self.ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
                self.ctx.fbo.depth_mask = False  # blended surfaces do not hide what lies behind them
            texture.use(1)
            _uniform(prog, "u_base").value = 1
            _uniform(prog, "u_alpha").value = surface.alpha
            _uniform(prog, "u_alpha_mode").value = _ALPHA_MODES[surface.alpha_mode]
            _uniform(prog, "u_cutoff").value = surface.alpha_cutoff
            _uniform(prog, "u_shading").value = _SHADINGS[surface.shading]
            _uniform(prog, "u_shade_color").value = tuple(surface.shade_color)
            _uniform(prog, "u_shade_shift").value = surface.shade_shift
            _uniform(prog, "u_toony").value = surface.toony
            vao.render(moderngl.TRIANGLES, vertices=surface.count * 3, first=surface.first * 3)
            if blend:
                self.ctx.disable(moderngl.BLEND)
                self.ctx.fbo.depth_mask = True

    @_own_context
    def render_views(self, items: Sequence[DrawItem], views: Sequence[View]) -> None:
        """One output frame: each view (mono, or the eyes of a stereo mode) into its viewport.

        Static items (the room) are drawn once per viewpoint into a background (colour, and
        depth per layer) and then copied into each frame; only the avatars are drawn every
        frame. The last two viewpoints' backgrounds are kept, so frame-sequential stereo's
        alternating eyes both stay cached. Views that share pixels (anaglyph) draw on their own
        depth layers over one colour buffer, each limited to its colour channels: the room of
        both eyes is cached too. A viewpoint none of the last three frames had (head tracking
        moves it every frame) is drawn whole, straight into the frame: a background is made only
        once a viewpoint repeats."""
        layers = _depth_layers(views)
        items = self._at_level(items, [(v.proj, v.view, v.viewport[3]) for v in views])
        static = [i for i in items if i.static]
        if not static:
            for v, k in zip(views, layers, strict=True):
                self.render(items, v.proj, v.view, v.eye_room, v.viewport, v.color_mask, fbo=self._layer(k),
                            levels=False)
            return
        key = (tuple((v.proj.tobytes(), v.view.tobytes(), v.viewport, v.color_mask) for v in views),
               tuple((i.mesh, i.model.tobytes()) for i in static))
        if key not in self._recent and all(bg.key != key for bg in self._backgrounds):
            # a viewpoint none of the last frames had (a tracked head moves every frame): a
            # background would be drawn, copied in and copied again by `prepare` for a viewpoint
            # that does not come back; drawing the room straight into the frame saves those two
            # full-frame copies (4x MSAA colour and depth). A viewpoint that repeats gets one.
            self._recent = [*self._recent[-2:], key]
            for v, k in zip(views, layers, strict=True):  # levels picked above, for all the views
                self.render(items, v.proj, v.view, v.eye_room, v.viewport, v.color_mask, fbo=self._layer(k),
                            levels=False)
            return
        background = self._background_for(key, static, views, layers)
        if self._prepared != key:
            self._copy_background(background)
        self._recent = [*self._recent[-2:], key]
        # grouped by program: fewer shader switches for the software rasteriser
        dynamic = sorted((i for i in items if not i.static), key=lambda i: i.material)
        for v, k in zip(views, layers, strict=True):
            self.render(dynamic, v.proj, v.view, v.eye_room, v.viewport, v.color_mask, clear=False, fbo=self._layer(k),
                        levels=False)

    def _background_for(self, key: object, static: Sequence[DrawItem], views: Sequence[View],
                        layers: Sequence[int]) -> _Background:
        """The cached background of `key`, now the most recently used; on a miss the room is
        drawn into a new one, or, with two kept, over the least recently used one."""
        for i, bg in enumerate(self._backgrounds):
            if bg.key == key:
                self._backgrounds.append(self._backgrounds.pop(i))
                return bg
        count = max(layers) + 1
        oldest = self._backgrounds.pop(0) if len(self._backgrounds) >= 2 else None
        if oldest is not None and len(oldest.layers) == count:
            bg = oldest
        else:
            if oldest is not None:
                oldest.release()  # another mode's layers (mono after anaglyph)
            bg = _Background(self._new_layers(count))
        for v, k in zip(views, layers, strict=True):
            self.render(static, v.proj, v.view, v.eye_room, v.viewport, v.color_mask, fbo=bg.layers[k], levels=False)
        bg.key = key
        self._backgrounds.append(bg)
        return bg

    def _new_layers(self, count: int) -> list[moderngl.Framebuffer]:
        """`count` framebuffers over one new colour buffer, each with its own depth."""
        first = self._new_framebuffer(self._samples)
        color = cast(moderngl.Renderbuffer, first.color_attachments[0])
        return [first] + [self._new_framebuffer(self._samples, color) for _ in range(1, count)]

    def _copy_background(self, background: _Background) -> None:
        """Copy a background's colour and every layer's depth into the frame. (moderngl copies a
        framebuffer's colour with its depth, so a layer past the first brings the shared colour
        along again: a second copy of the same pixels.)"""
        for k in reversed(range(len(background.layers))):
            self.ctx.copy_framebuffer(self._layer(k), background.layers[k])
        self._prepared = background.key
        self.room_copies += 1

    @_own_context
    def draw_overlay(self, rgba: np.ndarray, x: int, y: int, version: int, layer: str = "status") -> None:
        """Blend a straight-alpha RGBA image (top row first) over the frame just drawn, its
        top-left corner `x`, `y` pixels from the frame's; each `layer` keeps its own texture,
        uploaded again only when its `version` changes."""
        if layer not in self._overlays:
            self._overlays[layer] = _OverlayPass(self.ctx)
        self._overlays[layer].draw(self._msaa or self._target, rgba, x, y, version, self.width, self.height)

    def overlay_uploads(self, layer: str = "status") -> int:
        """How many times the layer's texture was uploaded (once per new text)."""
        return self._overlays[layer].uploads if layer in self._overlays else 0

    @_own_context
    def finish(self) -> None:
        """Wait until every drawing call so far has reached the frame (the rasteriser's threads
        are done): the moment a frame is rendered, before any read-back."""
        self.ctx.finish()

    @_own_context
    def prepare(self) -> None:
        """Copy the background into the frame now, between frames, so that the next
        `render_views` with the same viewpoint and room only draws the avatars: the copy
        (~0.7 ms at 1280×720 on llvmpipe, two full-frame buffers; anaglyph's two depth layers
        twice that) leaves the path from a message's arrival to its frame. The next frame's
        background is the last frame's, or, where the last three frames alternated between two
        (frame-sequential stereo), the other one. Call it once the current frame has been read
        or shown; without a background yet (or after the viewpoint changed) the next frame
        draws it as usual."""
        if not self._recent or self._prepared is not None:
            return
        r = self._recent
        key = r[1] if len(r) == 3 and r[0] == r[2] != r[1] else r[-1]
        for bg in self._backgrounds:
            if bg.key == key:
                self._copy_background(bg)
                return

    @_own_context
    def read(self) -> np.ndarray:
        """The finished frame, RGB, top row first (H, W, 3) uint8."""
        if self._msaa is not None:
            self.ctx.copy_framebuffer(self._target, self._msaa)
        # RGBA is the rasteriser's own layout: reading it into a kept buffer and dropping alpha
        # on the CPU is ~1 ms faster at 1280×720 than asking GL for RGB (a fresh array each call)
        self._target.read_into(self._readback, components=4, alignment=1)
        rgba = np.frombuffer(self._readback, np.uint8).reshape(self.height, self.width, 4)
        return cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB)[::-1]

    @_own_context
    def blit_to_screen(self) -> None:
        """Copy the finished frame into the window's default framebuffer."""
        if self._msaa is not None:
            self.ctx.copy_framebuffer(self._target, self._msaa)
        self.ctx.copy_framebuffer(self.ctx.screen, self._target)

    @_own_context
    def release(self) -> None:
        self.ctx.release()


class _OverlayPass:
    """The overlay's program, quad and texture (kept between frames)."""

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self.prog = ctx.program(vertex_shader=OVERLAY_VERTEX_SHADER, fragment_shader=OVERLAY_FRAGMENT_SHADER)
        corners = np.array([0, 0, 1, 0, 0, 1, 1, 1], "f4")
        self.vao = ctx.vertex_array(self.prog, [(ctx.buffer(corners.tobytes()), "2f", "in_corner")])
        self.texture: moderngl.Texture | None = None
        self.version: int | None = None
        self.uploads = 0

    def draw(self, fbo: moderngl.Framebuffer, rgba: np.ndarray, x: int, y: int, version: int,
             width: int, height: int) -> None:
        h, w = rgba.shape[:2]
        if version != self.version or self.texture is None:
            if self.texture is None or self.texture.size != (w, h):
                if self.texture is not None:
                    self.texture.release()
                self.texture = self.ctx.texture((w, h), 4)
                self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)  # pixel for pixel
            # uv (0,0) is the panel's top-left: its first row is the texture's first row
            self.texture.write(np.ascontiguousarray(rgba).tobytes())
            self.version = version
            self.uploads += 1
        fbo.use()
        self.ctx.viewport = (0, 0, width, height)
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        self.ctx.enable(moderngl.BLEND)
        self.ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        x0, x1 = 2 * x / width - 1, 2 * (x + w) / width - 1
        y0, y1 = 1 - 2 * y / height, 1 - 2 * (y + h) / height  # rows count down from the top
        _uniform(self.prog, "u_rect").value = (x0, y0, x1, y1)
        self.texture.use(0)
        _uniform(self.prog, "u_panel").value = 0
        self.vao.render(moderngl.TRIANGLE_STRIP)
        self.ctx.disable(moderngl.BLEND)
