"""The landmark stage put together: detect, track, mesh (or reuse it), irises (or reuse them) — or
the attention mesh's one pass for both — one frame in and one estimate out (`Landmarker`), and its
loading with the shipped models."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from gazelink.models import registry
from gazelink.sender.inference import InferenceModel, load_model, resolve_backend
from gazelink.sender.landmarks.config import (LEFT_EYE_CORNERS, LEFT_EYE_LIDS, RIGHT_EYE_CORNERS, RIGHT_EYE_LIDS,
                                              LandmarkConfig, Stage)
from gazelink.sender.landmarks.mesh_reuse import REUSE_SETTLED, check_motion, mesh_reference
from gazelink.sender.landmarks.models import (CROP_RANGE, DETECTOR_RANGE, AttentionMesh, EyeRequest, FaceDetector,
                                              FaceMesh, IrisModel)
from gazelink.sender.landmarks.results import Eye, Face, LandmarkEstimate, MeshReference, MotionCheck, frozen, openness
from gazelink.sender.landmarks.roi import Roi, eye_roi, landmarks_roi, settled_roi

def check_frame(frame: np.ndarray) -> None:
    """Raise ValueError unless `frame` is an H×W×3 uint8 image."""
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim != 3 \
            or frame.shape[2] != 3 or frame.shape[0] < 8 or frame.shape[1] < 8:
        shape = getattr(frame, "shape", None)
        dtype = getattr(frame, "dtype", type(frame).__name__)
        raise ValueError(f"a frame must be an H×W×3 uint8 BGR image, got shape {shape} {dtype}")


@dataclass(frozen=True)
class FaceOnly:
    """The landmark stage half done (`Landmarker.face`): the face without its eyes, and the
    mesh's landmarks at the precision the eye crops are placed from (`Face.landmarks` is float32)."""

    estimate: LandmarkEstimate
    mesh_landmarks: np.ndarray | None
    #: The mesh ran on a settled crop and its motion reference was left for later
    #: (`Landmarker.face(defer_reference=True)`, then `with_reference` on the same frame).
    reference_due: bool = False
    #: The attention mesh's own (right, left) eyes from this frame's run; None where the face
    #: mesh ran, or the mesh was reused (the iris model then finds them in `with_eyes`).
    one_pass_eyes: tuple[Eye, Eye] | None = None


