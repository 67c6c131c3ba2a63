"""Fitting a gaze correction from (estimated, true) points on the screen plane.

All points are in the display frame (metres, origin at the screen centre, x right, y up), on the
screen plane. The correction maps an estimated gaze point to a corrected one:
corrected = estimated + F(estimated)·C, where F are the features of one of three models —
`offset` (1), `affine` (1, u, v) or `poly2` (1, u, v, u², uv, v²), with u, v the point divided by
the display's half width and half height. C is fitted by ridge regression (the constant term is not
penalised, so regularisation shrinks towards a pure offset). The model and the ridge weight are
chosen by leave-one-out error, computed exactly from the hat matrix; a more complex model must beat
a simpler one by `SIMPLER_MARGIN` to be taken, so nine noisy points don't buy a wobbly quadratic.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import overload

import numpy as np

from gazelink.errors import UserError

#: A more complex model is chosen only if its leave-one-out RMS is below this fraction of the
#: best simpler model's.
SIMPLER_MARGIN = 0.8
DEFAULT_RIDGES = (0.0, 1e-4, 1e-3, 1e-2, 1e-1)


class CalibrationError(UserError, ValueError):
    """The points cannot give a correction (too few, not finite, degenerate)."""



class Model(enum.Enum):
    OFFSET = "offset"
    AFFINE = "affine"
    POLY2 = "poly2"


N_FEATURES = {Model.OFFSET: 1, Model.AFFINE: 3, Model.POLY2: 6}


def features(model: Model, uv: np.ndarray) -> np.ndarray:
    """The model's design matrix for normalised points (N, 2)."""
    u, v = uv[:, 0], uv[:, 1]
    one = np.ones_like(u)
    if model is Model.OFFSET:
        return one[:, None]
    if model is Model.AFFINE:
        return np.column_stack([one, u, v])
    return np.column_stack([one, u, v, u * u, u * v, v * v])


@dataclass(frozen=True)
class Correction:
    model: Model
    #: One row per feature, columns (dx, dy), metres.
    coefficients: tuple[tuple[float, float], ...]
    #: Points are divided by this (half the display's width and height) before the features.
    scale: tuple[float, float]
    ridge: float = 0.0
    fit_rms_m: float = 0.0
    loo_rms_m: float = 0.0
    n_points: int = 0

    def __post_init__(self) -> None:
        if len(self.coefficients) != N_FEATURES[self.model] or any(len(r) != 2 for r in self.coefficients):
            raise ValueError(f"a {self.model.value} correction has {N_FEATURES[self.model]} rows of 2 coefficients")
        if not all(s > 0 and math.isfinite(s) for s in self.scale):
            raise ValueError("scale must be positive")

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Corrected point(s): (2,) → (2,), (N, 2) → (N, 2)."""
        p = np.asarray(points, np.float64)
        flat = p.reshape(-1, 2)
        uv = flat / np.asarray(self.scale)
        out = flat + features(self.model, uv) @ np.asarray(self.coefficients, np.float64)
        return out.reshape(p.shape)


def identity(scale: tuple[float, float] = (0.3, 0.17)) -> Correction:
    return Correction(Model.OFFSET, ((0.0, 0.0),), scale)


def _ridge_fit(f: np.ndarray, d: np.ndarray, ridge: float) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients and leave-one-out residuals of a ridge fit (constant column unpenalised)."""
    penalty = np.eye(f.shape[1]) * ridge
    penalty[0, 0] = 0.0
    a = f.T @ f + penalty * len(f)
    inv = np.linalg.pinv(a)
    coef = inv @ f.T @ d
    h = np.einsum("ij,jk,ik->i", f, inv, f)
    resid = d - f @ coef
    with np.errstate(divide="ignore", invalid="ignore"):
        loo = resid / (1.0 - h)[:, None]
    return coef, loo


def fit_correction(estimated: np.ndarray, true: np.ndarray, scale: tuple[float, float],
                   models: tuple[Model, ...] = (Model.OFFSET, Model.AFFINE, Model.POLY2),
                   ridges: tuple[float, ...] = DEFAULT_RIDGES) -> Correction:
    """Fit the correction estimated → true; model and ridge chosen by leave-one-out RMS error.

    `scale` is half the display's (width, height). A model is only tried with more points than
    it has coefficients per axis."""
    est = np.asarray(estimated, np.float64).reshape(-1, 2)
    tru = np.asarray(true, np.float64).reshape(-1, 2)
    if est.shape != tru.shape:
        raise CalibrationError(f"{len(est)} estimated points but {len(tru)} targets")
    if not (np.all(np.isfinite(est)) and np.all(np.isfinite(tru))):
        raise CalibrationError("calibration points must be finite")
    if len(est) < 2:
        raise CalibrationError(f"need at least 2 calibration points, got {len(est)}")
    uv = est / np.asarray(scale, np.float64)
    d = tru - est
    best: tuple[float, Model, float, np.ndarray, float] | None = None
    best_simpler_loo = math.inf
    for model in sorted(models, key=lambda m: N_FEATURES[m]):
        if len(est) <= N_FEATURES[model]:
            continue
        f = features(model, uv)
        model_best: tuple[float, float, np.ndarray, float] | None = None
        for ridge in ridges:
            coef, loo = _ridge_fit(f, d, ridge)
            if not np.all(np.isfinite(loo)):
                continue  # a point the model interpolates exactly: its LOO error is unknown
            loo_rms = float(np.sqrt(np.mean(np.sum(loo * loo, axis=1))))
            fit_rms = float(np.sqrt(np.mean(np.sum((d - f @ coef) ** 2, axis=1))))
            if model_best is None or loo_rms < model_best[0]:
                model_best = (loo_rms, ridge, coef, fit_rms)
        if model_best is None:
            continue
        loo_rms, ridge, coef, fit_rms = model_best
        if best is None or loo_rms < SIMPLER_MARGIN * best_simpler_loo:
            best = (loo_rms, model, ridge, coef, fit_rms)
        best_simpler_loo = min(best_simpler_loo, loo_rms)
    if best is None:
        raise CalibrationError(f"{len(est)} points are too few for the models {[m.value for m in models]}")
    loo_rms, model, ridge, coef, fit_rms = best
    return Correction(model, tuple((float(a), float(b)) for a, b in coef), (float(scale[0]), float(scale[1])),
                      ridge=float(ridge), fit_rms_m=fit_rms, loo_rms_m=loo_rms, n_points=len(est))


@overload
def metres_to_degrees(error_m: float, viewer_distance_m: float) -> float: ...


@overload
def metres_to_degrees(error_m: np.ndarray, viewer_distance_m: float) -> np.ndarray: ...


def metres_to_degrees(error_m: float | np.ndarray, viewer_distance_m: float) -> float | np.ndarray:
    """An error on the screen plane as the angle it subtends from the viewer (straight on)."""
    return np.degrees(np.arctan2(error_m, viewer_distance_m))
