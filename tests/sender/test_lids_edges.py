"""Lid openness at its edges: the landmark tables and the tuned settings, each check on both sides
of its bound with its own words, the lid gap by hand and its degenerate cases, the per-user
reference's warm-up, refresh, window and acceptance on their boundaries, the open-width floor's
window and threshold, and which eye is which (each one a mutant the behavioural lid tests let
through, bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gazelink.sender import lids as ld

MS = 1_000_000


def flat_eye(gap: float, width: float = 10.0) -> ld.EyeContour:
    """A level eye, corners (0, 0) and (width, 0), one lid pair at its middle `gap` apart (y down)."""
    return ld.EyeContour(np.array([[width / 2, -gap]]), np.array([[width / 2, 0.0]]),
                         np.array([0.0, 0.0]), np.array([width, 0.0]))


def test_the_landmark_tables():
    assert ld.FACE_MESH_EYES == {
        "right": ld.EyeIndices(33, 133, (246, 161, 160, 159, 158, 157, 173), (7, 163, 144, 145, 153, 154, 155)),
        "left": ld.EyeIndices(263, 362, (466, 388, 387, 386, 385, 384, 398), (249, 390, 373, 374, 380, 381, 382)),
    }
    assert ld.IRIS_CONTOUR == ld.EyeIndices(0, 8, (9, 10, 11, 12, 13, 14, 15), (1, 2, 3, 4, 5, 6, 7))
    for cls in (ld.EyeIndices, ld.EyeContour, ld.LidParams, ld.LidSample):
        assert cls.__dataclass_params__.frozen, cls


def test_the_tuned_settings():
    assert dataclasses.asdict(ld.LidParams()) == {
        "window_ns": 10_000 * MS, "open_percentile": 90.0, "min_samples": 15, "prior_open_ratio": 0.25,
        "closed_ratio": 0.0, "accept_fraction": 0.5, "min_open_ratio": 0.05, "refresh_samples": 10,
        "width_floor": 0.85, "width_window_ns": 500 * MS, "width_open": 0.7,
    }
    assert ld.LidNormaliser().params == ld.LidParams() and ld.OpenWidth().params == ld.LidParams()
    assert ld.LidEstimator().params == ld.LidParams() and ld.LidNormaliser().open_ratio == 0.25


REFUSALS = [
    ({"window_ns": 0}, "window_ns, min_samples and refresh_samples must be positive"),
    ({"min_samples": 0}, "window_ns, min_samples and refresh_samples must be positive"),
    ({"refresh_samples": 0}, "window_ns, min_samples and refresh_samples must be positive"),
    ({"open_percentile": 49.9}, "open_percentile must be within 50 .. 100"),
    ({"open_percentile": 100.1}, "open_percentile must be within 50 .. 100"),
    ({"closed_ratio": -0.01}, "need 0 <= closed_ratio < min_open_ratio <= prior_open_ratio"),
    ({"closed_ratio": 0.05}, "need 0 <= closed_ratio < min_open_ratio <= prior_open_ratio"),
    ({"min_open_ratio": 0.26}, "need 0 <= closed_ratio < min_open_ratio <= prior_open_ratio"),
    ({"accept_fraction": -0.01}, "accept_fraction must be within 0 .. 1"),
    ({"accept_fraction": 1.0}, "accept_fraction must be within 0 .. 1"),
    ({"width_floor": -0.01}, "need width_floor and width_open within 0 .. 1 and width_window_ns > 0"),
    ({"width_floor": 1.01}, "need width_floor and width_open within 0 .. 1 and width_window_ns > 0"),
    ({"width_open": -0.01}, "need width_floor and width_open within 0 .. 1 and width_window_ns > 0"),
    ({"width_open": 1.01}, "need width_floor and width_open within 0 .. 1 and width_window_ns > 0"),
    ({"width_window_ns": 0}, "need width_floor and width_open within 0 .. 1 and width_window_ns > 0"),
]


@pytest.mark.parametrize("kw,message", REFUSALS)
def test_bad_settings_are_refused_in_their_own_words(kw, message):
    with pytest.raises(ValueError) as err:
        ld.LidParams(**kw)
    assert str(err.value) == message


@pytest.mark.parametrize("kw", [
    {"window_ns": 1, "min_samples": 1, "refresh_samples": 1}, {"open_percentile": 50.0}, {"open_percentile": 100.0},
    {"closed_ratio": 0.049}, {"min_open_ratio": 0.25}, {"accept_fraction": 0.0}, {"accept_fraction": 0.99},
    {"width_floor": 0.0, "width_open": 0.0}, {"width_floor": 1.0, "width_open": 1.0}, {"width_window_ns": 1},
])
def test_settings_on_their_bounds_are_accepted(kw):
    p = ld.LidParams(**kw)
    assert all(getattr(p, k) == v for k, v in kw.items())


def test_the_lid_gap_and_width_by_hand():
    assert ld.gap_and_width(flat_eye(3.0)) == (3.0, 10.0)
    tilted = ld.EyeContour(np.array([[1.5, 2.0]]) + [0.0, -5.0 * 0.6], np.array([[1.5, 2.0]]), np.zeros(2),
                           np.array([3.0, 4.0]))
    gap, width = ld.gap_and_width(tilted)
    assert width == 5.0 and gap == pytest.approx(5.0 * 0.6 * 0.6)  # only the part across the corner axis
    assert ld.aspect_ratio(flat_eye(3.0)) == 0.3
    # the outer corner on the right of the image: the same gap
    mirrored = ld.EyeContour(np.array([[5.0, -3.0]]), np.array([[5.0, 0.0]]), np.array([10.0, 0.0]), np.zeros(2))
    assert ld.gap_and_width(mirrored) == (3.0, 10.0)
    assert ld.gap_and_width(flat_eye(-2.0)) == (0.0, 10.0)  # crossed lids


def test_a_degenerate_contour_has_no_gap_or_width():
    def nan_pair(eye: ld.EyeContour) -> bool:
        gap, width = ld.gap_and_width(eye)
        return math.isnan(gap) and math.isnan(width)

    e = flat_eye(3.0)
    assert nan_pair(ld.EyeContour(np.zeros((2, 2)), np.zeros((3, 2)), e.outer, e.inner))  # unpaired lids
    assert nan_pair(ld.EyeContour(np.zeros((0, 2)), np.zeros((0, 2)), e.outer, e.inner))  # none
    assert nan_pair(ld.EyeContour(e.upper, e.lower, np.zeros(2), np.array([1e-10, 0.0])))  # corners together
    assert not nan_pair(ld.EyeContour(e.upper, e.lower, np.zeros(2), np.array([1e-8, 0.0])))
    # the smallest width measured: 1e-9 px exactly, and a little more
    for w in (1e-9, 1.5e-9):
        assert ld.gap_and_width(ld.EyeContour(e.upper, e.lower, np.zeros(2), np.array([w, 0.0])))[1] == w
    assert nan_pair(ld.EyeContour(e.upper, e.lower, np.array([math.nan, 0.0]), e.inner))
    assert nan_pair(ld.EyeContour(e.upper, e.lower, np.array([-math.inf, 0.0]), e.inner))
    assert nan_pair(ld.EyeContour(np.array([[5.0, math.inf]]), e.lower, e.outer, e.inner))
    assert math.isnan(ld.aspect_ratio(ld.EyeContour(e.upper, e.lower, e.outer, e.outer)))


def test_contour_from_landmarks_drops_depth_and_picks_the_indices():
    pts = np.arange(30, dtype=np.float64).reshape(10, 3)
    c = ld.contour_from_landmarks(pts, ld.EyeIndices(0, 9, (1, 2), (4, 3)))
    assert c.outer.tolist() == [0.0, 1.0] and c.inner.tolist() == [27.0, 28.0]
    assert c.upper.tolist() == [[3.0, 4.0], [6.0, 7.0]] and c.lower.tolist() == [[12.0, 13.0], [9.0, 10.0]]


def test_openness_before_warm_up_spans_closed_to_the_prior():
    norm = ld.LidNormaliser(ld.LidParams(closed_ratio=0.02))
    assert norm.update(0, 0.135) == pytest.approx(0.5)  # (0.135 - 0.02) / (0.25 - 0.02)
    assert norm.update(1, 0.3) == 1.0 and norm.update(2, 0.01) == 0.0


def test_the_reference_is_set_at_warm_up_and_refreshed_every_n_accepted_samples():
    p = ld.LidParams(min_samples=3, refresh_samples=2, open_percentile=100.0, accept_fraction=0.0)
    norm = ld.LidNormaliser(p)
    refs = []
    for t, r in enumerate((0.3, 0.31, 0.32, 0.4, 0.41, 0.42, 0.2, 0.43)):
        out = norm.update(t, r)
        refs.append(norm.open_ratio)
    assert refs == [0.25, 0.25, 0.32, 0.32, 0.41, 0.41, 0.42, 0.42]
    assert out == 1.0  # 0.43 over 0.42, clamped
    assert norm.update(8, 0.215) == pytest.approx(0.5) and norm.open_ratio == 0.43  # the ninth: refreshed first


def test_a_missing_ratio_changes_nothing():
    p = ld.LidParams(min_samples=2, refresh_samples=1, open_percentile=100.0)
    norm = ld.LidNormaliser(p)
    for bad in (math.nan, math.inf):
        assert math.isnan(norm.update(0, bad))
    norm.update(1, 0.3)
    assert math.isnan(norm.update(2, math.nan)) and norm.open_ratio == 0.25  # still one sample short
    norm.update(3, 0.35)
    assert norm.open_ratio == 0.35


def test_the_window_drops_samples_exactly_its_length_old():
    p = ld.LidParams(window_ns=10, min_samples=1, refresh_samples=1, open_percentile=100.0, accept_fraction=0.0)
    kept, dropped = ld.LidNormaliser(p), ld.LidNormaliser(p)
    for norm in (kept, dropped):
        norm.update(0, 0.5)
        norm.update(5, 0.3)
    kept.update(9, 0.3)
    dropped.update(10, 0.3)
    assert kept.open_ratio == 0.5 and dropped.open_ratio == 0.3


def test_after_warm_up_a_sample_enters_only_at_the_accepted_fraction_of_the_reference():
    p = ld.LidParams(min_samples=1, refresh_samples=1, open_percentile=50.0, accept_fraction=0.5, prior_open_ratio=0.4)
    at, below = ld.LidNormaliser(p), ld.LidNormaliser(p)
    for norm in (at, below):
        norm.update(0, 0.4)
        assert norm.open_ratio == 0.4
    at.update(1, 0.2)  # exactly half: taken, the median moves
    below.update(1, 0.1999)
    assert at.open_ratio == pytest.approx(0.3) and below.open_ratio == 0.4


def test_warm_up_takes_every_sample_and_the_reference_has_a_floor():
    p = ld.LidParams(min_samples=3, open_percentile=50.0)
    norm = ld.LidNormaliser(p)
    for t, r in enumerate((0.02, 0.02, 0.3)):  # a closed eye while warming up is taken all the same
        norm.update(t, r)
    assert norm.open_ratio == 0.05  # the median 0.02, floored at min_open_ratio


def test_the_open_width_keeps_widths_of_eyes_open_enough_and_for_its_window():
    w = ld.OpenWidth()
    assert math.isnan(w.reference) and w.divisor(0, 7.0) == 7.0
    w.record(0, 10.0, openness=0.7)  # exactly width_open: kept
    w.record(1, 30.0, openness=0.6999)
    w.record(2, math.nan, openness=1.0)
    w.record(3, 30.0, openness=math.nan)
    assert w.reference == 10.0
    assert w.divisor(1, 9.0) == 9.0 and w.divisor(2, 8.0) == 8.5 and w.divisor(3, 12.0) == 12.0
    assert w.divisor(500 * MS - 1, 1.0) == 8.5
    assert w.divisor(500 * MS, 1.0) == 1.0 and math.isnan(w.reference)  # exactly the window old: gone


def test_the_open_width_settings_apply():
    w = ld.OpenWidth(ld.LidParams(width_floor=0.5, width_open=0.9, width_window_ns=100))
    w.record(0, 10.0, openness=0.89)
    assert math.isnan(w.reference)
    w.record(0, 10.0, openness=0.9)
    assert w.divisor(99, 1.0) == 5.0 and w.divisor(100, 1.0) == 1.0


def test_each_eye_is_measured_and_normalised_on_its_own():
    est = ld.LidEstimator()
    s = est.update(0, flat_eye(1.25), flat_eye(2.5, width=20.0))
    assert (s.ratio_left, s.ratio_right) == (0.125, 0.125)
    assert (s.openness_left, s.openness_right) == (0.5, 0.5)
    s = est.update(1, flat_eye(1.0), None)
    assert s.ratio_left == 0.1 and s.openness_left == pytest.approx(0.4)
    assert math.isnan(s.ratio_right) and math.isnan(s.openness_right)
    s = est.update(2, None, flat_eye(2.0))
    assert math.isnan(s.openness_left) and s.ratio_right == 0.2
    assert isinstance(s, ld.LidSample)


def test_the_estimator_divides_by_each_eyes_own_open_width():
    est = ld.LidEstimator()
    est.update(0, flat_eye(2.5, width=10.0), flat_eye(5.0, width=20.0))  # both open (1.0): widths kept
    s = est.update(1, flat_eye(0.5, width=5.0), flat_eye(0.5, width=5.0))
    assert s.ratio_left == pytest.approx(0.5 / 8.5) and s.ratio_right == pytest.approx(0.5 / 17.0)


def test_the_refresh_counts_from_the_warm_up():
    p = ld.LidParams(min_samples=3, refresh_samples=4, open_percentile=100.0, accept_fraction=0.0)
    norm, refs = ld.LidNormaliser(p), []
    for t, r in enumerate((0.3, 0.31, 0.32, 0.4, 0.41, 0.42, 0.43)):
        norm.update(t, r)
        refs.append(norm.open_ratio)
    assert refs == [0.25, 0.25, 0.32, 0.32, 0.32, 0.32, 0.43]  # at the 3rd sample, then 4 later