class Landmarker:
    """Detector + face mesh + iris, with tracking from the previous estimate. It keeps no
    state between frames (the caller hands back the previous estimate), but its models'
    inference requests are not shareable: use one Landmarker per thread."""

    def __init__(self, detector: FaceDetector, mesh: FaceMesh, iris: IrisModel,
                 config: LandmarkConfig = LandmarkConfig(), attention: AttentionMesh | None = None) -> None:
        """`attention`: where given, it runs instead of `mesh` and the iris model on every frame
        whose mesh is not reused (`LandmarkConfig.landmarks` "attention")."""
        self.detector = detector
        self.mesh = mesh
        self.iris = iris
        self.config = config
        self.attention = attention

    def estimate(self, frame: np.ndarray,
                 previous: LandmarkEstimate | None = None) -> LandmarkEstimate:
        """Landmarks for one BGR frame. With a `previous` estimate that had a face, the face is
        tracked from its landmarks (no detector); when that fails, or without one, the
        detector runs on this frame. With `mesh_reuse`, a tracked face whose region has not
        moved since the last mesh run keeps that run's landmarks (shifted) and skips the mesh.
        The same as `with_eyes(frame, face(frame, previous), eyes_of(previous))`."""
        return self.with_eyes(frame, self.face(frame, previous), eyes_of(previous))

    def face(self, frame: np.ndarray, previous: LandmarkEstimate | None = None, *,
             defer_reference: bool = False) -> FaceOnly:
        """`estimate`'s first half: the face (detection or tracking, and the mesh or its reuse),
        its eyes not looked at yet (None). It needs nothing of the previous estimate's eyes, so
        it can run on the next frame while the irises of this one are found (sender.pipeline).
        `defer_reference`: a mesh run's motion reference (~0.5 ms, on the frames the mesh runs,
        the slowest) is not made here but left to `with_reference`, to be done between frames;
        `previous` must then have its reference made (`with_reference`) if it was left due."""
        check_frame(frame)
        if previous is not None and previous.face is not None:
            ref = previous.face.reference
            motion = None
            if self.config.mesh_reuse and ref is not None \
                    and ref.age + 1 < self.config.mesh_refresh_frames:
                motion = check_motion(frame, ref)
                if motion.still(self.config):
                    face, lm = self._reused(ref, motion)
                    return FaceOnly(LandmarkEstimate(face, Stage.TRACK), lm)
            tracked = self._face(frame, previous.face.next_roi, motion, defer_reference)
            if tracked is not None:
                return FaceOnly(LandmarkEstimate(tracked[0], Stage.TRACK), *tracked[1:])
        detections = self.detector.detect(frame)
        if not detections:
            return FaceOnly(LandmarkEstimate(None, Stage.DETECT), None)
        best = detections[0]
        found = self._face(frame, best.roi(self.config.face_roi_scale), None, defer_reference)
        if found is None:
            return FaceOnly(LandmarkEstimate(None, Stage.DETECT, best), None)
        return FaceOnly(LandmarkEstimate(found[0], Stage.DETECT, best), *found[1:])

    def with_reference(self, frame: np.ndarray, half: FaceOnly) -> FaceOnly:
        """`half` (made from `frame`) with the motion reference its mesh run left due; as it is
        where none is due."""
        face = half.estimate.face
        if not half.reference_due or face is None or half.mesh_landmarks is None:
            return half
        ref = mesh_reference(frame, half.mesh_landmarks, face.score, face.roi, face.next_roi, self.config.reuse_crop)
        return replace(half, estimate=replace(half.estimate, face=replace(face, reference=ref)), reference_due=False)

    def with_eyes(self, frame: np.ndarray, half: FaceOnly,
                  before: tuple[Eye | None, Eye | None] = (None, None)) -> LandmarkEstimate:
        """`estimate`'s second half: the face with both eyes' iris-model runs (or reuses) on
        `frame`; `before` (right, left) are the previous frame's eyes, used only where the face
        was tracked from that frame (not on a detection)."""
        estimate, face = half.estimate, half.estimate.face
        if face is None or half.mesh_landmarks is None:
            return estimate
        if half.one_pass_eyes is not None and self.config.iris:
            eyes: tuple[Eye | None, Eye | None] | list[Eye | None] = half.one_pass_eyes
        else:
            eyes = self._eyes(frame, half.mesh_landmarks, before if estimate.stage is Stage.TRACK else (None, None))
        return replace(estimate, face=replace(face, right_eye=eyes[0], left_eye=eyes[1]))

    def describe(self) -> str:
        """The inference set-up in a line, for the sender's log: backend, precisions, iris lanes."""
        mesh, iris, lanes = self.mesh.inference, self.iris.inference, self.iris.lanes
        if self.attention is not None:
            one = self.attention.inference
            return (f"attention mesh {one.backend} {one.precision} (iris model {iris.precision} on "
                    f"{lanes} lane{'s' * (lanes > 1)} for reused meshes)")
        return (f"{mesh.backend} {mesh.precision}, iris model {iris.precision} on {lanes} "
                f"lane{'s' * (lanes > 1)}")

    def warm_up(self) -> None:
        """Wake the model that runs on every tracked frame (the iris model, both eyes) just
        before a frame is due; nothing when the iris model is off."""
        if self.attention is not None:
            self.attention.warm_up()
        elif self.config.iris:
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
        lm, score, next_roi, ref, _, _ = run
        refreshed = Face(frozen(lm), score, face.next_roi, next_roi, face.right_eye, face.left_eye,
                         False, ref, None)
        return LandmarkEstimate(refreshed, estimate.stage, estimate.detection)

    def _mesh_run(self, frame: np.ndarray, roi: Roi, defer_reference: bool = False
                  ) -> tuple[np.ndarray, float, Roi, MeshReference | None, bool, tuple[Eye, Eye] | None] | None:
        """The face mesh on `roi`: landmarks, score, the next frame's region, the motion
        reference (None where the crop has not settled, or where it is deferred), whether it
        was deferred and, from the attention mesh, the eyes (else None); None for no face there."""
        eyes = None
        if self.attention is not None:
            lm, score, eyes = self.attention.run(frame, roi)
        else:
            lm, score = self.mesh.landmarks(frame, roi)
        if score < self.config.min_face_score:
            return None
        cfg = self.config
        own = landmarks_roi(lm, cfg.face_roi_scale)
        next_roi = settled_roi(roi, own, cfg.roi_hysteresis)
        # Only a run on a settled crop is reused: the mesh's output depends on its crop, and a
        # crop still moving towards the face (after a detection, a move) gives landmarks the
        # next run would not.
        if not (cfg.mesh_reuse and settled_roi(roi, own, REUSE_SETTLED) is roi):
            return lm, score, next_roi, None, False, eyes
        if defer_reference:
            return lm, score, next_roi, None, True, eyes
        return lm, score, next_roi, mesh_reference(frame, lm, score, roi, next_roi, cfg.reuse_crop), False, eyes

    def _face(self, frame: np.ndarray, roi: Roi, motion: MotionCheck | None = None,
              defer_reference: bool = False) -> tuple[Face, np.ndarray, bool, tuple[Eye, Eye] | None] | None:
        run = self._mesh_run(frame, roi, defer_reference)
        if run is None:
            return None
        lm, score, next_roi, ref, due, eyes = run
        return Face(frozen(lm), score, roi, next_roi, None, None, False, ref, motion), lm, due, eyes

    @staticmethod
    def _reused(ref: MeshReference, motion: MotionCheck) -> tuple[Face, np.ndarray]:
        """The reference's landmarks moved by the measured shift (the irises are found anew)."""
        lm = np.array(ref.landmarks, np.float64)
        lm[:, 0] += motion.shift[0]
        lm[:, 1] += motion.shift[1]
        return Face(frozen(lm), ref.score, ref.mesh_roi, ref.next_roi, None, None, True,
                    replace(ref, age=ref.age + 1), motion), lm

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
            if cfg.iris_skip_openness > 0 and openness(lm, corners, lids) < cfg.iris_skip_openness:
                continue
            wanted.append(i)
            requests.append(EyeRequest(eye_roi(lm, corners, cfg.eye_roi_scale), mirror, before[i]))
        alternate = ((cfg.alternate_max_lid, cfg.alternate_max_iris)
                     if cfg.iris_alternate and self.iris.lanes == 1 else None)
        for i, eye in zip(wanted, self.iris.eyes(frame, requests, diff, cfg.iris_refresh_frames, alternate),
                          strict=True):
            eyes[i] = eye
        return eyes


