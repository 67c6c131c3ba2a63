"""HID eye tracker: descriptor parsing, report decoding, the tracker layer, blinks, and the
device wrapper driven through a fake at the hidapi device boundary."""

from __future__ import annotations

import logging
import math
import struct
from itertools import pairwise
import types

import hid
import pytest

from tests.support import system

from gazelink.protocol.messages import Eyes
from gazelink.commands.common import run_command
from gazelink.sender.hid_descriptor import (
    DescriptorError,
    ReportKind,
    ReportMismatch,
    decode_payload,
    encode_payload,
    parse_descriptor,
    unit_dimensions,
    unit_si_factor,
)
from gazelink.sender.hid_blinks import DropoutBlinkDetector, EyeEvent
from gazelink.sender.hid_reports import (
    ConfigurationStatus,
    HidTrackerError,
    ModeRequest,
    ScreenSize,
    TrackingDataParser,
    Usage,
    read_capabilities,
    read_configuration,
    read_status,
)
from gazelink.sender.hid_tracker import HidTracker, SensorClock, find_tracker

PAGE = 0x12 << 16


def u(usage: Usage) -> int:
    return PAGE | usage


# ---------------------------------------------------------------------------------------------
# An eye tracker's report descriptor, item by item from the HID 1.11 item encoding and the
# page 0x12 usage table. Report ids follow the reference layout: 0x10 Tracking Data (input),
# 0x11 Capabilities, 0x12 Configuration, 0x13 Status, 0x14 Control (features).


