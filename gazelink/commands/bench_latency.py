"""`gazelink bench latency`: software-added latency, per stage, across real processes.

A sender process reads a 640×480 video (decoded up front: a camera hands over a frame already
in memory), runs the sender's whole estimator (landmarks, head pose, lids, blinks, gaze rays,
fixation filter, room resolution) on each frame at the given rate, encodes and publishes; a receiver
process (another process) receives, animates, renders 1280×720 headless and reads the frame back.
Every sample is stamped at each stage on CLOCK_MONOTONIC:

    frame available → estimate done → encoded → published (handed to the socket) → received → animated → rendered
    → read back

"end_to_end" runs to the frame rendered: every drawing call has reached the framebuffer (GL
finish), where a display would swap it in. Reading it back into memory, which only a recorder
needs, is its own stage, and "end_to_end_read_back" includes it. Between samples the receiver
copies the room's background into the next frame (`Renderer.prepare`), as `gazelink receive`
does between its ticks; the sender, as `gazelink send` does, reruns the face mesh between frames
when its periodic refresh is due (`GazeEstimator.idle`) and wakes the iris model `--warm-up-ms`
before each frame (`GazeEstimator.warm_up`).

The receiver renders as soon as a sample arrives (arrival mode), so nothing waits for a frame
tick. Both processes run on this machine and read one monotonic clock, so their stamps are
compared as they are; the offset the receiver estimates NTP-style, as any receiver does, is
reported beside them as a check of the clock sync (it should be ~0 here) but not applied: under
load its error of a millisecond or two would show as a negative transport time. Results: JSON
and a PNG (latency histogram, per-stage bars).

Both processes run the product's own loops (`sender.loop.SenderLoop` over the estimator source,
`receiver.loop.ReceiverLoop` in arrival mode), with hooks that stamp each sample; the clip's
frames come from memory on the rate's schedule (`MemoryCamera`, the camera's edge).

Where the tail comes from (`overlaps` in the JSON): the sender records its between-frame work
(the face mesh's refresh, the iris warm-up) and both processes their garbage collections, each as
a span on the one clock, and the estimate's process CPU time beside its wall time; each render is
then split by whether the sender's work ran beside it, each sample by whether a collection fell in
its path, and over the slowest 5 % each stage's excess over its median says what the tail is made
of (on a shared machine: mostly waiting for a core, the estimate's wall far past its CPU).

Network impairment (delay, jitter, loss) happens in user space, never on the host's interfaces:
a relay process between sender and receiver that delays, jitters and drops frames.
"""

from __future__ import annotations

import argparse
import gc
import heapq
import json
import os
import random
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from gazelink import machine, report_pages
from gazelink.commands.common import Fatal, StopFlag, output_folder, run_command
from gazelink.sender.capture import Captured
from gazelink.commands.options import MAX_SECONDS, number, whole

STAGES = ("estimate", "encode", "publish", "transport", "animate", "render", "read_back")
S = 1_000_000_000


# ------------------------------------------------------------------ the test clip

def make_clip(path: Path, frames: int = 90, site_id: str = "b", fps: float = 30.0) -> Path:
    """A 640×480 lossless clip of a site's participant (b's by default) as its webcam sees them
    (the avatar, rendered through the simulated camera), looking around the room and blinking,
    so that the estimator does all of its work on every frame."""
    import cv2

    from gazelink.camera_sim import WebcamSimulator
    from gazelink.models.gltf import load_default_avatar
    from gazelink.protocol.layout import load_layout
    from gazelink.sender.camera_config import CameraConfig

    layout = load_layout()
    site = layout.site(site_id)
    sim = WebcamSimulator(layout, site_id, load_default_avatar(), CameraConfig())
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"FFV1"), fps, (640, 480))
    if not writer.isOpened():
        raise Fatal(f"cannot write {path} (FFV1)")
    eyes = np.asarray(site.seat.eyes)
    right = np.cross(site.seat.facing, [0.0, 1.0, 0.0])
    for i in range(frames):
        target = eyes + site.seat.facing * 0.7 + right * 0.2 * np.sin(i / 9) + np.array([0, 0.06 * np.cos(i / 13), 0])
        lid = 0.05 if i % 45 in (20, 21, 22) else 1.0
        frame, _ = sim.render(eyes, site.seat.head_rotation, target, (lid, lid))
        writer.write(frame)
    writer.release()
    sim.release()
    return path


# ------------------------------------------------------------------ roles

