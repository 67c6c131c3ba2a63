"""The codec at its edges: every size limit on both sides of the line, every refusal's exact
words, the header's layout and a good message built the same way as each bad one (each a mutant
the other codec tests let through, bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import struct

import pytest

from gazelink.protocol import codec
from gazelink.protocol.messages import PROTOCOL_VERSION, BlinkEvent, Eyes, GazeState, Hello, MessageType, TrackingState

GAZE = GazeState((0.0, 1.2, -0.8), 1.0, 0.75, 0.9, TrackingState.FIXATION, "b", 12)


def refused(data: bytes, decode=codec.decode_message) -> str:
    with pytest.raises(codec.DecodeError) as err:
        decode(data)
    return str(err.value)


def message(mtype: int = int(MessageType.GAZE), body: bytes | None = None, *, magic: bytes = codec.MAGIC,
            version: int = PROTOCOL_VERSION, body_len: int | None = None, seq: int = 3, capture_ns: int = 5) -> bytes:
    """A message built by hand: GAZE's real body unless told otherwise."""
    payload = codec.encode_message(GAZE, 0, 0)[codec.HEADER_SIZE:] if body is None else body
    n = len(payload) if body_len is None else body_len
    return struct.pack("<4sBBHIq", magic, version, mtype, n, seq, capture_ns) + payload


def test_the_header_is_magic_version_type_length_seq_capture_little_endian():
    assert codec.HEADER.format == "<4sBBHIq" and codec.HEADER_SIZE == 20
    data = codec.encode_message(GAZE, 0x01020304, 0x0A0B0C0D0E0F)
    assert data[:20] == b"GZLK" + bytes([PROTOCOL_VERSION, 2]) + struct.pack("<H", len(data) - 20) + \
        bytes([4, 3, 2, 1]) + bytes([0x0F, 0x0E, 0x0D, 0x0C, 0x0B, 0x0A, 0, 0])
    assert message(seq=0x01020304, capture_ns=0x0A0B0C0D0E0F) == data


def test_a_hand_built_good_message_decodes():
    packet = codec.decode_message(message())
    assert packet == codec.Packet(seq=3, capture_ns=5, body=GAZE) and packet.type is MessageType.GAZE


def test_capture_zero_is_a_time_and_below_zero_is_refused():
    assert codec.decode_message(message(capture_ns=0)).capture_ns == 0
    assert refused(message(capture_ns=-1)) == "invalid_field: capture_ns -1 is negative"


def test_a_message_of_512_bytes_is_read_and_513_refused_before_parsing():
    assert codec.MAX_MESSAGE_SIZE == 512
    assert refused(b"\x00" * 512) == "bad_magic: magic b'\\x00\\x00\\x00\\x00'"
    assert refused(b"\x00" * 513) == "oversized: 513 bytes > 512"


def test_a_message_of_exactly_512_bytes_encodes_and_one_more_does_not():
    def hello(name_len: int) -> Hello:
        return Hello("a", "n" * name_len, 1, "south")  # built unvalidated: encode only checks the size

    base = len(codec.encode_message(hello(0), 0, 0))
    exact = hello(512 - base - 2)  # msgpack: a str of 32-255 bytes has a 2-byte head
    assert len(codec.encode_message(exact, 0, 0)) == 512
    with pytest.raises(ValueError) as err:
        codec.encode_message(hello(512 - base - 1), 0, 0)
    assert str(err.value) == "message of 513 bytes exceeds 512"


def test_header_sized_and_shorter_messages():
    assert refused(b"GZLK") == "truncated: 4 bytes, header needs 20"
    assert refused(message(body=b"")[:19]) == "truncated: 19 bytes, header needs 20"
    # a header alone (20 bytes) is read as a header: its body is what is missing
    assert refused(message(body=b"", body_len=0)).startswith("invalid_field: gaze: ")


