import math

import cv2
import numpy as np
import pytest
from skimage import data

from gazelink.sender.landmarks import load_landmarker
from gazelink.sender.limbus import Limbus, fit_circle, refine_iris, refine_irises


def eye_image(centre: tuple[float, float], radius: float, *, squash: float = 1.0, lid_gap: float | None = None,
              noise: float = 0.0, size: tuple[int, int] = (80, 120), seed: int = 0) -> np.ndarray:
    """A BGR eye: a dark iris disc (an ellipse `squash` as wide as tall) with a darker pupil on a
    bright sclera, anti-aliased by 8×8 supersampling; skin-coloured lids above and below the
    centre's row ± `lid_gap`; Gaussian sensor noise."""
    h, w = size
    s = 8
    ys, xs = np.mgrid[0:h * s, 0:w * s]
    x = (xs + 0.5) / s - 0.5
    y = (ys + 0.5) / s - 0.5
    dx, dy = (x - centre[0]) / squash, y - centre[1]
    r = np.hypot(dx, dy)
    grey = np.full(x.shape, 215.0)
    grey[r <= radius] = 85.0
    grey[r <= 0.4 * radius] = 20.0
    if lid_gap is not None:
        grey[np.abs(y - centre[1]) > lid_gap] = 160.0
    img = grey.reshape(h, s, w, s).mean(axis=(1, 3))
    if noise:
        img = img + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return np.repeat(img[:, :, None], 3, axis=2)


def opening(centre: tuple[float, float], half_width: float, gap: float) -> np.ndarray:
    """A lid contour: an eye-shaped polygon around the centre, `gap` up and down."""
    t = np.linspace(0, 2 * math.pi, 16, endpoint=False)
    return np.column_stack([centre[0] + half_width * np.cos(t), centre[1] + gap * np.sin(t)])


@pytest.mark.parametrize("centre", [(60.3, 40.7), (58.85, 39.2), (61.5, 41.45)])
def test_the_limbus_centre_is_found_to_a_tenth_of_a_pixel_from_a_pixel_off_guess(centre):
    img = eye_image(centre, 7.0, noise=2.0)
    guess = np.array(centre) + (1.0, -0.8)
    got = refine_iris(img, guess, 6.0)
    assert got is not None
    assert np.linalg.norm(got.centre - centre) < 0.1
    assert got.radius == pytest.approx(7.0, abs=0.25)


def test_lids_covering_the_top_and_bottom_are_not_taken_for_the_limbus():
    centre = (60.4, 40.6)
    img = eye_image(centre, 7.0, lid_gap=4.5, noise=1.5)
    guess = np.array(centre) + (-0.7, 0.9)
    got = refine_iris(img, guess, 7.0, opening(centre, 16.0, 4.5))
    assert got is not None
    assert np.linalg.norm(got.centre - centre) < 0.15
    # without the lid contour the lid edges pull the fit
    unguided = refine_iris(img, guess, 7.0)
    assert unguided is None or np.linalg.norm(unguided.centre - centre) > np.linalg.norm(got.centre - centre)


def test_a_turned_eye_whose_limbus_is_an_ellipse():
    centre = (59.6, 40.3)
    img = eye_image(centre, 7.0, squash=0.7, noise=1.0)
    got = refine_iris(img, np.array(centre) + (0.8, 0.5), 6.0)
    assert got is not None
    assert np.linalg.norm(got.centre - centre) < 0.15


def test_nothing_to_find_is_refused():
    flat = np.full((80, 120, 3), 128, np.uint8)
    assert refine_iris(flat, np.array([60.0, 40.0]), 7.0) is None
    img = eye_image((60.0, 40.0), 7.0)
    assert refine_iris(img, np.array([3.0, 40.0]), 7.0) is None  # the patch leaves the frame
    assert refine_iris(img, np.array([60.0, 40.0]), 1.0) is None  # too small to measure
    assert refine_iris(img, np.array([np.nan, 40.0]), 7.0) is None
    # a guess on the wrong feature (far from any iris of that size) is refused, not moved far
    assert refine_iris(img, np.array([95.0, 40.0]), 7.0) is None


