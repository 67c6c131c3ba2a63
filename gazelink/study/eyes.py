"""The model observer's eyes: where an avatar's gaze meets the viewer's face plane, from one frame.

Built on the sender's landmark stage (sender.landmarks: face detector, 468-point mesh, iris model),
which finds the face, places each eye and gives the head's turn. The iris model alone cannot judge
eye contact: its 64×64 eye crop resolves about 1 mm of the face per pixel, while a 4 cm miss at
70 cm turns the eye by 3.3° — a 0.7 mm shift of the pupil (0.3 mm at 150 cm). So each eye is
refined from the frame's own pixels, in the eye region the landmarks give (sender.pupil, which the
sender's estimator also uses with EstimatorConfig.pupil_refinement):

- **pupil**: the dark disc nearest the iris model's iris centre, its darkness-weighted centroid
  (sub-pixel);
- **eye opening**: the region between the lids — sclera (bright, unsaturated), iris (strongly
  saturated brown), pupil and lash line (dark) — connected to the pupil, holes filled; its
  centroid moves with the head, not with the eye.

Eyeball model (per eye, in units of the face's size in the image, `scale` = the 3D distance of
the mesh's outer eye corners): with γ the angle between the eye's line of sight and the line from
the eye to the viewer, and θ the angle between the head's forward direction and that line
(horizontal components; positive = towards the viewer's right),

    u = (pupil_x − opening_x) / scale = G·sin γx − H·sin θ + O
    v = (pupil_y − opening_y) / scale = Gy·sin γy + Oy      (image y is down; Gy comes out < 0)

— the pupil sits on the eyeball G in front of its centre, the opening's centroid H in front of it.
θ comes from the mesh's head yaw, corrected by a linear map. The eye's position comes from the
opening's centroid at a depth from the face's size; the two eyes are taken 63 mm apart (a human
average) when the head turns. γ inverted from u, v gives each eye's line of sight; its meeting
point with the viewer's face plane (the camera's z = 0 plane: the camera *is* the viewer's eye
midpoint) is averaged over the eyes, each weighted by how well that eye was read at that head
turn during calibration, and hardly near a turn at which it was not seen (a turned head half hides
the far eye: the observer then trusts the near one, a strategy the paper saw in people too).

The constants (G, H, O, Gy, Oy per eye; the yaw map; the face's size) are fitted once per avatar
by `calibrate` from frames in which the avatar looks at known points: at 1.0 m (no trial is at
1.0 m), head turns −40 … +40°, a grid of fixations — like a person who knows this face from many
views (every 10°; the trials' 35° is not among them). No trial frame, condition, distance or
offset is used.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from gazelink.sender.landmarks import LEFT_EYE_CORNERS, RIGHT_EYE_CORNERS, Face, Landmarker, eye_roi
from gazelink.sender.pupil import EYE_REGION_SCALE, EyeObservation
from gazelink.sender.pupil import measure_eye as measure_eye_pixels

# Face-mesh landmark pairs (the subject's right, left), mirror images of each other; checked on the
# default avatar rendered frontally (each pair's midpoint within 2.5 px of the midline at 1920 px).
SYMMETRIC_PAIRS: tuple[tuple[int, int], ...] = (
    (33, 263), (133, 362), (61, 291), (234, 454), (70, 300), (105, 334), (159, 386), (145, 374),
    (127, 356), (93, 323), (132, 361), (58, 288), (172, 397), (136, 365), (150, 379), (149, 378),
    (176, 400), (148, 377), (98, 327), (50, 280), (205, 425), (187, 411), (116, 345), (123, 352),
    (147, 376), (213, 433), (192, 416), (214, 434), (207, 427), (206, 426), (203, 423), (129, 358),
    (49, 279), (64, 294), (102, 331), (48, 278), (219, 439), (46, 276), (53, 283), (52, 282),
    (65, 295), (55, 285), (107, 336), (66, 296), (21, 251), (54, 284), (103, 332), (67, 297), (109, 338),
)
EYE_ROI_SCALE = EYE_REGION_SCALE  # eye region side / eye-corner distance
HALF_IPD_M = 0.0315  # a human average (only used for the depth difference of the two eyes)


@dataclass(frozen=True)
class Look:
    """What one frame shows of the face: head yaw (mesh), face size, and each eye (the avatar's
    right eye — on the image's left — first)."""

    yaw_mesh_deg: float
    scale_px: float
    centre_px: np.ndarray  # (2,) midpoint of the four eye corners (mesh)
    eyes: tuple[EyeObservation | None, EyeObservation | None]


def head_yaw_and_scale(landmarks: np.ndarray) -> tuple[float, float]:
    """(yaw in degrees, positive = face turned towards the image's right; face size in px) from the
    mesh's 3D landmarks: the head's left-right axis is the mean direction of the symmetric pairs."""
    lm = np.asarray(landmarks, np.float64)
    a = lm[[p[0] for p in SYMMETRIC_PAIRS]]
    b = lm[[p[1] for p in SYMMETRIC_PAIRS]]
    v = b - a
    x = (v / np.linalg.norm(v, axis=1, keepdims=True)).sum(axis=0)
    yaw = math.degrees(math.atan2(x[2], x[0]))
    return yaw, float(np.linalg.norm(lm[263] - lm[33]))


def measure_eye(frame: np.ndarray, face: Face, right: bool) -> EyeObservation | None:
    """The pupil and the eye opening of the subject's right (image left) or left eye (sender.pupil);
    None when no pupil is seen (closed lids, lost eye)."""
    corners = RIGHT_EYE_CORNERS if right else LEFT_EYE_CORNERS
    roi = eye_roi(face.landmarks, corners, EYE_ROI_SCALE)
    iris_eye = face.right_eye if right else face.left_eye
    guess = (np.asarray(iris_eye.iris_center, np.float64) if iris_eye is not None
             else np.asarray(roi.center, np.float64))
    return measure_eye_pixels(frame, roi.center, roi.size, guess)


def observe(frame: np.ndarray, landmarker: Landmarker) -> Look | None:
    """One look at a BGR frame; None when no face is found."""
    est = landmarker.estimate(frame)
    if est.face is None:
        return None
    lm = est.face.landmarks
    yaw, scale = head_yaw_and_scale(lm)
    centre = lm[list(RIGHT_EYE_CORNERS + LEFT_EYE_CORNERS), :2].astype(np.float64).mean(axis=0)
    return Look(yaw, scale, centre, (measure_eye(frame, est.face, True), measure_eye(frame, est.face, False)))


# ---------------------------------------------------------------- geometry (camera frame, OpenCV)

def horizontal_angle(v: np.ndarray) -> float:
    """Angle of `v` about the camera's y axis from the direction back towards the camera (−z),
    positive towards +x (the viewer's right)."""
    return math.atan2(v[0], -v[2])


def elevation(v: np.ndarray) -> float:
    """Angle of `v` above the camera's horizontal plane (image y is down)."""
    return math.atan2(-v[1], math.hypot(v[0], v[2]))


def direction(psi: float, eps: float) -> np.ndarray:
    """Unit vector (camera frame) with horizontal angle `psi` and elevation `eps`."""
    return np.array([math.cos(eps) * math.sin(psi), -math.sin(eps), -math.cos(eps) * math.cos(psi)])


def face_plane_hit(centre: np.ndarray, gaze: np.ndarray) -> np.ndarray | None:
    """Where a line of sight from `centre` meets the camera's z = 0 plane: (x right, y up), m."""
    if gaze[2] >= -1e-9:
        return None
    t = -centre[2] / gaze[2]
    hit = centre + t * gaze
    return np.array([hit[0], -hit[1]])


HEAD_KNOTS_DEG = tuple(float(x) for x in range(-40, 41, 10))  # the calibration's head turns
#: The largest error (degrees of γx) a calibration frame counts with: an outlier's, and an unseen
#: eye's. An eye the calibration did not see at a head turn gets this error there, so that between
#: its last seen turn and that one it is trusted less and less; filled in flat from the last seen
#: turn (np.interp beyond its knots), the far eye of a head turned 35° — hidden by the nose at 40°,
#: read 7-14 cm off at 70 cm — was trusted as much as at 30° and pulled the judgement 4.8 cm off.
WORST_ERROR_DEG = 10.0


def head_terms(theta: float, knots_deg: Sequence[float] = HEAD_KNOTS_DEG) -> np.ndarray:
    """How the eye opening's centroid moves against the eyeball as the head turns θ: piecewise
    linear between knots (hat functions summing to 1). The opening is foreshortened and, beyond
    ~25°, partly hidden by the face — no simple law fits it, so it is learned, turn by turn."""
    k = np.asarray(knots_deg, np.float64)
    t = min(max(math.degrees(theta), k[0]), k[-1])
    step = k[1] - k[0]
    return np.clip(1.0 - np.abs(t - k) / step, 0.0, 1.0)


@dataclass(frozen=True)
class EyeParams:
    """u = gx·sin γx + qx·sin γy + hx·head_terms(θ);  v = qy·sin γx + gy·sin γy + hy·head_terms(θ)."""

    gx: float
    qx: float
    hx: tuple[float, ...]
    qy: float
    gy: float
    hy: tuple[float, ...]
    pupil_area: float  # median pupil area / scale² at calibration (to spot half-closed lids)
    opening_area: float  # median opening area / scale²
    #: How well this eye was read at each head turn θ (degrees → RMS error of γx, degrees, outliers
    #: counted): a turned head hides the far eye, and the observer then trusts the near one.
    sigma_theta_deg: tuple[float, ...] = ()
    sigma_deg: tuple[float, ...] = ()

    def sigma_at(self, theta: float) -> float:
        if not self.sigma_deg:
            return 1.0
        return float(np.interp(math.degrees(theta), self.sigma_theta_deg, self.sigma_deg))

    def invert(self, u: float, v: float, theta: float) -> tuple[float, float]:
        """(sin γx, sin γy) from the measured (u, v) and the head's turn θ."""
        h = head_terms(theta)
        a = np.array([[self.gx, self.qx], [self.qy, self.gy]])
        rhs = np.array([u - float(np.dot(self.hx, h)), v - float(np.dot(self.hy, h))])
        sx, sy = np.linalg.solve(a, rhs)
        return float(sx), float(sy)


@dataclass(frozen=True)
class FaceModel:
    """An avatar's eyes as the observer learned them (see the module docstring)."""

    yaw_offset_deg: float
    yaw_gain: float
    face_size_m: float  # scale_px · depth / focal length at calibration
    eyes: tuple[EyeParams, EyeParams]  # the avatar's right eye, left eye
    residual_deg: tuple[float, float]  # RMS of γx over the calibration frames kept, per eye
    frames: int
    kept: tuple[int, int]  # frames each eye's fit kept

    def head_yaw_deg(self, look: Look) -> float:
        return self.yaw_offset_deg + self.yaw_gain * look.yaw_mesh_deg


@dataclass(frozen=True)
class EyeGeometry:
    """Where one observed eye is, in the camera frame, and the head's turn against its line to the camera."""

    centre: np.ndarray
    psi_to_camera: float
    eps_to_camera: float
    theta: float  # head forward vs the eye → camera line, radians


def eye_geometry(look: Look, eye: EyeObservation, index: int, k: np.ndarray, face_size_m: float,
                 head_yaw_deg: float) -> EyeGeometry:
    depth = k[0, 0] * face_size_m / look.scale_px
    # the avatar's right eye (index 0) comes nearer when the head turns towards +x
    sign = -1.0 if index == 0 else 1.0
    depth_i = depth + sign * HALF_IPD_M * math.sin(math.radians(head_yaw_deg))
    centre = depth_i * np.linalg.solve(k, np.array([eye.opening[0], eye.opening[1], 1.0]))
    to_cam = -centre / np.linalg.norm(centre)
    psi = horizontal_angle(to_cam)
    psi_mid = horizontal_angle(-np.linalg.solve(k, np.array([look.centre_px[0], look.centre_px[1], 1.0])))
    # head yaw is measured against the line from the eye midpoint to the camera
    return EyeGeometry(centre, psi, elevation(to_cam), math.radians(head_yaw_deg) + psi_mid - psi)


def _features(look: Look, eye: EyeObservation) -> tuple[float, float]:
    d = (eye.pupil - eye.opening) / look.scale_px
    return float(d[0]), float(d[1])


def _plausible(look: Look, eye: EyeObservation | None, p: EyeParams | None) -> bool:
    if eye is None:
        return False
    if p is None:
        return True
    s2 = look.scale_px ** 2
    return (0.4 * p.pupil_area <= eye.pupil_area / s2 <= 2.5 * p.pupil_area
            and eye.opening_area / s2 >= 0.5 * p.opening_area)


def gaze_hit(look: Look, model: FaceModel, k: np.ndarray) -> tuple[np.ndarray | None, list[np.ndarray | None]]:
    """(the weighted mean face-plane point, each eye's point) for one look; None where an eye is not
    seen or its line of sight misses the plane."""
    yaw = model.head_yaw_deg(look)
    hits: list[np.ndarray | None] = []
    weights = []
    for i, (eye, p) in enumerate(zip(look.eyes, model.eyes, strict=True)):
        if not _plausible(look, eye, p):
            hits.append(None)
            continue
        assert eye is not None
        geo = eye_geometry(look, eye, i, k, model.face_size_m, yaw)
        u, v = _features(look, eye)
        sx, sy = p.invert(u, v, geo.theta)
        gx = math.asin(min(max(sx, -0.95), 0.95))
        gy = math.asin(min(max(sy, -0.95), 0.95))
        hit = face_plane_hit(geo.centre, direction(geo.psi_to_camera + gx, geo.eps_to_camera + gy))
        hits.append(hit)
        if hit is not None:
            weights.append((1.0 / p.sigma_at(geo.theta) ** 2, hit))
    if not weights:
        return None, hits
    w = np.array([x[0] for x in weights])
    return (w[:, None] * np.array([x[1] for x in weights])).sum(0) / w.sum(), hits


# ---------------------------------------------------------------- calibration

@dataclass(frozen=True)
class CalibrationSample:
    look: Look
    k: np.ndarray  # the frame's intrinsics
    head_forward: np.ndarray  # camera frame, unit
    eye_centres: np.ndarray  # (2, 3) camera frame: the avatar's right eye, left eye
    eye_directions: np.ndarray  # (2, 3) camera frame, unit lines of sight as rendered


def _lstsq(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.lstsq(a, b, rcond=None)[0]


def calibrate(samples: Sequence[CalibrationSample]) -> FaceModel:
    """Fit the observer's model of the avatar's eyes from frames with known gaze."""
    if len(samples) < 12:
        raise ValueError(f"calibration needs at least 12 frames with a face, got {len(samples)}")
    # head yaw: mesh → true angle between head forward and the eye-midpoint → camera line
    mesh, true = [], []
    sizes = []
    for s in samples:
        mid = s.eye_centres.mean(axis=0)
        true.append(math.degrees(horizontal_angle(s.head_forward) - horizontal_angle(-mid / np.linalg.norm(mid))))
        mesh.append(s.look.yaw_mesh_deg)
        sizes.append(s.look.scale_px * mid[2] / s.k[0, 0])
    a = np.column_stack([np.ones(len(mesh)), mesh])
    yaw_offset, yaw_gain = (float(x) for x in _lstsq(a, np.array(true)))
    face_size = float(np.median(sizes))
    eyes = []
    residuals = []
    kept: list[int] = []
    for i in range(2):
        rows, uv, areas_p, areas_o, thetas_rad = [], [], [], [], []
        for s in samples:
            eye = s.look.eyes[i]
            if eye is None:
                continue
            yaw = yaw_offset + yaw_gain * s.look.yaw_mesh_deg
            geo = eye_geometry(s.look, eye, i, s.k, face_size, yaw)
            c, g = s.eye_centres[i], s.eye_directions[i]
            to_cam = -c / np.linalg.norm(c)
            gx = horizontal_angle(g) - horizontal_angle(to_cam)
            gy = elevation(g) - elevation(to_cam)
            rows.append(np.concatenate([[math.sin(gx), math.sin(gy)], head_terms(geo.theta)]))
            thetas_rad.append(geo.theta)
            uv.append(_features(s.look, eye))
            areas_p.append(eye.pupil_area / s.look.scale_px ** 2)
            areas_o.append(eye.opening_area / s.look.scale_px ** 2)
        if len(uv) < 12:
            raise ValueError(f"calibration saw eye {i} in only {len(uv)} frames")
        a, b = np.array(rows), np.array(uv)
        pa, oa = np.array(areas_p), np.array(areas_o)
        # frames where the eye was half hidden or mis-segmented would pull the fit: keep the frames
        # whose opening and pupil look like the typical ones, fit, drop the worst outliers, fit again
        keep = (np.abs(oa / np.median(oa) - 1.0) < 0.35) & (pa > 0.5 * np.median(pa))
        for _ in range(3):
            cx = _lstsq(a[keep], b[keep, 0])
            cy = _lstsq(a[keep], b[keep, 1])
            err = np.abs(a @ cx - b[:, 0]) / abs(cx[0])  # ≈ the error of sin γx
            keep &= err < max(3.0 * float(np.median(err[keep])), math.sin(math.radians(1.0)))
        p = EyeParams(float(cx[0]), float(cx[1]), tuple(float(x) for x in cx[2:]), float(cy[0]), float(cy[1]),
                      tuple(float(x) for x in cy[2:]), float(np.median(pa[keep])), float(np.median(oa[keep])))
        errs: list[float] = []
        thetas: list[float] = []
        for row, (u, v) in zip(a, b, strict=True):
            theta = thetas_rad[len(thetas)]
            sx, _ = p.invert(float(u), float(v), theta)
            errs.append(math.degrees(math.asin(min(max(sx, -1.0), 1.0)) - math.asin(row[0])))
            thetas.append(math.degrees(theta))
        errs_a, thetas_a = np.clip(np.abs(errs), 0.0, WORST_ERROR_DEG), np.array(thetas)
        residuals.append(float(np.sqrt(np.mean(errs_a[keep] ** 2))))
        kept.append(int(keep.sum()))
        # error by head turn: RMS in bins around the knots, outliers included (clipped at 10°); a
        # turn at which this eye was (nearly) never seen is one at which it cannot be trusted, not
        # one to fill in from its neighbours
        centres, sig = [], []
        half = (HEAD_KNOTS_DEG[1] - HEAD_KNOTS_DEG[0]) / 2
        for knot in HEAD_KNOTS_DEG:
            sel = np.abs(thetas_a - knot) <= half
            centres.append(knot)
            sig.append(max(float(np.sqrt(np.mean(errs_a[sel] ** 2))), 0.2) if sel.sum() >= 3 else WORST_ERROR_DEG)
        eyes.append(replace(p, sigma_theta_deg=tuple(centres), sigma_deg=tuple(sig)))
    return FaceModel(yaw_offset, yaw_gain, face_size, (eyes[0], eyes[1]), (residuals[0], residuals[1]), len(samples),
                     (kept[0], kept[1]))


# ---------------------------------------------------------------- the sender's own gaze stage, for comparison

class SenderEyes:
    """The sender's estimator as it runs on a webcam frame (sender.head_pose: PnP on a generic metric
    face; sender.gaze: eyeball centres anchored on the lid aperture, iris-model iris centres on a
    generic eyeball), here fed the observer's view. Nothing is fitted to the avatar."""

    def __init__(self, landmarker: Landmarker, k: np.ndarray, width: int, height: int) -> None:
        from gazelink.protocol.layout import load_layout
        from gazelink.sender.camera_config import CameraConfig
        from gazelink.sender.head_pose import HeadPoseEstimator

        self.landmarker = landmarker
        self.camera = CameraConfig(width=width, height=height, fx=float(k[0, 0]), fy=float(k[1, 1]),
                                   cx=float(k[0, 2]), cy=float(k[1, 2]))
        # only the camera-frame pose is used; the site merely completes the estimator's set-up
        self.heads = HeadPoseEstimator(self.camera, load_layout().site("a"))

    def hit(self, frame: np.ndarray) -> np.ndarray | None:
        """The mean of the two eyes' face-plane points (x right, y up, m), None if none is seen."""
        from gazelink.sender.gaze import eye_rays, plausible_eye

        est = self.landmarker.estimate(frame)
        face = est.face
        if face is None or face.left_eye is None or face.right_eye is None:
            return None
        pose = self.heads.camera_pose(face.landmarks)
        if pose is None:
            return None
        eyes = {"left": face.left_eye, "right": face.right_eye}
        right_open, left_open = face.eye_openness()  # a closing lid drags the iris estimate down
        ok = {k: plausible_eye(e.lid_contour, e.iris_center) and o > 0.12
              for (k, e), o in zip(eyes.items(), (left_open, right_open), strict=True)}
        rays = eye_rays(pose, self.camera, eyes["left"].iris_center if ok["left"] else None,
                        eyes["right"].iris_center if ok["right"] else None,
                        aperture_left_px=eyes["left"].lid_contour[:, :2],
                        aperture_right_px=eyes["right"].lid_contour[:, :2])
        maybe = [face_plane_hit(r.origin, r.direction) for r in (rays.left, rays.right) if r is not None]
        hits = [h for h in maybe if h is not None]
        return np.mean(hits, axis=0) if hits else None
