"""A USB HID eye tracker (usage page 0x12, "Eye and Head Trackers", HUTRR74) as a sender source.

Layers, each testable alone:
- `TrackingDataParser`: Tracking Data input report bytes → `TrackerSample` (pure);
- `read_capabilities` / `read_configuration` / `read_status`: the feature reports (pure);
- `BlinkDetector`: blinks and winks from the eyes' positions dropping out (pure, injected times);
- `SensorClock`: device sensor timestamps → host monotonic time;
- `HidTracker`: the device, through hidapi (`hid.device()` / `hid.enumerate()`).

Units on the page: positions and sizes in micrometres, the sensor timestamp in microseconds,
unless a field declares its own Unit / Unit Exponent (then that wins). The device frame, as
Microsoft's reference implementation and tools use it: x right and y down from the top-left
corner of the calibrated screen, z from the screen plane towards the user. Samples come out in
gazelink's display frame: metres, origin at the screen centre, x right, y up, +z towards the viewer.
"""

from __future__ import annotations

import enum
import logging
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Protocol

from gazelink.errors import UserError
from gazelink.protocol.messages import Eyes
from gazelink.sender.hid_descriptor import (
    DecodedReport,
    DescriptorError,
    Field,
    ReportDescriptor,
    ReportKind,
    ReportLayout,
    ReportMismatch,
    decode_payload,
    encode_payload,
    parse_descriptor,
    unit_dimensions,
)

log = logging.getLogger("gazelink.send.hid")

EYE_HEAD_TRACKERS_PAGE = 0x12
MICROMETRE = 1e-6  # the page's unit of length, in metres


class Usage(enum.IntEnum):
    """Usage ids on page 0x12 (HID Usage Tables, from HUTRR74)."""

    EYE_TRACKER = 0x0001
    HEAD_TRACKER = 0x0002
    TRACKING_DATA = 0x0010
    CAPABILITIES = 0x0011
    CONFIGURATION = 0x0012
    STATUS = 0x0013
    CONTROL = 0x0014
    SENSOR_TIMESTAMP = 0x0020
    POSITION_X = 0x0021
    POSITION_Y = 0x0022
    POSITION_Z = 0x0023
    GAZE_POINT = 0x0024
    LEFT_EYE_POSITION = 0x0025
    RIGHT_EYE_POSITION = 0x0026
    HEAD_POSITION = 0x0027
    HEAD_DIRECTION_POINT = 0x0028
    ROTATION_ABOUT_X_AXIS = 0x0029
    ROTATION_ABOUT_Y_AXIS = 0x002A
    ROTATION_ABOUT_Z_AXIS = 0x002B
    TRACKER_QUALITY = 0x0100
    MINIMUM_TRACKING_DISTANCE = 0x0101
    OPTIMUM_TRACKING_DISTANCE = 0x0102
    MAXIMUM_TRACKING_DISTANCE = 0x0103
    MAXIMUM_SCREEN_PLANE_WIDTH = 0x0104
    MAXIMUM_SCREEN_PLANE_HEIGHT = 0x0105
    DISPLAY_MANUFACTURER_ID = 0x0200
    DISPLAY_PRODUCT_ID = 0x0201
    DISPLAY_SERIAL_NUMBER = 0x0202
    DISPLAY_MANUFACTURER_DATE = 0x0203
    CALIBRATED_SCREEN_WIDTH = 0x0204
    CALIBRATED_SCREEN_HEIGHT = 0x0205
    SAMPLING_FREQUENCY = 0x0300
    CONFIGURATION_STATUS = 0x0301
    DEVICE_MODE_REQUEST = 0x0400

    @property
    def extended(self) -> int:
        return EYE_HEAD_TRACKERS_PAGE << 16 | self.value


class ConfigurationStatus(enum.IntEnum):
    UNDEFINED = 0
    READY = 1
    CONFIGURING = 2
    SCREEN_SETUP_NEEDED = 3
    USER_CALIBRATION_NEEDED = 4


class ModeRequest(enum.IntFlag):
    """Device Mode Request bits, as Microsoft's reference implementation defines them."""

    GAZE_POINT = 1
    EYE_POSITION = 2
    HEAD_POSITION = 4


class HidTrackerError(UserError, OSError):
    """No usable eye tracker: not found, not openable, or not describing itself as one."""


Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ScreenSize:
    """The calibrated screen the gaze point and positions are relative to, metres."""

    width_m: float
    height_m: float

    def __post_init__(self) -> None:
        if not (0 < self.width_m < 100 and 0 < self.height_m < 100):
            raise ValueError(f"screen size {self.width_m} × {self.height_m} m is not plausible")