def tracker_descriptor(length_unit: bytes = b"\x65\x11", length_exponent: int = 0x0C) -> bytes:
    """`length_unit` + `length_exponent` say what a position step is: by default SI linear
    length (cm) × 10^-4 = 1 µm."""
    unit_exp = bytes([0x55, length_exponent])
    positions = b"".join([
        b"\x09\x21",  # Usage (Position X)
        b"\x09\x22",  # Usage (Position Y)
        b"\x09\x23",  # Usage (Position Z)
        b"\x95\x03",  # Report Count (3)
        b"\x81\x42",  # Input (Data, Variable, Absolute, Null State)
    ])
    return b"".join([
        b"\x05\x12",  # Usage Page (Eye and Head Trackers)
        b"\x09\x01",  # Usage (Eye Tracker)
        b"\xa1\x01",  # Collection (Application)
        # -- Tracking Data ------------------------------------------------------------------
        b"\x09\x10",  #   Usage (Tracking Data)
        b"\xa1\x00",  #   Collection (Physical)
        b"\x85\x10",  #     Report ID (0x10)
        b"\x75\x08",  #     Report Size (8)
        b"\x95\x03",  #     Report Count (3)
        b"\x81\x03",  #     Input (Constant, Variable): 3 bytes of padding
        b"\x15\x00",  #     Logical Minimum (0)
        b"\x26\xff\x00",  # Logical Maximum (255)
        b"\x66\x01\x10",  # Unit (SI Linear: Time = s)
        b"\x55\x0a",  #     Unit Exponent (-6): µs
        b"\x09\x20",  #     Usage (Sensor Timestamp)
        b"\x95\x08",  #     Report Count (8): a 64-bit value as 8 bytes
        b"\x81\x02",  #     Input (Data, Variable, Absolute)
        length_unit,  #     Unit (length)
        unit_exp,  #        Unit Exponent
        b"\x75\x20",  #     Report Size (32)
        b"\x17\x00\x00\x00\x80",  # Logical Minimum (-2147483648)
        b"\x27\xff\xff\xff\x7f",  # Logical Maximum (2147483647)
        b"\x09\x24",  #     Usage (Gaze Point)
        b"\xa1\x00",  #     Collection (Physical)
        b"\x09\x21",  #       Usage (Position X)
        b"\x09\x22",  #       Usage (Position Y)
        b"\x95\x02",  #       Report Count (2)
        b"\x81\x02",  #       Input (Data, Variable, Absolute)
        b"\xc0",  #         End Collection
        b"\x17\x80\x7b\xe1\xff",  # Logical Minimum (-2000000)
        b"\x27\x80\x84\x1e\x00",  # Logical Maximum (2000000)
        b"\x09\x25", b"\xa1\x00", positions, b"\xc0",  # Left Eye Position (Physical)
        b"\x09\x26", b"\xa1\x00", positions, b"\xc0",  # Right Eye Position (Physical)
        b"\x09\x27", b"\xa1\x00", positions, b"\xc0",  # Head Position (Physical)
        b"\xc0",  #       End Collection
        # -- Capabilities ---------------------------------------------------------------------
        b"\x09\x11",  #   Usage (Capabilities)
        b"\xa1\x02",  #   Collection (Logical)
        b"\x85\x11",  #     Report ID (0x11)
        b"\x65\x00",  #     Unit (None)
        b"\x55\x00",  #     Unit Exponent (0)
        b"\x75\x08",  #     Report Size (8)
        b"\x95\x01",  #     Report Count (1)
        b"\x15\x01",  #     Logical Minimum (1)
        b"\x25\x04",  #     Logical Maximum (4)
        b"\x0a\x00\x01",  # Usage (Tracker Quality)
        b"\xb1\x03",  #     Feature (Constant, Variable): a static value
        b"\x75\x20",  #     Report Size (32)
        b"\x95\x05",  #     Report Count (5)
        b"\x15\x00",  #     Logical Minimum (0)
        b"\x27\xff\xff\xff\x7f",  # Logical Maximum (2147483647)
        length_unit, unit_exp,
        b"\x0a\x01\x01",  # Usage (Minimum Tracking Distance)
        b"\x0a\x02\x01",  # Usage (Optimum Tracking Distance)
        b"\x0a\x03\x01",  # Usage (Maximum Tracking Distance)
        b"\x0a\x04\x01",  # Usage (Maximum Screen Plane Width)
        b"\x0a\x05\x01",  # Usage (Maximum Screen Plane Height)
        b"\xb1\x03",  #     Feature (Constant, Variable)
        b"\xc0",  #       End Collection
        # -- Configuration --------------------------------------------------------------------
        b"\x09\x12",  #   Usage (Configuration)
        b"\xa1\x02",  #   Collection (Logical)
        b"\x85\x12",  #     Report ID (0x12)
        b"\x65\x00", b"\x55\x00",  # Unit (None), Unit Exponent (0)
        b"\x75\x10",  #     Report Size (16)
        b"\x95\x02",  #     Report Count (2)
        b"\x27\xff\xff\x00\x00",  # Logical Maximum (65535)
        b"\x0a\x00\x02",  # Usage (Display Manufacturer ID)
        b"\x0a\x01\x02",  # Usage (Display Product ID)
        b"\xb1\x03",  #     Feature (Constant, Variable)
        b"\x75\x20",  #     Report Size (32)
        b"\x95\x01",  #     Report Count (1)
        b"\x27\xff\xff\xff\x7f",  # Logical Maximum (2147483647)
        b"\x0a\x02\x02",  # Usage (Display Serial Number)
        b"\xb1\x03",  #     Feature (Constant, Variable)
        b"\x75\x10",  #     Report Size (16)
        b"\x27\xff\xff\x00\x00",  # Logical Maximum (65535)
        b"\x0a\x03\x02",  # Usage (Display Manufacturer Date)
        b"\xb1\x03",  #     Feature (Constant, Variable)
        b"\x75\x20",  #     Report Size (32)
        b"\x95\x02",  #     Report Count (2)
        b"\x27\xff\xff\xff\x7f",  # Logical Maximum (2147483647)
        length_unit, unit_exp,
        b"\x0a\x04\x02",  # Usage (Calibrated Screen Width)
        b"\x0a\x05\x02",  # Usage (Calibrated Screen Height)
        b"\xb1\x02",  #     Feature (Data, Variable, Absolute)
        b"\xc0",  #       End Collection
        # -- Status ---------------------------------------------------------------------------
        b"\x09\x13",  #   Usage (Status)
        b"\xa1\x02",  #   Collection (Logical)
        b"\x85\x13",  #     Report ID (0x13)
        b"\x65\x00", b"\x55\x00",  # Unit (None), Unit Exponent (0)
        b"\x75\x08",  #     Report Size (8)
        b"\x95\x01",  #     Report Count (1)
        b"\x25\x04",  #     Logical Maximum (4)
        b"\x0a\x01\x03",  # Usage (Configuration Status)
        b"\xb1\x02",  #     Feature (Data, Variable, Absolute)
        b"\x75\x10",  #     Report Size (16)
        b"\x27\xff\xff\x00\x00",  # Logical Maximum (65535)
        b"\x66\x01\xf0",  # Unit (SI Linear: Time^-1 = Hz)
        b"\x0a\x00\x03",  # Usage (Sampling Frequency)
        b"\xb1\x02",  #     Feature (Data, Variable, Absolute)
        b"\xc0",  #       End Collection
        # -- Control --------------------------------------------------------------------------
        b"\x09\x14",  #   Usage (Control)
        b"\xa1\x02",  #   Collection (Logical)
        b"\x85\x14",  #     Report ID (0x14)
        b"\x65\x00",  #     Unit (None)
        b"\x75\x08",  #     Report Size (8)
        b"\x95\x01",  #     Report Count (1)
        b"\x25\x07",  #     Logical Maximum (7)
        b"\x0a\x00\x04",  # Usage (Device Mode Request)
        b"\xb1\x02",  #     Feature (Data, Variable, Absolute)
        b"\xc0",  #       End Collection
        b"\xc0",  # End Collection
    ])


NOT_TRACKED = -0x80000000  # outside the eyes' logical range: the HID null state
SCREEN_UM = (600_000, 340_000)  # 60 × 34 cm, in micrometres


def tracking_report(t_us: int, gaze: tuple[int, int], left: tuple[int, int, int],
                    right: tuple[int, int, int], head: tuple[int, int, int] = (0, 0, 0)) -> bytes:
    """A Tracking Data report as the device sends it: id, 3 pad bytes, u64 µs, then i32 µm."""
    return struct.pack("<B3xQ2i3i3i3i", 0x10, t_us, *gaze, *left, *right, *head)


