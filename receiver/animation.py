"""Eye and lid animation of one remote avatar: pure functions of (state, message, time).

- Lids: the paper's keyframe interpolation V_i = (m/n)·D·W_i + I_i, per eye. D is the lid
  openness the sender measured; a blink plays m/n from 1 down to 0 and back (closing fast,
  reopening slower). The upper lid follows vertical gaze (it drops when the eye looks down).
- Eyes: one animated fixation point. A goal further than `saccade_threshold_deg` away is reached
  by a saccade on the main sequence — duration 2.2·A + 21 ms, peak velocity
  700·(1 − e^(−A/9)) °/s (saturating near 700 °/s) — with a bell-shaped velocity profile whose
  peak matches both; closer goals are followed by smooth pursuit (speed-limited). Each eyeball is
  then rotated so that its own line of sight passes through the fixation point: vergence follows
  from geometry. Rotation is clamped to human limits.
- A stream silent for longer than `stale_after_ns` sends the eyes to an idle gaze with small
  fixational movements and spontaneous blinks; when it resumes, the eyes saccade back (no jump).
- Short-horizon extrapolation of a moving fixation hides network latency.

Times are the receiver's monotonic nanoseconds, injected by the caller. Randomness (idle
behaviour) comes from a seed in the state, so a run is reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, HeadPose, TrackingState
from gazelink.receiver import blink_ledger
from gazelink.receiver.blink_ledger import BlinkLedger

MS = 1_000_000
#: A blink event whose start (on the receiver's clock) lies further than this from its arrival
#: is played at its arrival instead: a sender sends at onset, so such a start means a clock that
#: is not (yet) mapped, and a start far in the future must not hold the avatar's state forever.
MAX_BLINK_SKEW_NS = 1_000_000_000
#: At most this many blinks are queued per avatar (the newest kept).
MAX_QUEUED_BLINKS = 8


@dataclass(frozen=True)
class MotionParams:
    saccade_threshold_deg: float = 2.0  # smaller goal changes are pursued, not jumped
    pursuit_max_dps: float = 40.0
    peak_velocity_max_dps: float = 700.0
    peak_velocity_scale_deg: float = 9.0
    limit_horizontal_deg: float = 45.0
    limit_up_deg: float = 35.0
    limit_down_deg: float = 45.0
    blink_close_fraction: float = 0.4  # of a blink's duration spent closing
    #: How strongly the upper lid follows vertical gaze: morph weight change per degree of pitch.
    lid_follow_per_deg: float = 0.02
    stale_after_ns: int = 500_000_000
    idle_distance_m: float = 2.0
    idle_drop_deg: float = 8.0  # idle gaze rests slightly below the horizon
    #: Spontaneous blinks while no stream drives the avatar: the paper's CG person blinked about
    #: every 3 s for 0.2 s; conversation is ~26/min (interval 60/26 s).
    spontaneous_blink_interval_s: float = 3.0
    spontaneous_blink_duration_s: float = 0.2
    microsaccade_interval_s: tuple[float, float] = (0.6, 1.4)
    microsaccade_amplitude_deg: tuple[float, float] = (0.3, 1.0)
    extrapolation_horizon_ns: int = 60 * MS


CONVERSATION_BLINKS = dict(spontaneous_blink_interval_s=60.0 / 26.0)


@dataclass(frozen=True)
class Saccade:
    start: np.ndarray
    end: np.ndarray
    t0_ns: int
    duration_ns: int
    #: Position fraction 0..1 at evenly spaced times 0..duration (the integrated velocity profile).
    profile: np.ndarray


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
    previous_gaze: tuple[np.ndarray, int] | None = None  # (fixation, receive time) before the last
    openness: tuple[float, float] = (1.0, 1.0)
    blinks: tuple[Blink, ...] = ()
    ledger: BlinkLedger = field(default_factory=BlinkLedger)
    last_advance_ns: int | None = None
    seed: int = 0
    idle_events: int = 0  # how many idle random draws were made (the PRNG's position)
    next_idle_blink_ns: int | None = None
    next_microsaccade_ns: int | None = None
    idle_offset: tuple[float, float] = (0.0, 0.0)  # fixational offset (yaw, pitch) in degrees
    params: MotionParams = field(default_factory=MotionParams)

    @property
    def blink_count(self) -> int | None:
        """The sender's blink counter as adopted (None before its first gaze sample)."""
        return self.ledger.count

    @property
    def missed_blinks(self) -> int:
        """Blinks the counter announced whose event never came (within the match window)."""
        return self.ledger.missed


