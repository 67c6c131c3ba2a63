"""Gaze filtering and I-VT at their edges: the tuned defaults, the saccade threshold and the
velocity window on gaze whose speed is known exactly (a filter that passes the signal through),
each bound on both sides, the confidence and the hold (each one a mutant the other fixation tests
let through, bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gazelink.protocol.messages import TrackingState
from gazelink.sender import fixation as fx

MS = 1_000_000
#: A One Euro filter whose cutoff is so high that it passes its input through (to 1e-9 degrees).
THROUGH = fx.OneEuroParams(min_cutoff_hz=1e12, beta=0.0)


def yaw(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([math.sin(a), 0.0, -math.cos(a)])


def run(params: fx.FixationParams, samples) -> list[fx.GazeSample]:
    tracker = fx.FixationTracker(params)
    return [tracker.update(t, d) for t, d in samples]


def test_the_tuned_defaults():
    assert dataclasses.asdict(fx.OneEuroParams()) == {"min_cutoff_hz": 1.0, "beta": 0.38, "d_cutoff_hz": 1.0}
    p = fx.FixationParams()
    assert (p.saccade_deg_s, p.min_fixation_ns, p.velocity_window_ns) == (60.0, 60 * MS, 30 * MS)
    assert (p.residual_scale_deg, p.residual_window_ns, p.hold_ns) == (1.0, 500 * MS, 1_000 * MS)
    assert p.filter == fx.OneEuroParams() and fx.FixationTracker().params == p
    assert fx.OneEuroFilter().params == fx.OneEuroParams()
    assert fx.DEG_PER_RAD == 180.0 / math.pi and fx.S == 10**9


@pytest.mark.parametrize("kw", [{"min_cutoff_hz": 0.0}, {"d_cutoff_hz": 0.0}, {"beta": -0.01}])
def test_one_euro_refuses_a_cutoff_not_positive_or_a_negative_beta(kw):
    with pytest.raises(ValueError, match=r"^cutoffs must be positive and beta non-negative$"):
        fx.OneEuroParams(**kw)


def test_one_euro_accepts_beta_zero():
    assert fx.OneEuroParams(beta=0.0).beta == 0.0


def test_alpha_of_a_one_second_time_constant():
    assert fx._alpha(1.0 / (2.0 * math.pi), 1.0) == pytest.approx(0.5)
    assert fx._alpha(1.0 / (2.0 * math.pi), 3.0) == pytest.approx(0.75)


def test_one_euro_one_step_by_hand():
    f = fx.OneEuroFilter()
    assert f.speed == 0.0 and f.value is None
    first = f.update(0, np.array([0.0, 0.0]))
    assert np.array_equal(first, [0.0, 0.0]) and f.speed == 0.0
    out = f.update(100 * MS, np.array([3.0, 4.0]))  # speed 50 units/s
    a_d = fx._alpha(1.0, 0.1)
    speed = a_d * 50.0
    a = fx._alpha(1.0 + 0.38 * speed, 0.1)
    assert f.speed == pytest.approx(speed) and np.allclose(out, [3.0 * a, 4.0 * a])
    held = f.value
    held[0] = 99.0  # a copy
    assert np.allclose(f.value, out)
    assert np.allclose(f.update(100 * MS, np.array([9.0, 9.0])), out)  # a repeated time: nothing learned
    assert np.allclose(f.update(50 * MS, np.array([9.0, 9.0])), out)  # nor from an earlier one
    f.reset()
    assert f.value is None and f.speed == 0.0


def test_unit_and_angle_helpers():
    assert np.allclose(fx.unit(np.array([0.0, 3.0, 4.0])), [0.0, 0.6, 0.8])
    assert np.allclose(fx.unit(np.array([1e-11, 0.0, 0.0])), [1.0, 0.0, 0.0])
    for bad in ([0.0, 0.0, 0.0], [1e-13, 0.0, 0.0], [math.inf, 0.0, 0.0], [math.nan, 1.0, 0.0]):
        with pytest.raises(ValueError, match=r"^a gaze direction must be a finite, non-zero vector$"):
            fx.unit(np.array(bad))
    assert fx.angle_deg(yaw(0), yaw(90)) == pytest.approx(90.0)
    assert fx.angle_deg(yaw(0), yaw(180)) == pytest.approx(180.0)
    assert fx.angle_deg(yaw(0), yaw(0.001)) == pytest.approx(0.001, rel=1e-6)
    assert np.allclose(fx.direction_to(np.array([1.0, 2.0, 0.0]), np.array([1.0, 0.0, 0.0])), [0.0, 1.0, 0.0])


@pytest.mark.parametrize("kw", [{"saccade_deg_s": 0.0}, {"min_fixation_ns": -1}, {"velocity_window_ns": -1}])
def test_fixation_params_refuse_a_threshold_or_duration_out_of_range(kw):
    with pytest.raises(ValueError, match=r"^saccade_deg_s must be positive, min_fixation_ns and velocity_window_ns "
                                         r"not negative$"):
        fx.FixationParams(**kw)


@pytest.mark.parametrize("kw", [{"residual_scale_deg": 0.0}, {"residual_window_ns": 0}, {"hold_ns": 0}])
def test_fixation_params_refuse_a_jitter_scale_window_or_hold_not_positive(kw):
    with pytest.raises(ValueError, match=r"^residual_scale_deg, residual_window_ns and hold_ns must be positive$"):
        fx.FixationParams(**kw)


def test_zero_durations_are_allowed():
    p = fx.FixationParams(min_fixation_ns=0, velocity_window_ns=0)
    assert (p.min_fixation_ns, p.velocity_window_ns) == (0, 0)


def test_the_smallest_thresholds_and_windows_are_allowed():
    p = fx.FixationParams(saccade_deg_s=0.5, residual_scale_deg=0.5, residual_window_ns=1, hold_ns=1)
    assert (p.saccade_deg_s, p.residual_scale_deg, p.residual_window_ns, p.hold_ns) == (0.5, 0.5, 1, 1)


@pytest.mark.parametrize("speed,movement", [(59.0, fx.Movement.PENDING), (61.0, fx.Movement.SACCADE)])
def test_the_saccade_threshold_is_60_degrees_a_second(speed, movement):
    """A gaze turning at a constant, known speed, sampled every 10 ms."""
    out = run(fx.FixationParams(filter=THROUGH, min_fixation_ns=10**12),
              [(i * 10 * MS, yaw(speed * i * 0.010)) for i in range(8)])
    assert out[0].speed_deg_s == 0.0 and out[0].movement is fx.Movement.PENDING
    assert [s.speed_deg_s for s in out[1:]] == pytest.approx([speed] * 7, rel=1e-6)
    assert [s.movement for s in out[1:]] == [movement] * 7


def test_a_speed_at_the_threshold_is_a_saccade():
    samples = [(0, yaw(0.0)), (20 * MS, yaw(1.0))]
    speed = run(fx.FixationParams(filter=THROUGH), samples)[1].speed_deg_s
    assert speed == pytest.approx(50.0)
    at = run(fx.FixationParams(filter=THROUGH, saccade_deg_s=speed), samples)[1]
    assert at.movement is fx.Movement.SACCADE and at.state is TrackingState.SACCADE


def test_the_speed_is_measured_over_at_least_30_ms():
    """At 100 frames a second, a 1° step is 100°/s sample to sample but 33°/s over the 30 ms
    window: a fixation's jitter, not a saccade."""
    samples = [(i * 10 * MS, yaw(0.0 if i < 4 else 1.0)) for i in range(10)]
    out = run(fx.FixationParams(filter=THROUGH), samples)
    assert out[4].speed_deg_s == pytest.approx(1.0 / 0.030)
    assert all(s.movement is not fx.Movement.SACCADE for s in out)
    assert out[5].speed_deg_s == pytest.approx(1.0 / 0.030) and out[7].speed_deg_s == pytest.approx(0.0, abs=1e-6)
    early = run(fx.FixationParams(filter=THROUGH), samples[:3])  # before 30 ms have passed: the oldest sample
    assert early[2].speed_deg_s == 0.0
    sample_to_sample = run(fx.FixationParams(filter=THROUGH, velocity_window_ns=0), samples)
    assert sample_to_sample[4].speed_deg_s == pytest.approx(100.0)
    assert sample_to_sample[4].movement is fx.Movement.SACCADE


