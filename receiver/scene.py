"""The shared room as this site sees it: what to draw, where. Pure numpy, no GL.

A remote avatar sits at its seat (or wherever its head pose puts it). A gaze message's
target id is resolved here: a gaze at *this* site's participant lands on the viewer's live eye
position; a gaze at another remote participant lands on that avatar's eyes.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass, replace

import math

import numpy as np

from gazelink.models.avatar import HEAD_HEIGHT, LOW, MID, AvatarModel, Detail, default_head
from gazelink.models.geometry import Mesh
from gazelink.models.room import build_room
from gazelink.models.skeleton import bind_space, skin_points
from gazelink.models.vrm import GAZE_SLOTS, LookAt, gaze_slot
from gazelink.protocol.layout import SessionLayout
from gazelink.receiver import animation
from gazelink.receiver.animation import AvatarState

MATERIAL_LIT = 0
MATERIAL_EYE = 1
MATERIAL_RIG = 2  # a brought avatar: lids and gaze morphs, eye joints


@dataclass(frozen=True)
class DrawItem:
    mesh: str
    model: np.ndarray  # 4x4, mesh -> room
    #: weights of the morph slots: 0 and 1 the left and right lid; then the gaze slots (rig only)
    morph: tuple[float, ...] = (0.0, 0.0)
    material: int = MATERIAL_LIT
    static: bool = False  # never changes while the viewpoint stays (a renderer may cache it)
    #: rig only: the skin palette as posed, (E, 4, 4) bind space -> head frame (None: at rest)
    joints: np.ndarray | None = None


def scene_meshes(layout: SessionLayout, model: AvatarModel) -> dict[str, Mesh]:
    """Every mesh a frame may draw, by the names DrawItems use."""
    room = layout.room
    return {"room": build_room(room.width, room.depth, room.height, room.table_height), **scene_meshes_avatar(model)}


@dataclass(frozen=True)
class Level:
    """A coarser head of the default avatar: its mesh's name, its tessellation, and the tallest
    the head may appear on screen (pixels, crown to chin) for it to be drawn."""

    mesh: str
    detail: Detail
    max_px: float


#: The default avatar's coarser heads, coarsest first; taller than the last one's `max_px`,
#: the full head ("head") is drawn. The limits: at them each level's outline stays within 0.5 px
#: of the full head's on average, its colours within a few levels and its pupils where they were
#: (the eye region is the same mesh; tests/receiver/test_levels.py renders both and compares).
HEAD_LEVELS = (Level("head@low", LOW, 320.0), Level("head@mid", MID, 480.0))


def has_levels(model: AvatarModel) -> bool:
    """Whether the avatar is the generated default one, whose head is built again coarser
    (a brought avatar's meshes are drawn as they came)."""
    return model.source == "gazelink" and model.look_at is None and model.skeleton is None


def scene_meshes_avatar(model: AvatarModel) -> dict[str, Mesh]:
    """The avatar's meshes alone (no room), by the names its DrawItems use; the default
    avatar's coarser heads too (HEAD_LEVELS)."""
    meshes = {"head": model.head}
    if model.look_at is None:
        meshes |= {"eyeball_left": model.eyeball_left, "eyeball_right": model.eyeball_right}
    if has_levels(model):
        meshes |= {level.mesh: default_head(model.eye, level.detail) for level in HEAD_LEVELS}
    return meshes


def head_pixels(model: np.ndarray, proj: np.ndarray, view: np.ndarray, viewport_height: int) -> float:
    """How tall the head whose model matrix is `model` appears (pixels, crown to chin): its
    height at the depth of the head frame's origin, by the projection's vertical scale."""
    depth = -float((view @ model[:, 3])[2])
    if depth <= 1e-6:
        return math.inf  # at or behind the eye: never coarser
    return float(proj[1, 1]) * HEAD_HEIGHT / depth * viewport_height / 2


def head_level(pixels: float, levels: Sequence[Level] = HEAD_LEVELS) -> str:
    """The coarsest head mesh good for a head `pixels` tall on screen."""
    for level in levels:
        if pixels <= level.max_px:
            return level.mesh
    return "head"


def at_level(items: Sequence[DrawItem], pixels: Sequence[float], available: Collection[str]) -> list[DrawItem]:
    """The items with each default head drawn at the level for its size (`pixels`, one per item:
    the tallest it appears in any of the frame's views); a level the renderer lacks is skipped."""
    out = []
    for item, px in zip(items, pixels, strict=True):
        mesh = head_level(px) if item.mesh == "head" and item.material == MATERIAL_LIT else item.mesh
        out.append(replace(item, mesh=mesh) if mesh != item.mesh and mesh in available else item)
    return out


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


def _yaw_pitch(d: np.ndarray) -> tuple[float, float]:
    return math.degrees(math.atan2(d[0], d[2])), math.degrees(math.atan2(d[1], math.hypot(d[0], d[2])))


def _turn(eye: int, yaw: float, pitch: float, look: LookAt) -> tuple[float, float]:
    """A bone eye's turn: the true angle, so the line of sight stays exact, but no further than
    the file's range maps let that eye turn (the furthest each map reaches, in degrees: its
    output, or a VRM 0.x curve's highest point). Yaw > 0 is toward the avatar's left: outward
    for the left eye."""
    outer, inner = look.horizontal_outer.limit, look.horizontal_inner.limit
    left_limit, right_limit = (outer, inner) if eye == 0 else (inner, outer)
    return (max(-right_limit, min(left_limit, yaw)),
            max(-look.vertical_down.limit, min(look.vertical_up.limit, pitch)))


def _direction(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    return np.array([math.cos(p) * math.sin(y), math.sin(p), math.cos(p) * math.cos(y)])


def eye_lines_head(state: AvatarState, model: AvatarModel) -> list[np.ndarray]:
    """Each eye's line of sight in the head frame, as the avatar draws it (bone limits applied)."""
    local = [state.head_rotation.T @ d for d in animation.eye_directions(state, model.eye_centres)]
    if model.look_at is None or model.look_at.kind != "bone":
        return local
    return [_direction(*_turn(i, *_yaw_pitch(d), model.look_at)) for i, d in enumerate(local)]


def eye_joints(state: AvatarState, model: AvatarModel) -> tuple[np.ndarray, np.ndarray]:
    """The eye joints in the head frame: each turns about its eye centre so that its +z, the
    rest line of sight, becomes the eye's line of sight."""
    out = []
    for d, c in zip(eye_lines_head(state, model), model.eye_centres, strict=True):
        r = look_rotation(d, np.array([0.0, 1.0, 0.0]))
        out.append(rigid(r, c - r @ c))
    return out[0], out[1]


def gaze_weights(state: AvatarState, model: AvatarModel) -> list[float]:
    """The gaze morph weights (models.vrm slot order) of an expression-lookAt avatar. VRM looks
    with both eyes at once (the mean of the two lines, horizontal by the outer map); ARKit
    turns each eye by its own four targets."""
    look = model.look_at
    weights = [0.0] * GAZE_SLOTS
    if look is None or look.kind != "expression":
        return weights
    angles = [_yaw_pitch(d) for d in eye_lines_head(state, model)]
    if not look.per_eye:
        angles = [(sum(a[0] for a in angles) / 2, sum(a[1] for a in angles) / 2)]
    for eye, (yaw, pitch) in enumerate(angles):
        left_map = look.horizontal_outer if eye == 0 or not look.per_eye else look.horizontal_inner
        right_map = look.horizontal_outer if eye == 1 or not look.per_eye else look.horizontal_inner
        base = gaze_slot(eye, "up") - gaze_slot(0, "up")
        if yaw > 0:
            weights[base + 2] = left_map.map(yaw)
        else:
            weights[base + 3] = right_map.map(-yaw)
        if pitch > 0:
            weights[base + 0] = look.vertical_up.map(pitch)
        else:
            weights[base + 1] = look.vertical_down.map(-pitch)
    # an expression's weight is 0..1 (VRM 1.0 says so; some VRM 0.x files carry a bone map's
    # degrees, e.g. yRange 10, on a BlendShape lookAt)
    return [min(1.0, max(0.0, w)) for w in weights]


def posed_palette(model: AvatarModel, pose: dict[int, np.ndarray]) -> np.ndarray | None:
    """A brought avatar's skin palette with its joints posed ({node: 4x4 local change}); None
    for an avatar without a skeleton."""
    return None if model.skeleton is None else model.skeleton.posed_palette(pose)


def eye_pose(state: AvatarState, model: AvatarModel) -> dict[int, np.ndarray]:
    """A bone-lookAt avatar's eye bones posed (local changes of their nodes) so that each
    eye's rest line of sight becomes its line of sight; empty for any other avatar."""
    if model.skeleton is None or model.eye_joints is None or model.look_at is None or model.look_at.kind != "bone":
        return {}
    return {node: model.skeleton.local_delta(node, joint)
            for node, joint in zip(model.eye_joints, eye_joints(state, model), strict=True)}


def avatar_items(state: AvatarState, model: AvatarModel, now_ns: int) -> list[DrawItem]:
    head = rigid(state.head_rotation, state.head_position)
    w_left, w_right = animation.lid_weights(state, now_ns)
    if model.look_at is not None:
        # eyes turn by their joints or by their expressions, never both (an expression avatar's
        # eye meshes may still hang under its eye bones)
        return [DrawItem("head", head, morph=(w_left, w_right, *gaze_weights(state, model)),
                         material=MATERIAL_RIG, joints=posed_palette(model, eye_pose(state, model)))]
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


def posed_positions(mesh: Mesh, item: DrawItem) -> np.ndarray:
    """The mesh's vertices as a DrawItem poses them, in the mesh's own (head) frame: lids and
    gaze morphs in bind space, then linear blend skinning by the item's palette — the vertex
    shader's arithmetic, on the CPU, for checks."""
    k = min(len(mesh.deltas), len(item.morph))
    weights = np.asarray(item.morph[:k], np.float64)
    if mesh.skin is None:
        return mesh.positions + np.tensordot(weights.astype(np.float32), mesh.deltas[:k], axes=1)
    bind = bind_space(mesh.positions, mesh.normals, mesh.deltas, mesh.normal_deltas, mesh.skin)
    p = bind.positions + np.tensordot(weights, bind.deltas[:k], axes=1)
    return skin_points(p, mesh.skin, mesh.skin.palette if item.joints is None else item.joints)
