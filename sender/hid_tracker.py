"""A USB HID eye tracker (usage page 0x12, "Eye and Head Trackers", HUTRR74) as a sender source:
the device, through hidapi (`hid.device()` / `hid.enumerate()`), and its clock.

Split by job, each testable alone: the page's usages and report parsers (`sender.hid_reports`),
blinks from the eyes dropping out (`sender.hid_blinks`), and here `SensorClock` (device sensor
timestamps → host monotonic time) and `HidTracker` (finding, opening, configuring, polling).
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Protocol

from gazelink.sender.hid_descriptor import (
    DescriptorError,
    ReportDescriptor,
    ReportKind,
    ReportMismatch,
    encode_payload,
    parse_descriptor,
)
from gazelink.sender.hid_reports import (
    CAPABILITY_MARKS,
    CONFIGURATION_MARKS,
    CONTROL_MARKS,
    EYE_HEAD_TRACKERS_PAGE,
    STATUS_MARKS,
    Capabilities,
    Configuration,
    ConfigurationStatus,
    HidTrackerError,
    ModeRequest,
    ScreenSize,
    Status,
    TrackerSample,
    TrackingDataParser,
    Usage,
    extended_usage,
    find_layout,
    read_capabilities,
    read_configuration,
    read_status,
    tracking_layout,
)

log = logging.getLogger("gazelink.send.hid")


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
        self.capabilities: Capabilities | None = self._try_feature(CAPABILITY_MARKS, read_capabilities)
        self.configuration: Configuration | None = self._try_feature(CONFIGURATION_MARKS, read_configuration)
        self.status: Status | None = self._try_feature(STATUS_MARKS, read_status)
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
            import hid  # noqa: PLC0415 - a native library; load it only when a tracker is wanted

            api = hid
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
        layout = find_layout(self.descriptor, ReportKind.FEATURE, marks)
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
        self.status = self._try_feature(STATUS_MARKS, read_status)
        return self.status

    def request_mode(self, modes: ModeRequest) -> bool:
        """Ask for gaze point / eye / head data via the Control report; False without one."""
        layout = find_layout(self.descriptor, ReportKind.FEATURE, CONTROL_MARKS)
        if layout is None:
            return False
        base: bytes | None = None
        try:  # the report may hold other fields too (always, without report ids): keep them
            current = bytes(self.device.get_feature_report(layout.report_id, layout.byte_length + 1))
            base = current[1:] if len(current) == layout.byte_length + 1 else None
        except (OSError, ValueError):
            pass  # a write-only control report
        payload = encode_payload(layout, {extended_usage(Usage.DEVICE_MODE_REQUEST): int(modes)}, base)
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
