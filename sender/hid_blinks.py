"""Blinks and winks from a HID eye tracker's eye positions dropping out (pure, injected times).

Not the camera pipeline's lid-based detector (sender.blinks.BlinkDetector): a tracker reports no
lids, only whether it sees each eye."""

from __future__ import annotations

from dataclasses import dataclass

from gazelink.protocol.messages import Eyes


@dataclass(frozen=True)
class EyeEvent:
    """A blink (eyes BOTH) or a wink (LEFT / RIGHT): when the eyes went and for how long."""

    eyes: Eyes
    start_ns: int
    duration_ns: int


class DropoutBlinkDetector:
    """Blinks and winks from the eye positions dropping out, on injected times (ns).

    A dropout episode runs from the first sample with an eye missing to the first sample with
    both eyes back. Both eyes missing, having gone within `together_ns` of each other, for
    `min_ns`..`max_ns`: a blink. One eye alone for that long, the other tracked throughout: a
    wink. Shorter is tracking noise; longer is eyes closed or the user gone (see `lost`).
    Trackers that stop sending while they see no eyes are handled by `max_gap_ns`: a longer gap
    between samples counts as both eyes missing from the first sample that should have come.
    Events are known, and returned, when the eyes come back.
    """

    def __init__(self, *, min_ns: int = 50_000_000, max_ns: int = 500_000_000,
                 together_ns: int = 40_000_000, max_gap_ns: int | None = None) -> None:
        if not 0 < min_ns <= max_ns:
            raise ValueError("need 0 < min_ns <= max_ns")
        if max_gap_ns is not None and max_gap_ns <= 0:
            raise ValueError("max_gap_ns must be > 0")
        self.min_ns, self.max_ns, self.together_ns, self.max_gap_ns = min_ns, max_ns, together_ns, max_gap_ns
        self._prev_t: int | None = None
        self._period: int | None = None
        self._missing: dict[Eyes, int | None] = {Eyes.LEFT: None, Eyes.RIGHT: None}
        self._first_missing: dict[Eyes, int] = {}
        self._episode_start: int | None = None
        self._both_seen = False
        self.too_short = 0
        self.too_long = 0
        self.unpaired = 0  # both eyes went, but not together: neither blink nor wink

    @property
    def closing_since(self) -> int | None:
        """When both eyes went missing, while they still are (lids may be drawn closed now)."""
        left, right = self._missing[Eyes.LEFT], self._missing[Eyes.RIGHT]
        return max(left, right) if left is not None and right is not None else None

    def lost(self, now_ns: int) -> bool:
        """Both eyes gone for longer than a blink: eyes closed or nobody there."""
        since = self.closing_since
        if since is None and self._prev_t is not None and self.max_gap_ns is not None \
                and now_ns - self._prev_t > self.max_gap_ns:
            since = self._prev_t + (self._period or 0)
        return since is not None and now_ns - since > self.max_ns

    def update(self, t_ns: int, left: bool, right: bool) -> list[EyeEvent]:
        """One sample at `t_ns`: whether each eye's position is present."""
        if self._prev_t is not None and t_ns <= self._prev_t:
            return []  # a repeated or reordered sample says nothing new
        events: list[EyeEvent] = []
        if self._prev_t is not None:
            gap = t_ns - self._prev_t
            if self.max_gap_ns is not None and gap > self.max_gap_ns:
                events += self._observe(self._prev_t + min(self._period or gap, gap), False, False)
            else:
                self._period = gap
        self._prev_t = t_ns
        events += self._observe(t_ns, left, right)
        return events

    def _observe(self, t: int, left: bool, right: bool) -> list[EyeEvent]:
        for eye, present in ((Eyes.LEFT, left), (Eyes.RIGHT, right)):
            if not present and self._missing[eye] is None:
                self._missing[eye] = t
                self._first_missing.setdefault(eye, t)
                if self._episode_start is None:
                    self._episode_start = t
            elif present:
                self._missing[eye] = None
        if self._missing[Eyes.LEFT] is not None and self._missing[Eyes.RIGHT] is not None:
            self._both_seen = True
        if self._episode_start is None or not (left and right):
            return []
        return self._end_episode(t)

    def _end_episode(self, t: int) -> list[EyeEvent]:
        start, gone, both = self._episode_start or 0, dict(self._first_missing), self._both_seen
        self._episode_start, self._first_missing, self._both_seen = None, {}, False
        duration = t - start
        if len(gone) == 2:
            if not both or abs(gone[Eyes.LEFT] - gone[Eyes.RIGHT]) > self.together_ns:
                self.unpaired += 1
                return []
            eyes = Eyes.BOTH
        else:
            (eyes,) = gone
        if duration < self.min_ns:
            self.too_short += 1
            return []
        if duration > self.max_ns:
            self.too_long += 1
            return []
        return [EyeEvent(eyes, start, duration)]
