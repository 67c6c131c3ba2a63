"""Brought avatars (tests/assets/avatars/derived: real VRM files with a face added) blink per eye
and turn their eyes so that the line of sight passes through the fixation — measured from the
posed geometry (the shader's arithmetic on the CPU), rendered on EGL for the pixels."""

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from gazelink.models.gltf import load_avatar
from gazelink.models.vrm import LID_SLOTS
from gazelink.receiver import animation, scene
from gazelink.receiver.portrait import Portrait, contact_sheet


ASSETS = Path(__file__).parents[1] / "assets" / "avatars"
DERIVED = ASSETS / "derived"
ARTIFACTS = Path(__file__).parents[1] / "artifacts"
FILES = {
    "vrm0_suzanne_face.vrm": ("VRM 0.x", "bone"),
    "vrm0_materials_face.vrm": ("VRM 0.x", "bone"),
    "vrm1_robot_face.vrm": ("VRM 1.0", "bone"),
    "vrm1_example_face.gltf": ("VRM 1.0", "expression"),
    "arkit_face.glb": ("glTF", "expression"),
}
#: Real files used as they are (tests/assets/avatars): a whole face no one here made.
REAL = {"vrm0_godette.vrm": ("VRM 0.x", "expression")}
#: Fixations in the head frame (m): ahead, near (vergence), off to each side, up and down —
#: all inside the tightest file's limits (8° inward for the VRM 0.x Suzanne).
FIXATIONS = [(0.0, 0.0, 1.5), (0.0, 0.0, 0.6), (0.07, 0.04, 1.0), (-0.07, -0.05, 0.9), (0.02, 0.09, 1.2),
             (-0.03, -0.1, 1.4)]


@pytest.fixture(scope="module", params=sorted(FILES))
def avatar(request):
    return request.param, load_avatar(DERIVED / request.param)


@pytest.fixture(scope="module", params=sorted(FILES) + sorted(REAL))
def any_avatar(request):
    """The derived files and the real ones."""
    return request.param, load_avatar((ASSETS if request.param in REAL else DERIVED) / request.param)


def state_looking_at(fixation, openness=(1.0, 1.0)):
    state = animation.initial_state(np.zeros(3), np.eye(3))
    return replace(state, fixation=np.asarray(fixation, float), openness=openness)


def test_each_file_loads_as_its_format(any_avatar):
    name, model = any_avatar
    source, kind = {**FILES, **REAL}[name]
    assert (model.source, model.look_at.kind) == (source, kind)
    assert model.eye_centres[0][0] > 0 > model.eye_centres[1][0]  # left eye on the avatar's left (+x)
    assert np.allclose(model.eye_centres.mean(axis=0), 0.0, atol=1e-9)
    assert 0.05 < 2 * model.eye.half_ipd < (0.075 if name in FILES else 0.15)  # Godette: a big-eyed cartoon


def eye_vertices(model, side):
    """The vertices that make one eye: those its joint moves (bone), or its gaze morphs move."""
    head = model.head
    if model.look_at.kind == "bone":
        return head.eye_weights[:, side] > 0.99
    moved = np.abs(head.deltas[LID_SLOTS:]).max(axis=(0, 2)) > 0
    return moved & ((head.positions[:, 0] > 0) if side == 0 else (head.positions[:, 0] < 0))


def best_rotation(rest, posed):
    """The rotation taking the rest points onto the posed ones (Kabsch, about their centres' eye)."""
    u, _, vt = np.linalg.svd(rest.T @ posed)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def measured_lines(model, fixation):
    item = scene.avatar_items(state_looking_at(fixation), model, 0)[0]
    posed = scene.posed_positions(model.head, item)
    rest = scene.posed_positions(model.head, scene.DrawItem("head", np.eye(4), morph=(1.0, 1.0)))
    lines = []
    for side in (0, 1):
        sel = eye_vertices(model, side)
        c = model.eye_centres[side]
        r = best_rotation(rest[sel] - c, posed[sel] - c)
        lines.append(r @ np.array([0.0, 0.0, 1.0]))
    return lines


def angle_deg(a, b):
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def test_line_of_sight_passes_through_the_fixation(avatar):
    name, model = avatar
    for fixation in FIXATIONS:
        f = np.asarray(fixation)
        lines = measured_lines(model, f)
        if model.look_at.kind == "expression" and not model.look_at.per_eye:
            # VRM's look expressions turn both eyes together: one line, from between the eyes
            if np.linalg.norm(f) < 1.0:
                continue  # vergence is not expressible; near fixations are off by up to atan(ipd/2/d)
            assert angle_deg(lines[0], f) < 1.0, (name, fixation)
            continue
        for side in (0, 1):
            err = angle_deg(lines[side], f - model.eye_centres[side])
            assert err < 1.0, (name, fixation, side, err)


def test_bone_eyes_stop_at_the_files_limits():
    model = load_avatar(DERIVED / "vrm1_robot_face.vrm")
    limit = model.look_at.horizontal_outer.output  # 10° in this file
    far_left = np.array([1.0, 0.0, 0.8])  # ~51° to the avatar's left
    left_eye = measured_lines(model, far_left)[0]
    assert np.degrees(np.arctan2(left_eye[0], left_eye[2])) == pytest.approx(limit, abs=0.2)


def eye_patches(img, portrait, model):
    radius_px = int(model.eye.radius / 0.45 / np.tan(np.radians(15)) * img.shape[1] / 2 * 1.4)
    out = []
    for x, y in portrait.eye_pixels():
        out.append(img[y - radius_px:y + radius_px, x - radius_px:x + radius_px].astype(float))
    return out


