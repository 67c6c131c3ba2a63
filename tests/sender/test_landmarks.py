"""The face, eye and iris landmark stage on real photos with the shipped ONNX models.

Expected positions on skimage.data.astronaut() were read off the drawn overlay
(tests/sender/artifacts/astronaut_landmarks.png): the iris circles sit on the irises, the lid
contours on the lids. GAZELINK_REGEN_GOLDEN=1 redraws the overlay.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from skimage import data

from models import registry
from sender import inference
from sender.landmarks import (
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

ARTIFACT = Path(__file__).parent / "artifacts" / "astronaut_landmarks.png"
REGEN = os.environ.get("GAZELINK_REGEN_GOLDEN") == "1"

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
                                               ("openvino", "bf16")])
def test_astronaut_face_eyes_and_irises_where_they_are(backend, precision, astronaut):
    if backend not in inference.available_backends():
        pytest.skip(f"{backend} is not installed")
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


def test_overlay_artifact_matches_the_committed_picture(landmarker, astronaut):
    overlay = draw_overlay(astronaut, run(landmarker, [astronaut, astronaut])[1])
    if REGEN or not ARTIFACT.exists():
        ARTIFACT.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(ARTIFACT), overlay, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        assert REGEN, f"wrote a missing {ARTIFACT}; check it and commit it"
    committed = cv2.imread(str(ARTIFACT))
    assert committed.shape == overlay.shape
    differing = np.any(np.abs(committed.astype(int) - overlay) > 40, axis=2).mean()
    assert differing < 0.005, f"{differing:.2%} of the overlay's pixels moved"


def test_tracks_a_moving_face_without_the_detector(landmarker, astronaut):
    h, w = astronaut.shape[:2]
    shifts = [(0, 0), (4, 2), (9, 3), (14, 5), (18, 8)]
    frames = [cv2.warpAffine(astronaut, np.float64([[1, 0, dx], [0, 1, dy]]), (w, h),
                             borderMode=cv2.BORDER_REPLICATE) for dx, dy in shifts]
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
    assert inference.load_model(iris, "onnxruntime").precision == "f32"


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
    h, w = astronaut.shape[:2]
    shifts = [(0, 0), (0, 0), (0, 0), (0, 0), (30, 0)]
    frames = [cv2.warpAffine(astronaut, np.float64([[1, 0, dx], [0, 1, dy]]), (w, h),
                             borderMode=cv2.BORDER_REPLICATE) for dx, dy in shifts]
    ests = run(landmarker, frames)
    # the crop settles within two tracked frames (the detector's box is not the mesh's), then stays
    assert ests[3].face.roi == ests[2].face.roi == ests[3].face.next_roi
    assert ests[4].face.next_roi.center[0] > ests[3].face.roi.center[0] + 20