@dataclass(frozen=True)
class TrackerSample:
    """One Tracking Data report in the display frame (metres; origin at the screen centre, x
    right, y up, +z towards the viewer). A part is None when the device does not report it or
    marks it invalid (out of logical range, all zero, or an eye not in front of the screen)."""

    sensor_time_us: int | None  # the device's own clock
    gaze: tuple[float, float] | None  # where the gaze meets the screen plane
    left_eye: Vec3 | None
    right_eye: Vec3 | None
    head: Vec3 | None


@dataclass(frozen=True)
class Capabilities:
    tracker_quality: int | None
    min_distance_m: float | None
    optimum_distance_m: float | None
    max_distance_m: float | None
    max_screen_width_m: float | None
    max_screen_height_m: float | None


@dataclass(frozen=True)
class Configuration:
    display_manufacturer_id: int | None
    display_product_id: int | None
    display_serial_number: int | None
    display_manufacturer_date: int | None
    calibrated_width_m: float | None
    calibrated_height_m: float | None

    @property
    def screen(self) -> ScreenSize | None:
        w, h = self.calibrated_width_m, self.calibrated_height_m
        return ScreenSize(w, h) if w and h and w > 0 and h > 0 else None


@dataclass(frozen=True)
class Status:
    configuration_status: ConfigurationStatus | int | None
    sampling_frequency_hz: float | None


def _ext(usage: Usage) -> int:
    return usage.extended


def _length_m(f: Field, value: int) -> float:
    """A length field's value in metres: its declared unit when it declares a length, else µm."""
    if unit_dimensions(f.unit) == {"length": 1}:
        si = f.si_value(value)
        if si is not None:
            return si
    return value * MICROMETRE


def _scalar(report: DecodedReport, usage: Usage) -> int | None:
    """A single-value usage; several values with the same usage form one little-endian number
    (how descriptors that keep fields ≤ 32 bits carry a 64-bit timestamp)."""
    hits = report.find_all(_ext(usage))
    if not hits:
        return None
    if len(hits) == 1:
        return hits[0].value
    value = 0
    shift = 0
    for h in hits:
        value |= h.bits << shift
        shift += h.field.bit_size
    return value


def _length(report: DecodedReport, usage: Usage) -> float | None:
    v = report.find(_ext(usage))
    return None if v is None or not v.in_range else _length_m(v.field, v.value)


def _find_layout(descriptor: ReportDescriptor, kind: ReportKind, marks: Sequence[Usage]) -> ReportLayout | None:
    """The report that holds one of these usages (as a value or as an enclosing collection).
    Finding reports by content rather than by collection usage copes with descriptors that put
    them in unnamed logical collections, as Microsoft's reference descriptor does."""
    wanted = {_ext(u) for u in marks}
    for layout in descriptor.layouts(kind):
        for f in layout.fields:
            if wanted & set(f.usages) or wanted & set(f.collections):
                return layout
    return None


_TRACKING_MARKS = (Usage.SENSOR_TIMESTAMP, Usage.GAZE_POINT, Usage.LEFT_EYE_POSITION,
                   Usage.RIGHT_EYE_POSITION, Usage.HEAD_POSITION)
_CAPABILITY_MARKS = (Usage.TRACKER_QUALITY, Usage.MINIMUM_TRACKING_DISTANCE,
                     Usage.MAXIMUM_SCREEN_PLANE_WIDTH)
_CONFIGURATION_MARKS = (Usage.CALIBRATED_SCREEN_WIDTH, Usage.CALIBRATED_SCREEN_HEIGHT)
_STATUS_MARKS = (Usage.CONFIGURATION_STATUS, Usage.SAMPLING_FREQUENCY)
_CONTROL_MARKS = (Usage.DEVICE_MODE_REQUEST,)


def tracking_layout(descriptor: ReportDescriptor) -> ReportLayout:
    layout = _find_layout(descriptor, ReportKind.INPUT, _TRACKING_MARKS)
    if layout is None:
        raise DescriptorError("report descriptor has no eye-tracker Tracking Data input report "
                              f"(usage page 0x{EYE_HEAD_TRACKERS_PAGE:02x})")
    return layout


@dataclass(frozen=True)
class _Axis:
    field: Field
    index: int


