"""Frames, units and clocks shared by the interop outputs. Pure functions, no I/O.

gazelink's messages give a fixation point in the room frame (metres, y up) and a head pose
(HeadPose: the head frame's origin is the eye midpoint; x towards the person's left, y up,
z forward). The foreign protocols want per-eye angles in the head, a point on a display, or
Unity's left-handed axes (+x right, +y up, +z forward). What they share:

- eye centres: the eye midpoint ± half the interpupillary distance along the head's x axis
  (the left eye at +x: x points to the person's left);
- eye angles (`EyeAngles`): yaw positive to the person's right, pitch positive down, degrees —
  VRChat's convention, and Unity's Euler angles for an eye bone;
- lid closure: 1 − openness, or 1 while a blink event says the eyes are shut.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, HeadPose, point3

#: Typical adult interpupillary distance (m); gazelink does not send the sender's own.
DEFAULT_IPD_M = 0.063


@dataclass(frozen=True, slots=True)
class EyeAngles:
    """One eye's line of sight in its head: degrees, yaw + to the right, pitch + down."""

    yaw_deg: float
    pitch_deg: float


def quat_to_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z), the protocol's order."""
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def eye_centres_room(head: HeadPose, ipd_m: float = DEFAULT_IPD_M) -> tuple[np.ndarray, np.ndarray]:
    """(left, right) eye centres in the room frame."""
    rot = quat_to_matrix(head.orientation)
    mid = np.asarray(head.position, np.float64)
    half = rot[:, 0] * (ipd_m / 2)  # the head's x axis points to the person's left
    return mid + half, mid - half


def angles_in_head(direction_head: np.ndarray) -> EyeAngles:
    """A direction in the head frame (x left, y up, z forward) as yaw right / pitch down."""
    d = np.asarray(direction_head, np.float64)
    d = d / np.linalg.norm(d)
    yaw = math.degrees(math.atan2(-d[0], d[2]))
    pitch = math.degrees(math.atan2(-d[1], math.hypot(d[0], d[2])))
    return EyeAngles(yaw, pitch)


def eye_angles(gaze: GazeState, head: HeadPose, ipd_m: float = DEFAULT_IPD_M) -> tuple[EyeAngles, EyeAngles]:
    """Each eye's angles so that its line of sight meets the fixation point (vergence follows)."""
    rot = quat_to_matrix(head.orientation)
    point = np.asarray(gaze.fixation, np.float64)
    out = []
    for centre in eye_centres_room(head, ipd_m):
        direction = point - centre
        if np.linalg.norm(direction) < 1e-6:
            direction = rot[:, 2]  # a fixation inside the eye: look straight ahead
        out.append(angles_in_head(rot.T @ direction))
    return out[0], out[1]


def fixation_in_head(gaze: GazeState, head: HeadPose) -> np.ndarray:
    """The fixation point in the head frame (m)."""
    rot = quat_to_matrix(head.orientation)
    return rot.T @ (np.asarray(gaze.fixation, np.float64) - np.asarray(head.position, np.float64))


def unity_quaternion(angles: EyeAngles) -> tuple[float, float, float, float]:
    """Unity's local rotation (x, y, z, w) turning +z forward to the eye's line of sight: Unity
    applies Euler angles as z, then x (pitch, + down), then y (yaw, + right)."""
    hy, hp = math.radians(angles.yaw_deg) / 2, math.radians(angles.pitch_deg) / 2
    # q = q_y(yaw) * q_x(pitch)
    return (math.cos(hy) * math.sin(hp), math.sin(hy) * math.cos(hp),
            -math.sin(hy) * math.sin(hp), math.cos(hy) * math.cos(hp))


def head_to_unity(v: np.ndarray) -> tuple[float, float, float]:
    """A vector in the head frame (x left) in Unity's axes (x right): the handedness flips."""
    return (-float(v[0]), float(v[1]), float(v[2]))


@dataclass(frozen=True, slots=True)
class DisplayPlane:
    """A display in the room (the sender's, from its layout): centre, and rotation whose
    columns are x right, y up, z towards the viewer; width and height in metres."""

    centre: np.ndarray
    rotation: np.ndarray
    width_m: float
    height_m: float

    def norm_pos(self, eye_room: np.ndarray, point_room: np.ndarray) -> tuple[float, float] | None:
        """Where the ray from the eye through the point crosses the display, normalised with
        the origin at the bottom left (Pupil's convention; may lie outside 0..1); None when the
        ray runs parallel to the display or away from it."""
        eye = self.rotation.T @ (np.asarray(eye_room, np.float64) - self.centre)
        point = self.rotation.T @ (np.asarray(point_room, np.float64) - self.centre)
        d = point - eye
        if abs(d[2]) < 1e-9:
            return None
        s = -eye[2] / d[2]
        if s <= 0:
            return None
        hit = eye + s * d
        return (float(hit[0] / self.width_m + 0.5), float(hit[1] / self.height_m + 0.5))


class LidClosure:
    """How closed the eyes are now: 1 − openness from the gaze state, or fully closed while a
    blink event (mapped to local time) says so. Blink events arrive at onset with their
    duration; the state's openness alone would miss a 150 ms blink between two samples."""

    def __init__(self) -> None:
        self._blinks: list[tuple[int, int, Eyes]] = []  # (start, end, eyes), local ns

    def blink(self, event: BlinkEvent, start_local_ns: int) -> None:
        self._blinks.append((start_local_ns, start_local_ns + event.duration_ns, event.eyes))
        del self._blinks[:-8]

    def closed(self, gaze: GazeState | None, now_ns: int) -> tuple[float, float]:
        """(left, right) closure, 0 open .. 1 shut."""
        left = 1.0 - gaze.openness_left if gaze is not None else 0.0
        right = 1.0 - gaze.openness_right if gaze is not None else 0.0
        for start, end, eyes in self._blinks:
            if start <= now_ns < end:
                left = 1.0 if eyes & Eyes.LEFT else left
                right = 1.0 if eyes & Eyes.RIGHT else right
        return left, right


def seated_head(eyes: tuple[float, float, float], yaw_deg: float) -> HeadPose:
    """The head pose of a participant sitting still at a seat (when no HeadPose has come)."""
    half = math.radians(yaw_deg) / 2
    return HeadPose(point3(eyes), (math.cos(half), 0.0, math.sin(half), 0.0))
