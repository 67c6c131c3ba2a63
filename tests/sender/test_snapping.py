import math
from itertools import pairwise

import numpy as np
import pytest

from gazelink.sender.snapping import SnapParams, TargetSnapper, degrees_to_metres

VIEWER_M = 0.65
#: A 3° estimator at the viewer's distance: ~3.4 cm on the screen.
RADIUS = degrees_to_metres(3.0, VIEWER_M)
EYES_B = (0.05, 0.02)
EYES_C = (-0.2, 0.0)


def gaze_noise(n: int, radius: float, rng: np.random.Generator, correlation: float = 0.8) -> np.ndarray:
    """2-D estimator error whose radius is under `radius` 95 % of the time (Rayleigh: σ = r / 2.448),
    correlated from frame to frame as a filtered estimate is (AR(1))."""
    sigma = radius / math.sqrt(-2.0 * math.log(0.05))
    white = rng.normal(0.0, sigma * math.sqrt(1 - correlation**2), (n, 2))
    out = np.empty((n, 2))
    out[0] = rng.normal(0.0, sigma, 2)
    for i in range(1, n):
        out[i] = correlation * out[i - 1] + white[i]
    return out


def run(snapper: TargetSnapper, gaze: np.ndarray, targets=None, radius: float = RADIUS) -> list[str]:
    targets = targets if targets is not None else {"b": EYES_B, "c": EYES_C}
    return [snapper.update(g, targets, radius).target for g in gaze]


def test_the_noise_model_is_inside_the_error_radius_95_percent_of_the_time():
    err = gaze_noise(20000, RADIUS, np.random.default_rng(0))
    assert np.mean(np.linalg.norm(err, axis=1) <= RADIUS) == pytest.approx(0.95, abs=0.01)


def test_looking_at_a_remote_face_snaps_in_at_least_95_percent_of_frames():
    rng = np.random.default_rng(1)
    gaze = np.asarray(EYES_B) + gaze_noise(1800, RADIUS, rng)  # a minute at 30 fps
    snapped = np.array(run(TargetSnapper(), gaze)) == "b"
    assert snapped.mean() >= 0.95
    assert snapped[5:].mean() >= 0.99  # the hysteresis keeps it through the 5 % outliers


def test_looking_10_cm_away_snaps_in_at_most_2_percent_of_frames():
    rng = np.random.default_rng(2)
    for angle in np.linspace(0, 2 * math.pi, 8, endpoint=False):
        away = np.asarray(EYES_B) + 0.10 * np.array([math.cos(angle), math.sin(angle)])
        if np.linalg.norm(away - np.asarray(EYES_C)) < 0.12:
            continue  # that direction looks at the other participant
        gaze = away + gaze_noise(900, RADIUS, rng)
        assert np.mean(np.array(run(TargetSnapper(), gaze)) == "b") <= 0.02


def test_a_gaze_wobbling_at_the_edge_does_not_flicker():
    rng = np.random.default_rng(3)
    n = 600
    # at the snap radius coming from outside, and at the release radius coming from the target;
    # a fast wobble (a few frames) and a slow one (a second)
    for r, start in ((RADIUS, 3.0 * RADIUS), (1.5 * RADIUS, 0.0)):
        for step in (2.1, 0.2):
            wobble = r * (1.0 + 0.08 * np.sin(np.arange(n) * step) + rng.normal(0, 0.02, n))
            wobble[:10] = start
            gaze = np.asarray(EYES_B) + np.column_stack([wobble, np.zeros(n)])
            targets = run(TargetSnapper(), gaze, targets={"b": EYES_B})
            changes = sum(a != b for a, b in pairwise(targets))
            assert changes <= 1, (r, step)
    # without hysteresis the same wobble flickers all the time
    plain = TargetSnapper(SnapParams(release_factor=1.0, release_frames=1))
    wobble = RADIUS * (1.0 + 0.08 * np.sin(np.arange(n) * 2.1))
    targets = run(plain, np.asarray(EYES_B) + np.column_stack([wobble, np.zeros(n)]), targets={"b": EYES_B})
    assert sum(a != b for a, b in pairwise(targets)) > 100


