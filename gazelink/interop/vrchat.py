"""VRChat's OSC eye tracking (docs.vrchat.com, "OSC Eye Tracking"), over UDP to port 9000.

- `/tracking/eye/LeftRightPitchYaw` f f f f: left pitch, left yaw, right pitch, right yaw in
  degrees in the head (pitch + down, yaw + right), each eye aimed at the fixation point, so
  VRChat gets vergence and the distance implicitly;
- `/tracking/eye/EyesClosedAmount` f: 0 open .. 1 closed — one value for both eyes (VRChat has
  no per-eye lids yet), the more closed eye's.

Rate: VRChat applies what it last received each frame, so sending faster than `rate_hz`
(default 30) only loads its OSC queue; sends are paced to it (output.Pacer: a new state on
arrival when the pace allows; an unchanged one, or a blink's closed lids, repeated every
100 ms). While the gazelink stream is silent nothing is sent:
after its 10 s timeout VRChat falls back to its own auto look and blink.
"""

from __future__ import annotations

from gazelink.interop.mapping import DEFAULT_IPD_M, eye_angles
from gazelink.interop.osc import PacedOscOutput

DEFAULT_PORT = 9000
DEFAULT_RATE_HZ = 30.0
LOOK = "/tracking/eye/LeftRightPitchYaw"
CLOSED = "/tracking/eye/EyesClosedAmount"


class VrchatOutput(PacedOscOutput):
    name = "vrchat"

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, rate_hz: float = DEFAULT_RATE_HZ,
                 ipd_m: float = DEFAULT_IPD_M) -> None:
        super().__init__(host, port, rate_hz, ipd_m, "VRChat")

    def messages(self, now_ns: int) -> list[tuple[str, list[float]]]:
        """What one send carries (empty before the first gaze state)."""
        if self._gaze is None or self._head is None:
            return []
        left, right = eye_angles(self._gaze, self._head, self._ipd)
        closed = max(self._lids.closed(self._gaze, now_ns))
        return [(LOOK, [left.pitch_deg, left.yaw_deg, right.pitch_deg, right.yaw_deg]), (CLOSED, [closed])]

    def tick(self, now_ns: int, live: bool) -> None:
        if not live or not self._pacer.due(now_ns):
            return

        def send() -> int:
            messages = self.messages(now_ns)
            for address, values in messages:
                self._client.send_message(address, values)
            return len(messages)

        self._send(now_ns, send)
