"""gazelink's Pupil Network API server, read by a client written from Pupil's Network API docs
(pyzmq + msgpack, as those docs' own examples do): Pupil Remote on REQ, then SUB."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
import zmq
from gazelink.protocol.messages import BlinkEvent, Eyes

from gazelink.interop.mapping import DisplayPlane
from gazelink.interop.pupil import PupilOutput
from tests.interop.helpers import SENDER_AHEAD_NS, gaze_at, make_bridge, offset_error_bound_s, pump, synced

# the participant's display: 0.6 m ahead of the eyes, centred on them, 0.52 × 0.32 m
DISPLAY = DisplayPlane(np.array([0.0, 1.2, 0.6]), np.column_stack([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]]),
                       0.52, 0.32)


class PupilClient:
    """What a Pupil Core client does: ask Pupil Remote for SUB_PORT, subscribe to topics."""

    def __init__(self, remote: str) -> None:
        self.ctx = zmq.Context.instance()
        self.req = self.ctx.socket(zmq.REQ)
        self.req.setsockopt(zmq.LINGER, 0)
        self.req.connect(remote)
        self.host = remote.rpartition(":")[0]
        self.sub: zmq.Socket | None = None

    def ask(self, bridge, sender, command: str) -> str:
        self.req.send_string(command)
        reply: list[str] = []

        def answered() -> bool:
            if self.req.poll(0):
                reply.append(self.req.recv_string())
            return bool(reply)

        pump(sender, bridge, answered)
        return reply[0]

    def subscribe(self, port: str, topics: list[str]) -> None:
        self.sub = self.ctx.socket(zmq.SUB)
        self.sub.setsockopt(zmq.LINGER, 0)
        self.sub.connect(f"{self.host}:{port}")
        for t in topics:
            self.sub.subscribe(t)

    def take(self) -> list[tuple[str, dict]]:
        out = []
        assert self.sub is not None
        while self.sub.poll(0):
            topic, payload = self.sub.recv_multipart()
            out.append((topic.decode(), msgpack.unpackb(payload, strict_map_key=False)))
        return out

    def close(self) -> None:
        self.req.close()
        if self.sub is not None:
            self.sub.close()


@pytest.fixture
def served(sender):
    out = PupilOutput(DISPLAY, "tcp://127.0.0.1:*")
    bridge = make_bridge(sender, [out])
    client = PupilClient(out.remote.endpoint)
    yield sender, bridge, out, client
    client.close()
    bridge.close()


def test_pupil_remote_answers_ports_time_and_version(served):
    sender, bridge, out, client = served
    sub_port = client.ask(bridge, sender, "SUB_PORT")
    pub_port = client.ask(bridge, sender, "PUB_PORT")
    assert sub_port.isdigit() and pub_port.isdigit() and sub_port != pub_port
    assert out.pub.endpoint.endswith(":" + sub_port)
    assert client.ask(bridge, sender, "v").startswith("3.")
    assert client.ask(bridge, sender, "T 1000.0") == "Timesync successful."
    t = float(client.ask(bridge, sender, "t"))
    assert 1000.0 <= t < 1000.0 + 60  # Pupil time continues from what T set
    assert client.ask(bridge, sender, "T nonsense") == "Invalid time sync format"
    assert client.ask(bridge, sender, "bogus") == "Unknown command."
    client.req.send_multipart([b"notify.recording.should_start",
                               msgpack.packb({"subject": "recording.should_start", "session_name": "x"})])
    reply: list[bytes] = []
    pump(sender, bridge, lambda: bool(client.req.poll(0) and reply.append(client.req.recv()) is None))
    assert reply == [b"Notification received"] and out.notifications == 1


def test_a_pupil_client_reads_gaze_3d_with_norm_pos_on_the_display(served):
    sender, bridge, out, client = served
    client.subscribe(client.ask(bridge, sender, "SUB_PORT"), ["gaze.", "blinks"])
    t_before = float(client.ask(bridge, sender, "t"))
    synced(sender, bridge)
    # 10° to the right and 5° up, 2 m away: the display 0.6 m ahead is crossed at
    # 0.6·tan(10°) to the right and 0.6·tan(5°)/cos(10°) up of its centre
    gaze = gaze_at(10, 5, 2.0, confidence=0.85)
    got: list = []
    captures: list[int] = []
    def arrived() -> bool:
        got.extend(client.take())
        return bool(got)

    pump(sender, bridge, arrived, send=lambda: captures.append(sender.send(gaze)))
    topic, datum = got[0]
    assert topic == "gaze.3d.01." and datum["topic"] == topic
    nx, ny = datum["norm_pos"]
    assert nx == pytest.approx(0.5 + 0.6 * math.tan(math.radians(10)) / 0.52, abs=1e-6)
    assert ny == pytest.approx(0.5 + 0.6 * math.tan(math.radians(5)) / math.cos(math.radians(10)) / 0.32, abs=1e-6)
    assert datum["confidence"] == pytest.approx(0.85)
    # gaze_point_3d: Pupil's world camera frame, mm, x right, y down, z forward
    x, y, z = datum["gaze_point_3d"]
    assert math.hypot(x, y, z) == pytest.approx(2000.0, abs=1e-3)
    assert x > 0 and y < 0 and z > 0
    assert set(datum["eye_centers_3d"]) == {0, 1} and datum["eye_centers_3d"][0][0] > 0  # eye0 = right
    # timestamp: Pupil time of one capture, on the clock `t` reads
    pupil_minus_local = out.clock.offset_s
    stamps = [(c - SENDER_AHEAD_NS) / 1e9 + pupil_minus_local for c in captures]
    assert min(abs(datum["timestamp"] - s) for s in stamps) <= offset_error_bound_s(bridge.offset)
    assert datum["timestamp"] >= t_before


def test_blinks_come_as_onset_then_offset(served):
    sender, bridge, out, client = served
    client.subscribe(client.ask(bridge, sender, "SUB_PORT"), ["blinks"])
    synced(sender, bridge)
    got: list = []
    start = sender.now()
    sent = []

    def send() -> None:
        if not sent or len(got) == 0:
            sender.send(BlinkEvent(start, 120_000_000, Eyes.BOTH, 1 + len(sent)))
            sent.append(1)

    def offsets() -> bool:
        got.extend(client.take())
        return any(d["type"] == "offset" for _, d in got)

    pump(sender, bridge, offsets, send=send)
    onset = next(d for _, d in got if d["type"] == "onset")
    offset = next(d for _, d in got if d["type"] == "offset")
    assert offset["timestamp"] - onset["timestamp"] == pytest.approx(0.120, abs=1e-6)
    assert onset["topic"] == "blinks" and onset["confidence"] == 1.0
