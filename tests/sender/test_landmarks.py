"""The face, eye and iris landmark stage on real photos with the shipped ONNX models.

Expected positions on skimage.data.astronaut() were read off the drawn overlay
(tests/sender/artifacts/astronaut_landmarks.png): the iris circles sit on the irises, the lid
contours on the lids. `pytest --regen-goldens` redraws the overlay.
"""

from __future__ import annotations

import math
from itertools import pairwise
from pathlib import Path

import cv2
import numpy as np
import pytest
from skimage import data

from gazelink.models import registry
from gazelink.sender import inference
from gazelink.sender.landmarks import (
    FaceDetector,
    FaceMesh,
    EyeRequest,
    IrisModel,
    check_motion,
    settled_roi,
    LandmarkConfig,
    Landmarker,
    LandmarkEstimate,
    Roi,
    Stage,
    load_landmarker,
    ssd_anchors,
    weighted_nms,
)
from tests.sender.closed_loop import CountingIris
from tests.support import system
from tests.support.goldens import check_image

ARTIFACT = Path(__file__).parent / "artifacts" / "astronaut_landmarks.png"

# astronaut(), image pixels (pixel centres at integers); the subject's right eye is image-left
RIGHT_IRIS, LEFT_IRIS = (203.3, 100.7), (246.2, 102.9)
RIGHT_CORNERS = ((195.0, 100.4), (212.7, 103.3))  # outer, inner
LEFT_CORNERS = ((255.0, 103.7), (236.8, 104.4))
NOSE_TIP = (222.7, 128.3)  # mesh landmark 1
FACE_BOX = (177.6, 80.4, 271.6, 174.5)


@pytest.fixture(scope="module")
def astronaut() -> np.ndarray:
    return np.ascontiguousarray(cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR))


@pytest.fixture(scope="module")
def landmarker() -> Landmarker:
    return load_landmarker("onnxruntime")


def run(lmk: Landmarker, frames: list[np.ndarray]) -> list[LandmarkEstimate]:
    out, prev = [], None
    for f in frames:
        prev = lmk.estimate(f, prev)
        out.append(prev)
    return out


def near(p, q, tol: float) -> bool:
    return float(np.hypot(*(np.asarray(p)[:2] - np.asarray(q)))) <= tol


@pytest.mark.parametrize("backend,precision", [("onnxruntime", "f32"), ("openvino", "f32"),
                                               ("openvino", "bf16"), ("openvino", "int8")])
def test_astronaut_face_eyes_and_irises_where_they_are(backend, precision, astronaut):
    if backend not in inference.available_backends():
        system.require(backend)
    lmk = load_landmarker(backend, precision=precision)
    first, second = run(lmk, [astronaut, astronaut])
    assert first.stage is Stage.DETECT and second.stage is Stage.TRACK
    det = first.detection
    assert det is not None and det.score > 0.85
    assert np.allclose(det.box, FACE_BOX, atol=3)
    assert near(det.keypoints[0], RIGHT_IRIS, 3) and near(det.keypoints[1], LEFT_IRIS, 6)
    for est in (first, second):
        face = est.face
        assert face is not None and face.score > 0.9
        assert face.landmarks.shape == (468, 3)
        assert near(face.landmarks[1], NOSE_TIP, 2.5)
        assert face.landmarks[1, 2] < face.landmarks[234, 2]  # nose tip nearer than a cheek
        assert near(face.landmarks[33], RIGHT_CORNERS[0], 2.5)
        assert near(face.landmarks[263], LEFT_CORNERS[0], 2.5)
    face = second.face
    for eye, iris, corners in ((face.right_eye, RIGHT_IRIS, RIGHT_CORNERS),
                               (face.left_eye, LEFT_IRIS, LEFT_CORNERS)):
        assert eye is not None and eye.contour.shape == (71, 3) and eye.iris.shape == (5, 3)
        assert near(eye.iris_center, iris, 1.0)
        assert 3.4 < eye.iris_radius < 4.7
        assert near(eye.contour[0], corners[0], 1.5) and near(eye.contour[8], corners[1], 1.5)
        upper, lower = eye.contour[12], eye.contour[4]  # mid upper and lower lid
        assert upper[1] < eye.iris_center[1] < lower[1]
        assert 4 < lower[1] - upper[1] < 10
    # the two irises of one person: nearly the same size
    assert abs(face.right_eye.iris_radius - face.left_eye.iris_radius) < 0.5


def draw_overlay(frame: np.ndarray, est: LandmarkEstimate) -> np.ndarray:
    """The photo with the mesh, face crop and detector box, above a zoom of the eyes with lid
    contours (yellow), other eye-contour points (blue) and irises (red circle, magenta points)."""
    face = est.face
    assert face is not None
    top = frame.copy()
    for p in face.landmarks:
        cv2.circle(top, (round(p[0]), round(p[1])), 1, (0, 220, 0), -1)
    corners = face.roi.to_image(np.array([[0, 0], [1, 0], [1, 1], [0, 1]]))
    cv2.polylines(top, [np.round(corners).astype(np.int32)], True, (255, 160, 0), 1)
    x0, y0, x1, y1 = 184, 88, 266, 116
    zoom = top.shape[1] / (x1 - x0)
    eyes = cv2.resize(frame[y0:y1, x0:x1], None, fx=zoom, fy=zoom,
                      interpolation=cv2.INTER_CUBIC)

    def z(p) -> tuple[int, int]:
        return round((p[0] - x0 + 0.5) * zoom), round((p[1] - y0 + 0.5) * zoom)

    for eye in (face.right_eye, face.left_eye):
        lids = eye.lid_contour[[0, 1, 2, 3, 4, 5, 6, 7, 8, 15, 14, 13, 12, 11, 10, 9]]
        cv2.polylines(eyes, [np.array([z(p) for p in lids], np.int32)], True, (0, 255, 255), 2)
        for p in eye.contour[16:]:
            cv2.circle(eyes, z(p), 3, (255, 128, 0), -1)
        cv2.circle(eyes, z(eye.iris_center), round(eye.iris_radius * zoom), (0, 0, 255), 2)
        for p in eye.iris:
            cv2.circle(eyes, z(p), 4, (255, 0, 255), -1)
    return np.vstack([top, eyes])


