"""The VMC protocol (protocol.vmc.info; OSC over UDP, a Marionette such as VSeeFace listens on
39539): gazelink is a Performer that moves only the eyes and lids.

Each send is one OSC bundle:
- `/VMC/Ext/Blend/Val` s f for the VRM 0.x preset blendshapes `Blink_L`, `Blink_R` (1 − lid
  openness; 1 during a blink event) and `LookUp`, `LookDown`, `LookLeft`, `LookRight` (the two
  eyes' mean angle over `look_full_deg`, 45° by default — gazelink's own eye rotation limit —
  clamped to 0..1; left/right are the person's), then `/VMC/Ext/Blend/Apply`;
- `/VMC/Ext/Bone/Pos` s f f f f f f f for `LeftEye` and `RightEye`: local position (the eye's
  offset from the eye midpoint, Unity axes: +x right, +y up, +z forward, metres) and local
  rotation quaternion (x, y, z, w) aiming that eye at the fixation point (vergence included);
- `/VMC/Ext/OK` i i i i: loaded 1, calibration state 3 (calibrated), calibration mode 0
  (normal), tracking status 1 while gazelink tracks (0 when LOST or the stream is silent);
- `/VMC/Ext/T` f: seconds since this Performer started.

Paced to `rate_hz` (default 60, a Performer's usual pace; output.Pacer: a new state on arrival
when the pace allows, an unchanged one repeated every 100 ms). While the stream is silent only
the status and time go out (tracking 0): a Marionette keeps its own idle motion.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from gazelink.interop.mapping import DEFAULT_IPD_M, eye_angles, unity_quaternion
from gazelink.interop.osc import PacedOscOutput
from gazelink.protocol.messages import TrackingState

DEFAULT_PORT = 39539
DEFAULT_RATE_HZ = 60.0
LOOK_FULL_DEG = 45.0

Args = list[str | float | int]


def _message(address: str, args: Args) -> OscMessageBuilder:
    m = OscMessageBuilder(address)
    for a in args:
        m.add_arg(a, "s" if isinstance(a, str) else "i" if isinstance(a, int) else "f")
    return m


def _unit(v: float) -> float:
    return min(1.0, max(0.0, v))


class VmcOutput(PacedOscOutput):
    name = "vmc"

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, rate_hz: float = DEFAULT_RATE_HZ,
                 ipd_m: float = DEFAULT_IPD_M, look_full_deg: float = LOOK_FULL_DEG,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        super().__init__(host, port, rate_hz, ipd_m, "VMC")
        self._full = look_full_deg
        self._start_ns = clock()

    def messages(self, now_ns: int, live: bool) -> list[tuple[str, Args]]:
        out: list[tuple[str, Args]] = []
        tracking = live and self._gaze is not None and self._gaze.tracking != TrackingState.LOST
        if live and self._gaze is not None and self._head is not None:
            left, right = eye_angles(self._gaze, self._head, self._ipd)
            closed_l, closed_r = self._lids.closed(self._gaze, now_ns)
            yaw = (left.yaw_deg + right.yaw_deg) / 2 / self._full
            pitch = (left.pitch_deg + right.pitch_deg) / 2 / self._full
            shapes = {"Blink_L": closed_l, "Blink_R": closed_r, "LookUp": -pitch, "LookDown": pitch,
                      "LookLeft": -yaw, "LookRight": yaw}
            out += [("/VMC/Ext/Blend/Val", [k, _unit(v)]) for k, v in shapes.items()]
            out.append(("/VMC/Ext/Blend/Apply", []))
            half = self._ipd / 2
            for bone, x, angles in (("LeftEye", -half, left), ("RightEye", half, right)):
                out.append(("/VMC/Ext/Bone/Pos", [bone, x, 0.0, 0.0, *unity_quaternion(angles)]))
        out.append(("/VMC/Ext/OK", [1, 3, 0, int(tracking)]))
        out.append(("/VMC/Ext/T", [(now_ns - self._start_ns) / 1e9]))
        return out

    def tick(self, now_ns: int, live: bool) -> None:
        if not self._pacer.due(now_ns):
            return

        def send() -> int:
            bundle = OscBundleBuilder(IMMEDIATELY)
            for address, args in self.messages(now_ns, live):
                bundle.add_content(_message(address, args).build())
            self._client.send(bundle.build())
            return 1

        self._send(now_ns, send)
