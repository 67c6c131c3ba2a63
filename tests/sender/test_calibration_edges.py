"""Calibration fitting (sender/calibration/fit.py) at its edges: the constants, the features of each
model by hand, the correction's checks in their own words, the ridge fit's leave-one-out errors
against refitting without each point, the model chosen by the margin, the point counts each model
needs and the refusals (each one a mutant the behavioural calibration tests let through,
bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gazelink.errors import UserError
from gazelink.sender.calibration import fit

SCALE = (0.25, 0.15)
#: A 4 x 3 grid of targets, symmetric about the screen centre (its features have mean 0 in u, v).
GRID = np.array([[x, y] for y in (-0.1, 0.0, 0.1) for x in (-0.2, -0.07, 0.07, 0.2)])


def brute_force_loo(f: np.ndarray, d: np.ndarray, ridge: float) -> np.ndarray:
    """Leave-one-out residuals by refitting without each point (the same penalty, n x ridge, the
    constant unpenalised)."""
    n, k = f.shape
    penalty = np.diag([0.0] + [ridge * n] * (k - 1))
    out = np.empty_like(d)
    for i in range(n):
        keep = np.arange(n) != i
        coef = np.linalg.solve(f[keep].T @ f[keep] + penalty, f[keep].T @ d[keep])
        out[i] = d[i] - f[i] @ coef
    return out


def rms(residuals: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(residuals**2, axis=1))))


def test_the_constants():
    assert fit.SIMPLER_MARGIN == 0.8
    assert fit.DEFAULT_RIDGES == (0.0, 1e-4, 1e-3, 1e-2, 1e-1)
    assert [m.value for m in fit.Model] == ["offset", "affine", "poly2"]
    assert fit.N_FEATURES == {fit.Model.OFFSET: 1, fit.Model.AFFINE: 3, fit.Model.POLY2: 6}
    assert issubclass(fit.CalibrationError, UserError) and issubclass(fit.CalibrationError, ValueError)


def test_the_features_of_each_model():
    uv = np.array([[0.5, -2.0], [3.0, 0.25]])
    np.testing.assert_array_equal(fit.features(fit.Model.OFFSET, uv), [[1.0], [1.0]])
    np.testing.assert_array_equal(fit.features(fit.Model.AFFINE, uv), [[1.0, 0.5, -2.0], [1.0, 3.0, 0.25]])
    np.testing.assert_array_equal(fit.features(fit.Model.POLY2, uv),
                                  [[1.0, 0.5, -2.0, 0.25, -1.0, 4.0], [1.0, 3.0, 0.25, 9.0, 0.75, 0.0625]])


def test_a_correction_applies_its_features_to_the_scaled_point():
    affine = fit.Correction(fit.Model.AFFINE, ((0.01, -0.02), (0.1, 0.0), (0.0, 0.2)), (0.5, 0.25))
    # u = 0.2 / 0.5 = 0.4, v = 0.1 / 0.25 = 0.4: dx = 0.01 + 0.1·0.4, dy = -0.02 + 0.2·0.4
    assert affine.apply(np.array([0.2, 0.1])) == pytest.approx([0.25, 0.16])
    assert affine.apply(np.array([0.2, 0.1])).shape == (2,)
    both = affine.apply(np.array([[0.2, 0.1], [0.0, 0.0]]))
    assert both.shape == (2, 2) and both == pytest.approx(np.array([[0.25, 0.16], [0.01, -0.02]]))
    poly = fit.Correction(fit.Model.POLY2, ((0.0, 0.0),) * 3 + ((0.1, 0.0), (0.0, 0.1), (0.0, 0.3)), (1.0, 1.0))
    assert poly.apply([2.0, 3.0]) == pytest.approx([2.0 + 0.1 * 4.0, 3.0 + 0.1 * 6.0 + 0.3 * 9.0])


def test_a_correction_has_no_fit_figures_by_default_and_is_frozen():
    c = fit.Correction(fit.Model.OFFSET, ((0.0, 0.0),), (1.0, 1.0))
    assert (c.ridge, c.fit_rms_m, c.loo_rms_m, c.n_points) == (0.0, 0.0, 0.0, 0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.ridge = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("model,coefficients,message", [
    (fit.Model.OFFSET, ((0.0, 0.0), (0.0, 0.0)), "a offset correction has 1 rows of 2 coefficients"),
    (fit.Model.AFFINE, ((0.0, 0.0),), "a affine correction has 3 rows of 2 coefficients"),
    (fit.Model.AFFINE, ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0, 0.0)), "a affine correction has 3 rows of 2 coefficients"),
    (fit.Model.OFFSET, ((0.0,),), "a offset correction has 1 rows of 2 coefficients"),
])
def test_a_correction_needs_one_row_of_two_per_feature(model, coefficients, message):
    with pytest.raises(ValueError) as err:
        fit.Correction(model, coefficients, (1.0, 1.0))
    assert str(err.value) == message


@pytest.mark.parametrize("scale", [(0.0, 1.0), (1.0, 0.0), (-1.0, 1.0), (1.0, math.inf), (math.nan, 1.0)])
def test_a_correction_needs_a_positive_finite_scale(scale):
    with pytest.raises(ValueError) as err:
        fit.Correction(fit.Model.OFFSET, ((0.0, 0.0),), scale)
    assert str(err.value) == "scale must be positive"


def test_identity_changes_nothing_at_its_default_scale():
    ident = fit.identity()
    assert ident == fit.Correction(fit.Model.OFFSET, ((0.0, 0.0),), (0.3, 0.17))
    assert fit.identity((0.5, 0.2)).scale == (0.5, 0.2)
    assert ident.apply(np.array([0.1, -0.05])) == pytest.approx([0.1, -0.05])


@pytest.mark.parametrize("ridge", [0.0, 1e-3, 0.1, 1.0])
def test_the_ridge_fits_leave_one_out_residuals_are_those_of_refitting_without_each_point(ridge):
    rng = np.random.default_rng(5)
    uv = GRID / SCALE + rng.normal(0.0, 0.05, GRID.shape)
    f = fit.features(fit.Model.AFFINE, uv)
    d = rng.normal(0.0, 0.01, (len(uv), 2))
    coef, loo = fit._ridge_fit(f, d, ridge)
    np.testing.assert_allclose(loo, brute_force_loo(f, d, ridge), rtol=1e-9, atol=1e-15)
    n = len(f)
    penalty = np.diag([0.0, ridge * n, ridge * n])
    np.testing.assert_allclose(coef, np.linalg.solve(f.T @ f + penalty, f.T @ d), rtol=1e-9, atol=1e-15)


def test_a_heavy_ridge_shrinks_to_a_pure_offset_the_constant_is_not_penalised():
    f = fit.features(fit.Model.AFFINE, GRID / SCALE)
    d = np.column_stack([0.01 + 0.02 * GRID[:, 0], -0.005 + 0.03 * GRID[:, 1]])
    coef, _ = fit._ridge_fit(f, d, 1e9)
    np.testing.assert_allclose(coef[0], [0.01, -0.005], rtol=1e-9)
    np.testing.assert_allclose(coef[1:], 0.0, atol=1e-9)


def test_the_fit_figures_are_its_own_rms_errors():
    rng = np.random.default_rng(6)
    est = GRID + [0.02, -0.01] + rng.normal(0.0, 0.002, GRID.shape)
    c = fit.fit_correction(est, GRID, SCALE)
    assert c.model is fit.Model.OFFSET and c.n_points == 12 and c.scale == SCALE
    assert c.fit_rms_m == pytest.approx(rms(c.apply(est) - GRID), rel=1e-9)
    f = fit.features(c.model, est / SCALE)
    assert c.loo_rms_m == pytest.approx(rms(brute_force_loo(f, GRID - est, c.ridge)), rel=1e-9)
    assert c.coefficients[0] == pytest.approx(tuple(np.mean(GRID - est, axis=0)), abs=1e-3)
    assert all(isinstance(x, float) for row in c.coefficients for x in row)
    assert all(isinstance(x, float) for x in (c.ridge, c.fit_rms_m, c.loo_rms_m, *c.scale))


def test_the_ridge_chosen_is_the_one_with_the_least_leave_one_out_error():
    rng = np.random.default_rng(7)
    est = GRID @ np.array([[1.05, 0.02], [0.0, 0.97]]).T + rng.normal(0.0, 0.004, GRID.shape)
    for ridges in (fit.DEFAULT_RIDGES, (1.0, 0.1, 0.01, 0.0), (0.3,)):
        c = fit.fit_correction(est, GRID, SCALE, models=(fit.Model.AFFINE,), ridges=ridges)
        f = fit.features(fit.Model.AFFINE, est / SCALE)
        each = {r: rms(brute_force_loo(f, GRID - est, r)) for r in ridges}
        assert c.ridge == min(each, key=each.__getitem__)
        assert c.loo_rms_m == pytest.approx(min(each.values()), rel=1e-9)
    assert fit.fit_correction(est, GRID, SCALE) == fit.fit_correction(est, GRID, SCALE, ridges=fit.DEFAULT_RIDGES)


def test_the_default_ridges_are_tried():
    rng = np.random.default_rng(8)
    est = GRID + rng.normal(0.0, 0.01, GRID.shape)
    chosen = fit.fit_correction(est, GRID, SCALE, models=(fit.Model.POLY2,)).ridge
    assert chosen in fit.DEFAULT_RIDGES and chosen > 0.0  # noise alone: a ridge beats none


def two_models(est: np.ndarray, simpler: fit.Model, bigger: fit.Model) -> tuple[float, float, fit.Model]:
    """(simpler's LOO RMS, bigger's, the model chosen from the two)."""
    a = fit.fit_correction(est, GRID, SCALE, models=(simpler,)).loo_rms_m
    b = fit.fit_correction(est, GRID, SCALE, models=(bigger,)).loo_rms_m
    return a, b, fit.fit_correction(est, GRID, SCALE, models=(simpler, bigger)).model


def test_a_bigger_model_is_taken_only_below_the_margin_of_the_simpler_ones_error():
    rng = np.random.default_rng(9)
    noise = rng.normal(0.0, 0.002, GRID.shape)
    seen = set()
    for gain in np.linspace(0.0, 0.05, 26):  # an affine scale error growing out of the noise
        est = GRID * (1.0 + gain) + noise
        a, b, chosen = two_models(est, fit.Model.OFFSET, fit.Model.AFFINE)
        expected = fit.Model.AFFINE if b < fit.SIMPLER_MARGIN * a else fit.Model.OFFSET
        assert chosen is expected, gain
        seen.add((expected, b < a))
    # both sides of the margin were met, and a bigger model a little better (not by the margin) lost
    assert {(fit.Model.OFFSET, True), (fit.Model.AFFINE, True)} <= seen


def test_the_margin_is_against_the_best_simpler_model_not_the_last():
    """A quadratic warp on top of an affine one: poly2 must beat the affine model's (the best
    simpler) error by the margin, not the offset's."""
    rng = np.random.default_rng(10)
    grid = np.array([[x, y] for y in (-0.1, -0.03, 0.03, 0.1) for x in (-0.2, -0.1, 0.0, 0.1, 0.2)])
    noise = rng.normal(0.0, 0.001, grid.shape)
    u = grid[:, 0] / SCALE[0]
    seen = set()
    for bend in np.linspace(0.0, 0.004, 21):
        est = grid * 1.05 + np.column_stack([bend * u * u, np.zeros(len(u))]) + noise
        fits = {m: fit.fit_correction(est, grid, SCALE, models=(m,)).loo_rms_m for m in fit.Model}
        chosen = fit.fit_correction(est, grid, SCALE).model
        assert fits[fit.Model.AFFINE] < fit.SIMPLER_MARGIN * fits[fit.Model.OFFSET]
        beats = fits[fit.Model.POLY2] < fit.SIMPLER_MARGIN * fits[fit.Model.AFFINE]
        assert chosen is (fit.Model.POLY2 if beats else fit.Model.AFFINE), bend
        seen.add((beats, fits[fit.Model.POLY2] < fit.SIMPLER_MARGIN * fits[fit.Model.OFFSET]))
    assert (False, True) in seen and (True, True) in seen
    # the models are tried from the simplest whatever order they are given in
    est = grid * 1.05 + noise
    assert fit.fit_correction(est, grid, SCALE, models=(fit.Model.POLY2, fit.Model.AFFINE, fit.Model.OFFSET)) \
        == fit.fit_correction(est, grid, SCALE)


