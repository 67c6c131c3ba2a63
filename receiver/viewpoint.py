"""The viewer's viewpoint: the physical screen as a window into the room.

Off-axis (asymmetric) frustum from the viewer's eye position in the display frame (origin at
the screen centre, x right, y up, +z towards the viewer), as in Kooima's generalized
perspective projection. Stereo is two such frusta, one per eye. Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Screen:
    """A display's size (metres) and its pose in the room (centre, rotation columns x, y, z)."""

    width: float
    height: float
    centre: np.ndarray
    rotation: np.ndarray


def frustum(left: float, right: float, bottom: float, top: float, near: float, far: float) -> np.ndarray:
    """OpenGL's glFrustum matrix (clip z in -1..1)."""
    return np.array([
        [2 * near / (right - left), 0, (right + left) / (right - left), 0],
        [0, 2 * near / (top - bottom), (top + bottom) / (top - bottom), 0],
        [0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)],
        [0, 0, -1, 0],
    ])


def off_axis_projection(screen: Screen, eye_display: np.ndarray, near: float = 0.05,
                        far: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """(projection, view) for an eye at `eye_display` (display frame) looking through the screen.

    The view looks along the screen's -z, so the image plane is parallel to the screen and
    every point on the screen's surface lands on the same pixel from any eye position.
    """
    e = np.asarray(eye_display, np.float64)
    if e[2] <= 1e-3:
        raise ValueError(f"eye at z={e[2]:.3f} m is not in front of the screen")
    scale = near / e[2]
    w2, h2 = screen.width / 2, screen.height / 2
    proj = frustum((-w2 - e[0]) * scale, (w2 - e[0]) * scale, (-h2 - e[1]) * scale,
                   (h2 - e[1]) * scale, near, far)
    room_to_display = np.eye(4)
    room_to_display[:3, :3] = screen.rotation.T
    room_to_display[:3, 3] = -screen.rotation.T @ screen.centre
    display_to_eye = np.eye(4)
    display_to_eye[:3, 3] = -e
    return proj, display_to_eye @ room_to_display


def stereo_eyes(eye_display: np.ndarray, ipd: float) -> tuple[np.ndarray, np.ndarray]:
    """Left and right eye positions, the IPD apart along the display's x (head level)."""
    offset = np.array([ipd / 2, 0.0, 0.0])
    e = np.asarray(eye_display, np.float64)
    return e - offset, e + offset


def project(proj: np.ndarray, view: np.ndarray, point_room: np.ndarray, width: int, height: int) -> np.ndarray:
    """Pixel coordinates (x right, y down) of a room point."""
    clip = proj @ view @ np.append(point_room, 1.0)
    ndc = clip[:3] / clip[3]
    return np.array([(ndc[0] + 1) / 2 * width, (1 - ndc[1]) / 2 * height])


def camera_view(position: np.ndarray, rotation: np.ndarray, hfov_deg: float, width: int,
                height: int, near: float = 0.05, far: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """(projection, view) of a pinhole camera (a webcam) at `position` whose rotation columns are
    its x right, y up and z backwards (it looks along −z), with a horizontal field of view."""
    half_w = near * np.tan(np.radians(hfov_deg) / 2)
    half_h = half_w * height / width
    proj = frustum(-half_w, half_w, -half_h, half_h, near, far)
    view = np.eye(4)
    view[:3, :3] = np.asarray(rotation).T
    view[:3, 3] = -np.asarray(rotation).T @ np.asarray(position)
    return proj, view
