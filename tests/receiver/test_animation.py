import numpy as np
import pytest

from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, TrackingState
from gazelink.receiver import animation
from gazelink.receiver.animation import Blink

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
    for t in range(0, 200, 10):  # settle on a level gaze, so the lids do not follow the eyes down
        s = animation.advance(s, t * MS, np.array([0.0, 1.2, 1.0]))
    s = animation.on_blink(s, BlinkEvent(0, 200 * MS, Eyes.LEFT, 1), 0, 200 * MS)
    left, right = animation.lid_weights(s, 80 * MS)
    assert left < 0.05 and right == 1.0  # a wink
    s = animation.on_gaze(s, gaze((0, 1.2, 1), count=1, lid=0.5), 300 * MS)
    assert animation.lid_weights(s, 300 * MS) == (0.5, 0.5)


def test_missed_blink_events_are_counted_from_the_state_counter():
    s = animation.on_gaze(state0(), gaze((0, 1.2, 1), count=2), 0)
    s = animation.on_gaze(s, gaze((0, 1.2, 1), count=5), 10 * MS)
    # the event of blink 5 comes after the gaze sample that counts it (another socket): played
    s = animation.on_blink(s, BlinkEvent(0, 200 * MS, Eyes.BOTH, 5), 0, 20 * MS)
    assert len(s.blinks) == 1
    s = animation.on_blink(s, BlinkEvent(0, 200 * MS, Eyes.BOTH, 5), 0, 30 * MS)  # a duplicate
    assert len(s.blinks) == 1
    assert s.missed_blinks == 0  # 3 and 4 may still come
    s = animation.advance(s, 2000 * MS, None)
    assert s.missed_blinks == 2


def test_stale_stream_goes_idle_and_resumes_by_saccade():
    goal = np.array([0.3, 1.2, 1.0])
    s = animation.on_gaze(state0(), gaze(goal), 0)
    for t in range(0, 300, 10):
        s = animation.advance(s, t * MS, goal)
    assert np.allclose(s.fixation, goal)
    for t in range(300, 1500, 10):  # no messages for 1.2 s
        s = animation.advance(s, t * MS, goal)
    idle = animation.idle_point(s.head_position, s.head_rotation, s.params)
    assert angle(s.fixation - s.head_position, idle - s.head_position) < 2.5  # near idle, not frozen
    assert not np.allclose(s.fixation, goal)
    s = animation.on_gaze(s, gaze(goal), 1500 * MS)
    prev = s.fixation
    step = animation.advance(s, 1501 * MS, goal)
    assert angle(step.fixation - s.head_position, prev - s.head_position) < 2.0  # no jump
    assert step.saccade is not None


def simulate_saccade(amplitude_deg):
    """Settle straight ahead, then jump to a goal `amplitude_deg` away; 1 ms steps."""
    ahead = np.array([0.0, 1.2, 1.0])
    s = animation.on_gaze(state0(), gaze(ahead), 0)
    for t in range(0, 300, 5):
        s = animation.advance(s, t * MS, ahead)
    goal = np.array([np.sin(np.radians(amplitude_deg)), 1.2, np.cos(np.radians(amplitude_deg))])
    s = animation.on_gaze(s, gaze(goal), 300 * MS)
    angles, times = [], []
    for t in range(300, 600):
        s = animation.advance(s, t * MS, goal)
        angles.append(angle(s.fixation - s.head_position, ahead - s.head_position))
        times.append(t)
    angles = np.array(angles)
    velocity = np.diff(angles) * 1000.0  # deg/s at 1 ms steps
    moving = np.nonzero(angles < amplitude_deg - 1e-6)[0]
    duration_ms = moving[-1] + 1 if len(moving) else 0
    return duration_ms, velocity.max(), angles