def capabilities_report() -> bytes:
    return struct.pack("<BB5I", 0x11, 1, 500_000, 650_000, 900_000, 700_000, 400_000)


def configuration_report(width_um: int = SCREEN_UM[0], height_um: int = SCREEN_UM[1]) -> bytes:
    return struct.pack("<BHHIHII", 0x12, 0x10AC, 0xA0C4, 123456, 0x1E21, width_um, height_um)


def status_report(status: int = 1, hz: int = 100) -> bytes:
    return struct.pack("<BBH", 0x13, status, hz)


SCREEN = ScreenSize(0.6, 0.34)


def approx(v, rel=1e-9, abs=1e-9):
    return pytest.approx(v, rel=rel, abs=abs)


# ---------------------------------------------------------------------------------------------
# the generic descriptor parser

BOOT_MOUSE = bytes.fromhex(
    "0501"  # Usage Page (Generic Desktop)
    "0902"  # Usage (Mouse)
    "a101"  # Collection (Application)
    "0901"  #   Usage (Pointer)
    "a100"  #   Collection (Physical)
    "0509"  #     Usage Page (Button)
    "1901" "2903"  # Usage Minimum (1), Usage Maximum (3)
    "1500" "2501"  # Logical 0..1
    "9503" "7501"  # Report Count (3), Report Size (1)
    "8102"  #     Input (Data, Variable, Absolute)
    "9501" "7505"  # Report Count (1), Report Size (5)
    "8101"  #     Input (Constant): padding
    "0501"  #     Usage Page (Generic Desktop)
    "0930" "0931"  # Usage (X), Usage (Y)
    "1581" "257f"  # Logical -127..127
    "7508" "9502"  # Report Size (8), Report Count (2)
    "8106"  #     Input (Data, Variable, Relative)
    "c0" "c0"
)


def test_boot_mouse_layout_and_sub_byte_fields():
    d = parse_descriptor(BOOT_MOUSE)
    assert not d.uses_report_ids
    assert d.applications == (0x00010002,)
    layout = d.layout(ReportKind.INPUT)
    assert layout.byte_length == 3
    buttons, pad, xy = layout.fields
    assert (buttons.bit_offset, buttons.bit_size, buttons.count) == (0, 1, 3)
    assert buttons.usages == (0x00090001, 0x00090002, 0x00090003)
    assert pad.is_constant and pad.usages == () and (pad.bit_offset, pad.bit_size) == (3, 5)
    assert (xy.bit_offset, xy.signed, xy.collections) == (8, True, (0x00010002, 0x00010001))
    r = d.decode(ReportKind.INPUT, bytes([0b101, 0xFF, 0x05]))
    assert [v.value for v in r.find_all(0x00090001) + r.find_all(0x00090002) + r.find_all(0x00090003)] == [1, 0, 1]
    assert r.find(0x00010030).value == -1  # 0xFF, signed
    assert r.find(0x00010031).value == 5


def test_push_pop_long_item_and_fields_across_byte_boundaries():
    desc = bytes.fromhex(
        "0501" "0905" "a101"  # Generic Desktop, Game Pad, Collection (Application)
        "1600f8" "26ff07"  # Logical -2048..2047 (two-byte items)
        "750c" "9502"  # 12 bits × 2
        "fe027faabb"  # a long item (2 data bytes, tag 0x7f): skipped
        "a4"  # Push
        "1500" "26ff00" "7508" "9501"  # 0..255, 8 bits × 1
        "0932" "8102"  # Usage (Z), Input
        "b4"  # Pop: back to 12-bit signed × 2
        "0930" "0931" "8102"  # Usage (X), Usage (Y), Input
        "c0")
    d = parse_descriptor(desc)
    z, xy = d.layout(ReportKind.INPUT).fields
    assert (z.bit_size, z.logical_max, z.signed) == (8, 255, False)
    assert (xy.bit_offset, xy.bit_size, xy.logical_min, xy.logical_max) == (8, 12, -2048, 2047)
    bits = 200 | ((-5) & 0xFFF) << 8 | (1000 & 0xFFF) << 20
    r = d.decode(ReportKind.INPUT, bits.to_bytes(4, "little"))
    assert r.find(0x00010032).value == 200
    assert r.find(0x00010030).value == -5
    assert r.find(0x00010031).value == 1000
    assert encode_payload(d.layout(ReportKind.INPUT), {0x00010032: 200, 0x00010030: -5, 0x00010031: 1000}) \
        == bits.to_bytes(4, "little")


def test_array_field_selects_usages_and_four_byte_usages_carry_their_page():
    desc = bytes.fromhex(
        "0501" "0906" "a101"  # Generic Desktop, Keyboard
        "0507" "1900" "2965"  # Keyboard page, usages 0x00..0x65
        "1500" "2565" "7508" "9502"  # logical 0..0x65, two 8-bit slots
        "8100"  # Input (Data, Array)
        "0b21001200"  # Usage (page 0x12, id 0x21): extended, whatever the current page
        "9501" "8102"
        "c0")
    d = parse_descriptor(desc)
    r = d.decode(ReportKind.INPUT, bytes([0x04, 0x00, 0x7F]))
    assert [v.usage for v in r.values if v.field.count == 2] == [0x00070004, 0x00070000]
    assert r.find(PAGE | 0x21).value == 0x7F


