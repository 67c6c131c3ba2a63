"""Target snapping: a gaze point near a remote participant's eyes on screen becomes that participant.

Input per frame: the gaze point on the screen plane (display frame, metres; None while no eye is
trusted), the on-screen points of the remote participants' eye midpoints (site id → (x, y)), and
the estimator's error radius on the screen (metres; `degrees_to_metres` converts an angular error
at the viewer's distance).

Hysteresis: a target is taken once the gaze has been within `snap_radius` (the error radius ×
`snap_factor`) of it for `acquire_frames` frames, and kept until the gaze has been beyond
`release_factor` × the error radius for `release_frames` frames in a row. Between the two radii
the current choice stands, so a gaze wobbling around the edge does not flicker. A missing gaze
(a blink) keeps the current target for `hold_frames` frames. A target that leaves the screen (no
longer in `targets`) is dropped at once. When several are in reach the nearest wins; a snapped
gaze switches straight to another target only when it is beyond the current one's release
radius and within the other's snap radius.

The result's `point` is the target's on-screen point when snapped, else the gaze point; the send
loop turns a target id into that participant's eye midpoint in the room.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SnapParams:
    snap_factor: float = 1.0
    release_factor: float = 1.5
    acquire_frames: int = 1
    release_frames: int = 3
    hold_frames: int = 15
    #: The error radius is clamped to this range (metres): never so small that the estimator's
    #: own jitter releases, never so large that the whole screen snaps.
    min_radius_m: float = 0.01
    max_radius_m: float = 0.15

    def __post_init__(self) -> None:
        if not 0 < self.snap_factor <= self.release_factor:
            raise ValueError("need 0 < snap_factor <= release_factor")
        if self.acquire_frames < 1 or self.release_frames < 1 or self.hold_frames < 0:
            raise ValueError("acquire_frames and release_frames >= 1, hold_frames >= 0")
        if not 0 < self.min_radius_m <= self.max_radius_m:
            raise ValueError("need 0 < min_radius_m <= max_radius_m")


@dataclass(frozen=True)
class SnapResult:
    #: The snapped participant's site id, or "" for none.
    target: str
    #: The target's on-screen point when snapped, else the gaze point (None if neither).
    point: tuple[float, float] | None
    #: Gaze distance from the target's point (metres); NaN when there is no target or no gaze.
    distance_m: float


def degrees_to_metres(error_deg: float, viewer_distance_m: float) -> float:
    """An angular error as a radius on the screen plane at the viewer's distance (straight on)."""
    return viewer_distance_m * math.tan(math.radians(error_deg))


class TargetSnapper:
    #: The snapped participant's site id, "" for none.
    target: str

    def __init__(self, params: SnapParams | None = None) -> None:
        self.params = params or SnapParams()
        self.reset()  # the one place the state starts from

    def reset(self) -> None:
        self.target, self._outside, self._missing = "", 0, 0
        self._candidate, self._candidate_frames = "", 0

    def update(self, gaze: np.ndarray | tuple[float, float] | None,
               targets: Mapping[str, tuple[float, float] | np.ndarray], error_radius_m: float) -> SnapResult:
        p = self.params
        radius = min(max(float(error_radius_m), p.min_radius_m), p.max_radius_m) \
            if math.isfinite(error_radius_m) else p.max_radius_m
        snap_r, release_r = radius * p.snap_factor, radius * p.release_factor
        points = {k: np.asarray(v, np.float64)[:2] for k, v in targets.items()
                  if np.all(np.isfinite(np.asarray(v, np.float64)[:2]))}
        if self.target and self.target not in points:
            self.reset()
        g = None if gaze is None else np.asarray(gaze, np.float64)[:2]
        if g is None or not np.all(np.isfinite(g)):
            self._missing += 1
            if self.target and self._missing > p.hold_frames:
                self.reset()
            self._candidate_frames = 0
            return self._result(None, points)
        self._missing = 0
        dist = {k: float(np.linalg.norm(g - v)) for k, v in points.items()}
        nearest = min((k for k in dist if dist[k] <= snap_r), key=dist.__getitem__, default="")
        if self.target:
            if dist[self.target] <= release_r:
                self._outside = 0
            else:
                self._outside += 1
                if nearest:  # looking at someone else now
                    self.target, self._outside = nearest, 0
                elif self._outside >= p.release_frames:
                    self.target, self._outside = "", 0
        if not self.target:
            if nearest and nearest == self._candidate:
                self._candidate_frames += 1
            else:
                self._candidate, self._candidate_frames = nearest, 1 if nearest else 0
            if nearest and self._candidate_frames >= p.acquire_frames:
                self.target, self._outside = nearest, 0
                self._candidate, self._candidate_frames = "", 0
        return self._result(g, points)

    def _result(self, gaze: np.ndarray | None, points: dict[str, np.ndarray]) -> SnapResult:
        if self.target:
            t = points[self.target]
            d = float(np.linalg.norm(gaze - t)) if gaze is not None else float("nan")
            return SnapResult(self.target, (float(t[0]), float(t[1])), d)
        point = None if gaze is None else (float(gaze[0]), float(gaze[1]))
        return SnapResult("", point, float("nan"))
