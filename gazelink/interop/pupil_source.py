"""Pupil Core as a gazelink sender source, over Pupil's Network API (Pupil Capture or Service).

Pupil Remote (REQ, default port 50020) gives the SUB port and Pupil time (`t`); a SUB socket then
takes `gaze.` (which eyes Pupil sees, by confidence), `surfaces.<name>` (gaze on a surface
defined on the display: its `norm_pos` has the origin at the bottom left) and `blinks` (onset
and offset, when Pupil's blink detector runs). Each gaze point becomes a `HidSample` in the
display frame — the HID tracker's sample type — so the HID estimator's fixation filter,
calibration profile and room resolution do the rest, as for any screen-based tracker.

Without a surface (`surface=None`) the gaze datum's own `norm_pos` is taken as normalised on the
display: right only for a scene camera that sees just the display; docs/interop.md says so.

Time: Pupil time minus ours is measured NTP-style with `t` round trips (the lowest-delay ones
win, protocol.clock), at the start and every `sync_every_s`; capture times are Pupil's
`timestamp` mapped back. Payloads with missing or non-finite fields are dropped and counted.
A Pupil that falls silent gives LOST samples; every `sync_every_s` we ask Pupil Remote for its
SUB port again and, once it answers (Pupil restarted), resubscribe and re-measure its clock.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from gazelink.errors import UserError
from gazelink.interop.mapping import DEFAULT_IPD_M
from gazelink.protocol.clock import ClockOffsetEstimator, ClockSample
from gazelink.protocol.messages import MAX_BLINK_NS, Eyes, point3
from gazelink.protocol.transport import MultipartSubscriber, RequestClient
from gazelink.sender.capture import HidSample

log = logging.getLogger(__name__)


class PupilSourceError(UserError, OSError):
    """Pupil Remote does not answer, or answers nonsense."""


@dataclass(frozen=True)
class PupilConfig:
    surface: str | None = "display"
    min_confidence: float = 0.6  # Pupil's own default threshold for usable gaze
    timeout_s: float = 0.1  # no gaze for this long: a LOST sample
    sync_every_s: float = 2.0
    request_timeout_ms: int = 1000

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError(f"Pupil min confidence {self.min_confidence}: expected 0..1")


def _number(d: dict[str, Any], key: str) -> float:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{key} is {v!r}")
    return float(v)


def _norm_pos(d: dict[str, Any]) -> tuple[float, float]:
    v = d["norm_pos"]
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise ValueError(f"norm_pos is {v!r}")
    x, y = (_number({"c": c}, "c") for c in v)
    return x, y


#: which eyes a gaze topic is about (Pupil's eye0 is the right eye, eye1 the left)
_TOPIC_EYES = {"01": (True, True), "0": (False, True), "1": (True, False)}


class PupilCapture:
    """`read()` gives the next HidSample, or None after `timeout_s` without gaze (LOST)."""

    def __init__(self, remote: str, display_size_m: tuple[float, float], eye_display: np.ndarray, *,
                 config: PupilConfig | None = None, ipd_m: float = DEFAULT_IPD_M,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.config = config or PupilConfig()
        self.remote_endpoint = remote
        self._w, self._h = display_size_m
        half = np.array([ipd_m / 2, 0.0, 0.0])  # display x is the viewer's right
        eye = np.asarray(eye_display, np.float64)
        self._eyes = (point3(eye - half), point3(eye + half))
        self._clock = clock
        self.offset = ClockOffsetEstimator()
        self.remote = RequestClient(remote)
        port = self._ask("SUB_PORT")
        if port is None:
            self.remote.close()
            raise PupilSourceError(f"no Pupil Remote answers at {remote} (is Pupil Capture or Service "
                                   "running, with the Pupil Remote plugin on?)")
        if not port.isdigit():
            self.remote.close()
            raise PupilSourceError(f"Pupil Remote at {remote} answered SUB_PORT with {port!r}")
        # b"blink" takes "blinks" and the "blink" of older Pupil versions
        self._topics = [b"gaze.", b"blink"] + ([f"surfaces.{self.config.surface}".encode()]
                                                if self.config.surface else [])
        self._host = remote.rpartition(":")[0]
        self._port = port
        self.sub = MultipartSubscriber(f"{self._host}:{port}", self._topics, clock=clock)
        for _ in range(8):
            self.sync()
        self._next_sync = clock() + int(self.config.sync_every_s * 1e9)
        self._last_message_ns = clock()
        self.reconnects = 0
        self._queue: deque[HidSample] = deque()
        self._present = (False, False)
        self._onset_ns: int | None = None
        self._blinks: list[tuple[Eyes, int, int]] = []
        self.samples = 0
        self.dropped: Counter[str] = Counter()
        self.blinks = 0

    def _ask(self, command: str, timeout_ms: int | None = None) -> str | None:
        reply = self.remote.request([command.encode()], timeout_ms or self.config.request_timeout_ms)
        return None if reply is None else reply[0].decode("utf-8", "replace")

    def sync(self) -> bool:
        """One `t` round trip into the offset estimate; False when Pupil did not answer."""
        t1 = self._clock()
        text = self._ask("t", timeout_ms=50 if self.offset.ready else None)
        t4 = self._clock()
        try:
            pupil_ns = round(float(text) * 1e9) if text is not None else None
        except ValueError:
            pupil_ns = None
        if pupil_ns is None:
            return False
        self.offset.add(ClockSample(t1, pupil_ns, pupil_ns, t4))
        return True

    def to_local(self, pupil_s: float) -> int:
        return round(self.offset.to_local_ns(round(pupil_s * 1e9)))

    def _drop(self, why: str, detail: str) -> None:
        self.dropped[why] += 1
        total = sum(self.dropped.values())
        if total == 1 or total % 1000 == 0:
            log.warning("pupil: dropped a message (%s: %s; %d so far)", why, detail, total)

    def _sample(self, t_ns: int, gaze: tuple[float, float] | None) -> None:
        left, right = self._present
        self._queue.append(HidSample(t_ns, gaze, self._eyes[0] if left else None, self._eyes[1] if right else None,
                                     None, tuple(self._blinks)))
        self._blinks = []

    def _display(self, norm: tuple[float, float]) -> tuple[float, float]:
        return ((norm[0] - 0.5) * self._w, (norm[1] - 0.5) * self._h)

    def _usable(self, datum: dict[str, Any]) -> bool:
        return _number(datum, "confidence") >= self.config.min_confidence

    def _handle(self, topic: str, d: dict[str, Any]) -> None:
        if topic.startswith("gaze."):
            eyes = _TOPIC_EYES.get(topic.rstrip(".").rpartition(".")[2])
            if eyes is None:
                raise ValueError(f"unknown gaze topic {topic!r}")
            ok = self._usable(d)
            norm, t = _norm_pos(d), _number(d, "timestamp")
            self._present = (eyes[0] and ok, eyes[1] and ok)
            if self.config.surface is None:
                self._sample(self.to_local(t), self._display(norm) if ok else None)
        elif topic == f"surfaces.{self.config.surface}":
            entries = d["gaze_on_surfaces"]
            if not isinstance(entries, list):
                raise ValueError("gaze_on_surfaces is not a list")
            for g in entries:
                norm, t, ok = _norm_pos(g), _number(g, "timestamp"), self._usable(g)
                self._sample(self.to_local(t), self._display(norm) if ok else None)
        elif topic in ("blinks", "blink"):
            kind, t = d["type"], self.to_local(_number(d, "timestamp"))
            if kind == "onset":
                self._onset_ns = t
            elif kind == "offset":
                if self._onset_ns is not None and 0 < t - self._onset_ns <= MAX_BLINK_NS:
                    self._blinks.append((Eyes.BOTH, self._onset_ns, t - self._onset_ns))
                    self.blinks += 1
                self._onset_ns = None
            else:
                raise ValueError(f"blink type {kind!r}")

    def _rejoin(self) -> None:
        """After a silence: Pupil may have restarted, with a new SUB port and a new clock. Ask
        again; if it answers, (re)subscribe where it says and measure its clock afresh."""
        port = self._ask("SUB_PORT", timeout_ms=50)
        if port is None or not port.isdigit():
            return
        if port != self._port:
            self.sub.close()
            self.sub = MultipartSubscriber(f"{self._host}:{port}", self._topics, clock=self._clock)
            self._port = port
            log.info("pupil: Pupil Remote answers again; its SUB port is now %s", port)
        self.offset = ClockOffsetEstimator()
        for _ in range(8):
            self.sync()
        self.reconnects += 1
        self._onset_ns = None

    def _fill(self, timeout_ms: int) -> None:
        for parts, _arrived in self.sub.poll(timeout_ms):
            self._last_message_ns = self._clock()
            if len(parts) < 2:
                self._drop("frames", f"{len(parts)} frames")
                continue
            topic = parts[0].decode("utf-8", "replace")
            try:
                d = msgpack.unpackb(parts[1], strict_map_key=False)
                if not isinstance(d, dict):
                    raise ValueError("payload is not a map")
                self._handle(topic, d)
            except (ValueError, KeyError, TypeError, msgpack.UnpackException) as exc:
                self._drop(topic, f"{type(exc).__name__} {exc}")

    def read(self) -> HidSample | None:
        now = self._clock()
        if now >= self._next_sync:
            if now - self._last_message_ns > self.config.sync_every_s * 1e9:
                self._rejoin()
            else:
                self.sync()
            self._next_sync = now + int(self.config.sync_every_s * 1e9)
        deadline = now + int(self.config.timeout_s * 1e9)
        while not self._queue:
            left = deadline - self._clock()
            if left <= 0:
                return None
            self._fill(max(1, left // 1_000_000))
        self.samples += 1
        return self._queue.popleft()

    def close(self) -> None:
        self.sub.close()
        self.remote.close()
