"""Where a sender's messages come from. Each source says when it next has something
(`next_time`) and hands over what is due (`take`); the send loop owns the clock."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import msgspec

from gazelink.errors import UserError
from gazelink.protocol import codec
from gazelink.protocol.messages import BlinkEvent, Body, GazeState, HeadPose, TrackingState
from gazelink.protocol.recording import RecordingError, RecordingReader
from gazelink.sender.replay_timing import Due, schedule
from gazelink.sender.synthetic import ScriptedParticipant

if TYPE_CHECKING:  # the camera and HID pipelines; --synthetic and --replay don't load them
    from gazelink.sender.capture import FrameSource, HidGazeCapture
    from gazelink.sender.estimator import FrameResult, GazeEstimator, HidEstimator


class Source(Protocol):
    def next_time(self) -> int | None:
        """Monotonic ns at which the next message is due; None when the source is finished."""

    def take(self, now_ns: int) -> Sequence[Body | Stamped]:
        """The messages due by `now_ns` (a `Stamped` one carries its own capture time)."""

    def idle(self) -> None:
        """Called once the messages `take` gave are out: work for the next ones that can be done
        before they are due (off the path from a camera frame to its published sample)."""


class WrappedSource:
    """A source that hands on another's messages, doing something of its own around each take
    (subclasses override `take`); its counters (frames, lost, ...) are the wrapped source's."""

    def __init__(self, source: Source) -> None:
        self._source = source

    def next_time(self) -> int | None:
        return self._source.next_time()

    def take(self, now_ns: int) -> Sequence[Body | Stamped]:
        return self._source.take(now_ns)

    def idle(self) -> None:
        self._source.idle()

    def close(self) -> None:
        close = getattr(self._source, "close", None)
        if close is not None:
            close()

    def __getattr__(self, name: str) -> object:
        return getattr(self._source, name)


class ReplayError(UserError, ValueError):
    """A recording with nothing to replay as asked: no gaze from that site, or several sites to choose from."""


