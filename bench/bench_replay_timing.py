"""Replay timing over real sockets: how far from the recorded timing frames arrive.

    .venv/bin/python bench/bench_replay_timing.py [--seconds 20] [--speed 1] [--realtime] [--out FILE.json]

Writes a recording of two scripted sites at 60 Hz (gaze, head, blinks; receive times with a
little jitter, as a real recorder sees them), replays it with `gazelink replay` in its own process
on tcp 127.0.0.1, and receives it here. For frame i, deviation = (arrival_i - recorded_i / speed)
minus the median of that over all frames (the constant start offset and transport delay), so it
measures timing faithfulness: what a receiver of the replay sees. Also the error of each
frame-to-frame spacing. Prints p50/p99/max in ms and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gazelink.protocol.layout import load_layout
from gazelink.protocol.recording import RecordingWriter
from gazelink.protocol.transport import Tap
from gazelink.sender.encoder import Encoder
from gazelink.sender.synthetic import ScriptedParticipant

MS = 1_000_000
S = 1_000_000_000


def make_recording(path: Path, seconds: float, rate: float = 60.0) -> list[tuple[int, bytes]]:
    layout = load_layout(None)
    parts = {s: ScriptedParticipant(layout, s, 5) for s in ("a", "b")}
    enc = {s: Encoder(s) for s in parts}
    jitter = random.Random(1)
    frames: list[tuple[int, bytes]] = []
    t0, last, period = 100 * S, -1, round(S / rate)
    for k in range(round(seconds * rate)):
        t = k * period
        for j, site in enumerate(parts):
            cap = t0 + t + j * 7 * MS  # the two sites tick out of phase
            recv = cap + 400_000 + jitter.randrange(0, 500_000)
            for body in [*parts[site].blink_events(last + 1, t + 1, t0), parts[site].gaze(t), parts[site].head(t)]:
                frames.append((recv, enc[site].encode(body, cap)))
                recv += jitter.randrange(5_000, 30_000)
        last = t
    frames.sort(key=lambda f: f[0])
    w = RecordingWriter(path, {"tool": "bench_replay_timing"})
    for recv, frame in frames:
        w.write(frame, recv)
    w.close()
    return frames


def percentiles(values_ns: np.ndarray) -> dict[str, float]:
    a = np.abs(values_ns) / 1e6
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--realtime", action="store_true", help="replay with `--realtime` (SCHED_FIFO)")
    p.add_argument("--out", default=None, help="write the figures as JSON here")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.gzr"
        frames = make_recording(path, args.seconds)
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        endpoint = f"tcp://127.0.0.1:{port}"
        tap = Tap([endpoint])
        proc = subprocess.Popen([sys.executable, "-m", "gazelink", "replay", str(path), "--bind", endpoint,
                                 "--no-clock", "--wait", "1.0", "--speed", str(args.speed)]
                                + (["--realtime"] if args.realtime else []),
                                stderr=subprocess.PIPE, text=True)
        got = []
        cpu0 = time.process_time()
        while proc.poll() is None:
            got += tap.poll(timeout_ms=100)
        got += tap.poll(timeout_ms=300)
        tap.close()
        err = proc.stderr.read() if proc.stderr else ""
    if proc.returncode != 0:
        print(err, file=sys.stderr)
        return 1
    data = [r.data for r in got]
    identical = data == [f for _, f in frames]
    n = min(len(got), len(frames))
    arrived = np.array([r.recv_ns for r in got[:n]], dtype=np.int64)
    recorded = np.array([recv for recv, _ in frames[:n]], dtype=np.int64)
    ideal = ((recorded - recorded[0]) / args.speed).round().astype(np.int64)
    lag = arrived - arrived[0] - ideal
    deviation = lag - int(np.median(lag))
    spacing = np.diff(arrived) - np.diff(ideal)
    result = {
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}, {platform.python_version()}",
        "frames_recorded": len(frames), "frames_received": len(got), "byte_identical": identical,
        "seconds": args.seconds, "speed": args.speed, "realtime_replay": args.realtime,
        "transport": "tcp 127.0.0.1, two processes", "load_average": list(os.getloadavg()),
        "deviation_ms": percentiles(deviation), "spacing_error_ms": percentiles(spacing),
        "receiver_cpu_s": time.process_time() - cpu0,
        "replay_log": [line for line in err.splitlines() if "replayed" in line],
    }
    print(f"replay timing, {len(got)}/{len(frames)} frames, byte-identical: {identical}, speed {args.speed}, "
          f"realtime {args.realtime}, load average {os.getloadavg()[0]:.2f}")
    for name in ("deviation_ms", "spacing_error_ms"):
        r = result[name]
        print(f"  {name:17s} p50 {r['p50']:.3f}  p99 {r['p99']:.3f}  max {r['max']:.3f}")
    for line in result["replay_log"]:
        print("  replay:", line.split("INFO ", 1)[-1])
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
