"""Iris reuse and alternation: when an eye's last iris-model run still stands for this frame
(the same crop region, `LandmarkConfig.iris_reuse`), and when one eye's run may be carried over
onto its new crop while the other runs (`LandmarkConfig.iris_alternate`)."""

from __future__ import annotations

import math

import numpy as np

from gazelink.sender.landmarks.results import Eye
from gazelink.sender.landmarks.roi import Roi

#: An eye crop counts as the same region when it moved by at most this (image pixels; its side
#: and angle alike, relatively): the reused run's landmarks are then that far off at most.
IRIS_REUSE_MAX_MOVE = 0.25


def same_region(a: Roi, b: Roi) -> bool:
    move = IRIS_REUSE_MAX_MOVE
    return (math.hypot(a.center[0] - b.center[0], a.center[1] - b.center[1]) <= move
            and abs(a.size - b.size) <= move and abs(a.angle - b.angle) * a.size <= move)


def carried(previous: Eye, roi: Roi) -> Eye:
    """`previous`'s run moved onto the crop `roi` (the eye moves with its crop, which follows the
    face), one frame older, marked carried."""
    scale = roi.size / previous.roi.size

    def move(points: np.ndarray) -> np.ndarray:
        out = np.empty_like(points)
        out[:, :2] = roi.to_image(previous.roi.to_unit(points))
        out[:, 2] = points[:, 2] * scale
        return out

    return Eye(move(previous.contour), move(previous.iris), roi, previous.age + 1, None, True)


def _lid_gap(eye: Eye) -> float:
    """The lids' vertical extent in the eye crop's unit square."""
    y = eye.roi.to_unit(eye.lid_contour)[:, 1]
    return float(y.max() - y.min())


def moving(ran: Eye, before: Eye, max_lid: float, max_iris: float) -> bool:
    """Whether an eye's new run shows its lids or iris moving against its last run (`before`,
    carried onto the same crop): then its fellow eye is moving too, and is not carried."""
    iris = ran.roi.to_unit(ran.iris[:1]) - ran.roi.to_unit(before.iris[:1])
    return abs(_lid_gap(ran) - _lid_gap(before)) > max_lid or float(np.hypot(*iris[0])) > max_iris