class TrackingDataParser:
    """Tracking Data report bytes → TrackerSample, for one descriptor and screen."""

    def __init__(self, descriptor: ReportDescriptor, screen: ScreenSize) -> None:
        self.descriptor = descriptor
        self.layout = tracking_layout(descriptor)
        self.screen = screen

    def parse(self, report: bytes | Sequence[int]) -> TrackerSample:
        """A report as read from the device (report-id byte first when the descriptor uses ids)."""
        decoded = self.descriptor.decode(ReportKind.INPUT, report)
        if decoded.layout is not self.layout:
            raise ReportMismatch(f"input report 0x{decoded.layout.report_id:02x} is not Tracking Data "
                                 f"(0x{self.layout.report_id:02x})")
        return self.sample(decoded)

    def parse_payload(self, payload: bytes) -> TrackerSample:
        return self.sample(decode_payload(self.layout, payload))

    def sample(self, decoded: DecodedReport) -> TrackerSample:
        return TrackerSample(
            sensor_time_us=self._timestamp_us(decoded),
            gaze=self._gaze(decoded),
            left_eye=self._position(decoded, Usage.LEFT_EYE_POSITION),
            right_eye=self._position(decoded, Usage.RIGHT_EYE_POSITION),
            head=self._position(decoded, Usage.HEAD_POSITION),
        )

    def _timestamp_us(self, decoded: DecodedReport) -> int | None:
        hits = decoded.find_all(_ext(Usage.SENSOR_TIMESTAMP))
        raw = _scalar(decoded, Usage.SENSOR_TIMESTAMP)
        if raw is None:
            return None
        f = hits[0].field
        if unit_dimensions(f.unit) == {"time": 1} and (factor := f.si_factor()) is not None:
            return round(raw * factor * 1e6)
        return raw

    def _components(self, decoded: DecodedReport, collection: Usage, n: int) -> list[float] | None:
        """The first n of Position X, Y, Z inside `collection`, metres in the device frame;
        None when any is missing or outside its logical range (the HID null state)."""
        out = []
        for axis in (Usage.POSITION_X, Usage.POSITION_Y, Usage.POSITION_Z)[:n]:
            v = decoded.find(_ext(axis), within=_ext(collection))
            if v is None or not v.in_range:
                return None
            out.append(_length_m(v.field, v.value))
        if not any(out):
            return None  # all zero: what reference drivers send for "not tracked"
        return out

    def _gaze(self, decoded: DecodedReport) -> tuple[float, float] | None:
        c = self._components(decoded, Usage.GAZE_POINT, 2)
        if c is None:
            return None
        return (c[0] - self.screen.width_m / 2, self.screen.height_m / 2 - c[1])

    def _position(self, decoded: DecodedReport, collection: Usage) -> Vec3 | None:
        c = self._components(decoded, collection, 3)
        if c is None or c[2] <= 0:
            return None  # an eye or head is in front of the screen, never on or behind it
        return (c[0] - self.screen.width_m / 2, self.screen.height_m / 2 - c[1], c[2])


def _feature(descriptor: ReportDescriptor, data: bytes | Sequence[int], marks: Sequence[Usage],
             name: str) -> DecodedReport:
    layout = _find_layout(descriptor, ReportKind.FEATURE, marks)
    if layout is None:
        raise DescriptorError(f"report descriptor has no {name} feature report")
    decoded = descriptor.decode(ReportKind.FEATURE, data)
    if decoded.layout is not layout:
        raise ReportMismatch(f"feature report 0x{decoded.layout.report_id:02x} is not {name} "
                             f"(0x{layout.report_id:02x})")
    return decoded


def read_capabilities(descriptor: ReportDescriptor, data: bytes | Sequence[int]) -> Capabilities:
    r = _feature(descriptor, data, _CAPABILITY_MARKS, "Capabilities")
    return Capabilities(
        tracker_quality=_scalar(r, Usage.TRACKER_QUALITY),
        min_distance_m=_length(r, Usage.MINIMUM_TRACKING_DISTANCE),
        optimum_distance_m=_length(r, Usage.OPTIMUM_TRACKING_DISTANCE),
        max_distance_m=_length(r, Usage.MAXIMUM_TRACKING_DISTANCE),
        max_screen_width_m=_length(r, Usage.MAXIMUM_SCREEN_PLANE_WIDTH),
        max_screen_height_m=_length(r, Usage.MAXIMUM_SCREEN_PLANE_HEIGHT),
    )


