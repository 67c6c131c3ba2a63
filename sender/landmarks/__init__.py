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

   Or, with `LandmarkConfig.landmarks` = "attention", steps 2 and 3 in one network: MediaPipe's
   attention mesh (its refine_landmarks model) gives the 468 points and both eyes' contours and
   irises (x, y) from the same 192×192 face crop (`AttentionMesh`).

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

The package, one job a module: `config` (sizes, mesh indices, `LandmarkConfig`), `roi` (crop
regions), `results` (what a frame gives), `anchors` (the detector's anchors and suppression),
`models` (the three ONNX models wrapped), `mesh_reuse` and `iris_reuse` (when a last run still
stands), `landmarker` (the stage put together, and its loading). The names below are its surface.
"""

from gazelink.sender.landmarks.config import (DETECTOR_SIZE, IRIS_SIZE, KP_LEFT_EAR, KP_LEFT_EYE, KP_MOUTH, KP_NOSE,
                                              KP_RIGHT_EAR, KP_RIGHT_EYE, LEFT_EYE_CORNERS, LEFT_EYE_LIDS, MESH_SIZE,
                                              N_CONTOUR, N_IRIS, N_LANDMARKS, RIGHT_EYE_CORNERS, RIGHT_EYE_LIDS,
                                              LANDMARK_MODELS, ROLL_POINTS, LandmarkConfig, Stage)
from gazelink.sender.landmarks.roi import Roi, eye_roi, landmarks_roi, settled_roi
from gazelink.sender.landmarks.results import Detection, Eye, Face, LandmarkEstimate, MeshReference, MotionCheck
from gazelink.sender.landmarks.anchors import ssd_anchors, weighted_nms
from gazelink.sender.landmarks.mesh_reuse import REUSE_SETTLED, check_motion
from gazelink.sender.landmarks.iris_reuse import IRIS_REUSE_MAX_MOVE
from gazelink.sender.landmarks.models import (ATTENTION_OUTPUTS, AttentionMesh, EyeRequest, FaceDetector, FaceMesh,
                                              IrisModel)
from gazelink.sender.landmarks.landmarker import FaceOnly, Landmarker, check_frame, eyes_of, load_landmarker

__all__ = [
    "ATTENTION_OUTPUTS", "AttentionMesh", "DETECTOR_SIZE", "Detection", "Eye", "EyeRequest", "Face", "FaceDetector",
    "FaceMesh", "FaceOnly", "IRIS_REUSE_MAX_MOVE", "IRIS_SIZE", "IrisModel", "KP_LEFT_EAR", "KP_LEFT_EYE", "KP_MOUTH",
    "KP_NOSE", "KP_RIGHT_EAR", "KP_RIGHT_EYE", "LANDMARK_MODELS", "LEFT_EYE_CORNERS", "LEFT_EYE_LIDS", "LandmarkConfig",
    "LandmarkEstimate", "Landmarker", "MESH_SIZE", "MeshReference", "MotionCheck", "N_CONTOUR", "N_IRIS",
    "N_LANDMARKS", "REUSE_SETTLED", "RIGHT_EYE_CORNERS", "RIGHT_EYE_LIDS", "ROLL_POINTS", "Roi", "Stage",
    "check_frame", "check_motion", "eye_roi", "eyes_of", "landmarks_roi", "load_landmarker", "settled_roi",
    "ssd_anchors", "weighted_nms",
]
