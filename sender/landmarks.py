"""Face, eye and iris landmarks in a camera frame — pure estimation: frame in, estimate out.

The MediaPipe recipe, with the three shipped ONNX models (models/NOTICE.md):

1. **Detect** (only when there is no face to track): the short-range face detector on the whole
   frame, letterboxed to 128×128; 896 anchors decoded to boxes with six keypoints, weighted
   non-maximum suppression, best face kept.
2. **Face mesh**: 468 landmarks (x, y, z) from a 192×192 crop of a square region rotated so the
   eyes are level (from the detection's eye keypoints, or from the previous frame's landmarks
   when tracking), plus a face-presence score. A score below `min_face_score` means the face was
   lost: the detector runs again on the same frame.
3. **Iris**, per eye: 71 eye-contour points and 5 iris points from a 64×64 crop around the eye
   corners; the eye on the image's right is mirrored first, as MediaPipe does, because the
   model was trained on one eye side.

**Mesh reuse** (`LandmarkConfig.mesh_reuse`): while tracking, a small grey crop of the face
region with the eyes masked out is compared with the one kept from the last face-mesh run (phase
correlation, then a sub-pixel refinement). When the face has not moved (a shift below
`reuse_max_shift` pixels, a high correlation response, a small residual after the shift), that
run's landmarks are reused, translated by the shift, instead of running the mesh; the iris model
still runs on every frame. The mesh runs at least every `mesh_refresh_frames` frames. The
decision looks at pixels, not landmarks: the mesh's own output moves with the gaze even on a
still head. `Face.mesh_reused` marks such frames.

**Iris reuse** (`LandmarkConfig.iris_reuse`): likewise per eye, the iris model's last run is kept
while that eye's crop is the same region and, blurred lightly, no pixel of it changed by more than
`iris_reuse_max_diff` grey levels (a fixation on a still head), at most `iris_refresh_frames`
frames; `Eye.age` counts the frames since it ran. A lid starting to move or the iris moving by a
fifth of a pixel changes the crop by more, and the gaze's iris centre is refined from each frame's
own pixels anyway (sender.limbus).

Conventions (the ones the later stages rely on):

- Frames are OpenCV BGR, uint8, H×W×3, as `cv2.VideoCapture` gives them, not mirrored.
- Image coordinates are pixels with OpenCV's convention: pixel (i, j) has its centre at
  x = i, y = j; x right, y down. `z` is the mesh model's relative depth, scaled to pixels like x
  (smaller = nearer the camera; its origin is roughly the face's centre plane).
- "right" and "left" eye are the *subject's*: in an unmirrored camera image the right eye is on
  the image's left (mesh landmarks 33 outer corner, 133 inner corner), the left eye on the image's
  right (263 outer, 362 inner).
- `Eye.contour` follows the iris model's order; its first 16 points are the lid contour:
  0 the outer corner, 1–7 the lower lid going inwards, 8 the inner corner, 9–15 the upper lid
  going outwards (for the right eye, mesh landmarks 33, 7, 163, 144, 145, 153, 154, 155, 133,
  246, 161, 160, 159, 158, 157, 173; mirrored for the left). The remaining 55 points are rings
  around the eye and the brow.
- `Eye.iris`: point 0 is the iris centre, 1–4 lie on the iris boundary.

Usage:

    landmarker = load_landmarker()            # verifies the models' sha256, picks a backend
    estimate = None
    for frame in frames:
        estimate = landmarker.estimate(frame, estimate)   # tracks from the previous estimate
        if estimate.face is None: ...                      # no face in view
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from gazelink.models import registry
from gazelink.sender.inference import InferenceModel, load_model

DETECTOR_SIZE = 128
MESH_SIZE = 192
IRIS_SIZE = 64
N_LANDMARKS = 468
N_CONTOUR = 71
N_IRIS = 5

# Mesh landmark indices used to place the crops (see the module docstring for the naming).
RIGHT_EYE_CORNERS = (33, 133)   # outer, inner — on the image's left
LEFT_EYE_CORNERS = (362, 263)   # inner, outer — on the image's right, so left-to-right too
RIGHT_EYE_LIDS = (159, 145)     # upper, lower lid middle
LEFT_EYE_LIDS = (386, 374)
ROLL_POINTS = (33, 263)         # outer eye corners: the face's roll for the next crop
#: A mesh run is kept for reuse only when its landmarks' own crop is within this share of the
#: crop it ran on (see `settled_roi`).
REUSE_SETTLED = 0.03

# Detector keypoints (subject's side).
KP_RIGHT_EYE, KP_LEFT_EYE, KP_NOSE, KP_MOUTH, KP_RIGHT_EAR, KP_LEFT_EAR = range(6)


class Stage(enum.Enum):
    """Which path produced an estimate."""

    DETECT = "detect"  # the face detector ran on this frame (first frame, or the face was lost)
    TRACK = "track"    # the crop came from the previous frame's landmarks


@dataclass(frozen=True)
class LandmarkConfig:
    """Thresholds and crop sizes; the defaults are MediaPipe's."""

    min_detection_score: float = 0.5   # detector anchors below this are ignored
    nms_iou: float = 0.3               # detections overlapping more are merged (weighted)
    min_face_score: float = 0.5        # mesh face presence below this: face lost
    face_roi_scale: float = 1.5        # crop side / face size (detector box or landmark extent)
    eye_roi_scale: float = 2.3         # crop side / eye corner distance
    iris: bool = True                  # run the iris model at all
    # Skip the iris model for an eye whose mesh lid gap / eye width is below this (a closed
    # eye has no iris to find). 0 never skips: the iris model's lid contour is then there for
    # blink measurement even while the lids close.
    iris_skip_openness: float = 0.0
    #: Keep the previous frame's face crop while the landmarks' own crop differs from it by less
    #: than this share of its side (centre and size; angle: this many radians): the mesh's
    #: output moves by a few tenths of a pixel whenever its crop moves, and a crop that follows
    #: those moves feeds them back (bench: the eyeball-centre jitter of a still head at the rest
    #: pose 0.40 → 0.26 px across). 0 always takes the new crop.
    roi_hysteresis: float = 0.03
    #: Reuse the last face-mesh run's landmarks while the face has not moved (module docstring):
    #: it saves the mesh on most frames of a still head (bench/bench_estimator.py: OpenVINO f32
    #: 124 → 147 fps on a moving head, 111 → 150 fps on a still one), and the gaze measured is no
    #: worse — better with the head still, where the reused landmarks do not follow the gaze
    #: (docs/sender.md, "Mesh reuse").
    mesh_reuse: bool = True
    #: Run the mesh at least every this many frames (slow turns, expressions); 1 never reuses.
    mesh_refresh_frames: int = 10
    #: The largest shift of the face (image pixels) that still counts as not moved.
    reuse_max_shift: float = 1.5
    #: The phase correlation's peak response must be at least this (0..1).
    reuse_min_response: float = 0.3
    #: The RMS grey-level difference left after the shift, over the unmasked face, must be at
    #: most this (sensor noise alone leaves ~1.5 × its own sigma at the crop's resolution).
    reuse_max_residual: float = 4.0
    #: Side of the grey motion-check crop, pixels.
    reuse_crop: int = 64
    #: Reuse an eye's last iris-model run while its 64×64 crop has not changed: the same crop
    #: (moved by at most `IRIS_REUSE_MAX_MOVE` px) and, after a light blur, no pixel more than
    #: `iris_reuse_max_diff` grey levels off (sensor noise stays under ~4 after the blur; a lid
    #: starting to close or the iris moving 0.2 px changes its edges by more). The iris centre
    #: the gaze uses is refined from the frame's own pixels every frame anyway (sender.limbus).
    iris_reuse: bool = True
    iris_reuse_max_diff: float = 6.0
    #: Run the iris model at least every this many frames per eye; 1 never reuses.
    iris_refresh_frames: int = 5
    #: On a one-lane iris model (one core; with two lanes both eyes cost the time of one):
    #: when both eyes' crops changed (a moving head), run the iris model on one eye a frame, in
    #: turn, and carry the other's last run over onto its new crop (`Eye.carried`) — unless the
    #: eye that ran shows its lids or its iris moving (a blink, a saccade), when the other runs
    #: too. The iris centre the gaze uses is still refined from each frame's pixels (sender.limbus).
    #: Off by default: the carried contour follows the crop, and where the crop moved but the eye
    #: did not (the mesh's own jitter) it lands up to ~1.3 px from where a run would put it
    #: (docs/sender.md, "What falls short").
    iris_alternate: bool = False
    #: What counts as moving for `iris_alternate`, in the eye crop's unit square: the lid gap
    #: changing by more than `alternate_max_lid` or the iris centre by more than
    #: `alternate_max_iris` (0.03 let one blink onset in eight through a frame late; bench_blinks).
    alternate_max_lid: float = 0.02
    alternate_max_iris: float = 0.02

    def __post_init__(self) -> None:
        if not 0.0 <= self.roi_hysteresis <= 0.2:
            raise ValueError("roi_hysteresis must be in 0..0.2")
        if self.mesh_refresh_frames < 1:
            raise ValueError("mesh_refresh_frames must be at least 1")
        if not 0.0 < self.reuse_max_shift <= 10.0:
            raise ValueError("reuse_max_shift must be in (0, 10] pixels")
        if not 0.0 <= self.reuse_min_response <= 1.0:
            raise ValueError("reuse_min_response must be in 0..1")
        if self.reuse_max_residual <= 0:
            raise ValueError("reuse_max_residual must be positive")
        if not 16 <= self.reuse_crop <= 256:
            raise ValueError("reuse_crop must be in 16..256")
        if self.iris_refresh_frames < 1 or not self.iris_reuse_max_diff > 0:
            raise ValueError("iris_refresh_frames must be at least 1 and iris_reuse_max_diff positive")
        if not (self.alternate_max_lid > 0 and self.alternate_max_iris > 0):
            raise ValueError("alternate_max_lid and alternate_max_iris must be positive")
        for name in ("min_detection_score", "min_face_score", "nms_iou"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in 0..1")
        if self.face_roi_scale <= 0 or self.eye_roi_scale <= 0:
            raise ValueError("ROI scales must be positive")


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float32)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Roi:
    """A square image region, rotated by `angle` (radians; the region's x axis is
    (cos a, sin a) in image coordinates, so positive is clockwise on screen)."""

    center: tuple[float, float]  # pixels
    size: float                  # side, pixels
    angle: float = 0.0

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        c, s = math.cos(self.angle), math.sin(self.angle)
        return np.array([c, s]), np.array([-s, c])

    def to_image(self, unit: np.ndarray) -> np.ndarray:
        """Points in the region's unit square ((0, 0) its top-left edge, (1, 1) bottom-right)
        → image pixels."""
        ax, ay = self.axes()
        u = np.asarray(unit, dtype=np.float64)
        return (np.asarray(self.center) + (u[..., :1] - 0.5) * self.size * ax
                + (u[..., 1:2] - 0.5) * self.size * ay)

    def to_unit(self, points: np.ndarray) -> np.ndarray:
        """Image pixels → the region's unit square (the inverse of `to_image`)."""
        ax, ay = self.axes()
        d = np.asarray(points, dtype=np.float64)[..., :2] - np.asarray(self.center)
        return np.stack([d @ ax / self.size + 0.5, d @ ay / self.size + 0.5], axis=-1)

    def crop(self, frame: np.ndarray, n: int, mirror: bool = False) -> np.ndarray:
        """The region resampled to n×n pixels (edge pixels repeated outside the frame);
        `mirror` flips it left-right."""
        ax, ay = self.axes()
        step = self.size / n
        # crop pixel (u, v) has its centre at unit ((u + .5) / n, (v + .5) / n)
        origin = np.asarray(self.center) + (0.5 / n - 0.5) * self.size * (ax + ay)
        forward = np.array([[step * ax[0], step * ay[0], origin[0]],
                            [step * ax[1], step * ay[1], origin[1]]])
        out = cv2.warpAffine(frame, forward, (n, n), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                             borderMode=cv2.BORDER_REPLICATE)
        return np.ascontiguousarray(out[:, ::-1]) if mirror else out