def test_each_model_needs_more_points_than_it_has_features():
    line = np.array([[0.0, 0.0], [0.1, 0.02], [-0.05, 0.07], [0.12, -0.06], [0.03, 0.1], [-0.1, -0.04], [0.2, 0.0]])
    def warp(p: np.ndarray) -> np.ndarray:
        return p * 1.1 + 0.01
    two = fit.fit_correction(warp(line[:2]), line[:2], SCALE)
    assert two.model is fit.Model.OFFSET and two.n_points == 2
    assert fit.fit_correction(warp(line[:3]), line[:3], SCALE, models=(fit.Model.OFFSET, fit.Model.AFFINE)).model \
        is fit.Model.OFFSET
    assert fit.fit_correction(warp(line[:4]), line[:4], SCALE, models=(fit.Model.OFFSET, fit.Model.AFFINE)).model \
        is fit.Model.AFFINE
    with pytest.raises(fit.CalibrationError) as err:
        fit.fit_correction(warp(line[:6]), line[:6], SCALE, models=(fit.Model.POLY2,))
    assert str(err.value) == "6 points are too few for the models ['poly2']"
    assert fit.fit_correction(warp(line), line, SCALE, models=(fit.Model.POLY2,)).model is fit.Model.POLY2


def test_no_model_the_points_allow_is_refused_in_its_own_words():
    three = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.05]])
    with pytest.raises(fit.CalibrationError) as err:
        fit.fit_correction(three * 1.1, three, SCALE, models=(fit.Model.AFFINE, fit.Model.POLY2))
    assert str(err.value) == "3 points are too few for the models ['affine', 'poly2']"