class Stamps:
    """Preallocated stamp rows, so the benchmark's own bookkeeping does not grow the resident
    memory the soak test watches."""

    def __init__(self, capacity: int, width: int) -> None:
        self._rows = np.empty((capacity, width), np.int64)
        self._rows.fill(0)  # touch every page now: untouched zero pages would join the RSS later
        self.count = 0

    def add(self, *values: int) -> None:
        if self.count < len(self._rows):
            self._rows[self.count] = values
            self.count += 1

    def tolist(self) -> list[list[int]]:
        return self._rows[: self.count].tolist()


class Spans:
    """Preallocated (start, end) pairs of monotonic ns: when a process did something beside the
    sample's path (the sender's between-frame work, a garbage collection), for `overlaps`."""

    def __init__(self, capacity: int) -> None:
        self._rows = Stamps(capacity, 2)
        self._open: int | None = None

    def begin(self, t_ns: int) -> None:
        self._open = t_ns

    def end(self, t_ns: int) -> None:
        if self._open is not None:
            self._rows.add(self._open, t_ns)
            self._open = None

    def tolist(self) -> list[list[int]]:
        return self._rows.tolist()


def watch_gc(spans: Spans, clock: Callable[[], int] = time.monotonic_ns) -> Callable[[str, dict], None]:
    """Record every garbage collection's span (the callback, for `gc.callbacks`)."""
    def on_gc(phase: str, info: dict) -> None:
        (spans.begin if phase == "start" else spans.end)(clock())

    return on_gc


def _cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


class MemoryCamera:
    """The camera's edge for the bench: the clip's frames, decoded up front (a camera hands over
    a frame already in memory), one due every 1 / `fps` s, round and round. Each is stamped when
    it is handed over, as `sender.capture.CameraCapture` stamps a webcam's frame, so a loop that
    falls behind is measured from when it took the frame; `due_ns` tells the estimator source
    when the next one comes (for its warm-up), as a real-time video does."""

    realtime = True

    def __init__(self, frames: list[np.ndarray], fps: float, clock: Callable[[], int] = time.monotonic_ns) -> None:
        self._frames = frames
        self.height, self.width = frames[0].shape[:2]
        self.fps = fps
        self._clock = clock
        self._start: int | None = None
        self.index = 0

    def due_ns(self) -> int:
        if self._start is None:
            self._start = self._clock()
        return self._start + round(self.index * 1e9 / self.fps)

    def read(self) -> Captured:
        due = self.due_ns()
        if (wait := due - self._clock()) > 0:
            time.sleep(wait / 1e9)
        frame = self._frames[self.index % len(self._frames)]
        self.index += 1
        return Captured(frame, self._clock())

    def close(self) -> None:
        pass


class DiscardSink:
    """A recorder's stand-in: takes the read-back frame and keeps nothing."""

    def write(self, rgb: np.ndarray) -> None:
        pass

    def close(self) -> None:
        pass