def test_overlay_artifact_matches_the_committed_picture(landmarker, astronaut, regen_goldens):
    overlay = draw_overlay(astronaut, run(landmarker, [astronaut, astronaut])[1])
    check_image(ARTIFACT, cv2.cvtColor(overlay, cv2.COLOR_BGR2RGB), regen_goldens)


def test_tracks_a_moving_face_without_the_detector(landmarker, astronaut):
    shifts = [(0, 0), (4, 2), (9, 3), (14, 5), (18, 8)]
    frames = [shifted(astronaut, dx, dy) for dx, dy in shifts]
    ests = run(landmarker, frames)
    assert [e.stage for e in ests] == [Stage.DETECT] + [Stage.TRACK] * 4
    for (dx, dy), est in zip(shifts, ests, strict=True):
        assert est.face is not None
        assert near(est.face.right_eye.iris_center, (RIGHT_IRIS[0] + dx, RIGHT_IRIS[1] + dy), 1.5)
        assert near(est.face.left_eye.iris_center, (LEFT_IRIS[0] + dx, LEFT_IRIS[1] + dy), 1.5)


def test_a_tilted_head_is_followed(landmarker, astronaut):
    """Roll the photo 25° about the face: the crops rotate with it and the irises land where
    the rotation puts them."""
    centre = (224.0, 120.0)
    m = cv2.getRotationMatrix2D(centre, 25, 1.0)  # counter-clockwise on screen
    rolled = cv2.warpAffine(astronaut, m, astronaut.shape[1::-1], borderMode=cv2.BORDER_REPLICATE)
    est = run(landmarker, [rolled, rolled])[1]
    assert est.face is not None and est.stage is Stage.TRACK
    assert abs(math.degrees(est.face.next_roi.angle) - (-25 + 3)) < 6  # the face's own roll ≈ 3°
    for eye, iris in ((est.face.right_eye, RIGHT_IRIS), (est.face.left_eye, LEFT_IRIS)):
        expected = m @ np.array([iris[0], iris[1], 1.0])
        assert near(eye.iris_center, expected, 1.5)


def test_a_mirrored_image_swaps_the_eyes(landmarker, astronaut):
    w = astronaut.shape[1]
    est = run(landmarker, [cv2.flip(astronaut, 1)] * 2)[1]
    assert est.face is not None
    # what was the left eye (image right) is now on the image's left, where the right eye is
    assert near(est.face.right_eye.iris_center, (w - 1 - LEFT_IRIS[0], LEFT_IRIS[1]), 1.5)
    assert near(est.face.left_eye.iris_center, (w - 1 - RIGHT_IRIS[0], RIGHT_IRIS[1]), 1.5)


def test_no_face_in_flat_noise_or_non_face_images(landmarker):
    rng = np.random.default_rng(7)
    frames = [np.full((480, 640, 3), 128, np.uint8),
              rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)]
    non_faces = data.lfw_subset()[100:]  # 100 grey 25×25 patches that are not faces
    frames += [cv2.cvtColor(cv2.resize((p * 255).astype(np.uint8), (200, 200)),
                            cv2.COLOR_GRAY2BGR) for p in non_faces]
    for frame in frames:
        est = landmarker.estimate(frame)
        assert est.face is None and not est.found and est.stage is Stage.DETECT


def test_small_real_faces_are_found(landmarker):
    faces = data.lfw_subset()[:100]
    found = sum(landmarker.estimate(cv2.cvtColor(cv2.resize((p * 255).astype(np.uint8),
                                                             (200, 200)),
                                                  cv2.COLOR_GRAY2BGR)).found for p in faces)
    assert found >= 90


def test_losing_the_face_falls_back_to_the_detector(landmarker, astronaut):
    blank = np.full_like(astronaut, 90)
    ests = run(landmarker, [astronaut, astronaut, blank, blank, astronaut, astronaut])
    assert [e.stage for e in ests] == [Stage.DETECT, Stage.TRACK, Stage.DETECT, Stage.DETECT,
                                       Stage.DETECT, Stage.TRACK]
    assert [e.found for e in ests] == [True, True, False, False, True, True]


def test_face_gone_from_the_tracked_region_is_redetected_elsewhere(landmarker, astronaut):
    """The face jumps by more than its crop: tracking fails on that frame and the detector
    finds it again in the same frame."""
    h, w = astronaut.shape[:2]
    canvas = np.full((h, w + 300, 3), 120, np.uint8)
    canvas[:, :w] = astronaut
    jumped = np.full_like(canvas, 120)
    jumped[:, 300:] = astronaut
    ests = run(landmarker, [canvas, jumped])
    assert ests[1].stage is Stage.DETECT and ests[1].face is not None
    assert near(ests[1].face.right_eye.iris_center, (RIGHT_IRIS[0] + 300, RIGHT_IRIS[1]), 1.5)


