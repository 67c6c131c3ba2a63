"""The receiver's realism check, closed loop: our default avatar, rendered headless as a webcam
60 cm in front of it would see it (frontal and with the head turned ±35°), is found as a face by
the MediaPipe-derived ONNX face detector, and both irises are found by the iris model at the
rendered pupils. The frames, with what was found drawn on them, are committed under
tests/artifacts/ and compared (`pytest --regen-goldens` rewrites them)."""

import math

import cv2
import numpy as np
import pytest

from gazelink.models.gltf import load_default_avatar
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.receiver import animation, scene
from gazelink.receiver.viewpoint import camera_view, project
from tests.support.goldens import check_image

W, H = 640, 480
LAYOUT = load_layout()
MODEL = load_default_avatar()
ARTIFACTS = __import__("pathlib").Path(__file__).parent / "artifacts"


@pytest.fixture(scope="module")
def tools():
    from gazelink.receiver.render import Renderer
    from gazelink.sender.landmarks import load_landmarker

    r = Renderer(W, H, scene.scene_meshes(LAYOUT, MODEL), samples=4, eye=MODEL.eye)
    yield r, load_landmarker()
    r.release()


def render(renderer, yaw_deg):
    """The avatar at seat b, head turned by yaw (to its left), eyes on the camera."""
    seat = LAYOUT.site("b").seat
    cam = np.asarray(seat.eyes) + seat.facing * 0.6
    right = np.cross(-seat.facing, [0.0, 1.0, 0.0])
    proj, view = camera_view(cam, np.column_stack([right, [0.0, 1.0, 0.0], seat.facing]), 60.0, W, H)
    y = math.radians(yaw_deg)
    turn = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    state = animation.initial_state(np.asarray(seat.eyes), turn @ seat.head_rotation)
    state = animation.on_gaze(state, GazeState(tuple(cam), 1.0, 1.0, 1.0, TrackingState.FIXATION, "", 0), 0)
    for t in range(0, 400_000_000, 20_000_000):
        state = animation.advance(state, t, cam)
    renderer.render(scene.room_items() + scene.avatar_items(state, MODEL, 400_000_000), proj, view, cam)
    rgb = renderer.read()
    pupils = [project(proj, view, c + d * MODEL.eye.radius, W, H)
              for c, d in zip(scene.eye_centres_room(state, MODEL),
                              animation.eye_directions(state, MODEL.eye_centres), strict=True)]
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), pupils  # pupils: avatar's left eye first


@pytest.mark.parametrize("yaw", [0, 35, -35])
def test_rendered_avatar_is_a_face_with_irises(tools, yaw, regen_goldens):
    renderer, landmarker = tools
    frame, pupils = render(renderer, yaw)
    est = landmarker.estimate(frame)
    assert est.face is not None, f"no face found at yaw {yaw}"
    assert est.detection is not None and est.detection.score > 0.5
    assert est.face.score > 0.9
    found = {"right": est.face.right_eye, "left": est.face.left_eye}
    assert all(e is not None for e in found.values())
    # the subject's left eye (our pupils[0]) is on the image's right
    for eye, truth in ((found["left"], pupils[0]), (found["right"], pupils[1])):
        assert np.linalg.norm(eye.iris_center - truth) < 3.0, (yaw, eye.iris_center, truth)
        assert 2.0 < eye.iris_radius < 12.0
    overlay = frame.copy()
    for p in est.face.landmarks[:, :2]:
        cv2.circle(overlay, tuple(int(v) for v in p), 1, (0, 255, 0), -1)
    for eye in found.values():
        cv2.circle(overlay, tuple(int(v) for v in eye.iris_center), int(eye.iris_radius), (0, 0, 255), 1)
    path = ARTIFACTS / f"realism_yaw{yaw:+d}.png"
    check_image(path, cv2.cvtColor(overlay, cv2.COLOR_BGR2RGB), regen_goldens)
