"""Mesh reuse: whether a tracked face's region has moved since the last face-mesh run (phase
correlation on a grey crop with the eyes masked out, then a sub-pixel refinement); while it has
not, that run's landmarks are reused, shifted (`LandmarkConfig.mesh_reuse`)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from gazelink.sender.landmarks.config import LEFT_EYE_CORNERS, RIGHT_EYE_CORNERS
from gazelink.sender.landmarks.results import MeshReference, MotionCheck, frozen
from gazelink.sender.landmarks.roi import Roi

#: A mesh run is kept for reuse only when its landmarks' own crop is within this share of the
#: crop it ran on (see `settled_roi`).
REUSE_SETTLED = 0.03


def _grey_crop(frame: np.ndarray, roi: Roi, n: int) -> np.ndarray:
    """The region as n×n float32 grey: sampled at 2n and averaged 2×2 (less aliasing and
    sensor noise than sampling at n)."""
    c = cv2.cvtColor(roi.crop(frame, 2 * n), cv2.COLOR_BGR2GRAY)
    return cv2.resize(c, (n, n), interpolation=cv2.INTER_AREA).astype(np.float32)


def _eye_mask(lm: np.ndarray, roi: Roi, n: int) -> np.ndarray:
    """(n, n) float32, 1 away from the eyes, 0 over them (lids, irises and the skin a blink
    moves), with soft edges."""
    mask = np.ones((n, n), np.float32)
    for corners in (RIGHT_EYE_CORNERS, LEFT_EYE_CORNERS):
        a, b = roi.to_unit(lm[list(corners), :2]) * n - 0.5
        d = b - a
        width = float(np.hypot(*d))
        centre = (a + b) / 2
        cv2.ellipse(mask, ((float(centre[0]), float(centre[1])), (1.8 * width, 1.3 * width),
                           math.degrees(math.atan2(d[1], d[0]))),
                    0.0, -1)
    return cv2.GaussianBlur(mask, (0, 0), max(n / 48, 0.8))


def mesh_reference(frame: np.ndarray, face_lm: np.ndarray, score: float, mesh_roi: Roi,
                   next_roi: Roi, n: int) -> MeshReference:
    """The motion-check reference of a mesh run: the face region (`next_roi`) of this frame."""
    crop = _grey_crop(frame, next_roi, n)
    weight = cv2.createHanningWindow((n, n), cv2.CV_32F) * _eye_mask(face_lm, next_roi, n)
    crop -= float((crop * weight).sum() / weight.sum())
    gx = cv2.Sobel(crop, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8)
    gy = cv2.Sobel(crop, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8)
    h = np.array([[(weight * gx * gx).sum(), (weight * gx * gy).sum()],
                  [(weight * gx * gy).sum(), (weight * gy * gy).sum()]], np.float64)
    normal = np.linalg.inv(h) if np.linalg.det(h) > 1e-9 else np.zeros((2, 2))
    return MeshReference(next_roi, frozen(crop), frozen(weight),
                         frozen(np.stack([weight * gx, weight * gy])), normal,
                         frozen(face_lm), score, mesh_roi, next_roi)


def check_motion(frame: np.ndarray, ref: MeshReference) -> MotionCheck:
    """How the face region of `frame` moved against `ref`: phase correlation for the shift and
    its response; a Gauss-Newton step on the crop, then the region cropped again at the
    shifted place for the residual and a last step (re-cropping the frame, not resampling the
    small crop, so a sub-pixel shift does not read as a difference)."""
    n = ref.crop.shape[0]
    cur = _grey_crop(frame, ref.roi, n)
    w, wsum = ref.weight, float(ref.weight.sum())
    cur -= float((cur * w).sum() / wsum)
    (dx, dy), response = cv2.phaseCorrelate(ref.crop, cur, w)
    if not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(response)) \
            or math.hypot(dx, dy) > n / 8:  # moved well beyond any reuse: no need to refine
        return MotionCheck((math.inf, math.inf), float(response) if math.isfinite(response) else 0.0,
                           math.inf)
    d = np.array([dx, dy])
    # warped(x) = cur(x + d): the frame brought back onto the reference
    warped = cv2.warpAffine(cur, np.array([[1, 0, d[0]], [0, 1, d[1]]], np.float64), (n, n),
                            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
    d = d - _step(ref, warped)
    ax, ay = ref.roi.axes()
    k = ref.roi.size / n
    shifted = Roi((ref.roi.center[0] + k * (d[0] * ax[0] + d[1] * ay[0]),
                   ref.roi.center[1] + k * (d[0] * ax[1] + d[1] * ay[1])), ref.roi.size, ref.roi.angle)
    again = _grey_crop(frame, shifted, n)
    again -= float((again * w).sum() / wsum)
    residual = math.sqrt(float((w * (again - ref.crop) ** 2).sum()) / wsum)
    d = d - _step(ref, again)
    shift = (d[0] * ax + d[1] * ay) * k
    return MotionCheck((float(shift[0]), float(shift[1])), float(response), residual)


def _step(ref: MeshReference, aligned: np.ndarray) -> np.ndarray:
    """The Gauss-Newton correction (crop pixels) to subtract from a shift that left `aligned`."""
    e = aligned - ref.crop
    return ref.normal @ np.array([float((ref.gradient[0] * e).sum()), float((ref.gradient[1] * e).sum())])
