"""The camera and HID estimators' one tail: the same steps give the same state, whichever input."""

from __future__ import annotations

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
