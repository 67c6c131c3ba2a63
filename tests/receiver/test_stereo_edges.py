"""The stereo output modes at their edges: every view of every mode (odd sizes too), the default
IPD, which eye a frame shows, the refusal's words and the disparity formula on known numbers
(each one a mutant the viewpoint tests did not notice, bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gazelink.receiver import stereo
from gazelink.receiver.stereo import DEFAULT_IPD, MODES, View, eye_to_room, screen_disparity_m, views_for
from gazelink.receiver.viewpoint import Screen, off_axis_projection

C, S = math.cos(math.radians(25.0)), math.sin(math.radians(25.0))
SCREEN = Screen(0.6, 0.34, np.array([0.1, 1.2, -0.4]), np.array([[C, 0.0, S], [0.0, 1.0, 0.0], [-S, 0.0, C]]))
EYE = np.array([0.04, -0.03, 0.65])
W, H = 1281, 721  # odd: the second half of a split gets the extra pixel
RGB = (True, True, True)


def layout(mode: str, frame_index: int = 0) -> list[tuple[tuple[int, int, int, int], tuple[bool, bool, bool], str]]:
    return [(v.viewport, v.color_mask, v.eye) for v in views_for(mode, SCREEN, EYE, W, H, frame_index)]


def test_the_modes_and_the_default_ipd():
    assert MODES == ("mono", "sbs", "tb", "anaglyph", "frame-sequential")
    assert DEFAULT_IPD == 0.063
    left, right = views_for("sbs", SCREEN, EYE, W, H)
    assert np.linalg.norm(left.eye_room - right.eye_room) == pytest.approx(0.063)


def test_every_mode_lays_out_its_views():
    assert layout("mono") == [((0, 0, W, H), RGB, "mono")]
    assert layout("sbs") == [((0, 0, 640, H), RGB, "left"), ((640, 0, 641, H), RGB, "right")]
    # y counts from the bottom: the left eye on top
    assert layout("tb") == [((0, 361, W, 360), RGB, "left"), ((0, 0, W, 361), RGB, "right")]
    assert layout("anaglyph") == [((0, 0, W, H), (True, False, False), "left"),
                                  ((0, 0, W, H), (False, True, True), "right")]
    assert [layout("frame-sequential", i) for i in (0, 1, 2, 7, -1)] == [
        [((0, 0, W, H), RGB, "left")], [((0, 0, W, H), RGB, "right")], [((0, 0, W, H), RGB, "left")],
        [((0, 0, W, H), RGB, "right")], [((0, 0, W, H), RGB, "right")]]
    assert [v.eye for v in views_for("frame-sequential", SCREEN, EYE, W, H)] == ["left"]  # the first frame


@pytest.mark.parametrize("mode", MODES)
def test_each_view_is_the_off_axis_frustum_of_its_own_eye(mode):
    ipd = 0.07
    eyes = {"mono": EYE, "left": EYE - [ipd / 2, 0.0, 0.0], "right": EYE + [ipd / 2, 0.0, 0.0]}
    for frame in (0, 1):
        for v in views_for(mode, SCREEN, EYE, W, H, frame_index=frame, ipd=ipd):
            proj, view = off_axis_projection(SCREEN, eyes[v.eye])
            assert np.allclose(v.proj, proj) and np.allclose(v.view, view)
            assert np.allclose(v.eye_room, SCREEN.centre + SCREEN.rotation @ eyes[v.eye])


def test_eye_to_room_turns_and_moves_a_display_point():
    assert np.allclose(eye_to_room(SCREEN, [1.0, 0.0, 0.0]), SCREEN.centre + [C, 0.0, -S])
    assert np.allclose(eye_to_room(SCREEN, [0, 0, 2]), SCREEN.centre + [2 * S, 0.0, 2 * C])


def test_an_unknown_mode_is_refused_with_the_modes_named():
    with pytest.raises(ValueError) as err:
        views_for("hologram", SCREEN, EYE, W, H)
    assert str(err.value) == "unknown stereo mode 'hologram' (one of mono, sbs, tb, anaglyph, frame-sequential)"


def test_disparity_is_zero_on_the_screen_uncrossed_behind_crossed_in_front():
    assert screen_disparity_m(0.06, 0.5, 0.5) == 0.0
    assert screen_disparity_m(0.06, 0.5, 1.0) == pytest.approx(0.03)
    assert screen_disparity_m(0.06, 0.5, 0.25) == pytest.approx(-0.06)
    assert screen_disparity_m(0.064, 0.6, 2.0) == pytest.approx(0.064 * 1.4 / 2.0)
    assert stereo.screen_disparity_m(0.06, 0.5, 1e9) == pytest.approx(0.06)  # at infinity: the IPD


def test_a_view_is_frozen():
    v = views_for("mono", SCREEN, EYE, W, H)[0]
    with pytest.raises(dataclasses.FrozenInstanceError):
        v.eye = "left"