def initial_state(head_position: np.ndarray, head_rotation: np.ndarray,
                  params: MotionParams | None = None, seed: int = 0) -> AvatarState:
    p = params or MotionParams()
    pos = np.asarray(head_position, np.float64)
    rot = np.asarray(head_rotation, np.float64)
    return AvatarState(pos, rot, idle_point(pos, rot, p), params=p, seed=seed)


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


def _direction(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """Unit vector in the head frame (x left, y up, z forward) for yaw (to the left) and pitch."""
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    return np.array([math.cos(p) * math.sin(y), math.sin(p), math.cos(p) * math.cos(y)])


def idle_point(head_position: np.ndarray, head_rotation: np.ndarray, p: MotionParams,
               offset_deg: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    d = _direction(offset_deg[0], -p.idle_drop_deg + offset_deg[1])
    return head_position + head_rotation @ d * p.idle_distance_m


def main_sequence_duration_ns(amplitude_deg: float) -> int:
    """Saccade duration from its amplitude: 2.2·A + 21 ms."""
    return int((2.2 * amplitude_deg + 21.0) * MS)


def main_sequence_peak_velocity(amplitude_deg: float, p: MotionParams | None = None) -> float:
    """Peak angular velocity (°/s) of a saccade of `amplitude_deg`, saturating for large ones."""
    p = p or MotionParams()
    return p.peak_velocity_max_dps * (1.0 - math.exp(-amplitude_deg / p.peak_velocity_scale_deg))


def minimum_jerk(tau: float) -> float:
    t = min(max(tau, 0.0), 1.0)
    return t * t * t * (10 - 15 * t + 6 * t * t)


_PROFILE_SAMPLES = 256


def _peak_ratio(k: float) -> float:
    """Peak over mean velocity of the profile v(τ) ∝ (τ(1−τ))^k."""
    log_beta = 2 * math.lgamma(k + 1) - math.lgamma(2 * k + 2)
    return 0.25**k / math.exp(log_beta)


def saccade_profile(amplitude_deg: float, duration_ns: int, p: MotionParams) -> np.ndarray:
    """Position fraction over time of a saccade whose peak velocity is on the main sequence.

    The velocity is bell-shaped, v ∝ (τ(1−τ))^k, with k chosen so that peak / mean velocity
    equals V_peak(A)·D / A (the mean being fixed by the duration law)."""
    ratio = main_sequence_peak_velocity(amplitude_deg, p) * (duration_ns / 1e9) / max(amplitude_deg, 1e-6)
    ratio = min(max(ratio, 1.05), 3.0)
    lo, hi = 0.05, 12.0
    for _ in range(50):  # _peak_ratio grows with k
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _peak_ratio(mid) < ratio else (lo, mid)
    k = (lo + hi) / 2
    tau = np.linspace(0.0, 1.0, _PROFILE_SAMPLES + 1)
    v = (tau * (1 - tau)) ** k
    pos = np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2)])
    return pos / pos[-1]


def _profile_at(sac: Saccade, now_ns: int) -> float:
    tau = min(max((now_ns - sac.t0_ns) / sac.duration_ns, 0.0), 1.0)
    return float(np.interp(tau, np.linspace(0.0, 1.0, len(sac.profile)), sac.profile))


#: Below this distance (m) a point is taken to be at the origin: it has no direction.
_AT_ORIGIN_M = 1e-9


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two directions; 0 when either has no direction (a zero vector)."""
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < _AT_ORIGIN_M or nb < _AT_ORIGIN_M:
        return 0.0
    c = float(np.dot(a, b)) / (na * nb)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def _slerp_point(origin: np.ndarray, a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Move from a to b as seen from origin: direction by slerp, distance linearly. When either
    point is at the origin (a head pose can move the head onto a saccade's start), linearly."""
    va, vb = a - origin, b - origin
    da, db = np.linalg.norm(va), np.linalg.norm(vb)
    if da < _AT_ORIGIN_M or db < _AT_ORIGIN_M:
        return a + s * (b - a)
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
    ledger = blink_ledger.on_gaze_count(state.ledger, gaze.blink_count, now_ns)
    previous = None
    if state.gaze is not None and state.last_gaze_ns is not None:
        previous = (np.asarray(state.gaze.fixation, np.float64), state.last_gaze_ns)
    return replace(state, gaze=gaze, last_gaze_ns=now_ns, previous_gaze=previous,
                   openness=(gaze.openness_left, gaze.openness_right), ledger=ledger)