def _carried(previous: Eye, roi: Roi) -> Eye:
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


def _moving(ran: Eye, before: Eye, max_lid: float, max_iris: float) -> bool:
    """Whether an eye's new run shows its lids or iris moving against its last run (`before`,
    carried onto the same crop): then its fellow eye is moving too, and is not carried."""
    iris = ran.roi.to_unit(ran.iris[:1]) - ran.roi.to_unit(before.iris[:1])
    return abs(_lid_gap(ran) - _lid_gap(before)) > max_lid or float(np.hypot(*iris[0])) > max_iris


@dataclass(frozen=True)
class Detection:
    """A face found by the detector (image pixels)."""

    score: float
    box: tuple[float, float, float, float]  # x0, y0, x1, y1
    keypoints: np.ndarray  # (6, 2): right eye, left eye, nose tip, mouth, right ear, left ear

    def roi(self, scale: float = 1.5) -> Roi:
        """The face mesh crop for this detection: box centre, eyes level, square."""
        x0, y0, x1, y1 = self.box
        eye = self.keypoints[KP_LEFT_EYE] - self.keypoints[KP_RIGHT_EYE]
        return Roi(((x0 + x1) / 2, (y0 + y1) / 2), max(x1 - x0, y1 - y0) * scale,
                   math.atan2(eye[1], eye[0]))


