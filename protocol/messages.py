"""The message bodies of gazelink protocol v1.

Each body is a msgspec Struct encoded as a msgpack array (field order is the wire order, see
docs/protocol.md). The type annotations carry every range and size limit, so msgspec validates
each field while decoding; the few rules a type cannot state (a unit quaternion) live in
`check()`. Times are nanoseconds of the sender's monotonic clock; positions are metres in the
room frame.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from typing import Annotated, ClassVar

import msgspec

PROTOCOL_VERSION = 1

#: Coordinates beyond this many metres from the room origin are rejected: no room is that big,
#: and the bound also rejects NaN and infinities.
ROOM_LIMIT_M = 100.0

Metres = Annotated[float, msgspec.Meta(ge=-ROOM_LIMIT_M, le=ROOM_LIMIT_M)]
UnitInterval = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
#: A quaternion within the norm tolerance can have a component up to 1 + tolerance; the norm rule
#: in `HeadPose.check` is the one that decides (the bound only rejects NaN, ±∞ and the absurd).
QuatComponent = Annotated[float, msgspec.Meta(ge=-1.0 - 1e-3, le=1.0 + 1e-3)]
U32 = Annotated[int, msgspec.Meta(ge=0, le=2**32 - 1)]
TimeNs = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]
#: Patterns are anchored with `\Z`, not `$`: `$` also matches before a final newline, so
#: "a\n" would pass as a site id (msgspec and `re.match` both search, they do not fullmatch).
SITE_ID_PATTERN = r"^[a-z0-9][a-z0-9_-]{0,31}\Z"
SiteId = Annotated[str, msgspec.Meta(pattern=SITE_ID_PATTERN)]
#: A target is a site id, or "" for "no participant" (a point in the room).
TargetId = Annotated[str, msgspec.Meta(pattern=r"^\Z|" + SITE_ID_PATTERN)]
#: At most 64 UTF-8 *bytes* (`Hello.check`); the type's limit on characters is a cheap first cut.
MAX_NAME_BYTES = 64
DisplayName = Annotated[str, msgspec.Meta(max_length=MAX_NAME_BYTES)]
SEAT_PATTERN = r"^[A-Za-z0-9_-]{1,32}\Z"
SeatName = Annotated[str, msgspec.Meta(pattern=SEAT_PATTERN)]
#: The longest blink we accept as a blink; longer closures are "eyes closed", sent as state.
MAX_BLINK_NS = 5_000_000_000
BlinkNs = Annotated[int, msgspec.Meta(ge=0, le=MAX_BLINK_NS)]
QUAT_NORM_TOLERANCE = 1e-3


def point3(values: Iterable[float]) -> tuple[float, float, float]:
    """A 3-vector (a list, an array) as the plain float triple a position field holds."""
    x, y, z = (float(v) for v in values)
    return x, y, z


def display_name(text: str) -> str:
    """`text` cut to at most MAX_NAME_BYTES UTF-8 bytes, at a character boundary (for a Hello)."""
    return text.encode("utf-8")[:MAX_NAME_BYTES].decode("utf-8", "ignore")


class MessageType(enum.IntEnum):
    HELLO = 1
    GAZE = 2
    BLINK = 3
    HEAD = 4
    CLOCK_REQUEST = 5
    CLOCK_RESPONSE = 6


class TrackingState(enum.IntEnum):
    LOST = 0  # no face/eyes: fixation and lids are the last good values, confidence 0
    TRACKING = 1
    FIXATION = 2  # tracking, and the gaze is in a fixation (not a saccade)
    SACCADE = 3


class Eyes(enum.IntEnum):
    LEFT = 1
    RIGHT = 2
    BOTH = 3


_STRUCT = dict(array_like=True, frozen=True, forbid_unknown_fields=True)


class Hello(msgspec.Struct, **_STRUCT):
    """Presence: who is at a site and where they sit. Sent on join and then every second."""

    TYPE: ClassVar[MessageType] = MessageType.HELLO
    site_id: SiteId
    display_name: DisplayName
    protocol_version: Annotated[int, msgspec.Meta(ge=1, le=255)]
    seat: SeatName

    def check(self) -> None:
        size = len(self.display_name.encode("utf-8"))
        if size > MAX_NAME_BYTES:
            raise ValueError(f"display_name is {size} UTF-8 bytes, more than {MAX_NAME_BYTES}")


class GazeState(msgspec.Struct, **_STRUCT):
    """The full current eye state: a lost message costs nothing, the next one replaces it."""

    TYPE: ClassVar[MessageType] = MessageType.GAZE
    fixation: tuple[Metres, Metres, Metres]
    openness_left: UnitInterval
    openness_right: UnitInterval
    confidence: UnitInterval
    tracking: TrackingState
    target: TargetId
    #: Blinks since the sender started; a jump tells a receiver it missed a blink event.
    blink_count: U32

    def check(self) -> None:
        pass


class BlinkEvent(msgspec.Struct, **_STRUCT):
    """A blink, sent at its onset. `blink_count` is the counter value this blink makes."""

    TYPE: ClassVar[MessageType] = MessageType.BLINK
    start_ns: TimeNs
    duration_ns: BlinkNs
    eyes: Eyes
    blink_count: U32

    def check(self) -> None:
        pass


class HeadPose(msgspec.Struct, **_STRUCT):
    """Head position and orientation (unit quaternion w, x, y, z) in the room frame."""

    TYPE: ClassVar[MessageType] = MessageType.HEAD
    position: tuple[Metres, Metres, Metres]
    orientation: tuple[QuatComponent, QuatComponent, QuatComponent, QuatComponent]

    def check(self) -> None:
        norm = math.sqrt(sum(c * c for c in self.orientation))
        if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
            raise ValueError(f"orientation is not a unit quaternion (norm {norm:.6f})")


class ClockRequest(msgspec.Struct, **_STRUCT):
    """NTP-style probe; the header's capture time is the client's send time t1."""

    TYPE: ClassVar[MessageType] = MessageType.CLOCK_REQUEST
    client_id: SiteId
    request_id: U32

    def check(self) -> None:
        pass


class ClockResponse(msgspec.Struct, **_STRUCT):
    """Answer to a ClockRequest: t1 echoed, t2 server receive, t3 server send (server clock)."""

    TYPE: ClassVar[MessageType] = MessageType.CLOCK_RESPONSE
    request_id: U32
    t1_ns: TimeNs
    t2_ns: TimeNs
    t3_ns: TimeNs

    def check(self) -> None:
        if self.t3_ns < self.t2_ns:
            raise ValueError("t3 (server send) is before t2 (server receive)")


Body = Hello | GazeState | BlinkEvent | HeadPose | ClockRequest | ClockResponse

BODY_TYPES: dict[MessageType, type[Body]] = {
    cls.TYPE: cls for cls in (Hello, GazeState, BlinkEvent, HeadPose, ClockRequest, ClockResponse)
}

#: Topic names of the kinds that travel over PUB/SUB (clock messages go over request/response).
TOPIC_KIND: dict[MessageType, str] = {
    MessageType.HELLO: "hello",
    MessageType.GAZE: "gaze",
    MessageType.BLINK: "blink",
    MessageType.HEAD: "head",
}
