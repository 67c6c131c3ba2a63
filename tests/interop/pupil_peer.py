"""A Pupil Capture stand-in written from Pupil's Network API docs: Pupil Remote (REP) answering
SUB_PORT / PUB_PORT / t, and a PUB sending topic + msgpack payloads shaped like Capture's
(gaze.3d.01. with its pupil base data, surfaces.<name> with gaze_on_surfaces, blinks). Runs in
a thread until stopped; it plays `script(pupil_time)` → [(topic, payload)] in a loop."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import msgpack
import zmq

#: Pupil time runs 1000 s ahead of our monotonic clock (Pupil's epoch is its own).
PUPIL_AHEAD_S = 1000.0


def pupil_now() -> float:
    return time.monotonic() + PUPIL_AHEAD_S


def pupil_datum(eye_id: int, t: float, confidence: float) -> dict:
    return {"topic": f"pupil.{eye_id}.3d", "id": eye_id, "confidence": confidence, "timestamp": t,
            "norm_pos": [0.48, 0.52], "diameter": 42.1, "diameter_3d": 3.9, "method": "pye3d 0.3.0 real-time",
            "circle_3d": {"center": [0.1, 0.2, 40.0], "normal": [0.0, 0.0, -1.0], "radius": 1.95},
            "sphere": {"center": [0.1, 0.2, 52.0], "radius": 10.39}, "model_confidence": 1.0}


def gaze_3d(t: float, norm: tuple[float, float], confidence: float) -> dict:
    return {"topic": "gaze.3d.01.", "norm_pos": list(norm), "confidence": confidence, "timestamp": t,
            "gaze_point_3d": [21.7, -14.2, 498.0],
            "eye_centers_3d": {0: [20.0, 15.0, -20.0], 1: [-40.0, 15.0, -20.0]},
            "gaze_normals_3d": {0: [0.0, -0.06, 1.0], 1: [0.12, -0.06, 0.99]},
            "base_data": [pupil_datum(0, t, confidence), pupil_datum(1, t, confidence)]}


def on_surface(name: str, t: float, norm: tuple[float, float], confidence: float) -> dict:
    return {"topic": f"surfaces.{name}", "name": name, "uid": "1653563587.09",
            "surf_to_img_trans": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "img_to_surf_trans": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "surf_to_dist_img_trans": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "dist_img_to_surf_trans": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "gaze_on_surfaces": [{"topic": "gaze.3d.01._on_surface", "norm_pos": list(norm),
                                  "confidence": confidence, "on_surf": 0 <= norm[0] <= 1 and 0 <= norm[1] <= 1,
                                  "base_data": ["gaze.3d.01.", t], "timestamp": t}],
            "fixations_on_surfaces": [], "timestamp": t}


class PupilPeer:
    def __init__(self, script: Callable[[float], list[tuple[str, dict | bytes]]], remote: str | None = None,
                 clock_ahead_s: float = 0.0) -> None:
        self.ctx = zmq.Context.instance()
        self.rep = self.ctx.socket(zmq.REP)
        self.pub = self.ctx.socket(zmq.PUB)
        for s in (self.rep, self.pub):
            s.setsockopt(zmq.LINGER, 0)
        self.rep.bind(remote or "tcp://127.0.0.1:*")
        self.pub.bind("tcp://127.0.0.1:*")
        self.remote = self.rep.getsockopt_string(zmq.LAST_ENDPOINT)
        self.script = script
        self.ahead_s = clock_ahead_s  # a restarted Pupil's clock is elsewhere
        self.stop = threading.Event()
        self.requests: list[str] = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _answer(self, text: str) -> str:
        if text == "SUB_PORT":
            return self.pub.getsockopt_string(zmq.LAST_ENDPOINT).rpartition(":")[2]
        if text == "t":
            return repr(pupil_now() + self.ahead_s)
        return "Unknown command."

    def _run(self) -> None:
        while not self.stop.is_set():
            if self.rep.poll(5):  # ~200 Hz, Pupil Core's gaze rate
                text = self.rep.recv_string()
                self.requests.append(text)
                self.rep.send_string(self._answer(text))
            for topic, payload in self.script(pupil_now() + self.ahead_s):
                data = payload if isinstance(payload, bytes) else msgpack.packb(payload, use_bin_type=True)
                self.pub.send_multipart([topic.encode(), data])

    def close(self) -> None:
        self.stop.set()
        self.thread.join()
        self.rep.close()
        self.pub.close()