def test_iris_is_skipped_for_closed_eyes_only_when_asked(astronaut):
    open_ = LandmarkConfig(iris_skip_openness=0.1)  # these eyes are ~0.26 open
    closed = LandmarkConfig(iris_skip_openness=0.9)  # treat every eye as closed
    for config, has_iris in ((open_, True), (closed, False)):
        face = load_landmarker("onnxruntime", config).estimate(astronaut).face
        assert face is not None
        assert (face.right_eye is not None, face.left_eye is not None) == (has_iris, has_iris)
        assert all(0.2 < o < 0.35 for o in face.eye_openness())


def test_estimates_are_immutable(landmarker, astronaut):
    face = landmarker.estimate(astronaut).face
    with pytest.raises(ValueError):
        face.landmarks[0, 0] = 0.0
    with pytest.raises(AttributeError):
        face.score = 0.0  # type: ignore[misc]


@pytest.mark.parametrize("bad", [np.zeros((480, 640), np.uint8), np.zeros((480, 640, 3)),
                                 np.zeros((480, 640, 4), np.uint8), "frame"])
def test_a_bad_frame_is_a_clear_value_error(landmarker, bad):
    with pytest.raises(ValueError, match="H×W×3 uint8 BGR"):
        landmarker.estimate(bad)


def test_roi_crop_and_to_image_agree_on_coordinates():
    """A dot at a known pixel, cropped by a rotated, scaled region, maps back to that pixel."""
    img = np.zeros((200, 300, 3), np.float32)
    img[117, 163] = 1000.0
    roi = Roi((150.0, 110.0), 64.0, math.radians(30))
    crop = roi.crop(cv2.GaussianBlur(img, (0, 0), 1.5), 128)  # 2 crop pixels per image pixel
    g = crop[..., 0].astype(float)
    v, u = np.unravel_index(np.argmax(g), g.shape)
    window = g[v - 12:v + 13, u - 12:u + 13]
    vv, uu = np.mgrid[-12:13, -12:13]
    uc = u + (window * uu).sum() / window.sum()
    vc = v + (window * vv).sum() / window.sum()
    back = roi.to_image(np.array([[(uc + 0.5) / 128, (vc + 0.5) / 128]]))[0]
    assert near(back, (163, 117), 0.05)  # a half-pixel slip would be 0.5
    mirrored = roi.crop(img, 128, mirror=True)
    assert np.array_equal(mirrored, roi.crop(img, 128)[:, ::-1])


@pytest.mark.parametrize("mirror", [False, True])
def test_the_iris_models_points_map_into_the_image_through_their_crop(mirror):
    """Contour and iris points in crop pixels land where the crop's region puts them: a point at the
    crop's centre at the region's centre, one a crop pixel right of it one region step along its x
    axis (against it when mirrored), and z scaled like x."""
    from gazelink.sender.landmarks import IrisModel

    roi = Roi((150.0, 110.0), 32.0, math.radians(20))
    rng = np.random.default_rng(3)
    contour = rng.uniform(0, 64, (1, 213)).astype(np.float32)
    iris = rng.uniform(0, 64, (1, 15)).astype(np.float32)
    contour[0, :3] = (32.0, 32.0, 6.4)  # the crop's centre, z a tenth of its side
    iris[0, :3] = (33.0, 32.0, 0.0)     # one crop pixel to the right of it
    points, centre = IrisModel._to_image(contour, iris, roi, mirror)
    assert points.shape == (71, 3) and centre.shape == (5, 3)
    assert not points.flags.writeable and not centre.flags.writeable
    step = roi.size / 64
    ax, _ = roi.axes()
    assert np.allclose(points[0], (150.0, 110.0, 3.2), atol=1e-4)
    assert np.allclose(centre[0, :2], np.array([150.0, 110.0]) + (-1 if mirror else 1) * step * ax, atol=1e-4)
    # every other point by the same map, the contour and the iris alike
    for raw, got in ((contour.reshape(71, 3), points), (iris.reshape(5, 3), centre)):
        unit = raw[:, :2].astype(np.float64) / 64
        if mirror:
            unit[:, 0] = 1.0 - unit[:, 0]
        np.testing.assert_allclose(got[:, :2], roi.to_image(unit), atol=1e-4)
        np.testing.assert_allclose(got[:, 2], raw[:, 2] / 64 * roi.size, atol=1e-4)


def test_detector_anchors_and_weighted_suppression():
    a = ssd_anchors()
    assert a.shape == (896, 2)
    assert np.allclose(a[0], (1 / 32, 1 / 32)) and np.allclose(a[1], a[0])
    assert np.allclose(a[512], (1 / 16, 1 / 16)) and np.allclose(a[-1], (15 / 16, 15 / 16))
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [50, 50, 60, 60]], float)
    scores = np.array([0.9, 0.6, 0.8])
    merged = weighted_nms(boxes, scores, boxes.copy(), 0.3)
    assert [s for s, _ in merged] == [0.9, 0.8]
    assert np.allclose(merged[0][1], [0.4, 0, 10.4, 10])  # (0*.9 + 1*.6) / 1.5
    assert np.allclose(merged[1][1], boxes[2])


def test_backend_choice_is_checked():
    assert inference.resolve_backend("onnxruntime") == "onnxruntime"
    assert inference.resolve_backend("auto") in inference.available_backends()
    with pytest.raises(ValueError, match="unknown inference backend"):
        inference.resolve_backend("tensorrt")
    iris = registry.model_path(registry.IRIS_LANDMARKS)
    with pytest.raises(ValueError, match="optimization"):
        inference.load_model(iris, "onnxruntime", optimization="max")
    with pytest.raises(ValueError, match="bf16 needs openvino"):
        inference.load_model(iris, "onnxruntime", precision="bf16")
    with pytest.raises(ValueError, match="int8 needs openvino"):
        inference.load_model(iris, "onnxruntime", precision="int8")
    assert inference.load_model(iris, "onnxruntime").precision == "f32"


