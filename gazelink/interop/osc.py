"""What the two OSC outputs (VMC and VRChat) share: the newest gaze state and head pose, the
lids, the pace, the UDP client and the send counters. Each output says only what one send holds."""

from __future__ import annotations

import logging
from collections.abc import Callable

from pythonosc.udp_client import SimpleUDPClient

from gazelink.interop.mapping import LidClosure
from gazelink.interop.output import Pacer
from gazelink.protocol.messages import BlinkEvent, GazeState, HeadPose

log = logging.getLogger(__name__)


class PacedOscOutput:
    """Keeps what arrives and sends at the pace; `tick` is the output's own."""

    name = "osc"

    def __init__(self, host: str, port: int, rate_hz: float, ipd_m: float, label: str) -> None:
        if not 1 <= rate_hz <= 240:
            raise ValueError(f"{label} rate {rate_hz} Hz: expected 1..240")
        self._client = SimpleUDPClient(host, port)
        self._pacer = Pacer(rate_hz)
        self._ipd = ipd_m
        self._lids = LidClosure()
        self._gaze: GazeState | None = None
        self._head: HeadPose | None = None
        self.sent = 0
        self.errors = 0

    def gaze(self, gaze: GazeState, head: HeadPose, capture_local_ns: int) -> None:
        self._gaze, self._head = gaze, head
        self._pacer.fresh()

    def blink(self, event: BlinkEvent, start_local_ns: int) -> None:
        self._lids.blink(event, start_local_ns)
        self._pacer.fresh()

    def _send(self, now_ns: int, send: Callable[[], int]) -> None:
        """Run `send` (it returns how many sends it made) and count them; an OSError (e.g. no
        route to the consumer's host for now) is counted and said rarely, and the output goes on."""
        try:
            self.sent += send()
        except OSError as exc:
            self.errors += 1
            if self.errors == 1 or self.errors % 1000 == 0:
                log.warning("%s: cannot send (%s; %d so far)", self.name, exc, self.errors)
        self._pacer.sent(now_ns)

    def close(self) -> None:
        self._client.close()