def test_logical_maximum_written_as_ff_reads_unsigned_when_minimum_is_not_negative():
    d = parse_descriptor(bytes.fromhex("0501 0930 1500 25ff 7508 9501 8102".replace(" ", "")))
    f = d.layout(ReportKind.INPUT).fields[0]
    assert (f.logical_min, f.logical_max, f.signed) == (0, 255, False)
    assert d.decode(ReportKind.INPUT, b"\xc8").find(0x00010030).value == 200


def test_units_and_exponents():
    assert unit_dimensions(0x11) == {"length": 1}
    assert unit_dimensions(0xF001) == {"time": -1}
    assert unit_si_factor(0x11, -4) == approx(1e-6)  # cm × 10^-4 = µm
    assert unit_si_factor(0x1001, -6) == approx(1e-6)  # µs
    assert unit_si_factor(0x13, 0) == approx(0.0254)  # English linear: inch
    assert unit_si_factor(0x12, 0) == approx(1.0)  # SI rotation: radian
    assert unit_si_factor(0xE111, 0) == approx(1e-5)  # cm·g·s⁻²: the dyne
    assert unit_si_factor(0, -4) is None


@pytest.mark.parametrize("data, where", [
    (b"\x05", "byte 0"),  # Usage Page with its data byte missing
    (b"\x05\x01\xc0", "byte 2: End Collection without"),
    (b"\x05\x01\x09\x02\xa1\x01", "not closed"),
    (b"\xb4", "byte 0: Pop without Push"),
    (b"\x85\x00", "Report ID 0"),
    (b"\x75\x08\x95\x01\x81\x02\x85\x01\x81\x02", "byte 4: main item before the first Report ID"),
    (b"\xfe\x05\x00\x01", "long item"),
    (b"\x29\x05", "Usage Maximum without Usage Minimum"),
    (b"", "empty"),
])
def test_malformed_descriptors_name_the_byte(data, where):
    with pytest.raises(DescriptorError, match=where):
        parse_descriptor(data)


# ---------------------------------------------------------------------------------------------
# the eye tracker's descriptor


def test_tracker_descriptor_layout():
    d = parse_descriptor(tracker_descriptor())
    assert d.uses_report_ids
    assert d.applications == (u(Usage.EYE_TRACKER),)
    assert {(r.kind, r.report_id) for r in d.reports} == {
        (ReportKind.INPUT, 0x10), (ReportKind.FEATURE, 0x11), (ReportKind.FEATURE, 0x12),
        (ReportKind.FEATURE, 0x13), (ReportKind.FEATURE, 0x14)}
    tracking = d.layout(ReportKind.INPUT, 0x10)
    assert tracking.byte_length == 3 + 8 + 2 * 4 + 9 * 4
    gaze = next(f for f in tracking.fields if u(Usage.GAZE_POINT) in f.collections)
    assert (gaze.bit_offset, gaze.bit_size, gaze.count) == (88, 32, 2)
    assert gaze.collections == (u(Usage.EYE_TRACKER), u(Usage.TRACKING_DATA), u(Usage.GAZE_POINT))
    assert gaze.si_factor() == approx(1e-6)
    left = next(f for f in tracking.fields if u(Usage.LEFT_EYE_POSITION) in f.collections)
    assert (left.logical_min, left.logical_max, left.has_null_state) == (-2_000_000, 2_000_000, True)
    assert d.max_length(ReportKind.INPUT) == 56
    assert d.layout(ReportKind.FEATURE, 0x12).byte_length == 18


def test_tracking_report_round_trip_in_display_frame():
    d = parse_descriptor(tracker_descriptor())
    parser = TrackingDataParser(d, SCREEN)
    report = tracking_report(1_234_567_890_123, gaze=(450_000, 85_000), left=(268_000, 150_000, 650_000),
                             right=(332_000, 150_000, 650_000), head=(300_000, 150_000, 655_000))
    s = parser.parse(report)
    assert s.sensor_time_us == 1_234_567_890_123
    # device frame: µm from the top-left corner, y down; display frame: m from the centre, y up
    assert s.gaze == approx((0.15, 0.085))
    assert s.left_eye == approx((-0.032, 0.02, 0.65))
    assert s.right_eye == approx((0.032, 0.02, 0.65))
    assert s.head == approx((0.0, 0.02, 0.655))


def test_signed_positions_off_screen_are_kept():
    parser = TrackingDataParser(parse_descriptor(tracker_descriptor()), SCREEN)
    s = parser.parse(tracking_report(1, gaze=(-1_000, 400_000), left=(-5_000, -20_000, 600_000),
                                     right=(50_000, -20_000, 600_000)))
    assert s.gaze == approx((-0.301, -0.23))  # left of and below the screen
    assert s.left_eye == approx((-0.305, 0.19, 0.6))


