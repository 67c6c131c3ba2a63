"""Golden frames (headless llvmpipe) for mono, side-by-side and anaglyph: loose over the whole
frame, tight around the remote avatar's eyes, so a 1° turn of its gaze fails the comparison.
`pytest --regen-goldens tests/receiver/test_golden_images.py` rewrites them; look at the diff
before committing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gazelink.models.avatar import build_default_avatar
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.receiver import animation, scene
from gazelink.receiver.stereo import View, views_for
from gazelink.receiver.viewpoint import Screen, project
from tests.conftest import GOLDEN
from tests.support.goldens import Box, check_image, differences, read_png

LAYOUT = load_layout()
MODEL = build_default_avatar()
W, H = 320, 180
#: the eye boxes' half sizes in pixels: the eyes are ~31 px apart here, an eyeball ~5 px across
EYE_HALF_W, EYE_HALF_H = 9, 6


@pytest.fixture(scope="module")
def renderer(make_renderer):
    return make_renderer(W, H)


def views(mode: str) -> list[View]:
    site = LAYOUT.site("a")
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    return views_for(mode, screen, site.default_viewer_eye(), W, H)


def yawed(point: np.ndarray, about: np.ndarray, deg: float) -> np.ndarray:
    """`point` turned by `deg` about the vertical axis through `about`."""
    a = math.radians(deg)
    turn = np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]])
    return about + turn @ (point - about)


def frame(renderer, mode: str, eyes_turn_deg: float = 0.0) -> tuple[np.ndarray, tuple[Box, ...]]:
    """Site a's frame of seat b's avatar looking just beside the viewer (its gaze turned a further
    `eyes_turn_deg` about its eyes), and the boxes around the avatar's eyes in each view."""
    state = scene.seat_state(LAYOUT, "b")
    eyes = scene.eye_centres_room(state, MODEL)
    goal = yawed(np.asarray(LAYOUT.site("a").seat.eyes) + np.array([0.05, 0.0, 0.0]), eyes.mean(axis=0), eyes_turn_deg)
    state = animation.on_gaze(state, GazeState(tuple(goal), 0.8, 1.0, 1.0, TrackingState.FIXATION, "", 0), 0)
    for t in range(0, 300_000_000, 20_000_000):
        state = animation.advance(state, t, goal)
    vs = views(mode)
    renderer.render_views(scene.room_items() + scene.avatar_items(state, MODEL, 300_000_000), vs)
    boxes = []
    for v in vs:
        x, y_bottom, w, h = v.viewport
        for centre in scene.eye_centres_room(state, MODEL):
            px, py = project(v.proj, v.view, centre, w, h)
            boxes.append(Box.around(x + px, (H - y_bottom - h) + py, EYE_HALF_W, EYE_HALF_H))
    return renderer.read(), tuple(boxes)


@pytest.mark.parametrize("mode", ["mono", "sbs", "anaglyph"])
def test_golden_frame(renderer, mode, regen_goldens):
    img, eyes = frame(renderer, mode)
    check_image(GOLDEN / "render" / f"{mode}.png", img, regen_goldens, eyes)


@pytest.mark.parametrize("mode", ["mono", "sbs", "anaglyph"])
@pytest.mark.parametrize("turn", [1.0, -1.0])
def test_a_one_degree_turn_of_the_eyes_fails_the_comparison(renderer, mode, turn):
    img, eyes = frame(renderer, mode, eyes_turn_deg=turn)
    golden = read_png(GOLDEN / "render" / f"{mode}.png")
    problems = differences(img, golden, eyes)
    assert problems and all("pixels in Box" in p for p in problems), problems
    # the loose whole-frame check alone would have let it pass: the eye boxes are what see it
    assert differences(img, golden) == []


def test_the_eye_boxes_hold_the_eyes(renderer):
    """Both eyes' boxes in each view lie inside the frame, and they are where the pixels change."""
    still, eyes = frame(renderer, "sbs")
    turned, _ = frame(renderer, "sbs", eyes_turn_deg=3.0)
    changed = np.abs(still.astype(int) - turned.astype(int)).max(axis=2) > 0
    assert len(eyes) == 4
    inside = np.zeros_like(changed)
    for box in eyes:
        assert 0 <= box.x0 < box.x1 <= W and 0 <= box.y0 < box.y1 <= H, box
        inside[box.slices(inside.shape)] = True
    assert changed.any() and not (changed & ~inside).any()


def test_another_mode_fails_and_the_golden_itself_passes(renderer):
    img, eyes = frame(renderer, "mono")
    other, _ = frame(renderer, "anaglyph")
    golden = read_png(GOLDEN / "render" / "mono.png")
    assert differences(img, golden, eyes) == []
    assert any("mean difference" in p for p in differences(other, golden, eyes))


def test_a_missing_golden_fails_and_is_not_written(renderer, tmp_path):
    img, eyes = frame(renderer, "mono")
    missing = tmp_path / "render" / "mono.png"
    with pytest.raises(AssertionError, match="missing golden image"):
        check_image(missing, img, False, eyes)
    assert not missing.exists()
    check_image(missing, img, True, eyes)  # only an explicit regeneration writes it
    assert differences(read_png(missing), img) == []
