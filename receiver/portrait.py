"""An avatar alone, seen from the front: the poses a user checks a brought avatar by (open,
closed, looking to its left / right, up, down, at the viewer) and a contact sheet of them."""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from gazelink.models.avatar import AvatarModel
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
