"""The HID eye tracker page (usage page 0x12, "Eye and Head Trackers", HUTRR74): its usages,
the samples and feature reports in gazelink's terms, and their pure parsers.

- `TrackingDataParser`: Tracking Data input report bytes → `TrackerSample`;
- `read_capabilities` / `read_configuration` / `read_status`: the feature reports.

Units on the page: positions and sizes in micrometres, the sensor timestamp in microseconds,
unless a field declares its own Unit / Unit Exponent (then that wins). The device frame, as
Microsoft's reference implementation and tools use it: x right and y down from the top-left
corner of the calibrated screen, z from the screen plane towards the user. Samples come out in
gazelink's display frame: metres, origin at the screen centre, x right, y up, +z towards the viewer.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

from gazelink.errors import UserError
from gazelink.sender.hid_descriptor import (
    DecodedReport,
    DescriptorError,
    Field,
    ReportDescriptor,
    ReportKind,
    ReportLayout,
    ReportMismatch,
    decode_payload,
    unit_dimensions,
)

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


def extended_usage(usage: Usage) -> int:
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
    hits = report.find_all(extended_usage(usage))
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
    v = report.find(extended_usage(usage))
    return None if v is None or not v.in_range else _length_m(v.field, v.value)


def find_layout(descriptor: ReportDescriptor, kind: ReportKind, marks: Sequence[Usage]) -> ReportLayout | None:
    """The report that holds one of these usages (as a value or as an enclosing collection).
    Finding reports by content rather than by collection usage copes with descriptors that put
    them in unnamed logical collections, as Microsoft's reference descriptor does."""
    wanted = {extended_usage(u) for u in marks}
    for layout in descriptor.layouts(kind):
        for f in layout.fields:
            if wanted & set(f.usages) or wanted & set(f.collections):
                return layout
    return None


TRACKING_MARKS = (Usage.SENSOR_TIMESTAMP, Usage.GAZE_POINT, Usage.LEFT_EYE_POSITION,
                   Usage.RIGHT_EYE_POSITION, Usage.HEAD_POSITION)
CAPABILITY_MARKS = (Usage.TRACKER_QUALITY, Usage.MINIMUM_TRACKING_DISTANCE,
                     Usage.MAXIMUM_SCREEN_PLANE_WIDTH)
CONFIGURATION_MARKS = (Usage.CALIBRATED_SCREEN_WIDTH, Usage.CALIBRATED_SCREEN_HEIGHT)
STATUS_MARKS = (Usage.CONFIGURATION_STATUS, Usage.SAMPLING_FREQUENCY)
CONTROL_MARKS = (Usage.DEVICE_MODE_REQUEST,)


def tracking_layout(descriptor: ReportDescriptor) -> ReportLayout:
    layout = find_layout(descriptor, ReportKind.INPUT, TRACKING_MARKS)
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
        hits = decoded.find_all(extended_usage(Usage.SENSOR_TIMESTAMP))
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
            v = decoded.find(extended_usage(axis), within=extended_usage(collection))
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
    layout = find_layout(descriptor, ReportKind.FEATURE, marks)
    if layout is None:
        raise DescriptorError(f"report descriptor has no {name} feature report")
    decoded = descriptor.decode(ReportKind.FEATURE, data)
    if decoded.layout is not layout:
        raise ReportMismatch(f"feature report 0x{decoded.layout.report_id:02x} is not {name} "
                             f"(0x{layout.report_id:02x})")
    return decoded


def read_capabilities(descriptor: ReportDescriptor, data: bytes | Sequence[int]) -> Capabilities:
    r = _feature(descriptor, data, CAPABILITY_MARKS, "Capabilities")
    return Capabilities(
        tracker_quality=_scalar(r, Usage.TRACKER_QUALITY),
        min_distance_m=_length(r, Usage.MINIMUM_TRACKING_DISTANCE),
        optimum_distance_m=_length(r, Usage.OPTIMUM_TRACKING_DISTANCE),
        max_distance_m=_length(r, Usage.MAXIMUM_TRACKING_DISTANCE),
        max_screen_width_m=_length(r, Usage.MAXIMUM_SCREEN_PLANE_WIDTH),
        max_screen_height_m=_length(r, Usage.MAXIMUM_SCREEN_PLANE_HEIGHT),
    )


def read_configuration(descriptor: ReportDescriptor, data: bytes | Sequence[int]) -> Configuration:
    r = _feature(descriptor, data, CONFIGURATION_MARKS, "Configuration")
    return Configuration(
        display_manufacturer_id=_scalar(r, Usage.DISPLAY_MANUFACTURER_ID),
        display_product_id=_scalar(r, Usage.DISPLAY_PRODUCT_ID),
        display_serial_number=_scalar(r, Usage.DISPLAY_SERIAL_NUMBER),
        display_manufacturer_date=_scalar(r, Usage.DISPLAY_MANUFACTURER_DATE),
        calibrated_width_m=_length(r, Usage.CALIBRATED_SCREEN_WIDTH),
        calibrated_height_m=_length(r, Usage.CALIBRATED_SCREEN_HEIGHT),
    )


def read_status(descriptor: ReportDescriptor, data: bytes | Sequence[int]) -> Status:
    r = _feature(descriptor, data, STATUS_MARKS, "Status")
    raw_status = _scalar(r, Usage.CONFIGURATION_STATUS)
    status: ConfigurationStatus | int | None = raw_status
    if raw_status is not None and raw_status in ConfigurationStatus._value2member_map_:
        status = ConfigurationStatus(raw_status)
    freq = r.find(extended_usage(Usage.SAMPLING_FREQUENCY))
    hz: float | None = None
    if freq is not None and freq.in_range:
        si = freq.field.si_value(freq.value)
        hz = si if unit_dimensions(freq.field.unit) == {"time": -1} and si is not None else float(freq.value)
    return Status(status, hz)