def test_a_fixation_begins_once_the_slow_run_has_lasted_60_ms():
    out = run(fx.FixationParams(filter=THROUGH), [(t * MS, yaw(0.0)) for t in (0, 20, 40, 59, 60, 61)])
    assert [s.movement for s in out] == [fx.Movement.PENDING] * 4 + [fx.Movement.FIXATION] * 2
    assert [s.state for s in out] == [TrackingState.TRACKING] * 4 + [TrackingState.FIXATION] * 2
    assert run(fx.FixationParams(min_fixation_ns=0), [(0, yaw(0.0))])[0].movement is fx.Movement.PENDING
    # a saccade ends the slow run; the next one counts from its own first sample (139 ms)
    times = (0, 60, 70, 80, 139, 198, 199)
    again = run(fx.FixationParams(filter=THROUGH), [(t * MS, yaw(0.0 if t < 70 else 10.0)) for t in times])
    m = fx.Movement
    assert [s.movement for s in again] == [m.PENDING, m.FIXATION, m.SACCADE, m.SACCADE, m.PENDING, m.PENDING,
                                           m.FIXATION]


def test_confidence_is_quality_over_one_plus_squared_jitter():
    tracker = fx.FixationTracker(fx.FixationParams(filter=THROUGH))
    assert tracker.update(0, yaw(0.0), quality=0.8).confidence == pytest.approx(0.8)  # no jitter yet
    assert tracker.jitter_deg == 0.0
    tracker = fx.FixationTracker()  # the real filter: a 1° step leaves a residual
    tracker.update(0, yaw(0.0))
    s = tracker.update(500 * MS, yaw(1.0), quality=0.8)
    residual = fx.angle_deg(yaw(1.0), s.direction)
    rms2 = (1.0 - math.exp(-1.0)) * residual**2  # one window's time constant
    assert tracker.jitter_deg == pytest.approx(math.sqrt(rms2))
    assert s.confidence == pytest.approx(0.8 / (1.0 + rms2))
    for quality, q in ((2.0, 1.0), (-1.0, 0.0), (math.nan, 0.0)):
        assert tracker.update(600 * MS, yaw(1.0), quality=quality).confidence <= q + 1e-12
    assert tracker.update(700 * MS, yaw(1.0), quality=math.nan).confidence == 0.0


