"""Per-eye gaze rays from an eyeball model, and where the combined gaze meets the screen. Pure.

Eyeball model: each eye is a sphere whose centre is fixed in the head frame (`EyeModel.centres`,
x = the person's left, so the left eye at +x), placed in the camera frame by the head pose. The
iris centre the landmark model finds is the centre of the limbus — the circle where iris meets
sclera — which lies `iris_depth` in front of the eyeball centre along the eye's optical axis
(about 10.5 mm in an adult eye of 12 mm radius whose iris has a 6 mm radius, and so on our
avatar: 12 mm · cos 29°). So the iris pixel's camera ray is intersected with the sphere of radius
`iris_depth` around the eyeball centre (the nearer intersection: the iris faces the camera);
the gaze ray runs from the eyeball centre through that point. If the ray misses the sphere (noise
at a steep angle) the closest point on the ray, pushed onto the sphere, stands in.

Where the eyeball centre is: the head pose places the model's centres, but a rigid fit to the
whole face lets the eye region move by a few millimetres (a pitch error of a few degrees swings
the eyes about the nose and mouth), and a millimetre is ~6° of gaze at this radius. So each
centre is anchored on its own eye instead: the centroid of the eye's 16 lid-contour points
(from the iris model — the same crop as the iris, so the crop's placement errors cancel; the
centroid of 16 points is steadier than the two corners) is back-projected to the depth the head
pose gives it, and the centre lies `aperture_offset` from it in the head frame (rotated by the
head pose): the lid aperture sits in front of the eyeball's equator, about 4 mm ahead of the
centre and 1.5 mm below it. On our rendered avatar this halves the per-eye error of the
head-pose centre (bench/bench_accuracy.py). `anchor_weight` blends the anchored centre (1) with
the head-pose centre (0). The centroid is not a fixed point of the head, though, and two of its
moves can be undone (measured on the rendered avatar, bench/bench_turn_bias.py): it follows the
iris across the face by a share of the iris's move (`aperture_follow`: unfollowed, the centre
slides after the iris and the eye's turn is measured short — the gaze pulled back towards where
the head points), and seen from the side or from above it moves as a point a few millimetres
further forward than the aperture (`aperture_parallax`: the lid contour is a curve whose parts
lie at different depths, the upper lid bulging over the cornea). Both default to 0 (the centroid
a fixed point of the head: the estimator as it was); `LID_MODEL` holds the constants fitted on
clips the accuracy benchmark does not judge (bench/fit_lid_model.py). It is not the default:
judged on the held-out sets it narrows the error with the head turned fully but loses overall
(after calibration, quick set median 7.02° → 7.74°, the calibration pose 5.52° → 6.74°) and
snaps no look at the eyes at the head turns (docs/sender.md, "Snapping with the head turned").
`MESH_EYE_MODEL` holds the constants refitted for head_pose.MESH_FACE's poses with the user's
calibration inside the fit (bench/fit_eye_model.py); the pair is not the default either (quick set
after calibration 7.02° → 7.32°, the same docs section).

Only directions travel between frames: rays are mapped camera → display with the camera's
configured pose. Two eyes are combined by averaging the *trusted* eyes' directions
(sender.blinks decides which are trusted: a closing lid drags that eye's iris estimate down),
from the midpoint of the eyeball centres (the head frame origin) — a webcam cannot measure the
angle between the two eyes at 70–150 cm, so depth comes from the scene, not from vergence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from gazelink.sender.blinks import combine_eyes
from gazelink.sender.camera_config import CameraConfig
from gazelink.sender.head_pose import CameraPose


@dataclass(frozen=True)
class EyeModel:
    #: Eyeball centres in the head frame (left eye at +x), metres.
    centres: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (0.0315, 0.0, 0.0), (-0.0315, 0.0, 0.0))
    #: Distance from the eyeball centre to the plane of the limbus (the iris centre), metres.
    iris_depth: float = 0.0105
    #: The eyeball centre relative to the centroid of that eye's lid contour, head frame,
    #: metres; for the left eye (the right eye's is mirrored in x).
    aperture_offset: tuple[float, float, float] = (0.0, 0.0015, -0.004)
    #: 1: the centre anchored on the eye's lid aperture; 0: from the head pose alone — across
    #: the face (head-frame x).
    anchor_weight: float = 0.5
    #: The same, up-down and in depth (head-frame y, z): the aperture centroid is steadier than
    #: the head pose's pitch, so it is trusted more here (bench/bench_accuracy.py: median error
    #: at the calibration pose 7.3° → 6.5° with 0.75 against 0.5).
    anchor_weight_vertical: float = 0.75
    #: How far the lid contour's centroid follows the iris (head frame x, y): shifted from its
    #: resting place by this share of the iris's move. 0: a fixed point of the head.
    aperture_follow: tuple[float, float] = (0.0, 0.0)
    #: Seen from the side or from above, the lid contour's centroid moves as a point this much
    #: further in front of the eye than `aperture_offset` puts it (metres; head x, y): a curve
    #: whose parts lie at different depths (the upper lid bulges forward over the cornea) is no
    #: one point, and its centroid parts from the aperture's by the camera's angle over the eye.
    aperture_parallax: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not 0.003 <= self.iris_depth <= 0.02:
            raise ValueError("iris_depth must be within 3 .. 20 mm")
        if not (0.0 <= self.anchor_weight <= 1.0 and 0.0 <= self.anchor_weight_vertical <= 1.0):
            raise ValueError("anchor weights must be within 0 .. 1")
        if max(abs(v) for v in self.aperture_offset) > 0.02:
            raise ValueError("aperture_offset: at most 20 mm in each axis")
        if max(abs(v) for v in self.aperture_parallax) > 0.02:
            raise ValueError("aperture_parallax: at most 20 mm in each axis")
        if not all(0.0 <= k <= 0.8 for k in self.aperture_follow):
            raise ValueError("aperture_follow must be within 0 .. 0.8")

    def centres_array(self) -> np.ndarray:
        return np.asarray(self.centres, np.float64)


#: The lid-aperture model with its constants fitted on held-out clips (bench/fit_lid_model.py,
#: bench/results/lid_model_fit-avx2.json: other seeds, yaws ±10/±25°, pitch 0/−8°, 0.6–1.2 m);
#: opt-in (bench_accuracy.py --eye-model lid), not the default (module docstring).
LID_MODEL = EyeModel(aperture_offset=(0.0, 0.0008, -0.004), aperture_follow=(0.3, 0.0),
                     aperture_parallax=(0.003, 0.007))

#: The eye model refitted for `head_pose.MESH_FACE`'s poses, the real calibration inside the fit
#: (bench/fit_eye_model.py, bench/results/eye_model_fit-avx2.json: held-out clips, the error after
#: calibration and the looks' spread at the head turns as the objective): anchored less (3/8
#: across, 5/8 up-down), the centre 2.5 mm above the lid centroid, a 12.5 mm limbus depth (the
#: grid's end: it shortens every eye turn) and 1 mm of parallax across. Opt-in, with MESH_FACE
#: (docs/sender.md, "Snapping with the head turned").
MESH_EYE_MODEL = EyeModel(iris_depth=0.0125, aperture_offset=(0.0, 0.0025, -0.004), anchor_weight=0.375,
                          anchor_weight_vertical=0.625, aperture_parallax=(0.001, 0.0))


@dataclass(frozen=True)
class Ray:
    origin: np.ndarray     # (3,)
    direction: np.ndarray  # (3,) unit

    def at(self, t: float) -> np.ndarray:
        return self.origin + t * self.direction

    def transformed(self, position: np.ndarray, rotation: np.ndarray) -> Ray:
        """This ray in another frame, given that frame's pose of this one (X' = R X + p)."""
        return Ray(position + rotation @ self.origin, rotation @ self.direction)


def pixel_rays(camera: CameraConfig, pixels: np.ndarray) -> np.ndarray:
    """Unit camera-frame directions (N, 3) through image pixels (N, 2) (lens distortion removed)."""
    px = np.asarray(pixels, np.float64).reshape(-1, 2)
    d = np.ones((len(px), 3))
    if camera.distortion:
        d[:, :2] = cv2.undistortPoints(px.reshape(-1, 1, 2), camera.matrix(), camera.dist_coeffs()).reshape(-1, 2)
    else:
        (fx, fy), (cx, cy) = camera.focal_px(), camera.principal_point()
        d[:, 0] = (px[:, 0] - cx) / fx
        d[:, 1] = (px[:, 1] - cy) / fy
    return d / np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]


def sphere_point(direction: np.ndarray, centre: np.ndarray, radius: float) -> tuple[np.ndarray, bool]:
    """Where the camera ray (from the origin along unit `direction`) first meets the sphere; when
    it misses, the ray's closest point to the centre pushed out onto the sphere. (point, hit)."""
    d = np.asarray(direction, np.float64)
    c = np.asarray(centre, np.float64)
    b = float(d @ c)                       # ray parameter of the closest approach
    closest = b * d
    gap2 = float(np.dot(c - closest, c - closest))
    if gap2 <= radius * radius:
        return (b - math.sqrt(radius * radius - gap2)) * d, True
    off = closest - c
    return c + off * (radius / math.sqrt(gap2)), False


