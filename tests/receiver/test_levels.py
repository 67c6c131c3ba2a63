"""The default avatar's levels of detail: which head a frame draws (pure), that the coarser heads
keep the eye region, and that at the tallest each is drawn its picture matches the full head's
(headless llvmpipe)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gazelink.models.avatar import FULL, HEAD_HEIGHT, LOW, MID, build_default_avatar, default_head, eye_region
from gazelink.models.geometry import Mesh, merge
from gazelink.models.gltf import load_default_avatar
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.receiver import animation, scene
from gazelink.receiver.viewpoint import Screen, off_axis_projection, project

LAYOUT = load_layout()
MODEL = build_default_avatar()


def facing(position: tuple[float, float, float], yaw_deg: float = 0.0) -> animation.AvatarState:
    a = math.radians(yaw_deg)
    rot = np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]])
    return animation.initial_state(np.asarray(position, np.float64), rot, seed=0)


def perspective(fy: float, aspect: float, near: float = 0.05, far: float = 20.0) -> np.ndarray:
    depth = ((far + near) / (near - far), 2 * far * near / (near - far))
    return np.array([[fy / aspect, 0, 0, 0], [0, fy, 0, 0], [0, 0, *depth], [0, 0, -1, 0]])


def test_the_levels_grow_finer_and_the_full_head_is_the_committed_one():
    tris = [len(default_head(MODEL.eye, d).indices) for d in (LOW, MID, FULL)]
    assert tris[0] < tris[1] < tris[2]
    assert tris[0] < 0.45 * tris[2]
    # the committed avatar (what a receiver loads) is the generator's full level, lids and all,
    # so a coarser head built from its eye spec fits it
    loaded = load_default_avatar()
    again = default_head(loaded.eye, FULL)
    assert np.array_equal(again.indices, loaded.head.indices)
    assert np.allclose(again.positions, loaded.head.positions, atol=1e-6)
    assert np.allclose(again.deltas, loaded.head.deltas, atol=1e-6)


@pytest.mark.parametrize("detail", [LOW, MID])
def test_a_coarser_head_keeps_the_eye_region(detail):
    """The brows and lids, with their morphs, are in every level vertex for vertex."""
    coarse = default_head(MODEL.eye, detail)

    def rows(m: Mesh) -> set[tuple[float, ...]]:
        return {tuple(r) for r in np.hstack([m.positions, m.deltas.transpose(1, 0, 2).reshape(len(m.positions), -1)])}

    region = merge(eye_region(MODEL.eye))
    assert rows(region) <= rows(coarse) and rows(region) <= rows(MODEL.head)
    assert len(region.positions) > 400 and np.any(region.deltas[0]) and np.any(region.deltas[1])


def test_only_the_generated_default_avatar_has_levels():
    assert {level.mesh for level in scene.HEAD_LEVELS} <= set(scene.scene_meshes_avatar(MODEL))
    for brought in (replace(MODEL, source="VRM 0.x"), replace(MODEL, source="glTF")):
        assert set(scene.scene_meshes_avatar(brought)) == {"head", "eyeball_left", "eyeball_right"}


def test_head_pixels_is_the_heads_height_on_screen():
    site = LAYOUT.site("a")
    centre, rot = site.display_pose()
    eye = site.default_viewer_eye()
    proj, view = off_axis_projection(Screen(site.display.width, site.display.height, centre, rot), eye)
    w, h = 1280, 720
    state = scene.seat_state(LAYOUT, "b")
    head = scene.rigid(state.head_rotation, state.head_position)
    top = state.head_position + state.head_rotation @ np.array([0.0, HEAD_HEIGHT / 2, 0.0])
    bottom = state.head_position - state.head_rotation @ np.array([0.0, HEAD_HEIGHT / 2, 0.0])
    seen = abs(project(proj, view, top, w, h)[1] - project(proj, view, bottom, w, h)[1])
    assert scene.head_pixels(head, proj, view, h) == pytest.approx(seen, rel=0.03)
    # twice as far, half as tall; behind the eye, never coarse
    far = scene.rigid(state.head_rotation, eye_room_far(proj, view, state.head_position))
    assert scene.head_pixels(far, proj, view, h) < scene.head_pixels(head, proj, view, h)
    behind = scene.rigid(np.eye(4)[:3, :3], np.linalg.inv(view)[:3, 3] + np.linalg.inv(view)[:3, 2] * 0.5)
    assert scene.head_pixels(behind, proj, view, h) == math.inf


def eye_room_far(proj: np.ndarray, view: np.ndarray, position: np.ndarray) -> np.ndarray:
    """`position` moved to twice its distance from the viewer."""
    eye = np.linalg.inv(view)[:3, 3]
    return eye + 2 * (position - eye)


def test_the_level_follows_the_size_and_only_default_heads_change():
    low, mid = scene.HEAD_LEVELS
    assert scene.head_level(1.0) == scene.head_level(low.max_px) == low.mesh
    assert scene.head_level(low.max_px + 1) == scene.head_level(mid.max_px) == mid.mesh
    assert scene.head_level(mid.max_px + 1) == scene.head_level(math.inf) == "head"
    items = scene.avatar_items(facing((0.0, 1.2, -0.6)), MODEL, 0)
    rig = replace(items[0], material=scene.MATERIAL_RIG)
    out = scene.at_level([*items, rig], [100.0] * 4, {"head", low.mesh, mid.mesh})
    assert [i.mesh for i in out] == [low.mesh, "eyeball_left", "eyeball_right", "head"]
    assert out[0].model is items[0].model and out[0].morph == items[0].morph
    # a level the renderer lacks (a renderer made without them) is not picked
    assert scene.at_level(items, [100.0] * 3, {"head"})[0].mesh == "head"


@pytest.fixture(scope="module")
def renderer(make_renderer):
    return make_renderer(1280, 720)


def shot(renderer, state, proj, mesh: str | None) -> np.ndarray:
    """The avatar alone (no room), its head drawn as `mesh` (None: the level the renderer picks)."""
    items = scene.avatar_items(state, MODEL, 0)
    if mesh is not None:
        items = [replace(i, mesh=mesh) if i.mesh == "head" else i for i in items]
    renderer.render(items, proj, np.eye(4), np.zeros(3), levels=mesh is None)
    return renderer.read()


def pupil(img: np.ndarray, at: np.ndarray, half: int) -> np.ndarray:
    x, y = at.round().astype(int)
    patch = img[y - half:y + half + 1, x - half:x + half + 1].astype(int).sum(axis=2)
    ys, xs = np.nonzero(patch < 40)
    assert len(xs) >= 3
    return np.array([x - half + xs.mean(), y - half + ys.mean()])


@pytest.mark.parametrize("level", scene.HEAD_LEVELS, ids=lambda lv: lv.mesh)
@pytest.mark.parametrize("yaw", [0.0, 35.0])
def test_at_its_tallest_a_level_looks_like_the_full_head(renderer, level, yaw):
    """A head `max_px` tall drawn at its level and in full: the outline within 0.5 px on average,
    the colours within a few levels, and each pupil's centroid (where its gaze is read) within
    0.25 px."""
    w, h = 1280, 720
    fy = 1 / math.tan(math.radians(25))
    proj = perspective(fy, w / h)
    distance = fy * HEAD_HEIGHT / level.max_px * h / 2
    state = facing((0.0, -0.05, -distance), yaw)
    state = animation.on_gaze(state, GazeState((0.2, 0.1, 0.0), 1.0, 1.0, 1.0, TrackingState.FIXATION, "", 0), 0)
    for t in range(0, 400_000_000, 20_000_000):
        state = animation.advance(state, t, np.array([0.2, 0.1, 0.0]))
    full, coarse = shot(renderer, state, proj, "head"), shot(renderer, state, proj, level.mesh)
    assert np.array_equal(shot(renderer, state, proj, None), coarse)  # what the renderer picks at this size
    background = full[0, 0].astype(int)
    m_full = np.abs(full.astype(int) - background).max(axis=2) > 3
    m_coarse = np.abs(coarse.astype(int) - background).max(axis=2) > 3
    inner = m_full[1:-1, 1:-1]
    edge = inner & ~(m_full[:-2, 1:-1] & m_full[2:, 1:-1] & m_full[1:-1, :-2] & m_full[1:-1, 2:])
    assert (m_full ^ m_coarse).sum() / edge.sum() < 0.5
    diff = np.abs(full.astype(int) - coarse.astype(int)).max(axis=2)
    assert diff[m_full].mean() < 4.0
    half = int(level.max_px * 0.04) + 2
    for centre in scene.eye_centres_room(state, MODEL):
        at = project(proj, np.eye(4), centre, w, h)
        assert np.linalg.norm(pupil(full, at, half) - pupil(coarse, at, half)) < 0.25


@pytest.mark.parametrize("mode", ["mono", "anaglyph"])
def test_a_frame_draws_each_default_head_at_its_level(make_renderer, mode):
    """render_views (the receiver's frame) draws seat b's avatar, ~110 px tall at 640×360 here,
    as the low level: the same pixels as asking for that level, not those of the full head."""
    from gazelink.receiver.stereo import views_for

    r = make_renderer(640, 360)
    site = LAYOUT.site("a")
    centre, rot = site.display_pose()
    views = views_for(mode, Screen(site.display.width, site.display.height, centre, rot), site.default_viewer_eye(),
                      640, 360)
    items = scene.room_items() + scene.avatar_items(scene.seat_state(LAYOUT, "b"), MODEL, 0)
    assert all(scene.head_pixels(items[1].model, v.proj, v.view, v.viewport[3]) <= scene.HEAD_LEVELS[0].max_px
               for v in views)

    def frame(mesh: str) -> np.ndarray:
        r.render_views([replace(i, mesh=mesh) if i.mesh == "head" else i for i in items], views)
        return r.read()

    picked, low = frame("head"), frame(scene.HEAD_LEVELS[0].mesh)
    assert np.array_equal(picked, low)

    def drawn(mesh: str) -> np.ndarray:  # view by view, levels off: the same way for both meshes
        for v in views:
            r.render([replace(i, mesh=mesh) if i.mesh == "head" else i for i in items], v.proj, v.view, v.eye_room,
                     v.viewport, v.color_mask, clear=v is views[0], levels=False)
        return r.read()

    assert not np.array_equal(drawn("head"), drawn(scene.HEAD_LEVELS[0].mesh))  # the level is another picture
