import numpy as np
import pytest

from protocol.messages import BlinkEvent, Eyes, GazeState, TrackingState
from receiver import animation
from receiver.animation import Blink

MS = 1_000_000


def state0():
    return animation.initial_state(np.array([0.0, 1.2, 0.0]), np.eye(3))


def gaze(point, target="", count=0, lid=1.0):
    return GazeState(tuple(point), lid, lid, 1.0, TrackingState.FIXATION, target, count)


def angle(a, b):
    return np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


def test_saccade_duration_follows_the_main_sequence():
    s = animation.on_gaze(state0(), gaze((0.0, 1.2, 1.0)), 0)
    s = animation.advance(s, 0, np.array([0.0, 1.2, 1.0]))
    s = animation.advance(s, 100 * MS, np.array([0.0, 1.2, 1.0]))  # settled straight ahead
    assert s.saccade is None
    goal = np.array([np.tan(np.radians(20.0)), 1.2, 1.0])  # 20 degrees to the side
    t0 = 110 * MS
    s = animation.advance(s, t0, goal)
    assert s.saccade is not None
    assert s.saccade.duration_ns == pytest.approx((2.2 * 20 + 21) * MS, rel=0.01)
    mid = animation.advance(s, t0 + s.saccade.duration_ns // 2, goal)
    origin = mid.head_position
    assert 5 < angle(mid.fixation - origin, goal - origin) < 15  # halfway, not jumped
    end = animation.advance(s, t0 + s.saccade.duration_ns + MS, goal)
    assert end.saccade is None and np.allclose(end.fixation, goal)


def test_blink_closes_faster_than_it_opens():
    b = Blink(0, 200 * MS, Eyes.BOTH)
    f = [animation.blink_open_fraction(b, t * MS, 0.4) for t in range(0, 201, 1)]
    closed_at = int(np.argmin(f))
    assert f[0] == 1.0 and min(f) == pytest.approx(0.0, abs=1e-6)
    assert closed_at < 100  # closing takes less than half the blink


def test_blink_event_and_openness_combine_per_eye():
    s = animation.on_gaze(state0(), gaze((0, 1.2, 1), count=0), 0)
    s = animation.on_blink(s, BlinkEvent(0, 200 * MS, Eyes.LEFT, 1), 0)
    left, right = animation.lid_weights(s, 80 * MS)
    assert left < 0.05 and right == 1.0  # a wink
    s = animation.on_gaze(s, gaze((0, 1.2, 1), count=1, lid=0.5), 300 * MS)
    assert animation.lid_weights(s, 300 * MS) == (0.5, 0.5)


def test_missed_blink_events_are_counted_from_the_state_counter():
    s = animation.on_gaze(state0(), gaze((0, 1.2, 1), count=2), 0)
    s = animation.on_gaze(s, gaze((0, 1.2, 1), count=5), 10 * MS)
    assert s.missed_blinks == 3
    s = animation.on_blink(s, BlinkEvent(0, 200 * MS, Eyes.BOTH, 5), 0)  # late, already counted
    assert s.missed_blinks == 3 and s.blinks == ()


def test_stale_stream_goes_idle_and_resumes_by_saccade():
    goal = np.array([0.3, 1.2, 1.0])
    s = animation.on_gaze(state0(), gaze(goal), 0)
    for t in range(0, 300, 10):
        s = animation.advance(s, t * MS, goal)
    assert np.allclose(s.fixation, goal)
    for t in range(300, 1500, 10):  # no messages for 1.2 s
        s = animation.advance(s, t * MS, goal)
    idle = animation.idle_point(s.head_position, s.head_rotation, s.params)
    assert np.allclose(s.fixation, idle)
    s = animation.on_gaze(s, gaze(goal), 1500 * MS)
    prev = s.fixation
    step = animation.advance(s, 1501 * MS, goal)
    assert angle(step.fixation - s.head_position, prev - s.head_position) < 2.0  # no jump
    assert step.saccade is not None