@dataclass(frozen=True)
class EyeRays:
    """Per eye (left, right; the person's own) gaze rays in the camera frame (None: no iris)."""

    left: Ray | None
    right: Ray | None
    #: How many of the two back-projections missed their sphere (a sign of a poor fit).
    misses: int = 0


def eyeball_centres(pose: CameraPose, camera: CameraConfig, model: EyeModel,
                    aperture_left_px: np.ndarray | None = None,
                    aperture_right_px: np.ndarray | None = None) -> np.ndarray:
    """(2, 3) eyeball centres (left, right) in the camera frame: from the head pose, anchored on
    each eye's lid aperture where its lid contour is given ((N, 2) pixels)."""
    return _centres(pose, camera, model, (aperture_left_px, aperture_right_px), None)[0]


#: Rounds of `_unfollowed`'s fixed point (each leaves ~k of the last one's error: ~2 % at k = 0.25).
UNFOLLOW_STEPS = 3

_MIRROR = np.array([[1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]])  # left eye's offset as is, right mirrored in x


def _centres(pose: CameraPose, camera: CameraConfig, model: EyeModel,
             apertures: tuple[np.ndarray | None, np.ndarray | None],
             irises: tuple[np.ndarray | None, np.ndarray | None] | None
             ) -> tuple[np.ndarray, list[np.ndarray | None]]:
    """The eyeball centres, and the camera rays through the given iris pixels — one
    back-projection for all the pixels of a frame."""
    centres = pose.to_camera(model.centres_array())
    weights = np.array([model.anchor_weight, model.anchor_weight_vertical, model.anchor_weight_vertical])
    anchored = [i for i, a in enumerate(apertures) if a is not None] if weights.any() else []
    pixels = [np.asarray(apertures[i], np.float64).reshape(-1, 2).mean(axis=0) for i in anchored]
    iris_at = []
    for i, p in enumerate(irises or (None, None)):
        if p is not None:
            iris_at.append(i)
            pixels.append(np.asarray(p, np.float64).reshape(2))
    rays = pixel_rays(camera, np.asarray(pixels)) if pixels else np.empty((0, 3))
    if anchored:
        offsets = np.asarray(model.aperture_offset, np.float64) * _MIRROR[anchored]
        mids = pose.to_camera(model.centres_array()[anchored] - offsets)
        d = rays[:len(anchored)]
        moved = d * (mids[:, 2] / d[:, 2])[:, None] + offsets @ pose.rotation.T
        if any(model.aperture_parallax):
            # the camera's slopes over each eye in the head frame (across and up-down over forward)
            to_camera = -moved @ pose.rotation
            slopes = to_camera[:, :2] / to_camera[:, 2:3]
            moved = moved + (slopes * np.asarray(model.aperture_parallax)) @ pose.rotation[:, :2].T
        if any(model.aperture_follow):
            iris_rays: list[np.ndarray | None] = [None, None]
            for k, i in enumerate(iris_at):
                iris_rays[i] = rays[len(anchored) + k]
            moved = _unfollowed(moved, anchored, iris_rays, pose, model)
        # blend per head-frame axis: the shift from the head-pose centre, weighted in the head frame
        shift_head = (moved - centres[anchored]) @ pose.rotation
        centres[anchored] = centres[anchored] + (shift_head * weights) @ pose.rotation.T
    out: list[np.ndarray | None] = [None, None]
    for k, i in enumerate(iris_at):
        out[i] = rays[len(anchored) + k]
    return centres, out


