"""A simulated webcam: the receiver's renderer draws the local participant's avatar as the site's
camera would see it, with a known head pose, fixation and lid openness.

This is the closed loop of DESIGN.md ("How the halves test each other"): frames rendered here go
into the sender's estimator as if they came from a camera, and the truth they were rendered with
is what the estimate is compared against. It lives in `gazelink/` because it needs both halves'
conventions: the receiver's scene and renderer, the sender's camera configuration.

Frames: OpenCV BGR uint8, not mirrored (the participant's right eye on the image's left), pixel
centres at integer coordinates — the pinhole intrinsics of `sender.camera_config` hold exactly
for them (the renderer's symmetric frustum puts the optical axis at ((W−1)/2, (H−1)/2)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gazelink.models.avatar import AvatarModel
from gazelink.models.geometry import uv_sphere
from gazelink.models.room import build_room
from gazelink.protocol.layout import SessionLayout, Site
from gazelink.receiver import animation, scene
from gazelink.receiver.render import Renderer
from gazelink.sender.camera_config import CameraConfig, camera_pose_in_room

#: OpenCV camera axes (x right, y down, z forward) → OpenGL eye axes (x right, y up, z back).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Lighting:
    """How a frame is lit: the renderer's key light sits at the camera plus `light_offset` (room
    frame, metres); `gain` and `gamma` change exposure; `tint` multiplies B, G, R; `noise` is the
    standard deviation of Gaussian sensor noise in 8-bit levels (from `seed`)."""

    light_offset: tuple[float, float, float] = (0.35, 0.9, 0.0)
    gain: float = 1.0
    gamma: float = 1.0
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    noise: float = 0.0
    seed: int = 0


@dataclass(frozen=True)
class Truth:
    """What a frame was rendered with (room frame)."""

    head_position: np.ndarray  # eye midpoint
    head_rotation: np.ndarray  # head frame (x left, y up, z forward) → room
    fixation: np.ndarray       # the point both eyes look at
    openness: tuple[float, float]  # (left, right) lid morph weight before gaze-following


def head_rotation(site: Site, yaw_deg: float = 0.0, pitch_deg: float = 0.0,
                  roll_deg: float = 0.0) -> np.ndarray:
    """The seat's head rotation turned by yaw (positive: towards the person's left, about the
    head's y), then pitch (positive: chin up) and roll (about the head's z)."""
    y, p, r = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    ry = np.array([[math.cos(y), 0.0, math.sin(y)], [0.0, 1.0, 0.0], [-math.sin(y), 0.0, math.cos(y)]])
    # head x is the person's left, z forward: looking up turns z towards +y, i.e. about -x
    rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(p), math.sin(p)], [0.0, -math.sin(p), math.cos(p)]])
    rz = np.array([[math.cos(r), -math.sin(r), 0.0], [math.sin(r), math.cos(r), 0.0], [0.0, 0.0, 1.0]])
    return site.seat.head_rotation @ ry @ rx @ rz


class WebcamSimulator:
    """Renders site `site_id`'s participant through that site's configured camera."""

    def __init__(self, layout: SessionLayout, site_id: str, model: AvatarModel,
                 camera: CameraConfig, *, room: bool = True, samples: int = 4) -> None:
        self.layout = layout
        self.site = layout.site(site_id)
        self.model = model
        self.camera = camera
        meshes = scene.scene_meshes(layout, model)
        # the camera films the participant's own room: the shared table, which in the shared
        # room runs on behind each seat for the others to see, is not behind them there
        r = layout.room
        meshes["room"] = build_room(r.width, r.depth, r.height, r.table_height, shared_table=False)
        meshes["marker"] = uv_sphere(0.004, 6, 8)
        self._room = room
        self.renderer = Renderer(camera.width, camera.height, meshes, samples=samples,
                                 eye=model.eye)
        self.cam_position, self.cam_rotation = camera_pose_in_room(camera, self.site)

    def projection(self, near: float = 0.02, far: float = 30.0) -> np.ndarray:
        """The GL projection of the camera's pinhole intrinsics (principal point at the centre)."""
        c = self.camera
        fx, fy = c.focal_px()
        w, h = c.width, c.height
        left, right = -(w / 2) / fx * near, (w / 2) / fx * near
        bottom, top = -(h / 2) / fy * near, (h / 2) / fy * near
        return np.array([
            [2 * near / (right - left), 0, (right + left) / (right - left), 0],
            [0, 2 * near / (top - bottom), (top + bottom) / (top - bottom), 0],
            [0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0, 0, -1, 0],
        ])

    def view(self) -> np.ndarray:
        """Room → GL eye coordinates of the camera."""
        m = np.eye(4)
        r = _CV_TO_GL @ self.cam_rotation.T
        m[:3, :3] = r
        m[:3, 3] = -r @ self.cam_position
        return m

    def project(self, point_room: np.ndarray) -> np.ndarray:
        """Pixel (x right, y down; OpenCV's pixel-centre convention) of a room point."""
        p = self.cam_rotation.T @ (np.asarray(point_room, np.float64) - self.cam_position)
        fx, fy = self.camera.focal_px()
        cx, cy = self.camera.principal_point()
        return np.array([cx + fx * p[0] / p[2], cy + fy * p[1] / p[2]])

    def render(self, head_position: np.ndarray, head_rotation: np.ndarray, fixation: np.ndarray,
               openness: tuple[float, float] = (1.0, 1.0), lighting: Lighting = Lighting(),
               markers: tuple[np.ndarray, ...] = ()) -> tuple[np.ndarray, Truth]:
        """One BGR frame and its truth. `openness` is the lid weight per eye (left, right)."""
        state = animation.initial_state(np.asarray(head_position, np.float64),
                                        np.asarray(head_rotation, np.float64))
        fixation = np.asarray(fixation, np.float64)
        from dataclasses import replace

        state = replace(state, fixation=fixation, openness=(float(openness[0]), float(openness[1])))
        items = scene.avatar_items(state, self.model, 0)
        if self._room:
            items = scene.room_items() + items
        for m in markers:
            items.append(scene.DrawItem("marker", scene.rigid(np.eye(3), np.asarray(m, np.float64))))
        light_eye = self.cam_position + np.asarray(lighting.light_offset) - np.array([0.35, 0.9, 0.0])
        # the full head, never a coarser level: this stands in for a person in front of the
        # webcam, and the sender's measured accuracy is against that picture
        self.renderer.render(items, self.projection(), self.view(), light_eye, levels=False)
        rgb = self.renderer.read()
        bgr = np.ascontiguousarray(rgb[:, :, ::-1])
        return _expose(bgr, lighting), Truth(np.asarray(head_position, np.float64),
                                             np.asarray(head_rotation, np.float64), fixation,
                                             (float(openness[0]), float(openness[1])))

    def release(self) -> None:
        self.renderer.release()


def _expose(bgr: np.ndarray, lighting: Lighting) -> np.ndarray:
    if lighting.gain == 1.0 and lighting.gamma == 1.0 and lighting.tint == (1.0, 1.0, 1.0) \
            and lighting.noise == 0.0:
        return bgr
    x = bgr.astype(np.float32) / 255.0
    x = np.clip(x * lighting.gain * np.asarray(lighting.tint, np.float32), 0.0, 1.0) ** lighting.gamma
    x = x * 255.0
    if lighting.noise > 0:
        rng = np.random.default_rng(lighting.seed)
        x = x + rng.normal(0.0, lighting.noise, x.shape).astype(np.float32)
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)