def read_configuration(descriptor: ReportDescriptor, data: bytes | Sequence[int]) -> Configuration:
    r = _feature(descriptor, data, _CONFIGURATION_MARKS, "Configuration")
    return Configuration(
        display_manufacturer_id=_scalar(r, Usage.DISPLAY_MANUFACTURER_ID),
        display_product_id=_scalar(r, Usage.DISPLAY_PRODUCT_ID),
        display_serial_number=_scalar(r, Usage.DISPLAY_SERIAL_NUMBER),
        display_manufacturer_date=_scalar(r, Usage.DISPLAY_MANUFACTURER_DATE),
        calibrated_width_m=_length(r, Usage.CALIBRATED_SCREEN_WIDTH),
        calibrated_height_m=_length(r, Usage.CALIBRATED_SCREEN_HEIGHT),
    )


def read_status(descriptor: ReportDescriptor, data: bytes | Sequence[int]) -> Status:
    r = _feature(descriptor, data, _STATUS_MARKS, "Status")
    raw_status = _scalar(r, Usage.CONFIGURATION_STATUS)
    status: ConfigurationStatus | int | None = raw_status
    if raw_status in ConfigurationStatus._value2member_map_:
        status = ConfigurationStatus(raw_status)
    freq = r.find(_ext(Usage.SAMPLING_FREQUENCY))
    hz: float | None = None
    if freq is not None and freq.in_range:
        si = freq.field.si_value(freq.value)
        hz = si if unit_dimensions(freq.field.unit) == {"time": -1} and si is not None else float(freq.value)
    return Status(status, hz)


# ---------------------------------------------------------------------------------------------
# blinks


@dataclass(frozen=True)
class EyeEvent:
    """A blink (eyes BOTH) or a wink (LEFT / RIGHT): when the eyes went and for how long."""

    eyes: Eyes
    start_ns: int
    duration_ns: int


class BlinkDetector:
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
        l, r = self._missing[Eyes.LEFT], self._missing[Eyes.RIGHT]
        return max(l, r) if l is not None and r is not None else None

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


# ---------------------------------------------------------------------------------------------
# clocks


class SensorClock:
    """Maps sensor timestamps (µs, the device's clock) onto the host's monotonic ns.

    offset = the smallest (host receive time − sensor time) over the last `window` samples: the
    report that waited least in USB and the OS. Capture times then keep the device's exact
    spacing (what blink durations need) and are never later than when a report arrived.
    """

    def __init__(self, window: int = 1024, max_skew_ns: int = 1_000_000_000) -> None:
        self.window = window
        self.max_skew_ns = max_skew_ns
        self._mins: deque[tuple[int, int]] = deque()  # (sample number, offset), offsets rising
        self._n = 0
        self._last_sensor: int | None = None
        self.resets = 0

    def to_host(self, sensor_us: int | None, host_ns: int) -> int:
        if sensor_us is None:
            return host_ns
        sensor_ns = sensor_us * 1000
        if self._last_sensor is not None and sensor_ns < self._last_sensor:
            self._reset()  # the device clock restarted
        self._last_sensor = sensor_ns
        offset = host_ns - sensor_ns
        while self._mins and self._mins[-1][1] >= offset:
            self._mins.pop()
        self._mins.append((self._n, offset))
        while self._mins[0][0] <= self._n - self.window:
            self._mins.popleft()
        self._n += 1
        mapped = sensor_ns + self._mins[0][1]
        if host_ns - mapped > self.max_skew_ns:
            # the device clock runs at another rate than it claims: trust the host instead
            self._reset()
            return host_ns
        return mapped

    def _reset(self) -> None:
        self._mins.clear()
        self._last_sensor = None
        self.resets += 1


# ---------------------------------------------------------------------------------------------
# the device


class HidDevice(Protocol):
    """The part of `hid.device` a tracker uses."""

    def open_path(self, path: bytes) -> None: ...
    def set_nonblocking(self, v: int) -> int: ...
    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]: ...
    def get_feature_report(self, report_num: int, max_length: int) -> list[int]: ...
    def send_feature_report(self, buff: Sequence[int]) -> int: ...
    def get_report_descriptor(self) -> list[int]: ...
    def close(self) -> None: ...


@dataclass(frozen=True)
class Reading:
    """One tracking sample and its capture time on the host's monotonic clock."""

    capture_ns: int
    sample: TrackerSample


