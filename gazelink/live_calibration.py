"""Calibrating inside a meeting: the c key of a `join` window.

The nine targets of `gazelink calibrate` are shown one after another in the meeting's own window
(a red dot over the scene, on the screen plane where the target is), while the site's own
estimator keeps running on the send thread and its uncalibrated gaze is collected. At the last
target's end the same fit as `gazelink calibrate` runs (receive thread); the profile is handed to
the send thread, which gives it to the estimator before its next frame, and it is saved so that
the next session can start with `--profile FILE`.

Sender and receiver never import each other: like gazelink.meeting, this module sits above both.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from gazelink.protocol.layout import SessionLayout
from gazelink.protocol.messages import Body
from gazelink.receiver.keys import hint
from gazelink.sender.calibration import (
    CalibrationError,
    CalibrationTarget,
    Collector,
    Profile,
    fit_profile,
    save_profile,
    standard_grid,
)
from gazelink.sender.sources import Source, Stamped, WrappedSource

if TYPE_CHECKING:
    from gazelink.receiver.loop import ReceiverLoop
    from gazelink.receiver.render import Renderer

log = logging.getLogger("gazelink.join")

#: How long the outcome stays in the overlay after the fit.
RESULT_SHOWN_NS = 6_000_000_000
DOT_RADIUS_PX = 7


class Calibrated(Protocol):
    """An estimator that takes a profile while running (sender.estimator.GazeEstimator)."""

    def set_profile(self, profile: Profile | None) -> None: ...


def target_pixel(target: CalibrationTarget, display_width: float, display_height: float,
                 frame_width: int, frame_height: int) -> tuple[int, int]:
    """Where a target (display frame: metres from the display's centre, x right, y up) is in a
    mono frame, which spans the display exactly (the off-axis view)."""
    x = (target.x / display_width + 0.5) * frame_width
    y = (0.5 - target.y / display_height) * frame_height
    return round(x), round(y)


def dot_image(radius: int = DOT_RADIUS_PX) -> np.ndarray:
    """A red disc with a white centre (straight-alpha RGBA), anti-aliased at its rim."""
    size = 2 * radius + 1
    yy, xx = np.mgrid[:size, :size] - radius
    r = np.hypot(xx, yy)
    img = np.zeros((size, size, 4), np.uint8)
    img[..., :3] = (235, 45, 35)
    img[r <= radius * 0.3, :3] = 255
    img[..., 3] = (np.clip(radius + 0.5 - r, 0.0, 1.0) * 255).astype(np.uint8)
    return img


class LiveCalibration:
    """One site's calibration in its meeting window. `start` (the key, receive thread), `collect`
    (each estimated frame, send thread), `draw` (each drawn frame, receive thread), `apply`
    (before each frame, send thread)."""

    def __init__(self, layout: SessionLayout, site_id: str, estimator: Calibrated | None, clock: Callable[[], int],
                 save_to: Path, *, dwell_s: float = 2.0, settle_s: float = 0.6) -> None:
        self.site = layout.site(site_id)
        self.estimator = estimator
        self.targets = standard_grid(self.site.display.width, self.site.display.height, dwell_s=dwell_s,
                                     settle_s=settle_s)
        self._clock = clock
        self.save_to = save_to
        self._lock = threading.Lock()
        self._samples: Collector | None = None  # set while targets are shown
        self._origin_ns = 0
        self._end_ns = 0
        self._pending: Profile | None = None
        self._result_until: int | None = None
        self.note: str | None = None
        self.profile: Profile | None = None
        self.error_deg: tuple[float, float] | None = None  # median error before, after (the fit's targets)
        self._dot = dot_image()

    @property
    def running(self) -> bool:
        with self._lock:
            return self._samples is not None

    def start(self) -> bool:
        """Show the targets from now; False (and a line saying why) where nothing can be calibrated."""
        if self.estimator is None:
            log.warning("calibrate: this source has no gaze estimator (synthetic or replayed); nothing to calibrate")
            self.note = "calibrate: nothing to calibrate with this source"
            return False
        now = self._clock()
        with self._lock:
            if self._samples is not None:
                return False  # already under way
            self._samples = Collector()
            self._origin_ns = now
            self._end_ns = now + int(max(t.end_s for t in self.targets.targets) * 1e9)
        log.info("calibrating: look at each red dot until it moves (%d targets)", len(self.targets.targets))
        return True

    def collect(self, t_ns: int, result: object) -> None:
        """One estimated frame (its capture time, the estimator's FrameResult)."""
        with self._lock:
            if self._samples is not None and self._origin_ns <= t_ns <= self._end_ns:
                self._samples.add(t_ns, result)

    def current(self, now_ns: int) -> tuple[int, CalibrationTarget] | None:
        """The target shown at `now_ns` (and its number), if any."""
        t_s = (now_ns - self._origin_ns) / 1e9
        for k, target in enumerate(self.targets.targets):
            if target.start_s <= t_s < target.end_s:
                return k, target
        return None

    def draw(self, renderer: Renderer, now_ns: int) -> None:
        """The receive loop's `on_drawn`: the target over the frame while running; the fit at the end."""
        if self._result_until is not None and now_ns >= self._result_until:
            self.note, self._result_until = None, None
        if not self.running:
            return
        if now_ns >= self._end_ns:
            self._finish(now_ns)
            return
        shown = self.current(now_ns)
        if shown is None:
            return
        k, target = shown
        self.note = f"calibrating: look at the red dot ({k + 1} of {len(self.targets.targets)})"
        x, y = target_pixel(target, self.targets.display_width, self.targets.display_height,
                            renderer.width, renderer.height)
        r = DOT_RADIUS_PX
        renderer.draw_overlay(self._dot, x - r, y - r, 1, layer="calibration")

    def _finish(self, now_ns: int) -> None:
        with self._lock:
            samples, self._samples = self._samples, None
        assert samples is not None
        self._result_until = now_ns + RESULT_SHOWN_NS
        try:
            profile, report = fit_profile(self.targets, samples, self._origin_ns, "live", self.site)
        except CalibrationError as exc:
            log.warning("calibration failed: %s", exc)
            self.note = "calibration failed: look at each dot, face in view (c: again)"
            return
        before = float(np.median(report["error_before_deg"]))
        after = float(np.median(report["error_after_deg"]))
        self.profile, self.error_deg = profile, (before, after)
        with self._lock:
            self._pending = profile
        self.save_to.parent.mkdir(parents=True, exist_ok=True)
        save_profile(self.save_to, profile)
        log.info("calibrated on %d of %d targets: median error %.1f° -> %.1f° (saved to %s: --profile %s next "
                 "time)", report["targets_used"], report["targets"], before, after, self.save_to, self.save_to)
        self.note = f"calibrated: {before:.1f} -> {after:.1f} deg"

    def apply(self) -> None:
        """Send thread, before the source's next frame: a new profile to the estimator."""
        with self._lock:
            profile, self._pending = self._pending, None
        if profile is not None and self.estimator is not None:
            self.estimator.set_profile(profile)

    def attach(self, loop: ReceiverLoop) -> None:
        """Draw over `loop`'s frames and tell its overlay how it goes (and that c calibrates)."""
        loop.overlay.hint = hint()

        def on_drawn(renderer: Renderer, now_ns: int) -> None:
            self.draw(renderer, now_ns)
            loop.note = self.note

        loop.on_drawn = on_drawn


class CalibratingSource(WrappedSource):
    """A send loop's source whose estimated frames also go to a live calibration, and which hands
    a new profile to the estimator before each take (the send thread)."""

    def __init__(self, source: Source, calibration: LiveCalibration) -> None:
        super().__init__(source)
        self._calibration = calibration

    def take(self, now_ns: int) -> Sequence[Body | Stamped]:
        self._calibration.apply()
        items = self._source.take(now_ns)
        last = getattr(self._source, "last", None)  # the estimator's FrameResult of this take
        stamped = [i for i in items if isinstance(i, Stamped)]
        if last is not None and stamped and self._calibration.running:
            self._calibration.collect(stamped[0].capture_ns, last)
        return items

