"""Eye and lid animation of one remote avatar: pure functions of (state, message, time).

- Lids: the paper's keyframe interpolation V_i = (m/n)·D·W_i + I_i, per eye. D is the lid
  openness the sender measured; a blink event plays m/n from 1 down to 0 and back (closing
  fast, reopening slower).
- Eyes: one animated fixation point, moved by saccades whose duration follows the main
  sequence (2.2·A + 21 ms) with a minimum-jerk profile; each eyeball is then rotated so that its
  own line of sight passes through that point, so vergence follows from geometry. Rotation is
  clamped to human limits.
- A stream silent for longer than `stale_after_ns` sends the eyes to an idle gaze; when it
  resumes, the eyes saccade back (never jump).

Times are the receiver's monotonic nanoseconds, injected by the caller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from protocol.messages import BlinkEvent, Eyes, GazeState, HeadPose


@dataclass(frozen=True)
class MotionParams:
    saccade_threshold_deg: float = 1.0  # smaller goal changes are followed directly
    limit_horizontal_deg: float = 45.0
    limit_up_deg: float = 35.0
    limit_down_deg: float = 45.0
    blink_close_fraction: float = 0.4  # of a blink's duration spent closing
    stale_after_ns: int = 500_000_000
    idle_distance_m: float = 2.0
    idle_drop_deg: float = 8.0  # idle gaze rests slightly below the horizon


@dataclass(frozen=True)
class Saccade:
    start: np.ndarray
    end: np.ndarray
    t0_ns: int
    duration_ns: int


@dataclass(frozen=True)
class Blink:
    start_ns: int  # receiver clock
    duration_ns: int
    eyes: Eyes


@dataclass(frozen=True)
class AvatarState:
    head_position: np.ndarray  # eye midpoint, room frame
    head_rotation: np.ndarray  # head frame (x left, y up, z forward) -> room
    fixation: np.ndarray  # where the eyes look now (room)
    saccade: Saccade | None = None
    gaze: GazeState | None = None
    last_gaze_ns: int | None = None
    openness: tuple[float, float] = (1.0, 1.0)
    blinks: tuple[Blink, ...] = ()
    blink_count: int | None = None
    missed_blinks: int = 0
    params: MotionParams = field(default_factory=MotionParams)


def initial_state(head_position: np.ndarray, head_rotation: np.ndarray,
                  params: MotionParams | None = None) -> AvatarState:
    p = params or MotionParams()
    pos = np.asarray(head_position, np.float64)
    rot = np.asarray(head_rotation, np.float64)
    return AvatarState(pos, rot, idle_point(pos, rot, p), params=p)


def lid_weight(m: float, n: float, openness: float) -> float:
    """The morph weight (m/n)·D of the paper's lid interpolation."""
    if n <= 0 or not 0 <= m <= n:
        raise ValueError("need 0 <= m <= n and n > 0")
    return (m / n) * openness


def lid_vertices(closed: np.ndarray, open_minus_closed: np.ndarray, m: float, n: float,
                 openness: float) -> np.ndarray:
    """V_i = (m/n)·D·W_i + I_i for all vertices (the renderer does the same on the GPU)."""
    return lid_weight(m, n, openness) * np.asarray(open_minus_closed) + np.asarray(closed)


def quat_to_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def idle_point(head_position: np.ndarray, head_rotation: np.ndarray, p: MotionParams) -> np.ndarray:
    a = math.radians(p.idle_drop_deg)
    return head_position + head_rotation @ np.array([0.0, -math.sin(a), math.cos(a)]) * p.idle_distance_m


def main_sequence_duration_ns(amplitude_deg: float) -> int:
    """Saccade duration from its amplitude: 2.2·A + 21 ms."""
    return int((2.2 * amplitude_deg + 21.0) * 1e6)