def test_invalid_or_absent_eyes_are_none():
    parser = TrackingDataParser(parse_descriptor(tracker_descriptor()), SCREEN)
    s = parser.parse(tracking_report(
        10, gaze=(0, 0),  # all zero: not tracked
        left=(NOT_TRACKED, NOT_TRACKED, NOT_TRACKED),  # out of logical range: null state
        right=(0, 0, 0),  # all zero
        head=(300_000, 150_000, -10_000)))  # behind the screen: impossible
    assert (s.gaze, s.left_eye, s.right_eye, s.head) == (None, None, None, None)
    one_component = parser.parse(tracking_report(10, (1, 1), left=(100, 100, 2_500_000), right=(1, 1, 1)))
    assert one_component.left_eye is None  # z beyond the logical maximum (2 m)
    assert one_component.right_eye is not None


@pytest.mark.parametrize("unit, exponent, z_raw, z_m", [
    (b"\x65\x11", 0x0C, 650_000, 0.65),  # cm × 10^-4: micrometres (the page's convention)
    (b"\x65\x11", 0x0F, 650, 0.65),  # cm × 10^-1: millimetres
    (b"\x65\x13", 0x0E, 2559, 0.649986),  # English linear, inch × 10^-2
    (b"\x65\x00", 0x00, 650_000, 0.65),  # no unit declared (as the reference driver): µm
])
def test_declared_length_units_are_honoured(unit, exponent, z_raw, z_m):
    parser = TrackingDataParser(parse_descriptor(tracker_descriptor(unit, exponent)), SCREEN)
    s = parser.parse(tracking_report(5, (1, 1), left=(1, 1, z_raw), right=(1, 1, z_raw)))
    assert s.left_eye[2] == approx(z_m, rel=1e-6)


def test_report_that_does_not_match_the_descriptor():
    d = parse_descriptor(tracker_descriptor())
    parser = TrackingDataParser(d, SCREEN)
    good = tracking_report(5, (1, 1), (1, 1, 1), (1, 1, 1))
    with pytest.raises(ReportMismatch, match=r"input report 0x10: 54 data bytes, the descriptor says 55"):
        parser.parse(good[:-1])
    with pytest.raises(ReportMismatch, match=r"unknown input report id 0x42 \(descriptor has 0x10\)"):
        parser.parse(b"\x42" + good[1:])
    with pytest.raises(ReportMismatch, match="empty"):
        parser.parse(b"")


def test_feature_reports():
    d = parse_descriptor(tracker_descriptor())
    caps = read_capabilities(d, capabilities_report())
    assert caps.tracker_quality == 1
    assert (caps.min_distance_m, caps.optimum_distance_m, caps.max_distance_m) == approx((0.5, 0.65, 0.9))
    assert (caps.max_screen_width_m, caps.max_screen_height_m) == approx((0.7, 0.4))
    conf = read_configuration(d, configuration_report())
    assert (conf.display_manufacturer_id, conf.display_product_id) == (0x10AC, 0xA0C4)
    assert (conf.display_serial_number, conf.display_manufacturer_date) == (123456, 0x1E21)
    assert (conf.screen.width_m, conf.screen.height_m) == approx((0.6, 0.34))
    status = read_status(d, status_report(4, 120))
    assert status.configuration_status is ConfigurationStatus.USER_CALIBRATION_NEEDED
    assert status.sampling_frequency_hz == approx(120.0)
    assert read_configuration(d, configuration_report(0, 0)).screen is None
    with pytest.raises(ReportMismatch, match="is not Configuration"):
        read_configuration(d, status_report())


def test_control_report_encodes_mode_request():
    d = parse_descriptor(tracker_descriptor())
    layout = d.layout(ReportKind.FEATURE, 0x14)
    mode = int(ModeRequest.GAZE_POINT | ModeRequest.EYE_POSITION)
    payload = encode_payload(layout, {u(Usage.DEVICE_MODE_REQUEST): mode})
    assert payload == b"\x03"
    assert decode_payload(layout, payload).find(u(Usage.DEVICE_MODE_REQUEST)).value == 3
    with pytest.raises(ValueError, match="outside 0..7"):
        encode_payload(layout, {u(Usage.DEVICE_MODE_REQUEST): 8})
    assert encode_payload(layout, {u(Usage.DEVICE_MODE_REQUEST): 4}, base=b"\x03") == b"\x04"


def test_timestamp_as_one_64_bit_field():
    # the same report with the timestamp declared as one 64-bit field instead of 8 bytes
    desc = tracker_descriptor().replace(b"\x09\x20\x95\x08\x81\x02", b"\x75\x40\x95\x01\x09\x20\x81\x02\x75\x08")
    parser = TrackingDataParser(parse_descriptor(desc), SCREEN)
    assert parser.parse(tracking_report(2**40 + 7, (1, 1), (1, 1, 1), (1, 1, 1))).sensor_time_us == 2**40 + 7


# ---------------------------------------------------------------------------------------------
# blinks

MS = 1_000_000


def run(detector: DropoutBlinkDetector, samples: list[tuple[int, bool, bool]]) -> list[EyeEvent]:
    events = []
    for t_ms, left, right in samples:
        events += detector.update(t_ms * MS, left, right)
    return events


