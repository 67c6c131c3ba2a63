"""Shared test pieces: a bridge on a Sender's sockets, gaze states aimed at known angles."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from gazelink.protocol import codec
from gazelink.protocol.clock import ClockOffsetEstimator
from gazelink.protocol.messages import Body, GazeState, HeadPose, TrackingState
from gazelink.protocol.transport import ClockClient, ClockServer, Publisher, Subscriber
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer

from gazelink.interop.bridge import Bridge
from gazelink.interop.mapping import seated_head

#: The sender's clock runs this far ahead of ours: the bridge must undo it from clock probes.
SENDER_AHEAD_NS = 7_000_000_000
SITE = "a"


@dataclass
class Sender:
    """A gazelink sender's two sockets, with a clock of its own."""

    pub: Publisher
    clock_server: ClockServer
    seq: int = 0

    @staticmethod
    def now() -> int:
        return time.monotonic_ns() + SENDER_AHEAD_NS

    def send(self, body: Body, capture_ns: int | None = None) -> int:
        capture = self.now() if capture_ns is None else capture_ns
        self.seq += 1
        self.pub.send(codec.encode_frame(SITE, body, self.seq, capture))
        return capture

    def raw(self, data: bytes) -> None:
        self.pub.send(data)


HEAD = seated_head((0.0, 1.2, 0.0), 0.0)  # eye midpoint 1.2 m up, facing +z


def gaze_at(yaw_right_deg: float, pitch_up_deg: float, distance_m: float, *, head: HeadPose = HEAD,
            confidence: float = 0.9, tracking: TrackingState = TrackingState.FIXATION) -> GazeState:
    """A fixation `distance_m` from the eye midpoint, `yaw_right_deg` to the person's right and
    `pitch_up_deg` up, for a head facing +z (the person's right is −x)."""
    y, p = math.radians(yaw_right_deg), math.radians(pitch_up_deg)
    d = np.array([-math.sin(y) * math.cos(p), math.sin(p), math.cos(y) * math.cos(p)])
    point = np.asarray(head.position) + distance_m * d
    return GazeState(tuple(float(v) for v in point), 0.8, 0.7, confidence, tracking, "", 3)


def make_bridge(sender: Sender, outputs: Sequence, *, stale_after_ns: int = 500_000_000) -> Bridge:
    sub = Subscriber([sender.pub.endpoint])
    sub.follow(SITE)
    client = ClockClient(sender.clock_server.endpoint, "test")
    return Bridge(sub, SITE, outputs, HEAD, clock_client=client, stale_after_ns=stale_after_ns)


def pump(sender: Sender, bridge: Bridge, until: Callable[[], bool], *, send: Callable[[], object] | None = None,
         steps: int = 5000) -> None:
    """Serve the sender's clock, optionally (re)send, step the bridge, until `until()` holds.
    Bounded by steps, not time: each step waits on the sockets for at most a few ms."""
    for _ in range(steps):
        sender.clock_server.serve(timeout_ms=0)
        if send is not None:
            send()
        bridge.step(timeout_ms=2)
        if until():
            return
    raise AssertionError("condition never held")


def offset_error_bound_s(estimator: ClockOffsetEstimator) -> float:
    """How far its offset may be from the truth: a median of clock samples, each off by at most
    half its round trip (the bound, not a guess of how fast this machine answers), plus float
    rounding."""
    return max(s.delay_ns for s in estimator._samples) / 2e9 + 1e-6


def synced(sender: Sender, bridge: Bridge) -> None:
    """Until the bridge has clock samples (it must undo the sender's clock offset)."""
    pump(sender, bridge, lambda: len(bridge.offset._samples) >= 4)


class OscPeer:
    """A python-osc server that keeps every message it parsed (bundles are unpacked)."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, tuple]] = []
        d = Dispatcher()
        d.set_default_handler(lambda address, *args: self.messages.append((address, args)))
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
        self.server.timeout = 0.002
        self.port = self.server.server_address[1]

    def drain(self) -> None:
        self.server.handle_request()  # waits at most `timeout` for one datagram

    def of(self, address: str) -> list[tuple]:
        return [args for a, args in self.messages if a == address]

    def close(self) -> None:
        self.server.server_close()
