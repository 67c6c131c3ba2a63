"""Property tests of the decoder: for any bytes, a valid frame or a named DecodeError, and never
a non-finite value in what it accepts."""

from __future__ import annotations

from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from gazelink.protocol import codec
from tests.support.fuzz import PROPERTY_SETTINGS, all_finite, mutations

WIRE = Path(__file__).parents[1] / "golden" / "wire"
MESSAGES = [p.read_bytes() for p in sorted(WIRE.glob("*.bin")) if p.name != "frame_gaze_a.bin"]
FRAME = (WIRE / "frame_gaze_a.bin").read_bytes()


def _check_message(data: bytes) -> None:
    try:
        packet = codec.decode_message(data)
    except codec.DecodeError as exc:
        assert exc.code in codec.DECODE_ERROR_CODES
        return
    assert all_finite(packet.body) and 0 <= packet.capture_ns < 2**63
    packet.body.check()  # what was accepted keeps its own rules


def _check_frame(data: bytes) -> None:
    try:
        frame = codec.decode_frame(data)
    except codec.DecodeError as exc:
        assert exc.code in codec.DECODE_ERROR_CODES
        return
    assert all_finite(frame.packet.body)
    assert codec.topic(frame.packet.type, frame.site_id)  # the site id is one an encoder accepts


@PROPERTY_SETTINGS
@given(st.binary(max_size=700))
def test_any_bytes_as_a_message(data):
    _check_message(data)


@PROPERTY_SETTINGS
@given(st.sampled_from(MESSAGES).flatmap(mutations))
def test_mutated_golden_messages(data):
    _check_message(data)


@PROPERTY_SETTINGS
@given(mutations(FRAME))
def test_mutated_golden_frames(data):
    _check_frame(data)


@PROPERTY_SETTINGS
@given(st.sampled_from([b"gaze.", b"head.", b"blink.", b"hello."]), st.text(max_size=40), st.sampled_from(MESSAGES))
def test_any_topic_text(kind, site, message):
    _check_frame(kind + site.encode("utf-8", "surrogatepass") + b"\x00" + message)