def _unfollowed(moved: np.ndarray, anchored: list[int], iris_rays: list[np.ndarray | None],
                pose: CameraPose, model: EyeModel) -> np.ndarray:
    """Anchored centres (camera frame) undone of the lid contour's following of the iris. The
    centroid seen is c = a + k (I − C) in head x, y (a: its resting place, C the centre, I the
    iris), so the centre anchored on c as if it were a, C', lies k (I − C) after the true one;
    C = C' − k / (1 − k) (I − C') per head axis, I the iris on its camera ray seen from C (found
    by `UNFOLLOW_STEPS` rounds from C')."""
    k = np.array([*model.aperture_follow, 0.0])
    gain = k / (1.0 - k)
    out = moved.copy()
    for row, i in enumerate(anchored):
        ray = iris_rays[i]
        if ray is None:
            continue
        centre = moved[row]
        for _ in range(UNFOLLOW_STEPS):  # the iris seen from the centre found so far
            iris = sphere_point(ray, centre, model.iris_depth)[0]
            centre = moved[row] - pose.rotation @ (gain * (pose.rotation.T @ (iris - moved[row])))
        out[row] = centre
    return out


def eye_rays(pose: CameraPose, camera: CameraConfig, iris_left_px: np.ndarray | None,
             iris_right_px: np.ndarray | None, model: EyeModel = EyeModel(), *,
             aperture_left_px: np.ndarray | None = None,
             aperture_right_px: np.ndarray | None = None) -> EyeRays:
    """Each eye's gaze ray from its eyeball centre through its back-projected iris centre
    (`aperture_*_px`: that eye's lid contour, to anchor its centre on)."""
    centres, dirs = _centres(pose, camera, model, (aperture_left_px, aperture_right_px),
                             (iris_left_px, iris_right_px))
    rays: list[Ray | None] = []
    misses = 0
    for d, centre in zip(dirs, centres, strict=True):
        if d is None:
            rays.append(None)
            continue
        point, hit = sphere_point(d, centre, model.iris_depth)
        misses += not hit
        v = point - centre
        rays.append(Ray(centre, v / math.sqrt(float(v @ v))))
    return EyeRays(rays[0], rays[1], misses)


