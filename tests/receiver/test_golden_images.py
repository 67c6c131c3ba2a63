"""Golden frames (headless llvmpipe) for mono, side-by-side and anaglyph, compared with a
tolerance. GAZELINK_REGEN_GOLDEN=1 rewrites them; look at the diff before committing."""

import cv2
import numpy as np
import pytest

from gazelink.models.avatar import build_default_avatar
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.receiver import animation, scene
from gazelink.receiver.stereo import views_for
from gazelink.receiver.viewpoint import Screen
from tests.conftest import GOLDEN, REGEN

LAYOUT = load_layout()
MODEL = build_default_avatar()
W, H = 320, 180


@pytest.fixture(scope="module")
def renderer(make_renderer):
    return make_renderer(W, H)


def frame(renderer, mode):
    site = LAYOUT.site("a")
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    views = views_for(mode, screen, site.default_viewer_eye(), W, H)
    goal = np.asarray(site.seat.eyes) + np.array([0.05, 0.0, 0.0])
    state = scene.seat_state(LAYOUT, "b")
    state = animation.on_gaze(state, GazeState(tuple(goal), 0.8, 1.0, 1.0, TrackingState.FIXATION, "", 0), 0)
    for t in range(0, 300_000_000, 20_000_000):
        state = animation.advance(state, t, goal)
    renderer.render_views(scene.room_items() + scene.avatar_items(state, MODEL, 300_000_000), views)
    return renderer.read()


@pytest.mark.parametrize("mode", ["mono", "sbs", "anaglyph"])
def test_golden_frame(renderer, mode):
    img = frame(renderer, mode)
    path = GOLDEN / "render" / f"{mode}.png"
    if REGEN:
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    golden = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    diff = np.abs(img.astype(int) - golden.astype(int))
    assert diff.mean() < 1.5, f"{mode}: mean difference {diff.mean():.2f}"
    assert (diff.max(axis=2) > 40).mean() < 0.005, f"{mode}: too many pixels differ"


def test_golden_comparison_would_catch_a_change(renderer):
    img = frame(renderer, "mono")
    golden = cv2.cvtColor(cv2.imread(str(GOLDEN / "render" / "mono.png")), cv2.COLOR_BGR2RGB)
    other = frame(renderer, "anaglyph")
    assert np.abs(other.astype(int) - golden.astype(int)).mean() > 1.5
    assert np.abs(img.astype(int) - golden.astype(int)).mean() < 1.5