class SyntheticSource:
    """The scripted participant, sampled at `rate_hz`."""

    def __init__(self, participant: ScriptedParticipant, start_ns: int, rate_hz: float) -> None:
        if not 1 <= rate_hz <= 1000:
            raise ValueError("rate must be 1..1000 Hz")
        self._p = participant
        self._start = start_ns
        self._period = int(1e9 / rate_hz)
        self._tick = 0
        self._last_t = -1

    def next_time(self) -> int:
        return self._start + self._tick * self._period

    def take(self, now_ns: int) -> list[Body]:
        t = now_ns - self._start
        # skip ticks we were too late for instead of bursting to catch up
        self._tick = max(self._tick + 1, t // self._period + 1)
        out: list[Body] = list(self._p.blink_events(self._last_t + 1, t + 1, self._start))
        self._last_t = t
        out += [self._p.gaze(t), self._p.head(t)]
        return out

    def idle(self) -> None:
        pass  # nothing to do ahead


@dataclass(frozen=True)
class _Timed:
    at_ns: int  # recording time of the original capture
    body: Body


def _captured_at(item: _Timed) -> int:
    return item.at_ns


class ReplaySource:
    """Replays one site's gaze, blink and head messages from a recording, keeping their
    original spacing by capture time (scaled by `speed`; looping as `gazelink replay` does:
    sender.replay_timing). Blink start times keep their offset from capture."""

    def __init__(self, path: str | Path, start_ns: int, *, site_id: str | None = None,
                 speed: float = 1.0, loop: bool = False) -> None:
        if speed <= 0:
            raise ValueError("speed must be > 0")
        reader = RecordingReader(path)
        items: list[_Timed] = []
        sites: dict[str, int] = {}
        self.stopped_early: RecordingError | None = None
        try:
            for rec in reader:
                try:
                    frame = codec.decode_frame(rec.payload)
                except codec.DecodeError:
                    continue  # recorded as received, including garbage; not ours to replay
                sites[frame.site_id] = sites.get(frame.site_id, 0) + 1
                if site_id is None or frame.site_id == site_id:
                    body = frame.packet.body
                    if isinstance(body, GazeState | HeadPose | BlinkEvent):
                        items.append(_Timed(frame.packet.capture_ns, body))
        except RecordingError as exc:
            self.stopped_early = exc  # replay what was good; the caller reports where it stopped
        if site_id is None and len(sites) > 1:
            raise ReplayError(f"{path}: holds sites {', '.join(sorted(sites))}; choose one with --replay-site")
        if not items:
            raise ReplayError(f"{path}: no gaze messages" + (f" from site {site_id!r}" if site_id else ""))
        items.sort(key=_captured_at)
        self._due = schedule(lambda: items, start_ns, _captured_at, speed=speed, loop=loop)
        self._next: Due[_Timed] | None = next(self._due, None)

    def next_time(self) -> int | None:
        return None if self._next is None else self._next.at_ns

    def take(self, now_ns: int) -> list[Body]:
        out: list[Body] = []
        while self._next is not None and self._next.at_ns <= now_ns:
            item = self._next.item
            body = item.body
            if isinstance(body, BlinkEvent):
                shift = self._next.at_ns - item.at_ns
                body = msgspec.structs.replace(body, start_ns=max(0, body.start_ns + shift))
            out.append(body)
            self._next = next(self._due, None)
        return out

    def idle(self) -> None:
        pass  # nothing to do ahead


@dataclass(frozen=True)
class Stamped:
    """A message with its own capture time (a camera frame's), not the send time."""

    body: Body
    capture_ns: int


class EstimatorSource:
    """Frames from a capture source through the estimator: every frame gives the gaze state
    (LOST too, so receivers see the participant idle), its blink events and the head pose,
    stamped with the frame's capture time.

    `capture` is a sender.capture FrameSource; a video file in real time says when its next
    frame is due (the send loop waits for it, answering clock probes); a camera's `read` blocks
    until the next frame arrives.

    Warm-up (`warm_up_ns` > 0): `warm_up_ns` before the next frame is expected — a real-time
    video's due time, a camera's last frame plus one period (the shorter of its nominal and its
    last measured one, so that an early warm-up is the worst case, never a late one) —
    `GazeEstimator.warm_up` wakes the inference threads, so the frame does not find them
    asleep and their caches cold. Not for a video read as fast as possible. Where the due time is
    exact (a real-time video), the warm-up is a `take` of its own that hands over nothing: the
    loop then waits for the frame's due time answering clock probes (a camera's frame is read
    right after its warm-up: its arrival is only expected, and a late read would age it)."""

    def __init__(self, capture: FrameSource, estimator: GazeEstimator, clock: Callable[[], int],
                 warm_up_ns: int = 0) -> None:
        if warm_up_ns < 0:
            raise ValueError("warm-up must be at least 0")
        self.capture = capture
        self.estimator = estimator
        self.warm_up_ns = warm_up_ns
        self._clock = clock
        self._ended = False
        self._last_ns: int | None = None
        self._interval_ns: int | None = None
        self.frames = 0
        self.lost = 0
        self.warm_ups = 0
        self._warmed_for: int | None = None  # the expected time the last warm-up was for
        self.last: FrameResult | None = None

    def _video_due(self) -> int | None:
        """A real-time video's next due time; None for a camera or a video read as fast as possible."""
        due = getattr(self.capture, "due_ns", None)
        return int(due()) if due is not None and getattr(self.capture, "realtime", False) else None

    def expected_ns(self) -> int | None:
        """When the next frame should arrive; None for a video read as fast as possible, or a
        camera before its first frame."""
        if (due := self._video_due()) is not None:
            return due
        if hasattr(self.capture, "due_ns") or self._last_ns is None:
            return None
        period = round(1e9 / self.capture.fps)
        if self._interval_ns is not None:
            period = min(period, self._interval_ns)
        return self._last_ns + period

    def next_time(self) -> int | None:
        if self._ended:
            return None
        if self.warm_up_ns > 0 and (expected := self.expected_ns()) is not None and self._warmed_for != expected:
            return expected - self.warm_up_ns
        if (due := self._video_due()) is not None:
            return due
        return self._clock()

    def take(self, now_ns: int) -> list[Body | Stamped]:
        if self.warm_up_ns > 0 and (expected := self.expected_ns()) is not None and now_ns < expected \
                and self._warmed_for != expected:
            self.estimator.warm_up()
            self.warm_ups += 1
            self._warmed_for = expected
            if self._video_due() is not None:
                return []  # the frame is due at `expected`: the loop waits for it, answering probes
        got = self.capture.read()  # a real-time video sleeps until its frame is due
        if got is None:
            self._ended = True
            return []
        if self._last_ns is not None:
            self._interval_ns = got.t_ns - self._last_ns
        self._last_ns = got.t_ns
        result = self.estimator.process(got.frame, got.t_ns)
        self.frames += 1
        self.lost += result.gaze.tracking == TrackingState.LOST
        self.last = result
        return [Stamped(m, got.t_ns) for m in result.messages]

    def idle(self) -> None:
        self.estimator.idle()  # the face mesh's periodic refresh, between frames
        prefetch = getattr(self.capture, "prefetch", None)
        if prefetch is not None:
            prefetch()  # a video's next frame decoded now, not once it is due (VideoCapture.prefetch)

    def close(self) -> None:
        self.capture.close()


class HidSource:
    """A HID eye tracker's samples through the HID estimator; a silent tracker gives LOST states
    (at the read timeout's pace), so the stream never stops."""

    def __init__(self, capture: HidGazeCapture, estimator: HidEstimator, clock: Callable[[], int]) -> None:
        self.capture = capture
        self.estimator = estimator
        self._clock = clock
        self.frames = 0
        self.lost = 0

    def next_time(self) -> int:
        return self._clock()

    def take(self, now_ns: int) -> list[Body | Stamped]:
        sample = self.capture.read()
        t = sample.t_ns if sample is not None else self._clock()
        result = self.estimator.process(sample, t)
        self.frames += 1
        self.lost += result.gaze.tracking == TrackingState.LOST
        return [Stamped(m, t) for m in result.messages]

    def idle(self) -> None:
        pass  # nothing to do ahead

    def close(self) -> None:
        self.capture.close()