def run_sender(args: argparse.Namespace) -> int:
    """`gazelink send`'s own loop and estimator source over the clip, stamping every gaze sample."""
    import cv2

    from gazelink.commands.send import iris_threads, warm_up_ms
    from gazelink.protocol.layout import load_layout
    from gazelink.protocol.messages import GazeState
    from gazelink.sender.camera_config import CameraConfig
    from gazelink.sender.estimator import GazeEstimator
    from gazelink.sender.landmarks import load_landmarker
    from gazelink.sender.loop import SenderLoop, SenderLoopConfig, SentBatch
    from gazelink.sender.runtime import settle
    from gazelink.sender.sources import EstimatorSource, WrappedSource

    class BusySpans(WrappedSource):
        """The estimator source, its between-frame work (mesh refresh, warm-up) recorded."""

        frame_cpu_ns = 0  # the last frame's

        def take(self, now_ns: int) -> Sequence:
            t0, cpu0 = clock(), time.process_time_ns()
            out = self._source.take(now_ns)
            if not out:  # a warm-up: a take that hands over nothing
                busy.add(t0, clock())
            # the process's CPU (every thread's: the iris lanes too) over the frame's estimate, beside
            # its wall time: what the estimate itself costs, and what is waiting for a core
            self.frame_cpu_ns = time.process_time_ns() - cpu0
            return out

        def idle(self) -> None:
            t0 = clock()
            self._source.idle()
            busy.add(t0, clock())

    cap = cv2.VideoCapture(args.video)
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    if not frames:
        raise Fatal(f"{args.video}: no frames could be read")
    layout = load_layout()
    threads = iris_threads(args.iris_threads)
    warm_up_ns = round(warm_up_ms(args.warm_up_ms) * 1e6)
    estimator = GazeEstimator(load_landmarker(args.backend, precision=args.precision, iris_threads=threads),
                              CameraConfig(), layout, "b")
    clock = time.monotonic_ns
    settle()  # as `gazelink send` does once its models are loaded
    capacity = int(args.duration * args.rate) + 16
    busy, gc_spans, frame_cpu = Stamps(2 * capacity, 2), Spans(capacity), Stamps(capacity, 2)
    gc.callbacks.append(watch_gc(gc_spans, clock))
    source = BusySpans(EstimatorSource(MemoryCamera(frames, args.rate, clock), estimator, clock,
                                       warm_up_ns=warm_up_ns))
    config = SenderLoopConfig.for_site(layout, "b", publish=args.endpoint, clock_bind=args.clock_endpoint,
                                       curve=_keys(args) if args.curve else None, duration_s=args.duration,
                                       **({} if args.idle_split is None else {"idle_split": args.idle_split}))
    rows, rss = Stamps(capacity, 5), []
    next_rss = clock()

    def stamp(batch: SentBatch) -> None:
        nonlocal next_rss
        for (body, captured), seq, handed in zip(batch.messages, batch.seqs, batch.handed_ns, strict=True):
            if isinstance(body, GazeState):
                rows.add(seq, captured, batch.taken_ns, batch.encoded_ns, handed)
                frame_cpu.add(seq, source.frame_cpu_ns)
        if batch.published_ns >= next_rss:
            rss.append(((batch.published_ns - start) / S, _rss_mb()))
            next_rss = batch.published_ns + S

    stop = StopFlag().install()
    cpu0, start = _cpu_s(), clock()
    with SenderLoop.open(config, source, clock=clock, on_batch=stamp) as loop:
        loop.run(lambda: stop.stopped)
    wall = (clock() - start) / S
    Path(args.stamps).write_text(json.dumps({"rows": rows.tolist(), "cpu_fraction": (_cpu_s() - cpu0) / wall,
                                             "iris_threads": threads, "warm_up_ms": warm_up_ns / 1e6,
                                             "rss_mb": rss, "frames": len(frames), "busy": busy.tolist(),
                                             "gc": gc_spans.tolist(), "idle_split": config.idle_split,
                                             "frame_cpu": frame_cpu.tolist()}))
    return 0


def run_receiver(args: argparse.Namespace) -> int:
    """`gazelink receive`'s own loop, drawing as soon as a sample arrives, stamping each frame."""
    from gazelink.models.gltf import load_default_avatar
    from gazelink.protocol.layout import load_layout
    from gazelink.receiver.loop import FrameReport, ReceiverLoop, ReceiverLoopConfig, RenderMode

    layout = load_layout()
    # no duration: the parent stops it once the sender is done, however long the sender took to start
    config = ReceiverLoopConfig("a", (args.connect,), (("b", args.clock_connect),), width=args.width,
                                height=args.height, samples=0, mode=RenderMode.ARRIVAL,
                                curve_server_key=_keys(args).public if args.curve else None)
    clock = time.monotonic_ns
    capacity = int((args.duration + 3) * 240) + 16
    rows, rss, gc_spans = Stamps(capacity, 5), [], Spans(capacity)
    gc.callbacks.append(watch_gc(gc_spans, clock))
    start = clock()
    next_rss = start

    def stamp(report: FrameReport) -> None:
        nonlocal next_rss
        if report.arrived is not None:
            _, seq, recv_ns = report.arrived
            rows.add(seq, recv_ns, report.animated_ns, report.drawn_ns, report.done_ns)
        if report.done_ns >= next_rss:
            rss.append(((report.done_ns - start) / S, _rss_mb()))
            next_rss = report.done_ns + S

    stop = StopFlag().install()
    cpu0 = _cpu_s()
    with ReceiverLoop.open(config, layout, load_default_avatar(), sinks=[DiscardSink()], clock=clock,
                           on_frame=stamp) as loop:
        _say_ready(args)  # subscribed and able to draw: the parent starts the sender now
        summary = loop.run(lambda: stop.stopped)
        renderer = loop.renderer.ctx.info["GL_RENDERER"]
    wall = (clock() - start) / S
    clocks = loop.session.clocks
    Path(args.stamps).write_text(json.dumps({
        "rows": rows.tolist(), "cpu_fraction": (_cpu_s() - cpu0) / wall, "rss_mb": rss, "gc": gc_spans.tolist(),
        "offset_ns": clocks["b"].offset_ns if "b" in clocks else 0.0,
        "uncertainty_ns": clocks["b"].uncertainty_ns if "b" in clocks else None,
        "dropped": summary["dropped"], "renderer": renderer}))
    return 0


