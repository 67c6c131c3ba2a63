"""The estimators' shared tail: from a gaze direction (display frame) to the published GazeState.

The camera pipeline (sender.estimator.GazeEstimator) and the HID one (HidEstimator) differ in how
they find where the eyes are and where they look; from there on they are one: the fixation
filter, the room resolution (snapping to a remote participant's eyes, else the first thing in
the room behind the screen), the gaze error snapping allows for, the fixation point held while
nothing new is known (first: a metre in front of the seat), the blink counter (wrapping at
2**32 like the wire field) and the LOST state when nothing is tracked.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from gazelink.protocol.layout import SessionLayout
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.sender.calibration import Profile, metres_to_degrees
from gazelink.sender.fixation import FixationParams, FixationTracker, GazeSample
from gazelink.sender.gaze import Ray, screen_hit
from gazelink.sender.room_hit import Hit, cast, on_screen_point, room_scene, seat_poses
from gazelink.sender.snapping import SnapParams, SnapResult, TargetSnapper, degrees_to_metres

#: The fixation point's bound on the wire (metres, each axis).
FIXATION_LIMIT_M = 99.0


class RoomResolver:
    """A gaze ray from the eye midpoint (display frame) → the on-screen point → snapping to a
    remote participant's eyes, else the first thing in the room behind the screen."""

    def __init__(self, layout: SessionLayout, site_id: str, snap: SnapParams | None = None) -> None:
        self.layout = layout
        self.site = layout.site(site_id)
        self.snapper = TargetSnapper(snap)
        self.centre, self.rotation = self.site.display_pose()
        self.set_remote_heads(seat_poses(layout, site_id))

    def set_remote_heads(self, heads: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> None:
        self.heads = {k: (np.asarray(p, np.float64), np.asarray(r, np.float64)) for k, (p, r) in heads.items()}
        self.scene = room_scene(self.layout, self.heads)

    def screen_targets(self, eye_display: np.ndarray) -> dict[str, tuple[float, float]]:
        """Where each remote participant's eye midpoint is drawn on this site's screen (those
        that are on it), for a viewer whose eyes are at `eye_display`."""
        d = self.site.display
        out = {}
        for site_id, (pos, _) in self.heads.items():
            s = on_screen_point(eye_display, self.rotation.T @ (pos - self.centre))
            if s is not None and abs(s[0]) <= d.width / 2 and abs(s[1]) <= d.height / 2:
                out[site_id] = s
        return out

    def resolve(self, eye_display: np.ndarray, direction_display: np.ndarray, error_deg: float
                ) -> tuple[tuple[float, float] | None, Ray, Hit | None, SnapResult]:
        """(on-screen point, room ray, room hit (None when snapped), snap result)."""
        ray_d = Ray(np.asarray(eye_display, np.float64), np.asarray(direction_display, np.float64))
        screen = screen_hit(ray_d)
        ray_room = ray_d.transformed(self.centre, self.rotation)
        radius = degrees_to_metres(error_deg, max(float(eye_display[2]), 0.05))
        snap = self.snapper.update(screen, self.screen_targets(eye_display), radius)
        if snap.target:
            return screen, ray_room, None, snap
        # the screen plane is where the room begins for this viewer
        dz = float(ray_d.direction[2])
        t_screen = -float(eye_display[2]) / dz if dz < -1e-6 else 0.0
        return screen, ray_room, cast(self.scene, ray_room, max(t_screen, 0.0)), snap


@dataclass(frozen=True)
class Resolved:
    """One sample through the tail: the state to publish and how it was reached."""

    gaze: GazeState
    screen_point: tuple[float, float] | None = None
    ray_room: Ray | None = None
    hit: Hit | None = None
    snap: SnapResult | None = None


class GazeTail:
    """The fixation filter, room resolution, fixation point and blink counter of one participant.
    `gaze_error_deg` is the error snapping allows for without a profile; never less than
    `min_error_deg`."""

    def __init__(self, layout: SessionLayout, site_id: str, profile: Profile | None, *,
                 fixation: FixationParams, snap: SnapParams, gaze_error_deg: float, min_error_deg: float) -> None:
        self.profile = profile
        self.fixation = FixationTracker(fixation)
        self.room = RoomResolver(layout, site_id, snap)
        self.gaze_error_deg = gaze_error_deg
        self.min_error_deg = min_error_deg
        seat = layout.site(site_id).seat
        self.fixation_point = np.asarray(seat.eyes, np.float64) + seat.facing * 1.0
        self.blink_count = 0

    def error_deg(self) -> float:
        """The gaze error snapping allows for: the profile's leave-one-out error (or the
        configured guess), combined with the filter's current jitter."""
        base = self.gaze_error_deg
        if self.profile is not None and self.profile.correction.loo_rms_m > 0:
            base = float(metres_to_degrees(self.profile.correction.loo_rms_m, self.profile.viewer_distance))
        return max(math.hypot(base, self.fixation.jitter_deg), self.min_error_deg)

    def next_blink(self) -> int:
        """Count one more blink; its number (the wire's counter wraps at 2**32)."""
        self.blink_count = (self.blink_count + 1) % 2**32
        return self.blink_count

    def filter(self, t_ns: int, direction: np.ndarray | None, quality: float) -> GazeSample:
        """The fixation filter's step for a tracked participant (`direction` None: no gaze this time)."""
        return self.fixation.update(t_ns, direction, quality=quality, face_found=True)

    def resolve(self, sample: GazeSample, eye_display: np.ndarray | None, lids: tuple[float, float]) -> Resolved:
        """The filtered `sample` (`filter`'s) resolved in the room from `eye_display`; lids in 0..1."""
        screen, ray_room, hit, snap, target = None, None, None, None, ""
        if sample.direction is not None and eye_display is not None:
            screen, ray_room, hit, snap = self.room.resolve(np.asarray(eye_display), sample.direction,
                                                            self.error_deg())
            target = snap.target
            if target:
                self.fixation_point = self.room.heads[target][0].copy()
            elif hit is not None:
                self.fixation_point = hit.point
        confidence = sample.confidence if sample.direction is not None else 0.0
        gaze = self._state(lids, confidence, sample.state, target)
        return Resolved(gaze, screen, ray_room, hit, snap)

    def lost(self, t_ns: int, lids: tuple[float, float]) -> Resolved:
        """Nothing tracked: the filter and snapper forget, the last fixation is held, confidence 0."""
        self.fixation.update(t_ns, None, face_found=False)
        snap = self.room.snapper.update(None, {}, math.inf)
        return Resolved(self._state(lids, 0.0, TrackingState.LOST, ""), snap=snap)

    def _state(self, lids: tuple[float, float], confidence: float, tracking: TrackingState,
               target: str) -> GazeState:
        x, y, z = (float(v) for v in np.clip(self.fixation_point, -FIXATION_LIMIT_M, FIXATION_LIMIT_M))
        return GazeState((x, y, z), unit(lids[0]), unit(lids[1]),
                         unit(confidence), tracking, target, self.blink_count)


def unit(x: float) -> float:
    """`x` clamped to 0..1; 0 where it is not a number."""
    return float(min(max(x, 0.0), 1.0)) if math.isfinite(x) else 0.0
