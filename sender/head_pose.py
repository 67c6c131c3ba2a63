"""Head pose from face-mesh landmarks: solvePnP against a small metric 3D face, then the pose in the
camera, display and room frames. Pure: landmarks in, pose out.

The head frame (protocol and avatar convention): origin at the midpoint of the two eyeball
centres, x towards the person's left, y up, z forward (out of the face); metres.

The 3D face (`FACE_MODEL`) is our own table of ten landmarks on an average adult face, in that
frame, in millimetres — rounded adult anthropometric proportions (biocular width ~90 mm,
intercanthal ~34 mm, mouth ~48 mm, nose tip ~38 mm below the eye line and ~36 mm in front of
the eyeball centres), checked against where the face mesh puts those points on our default
avatar rendered at known poses (tests/sender/test_head_pose.py recovers the rendered poses).
Points on the jaw (chin) are left out: they move when the person talks. The eye corners sit near
the eyeballs' equator plane (z ≈ 0): the canthi are about 10 mm behind the cornea, whose apex is
12 mm in front of the eyeball centre.

`MESH_FACE` (session 9, opt-in through `PoseParams.face_model`) is where the face mesh really
puts those points: triangulated on our avatar at known poses (bench/fit_face_model.py). Its nose
is 5–7 mm deeper, so a turned head is no longer over-turned (FACE_MODEL's shallow nose turns a
25° turn into 27–31°) and the rotation error on the quick accuracy set goes 5.6° → 4.2°; it is not
the default because the gaze's eye model was tuned on FACE_MODEL's poses and loses 0.2° with it
(docs/sender.md, "Head pose: the face model").

PnP: SQPnP's objective (Terzakis & Lourakis 2020: the object-space error, a quadratic form
r·Ω·r in the rotation's nine entries once the translation is solved for), minimised by Newton
steps on the rotation (`PoseSolver`) from the previous frame's rotation; OpenCV's SQPnP, which
needs no initial guess and is globally optimal, gives the start on a frame with no previous pose,
and again whenever the Newton steps do not converge or carry the rotation far (the previous pose
may lie in another basin). Its search from many starts costs ~250–500 µs on VM B, the warm start
~100–150 µs; and every answer, warm or cold, is the objective's minimum polished to convergence
(OpenCV stops SQPnP's own iterations at a looser tolerance: a few tenths of a millimetre). A solution is rejected
(None) when the face would be behind the camera, turned away from it, or its reprojection error
exceeds `max_reprojection` × the face's size in the image.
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
#: the right eye is at negative x. The outer eye corners first and fourth (the face's width in
#: the image is taken between them); another table (PoseParams.face_model) keeps that order.
FaceTable = tuple[tuple[int, float, float, float], ...]
FACE_MODEL: FaceTable = (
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
#: The same ten landmarks where the face mesh puts them on our default avatar (the multi-pose
#: calibration clip's frames at their true poses, bench/fit_face_model.py), made left-right
#: symmetric, and moved as a whole so that the four eye corners' centroid is FACE_MODEL's: the
#: eyeball centres (the gaze's eye model, in this frame) stay where they sit against the eye
#: corners (moving the table as a whole changes the pose's position, never its rotation).
MESH_FACE: FaceTable = (
    (33, -45.5, 0.75, -5.25),
    (133, -17.0, -1.75, 3.75),
    (362, 17.0, -1.75, 3.75),
    (263, 45.5, 0.75, -5.25),
    (168, 0.0, 6.25, 17.25),
    (6, 0.0, -4.25, 22.75),
    (1, 0.0, -37.75, 40.75),
    (2, 0.0, -44.75, 26.75),
    (61, -21.5, -65.25, 5.75),
    (291, 21.5, -65.25, 5.75),
)
MODEL_INDICES = np.array([row[0] for row in FACE_MODEL])
MODEL_POINTS_M = np.array([row[1:] for row in FACE_MODEL], np.float64) / 1000.0


#: The cross-product matrices [e_k]× of the three axes, (3, 3, 3): d R / d w_k = [e_k]× R for
#: R(w) = exp([w]×) R.
_SKEW = np.zeros((3, 3, 3))
_SKEW[0, 2, 1], _SKEW[0, 1, 2] = 1.0, -1.0
_SKEW[1, 0, 2], _SKEW[1, 2, 0] = 1.0, -1.0
_SKEW[2, 1, 0], _SKEW[2, 0, 1] = 1.0, -1.0
#: ½([e_j]×[e_k]× + [e_k]×[e_j]×) as (3, 3, 9): the second derivative of R(w) at w = 0, over R.
_SECOND = np.einsum("jab,kbc->jkac", _SKEW, _SKEW)
_SECOND = (0.5 * (_SECOND + _SECOND.transpose(1, 0, 2, 3))).reshape(3, 3, 9)
#: Newton steps at most; a step below this (radians squared: 1e-6 rad, 0.7 µm at 70 cm) ends
#: them (the one after it would be ~1e-12 rad).
STEPS = 8
TOLERANCE = 1e-12
#: A warm start that moved the rotation further than this (radians, ~11°) is checked from scratch.
WARM_MAX_TURN = 0.2


class FaceGeometry:
    """A face table as the solver uses it: landmark indices, points in metres, and the model's
    fixed parts of Ω and of Σ Q_i A_i (`PoseSolver`), made once: I ⊗ Σ X_i X_iᵀ and I ⊗ Σ X_iᵀ."""

    def __init__(self, table: FaceTable) -> None:
        self.indices = np.array([row[0] for row in table])
        self.points_m = np.array([row[1:] for row in table], np.float64) / 1000.0
        self.eye_kron_xx = np.kron(np.eye(3), self.points_m.T @ self.points_m)
        self.eye_kron_x = np.kron(np.eye(3), self.points_m.sum(axis=0)[None, :])


class PoseSolver:
    """Minimises SQPnP's object-space error over rotations by Newton steps from a start.

    For unit rays m_i through the image points, Q_i = I − m_i m_iᵀ projects onto the plane
    normal to each ray, so R·X_i + t is off its ray by Q_i (R·X_i + t). The best t for a given R
    is linear in r = vec(R) (row-major): t = P r, and the error is then rᵀ Ω r (Ω 9 × 9). With
    A_i r = R X_i = (I ⊗ X_iᵀ) r, Σ A_iᵀ Q_i A_i = I ⊗ Σ X_i X_iᵀ − Uᵀ U for the rows
    U_i = m_i ⊗ X_i, which is how Ω is formed here (a handful of array operations)."""

    def __init__(self, rays: np.ndarray, face: FaceGeometry) -> None:
        m = np.asarray(rays, np.float64)
        m = m / np.sqrt(np.einsum("ij,ij->i", m, m))[:, None]
        u = (m[:, :, None] * face.points_m[:, None, :]).reshape(-1, 9)
        sum_qa = face.eye_kron_x - m.T @ u              # Σ Q_i A_i, (3, 9)
        sum_q = len(m) * np.eye(3) - m.T @ m            # Σ Q_i
        self.p = -np.linalg.solve(sum_q, sum_qa)
        self.omega = face.eye_kron_xx - u.T @ u + sum_qa.T @ self.p

    def translation(self, rotation: np.ndarray) -> np.ndarray:
        return self.p @ rotation.reshape(9)

    def minimise(self, rotation: np.ndarray) -> tuple[np.ndarray, float] | None:
        """(the rotation at the minimum reached from `rotation`, how far it turned, radians); None
        when the steps do not converge or go uphill (a saddle). Both terms of the Hessian: the
        second, rᵀ Ω ∂²r, is not small on a real face's landmarks (without it the steps shrink
        by only ~0.4 each)."""
        rot = rotation
        turned = np.zeros(3)
        for _ in range(STEPS):
            first = (_SKEW @ rot).reshape(3, 9)     # d r / d w
            o_r = self.omega @ rot.reshape(9)
            grad = first @ o_r
            hess = first @ self.omega @ first.T + _SECOND @ (o_r.reshape(3, 3) @ rot.T).reshape(9)
            try:
                w = np.linalg.solve(hess, -grad)
            except np.linalg.LinAlgError:
                return None
            if float(grad @ w) > 0.0:  # not a descent direction: the Hessian is not positive there
                return None
            rot = cv2.Rodrigues(w)[0] @ rot
            turned += w
            if float(w @ w) < TOLERANCE:
                return rot, math.sqrt(float(turned @ turned))
        return None


def reorthonormalised(r: np.ndarray) -> np.ndarray:
    """`r` (a rotation up to round-off) made orthonormal again to second order (one
    Newton-Schulz step: the round-off of the products a warm start chains cannot build up)."""
    return 1.5 * r - 0.5 * (r @ r.T @ r)


@dataclass(frozen=True)
class PoseParams:
    #: Reject a pose whose RMS reprojection error exceeds this fraction of the face's width in
    #: the image (outer eye corner to outer eye corner).
    max_reprojection: float = 0.15
    #: The 3D face the landmarks are fitted to (`FACE_MODEL`'s layout: the outer eye corners
    #: first and fourth).
    face_model: FaceTable = FACE_MODEL

    def __post_init__(self) -> None:
        if not self.max_reprojection > 0:
            raise ValueError("max_reprojection must be positive")
        if len(self.face_model) < 4:
            raise ValueError("face_model needs at least four points")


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
        self.face = FaceGeometry(self.params.face_model)
        self.site = site
        self.set_camera(camera)
        self.rejected = 0
        #: Frames solved from the previous rotation, and from scratch (SQPnP).
        self.warm_solves = 0
        self.cold_solves = 0
        self._last_rotation: np.ndarray | None = None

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
        """Forget the previous rotation (the face was lost or found anew): the next solve starts
        from scratch."""
        self._last_rotation = None

    def _rays(self, pts: np.ndarray) -> np.ndarray:
        """(n, 3) camera-frame directions through image points (distortion removed)."""
        if self.camera.distortion:
            xy = cv2.undistortPoints(pts.reshape(-1, 1, 2), self._k, self._dist).reshape(-1, 2)
        else:
            xy = (pts - self._centre) / self._focal
        return np.column_stack([xy, np.ones(len(xy))])

    def _solve(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(rotation, translation) at the object-space error's minimum (the module docstring)."""
        solver = PoseSolver(self._rays(pts), self.face)
        if self._last_rotation is not None:
            warm = solver.minimise(self._last_rotation)
            if warm is not None and warm[1] <= WARM_MAX_TURN:
                self.warm_solves += 1
                return warm[0], solver.translation(warm[0])
        ok, rvec, _ = cv2.solvePnP(self.face.points_m, pts, self._k, self._dist, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            return None
        self.cold_solves += 1
        rot = cv2.Rodrigues(rvec)[0]
        polished = solver.minimise(rot)
        if polished is not None:
            rot = polished[0]
        return rot, solver.translation(rot)

    def camera_pose(self, landmarks: np.ndarray) -> CameraPose | None:
        """The head in the camera frame from (468, 2+) image landmarks; None if no sound pose."""
        pts = np.ascontiguousarray(np.asarray(landmarks, np.float64)[self.face.indices, :2])
        pose = self._checked(pts) if np.all(np.isfinite(pts)) else None
        if pose is None:
            self.rejected += 1
            self._last_rotation = None
            return None
        # the next frame starts here; made orthonormal again so round-off cannot build up
        self._last_rotation = reorthonormalised(pose.rotation)
        return pose

    def _checked(self, pts: np.ndarray) -> CameraPose | None:
        solved = self._solve(pts)
        if solved is None:
            return None
        rot, t = solved
        in_cam = self.face.points_m @ rot.T + t
        depth = in_cam[:, 2]
        if depth.min() <= 0.05 or float(rot[:, 2] @ t) >= 0.0:  # behind the camera, or facing away
            return None
        if self.camera.distortion:
            proj = cv2.projectPoints(self.face.points_m, cv2.Rodrigues(rot)[0], t, self._k,
                                     self._dist)[0].reshape(-1, 2)
        else:
            proj = in_cam[:, :2] / depth[:, None] * self._focal + self._centre
        d = proj - pts
        rms = math.sqrt(float(np.einsum("ij,ij->", d, d)) / len(d))
        width = math.hypot(*(pts[0] - pts[3]))
        if rms > self.params.max_reprojection * max(width, 1.0):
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
