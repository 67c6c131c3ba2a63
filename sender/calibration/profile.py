"""A user's calibration profile: the correction fitted at the rest pose, those fitted in further
head poses, and how they blend at the pose the head is in now."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from gazelink.sender.calibration.fit import Correction

USER_PATTERN = re.compile(r"[^\x00-\x1f\x7f]{1,64}")
#: A correction is fitted at one head pose (the viewer's distance and facing the screen) and
#: does not carry to others: the estimator's errors depend on the pose (at ±35° yaw or twice the
#: distance its gains differ by up to 2×), and a correction applied there made the gaze ~50 %
#: worse (bench/bench_accuracy.py). So it is applied in full at the calibration pose and fades
#: with a Gaussian in the distance change (this many metres) and the head's turn away from
#: facing the screen (this many degrees).
POSE_FADE_DISTANCE_M = 0.3
POSE_FADE_TURN_DEG = 20.0
#: Keeps the inverse-square interpolation between calibrated poses finite at a pose (q² units).
POSE_BLEND_SOFTENING = 0.05


@dataclass(frozen=True)
class PoseCorrection:
    """A correction fitted with the head held in another pose (`CalibrationTarget.pose`)."""

    label: str
    #: The eyes' distance from the screen and the head's signed turn from facing it (degrees,
    #: sender.estimator.head_yaw_deg), medians over that pose's targets.
    distance: float
    yaw_deg: float
    correction: Correction


@dataclass(frozen=True)
class Profile:
    user: str
    correction: Correction
    display_width: float
    display_height: float
    #: The viewer's distance from the screen when calibrated (for errors in degrees).
    viewer_distance: float = 0.65
    #: The head's signed turn from facing the screen when `correction` was fitted.
    yaw_deg: float = 0.0
    #: Corrections fitted in other head poses.
    poses: tuple[PoseCorrection, ...] = ()

    def __post_init__(self) -> None:
        if not USER_PATTERN.fullmatch(self.user):
            raise ValueError("user: 1 to 64 characters, no control characters")

    def apply(self, points: np.ndarray) -> np.ndarray:
        return self.correction.apply(points)

    def _entries(self) -> list[tuple[float, float, Correction]]:
        return [(self.viewer_distance, self.yaw_deg, self.correction)] + \
            [(p.distance, p.yaw_deg, p.correction) for p in self.poses]

    @staticmethod
    def _q2(d0: float, y0: float, distance_m: float, yaw_deg: float) -> float:
        dd = (distance_m - d0) / POSE_FADE_DISTANCE_M
        dt = (yaw_deg - y0) / POSE_FADE_TURN_DEG
        return dd * dd + dt * dt

    def pose_weight(self, distance_m: float, yaw_deg: float) -> float:
        """How much of the main correction applies with the eyes `distance_m` from the screen and
        the head turned `yaw_deg` from facing it, were it the only one: 1 at its calibration pose,
        fading away (a Gaussian of POSE_FADE_DISTANCE_M and POSE_FADE_TURN_DEG)."""
        return math.exp(-self._q2(self.viewer_distance, self.yaw_deg, distance_m, yaw_deg))

    def apply_at(self, points: np.ndarray, distance_m: float, yaw_deg: float) -> np.ndarray:
        """Corrected point(s) in this pose. With one calibrated pose, its correction times
        `pose_weight`. With several, their corrections are interpolated — inverse-square
        weights in the pose distance q (POSE_FADE units), so at a calibrated pose its own
        correction rules and half-way between two they share — and the result fades like a
        Gaussian in the distance to the nearest calibrated pose."""
        p = np.asarray(points, np.float64)
        entries = self._entries()
        q2 = [self._q2(d0, y0, distance_m, yaw_deg) for d0, y0, _ in entries]
        strength = math.exp(-min(q2))
        if strength <= 1e-9:
            return p
        weights = [1.0 / (q + POSE_BLEND_SOFTENING) ** 2 for q in q2]
        total = sum(w * (c.apply(p) - p) for w, (_, _, c) in zip(weights, entries, strict=True))
        return p + strength * total / sum(weights)
