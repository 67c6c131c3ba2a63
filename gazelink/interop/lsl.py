"""The Lab Streaming Layer outlet: gazelink's gaze as an LSL `Gaze` stream, blinks as markers.

Channels follow the XDF Gaze meta-data conventions (label, eye, type, unit, coordinate system):
the fixation point in the room frame (IntersectionX/Y/Z, metres), lid openness per eye,
confidence, tracking state, target (ObjectId: an index into the `targets` list the stream's
description carries, −1 for none) and the head position (HeadX/Y/Z: the eye midpoint, room
frame, metres; the newest HeadPose, or the seat's until one came). Timestamps are LSL's clock
(liblsl's local_clock) at the capture time: the capture time is mapped to this machine's
monotonic clock with the gazelink clock offset, then to LSL's clock with their measured
difference.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import pylsl

from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, HeadPose


@dataclass(frozen=True, slots=True)
class Channel:
    label: str
    eye: str
    type: str
    unit: str


CHANNELS = (
    Channel("FixationX", "both", "IntersectionX", "m"),
    Channel("FixationY", "both", "IntersectionY", "m"),
    Channel("FixationZ", "both", "IntersectionZ", "m"),
    Channel("OpennessLeft", "left", "Openness", "normalized"),
    Channel("OpennessRight", "right", "Openness", "normalized"),
    Channel("Confidence", "both", "Confidence", "normalized"),
    Channel("TrackingState", "both", "TrackingState", "enum"),
    Channel("Target", "both", "ObjectId", "index"),
    Channel("HeadX", "both", "HeadX", "m"),
    Channel("HeadY", "both", "HeadY", "m"),
    Channel("HeadZ", "both", "HeadZ", "m"),
)


def lsl_minus_monotonic_s(tries: int = 5) -> float:
    """LSL's clock minus time.monotonic, in seconds (both steady; liblsl's is its own epoch):
    from the tightest of `tries` readings of one between two of the other, as a reading that
    the scheduler interrupted is off by however long the interruption lasted."""
    best: tuple[int, float] | None = None
    for _ in range(tries):
        before = time.monotonic_ns()
        lsl = pylsl.local_clock()
        after = time.monotonic_ns()
        if best is None or after - before < best[0]:
            best = (after - before, lsl - (before + after) / 2e9)
    assert best is not None
    return best[1]


def monotonic_to_lsl(t_ns: int, offset_s: float) -> float:
    return t_ns / 1e9 + offset_s


class LslOutput:
    """Two outlets: `<name>` (type Gaze, 11 float32 channels) and `<name>-blinks` (Markers)."""

    name = "lsl"

    def __init__(self, stream_name: str, site_id: str, targets: Sequence[str],
                 nominal_rate_hz: float = pylsl.IRREGULAR_RATE) -> None:
        self.targets = list(targets)
        info = pylsl.StreamInfo(stream_name, "Gaze", len(CHANNELS), nominal_rate_hz, pylsl.cf_float32,
                                f"gazelink-{site_id}-gaze")
        desc = info.desc()
        acq = desc.append_child("acquisition")  # the XDF Gaze meta-data's place for the source
        acq.append_child_value("manufacturer", "gazelink")
        acq.append_child_value("model", "gazelink sender (fixation point in the room)")
        desc.append_child_value("site", site_id)
        chans = desc.append_child("channels")
        for c in CHANNELS:
            ch = chans.append_child("channel")
            ch.append_child_value("label", c.label)
            ch.append_child_value("eye", c.eye)
            ch.append_child_value("type", c.type)
            ch.append_child_value("unit", c.unit)
            ch.append_child_value("coordinate_system", "gazelink-room" if c.unit == "m" else "")
        tl = desc.append_child("targets")
        for i, t in enumerate(self.targets):
            tl.append_child("target").append_child_value("index", str(i)).append_child_value("site", t)
        states = desc.append_child("tracking_states")
        for v, n in ((0, "lost"), (1, "tracking"), (2, "fixation"), (3, "saccade")):
            states.append_child("state").append_child_value("value", str(v)).append_child_value("name", n)
        self.gaze_outlet = pylsl.StreamOutlet(info)
        markers = pylsl.StreamInfo(f"{stream_name}-blinks", "Markers", 1, pylsl.IRREGULAR_RATE,
                                   pylsl.cf_string, f"gazelink-{site_id}-blinks")
        markers.desc().append_child_value("site", site_id)
        self.marker_outlet = pylsl.StreamOutlet(markers)
        self._offset_s = lsl_minus_monotonic_s()
        self.pushed = 0
        self.markers = 0

    def sample(self, gaze: GazeState, head: HeadPose) -> list[float]:
        target = self.targets.index(gaze.target) if gaze.target in self.targets else -1
        return [*gaze.fixation, gaze.openness_left, gaze.openness_right, gaze.confidence,
                float(int(gaze.tracking)), float(target), *head.position]

    def gaze(self, gaze: GazeState, head: HeadPose, capture_local_ns: int) -> None:
        self.gaze_outlet.push_sample(self.sample(gaze, head), monotonic_to_lsl(capture_local_ns, self._offset_s))
        self.pushed += 1

    def blink(self, event: BlinkEvent, start_local_ns: int) -> None:
        text = f"blink eyes={Eyes(event.eyes).name.lower()} duration_ms={event.duration_ns / 1e6:.1f} " \
               f"count={event.blink_count}"
        self.marker_outlet.push_sample([text], monotonic_to_lsl(start_local_ns, self._offset_s))
        self.markers += 1

    def tick(self, now_ns: int, live: bool) -> None:
        pass  # LSL carries samples as they come; a silent stream is simply silent (and LOST before)

    def close(self) -> None:
        del self.gaze_outlet, self.marker_outlet
