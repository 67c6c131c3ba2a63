"""Line of sight, vergence and the lid formula, on the matrices the renderer draws with."""

import math

import numpy as np
import pytest

from gazelink.models.avatar import LID_COLS, LID_ROWS, build_default_avatar, upper_lid
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.receiver import animation, scene
from gazelink.receiver.animation import AvatarState

MODEL = build_default_avatar()
S = 1_000_000_000


def at_rest(head_pos=(0.0, 1.2, -0.35), yaw_deg=0.0) -> AvatarState:
    y = math.radians(yaw_deg)
    rot = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    return animation.initial_state(np.array(head_pos), rot)


def settle(state: AvatarState, goal: np.ndarray) -> AvatarState:
    gaze = GazeState(tuple(goal), 1.0, 1.0, 1.0, TrackingState.FIXATION, "", 0)
    state = animation.on_gaze(state, gaze, 0)
    for t in range(0, 400_000_000, 10_000_000):  # 0.4 s: longer than any saccade
        state = animation.advance(state, t, goal)
    return state


def angle_deg(a, b) -> float:
    return math.degrees(math.acos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


@pytest.mark.parametrize("goal", [(0.0, 1.2, 0.35), (0.2, 1.1, 0.4), (-0.3, 1.35, 0.5), (0.05, 0.9, 0.2)])
@pytest.mark.parametrize("yaw", [0.0, 20.0, -20.0])
def test_each_eye_line_of_sight_passes_through_the_fixation(goal, yaw):
    state = settle(at_rest(yaw_deg=yaw), np.array(goal))
    for m in scene.eye_models(state, MODEL):
        centre, los = m[:3, 3], m[:3, 2]
        assert angle_deg(los, np.array(goal) - centre) < 0.5


@pytest.mark.parametrize("d", [0.7, 1.5])
def test_vergence_matches_geometry(d):
    head = np.array([0.0, 1.2, -0.35])
    state = settle(at_rest(tuple(head)), head + np.array([0.0, 0.0, d]))
    left, right = (m[:3, 2] for m in scene.eye_models(state, MODEL))
    ipd = np.linalg.norm(MODEL.eye_centres[0] - MODEL.eye_centres[1])
    expected = math.degrees(2 * math.atan((ipd / 2) / d))
    assert angle_deg(left, right) == pytest.approx(expected, abs=0.2)


def test_rotation_is_clamped_to_human_limits():
    state = settle(at_rest(), np.array([3.0, 1.2, -0.3]))  # far to the avatar's left, ~90 degrees
    for m in scene.eye_models(state, MODEL):
        yaw = math.degrees(math.atan2(m[0, 2], m[2, 2]))
        assert yaw == pytest.approx(45.0, abs=0.01)


def test_lid_formula_at_the_keyframes_and_between():
    closed = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    w = np.array([[0.0, 1.0, 0.0], [0.5, -1.0, 2.0]])
    assert np.allclose(animation.lid_vertices(closed, w, 0, 3, 1.0), closed)  # m = 0: closed (I)
    assert np.allclose(animation.lid_vertices(closed, w, 3, 3, 1.0), closed + w)  # m = n, D = 1: open
    assert np.allclose(animation.lid_vertices(closed, w, 1, 3, 1.0), closed + w / 3)
    assert np.allclose(animation.lid_vertices(closed, w, 2, 3, 0.5), closed + w / 3)  # (2/3)·0.5
    with pytest.raises(ValueError):
        animation.lid_weight(4, 3, 1.0)


def test_avatar_lid_keyframes_share_vertices_and_open_above_the_pupil():
    lid = upper_lid(MODEL.eye, slot=0)
    closed, opened = lid.positions, lid.positions + lid.deltas[0]
    assert closed.shape == opened.shape and lid.has_morph(0) and not lid.has_morph(1)
    centre = np.zeros(3)
    rows, cols = LID_ROWS + 1, LID_COLS + 1
    edge_closed = (closed.reshape(rows, cols, 3)[-1] - centre)[cols // 2]
    edge_open = (opened.reshape(rows, cols, 3)[-1] - centre)[cols // 2]
    pupil_top = MODEL.eye.radius * math.sin(math.radians(MODEL.eye.pupil_angle_deg))
    assert edge_open[1] > pupil_top  # open: the pupil is uncovered
    assert edge_closed[1] < -pupil_top  # closed: it is covered


def test_head_mesh_morph_slots_move_only_their_own_eye():
    head = MODEL.head
    for slot, centre in enumerate(MODEL.eye_centres):
        moving = np.linalg.norm(head.deltas[slot], axis=1) > 1e-6
        assert moving.any()
        dist = np.linalg.norm(head.positions[moving] - centre, axis=1)
        assert dist.max() < MODEL.eye.radius * 1.2  # only that eye's lid vertices
