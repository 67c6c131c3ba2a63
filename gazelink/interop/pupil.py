"""A Pupil Network API server (docs.pupil-labs.com, "Network API"), so that clients written for
Pupil Capture read gazelink's gaze unchanged.

- Pupil Remote: a REP socket (default port 50020) answering `SUB_PORT` and `PUB_PORT` (the
  ports of our PUB and SUB sockets), `t` (Pupil time now), `T <s>` (set Pupil time), `v`
  (version), and notifications (`notify.…` + payload) with "Notification received".
- PUB: multipart [topic, msgpack payload] like Capture's:
  - `gaze.3d.01.` (binocular): `norm_pos` — where the line of sight crosses the sender's own
    display, normalised with the origin at the bottom left (the display stands in for Pupil's
    world camera image, as a surface would); `gaze_point_3d` — the fixation in a world camera
    at the eye midpoint facing along the head (mm, x right, y down, z forward, as Pupil's);
    `eye_centers_3d` / `gaze_normals_3d` per eye (0 right, 1 left); `confidence`; `timestamp`
    (Pupil time of the capture).
  - `blinks`: `type` "onset" when the event arrives (stamped with its start), "offset" at its
    end, `confidence` 1.
Pupil time is this machine's monotonic clock in seconds plus an offset that `T` sets.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np

from gazelink.interop.mapping import DEFAULT_IPD_M, DisplayPlane, eye_centres_room, fixation_in_head, quat_to_matrix
from gazelink.protocol.messages import BlinkEvent, GazeState, HeadPose
from gazelink.protocol.transport import MultipartPublisher, MultipartSubscriber, ReplyServer

log = logging.getLogger(__name__)
DEFAULT_REMOTE = "tcp://127.0.0.1:50020"
#: What `v` answers: the API level we follow, and who we are.
VERSION = "3.5.0 (gazelink Pupil Network API)"


def _port(endpoint: str) -> str:
    return endpoint.rpartition(":")[2]


def _world_mm(v_head: np.ndarray) -> list[float]:
    """Head frame (x left, y up, z forward, m) to Pupil's world camera frame (x right, y down, mm)."""
    return [float(-v_head[0] * 1000), float(-v_head[1] * 1000), float(v_head[2] * 1000)]


class PupilClock:
    """Pupil time: monotonic seconds plus a settable offset."""

    def __init__(self, clock: Callable[[], int] = time.monotonic_ns) -> None:
        self._clock = clock
        self.offset_s = 0.0

    def now(self) -> float:
        return self._clock() / 1e9 + self.offset_s

    def of(self, local_ns: int) -> float:
        return local_ns / 1e9 + self.offset_s

    def set(self, pupil_now_s: float) -> None:
        self.offset_s = pupil_now_s - self._clock() / 1e9


class PupilOutput:
    name = "pupil"

    def __init__(self, display: DisplayPlane, remote: str = DEFAULT_REMOTE, *, host: str = "127.0.0.1",
                 ipd_m: float = DEFAULT_IPD_M, clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.display = display
        self.clock = PupilClock(clock)
        self._ipd = ipd_m
        self.remote = ReplyServer(remote)
        self.pub = MultipartPublisher(f"tcp://{host}:*")
        self.inbound = MultipartSubscriber(f"tcp://{host}:*", [b""], bind=True)
        self._offsets: list[tuple[int, BlinkEvent]] = []  # (end local ns, event) offsets to send
        self.published = 0
        self.notifications = 0

    # -- Pupil Remote

    def answer(self, parts: list[bytes]) -> list[bytes]:
        text = parts[0].decode("utf-8", "replace")
        if text.startswith("notify.") and len(parts) == 2:
            self.notifications += 1
            return [b"Notification received"]
        if len(parts) != 1:
            return [b"Unknown command."]
        if text == "SUB_PORT":
            return [_port(self.pub.endpoint).encode()]
        if text == "PUB_PORT":
            return [_port(self.inbound.endpoint).encode()]
        if text == "t":
            return [repr(self.clock.now()).encode()]
        if text == "v":
            return [VERSION.encode()]
        if text.startswith("T "):
            try:
                self.clock.set(float(text[2:]))
            except ValueError:
                return [b"Invalid time sync format"]
            return [b"Timesync successful."]
        return [b"Unknown command."]

    # -- data

    def _send(self, topic: str, payload: dict[str, Any]) -> None:
        self.pub.send([topic.encode(), msgpack.packb({"topic": topic, **payload}, use_bin_type=True)])
        self.published += 1

    def datum(self, gaze: GazeState, head: HeadPose, capture_local_ns: int) -> dict[str, Any]:
        """The `gaze.3d.01.` payload (without its topic)."""
        rot = quat_to_matrix(head.orientation)
        mid = np.asarray(head.position, np.float64)
        left, right = eye_centres_room(head, self._ipd)
        point = np.asarray(gaze.fixation, np.float64)
        norm = self.display.norm_pos(mid, point) or (0.5, 0.5)
        centres: dict[int, list[float]] = {}
        normals: dict[int, list[float]] = {}
        for pupil_id, centre in ((0, right), (1, left)):  # Pupil's eye0 is the right eye
            centres[pupil_id] = _world_mm(rot.T @ (centre - mid))
            d = rot.T @ (point - centre)
            normals[pupil_id] = [v / 1000 for v in _world_mm(d / max(np.linalg.norm(d), 1e-9))]
        return {"norm_pos": [norm[0], norm[1]], "confidence": float(gaze.confidence),
                "timestamp": self.clock.of(capture_local_ns),
                "gaze_point_3d": _world_mm(fixation_in_head(gaze, head)),
                "eye_centers_3d": centres, "gaze_normals_3d": normals, "base_data": []}

    def gaze(self, gaze: GazeState, head: HeadPose, capture_local_ns: int) -> None:
        self._send("gaze.3d.01.", self.datum(gaze, head, capture_local_ns))

    def blink(self, event: BlinkEvent, start_local_ns: int) -> None:
        self._send("blinks", {"type": "onset", "confidence": 1.0, "base_data": [],
                              "timestamp": self.clock.of(start_local_ns), "record": True})
        self._offsets.append((start_local_ns + event.duration_ns, event))

    def tick(self, now_ns: int, live: bool) -> None:
        self.remote.serve(self.answer)
        for _ in self.inbound.poll():
            self.notifications += 1  # clients may publish notifications; we have no plugins to tell
        due = [o for o in self._offsets if o[0] <= now_ns]
        self._offsets = [o for o in self._offsets if o[0] > now_ns]
        for end, _event in due:
            self._send("blinks", {"type": "offset", "confidence": 1.0, "base_data": [],
                                  "timestamp": self.clock.of(end), "record": True})

    def close(self) -> None:
        self.remote.close()
        self.pub.close()
        self.inbound.close()