def test_int8_runs_the_quantized_iris_file_on_openvino_and_the_f32_files_elsewhere():
    if "openvino" not in inference.available_backends():
        system.require("openvino")
    ov = load_landmarker("openvino")  # int8, the default
    assert ov.iris.inference.precision == "int8"
    # the mesh and the detector ship no int8 file (theirs were no faster): f32
    assert ov.mesh.inference.precision == "f32" and ov.detector._model.precision == "f32"
    assert ov.describe() == "openvino f32, iris model int8 on 1 lane"
    assert load_landmarker("openvino", precision="f32").iris.inference.precision == "f32"
    # onnxruntime ran the int8 file slower than the f32 one: it gets the f32 files
    assert load_landmarker("onnxruntime", precision="int8").iris.inference.precision == "f32"
    assert registry.quantized(registry.IRIS_LANDMARKS) == "iris_landmark.int8.onnx"
    assert registry.quantized(registry.FACE_LANDMARKS) is None


def test_the_int8_iris_model_finds_the_irises_where_the_f32_one_does(astronaut):
    if "openvino" not in inference.available_backends():
        system.require("openvino")
    f32, int8 = (run(load_landmarker("openvino", precision=p), [astronaut, astronaut])[-1].face
                 for p in ("f32", "int8"))
    for a, b in ((f32.right_eye, int8.right_eye), (f32.left_eye, int8.left_eye)):
        # the same mesh (f32 both) gives the same eye crops: only the iris model differs
        np.testing.assert_array_equal(a.roi.center, b.roi.center)
        assert near(a.iris_center, b.iris_center, 0.3)
        assert float(np.abs(a.contour[:16, :2] - b.contour[:16, :2]).max()) < 1.0
        assert not np.array_equal(a.iris, b.iris)  # a different network did run


def test_a_model_says_the_precision_it_computes_in():
    if "openvino" not in inference.available_backends():
        system.require("openvino")
    iris = registry.model_path(registry.IRIS_LANDMARKS)
    native = inference.native_bf16()
    assert inference.load_model(iris, "openvino", precision="f32").precision == "f32"
    # without AVX-512 BF16 or AMX, OpenVINO compiles an asked-for bf16 as f32
    assert inference.load_model(iris, "openvino", precision="bf16").precision == ("bf16" if native else "f32")
    assert inference.load_model(iris, "openvino", precision="auto").precision == ("bf16" if native else "f32")
    # "int8" says int8 only for a file with quantized layers
    assert inference.load_model(iris, "openvino", precision="int8").precision == "f32"
    int8 = registry.model_path(registry.quantized(registry.IRIS_LANDMARKS) or "")
    assert inference.load_model(int8, "openvino", precision="int8").precision == "int8"


@pytest.mark.parametrize("backend", inference.BACKENDS)
@pytest.mark.parametrize("lanes", [1, 2])
def test_run_many_gives_each_input_its_own_outputs_in_order(backend, lanes):
    if backend not in inference.available_backends():
        system.require(backend)
    path = registry.model_path(registry.IRIS_LANDMARKS)
    xs = [np.random.default_rng(k).uniform(0, 1, (1, 3, 64, 64)).astype(np.float32) for k in range(3)]
    model = inference.load_model(path, backend, lanes=lanes)
    try:
        assert model.lanes == lanes
        # three inputs on two lanes: two at once, then the third; twice, so reused requests are fresh
        for _ in range(2):
            got = model.run_many(xs)
            assert len(got) == 3
            for x, outputs in zip(xs, got, strict=True):
                ref = model(x)
                for r, g in zip(ref, outputs, strict=True):
                    assert np.abs(r - g).max() < 1e-4
            assert np.abs(got[0][0] - got[1][0]).max() > 1e-3  # different inputs, different outputs
        assert model.run_many([]) == []
    finally:
        model.close()
    with pytest.raises(ValueError, match="lanes"):
        inference.load_model(path, backend, lanes=0)


@pytest.mark.parametrize("level", inference.ORT_LEVELS)
def test_every_optimisation_level_gives_the_same_outputs(level):
    path = registry.model_path(registry.IRIS_LANDMARKS)
    x = np.random.default_rng(3).uniform(0, 1, (1, 3, 64, 64)).astype(np.float32)
    ref = inference.load_model(path, "onnxruntime", optimization="disable")(x)
    got = inference.load_model(path, "onnxruntime", optimization=level)(x)
    assert [g.shape for g in got] == [(1, 213), (1, 15)]
    for r, g in zip(ref, got, strict=True):
        assert np.abs(r - g).max() < 1e-3



def test_the_face_crop_stays_put_for_small_moves_and_follows_larger_ones():
    old = Roi((100.0, 120.0), 200.0, 0.1)
    assert settled_roi(old, Roi((102.0, 121.0), 203.0, 0.11), 0.03) is old  # 2.2 px, 3 px, 0.01 rad
    assert settled_roi(old, Roi((107.0, 120.0), 200.0, 0.1), 0.03).center == (107.0, 120.0)  # 7 px > 6
    assert settled_roi(old, Roi((100.0, 120.0), 207.0, 0.1), 0.03).size == 207.0
    assert settled_roi(old, Roi((100.0, 120.0), 200.0, 0.14), 0.03).angle == 0.14
    assert settled_roi(old, Roi((101.0, 120.0), 200.0, 0.1), 0.0).center == (101.0, 120.0)


