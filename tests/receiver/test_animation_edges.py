"""The receiver's animation at its edges: the design's motion parameters, each formula on known
numbers, each bound on both sides, the blink bookkeeping (each one a mutant that only the 9 s
demo test or nothing noticed, bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, HeadPose, TrackingState
from gazelink.receiver import animation as an

MS = 1_000_000
P = an.MotionParams()
EYE = np.array([0.0, 1.2, 0.0])


def state(**changes) -> an.AvatarState:
    return dataclasses.replace(an.initial_state(EYE, np.eye(3)), **changes)


def gaze(point=(0.0, 1.2, 2.0), count: int = 0, tracking=TrackingState.FIXATION, target: str = "",
         lids=(1.0, 1.0)) -> GazeState:
    return GazeState(tuple(point), lids[0], lids[1], 1.0, tracking, target, count)


def test_the_designs_motion_parameters():
    assert dataclasses.asdict(P) == {
        "saccade_threshold_deg": 2.0, "pursuit_max_dps": 40.0, "peak_velocity_max_dps": 700.0,
        "peak_velocity_scale_deg": 9.0, "limit_horizontal_deg": 45.0, "limit_up_deg": 35.0,
        "limit_down_deg": 45.0, "blink_close_fraction": 0.4, "lid_follow_per_deg": 0.02,
        "stale_after_ns": 500_000_000, "idle_distance_m": 2.0, "idle_drop_deg": 8.0,
        "spontaneous_blink_interval_s": 3.0, "spontaneous_blink_duration_s": 0.2,
        "microsaccade_interval_s": (0.6, 1.4), "microsaccade_amplitude_deg": (0.3, 1.0),
        "extrapolation_horizon_ns": 60_000_000,
    }
    assert an.CONVERSATION_BLINKS == {"spontaneous_blink_interval_s": 60.0 / 26.0}
    for cls in (an.MotionParams, an.Saccade, an.Blink, an.AvatarState):
        assert cls.__dataclass_params__.frozen, cls


def test_a_new_avatar_looks_at_its_idle_point_with_nothing_pending():
    s = an.initial_state(EYE, np.eye(3), seed=7)
    assert s.seed == 7 and s.params == P
    assert np.allclose(s.fixation, EYE + [0.0, -2.0 * math.sin(math.radians(8)), 2.0 * math.cos(math.radians(8))])
    assert (s.saccade, s.gaze, s.last_gaze_ns, s.previous_gaze, s.blink_count, s.last_advance_ns) == (None,) * 6
    assert (s.next_idle_blink_ns, s.next_microsaccade_ns) == (None, None)
    assert s.openness == (1.0, 1.0) and s.blinks == () and s.missed_blinks == 0 and s.idle_events == 0
    assert s.idle_offset == (0.0, 0.0) and an.initial_state(EYE, np.eye(3)).seed == 0
    slow = an.MotionParams(idle_distance_m=1.0)
    assert an.initial_state(EYE, np.eye(3), slow).params is slow


def test_lid_weight_is_m_over_n_times_openness_within_its_bounds():
    assert an.lid_weight(1, 4, 0.8) == pytest.approx(0.2)
    assert an.lid_weight(0, 4, 0.8) == 0.0 and an.lid_weight(4, 4, 0.8) == pytest.approx(0.8)
    assert an.lid_weight(0.25, 0.5, 0.8) == pytest.approx(0.4)  # any n > 0, one or less too
    for m, n in ((-0.1, 4), (4.1, 4), (0, 0), (0, -1)):
        with pytest.raises(ValueError, match=r"^need 0 <= m <= n and n > 0$"):
            an.lid_weight(m, n, 1.0)
    closed, delta = np.array([[1.0, 2.0, 3.0]]), np.array([[0.0, 4.0, -8.0]])
    assert np.allclose(an.lid_vertices(closed, delta, 1, 4, 1.0), [[1.0, 3.0, 1.0]])


def rodrigues(axis, deg: float) -> np.ndarray:
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = math.radians(deg)
    return np.eye(3) + math.sin(a) * kx + (1 - math.cos(a)) * kx @ kx


@pytest.mark.parametrize("axis,deg", [((1, 0, 0), 30), ((0, 1, 0), -50), ((0, 0, 1), 80), ((1, 2, 3), 40)])
def test_a_quaternion_becomes_its_rotation_even_unnormalised(axis, deg):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    h = math.radians(deg) / 2
    q = (math.cos(h), *(math.sin(h) * k))
    assert np.allclose(an.quat_to_matrix(q), rodrigues(axis, deg))
    assert np.allclose(an.quat_to_matrix(tuple(3.0 * v for v in q)), rodrigues(axis, deg))


def test_directions_in_the_head_frame():
    assert np.allclose(an._direction(90, 0), [1, 0, 0]) and np.allclose(an._direction(0, 90), [0, 1, 0])
    y, p = math.radians(30), math.radians(20)
    assert np.allclose(an._direction(30, 20), [math.cos(p) * math.sin(y), math.sin(p), math.cos(p) * math.cos(y)])


def test_the_idle_point_is_two_metres_out_eight_degrees_down_plus_the_offset():
    turn = rodrigues((0, 1, 0), 90)  # head turned to its left: forward is room +x
    point = an.idle_point(EYE, turn, P, (10.0, 3.0))
    expected = EYE + turn @ an._direction(10.0, -8.0 + 3.0) * 2.0
    assert np.allclose(point, expected)


def test_main_sequence_formulas():
    assert an.main_sequence_duration_ns(10.0) == 43 * MS and an.main_sequence_duration_ns(0.0) == 21 * MS
    assert an.main_sequence_peak_velocity(9.0) == pytest.approx(700.0 * (1 - math.exp(-1)))
    assert an.main_sequence_peak_velocity(9.0, an.MotionParams(peak_velocity_max_dps=100.0)) == \
        pytest.approx(100.0 * (1 - math.exp(-1)))


def test_minimum_jerk_on_known_points_and_clamped():
    assert an.minimum_jerk(0.0) == 0.0 and an.minimum_jerk(1.0) == 1.0 and an.minimum_jerk(0.5) == 0.5
    assert an.minimum_jerk(0.25) == pytest.approx(0.103515625)
    assert an.minimum_jerk(-1.0) == 0.0 and an.minimum_jerk(2.0) == 1.0


def test_peak_over_mean_velocity_of_the_bell_profile():
    assert an._peak_ratio(1.0) == pytest.approx(1.5)  # 0.25 / B(2, 2)
    assert an._peak_ratio(2.0) == pytest.approx(1.875)  # 0.0625 / B(3, 3)


@pytest.mark.parametrize("amplitude,duration_ms,ratio", [(10.0, 43, None), (10.0, 200, 3.0), (0.0, 21, 1.05)])
def test_a_saccade_profile_has_the_main_sequence_peak_clamped_to_1_05_to_3(amplitude, duration_ms, ratio):
    prof = an.saccade_profile(amplitude, duration_ms * MS, P)
    assert len(prof) == an._PROFILE_SAMPLES + 1 == 257
    assert prof[0] == 0.0 and prof[-1] == pytest.approx(1.0) and np.all(np.diff(prof) >= 0)
    want = ratio or an.main_sequence_peak_velocity(amplitude) * duration_ms / 1000 / amplitude
    peak_over_mean = float(np.max(np.diff(prof))) * an._PROFILE_SAMPLES
    assert peak_over_mean == pytest.approx(want, rel=0.01)


def test_a_saccades_position_is_read_off_its_profile_and_clamped():
    sac = an.Saccade(np.zeros(3), np.ones(3), 100 * MS, 40 * MS, np.array([0.0, 0.2, 1.0]))
    assert an._profile_at(sac, 100 * MS) == 0.0 and an._profile_at(sac, 90 * MS) == 0.0
    assert an._profile_at(sac, 110 * MS) == pytest.approx(0.1)  # a quarter of the way: half of 0.2
    assert an._profile_at(sac, 120 * MS) == pytest.approx(0.2) and an._profile_at(sac, 200 * MS) == 1.0


def test_angles_and_slerp_between_points():
    o = np.zeros(3)
    assert an._angle_deg(np.array([1.0, 0, 0]), np.array([0, 2.0, 0])) == pytest.approx(90.0)
    assert an._angle_deg(np.array([1.0, 1e-9, 0]), np.array([1.0, 0, 0])) == pytest.approx(0.0, abs=1e-6)
    assert an._angle_deg(np.array([1.0, 0, 0]), np.array([-1.0, 1e-12, 0])) == pytest.approx(180.0)
    a, b = np.array([1.0, 0, 0]), np.array([0, 3.0, 0])
    half = an._slerp_point(o, a, b, 0.5)
    assert np.allclose(half, 2.0 * np.array([math.sqrt(0.5), math.sqrt(0.5), 0]))  # 45°, halfway in distance
    assert np.allclose(an._slerp_point(o, a, b, 0.0), a) and np.allclose(an._slerp_point(o, a, b, 1.0), b)
    assert np.allclose(an._slerp_point(o, a, 3 * a, 0.5), 2 * a)  # same direction: only the distance moves


def test_a_head_pose_moves_and_turns_the_head():
    h = math.radians(45)
    s = an.on_head(state(), HeadPose((1.0, 2.0, 3.0), (math.cos(h), 0.0, math.sin(h), 0.0)))
    assert np.allclose(s.head_position, [1, 2, 3]) and np.allclose(s.head_rotation, rodrigues((0, 1, 0), 90))


def test_a_stream_is_stale_after_half_a_second_exactly():
    s = state(last_gaze_ns=1_000 * MS)
    assert not an.is_stale(s, 1_500 * MS) and an.is_stale(s, 1_500 * MS + 1)
    assert an.is_stale(state(), 0)


def moving(dt_ms: float = 20, step=(0.01, 0.0, 0.0), t0_ms: float = 0, **gaze_kw) -> tuple[an.AvatarState, np.ndarray]:
    """A fixation 2 m ahead moving by `step` every `dt_ms` (from `t0_ms`): the state after its second sample."""
    p0 = np.array([0.0, 1.2, 2.0])
    s = an.on_gaze(state(), gaze(p0), int(t0_ms * MS))
    s = an.on_gaze(s, gaze(p0 + step, **gaze_kw), int((t0_ms + dt_ms) * MS))
    return s, p0 + np.asarray(step)


def test_a_slow_fixation_is_carried_forward_by_its_age_up_to_60_ms():
    s, goal = moving()  # 0.5 m/s at 2 m: ~14°/s, pursued
    velocity = np.array([0.5, 0.0, 0.0])
    assert np.allclose(an.extrapolate(s, goal, 20 * MS + 30 * MS), goal + velocity * 0.030)
    assert np.allclose(an.extrapolate(s, goal, 20 * MS + 200 * MS), goal + velocity * 0.060)
    assert np.allclose(an.extrapolate(s, goal, 10 * MS), goal)  # older than the message: no step back


def test_what_is_not_extrapolated():
    s, goal = moving()
    assert np.allclose(an.extrapolate(s, goal + [0.0, 0.1, 0.0], 40 * MS), goal + [0.0, 0.1, 0.0])  # not this goal
    for kw in ({"tracking": TrackingState.SACCADE}, {"target": "b"}):
        s2, g2 = moving(**kw)
        assert np.allclose(an.extrapolate(s2, g2, 40 * MS), g2)
    fast, g3 = moving(step=(0.02, 0.0, 0.0))  # 1 m/s at 2 m: ~29°/s, still pursued
    assert not np.allclose(an.extrapolate(fast, g3, 40 * MS), g3)
    too_fast, g4 = moving(step=(0.04, 0.0, 0.0))  # 2 m/s: ~57°/s > 40°/s pursuit: a saccade, not guessed
    assert np.allclose(an.extrapolate(too_fast, g4, 40 * MS), g4)
    for dt in (0.0, 100.0):  # samples 0 s or 0.1 s apart give no velocity
        s5, g5 = moving(dt_ms=dt)
        assert np.allclose(an.extrapolate(s5, g5, int(dt * MS) + 30 * MS), g5)
    s6, g6 = moving(dt_ms=99.0, step=(0.04, 0.0, 0.0))  # just under 0.1 s: 0.4 m/s
    assert np.allclose(an.extrapolate(s6, g6, 99 * MS + 10 * MS), g6 + [0.04 / 0.099 * 0.010, 0.0, 0.0])


def test_the_first_idle_frame_schedules_a_blink_and_a_micro_saccade():
    s = an._idle(state(seed=3), 1_000 * MS)
    assert 1_000 * MS + 0.3 * 3e9 <= s.next_idle_blink_ns <= 1_000 * MS + 1.0 * 3e9
    assert 1_000 * MS + 0.6e9 <= s.next_microsaccade_ns <= 1_000 * MS + 1.4e9
    assert s.idle_events == 2 and s.idle_offset == (0.0, 0.0) and s.blinks == ()
    assert an._idle(s, 1_000 * MS + 1) is s  # nothing due


def test_a_due_idle_blink_lasts_0_2_s_and_the_next_comes_0_7_to_1_3_intervals_later():
    for seed in range(20):
        s = state(seed=seed, next_idle_blink_ns=5 * 10**9, next_microsaccade_ns=10**12)
        s = an._idle(s, 5 * 10**9)
        assert s.blinks == (an.Blink(5 * 10**9, 200 * MS, Eyes.BOTH),) and s.idle_events == 1
        assert 5e9 + 0.7 * 3e9 <= s.next_idle_blink_ns <= 5e9 + 1.3 * 3e9
        assert s.next_microsaccade_ns == 10**12 and s.idle_offset == (0.0, 0.0)


def test_a_due_micro_saccade_jumps_0_3_to_1_degrees_from_half_the_old_offset():
    for seed in range(20):
        s = state(seed=seed, next_idle_blink_ns=10**12, next_microsaccade_ns=5 * 10**9, idle_offset=(0.8, -0.4))
        s = an._idle(s, 5 * 10**9)
        jump = math.hypot(s.idle_offset[0] - 0.4, s.idle_offset[1] + 0.2)
        assert 0.3 <= jump <= 1.0 and s.idle_events == 1 and s.blinks == ()
        assert 5e9 + 0.6e9 <= s.next_microsaccade_ns <= 5e9 + 1.4e9


def at(yaw_deg: float, distance: float = 2.0) -> np.ndarray:
    return EYE + an._direction(yaw_deg, 0.0) * distance


def test_goal_changes_from_2_degrees_are_saccades_and_smaller_ones_pursued():
    start = state(fixation=at(0.0), gaze=gaze(), last_gaze_ns=0, last_advance_ns=0)
    assert an.advance(start, 1 * MS, at(2.0001)).saccade is not None
    pursued = an.advance(start, 10 * MS, at(1.9))
    assert pursued.saccade is None
    assert an._angle_deg(pursued.fixation - EYE, at(0.0) - EYE) == pytest.approx(0.4)  # 40°/s for 10 ms
    assert np.allclose(an.advance(start, 100 * MS, at(1.9)).fixation, at(1.9))  # caught up: on the goal


def test_a_saccade_runs_its_main_sequence_time_then_lands():
    start = state(fixation=at(0.0), gaze=gaze(), last_gaze_ns=0, last_advance_ns=0)
    s = an.advance(start, 0, at(10.0))
    assert abs(s.saccade.duration_ns - 43 * MS) <= 1_000 and s.saccade.t0_ns == 0
    mid = an.advance(s, 21 * MS, at(10.0))
    assert 3.0 < an._angle_deg(mid.fixation - EYE, at(0.0) - EYE) < 7.0 and mid.saccade is not None
    assert an.advance(s, 42 * MS, at(10.0)).saccade is not None
    landed = an.advance(s, 43 * MS, at(10.0))
    assert landed.saccade is None and np.allclose(landed.fixation, at(10.0)) and landed.last_advance_ns == 43 * MS
    drift = an.advance(s, 10 * MS, at(11.5))  # the goal drifts less than 2°: the same saccade ends there
    assert drift.saccade.t0_ns == 0 and np.allclose(drift.saccade.end, at(11.5))
    jump = an.advance(s, 10 * MS, at(12.1))  # 2° or more: a new saccade from where the eyes are
    assert jump.saccade.t0_ns == 10 * MS


def test_a_driven_avatar_drops_its_idle_schedule_and_blinks_end():
    s = state(fixation=at(0.0), gaze=gaze(), last_gaze_ns=0, next_idle_blink_ns=5, next_microsaccade_ns=5,
              idle_offset=(1.0, 1.0), blinks=(an.Blink(0, 100 * MS, Eyes.BOTH),))
    s = an.advance(s, 99 * MS, at(0.0))
    assert (s.next_idle_blink_ns, s.next_microsaccade_ns, s.idle_offset) == (None, None, (0.0, 0.0))
    assert len(s.blinks) == 1 and an.advance(s, 100 * MS, at(0.0)).blinks == ()


def test_an_idle_avatar_looks_at_its_idle_point():
    s = an.advance(state(fixation=at(30.0), last_advance_ns=0), 10**9, None)
    assert np.allclose(s.saccade.end, an.idle_point(EYE, np.eye(3), P, s.idle_offset))


def test_a_blink_closes_in_its_first_40_percent_and_opens_in_the_rest():
    b = an.Blink(1_000, 100 * MS, Eyes.BOTH)
    f = lambda t: an.blink_open_fraction(b, 1_000 + t, 0.4)  # noqa: E731
    assert f(-1) == 1.0 and f(0) == 1.0 and f(100 * MS) == 1.0 and f(100 * MS - 1) > 0.99
    assert f(40 * MS) == 0.0 and f(20 * MS) == pytest.approx(0.5) and f(70 * MS) == pytest.approx(0.5)
    assert f(10 * MS) == pytest.approx(1 - an.minimum_jerk(0.25))
    assert f(55 * MS) == pytest.approx(an.minimum_jerk(0.25))


def test_the_lid_follows_the_gaze_pitch_two_percent_a_degree_clamped():
    assert an.lid_follow(0.0, P) == 1.0 and an.lid_follow(5.0, P) == pytest.approx(1.1)
    assert an.lid_follow(-10.0, P) == pytest.approx(0.8)
    assert an.lid_follow(20.0, P) == 1.15 and an.lid_follow(-40.0, P) == 0.35
    down = state(fixation=EYE + an._direction(0, -10.0))
    assert an.gaze_pitch_deg(down) == pytest.approx(-10.0)
    assert an.gaze_pitch_deg(state(fixation=EYE + [0.0, 1.0, 1.0])) == pytest.approx(45.0)


def test_lid_weights_take_the_lower_of_openness_and_a_blink_per_eye():
    level = EYE + an._direction(0, 0) * 2.0
    s = state(fixation=level, openness=(0.9, 0.5), blinks=(an.Blink(0, 100 * MS, Eyes.LEFT),))
    left, right = an.lid_weights(s, 20 * MS)  # left mid-closing (0.5 open), right not blinking
    assert left == pytest.approx(0.5) and right == pytest.approx(0.5)
    left, right = an.lid_weights(s, 40 * MS)
    assert left == 0.0 and right == pytest.approx(0.5)
    both = dataclasses.replace(s, blinks=(an.Blink(0, 100 * MS, Eyes.BOTH), an.Blink(0, 200 * MS, Eyes.RIGHT)))
    assert an.lid_weights(both, 80 * MS) == pytest.approx((an.minimum_jerk(40 / 60) * 1.0, 0.0))
    up = dataclasses.replace(s, fixation=EYE + an._direction(0, 5.0), blinks=())
    assert an.lid_weights(up, 0) == pytest.approx((0.9 * 1.1, 0.5 * 1.1))


def test_eye_directions_pass_through_the_fixation_within_the_rotation_limits():
    centres = np.array([[0.03, 0.0, 0.0], [-0.03, 0.0, 0.0]])
    near = state(fixation=EYE + [0.0, 0.0, 0.5])
    d = an.eye_directions(near, centres)
    for i in range(2):
        to_fix = near.fixation - (EYE + centres[i])
        assert np.allclose(d[i], to_fix / np.linalg.norm(to_fix))
    for point, yaw, pitch in (([5.0, 0, 0.1], 45.0, 0.0), ([-5.0, 0, 0.1], -45.0, 0.0),
                              ([0, 5.0, 0.1], 0.0, 35.0), ([0, -5.0, 0.1], 0.0, -45.0)):
        d = an.eye_directions(state(fixation=EYE + np.asarray(point)), np.zeros((2, 3)))
        assert np.allclose(d[0], an._direction(yaw, pitch), atol=1e-3), point
    turned = state(head_rotation=rodrigues((0, 1, 0), 90), fixation=EYE + [2.0, 0.0, 0.0])
    assert np.allclose(an.eye_directions(turned, np.zeros((2, 3)))[0], [1.0, 0.0, 0.0])


def blink(count: int, eyes=Eyes.BOTH, duration_ms: int = 200) -> BlinkEvent:
    return BlinkEvent(0, duration_ms * MS, eyes, count)


def test_a_blink_plays_at_its_start_unless_that_is_more_than_a_second_from_its_arrival():
    assert an.MAX_BLINK_SKEW_NS == 10**9 and an.MAX_QUEUED_BLINKS == 8
    now = 5 * 10**9
    for start, played in ((now - 10**9, now - 10**9), (now + 10**9, now + 10**9), (now - 10**9 - 1, now),
                          (now + 10**9 + 1, now), (now, now)):
        s = an.on_blink(state(), blink(1, Eyes.LEFT, 150), start, now)
        assert s.blinks == (an.Blink(played, 150 * MS, Eyes.LEFT),), start


def test_blink_events_queue_by_start_the_newest_eight_and_a_duplicate_plays_once():
    s = state()
    starts = [900, 100, 500, 300, 700, 200, 800, 400, 600]
    for i, start in enumerate(starts):
        s = an.on_blink(s, blink(i + 1), start * MS, 1_000 * MS)
    assert [b.start_ns for b in s.blinks] == [t * MS for t in (200, 300, 400, 500, 600, 700, 800, 900)]
    again = an.on_blink(s, blink(9), 950 * MS, 1_001 * MS)
    assert again.blinks == s.blinks and again.ledger == s.ledger  # remembered, not replayed
    assert [c for c, _ in again.ledger.seen] == list(range(1, 10))


def test_a_gaze_sample_keeps_the_one_before_it_for_the_velocity():
    first = an.on_gaze(state(), gaze((0.1, 1.2, 2.0), count=4, lids=(0.7, 0.3)), 10 * MS)
    assert first.previous_gaze is None and first.last_gaze_ns == 10 * MS and first.openness == (0.7, 0.3)
    assert first.ledger.count == 4
    second = an.on_gaze(first, gaze((0.2, 1.2, 2.0), count=6), 30 * MS)
    fixation, at_ns = second.previous_gaze
    assert np.allclose(fixation, [0.1, 1.2, 2.0]) and at_ns == 10 * MS and second.last_gaze_ns == 30 * MS
    assert [c for c, _ in second.ledger.awaiting] == [5, 6]  # announced, waiting for their events
    orphan = an.on_gaze(state(gaze=gaze()), gaze(), 5)  # a gaze but no time of it: no previous sample
    assert orphan.previous_gaze is None


def test_advancing_drops_ended_blinks_keeps_the_newest_eight_and_expires_the_ledger():
    blinks = tuple(an.Blink(t * MS, 100 * MS, Eyes.BOTH) for t in range(10))
    s = state(fixation=at(0.0), gaze=gaze(), last_gaze_ns=0, last_advance_ns=0, blinks=blinks)
    kept = an.advance(s, 100 * MS, at(0.0)).blinks
    assert [b.start_ns for b in kept] == [t * MS for t in range(2, 10)]  # the first ended at 100 ms
    assert [b.start_ns for b in an.advance(s, 105 * MS, at(0.0)).blinks] == [t * MS for t in range(6, 10)]
    waiting = an.on_gaze(an.on_gaze(state(), gaze(count=1), 0), gaze(count=2), 0)
    s2 = dataclasses.replace(waiting, fixation=at(0.0), last_advance_ns=0)
    assert an.advance(s2, 10**9, at(0.0)).ledger.missed == 0
    assert an.advance(s2, 10**9 + 1, at(0.0)).ledger.missed == 1  # its event never came


def test_pursuit_moves_by_the_time_since_the_last_frame_and_the_first_frame_lands():
    start = state(fixation=at(0.0), gaze=gaze(), last_gaze_ns=0, last_advance_ns=50 * MS)
    assert an.advance(start, 50 * MS + 25 * MS, at(1.9)).fixation == pytest.approx(at(1.0))  # 40°/s · 25 ms
    first = dataclasses.replace(start, last_advance_ns=None)
    assert an.advance(first, 0, at(1.9)).fixation == pytest.approx(at(1.9))  # no frame before: on the goal


# Directions whose cosine comes out a hair beyond ±1 in floating point (opposite, or the same).
OPPOSED = np.array([-0.94, 0.51, 0.08])
ALIGNED = np.array([0.6, 0.8, 0.1])


def test_the_angle_between_directions_at_their_edges():
    x, y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0])
    assert an._angle_deg(x, y) == pytest.approx(90.0)
    # from 1e-9 m on a point has a direction; below it none, and the angle is 0
    assert an._angle_deg(x * 1e-9, y) == pytest.approx(90.0) and an._angle_deg(x, y * 1e-9 / 2) == pytest.approx(90.0)
    assert an._angle_deg(x * 0.9e-9, y) == 0.0 and an._angle_deg(x, np.zeros(3)) == 0.0
    assert an._angle_deg(np.zeros(3), y) == 0.0
    assert an._angle_deg(OPPOSED, -2 * OPPOSED) == pytest.approx(180.0)  # a cosine a hair below -1


def test_moving_between_points_as_seen_from_an_origin_at_its_edges():
    o = np.array([1.0, 1.0, 1.0])
    b = o + np.array([0.0, 1.0, 0.0])
    # a point at the origin has no direction: linearly
    assert np.allclose(an._slerp_point(o, o, b, 0.25), o + 0.25 * (b - o))
    assert np.allclose(an._slerp_point(o, b, o, 0.25), b + 0.25 * (o - b))
    # 1e-9 m from it, it has: the direction turns half-way while the distance goes half-way
    near, up, diagonal = np.array([1e-9, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    half = an._slerp_point(np.zeros(3), near, up, 0.5)
    assert np.allclose(half, (1e-9 + 0.5 * (1 - 1e-9)) * diagonal)
    half = an._slerp_point(np.zeros(3), up, near, 0.5)
    assert np.allclose(half, (1 + 0.5 * (1e-9 - 1)) * diagonal)
    # directions 1.5 µrad apart still turn by slerp (half-way: 0.75 µrad)
    turned = np.array([math.sin(1.5e-6), math.cos(1.5e-6), 0.0])
    mid = an._slerp_point(np.zeros(3), np.array([0.0, 1.0, 0.0]), turned, 0.5)
    assert math.atan2(mid[0], mid[1]) == pytest.approx(0.75e-6, rel=1e-6)
    # cosines a hair beyond ±1: the same direction, or opposite ones
    assert np.allclose(an._slerp_point(np.zeros(3), ALIGNED, 2 * ALIGNED, 0.5), 1.5 * ALIGNED)
    assert np.all(np.isfinite(an._slerp_point(np.zeros(3), OPPOSED, -2 * OPPOSED, 0.5)))


def test_a_saccade_profile_is_symmetric():
    # a bell-shaped velocity: as far along at τ as it has left to go at 1 − τ
    prof = an.saccade_profile(10.0, 45 * MS, P)
    assert np.allclose(prof + prof[::-1], 1.0, rtol=0, atol=1e-12)


def test_a_slow_fixation_is_carried_forward_late_in_a_session_too():
    s, goal = moving(t0_ms=5_000)  # two messages 20 ms apart, 5 s in
    assert np.allclose(an.extrapolate(s, goal, 5_020 * MS + 30 * MS), goal + [0.5 * 0.030, 0.0, 0.0])


def test_a_pursuit_just_under_pursuit_max_dps_is_carried_forward():
    # 2 m ahead, sideways at 2·tan(0.398°)/10 ms: 39.8°/s, 0.5 % under the 40°/s limit
    v = 2.0 * math.tan(math.radians(0.398)) / 0.01
    s, goal = moving(step=(v * 0.020, 0.0, 0.0))
    assert np.allclose(an.extrapolate(s, goal, 20 * MS + 30 * MS), goal + [v * 0.030, 0.0, 0.0])


def test_idle_behaviour_over_many_seeds_spreads_as_its_parameters_say():
    interval = an.MotionParams().spontaneous_blink_interval_s * 1e9
    firsts, angles = [], []
    for seed in range(400):
        s = an._idle(state(seed=seed), 1_000 * MS)
        firsts.append((s.next_idle_blink_ns - 1_000 * MS) / interval)
        jumped = an._idle(s, s.next_microsaccade_ns)  # the first micro-saccade, from the idle point
        angles.append(math.atan2(jumped.idle_offset[1], jumped.idle_offset[0]))
    # the first spontaneous blink 0.3 to 1.0 intervals away, over all of that range
    assert 0.3 <= min(firsts) < 0.35 and 0.95 < max(firsts) <= 1.0
    # micro-saccades go every way, evenly: each quarter of the circle a quarter of the time
    quarters = np.histogram(np.mod(angles, 2 * math.pi), bins=4, range=(0, 2 * math.pi))[0]
    assert quarters.min() > 70 and quarters.max() < 130


def test_the_lids_are_open_before_and_after_a_blink():
    blink = an.Blink(1_000 * MS, 200 * MS, Eyes.BOTH)
    for now in (0, 1_000 * MS - 1, 1_200 * MS, 1_300 * MS):
        assert an.blink_open_fraction(blink, now, 0.4) == 1.0
    assert an.blink_open_fraction(blink, 1_080 * MS, 0.4) == 0.0  # shut at the end of its closing


def test_the_first_frame_lands_on_the_goal_however_slow_the_pursuit():
    slow = dataclasses.replace(P, pursuit_max_dps=1.0)
    first = state(fixation=at(0.0), gaze=gaze(), last_gaze_ns=0, params=slow)
    assert an.advance(first, 0, at(1.9)).fixation == pytest.approx(at(1.9))  # no frame before: on the goal


def test_each_eye_looks_through_a_fixation_up_and_to_one_side():
    centres = np.array([[0.03, 0.0, 0.0], [-0.03, 0.0, 0.0]])
    looking = state(fixation=EYE + 2.0 * an._direction(20.0, 8.0))  # within the limits
    d = an.eye_directions(looking, centres)
    assert d.shape == (2, 3)  # one line of sight per eye
    for i in range(2):
        to_fix = looking.fixation - (EYE + centres[i])
        assert np.allclose(d[i], to_fix / np.linalg.norm(to_fix))


def test_a_saccade_has_landed_at_exactly_its_end():
    s = an.advance(state(fixation=at(0.0), gaze=gaze(), last_gaze_ns=0, last_advance_ns=0), 10 * MS, at(10.0))
    sac = s.saccade
    assert sac is not None
    landed = an.advance(s, sac.t0_ns + sac.duration_ns, at(10.0))
    assert landed.saccade is None and landed.fixation == pytest.approx(at(10.0))
