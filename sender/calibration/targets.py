"""Calibration targets: where each is on the screen and when it is shown, the usual grid and
the further head poses, and the (estimated, true) pairs a stream of gaze samples gives."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CalibrationTarget:
    x: float
    y: float
    start_s: float = 0.0
    end_s: float = 0.0
    #: Which head pose the user holds for this target ("" the rest pose; others, e.g. "left",
    #: each get their own correction, applied near the pose measured while they were shown).
    pose: str = ""


@dataclass(frozen=True)
class TargetList:
    display_width: float
    display_height: float
    targets: tuple[CalibrationTarget, ...]
    settle_s: float = 0.6

    @property
    def scale(self) -> tuple[float, float]:
        return (self.display_width / 2.0, self.display_height / 2.0)

    def points(self) -> np.ndarray:
        return np.array([(t.x, t.y) for t in self.targets], np.float64).reshape(-1, 2)

    def poses(self) -> tuple[str, ...]:
        """The pose labels, in order of first appearance (the rest pose, "", first if present)."""
        seen = list(dict.fromkeys(t.pose for t in self.targets))
        return tuple(sorted(seen, key=lambda p: p != ""))

    def subset(self, pose: str) -> TargetList:
        return TargetList(self.display_width, self.display_height,
                          tuple(t for t in self.targets if t.pose == pose), self.settle_s)


def standard_grid(display_width: float, display_height: float, margin: float = 0.1,
                  dwell_s: float = 2.0, settle_s: float = 0.6) -> TargetList:
    """The usual 9-point grid: 3 × 3 at `margin` (fraction of the size) in from each edge, shown
    one after another for `dwell_s` each in reading order (top left first, the centre fifth).

    `display_width` and `display_height` are protocol.layout.Display's width and height."""
    if not (display_width > 0 and display_height > 0 and 0 <= margin < 0.5 and dwell_s > settle_s >= 0):
        raise ValueError("need a positive display size, 0 <= margin < 0.5 and dwell_s > settle_s >= 0")
    xs = np.array([-1.0, 0.0, 1.0]) * display_width * (0.5 - margin)
    ys = np.array([1.0, 0.0, -1.0]) * display_height * (0.5 - margin)
    targets: list[CalibrationTarget] = []
    for y in ys:
        for x in xs:
            k = len(targets)
            targets.append(CalibrationTarget(float(x), float(y), k * dwell_s, (k + 1) * dwell_s))
    return TargetList(display_width, display_height, tuple(targets), settle_s)


#: The head poses `with_poses` adds after the grid, and what the user is asked to do for each.
POSE_INSTRUCTIONS = {
    "left": "turn your head to your left (about 25°) and keep following the dots with your eyes",
    "right": "turn your head to your right (about 25°) and keep following the dots with your eyes",
    "near": "lean in, closer to the screen (about 50 cm)",
    "far": "lean back, farther from the screen (about 1 m)",
}


def with_poses(grid: TargetList, poses: tuple[str, ...], pause_s: float = 2.0,
               dwell_s: float | None = None) -> TargetList:
    """`grid` followed, for each pose label, by a pause of `pause_s` (to take the pose) and five
    targets — the centre and the grid's four corners — held in that pose."""
    targets = list(grid.targets)
    if not targets:
        raise ValueError("the grid has no targets")
    dwell = dwell_s if dwell_s is not None else targets[0].end_s - targets[0].start_s
    xs = [t.x for t in grid.targets]
    ys = [t.y for t in grid.targets]
    points = [(0.0, 0.0), (min(xs), max(ys)), (max(xs), max(ys)), (min(xs), min(ys)), (max(xs), min(ys))]
    t = max(tg.end_s for tg in targets)
    for pose in poses:
        if not pose or pose != pose.strip() or len(pose) > 32:
            raise ValueError(f"pose label {pose!r}: 1 to 32 characters, no surrounding spaces")
        t += pause_s
        for x, y in points:
            targets.append(CalibrationTarget(float(x), float(y), t, t + dwell, pose))
            t += dwell
    return TargetList(grid.display_width, grid.display_height, tuple(targets), grid.settle_s)


def pairs_from_samples(targets: TargetList, t_ns: np.ndarray, points: np.ndarray,
                       origin_ns: int = 0, min_samples: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """(estimated, true) pairs from a stream of estimated gaze points: for each target, the median
    of the finite points sampled from start + settle to end (times relative to `origin_ns`).
    Targets with fewer than `min_samples` usable samples (the user blinked through it, no face)
    are left out."""
    t = (np.asarray(t_ns, np.int64) - origin_ns) / 1e9
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    if len(t) != len(pts):
        raise ValueError(f"{len(t)} timestamps but {len(pts)} points")
    finite = np.all(np.isfinite(pts), axis=1)
    est, tru = [], []
    for target in targets.targets:
        sel = finite & (t >= target.start_s + targets.settle_s) & (t < target.end_s)
        if np.count_nonzero(sel) >= min_samples:
            est.append(np.median(pts[sel], axis=0))
            tru.append((target.x, target.y))
    return np.array(est, np.float64).reshape(-1, 2), np.array(tru, np.float64).reshape(-1, 2)