def run_relay(args: argparse.Namespace) -> int:
    """User-space impairment: SUB from the sender, delay + jitter + loss, PUB to the receiver."""
    from gazelink.protocol.transport import Publisher, Tap

    stop = StopFlag().install()  # the parent stops it once the sender is done and the delays have passed
    tap = Tap([args.connect])
    pub = Publisher(args.endpoint)
    _say_ready(args)
    rng = random.Random(7)
    queue: list[tuple[int, int, bytes]] = []
    clock = time.monotonic_ns
    n = 0
    while not stop.stopped:
        for r in tap.poll(timeout_ms=1):
            if rng.random() < args.loss:
                continue
            delay = max(0.0, rng.gauss(args.delay_ms, args.jitter_ms)) * 1e6
            heapq.heappush(queue, (r.recv_ns + int(delay), n, r.data))
            n += 1
        now = clock()
        while queue and queue[0][0] <= now:
            pub.send(heapq.heappop(queue)[2])
    tap.close()
    pub.close()
    return 0


def _say_ready(args: argparse.Namespace) -> None:
    if args.ready:
        Path(args.ready).touch()


def _wait_ready(waiting: dict[Path, subprocess.Popen[bytes]], limit_s: float = 300.0) -> None:
    """Until each process has said it is ready (its file exists): the sender starts only once
    the receiver (and relay) listen, however long their start takes on a loaded machine."""
    t0 = time.monotonic()
    while not all(path.exists() for path in waiting):
        for proc in waiting.values():
            if proc.poll() is not None:
                raise Fatal("a benchmark process failed while starting (see its output above)")
        if time.monotonic() - t0 > limit_s:
            raise Fatal(f"the benchmark processes did not start within {limit_s:g} s")
        time.sleep(0.05)


def _keys(args: argparse.Namespace):
    from gazelink.protocol.transport import CurveKeys

    data = json.loads(Path(args.keys).read_text())
    return CurveKeys(data["public"].encode(), data["secret"].encode())


# ------------------------------------------------------------------ the parent

def _percentiles(values: np.ndarray) -> dict[str, float]:
    if len(values) == 0:
        return {}
    return {k: round(float(np.percentile(values, q)), 3) for k, q in
            (("p50", 50), ("p95", 95), ("p99", 99))} | {"max": round(float(values.max()), 3), "n": int(len(values))}


def analyse(sender: dict, receiver: dict, offset_ns: float = 0.0) -> dict:
    """Join the two processes' stamps by sequence number; durations in ms. `offset_ns`: the
    sender's clock minus the receiver's (0 for two processes on one machine)."""
    sent = {row[0]: row[1:] for row in sender["rows"]}
    offset = offset_ns
    stages: dict[str, list[float]] = {k: [] for k in (*STAGES, "end_to_end", "end_to_end_read_back")}
    for seq, t_recv, t_anim, t_drawn, t_read in receiver["rows"]:
        if seq not in sent:
            continue
        t_frame, t_est, t_enc, t_pub = (t - offset for t in sent[seq])
        for name, a, b in (("estimate", t_frame, t_est), ("encode", t_est, t_enc), ("publish", t_enc, t_pub),
                           ("transport", t_pub, t_recv), ("animate", t_recv, t_anim), ("render", t_anim, t_drawn),
                           ("read_back", t_drawn, t_read), ("end_to_end", t_frame, t_drawn),
                           ("end_to_end_read_back", t_frame, t_read)):
            stages[name].append((b - a) / 1e6)
    return {name: _percentiles(np.asarray(v)) for name, v in stages.items()} | {
        "samples_sent": len(sent), "samples_rendered": len(stages["end_to_end"])}


def _overlap_ms(spans: np.ndarray, a: int, b: int) -> float:
    """How long the (start, end) rows of `spans` (chronological, disjoint) cover [a, b], in ms."""
    if len(spans) == 0:
        return 0.0
    i = int(np.searchsorted(spans[:, 1], a, side="right"))
    total = 0
    while i < len(spans) and spans[i, 0] < b:
        total += min(b, spans[i, 1]) - max(a, spans[i, 0])
        i += 1
    return total / 1e6