def test_a_still_face_keeps_its_crop_and_a_moving_one_is_followed(landmarker, astronaut):
    shifts = [(0, 0), (0, 0), (0, 0), (0, 0), (30, 0)]
    frames = [shifted(astronaut, dx, dy) for dx, dy in shifts]
    ests = run(landmarker, frames)
    # the crop settles within two tracked frames (the detector's box is not the mesh's), then stays
    assert ests[3].face.roi == ests[2].face.roi == ests[3].face.next_roi
    assert ests[4].face.next_roi.center[0] > ests[3].face.roi.center[0] + 20


# --- mesh reuse: the face mesh is skipped while the face region's pixels have not moved ------


class CountingMesh(FaceMesh):
    """The real face mesh, counting its runs."""

    def __init__(self, model) -> None:
        super().__init__(model)
        self.runs = 0

    def landmarks(self, frame, roi):
        self.runs += 1
        return super().landmarks(frame, roi)


@pytest.fixture(scope="module")
def models_ort():
    def load(name):
        return inference.load_model(registry.model_path(name), "onnxruntime")

    return (load(registry.FACE_DETECTOR), load(registry.FACE_LANDMARKS),
            load(registry.IRIS_LANDMARKS))


def counting(models_ort, **config) -> tuple[Landmarker, CountingMesh]:
    det, mesh, iris = models_ort
    cfg = LandmarkConfig(**{"mesh_reuse": True, **config})
    counted = CountingMesh(mesh)
    return Landmarker(FaceDetector(det, cfg), counted, IrisModel(iris), cfg), counted


def noisy(frame: np.ndarray, seed: int, sigma: float = 2.0) -> np.ndarray:
    """The frame as a webcam would send it again: the same scene, new sensor noise."""
    n = np.random.default_rng(seed).normal(0, sigma, frame.shape)
    return np.clip(frame + n, 0, 255).astype(np.uint8)