def on_blink(state: AvatarState, blink: BlinkEvent, start_local_ns: int, now_ns: int) -> AvatarState:
    """A blink event received at `now_ns`, its start mapped to the receiver's clock. Played once,
    whether it comes before or after the gaze sample that counts it (receiver/blink_ledger.py)."""
    ledger, new = blink_ledger.on_event(state.ledger, blink.blink_count, now_ns)
    if not new:
        return replace(state, ledger=ledger)  # a duplicate
    start = start_local_ns if abs(start_local_ns - now_ns) <= MAX_BLINK_SKEW_NS else now_ns
    blinks = state.blinks + (Blink(start, blink.duration_ns, blink.eyes),)
    blinks = tuple(sorted(blinks, key=lambda b: b.start_ns))[-MAX_QUEUED_BLINKS:]
    return replace(state, blinks=blinks, ledger=ledger)


def is_stale(state: AvatarState, now_ns: int) -> bool:
    return state.last_gaze_ns is None or now_ns - state.last_gaze_ns > state.params.stale_after_ns


def extrapolate(state: AvatarState, goal: np.ndarray, now_ns: int) -> np.ndarray:
    """Carry a slowly moving fixation forward by the age of its last message (capped), so the
    eyes are not a network delay behind a smooth pursuit. Saccades and targets are not guessed."""
    gaze, prev = state.gaze, state.previous_gaze
    if gaze is None or prev is None or state.last_gaze_ns is None or gaze.target:
        return goal
    if gaze.tracking == TrackingState.SACCADE or not np.allclose(goal, gaze.fixation):
        return goal
    dt = (state.last_gaze_ns - prev[1]) / 1e9
    if not 0 < dt < 0.1:
        return goal
    velocity = (np.asarray(gaze.fixation) - prev[0]) / dt
    origin = state.head_position
    speed_dps = _angle_deg(goal - origin, goal + velocity * 0.01 - origin) * 100.0
    if speed_dps > state.params.pursuit_max_dps:
        return goal
    age = min(now_ns - state.last_gaze_ns, state.params.extrapolation_horizon_ns) / 1e9
    return goal + velocity * max(age, 0.0)


def _idle(state: AvatarState, now_ns: int) -> AvatarState:
    """Spontaneous blinks and fixational micro-saccades while no stream drives the avatar."""
    p = state.params
    nb, nm, offset, blinks = state.next_idle_blink_ns, state.next_microsaccade_ns, state.idle_offset, state.blinks
    if nb is not None and now_ns < nb and nm is not None and now_ns < nm:
        return state  # nothing due: most frames (and a generator costs tens of µs to make)
    rng = np.random.default_rng([state.seed, state.idle_events])
    draws = 0
    if nb is None:
        nb = now_ns + int(rng.uniform(0.3, 1.0) * p.spontaneous_blink_interval_s * 1e9)
        draws += 1
    elif now_ns >= nb:
        blinks = blinks + (Blink(now_ns, int(p.spontaneous_blink_duration_s * 1e9), Eyes.BOTH),)
        nb = now_ns + int(p.spontaneous_blink_interval_s * rng.uniform(0.7, 1.3) * 1e9)
        draws += 1
    if nm is None or now_ns >= nm:
        if nm is not None:
            amp = rng.uniform(*p.microsaccade_amplitude_deg)
            ang = rng.uniform(0, 2 * math.pi)
            # stay near the idle point: pull back towards it as well as jumping
            offset = (0.5 * offset[0] + amp * math.cos(ang), 0.5 * offset[1] + amp * math.sin(ang))
        nm = now_ns + int(rng.uniform(*p.microsaccade_interval_s) * 1e9)
        draws += 1
    return replace(state, next_idle_blink_ns=nb, next_microsaccade_ns=nm, idle_offset=offset, blinks=blinks,
                   idle_events=state.idle_events + draws)