def eyes_of(estimate: LandmarkEstimate | None) -> tuple[Eye | None, Eye | None]:
    """(right, left) eyes of an estimate's face; (None, None) without one."""
    face = None if estimate is None else estimate.face
    return (None, None) if face is None else (face.right_eye, face.left_eye)


def load_landmarker(backend: str = "auto", config: LandmarkConfig = LandmarkConfig(), *,
                    model_dir: Path | None = None, threads: int = 1, iris_threads: int | None = None,
                    optimization: str = "all", precision: str = "int8") -> Landmarker:
    """The landmark stage with the shipped models (sha256-verified; `model_dir` overrides
    where they are read from). `backend` "auto" takes OpenVINO when it is installed, else
    onnxruntime; `threads`, `optimization` and `precision` go to sender.inference.load_model;
    `config.landmarks` "attention" loads the attention mesh too (f32: it has no int8 file).
    `iris_threads` is the iris model's lanes (2: both eyes at once, on `threads` threads each).
    `precision` "int8" (the default) runs the int8 files where one ships (models/registry.py:
    `quantized`) on OpenVINO, and the f32 ones elsewhere and on onnxruntime (whose int8 was slower).
    Raises models.registry.ModelError for a missing or corrupt file, ValueError for an unknown
    or uninstalled backend."""
    chosen = resolve_backend(backend)

    def load(name: str, value_range: tuple[float, float], lanes: int = 1, pairs: bool = False) -> InferenceModel:
        int8 = registry.quantized(name) if precision == "int8" and chosen == "openvino" else None
        asked = precision if precision != "int8" else ("int8" if int8 else "f32")
        # an int8 file takes the uint8 crop and scales it in its graph (sender.inference._read): its
        # quantized first layer gives the blob's outputs bit for bit, ×0.98 the pair's CPU. The f32 files
        # keep the blob: in their graphs the outputs move by ~5e-5 crop px, and the quick set with
        # them by +0.05° after calibration (docs/sender.md, "Session 10")
        return load_model(registry.model_path(int8 or name, model_dir), chosen, threads=threads, lanes=lanes,
                          optimization=optimization, precision=asked, pairs=pairs,
                          u8_range=value_range if int8 else None)

    attention = (AttentionMesh(load(registry.ATTENTION_LANDMARKS, CROP_RANGE), config.eye_roi_scale)
                 if config.landmarks == "attention" else None)
    # the iris model's threads are lanes: its two eyes run at once, `threads` threads each
    return Landmarker(FaceDetector(load(registry.FACE_DETECTOR, DETECTOR_RANGE), config),
                      FaceMesh(load(registry.FACE_LANDMARKS, CROP_RANGE)),
                      # one lane: both eyes as one batch of two (OpenVinoModel's `pairs`)
                      IrisModel(load(registry.IRIS_LANDMARKS, CROP_RANGE, iris_threads or 1, pairs=True)), config,
                      attention)
