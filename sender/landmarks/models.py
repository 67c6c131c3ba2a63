"""The ONNX models wrapped: the face detector on a whole frame, the face mesh and the iris model on
their crops, the one-pass attention mesh on the face crop (pre-processing in, image pixels out)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from gazelink.sender.inference import InferenceModel
from gazelink.sender.landmarks.anchors import ssd_anchors, weighted_nms
from gazelink.sender.landmarks.config import (DETECTOR_SIZE, IRIS_SIZE, LEFT_EYE_CORNERS, MESH_SIZE, N_CONTOUR,
                                              N_IRIS,
                                              N_LANDMARKS, RIGHT_EYE_CORNERS, LandmarkConfig)
from gazelink.sender.landmarks.iris_reuse import carried, moving, same_region
from gazelink.sender.landmarks.results import Detection, Eye, frozen
from gazelink.sender.landmarks.roi import Roi, eye_roi

#: The pixel range each network takes its RGB input in: the detector's [-1, 1], the crops' [0, 1]
#: (what `load_landmarker` compiles into the OpenVINO graphs, `load_model(..., u8_range=...)`).
DETECTOR_RANGE = (-1.0, 1.0)
CROP_RANGE = (0.0, 1.0)


def _blob(crop_bgr: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """BGR uint8 crop → 1×3×n×n float32 RGB in [lo, hi] (the layout and range the converted
    models take)."""
    scale = (hi - lo) / 255.0
    return cv2.dnn.blobFromImage(crop_bgr, scalefactor=scale, mean=(-lo / scale,) * 3,
                                 swapRB=True)


def _input(model: InferenceModel, crop_bgr: np.ndarray, value_range: tuple[float, float]) -> np.ndarray:
    """What `model` takes for one BGR uint8 crop: the crop itself as a batch of one where the model
    scales uint8 in its own graph, else the float32 blob in `value_range`."""
    if model.input_dtype == np.uint8:
        return crop_bgr[None]
    return _blob(crop_bgr, *value_range)


def _sigmoid(x: np.ndarray | float) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(x, -80.0, 80.0)))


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
        raw_boxes, raw_scores = self._model(_input(self._model, canvas, DETECTOR_RANGE))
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
            x0, y0, x1, y1 = (float(c) for c in pts[:2].ravel())
            faces.append(Detection(score, (x0, y0, x1, y1), frozen(pts[2:])))
        return faces


class FaceMesh:
    """The 468-point face mesh on a rotated square crop."""

    def __init__(self, model: InferenceModel) -> None:
        self._model = model

    @property
    def inference(self) -> InferenceModel:
        """The model it runs (its backend and precision are the stage's)."""
        return self._model

    def landmarks(self, frame: np.ndarray, roi: Roi) -> tuple[np.ndarray, float]:
        """(468, 3) landmarks in image pixels and the face-presence score (0..1)."""
        raw, flag = self._model(_input(self._model, roi.crop(frame, MESH_SIZE), CROP_RANGE))
        lm = raw.reshape(N_LANDMARKS, 3).astype(np.float64) / MESH_SIZE
        out = np.empty((N_LANDMARKS, 3))
        out[:, :2] = roi.to_image(lm[:, :2])
        out[:, 2] = lm[:, 2] * roi.size
        return out, float(_sigmoid(float(flag.reshape(-1)[0])))


#: The attention mesh's outputs, in the converted file's order (models/NOTICE.md)
ATTENTION_OUTPUTS = ("landmarks", "lips", "eye_contour_image_left", "eye_contour_image_right", "iris_image_left",
                     "iris_image_right", "face_flag")


class AttentionMesh:
    """MediaPipe's attention mesh on a rotated square face crop: the 468 landmarks and, from
    attention crops of its own features, both eyes' 71 contour points and 5 iris points (x, y
    only: an eye's z is 0 here, where the iris model gives its own; nothing downstream reads it)."""

    def __init__(self, model: InferenceModel, eye_roi_scale: float = LandmarkConfig().eye_roi_scale) -> None:
        self._model = model
        self._eye_roi_scale = eye_roi_scale

    @property
    def inference(self) -> InferenceModel:
        """The model it runs (its backend and precision)."""
        return self._model

    def warm_up(self) -> None:
        """One throw-away inference on a blank crop (see `IrisModel.warm_up`)."""
        self._model(np.zeros(self._model.input_shape, self._model.input_dtype))

    def run(self, frame: np.ndarray, roi: Roi) -> tuple[np.ndarray, float, tuple[Eye, Eye]]:
        """(468, 3) landmarks in image pixels, the face-presence score (0..1) and the (right, left)
        eyes, the subject's: the right one is on the image's left. Each eye's `roi` is the crop the
        iris model would take there (for the reuse checks of later frames)."""
        outputs = self._model(_input(self._model, roi.crop(frame, MESH_SIZE), CROP_RANGE))
        raw = dict(zip(ATTENTION_OUTPUTS, outputs, strict=True))
        lm = raw["landmarks"].reshape(N_LANDMARKS, 3).astype(np.float64) / MESH_SIZE
        out = np.empty((N_LANDMARKS, 3))
        out[:, :2] = roi.to_image(lm[:, :2])
        out[:, 2] = lm[:, 2] * roi.size
        eyes = []
        for side, corners in (("image_left", RIGHT_EYE_CORNERS), ("image_right", LEFT_EYE_CORNERS)):
            eyes.append(Eye(self._points(raw[f"eye_contour_{side}"], roi), self._points(raw[f"iris_{side}"], roi),
                            eye_roi(out, corners, self._eye_roi_scale)))
        score = float(_sigmoid(float(raw["face_flag"].reshape(-1)[0])))
        return out, score, (eyes[0], eyes[1])

    @staticmethod
    def _points(raw: np.ndarray, roi: Roi) -> np.ndarray:
        xy = raw.reshape(-1, 2).astype(np.float64) / MESH_SIZE
        out = np.zeros((len(xy), 3))
        out[:, :2] = roi.to_image(xy)
        return frozen(out)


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
    def inference(self) -> InferenceModel:
        """The model it runs (its backend and precision)."""
        return self._model

    @property
    def lanes(self) -> int:
        """How many eyes the model runs at once."""
        return self._model.lanes

    def warm_up(self) -> None:
        """One throw-away inference of what a frame's two eyes run (blank crops): on every lane,
        or the batch-2 network where the two eyes run as one batch (`pairs`: a batch-1 run would
        leave the weights the frame needs cold) — each lane's inference thread, and the CPU it
        runs on, is awake and has the weights at hand when a frame follows within a few
        milliseconds (see `EstimatorSource`'s warm-up)."""
        self._model.run_many([np.zeros(self._model.input_shape, self._model.input_dtype)] * self.warm_up_inputs)

    @property
    def warm_up_inputs(self) -> int:
        """How many blank crops `warm_up` runs at once: two for the batch-2 network, else one a lane."""
        return 2 if self._model.pairs else self._model.lanes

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
                        and same_region(previous.roi, request.roi) \
                        and float(np.max(np.abs(grey - previous.crop_grey))) <= max_diff:
                    out.append(replace(previous, age=previous.age + 1))
                    continue
            runs.append((len(out), _input(self._model, crop, CROP_RANGE), request, grey))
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
        ran = self._run(runs, out)
        if carry is not None and alternate is not None:
            i, _, request, _ = carry
            previous = request.previous
            assert previous is not None  # `able` carries only an eye that has a last run
            max_lid, max_iris = alternate
            # the eye that ran, against its own last run carried onto the same crop
            if any(moving(eye, carried(r.previous, r.roi), max_lid, max_iris)
                   for eye, (_, _, r, _) in zip(ran, runs, strict=True) if r.previous is not None):
                self._run([carry], out)
            else:
                out[i] = carried(previous, request.roi)
        return out  # type: ignore[return-value]  # every slot is filled by now

    def _run(self, runs: list[tuple[int, np.ndarray, EyeRequest, np.ndarray | None]],
             out: list[Eye | None]) -> list[Eye]:
        """The model on the runs' crops (at once, on its lanes), each result into its slot of `out`;
        returns them in the order of `runs`."""
        results = self._model.run_many([blob for _, blob, _, _ in runs]) if runs else []
        ran = []
        for (i, _, request, grey), (contour, iris) in zip(runs, results, strict=True):
            points, centre = self._to_image(contour, iris, request.roi, request.mirror)
            eye = Eye(points, centre, request.roi, 0, grey)
            out[i] = eye
            ran.append(eye)
        return ran

    @staticmethod
    def _to_image(contour: np.ndarray, iris: np.ndarray, roi: Roi, mirror: bool) -> tuple[np.ndarray, np.ndarray]:
        """The model's contour and iris points (crop pixels) in image pixels, both in one pass (each
        value as a pass of its own gives it: the operations are per point; one pass is ~20 µs less)."""
        p = np.concatenate([contour.reshape(N_CONTOUR, 3), iris.reshape(N_IRIS, 3)]).astype(np.float64) / IRIS_SIZE
        if mirror:
            p[:, 0] = 1.0 - p[:, 0]
        out = np.empty((N_CONTOUR + N_IRIS, 3))
        out[:, :2] = roi.to_image(p[:, :2])
        out[:, 2] = p[:, 2] * roi.size
        return frozen(out[:N_CONTOUR]), frozen(out[N_CONTOUR:])