def _describe(info: dict[str, Any]) -> str:
    name = " ".join(s for s in (info.get("manufacturer_string"), info.get("product_string")) if s) or "?"
    return (f"{info.get('vendor_id', 0):04x}:{info.get('product_id', 0):04x} {name} "
            f"(usage page 0x{info.get('usage_page', 0):02x}, usage 0x{info.get('usage', 0):02x})")


def _path_text(path: Any) -> str:
    return path.decode(errors="replace") if isinstance(path, bytes) else str(path)


def find_tracker(devices: Sequence[dict[str, Any]], selector: str | None = None) -> dict[str, Any]:
    """Pick the eye tracker from an hid.enumerate() list. `selector`: None or "auto" (the first
    interface on usage page 0x12), "VVVV:PPPP" (hex vendor:product, its page-0x12 interface), or
    a device path."""
    trackers = [d for d in devices if d.get("usage_page") == EYE_HEAD_TRACKERS_PAGE]
    # prefer the Eye Tracker collection over a Head Tracker one on the same page
    trackers.sort(key=lambda d: d.get("usage") != Usage.EYE_TRACKER)
    seen = "; ".join(f"{_describe(d)} at {_path_text(d.get('path'))}" for d in devices) or "none"
    if selector in (None, "", "auto"):
        if trackers:
            return trackers[0]
        raise HidTrackerError(f"no HID eye tracker found (usage page 0x{EYE_HEAD_TRACKERS_PAGE:02x}); "
                              f"devices seen: {seen}")
    vid_pid = _parse_vid_pid(selector)
    if vid_pid is not None:
        hits = [d for d in trackers if (d.get("vendor_id"), d.get("product_id")) == vid_pid]
        if hits:
            return hits[0]
        raise HidTrackerError(f"no HID eye tracker {selector} (usage page 0x{EYE_HEAD_TRACKERS_PAGE:02x}); "
                              f"devices seen: {seen}")
    for d in devices:
        if _path_text(d.get("path")) == selector:
            return d
    # a path enumerate did not list (e.g. a backend that reports no usage page): try it as given
    return {"path": selector.encode(), "usage_page": 0, "usage": 0}


def _parse_vid_pid(text: str) -> tuple[int, int] | None:
    parts = text.split(":")
    if len(parts) != 2 or not all(1 <= len(p) <= 4 for p in parts):
        return None
    try:
        return int(parts[0], 16), int(parts[1], 16)
    except ValueError:
        return None


