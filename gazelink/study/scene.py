"""The study's stimulus: a life-size avatar whose eyes lie in the screen plane. Pure numpy, no GL.

Frame: the study's room frame *is* the display frame — origin at the screen's centre, x to the
viewer's right, y up, +z towards the viewer, metres. The avatar's eye midpoint sits at the origin
(in the screen plane, as the paper placed the CG eyes), facing +z, its head turned by the
condition's yaw about the eye midpoint (positive = towards the viewer's right). The viewer's eye
midpoint is at (0, 0, D). Because the screen is rendered as a window into this frame (the off-axis
frustum of receiver.viewpoint), the avatar is life-size whatever the display's pixel count, as long
as the window fills a display of the configured physical size.

A trial's target is the point `offset` to the viewer's right on the viewer's face plane (the plane
z = D through the viewer's eyes, parallel to the screen): each eyeball is rotated so that its own
line of sight passes through it (receiver.animation: vergence from geometry). Between trials the
eyes rest on a point above the viewer's head; the cue marker above the avatar's head is where the
viewer looks meanwhile.

The avatar is driven through the receiver's own animation, exactly as a remote sender would drive
it: a GazeState message per frame (fixation = the goal) and BlinkEvents on a schedule of about one
blink every 3 s lasting 0.2 s (the paper's CG person), so saccades follow the main sequence and
blinks play the paper's lid interpolation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from gazelink.study.design import Condition
from gazelink.models.avatar import AvatarModel
from gazelink.models.geometry import Mesh, uv_sphere
from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, TrackingState, point3
from gazelink.receiver import animation, scene
from gazelink.receiver.animation import AvatarState, MotionParams
from gazelink.receiver.scene import DrawItem
from gazelink.receiver.viewpoint import Screen

REST_ABOVE_M = 0.30  # between trials the avatar looks this far above the viewer's eyes
CUE_RADIUS_M = 0.008
CUE_REST_COLOR = (0.75, 0.75, 0.78)
CUE_GO_COLOR = (0.20, 0.85, 0.30)
BLINK_INTERVAL_S = 3.0
BLINK_DURATION_S = 0.2


@dataclass(frozen=True)
class StudyDisplay:
    """The physical display the avatar is shown on (metres) and its pixel count."""

    width_m: float
    height_m: float
    width_px: int
    height_px: int

    def __post_init__(self) -> None:
        if not (0.1 <= self.width_m <= 10 and 0.1 <= self.height_m <= 10):
            raise ValueError(f"display {self.width_m} x {self.height_m} m is not a plausible display")
        if not (16 <= self.width_px <= 7680 and 16 <= self.height_px <= 4320):
            raise ValueError(f"display {self.width_px} x {self.height_px} px is out of range")
        if self.height_m < 0.2:
            raise ValueError(f"display height {self.height_m} m cannot show a life-size face (need >= 0.2 m)")

    def screen(self) -> Screen:
        return Screen(self.width_m, self.height_m, np.zeros(3), np.eye(3))

    @property
    def pixels_per_mm(self) -> float:
        return self.width_px / (self.width_m * 1000.0)


def viewer_eye(condition: Condition) -> np.ndarray:
    """The viewer's eye midpoint (display frame)."""
    return np.array([0.0, 0.0, condition.distance_m])


def head_rotation(yaw_deg: float) -> np.ndarray:
    """Head frame (x the avatar's left, y up, z forward) → display frame, turned by `yaw_deg`
    about +y; positive turns the face towards the viewer's right (+x)."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def target_point(condition: Condition, offset_cm: float) -> np.ndarray:
    """The trial's target: `offset_cm` to the viewer's right on the viewer's face plane."""
    return np.array([offset_cm / 100.0, 0.0, condition.distance_m])


def rest_point(condition: Condition) -> np.ndarray:
    return np.array([0.0, REST_ABOVE_M, condition.distance_m])


def cue_position(display: StudyDisplay) -> np.ndarray:
    """Above the avatar's hair, in the screen plane, inside the screen."""
    return np.array([0.0, min(0.145, display.height_m / 2 - 0.015), 0.0])


def camera_matrix(display: StudyDisplay, eye_display: np.ndarray) -> np.ndarray:
    """Pinhole intrinsics (OpenCV: x right, y down, pixel centres at integers) of the rendered
    frame seen as a camera at `eye_display`: the off-axis frustum's image plane is the screen."""
    e = np.asarray(eye_display, np.float64)
    fx = display.width_px / display.width_m * e[2]
    fy = display.height_px / display.height_m * e[2]
    cx = (e[0] + display.width_m / 2) / display.width_m * display.width_px - 0.5
    cy = (display.height_m / 2 - e[1]) / display.height_m * display.height_px - 0.5
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def display_to_camera(eye_display: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, translation) taking display-frame points into that camera's OpenCV frame."""
    flip = np.diag([1.0, -1.0, -1.0])
    return flip, -flip @ np.asarray(eye_display, np.float64)