def minimum_jerk(tau: float) -> float:
    t = min(max(tau, 0.0), 1.0)
    return t * t * t * (10 - 15 * t + 6 * t * t)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def _slerp_point(origin: np.ndarray, a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Move from a to b as seen from origin: direction by slerp, distance linearly."""
    va, vb = a - origin, b - origin
    da, db = np.linalg.norm(va), np.linalg.norm(vb)
    ua, ub = va / da, vb / db
    omega = math.acos(max(-1.0, min(1.0, float(ua @ ub))))
    if omega < 1e-6:
        u = ua
    else:
        u = (math.sin((1 - s) * omega) * ua + math.sin(s * omega) * ub) / math.sin(omega)
    return origin + u * (da + s * (db - da))


def on_head(state: AvatarState, head: HeadPose) -> AvatarState:
    return replace(state, head_position=np.asarray(head.position, np.float64),
                   head_rotation=quat_to_matrix(head.orientation))


def on_gaze(state: AvatarState, gaze: GazeState, now_ns: int) -> AvatarState:
    missed = state.missed_blinks
    if state.blink_count is not None and gaze.blink_count > state.blink_count:
        missed += gaze.blink_count - state.blink_count  # blinks whose events never came
    count = max(gaze.blink_count, state.blink_count or 0)
    return replace(state, gaze=gaze, last_gaze_ns=now_ns, openness=(gaze.openness_left, gaze.openness_right),
                   blink_count=count, missed_blinks=missed)


def on_blink(state: AvatarState, blink: BlinkEvent, start_local_ns: int) -> AvatarState:
    count = state.blink_count
    if count is not None and blink.blink_count <= count:
        return state  # already counted (the state's counter got here first)
    missed = state.missed_blinks + (blink.blink_count - count - 1 if count is not None else 0)
    blinks = state.blinks + (Blink(start_local_ns, blink.duration_ns, blink.eyes),)
    return replace(state, blinks=blinks, blink_count=blink.blink_count, missed_blinks=max(missed, 0))


def is_stale(state: AvatarState, now_ns: int) -> bool:
    return state.last_gaze_ns is None or now_ns - state.last_gaze_ns > state.params.stale_after_ns


def advance(state: AvatarState, now_ns: int, goal: np.ndarray | None) -> AvatarState:
    """Move the eyes towards `goal` (room point; None = idle gaze) at time `now_ns`."""
    p = state.params
    if goal is None or is_stale(state, now_ns):
        goal = idle_point(state.head_position, state.head_rotation, p)
    goal = np.asarray(goal, np.float64)
    origin = state.head_position
    sac = state.saccade
    current = state.fixation
    if sac is not None and now_ns >= sac.t0_ns + sac.duration_ns:
        current, sac = sac.end, None  # landed
    if sac is not None:
        # A goal that drifts during a saccade (a tracked viewer moving) retargets its end.
        if _angle_deg(sac.end - origin, goal - origin) >= p.saccade_threshold_deg:
            sac = _start_saccade(current, goal, origin, now_ns)
        else:
            sac = replace(sac, end=goal)
    elif _angle_deg(current - origin, goal - origin) >= p.saccade_threshold_deg:
        sac = _start_saccade(current, goal, origin, now_ns)
    if sac is None:
        fixation = goal
    else:
        tau = (now_ns - sac.t0_ns) / sac.duration_ns
        fixation = _slerp_point(origin, sac.start, sac.end, minimum_jerk(tau))
    blinks = tuple(b for b in state.blinks if now_ns < b.start_ns + b.duration_ns)
    return replace(state, fixation=fixation, saccade=sac, blinks=blinks)


def _start_saccade(start: np.ndarray, end: np.ndarray, origin: np.ndarray, now_ns: int) -> Saccade:
    amplitude = _angle_deg(start - origin, end - origin)
    return Saccade(np.array(start), np.array(end), now_ns, main_sequence_duration_ns(amplitude))


def blink_open_fraction(blink: Blink, now_ns: int, close_fraction: float) -> float:
    """m/n of a blink at `now_ns`: 1 open, 0 closed; closes in close_fraction of its time."""
    t = now_ns - blink.start_ns
    if t < 0 or t >= blink.duration_ns:
        return 1.0
    t_close = blink.duration_ns * close_fraction
    if t < t_close:
        return 1.0 - minimum_jerk(t / t_close)
    return minimum_jerk((t - t_close) / (blink.duration_ns - t_close))


def lid_weights(state: AvatarState, now_ns: int) -> tuple[float, float]:
    """Morph weight per eye (left, right): the measured openness D, closed further by blinks."""
    out = []
    for i, eye in enumerate((Eyes.LEFT, Eyes.RIGHT)):
        f = 1.0
        for b in state.blinks:
            if b.eyes & eye:
                f = min(f, blink_open_fraction(b, now_ns, state.params.blink_close_fraction))
        out.append(min(state.openness[i], f))
    return out[0], out[1]


def eye_directions(state: AvatarState, eye_centres_head: np.ndarray) -> np.ndarray:
    """Unit line-of-sight per eye (2, 3) in the room frame, each through the fixation point,
    clamped to the rotation limits (in the head frame)."""
    p = state.params
    rot = state.head_rotation
    out = np.empty((2, 3))
    for i, c in enumerate(eye_centres_head):
        centre = state.head_position + rot @ c
        d = rot.T @ (state.fixation - centre)  # head frame
        yaw = math.atan2(d[0], d[2])
        pitch = math.atan2(d[1], math.hypot(d[0], d[2]))
        yaw = max(-math.radians(p.limit_horizontal_deg), min(math.radians(p.limit_horizontal_deg), yaw))
        pitch = max(-math.radians(p.limit_down_deg), min(math.radians(p.limit_up_deg), pitch))
        local = np.array([math.cos(pitch) * math.sin(yaw), math.sin(pitch), math.cos(pitch) * math.cos(yaw)])
        out[i] = rot @ local
    return out
