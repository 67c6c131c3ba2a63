"""`kill -9` during `gazelink record`: the file stays a readable recording, and everything the
live publisher sent up to 100 ms before the kill is in it (judged by the publisher's own log)."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time

from gazelink.protocol import codec
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.protocol.recording import RecordingError, RecordingReader
from gazelink.protocol.transport import Publisher
from tests.support.live import gazelink

MS = 1_000_000
RATE_HZ = 200
LOSS_ALLOWED_NS = 100 * MS


class LivePublisher(threading.Thread):
    """Sends numbered gaze frames at RATE_HZ and logs (seq, monotonic send time) of each."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.pub = Publisher("tcp://127.0.0.1:*")  # the OS chooses the port; `pub.endpoint` says which
        self.log: list[tuple[int, int]] = []
        self.stop = threading.Event()

    def run(self) -> None:
        seq = 0
        start = time.monotonic_ns()
        while not self.stop.is_set():
            now = time.monotonic_ns()
            g = GazeState((0.01 * (seq % 50), 1.2, -0.35), 1.0, 1.0, 0.9, TrackingState.FIXATION, "b", 0)
            frame = codec.encode_frame("a", g, seq, now)
            self.log.append((seq, time.monotonic_ns()))  # stamped before the send: the stricter side
            self.pub.send(frame)
            seq += 1
            time.sleep(max(0.0, (start + seq * 1e9 / RATE_HZ - time.monotonic_ns()) / 1e9))
        self.pub.close()


def readable(path):
    """(good frames, the error that ended them or None); never raises on a half-written tail."""
    frames = []
    try:
        for rec in RecordingReader(path):
            frames.append(rec)
    except RecordingError as exc:
        return frames, exc
    return frames, None


def test_kill_9_loses_at_most_the_last_100_ms(tmp_path):
    path = tmp_path / "killed.gzr"
    publisher = LivePublisher()
    publisher.start()
    recorder = gazelink("record", str(path), "--connect", publisher.pub.endpoint,
                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        # record for a while: until the file holds a second's worth of the publisher's frames
        while not (path.exists() and len(readable(path)[0]) >= RATE_HZ):
            assert recorder.poll() is None, recorder.stderr.read().decode()
            assert time.monotonic() < deadline, "the recorder never wrote a second of frames"
            time.sleep(0.05)
        time.sleep(0.3)
        kill_ns = time.monotonic_ns()
        os.kill(recorder.pid, signal.SIGKILL)
        recorder.wait(timeout=10)
        time.sleep(0.1)
    finally:
        publisher.stop.set()
        publisher.join(timeout=10)
        if recorder.poll() is None:
            recorder.kill()
            recorder.wait()
    assert recorder.returncode == -signal.SIGKILL

    frames, err = readable(path)
    if err is not None:  # at most one cut-off record, at the very end of the file
        assert err.reason in ("truncated record", "truncated record header"), err
        assert err.offset == frames[-1].offset + 8 + 9 + len(frames[-1].payload)
    seqs = [codec.decode_frame(f.payload).packet.seq for f in frames]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "frames missing in the middle"
    sent_before = [seq for seq, t in publisher.log if t <= kill_ns - LOSS_ALLOWED_NS and seq >= seqs[0]]
    assert len(sent_before) >= RATE_HZ
    assert seqs[-1] >= sent_before[-1], (
        f"sent up to seq {sent_before[-1]} at least 100 ms before the kill, but the file ends at {seqs[-1]}")
    reader = RecordingReader(path)
    idx = reader.index()
    assert not idx.closed and idx.spans  # no closing index, yet the index up to the crash is there
    mid = frames[len(frames) // 2]
    assert next(iter(reader.seek(mid.recv_ns))) == mid