def at_100hz(start_ms: int, end_ms: int, left: bool, right: bool) -> list[tuple[int, bool, bool]]:
    return [(t, left, right) for t in range(start_ms, end_ms, 10)]


def test_a_150_ms_dropout_of_both_eyes_is_one_blink():
    samples = at_100hz(0, 1000, True, True) + at_100hz(1000, 1150, False, False) + at_100hz(1150, 1500, True, True)
    d = DropoutBlinkDetector()
    assert run(d, samples) == [EyeEvent(Eyes.BOTH, 1000 * MS, 150 * MS)]


def test_a_20_ms_dropout_is_no_blink():
    d = DropoutBlinkDetector()
    samples = at_100hz(0, 1000, True, True) + at_100hz(1000, 1020, False, False) + at_100hz(1020, 1200, True, True)
    assert run(d, samples) == []
    assert d.too_short == 1


def test_one_eye_alone_is_a_wink():
    d = DropoutBlinkDetector()
    samples = at_100hz(0, 1000, True, True) + at_100hz(1000, 1200, False, True) + at_100hz(1200, 1400, True, True)
    samples += at_100hz(1400, 1500, True, False) + at_100hz(1500, 1700, True, True)
    assert run(d, samples) == [EyeEvent(Eyes.LEFT, 1000 * MS, 200 * MS), EyeEvent(Eyes.RIGHT, 1400 * MS, 100 * MS)]


def test_a_2_s_dropout_is_not_a_blink_but_lost():
    d = DropoutBlinkDetector()
    events = run(d, at_100hz(0, 1000, True, True) + at_100hz(1000, 2000, False, False))
    assert d.lost(2000 * MS) and d.closing_since == 1000 * MS
    events += run(d, at_100hz(2000, 3000, False, False) + at_100hz(3000, 3200, True, True))
    assert events == [] and d.too_long == 1
    assert not d.lost(3200 * MS)


def test_eyes_closing_a_few_ms_apart_still_make_a_blink_but_far_apart_do_not():
    d = DropoutBlinkDetector()
    samples = at_100hz(0, 1000, True, True) + at_100hz(1000, 1020, False, True) \
        + at_100hz(1020, 1150, False, False) + at_100hz(1150, 1300, True, True)
    assert run(d, samples) == [EyeEvent(Eyes.BOTH, 1000 * MS, 150 * MS)]
    samples = at_100hz(1300, 2000, True, True) + at_100hz(2000, 2200, False, True) \
        + at_100hz(2200, 2300, False, False) + at_100hz(2300, 2400, True, True)
    assert run(d, samples) == [] and d.unpaired == 1


def test_a_tracker_that_stops_sending_during_a_blink():
    # reference drivers send no report while they see no eyes: a gap is a dropout
    d = DropoutBlinkDetector(max_gap_ns=35 * MS)
    samples = at_100hz(0, 1000, True, True) + at_100hz(1150, 1300, True, True)
    assert run(d, samples) == [EyeEvent(Eyes.BOTH, 1000 * MS, 150 * MS)]
    assert run(DropoutBlinkDetector(), samples) == []  # without gap detection, nothing to see


def test_blink_detector_ignores_repeated_times_and_checks_its_limits():
    d = DropoutBlinkDetector()
    assert d.update(10, True, True) == [] and d.update(10, False, False) == []
    with pytest.raises(ValueError):
        DropoutBlinkDetector(min_ns=0)
    with pytest.raises(ValueError):
        DropoutBlinkDetector(min_ns=5, max_ns=4)


def test_sensor_clock_keeps_device_spacing_under_transport_jitter():
    clock = SensorClock()
    jitter_ns = [900_000, 150_000, 2_000_000, 400_000, 120_000, 3_000_000]
    base = 5_000_000_000
    mapped = [clock.to_host(1_000_000 + 8_333 * i, base + 8_333_000 * i + j) for i, j in enumerate(jitter_ns)]
    # after the least-delayed report (i=4) the spacing is exactly the sensor's 8.333 ms
    assert [b - a for a, b in pairwise(mapped[4:])] == [8_333_000]
    assert all(m <= base + 8_333_000 * i + j for i, (m, j) in enumerate(zip(mapped, jitter_ns, strict=True)))
    assert clock.to_host(None, 42) == 42
    clock.to_host(10, base + 10**11)  # the device clock went backwards: start over
    assert clock.resets == 1


# ---------------------------------------------------------------------------------------------
# the device, faked at the hidapi boundary only


class FakeHidDevice:
    """Stands in for `hid.device()`: the same methods, returning lists of byte values."""

    def __init__(self, descriptor: bytes, features: dict[int, bytes], reports: list[bytes]) -> None:
        self._descriptor = descriptor
        self._features = features
        self._reports = list(reports)
        self.nonblocking = False
        self.opened: bytes | None = None
        self.closed = False
        self.sent: list[bytes] = []

    def open_path(self, path: bytes) -> None:
        self.opened = path

    def set_nonblocking(self, v: int) -> int:
        self.nonblocking = bool(v)
        return 0

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]:
        if self.opened is None:
            raise ValueError("not open")
        if not self._reports:
            if not self.nonblocking:
                raise AssertionError("a blocking read with nothing to read would hang")
            return []
        return list(self._reports.pop(0)[:max_length])

    def get_feature_report(self, report_num: int, max_length: int) -> list[int]:
        if report_num not in self._features:
            raise OSError("get_feature_report failed")
        return list(self._features[report_num][:max_length])

    def send_feature_report(self, buff) -> int:
        self.sent.append(bytes(buff))
        return len(buff)

    def get_report_descriptor(self) -> list[int]:
        return list(self._descriptor)

    def get_manufacturer_string(self) -> str:
        return "Acme"

    def get_product_string(self) -> str:
        return "Gaze 1"

    def close(self) -> None:
        self.closed = True


