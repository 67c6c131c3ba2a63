import math

import numpy as np
import pytest

from gazelink.sender.lids import (OpenWidth, FACE_MESH_EYES, IRIS_CONTOUR, EyeContour, LidEstimator, LidNormaliser,
                                  LidParams, aspect_ratio, contour_from_landmarks)

S = 1_000_000_000
FRAME = S // 30

# The order of the iris model's first 16 eye-contour points, as face-mesh indices (right eye).
IRIS_ORDER_RIGHT = (33, 7, 163, 144, 145, 153, 154, 155, 133, 246, 161, 160, 159, 158, 157, 173)
IRIS_ORDER_LEFT = (263, 249, 390, 373, 374, 380, 381, 382, 362, 466, 388, 387, 386, 385, 384, 398)


def eye(openness: float, width: float = 60.0, height: float = 20.0, centre=(320.0, 240.0),
        roll_deg: float = 0.0, mirrored: bool = False) -> EyeContour:
    """An almond eye in image pixels (y down): lids are sine arcs over 7 points between the corners,
    upper lid 2/3 of the opening, lower 1/3."""
    s = np.linspace(0.0, 1.0, 9)[1:-1]
    x = (s - 0.5) * width
    bulge = np.sin(np.pi * s) * height * openness
    upper = np.column_stack([x, -bulge * 2 / 3])
    lower = np.column_stack([x, bulge / 3])
    outer, inner = np.array([-width / 2, 0.0]), np.array([width / 2, 0.0])
    if mirrored:  # the other eye: outer corner on the image's other side
        upper, lower, outer, inner = upper * [-1, 1], lower * [-1, 1], outer * [-1, 1], inner * [-1, 1]
    c, s_ = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    rot = np.array([[c, -s_], [s_, c]])
    move = lambda p: p @ rot.T + np.asarray(centre)  # noqa: E731
    return EyeContour(move(upper), move(lower), move(outer), move(inner))


def expected_ratio(openness: float, width: float = 60.0, height: float = 20.0) -> float:
    s = np.linspace(0.0, 1.0, 9)[1:-1]
    return float(np.mean(np.sin(np.pi * s))) * height * openness / width


def test_aspect_ratio_is_the_mean_lid_gap_over_the_width():
    for o in (1.0, 0.6, 0.25):
        assert aspect_ratio(eye(o)) == pytest.approx(expected_ratio(o), rel=1e-9)


def test_aspect_ratio_ignores_position_size_roll_and_which_side_the_outer_corner_is():
    ref = aspect_ratio(eye(0.8))
    for kwargs in ({"width": 120.0, "height": 40.0}, {"centre": (10.0, 470.0)}, {"roll_deg": 25.0},
                   {"roll_deg": -30.0, "mirrored": True}, {"mirrored": True}):
        assert aspect_ratio(eye(0.8, **kwargs)) == pytest.approx(ref, rel=1e-9), kwargs


def test_closed_or_crossed_lids_give_zero_and_degenerate_contours_nan():
    assert aspect_ratio(eye(0.0)) == 0.0
    crossed = eye(0.3)
    assert aspect_ratio(EyeContour(crossed.lower, crossed.upper, crossed.outer, crossed.inner)) == 0.0
    e = eye(1.0)
    assert math.isnan(aspect_ratio(EyeContour(e.upper, e.lower, e.outer, e.outer)))
    bad = e.upper.copy()
    bad[3, 1] = np.nan
    assert math.isnan(aspect_ratio(EyeContour(bad, e.lower, e.outer, e.inner)))


