"""Linear blend skinning on the GPU (EGL): the rig shader's own functions, captured by transform
feedback, pose every vertex as the numpy reference does — four influences, any posed joint —
and on the real files (tests/assets/avatars/derived) the bone-driven eyes look through the
fixation within 1°, a rotated head joint carries its face and eyes, the rest stays."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gazelink.models.geometry import Mesh
from gazelink.models.gltf import load_avatar
from gazelink.models.gltf_document import GltfDocument
from gazelink.models.skeleton import Skin
from gazelink.receiver import animation, scene
from gazelink.receiver.render import Renderer
from gazelink.receiver.scene import MATERIAL_RIG, DrawItem

DERIVED = Path(__file__).parents[1] / "assets" / "avatars" / "derived"
BONE_FILES = ["vrm0_suzanne_face.vrm", "vrm0_materials_face.vrm", "vrm1_robot_face.vrm"]
FIXATIONS = [(0.0, 0.0, 1.5), (0.0, 0.0, 0.6), (0.07, 0.04, 1.0), (-0.07, -0.05, 0.9), (0.02, 0.09, 1.2)]


def rotation(yaw_deg, pitch_deg=0.0):
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    return ry @ rx


def about(r, centre):
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = centre - r @ centre
    return m


def gpu(mesh, item):
    renderer = Renderer(64, 64, {item.mesh: mesh})
    try:
        return renderer.posed_vertices(item)
    finally:
        renderer.release()


def test_four_influences_and_morphs_on_the_gpu_match_numpy():
    """A mesh skinned to four joints a vertex, whose joints disagree at rest (bound in another
    pose), with lid morphs: the GPU's posed vertices are numpy's."""
    rng = np.random.default_rng(7)
    n = 3000
    palette = np.stack([about(rotation(*rng.uniform(-40, 40, 2)), rng.normal(size=3) * 0.1)
                        for _ in range(9)])
    joints = rng.integers(0, 9, (n, 4)).astype(np.int32)
    w = rng.random((n, 4)).astype(np.float32)
    skin = Skin(joints, w / w.sum(axis=1, keepdims=True), palette)
    deltas = rng.normal(size=(2, n, 3)) * 0.01
    mesh = Mesh.build(rng.normal(size=(n, 3)) * 0.1, rng.normal(size=(n, 3)), (1, 1, 1),
                      np.arange(n - n % 3).reshape(-1, 3), deltas, deltas, skin=skin)
    posed = np.stack([about(rotation(*rng.uniform(-60, 60, 2)), rng.normal(size=3) * 0.1) for _ in range(9)])
    for joints_now, morph in ((None, (1.0, 1.0)), (posed, (0.3, 0.8))):
        item = DrawItem("m", np.eye(4), morph=morph, material=MATERIAL_RIG, joints=joints_now)
        assert np.abs(gpu(mesh, item) - scene.posed_positions(mesh, item)).max() < 2e-6
    at_rest = DrawItem("m", np.eye(4), morph=(0.0, 0.0), material=MATERIAL_RIG)
    assert np.abs(gpu(mesh, at_rest) - mesh.positions).max() < 2e-6  # bind space round trips


@pytest.fixture(scope="module", params=BONE_FILES)
def bone_avatar(request):
    return request.param, load_avatar(DERIVED / request.param)


def state_looking_at(fixation):
    return replace(animation.initial_state(np.zeros(3), np.eye(3)), fixation=np.asarray(fixation, float))


def best_rotation(rest, posed):
    u, _, vt = np.linalg.svd(rest.T @ posed)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def angle_deg(a, b):
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def head_node(path):
    doc = GltfDocument(path).doc
    ext = doc["extensions"]
    if "VRMC_vrm" in ext:
        return ext["VRMC_vrm"]["humanoid"]["humanBones"]["head"]["node"]
    return next(b["node"] for b in ext["VRM"]["humanoid"]["humanBones"] if b["bone"] == "head")


def test_bone_eyes_on_the_gpu_look_through_the_fixation(bone_avatar):
    name, model = bone_avatar
    renderer = Renderer(64, 64, scene.scene_meshes_avatar(model))
    try:
        rest = renderer.posed_vertices(DrawItem("head", np.eye(4), morph=(1.0, 1.0), material=MATERIAL_RIG))
        for fixation in FIXATIONS:
            item = scene.avatar_items(state_looking_at(fixation), model, 0)[0]
            posed = renderer.posed_vertices(item)
            assert np.abs(posed - scene.posed_positions(model.head, item)).max() < 1e-5, name
            for side in (0, 1):
                sel = model.head.eye_weights[:, side] > 0.99
                c = model.eye_centres[side]
                line = best_rotation(rest[sel] - c, posed[sel] - c) @ np.array([0.0, 0.0, 1.0])
                err = angle_deg(line, np.asarray(fixation) - c)
                assert err < 1.0, (name, fixation, side, err)
    finally:
        renderer.release()


def test_a_rotated_head_joint_carries_the_face_and_the_eyes_turn_on_top(bone_avatar):
    """The head bone turned 20° to one side and 10° down (a pose of the file's own joint, in
    its local frame): what it weighs turns with it about its origin, what lies above it in the
    tree stays, and the eye bones, posed below it, still aim — through the turned head."""
    name, model = bone_avatar
    sk = model.skeleton
    head = head_node(DERIVED / name)
    turn = about(rotation(20.0, 10.0), sk.rest_world[head][:3, 3])
    fixation = np.array([0.05, 0.02, 1.0])
    state = state_looking_at(fixation)
    pose = {head: sk.local_delta(head, turn), **scene.eye_pose(state, model)}
    item = DrawItem("head", np.eye(4), morph=(1.0, 1.0), material=MATERIAL_RIG, joints=sk.posed_palette(pose))
    rest_item = DrawItem("head", np.eye(4), morph=(1.0, 1.0), material=MATERIAL_RIG)
    renderer = Renderer(64, 64, scene.scene_meshes_avatar(model))
    try:
        posed, rest = renderer.posed_vertices(item), renderer.posed_vertices(rest_item)
    finally:
        renderer.release()
    assert np.abs(posed - scene.posed_positions(model.head, item)).max() < 1e-5
    below = np.isin(sk.palette_nodes, sorted(GltfDocument(DERIVED / name).descendants(head)))
    weighs = (model.head.skin.weights * below[model.head.skin.joints]).sum(axis=1)
    carried = (weighs > 0.999) & (model.head.eye_weights.max(axis=1) < 0.01)
    assert carried.sum() > 100, name
    h = np.hstack([rest[carried], np.ones((carried.sum(), 1))])
    assert np.abs(posed[carried] - (h @ turn.T)[:, :3]).max() < 1e-5
    still = weighs < 0.001
    assert np.abs(posed[still] - rest[still]).max() < 1e-6 if still.any() else True
    for side in (0, 1):
        sel = model.head.eye_weights[:, side] > 0.99
        c = model.eye_centres[side]
        moved_c = turn[:3, :3] @ c + turn[:3, 3]
        line = best_rotation(rest[sel] - c, posed[sel] - moved_c) @ np.array([0.0, 0.0, 1.0])
        aimed = scene.eye_lines_head(state, model)[side]  # in the head's own frame
        assert angle_deg(line, turn[:3, :3] @ aimed) < 0.5, (name, side)