def test_a_saccade_adds_no_jitter():
    tracker = fx.FixationTracker(fx.FixationParams(filter=fx.OneEuroParams(min_cutoff_hz=0.5)))
    tracker.update(0, yaw(0.0))
    s = tracker.update(20 * MS, yaw(10.0))
    assert s.movement is fx.Movement.SACCADE and tracker.jitter_deg == 0.0


def test_a_hold_fades_the_confidence_linearly_over_a_second():
    tracker = fx.FixationTracker(fx.FixationParams(filter=THROUGH))
    assert tracker.update(0, None).direction is None  # nothing to hold yet
    assert tracker.update(0, None).state is TrackingState.TRACKING
    first = tracker.update(0, yaw(3.0), quality=0.9)
    half = tracker.update(500 * MS, None)
    assert half.state is TrackingState.TRACKING and half.movement is None and half.speed_deg_s == 0.0
    assert half.confidence == pytest.approx(first.confidence * 0.5) and np.allclose(half.direction, yaw(3.0))
    assert tracker.update(1_000 * MS, None).confidence == 0.0 and tracker.update(3_000 * MS, None).confidence == 0.0
    lost = tracker.update(500 * MS, yaw(3.0), face_found=False)
    assert lost.state is TrackingState.LOST and lost.confidence == 0.0 and np.allclose(lost.direction, yaw(3.0))


def test_the_filter_starts_afresh_only_after_more_than_the_hold():
    def after(gap_ns: int) -> fx.GazeSample:
        tracker = fx.FixationTracker(fx.FixationParams(filter=fx.OneEuroParams()))
        tracker.update(0, yaw(0.0))
        return tracker.update(gap_ns, yaw(20.0))

    fresh = after(1_000 * MS + 1)
    assert np.allclose(fresh.direction, yaw(20.0)) and fresh.speed_deg_s == 0.0
    kept = after(1_000 * MS)
    assert not np.allclose(kept.direction, yaw(20.0)) and kept.speed_deg_s > 0.0


def test_settings_and_samples_are_frozen():
    for cls in (fx.OneEuroParams, fx.FixationParams, fx.GazeSample):
        assert cls.__dataclass_params__.frozen, cls
    with pytest.raises(dataclasses.FrozenInstanceError):
        fx.OneEuroParams().beta = 1.0  # type: ignore[misc]


def test_the_movement_labels():
    assert [m.value for m in fx.Movement] == ["fixation", "saccade", "pending"]


def test_unit_accepts_a_vector_of_exactly_the_smallest_length():
    assert np.array_equal(fx.unit(np.array([1e-12, 0.0, 0.0])), [1.0, 0.0, 0.0])
    assert np.array_equal(fx.unit(np.array([0.0, 1.5e-12, 0.0])), [0.0, 1.0, 0.0])


def test_a_repeated_timestamp_adds_no_speed_and_no_jitter():
    # a residual time constant of 1 ns: any time that passed would replace the jitter estimate at once
    tracker = fx.FixationTracker(fx.FixationParams(residual_window_ns=1))
    tracker.update(0, yaw(0.0))
    tracker.update(100 * MS, yaw(2.0))
    jitter = tracker.jitter_deg
    assert jitter > 0.1
    tracker.update(100 * MS, yaw(0.0))
    assert tracker.jitter_deg == jitter
    # the first sample repeated: no time has passed to measure a speed over
    twice = fx.FixationTracker()
    twice.update(0, yaw(0.0))
    assert twice.update(0, yaw(3.0)).speed_deg_s == 0.0


def test_the_jitter_scale_halves_the_confidence_at_its_own_value():
    for scale in (0.5, 2.0):
        tracker = fx.FixationTracker(fx.FixationParams(residual_scale_deg=scale))
        tracker.update(0, yaw(0.0))
        s = tracker.update(500 * MS, yaw(1.0))
        assert s.confidence == pytest.approx(1.0 / (1.0 + (tracker.jitter_deg / scale) ** 2))
        assert 0.0 < s.confidence < 1.0 and tracker.jitter_deg > 0.05


def test_without_a_face_or_before_any_gaze_the_sample_is_still():
    tracker = fx.FixationTracker()
    for face in (True, False):
        s = tracker.update(0, None, face_found=face)
        assert s.speed_deg_s == 0.0 and s.movement is None and s.confidence == 0.0 and s.direction is None
    tracker.update(0, yaw(5.0))
    lost = tracker.update(10 * MS, yaw(5.0), face_found=False)
    assert lost.speed_deg_s == 0.0 and lost.state is TrackingState.LOST
