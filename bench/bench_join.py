"""Two `gazelink join` sites across network namespaces: camera frame at a → frame rendered at b,
per stage, CURVE on and off; each join process's CPU; and how soon a restarted site is back.

    sudo .venv/bin/python bench/bench_join.py [--reps 3] [--seconds 10] [--view 640x360x4 ...]
        [--a-args NAME=ARGS ...] [--pin | --no-pin] [--priority normal|high] [--restarts 6] [--out DIR]

Sites a and b, each in a network namespace of its own on a private Ethernet
(tests/support/netns.py), each listening and dialling the other, run `gazelink join` itself:
a estimates from a 640×480 clip of its participant (our avatar through the simulated webcam,
played in real time, frame-exact: each frame stamped when it is due, as a camera stamps it, so
an estimator that cannot keep up shows as a growing `estimate`), b is a scripted participant;
both draw headless at join's defaults (640×360, 30 fps, 4× MSAA) into an MP4, b also as soon as
a's gaze sample arrives (`--on-arrival`), so no tick wait is counted.
Each join writes its per-stage stamps with `--stats` (gazelink/site_stamps.py); the namespaces
share CLOCK_MONOTONIC, so a's and b's stamps compare directly. Joined by sequence number:

    capture → estimate → encode → send (publish, ZeroMQ, CURVE, veth) → arrival → animate
    → render (GL finish) → done (read back, written to the MP4)

Two real machines each have their own cores; on one box `--pin` (the default where there are
two CPUs or more) gives each namespace's join a core of its own (`taskset`: a on the first CPU
this bench may use, b on the second), and the thread counts follow from that one core: the
iris model's lanes and OpenVINO's threads from the affinity (sender.inference.parallel_threads),
llvmpipe from the CPUs Mesa may use (it then rasterises on the calling thread), FFmpeg's
decoder likewise. Each "machine" then has one core: harsher than a real one. On a box other
users load, `--priority high` runs each join in a scheduling group of its own at nice -20 (see
PRIORITIES), a stand-in for a core nobody else uses. Every join's threads are sampled from
/proc/PID/task/*/stat from 1 s after a's loops start (its `listening:` line) until a ends, so
`steady_cpu` is each
join's cores per thread group (main: the receive loop, GL, MP4; other Python threads: the send
loop and the estimator's workers; llvmpipe-*; ZMQbg/*; av:*) over the measured span, start-up
left out; the machine's whole CPU use over each run (/proc/stat) says how loaded it was.
Several `--view`s, and `--a-args` variants of a's join (other options for a alone, e.g.
`nowarm=--warm-up-ms 0`), run interleaved with CURVE on and off.

`end_to_end` is capture → rendered: what software adds between a camera and a display (a's
estimator, both processes, the kernel's veth hop). The first second of each run is left out
(both processes warming up). CURVE on and off (`--insecure`) are interleaved `--reps` times, so
other users' load hits both alike. CPU is each join process's user+system time (wait4) over
its wall time, start-up (GL, models) included.

Restarts (CURVE on): a runs throughout; b is killed (SIGKILL) once, then started `--restarts`
times, each run lasting `--restart-seconds` and starting 2 s after the previous one ended (so a
sees a silence). Per restart, from a's and b's stats: b started (process spawned) → back at a
(the first frame from it arrived), b listening → a's link to it connected (the reconnect
backoff and the CURVE handshake, whose ZAP check runs in a Python thread of b, so it waits for
b's start-up to let go of the interpreter), and b listening → back. Results: DIR/latency.json,
DIR/restarts.json and DIR/join.png.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gazelink import machine  # noqa: E402
from gazelink.commands.bench_latency import make_clip  # noqa: E402
from gazelink.keys import KeyStore, TrustedPeer  # noqa: E402
from gazelink.protocol.transport import RECONNECT_MAX_MS, RECONNECT_MS  # noqa: E402
from tests.support.netns import Lan, Machine, Output  # noqa: E402

#: Consecutive stages of the causal chain; `send` is encoded → arrived: the publish calls, ZeroMQ's
#: I/O threads, CURVE, the veth hop. (`published`, stamped when the send calls have returned, can
#: come after the arrival, so it is no boundary: `publish_call` reports it on its own.)
STAGES = ("estimate", "encode", "send", "animate", "render", "done")
WARM_UP_NS = 1_000_000_000


def introduce(tmp: Path, sites: dict[str, str]) -> dict[str, str]:
    stores = {s: KeyStore(tmp / f"config-{s}") for s in sites}
    for site in sites:
        for other, address in sites.items():
            if other != site:
                stores[site].trust(TrustedPeer(other, stores[other].keys().public, address))
    return {s: str(store.directory) for s, store in stores.items()}


def finish(out: Output, started: float) -> tuple[int, float]:
    """Wait for the process; its exit code and CPU fraction (user+system over wall)."""
    _, status, usage = os.wait4(out.proc.pid, 0)
    wall = time.monotonic() - started
    out.proc.returncode = os.waitstatus_to_exitcode(status)
    out.finish()
    return out.proc.returncode, (usage.ru_utime + usage.ru_stime) / wall


def join(m: Machine, site: str, other: Machine, other_site: str, cfg: str, *extra: str) -> list[str]:
    return ["join", "--site", site, "--listen", m.endpoint(5551), "--peer", f"{other_site}={other.endpoint(5551)}",
            "--config-dir", cfg, *extra]


#: --priority: how a join's process is run among other users' processes. "high": a session of
#: its own (so, with the kernel's autogroups, a scheduling group of its own: nice alone acts only
#: within a group) at autogroup nice -20 and nice -20, CFS's heaviest weight (~88x a nice-0
#: group's share where they contend for the core); a loaded box's stand-in for a core of its own.
PRIORITIES = {"normal": [],
              "high": ["setsid", "sh", "-c", 'echo -20 > /proc/self/autogroup && exec nice -n -20 "$@"', "sh"]}


def start_join(m: Machine, cpu: int | None, priority: str, args: list[str]) -> Output:
    """`gazelink join ARGS` inside `m`, on CPU `cpu` alone (taskset) unless None, at `priority`."""
    pin = ["taskset", "-c", str(cpu)] if cpu is not None else []
    return m.start([*PRIORITIES[priority], *pin, sys.executable, "-m", "gazelink", *args])


def thread_ticks(pid: int) -> dict[int, tuple[str, int]]:
    """Each thread of `pid`: its name and its user+system clock ticks so far."""
    out = {}
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue  # a thread that ended meanwhile
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()
        out[int(task.name)] = (name, int(fields[11]) + int(fields[12]))
    return out


def machine_busy() -> tuple[int, int]:
    """The whole machine's busy and total clock ticks so far (/proc/stat), every user's."""
    cpu = [int(v) for v in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    idle = cpu[3] + cpu[4]
    return sum(cpu) - idle, sum(cpu)


class ThreadSampler:
    """Samples a process's threads every `period_s` from `start()` until `stop()` or its end:
    the span runs from the first snapshot to the last, each thread counted to its last sample."""

    def __init__(self, pid: int, period_s: float = 0.25) -> None:
        self.pid = pid
        self.period_s = period_s
        self.first: tuple[float, dict[int, tuple[str, int]]] | None = None
        self.last_s: float | None = None
        #: each thread's newest sample (a thread that ended before the process keeps its last)
        self.latest: dict[int, tuple[str, int]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            snap = (time.monotonic(), thread_ticks(self.pid))
            if not snap[1]:
                return  # the process is gone
            self.first = self.first or snap
            self.last_s = snap[0]
            self.latest |= snap[1]
            self._stop.wait(self.period_s)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def cores(self) -> dict[str, float]:
        """Cores per thread group over the sampled span (main is the thread whose id is the pid)."""
        if self.first is None or self.last_s is None or self.last_s <= self.first[0]:
            return {}
        hz = os.sysconf("SC_CLK_TCK")
        span = self.last_s - self.first[0]
        groups: dict[str, float] = defaultdict(float)
        for tid, (name, ticks) in self.latest.items():
            before = self.first[1].get(tid, (name, 0))[1]
            group = ("main" if tid == self.pid else "other python" if name == "python"
                     else name.rstrip("0123456789").rstrip("-/"))
            groups[group] += (ticks - before) / hz / span
        return {"total": round(sum(groups.values()), 3), "span_s": round(span, 2),
                "threads": sorted({name for name, _ in self.latest.values()})} | {
                    k: round(v, 3) for k, v in sorted(groups.items(), key=lambda kv: -kv[1])}


def stage_rows(sender: dict, receiver: dict, site: str) -> dict[str, list[float]]:
    """Durations (ms) per stage of `site`'s gaze samples drawn at the other site."""
    sent = {row[0]: row[1:] for row in sender["stamps"]["sent"]["rows"]}
    out: dict[str, list[float]] = {k: [] for k in (*STAGES, "end_to_end", "publish_call")}
    first = None
    for who, seq, arrived, animated, rendered, done in receiver["stamps"]["drawn"]["rows"]:
        if who != site or seq not in sent:
            continue
        capture, estimated, encoded, published = sent[seq]
        first = capture if first is None else first
        if capture - first < WARM_UP_NS:
            continue
        points = (capture, estimated, encoded, arrived, animated, rendered, done)
        for name, a, b in zip(STAGES, points, points[1:], strict=False):
            out[name].append((b - a) / 1e6)
        out["end_to_end"].append((rendered - capture) / 1e6)
        out["publish_call"].append((published - encoded) / 1e6)
    return out


def percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    a = np.asarray(values)
    return {"p50": round(float(np.percentile(a, 50)), 3), "p99": round(float(np.percentile(a, 99)), 3),
            "max": round(float(a.max()), 3), "n": len(a)}


def latency_run(machines: dict[str, Machine], cfg: dict[str, str], tmp: Path, clip: Path, *, curve: bool,
                seconds: float, tag: str, view: list[str],
                cpus: dict[str, int | None], priority: str,
                a_extra: list[str]) -> tuple[dict, dict[str, list[float]]]:
    a, b = machines["a"], machines["b"]
    security = [] if curve else ["--insecure"]
    common = [*security, *view, "--force"]
    busy0 = machine_busy()
    t_b = time.monotonic()
    # b runs until a is done (stopped then), however long a takes to start; b, where a's frames
    # are measured, draws on their arrival too; a draws on its ticks only (its CPU goes to the
    # estimator)
    run_b = start_join(b, cpus["b"], priority,
                       join(b, "b", a, "a", cfg["b"], "--synthetic", "--on-arrival", *common,
                            "--out-video", str(tmp / f"{tag}-b.mp4"), "--stats", str(tmp / f"{tag}-b.json")))
    run_b.wait_for("listening: ")
    t_a = time.monotonic()
    run_a = start_join(a, cpus["a"], priority,
                       join(a, "a", b, "b", cfg["a"], "--video", str(clip), *common, *a_extra, "--duration",
                            str(seconds),
                            "--out-video", str(tmp / f"{tag}-a.mp4"), "--stats", str(tmp / f"{tag}-a.json")))
    run_a.wait_for("listening: ")  # a's models are loaded and its loops about to run
    time.sleep(WARM_UP_NS / 1e9)  # the span the stages leave out too
    samplers = {"a": ThreadSampler(run_a.proc.pid), "b": ThreadSampler(run_b.proc.pid)}
    for sampler in samplers.values():
        sampler.start()
    rc_a, cpu_a = finish(run_a, t_a)
    samplers["a"].stop()
    samplers["b"].stop()  # b's span: a's, while a's frames came
    run_b.proc.send_signal(signal.SIGTERM)
    rc_b, cpu_b = finish(run_b, t_b)
    busy1 = machine_busy()
    if rc_a or rc_b:
        raise SystemExit(f"run {tag} failed:\n{run_a.text}\n{run_b.text}")
    stats = {s: json.loads((tmp / f"{tag}-{s}.json").read_text()) for s in "ab"}
    a_to_b = stage_rows(stats["a"], stats["b"], "a")
    b_to_a = stage_rows(stats["b"], stats["a"], "b")
    ncpu = os.cpu_count() or 1
    result = {
        "curve": curve, "view": "x".join(view[1::2][:3]), "curve_reported": [stats[s]["curve"] for s in "ab"],
        "pinned": cpus, "priority": priority,
        "a_to_b": {k: percentiles(v) for k, v in a_to_b.items()},
        "b_to_a": {k: percentiles(v) for k, v in b_to_a.items()},
        "frames_estimated_at_a": stats["a"]["sender"].get("frames"),
        "lost_frames_at_a": stats["a"]["sender"].get("lost_frames"),
        "gaze_sent": {s: stats[s]["sender"]["sent"].get("gaze", 0) for s in "ab"},
        "gaze_received": {s: stats[s]["receiver"]["received"].get("gaze", 0) for s in "ab"},
        "dropped": {s: stats[s]["receiver"]["dropped_total"] for s in "ab"},
        "clock_offset_ns": {s: stats[s]["receiver"]["clock_offset_ns"] for s in "ab"},
        "cpu_fraction": {"a": round(cpu_a, 3), "b": round(cpu_b, 3)},
        "steady_cpu": {s: samplers[s].cores() for s in "ab"},
        # every user's CPU over the run, in cores of the whole machine: ours and the others' load
        "machine_busy_cores": round((busy1[0] - busy0[0]) / max(1, busy1[1] - busy0[1]) * ncpu, 2),
        "load_average": os.getloadavg(),
        "frames_rendered": {s: stats[s]["receiver"]["rendered"] for s in "ab"},
        "ticks": {s: stats[s]["receiver"]["frames"] for s in "ab"},
        "render_ms": {s: stats[s]["receiver"]["render_ms"] for s in "ab"},
        "rendered_on_arrival_at_b": stats["b"]["receiver"]["rendered_on_arrival"],
    }
    return result, a_to_b


