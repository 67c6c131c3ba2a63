"""Crop regions: a rotated square in the image (`Roi`), and where the face and eye crops go."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from gazelink.sender.landmarks.config import ROLL_POINTS

@dataclass(frozen=True)
class Roi:
    """A square image region, rotated by `angle` (radians; the region's x axis is
    (cos a, sin a) in image coordinates, so positive is clockwise on screen)."""

    center: tuple[float, float]  # pixels
    size: float                  # side, pixels
    angle: float = 0.0

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        c, s = math.cos(self.angle), math.sin(self.angle)
        return np.array([c, s]), np.array([-s, c])

    def to_image(self, unit: np.ndarray) -> np.ndarray:
        """Points in the region's unit square ((0, 0) its top-left edge, (1, 1) bottom-right)
        → image pixels."""
        ax, ay = self.axes()
        u = np.asarray(unit, dtype=np.float64)
        return (np.asarray(self.center) + (u[..., :1] - 0.5) * self.size * ax
                + (u[..., 1:2] - 0.5) * self.size * ay)

    def to_unit(self, points: np.ndarray) -> np.ndarray:
        """Image pixels → the region's unit square (the inverse of `to_image`)."""
        ax, ay = self.axes()
        d = np.asarray(points, dtype=np.float64)[..., :2] - np.asarray(self.center)
        return np.stack([d @ ax / self.size + 0.5, d @ ay / self.size + 0.5], axis=-1)

    def crop(self, frame: np.ndarray, n: int, mirror: bool = False) -> np.ndarray:
        """The region resampled to n×n pixels (edge pixels repeated outside the frame);
        `mirror` flips it left-right."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        step = self.size / n
        # crop pixel (u, v) has its centre at unit ((u + .5) / n, (v + .5) / n); the matrix is
        # formed from Python floats (the same operations as on the axis vectors, so the same
        # bits) because a handful of tiny numpy arrays cost more than the 64×64 warp itself
        k = (0.5 / n - 0.5) * self.size
        forward = np.array([[step * c, step * -s, self.center[0] + k * (c + -s)],
                            [step * s, step * c, self.center[1] + k * (s + c)]])
        out = cv2.warpAffine(frame, forward, (n, n), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                             borderMode=cv2.BORDER_REPLICATE)
        # cv2.flip writes the mirrored copy in one pass (numpy's reversed-stride copy is ~3× slower)
        return cv2.flip(out, 1) if mirror else out


def landmarks_roi(lm: np.ndarray, scale: float) -> Roi:
    """The face crop for the next frame: level with the outer eye corners, around the
    landmarks' extent in that rotated frame, enlarged by `scale`."""
    d = lm[ROLL_POINTS[1], :2] - lm[ROLL_POINTS[0], :2]
    angle = math.atan2(d[1], d[0])
    c, s = math.cos(angle), math.sin(angle)
    rot = lm[:, :2] @ np.array([[c, -s], [s, c]])  # coordinates along the rotated axes
    lo, hi = rot.min(0), rot.max(0)
    mid = (lo + hi) / 2
    centre = mid @ np.array([[c, s], [-s, c]])
    return Roi((float(centre[0]), float(centre[1])), float((hi - lo).max() * scale), angle)


def settled_roi(previous: Roi, new: Roi, tolerance: float) -> Roi:
    """`previous` while `new` is within `tolerance` × its side of it (centre, size; the angle
    within `tolerance` radians), else `new`."""
    limit = tolerance * previous.size
    if (math.hypot(new.center[0] - previous.center[0], new.center[1] - previous.center[1]) < limit
            and abs(new.size - previous.size) < limit and abs(new.angle - previous.angle) < tolerance):
        return previous
    return new


def eye_roi(lm: np.ndarray, corners: tuple[int, int], scale: float) -> Roi:
    """The iris crop: centred between the two corners, level with them, `scale` × their
    distance wide."""
    a, b = lm[corners[0], :2], lm[corners[1], :2]
    d = b - a
    centre = (a + b) / 2
    return Roi((float(centre[0]), float(centre[1])), float(np.hypot(*d) * scale),
               math.atan2(d[1], d[0]))
