"""Gaze filtering and fixation/saccade classification: a One Euro filter and I-VT.

`OneEuroFilter` is the filter of Casiez, Roussel and Vogel (CHI 2012), on vectors: a first-order
low-pass whose cutoff rises with the (low-passed) speed, cutoff = min_cutoff + beta·|speed|, so it
smooths hard while the signal rests and follows closely while it moves. Its lag on a ramp of speed
v is 1 / (2π·cutoff) seconds, so it is at most one frame period T whenever
min_cutoff + beta·v >= 1 / (2π·T); below that speed the position error the lag causes is
v / (2π·(min_cutoff + beta·v)) < 1 / (2π·beta) units.

`FixationTracker` runs it on gaze directions expressed in degrees (a unit vector times 180/π: for
small steps its chord speed is the angular speed in °/s), then labels each sample by the filtered
angular speed (I-VT), measured over at least `velocity_window_ns` (so a faster camera does not
turn the same per-sample jitter into more speed): at or above `saccade_deg_s` a saccade; below it a
fixation once the slow run has lasted `min_fixation_ns`, until then "pending". Everything runs on
the current sample: no look-ahead, so the only delay is the filter's.

The defaults are tuned for 30 frames/s webcam gaze (about 0.5° of jitter per sample): on a ramp
the filter lags at most one frame at 5 °/s and faster (slower, the error the lag causes stays under
1 / (2π·beta) ≈ 0.42°); a saccade of 2° or more is at least half-way on its first frame; at rest
the jitter drops to about half.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from gazelink.protocol.messages import TrackingState

DEG_PER_RAD = 180.0 / math.pi
S = 1_000_000_000


@dataclass(frozen=True)
class OneEuroParams:
    #: Cutoff at rest, Hz (lower: less jitter, more lag while slow).
    min_cutoff_hz: float = 1.0
    #: How fast the cutoff rises with speed, Hz per (input unit / s).
    beta: float = 0.38
    #: Cutoff of the speed estimate's own low-pass, Hz.
    d_cutoff_hz: float = 1.0

    def __post_init__(self) -> None:
        if not (self.min_cutoff_hz > 0 and self.d_cutoff_hz > 0 and self.beta >= 0):
            raise ValueError("cutoffs must be positive and beta non-negative")


def _alpha(cutoff_hz: float, dt_s: float) -> float:
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return 1.0 / (1.0 + tau / dt_s)


class OneEuroFilter:
    """One Euro filter on a vector of any size; timestamps in ns (injected)."""

    def __init__(self, params: OneEuroParams | None = None) -> None:
        self.params = params or OneEuroParams()
        self.reset()

    def reset(self) -> None:
        self._t: int | None = None
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None

    @property
    def speed(self) -> float:
        """The low-passed speed (input units per second) that set the last cutoff."""
        return 0.0 if self._dx is None else float(np.linalg.norm(self._dx))

    @property
    def value(self) -> np.ndarray | None:
        return None if self._x is None else self._x.copy()

    def update(self, t_ns: int, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, np.float64)
        if self._x is None or self._t is None or self._dx is None:  # all three are set together
            self._t, self._x, self._dx = t_ns, x.copy(), np.zeros_like(x)
            return x.copy()
        dt = (t_ns - self._t) / S
        if dt <= 0:  # a repeated timestamp: nothing new to learn from
            return self._x.copy()
        p = self.params
        dx = (x - self._x) / dt
        a_d = _alpha(p.d_cutoff_hz, dt)
        self._dx = a_d * dx + (1.0 - a_d) * self._dx
        cutoff = p.min_cutoff_hz + p.beta * float(np.linalg.norm(self._dx))
        a = _alpha(cutoff, dt)
        self._x = a * x + (1.0 - a) * self._x
        self._t = t_ns
        return self._x.copy()


class Movement(enum.Enum):
    FIXATION = "fixation"
    SACCADE = "saccade"
    PENDING = "pending"  # slow, but not yet for min_fixation_ns


def tracking_state(face_found: bool, movement: Movement | None) -> TrackingState:
    """The protocol's tracking state: LOST without a face; TRACKING while the gaze is held (no eye
    trusted, e.g. a blink) or a fixation is still pending; else FIXATION or SACCADE."""
    if not face_found:
        return TrackingState.LOST
    if movement is Movement.FIXATION:
        return TrackingState.FIXATION
    if movement is Movement.SACCADE:
        return TrackingState.SACCADE
    return TrackingState.TRACKING


def unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, np.float64)
    n = float(np.linalg.norm(v))
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError("a gaze direction must be a finite, non-zero vector")
    return v / n


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two directions, degrees (stable for small angles)."""
    ua, ub = unit(a), unit(b)
    return math.degrees(2.0 * math.atan2(float(np.linalg.norm(ua - ub)), float(np.linalg.norm(ua + ub))))