def restarts(machines: dict[str, Machine], cfg: dict[str, str], tmp: Path, *, count: int,
             seconds: float) -> dict:
    a, b = machines["a"], machines["b"]
    # a small view (as the tests draw): the figure is the reconnection, not the rendering
    render = ["--synthetic", "--force", "--width", "160", "--height", "90", "--fps", "20", "--samples", "0"]
    run_a = a.gazelink(*join(a, "a", b, "b", cfg["a"], *render, "--out-video", str(tmp / "r-a.mp4"),
                             "--stats", str(tmp / "r-a.json")))
    first = b.gazelink(*join(b, "b", a, "a", cfg["b"], *render, "--out-video", str(tmp / "r-b0.mp4")))
    run_a.wait_for("site b joined")
    first.proc.send_signal(signal.SIGKILL)  # a crash: no goodbye
    first.finish()
    first.proc.wait()
    spawned = []
    for i in range(1, count + 1):
        time.sleep(2.0)  # a silence a notices (the session counts a return after 1.5 s)
        spawned.append(time.monotonic_ns())
        run_b = b.gazelink(*join(b, "b", a, "a", cfg["b"], *render, "--duration", str(seconds),
                                 "--out-video", str(tmp / f"r-b{i}.mp4"), "--stats", str(tmp / f"r-b{i}.json")))
        rc, _ = finish(run_b, time.monotonic())
        if rc:
            raise SystemExit(f"restart {i} failed:\n{run_b.text}")
    run_a.proc.send_signal(signal.SIGTERM)
    rc, _ = finish(run_a, time.monotonic())
    if rc:
        raise SystemExit(f"site a failed:\n{run_a.text}")
    stats_a = json.loads((tmp / "r-a.json").read_text())
    got = stats_a["receiver"]
    link = stats_a["links"][b.endpoint(5551)]
    backs = [r for r in got["resumed"] if r["site"] == "b"]
    connects = link["connected_at_ns"]
    listening = [json.loads((tmp / f"r-b{i}.json").read_text())["listening_ns"] for i in range(1, count + 1)]
    # each restart's own events: the first link up and the first return after it was listening
    # (a loaded b that stalls 1.5 s mid-run makes another "return" later: not the restart's)
    chosen = [(next(c for c in connects if c >= t), next(r for r in backs if r["back_ns"] >= t)) for t in listening]
    rows = []
    for i, (spawn, t_listen, (connected, back)) in enumerate(zip(spawned, listening, chosen, strict=True), start=1):
        b_stats = json.loads((tmp / f"r-b{i}.json").read_text())
        after = got["blink_events_by_site"]["b"] if i == count else chosen[i][1]["blink_events_before"]
        rows.append({"spawn_to_back_ms": round((back["back_ns"] - spawn) / 1e6, 1),
                     "listening_to_link_up_ms": round((connected - t_listen) / 1e6, 1),
                     "listening_to_back_ms": round((back["back_ns"] - t_listen) / 1e6, 1),
                     "blinks_sent": b_stats["sender"]["blink_events"],
                     "blinks_counted_at_a": after - back["blink_events_before"]})
    summary = {k: percentiles([r[k] for r in rows]) for k in ("spawn_to_back_ms", "listening_to_link_up_ms",
                                                               "listening_to_back_ms")}
    return {"restarts": rows, "summary": summary, "missed_blinks_at_a": got["missed_blinks"],
            "blinks_counted_right": all(r["blinks_sent"] == r["blinks_counted_at_a"] for r in rows),
            "backoff_ms": {"first": RECONNECT_MS, "cap": RECONNECT_MAX_MS}}


