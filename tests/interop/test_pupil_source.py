"""gazelink reads a Pupil-style server (tests/interop/pupil_peer.py) fed with realistic Pupil
payloads, over real sockets."""

from __future__ import annotations

import numpy as np
import pytest
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.sender.estimator import HidEstimator
from gazelink.sender.sources import HidSource

from gazelink.commands import send
from gazelink.interop.pupil_source import PupilCapture, PupilConfig
from tests.interop.helpers import offset_error_bound_s
from tests.interop.pupil_peer import PUPIL_AHEAD_S, PupilPeer, gaze_3d, on_surface

SIZE = (0.52, 0.32)
EYE = np.array([0.0, 0.05, 0.6])


def _read_until(capture, cond, reads: int = 2000):
    for _ in range(reads):
        s = capture.read()
        if s is not None and cond(s):
            return s
    raise AssertionError("no such sample")


def test_gaze_on_the_display_surface_arrives_in_the_display_frame_on_our_clock():
    norm = (0.8, 0.25)  # right of centre, low
    sent: list[float] = []

    def script(t):
        sent.append(t)
        return [("gaze.3d.01.", gaze_3d(t, (0.4, 0.4), 0.95)),
                ("surfaces.display", on_surface("display", t, norm, 0.95))]

    peer = PupilPeer(script)
    capture = PupilCapture(peer.remote, SIZE, EYE)
    try:
        s = _read_until(capture, lambda s: s.gaze is not None and s.left_eye is not None)
        assert s.gaze == pytest.approx(((0.8 - 0.5) * 0.52, (0.25 - 0.5) * 0.32))
        assert s.left_eye[0] < s.right_eye[0]  # display x is the viewer's right
        # its time is one that the peer stamped, mapped off Pupil's clock by the `t` round trips
        assert min(abs(s.t_ns / 1e9 + PUPIL_AHEAD_S - t) for t in sent) <= offset_error_bound_s(capture.offset)
        assert peer.requests.count("t") >= 8 and capture.dropped == {}
    finally:
        capture.close()
        peer.close()


def test_low_confidence_means_no_eyes_and_pupil_blinks_become_blink_events():
    phase = {"n": 0}

    def script(t):
        phase["n"] += 1
        n = phase["n"] % 60
        conf = 0.1 if 20 <= n < 30 else 0.9  # Pupil's confidence drops while the lids are shut
        out = [("gaze.3d.01.", gaze_3d(t, (0.5, 0.5), conf)),
               ("surfaces.display", on_surface("display", t, (0.5, 0.5), conf))]
        if n == 20:
            out.append(("blinks", {"topic": "blinks", "type": "onset", "confidence": 0.8, "base_data": [],
                                   "timestamp": t, "record": True}))
        if n == 30:
            out.append(("blinks", {"topic": "blinks", "type": "offset", "confidence": 0.8, "base_data": [],
                                   "timestamp": t, "record": True}))
        return out

    peer = PupilPeer(script)
    capture = PupilCapture(peer.remote, SIZE, EYE)
    try:
        # (the first surface datum may come before any gaze datum told which eyes are seen)
        _read_until(capture, lambda s: s.left_eye is not None)
        closed = _read_until(capture, lambda s: s.left_eye is None and s.right_eye is None)
        assert closed.gaze is None
        blink = _read_until(capture, lambda s: bool(s.blinks)).blinks[0]
        assert 0 < blink[2] < 5_000_000_000
        assert capture.blinks >= 1
    finally:
        capture.close()
        peer.close()


def test_payloads_missing_fields_or_with_nan_are_dropped_and_counted():
    def script(t):
        good = on_surface("display", t, (0.3, 0.6), 0.9)
        no_norm = {k: v for k, v in gaze_3d(t, (0.5, 0.5), 0.9).items() if k != "norm_pos"}
        nan = gaze_3d(t, (float("nan"), 0.5), 0.9)
        return [("gaze.3d.01.", no_norm), ("gaze.3d.01.", nan), ("surfaces.display", {"name": "display"}),
                ("gaze.3d.01.", b"\xc1 not msgpack"), ("blinks", {"type": "onset"}), ("surfaces.display", good)]

    peer = PupilPeer(script)
    capture = PupilCapture(peer.remote, SIZE, EYE)
    try:
        _read_until(capture, lambda s: s.gaze is not None and sum(capture.dropped.values()) >= 10)
        assert set(capture.dropped) == {"gaze.3d.01.", "surfaces.display", "blinks"}
    finally:
        capture.close()
        peer.close()


def test_a_vanished_pupil_turns_the_participant_lost():
    layout = load_layout(None)
    site = layout.site("a")
    peer = PupilPeer(lambda t: [("gaze.3d.01.", gaze_3d(t, (0.5, 0.5), 0.9)),
                                ("surfaces.display", on_surface("display", t, (0.1, 0.9), 0.9))])
    capture = PupilCapture(peer.remote, (site.display.width, site.display.height), site.default_viewer_eye(),
                           config=PupilConfig(timeout_s=0.05))
    source = HidSource(capture, HidEstimator(layout, "a"), clock=__import__("time").monotonic_ns)
    try:
        def gaze_of(items) -> GazeState:
            return next(i.body for i in items if isinstance(i.body, GazeState))

        for _ in range(2000):
            if gaze_of(source.take(0)).tracking != TrackingState.LOST:
                break
        else:
            raise AssertionError("never tracked")
        peer.close()
        for _ in range(2000):
            g = gaze_of(source.take(0))
            if g.tracking == TrackingState.LOST:
                break
        assert g.tracking == TrackingState.LOST and g.confidence == 0.0
    finally:
        capture.close()
        if not peer.stop.is_set():
            peer.close()


def test_send_with_no_pupil_remote_says_so_in_one_line(capsys):
    import zmq

    ctx = zmq.Context.instance()
    probe = ctx.socket(zmq.REP)
    probe.bind("tcp://127.0.0.1:*")
    endpoint = probe.getsockopt_string(zmq.LAST_ENDPOINT)
    probe.close()  # a port where nothing listens now
    assert send.main(["--pupil", endpoint, "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("gazelink: error: no Pupil Remote answers at") and len(
        [line for line in err if "error" in line]) == 1


def test_a_restarted_pupil_is_rejoined_on_its_new_port_and_clock():
    peer = PupilPeer(lambda t: [("gaze.3d.01.", gaze_3d(t, (0.5, 0.5), 0.9)),
                                ("surfaces.display", on_surface("display", t, (0.4, 0.6), 0.9))])
    capture = PupilCapture(peer.remote, SIZE, EYE, config=PupilConfig(timeout_s=0.05, sync_every_s=0.2))
    second = None
    try:
        _read_until(capture, lambda s: s.gaze is not None)
        remote = peer.remote
        peer.close()
        for _ in range(2000):  # silence: LOST samples, until the restarted Pupil answers
            if capture.read() is None:
                break
        sent: list[float] = []

        def script(t):
            sent.append(t)
            return [("gaze.3d.01.", gaze_3d(t, (0.5, 0.5), 0.9)),
                    ("surfaces.display", on_surface("display", t, (0.6, 0.4), 0.9))]

        second = PupilPeer(script, remote=remote, clock_ahead_s=500.0)
        s = _read_until(capture, lambda s: s.gaze is not None and s.gaze[0] > 0)
        assert capture.reconnects >= 1
        # on the new clock
        assert min(abs(s.t_ns / 1e9 + PUPIL_AHEAD_S + 500.0 - t) for t in sent) <= offset_error_bound_s(capture.offset)
    finally:
        capture.close()
        if second is not None:
            second.close()
