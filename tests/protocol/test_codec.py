import math
import struct

import msgspec
import pytest

from gazelink.protocol import codec
from gazelink.protocol.messages import (
    BlinkEvent,
    ClockRequest,
    ClockResponse,
    Eyes,
    GazeState,
    HeadPose,
    Hello,
    TrackingState,
)

SAMPLES = {
    "hello": Hello("a", "Site A", 1, "south"),
    "gaze": GazeState((0.0, 1.2, -0.8), 1.0, 0.75, 0.9, TrackingState.FIXATION, "b", 12),
    "gaze_no_target": GazeState((0.5, 0.74, 0.1), 0.0, 0.0, 0.0, TrackingState.LOST, "", 0),
    "blink": BlinkEvent(1_000_000_000, 200_000_000, Eyes.BOTH, 13),
    "head": HeadPose((0.0, 1.2, 0.8), (0.0, 0.0, 1.0, 0.0)),
    "clock_request": ClockRequest("b", 7),
    "clock_response": ClockResponse(7, 100, 150, 160),
}


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_golden_message_bytes(name, golden_bytes):
    body = SAMPLES[name]
    data = codec.encode_message(body, seq=42, capture_ns=1_234_567_890_123)
    golden_bytes(f"wire/{name}.bin", data)
    packet = codec.decode_message(data)
    assert packet.body == body and packet.seq == 42 and packet.capture_ns == 1_234_567_890_123


def test_golden_frame_bytes(golden_bytes):
    frame = codec.encode_frame("a", SAMPLES["gaze"], seq=1, capture_ns=5)
    golden_bytes("wire/frame_gaze_a.bin", frame)
    assert frame.startswith(b"gaze.a\x00GZLK\x01\x02")
    decoded = codec.decode_frame(frame)
    assert decoded.site_id == "a" and decoded.packet.body == SAMPLES["gaze"]


def test_header_layout_is_little_endian_and_explicit():
    data = codec.encode_message(SAMPLES["blink"], seq=0x01020304, capture_ns=0x0A0B0C0D)
    assert data[:4] == b"GZLK"
    assert data[4] == 1 and data[5] == 3
    assert struct.unpack_from("<H", data, 6)[0] == len(data) - codec.HEADER_SIZE
    assert data[8:12] == bytes([4, 3, 2, 1])
    assert data[12:20] == bytes([0x0D, 0x0C, 0x0B, 0x0A, 0, 0, 0, 0])


def _raw(mtype: int, body: object, *, version: int = 1, magic: bytes = b"GZLK", seq: int = 0,
         capture_ns: int = 0) -> bytes:
    payload = msgspec.msgpack.encode(body)
    return struct.pack("<4sBBHIq", magic, version, mtype, len(payload), seq, capture_ns) + payload


GOOD_GAZE = [[0.0, 1.2, -0.8], 1.0, 0.75, 0.9, 2, "b", 12]


def _gaze_with(index: int, value: object) -> list:
    body = [list(v) if isinstance(v, list) else v for v in GOOD_GAZE]
    if isinstance(index, tuple):
        body[index[0]][index[1]] = value
    else:
        body[index] = value
    return body


BAD_GAZE = {
    "fixation NaN": ((0, 0), math.nan),
    "fixation inf": ((0, 1), math.inf),
    "fixation outside room limit": ((0, 2), 1000.0),
    "fixation as text": ((0, 0), "x"),
    "openness left > 1": (1, 1.5),
    "openness right < 0": (2, -0.1),
    "openness NaN": (1, math.nan),
    "confidence > 1": (3, 2.0),
    "unknown tracking state": (4, 9),
    "target not a site id": (5, "B C"),
    "target too long": (5, "x" * 40),
    "blink count negative": (6, -1),
    "blink count too big": (6, 2**40),
}


@pytest.mark.parametrize("case", sorted(BAD_GAZE))
def test_every_gaze_field_is_validated(case):
    index, value = BAD_GAZE[case]
    with pytest.raises(codec.DecodeError) as err:
        codec.decode_message(_raw(2, _gaze_with(index, value)))
    assert err.value.code == "invalid_field"


def test_gaze_with_wrong_arity_is_rejected():
    for body in (GOOD_GAZE[:-1], GOOD_GAZE + [1], [[0.0, 1.0], *GOOD_GAZE[1:]]):
        with pytest.raises(codec.DecodeError) as err:
            codec.decode_message(_raw(2, body))
        assert err.value.code == "invalid_field"