class HidTracker:
    """An open HID eye tracker: reads reports without blocking and turns them into readings.

    Reports that do not fit the descriptor are skipped and counted (`skipped`, by reason in
    `skip_reasons`); each new reason is logged once as one line.
    """

    def __init__(self, device: HidDevice, descriptor: ReportDescriptor, *, name: str = "HID eye tracker",
                 default_screen: ScreenSize | None = None,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.device = device
        self.descriptor = descriptor
        self.name = name
        self._clock = clock
        self.sensor_clock = SensorClock()
        self.skipped = 0
        self.skip_reasons: Counter[str] = Counter()
        self.ignored = 0  # well-formed input reports that are not Tracking Data
        self.received = 0
        self.tracking = tracking_layout(descriptor)
        self._read_size = descriptor.max_length(ReportKind.INPUT) + 64  # room to see overlong reports
        self.capabilities: Capabilities | None = self._try_feature(_CAPABILITY_MARKS, read_capabilities)
        self.configuration: Configuration | None = self._try_feature(_CONFIGURATION_MARKS, read_configuration)
        self.status: Status | None = self._try_feature(_STATUS_MARKS, read_status)
        device_screen = self.configuration.screen if self.configuration else None
        screen = device_screen or default_screen
        if screen is None:
            raise HidTrackerError(f"{name}: reports no calibrated screen size (Configuration feature "
                                  "report) and none was given")
        if device_screen is None:
            log.info("%s: no calibrated screen size from the device; using %.3f × %.3f m",
                     name, screen.width_m, screen.height_m)
        self.screen = screen
        self.parser = TrackingDataParser(descriptor, screen)
        if self.status and self.status.configuration_status not in (None, ConfigurationStatus.READY):
            log.warning("%s: tracker status is %s", name, getattr(self.status.configuration_status, "name",
                                                                    self.status.configuration_status))
        device.set_nonblocking(1)

    @classmethod
    def open(cls, selector: str | None = None, *, descriptor: bytes | None = None,
             default_screen: ScreenSize | None = None, api: ModuleType | Any = None,
             clock: Callable[[], int] = time.monotonic_ns) -> HidTracker:
        """Find and open a tracker. `api` is the hidapi module (`hid` by default, or `hidraw`);
        `descriptor` replaces the device's report descriptor when the backend cannot read it."""
        if api is None:
            import hid as api  # noqa: PLC0415 - a native library; load it only when a tracker is wanted
        info = find_tracker(api.enumerate(), selector)
        path = info["path"] if isinstance(info["path"], bytes) else str(info["path"]).encode()
        name = _describe(info) if info.get("vendor_id") is not None else _path_text(path)
        device = api.device()
        try:
            device.open_path(path)
        except OSError as exc:
            raise HidTrackerError(f"cannot open {name} at {_path_text(path)}: {exc} "
                                  "(permissions? a udev rule for /dev/hidraw*)") from None
        try:
            raw = descriptor
            if raw is None:
                try:
                    raw = bytes(device.get_report_descriptor())
                except (OSError, AttributeError, ValueError) as exc:
                    raise HidTrackerError(f"{name}: cannot read its report descriptor ({exc}); "
                                          "give one from a file") from None
            try:
                parsed = parse_descriptor(raw)
                tracking_layout(parsed)
            except DescriptorError as exc:
                raise HidTrackerError(f"{name}: {exc}") from None
            return cls(device, parsed, name=name, default_screen=default_screen, clock=clock)
        except BaseException:
            device.close()
            raise

    @property
    def sample_period_ns(self) -> int | None:
        hz = self.status.sampling_frequency_hz if self.status else None
        return round(1e9 / hz) if hz and hz > 0 else None

    def _try_feature(self, marks: Sequence[Usage], reader: Callable[[ReportDescriptor, bytes], Any]) -> Any:
        layout = _find_layout(self.descriptor, ReportKind.FEATURE, marks)
        if layout is None:
            return None
        try:
            data = bytes(self.device.get_feature_report(layout.report_id, layout.byte_length + 1))
            if not self.descriptor.uses_report_ids:
                data = data[1:]  # hidapi puts the report number first even when it is 0
            return reader(self.descriptor, data)
        except (OSError, ValueError) as exc:
            log.warning("%s: feature report 0x%02x unreadable: %s", self.name, layout.report_id, exc)
            return None

    def refresh_status(self) -> Status | None:
        self.status = self._try_feature(_STATUS_MARKS, read_status)
        return self.status

    def request_mode(self, modes: ModeRequest) -> bool:
        """Ask for gaze point / eye / head data via the Control report; False without one."""
        layout = _find_layout(self.descriptor, ReportKind.FEATURE, _CONTROL_MARKS)
        if layout is None:
            return False
        base: bytes | None = None
        try:  # the report may hold other fields too (always, without report ids): keep them
            current = bytes(self.device.get_feature_report(layout.report_id, layout.byte_length + 1))
            base = current[1:] if len(current) == layout.byte_length + 1 else None
        except (OSError, ValueError):
            pass  # a write-only control report
        payload = encode_payload(layout, {_ext(Usage.DEVICE_MODE_REQUEST): int(modes)}, base)
        self.device.send_feature_report([layout.report_id, *payload])
        return True

    def poll(self, max_reports: int = 256) -> list[Reading]:
        """Every report waiting now (up to `max_reports`), without blocking."""
        out: list[Reading] = []
        for _ in range(max_reports):
            try:
                data = self.device.read(self._read_size)
            except (OSError, ValueError) as exc:
                raise HidTrackerError(f"{self.name}: read failed: {exc} (unplugged?)") from None
            if not data:
                break
            host_ns = self._clock()
            self.received += 1
            reading = self._reading(bytes(data), host_ns)
            if reading is not None:
                out.append(reading)
        return out

    def _reading(self, data: bytes, host_ns: int) -> Reading | None:
        try:
            decoded = self.descriptor.decode(ReportKind.INPUT, data)
        except ReportMismatch as exc:
            self._skip(str(exc))
            return None
        if decoded.layout is not self.tracking:
            self.ignored += 1
            return None
        sample = self.parser.sample(decoded)
        return Reading(self.sensor_clock.to_host(sample.sensor_time_us, host_ns), sample)

    def _skip(self, reason: str) -> None:
        self.skipped += 1
        if reason not in self.skip_reasons and len(self.skip_reasons) < 64:
            log.warning("%s: skipped a report that does not match its descriptor: %s", self.name, reason)
        self.skip_reasons[reason] += 1

    def close(self) -> None:
        self.device.close()

    def __enter__(self) -> HidTracker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