def test_bad_points_are_refused_in_their_own_words():
    with pytest.raises(fit.CalibrationError) as err:
        fit.fit_correction(np.zeros((3, 2)), np.zeros((4, 2)), SCALE)
    assert str(err.value) == "3 estimated points but 4 targets"
    for bad in (math.nan, math.inf):
        for est, tru in ((np.full((3, 2), bad), np.zeros((3, 2))), (np.zeros((3, 2)), np.full((3, 2), bad))):
            with pytest.raises(fit.CalibrationError) as err:
                fit.fit_correction(est, tru, SCALE)
            assert str(err.value) == "calibration points must be finite"
    with pytest.raises(fit.CalibrationError) as err:
        fit.fit_correction(np.zeros((1, 2)), np.zeros((1, 2)), SCALE)
    assert str(err.value) == "need at least 2 calibration points, got 1"
    with pytest.raises(fit.CalibrationError) as err:
        fit.fit_correction(np.zeros((0, 2)), np.zeros((0, 2)), SCALE)
    assert str(err.value) == "need at least 2 calibration points, got 0"


def test_the_correction_moves_estimated_points_towards_the_true_ones():
    est = GRID + [0.03, -0.02]
    c = fit.fit_correction(est, GRID, SCALE)
    assert c.coefficients == (pytest.approx((-0.03, 0.02)),)
    assert c.apply(est) == pytest.approx(GRID)


