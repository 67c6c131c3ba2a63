import math

import numpy as np
import pytest

from gazelink.protocol.messages import TrackingState
from gazelink.sender.fixation import (FixationParams, FixationTracker, Movement, OneEuroFilter, OneEuroParams,
                                      angle_deg, direction_to, tracking_state)

S = 1_000_000_000
FPS = 30
FRAME = S // FPS


def yaw_pitch_dir(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """Gaze direction in the display frame (looking at the screen is -z)."""
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    return np.array([math.sin(y) * math.cos(p), math.sin(p), -math.cos(y) * math.cos(p)])


def test_one_euro_follows_the_published_recurrence():
    p = OneEuroParams(min_cutoff_hz=1.0, beta=0.5, d_cutoff_hz=2.0)
    f = OneEuroFilter(p)
    assert f.update(0, np.array([1.0]))[0] == 1.0  # the first sample passes through
    # by hand: Te = 0.1 s; dx = (3 - 1) / 0.1 = 20; a_d = 1 / (1 + 1 / (2π·2·0.1))
    te = 0.1
    a_d = 1.0 / (1.0 + 1.0 / (2 * math.pi * 2.0 * te))
    dx = a_d * 20.0
    cutoff = 1.0 + 0.5 * dx
    a = 1.0 / (1.0 + 1.0 / (2 * math.pi * cutoff * te))
    assert f.update(100_000_000, np.array([3.0]))[0] == pytest.approx(a * 3.0 + (1 - a) * 1.0)
    assert f.speed == pytest.approx(dx)
    # a repeated timestamp changes nothing
    assert f.update(100_000_000, np.array([50.0]))[0] == pytest.approx(a * 3.0 + (1 - a) * 1.0)


@pytest.mark.parametrize("speed", [5.0, 10.0, 30.0, 100.0, 300.0])
def test_one_euro_lags_a_ramp_by_at_most_one_frame(speed):
    f = OneEuroFilter()
    for i in range(120):
        x = np.array([speed * i / FPS, 0.0])
        y = f.update(i * FRAME, x)
    lag_frames = (x[0] - y[0]) / (speed / FPS)
    assert 0.0 <= lag_frames <= 1.0


def test_one_euro_slow_ramps_lag_more_frames_but_less_than_half_a_degree():
    f = OneEuroFilter()
    for speed in (0.5, 1.0, 2.0, 4.0):
        f.reset()
        for i in range(300):
            x = np.array([speed * i / FPS, 0.0])
            y = f.update(i * FRAME, x)
        assert x[0] - y[0] < 1.0 / (2 * math.pi * OneEuroParams().beta) < 0.45


@pytest.mark.parametrize("amplitude", [2.0, 5.0, 10.0, 20.0])
def test_one_euro_is_half_way_through_a_saccade_on_its_first_frame(amplitude):
    f = OneEuroFilter()
    for i in range(30):
        f.update(i * FRAME, np.zeros(2))
    y = f.update(30 * FRAME, np.array([amplitude, 0.0]))
    assert y[0] >= 0.5 * amplitude
    assert f.update(31 * FRAME, np.array([amplitude, 0.0]))[0] >= 0.75 * amplitude


def test_one_euro_halves_the_jitter_at_rest():
    rng = np.random.default_rng(4)
    f = OneEuroFilter()
    noise = rng.normal(0.0, 0.5, (3000, 2))
    out = np.array([f.update(i * FRAME, x) for i, x in enumerate(noise)])[60:]
    ratio = float(np.mean(out.std(axis=0)) / 0.5)
    assert ratio < 0.6
    # and a plain pass-through would not
    assert float(np.mean(noise[60:].std(axis=0)) / 0.5) > 0.9


def test_tracker_lags_a_pursuit_by_at_most_one_frame():
    tracker = FixationTracker()
    for i in range(90):
        raw = yaw_pitch_dir(20.0 * i / FPS - 15.0, 3.0)
        sample = tracker.update(i * FRAME, raw)
    assert angle_deg(sample.direction, raw) <= 20.0 / FPS


def saccade_trace(fps: int, rng: np.random.Generator, noise_deg: float):
    """Fixations of 0.8 s joined by minimum-jerk saccades (duration 2.2·A + 21 ms): yaw 0 → 10 → −5 → 3 °.
    Returns per-sample (t_ns, yaw, in_saccade) with noise on yaw and pitch."""
    fix_s, stops = 0.8, [0.0, 10.0, -5.0, 3.0]
    t, yaw, sac = [], [], []
    time = 0.0
    windows = []
    for a, b in zip(stops, stops[1:] + [None], strict=True):
        t_end = time + fix_s
        while time < t_end:
            t.append(time), yaw.append(a), sac.append(False)
            time += 1.0 / fps
        if b is None:
            break
        dur = (2.2 * abs(b - a) + 21.0) / 1000.0
        windows.append((t_end, t_end + dur))
        while time < t_end + dur:
            u = (time - t_end) / dur
            t.append(time), yaw.append(a + (b - a) * (10 * u**3 - 15 * u**4 + 6 * u**5)), sac.append(True)
            time += 1.0 / fps
    yaw = np.array(yaw) + rng.normal(0, noise_deg, len(yaw))
    pitch = rng.normal(0, noise_deg, len(yaw))
    return (np.array(t) * S).astype(np.int64), yaw, pitch, np.array(sac), windows


@pytest.mark.parametrize("fps", [30, 60])
def test_ivt_finds_each_saccade_and_holds_the_fixations(fps):
    rng = np.random.default_rng(9)
    t, yaw, pitch, _, windows = saccade_trace(fps, rng, noise_deg=0.4)
    tracker = FixationTracker()
    labels = [tracker.update(int(ti), yaw_pitch_dir(y, p)).movement for ti, y, p in zip(t, yaw, pitch, strict=True)]
    labels = np.array([m.value for m in labels])
    frame = 1.0 / fps
    in_window = np.zeros(len(t), bool)
    for start, end in windows:
        # every saccade is labelled within its span (plus one frame: the filter's delay)
        near = (t >= start * S) & (t <= (end + frame) * S + 1)
        assert np.any(labels[near] == "saccade"), (start, end)
        in_window |= (t >= start * S) & (t <= (end + 2 * frame) * S + 1)
    # outside the saccades (and their settling frame) nothing is a saccade
    assert not np.any(labels[~in_window] == "saccade")
    # after the minimum fixation duration (+ the filter's settling), the rest is labelled fixation
    settled = ~in_window.copy()
    for _, end in windows:
        settled &= ~((t > end * S) & (t < (end + 0.06 + 3 * frame) * S))
    settled[: int(0.06 * fps) + 2] = False
    assert np.mean(labels[settled] == "fixation") >= 0.98


def test_min_fixation_duration_and_pending():
    params = FixationParams(min_fixation_ns=100_000_000)
    tracker = FixationTracker(params)
    out = [tracker.update(i * 40_000_000, yaw_pitch_dir(0.0, 0.0)).movement for i in range(6)]
    # t = 0, 40, 80 ms pending; from 120 ms on a fixation
    assert out == [Movement.PENDING] * 3 + [Movement.FIXATION] * 3


def test_tracking_state_mapping():
    assert tracking_state(False, Movement.FIXATION) is TrackingState.LOST
    assert tracking_state(True, None) is TrackingState.TRACKING
    assert tracking_state(True, Movement.PENDING) is TrackingState.TRACKING
    assert tracking_state(True, Movement.FIXATION) is TrackingState.FIXATION
    assert tracking_state(True, Movement.SACCADE) is TrackingState.SACCADE


def test_confidence_falls_with_jitter_and_quality_and_is_zero_when_lost():
    def steady(noise: float, quality: float = 1.0) -> float:
        rng = np.random.default_rng(1)
        tracker = FixationTracker()
        for i in range(60):
            s = tracker.update(i * FRAME, yaw_pitch_dir(*rng.normal(0, noise, 2)), quality=quality)
        return s.confidence

    quiet, noisy = steady(0.1), steady(1.5)
    assert quiet > 0.95 and noisy < 0.7
    assert steady(0.1, quality=0.5) == pytest.approx(quiet * 0.5)
    tracker = FixationTracker()
    for i in range(10):
        tracker.update(i * FRAME, yaw_pitch_dir(0, 0))
    lost = tracker.update(10 * FRAME, None, face_found=False)
    assert lost.state is TrackingState.LOST and lost.confidence == 0.0


def test_a_blink_holds_the_gaze_and_fades_its_confidence():
    tracker = FixationTracker()
    for i in range(30):
        last = tracker.update(i * FRAME, yaw_pitch_dir(5.0, 0.0))
    held = [tracker.update((30 + k) * FRAME, None) for k in range(6)]
    assert all(h.state is TrackingState.TRACKING for h in held)
    assert all(np.allclose(h.direction, last.direction) for h in held)
    assert 0 < held[-1].confidence < held[0].confidence <= last.confidence
    # same gaze after the blink: no saccade, and still a fixation
    after = tracker.update(36 * FRAME, yaw_pitch_dir(5.0, 0.0))
    assert after.movement is Movement.FIXATION


def test_after_a_long_loss_the_filter_starts_afresh():
    tracker = FixationTracker()
    for i in range(30):
        tracker.update(i * FRAME, yaw_pitch_dir(0.0, 0.0))
    for i in range(30, 90):
        tracker.update(i * FRAME, None, face_found=False)
    back = tracker.update(90 * FRAME, yaw_pitch_dir(15.0, 0.0))
    assert angle_deg(back.direction, yaw_pitch_dir(15.0, 0.0)) < 1e-6


def test_direction_helpers():
    eye = np.array([0.0, 0.05, 0.65])
    d = direction_to(np.array([0.0, 0.05, 0.0]), eye)
    np.testing.assert_allclose(d, [0.0, 0.0, -1.0])
    assert angle_deg(yaw_pitch_dir(0, 0), yaw_pitch_dir(3.0, 0)) == pytest.approx(3.0)
    assert angle_deg(d, d) == 0.0
    with pytest.raises(ValueError):
        direction_to(eye, eye)


def test_bad_params_are_refused():
    with pytest.raises(ValueError):
        OneEuroParams(min_cutoff_hz=0.0)
    with pytest.raises(ValueError):
        FixationParams(saccade_deg_s=-1.0)
