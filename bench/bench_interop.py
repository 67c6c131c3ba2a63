"""The latency each interop output adds, over real sockets, with `gazelink bridge` in its own process.

    .venv/bin/python bench/bench_interop.py [--seconds 20] [--rate 60] [--out bench/results/interop.json]

This process is the sender (a gazelink Publisher and ClockServer on tcp 127.0.0.1) and every
consumer at once: a gazelink Subscriber (what `gazelink receive` reads — the baseline), a pylsl
inlet, a Pupil Network API client (Pupil Remote, then SUB), and two UDP sockets parsed with
python-osc for VMC and VRChat. Sample k carries its number in the left lid openness
(1 − k/1000), which every output passes on (LSL OpennessLeft, Pupil confidence is the gaze
confidence = k/1000, VMC Blink_L, VRChat EyesClosedAmount), so each arrival is matched to its
send time. Latency = arrival − send; "added" = that minus the baseline's arrival of the same
sample. VMC and VRChat are paced (60 and 30 Hz by default), so their added latency includes
the wait for the next send: that is what a user gets. Prints p50/p99 in ms and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import msgpack
import numpy as np
import zmq

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("LSLAPICFG", str(ROOT / "tests" / "interop" / "lsl_api.cfg"))

import pylsl  # noqa: E402
from gazelink.protocol import codec  # noqa: E402
from gazelink.protocol.messages import GazeState, HeadPose, TrackingState  # noqa: E402
from gazelink.protocol.transport import ClockServer, Publisher, Subscriber  # noqa: E402
from pythonosc.osc_packet import OscPacket  # noqa: E402

MS = 1_000_000
OUTPUTS = ("lsl", "pupil", "vmc", "vrchat")


def udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def osc_values(sock: socket.socket, address: str, index: int) -> list[float]:
    out = []
    while True:
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return out
        for m in OscPacket(data).messages:
            msg = m.message
            if msg.address == address and (index != 1 or msg.params[0] == "Blink_L"):
                out.append(float(msg.params[index]))


def gaze(k: int) -> GazeState:
    return GazeState((0.1, 1.2, 1.5), 1 - k / 1000, 1.0, k / 1000, TrackingState.FIXATION, "", 0)


def stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values) / MS
    return {"n": int(a.size), "p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())} if a.size else {"n": 0}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=60.0)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "interop.json"))
    args = ap.parse_args()

    pub = Publisher("tcp://127.0.0.1:*")
    clock_server = ClockServer("tcp://127.0.0.1:*")
    baseline = Subscriber([pub.endpoint])
    baseline.follow("a")
    vmc, vrchat = udp(), udp()
    name = f"gazelink-bench-{os.getpid()}"
    tmp = Path(tempfile.mkdtemp(prefix="bench_interop_"))
    ready = tmp / "ready.json"  # where the bridge says its Pupil Remote bound (port 0: the OS chose)
    log = open(tmp / "bridge.log", "w")  # noqa: SIM115
    bridge = subprocess.Popen(
        [sys.executable, "-m", "gazelink", "bridge", "--site", "a", "--peer", pub.endpoint,
         "--clock", clock_server.endpoint, "--out", ",".join(OUTPUTS), "--lsl-name", name,
         "--pupil-remote", "tcp://127.0.0.1:0", "--ready-file", str(ready),
         "--vmc", f"127.0.0.1:{vmc.getsockname()[1]}",
         "--vrchat", f"127.0.0.1:{vrchat.getsockname()[1]}", "--stats", str(tmp / "stats.json")],
        stdout=log, stderr=subprocess.STDOUT, env=os.environ | {"PYTHONUNBUFFERED": "1"})
    try:
        found = pylsl.resolve_byprop("name", name, 1, 60.0)
        if not found:
            raise SystemExit("the bridge's LSL outlet never appeared; see " + str(tmp / "bridge.log"))
        inlet = pylsl.StreamInlet(found[0], max_buflen=5)
        while not ready.exists():
            if bridge.poll() is not None:
                raise SystemExit("the bridge ended before it was listening; see " + str(tmp / "bridge.log"))
            time.sleep(0.02)
        remote = json.loads(ready.read_text())["pupil_remote"]
        inlet.open_stream(30.0)
        ctx = zmq.Context.instance()
        req = ctx.socket(zmq.REQ)
        req.connect(remote)
        req.send_string("SUB_PORT")
        while not req.poll(10):
            clock_server.serve(0)
        sub = ctx.socket(zmq.SUB)
        sub.connect(f"tcp://127.0.0.1:{req.recv_string()}")
        sub.subscribe("gaze.3d.01.")
        head = HeadPose((0.0, 1.2, 0.0), (1.0, 0.0, 0.0, 0.0))
        seq = 0

        def publish(body) -> int:
            nonlocal seq
            seq += 1
            t = time.monotonic_ns()
            pub.send(codec.encode_frame("a", body, seq, t))
            return t

        # warm up: until every consumer sees samples (slow joiners, the clock offset)
        seen: set[str] = set()
        while seen != {"base", *OUTPUTS}:
            publish(head)
            publish(gaze(999))
            for _ in range(20):
                clock_server.serve(0)
                time.sleep(0.001)
            seen |= {"base"} if baseline.poll(0) else set()
            seen |= {"lsl"} if inlet.pull_chunk(timeout=0.0)[0] else set()
            seen |= {"pupil"} if sub.poll(0) and sub.recv_multipart() else set()
            seen |= {"vmc"} if osc_values(vmc, "/VMC/Ext/Blend/Val", 1) else set()
            seen |= {"vrchat"} if osc_values(vrchat, "/tracking/eye/EyesClosedAmount", 0) else set()

        sent: dict[int, int] = {}
        arrived: dict[str, dict[int, int]] = {k: {} for k in ("base", *OUTPUTS)}
        latency: dict[str, list[int]] = {k: [] for k in arrived}
        added: dict[str, list[int]] = {k: [] for k in OUTPUTS}

        def harvest(k: int) -> None:
            if k not in sent:
                return
            base = arrived["base"].pop(k, None)
            if base is not None:
                latency["base"].append(base - sent[k])
            for out in OUTPUTS:
                t = arrived[out].pop(k, None)
                if t is not None:
                    latency[out].append(t - sent[k])
                    if base is not None:
                        added[out].append(t - base)
            del sent[k]
        period = int(1e9 / args.rate)
        n = int(args.seconds * args.rate)
        start = time.monotonic_ns()
        for i in range(n + int(0.5 * args.rate)):  # half a second more to collect the last ones
            due = start + i * period
            while (now := time.monotonic_ns()) < due:
                clock_server.serve(0)
                now = time.monotonic_ns()
                for item in baseline.poll(0):
                    body = codec.decode_frame(item.data).packet.body
                    if isinstance(body, GazeState):
                        arrived["base"].setdefault(round(body.confidence * 1000), item.recv_ns)
                samples, _ = inlet.pull_chunk(timeout=0.0)
                for s in samples:
                    arrived["lsl"].setdefault(round(s[5] * 1000), now)
                while sub.poll(0):
                    _, payload = sub.recv_multipart()
                    datum = msgpack.unpackb(payload, strict_map_key=False)
                    arrived["pupil"].setdefault(round(datum["confidence"] * 1000), now)
                for v in osc_values(vmc, "/VMC/Ext/Blend/Val", 1):
                    arrived["vmc"].setdefault(round(v * 1000), now)
                for v in osc_values(vrchat, "/tracking/eye/EyesClosedAmount", 0):
                    arrived["vrchat"].setdefault(round(v * 1000), now)
                time.sleep(0.0002)
            if i < n:
                k = 1 + i % 998
                harvest(k)  # this number is reused: keep its old sample's latencies first
                sent[k] = publish(gaze(k))
                if i % 10 == 0:
                    publish(head)
        for k in list(sent):
            harvest(k)
        results = {out: {"latency_ms": stats(latency[out]), "added_ms": stats(added[out])} for out in OUTPUTS}
        results["baseline_subscriber"] = {"latency_ms": stats(latency["base"])}
    finally:
        bridge.terminate()
        bridge.wait(timeout=30)
        log.close()
        bridge_stats = json.loads((tmp / "stats.json").read_text()) if (tmp / "stats.json").exists() else {}
        shutil.rmtree(tmp)
    report = {"machine": f"{platform.machine()} {platform.python_version()}, {os.cpu_count()} CPUs",
              "load_average": list(os.getloadavg()), "seconds": args.seconds, "rate_hz": args.rate,
              "transport": "tcp/udp 127.0.0.1; bridge in its own process", "paced": {"vmc_hz": 60, "vrchat_hz": 30},
              "results": results, "bridge": bridge_stats}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    for out in (*OUTPUTS, "baseline_subscriber"):
        r = results[out]
        lat = r["latency_ms"]
        add = r.get("added_ms", {})
        print(f"{out:20s} latency p50 {lat.get('p50', float('nan')):7.3f} p99 {lat.get('p99', float('nan')):7.3f} ms"
              + (f"   added p50 {add['p50']:7.3f} p99 {add['p99']:7.3f} ms  (n={add['n']})" if add.get("n") else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
