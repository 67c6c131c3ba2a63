"""An avatar alone, seen from the front: the poses a user checks a brought avatar by (open,
closed, looking to its left / right, up, down, at the viewer) and a contact sheet of them."""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from gazelink.models.avatar import AvatarModel
from gazelink.models.vrm import LID_SLOTS
from gazelink.receiver import animation, scene
from gazelink.receiver.animation import AvatarState
from gazelink.receiver.render import Renderer
from gazelink.receiver.viewpoint import camera_view, project

#: The camera in the head frame: in front of the face, looking back at it.
CAMERA = np.array([0.0, 0.0, 0.45])
TILE = (320, 320)
HFOV_DEG = 30.0


@dataclass(frozen=True)
class Pose:
    name: str
    fixation: np.ndarray  # head frame (the head sits at the origin, facing +z)
    openness: float = 1.0


def _ahead(yaw_deg: float, pitch_deg: float, distance: float = 1.5) -> np.ndarray:
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    return distance * np.array([np.cos(p) * np.sin(y), np.sin(p), np.cos(p) * np.cos(y)])


POSES = (
    Pose("open", _ahead(0, 0)),
    Pose("closed", _ahead(0, 0), openness=0.0),
    Pose("its left", _ahead(20, 0)),
    Pose("its right", _ahead(-20, 0)),
    Pose("up", _ahead(0, 15)),
    Pose("down", _ahead(0, -15)),
    Pose("at the viewer", CAMERA),
)


def pose_state(pose: Pose) -> AvatarState:
    state = animation.initial_state(np.zeros(3), np.eye(3))
    return replace(state, fixation=np.asarray(pose.fixation, np.float64), openness=(pose.openness, pose.openness))


class Portrait:
    """Renders one avatar in front of a plain background (no room)."""

    def __init__(self, model: AvatarModel, size: tuple[int, int] = TILE, samples: int = 4) -> None:
        self.model, self.size = model, size
        self.renderer = Renderer(size[0], size[1], scene.scene_meshes_avatar(model), samples=samples, eye=model.eye)
        self.proj, self.view = camera_view(CAMERA, np.eye(3), HFOV_DEG, *size)

    def items(self, pose: Pose) -> list[scene.DrawItem]:
        return scene.avatar_items(pose_state(pose), self.model, 0)

    def render(self, pose: Pose) -> np.ndarray:
        self.renderer.render(self.items(pose), self.proj, self.view, CAMERA)
        return self.renderer.read()

    def eye_pixels(self) -> list[tuple[int, int]]:
        """Where each eye centre lands in a tile (x, y)."""
        return [tuple(project(self.proj, self.view, c, *self.size).round().astype(int)) for c in self.model.eye_centres]

    def release(self) -> None:
        self.renderer.release()


def contact_sheet(portrait: Portrait, caption: str = "") -> np.ndarray:
    """The poses side by side, four to a row, each labelled; RGB."""
    tiles = []
    for pose in POSES:
        tile = portrait.render(pose).copy()
        cv2.putText(tile, pose.name, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    blank = np.full_like(tiles[0], 24)
    for k, line in enumerate(caption.splitlines()[:12]):
        cv2.putText(blank, line[:44], (8, 22 + 20 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (230, 230, 230), 1, cv2.LINE_AA)
    tiles.append(blank)
    rows = [np.hstack(tiles[i:i + 4]) for i in range(0, len(tiles), 4)]
    return np.vstack(rows)


def _eye_vertices(model: AvatarModel, side: int) -> np.ndarray:
    """Which head vertices make one eye: those its joint moves (bone lookAt), or those its gaze
    morphs move (expression lookAt, split by the side of the face)."""
    head = model.head
    if model.look_at is not None and model.look_at.kind == "bone":
        assert head.eye_weights is not None
        return head.eye_weights[:, side] > 0.99
    moved = np.abs(head.deltas[LID_SLOTS:]).max(axis=(0, 2)) > 0 if len(head.deltas) > LID_SLOTS else \
        np.zeros(len(head.positions), bool)
    return moved & ((head.positions[:, 0] > 0) if side == 0 else (head.positions[:, 0] < 0))


def _rotation(rest: np.ndarray, posed: np.ndarray) -> np.ndarray:
    """The rotation that best takes rest points onto posed ones (both about the eye centre)."""
    u, _, vt = np.linalg.svd(rest.T @ posed)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def sight_errors_deg(model: AvatarModel, pose: Pose) -> tuple[float, float]:
    """How far (degrees) each eye's line of sight, measured from the posed geometry (the eye's
    vertices as the renderer poses them, their rotation from rest applied to +z), passes from
    the pose's fixation. NaN where the eye has no geometry of its own to measure."""
    state = pose_state(pose)
    items = scene.avatar_items(state, model, 0)
    out = []
    for side in (0, 1):
        centre = model.eye_centres[side]
        if model.look_at is None:
            line = items[1 + side].model[:3, :3][:, 2]  # the eyeball's own +z
        else:
            sel = _eye_vertices(model, side)
            if sel.sum() < 3:
                out.append(float("nan"))
                continue
            posed = scene.posed_positions(model.head, items[0])[sel] - centre
            rest = scene.posed_positions(model.head, scene.DrawItem("head", np.eye(4), morph=(1.0, 1.0)))[sel] - centre
            line = _rotation(rest, posed) @ np.array([0.0, 0.0, 1.0])
        want = pose.fixation - centre
        cos = float(np.dot(line, want) / np.linalg.norm(line) / np.linalg.norm(want))
        out.append(float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))))
    return out[0], out[1]
