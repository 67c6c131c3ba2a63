"""The shared frames and units: eye angles, Unity rotations, display crossings, lid closure."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gazelink.protocol.messages import BlinkEvent, Eyes

from gazelink.interop.mapping import (
    DisplayPlane,
    EyeAngles,
    LidClosure,
    eye_angles,
    quat_to_matrix,
    seated_head,
    unity_quaternion,
)
from tests.interop.helpers import gaze_at


def test_eyes_converge_on_a_near_point_and_are_parallel_far_away():
    near_l, near_r = eye_angles(gaze_at(0, 0, 0.3), seated_head((0, 1.2, 0), 0))
    assert near_l.yaw_deg == pytest.approx(math.degrees(math.atan2(0.0315, 0.3)), abs=1e-6)
    assert near_r.yaw_deg == pytest.approx(-near_l.yaw_deg, abs=1e-9)
    far_l, far_r = eye_angles(gaze_at(20, -10, 50.0), seated_head((0, 1.2, 0), 0))
    for a in (far_l, far_r):
        assert a.yaw_deg == pytest.approx(20, abs=0.05) and a.pitch_deg == pytest.approx(10, abs=0.05)


def test_angles_are_in_the_head_not_the_room():
    head = seated_head((0, 1.2, 0), 90)  # turned to face +x
    point = np.array([5.0, 1.2, 0.0])  # straight ahead of that head
    from gazelink.protocol.messages import GazeState, TrackingState

    left, right = eye_angles(GazeState(tuple(point), 1, 1, 1, TrackingState.FIXATION, "", 0), head)
    assert abs(left.yaw_deg) < 0.5 and abs(right.yaw_deg) < 0.5 and left.yaw_deg > 0 > right.yaw_deg


@pytest.mark.parametrize(("yaw", "pitch"), [(0, 0), (30, 0), (-20, 15), (10, -25)])
def test_unity_quaternion_turns_forward_to_the_eye_direction(yaw, pitch):
    x, y, z, w = unity_quaternion(EyeAngles(yaw, pitch))
    f = quat_to_matrix((w, x, y, z)) @ np.array([0.0, 0.0, 1.0])
    assert math.degrees(math.atan2(f[0], f[2])) == pytest.approx(yaw, abs=1e-9)  # + right in Unity (+x)
    assert math.degrees(math.asin(-f[1])) == pytest.approx(pitch, abs=1e-9)  # + down


def test_display_crossing_is_normalised_from_the_bottom_left():
    d = DisplayPlane(np.array([0.0, 1.0, 0.5]), np.column_stack([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]]), 0.5, 0.3)
    eye = np.array([0.0, 1.0, 0.0])
    assert d.norm_pos(eye, np.array([0.0, 1.0, 2.0])) == pytest.approx((0.5, 0.5))
    assert d.norm_pos(eye, np.array([-0.25, 0.85, 0.5])) == pytest.approx((1.0, 0.0))  # viewer's right, low
    assert d.norm_pos(eye, np.array([0.0, 1.0, -1.0])) is None  # looking away from the display


def test_a_blink_shuts_the_lids_for_its_duration_only():
    lids = LidClosure()
    g = gaze_at(0, 0, 1.0)  # openness 0.8 / 0.7
    lids.blink(BlinkEvent(0, 150, Eyes.LEFT, 1), 1000)
    assert lids.closed(g, 999) == pytest.approx((0.2, 0.3))
    assert lids.closed(g, 1000) == pytest.approx((1.0, 0.3))
    assert lids.closed(g, 1150) == pytest.approx((0.2, 0.3))