def shifted(frame: np.ndarray, dx: float, dy: float) -> np.ndarray:
    h, w = frame.shape[:2]
    return cv2.warpAffine(frame, np.float64([[1, 0, dx], [0, 1, dy]]), (w, h),
                          flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def settled(lmk: Landmarker, frame: np.ndarray) -> LandmarkEstimate:
    """Track a still face until a mesh run leaves a reference to reuse."""
    est = None
    for k in range(6):
        est = lmk.estimate(noisy(frame, 100 + k), est)
        if est.face is not None and est.face.reference is not None:
            return est
    raise AssertionError("the crop never settled")


def test_a_still_face_reuses_the_last_mesh_run(models_ort, astronaut):
    lmk, mesh = counting(models_ort)
    est = settled(lmk, astronaut)
    ref = est.face
    runs = mesh.runs
    ests = []
    for k in range(6):
        est = lmk.estimate(noisy(astronaut, k), est)
        ests.append(est)
    assert mesh.runs == runs  # no mesh run on any of them
    for e in ests:
        face = e.face
        assert e.stage is Stage.TRACK and face.mesh_reused and face.score == ref.score
        assert np.abs(face.landmarks[:, :2] - ref.landmarks[:, :2]).max() < 0.1
        assert np.array_equal(face.landmarks[:, 2], ref.landmarks[:, 2])
        assert face.roi == ref.roi and face.next_roi == ref.next_roi
        # the iris model still ran on this frame
        assert face.right_eye is not None and face.left_eye is not None
        assert near(face.right_eye.iris_center, RIGHT_IRIS, 1.0)
        assert near(face.left_eye.iris_center, LEFT_IRIS, 1.0)
    assert [e.face.reference.age for e in ests] == [1, 2, 3, 4, 5, 6]


def test_a_sub_pixel_move_shifts_the_reused_landmarks(models_ort, astronaut):
    lmk, mesh = counting(models_ort)
    est = settled(lmk, astronaut)
    ref = est.face
    runs = mesh.runs
    moved = lmk.estimate(noisy(shifted(astronaut, 0.8, -0.6), 9), est)
    assert mesh.runs == runs and moved.face.mesh_reused
    d = moved.face.landmarks[:, :2] - ref.landmarks[:, :2]
    assert np.abs(d - (0.8, -0.6)).max() < 0.1
    assert near(moved.face.right_eye.iris_center, (RIGHT_IRIS[0] + 0.8, RIGHT_IRIS[1] - 0.6), 1.0)


@pytest.mark.parametrize("dx,dy", [(3, 0), (0, -3), (2.5, 2.5), (8, 3), (20, -5)])
def test_a_moved_face_runs_the_mesh(models_ort, astronaut, dx, dy):
    lmk, mesh = counting(models_ort)
    est = settled(lmk, astronaut)
    ref = est.face
    runs = mesh.runs
    moved = lmk.estimate(noisy(shifted(astronaut, dx, dy), 11), est)
    assert mesh.runs == runs + 1 and moved.stage is Stage.TRACK and not moved.face.mesh_reused
    assert moved.face.motion is not None and not moved.face.motion.still(lmk.config)
    mean_move = (moved.face.landmarks[:, :2] - ref.landmarks[:, :2]).mean(0)
    assert near(mean_move, (dx, dy), 0.7)
    assert near(moved.face.right_eye.iris_center, (RIGHT_IRIS[0] + dx, RIGHT_IRIS[1] + dy), 1.5)


def paint_eyes(frame: np.ndarray, fill) -> np.ndarray:
    out = frame.copy()
    for (x0, y0), (x1, y1) in (RIGHT_CORNERS, LEFT_CORNERS):
        fill(out, (round((x0 + x1) / 2), round((y0 + y1) / 2)))
    return out


def test_a_blink_or_an_eye_movement_alone_is_not_motion(models_ort, astronaut):
    skin = tuple(int(c) for c in astronaut[125, 205])  # the cheek below the right eye

    def shut(img, c):  # the lids closed: skin over the whole eye
        cv2.ellipse(img, c, (11, 6), 0, 0, 360, skin, -1)
        cv2.line(img, (c[0] - 10, c[1] + 1), (c[0] + 10, c[1] + 1), (40, 40, 60), 1)

    def look_aside(img, c):  # the iris and lids' shading moved 3 px within the eye
        x, y = c
        patch = astronaut[y - 6:y + 7, x - 12:x + 13]
        img[y - 6:y + 7, x - 12:x + 13] = np.roll(patch, 3, axis=1)

    lmk, mesh = counting(models_ort)
    est = settled(lmk, astronaut)
    runs = mesh.runs
    for k, fill in enumerate((shut, look_aside, shut)):
        frame = noisy(paint_eyes(astronaut, fill), 20 + k)
        assert np.abs(frame.astype(int) - astronaut).max() > 60  # the eyes did change
        est = lmk.estimate(frame, est)
        assert est.face.mesh_reused, est.face.motion
    assert mesh.runs == runs


def test_a_changed_expression_runs_the_mesh(models_ort, astronaut):
    lmk, mesh = counting(models_ort)
    est = settled(lmk, astronaut)
    open_mouth = astronaut.copy()
    cv2.ellipse(open_mouth, (222, 150), (12, 5), 0, 0, 360, (60, 40, 40), -1)
    after = lmk.estimate(noisy(open_mouth, 5), est)
    assert not after.face.mesh_reused


def test_the_mesh_runs_at_least_every_n_frames(models_ort, astronaut):
    lmk, mesh = counting(models_ort, mesh_refresh_frames=4)
    est = settled(lmk, astronaut)
    reused = []
    for k in range(12):
        est = lmk.estimate(noisy(astronaut, 40 + k), est)
        reused.append(est.face.mesh_reused)
    assert reused == [True, True, True, False] * 3


def test_a_refresh_between_frames_takes_the_periodic_mesh_run_off_the_next_frame(models_ort, astronaut):
    lmk, mesh = counting(models_ort, mesh_refresh_frames=4)
    est = settled(lmk, astronaut)
    inline, ahead = [], 0
    for k in range(12):
        frame = noisy(astronaut, 40 + k)
        runs = mesh.runs
        est = lmk.estimate(frame, est)
        inline.append(mesh.runs - runs)
        assert est.face.mesh_reused  # never the periodic run on the way to a sample
        if lmk.refresh_due(est):
            eyes = (est.face.right_eye, est.face.left_eye)
            runs = mesh.runs
            est = lmk.refresh(frame, est)
            ahead += mesh.runs - runs
            assert est.face.reference.age == 0 and not est.face.mesh_reused
            assert (est.face.right_eye, est.face.left_eye) == eyes  # the eyes stay this frame's
            # the landmarks are the mesh's on that frame (what the next frame reuses)
            assert np.allclose(est.face.landmarks, lmk.mesh.landmarks(frame, est.face.roi)[0], atol=1e-3)
    assert inline == [0] * 12
    # ahead, a run is due once the reused landmarks are 3 runs old: every 3rd frame (inline:
    # every 4th, the run's own frame being age 0), so no frame publishes older landmarks
    assert ahead == 4


def test_no_refresh_is_due_without_a_reference_or_before_its_time(models_ort, astronaut):
    lmk, _ = counting(models_ort, mesh_refresh_frames=4)
    est = settled(lmk, astronaut)
    assert not lmk.refresh_due(est)  # a fresh run
    assert not lmk.refresh_due(LandmarkEstimate(None, Stage.DETECT))
    assert lmk.refresh(astronaut, LandmarkEstimate(None, Stage.DETECT)).face is None
    off, _ = counting(models_ort, mesh_reuse=False)
    assert not off.refresh_due(off.estimate(astronaut, off.estimate(astronaut)))


def test_a_black_frame_after_a_still_face_goes_through_detection(models_ort, astronaut):
    lmk, mesh = counting(models_ort)
    est = settled(lmk, astronaut)
    black = lmk.estimate(np.zeros_like(astronaut), est)
    assert black.stage is Stage.DETECT and black.face is None
    back = lmk.estimate(noisy(astronaut, 3), black)
    assert back.stage is Stage.DETECT and back.face is not None and not back.face.mesh_reused
    with pytest.raises(ValueError, match="H×W×3 uint8 BGR"):
        lmk.estimate(np.zeros((480, 640), np.uint8), est)


def test_mesh_reuse_can_be_switched_off(models_ort, astronaut):
    assert LandmarkConfig().mesh_reuse  # on unless switched off
    lmk, mesh = counting(models_ort, mesh_reuse=False)
    est = None
    for k in range(5):
        est = lmk.estimate(noisy(astronaut, k), est)
        assert not est.face.mesh_reused and est.face.reference is None
    assert mesh.runs == 5


def test_the_motion_check_measures_the_shift_and_rejects_other_changes(models_ort, astronaut):
    lmk, _ = counting(models_ort)
    ref = settled(lmk, astronaut).face.reference
    for dx, dy in ((0.0, 0.0), (0.4, 0.0), (-0.7, 1.1), (3.0, -2.0)):
        m = check_motion(noisy(shifted(astronaut, dx, dy), 1), ref)
        assert near(m.shift, (dx, dy), 0.1) and m.response > 0.5 and m.residual < 2.5
    rolled = cv2.warpAffine(astronaut, cv2.getRotationMatrix2D((224.0, 120.0), 2, 1.0),
                            astronaut.shape[1::-1], borderMode=cv2.BORDER_REPLICATE)
    assert check_motion(rolled, ref).residual > 8
    assert check_motion((astronaut * 0.8).astype(np.uint8), ref).residual > 8  # exposure


@pytest.mark.parametrize("bad", [{"mesh_refresh_frames": 0}, {"reuse_max_shift": 0.0},
                                 {"reuse_min_response": 1.5}, {"reuse_max_residual": 0.0},
                                 {"reuse_crop": 8}])
def test_mesh_reuse_settings_are_checked(bad):
    with pytest.raises(ValueError):
        LandmarkConfig(**bad)


def iris_counting(models_ort, **config) -> tuple[Landmarker, CountingIris]:
    det, mesh, iris = models_ort
    cfg = LandmarkConfig(**config)
    counted = CountingIris(iris)
    return Landmarker(FaceDetector(det, cfg), FaceMesh(mesh), counted, cfg), counted


def test_an_unchanged_eye_reuses_its_last_iris_run_until_the_refresh(models_ort, astronaut):
    lmk, iris = iris_counting(models_ort, iris_refresh_frames=4)
    est = settled(lmk, astronaut)
    ages = []
    for k in range(8):
        est = lmk.estimate(noisy(astronaut, 200 + k), est)
        ages.append((est.face.right_eye.age, est.face.left_eye.age))
    # once the crops hold still, each eye runs every 4th frame and is reused in between
    assert ages[-4:] in ([(1, 1), (2, 2), (3, 3), (0, 0)], [(2, 2), (3, 3), (0, 0), (1, 1)],
                         [(3, 3), (0, 0), (1, 1), (2, 2)], [(0, 0), (1, 1), (2, 2), (3, 3)])
    reused = [e for e in (est.face.right_eye, est.face.left_eye) if e.reused]
    for eye in reused:
        assert eye.crop_grey is not None and eye.age > 0
    assert near(est.face.right_eye.iris_center, RIGHT_IRIS, 1.5)


def test_an_eye_that_changes_runs_the_iris_model_again_the_other_is_reused(models_ort, astronaut):
    lmk, iris = iris_counting(models_ort, iris_refresh_frames=10)
    est = settled(lmk, astronaut)
    est = lmk.estimate(noisy(astronaut, 300), est)  # an iris run on the settled crop
    est = lmk.estimate(noisy(astronaut, 301), est)
    assert est.face.right_eye.reused and est.face.left_eye.reused
    closing = noisy(astronaut, 302)
    # the subject's right eye (the image's left) begins to close: a lid-coloured band over its top
    x0, x1 = int(RIGHT_CORNERS[0][0]) - 2, int(RIGHT_CORNERS[1][0]) + 2
    closing[int(RIGHT_IRIS[1]) - 6:int(RIGHT_IRIS[1]) - 2, x0:x1] = closing[int(RIGHT_IRIS[1]) - 14, x0]
    est = lmk.estimate(closing, est)
    assert not est.face.right_eye.reused and est.face.left_eye.reused
    # so does the iris moving by a third of a pixel
    moved = noisy(astronaut, 303)
    patch = (slice(int(RIGHT_IRIS[1]) - 8, int(RIGHT_IRIS[1]) + 8), slice(int(LEFT_IRIS[0]) - 8, int(LEFT_IRIS[0]) + 8))
    moved[patch] = shifted(astronaut, 0.35, 0.0)[patch]
    est = lmk.estimate(moved, est)
    assert not est.face.left_eye.reused


def test_iris_reuse_can_be_switched_off(models_ort, astronaut):
    assert LandmarkConfig().iris_reuse
    lmk, iris = iris_counting(models_ort, iris_reuse=False)
    est = settled(lmk, astronaut)
    runs = iris.runs
    for k in range(4):
        est = lmk.estimate(noisy(astronaut, 400 + k), est)
        assert not est.face.right_eye.reused and not est.face.left_eye.reused
    assert iris.runs == runs + 8
    with pytest.raises(ValueError):
        LandmarkConfig(iris_refresh_frames=0)
    with pytest.raises(ValueError):
        LandmarkConfig(iris_reuse_max_diff=0.0)


def test_parallel_threads_never_exceed_the_cpus_this_process_may_use(monkeypatch):
    monkeypatch.setattr(inference.os, "sched_getaffinity", lambda pid: {0})
    assert inference.parallel_threads() == 1
    monkeypatch.setattr(inference.os, "sched_getaffinity", lambda pid: set(range(16)))
    assert inference.parallel_threads() == 2 and inference.parallel_threads(limit=4) == 4


@pytest.mark.parametrize("backend", inference.BACKENDS)
def test_a_two_thread_iris_model_finds_the_same_eyes(backend, astronaut):
    if backend not in inference.available_backends():
        system.require(backend)
    one = run(load_landmarker(backend), [astronaut, astronaut])[-1].face
    two = run(load_landmarker(backend, iris_threads=2), [astronaut, astronaut])[-1].face
    assert one is not None and two is not None
    assert two.right_eye is not None and one.right_eye is not None
    for a, b in ((one.right_eye, two.right_eye), (one.left_eye, two.left_eye)):
        assert np.abs(a.contour - b.contour).max() < 0.05 and np.abs(a.iris - b.iris).max() < 0.05


# --- iris_alternate: on a moving head, one eye's iris run carried over a frame in turn ----------


def test_on_a_moving_face_the_eyes_take_turns_and_a_carried_eye_stays_near_a_run(models_ort, astronaut):
    lmk, iris = iris_counting(models_ort, iris_alternate=True)
    ref, _ = iris_counting(models_ort)
    frames = [shifted(astronaut, 1.5 * k, 0.5 * k) for k in range(10)]  # a steady drift: every crop moves
    est = run(lmk, frames[:2])[-1]
    ref_est = run(ref, frames[:2])[-1]
    runs = iris.runs
    carried = []
    for f in frames[2:]:
        est, ref_est = lmk.estimate(f, est), ref.estimate(f, ref_est)
        eyes = (est.face.right_eye, est.face.left_eye)
        carried.append(tuple(e.carried for e in eyes))
        for e, r in zip(eyes, (ref_est.face.right_eye, ref_est.face.left_eye), strict=True):
            if e.carried:  # the last frame's run moved with the crop: within a pixel of this frame's
                # own run (the model's output does not move exactly with its crop: why it is off by default)
                assert e.age == 1 and e.crop_grey is None
                assert np.linalg.norm(e.iris_center - r.iris_center) < 1.0
                assert np.abs(e.lid_contour[:, :2] - r.lid_contour[:, :2]).max() < 1.5
    assert all(not (a and b) for a, b in carried)  # never both eyes at once
    for before, after in pairwise(carried):
        assert not (before[0] and after[0]) and not (before[1] and after[1])  # never one eye twice running
    assert sum(a or b for a, b in carried) >= 5  # most frames carry one (none moves its lids or iris)
    assert iris.runs - runs == 2 * len(carried) - sum(a or b for a, b in carried)


def test_moving_lids_or_iris_in_the_eye_that_ran_make_the_other_run_too():
    from gazelink.sender.landmarks import Eye
    from gazelink.sender.landmarks.iris_reuse import carried as _carried, moving as _moving

    roi = Roi((100.0, 80.0), 40.0, 0.0)
    moved = Roi((103.0, 81.0), 44.0, 0.0)  # the crop followed the face: 3 px right, 1 down, 10 % larger
    contour = np.zeros((71, 3))
    contour[:16, 0] = np.linspace(85, 115, 16)
    contour[:16, 1] = 80 + 4 * np.sin(np.linspace(0, 2 * np.pi, 16))
    contour[:, 2] = 2.0
    iris = np.array([[100.0, 80.0, 1.0], [104, 80, 1], [96, 80, 1], [100, 84, 1], [100, 76, 1]])
    eye = Eye(contour, iris, roi)
    c = _carried(eye, moved)
    assert c.carried and c.age == 1 and c.roi == moved
    assert np.allclose(c.iris_center, (103.0 + 0.0 * 1.1, 81.0))  # the crop's centre stays the iris centre
    assert np.allclose(c.contour[:, 2], 2.2)  # depth scales with the crop
    assert not _moving(eye, eye, 0.02, 0.02)
    lids = contour.copy()
    lids[:16, 1] = 80 + 3 * np.sin(np.linspace(0, 2 * np.pi, 16))  # the gap shrinks by 2 px of 40
    assert _moving(Eye(lids, iris, roi), eye, 0.02, 0.02)
    look = iris.copy()
    look[:, 0] += 1.0  # the iris moved 1 px of 40
    assert _moving(Eye(contour, look, roi), eye, 0.02, 0.02)
    with pytest.raises(ValueError):
        LandmarkConfig(alternate_max_lid=0.0)


def test_two_lanes_never_carry_an_eye():
    from gazelink.sender.landmarks import load_landmarker

    lmk = load_landmarker("onnxruntime", LandmarkConfig(iris_alternate=True), iris_threads=2)
    frame = np.asarray(data.astronaut()[:, :, ::-1])
    est = None
    for k in range(5):
        est = lmk.estimate(shifted(frame, 1.5 * k, 0.0), est)
        assert not est.face.right_eye.carried and not est.face.left_eye.carried
    lmk.iris._model.close()


def test_the_landmarker_describes_its_inference_set_up_in_a_line(models_ort):
    lmk, _ = iris_counting(models_ort)
    assert lmk.describe() == "onnxruntime f32, iris model f32 on 1 lane"


@pytest.mark.parametrize("lanes, pairs", [(1, True), (1, False), (2, True)])
def test_the_iris_warm_up_runs_the_network_a_frames_two_eyes_run(lanes, pairs, monkeypatch):
    system.require("openvino")
    model = inference.load_model(registry.model_path(registry.IRIS_LANDMARKS), "openvino", lanes=lanes, pairs=pairs)
    assert model.pairs == (pairs and lanes == 1)  # two lanes keep their two requests
    batches: list[int] = []
    real = model._run_pair  # type: ignore[attr-defined]

    def counted(a, b):
        batches.append(2)
        return real(a, b)

    monkeypatch.setattr(model, "_run_pair", counted)
    iris = IrisModel(model)
    iris.warm_up()
    # the batch-2 network where the frame's eyes run as one batch (it, not the batch-1 one), else a run a lane
    assert batches == ([2] if model.pairs else [])
    assert iris.warm_up_inputs == (2 if model.pairs else lanes)
    frame = data.astronaut()[:, :, ::-1].copy()
    eyes = [EyeRequest(Roi((190.0, 110.0), 40.0), True), EyeRequest(Roi((250.0, 110.0), 40.0), False)]
    iris.eyes(frame, eyes)
    assert batches == ([2, 2] if model.pairs else [])  # and a frame's two eyes run that same network
