"""The shared room as this site sees it: what to draw, where. Pure numpy, no GL.

A remote avatar sits at its seat (or wherever its head pose puts it). A gaze message's
target id is resolved here: a gaze at *this* site's participant lands on the viewer's live eye
position; a gaze at another remote participant lands on that avatar's eyes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gazelink.models.avatar import AvatarModel
from gazelink.models.geometry import Mesh
from gazelink.models.room import build_room
from gazelink.protocol.layout import SessionLayout
from gazelink.receiver import animation
from gazelink.receiver.animation import AvatarState

MATERIAL_LIT = 0
MATERIAL_EYE = 1


@dataclass(frozen=True)
class DrawItem:
    mesh: str
    model: np.ndarray  # 4x4, mesh -> room
    morph: tuple[float, float] = (0.0, 0.0)  # weights of morph slots 0 and 1 (left, right lid)
    material: int = MATERIAL_LIT
    static: bool = False  # never changes while the viewpoint stays (a renderer may cache it)


def scene_meshes(layout: SessionLayout, model: AvatarModel) -> dict[str, Mesh]:
    """Every mesh a frame may draw, by the names DrawItems use."""
    room = layout.room
    return {"room": build_room(room.width, room.depth, room.height, room.table_height),
            "head": model.head, "eyeball_left": model.eyeball_left, "eyeball_right": model.eyeball_right}


def rigid(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return m


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross is general (broadcasting, axes) and costs ~10 µs a call; this runs per eye per frame
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def look_rotation(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation whose +z is `forward` and whose +y is as close to `up` as possible."""
    z = forward / np.linalg.norm(forward)
    x = _cross(up, z)
    if np.linalg.norm(x) < 1e-9:
        x = _cross(np.array([0.0, 0.0, 1.0]), z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, _cross(z, x), z])


def eye_centres_room(state: AvatarState, model: AvatarModel) -> np.ndarray:
    return state.head_position + model.eye_centres @ state.head_rotation.T


def eye_models(state: AvatarState, model: AvatarModel) -> list[np.ndarray]:
    """Model matrices of the two eyeballs: local +z (the line of sight) along each eye's direction."""
    up = state.head_rotation[:, 1]
    dirs = animation.eye_directions(state, model.eye_centres)
    return [rigid(look_rotation(d, up), c) for d, c in zip(dirs, eye_centres_room(state, model), strict=True)]


def avatar_items(state: AvatarState, model: AvatarModel, now_ns: int) -> list[DrawItem]:
    head = rigid(state.head_rotation, state.head_position)
    w_left, w_right = animation.lid_weights(state, now_ns)
    left_eye, right_eye = eye_models(state, model)
    return [
        DrawItem("head", head, morph=(w_left, w_right)),
        DrawItem("eyeball_left", left_eye, material=MATERIAL_EYE),
        DrawItem("eyeball_right", right_eye, material=MATERIAL_EYE),
    ]


def resolve_goal(state: AvatarState, local_site: str, viewer_eyes_room: np.ndarray,
                 others: dict[str, AvatarState], model: AvatarModel) -> np.ndarray | None:
    """The room point this avatar should look at, from its latest gaze message."""
    gaze = state.gaze
    if gaze is None or gaze.confidence <= 0.0:
        return None
    if gaze.target == local_site:
        return np.asarray(viewer_eyes_room, np.float64)
    if gaze.target in others:
        return eye_centres_room(others[gaze.target], model).mean(axis=0)
    return np.asarray(gaze.fixation, np.float64)


def room_items() -> list[DrawItem]:
    return [DrawItem("room", np.eye(4), static=True)]


def seat_state(layout: SessionLayout, site_id: str) -> AvatarState:
    """A remote participant's avatar at rest in its seat, before any head pose arrives."""
    seat = layout.site(site_id).seat
    return animation.initial_state(np.asarray(seat.eyes), seat.head_rotation)
