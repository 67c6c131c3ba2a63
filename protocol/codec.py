"""Binary encoding of protocol v1: a fixed little-endian header, then a msgpack body.

    message = header(20 bytes) || body(msgpack array)
    header  = magic "GZLK" | version u8 | type u8 | body_len u16 | seq u32 | capture_ns i64
    frame   = topic "<kind>.<site>" || 0x00 || message        (what travels over PUB/SUB)

Everything decoded is validated; a bad message raises `DecodeError` whose `code` names the
rule it broke, so a receiver can drop it and count it. See docs/protocol.md.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass

import msgspec

from gazelink.errors import UserError
from gazelink.protocol.messages import (
    BODY_TYPES,
    PROTOCOL_VERSION,
    SITE_ID_PATTERN,
    TOPIC_KIND,
    Body,
    Hello,
    MessageType,
)

MAGIC = b"GZLK"
HEADER = struct.Struct("<4sBBHIq")
HEADER_SIZE = HEADER.size
#: No valid v1 message comes near this; anything longer is refused before parsing.
MAX_MESSAGE_SIZE = 512
MAX_TOPIC_SIZE = 48
MAX_FRAME_SIZE = MAX_TOPIC_SIZE + 1 + MAX_MESSAGE_SIZE

_KIND_OF_TOPIC = {kind: mtype for mtype, kind in TOPIC_KIND.items()}
#: Subscription prefix for one kind from every site.
TOPIC_KIND_PREFIX = {mtype: f"{kind}.".encode("ascii") for mtype, kind in TOPIC_KIND.items()}
_SITE_RE = re.compile(SITE_ID_PATTERN)
_encoder = msgspec.msgpack.Encoder()
_decoders = {mtype: msgspec.msgpack.Decoder(cls) for mtype, cls in BODY_TYPES.items()}


class DecodeError(UserError, ValueError):
    """A message that breaks the spec. `code` is one of DECODE_ERROR_CODES."""

    def __init__(self, code: str, detail: str) -> None:
        super().__init__(f"{code}: {detail}")
        self.code = code
        self.detail = detail


DECODE_ERROR_CODES = (
    "truncated",
    "oversized",
    "bad_magic",
    "unknown_version",
    "unknown_type",
    "length_mismatch",
    "invalid_field",
    "bad_topic",
)


@dataclass(frozen=True, slots=True)
class Packet:
    """A decoded message: the header's fields and the validated body."""

    seq: int
    capture_ns: int
    body: Body

    @property
    def type(self) -> MessageType:
        return self.body.TYPE


@dataclass(frozen=True, slots=True)
class Frame:
    """A decoded PUB/SUB frame: the publishing site and its packet."""

    site_id: str
    packet: Packet


def encode_message(body: Body, seq: int, capture_ns: int) -> bytes:
    payload = _encoder.encode(body)
    data = HEADER.pack(MAGIC, PROTOCOL_VERSION, int(body.TYPE), len(payload), seq, capture_ns)
    message = data + payload
    if len(message) > MAX_MESSAGE_SIZE:
        raise ValueError(f"message of {len(message)} bytes exceeds {MAX_MESSAGE_SIZE}")
    return message


def topic(kind: MessageType, site_id: str) -> bytes:
    """The subscription prefix for one kind from one site (NUL-terminated, so exact)."""
    if not _SITE_RE.fullmatch(site_id):
        raise ValueError(f"invalid site id {site_id!r}")
    return f"{TOPIC_KIND[kind]}.{site_id}".encode("ascii") + b"\x00"


def encode_frame(site_id: str, body: Body, seq: int, capture_ns: int) -> bytes:
    return topic(body.TYPE, site_id) + encode_message(body, seq, capture_ns)


def decode_message(data: bytes | memoryview) -> Packet:
    size = len(data)
    if size > MAX_MESSAGE_SIZE:
        raise DecodeError("oversized", f"{size} bytes > {MAX_MESSAGE_SIZE}")
    if size < HEADER_SIZE:
        raise DecodeError("truncated", f"{size} bytes, header needs {HEADER_SIZE}")
    magic, version, mtype, body_len, seq, capture_ns = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise DecodeError("bad_magic", f"magic {bytes(magic)!r}")
    if version != PROTOCOL_VERSION:
        raise DecodeError("unknown_version", f"version {version}, this build speaks {PROTOCOL_VERSION}")
    try:
        message_type = MessageType(mtype)
    except ValueError:
        raise DecodeError("unknown_type", f"type {mtype}") from None
    if size - HEADER_SIZE < body_len:
        raise DecodeError("truncated", f"body has {size - HEADER_SIZE} of {body_len} bytes")
    if size - HEADER_SIZE != body_len:
        raise DecodeError("length_mismatch", f"{size - HEADER_SIZE - body_len} trailing bytes")
    if capture_ns < 0:
        raise DecodeError("invalid_field", f"capture_ns {capture_ns} is negative")
    try:
        body = _decoders[message_type].decode(memoryview(data)[HEADER_SIZE:])
        body.check()
    except (msgspec.DecodeError, ValueError) as exc:  # ValidationError is a DecodeError
        raise DecodeError("invalid_field", f"{message_type.name.lower()}: {exc}") from None
    return Packet(seq=seq, capture_ns=capture_ns, body=body)


def decode_frame(frame: bytes | memoryview) -> Frame:
    if len(frame) > MAX_FRAME_SIZE:
        raise DecodeError("oversized", f"frame of {len(frame)} bytes > {MAX_FRAME_SIZE}")
    data = bytes(frame[: MAX_TOPIC_SIZE + 1])
    end = data.find(b"\x00")
    if end < 0:
        raise DecodeError("bad_topic", "no topic terminator")
    kind, _, site_id = data[:end].decode("ascii", "replace").partition(".")
    if kind not in _KIND_OF_TOPIC or not _SITE_RE.fullmatch(site_id):
        raise DecodeError("bad_topic", f"topic {data[:end]!r}")
    packet = decode_message(memoryview(frame)[end + 1 :])
    if packet.type != _KIND_OF_TOPIC[kind]:
        raise DecodeError("bad_topic", f"topic {kind!r} carries a {packet.type.name} message")
    if isinstance(packet.body, Hello) and packet.body.site_id != site_id:
        raise DecodeError("bad_topic", f"hello from {packet.body.site_id!r} on topic of {site_id!r}")
    return Frame(site_id=site_id, packet=packet)