OTHER_BAD = {
    "hello bad site": (1, ["A!", "x", 1, "south"]),
    "hello long name": (1, ["a", "n" * 65, 1, "south"]),
    "hello version 0": (1, ["a", "x", 0, "south"]),
    "blink too long": (3, [0, 6_000_000_000, 3, 1]),
    "blink no eyes": (3, [0, 100, 0, 1]),
    "blink bad eyes": (3, [0, 100, 4, 1]),
    "blink negative start": (3, [-5, 100, 3, 1]),
    "head not unit": (4, [[0, 1, 0], [0.5, 0.5, 0.0, 0.0]]),
    "head NaN quaternion": (4, [[0, 1, 0], [math.nan, 0, 0, 0]]),
    "head NaN position": (4, [[math.nan, 1, 0], [1.0, 0, 0, 0]]),
    "clock response t3 before t2": (6, [1, 10, 20, 19]),
    "clock request bad client": (5, ["", 1]),
}


@pytest.mark.parametrize("case", sorted(OTHER_BAD))
def test_other_messages_are_validated(case):
    mtype, body = OTHER_BAD[case]
    with pytest.raises(codec.DecodeError) as err:
        codec.decode_message(_raw(mtype, body))
    assert err.value.code == "invalid_field"


def test_envelope_errors_are_named():
    good = codec.encode_message(SAMPLES["gaze"], 1, 2)
    cases = {
        "truncated": [good[:10], good[:-3], b""],
        "oversized": [good + b"\x00" * codec.MAX_MESSAGE_SIZE],
        "bad_magic": [b"XXXX" + good[4:]],
        "unknown_version": [_raw(2, GOOD_GAZE, version=2), _raw(2, GOOD_GAZE, version=0)],
        "unknown_type": [_raw(99, GOOD_GAZE)],
        "length_mismatch": [good + b"\x00"],
        "invalid_field": [_raw(2, GOOD_GAZE, capture_ns=-1), _raw(2, {"not": "an array"}),
                          good[:codec.HEADER_SIZE] + b"\xc1" * (len(good) - codec.HEADER_SIZE)],
    }
    for code, datas in cases.items():
        for data in datas:
            with pytest.raises(codec.DecodeError) as err:
                codec.decode_message(data)
            assert err.value.code == code, (code, data)


def test_frame_topic_errors():
    msg = codec.encode_message(SAMPLES["gaze"], 1, 2)
    hello = codec.encode_message(SAMPLES["hello"], 1, 2)
    for frame in (msg, b"gaze.a" + msg, b"gazes.a\x00" + msg, b"gaze.A B\x00" + msg,
                  b"blink.a\x00" + msg, b"hello.b\x00" + hello):
        with pytest.raises(codec.DecodeError) as err:
            codec.decode_frame(frame)
        assert err.value.code == "bad_topic", frame
    with pytest.raises(codec.DecodeError) as err:
        codec.decode_frame(b"gaze.a\x00" + b"\x00" * 2000)
    assert err.value.code == "oversized"


def test_encoder_refuses_invalid_site_id():
    with pytest.raises(ValueError):
        codec.topic(SAMPLES["gaze"].TYPE, "Bad Site")


@pytest.mark.parametrize("topic_site", ["a\n", "a\r\n", "\n"])
def test_a_topic_site_with_a_trailing_newline_is_a_bad_topic(topic_site):
    msg = codec.encode_message(SAMPLES["gaze"], 1, 2)
    with pytest.raises(codec.DecodeError) as err:
        codec.decode_frame(f"gaze.{topic_site}".encode() + b"\x00" + msg)
    assert err.value.code == "bad_topic"


@pytest.mark.parametrize("index,value", [(5, "b\n"), (5, "\n")])
def test_a_target_with_a_trailing_newline_is_invalid(index, value):
    with pytest.raises(codec.DecodeError) as err:
        codec.decode_message(_raw(2, _gaze_with(index, value)))
    assert err.value.code == "invalid_field"


@pytest.mark.parametrize("mtype,body", [
    (1, ["a\n", "Site A", 1, "south"]),
    (1, ["a", "Site A", 1, "south\n"]),
    (5, ["b\n", 7]),
])
def test_hello_and_clock_ids_are_anchored_to_the_whole_string(mtype, body):
    with pytest.raises(codec.DecodeError) as err:
        codec.decode_message(_raw(mtype, body))
    assert err.value.code == "invalid_field"


def test_encoder_refuses_a_site_id_with_a_trailing_newline():
    with pytest.raises(ValueError):
        codec.topic(SAMPLES["gaze"].TYPE, "a\n")


def test_a_long_display_name_is_cut_to_64_bytes_at_a_character_boundary_and_decodes():
    from gazelink.protocol.messages import display_name

    name = display_name("é" * 40)
    assert len(name.encode("utf-8")) == 64 and name == "é" * 32
    hello = Hello("a", display_name("ab" + "€" * 30), 1, "south")
    assert codec.decode_frame(codec.encode_frame("a", hello, 0, 0)).packet.body == hello