def blink_schedule(seed: int, duration_s: float, interval_s: float = BLINK_INTERVAL_S) -> tuple[float, ...]:
    """Blink onsets (s): about every `interval_s`, each interval drawn from 0.7–1.3 × it."""
    rng = np.random.default_rng([seed, 7])
    t = float(rng.uniform(0.3, 1.0)) * interval_s
    out = []
    while t < duration_s:
        out.append(round(t, 4))
        t += float(rng.uniform(0.7, 1.3)) * interval_s
    return tuple(out)


def study_meshes(model: AvatarModel) -> dict[str, Mesh]:
    return {**scene.scene_meshes_avatar(model),  # a brought avatar's eyes are part of its head
            "cue_rest": uv_sphere(CUE_RADIUS_M, 10, 14, CUE_REST_COLOR),
            "cue_go": uv_sphere(CUE_RADIUS_M, 10, 14, CUE_GO_COLOR)}


def _ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


class Stimulus:
    """The avatar of one condition, driven by gaze and blink messages on a clock in seconds."""

    def __init__(self, model: AvatarModel, condition: Condition, blinks_s: tuple[float, ...] = (),
                 params: MotionParams | None = None, blink_duration_s: float = BLINK_DURATION_S) -> None:
        self.model = model
        self.condition = condition
        self._params = params or MotionParams()
        self._blinks = tuple(sorted(blinks_s))
        self._next_blink = 0
        self._blink_duration_ns = _ns(blink_duration_s)
        self._count = 0
        self.state = animation.initial_state(np.zeros(3), head_rotation(condition.head_yaw_deg), self._params)
        # start with the eyes already resting above the viewer (no saccade from the idle pose)
        self.state = replace(self.state, fixation=rest_point(condition))

    def skip_blinks_before(self, t_s: float) -> None:
        """Forget scheduled blinks before `t_s` (when a clock starts late in the schedule)."""
        while self._next_blink < len(self._blinks) and self._blinks[self._next_blink] < t_s:
            self._next_blink += 1

    def step(self, t_s: float, goal: np.ndarray) -> AvatarState:
        """Advance to `t_s` with the eyes heading for `goal` (display frame)."""
        now = _ns(t_s)
        while self._next_blink < len(self._blinks) and self._blinks[self._next_blink] <= t_s:
            start = _ns(self._blinks[self._next_blink])
            self._count += 1
            self.state = animation.on_blink(self.state, BlinkEvent(start, self._blink_duration_ns, Eyes.BOTH,
                                                                   self._count), start, now)
            self._next_blink += 1
        msg = GazeState(point3(goal), 1.0, 1.0, 1.0, TrackingState.FIXATION, "", self._count)
        self.state = animation.on_gaze(self.state, msg, now)
        self.state = animation.advance(self.state, now, np.asarray(goal, np.float64))
        return self.state

    def items(self, t_s: float, cue: str | None, display: StudyDisplay) -> list[DrawItem]:
        """What to draw now: the avatar, and the cue marker ('rest', 'go' or None)."""
        out = scene.avatar_items(self.state, self.model, _ns(t_s))
        if cue is not None:
            out.append(DrawItem(f"cue_{cue}", scene.rigid(np.eye(3), cue_position(display))))
        return out

    def eyes_closed(self, t_s: float) -> bool:
        return max(animation.lid_weights(self.state, _ns(t_s))) < 0.5


def true_gaze(state: AvatarState, model: AvatarModel) -> tuple[np.ndarray, np.ndarray]:
    """(eye centres (2, 3), unit lines of sight (2, 3)) as rendered, display frame; order left, right
    (the avatar's own)."""
    return scene.eye_centres_room(state, model), animation.eye_directions(state, model.eye_centres)


def face_plane_hits(centres: np.ndarray, directions: np.ndarray, distance_m: float) -> np.ndarray:
    """Where each line of sight meets the viewer's face plane z = D: (n, 2) x (right), y (up)."""
    out = np.full((len(centres), 2), np.nan)
    for i, (c, d) in enumerate(zip(centres, directions, strict=True)):
        if d[2] > 1e-9:
            t = (distance_m - c[2]) / d[2]
            out[i] = (c[0] + t * d[0], c[1] + t * d[1])
    return out