def test_face_mesh_indices_pick_the_right_points_and_agree_with_the_iris_model_order():
    right, left = eye(1.0, centre=(250.0, 240.0)), eye(1.0, centre=(390.0, 240.0), mirrored=True)
    mesh = np.zeros((468, 3))
    for contour, idx in ((right, FACE_MESH_EYES["right"]), (left, FACE_MESH_EYES["left"])):
        mesh[list(idx.upper), :2] = contour.upper
        mesh[list(idx.lower), :2] = contour.lower
        mesh[idx.outer, :2], mesh[idx.inner, :2] = contour.outer, contour.inner
    for side, contour in (("right", right), ("left", left)):
        picked = contour_from_landmarks(mesh, FACE_MESH_EYES[side])
        assert aspect_ratio(picked) == pytest.approx(aspect_ratio(contour))
        np.testing.assert_allclose(picked.upper, contour.upper)
    # the iris model's 16 contour points, in its order, select the same face-mesh points
    for side, order in (("right", IRIS_ORDER_RIGHT), ("left", IRIS_ORDER_LEFT)):
        mesh_idx = FACE_MESH_EYES[side]
        assert order[IRIS_CONTOUR.outer] == mesh_idx.outer and order[IRIS_CONTOUR.inner] == mesh_idx.inner
        assert tuple(order[i] for i in IRIS_CONTOUR.upper) == mesh_idx.upper
        assert tuple(order[i] for i in IRIS_CONTOUR.lower) == mesh_idx.lower
        iris_points = mesh[list(order), :2]
        assert aspect_ratio(contour_from_landmarks(iris_points, IRIS_CONTOUR)) == pytest.approx(
            aspect_ratio(right if side == "right" else left))


def stream_with_blinks(open_ratio: float, seconds: float, rng: np.random.Generator):
    """(t_ns, raw ratio) at 30 fps: open eye with 3 % noise, a 0.2 s blink every ~3 s."""
    n = int(seconds * 30)
    t = np.arange(n) * FRAME
    ratio = open_ratio * (1.0 + rng.normal(0.0, 0.03, n))
    for start in np.arange(1.0, seconds, 3.0) + rng.uniform(-0.5, 0.5, len(np.arange(1.0, seconds, 3.0))):
        i0 = int(start * 30)
        ratio[i0:i0 + 6] = open_ratio * np.array([0.6, 0.15, 0.02, 0.1, 0.4, 0.8])[: len(ratio[i0:i0 + 6])]
    return t, ratio


@pytest.mark.parametrize("open_ratio", [0.16, 0.25, 0.36])
def test_per_user_normalisation_makes_this_users_open_eye_one(open_ratio):
    rng = np.random.default_rng(1)
    norm = LidNormaliser()
    t, ratio = stream_with_blinks(open_ratio, 30.0, rng)
    out = np.array([norm.update(int(ti), float(r)) for ti, r in zip(t, ratio, strict=True)])
    # the 90th percentile of a 3 %-noisy open eye sits ~4 % above its mean
    assert norm.open_ratio == pytest.approx(open_ratio, rel=0.07)
    later = t > 5 * S
    open_frames = later & (ratio > 0.9 * open_ratio)
    assert 0.9 < np.median(out[open_frames]) <= 1.0
    assert norm.update(int(t[-1] + FRAME), 0.5 * open_ratio) == pytest.approx(0.5, abs=0.05)
    assert norm.update(int(t[-1] + 2 * FRAME), 0.0) == 0.0


def test_before_warm_up_the_prior_is_the_reference():
    params = LidParams(prior_open_ratio=0.25, min_samples=15)
    norm = LidNormaliser(params)
    assert norm.update(0, 0.125) == pytest.approx(0.5)
    assert norm.open_ratio == 0.25


def test_a_long_closure_does_not_make_closed_look_open():
    norm = LidNormaliser(LidParams(window_ns=10 * S))
    t = 0
    for _ in range(300):  # 10 s open
        norm.update(t, 0.3)
        t += FRAME
    closed = []
    for _ in range(900):  # 30 s with the eyes shut: three whole windows
        closed.append(norm.update(t, 0.02))
        t += FRAME
    assert max(closed) < 0.1
    assert norm.update(t, 0.3) == pytest.approx(1.0)


