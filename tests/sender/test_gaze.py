"""Gaze-ray geometry: back-projection onto the eyeball, the eye-corner anchor, combining trusted
eyes, and where a ray meets the screen."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gazelink.protocol.layout import load_layout
from gazelink.sender.camera_config import CameraConfig, camera_pose_in_display
from gazelink.sender.gaze import (
    FAR_EYE_FADE_DEG,
    FAR_EYE_MIN_WEIGHT,
    camera_yaw_deg,
    eye_weights,
    EyeModel,
    EyeRays,
    Ray,
    angle_between_deg,
    combined_ray,
    eye_rays,
    pixel_rays,
    plausible_eye,
    ray_through,
    screen_hit,
    sphere_point,
)
from gazelink.sender.head_pose import CameraPose

CAMERA = CameraConfig()


def project(camera: CameraConfig, p: np.ndarray) -> np.ndarray:
    px, _ = cv2.projectPoints(np.asarray(p, np.float64).reshape(-1, 3), np.zeros(3), np.zeros(3), camera.matrix(),
                              camera.dist_coeffs())
    return px.reshape(-1, 2)


def facing_pose(yaw_deg: float = 0.0, t=(0.02, -0.03, 0.7)) -> CameraPose:
    """A head in front of the camera, turned by `yaw_deg` (head → camera rotation)."""
    y = np.radians(yaw_deg)
    turn = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    return CameraPose(np.diag([1.0, -1.0, -1.0]) @ turn, np.asarray(t, float), 0.0)


def test_pixel_rays_invert_projection_with_and_without_distortion():
    pts = np.array([[0.1, -0.05, 0.8], [-0.2, 0.1, 1.2], [0.0, 0.0, 0.5]])
    for cam in (CAMERA, CameraConfig(fx=600, fy=590, cx=330, cy=235, distortion=(0.08, -0.1, 0.001, 0.0005, 0.0))):
        rays = pixel_rays(cam, project(cam, pts))
        want = pts / np.linalg.norm(pts, axis=1, keepdims=True)
        assert np.allclose(rays, want, atol=1e-6)


def test_sphere_point_takes_the_near_side_and_survives_a_miss():
    c = np.array([0.0, 0.0, 1.0])
    p, hit = sphere_point(np.array([0.0, 0.0, 1.0]), c, 0.01)
    assert hit and np.allclose(p, (0, 0, 0.99))
    d = np.array([0.05, 0.0, 1.0]) / np.linalg.norm([0.05, 0.0, 1.0])  # misses by ~5 cm
    p, hit = sphere_point(d, c, 0.01)
    assert not hit and abs(np.linalg.norm(p - c) - 0.01) < 1e-12 and p[0] > 0


@pytest.mark.parametrize("anchor", [(0.0, 0.0), (0.5, 0.5), (1.0, 1.0), (0.5, 0.75), (1.0, 0.0)])
@pytest.mark.parametrize("yaw", [-30.0, 0.0, 25.0])
def test_eye_rays_recover_known_gaze_directions(anchor, yaw):
    """Irises drawn where an eye looking along a known direction puts them; the lid contours
    around where the anchor model says: each eye's ray comes back exactly."""
    model = EyeModel(anchor_weight=anchor[0], anchor_weight_vertical=anchor[1])
    pose = facing_pose(yaw)
    rng = np.random.default_rng(int(yaw) + 100)
    centres = pose.to_camera(model.centres_array())
    want, iris, apertures = [], [], []
    for i, c in enumerate(centres):
        d = -c / np.linalg.norm(c) + rng.normal(0, 0.15, 3)  # roughly at the camera
        d /= np.linalg.norm(d)
        want.append(d)
        iris.append(project(CAMERA, c + model.iris_depth * d)[0])
        off = np.asarray(model.aperture_offset) * (1.0 if i == 0 else -1.0, 1.0, 1.0)
        centroid = c - pose.rotation @ off  # where the lid aperture's centroid is
        # a ring of lid points around it, symmetric in the image, so their centroid projects there
        ring = project(CAMERA, centroid)[0] + np.array([[5, 0], [-5, 0], [0, 2], [0, -2]])
        apertures.append(ring)
    rays = eye_rays(pose, CAMERA, iris[0], iris[1], model, aperture_left_px=apertures[0],
                    aperture_right_px=apertures[1])
    assert rays.misses == 0
    for ray, d, c in zip((rays.left, rays.right), want, centres, strict=True):
        assert angle_between_deg(ray.direction, d) < 0.05
        assert np.linalg.norm(ray.origin - c) < 2e-4