def test_circle_fit_is_exact_on_exact_points():
    t = np.linspace(0.3, 2.0, 9)
    pts = np.column_stack([4.0 + 2.5 * np.cos(t), -1.0 + 2.5 * np.sin(t)])
    c, r = fit_circle(pts)
    assert np.allclose(c, (4.0, -1.0)) and r == pytest.approx(2.5)


def _real_eyes() -> list[tuple[np.ndarray, list[tuple[np.ndarray, float, np.ndarray]]]]:
    """The astronaut photo moved, scaled and rolled as a moving head is, tracked by the shipped
    landmark models: each frame with its two eyes' (iris centre, radius, lid contour) — and each
    of those again with the guess moved up to 1.5 px and the radius by up to ±20 %, and up to 4 px
    and ×0.5–2 (worse guesses: other sample counts per eye, and some refused)."""
    photo = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)
    lmk = load_landmarker("onnxruntime")
    rng = np.random.default_rng(9)
    out, prev = [], None
    for k in range(24):
        t = k / 24 * 2 * math.pi
        m = cv2.getRotationMatrix2D((256.0, 256.0), 6 * math.sin(t), 0.9 * (1 + 0.2 * math.sin(0.7 * t)))
        m[:, 2] += (64 + 25 * math.sin(t), -16 + 10 * math.cos(t))
        frame = cv2.warpAffine(photo, m, (640, 480))
        prev = lmk.estimate(frame, prev)
        face = prev.face
        assert face is not None and face.left_eye is not None and face.right_eye is not None
        eyes = [(e.iris_center, e.iris_radius, e.lid_contour[:, :2]) for e in (face.left_eye, face.right_eye)]
        out.append((frame, eyes))
        out.append((frame, [(c + rng.uniform(-1.5, 1.5, 2), r * rng.uniform(0.8, 1.2), o) for c, r, o in eyes]))
        out.append((frame, [(c + rng.uniform(-4, 4, 2), r * rng.uniform(0.5, 2.0), o) for c, r, o in eyes]))
    return out


def _same(a: Limbus | None, b: Limbus | None) -> bool:
    if a is None or b is None:
        return a is b
    return bool(np.array_equal(a.centre, b.centre)) and (a.radius, a.points, a.rms_px) == (b.radius, b.points, b.rms_px)


def test_both_eyes_in_one_pass_give_each_ones_own_result_bit_for_bit():
    cases = _real_eyes()
    found = refused = 0
    for frame, eyes in cases:
        one_by_one = [refine_iris(frame, *eye) for eye in eyes]
        both = refine_irises(frame, eyes)
        assert len(both) == 2
        assert all(_same(a, b) for a, b in zip(both, one_by_one, strict=True))
        assert _same(refine_irises(frame, eyes[::-1])[0], one_by_one[1])  # either order
        found += sum(r is not None for r in both)
        refused += sum(r is None for r in both)
    # the cases hold found limbi and refused ones, and eyes of different sample counts
    assert found >= len(cases) and refused >= 5
    assert len({round(4 * r) for _, eyes in cases for _, r, _ in eyes}) > 4


def test_one_pass_takes_one_eye_none_or_an_eye_off_the_frame():
    img = eye_image((60.3, 40.7), 7.0, noise=2.0)
    guess = np.array((61.0, 40.0))
    alone = refine_iris(img, guess, 6.0)
    assert alone is not None
    assert _same(refine_irises(img, [(guess, 6.0, None)])[0], alone)
    off = refine_irises(img, [(np.array((2.0, 2.0)), 6.0, None), (guess, 6.0, None)])
    assert off[0] is None and _same(off[1], alone)
    assert refine_irises(img, []) == []
