"""A scripted participant: looks at the others' eyes and away, blinks like the paper's CG person.

Deterministic for a seed. Time is session time in nanoseconds (0 = start); the caller maps it to
its clock. The schedule alternates looking at another participant's eye midpoint (2–3.5 s) with
looking elsewhere in the room (1–2 s); blinks come about every `blink_interval_s` with jitter and
last about `blink_duration_s`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gazelink.protocol.layout import SessionLayout
from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, HeadPose, TrackingState

S = 1_000_000_000


@dataclass(frozen=True)
class ScriptParams:
    look_at_s: tuple[float, float] = (2.0, 3.5)
    look_away_s: tuple[float, float] = (1.0, 2.0)
    blink_interval_s: float = 3.0
    blink_jitter_s: float = 0.8
    blink_duration_s: float = 0.2
    blink_close_fraction: float = 0.4
    head_sway_m: float = 0.01
    head_yaw_deg: float = 3.0


@dataclass(frozen=True)
class Segment:
    start_ns: int
    end_ns: int
    target: str  # "" = looking at a point in the room
    point: tuple[float, float, float]



def _point(v: np.ndarray) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return x, y, z


class ScriptedParticipant:
    def __init__(self, layout: SessionLayout, site_id: str, seed: int = 0,
                 params: ScriptParams | None = None) -> None:
        self.site = layout.site(site_id)
        self.others = [s for s in layout.sites if s.id != site_id]
        if not self.others:
            raise ValueError("a scripted participant needs someone to look at")
        self.params = params or ScriptParams()
        self._rng = np.random.default_rng(seed)
        self._segments: list[Segment] = []
        self._blinks: list[tuple[int, int]] = []  # (start, duration)
        self._last_target = ""
        self._extend_to(10 * S)

    def _extend_to(self, t_ns: int) -> None:
        p, rng = self.params, self._rng
        while not self._segments or self._segments[-1].end_ns <= t_ns:
            start = self._segments[-1].end_ns if self._segments else 0
            looking_at = not self._segments or self._segments[-1].target == ""
            k = int(rng.integers(len(self.others)))
            if looking_at and len(self.others) > 1 and self.others[k].id == self._last_target:
                # never the same one twice in a row: in a meeting of three or more, each of the
                # others is looked at within a look-away and a look of the last time
                k = (k + 1) % len(self.others)
            other = self.others[k]
            eyes = np.asarray(other.seat.eyes)
            if looking_at:
                length = rng.uniform(*p.look_at_s)
                seg = Segment(start, start + int(length * S), other.id, _point(eyes))
                self._last_target = other.id
            else:
                length = rng.uniform(*p.look_away_s)
                right = np.cross(other.seat.facing, [0.0, 1.0, 0.0])
                side = rng.choice([-1.0, 1.0]) * rng.uniform(0.25, 0.45)
                drop = rng.uniform(-0.35, 0.10)
                point = eyes + right * side + np.array([0.0, drop, 0.0])
                seg = Segment(start, start + int(length * S), "", _point(point))
            self._segments.append(seg)
        while not self._blinks or self._blinks[-1][0] <= t_ns + 2 * S:
            last = self._blinks[-1][0] if self._blinks else 0
            gap = p.blink_interval_s + rng.uniform(-p.blink_jitter_s, p.blink_jitter_s)
            dur = p.blink_duration_s * rng.uniform(0.85, 1.15)
            self._blinks.append((last + int(gap * S), int(dur * S)))

    def segment_at(self, t_ns: int) -> Segment:
        self._extend_to(t_ns)
        for seg in self._segments:
            if seg.start_ns <= t_ns < seg.end_ns:
                return seg
        return self._segments[-1]

    def blinks_between(self, t0_ns: int, t1_ns: int) -> list[tuple[int, int, int]]:
        """(index starting at 1, start, duration) of blinks that start in [t0, t1)."""
        self._extend_to(t1_ns)
        return [(i + 1, s, d) for i, (s, d) in enumerate(self._blinks) if t0_ns <= s < t1_ns]

    def openness(self, t_ns: int) -> float:
        self._extend_to(t_ns)
        for start, dur in self._blinks:
            if start <= t_ns < start + dur:
                t_close = dur * self.params.blink_close_fraction
                t = t_ns - start
                if t < t_close:
                    return 1.0 - t / t_close
                return (t - t_close) / (dur - t_close)
        return 1.0

    def blink_count(self, t_ns: int) -> int:
        self._extend_to(t_ns)
        return sum(1 for s, _ in self._blinks if s <= t_ns)

    def gaze(self, t_ns: int) -> GazeState:
        seg = self.segment_at(t_ns)
        lid = self.openness(t_ns)
        state = TrackingState.FIXATION if t_ns - seg.start_ns > 60_000_000 else TrackingState.SACCADE
        return GazeState(seg.point, lid, lid, 1.0, state, seg.target, self.blink_count(t_ns))

    def head(self, t_ns: int) -> HeadPose:
        p = self.params
        t = t_ns / S
        eyes = np.asarray(self.site.seat.eyes)
        right = np.cross(self.site.seat.facing, [0.0, 1.0, 0.0])
        pos = eyes + right * p.head_sway_m * math.sin(2 * math.pi * 0.13 * t) \
            + np.array([0.0, 0.4 * p.head_sway_m * math.sin(2 * math.pi * 0.21 * t), 0.0])
        yaw = math.radians(self.site.seat.yaw_deg + p.head_yaw_deg * math.sin(2 * math.pi * 0.09 * t))
        quat = (math.cos(yaw / 2), 0.0, math.sin(yaw / 2), 0.0)
        return HeadPose(_point(pos), quat)

    def blink_events(self, t0_ns: int, t1_ns: int, origin_ns: int) -> list[BlinkEvent]:
        """Blink events starting in [t0, t1), with start times on the clock whose 0 is origin_ns."""
        return [BlinkEvent(origin_ns + s, d, Eyes.BOTH, i) for i, s, d in self.blinks_between(t0_ns, t1_ns)]