@dataclass(frozen=True)
class Eye:
    """One eye from the iris model, image pixels (x, y, z)."""

    contour: np.ndarray  # (71, 3); 0..15 the lids (module docstring)
    iris: np.ndarray     # (5, 3); 0 the centre, 1..4 on the boundary
    roi: Roi             # the crop it came from
    #: Frames since the iris model last ran for this eye (0: it ran on this frame).
    age: int = 0
    #: The blurred grey crop of that run, what later frames are compared with.
    crop_grey: np.ndarray | None = field(default=None, compare=False, repr=False)
    #: Carried over from the last frame's run onto this frame's crop (`iris_alternate`), not
    #: checked against this frame's pixels.
    carried: bool = False

    @property
    def reused(self) -> bool:
        """The iris model did not run for this eye on this frame (its crop had not changed)."""
        return self.age > 0

    @property
    def iris_center(self) -> np.ndarray:
        """(x, y) of the iris centre."""
        return self.iris[0, :2]

    @property
    def iris_radius(self) -> float:
        """Mean distance of the four boundary points from the centre, pixels."""
        return float(np.linalg.norm(self.iris[1:, :2] - self.iris[0, :2], axis=1).mean())

    @property
    def lid_contour(self) -> np.ndarray:
        """(16, 3): outer corner, lower lid, inner corner, upper lid."""
        return self.contour[:16]


@dataclass(frozen=True)
class MeshReference:
    """What a face-mesh run leaves for the next frames' motion check (`Landmarker` reuses
    `landmarks` while the face region's pixels still match `crop`)."""

    roi: Roi               # where `crop` was taken from (the run's next_roi)
    crop: np.ndarray       # (n, n) float32 grey, its weighted mean subtracted
    weight: np.ndarray     # (n, n) float32: Hann window × the eyes masked out
    gradient: np.ndarray   # (2, n, n) float32: weight × d crop / dx, dy (for the refinement)
    normal: np.ndarray     # (2, 2) the refinement's inverse normal matrix
    landmarks: np.ndarray  # (468, 3) the run's mesh landmarks, image pixels
    score: float           # the run's face presence
    mesh_roi: Roi          # the crop the mesh ran on
    next_roi: Roi          # the run's next_roi
    age: int = 0           # frames since the run (0: this frame ran it)


@dataclass(frozen=True)
class MotionCheck:
    """The outcome of comparing a frame's face region with a MeshReference."""

    shift: tuple[float, float]  # image pixels, this frame relative to the reference
    response: float             # phase correlation peak, 0..1
    residual: float             # RMS grey levels after the shift (weighted)

    def still(self, config: LandmarkConfig) -> bool:
        return (math.hypot(*self.shift) < config.reuse_max_shift
                and self.response >= config.reuse_min_response
                and self.residual <= config.reuse_max_residual)