def direction_to(point: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Unit direction from `origin` (e.g. the eye midpoint, display frame) to `point` (on screen)."""
    return unit(np.asarray(point, np.float64) - np.asarray(origin, np.float64))


@dataclass(frozen=True)
class FixationParams:
    saccade_deg_s: float = 60.0
    min_fixation_ns: int = 60_000_000
    #: The speed is the angle to the last filtered sample at least this old, over its age.
    velocity_window_ns: int = 30_000_000
    filter: OneEuroParams = field(default_factory=OneEuroParams)
    #: Fixation jitter (RMS of raw − filtered, degrees) at which the confidence halves.
    residual_scale_deg: float = 1.0
    #: Time constant of that RMS.
    residual_window_ns: int = 500_000_000
    #: Without a measurement (no eye trusted) the last gaze is held and its confidence falls to 0
    #: over this long; after it the filter starts afresh.
    hold_ns: int = 1_000_000_000

    def __post_init__(self) -> None:
        if self.saccade_deg_s <= 0 or self.min_fixation_ns < 0 or self.velocity_window_ns < 0:
            raise ValueError("saccade_deg_s must be positive, min_fixation_ns and velocity_window_ns "
                             "not negative")
        if self.residual_scale_deg <= 0 or self.residual_window_ns <= 0 or self.hold_ns <= 0:
            raise ValueError("residual_scale_deg, residual_window_ns and hold_ns must be positive")


@dataclass(frozen=True)
class GazeSample:
    #: Filtered unit gaze direction (the held one while there is no measurement); None before any.
    direction: np.ndarray | None
    #: Filtered angular speed, °/s (0 while held).
    speed_deg_s: float
    movement: Movement | None
    state: TrackingState
    confidence: float


class FixationTracker:
    """Filter + I-VT + confidence for one participant's combined gaze direction."""

    def __init__(self, params: FixationParams | None = None) -> None:
        self.params = params or FixationParams()
        self._filter = OneEuroFilter(self.params.filter)
        self._last_dir: np.ndarray | None = None
        self._last_t: int | None = None
        self._history: deque[tuple[int, np.ndarray]] = deque()  # filtered samples for the speed
        self._slow_since: int | None = None
        self._rms2 = 0.0
        self._confidence = 0.0

    def update(self, t_ns: int, direction: np.ndarray | None, quality: float = 1.0,
               face_found: bool = True) -> GazeSample:
        """One frame. `direction`: the combined gaze of the trusted eyes (None when no eye is
        trusted or no face); `quality` 0..1: the landmark models' own confidence."""
        p = self.params
        if not face_found or direction is None:
            return self._hold(t_ns, face_found)
        if self._last_t is not None and t_ns - self._last_t > p.hold_ns:
            self._filter.reset()
            self._history.clear()
            self._slow_since = None
        raw = unit(direction) * DEG_PER_RAD
        filtered = unit(self._filter.update(t_ns, raw))
        speed = self._speed(t_ns, filtered)
        first = self._last_dir is None
        if speed >= p.saccade_deg_s:
            movement, self._slow_since = Movement.SACCADE, None
        else:
            if self._slow_since is None:
                self._slow_since = t_ns
            done = t_ns - self._slow_since >= p.min_fixation_ns and not first
            movement = Movement.FIXATION if done else Movement.PENDING
        if movement is not Movement.SACCADE and self._last_t is not None:
            # jitter estimate from the rest periods only: in a saccade the filter's lag is no noise
            residual = angle_deg(raw, filtered)
            a = 1.0 - math.exp(-max(t_ns - self._last_t, 0) / p.residual_window_ns)
            self._rms2 += a * (residual * residual - self._rms2)
        jitter = math.sqrt(self._rms2)
        q = min(max(float(quality), 0.0), 1.0) if math.isfinite(quality) else 0.0
        self._confidence = q / (1.0 + (jitter / p.residual_scale_deg) ** 2)
        self._last_dir, self._last_t = filtered, t_ns
        return GazeSample(filtered, speed, movement, tracking_state(True, movement), self._confidence)

    def _speed(self, t_ns: int, filtered: np.ndarray) -> float:
        window = self.params.velocity_window_ns
        while len(self._history) > 1 and self._history[1][0] <= t_ns - window:
            self._history.popleft()  # keep one sample at least `window` old
        ref = self._history[0] if self._history else None
        self._history.append((t_ns, filtered))
        if ref is None or t_ns <= ref[0]:
            return 0.0
        return angle_deg(filtered, ref[1]) / ((t_ns - ref[0]) / S)

    @property
    def jitter_deg(self) -> float:
        """RMS of raw − filtered during rest, degrees: the estimator's current precision."""
        return math.sqrt(self._rms2)

    def _hold(self, t_ns: int, face_found: bool) -> GazeSample:
        p = self.params
        if not face_found or self._last_t is None:
            return GazeSample(self._last_dir, 0.0, None, tracking_state(face_found, None), 0.0)
        fade = max(0.0, 1.0 - (t_ns - self._last_t) / p.hold_ns)
        return GazeSample(self._last_dir, 0.0, None, TrackingState.TRACKING, self._confidence * fade)