@pytest.mark.parametrize("amplitude", [5.0, 10.0, 20.0, 40.0])
def test_saccades_follow_the_main_sequence(amplitude):
    duration_ms, peak, angles = simulate_saccade(amplitude)
    assert duration_ms == pytest.approx(2.2 * amplitude + 21, rel=0.10)
    assert peak == pytest.approx(animation.main_sequence_peak_velocity(amplitude), rel=0.10)
    assert np.all(np.diff(angles) >= -1e-9)  # no overshoot or reversal
    assert peak <= 720.0


def test_peak_velocity_saturates():
    v = [animation.main_sequence_peak_velocity(a) for a in (10, 20, 40, 80)]
    assert v[1] - v[0] > v[3] - v[2] and 500 <= v[2] <= 700 and v[3] <= 700


def test_slow_targets_are_pursued_smoothly():
    s = animation.on_gaze(state0(), gaze((0.0, 1.2, 1.0)), 0)
    for t in range(0, 300, 10):
        s = animation.advance(s, t * MS, np.array([0.0, 1.2, 1.0]))
    steps = []
    for i, t in enumerate(range(300, 1300, 10)):  # target moving at ~10 deg/s
        goal = np.array([np.sin(np.radians(0.1 * (i + 1))), 1.2, np.cos(np.radians(0.1 * (i + 1)))])
        s = animation.on_gaze(s, gaze(goal), t * MS)
        prev = s.fixation
        s = animation.advance(s, t * MS, goal)
        steps.append(angle(s.fixation - s.head_position, prev - s.head_position))
        assert s.saccade is None
    assert max(steps) < 0.5  # no jumps: 10 ms steps of ~0.1 degrees


def test_upper_lid_follows_vertical_gaze():
    down, level = (animation.on_gaze(state0(), gaze(p), 0) for p in ((0.0, 0.7, 0.8), (0.0, 1.2, 1.0)))
    for t in range(0, 400, 10):
        down = animation.advance(down, t * MS, np.array([0.0, 0.7, 0.8]))
        level = animation.advance(level, t * MS, np.array([0.0, 1.2, 1.0]))
    assert animation.lid_weights(down, 400 * MS)[0] < animation.lid_weights(level, 400 * MS)[0] - 0.3


def test_idle_avatar_blinks_spontaneously_and_moves_its_eyes_a_little():
    s = state0()
    blinks, positions = 0, []
    for t in range(0, 30_000, 10):  # 30 s with no stream
        s = animation.advance(s, t * MS, None)
        if any(b.start_ns == t * MS for b in s.blinks):
            blinks += 1
        positions.append(s.fixation)
    assert 7 <= blinks <= 13  # about every 3 s
    spread = [angle(p - s.head_position, positions[0] - s.head_position) for p in positions]
    assert 0.2 < max(spread) < 4.0


def test_conversational_blink_rate_is_a_setting():
    s = animation.initial_state(np.array([0.0, 1.2, 0.0]), np.eye(3),
                                animation.MotionParams(**animation.CONVERSATION_BLINKS))
    blinks = 0
    for t in range(0, 60_000, 10):
        s = animation.advance(s, t * MS, None)
        blinks += any(b.start_ns == t * MS for b in s.blinks)
    assert 20 <= blinks <= 32


def test_extrapolation_hides_the_age_of_a_moving_fixation():
    s = state0()
    s = animation.on_gaze(s, gaze((0.00, 1.2, 1.0)), 0)
    s = animation.on_gaze(s, gaze((0.01, 1.2, 1.0)), 33 * MS)  # moving 0.3 m/s at 1 m: ~17 deg/s
    ahead = animation.extrapolate(s, np.array([0.01, 1.2, 1.0]), 33 * MS + 30 * MS)
    assert ahead[0] == pytest.approx(0.01 + 0.3 * 0.030, abs=1e-3)
    capped = animation.extrapolate(s, np.array([0.01, 1.2, 1.0]), 33 * MS + 500 * MS)
    assert capped[0] == pytest.approx(0.01 + 0.3 * 0.060, abs=1e-3)
