"""The study's geometry: targets on the viewer's face plane, vergence onto them at both distances and
with the 35° head turn, the eyes in the screen plane, life size, blinks."""

import math

import cv2
import numpy as np
import pytest

from gazelink.study.design import CONDITIONS, condition_named
from gazelink.study.scene import (REST_ABOVE_M, StudyDisplay, Stimulus, blink_schedule, camera_matrix,
                                  display_to_camera, face_plane_hits, rest_point, target_point, true_gaze,
                                  viewer_eye)
from gazelink.models.gltf import load_default_avatar
from gazelink.receiver.viewpoint import off_axis_projection, project

MODEL = load_default_avatar()
DISPLAY = StudyDisplay(0.60, 0.34, 1920, 1080)


def _settled(cond, goal, t=1.0):
    stim = Stimulus(MODEL, cond)
    stim.step(0.0, goal)
    return stim, stim.step(t, goal)


@pytest.mark.parametrize("cond", CONDITIONS, ids=[c.name for c in CONDITIONS])
def test_both_eyes_converge_on_the_target_on_the_viewers_face_plane(cond):
    offsets = [-10, -6, -4, -2, 0, 2, 4, 6, 10, 20] + ([] if cond.head_yaw_deg else [-20])
    for off in offsets:
        goal = target_point(cond, off)
        assert goal[2] == cond.distance_m and goal[1] == 0.0  # on the plane through the viewer's eyes
        assert goal[0] == pytest.approx(off / 100.0)  # positive = the viewer's right (+x)
        _, state = _settled(cond, goal)
        centres, dirs = true_gaze(state, MODEL)
        hits = face_plane_hits(centres, dirs, cond.distance_m)
        for h in hits:  # each eye's own line of sight: vergence from geometry
            assert np.hypot(h[0] - off / 100.0, h[1]) < 0.0005, (cond.name, off, hits)
        # the eyes' lines are not parallel: they cross at the target, not at infinity
        vergence = math.degrees(math.acos(float(dirs[0] @ dirs[1])))
        a, b = goal - centres[0], goal - centres[1]
        subtended = math.degrees(math.acos(float(a @ b / np.linalg.norm(a) / np.linalg.norm(b))))
        assert vergence == pytest.approx(subtended, abs=0.05) and vergence > 1.5


@pytest.mark.parametrize("cond", CONDITIONS, ids=[c.name for c in CONDITIONS])
def test_the_avatars_eyes_lie_in_the_screen_plane_and_the_head_turns_to_the_viewers_right(cond):
    _, state = _settled(cond, target_point(cond, 0.0))
    centres, _ = true_gaze(state, MODEL)
    assert np.allclose(centres.mean(axis=0), 0.0, atol=1e-9)  # eye midpoint at the screen's centre
    forward = state.head_rotation[:, 2]
    assert math.degrees(math.atan2(forward[0], forward[2])) == pytest.approx(cond.head_yaw_deg)
    if cond.head_yaw_deg:
        # the avatar's right eye (x = −half IPD in its head) comes nearer the viewer
        right, left = centres[1], centres[0]
        assert right[2] > 0 > left[2]
        assert right[2] == pytest.approx(0.0315 * math.sin(math.radians(35.0)))


def test_beyond_the_eyes_range_the_turned_head_gaze_stops_where_the_eye_stops():
    cond = condition_named("70cm-35deg")
    _, state = _settled(cond, target_point(cond, -20.0))
    centres, dirs = true_gaze(state, MODEL)
    head = state.head_rotation
    for d in dirs:  # 45° from the head's forward at most (human limits)
        local = head.T @ d
        assert abs(math.degrees(math.atan2(local[0], local[2]))) <= 45.0 + 1e-6
    hits = face_plane_hits(centres, dirs, cond.distance_m)
    # both lines stop at 35° − 45° = −10° from the screen's normal: parallel, 10–15 cm left, not at −20
    expected = centres[:, 0] - (cond.distance_m - centres[:, 2]) * math.tan(math.radians(10.0))
    assert hits[:, 0] == pytest.approx(expected, abs=1e-4)
    assert np.all((hits[:, 0] > -0.15) & (hits[:, 0] < -0.10))


