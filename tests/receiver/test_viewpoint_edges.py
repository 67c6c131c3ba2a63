"""The viewpoint's matrices at their edges: glFrustum on known numbers, the default clipping
range, the eye's closest allowed distance, the stereo eyes' exact positions and the webcam's
field of view (each one a mutant the viewpoint tests did not notice, bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gazelink.receiver.viewpoint import Screen, camera_view, frustum, off_axis_projection, project, stereo_eyes

W, H = 1280, 720


def ndc(proj: np.ndarray, view: np.ndarray, point: np.ndarray) -> np.ndarray:
    clip = proj @ view @ np.append(np.asarray(point, np.float64), 1.0)
    return clip[:3] / clip[3]


def turned(deg: float) -> np.ndarray:
    """A rotation about y (a display or camera turned to the side)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def test_frustum_is_gl_frustum_on_known_numbers():
    m = frustum(-1.0, 3.0, -2.0, 1.0, 0.5, 10.5)
    assert np.allclose(m, [
        [0.25, 0.0, 0.5, 0.0],
        [0.0, 1.0 / 3.0, -1.0 / 3.0, 0.0],
        [0.0, 0.0, -1.1, -1.05],
        [0.0, 0.0, -1.0, 0.0],
    ])


def test_frustum_maps_its_near_corners_and_far_plane_to_the_clip_cube():
    m = frustum(-1.0, 3.0, -2.0, 1.0, 0.5, 10.5)

    def to_ndc(p):
        c = m @ np.append(p, 1.0)
        return c[:3] / c[3]
    assert np.allclose(to_ndc([-1.0, -2.0, -0.5]), [-1.0, -1.0, -1.0])
    assert np.allclose(to_ndc([3.0, 1.0, -0.5]), [1.0, 1.0, -1.0])
    assert to_ndc([0.0, 0.0, -10.5])[2] == pytest.approx(1.0)


def screen(deg: float = 0.0) -> Screen:
    return Screen(0.6, 0.34, np.array([0.1, 1.2, -0.4]), turned(deg))


@pytest.mark.parametrize("deg", [0.0, 30.0])
def test_the_clipping_range_is_5_cm_to_30_m_in_front_of_the_eye(deg):
    s, eye = screen(deg), np.array([0.05, -0.02, 0.65])
    proj, view = off_axis_projection(s, eye)
    eye_room = s.centre + s.rotation @ eye
    ahead = s.rotation @ np.array([0.0, 0.0, -1.0])  # the view looks along the screen's -z
    assert ndc(proj, view, eye_room + 0.05 * ahead)[2] == pytest.approx(-1.0)
    assert ndc(proj, view, eye_room + 30.0 * ahead)[2] == pytest.approx(1.0)
    narrow = off_axis_projection(s, eye, near=0.1, far=2.0)
    assert ndc(*narrow, eye_room + 0.1 * ahead)[2] == pytest.approx(-1.0)
    assert ndc(*narrow, eye_room + 2.0 * ahead)[2] == pytest.approx(1.0)


@pytest.mark.parametrize("deg", [0.0, 30.0])
def test_the_view_puts_the_eye_at_the_origin_looking_down_minus_z(deg):
    s, eye = screen(deg), np.array([0.05, -0.02, 0.65])
    _, view = off_axis_projection(s, eye)
    eye_room = s.centre + s.rotation @ eye
    assert np.allclose((view @ np.append(eye_room, 1.0))[:3], 0.0)
    assert np.allclose((view @ np.append(s.centre, 1.0))[:3], -eye)  # the screen's centre, seen from the eye
    assert np.allclose(view[:3, :3], s.rotation.T)


@pytest.mark.parametrize("deg", [0.0, 30.0])
def test_the_screens_corners_fill_the_image_from_an_off_centre_eye(deg):
    s = screen(deg)
    proj, view = off_axis_projection(s, np.array([0.2, 0.1, 0.5]))
    corners = {(-1, 1): (0.0, 0.0), (1, 1): (W, 0.0), (-1, -1): (0.0, H), (1, -1): (W, H)}
    for (sx, sy), pixel in corners.items():
        room = s.centre + s.rotation @ np.array([sx * s.width / 2, sy * s.height / 2, 0.0])
        assert np.allclose(project(proj, view, room, W, H), pixel, atol=1e-6)


def test_an_eye_at_or_behind_one_millimetre_from_the_screen_is_refused():
    for z in (0.001, 0.0, -0.2):
        with pytest.raises(ValueError, match=rf"^eye at z={z:.3f} m is not in front of the screen$"):
            off_axis_projection(screen(), np.array([0.0, 0.0, z]))
    proj, _ = off_axis_projection(screen(), np.array([0.0, 0.0, 0.0011]))
    assert np.isfinite(proj).all()


def test_stereo_eyes_are_half_the_ipd_either_side_at_the_same_height_and_depth():
    left, right = stereo_eyes(np.array([0.1, -0.05, 0.7]), 0.064)
    assert np.allclose(left, [0.068, -0.05, 0.7]) and np.allclose(right, [0.132, -0.05, 0.7])


def test_project_maps_ndc_corners_to_pixel_corners_with_y_down():
    proj = np.eye(4)  # clip = the point itself, w = 1
    assert np.allclose(project(proj, np.eye(4), np.array([-1.0, 1.0, 0.0]), W, H), [0.0, 0.0])
    assert np.allclose(project(proj, np.eye(4), np.array([1.0, -1.0, 0.0]), W, H), [W, H])
    assert np.allclose(project(proj, np.eye(4), np.array([0.5, 0.5, 0.0]), W, H), [960.0, 180.0])


@pytest.mark.parametrize("deg", [0.0, 40.0])
def test_a_webcam_sees_its_axis_at_the_centre_and_its_field_of_view_at_the_edges(deg):
    rot = turned(deg)
    position = np.array([0.3, 1.1, -0.2])
    proj, view = camera_view(position, rot, 60.0, 640, 480)

    def seen(x, y, z):  # a point in the camera's own frame
        return project(proj, view, position + rot @ np.array([x, y, z]), 640, 480)
    assert np.allclose(seen(0.0, 0.0, -2.0), [320.0, 240.0])
    edge = 2.0 * math.tan(math.radians(30.0))  # half the horizontal field at 2 m
    assert np.allclose(seen(edge, 0.0, -2.0), [640.0, 240.0])
    assert np.allclose(seen(-edge, edge * 480 / 640, -2.0), [0.0, 0.0])
    assert ndc(proj, view, position + rot @ np.array([0.0, 0.0, -0.05]))[2] == pytest.approx(-1.0)
    assert ndc(proj, view, position + rot @ np.array([0.0, 0.0, -30.0]))[2] == pytest.approx(1.0)
    short = camera_view(position, rot, 60.0, 640, 480, near=0.2, far=5.0)
    assert ndc(*short, position + rot @ np.array([0.0, 0.0, -0.2]))[2] == pytest.approx(-1.0)
    assert ndc(*short, position + rot @ np.array([0.0, 0.0, -5.0]))[2] == pytest.approx(1.0)


def test_a_screen_is_frozen():
    s = screen()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.width = 1.0