def test_metres_to_degrees_is_the_angle_subtended_from_the_viewer():
    assert fit.metres_to_degrees(0.6, 0.6) == pytest.approx(45.0)
    assert fit.metres_to_degrees(0.0, 0.6) == 0.0
    assert fit.metres_to_degrees(np.array([0.6, -0.6]), 0.6) == pytest.approx([45.0, -45.0])
    assert fit.metres_to_degrees(1.0, 0.0) == pytest.approx(90.0)


def test_an_offset_has_nothing_to_penalise_so_the_first_ridge_is_reported():
    """The constant is not penalised, so every ridge fits an offset alike: the first one tried stands."""
    rng = np.random.default_rng(11)
    est = GRID + [0.02, 0.01] + rng.normal(0.0, 0.002, GRID.shape)
    assert fit.fit_correction(est, GRID, SCALE, models=(fit.Model.OFFSET,)).ridge == 0.0
    assert fit.fit_correction(est, GRID, SCALE, models=(fit.Model.OFFSET,), ridges=(0.1, 0.0)).ridge == 0.1


def test_a_target_alone_off_the_row_still_gets_its_affine_fit_from_the_ridges():
    """Three targets on a row and one above it: that one alone sets the vertical gain, so without a
    ridge it is interpolated exactly and its leave-one-out error is unknown (here it comes out
    infinite; on another BLAS round-off may leave it finite, and the test holds either way). That
    ridge is passed over and the next ones tried (a gain error in x is then fitted as the affine
    correction), not the whole model dropped for an offset."""
    targets = np.array([[-0.125, 0.0], [0.0, 0.0], [0.125, 0.0], [0.0, 0.125]])
    est = targets / [1.1, 1.0] - 0.01  # the estimate 10 % short in x, and off by 1 cm
    c = fit.fit_correction(est, targets, SCALE)
    assert c.model is fit.Model.AFFINE
    assert c.apply(est) == pytest.approx(targets, abs=1e-4)


def test_an_exact_offset_stays_an_offset_when_the_affine_fit_is_exact_too():
    """Four targets offset exactly (dyadic values: the offset's fit is exact on any machine, and the
    affine one's comes out exact here too): the affine model ties the offset at 0, which is not
    below the margin, so the simpler one stands."""
    est = np.array([[0.0, 0.25], [-0.125, -0.25], [0.0, -0.25], [-0.125, 0.25]])
    targets = est + [0.0625, -0.125]
    c = fit.fit_correction(est, targets, (0.25, 0.25))
    assert c.model is fit.Model.OFFSET and c.loo_rms_m == 0.0
    assert c.coefficients == ((0.0625, -0.125),)