def test_the_fake_has_only_methods_the_real_hidapi_device_has():
    fake = {n for n in vars(FakeHidDevice) if not n.startswith("_")}
    assert fake <= set(dir(hid.device)), fake - set(dir(hid.device))


TRACKER_INFO = {"path": b"/dev/hidraw3", "vendor_id": 0x2104, "product_id": 0x0313, "serial_number": "",
                "release_number": 1, "manufacturer_string": "Acme", "product_string": "Gaze 1",
                "usage_page": 0x12, "usage": 0x01, "interface_number": 0}
KEYBOARD_INFO = {"path": b"/dev/hidraw0", "vendor_id": 0x046D, "product_id": 0xC31C, "serial_number": "",
                 "release_number": 1, "manufacturer_string": "Logitech", "product_string": "Keyboard",
                 "usage_page": 0x01, "usage": 0x06, "interface_number": 0}


def fake_api(device: FakeHidDevice, devices: list[dict]) -> types.SimpleNamespace:
    return types.SimpleNamespace(enumerate=lambda vendor_id=0, product_id=0: list(devices), device=lambda: device)


def standard_features() -> dict[int, bytes]:
    return {0x11: capabilities_report(), 0x12: configuration_report(), 0x13: status_report(1, 100)}


def test_hid_tracker_end_to_end_with_blinks():
    # 100 Hz from sensor time 10 s; both eyes gone for 150 ms from 10.5 s; delivered with jitter
    reports = []
    for i in range(100):
        t_us = 10_000_000 + 10_000 * i
        eyes_gone = 10_500_000 <= t_us < 10_650_000
        eye = (NOT_TRACKED,) * 3 if eyes_gone else None
        reports.append(tracking_report(t_us, (300_000, 170_000), eye or (268_000, 150_000, 650_000),
                                       eye or (332_000, 150_000, 650_000)))
    host = iter(2_000_000_000 + 10_000_000 * i + (i * 7919 % 5) * 300_000 for i in range(1000))
    device = FakeHidDevice(tracker_descriptor(), standard_features(), reports)
    tracker = HidTracker.open(api=fake_api(device, [KEYBOARD_INFO, TRACKER_INFO]), clock=lambda: next(host))
    assert device.opened == b"/dev/hidraw3" and device.nonblocking
    assert (tracker.screen.width_m, tracker.screen.height_m) == approx((0.6, 0.34))
    assert tracker.capabilities.optimum_distance_m == approx(0.65)
    assert tracker.status.configuration_status is ConfigurationStatus.READY
    assert tracker.sample_period_ns == 10_000_000
    readings = tracker.poll(max_reports=60) + tracker.poll()
    assert len(readings) == 100 and tracker.poll() == []
    assert readings[0].sample.gaze == approx((0.0, 0.0))
    assert readings[0].sample.left_eye == approx((-0.032, 0.02, 0.65))
    assert [r.capture_ns - readings[0].capture_ns for r in readings[-3:]] == [970 * MS, 980 * MS, 990 * MS]
    detector = DropoutBlinkDetector(max_gap_ns=3 * tracker.sample_period_ns)
    events = [e for r in readings
              for e in detector.update(r.capture_ns, r.sample.left_eye is not None, r.sample.right_eye is not None)]
    assert len(events) == 1
    assert events[0].eyes is Eyes.BOTH and events[0].duration_ns == 150 * MS
    assert events[0].start_ns - readings[0].capture_ns == 500 * MS
    assert tracker.request_mode(ModeRequest.GAZE_POINT | ModeRequest.EYE_POSITION | ModeRequest.HEAD_POSITION)
    assert device.sent == [b"\x14\x07"]
    tracker.close()
    assert device.closed


def test_mismatched_reports_are_skipped_counted_and_told_once(caplog):
    good = tracking_report(1_000, (300_000, 170_000), (268_000, 150_000, 650_000), (332_000, 150_000, 650_000))
    reports = [good, good[:-4], b"\x42" + good[1:], good + b"\x00\x00", good[:-4], status_report(), good]
    device = FakeHidDevice(tracker_descriptor(), standard_features(), reports)
    tracker = HidTracker.open(api=fake_api(device, [TRACKER_INFO]), clock=iter(range(10**9, 2 * 10**9, 10**6)).__next__)
    with caplog.at_level(logging.WARNING, logger="gazelink.send.hid"):
        readings = tracker.poll()
    assert len(readings) == 2 and all(r.sample.gaze == approx((0.0, 0.0)) for r in readings)
    assert tracker.skipped == 5  # short ×2, unknown id 0x42, long, a feature report's id on the input pipe
    assert tracker.skip_reasons["input report 0x10: 51 data bytes, the descriptor says 55"] == 2
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 4 and all("\n" not in line for line in lines)
    assert any("unknown input report id 0x42" in line for line in lines)
    assert any("57 data bytes" in line for line in lines)
    assert any("unknown input report id 0x13" in line for line in lines)
    assert "Traceback" not in caplog.text


