"""`gazelink send --lsl` and `--pupil` in their own process, end to end: a foreign source in,
gazelink GazeStates out on ZeroMQ; when the source vanishes the participant goes LOST."""

from __future__ import annotations

import math
import subprocess
import time
from pathlib import Path

import pylsl
from gazelink.protocol import codec
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.protocol.transport import Subscriber

from tests.interop.pupil_peer import PupilPeer, gaze_3d, on_surface
from tests.support.live import listening
from tests.support.ports import ANY


def _start_send(args: list[str], tmp_path: Path) -> tuple[subprocess.Popen, Subscriber]:
    proc, bound = listening("send", "--site", "a", "--bind", ANY, *args, ready_file=tmp_path / "ready.json",
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    sub = Subscriber([bound["publish"]])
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


def test_send_lsl_publishes_tracked_gaze_then_lost_when_the_outlet_goes(unique_name, tmp_path):
    info = pylsl.StreamInfo(unique_name, "Gaze", 2, 120.0, pylsl.cf_float32, f"{unique_name}-uid")
    outlet = pylsl.StreamOutlet(info)
    proc, sub = _start_send(["--lsl", unique_name], tmp_path)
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


def test_send_pupil_publishes_tracked_gaze_then_lost_when_pupil_goes(tmp_path):
    peer = PupilPeer(lambda t: [("gaze.3d.01.", gaze_3d(t, (0.5, 0.5), 0.95)),
                                ("surfaces.display", on_surface("display", t, (0.2, 0.8), 0.95))])
    proc, sub = _start_send(["--pupil", peer.remote], tmp_path)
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
