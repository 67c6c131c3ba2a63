"""The protocol's message bodies at their edges: every range on both sides of its bound, the
numbers on the wire, the rules a type cannot state in their own words (each one a mutant the
codec tests did not notice, bench/mutation.sh). Bodies go through the real wire decoder."""

from __future__ import annotations

import struct

import msgspec
import numpy as np
import pytest

from gazelink.protocol import codec, messages
from gazelink.protocol.messages import (
    BODY_TYPES,
    TOPIC_KIND,
    BlinkEvent,
    ClockRequest,
    ClockResponse,
    Eyes,
    GazeState,
    HeadPose,
    Hello,
    MessageType,
    TrackingState,
    display_name,
    point3,
)

GOOD = {
    MessageType.HELLO: ["a", "Site A", 1, "south"],
    MessageType.GAZE: [[0.0, 1.2, -0.8], 1.0, 0.5, 0.9, 2, "b", 12],
    MessageType.BLINK: [1_000, 200_000_000, 3, 13],
    MessageType.HEAD: [[0.0, 1.2, 0.8], [1.0, 0.0, 0.0, 0.0]],
    MessageType.CLOCK_REQUEST: ["b", 7],
    MessageType.CLOCK_RESPONSE: [7, 100, 150, 160],
}


def wire(mtype: MessageType, body: list) -> bytes:
    """A message as a peer would build it: the v1 header, then the body as a msgpack array."""
    payload = msgspec.msgpack.encode(body)
    return struct.pack("<4sBBHIq", b"GZLK", 1, int(mtype), len(payload), 0, 0) + payload


def decode(mtype: MessageType, **fields_at: object) -> messages.Body:
    """GOOD[mtype] with fields replaced (f2=v: field 2; f0_1=v: item 1 of field 0), decoded."""
    body = list(GOOD[mtype])
    for key, value in fields_at.items():
        index = [int(i) for i in key[1:].split("_")]
        if len(index) == 1:
            body[index[0]] = value
        else:
            inner = list(body[index[0]])
            inner[index[1]] = value
            body[index[0]] = inner
    return codec.decode_message(wire(mtype, body)).body


def refused(mtype: MessageType, **fields_at: object) -> str:
    with pytest.raises(codec.DecodeError) as err:
        decode(mtype, **fields_at)
    assert err.value.code == "invalid_field"
    return err.value.detail


def test_the_numbers_on_the_wire():
    assert messages.PROTOCOL_VERSION == 1
    assert {m.name: int(m) for m in MessageType} == {
        "HELLO": 1, "GAZE": 2, "BLINK": 3, "HEAD": 4, "CLOCK_REQUEST": 5, "CLOCK_RESPONSE": 6}
    assert {m.name: int(m) for m in TrackingState} == {"LOST": 0, "TRACKING": 1, "FIXATION": 2, "SACCADE": 3}
    assert {m.name: int(m) for m in Eyes} == {"LEFT": 1, "RIGHT": 2, "BOTH": 3}
    assert BODY_TYPES == {MessageType.HELLO: Hello, MessageType.GAZE: GazeState, MessageType.BLINK: BlinkEvent,
                          MessageType.HEAD: HeadPose, MessageType.CLOCK_REQUEST: ClockRequest,
                          MessageType.CLOCK_RESPONSE: ClockResponse}
    assert {cls: cls.TYPE for cls in BODY_TYPES.values()} == {cls: t for t, cls in BODY_TYPES.items()}
    assert TOPIC_KIND == {MessageType.HELLO: "hello", MessageType.GAZE: "gaze", MessageType.BLINK: "blink",
                          MessageType.HEAD: "head"}


@pytest.mark.parametrize("mtype", list(GOOD))
def test_a_body_is_a_frozen_array_of_exactly_its_fields(mtype):
    body = decode(mtype)
    assert msgspec.msgpack.decode(msgspec.msgpack.encode(body)) == GOOD[mtype]  # an array, in order
    with pytest.raises(AttributeError, match="immutable"):
        setattr(body, body.__struct_fields__[0], GOOD[mtype][0])
    with pytest.raises(codec.DecodeError, match="invalid_field"):
        codec.decode_message(wire(mtype, [*GOOD[mtype], 0]))  # one field too many


@pytest.mark.parametrize("bound", [100.0, -100.0])
def test_a_position_may_be_100_m_from_the_origin_and_no_further(bound):
    assert decode(MessageType.GAZE, f0_0=bound).fixation[0] == bound
    assert decode(MessageType.HEAD, f0_2=bound).position[2] == bound
    beyond = bound * 1.000001
    refused(MessageType.GAZE, f0_1=beyond)
    refused(MessageType.HEAD, f0_0=beyond)
    assert messages.ROOM_LIMIT_M == 100.0


@pytest.mark.parametrize("index", [1, 2, 3])
def test_lids_and_confidence_are_0_to_1(index):
    name = GazeState.__struct_fields__[index]
    for inside in (0.0, 1.0):
        assert getattr(decode(MessageType.GAZE, **{f"f{index}": inside}), name) == inside
    for outside in (-1e-9, 1.000001):
        assert "gaze" in refused(MessageType.GAZE, **{f"f{index}": outside})