def test_no_tracker_among_the_devices_names_what_was_seen():
    with pytest.raises(HidTrackerError) as err:
        find_tracker([KEYBOARD_INFO], None)
    assert str(err.value) == ("no HID eye tracker found (usage page 0x12); devices seen: 046d:c31c Logitech Keyboard "
                              "(usage page 0x01, usage 0x06) at /dev/hidraw0")
    assert find_tracker([KEYBOARD_INFO, TRACKER_INFO], "2104:0313")["path"] == b"/dev/hidraw3"
    with pytest.raises(HidTrackerError, match="no HID eye tracker 2104:9999"):
        find_tracker([TRACKER_INFO], "2104:9999")
    assert find_tracker([KEYBOARD_INFO], "/dev/hidraw7")["path"] == b"/dev/hidraw7"


def test_real_hidapi_without_a_tracker_gives_one_clear_line(capsys):
    if any(d.get("usage_page") == 0x12 for d in hid.enumerate()):
        system.require("a HID bus without an eye tracker")

    def command(argv):
        HidTracker.open()
        return 0

    assert run_command(command, []) == 2
    err = capsys.readouterr().err
    assert err.startswith("gazelink: error: no HID eye tracker found (usage page 0x12); devices seen: ")
    assert err.count("\n") == 1


def test_a_device_that_is_no_eye_tracker_or_gives_no_screen_size():
    device = FakeHidDevice(BOOT_MOUSE, {}, [])
    with pytest.raises(HidTrackerError, match="no eye-tracker Tracking Data input report"):
        HidTracker.open("/dev/hidraw3", api=fake_api(device, [TRACKER_INFO]))
    assert device.closed
    device = FakeHidDevice(tracker_descriptor(), {0x12: configuration_report(0, 0)}, [])
    with pytest.raises(HidTrackerError, match="no calibrated screen size"):
        HidTracker.open(api=fake_api(device, [TRACKER_INFO]))
    device = FakeHidDevice(tracker_descriptor(), {}, [])  # features unreadable: fall back
    tracker = HidTracker.open(api=fake_api(device, [TRACKER_INFO]), default_screen=SCREEN)
    assert tracker.screen == SCREEN and tracker.status is None and tracker.sample_period_ns is None


def test_a_descriptor_given_from_a_file_replaces_an_unreadable_one(tmp_path):
    class NoDescriptor(FakeHidDevice):
        def get_report_descriptor(self) -> list[int]:
            raise OSError("HIDIOCGRDESC failed")

    device = NoDescriptor(b"", standard_features(), [])
    with pytest.raises(HidTrackerError, match="cannot read its report descriptor"):
        HidTracker.open(api=fake_api(device, [TRACKER_INFO]))
    path = tmp_path / "tracker.rdesc"
    path.write_bytes(tracker_descriptor())
    tracker = HidTracker.open(api=fake_api(device, [TRACKER_INFO]), descriptor=path.read_bytes())
    assert math.isclose(tracker.screen.width_m, 0.6)


def test_a_tracker_whose_descriptor_uses_no_report_ids():
    # without Report ID items every report is report 0: one input report, and one feature
    # report holding capabilities, configuration, status and control one after the other
    desc = tracker_descriptor()
    for rid in (0x10, 0x11, 0x12, 0x13, 0x14):
        desc = desc.replace(bytes([0x85, rid]), b"")
    d = parse_descriptor(desc)
    assert not d.uses_report_ids
    assert [(r.kind, r.report_id, r.byte_length) for r in d.reports] == [
        (ReportKind.INPUT, 0, 55), (ReportKind.FEATURE, 0, 21 + 18 + 3 + 1)]
    feature = capabilities_report()[1:] + configuration_report()[1:] + status_report(1, 60)[1:] + b"\x00"
    report = tracking_report(77, (300_000, 170_000), (268_000, 150_000, 650_000), (332_000, 150_000, 650_000))
    device = FakeHidDevice(desc, {0: b"\x00" + feature}, [report[1:]])  # hidapi: number 0 first
    tracker = HidTracker.open(api=fake_api(device, [TRACKER_INFO]))
    assert (tracker.screen.width_m, tracker.screen.height_m) == approx((0.6, 0.34))
    assert tracker.status.sampling_frequency_hz == approx(60.0)
    (reading,) = tracker.poll()
    assert reading.sample.sensor_time_us == 77 and reading.sample.left_eye == approx((-0.032, 0.02, 0.65))
    assert tracker.request_mode(ModeRequest.GAZE_POINT)
    assert device.sent == [b"\x00" + feature[:-1] + b"\x01"]  # the rest of the report kept as read
