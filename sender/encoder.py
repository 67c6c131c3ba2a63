"""Turns message bodies into wire frames with a sequence number per message type."""

from __future__ import annotations

from collections import Counter

from gazelink.protocol import codec
from gazelink.protocol.messages import Body, MessageType


class Encoder:
    def __init__(self, site_id: str) -> None:
        codec.topic(MessageType.GAZE, site_id)  # validates the id once, up front
        self.site_id = site_id
        self._seq: Counter[MessageType] = Counter()

    def encode(self, body: Body, capture_ns: int) -> bytes:
        seq = self._seq[body.TYPE]
        self._seq[body.TYPE] = (seq + 1) % 2**32
        return codec.encode_frame(self.site_id, body, seq, capture_ns)

    def sequence(self, body_type: type[Body]) -> int:
        """The next sequence number of this message type (how many were sent, mod 2**32)."""
        return self._seq[body_type.TYPE]

    @property
    def sent(self) -> dict[str, int]:
        return {t.name.lower(): n for t, n in sorted(self._seq.items())}
