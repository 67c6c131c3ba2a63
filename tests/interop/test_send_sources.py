"""`gazelink send --lsl` and `--pupil` in their own process, end to end: a foreign source in,
gazelink GazeStates out on ZeroMQ; when the source vanishes the participant goes LOST."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time

import pylsl
from gazelink.protocol import codec
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.protocol.transport import Subscriber

from tests.interop.pupil_peer import PupilPeer, gaze_3d, on_surface


def _free_port_pair() -> int:
    """A port p with p + 1 free too (send's clock server takes the next port)."""
    for _ in range(50):
        with socket.socket() as a, socket.socket() as b:
            a.bind(("127.0.0.1", 0))
            p = a.getsockname()[1]
            try:
                b.bind(("127.0.0.1", p + 1))
            except OSError:
                continue
            return p
    raise AssertionError("no free port pair")


def _start_send(args: list[str]) -> tuple[subprocess.Popen, Subscriber]:
    port = _free_port_pair()
    endpoint = f"tcp://127.0.0.1:{port}"
    proc = subprocess.Popen([sys.executable, "-m", "gazelink", "send", "--site", "a", "--bind", endpoint, *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=os.environ.copy())
    sub = Subscriber([endpoint])
    sub.follow("a")
    return proc, sub


def _gazes(sub: Subscriber) -> list[GazeState]:
    out = []
    for item in sub.poll(5):
        body = codec.decode_frame(item.data).packet.body
        if isinstance(body, GazeState):
            out.append(body)
    return out


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err.decode()


def test_send_lsl_publishes_tracked_gaze_then_lost_when_the_outlet_goes(unique_name):
    info = pylsl.StreamInfo(unique_name, "Gaze", 2, 120.0, pylsl.cf_float32, f"{unique_name}-uid")
    outlet = pylsl.StreamOutlet(info)
    proc, sub = _start_send(["--lsl", unique_name])
    try:
        tracked = None
        for i in range(20000):
            outlet.push_sample([0.2 + 0.002 * math.sin(i * 0.3), 0.3])  # a steady fixation, top left
            tracked = next((g for g in _gazes(sub) if g.tracking != TrackingState.LOST), None)
            if tracked is not None:
                break
            time.sleep(1 / 120)  # the tracker's pace, not a deadline
        assert tracked is not None and tracked.confidence > 0
        del outlet  # the tracker's program ends
        for _ in range(20000):
            if any(g.tracking == TrackingState.LOST for g in _gazes(sub)):
                break
        else:
            raise AssertionError("never LOST after the outlet went")
    finally:
        _stop(proc)
        sub.close()


def test_send_pupil_publishes_tracked_gaze_then_lost_when_pupil_goes():
    peer = PupilPeer(lambda t: [("gaze.3d.01.", gaze_3d(t, (0.5, 0.5), 0.95)),
                                ("surfaces.display", on_surface("display", t, (0.2, 0.8), 0.95))])
    proc, sub = _start_send(["--pupil", peer.remote])
    try:
        for _ in range(20000):
            if any(g.tracking != TrackingState.LOST for g in _gazes(sub)):
                break
        else:
            raise AssertionError("never tracked")
        peer.close()
        for _ in range(20000):
            if any(g.tracking == TrackingState.LOST for g in _gazes(sub)):
                break
        else:
            raise AssertionError("never LOST after Pupil went")
    finally:
        if not peer.stop.is_set():
            peer.close()
        _stop(proc)
        sub.close()
