"""Any LSL gaze stream (Tobii, EyeLink, a Pupil LSL relay …) as a gazelink sender source.

The stream is resolved by name, else by type; a channel map (`ChannelMap`, from a TOML file)
says which channels hold the gaze point on the display — combined (`x`, `y`) or per eye
(`left_x` … `right_y`, averaged over the valid eyes) — and their validity. A channel is named
by its label in the stream's XDF description or by its 0-based index. Units: `normalized`
(0..1), `pixels` (with `screen_px`) or `m`; origin `top-left` (Tobii's, most screen trackers'),
`bottom-left` (Pupil's) or `center`. A NaN or infinite coordinate, or a validity channel saying
invalid, marks that eye missing: blinks are then found from the dropouts (the HID tracker's
DropoutBlinkDetector), and the samples become `HidSample`s in the display frame for the HID estimator.

Time: each sample's LSL timestamp plus the inlet's time correction is this machine's LSL clock,
then mapped to the monotonic clock (both are steady clocks; their difference is measured).
"""

from __future__ import annotations

import logging
import math
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import pylsl
from pylsl.util import LostError
from pylsl.util import TimeoutError as LslTimeout

from gazelink.errors import UserError
from gazelink.interop.lsl import lsl_minus_monotonic_s
from gazelink.interop.mapping import DEFAULT_IPD_M
from gazelink.protocol.messages import point3
from gazelink.sender.capture import HidSample
from gazelink.sender.hid_blinks import DropoutBlinkDetector

log = logging.getLogger(__name__)
UNITS = ("normalized", "pixels", "m")
ORIGINS = ("top-left", "bottom-left", "center")
Ref = str | int


class LslSourceError(UserError, OSError):
    """No such stream, or a stream the channel map does not fit."""