def overlaps(sender: dict, receiver: dict) -> dict:
    """Where the tail comes from, per sample (one machine, one clock): each render split by
    whether the sender's between-frame work (mesh refresh, warm-up: `busy`) ran during it, and
    each end to end by whether a garbage collection (either process's) fell inside it; and
    `tail_excess_ms`: over the slowest 5 % of samples end to end, how far each stage ran past its
    own median, on average (which stages the tail is made of)."""
    sent = {row[0]: row[1:] for row in sender["rows"]}
    busy = np.asarray(sender.get("busy", []), np.int64).reshape(-1, 2)
    gcs = [np.asarray(x.get("gc", []), np.int64).reshape(-1, 2) for x in (sender, receiver)]
    render: dict[str, list[float]] = {"sender_busy": [], "sender_quiet": []}
    e2e: dict[str, list[float]] = {"gc_in_path": [], "no_gc": []}
    paths: list[list[int]] = []  # per sample: frame, estimated, published, received, animated, drawn
    for seq, t_recv, t_anim, t_drawn, _ in receiver["rows"]:
        if seq not in sent:
            continue
        t_frame = sent[seq][0]
        paths.append([t_frame, sent[seq][1], sent[seq][3], t_recv, t_anim, t_drawn])
        render["sender_busy" if _overlap_ms(busy, t_recv, t_drawn) > 0.1 else "sender_quiet"].append(
            (t_drawn - t_anim) / 1e6)
        in_path = sum(_overlap_ms(g, t_frame, t_drawn) for g in gcs)
        e2e["gc_in_path" if in_path > 0 else "no_gc"].append((t_drawn - t_frame) / 1e6)
    tail: dict[str, float] = {}
    if paths:
        steps = np.diff(np.asarray(paths, np.int64), axis=1) / 1e6  # estimate, encode+publish, transport, ...
        slow = steps.sum(axis=1) >= np.percentile(steps.sum(axis=1), 95)
        excess = (steps[slow] - np.median(steps, axis=0)).mean(axis=0)
        tail = {name: round(float(v), 3) for name, v in
                zip(("estimate", "encode_publish", "transport", "animate", "render"), excess, strict=True)}
    return {"render_ms": {k: _percentiles(np.asarray(v)) for k, v in render.items()},
            "end_to_end_ms": {k: _percentiles(np.asarray(v)) for k, v in e2e.items()},
            "tail_excess_ms": tail,
            "gc_ms": {name: _percentiles(np.diff(g, axis=1)[:, 0] / 1e6) for name, g in zip(("sender", "receiver"), gcs,
                                                                                             strict=True)},
            "sender_busy_ms": _percentiles(np.diff(busy, axis=1)[:, 0] / 1e6),
            # the estimate's CPU (every thread) beside its wall time (`stages`' estimate)
            "estimate_cpu_ms": _percentiles(np.asarray([c for _, c in sender.get("frame_cpu", [])]) / 1e6)}


