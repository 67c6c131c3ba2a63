"""Mono and stereo views: one off-axis frustum per eye, arranged for the output mode. Pure numpy.

Modes: mono; sbs (side by side, each eye squeezed into half the width — 'half SBS');
tb (top-bottom); anaglyph (red = left eye, green+blue = right eye); frame-sequential
(alternate eyes on successive frames, for shutter glasses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gazelink.receiver.viewpoint import Screen, off_axis_projection, stereo_eyes

MODES = ("mono", "sbs", "tb", "anaglyph", "frame-sequential")
DEFAULT_IPD = 0.063


@dataclass(frozen=True)
class View:
    proj: np.ndarray
    view: np.ndarray
    eye_room: np.ndarray
    viewport: tuple[int, int, int, int]  # x, y (from the bottom), width, height
    color_mask: tuple[bool, bool, bool]
    eye: str  # "mono", "left", "right"


def eye_to_room(screen: Screen, eye_display: np.ndarray) -> np.ndarray:
    return screen.centre + screen.rotation @ np.asarray(eye_display, np.float64)


def views_for(mode: str, screen: Screen, eye_display: np.ndarray, width: int, height: int,
              frame_index: int = 0, ipd: float = DEFAULT_IPD) -> list[View]:
    """The views that make one output frame of `mode` for a viewer whose eye midpoint is at
    `eye_display` (display frame)."""
    if mode not in MODES:
        raise ValueError(f"unknown stereo mode {mode!r} (one of {', '.join(MODES)})")
    full = (0, 0, width, height)
    rgb = (True, True, True)

    def view(eye: np.ndarray, viewport: tuple[int, int, int, int], mask: tuple[bool, bool, bool],
             name: str) -> View:
        proj, v = off_axis_projection(screen, eye)
        return View(proj, v, eye_to_room(screen, eye), viewport, mask, name)

    if mode == "mono":
        return [view(np.asarray(eye_display, np.float64), full, rgb, "mono")]
    left, right = stereo_eyes(eye_display, ipd)
    if mode == "sbs":
        half = width // 2
        return [view(left, (0, 0, half, height), rgb, "left"),
                view(right, (half, 0, width - half, height), rgb, "right")]
    if mode == "tb":
        half = height // 2
        # viewport y counts from the bottom: the left eye goes on top
        return [view(left, (0, height - half, width, half), rgb, "left"),
                view(right, (0, 0, width, height - half), rgb, "right")]
    if mode == "anaglyph":
        return [view(left, full, (True, False, False), "left"), view(right, full, (False, True, True), "right")]
    eye, name = (left, "left") if frame_index % 2 == 0 else (right, "right")
    return [view(eye, full, rgb, name)]


def screen_disparity_m(ipd: float, screen_distance: float, depth: float) -> float:
    """Horizontal separation on the screen plane of a point's two eye images (positive = behind
    the screen, uncrossed): IPD·(z − D)/z for a point at distance z, screen at distance D."""
    return ipd * (depth - screen_distance) / depth