def test_missing_landmarks_give_nan_and_leave_the_estimate_alone():
    est = LidEstimator()
    for i in range(40):
        est.update(i * FRAME, eye(1.0), eye(1.0, mirrored=True))
    before = est.left.open_ratio
    sample = est.update(40 * FRAME, None, eye(0.5, mirrored=True))
    assert math.isnan(sample.openness_left) and math.isnan(sample.ratio_left)
    assert sample.openness_right == pytest.approx(0.5, abs=0.01)
    assert est.left.open_ratio == before


def test_bad_params_are_refused():
    with pytest.raises(ValueError):
        LidParams(open_percentile=20.0)
    with pytest.raises(ValueError):
        LidParams(closed_ratio=0.3)
    with pytest.raises(ValueError):
        LidParams(window_ns=0)


def shrunk(c: EyeContour, factor: float) -> EyeContour:
    """The same lids with the corners pulled towards the eye's middle (as the iris model does on a
    shut eye turned from the camera)."""
    mid = (c.outer + c.inner) / 2
    return EyeContour(c.upper, c.lower, mid + (c.outer - mid) * factor, mid + (c.inner - mid) * factor)


def test_corners_pulled_together_on_a_shut_eye_do_not_make_it_look_open():
    est, t = LidEstimator(), 0
    for _ in range(60):  # 2 s open
        est.update(t, eye(1.0), eye(1.0, mirrored=True))
        t += FRAME
    # shut to a fifth of the opening, but the left eye's corners measured at half the width
    sample = est.update(t, shrunk(eye(0.2), 0.5), eye(0.2, mirrored=True))
    assert sample.openness_right == pytest.approx(0.2, abs=0.03)
    # the width divides by no less than width_floor of the recent open width
    assert sample.openness_left == pytest.approx(0.2 / LidParams().width_floor, abs=0.03)
    assert aspect_ratio(shrunk(eye(0.2), 0.5)) == pytest.approx(2 * expected_ratio(0.2))


def test_a_face_coming_closer_or_turning_is_followed_at_once_and_within_the_width_window():
    est, t = LidEstimator(), 0
    for _ in range(60):
        est.update(t, eye(1.0), eye(1.0, mirrored=True))
        t += FRAME
    # twice as close: the width doubles and is taken at once
    closer = est.update(t, eye(1.0, width=120.0, height=40.0), eye(1.0, width=120.0, height=40.0, mirrored=True))
    assert closer.openness_left == pytest.approx(1.0, abs=0.02)
    # a turn shrinks the width by 30 % (the height stays): after the width window, the ratio is the new one
    est, t = LidEstimator(), 0
    for _ in range(60):
        est.update(t, eye(1.0), eye(1.0, mirrored=True))
        t += FRAME
    for _ in range(int(LidParams().width_window_ns / FRAME) + 2):
        sample = est.update(t, eye(1.0, width=42.0), eye(1.0, width=42.0, mirrored=True))
        t += FRAME
    assert sample.ratio_left == pytest.approx(expected_ratio(1.0, width=42.0), rel=0.01)


def test_bad_width_params_are_refused():
    with pytest.raises(ValueError):
        LidParams(width_floor=1.5)
    with pytest.raises(ValueError):
        LidParams(width_window_ns=0)


@pytest.mark.parametrize("count", [1, 2, 7, 14, 15])
def test_open_width_reference_is_the_median_of_the_recent_open_widths(count):
    widths = OpenWidth()
    rng = np.random.default_rng(count)
    values = rng.normal(12.0, 2.0, count)
    for i, w in enumerate(values):
        widths.record(i * 33_000_000, float(w), openness=1.0)
    widths.record(count * 33_000_000, 50.0, openness=0.2)  # a half-shut eye's width is not kept
    assert widths.reference == float(np.median(values))  # bit for bit, even counts included
