"""Head pose from face-mesh landmarks: solvePnP against a small metric 3D face, then the pose in the
camera, display and room frames. Pure: landmarks in, pose out.

The head frame (protocol and avatar convention): origin at the midpoint of the two eyeball
centres, x towards the person's left, y up, z forward (out of the face); metres.

The 3D face (`FACE_MODEL`) is our own table of ten landmarks on an average adult face, in that
frame, in millimetres — rounded adult anthropometric proportions (biocular width ~90 mm,
intercanthal ~34 mm, mouth ~48 mm, nose tip ~38 mm below the eye line and ~36 mm in front of
the eyeball centres), checked against where the face mesh puts those points on our default
avatar rendered at known poses (every point within ~3 mm; tests/sender/test_head_pose.py
recovers the rendered poses). Points on the jaw (chin) are left out: they move when the person
talks. The eye corners sit near the eyeballs' equator plane (z ≈ 0): the canthi are about 10 mm
behind the cornea, whose apex is 12 mm in front of the eyeball centre.

PnP: SQPnP (Terzakis & Lourakis 2020) — globally optimal for these ten points, needs no initial
guess, and at ~20 µs it is faster here than OpenCV's iterative solver refining the previous
frame's pose (~90 µs). A solution is rejected (None) when the face would be behind the camera,
turned away from it, or its reprojection error exceeds `max_reprojection` × the face's size in
the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from gazelink.protocol.layout import Site
from gazelink.protocol.messages import HeadPose
from gazelink.sender.camera_config import CameraConfig, camera_pose_in_display

#: (face-mesh landmark index, x, y, z in mm in the head frame). Right/left are the person's own:
#: the right eye is at negative x.
FACE_MODEL: tuple[tuple[int, float, float, float], ...] = (
    (33, -45.0, 0.5, -4.0),   # right eye, outer corner (exocanthion)
    (133, -17.5, -1.5, 2.5),  # right eye, inner corner (endocanthion)
    (362, 17.5, -1.5, 2.5),   # left eye, inner corner
    (263, 45.0, 0.5, -4.0),   # left eye, outer corner
    (168, 0.0, 5.0, 14.0),    # nasion, between the eyes
    (6, 0.0, -5.0, 18.5),     # upper nose bridge
    (1, 0.0, -38.0, 36.0),    # nose tip (pronasale)
    (2, 0.0, -45.0, 24.0),    # below the tip (subnasale)
    (61, -22.5, -64.0, 6.0),  # right mouth corner (cheilion)
    (291, 22.5, -64.0, 6.0),  # left mouth corner
)
MODEL_INDICES = np.array([row[0] for row in FACE_MODEL])
MODEL_POINTS_M = np.array([row[1:] for row in FACE_MODEL], np.float64) / 1000.0


@dataclass(frozen=True)
class PoseParams:
    #: Reject a pose whose RMS reprojection error exceeds this fraction of the face's width in
    #: the image (outer eye corner to outer eye corner).
    max_reprojection: float = 0.15

    def __post_init__(self) -> None:
        if not self.max_reprojection > 0:
            raise ValueError("max_reprojection must be positive")


@dataclass(frozen=True)
class CameraPose:
    """The head in the camera frame: X_cam = rotation @ X_head + translation."""

    rotation: np.ndarray     # (3, 3) head → camera
    translation: np.ndarray  # (3,) the eye midpoint in the camera frame, metres
    reprojection_px: float   # RMS over the model points

    def to_camera(self, points_head: np.ndarray) -> np.ndarray:
        return np.asarray(points_head, np.float64) @ self.rotation.T + self.translation


@dataclass(frozen=True)
class Pose:
    """A rigid pose: X_frame = rotation @ X_head + position."""

    position: np.ndarray
    rotation: np.ndarray

    def apply(self, points_head: np.ndarray) -> np.ndarray:
        return np.asarray(points_head, np.float64) @ self.rotation.T + self.position


@dataclass(frozen=True)
class HeadEstimate:
    camera: CameraPose
    display: Pose
    room: Pose

    def message(self) -> HeadPose:
        x, y, z = (float(v) for v in self.room.position)
        return HeadPose((x, y, z), matrix_to_quaternion(self.room.rotation))


def matrix_to_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix, w ≥ 0 (receiver.animation's order)."""
    m = np.asarray(r, np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    v = np.asarray(q)
    v = v / np.linalg.norm(v)
    if v[0] < 0:
        v = -v
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle of the rotation taking `b` to `a` (0 when equal)."""
    c = (np.trace(np.asarray(a) @ np.asarray(b).T) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def yaw_pitch_roll_deg(rotation_head_to_ref: np.ndarray) -> tuple[float, float, float]:
    """Yaw (towards the person's left), pitch (chin up) and roll of a head rotation relative to a
    reference frame with the same axis convention (x left, y up, z forward): R = Ry·Rx·Rz."""
    r = np.asarray(rotation_head_to_ref, np.float64)
    fwd = r[:, 2]
    yaw = math.atan2(fwd[0], fwd[2])
    pitch = math.atan2(fwd[1], math.hypot(fwd[0], fwd[2]))
    # the head's x and y axes after yaw and pitch alone: roll turns x between them
    left0 = np.array([math.cos(yaw), 0.0, -math.sin(yaw)])
    up0 = np.array([-math.sin(yaw) * math.sin(pitch), math.cos(pitch), -math.cos(yaw) * math.sin(pitch)])
    roll = math.atan2(float(r[:, 0] @ up0), float(r[:, 0] @ left0))
    return math.degrees(yaw), math.degrees(pitch), math.degrees(roll)


class HeadPoseEstimator:
    """Landmarks → head pose in the camera frame, and via the camera's configured pose in the
    display and room frames of `site`."""

    def __init__(self, camera: CameraConfig, site: Site, params: PoseParams | None = None) -> None:
        self.params = params or PoseParams()
        self.site = site
        self.set_camera(camera)
        self.rejected = 0

    def set_camera(self, camera: CameraConfig) -> None:
        self.camera = camera
        self._k = camera.matrix()
        self._dist = camera.dist_coeffs()
        self._focal = np.asarray(camera.focal_px())
        self._centre = np.asarray(camera.principal_point())
        self.cam_in_display = camera_pose_in_display(camera, self.site.display)
        centre, rot = self.site.display_pose()
        self._display_in_room = (centre, rot)

    def reset(self) -> None:
        """Nothing carried between frames (kept for symmetry with the stateful stages)."""

    def camera_pose(self, landmarks: np.ndarray) -> CameraPose | None:
        """The head in the camera frame from (468, 2+) image landmarks; None if no sound pose."""
        pts = np.ascontiguousarray(np.asarray(landmarks, np.float64)[MODEL_INDICES, :2])
        if not np.all(np.isfinite(pts)):
            self.rejected += 1
            return None
        ok, rvec, tvec = cv2.solvePnP(MODEL_POINTS_M, pts, self._k, self._dist, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            self.rejected += 1
            return None
        rot, _ = cv2.Rodrigues(rvec)
        t = tvec.reshape(3)
        in_cam = MODEL_POINTS_M @ rot.T + t
        depth = in_cam[:, 2]
        if depth.min() <= 0.05 or float(rot[:, 2] @ t) >= 0.0:  # behind the camera, or facing away
            self.rejected += 1
            return None
        if self.camera.distortion:
            proj = cv2.projectPoints(MODEL_POINTS_M, rvec, tvec, self._k, self._dist)[0].reshape(-1, 2)
        else:
            proj = in_cam[:, :2] / depth[:, None] * self._focal + self._centre
        d = proj - pts
        rms = math.sqrt(float(np.einsum("ij,ij->", d, d)) / len(d))
        width = math.hypot(*(pts[0] - pts[3]))
        if rms > self.params.max_reprojection * max(width, 1.0):
            self.rejected += 1
            return None
        return CameraPose(rot, t, rms)

    def estimate(self, landmarks: np.ndarray) -> HeadEstimate | None:
        cam = self.camera_pose(landmarks)
        if cam is None:
            return None
        return self.from_camera(cam)

    def from_camera(self, cam: CameraPose) -> HeadEstimate:
        c_pos, c_rot = self.cam_in_display
        d_pos = c_pos + c_rot @ cam.translation
        d_rot = c_rot @ cam.rotation
        centre, rot = self._display_in_room
        return HeadEstimate(cam, Pose(d_pos, d_rot), Pose(centre + rot @ d_pos, rot @ d_rot))


def head_yaw_deg(head_rotation_display: np.ndarray) -> float:
    """The head's signed turn from facing the screen, about the vertical: positive when its
    forward (+z) turns towards the display's +x (the viewer's right, looking at the screen)."""
    r = np.asarray(head_rotation_display, np.float64)
    return math.degrees(math.atan2(float(r[0, 2]), -float(r[2, 2])))
