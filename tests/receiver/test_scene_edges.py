"""The scene at its edges: what each frame draws (items, materials, morphs, joints) for the default
avatar and for brought ones whose eyes turn by bones or by expressions, each eye's turn limits
on its own side, which point a gaze resolves to, and the CPU's posing of a mesh (each one a
mutant the geometry tests did not notice, bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from gazelink.models.avatar import build_default_avatar
from gazelink.models.geometry import Mesh
from gazelink.models.gltf import load_avatar
from gazelink.models.room import build_room
from gazelink.models.vrm import GAZE_SLOTS, LookAt, RangeMap, gaze_slot
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, TrackingState
from gazelink.receiver import animation, scene

MODEL = build_default_avatar()
HEAD = np.array([0.1, 1.2, -0.35])
# distinct limits per side and direction, so a swapped side or map shows
BONE = LookAt("bone", horizontal_inner=RangeMap(90.0, 8.0), horizontal_outer=RangeMap(90.0, 12.0),
              vertical_down=RangeMap(90.0, 10.0), vertical_up=RangeMap(90.0, 6.0))
ARKIT = LookAt("expression", horizontal_inner=RangeMap(30.0, 1.0), horizontal_outer=RangeMap(20.0, 1.0),
               vertical_down=RangeMap(25.0, 1.0), vertical_up=RangeMap(40.0, 1.0), per_eye=True)
VRM = dataclasses.replace(ARKIT, per_eye=False)


def turned(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def looking(fixation, yaw_deg: float = 0.0, **changes) -> animation.AvatarState:
    """An avatar at HEAD (turned by yaw_deg), its eyes on `fixation` (room) now."""
    s = animation.initial_state(HEAD, turned(yaw_deg))
    return dataclasses.replace(s, fixation=np.asarray(fixation, np.float64), **changes)


def with_look(look: LookAt | None) -> object:
    return dataclasses.replace(MODEL, look_at=look)


def yaw_pitch(d: np.ndarray) -> tuple[float, float]:
    return math.degrees(math.atan2(d[0], d[2])), math.degrees(math.asin(d[1] / np.linalg.norm(d)))


def test_materials_and_a_draw_items_defaults():
    assert (scene.MATERIAL_LIT, scene.MATERIAL_EYE, scene.MATERIAL_RIG) == (0, 1, 2)  # the shader's numbers
    item = scene.DrawItem("head", np.eye(4))
    assert (item.morph, item.material, item.static, item.joints) == ((0.0, 0.0), 0, False, None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        item.static = True  # a renderer may cache what it was given
    (room,) = scene.room_items()
    assert (room.mesh, room.static, room.material, room.morph) == ("room", True, 0, (0.0, 0.0))
    assert np.array_equal(room.model, np.eye(4))


def test_the_meshes_a_frame_may_draw():
    layout = load_layout()
    meshes = scene.scene_meshes(layout, MODEL)
    assert list(meshes) == ["room", "head", "eyeball_left", "eyeball_right", *(lv.mesh for lv in scene.HEAD_LEVELS)]
    r = layout.room
    assert np.array_equal(meshes["room"].positions, build_room(r.width, r.depth, r.height, r.table_height).positions)
    assert meshes["head"] is MODEL.head and meshes["eyeball_left"] is MODEL.eyeball_left
    assert meshes["eyeball_right"] is MODEL.eyeball_right
    # a brought avatar's eyes are part of its head mesh
    assert list(scene.scene_meshes_avatar(with_look(BONE))) == ["head"]


def test_rigid_and_look_rotation():
    m = scene.rigid(turned(30.0), np.array([1.0, 2.0, 3.0]))
    assert np.allclose(m[:3, :3], turned(30.0)) and np.allclose(m[:3, 3], [1, 2, 3])
    assert np.allclose(m[3], [0, 0, 0, 1])
    fwd, up = np.array([1.0, 0.5, 2.0]), np.array([0.1, 1.0, 0.0])
    r = scene.look_rotation(fwd, up)
    assert np.allclose(r[:, 2], fwd / np.linalg.norm(fwd))
    assert np.allclose(r.T @ r, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
    assert r[:, 1] @ np.cross(up, r[:, 2]) == pytest.approx(0.0, abs=1e-12)  # y in the plane of up and z
    assert r[:, 1] @ up > 0
    assert np.allclose(r[:, 0], np.cross(up, fwd) / np.linalg.norm(np.cross(up, fwd)))
    # looking straight along `up`: x falls back to z_world × forward
    assert np.allclose(scene.look_rotation(np.array([0.0, 2.0, 0.0]), np.array([0.0, 1.0, 0.0])),
                       np.column_stack([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]))
    almost = scene.look_rotation(np.array([1e-12, 1.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    assert np.allclose(almost[:, 0], [-1.0, 0.0, 0.0])
    along_x = scene.look_rotation(np.array([3.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    assert np.allclose(along_x, np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]))


@pytest.mark.parametrize("yaw", [0.0, 35.0])
def test_eye_models_sit_at_the_eye_centres_looking_along_each_eyes_line(yaw):
    state = looking([0.6, 1.5, 0.8], yaw)
    centres = scene.eye_centres_room(state, MODEL)
    assert np.allclose(centres, HEAD + MODEL.eye_centres @ turned(yaw).T)
    dirs = animation.eye_directions(state, MODEL.eye_centres)
    for m, c, d in zip(scene.eye_models(state, MODEL), centres, dirs, strict=True):
        assert np.allclose(m[:3, 3], c) and np.allclose(m[:3, 2], d)
        assert np.allclose(m[:3, :3].T @ m[:3, :3], np.eye(3))
        assert m[:3, 1] @ turned(yaw)[:, 1] > 0.9  # the eye's up follows the head's


@pytest.mark.parametrize("side,fixation,expected", [
    # far to the avatar's left (+x): the left eye turns outward (12°), the right inward (8°)
    ("left", [5.0, 1.2, -0.3], ((12.0, 0.0), (8.0, 0.0))),
    ("right", [-5.0, 1.2, -0.3], ((-8.0, 0.0), (-12.0, 0.0))),
    ("up", [0.1, 6.0, -0.3], ((0.0, 6.0), (0.0, 6.0))),
    ("down", [0.1, -4.0, -0.3], ((0.0, -10.0), (0.0, -10.0))),
])
def test_a_bone_eye_stops_at_the_files_limit_for_its_side(side, fixation, expected):
    state = looking(fixation)
    lines = scene.eye_lines_head(state, with_look(BONE))
    for line, (yaw, pitch) in zip(lines, expected, strict=True):
        got = yaw_pitch(line)
        if side in ("up", "down"):
            assert got[1] == pytest.approx(pitch)
        else:
            assert got == pytest.approx((yaw, pitch), abs=1e-9)
        assert np.linalg.norm(line) == pytest.approx(1.0)


def test_within_its_limits_a_bone_eye_keeps_the_true_line_and_turns_about_its_centre():
    state = looking(HEAD + turned(20.0) @ [0.05, 0.05, 1.5], 20.0)  # 2° left and up of the head's ahead
    model = with_look(BONE)
    truth = [turned(20.0).T @ d for d in animation.eye_directions(state, MODEL.eye_centres)]
    lines = scene.eye_lines_head(state, model)
    assert np.allclose(lines, truth)
    assert np.allclose(scene.eye_lines_head(state, MODEL), truth)  # no bones: the line unchanged
    assert np.allclose(scene.eye_lines_head(state, with_look(ARKIT)), truth)
    for joint, line, c in zip(scene.eye_joints(state, model), lines, MODEL.eye_centres, strict=True):
        assert np.allclose(joint[:3, :3] @ [0.0, 0.0, 1.0], line)  # the rest line becomes the line of sight
        assert np.allclose((joint @ np.append(c, 1.0))[:3], c)  # the centre stays
        assert joint[:3, :3][:, 1] @ [0.0, 1.0, 0.0] > 0.9 and np.allclose(joint[3], [0, 0, 0, 1])


def expected_weights(lines, look: LookAt) -> list[float]:
    """The slots by hand: per eye (ARKit) or one mean look for both (VRM); yaw > 0 is left."""
    angles = [yaw_pitch(d) for d in lines]
    out = [0.0] * GAZE_SLOTS
    looks = list(enumerate(angles)) if look.per_eye else [(0, tuple(np.mean(angles, axis=0)))]
    for eye, (yaw, pitch) in looks:
        outer_way = "left" if eye == 0 else "right"
        horizontal = "left" if yaw > 0 else "right"
        hmap = look.horizontal_outer if (horizontal == outer_way or not look.per_eye) else look.horizontal_inner
        out[gaze_slot(eye, horizontal) - 2] = hmap.map(yaw)
        vmap = look.vertical_up if pitch > 0 else look.vertical_down
        out[gaze_slot(eye, "up" if pitch > 0 else "down") - 2] = vmap.map(pitch)
    return out


@pytest.mark.parametrize("look", [ARKIT, VRM], ids=["arkit", "vrm"])
@pytest.mark.parametrize("fixation", [[0.9, 1.45, 0.6], [-0.7, 0.9, 0.5], [0.6, 0.8, 0.7], [-0.3, 1.6, 0.4],
                                      [0.1402, 1.2087, 0.65], [0.1005, 1.195, 0.65]])  # turns under 1° too
def test_expression_gaze_weights_go_to_each_eyes_direction_slots(look, fixation):
    state = looking(fixation)
    model = with_look(look)
    lines = scene.eye_lines_head(state, model)
    weights = scene.gaze_weights(state, model)
    assert weights == pytest.approx(expected_weights(lines, look))
    assert sum(w > 0 for w in weights) == (4 if look.per_eye else 2)
    if not look.per_eye:
        assert weights[4:] == [0.0] * 4


def test_gaze_weights_of_an_eye_beyond_its_map_are_the_maps_output():
    state = looking([5.0, 6.0, -0.2])  # far up and to the left
    w = scene.gaze_weights(state, with_look(ARKIT))
    # the eyes stop at 45° left (past both horizontal maps) and 35° up (the up map reaches 1 at 40°)
    assert w[gaze_slot(0, "left") - 2] == 1.0 and w[gaze_slot(1, "left") - 2] == 1.0
    assert w[gaze_slot(0, "up") - 2] == pytest.approx(35.0 / 40.0) == w[gaze_slot(1, "up") - 2]
    assert scene.gaze_weights(state, with_look(BONE)) == [0.0] * GAZE_SLOTS
    assert scene.gaze_weights(state, MODEL) == [0.0] * GAZE_SLOTS


def blinking(state: animation.AvatarState) -> animation.AvatarState:
    return animation.on_blink(state, BlinkEvent(0, 200_000_000, Eyes.LEFT, 1), 0, 0)


def test_the_default_avatar_draws_a_head_and_two_eyeballs():
    state = blinking(looking([0.4, 1.0, 0.6], 15.0, openness=(0.8, 0.6)))
    now = 50_000_000
    items = scene.avatar_items(state, MODEL, now)
    assert [(i.mesh, i.material, i.joints) for i in items] == [
        ("head", scene.MATERIAL_LIT, None), ("eyeball_left", scene.MATERIAL_EYE, None),
        ("eyeball_right", scene.MATERIAL_EYE, None)]
    assert items[0].morph == pytest.approx(animation.lid_weights(state, now))
    assert items[0].morph[0] < items[0].morph[1]  # the left lid is blinking
    assert np.allclose(items[0].model, scene.rigid(turned(15.0), HEAD))
    for item, m in zip(items[1:], scene.eye_models(state, MODEL), strict=True):
        assert np.allclose(item.model, m) and item.morph == (0.0, 0.0)


def test_a_brought_avatar_is_one_rigged_head_turned_by_joints_or_by_expressions():
    state = blinking(looking([0.7, 1.4, 0.6], -10.0))
    now = 50_000_000
    lids = animation.lid_weights(state, now)
    (bone,) = scene.avatar_items(state, with_look(BONE), now)
    assert (bone.mesh, bone.material) == ("head", scene.MATERIAL_RIG)
    assert bone.morph == pytest.approx((*lids, *[0.0] * GAZE_SLOTS))
    # this model has no skeleton: no palette to pose (a skinned file's bone eyes turn by their
    # joints: tests/receiver/test_skinning.py), and the gaze slots stay at rest for bone eyes
    assert bone.joints is None and scene.eye_pose(state, with_look(BONE)) == {}
    (expr,) = scene.avatar_items(state, with_look(ARKIT), now)
    assert expr.material == scene.MATERIAL_RIG and expr.joints is None
    assert expr.morph == pytest.approx((*lids, *scene.gaze_weights(state, with_look(ARKIT))))
    assert np.allclose(expr.model, scene.rigid(turned(-10.0), HEAD))


def gazing(target: str, confidence: float = 0.5) -> animation.AvatarState:
    gaze = GazeState((0.3, 1.1, 0.9), 1.0, 1.0, confidence, TrackingState.FIXATION, target, 0)
    return looking([0.0, 1.2, 1.0], gaze=gaze)


def test_a_gaze_resolves_to_the_viewer_another_avatar_or_its_point():
    viewer = np.array([0.0, 1.25, 0.4])
    other = looking([0.0, 1.2, 1.0])
    other = dataclasses.replace(other, head_position=np.array([1.0, 1.1, 0.2]))
    others = {"c": other}
    assert np.array_equal(scene.resolve_goal(gazing("a"), "a", viewer, others, MODEL), viewer)
    assert np.allclose(scene.resolve_goal(gazing("c"), "a", viewer, others, MODEL),
                       scene.eye_centres_room(other, MODEL).mean(axis=0))
    assert np.allclose(scene.resolve_goal(gazing(""), "a", viewer, others, MODEL), [0.3, 1.1, 0.9])
    assert np.allclose(scene.resolve_goal(gazing("d"), "a", viewer, others, MODEL), [0.3, 1.1, 0.9])
    assert np.allclose(scene.resolve_goal(gazing("", 1e-6), "a", viewer, others, MODEL), [0.3, 1.1, 0.9])
    assert scene.resolve_goal(gazing("a", 0.0), "a", viewer, others, MODEL) is None
    assert scene.resolve_goal(looking([0, 1, 1]), "a", viewer, others, MODEL) is None


def test_a_seat_state_is_the_avatar_at_rest_in_its_seat():
    layout = load_layout()
    seat = layout.site("b").seat
    s = scene.seat_state(layout, "b")
    assert np.allclose(s.head_position, seat.eyes) and np.allclose(s.head_rotation, seat.head_rotation)
    assert s.gaze is None and s.fixation.shape == (3,)


def test_posing_applies_the_morphs_and_a_slot_beyond_the_mesh_s_does_nothing():
    """Morphs in the mesh's own frame; skinning by a palette is checked against the GPU in
    tests/receiver/test_skinning.py."""
    p = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    deltas = np.zeros((3, 3, 3))
    deltas[0, 0] = [0.0, 0.0, 1.0]
    deltas[1, 1] = [0.0, 0.0, 2.0]
    deltas[2, 2] = [4.0, 0.0, 0.0]
    plain = Mesh.build(p, np.zeros((3, 3)), (1.0, 1.0, 1.0), [[0, 1, 2]], deltas)
    morphed = p + [[0.0, 0.0, 0.5], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]
    lids = scene.DrawItem("head", np.eye(4), morph=(0.5, 0.5))  # the third slot unset: no weight
    assert np.allclose(scene.posed_positions(plain, lids), morphed)
    three = scene.DrawItem("head", np.eye(4), morph=(0.5, 0.5, 0.5, 1.0))  # a fourth slot: the mesh has three
    morphed[2] += [2.0, 0.0, 0.0]
    assert np.allclose(scene.posed_positions(plain, three), morphed)


@pytest.mark.parametrize("fixation", [[0.9, 1.2, 0.6], [-0.8, 1.25, 0.5], [0.5, 0.9, 0.6]])  # left, right, down-left
def test_an_eye_joint_turns_the_eye_without_rolling_it(fixation):
    # the eye's sideways axis stays level in the head frame and its up axis leans only as far as
    # the line of sight tilts: a turned eye's iris and lids do not rotate about the line
    state = looking(fixation)
    for joint, line in zip(scene.eye_joints(state, MODEL), scene.eye_lines_head(state, MODEL), strict=True):
        x, y = joint[:3, 0], joint[:3, 1]
        assert abs(yaw_pitch(line)[0]) > 20.0  # well turned sideways, where a roll would show
        assert x[1] == pytest.approx(0.0, abs=1e-12)
        assert y @ line == pytest.approx(0.0, abs=1e-12) and y[1] > 0.0


@pytest.fixture(scope="module")
def skinned() -> object:
    """A real file whose eyes turn by bones, with its skeleton (its eyeballs skinned to the eye bones)."""
    return load_avatar(Path(__file__).parents[1] / "assets" / "avatars" / "derived" / "vrm0_suzanne_face.vrm")


def test_a_skinned_bone_avatar_turns_its_eyeballs_by_their_bones_and_nothing_else(skinned):
    state = looking([0.7, 1.4, 0.6], -10.0)
    pose = scene.eye_pose(state, skinned)
    assert sorted(pose) == sorted(skinned.eye_joints)
    sk = skinned.skeleton
    posed = sk.posed_palette(pose)
    joints = dict(zip(skinned.eye_joints, scene.eye_joints(state, skinned), strict=True))
    for e, node in enumerate(sk.palette_nodes):
        owner = int(sk.parents[node]) if int(sk.parents[node]) in joints else int(node)
        # an eyeball turns about its centre onto its line of sight (scene.eye_joints); the face,
        # the lids and the head stay at rest
        want = joints[owner] @ sk.rest_palette[e] if owner in joints else sk.rest_palette[e]
        assert np.allclose(posed[e], want), sk.names[node]
    assert sum(not np.allclose(posed[e], sk.rest_palette[e]) for e in range(len(posed))) == 2


def test_only_a_bone_avatar_with_a_skeleton_and_both_eye_bones_poses_them(skinned):
    state = looking([0.7, 1.4, 0.6])
    for other in (dataclasses.replace(skinned, skeleton=None), dataclasses.replace(skinned, eye_joints=None),
                  dataclasses.replace(skinned, look_at=None), dataclasses.replace(skinned, look_at=ARKIT)):
        assert scene.eye_pose(state, other) == {}


def test_an_expression_map_given_in_degrees_still_weighs_at_most_one():
    # some VRM 0.x files carry a bone map's degrees (yRange 10) on a BlendShape lookAt
    degrees = dataclasses.replace(ARKIT, horizontal_outer=RangeMap(20.0, 10.0), vertical_up=RangeMap(25.0, 10.0))
    weights = scene.gaze_weights(looking([0.9, 1.45, 0.6]), with_look(degrees))  # far up and to the left
    assert max(weights) == 1.0 and min(weights) == 0.0
    assert sum(w == 1.0 for w in weights) >= 2  # the clamped slots: left, and up


def test_a_skinned_mesh_poses_at_rest_morphs_in_place_and_turns_by_its_palette(skinned):
    """The CPU's posing of a skinned head (the shader's arithmetic), on a real file."""
    mesh = skinned.head
    assert mesh.skin is not None
    assert np.allclose(scene.posed_positions(mesh, scene.DrawItem("head", np.eye(4))), mesh.positions, atol=1e-5)
    lids = scene.DrawItem("head", np.eye(4), morph=(1.0, 0.5))
    assert np.allclose(scene.posed_positions(mesh, lids), mesh.positions + mesh.deltas[0] + 0.5 * mesh.deltas[1],
                       atol=1e-5)  # a morph moves the vertices by its deltas in the head frame
    state = looking([0.7, 1.4, 0.6], -10.0)
    item = scene.DrawItem("head", np.eye(4), joints=skinned.skeleton.posed_palette(scene.eye_pose(state, skinned)))
    posed = scene.posed_positions(mesh, item)
    for side, joint in enumerate(scene.eye_joints(state, skinned)):
        ball = mesh.eye_weights[:, side] > 0.99
        assert ball.sum() > 10
        assert np.allclose(posed[ball], mesh.positions[ball] @ joint[:3, :3].T + joint[:3, 3], atol=1e-5)
    still = mesh.eye_weights.sum(axis=1) == 0
    assert still.sum() > 10 and np.allclose(posed[still], mesh.positions[still], atol=1e-5)