def test_each_header_refusal_in_its_own_words():
    assert refused(message(magic=b"GZLX")) == "bad_magic: magic b'GZLX'"
    assert refused(message(version=PROTOCOL_VERSION + 1)) == \
        f"unknown_version: version {PROTOCOL_VERSION + 1}, this build speaks {PROTOCOL_VERSION}"
    assert refused(message(mtype=99)) == "unknown_type: type 99"
    good = message()
    n = len(good) - 20
    assert refused(good[:-3]) == f"truncated: body has {n - 3} of {n} bytes"
    assert refused(good + b"\x00\x00") == "length_mismatch: 2 trailing bytes"
    assert refused(message(body=good[20:] + b"\x00", body_len=n)) == "length_mismatch: 1 trailing bytes"
    bad_body = message(int(MessageType.BLINK), body=codec.encode_message(GAZE, 0, 0)[20:])
    assert refused(bad_body).startswith("invalid_field: blink: ")


def test_a_decode_error_carries_its_code_and_detail():
    err = codec.DecodeError("truncated", "3 bytes")
    assert str(err) == "truncated: 3 bytes" and err.code == "truncated" and err.detail == "3 bytes"
    assert isinstance(err, ValueError)
    assert codec.DECODE_ERROR_CODES == ("truncated", "oversized", "bad_magic", "unknown_version", "unknown_type",
                                        "length_mismatch", "invalid_field", "bad_topic")


def test_packets_and_frames_are_frozen_and_slotted():
    packet = codec.Packet(1, 2, GAZE)
    frame = codec.Frame("a", packet)
    with pytest.raises(dataclasses.FrozenInstanceError):
        packet.seq = 5  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        frame.site_id = "b"  # type: ignore[misc]
    assert not hasattr(packet, "__dict__") and not hasattr(frame, "__dict__")


def test_topics_and_their_kind_prefixes():
    assert codec.TOPIC_KIND_PREFIX == {MessageType.HELLO: b"hello.", MessageType.GAZE: b"gaze.",
                                       MessageType.BLINK: b"blink.", MessageType.HEAD: b"head."}
    assert codec.topic(MessageType.GAZE, "site-2") == b"gaze.site-2\x00"
    with pytest.raises(ValueError) as err:
        codec.topic(MessageType.GAZE, "Site 2")
    assert str(err.value) == "invalid site id 'Site 2'"


def test_a_frame_of_561_bytes_is_read_and_562_refused():
    assert codec.MAX_FRAME_SIZE == 48 + 1 + 512
    assert refused(b"x" * 561, codec.decode_frame) == "bad_topic: no topic terminator"
    assert refused(b"x" * 562, codec.decode_frame) == "oversized: frame of 562 bytes > 561"


def test_the_topic_terminator_must_come_within_48_bytes():
    body = codec.encode_message(GAZE, 0, 0)
    assert refused(b"q" * 48 + b"\x00" + body, codec.decode_frame) == f"bad_topic: topic {b'q' * 48!r}"
    assert refused(b"q" * 49 + b"\x00" + body, codec.decode_frame) == "bad_topic: no topic terminator"
    assert refused(b"q" * 47 + b"\x00" + body, codec.decode_frame) == f"bad_topic: topic {b'q' * 47!r}"


def test_an_empty_or_undecodable_topic_is_a_bad_topic():
    body = codec.encode_message(GAZE, 0, 0)
    assert refused(b"\x00" + body, codec.decode_frame) == "bad_topic: topic b''"
    assert refused(b"gaze.\xff\x00" + body, codec.decode_frame) == "bad_topic: topic b'gaze.\\xff'"


def test_a_topic_must_match_its_message():
    blink = codec.encode_message(BlinkEvent(1, 2, Eyes.BOTH, 3), 0, 0)
    assert refused(b"gaze.a\x00" + blink, codec.decode_frame) == "bad_topic: topic 'gaze' carries a BLINK message"
    hello = codec.encode_message(Hello("b", "B", 1, "south"), 0, 0)
    assert refused(b"hello.a\x00" + hello, codec.decode_frame) == "bad_topic: hello from 'b' on topic of 'a'"
    frame = codec.decode_frame(b"hello.b\x00" + hello)
    assert frame.site_id == "b" and frame.packet.body.site_id == "b"