def soak_summary(joined: list[tuple[int, float]], rss_sender: list, rss_receiver: list) -> dict:
    """End-to-end p99 per minute and resident memory at start and end, for the soak verdict."""
    t0 = joined[0][0]
    minutes: dict[int, list[float]] = {}
    for t, v in joined:
        minutes.setdefault(int((t - t0) // (60 * S)), []).append(v)
    p99 = {m: float(np.percentile(v, 99)) for m, v in sorted(minutes.items()) if len(v) > 100}
    first, last = min(p99), max(p99)

    def growth(samples: list) -> dict[str, float]:
        later = [m for t, m in samples if t >= 30]  # after warm-up
        return {"after_30s": round(later[0], 1), "end": round(later[-1], 1)} if later else {}

    return {"p99_by_minute_ms": {str(k): round(v, 3) for k, v in p99.items()},
            "p99_first_minute_ms": round(p99[first], 3), "p99_last_minute_ms": round(p99[last], 3),
            "rss_mb": {"sender": growth(rss_sender), "receiver": growth(rss_receiver)}}


def plot(result: dict, e2e: np.ndarray, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    ax1.hist(e2e, bins=60, color="#3b6ea5")
    for q, style in ((50, "--"), (99, ":")):
        ax1.axvline(np.percentile(e2e, q), color="k", linestyle=style, label=f"p{q} {np.percentile(e2e, q):.2f} ms")
    ax1.axvline(15, color="#c0392b", label="goal p99 15 ms")
    ax1.set_xlabel("frame available → frame rendered (ms)")
    ax1.set_ylabel("samples")
    ax1.set_title("software-added latency")
    ax1.legend()
    bottoms = {"p50": 0.0, "p99": 0.0}
    colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#7f7f7f"]
    for stage, color in zip(STAGES, colors, strict=True):
        vals = [result["stages"][stage].get(q, 0.0) for q in ("p50", "p99")]
        ax2.bar(["p50", "p99"], vals, bottom=[bottoms["p50"], bottoms["p99"]], label=stage, color=color)
        bottoms = {"p50": bottoms["p50"] + vals[0], "p99": bottoms["p99"] + vals[1]}
    ax2.set_ylabel("ms (stages stacked; p99 bar stacks per-stage p99s)")
    ax2.set_title("per stage")
    ax2.legend(fontsize=8)
    m = result["machine"]
    vector = " ".join(v for v in m["vector"] if v in ("avx2", "avx512f", "avx512_bf16", "amx_bf16")) or "no AVX2"
    fig.suptitle(f"gazelink latency — {result['settings']}\n{m['cpu']}, {m['cpus']} CPUs, {vector}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _free_port() -> int:
    """A loopback port free now, for an endpoint the receiver dials before its peer exists: the
    receiver starts (and is ready) first, so the sender's first frame is measured, and dials the
    sender's publisher, its clock and the relay before they bind. Another process may take the
    port in between; the peer then stops with "cannot bind ... in use", and the bench says so."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink bench latency", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--role", choices=("parent", "sender", "receiver", "relay"), default="parent",
                   help=argparse.SUPPRESS)
    p.add_argument("--video", default=None, help="640×480 input video (default: a rendered avatar clip)")
    p.add_argument("--transport", choices=("tcp", "ipc"), default="tcp")
    p.add_argument("--backend", default="auto", help="the sender's inference engine: auto, onnxruntime, openvino")
    p.add_argument("--precision", choices=("int8", "f32", "bf16"), default="int8",
                   help="OpenVINO inference precision (int8: the default, as gazelink send; bf16: faster on "
                        "AVX-512 BF16 CPUs, slightly noisier irises)")
    p.add_argument("--iris-threads", default=None, metavar="N",
                   help="the sender's iris-model threads (default: as gazelink send: 2 where two CPUs are free)")
    p.add_argument("--warm-up-ms", default=None, metavar="MS",
                   help="the sender's iris-model warm-up lead before each frame (default: as gazelink send; 0: off)")
    p.add_argument("--idle-split", type=number(0.0, 0.99), default=None, metavar="F",
                   help="how far through the wait for its next frame the sender does its work ahead (the face "
                        "mesh's refresh; default: as gazelink send, half-way; 0: at once, the way before session 10)")
    p.add_argument("--rate", type=number(1.0, 1000.0), default=30.0, help="input frames per second")
    p.add_argument("--duration", type=number(above=0.0, hi=MAX_SECONDS), default=20.0, help="seconds")
    p.add_argument("--curve", action="store_true", help="encrypt with ZeroMQ CURVE")
    p.add_argument("--delay-ms", type=number(0.0, 10_000.0), default=0.0, help="network delay to add")
    p.add_argument("--jitter-ms", type=number(0.0, 10_000.0), default=0.0)
    p.add_argument("--loss", type=number(0.0, 1.0), default=0.0, help="fraction of messages to drop (0..1)")
    p.add_argument("--soak", type=number(0.0, MAX_SECONDS / 60), default=0.0, metavar="MINUTES",
                   help="soak mode: run this many minutes at 60 Hz and compare the first and last minute")
    p.add_argument("--width", type=whole(16, 7680), default=1280)
    p.add_argument("--height", type=whole(16, 4320), default=720)
    p.add_argument("--out", default="bench/results/latency", help="folder for JSON and PNG")
    p.add_argument("--endpoint", help=argparse.SUPPRESS)
    p.add_argument("--connect", help=argparse.SUPPRESS)
    p.add_argument("--clock-endpoint", help=argparse.SUPPRESS)
    p.add_argument("--clock-connect", help=argparse.SUPPRESS)
    p.add_argument("--stamps", help=argparse.SUPPRESS)
    p.add_argument("--ready", help=argparse.SUPPRESS)
    p.add_argument("--keys", help=argparse.SUPPRESS)
    return p


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.role == "sender":
        return run_sender(args)
    if args.role == "receiver":
        return run_receiver(args)
    if args.role == "relay":
        return run_relay(args)
    if args.soak:
        args.rate, args.duration = 60.0, args.soak * 60.0
    if not 1 <= args.rate <= 240 or not 1 <= args.duration <= 3600 or not 0 <= args.loss < 1:
        raise Fatal("--rate 1..240, --duration 1..3600 s (--soak up to 60 min), --loss 0..1")
    if not (16 <= args.width <= 7680 and 16 <= args.height <= 4320):  # checked here, not by a failed child
        raise Fatal(f"--width/--height {args.width}x{args.height}: expected 16..7680 x 16..4320 pixels")
    from gazelink.commands.send import DEFAULT_WARM_UP_MS, iris_threads, warm_up_ms

    if args.iris_threads is not None:
        iris_threads(args.iris_threads)  # a bad count is one line here, not a failed child
    if args.warm_up_ms is None:
        args.warm_up_ms = str(DEFAULT_WARM_UP_MS)
    warm_up_ms(args.warm_up_ms)
    out = Path(args.out)
    output_folder(out)
    print(f"bench: writing latency.json, latency.png and index.html into {out}/", flush=True)
    work = Path(tempfile.mkdtemp(prefix="gazelink-bench-"))
    try:
        return _measure(args, out, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)  # the clip, stamps and keys: the results are in --out


def _measure(args: argparse.Namespace, out: Path, work: Path) -> int:
    """Run the processes in `work` and write the results into `out`."""
    video = Path(args.video) if args.video else None
    if video is None:
        print("bench: rendering a 640×480 test clip of the avatar ...", flush=True)
        video = make_clip(work / "clip.mkv")
    elif not video.exists():
        raise Fatal(f"{video}: no such video")
    impaired = args.delay_ms > 0 or args.jitter_ms > 0 or args.loss > 0
    impairment = "user-space relay"
    if impaired:
        print("bench: impairing in a user-space relay between sender and receiver (a benchmark never "
              "changes the host's own network, so no netem)", flush=True)
    if args.transport == "ipc":
        pub, recv_side = f"ipc://{work}/gaze.sock", f"ipc://{work}/gaze-relay.sock"
    else:
        port = _free_port()
        pub, recv_side = f"tcp://127.0.0.1:{port}", f"tcp://127.0.0.1:{_free_port()}"
    clock_ep = f"tcp://127.0.0.1:{_free_port()}"
    keys_file = work / "keys.json"
    if args.curve:
        from gazelink.protocol.transport import curve_keypair

        k = curve_keypair()
        keys_file.write_text(json.dumps({"public": k.public.decode(), "secret": k.secret.decode()}))
    py = [sys.executable, "-m", "gazelink", "bench", "latency"]
    common = ["--duration", str(args.duration), "--keys", str(keys_file), "--backend", args.backend,
              "--precision", args.precision] + (["--curve"] if args.curve else []) \
        + (["--iris-threads", str(args.iris_threads)] if args.iris_threads else []) \
        + ["--warm-up-ms", str(args.warm_up_ms)]
    procs = []
    receiver_connect = recv_side if impaired else pub
    ready: dict[Path, subprocess.Popen[bytes]] = {}
    procs.append(subprocess.Popen(py + ["--role", "receiver", "--connect", receiver_connect,
                                        "--clock-connect", clock_ep,
                                        "--stamps", str(work / "receiver.json"), "--width", str(args.width),
                                        "--height", str(args.height), "--ready", str(work / "receiver.ready")]
                                  + common))
    ready[work / "receiver.ready"] = procs[-1]
    if impaired:
        procs.append(subprocess.Popen(py + ["--role", "relay", "--connect", pub, "--endpoint", recv_side,
                                            "--delay-ms", str(args.delay_ms), "--jitter-ms", str(args.jitter_ms),
                                            "--loss", str(args.loss), "--duration", str(args.duration),
                                            "--ready", str(work / "relay.ready")]))
        ready[work / "relay.ready"] = procs[-1]
    try:
        _wait_ready(ready)
    except Fatal:
        for p in procs:
            p.kill()
        raise
    procs.append(subprocess.Popen(py + ["--role", "sender", "--video", str(video), "--endpoint", pub,
                                        "--clock-endpoint", clock_ep, "--rate", str(args.rate),
                                        "--stamps", str(work / "sender.json")] + common
                                  + ([] if args.idle_split is None else ["--idle-split", str(args.idle_split)])))
    sender_proc = procs[-1]
    t0 = time.monotonic()
    while sender_proc.poll() is None and all(p.poll() is None for p in procs[:-1]):
        time.sleep(1.0)
        print(f"bench: {min(time.monotonic() - t0, args.duration):5.0f} / {args.duration:.0f} s", flush=True)
        if time.monotonic() - t0 > args.duration + 120:
            for p in procs:
                p.kill()
            raise Fatal("the benchmark processes did not finish")
    # the sender is done: let what the relay still holds come out (its longest delay), then stop
    # the relay and after it the receiver, which write their results as they end
    drain_s = (args.delay_ms + 4 * args.jitter_ms) / 1000 + 0.25 if impaired else 0.25
    time.sleep(drain_s)
    for p in reversed(procs[:-1]):  # the relay (if any) first, then the receiver
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    if any(p.returncode != 0 for p in procs):
        raise Fatal("a benchmark process failed (see its output above)")
    sender = json.loads((work / "sender.json").read_text())
    receiver = json.loads((work / "receiver.json").read_text())
    stages = analyse(sender, receiver)
    sample = bytes(0)
    from gazelink.protocol import codec
    from gazelink.protocol.messages import GazeState, TrackingState

    sample = codec.encode_frame("b", GazeState((0.1, 1.2, -0.35), 1.0, 1.0, 0.9, TrackingState.FIXATION, "a", 7), 1, 1)
    settings = (f"{args.transport}, {args.rate:g} Hz, {args.width}×{args.height}, "
                f"curve {'on' if args.curve else 'off'}, "
                f"estimator {args.backend}/{args.precision}, iris threads {sender.get('iris_threads', '?')}, "
                f"warm-up {sender.get('warm_up_ms', 0):g} ms, idle split {sender.get('idle_split', '?')}"
                + (f", {impairment}: delay {args.delay_ms} ms jitter {args.jitter_ms} ms loss {args.loss}"
                   if impaired else ""))
    result = {
        "settings": settings,
        "machine": machine.describe(),
        "renderer": receiver.get("renderer"),
        "stages": {k: v for k, v in stages.items() if isinstance(v, dict)},
        "samples_sent": stages["samples_sent"], "samples_rendered": stages["samples_rendered"],
        "cpu_fraction": {"sender": round(sender["cpu_fraction"], 3), "receiver": round(receiver["cpu_fraction"], 3)},
        "rss_mb": {"sender": sender["rss_mb"], "receiver": receiver["rss_mb"]},
        "clock_offset_ns": receiver.get("offset_ns"), "clock_uncertainty_ns": receiver.get("uncertainty_ns"),
        "wire_bytes_per_gaze_sample": len(sample),
        "bytes_per_second_per_participant": round(len(sample) * args.rate),
        "dropped": receiver.get("dropped"),
        "overlaps": overlaps(sender, receiver),
    }
    sent = {row[0]: row[1] for row in sender["rows"]}
    joined = [(sent[r[0]], (r[3] - sent[r[0]]) / 1e6)  # one machine, one clock (see analyse)
              for r in receiver["rows"] if r[0] in sent]
    e2e = np.asarray([v for _, v in joined])
    # the share over the goal: on a shared machine a steadier figure than the p99, which a few
    # bursts of other jobs set
    result["end_to_end_over_15ms"] = round(float((e2e > 15.0).mean()), 4) if len(e2e) else None
    if args.duration >= 120 and joined:
        result["soak"] = soak_summary(joined, sender["rss_mb"], receiver["rss_mb"])
    (out / "latency.json").write_text(json.dumps(result, indent=2))
    if len(e2e):
        plot(result, e2e, out / "latency.png")
    print(f"bench latency ({settings}):")
    for stage in (*STAGES, "end_to_end", "end_to_end_read_back"):
        st = result["stages"].get(stage) or {}
        print(f"  {stage:20s} p50 {st.get('p50', float('nan')):7.3f}  p95 {st.get('p95', float('nan')):7.3f}  "
              f"p99 {st.get('p99', float('nan')):7.3f}  max {st.get('max', float('nan')):7.3f} ms")
    if result["end_to_end_over_15ms"] is not None:
        print(f"  end to end over 15 ms: {result['end_to_end_over_15ms']:.1%} of the samples")
    print(f"  rendered {result['samples_rendered']} of {result['samples_sent']} samples; "
          f"CPU sender {result['cpu_fraction']['sender']:.0%} receiver {result['cpu_fraction']['receiver']:.0%}; "
          f"{result['wire_bytes_per_gaze_sample']} B per gaze sample")
    ov = result["overlaps"]
    print("  the slowest 5 %, each stage past its median: "
          + ", ".join(f"{k} {v:+.2f}" for k, v in ov["tail_excess_ms"].items()) + " ms")
    cpu = ov["estimate_cpu_ms"]
    print(f"  estimate CPU (all threads) p50 {cpu.get('p50', float('nan')):.2f} p99 {cpu.get('p99', float('nan')):.2f}"
          f" ms; split by what ran beside:")
    for name, split in (("render", ov["render_ms"]), ("end_to_end", ov["end_to_end_ms"])):
        print(f"  {name:10s} " + "; ".join(f"{k} n {v.get('n', 0)} p50 {v.get('p50', float('nan')):.2f} "
                                           f"p99 {v.get('p99', float('nan')):.2f}" for k, v in split.items()))
    if "soak" in result:
        sk = result["soak"]
        print(f"  soak: p99 first minute {sk['p99_first_minute_ms']:.2f} ms, last minute "
              f"{sk['p99_last_minute_ms']:.2f} ms; "
              f"RSS sender {sk['rss_mb']['sender']} receiver {sk['rss_mb']['receiver']}")
    print(f"  wrote {out / 'latency.json'} and {out / 'latency.png'}")
    print(f"  report: {report_pages.bench_latency_page(out)}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv)