def test_a_quaternion_component_may_be_1_001_at_most_either_way():
    for c in (1.001, -1.001):
        assert decode(MessageType.HEAD, f1_0=c).orientation[0] == c
    # the bound, not the norm rule, refuses these: the error names the field and the bound
    assert refused(MessageType.HEAD, f1_0=1.0011) == "head: Expected `float` <= 1.001 - at `$[1][0]`"
    assert refused(MessageType.HEAD, f1_3=-1.0011) == "head: Expected `float` >= -1.001 - at `$[1][3]`"
    assert decode(MessageType.HEAD, f1_0=-1.0).orientation == (-1.0, 0.0, 0.0, 0.0)


def test_the_orientation_must_be_a_unit_quaternion_within_1e_3():
    near = 0.7072  # norm 1.000151
    assert decode(MessageType.HEAD, f1_0=near, f1_1=near).orientation == (near, near, 0.0, 0.0)
    assert refused(MessageType.HEAD, f1_0=0.71, f1_1=0.71) == (
        "head: orientation is not a unit quaternion (norm 1.004092)")
    assert refused(MessageType.HEAD, f1_0=0.5) == "head: orientation is not a unit quaternion (norm 0.500000)"
    assert messages.QUAT_NORM_TOLERANCE == 1e-3


def test_counters_and_ids_are_unsigned_32_bit():
    top = 2**32 - 1
    assert decode(MessageType.GAZE, f6=top).blink_count == top
    assert decode(MessageType.BLINK, f3=0).blink_count == 0
    assert decode(MessageType.CLOCK_REQUEST, f1=top).request_id == top
    assert decode(MessageType.CLOCK_RESPONSE, f0=0).request_id == 0
    refused(MessageType.GAZE, f6=2**32)
    refused(MessageType.BLINK, f3=-1)
    refused(MessageType.CLOCK_REQUEST, f1=2**32)


def test_times_are_non_negative_signed_64_bit():
    top = 2**63 - 1
    assert decode(MessageType.BLINK, f0=top).start_ns == top
    assert decode(MessageType.BLINK, f0=0).start_ns == 0
    refused(MessageType.BLINK, f0=2**63)
    refused(MessageType.BLINK, f0=-1)
    assert decode(MessageType.CLOCK_RESPONSE, f1=top, f2=0, f3=0).t1_ns == top
    refused(MessageType.CLOCK_RESPONSE, f1=2**63)


def test_a_blink_lasts_at_most_5_s():
    assert messages.MAX_BLINK_NS == 5_000_000_000
    assert decode(MessageType.BLINK, f1=5_000_000_000).duration_ns == 5_000_000_000
    assert decode(MessageType.BLINK, f1=0).duration_ns == 0
    refused(MessageType.BLINK, f1=5_000_000_001)
    refused(MessageType.BLINK, f1=-1)


def test_the_protocol_version_in_a_hello_is_1_to_255():
    for v in (1, 255):
        assert decode(MessageType.HELLO, f2=v).protocol_version == v
    for v in (0, 256):
        refused(MessageType.HELLO, f2=v)


def test_site_ids_targets_and_seats():
    assert decode(MessageType.HELLO, f0="a" + "b_-9" * 7 + "xyz").site_id == "a" + "b_-9" * 7 + "xyz"  # 32
    for bad in ("a" * 33, "_a", "A", ""):
        refused(MessageType.HELLO, f0=bad)
        refused(MessageType.CLOCK_REQUEST, f0=bad)
    assert decode(MessageType.GAZE, f5="").target == ""
    assert decode(MessageType.GAZE, f5="site-2").target == "site-2"
    refused(MessageType.GAZE, f5="Site")
    assert decode(MessageType.HELLO, f3="North_2-b" + "x" * 23).seat == "North_2-b" + "x" * 23  # 32
    for bad in ("", "x" * 33, "a b", "süd"):
        refused(MessageType.HELLO, f3=bad)


def test_a_display_name_is_64_utf8_bytes_at_most():
    assert messages.MAX_NAME_BYTES == 64
    assert decode(MessageType.HELLO, f1="n" * 64).display_name == "n" * 64
    assert decode(MessageType.HELLO, f1="é" * 32).display_name == "é" * 32
    assert refused(MessageType.HELLO, f1="é" * 33) == "hello: display_name is 66 UTF-8 bytes, more than 64"
    refused(MessageType.HELLO, f1="n" * 65)
    assert display_name("a" + "é" * 40) == "a" + "é" * 31  # the cut half character is dropped
    assert display_name("n" * 70) == "n" * 64 and display_name("Site A") == "Site A"


def test_a_clock_response_may_send_when_it_received_but_not_before():
    assert decode(MessageType.CLOCK_RESPONSE, f2=150, f3=150).t3_ns == 150
    assert refused(MessageType.CLOCK_RESPONSE, f2=150, f3=149) == (
        "clock_response: t3 (server send) is before t2 (server receive)")


def test_point3_is_a_plain_float_triple():
    p = point3(np.array([1, 2, 3], np.int32))
    assert p == (1.0, 2.0, 3.0) and all(type(v) is float for v in p)
    with pytest.raises(ValueError):
        point3([1.0, 2.0])