@dataclass(frozen=True)
class Face:
    """One tracked face in one frame."""

    landmarks: np.ndarray  # (468, 3) image pixels, MediaPipe face mesh order
    score: float           # face presence from the mesh model, 0..1
    roi: Roi               # the crop the landmarks came from
    next_roi: Roi          # where to look in the next frame (from these landmarks)
    right_eye: Eye | None  # subject's right eye (image left); None if the iris model did not run
    left_eye: Eye | None
    #: True when the mesh did not run on this frame: `landmarks` are the last run's, shifted.
    mesh_reused: bool = False
    #: The last mesh run's motion-check reference (None with mesh reuse off, or when that run's
    #: crop had not settled on the face yet).
    reference: MeshReference | None = field(default=None, repr=False, compare=False)
    #: This frame's motion check (None where none ran).
    motion: MotionCheck | None = field(default=None, repr=False, compare=False)

    def eye_openness(self) -> tuple[float, float]:
        """(right, left) lid gap / eye width from the mesh, ~0.25–0.35 open, < 0.1 closed."""
        return (_openness(self.landmarks, RIGHT_EYE_CORNERS, RIGHT_EYE_LIDS),
                _openness(self.landmarks, LEFT_EYE_CORNERS, LEFT_EYE_LIDS))


@dataclass(frozen=True)
class LandmarkEstimate:
    """What the landmark stage says about one frame."""

    face: Face | None          # None: no face in view
    stage: Stage               # what ran for this frame
    detection: Detection | None = field(default=None)  # the detector's face, on DETECT frames

    @property
    def found(self) -> bool:
        return self.face is not None


def _openness(lm: np.ndarray, corners: tuple[int, int], lids: tuple[int, int]) -> float:
    width = np.linalg.norm(lm[corners[1], :2] - lm[corners[0], :2])
    gap = np.linalg.norm(lm[lids[0], :2] - lm[lids[1], :2])
    return float(gap / width) if width > 0 else 0.0


def check_frame(frame: np.ndarray) -> None:
    """Raise ValueError unless `frame` is an H×W×3 uint8 image."""
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim != 3 \
            or frame.shape[2] != 3 or frame.shape[0] < 8 or frame.shape[1] < 8:
        shape = getattr(frame, "shape", None)
        dtype = getattr(frame, "dtype", type(frame).__name__)
        raise ValueError(f"a frame must be an H×W×3 uint8 BGR image, got shape {shape} {dtype}")


def _blob(crop_bgr: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """BGR uint8 crop → 1×3×n×n float32 RGB in [lo, hi] (the layout and range the converted
    models take)."""
    scale = (hi - lo) / 255.0
    return cv2.dnn.blobFromImage(crop_bgr, scalefactor=scale, mean=(-lo / scale,) * 3,
                                 swapRB=True)


def _sigmoid(x: np.ndarray | float) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(x, -80.0, 80.0)))


def ssd_anchors() -> np.ndarray:
    """(896, 2) anchor centres of the short-range detector, in its input's unit square:
    a 16×16 grid with 2 anchors per cell (stride 8), then 8×8 with 6 (three stride-16 layers)."""
    centres = []
    for grid, per_cell in ((16, 2), (8, 6)):
        c = (np.arange(grid) + 0.5) / grid
        yy, xx = np.meshgrid(c, c, indexing="ij")
        centres.append(np.repeat(np.stack([xx.ravel(), yy.ravel()], axis=1), per_cell, axis=0))
    return np.concatenate(centres).astype(np.float32)


def weighted_nms(boxes: np.ndarray, scores: np.ndarray, values: np.ndarray,
                 iou: float) -> list[tuple[float, np.ndarray]]:
    """MediaPipe's weighted suppression: each cluster of boxes overlapping the best remaining
    one by more than `iou` becomes one result, its `values` (box + keypoints) the
    score-weighted mean and its score the best one's. boxes: (N, 4) x0 y0 x1 y1."""
    order = np.argsort(-scores)
    boxes, scores, values = boxes[order], scores[order], values[order]
    area = np.maximum(boxes[:, 2] - boxes[:, 0], 0) * np.maximum(boxes[:, 3] - boxes[:, 1], 0)
    out = []
    remaining = np.arange(len(scores))
    while remaining.size:
        top = remaining[0]
        b = boxes[remaining]
        lo = np.maximum(b[:, :2], boxes[top, :2])
        hi = np.minimum(b[:, 2:], boxes[top, 2:])
        inter = np.prod(np.clip(hi - lo, 0, None), axis=1)
        overlap = inter / np.maximum(area[remaining] + area[top] - inter, 1e-12)
        cluster = remaining[overlap > iou]
        if cluster.size == 0:  # degenerate top box: keep it alone
            cluster = remaining[:1]
        w = scores[cluster][:, None]
        out.append((float(scores[top]), (values[cluster] * w).sum(0) / w.sum()))
        # setdiff1d sorts the indices, which keeps them in descending score order
        remaining = np.setdiff1d(remaining, cluster, assume_unique=True)
    return out


