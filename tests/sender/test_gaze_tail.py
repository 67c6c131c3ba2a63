"""The camera and HID estimators' one tail: the same steps give the same state, whichever input."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import TrackingState
from gazelink.sender.capture import HidSample
from gazelink.sender.estimator import EstimatorConfig, HidEstimator
from gazelink.sender.gaze_tail import FIXATION_LIMIT_M, GazeTail

MS = 1_000_000
SITE = "a"


@pytest.fixture(scope="module")
def layout():
    return load_layout()


def _tail(layout, **settings) -> GazeTail:
    c = EstimatorConfig(**settings)
    return GazeTail(layout, SITE, None, fixation=c.fixation, snap=c.snap, gaze_error_deg=c.gaze_error_deg,
                    min_error_deg=c.min_error_deg)


def test_before_anything_is_seen_the_fixation_is_a_metre_in_front_of_the_seat(layout):
    seat = layout.site(SITE).seat
    gaze = _tail(layout).lost(0, (1.0, 1.0)).gaze
    assert gaze.tracking == TrackingState.LOST and gaze.confidence == 0.0 and gaze.target == ""
    assert np.allclose(gaze.fixation, np.asarray(seat.eyes) + seat.facing * 1.0)


def test_the_blink_counter_wraps_like_the_wire_field(layout):
    tail = _tail(layout)
    tail.blink_count = 2**32 - 1
    assert tail.next_blink() == 0 and tail.lost(0, (1.0, 1.0)).gaze.blink_count == 0


def test_a_far_fixation_is_held_within_the_wire_s_bounds_also_when_lost(layout):
    tail = _tail(layout)
    tail.fixation_point = np.array([500.0, -300.0, 1.0])
    gaze = tail.lost(0, (float("nan"), 2.0)).gaze
    assert gaze.fixation == (FIXATION_LIMIT_M, -FIXATION_LIMIT_M, 1.0)
    assert (gaze.openness_left, gaze.openness_right) == (0.0, 1.0)  # lids clamped, NaN as closed


def test_the_allowed_error_never_falls_below_its_floor(layout):
    assert _tail(layout, gaze_error_deg=0.5, min_error_deg=1.5).error_deg() == pytest.approx(1.5)
    assert _tail(layout, gaze_error_deg=6.0).error_deg() == pytest.approx(6.0)


def test_the_hid_estimator_uses_the_tail_looking_at_the_remote_eyes_snaps_to_them(layout):
    """A tracker whose gaze point is where site b's eyes are drawn on a's screen snaps to b."""
    est = HidEstimator(layout, SITE)
    eye = layout.site(SITE).default_viewer_eye()
    on_screen = est.room.screen_targets(eye)["b"]
    results = []
    for i in range(40):
        sample = HidSample(t_ns=i * 16 * MS, gaze=on_screen, left_eye=tuple(eye - [0.03, 0, 0]),
                           right_eye=tuple(eye + [0.03, 0, 0]), head=None, blinks=())
        results.append(est.process(sample, sample.t_ns))
    last = results[-1].gaze
    assert last.target == "b" and last.tracking != TrackingState.LOST
    assert np.allclose(last.fixation, layout.site("b").seat.eyes)
    lost = est.process(None, 41 * 16 * MS).gaze
    assert lost.tracking == TrackingState.LOST and lost.fixation == last.fixation  # held, not reset


# --- the error snapping allows for, at the head's pose ------------------------------------


def _posed_profile(rest_deg: float, left_deg: float, distance: float = 0.6):
    """A profile calibrated at rest and with the head turned 25° left (`calibrate --poses left`),
    each with the leave-one-out error given (no correction: the errors are what is tested)."""
    from gazelink.sender.calibration import Correction, Model, PoseCorrection, Profile

    def none(error_deg: float) -> Correction:
        return Correction(Model.OFFSET, ((0.0, 0.0),), (0.5, 0.2), loo_rms_m=distance * np.tan(np.radians(error_deg)))

    return Profile("p", none(rest_deg), 1.0, 0.4, viewer_distance=distance,
                   poses=(PoseCorrection("left", distance, 25.0, none(left_deg)),))


def test_a_profile_s_error_is_the_one_measured_nearest_the_head_s_pose():
    profile = _posed_profile(4.0, 12.0)
    assert profile.error_deg_at(0.6, 0.0) == pytest.approx(4.0, abs=0.1)
    assert profile.error_deg_at(0.6, 25.0) == pytest.approx(12.0, abs=0.1)
    assert 4.0 < profile.error_deg_at(0.6, 12.5) < 12.0  # half-way: between the two
    assert profile.error_deg_at(0.6, 30.0) == pytest.approx(12.0, abs=0.5)  # the three-site turn: the left pose's
    only_rest = replace(profile, poses=())
    assert only_rest.error_deg_at(0.6, 30.0) == pytest.approx(4.0)  # nothing measured there: the rest error


def test_with_the_head_turned_snapping_allows_for_the_error_measured_in_that_pose(layout):
    """A gaze 8 cm from b's eyes on the screen: 12° measured with the head turned (8 cm at
    0.6 m is 7.6°) snaps to b there; the rest pose's 4° does not, at rest or when the pose is
    unknown."""
    from gazelink.sender.fixation import GazeSample
    from gazelink.sender.gaze import ray_through

    tail = _tail(layout)
    tail.profile = _posed_profile(4.0, 12.0, distance=float(layout.site(SITE).display.distance))
    eye = layout.site(SITE).default_viewer_eye()
    b = np.asarray(tail.room.screen_targets(eye)["b"])
    looked = b + np.array([0.0, 0.08])
    sample = GazeSample(ray_through(eye, np.array([*looked, 0.0])).direction, 0.0, None,
                        TrackingState.FIXATION, 1.0)
    assert tail.resolve(sample, eye, (1.0, 1.0), head_yaw_deg=25.0).gaze.target == "b"
    assert tail.error_deg((float(eye[2]), 25.0)) == pytest.approx(12.0, abs=0.2)
    tail.room.snapper.reset()
    assert tail.resolve(sample, eye, (1.0, 1.0), head_yaw_deg=0.0).gaze.target == ""
    tail.room.snapper.reset()
    assert tail.resolve(sample, eye, (1.0, 1.0)).gaze.target == ""
