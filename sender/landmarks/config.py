"""The landmark stage's fixed sizes and mesh indices, and its configuration (`LandmarkConfig`:
thresholds, crop sizes and the reuse levers; the defaults are MediaPipe's)."""

from __future__ import annotations

import enum
from dataclasses import dataclass

DETECTOR_SIZE = 128
MESH_SIZE = 192
IRIS_SIZE = 64
N_LANDMARKS = 468
N_CONTOUR = 71
N_IRIS = 5
N_LIPS = 80  # the attention mesh's refined lip points

#: Which network finds the landmarks (`LandmarkConfig.landmarks`): "mesh", the 468-point face mesh
#: then the iris model on each eye, or "attention", MediaPipe's one-pass attention mesh (468 points
#: and both eyes' contours and irises from the face crop alone).
LANDMARK_MODELS = ("mesh", "attention")

# Mesh landmark indices used to place the crops (see the package docstring for the naming).
RIGHT_EYE_CORNERS = (33, 133)   # outer, inner — on the image's left
LEFT_EYE_CORNERS = (362, 263)   # inner, outer — on the image's right, so left-to-right too
RIGHT_EYE_LIDS = (159, 145)     # upper, lower lid middle
LEFT_EYE_LIDS = (386, 374)
ROLL_POINTS = (33, 263)         # outer eye corners: the face's roll for the next crop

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
    #: "mesh" (the face mesh, then the iris model per eye) or "attention": MediaPipe's one-pass
    #: attention mesh gives the mesh and both eyes in one network run (bench/bench_networks.py);
    #: a frame whose mesh is reused (`mesh_reuse`) still runs the iris model on its eyes.
    landmarks: str = "mesh"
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
    #: Reuse the last face-mesh run's landmarks while the face has not moved (the package docstring):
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
        if self.landmarks not in LANDMARK_MODELS:
            raise ValueError(f"landmarks must be one of {', '.join(LANDMARK_MODELS)}, got {self.landmarks!r}")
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