class FaceDetector:
    """The short-range face detector (faces within ~2 m) on a whole frame."""

    def __init__(self, model: InferenceModel, config: LandmarkConfig = LandmarkConfig()) -> None:
        self._model = model
        self._config = config
        self._anchors = ssd_anchors()

    def detect(self, frame: np.ndarray) -> list[Detection]:
        """Faces in the BGR frame, best first."""
        h, w = frame.shape[:2]
        k = DETECTOR_SIZE / max(w, h)
        rw, rh = max(1, round(w * k)), max(1, round(h * k))
        ox, oy = (DETECTOR_SIZE - rw) // 2, (DETECTOR_SIZE - rh) // 2
        canvas = np.zeros((DETECTOR_SIZE, DETECTOR_SIZE, 3), np.uint8)  # letterbox: black bars
        canvas[oy:oy + rh, ox:ox + rw] = cv2.resize(frame, (rw, rh), interpolation=cv2.INTER_AREA)
        raw_boxes, raw_scores = self._model(_blob(canvas, -1.0, 1.0))
        scores = _sigmoid(raw_scores.reshape(-1))
        keep = np.flatnonzero(scores >= self._config.min_detection_score)
        if keep.size == 0:
            return []
        raw = raw_boxes.reshape(-1, 16)[keep].astype(np.float64) / DETECTOR_SIZE
        anchors = self._anchors[keep]
        centre = raw[:, 0:2] + anchors
        half = raw[:, 2:4] / 2
        kps = raw[:, 4:16].reshape(-1, 6, 2) + anchors[:, None, :]
        boxes = np.concatenate([centre - half, centre + half], axis=1)
        values = np.concatenate([boxes, kps.reshape(-1, 12)], axis=1)
        faces = []
        for score, v in weighted_nms(boxes, scores[keep], values, self._config.nms_iou):
            # letterboxed unit square → frame pixels (pixel centres at integers)
            pts = v.reshape(-1, 2) * DETECTOR_SIZE - (ox, oy)
            pts = pts * (w / rw, h / rh) - 0.5
            faces.append(Detection(score, tuple(float(c) for c in pts[:2].ravel()),
                                   _frozen(pts[2:])))
        return faces


class FaceMesh:
    """The 468-point face mesh on a rotated square crop."""

    def __init__(self, model: InferenceModel) -> None:
        self._model = model

    def landmarks(self, frame: np.ndarray, roi: Roi) -> tuple[np.ndarray, float]:
        """(468, 3) landmarks in image pixels and the face-presence score (0..1)."""
        raw, flag = self._model(_blob(roi.crop(frame, MESH_SIZE), 0.0, 1.0))
        lm = raw.reshape(N_LANDMARKS, 3).astype(np.float64) / MESH_SIZE
        out = np.empty((N_LANDMARKS, 3))
        out[:, :2] = roi.to_image(lm[:, :2])
        out[:, 2] = lm[:, 2] * roi.size
        return out, float(_sigmoid(float(flag.reshape(-1)[0])))


@dataclass(frozen=True)
class EyeRequest:
    """One eye for `IrisModel.eyes`: its crop region, whether the crop is mirrored (the model
    expects a right eye), and the previous frame's estimate of that eye, which may be reused."""

    roi: Roi
    mirror: bool
    previous: Eye | None = None


class IrisModel:
    """Eye contour and iris from a 64×64 eye crop."""

    def __init__(self, model: InferenceModel) -> None:
        self._model = model

    @property
    def lanes(self) -> int:
        """How many eyes the model runs at once."""
        return self._model.lanes

    def warm_up(self) -> None:
        """One throw-away inference on every lane (blank crops): each lane's inference thread,
        and the CPU it runs on, is awake and has the weights at hand when a frame follows within
        a few milliseconds (see `EstimatorSource`'s warm-up)."""
        self._model.run_many([np.zeros(self._model.input_shape, np.float32)] * self._model.lanes)

    def eye(self, frame: np.ndarray, roi: Roi, mirror: bool, previous: Eye | None = None,
            max_diff: float = 0.0, max_age: int = 1) -> Eye:
        """One eye: see `eyes`."""
        return self.eyes(frame, [EyeRequest(roi, mirror, previous)], max_diff, max_age)[0]

    def eyes(self, frame: np.ndarray, requests: Sequence[EyeRequest], max_diff: float = 0.0,
             max_age: int = 1, alternate: tuple[float, float] | None = None) -> list[Eye]:
        """The iris model on each eye's crop, the crops that need it run at once (the model's
        lanes) — or an eye's `previous` again (one frame older) when its crop is the same
        region and no pixel of it changed by more than `max_diff` grey levels after a light
        blur, and it is younger than `max_age` frames. With `alternate` (the largest lid-gap
        and iris moves, crop units, that count as still): when both eyes need a run, one of
        them that ran on the last frame is carried over instead (`LandmarkConfig.iris_alternate`)."""
        out: list[Eye | None] = []
        runs: list[tuple[int, np.ndarray, EyeRequest, np.ndarray | None]] = []
        for request in requests:
            crop = request.roi.crop(frame, IRIS_SIZE, request.mirror)
            grey = None
            previous = request.previous
            if max_diff > 0:
                grey = cv2.GaussianBlur(cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY).astype(np.float32), (5, 5), 1.2)
                if previous is not None and previous.crop_grey is not None and previous.age + 1 < max_age \
                        and _same_region(previous.roi, request.roi) \
                        and float(np.max(np.abs(grey - previous.crop_grey))) <= max_diff:
                    out.append(replace(previous, age=previous.age + 1))
                    continue
            runs.append((len(out), _blob(crop, 0.0, 1.0), request, grey))
            out.append(None)
        carry = None
        if alternate is not None and len(runs) == 2:
            # the eye that ran on the last frame, with nothing carried, may be carried this once
            able = [k for k, (_, _, request, _) in enumerate(runs)
                    if request.previous is not None and request.previous.age == 0 and not request.previous.carried]
            if len(able) == 2:
                carry = runs.pop(1)  # the left, then (carried, it runs next frame) the right
            elif able:
                carry = runs.pop(able[0])
        self._run(runs, out)
        if carry is not None:
            i, _, request, _ = carry
            # the eye that ran, against its own last run carried onto the same crop
            if any(_moving(out[k], _carried(r.previous, r.roi), *alternate)  # type: ignore[arg-type]
                   for k, _, r, _ in runs if r.previous is not None):
                self._run([carry], out)
            else:
                out[i] = _carried(request.previous, request.roi)  # type: ignore[arg-type]
        return out  # type: ignore[return-value]  # every slot is filled by now

    def _run(self, runs: list[tuple[int, np.ndarray, EyeRequest, np.ndarray | None]],
             out: list[Eye | None]) -> None:
        """The model on the runs' crops (at once, on its lanes), each result into its slot of `out`."""
        results = self._model.run_many([blob for _, blob, _, _ in runs]) if runs else []
        for (i, _, request, grey), (contour, iris) in zip(runs, results, strict=True):
            out[i] = Eye(self._to_image(contour, N_CONTOUR, request.roi, request.mirror),
                         self._to_image(iris, N_IRIS, request.roi, request.mirror), request.roi, 0, grey)

    @staticmethod
    def _to_image(raw: np.ndarray, n: int, roi: Roi, mirror: bool) -> np.ndarray:
        p = raw.reshape(n, 3).astype(np.float64) / IRIS_SIZE
        if mirror:
            p[:, 0] = 1.0 - p[:, 0]
        out = np.empty((n, 3))
        out[:, :2] = roi.to_image(p[:, :2])
        out[:, 2] = p[:, 2] * roi.size
        return _frozen(out)