def test_between_trials_the_eyes_look_above_the_viewer():
    for cond in CONDITIONS:
        stim = Stimulus(MODEL, cond)
        state = stim.step(0.5, rest_point(cond))
        centres, dirs = true_gaze(state, MODEL)
        hits = face_plane_hits(centres, dirs, cond.distance_m)
        assert np.allclose(hits[:, 1], REST_ABOVE_M, atol=0.001) and np.allclose(hits[:, 0], 0.0, atol=0.001)


def test_the_observers_camera_is_the_renderers_frustum():
    for cond in CONDITIONS:
        eye = viewer_eye(cond)
        proj, view = off_axis_projection(DISPLAY.screen(), eye)
        k = camera_matrix(DISPLAY, eye)
        rot, trans = display_to_camera(eye)
        for p in ([0.0, 0.0, 0.0], [0.05, -0.03, 0.02], [-0.2, 0.1, -0.05]):
            p = np.array(p)
            q = k @ (rot @ p + trans)
            # project() gives continuous coordinates (pixel i spans i..i+1); K has pixel centres at i
            assert q[:2] / q[2] == pytest.approx(project(proj, view, p, DISPLAY.width_px, DISPLAY.height_px) - 0.5,
                                                 abs=1e-6)


def test_blinks_about_every_3_s_for_0_2_s():
    onsets = blink_schedule(seed=3, duration_s=600.0)
    gaps = np.diff(onsets)
    assert np.all((gaps >= 0.7 * 3.0 - 1e-9) & (gaps <= 1.3 * 3.0 + 1e-9))
    assert np.mean(gaps) == pytest.approx(3.0, rel=0.08)
    cond = CONDITIONS[0]
    stim = Stimulus(MODEL, cond, blinks_s=(1.0,))
    goal = target_point(cond, 0.0)
    stim.step(0.9, goal)
    assert not stim.eyes_closed(0.9)
    stim.step(1.08, goal)
    assert stim.eyes_closed(1.08)  # closing takes 40 % of the 0.2 s blink
    stim.step(1.25, goal)
    assert not stim.eyes_closed(1.25)


def _pupils(img_bgr):
    v = cv2.cvtColor(img_bgr, cv2.COLOR_BGR2HSV)[..., 2]
    n, _, stats, centres = cv2.connectedComponentsWithStats((v < 12).astype(np.uint8))
    blobs = [(stats[k, cv2.CC_STAT_AREA], centres[k]) for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] > 40]
    return sorted((c for _, c in sorted(blobs, key=lambda b: -b[0])[:2]), key=lambda c: c[0])


def test_rendered_life_size_with_the_eyes_fixed_on_the_screen_whatever_the_distance():
    """The pupils are an IPD apart on the screen (63 mm at 3.2 px/mm) and do not move on it when the
    viewer sits at 150 cm instead of 70 cm: the eyes are in the screen plane."""
    from gazelink.study.observer import ModelObserver, ObserverConfig

    obs = ModelObserver(DISPLAY, ObserverConfig(estimator="truth"), samples=4)
    try:
        near = _pupils(obs.example_frame(condition_named("70cm"), 0.0))
        far = _pupils(obs.example_frame(condition_named("150cm"), 0.0))
    finally:
        obs.close()
    assert len(near) == 2 and len(far) == 2
    ipd_px = near[1][0] - near[0][0]
    # the pupils sit 10.5 mm in front of the screen plane: magnified by D / (D − 10.5 mm) at 70 cm
    assert ipd_px == pytest.approx(63.0 * DISPLAY.pixels_per_mm, rel=0.04)
    for a, b in zip(near, far, strict=True):
        assert np.hypot(*(a - b)) < 2.5  # only the vergence differs: ~1 px of pupil shift