def plausible_eye(lid_contour_px: np.ndarray, iris_px: np.ndarray) -> bool:
    """A sanity check on one eye's landmarks: the iris centre lies within the eye's lid contour
    widened by half its height, and the contour is wider than it is tall (the iris model
    sometimes settles on the brow in a small, far face)."""
    c = np.asarray(lid_contour_px, np.float64)[:, :2]
    lo, hi = c.min(axis=0), c.max(axis=0)
    w, h = hi - lo
    if not (np.all(np.isfinite(c)) and w > 1.0 and h < w):
        return False
    margin = np.array([0.1 * w, 0.5 * h + 1.0])
    return bool(np.all(iris_px >= lo - margin) and np.all(iris_px <= hi + margin))


#: The far eye's weight falls from 1 to `FAR_EYE_MIN_WEIGHT` as the head turns from
#: `FAR_EYE_FADE_DEG[0]` to `[1]` away from the camera: the far eye is foreshortened and its
#: inner corner goes behind the nose, and its gaze is the worse one (bench/bench_accuracy.py:
#: at 35° yaw 15° → 12° median before calibration).
FAR_EYE_FADE_DEG = (10.0, 30.0)
FAR_EYE_MIN_WEIGHT = 0.02


def camera_yaw_deg(pose: CameraPose) -> float:
    """How far the head is turned from the camera, about its own vertical axis: positive when
    the camera is towards the person's left (whose left eye is then the nearer)."""
    to_camera = -np.asarray(pose.translation, np.float64)
    r = pose.rotation
    return math.degrees(math.atan2(float(to_camera @ r[:, 0]), float(to_camera @ r[:, 2])))


def eye_weights(pose: CameraPose) -> tuple[float, float]:
    """(left, right) weights of the two eyes' gaze: the far eye fades as the head turns away."""
    yaw = camera_yaw_deg(pose)
    lo, hi = FAR_EYE_FADE_DEG
    far = min(max(1.0 - (abs(yaw) - lo) / (hi - lo), FAR_EYE_MIN_WEIGHT), 1.0)
    return (1.0, far) if yaw > 0 else (far, 1.0)


def combined_ray(rays: EyeRays, pose: CameraPose, trusted: tuple[bool, bool]) -> Ray | None:
    """The gaze of the trusted eyes (left, right) from the eye midpoint, the far eye weighted
    down as the head turns (`eye_weights`): None when no eye is trusted."""
    w = eye_weights(pose)
    left = rays.left.direction * w[0] if rays.left is not None else None
    right = rays.right.direction * w[1] if rays.right is not None else None
    d = combine_eyes(left, right, trusted)
    if d is None:
        return None
    n = float(np.linalg.norm(d))
    if n < 1e-9:
        return None
    return Ray(np.asarray(pose.translation, np.float64), d / n)


def screen_hit(ray_display: Ray) -> tuple[float, float] | None:
    """(x, y) where a display-frame ray meets the screen plane z = 0 in front of it; None when
    the ray points away from the screen."""
    dz = float(ray_display.direction[2])
    if dz > -1e-6:
        return None
    t = -float(ray_display.origin[2]) / dz
    if t <= 0:
        return None
    p = ray_display.at(t)
    return (float(p[0]), float(p[1]))


def on_screen(point: tuple[float, float], width: float, height: float, margin: float = 0.0) -> bool:
    return abs(point[0]) <= width / 2 + margin and abs(point[1]) <= height / 2 + margin


def ray_through(origin: np.ndarray, point: np.ndarray) -> Ray:
    """The ray from `origin` through `point` (same frame)."""
    v = np.asarray(point, np.float64) - np.asarray(origin, np.float64)
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise ValueError("a ray needs two distinct points")
    return Ray(np.asarray(origin, np.float64), v / n)


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> float:
    ua = np.asarray(a, np.float64) / np.linalg.norm(a)
    ub = np.asarray(b, np.float64) / np.linalg.norm(b)
    return math.degrees(2.0 * math.atan2(float(np.linalg.norm(ua - ub)), float(np.linalg.norm(ua + ub))))