#: An eye crop counts as the same region when it moved by at most this (image pixels; its side
#: and angle alike, relatively): the reused run's landmarks are then that far off at most.
IRIS_REUSE_MAX_MOVE = 0.25


def _same_region(a: Roi, b: Roi) -> bool:
    move = IRIS_REUSE_MAX_MOVE
    return (math.hypot(a.center[0] - b.center[0], a.center[1] - b.center[1]) <= move
            and abs(a.size - b.size) <= move and abs(a.angle - b.angle) * a.size <= move)


def landmarks_roi(lm: np.ndarray, scale: float) -> Roi:
    """The face crop for the next frame: level with the outer eye corners, around the
    landmarks' extent in that rotated frame, enlarged by `scale`."""
    d = lm[ROLL_POINTS[1], :2] - lm[ROLL_POINTS[0], :2]
    angle = math.atan2(d[1], d[0])
    c, s = math.cos(angle), math.sin(angle)
    rot = lm[:, :2] @ np.array([[c, -s], [s, c]])  # coordinates along the rotated axes
    lo, hi = rot.min(0), rot.max(0)
    mid = (lo + hi) / 2
    centre = mid @ np.array([[c, s], [-s, c]])
    return Roi((float(centre[0]), float(centre[1])), float((hi - lo).max() * scale), angle)


def settled_roi(previous: Roi, new: Roi, tolerance: float) -> Roi:
    """`previous` while `new` is within `tolerance` × its side of it (centre, size; the angle
    within `tolerance` radians), else `new`."""
    limit = tolerance * previous.size
    if (math.hypot(new.center[0] - previous.center[0], new.center[1] - previous.center[1]) < limit
            and abs(new.size - previous.size) < limit and abs(new.angle - previous.angle) < tolerance):
        return previous
    return new


def _grey_crop(frame: np.ndarray, roi: Roi, n: int) -> np.ndarray:
    """The region as n×n float32 grey: sampled at 2n and averaged 2×2 (less aliasing and
    sensor noise than sampling at n)."""
    c = cv2.cvtColor(roi.crop(frame, 2 * n), cv2.COLOR_BGR2GRAY)
    return cv2.resize(c, (n, n), interpolation=cv2.INTER_AREA).astype(np.float32)


def _eye_mask(lm: np.ndarray, roi: Roi, n: int) -> np.ndarray:
    """(n, n) float32, 1 away from the eyes, 0 over them (lids, irises and the skin a blink
    moves), with soft edges."""
    mask = np.ones((n, n), np.float32)
    for corners in (RIGHT_EYE_CORNERS, LEFT_EYE_CORNERS):
        a, b = roi.to_unit(lm[list(corners), :2]) * n - 0.5
        d = b - a
        width = float(np.hypot(*d))
        centre = (a + b) / 2
        cv2.ellipse(mask, ((float(centre[0]), float(centre[1])), (1.8 * width, 1.3 * width),
                           math.degrees(math.atan2(d[1], d[0]))),
                    0.0, -1)
    return cv2.GaussianBlur(mask, (0, 0), max(n / 48, 0.8))


def mesh_reference(frame: np.ndarray, face_lm: np.ndarray, score: float, mesh_roi: Roi,
                   next_roi: Roi, n: int) -> MeshReference:
    """The motion-check reference of a mesh run: the face region (`next_roi`) of this frame."""
    crop = _grey_crop(frame, next_roi, n)
    weight = cv2.createHanningWindow((n, n), cv2.CV_32F) * _eye_mask(face_lm, next_roi, n)
    crop -= float((crop * weight).sum() / weight.sum())
    gx = cv2.Sobel(crop, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8)
    gy = cv2.Sobel(crop, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8)
    h = np.array([[(weight * gx * gx).sum(), (weight * gx * gy).sum()],
                  [(weight * gx * gy).sum(), (weight * gy * gy).sum()]], np.float64)
    normal = np.linalg.inv(h) if np.linalg.det(h) > 1e-9 else np.zeros((2, 2))
    return MeshReference(next_roi, _frozen(crop), _frozen(weight),
                         _frozen(np.stack([weight * gx, weight * gy])), normal,
                         _frozen(face_lm), score, mesh_roi, next_roi)