def plot(latency: dict, samples: dict[tuple[str, bool], list[float]], restart: dict | None, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 5 if restart else 4, figsize=(23 if restart else 19, 4.8))
    colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#7f7f7f"]
    groups = list(samples)
    ax = axes[0]
    labels = []
    for x, (view, curve) in enumerate(groups):
        runs = [r for r in latency["runs"] if r["curve"] == curve and r["view"] == view]
        for q_i, q in enumerate(("p50", "p99")):
            bottom = 0.0
            for stage, color in zip(STAGES, colors, strict=True):
                v = float(np.median([r["a_to_b"][stage].get(q, 0.0) for r in runs]))
                ax.bar(x * 2 + q_i, v, bottom=bottom, color=color, label=stage if x == 0 and q_i == 0 else None)
                bottom += v
            labels.append(f"{q}\n{view}\nCURVE {'on' if curve else 'off'}")
    ax.set_xticks(range(len(labels)), labels, fontsize=6)
    ax.set_ylabel("ms (median over reps; p99 bars stack per-stage p99s)")
    ax.set_title("a → b per stage")
    ax.legend(fontsize=7)
    ax = axes[1]
    for (view, curve), values in samples.items():
        ax.hist(values, bins=60, alpha=0.5, histtype="step", lw=1.5,
                label=f"{view} CURVE {'on' if curve else 'off'}")
    ax.axvline(15, color="#c0392b", label="goal p99 15 ms")
    ax.set_xlabel("camera frame at a → frame rendered at b (ms)")
    ax.set_ylabel("samples (all reps)")
    ax.legend(fontsize=7)
    ax = axes[2]
    for x, (view, curve) in enumerate(groups):
        runs = [r for r in latency["runs"] if r["curve"] == curve and r["view"] == view]
        for q, color in (("p50", "#2ca02c"), ("p99", "#d62728")):
            ys = [r["a_to_b"]["end_to_end"].get(q, np.nan) for r in runs]
            ax.plot([x + 0.1 * i for i in range(len(ys))], ys, "o", color=color, label=q if x == 0 else None)
    ax.axhline(15, color="#c0392b", lw=0.8)
    ax.set_xticks(range(len(groups)), [f"{v}\nCURVE {'on' if c else 'off'}" for v, c in groups], fontsize=7)
    ax.set_ylabel("end to end, ms (each rep)")
    ax.set_title("spread over reps")
    ax.legend(fontsize=8)
    ax = axes[3]
    parts = ("main", "other python", "llvmpipe", "ZMQbg/IO", "av:ffv1:df")
    for x, (view, curve) in enumerate(groups):
        runs = [r for r in latency["runs"] if r["curve"] == curve and r["view"] == view]
        for s_i, site in enumerate("ab"):
            bottom = 0.0
            for part, color in zip(parts, colors, strict=False):
                v = float(np.median([r["steady_cpu"][site].get(part, 0.0) for r in runs]))
                ax.bar(x * 2 + s_i, v, bottom=bottom, color=color, label=part if x == 0 and s_i == 0 else None)
                bottom += v
    ax.axhline(1.0, color="#c0392b", lw=0.8, label="one core")
    ax.set_xticks(range(2 * len(groups)), [f"{site}\n{v}\n{'on' if c else 'off'}" for v, c in groups
                                           for site in "ab"], fontsize=6)
    ax.set_ylabel("cores, steady (median over reps)")
    ax.set_title("each join's CPU by thread")
    ax.legend(fontsize=7)
    if restart:
        restart_panel(axes[4], restart)
    m = latency["machine"]
    fig.suptitle(f"gazelink join across network namespaces, {latency['pinning']} — {m['cpu']}, {m['cpus']} CPUs; "
                 f"load average {latency['load_average_at_start'][0]:.1f} → {latency['load_average'][0]:.1f}, "
                 f"machine busy {latency['machine_busy_cores']} cores (every user's, median over runs)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_restarts(restart: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    restart_panel(ax, restart)
    m = restart["machine"]
    fig.suptitle(f"{m['cpu']}, {m['cpus']} CPUs, load average {restart['load_average'][0]:.1f} (loaded)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def restart_panel(ax, restart: dict) -> None:
    """The restarts' three times, one dot per restart, against 1 s."""
    keys = ("spawn_to_back_ms", "listening_to_back_ms", "listening_to_link_up_ms")
    for i, k in enumerate(keys):
        ys = [r[k] for r in restart["restarts"]]
        ax.plot([i] * len(ys), ys, "o", alpha=0.7)
    ax.axhline(1000, color="#c0392b", lw=0.8, label="1 s")
    ax.set_xticks(range(3), ["spawned\n→ back", "listening\n→ back", "listening\n→ link up"], fontsize=8)
    ax.set_ylabel("ms")
    ax.set_title(f"b restarted {len(restart['restarts'])}× (backoff {RECONNECT_MS}→{RECONNECT_MAX_MS} ms)")
    ax.legend(fontsize=8)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--clip-fps", type=float, default=30.0, help="a's camera rate (the clip's frame rate)")
    p.add_argument("--view", action="append", metavar="WxHxMSAA",
                   help="both joins' view: width, height, MSAA samples or auto (default join's own, 640x360xauto); "
                        "repeat it to interleave several")
    p.add_argument("--a-args", action="append", metavar="NAME=ARGS",
                   help="a variant of site a's join: NAME and the extra options it gets (e.g. "
                        "'nowarm=--warm-up-ms 0'); repeat it to interleave several (default: join as it is)")
    p.add_argument("--pin", action=argparse.BooleanOptionalAction, default=None,
                   help="each join on a CPU of its own (default: where this bench may use two or more)")
    p.add_argument("--priority", choices=sorted(PRIORITIES), default="normal",
                   help="high: each join in a scheduling group of its own at nice -20, so other users' "
                        "processes on its core take little of it (a loaded box's stand-in for a core of its "
                        "own; see PRIORITIES); default normal")
    p.add_argument("--restarts", type=int, default=6, help="restarts of b to time (0: none)")
    p.add_argument("--restart-seconds", type=float, default=4.0)
    p.add_argument("--out", default=str(ROOT / "bench" / "results" / "join"))
    p.add_argument("--keep", default=None, metavar="DIR",
                   help="work in DIR and keep it (the clip, each join's stats and video), for a look")
    args = p.parse_args()
    variants = [("", [])]
    if args.a_args:
        variants = [(name, shlex.split(extra)) for name, _, extra in (v.partition("=") for v in args.a_args)]
    views = []  # (label, both joins' view options, a's extra options)
    for text in args.view or ["640x360xauto"]:
        width, height, msaa = text.split("x")
        for name, extra in variants:
            views.append((f"{text} {name}".strip(), ["--width", width, "--height", height, "--samples", msaa], extra))
    mine = sorted(os.sched_getaffinity(0))
    pin = len(mine) >= 2 if args.pin is None else args.pin
    if pin and len(mine) < 2:
        raise SystemExit(f"--pin: this bench may use {len(mine)} CPU, and each join needs one of its own")
    cpus: dict[str, int | None] = {"a": mine[0], "b": mine[1]} if pin else {"a": None, "b": None}
    why = Lan.unavailable()
    if why:
        raise SystemExit(f"cannot run: {why}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs: list[dict] = []
    samples: dict[tuple[str, bool], list[float]] = {(v, c): [] for v, _, _ in views for c in (False, True)}
    restart = None
    load_start = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="gazelink-bench-join-") as tmp_name:
        tmp = Path(args.keep or tmp_name)
        tmp.mkdir(parents=True, exist_ok=True)
        if args.reps:
            print("bench: rendering site a's 640×480 camera clip ...", flush=True)
            clip = make_clip(tmp / "camera-a.mkv", int((args.seconds + 2) * args.clip_fps), "a", fps=args.clip_fps)
        lan = Lan("bjoin")
        try:
            machines = {"a": lan.machine("a"), "b": lan.machine("b")}
            cfg = introduce(tmp, {s: m.endpoint(5551) for s, m in machines.items()})
            for rep in range(args.reps):
                for name, view, extra in views:
                    for curve in (False, True):
                        run, a_to_b = latency_run(machines, cfg, tmp, clip, curve=curve, seconds=args.seconds,
                                                  tag=f"{rep}-{name.replace(' ', '-')}-{int(curve)}", view=view,
                                                  cpus=cpus, priority=args.priority, a_extra=extra)
                        run["view"] = name
                        runs.append(run)
                        samples[(name, curve)] += a_to_b["end_to_end"]
                        e2e = run["a_to_b"]["end_to_end"]
                        print(f"{name} curve {'on ' if curve else 'off'}: a→b end to end p50 {e2e.get('p50')} p99 "
                              f"{e2e.get('p99')} ms (n={e2e['n']}), steady cores a "
                              f"{run['steady_cpu']['a'].get('total')} b {run['steady_cpu']['b'].get('total')}, "
                              f"machine busy {run['machine_busy_cores']} cores, load {run['load_average'][0]:.1f}",
                              flush=True)
            if args.restarts:
                restart = restarts(machines, cfg, tmp, count=args.restarts, seconds=args.restart_seconds)
                print(f"restarts: {json.dumps(restart['summary'])}", flush=True)
        finally:
            lan.close()
    pooled = {f"{v} curve_{'on' if c else 'off'}": {"end_to_end": percentiles(x)} for (v, c), x in samples.items()}
    pinning = (f"each join on a core of its own (a: CPU {cpus['a']}, b: CPU {cpus['b']}): one core per 'machine'"
               if pin else "not pinned: both joins share every CPU")
    pinning += ", each at nice -20 in a scheduling group of its own" if args.priority == "high" else ""
    latency = {
        "bench": "bench/bench_join.py", "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": machine.describe(), "load_average_at_start": load_start, "load_average": os.getloadavg(),
        "machine_busy_cores": float(np.median([r["machine_busy_cores"] for r in runs])) if runs else None,
        "pinning": pinning,
        "variants_of_a": {name: extra for name, extra in variants if name},
        "settings": f"{args.reps} reps × {args.seconds:g} s, views {', '.join(v for v, _, _ in views)} (WxHxMSAA) and "
                    f"CURVE off/on interleaved; a: join --video (640×480, {args.clip_fps:g} fps, real time), b: join "
                    f"--synthetic (60 Hz) --on-arrival; both at 30 fps, headless MP4; {pinning}; first second of "
                    "each run left out",
        "stages": "capture → estimate → encode → send (publish calls, ZeroMQ, CURVE, veth) → arrival → animate "
                  "→ render (GL finish) → done (read back + MP4); end_to_end = capture → render; publish_call "
                  "= encoded → the send calls returned (not a boundary: it can end after the arrival)",
        "pooled": pooled,
        "per_rep_end_to_end": {f"{v} curve_{'on' if c else 'off'}": [r["a_to_b"]["end_to_end"] for r in runs
                                                                     if r["curve"] == c and r["view"] == v]
                               for v, _, _ in views for c in (False, True)},
        "runs": runs}
    if runs:
        (out / "latency.json").write_text(json.dumps(latency, indent=2) + "\n")
    if restart is not None:
        restart |= {"machine": latency["machine"], "load_average": latency["load_average"],
                    "settings": f"{args.restarts} restarts of b, each {args.restart_seconds:g} s, 2 s apart; CURVE on"}
        (out / "restarts.json").write_text(json.dumps(restart, indent=2) + "\n")
    if runs:
        plot(latency, samples, restart, out / "join.png")
    elif restart is not None:
        plot_restarts(restart, out / "restarts.png")
    print(f"wrote into {out}: " + ", ".join(n for n, made in (("latency.json and join.png", runs),
                                                             ("restarts.json", restart is not None)) if made))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
