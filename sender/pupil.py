"""The pupil (and the eye opening) from a frame's own pixels, in the eye region the landmarks give. Pure.

The iris model's 64×64 eye crop resolves about 1 mm of the face per pixel at 70 cm, while a
millimetre of the pupil is ~5° of gaze. The frame itself resolves the pupil finer: it is the
darkest disc in the eye region, so

- **pupil**: the dark blob (value < `DARK_VALUE`) nearest a guess (the iris model's iris centre),
  its darkness-weighted centroid — sub-pixel, the pupil's rim counted by how dark it is;
- **eye opening**: the region between the lids — sclera (bright, unsaturated), iris (strongly
  saturated), pupil and lash line (dark) — connected to the pupil, holes filled; its centroid
  horizontally and its lower edge (the lower lid) vertically.

The thresholds are set for our avatar's eyes (a black pupil, a brown iris); a real webcam image
needs them tuned, which is why the sender uses this only when asked (EstimatorConfig.pupil_refinement).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

#: Region side / eye-corner distance.
EYE_REGION_SCALE = 1.6
#: HSV value (0..255) below which a pixel counts as pupil.
DARK_VALUE = 22
#: A pupil farther than this share of the region's side from the guess is not taken.
MAX_GUESS_DISTANCE = 0.15


@dataclass(frozen=True)
class EyeObservation:
    pupil: np.ndarray  # (2,) image pixels (pixel centres at integers)
    opening: np.ndarray  # (2,) the eye opening's reference point (see the module docstring)
    pupil_area: float  # px
    opening_area: float  # px


def eye_patch(frame: np.ndarray, centre: tuple[float, float], size: float) -> tuple[np.ndarray, int, int]:
    """The square `size` around `centre`, clipped to the frame, and its top-left corner (x0, y0)."""
    h, w = frame.shape[:2]
    half = size / 2
    x0, y0 = max(int(round(centre[0] - half)), 0), max(int(round(centre[1] - half)), 0)
    x1, y1 = min(int(round(centre[0] + half)), w), min(int(round(centre[1] + half)), h)
    return frame[y0:y1, x0:x1], x0, y0


def filled(mask: np.ndarray) -> np.ndarray:
    """`mask` with the holes of its outer contours filled."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = np.zeros(mask.shape, np.uint8)
    cv2.drawContours(out, contours, -1, 1, -1)
    return out.astype(bool)


def _pupil(val: np.ndarray, guess: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(sub-pixel centre in patch pixels, filled pupil mask) of the dark blob nearest `guess`."""
    n, labels, stats, centres = cv2.connectedComponentsWithStats((val < DARK_VALUE).astype(np.uint8))
    best, best_d = 0, math.inf
    for k in range(1, n):
        if stats[k, cv2.CC_STAT_AREA] < 3:
            continue
        d = float(np.hypot(*(centres[k] - guess)))
        if d < best_d:
            best, best_d = k, d
    if best == 0 or best_d > MAX_GUESS_DISTANCE * size:
        return None
    pupil = filled(labels == best)
    around = cv2.dilate(pupil.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    weight = np.clip((60.0 - val) / 40.0, 0.0, 1.0) * around
    weight[pupil] = 1.0
    ys, xs = np.mgrid[0:val.shape[0], 0:val.shape[1]]
    total = weight.sum()
    return np.array([(weight * xs).sum() / total, (weight * ys).sum() / total]), pupil


def measure_eye(frame: np.ndarray, centre: tuple[float, float], size: float,
                guess_px: np.ndarray) -> EyeObservation | None:
    """The pupil and the eye opening in the square region (`centre`, `size`) of a BGR frame, the
    pupil nearest `guess_px`; None when no pupil is seen (closed lids, lost eye)."""
    patch, x0, y0 = eye_patch(frame, centre, size)
    if patch.shape[0] < 8 or patch.shape[1] < 8:
        return None
    hsv = cv2.cvtColor(patch, cv2.COLOR_BGR2HSV).astype(np.float32)
    sat, val = hsv[..., 1], hsv[..., 2]
    found = _pupil(val, np.asarray(guess_px, np.float64) - (x0, y0), size)
    if found is None:
        return None
    p, pupil = found
    sclera = (sat < 60) & (val > 40)
    iris = (sat > 135) & (val < 150)
    # dark: the pupil (black) and the lash line (dark but saturated), not a dark grey background
    dark = (val < 15) | ((val < 50) & (sat > 70))
    opening_mask = sclera | iris | dark
    _, labels2 = cv2.connectedComponents(opening_mask.astype(np.uint8))
    k2 = labels2[int(round(p[1])), int(round(p[0]))]
    if k2 == 0:
        return None
    opening = filled(labels2 == k2)
    ys, xs = np.mgrid[0:patch.shape[0], 0:patch.shape[1]]
    # horizontally the opening's centroid; vertically its lower edge (the lower lid, which does not
    # follow the gaze as the upper lid does) across its middle 60 %
    cols = np.flatnonzero(opening.any(axis=0))
    lo, hi = cols[0] + 0.2 * (cols[-1] - cols[0]), cols[0] + 0.8 * (cols[-1] - cols[0])
    mid = [c for c in cols if lo <= c <= hi]
    bottom = float(np.mean([np.flatnonzero(opening[:, c])[-1] for c in mid])) if mid else float(ys[opening].max())
    o = np.array([xs[opening].mean(), bottom])
    return EyeObservation(p + (x0, y0), o + (x0, y0), float(pupil.sum()), float(opening.sum()))


def refine_pupil(frame: np.ndarray, corners_px: np.ndarray, guess_px: np.ndarray) -> np.ndarray | None:
    """The pupil centre (x, y image pixels) of one eye of a BGR frame: the eye region is
    `EYE_REGION_SCALE` × the distance of the eye's two corners (`corners_px`, (2, 2)) around their
    midpoint; the pupil the dark blob nearest `guess_px`. None when none is seen."""
    c = np.asarray(corners_px, np.float64).reshape(2, 2)
    size = float(np.hypot(*(c[1] - c[0]))) * EYE_REGION_SCALE
    mid = c.mean(axis=0)
    patch, x0, y0 = eye_patch(frame, (float(mid[0]), float(mid[1])), size)
    if patch.shape[0] < 8 or patch.shape[1] < 8:
        return None
    val = cv2.cvtColor(patch, cv2.COLOR_BGR2HSV)[..., 2].astype(np.float32)
    found = _pupil(val, np.asarray(guess_px, np.float64).reshape(2) - (x0, y0), size)
    return None if found is None else found[0] + (x0, y0)