def test_each_eye_blinks_alone_and_the_sheet_is_kept(any_avatar, regen_goldens):
    name, model = any_avatar
    portrait = Portrait(model)
    try:
        def render(openness):
            items = scene.avatar_items(state_looking_at((0, 0, 1.5), openness), model, 0)
            portrait.renderer.render(items, portrait.proj, portrait.view, np.array([0.0, 0.0, 0.45]))
            return eye_patches(portrait.renderer.read(), portrait, model)

        opened = render((1.0, 1.0))
        for side in (0, 1):
            closed = render((0.0, 1.0) if side == 0 else (1.0, 0.0))
            changed = np.abs(closed[side] - opened[side]).mean()
            other = np.abs(closed[1 - side] - opened[1 - side]).mean()
            assert changed > 5.0, (name, side, changed)  # the lid covers the eye: levels change a lot
            assert other < 0.5, (name, side, other)  # the other eye stays as it was
        path = ARTIFACTS / f"avatar_{Path(name).stem}.png"
        if regen_goldens or not path.exists():  # a picture for people to look at, not a golden
            cv2.imwrite(str(path), contact_sheet(portrait, f"{name}\n{model.source}")[:, :, ::-1])
    finally:
        portrait.release()


def test_base_colour_textures_are_drawn_from_the_file():
    """The real file's unlit, textured panel (TransparentZWrite) shows its texture's colour where
    its triangle's centroid lands; its MToon panel is drawn with a toon ramp, not flat."""
    from gazelink.receiver.render import Renderer
    from gazelink.receiver.viewpoint import camera_view, project

    model = load_avatar(DERIVED / "vrm0_materials_face.vrm")
    head = model.head
    unlit = next(s for s in head.surfaces if s.shading == "unlit" and s.image is not None)
    tri = head.indices[unlit.first]
    centre = head.positions[tri].mean(axis=0)
    uv = head.uvs[tri].mean(axis=0)
    h, w = unlit.image.shape[:2]
    texel = unlit.image[int(uv[1] % 1 * h), int(uv[0] % 1 * w)].astype(float)
    cam = np.array([0.0, -0.6, 5.0])
    renderer = Renderer(640, 480, scene.scene_meshes_avatar(model), samples=0, eye=model.eye)
    try:
        proj, view = camera_view(cam, np.eye(3), 50, 640, 480)
        renderer.render(scene.avatar_items(state_looking_at((0, 0, 1.5)), model, 0), proj, view, cam)
        img = renderer.read()
    finally:
        renderer.release()
    x, y = project(proj, view, centre, 640, 480).round().astype(int)
    alpha = texel[3] / 255 * unlit.alpha
    background = np.array([0.1, 0.1, 0.12]) * 255
    colour = np.asarray(head.colors[tri[0]]) * texel[:3]
    expected = alpha * colour + (1 - alpha) * background
    assert np.abs(img[y, x].astype(float) - expected).max() < 12, (img[y, x], expected)
    assert any(s.shading == "toon" for s in head.surfaces) and any(s.alpha_mode == "BLEND" for s in head.surfaces)


def test_a_real_face_without_eye_bones_finds_its_eyes_and_turns_them_by_its_expressions():
    """Godette (VRM 0.x, CC BY, used unchanged): no eye bones, eyes drawn on the face and turned
    by lookleft/lookright/lookup/lookdown. Each eye's centre is found where the look
    expressions move the face — the left one on the avatar's left, where blink_l closes — and
    the drawn irises move the way the fixation asks, on each side."""
    model = load_avatar(ASSETS / "vrm0_godette.vrm")
    head = model.head
    assert model.eye_joints is None and any("no eye bones" in n for n in model.notes)
    for side in (0, 1):
        travel = np.linalg.norm(head.deltas[side], axis=1)
        closes = head.positions[travel > 0.1 * travel.max()]  # the lid (a few vertices elsewhere move ~1 mm)
        assert np.linalg.norm(closes.mean(axis=0)[:2] - model.eye_centres[side][:2]) < 0.02
        assert (np.sign(closes[:, 0]) == (1 if side == 0 else -1)).all()  # blink_l: the avatar's left (+x)
    portrait = Portrait(model, samples=0)
    try:
        def iris_x_y(fixation):
            items = scene.avatar_items(state_looking_at(fixation), model, 0)
            portrait.renderer.render(items, portrait.proj, portrait.view, np.array([0.0, 0.0, 0.45]))
            img = portrait.renderer.read().astype(float)
            out = []
            for x, y in portrait.eye_pixels():
                patch = img[y - 45:y + 45, x - 45:x + 45]
                # Godette's irises are teal and green: more green than red, unlike skin or lashes
                ys, xs = np.nonzero(patch[:, :, 1] - patch[:, :, 0] > 60)
                out.append((xs.mean(), ys.mean()))
            return np.array(out)

        ahead = iris_x_y((0.0, 0.0, 1.5))
        # the avatar's left is the viewer's right: x grows in the image; up is y falling
        for fixation, axis, sign in (((0.6, 0.0, 1.4), 0, 1), ((-0.6, 0.0, 1.4), 0, -1),
                                     ((0.0, 0.5, 1.4), 1, -1), ((0.0, -0.5, 1.4), 1, 1)):
            moved = iris_x_y(fixation) - ahead
            assert (sign * moved[:, axis] > 1.0).all(), (fixation, moved)
    finally:
        portrait.release()
