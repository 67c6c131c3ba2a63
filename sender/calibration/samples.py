"""A calibration's samples and their fit: the uncalibrated on-screen gaze collected while the
targets are shown, and the profile fitted from them (what `gazelink calibrate` and a meeting's
live calibration both do; see gazelink.commands.calibrate for the method)."""

from __future__ import annotations

import logging
import math
from typing import TypedDict

import numpy as np

from gazelink.protocol.layout import Site
from gazelink.sender.calibration.fit import CalibrationError, Model, fit_correction, metres_to_degrees
from gazelink.sender.calibration.profile import PoseCorrection, Profile
from gazelink.sender.calibration.targets import TargetList, pairs_from_samples
from gazelink.sender.head_pose import head_yaw_deg

log = logging.getLogger("gazelink.calibrate")


class Collector:
    """Uncalibrated on-screen gaze points and viewer distances, per frame."""

    def __init__(self) -> None:
        self.t_ns: list[int] = []
        self.points: list[tuple[float, float]] = []
        self.distances: list[float] = []
        #: Per frame (NaN without a head): the eyes' distance from the screen and the head's yaw.
        self.poses: list[tuple[float, float]] = []
        self.frames = 0
        self.lost = 0

    def add(self, t_ns: int, result: object) -> None:
        self.frames += 1
        raw = getattr(result, "screen_raw", None)
        head = getattr(result, "head_estimate", None)
        self.t_ns.append(t_ns)
        if head is None:
            self.poses.append((math.nan, math.nan))
        else:
            self.poses.append((float(head.display.position[2]), head_yaw_deg(head.display.rotation)))
        if raw is None or head is None:
            self.lost += 1
            self.points.append((math.nan, math.nan))
            return
        self.points.append((float(raw[0]), float(raw[1])))
        self.distances.append(float(head.display.position[2]))


#: The models a further pose's correction may use.
POSE_MODELS = (Model.OFFSET,)


def _pose_of(targets: TargetList, samples: Collector, origin_ns: int) -> tuple[float, float] | None:
    """The median (distance, yaw) over the frames shown these targets (after settling)."""
    t = (np.asarray(samples.t_ns, np.int64) - origin_ns) / 1e9
    poses = np.asarray(samples.poses, np.float64).reshape(-1, 2)
    sel = np.zeros(len(t), bool)
    for target in targets.targets:
        sel |= (t >= target.start_s + targets.settle_s) & (t < target.end_s)
    sel &= np.all(np.isfinite(poses), axis=1)
    if not sel.any():
        return None
    d, y = np.median(poses[sel], axis=0)
    return float(d), float(y)


class PoseReport(TypedDict):
    """One head pose's own correction, in `FitReport.poses`."""

    pose: str
    distance_m: float
    yaw_deg: float
    targets_used: int
    model: str
    loo_rms_deg: float
    error_before_deg: list[float]
    error_after_deg: list[float]


class FitReport(TypedDict):
    """What `fit_profile` measured; written as JSON by --report."""

    targets: int
    targets_used: int
    frames: int
    frames_without_gaze: int
    viewer_distance_m: float
    yaw_deg: float
    model: str
    error_before_deg: list[float]
    error_after_deg: list[float]
    fit_rms_deg: float
    loo_rms_deg: float
    estimated: list[list[float]]
    true: list[list[float]]
    poses: list[PoseReport]


def fit_profile(targets: TargetList, samples: Collector, origin_ns: int, user: str, site: Site,
                models: tuple[Model, ...] = tuple(Model)) -> tuple[Profile, FitReport]:
    """The profile from the collected samples, and a report of the fit: the rest pose's targets
    (pose "") give the main correction; each other pose label its own, at the pose measured
    while its targets were shown."""
    rest = targets.subset("")
    if not rest.targets:
        raise CalibrationError("the target list has no targets at the rest pose (pose = \"\")")
    distance = float(np.median(samples.distances)) if samples.distances else site.display.distance
    pose = _pose_of(rest, samples, origin_ns)
    if pose is not None:
        distance = pose[0]
    distance = min(max(distance, 0.1), 10.0)
    est, true = pairs_from_samples(rest, np.asarray(samples.t_ns, np.int64), np.asarray(samples.points),
                                   origin_ns=origin_ns)
    if len(est) < 3:
        raise CalibrationError(f"only {len(est)} of {len(rest.targets)} targets had enough gaze samples "
                               f"({samples.lost} of {samples.frames} frames without a face or gaze); "
                               "look at each target until it moves, and keep your face in view")
    correction = fit_correction(est, true, targets.scale, models=models)
    before = np.linalg.norm(est - true, axis=1)
    after = np.linalg.norm(correction.apply(est) - true, axis=1)
    extra = []
    pose_reports: list[PoseReport] = []
    for label in targets.poses():
        if not label:
            continue
        subset = targets.subset(label)
        p_est, p_true = pairs_from_samples(subset, np.asarray(samples.t_ns, np.int64), np.asarray(samples.points),
                                           origin_ns=origin_ns)
        where = _pose_of(subset, samples, origin_ns)
        if len(p_est) < 3 or where is None:
            log.warning("pose %r: only %d of %d targets had enough gaze samples; left out", label, len(p_est),
                        len(subset.targets))
            continue
        # five targets: an offset only (an affine fit to five noisy points extrapolates wildly)
        c = fit_correction(p_est, p_true, targets.scale, models=tuple(m for m in models if m in POSE_MODELS) or models)
        extra.append(PoseCorrection(label, min(max(where[0], 0.1), 10.0), max(min(where[1], 90.0), -90.0), c))
        pose_reports.append({
            "pose": label, "distance_m": where[0], "yaw_deg": where[1], "targets_used": len(p_est),
            "model": c.model.value, "loo_rms_deg": float(metres_to_degrees(c.loo_rms_m, where[0])),
            "error_before_deg": [float(v) for v in metres_to_degrees(np.linalg.norm(p_est - p_true, axis=1), where[0])],
            "error_after_deg": [float(v) for v in metres_to_degrees(np.linalg.norm(c.apply(p_est) - p_true, axis=1),
                                                                     where[0])],
        })
    profile = Profile(user, correction, targets.display_width, targets.display_height, distance,
                      pose[1] if pose is not None else 0.0, tuple(extra))
    report: FitReport = {
        "targets": len(rest.targets), "targets_used": len(est), "frames": samples.frames,
        "frames_without_gaze": samples.lost, "viewer_distance_m": distance, "yaw_deg": profile.yaw_deg,
        "model": correction.model.value,
        "error_before_deg": [float(v) for v in metres_to_degrees(before, distance)],
        "error_after_deg": [float(v) for v in metres_to_degrees(after, distance)],
        "fit_rms_deg": float(metres_to_degrees(correction.fit_rms_m, distance)),
        "loo_rms_deg": float(metres_to_degrees(correction.loo_rms_m, distance)),
        "estimated": est.tolist(), "true": true.tolist(), "poses": pose_reports,
    }
    return profile, report
