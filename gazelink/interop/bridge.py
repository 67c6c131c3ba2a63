"""The bridge loop: one gazelink site's stream in, the chosen outputs fed.

Frames are read as the receiver reads them (transport.Subscriber, codec.decode_frame); bad ones
are dropped, counted by their DecodeError code and logged without flooding. Capture times are
mapped to this machine's clock with the sender's clock server (transport.ClockClient). A stream
silent for `stale_after_ns` is not live: the outputs then show the participant idle.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable, Sequence

from gazelink.interop.output import Output
from gazelink.protocol import codec
from gazelink.protocol.clock import ClockOffsetEstimator
from gazelink.protocol.messages import BlinkEvent, GazeState, HeadPose
from gazelink.protocol.transport import ClockClient, Subscriber

log = logging.getLogger(__name__)
CLOCK_PROBE_NS = 250_000_000
STALE_AFTER_NS = 500_000_000  # as the receiver's animation (MotionParams.stale_after_ns)


class Bridge:
    def __init__(self, subscriber: Subscriber, site_id: str, outputs: Sequence[Output], default_head: HeadPose,
                 *, clock_client: ClockClient | None = None, clock: Callable[[], int] = time.monotonic_ns,
                 stale_after_ns: int = STALE_AFTER_NS) -> None:
        self.sub = subscriber
        self.site_id = site_id
        self.outputs = list(outputs)
        self.head = default_head
        self.clock_client = clock_client
        self.offset = ClockOffsetEstimator()
        self._clock = clock
        self._stale_after = stale_after_ns
        self._next_probe = 0
        self.last_gaze_ns: int | None = None
        self.dropped: Counter[str] = Counter()
        self.gaze_in = 0
        self.blinks_in = 0

    def to_local(self, capture_ns: int) -> int:
        return round(self.offset.to_local_ns(capture_ns))

    def live(self, now_ns: int) -> bool:
        return self.last_gaze_ns is not None and now_ns - self.last_gaze_ns <= self._stale_after

    def _drop(self, exc: codec.DecodeError) -> None:
        self.dropped[exc.code] += 1
        total = sum(self.dropped.values())
        if total == 1 or total % 1000 == 0:
            log.warning("bridge: dropped a bad frame (%s; %d so far)", exc, total)

    def _probe(self, now_ns: int) -> None:
        if self.clock_client is None:
            return
        for sample in self.clock_client.collect(0):
            self.offset.add(sample)
        if now_ns >= self._next_probe:
            self.clock_client.probe()
            self._next_probe = now_ns + CLOCK_PROBE_NS

    def step(self, timeout_ms: int = 2) -> int:
        """Poll once (waiting at most `timeout_ms`), feed the outputs; returns frames handled."""
        handled = 0
        for item in self.sub.poll(timeout_ms):
            try:
                frame = codec.decode_frame(item.data)
            except codec.DecodeError as exc:
                self._drop(exc)
                continue
            if frame.site_id != self.site_id:
                continue
            body, capture = frame.packet.body, frame.packet.capture_ns
            if isinstance(body, HeadPose):
                self.head = body
            elif isinstance(body, GazeState):
                self.gaze_in += 1
                self.last_gaze_ns = item.recv_ns
                for out in self.outputs:
                    out.gaze(body, self.head, self.to_local(capture))
            elif isinstance(body, BlinkEvent):
                self.blinks_in += 1
                for out in self.outputs:
                    out.blink(body, self.to_local(body.start_ns))
            handled += 1
        now = self._clock()
        self._probe(now)
        live = self.live(now)
        for out in self.outputs:
            out.tick(now, live)
        return handled

    def stats(self) -> dict[str, object]:
        return {"site": self.site_id, "gaze_in": self.gaze_in, "blinks_in": self.blinks_in,
                "dropped": dict(self.dropped), "clock_offset_ns": self.offset.offset_ns,
                "outputs": [o.name for o in self.outputs]}

    def close(self) -> None:
        for out in self.outputs:
            out.close()
        self.sub.close()
        if self.clock_client is not None:
            self.clock_client.close()