def test_release_after_n_frames_beyond_the_larger_radius():
    snapper = TargetSnapper(SnapParams(release_frames=3))
    b = np.asarray(EYES_B)
    assert snapper.update(b, {"b": EYES_B}, RADIUS).target == "b"
    between = b + [1.3 * RADIUS, 0.0]  # outside the snap radius, inside the release one
    assert [snapper.update(between, {"b": EYES_B}, RADIUS).target for _ in range(10)] == ["b"] * 10
    beyond = b + [1.6 * RADIUS, 0.0]
    assert [snapper.update(beyond, {"b": EYES_B}, RADIUS).target for _ in range(4)] == ["b", "b", "", ""]
    # and it does not snap back from between the radii
    assert snapper.update(between, {"b": EYES_B}, RADIUS).target == ""


def test_the_result_is_the_target_point_when_snapped_and_the_gaze_otherwise():
    snapper = TargetSnapper()
    near = (EYES_B[0] + 0.01, EYES_B[1])
    result = snapper.update(near, {"b": EYES_B}, RADIUS)
    assert result.target == "b" and result.point == EYES_B and result.distance_m == pytest.approx(0.01)
    snapper.reset()
    far = (0.25, -0.1)
    result = snapper.update(far, {"b": EYES_B}, RADIUS)
    assert result.target == "" and result.point == far and math.isnan(result.distance_m)


def test_nearest_wins_and_looking_at_someone_else_switches_at_once():
    snapper = TargetSnapper()
    close = {"b": (0.0, 0.0), "c": (0.03, 0.0)}
    assert snapper.update((0.02, 0.0), close, RADIUS).target == "c"
    two = {"b": EYES_B, "c": EYES_C}
    snapper.reset()
    assert snapper.update(EYES_B, two, RADIUS).target == "b"
    assert snapper.update(EYES_C, two, RADIUS).target == "c"


def test_a_blink_keeps_the_target_for_a_while_and_a_vanished_target_is_dropped():
    snapper = TargetSnapper(SnapParams(hold_frames=5))
    assert snapper.update(EYES_B, {"b": EYES_B}, RADIUS).target == "b"
    held = [snapper.update(None, {"b": EYES_B}, RADIUS) for _ in range(7)]
    assert [h.target for h in held] == ["b"] * 5 + ["", ""]
    assert held[0].point == EYES_B
    assert snapper.update(EYES_B, {"b": EYES_B}, RADIUS).target == "b"
    assert snapper.update(EYES_B, {}, RADIUS).target == ""


def test_acquire_frames_and_radius_limits():
    snapper = TargetSnapper(SnapParams(acquire_frames=3))
    assert [snapper.update(EYES_B, {"b": EYES_B}, RADIUS).target for _ in range(4)] == ["", "", "b", "b"]
    # a tiny or absurd error radius is clamped: 1 cm at least, 15 cm at most
    tiny = TargetSnapper()
    assert tiny.update((EYES_B[0] + 0.009, EYES_B[1]), {"b": EYES_B}, 1e-6).target == "b"
    huge = TargetSnapper()
    assert huge.update((EYES_B[0] + 0.2, EYES_B[1]), {"b": EYES_B}, 5.0).target == ""
    assert huge.update((EYES_B[0] + 0.14, EYES_B[1]), {"b": EYES_B}, float("nan")).target == "b"


def test_degrees_to_metres():
    assert degrees_to_metres(3.0, 0.65) == pytest.approx(0.65 * math.tan(math.radians(3.0)))


def test_bad_params_are_refused():
    with pytest.raises(ValueError):
        SnapParams(snap_factor=2.0, release_factor=1.5)
    with pytest.raises(ValueError):
        SnapParams(release_frames=0)
