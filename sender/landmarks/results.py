"""What the landmark stage says about a frame: the detection, the face, the eyes, and the
references the next frames' reuse checks compare with. Frozen; arrays read-only."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gazelink.sender.landmarks.config import (KP_LEFT_EYE, KP_RIGHT_EYE, LEFT_EYE_CORNERS, LEFT_EYE_LIDS,
                                              RIGHT_EYE_CORNERS, RIGHT_EYE_LIDS, LandmarkConfig, Stage)
from gazelink.sender.landmarks.roi import Roi

def frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float32)
    a.setflags(write=False)
    return a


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

    contour: np.ndarray  # (71, 3); 0..15 the lids (the package docstring)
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
        return (openness(self.landmarks, RIGHT_EYE_CORNERS, RIGHT_EYE_LIDS),
                openness(self.landmarks, LEFT_EYE_CORNERS, LEFT_EYE_LIDS))


@dataclass(frozen=True)
class LandmarkEstimate:
    """What the landmark stage says about one frame."""

    face: Face | None          # None: no face in view
    stage: Stage               # what ran for this frame
    detection: Detection | None = field(default=None)  # the detector's face, on DETECT frames

    @property
    def found(self) -> bool:
        return self.face is not None


def openness(lm: np.ndarray, corners: tuple[int, int], lids: tuple[int, int]) -> float:
    width = np.linalg.norm(lm[corners[1], :2] - lm[corners[0], :2])
    gap = np.linalg.norm(lm[lids[0], :2] - lm[lids[1], :2])
    return float(gap / width) if width > 0 else 0.0