def test_a_missing_iris_gives_no_ray_for_that_eye():
    pose = facing_pose()
    rays = eye_rays(pose, CAMERA, None, np.array([320.0, 240.0]),
                    EyeModel(anchor_weight=0.0, anchor_weight_vertical=0.0))
    assert rays.left is None and rays.right is not None


def test_only_trusted_eyes_are_combined():
    left = Ray(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    right = Ray(np.zeros(3), np.array([np.sin(0.2), 0.0, np.cos(0.2)]))
    rays = EyeRays(left, right)
    pose = facing_pose(0.0, (0.01, 0.02, 0.7))
    both = combined_ray(rays, pose, (True, True))
    assert both is not None and np.allclose(both.origin, pose.translation)
    assert abs(angle_between_deg(both.direction, left.direction) - np.degrees(0.1)) < 1e-6
    only_left = combined_ray(rays, pose, (True, False))
    assert only_left is not None and np.allclose(only_left.direction, left.direction)
    assert combined_ray(rays, pose, (False, False)) is None
    assert combined_ray(EyeRays(None, right), pose, (True, False)) is None


def test_screen_hit_and_the_camera_to_display_mapping():
    eye = np.array([0.02, 0.03, 0.65])
    target = np.array([0.1, -0.05, 0.0])
    hit = screen_hit(ray_through(eye, target))
    assert hit is not None and np.allclose(hit, target[:2])
    assert screen_hit(Ray(eye, np.array([0.0, 0.0, 1.0]))) is None  # looking away from the screen
    # a gaze from the eyes straight at the camera lands on the camera's own spot above the screen
    display = load_layout().site("a").display
    cam_pos, cam_rot = camera_pose_in_display(CAMERA, display)
    eye_cam = cam_rot.T @ (eye - cam_pos)
    ray_cam = Ray(eye_cam, -eye_cam / np.linalg.norm(eye_cam))
    landed = screen_hit(ray_cam.transformed(cam_pos, cam_rot))
    assert landed is not None and np.allclose(landed, cam_pos[:2], atol=1e-9)


def test_plausible_eye_rejects_an_iris_outside_its_lids():
    lids = np.array([[100, 50], [110, 54], [120, 55], [130, 54], [140, 50], [130, 45], [120, 44], [110, 45]], float)
    assert plausible_eye(lids, np.array([121.0, 50.0]))
    assert not plausible_eye(lids, np.array([121.0, 30.0]))   # on the brow
    assert not plausible_eye(lids[:, ::-1], np.array([50.0, 121.0]))  # taller than wide


@pytest.mark.parametrize("yaw", [-35.0, -20.0, 0.0, 20.0, 35.0])
def test_the_far_eye_fades_as_the_head_turns_from_the_camera(yaw):
    pose = facing_pose(yaw, (0.0, 0.0, 0.7))  # turned towards the person's left for yaw > 0
    assert camera_yaw_deg(pose) == pytest.approx(-yaw, abs=1e-6)  # ... so the camera is on their right
    w_left, w_right = eye_weights(pose)
    near, far = (w_right, w_left) if yaw > 0 else (w_left, w_right)
    assert near == 1.0
    expected = min(max(1.0 - (abs(yaw) - FAR_EYE_FADE_DEG[0]) / (FAR_EYE_FADE_DEG[1] - FAR_EYE_FADE_DEG[0]),
                       FAR_EYE_MIN_WEIGHT), 1.0)
    assert far == pytest.approx(expected)
    # the combined gaze leans to the near eye's
    left = Ray(np.zeros(3), np.array([0.0, 0.0, -1.0]))
    right = Ray(np.zeros(3), np.array([np.sin(0.2), 0.0, -np.cos(0.2)]))
    d = combined_ray(EyeRays(left, right), pose, (True, True)).direction
    to_left = angle_between_deg(d, left.direction)
    assert to_left == pytest.approx(np.degrees(0.2) * w_right / (w_left + w_right), abs=0.2)

