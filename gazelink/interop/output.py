"""What every bridge output implements; `gazelink.interop.bridge` drives them."""

from __future__ import annotations

from typing import Protocol

from gazelink.protocol.messages import BlinkEvent, GazeState, HeadPose


class Output(Protocol):
    name: str

    def gaze(self, gaze: GazeState, head: HeadPose, capture_local_ns: int) -> None:
        """A new gaze state, captured at `capture_local_ns` (this machine's monotonic clock)."""

    def blink(self, event: BlinkEvent, start_local_ns: int) -> None:
        """A blink event, its onset mapped to this machine's monotonic clock."""

    def tick(self, now_ns: int, live: bool) -> None:
        """Called often (every few ms): rate-paced sends, servers' requests. `live` is False
        while the stream is silent (a vanished sender): outputs then show the participant idle."""

    def close(self) -> None: ...


class Pacer:
    """Paces the outputs whose consumers want a steady rate (VMC, VRChat), with the least delay.

    `fresh()` says a new state (or blink) is there; `due(now)` whether to send now; `sent(now)`
    that it went. A new state goes out when it is first seen, if at least `1 - early` of a
    period has passed since the last send: a sample that arrives a little early (jitter) is not
    held back, as a fixed tick grid would hold it by up to a period. One seen sooner waits until
    a full period has passed, unless a newer one supersedes it first: that thins faster input.
    Sends are never closer than `1 - early` of a period (so at most 4/3 of the rate, for input
    up to that fast; faster input averages about the rate). An unchanged state is repeated every
    `repeat_s` (at least a period) as a keep-alive."""

    def __init__(self, rate_hz: float, early: float = 0.25, repeat_s: float = 0.1) -> None:
        if not 0.0 <= early < 1.0:
            raise ValueError("early must be 0 <= early < 1")
        self.period_ns = round(1e9 / rate_hz)
        self.min_gap_ns = round(self.period_ns * (1.0 - early))
        self.repeat_ns = max(self.period_ns, round(repeat_s * 1e9))
        self._last_ns: int | None = None
        self._fresh = False
        self._seen_ns: int | None = None  # when due() first saw the newest unsent state

    def fresh(self) -> None:
        self._fresh = True
        self._seen_ns = None  # the newest state is judged by when it is seen

    def due(self, now_ns: int) -> bool:
        if self._last_ns is None:
            return True
        gap = now_ns - self._last_ns
        if not self._fresh:
            return gap >= self.repeat_ns
        if self._seen_ns is None:
            self._seen_ns = now_ns
        return gap >= self.period_ns or self._seen_ns - self._last_ns >= self.min_gap_ns

    def sent(self, now_ns: int) -> None:
        self._last_ns = now_ns
        self._fresh = False
        self._seen_ns = None