@dataclass(frozen=True)
class ChannelMap:
    x: Ref | None = 0
    y: Ref | None = 1
    left_x: Ref | None = None
    left_y: Ref | None = None
    right_x: Ref | None = None
    right_y: Ref | None = None
    valid: Ref | None = None
    left_valid: Ref | None = None
    right_valid: Ref | None = None
    valid_when: str = "nonzero"  # or "zero" (some trackers send 0 for valid)
    units: str = "normalized"
    origin: str = "top-left"
    screen_px: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        per_eye = [self.left_x, self.left_y, self.right_x, self.right_y]
        if any(v is not None for v in per_eye):
            if None in per_eye:
                raise LslSourceError("channel map: per-eye gaze needs all of left_x, left_y, right_x, right_y")
        elif self.x is None or self.y is None:
            raise LslSourceError("channel map: name x and y (combined gaze) or left_x … right_y (per eye)")
        if self.units not in UNITS:
            raise LslSourceError(f"channel map: units {self.units!r}: expected one of {', '.join(UNITS)}")
        if self.origin not in ORIGINS:
            raise LslSourceError(f"channel map: origin {self.origin!r}: expected one of {', '.join(ORIGINS)}")
        if self.valid_when not in ("nonzero", "zero"):
            raise LslSourceError(f"channel map: valid_when {self.valid_when!r}: expected nonzero or zero")
        if self.units == "pixels" and (self.screen_px is None or min(self.screen_px) <= 0):
            raise LslSourceError("channel map: units = \"pixels\" needs screen_px = [WIDTH, HEIGHT]")

    @property
    def per_eye(self) -> bool:
        return self.left_x is not None

    @classmethod
    def load(cls, path: str | Path) -> ChannelMap:
        try:
            doc = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise LslSourceError(f"{path}: cannot read the channel map: {exc}") from None
        table = doc.get("lsl", doc)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise LslSourceError(f"{path}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        values = dict(table)
        if "screen_px" in values:
            values["screen_px"] = tuple(values["screen_px"])
        for key in ("x", "y"):  # a per-eye map need not clear the combined defaults
            if any(k in values for k in ("left_x", "right_x")) and key not in values:
                values[key] = None
        try:
            return cls(**values)
        except (TypeError, ValueError) as exc:
            raise LslSourceError(f"{path}: {exc}") from None


def channel_labels(info: pylsl.StreamInfo) -> list[str]:
    labels = []
    ch = info.desc().child("channels").child("channel")
    while not ch.empty():
        labels.append(ch.child_value("label"))
        ch = ch.next_sibling()
    return labels


def resolve(name_or_type: str, timeout_s: float = 5.0) -> pylsl.StreamInfo:
    for prop in ("name", "type"):
        found = pylsl.resolve_byprop(prop, name_or_type, 1, timeout_s if prop == "name" else 1.0)
        if found:
            return found[0]
    raise LslSourceError(f"no LSL stream named or typed {name_or_type!r} found in {timeout_s:g} s")


class LslGazeCapture:
    """`read()` gives the next HidSample, or None after `timeout_s` without a sample (LOST)."""

    def __init__(self, info: pylsl.StreamInfo, channel_map: ChannelMap, display_size_m: tuple[float, float],
                 eye_display: np.ndarray, *, ipd_m: float = DEFAULT_IPD_M, timeout_s: float = 0.1,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.map = channel_map
        self._w, self._h = display_size_m
        self._timeout_s = timeout_s
        self._clock = clock
        if info.channel_format() in (pylsl.cf_string,):
            raise LslSourceError(f"LSL stream {info.name()!r} carries strings, not gaze numbers")
        self.inlet = pylsl.StreamInlet(info, max_buflen=5, recover=True)
        try:
            full = self.inlet.info(5.0)
            self.inlet.open_stream(5.0)
        except (LslTimeout, LostError) as exc:
            raise LslSourceError(f"LSL stream {info.name()!r} went away while connecting ({exc})") from None
        self.name = full.name()
        labels = channel_labels(full)
        count = full.channel_count()
        self._idx = {f.name: self._index(getattr(channel_map, f.name), labels, count, f.name)
                     for f in fields(ChannelMap) if f.name in
                     ("x", "y", "left_x", "left_y", "right_x", "right_y", "valid", "left_valid", "right_valid")
                     and getattr(channel_map, f.name) is not None}
        log.info("lsl: reading %r (type %s, %d channels at %g Hz; labels: %s)", self.name, full.type(), count,
                 full.nominal_srate(), ", ".join(labels) or "none")
        half = np.array([ipd_m / 2, 0.0, 0.0])
        eye = np.asarray(eye_display, np.float64)
        self._eyes = (point3(eye - half), point3(eye + half))
        self._blinks = DropoutBlinkDetector()
        self._lsl_minus_mono = lsl_minus_monotonic_s()
        self._correction = 0.0
        self._next_correction = 0
        self.samples = 0
        self.invalid = 0
        self.blinks = 0

    def _index(self, ref: Ref, labels: list[str], count: int, what: str) -> int:
        if isinstance(ref, int) and not isinstance(ref, bool):
            if not 0 <= ref < count:
                raise LslSourceError(f"channel map: {what} = {ref}, but the stream has {count} channels "
                                     f"(0..{count - 1})")
            return ref
        if isinstance(ref, str) and ref in labels:
            return labels.index(ref)
        raise LslSourceError(f"channel map: {what} = {ref!r} is not a channel of the stream "
                             f"(its labels: {', '.join(labels) or 'none given'})")

    def _valid(self, sample: list[float], key: str) -> bool:
        if key not in self._idx:
            return True
        v = sample[self._idx[key]]
        return math.isfinite(v) and ((v != 0) == (self.map.valid_when == "nonzero"))

    def _point(self, sample: list[float], kx: str, ky: str) -> tuple[float, float] | None:
        x, y = sample[self._idx[kx]], sample[self._idx[ky]]
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        m = self.map
        if m.units == "pixels":
            assert m.screen_px is not None
            x, y = x / m.screen_px[0], y / m.screen_px[1]
        if m.units in ("normalized", "pixels"):
            if m.origin == "center":
                x, y = x * self._w, y * self._h
            else:
                x, y = (x - 0.5) * self._w, ((0.5 - y) if m.origin == "top-left" else (y - 0.5)) * self._h
        elif m.origin == "top-left":
            x, y = x - self._w / 2, self._h / 2 - y
        elif m.origin == "bottom-left":
            x, y = x - self._w / 2, y - self._h / 2
        return (x, y)

    def to_local(self, lsl_ts: float) -> int:
        return round((lsl_ts + self._correction - self._lsl_minus_mono) * 1e9)

    def convert(self, sample: list[float], lsl_ts: float) -> HidSample:
        t = self.to_local(lsl_ts)
        both = self._valid(sample, "valid")
        if self.map.per_eye:
            left = self._point(sample, "left_x", "left_y") if both and self._valid(sample, "left_valid") else None
            right = self._point(sample, "right_x", "right_y") if both and self._valid(sample, "right_valid") else None
            points = [p for p in (left, right) if p is not None]
            gaze = None
            if points:
                gx, gy = np.mean(points, axis=0)
                gaze = (float(gx), float(gy))
            present = (left is not None, right is not None)
        else:
            gaze = self._point(sample, "x", "y") if both else None
            present = (gaze is not None and self._valid(sample, "left_valid"),
                       gaze is not None and self._valid(sample, "right_valid"))
        self.invalid += not any(present)
        events = self._blinks.update(t, *present)
        self.blinks += len(events)
        return HidSample(t, gaze if any(present) else None,
                         self._eyes[0] if present[0] else None, self._eyes[1] if present[1] else None, None,
                         tuple((e.eyes, e.start_ns, e.duration_ns) for e in events))

    def read(self) -> HidSample | None:
        now = self._clock()
        if now >= self._next_correction:
            try:
                self._correction = self.inlet.time_correction(timeout=0.05)
            except (LslTimeout, LostError):
                pass  # the outlet is gone for now; keep the last correction
            self._next_correction = now + 5_000_000_000
        try:
            sample, ts = self.inlet.pull_sample(timeout=self._timeout_s)
        except LostError:
            return None  # recover=True re-resolves; until then, LOST
        if sample is None:
            return None
        self.samples += 1
        return self.convert(sample, ts)

    def close(self) -> None:
        self.inlet.close_stream()