def advance(state: AvatarState, now_ns: int, goal: np.ndarray | None) -> AvatarState:
    """Move the eyes towards `goal` (room point; None = idle gaze) at time `now_ns`."""
    p = state.params
    origin = state.head_position
    if goal is None or is_stale(state, now_ns):
        state = _idle(state, now_ns)
        goal = idle_point(origin, state.head_rotation, p, state.idle_offset)
    else:
        state = replace(state, next_idle_blink_ns=None, next_microsaccade_ns=None, idle_offset=(0.0, 0.0))
        goal = extrapolate(state, np.asarray(goal, np.float64), now_ns)
    goal = np.asarray(goal, np.float64)
    dt = 0.0 if state.last_advance_ns is None else max(0.0, (now_ns - state.last_advance_ns) / 1e9)
    sac = state.saccade
    current = state.fixation
    if sac is not None and now_ns >= sac.t0_ns + sac.duration_ns:
        current, sac = sac.end, None  # landed
    if sac is not None:
        # A goal that drifts during a saccade (a tracked viewer moving) retargets its end.
        if _angle_deg(sac.end - origin, goal - origin) >= p.saccade_threshold_deg:
            sac = _start_saccade(current, goal, origin, now_ns, p)
        else:
            sac = replace(sac, end=goal)
    elif _angle_deg(current - origin, goal - origin) >= p.saccade_threshold_deg:
        sac = _start_saccade(current, goal, origin, now_ns, p)
    if sac is None:
        error = _angle_deg(current - origin, goal - origin)
        step = p.pursuit_max_dps * dt
        fixation = goal if error <= step or dt == 0.0 else _slerp_point(origin, current, goal, step / error)
    else:
        fixation = _slerp_point(origin, sac.start, sac.end, _profile_at(sac, now_ns))
    # finished blinks go; the newest MAX_QUEUED_BLINKS stay (idle blinks add to received ones)
    blinks = tuple(b for b in state.blinks if now_ns < b.start_ns + b.duration_ns)[-MAX_QUEUED_BLINKS:]
    return replace(state, fixation=fixation, saccade=sac, blinks=blinks, last_advance_ns=now_ns,
                   ledger=blink_ledger.expire(state.ledger, now_ns))


def _start_saccade(start: np.ndarray, end: np.ndarray, origin: np.ndarray, now_ns: int,
                   p: MotionParams) -> Saccade:
    amplitude = _angle_deg(start - origin, end - origin)
    duration = main_sequence_duration_ns(amplitude)
    return Saccade(np.array(start), np.array(end), now_ns, duration, saccade_profile(amplitude, duration, p))


def blink_open_fraction(blink: Blink, now_ns: int, close_fraction: float) -> float:
    """m/n of a blink at `now_ns`: 1 open, 0 closed; closes in close_fraction of its time."""
    t = now_ns - blink.start_ns
    if t < 0 or t >= blink.duration_ns:
        return 1.0
    t_close = blink.duration_ns * close_fraction
    if t < t_close:
        return 1.0 - minimum_jerk(t / t_close)
    return minimum_jerk((t - t_close) / (blink.duration_ns - t_close))


def gaze_pitch_deg(state: AvatarState) -> float:
    """Vertical angle of the gaze in the head frame (up positive)."""
    d = state.head_rotation.T @ (state.fixation - state.head_position)
    return math.degrees(math.atan2(d[1], math.hypot(d[0], d[2])))


def lid_follow(pitch_deg: float, p: MotionParams) -> float:
    """Factor on the lid's morph weight: the upper lid drops with the eye and lifts a little with it."""
    return min(max(1.0 + p.lid_follow_per_deg * pitch_deg, 0.35), 1.15)


def lid_weights(state: AvatarState, now_ns: int) -> tuple[float, float]:
    """Morph weight per eye (left, right): the measured openness D, closed further by blinks,
    scaled by the lid's following of vertical gaze."""
    follow = lid_follow(gaze_pitch_deg(state), state.params)
    out = []
    for i, eye in enumerate((Eyes.LEFT, Eyes.RIGHT)):
        f = 1.0
        for b in state.blinks:
            if b.eyes & eye:
                f = min(f, blink_open_fraction(b, now_ns, state.params.blink_close_fraction))
        out.append(min(state.openness[i], f) * follow)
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
        yaw = math.degrees(math.atan2(d[0], d[2]))
        pitch = math.degrees(math.atan2(d[1], math.hypot(d[0], d[2])))
        yaw = max(-p.limit_horizontal_deg, min(p.limit_horizontal_deg, yaw))
        pitch = max(-p.limit_down_deg, min(p.limit_up_deg, pitch))
        out[i] = rot @ _direction(yaw, pitch)
    return out