def check_motion(frame: np.ndarray, ref: MeshReference) -> MotionCheck:
    """How the face region of `frame` moved against `ref`: phase correlation for the shift and
    its response; a Gauss-Newton step on the crop, then the region cropped again at the
    shifted place for the residual and a last step (re-cropping the frame, not resampling the
    small crop, so a sub-pixel shift does not read as a difference)."""
    n = ref.crop.shape[0]
    cur = _grey_crop(frame, ref.roi, n)
    w, wsum = ref.weight, float(ref.weight.sum())
    cur -= float((cur * w).sum() / wsum)
    (dx, dy), response = cv2.phaseCorrelate(ref.crop, cur, w)
    if not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(response)) \
            or math.hypot(dx, dy) > n / 8:  # moved well beyond any reuse: no need to refine
        return MotionCheck((math.inf, math.inf), float(response) if math.isfinite(response) else 0.0,
                           math.inf)
    d = np.array([dx, dy])
    # warped(x) = cur(x + d): the frame brought back onto the reference
    warped = cv2.warpAffine(cur, np.float64([[1, 0, d[0]], [0, 1, d[1]]]), (n, n),
                            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
    d = d - _step(ref, warped)
    ax, ay = ref.roi.axes()
    k = ref.roi.size / n
    shifted = Roi((ref.roi.center[0] + k * (d[0] * ax[0] + d[1] * ay[0]),
                   ref.roi.center[1] + k * (d[0] * ax[1] + d[1] * ay[1])), ref.roi.size, ref.roi.angle)
    again = _grey_crop(frame, shifted, n)
    again -= float((again * w).sum() / wsum)
    residual = math.sqrt(float((w * (again - ref.crop) ** 2).sum()) / wsum)
    d = d - _step(ref, again)
    shift = (d[0] * ax + d[1] * ay) * k
    return MotionCheck((float(shift[0]), float(shift[1])), float(response), residual)


def _step(ref: MeshReference, aligned: np.ndarray) -> np.ndarray:
    """The Gauss-Newton correction (crop pixels) to subtract from a shift that left `aligned`."""
    e = aligned - ref.crop
    return ref.normal @ np.array([float((ref.gradient[0] * e).sum()), float((ref.gradient[1] * e).sum())])


def eye_roi(lm: np.ndarray, corners: tuple[int, int], scale: float) -> Roi:
    """The iris crop: centred between the two corners, level with them, `scale` × their
    distance wide."""
    a, b = lm[corners[0], :2], lm[corners[1], :2]
    d = b - a
    centre = (a + b) / 2
    return Roi((float(centre[0]), float(centre[1])), float(np.hypot(*d) * scale),
               math.atan2(d[1], d[0]))


class Landmarker:
    """Detector + face mesh + iris, with tracking from the previous estimate. It keeps no
    state between frames (the caller hands back the previous estimate), but its models'
    inference requests are not shareable: use one Landmarker per thread."""

    def __init__(self, detector: FaceDetector, mesh: FaceMesh, iris: IrisModel,
                 config: LandmarkConfig = LandmarkConfig()) -> None:
        self.detector = detector
        self.mesh = mesh
        self.iris = iris
        self.config = config

    def estimate(self, frame: np.ndarray,
                 previous: LandmarkEstimate | None = None) -> LandmarkEstimate:
        """Landmarks for one BGR frame. With a `previous` estimate that had a face, the face is
        tracked from its landmarks (no detector); when that fails, or without one, the
        detector runs on this frame. With `mesh_reuse`, a tracked face whose region has not
        moved since the last mesh run keeps that run's landmarks (shifted) and skips the mesh."""
        check_frame(frame)
        if previous is not None and previous.face is not None:
            ref = previous.face.reference
            motion = None
            before = (previous.face.right_eye, previous.face.left_eye)
            if self.config.mesh_reuse and ref is not None \
                    and ref.age + 1 < self.config.mesh_refresh_frames:
                motion = check_motion(frame, ref)
                if motion.still(self.config):
                    return LandmarkEstimate(self._reused(frame, ref, motion, before), Stage.TRACK)
            face = self._face(frame, previous.face.next_roi, motion, before)
            if face is not None:
                return LandmarkEstimate(face, Stage.TRACK)
        detections = self.detector.detect(frame)
        if not detections:
            return LandmarkEstimate(None, Stage.DETECT)
        best = detections[0]
        return LandmarkEstimate(self._face(frame, best.roi(self.config.face_roi_scale)),
                                Stage.DETECT, best)

    def describe(self) -> str:
        """The inference set-up in a line, for the sender's log: backend, precision, iris lanes."""
        mesh, lanes = self.mesh._model, self.iris.lanes
        return f"{mesh.backend} {mesh.precision}, iris model on {lanes} lane{'s' * (lanes > 1)}"

    def warm_up(self) -> None:
        """Wake the model that runs on every tracked frame (the iris model, both eyes) just
        before a frame is due; nothing when the iris model is off."""
        if self.config.iris:
            self.iris.warm_up()

    def refresh_due(self, estimate: LandmarkEstimate) -> bool:
        """Whether the frame after `estimate`'s would run the face mesh only because the last run
        is `mesh_refresh_frames` old — a run `refresh` can do ahead, between the frames."""
        face = estimate.face
        if not self.config.mesh_reuse or face is None or face.reference is None:
            return False
        return face.reference.age + 1 >= self.config.mesh_refresh_frames

    def refresh(self, frame: np.ndarray, estimate: LandmarkEstimate) -> LandmarkEstimate:
        """`estimate` (made from `frame`) with the face mesh run again on `frame`: its landmarks
        and a new motion reference replace the estimate's, the eyes stay. The next frame then
        reuses this run (or runs the mesh itself where the face moved), so a periodic refresh
        can be done while waiting for a camera's next frame instead of on the way to a
        published sample. Unchanged where the mesh no longer sees a face in that crop."""
        face = estimate.face
        if face is None:
            return estimate
        run = self._mesh_run(frame, face.next_roi)
        if run is None:
            return estimate
        lm, score, next_roi, ref = run
        refreshed = Face(_frozen(lm), score, face.next_roi, next_roi, face.right_eye, face.left_eye,
                         False, ref, None)
        return LandmarkEstimate(refreshed, estimate.stage, estimate.detection)

    def _mesh_run(self, frame: np.ndarray, roi: Roi) -> tuple[np.ndarray, float, Roi, MeshReference | None] | None:
        """The face mesh on `roi`: landmarks, score, the next frame's region and the motion
        reference (None where the crop has not settled); None for no face there."""
        lm, score = self.mesh.landmarks(frame, roi)
        if score < self.config.min_face_score:
            return None
        cfg = self.config
        own = landmarks_roi(lm, cfg.face_roi_scale)
        next_roi = settled_roi(roi, own, cfg.roi_hysteresis)
        # Only a run on a settled crop is reused: the mesh's output depends on its crop, and a
        # crop still moving towards the face (after a detection, a move) gives landmarks the
        # next run would not.
        ref = (mesh_reference(frame, lm, score, roi, next_roi, cfg.reuse_crop)
               if cfg.mesh_reuse and settled_roi(roi, own, REUSE_SETTLED) is roi else None)
        return lm, score, next_roi, ref

    def _face(self, frame: np.ndarray, roi: Roi, motion: MotionCheck | None = None,
              before: tuple[Eye | None, Eye | None] = (None, None)) -> Face | None:
        run = self._mesh_run(frame, roi)
        if run is None:
            return None
        lm, score, next_roi, ref = run
        eyes = self._eyes(frame, lm, before)
        return Face(_frozen(lm), score, roi, next_roi, eyes[0], eyes[1], False, ref, motion)

    def _reused(self, frame: np.ndarray, ref: MeshReference, motion: MotionCheck,
                before: tuple[Eye | None, Eye | None] = (None, None)) -> Face:
        """The reference's landmarks moved by the measured shift, the irises found anew."""
        lm = np.array(ref.landmarks, np.float64)
        lm[:, 0] += motion.shift[0]
        lm[:, 1] += motion.shift[1]
        eyes = self._eyes(frame, lm, before)
        return Face(_frozen(lm), ref.score, ref.mesh_roi, ref.next_roi, eyes[0], eyes[1], True,
                    replace(ref, age=ref.age + 1), motion)

    def _eyes(self, frame: np.ndarray, lm: np.ndarray,
              before: tuple[Eye | None, Eye | None] = (None, None)) -> list[Eye | None]:
        """(right, left) eyes; `before`: the previous frame's, which may be reused (iris_reuse)."""
        cfg = self.config
        diff = cfg.iris_reuse_max_diff if cfg.iris_reuse else 0.0
        eyes: list[Eye | None] = [None, None]
        if not cfg.iris:
            return eyes
        wanted, requests = [], []
        for i, (corners, lids, mirror) in enumerate(
                ((RIGHT_EYE_CORNERS, RIGHT_EYE_LIDS, False),
                 (LEFT_EYE_CORNERS, LEFT_EYE_LIDS, True))):
            if cfg.iris_skip_openness > 0 and _openness(lm, corners, lids) < cfg.iris_skip_openness:
                continue
            wanted.append(i)
            requests.append(EyeRequest(eye_roi(lm, corners, cfg.eye_roi_scale), mirror, before[i]))
        alternate = ((cfg.alternate_max_lid, cfg.alternate_max_iris)
                     if cfg.iris_alternate and self.iris.lanes == 1 else None)
        for i, eye in zip(wanted, self.iris.eyes(frame, requests, diff, cfg.iris_refresh_frames, alternate),
                          strict=True):
            eyes[i] = eye
        return eyes


def load_landmarker(backend: str = "auto", config: LandmarkConfig = LandmarkConfig(), *,
                    model_dir: Path | None = None, threads: int = 1, iris_threads: int | None = None,
                    optimization: str = "all", precision: str = "f32") -> Landmarker:
    """The landmark stage with the shipped models (sha256-verified; `model_dir` overrides
    where they are read from). `backend` "auto" takes OpenVINO when it is installed, else
    onnxruntime; `threads`, `optimization` and `precision` go to sender.inference.load_model;
    `iris_threads` is the iris model's lanes (2: both eyes at once, on `threads` threads each).
    Raises models.registry.ModelError for a missing or corrupt file, ValueError for an unknown
    or uninstalled backend."""

    def load(name: str, lanes: int = 1) -> InferenceModel:
        return load_model(registry.model_path(name, model_dir), backend, threads=threads, lanes=lanes,
                          optimization=optimization, precision=precision)

    # the iris model's threads are lanes: its two eyes run at once, `threads` threads each
    return Landmarker(FaceDetector(load(registry.FACE_DETECTOR), config),
                      FaceMesh(load(registry.FACE_LANDMARKS)),
                      IrisModel(load(registry.IRIS_LANDMARKS, iris_threads or 1)), config)
