"""The sender's frame loop on one thread and on two (`--pipeline 2`, sender.pipeline), on one CPU
and on two: camera frame (stamped when handed over) to its messages ready to publish, and frames a
second, interleaved round by round, each run a process of its own.

    .venv/bin/python bench/bench_pipeline.py [--rounds 2] [--frames 600] [--rates 30,0]
        [--out bench/results/pipeline-avx2.json]

The camera is gazelink bench latency's (`MemoryCamera`: the moving astronaut clip decoded up front,
a frame due every 1 / rate s, stamped when taken); rate 0 means a camera that always has the next
frame (the loop's own pace: throughput). The one-thread loop warms the iris model up before each
paced frame as `gazelink send` does (`--warm-up-ms` 4); the two-thread loop has no warm-up. The
first 30 frames of each run are left out (start-up). The issue's one-core figure is the peers
bench's, one thread on one CPU: this measures what the second core adds, not that.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import bench_io  # noqa: E402  (first: it sets the numeric libraries' threads before they load)

HERE, ROOT = bench_io.prepare()

import numpy as np  # noqa: E402

from gazelink import machine  # noqa: E402

SKIP = 30


def worker(frames_path: Path, out: Path, cpus: set[int], threads: int, rate: float, lanes: int) -> None:
    os.sched_setaffinity(0, cpus)
    import make_test_clips as sets
    from gazelink.commands.bench_latency import MemoryCamera
    from gazelink.commands.send import DEFAULT_WARM_UP_MS
    from gazelink.protocol.layout import load_layout
    from gazelink.sender.estimator import GazeEstimator
    from gazelink.sender.inference import parallel_threads
    from gazelink.sender.landmarks import load_landmarker
    from gazelink.sender.pipeline import PipelinedSource
    from gazelink.sender.runtime import settle
    from gazelink.sender.sources import EstimatorSource

    frames = list(np.load(frames_path))
    landmarker = load_landmarker("auto", iris_threads=lanes or parallel_threads())
    settle()
    clock = time.monotonic_ns
    # rate 0: a frame always there (a rate far above the loop's)
    camera = MemoryCamera(frames, rate if rate > 0 else 1e6, clock)

    estimator = GazeEstimator(landmarker, sets.CAMERA, load_layout(), sets.SITE)
    clip = bench_io.OnePass(camera, len(frames), realtime=rate > 0)
    source = (PipelinedSource(clip, estimator, clock) if threads == 2 else
              EstimatorSource(clip, estimator, clock, warm_up_ns=round(DEFAULT_WARM_UP_MS * 1e6) if rate else 0))
    latency, done, cpu0, t0 = [], [], time.process_time_ns(), clock()
    try:
        while (due := source.next_time()) is not None:
            if (wait := due - clock()) > 0:
                time.sleep(wait / 1e9)
            msgs = source.take(clock())
            now = clock()
            if msgs:
                latency.append(now - msgs[0].capture_ns)
                done.append(now)
            source.idle()
    finally:
        source.close()
    out.write_text(json.dumps({"latency_ns": latency, "done_ns": done, "wall_ns": clock() - t0,
                               "cpu_ns": time.process_time_ns() - cpu0, "iris_lanes": landmarker.iris.lanes}))


def summary(r: dict) -> dict[str, float]:
    lat = np.asarray(r["latency_ns"][SKIP:], np.float64) / 1e6
    done = np.asarray(r["done_ns"][SKIP:], np.float64) / 1e9
    return {"fps": round((len(done) - 1) / float(done[-1] - done[0]), 1),
            "latency_p50_ms": round(float(np.median(lat)), 2),
            "latency_p99_ms": round(float(np.percentile(lat, 99)), 2),
            "cpu_per_frame_ms": round(r["cpu_ns"] / len(r["latency_ns"]) / 1e6, 2), "iris_lanes": r["iris_lanes"],
            "load_average_1min": round(os.getloadavg()[0], 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--rates", default="30,0", help="camera rates (fps; 0: always a frame), comma-separated")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/pipeline-avx2.json")
    ap.add_argument("--one-lane", action="store_true",
                    help="also two threads on two CPUs with the iris model on one lane (its default there: two)")
    ap.add_argument("--worker", nargs=6, metavar=("FRAMES", "OUT", "CPUS", "THREADS", "RATE", "LANES"),
                    help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        frames, out, cpus, threads, rate, lanes = args.worker
        worker(Path(frames), Path(out), {int(c) for c in cpus.split(",")}, int(threads), float(rate), int(lanes))
        return 0
    rates = [float(r) for r in args.rates.split(",")]
    cpus_all = sorted(os.sched_getaffinity(0))
    cpu_sets = {"1 CPU": str(cpus_all[-1]), f"{len(cpus_all)} CPUs": ",".join(map(str, cpus_all[-2:]))}
    # (CPUs, threads, camera rate, iris lanes; 0: the default for those CPUs)
    configs = [(c, t, r, 0) for r in rates for c in cpu_sets for t in (1, 2)]
    if args.one_lane:
        configs += [(list(cpu_sets)[-1], 2, r, 1) for r in rates]
    import bench_landmarks

    runs: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory(prefix="gazelink-pipeline-") as tmp:
        frames = Path(tmp) / "frames.npy"
        np.save(frames, np.stack(bench_landmarks.make_clip(args.frames)[0]))
        for k in range(args.rounds):
            for cpus, threads, rate, lanes in configs:
                pace = f"{rate:g} fps" if rate else "always ready"
                name = f"{cpus}, {threads} thread{'s' * (threads > 1)}, camera {pace}" + \
                    (f", iris on {lanes} lane{'s' * (lanes > 1)}" if lanes else "")
                out = Path(tmp) / "out.json"
                subprocess.run([sys.executable, __file__, "--worker", str(frames), str(out), cpu_sets[cpus],
                                str(threads), str(rate), str(lanes)], check=True, cwd=ROOT)
                s = summary(json.loads(out.read_text()))
                runs.setdefault(name, []).append(s)
                print(f"round {k + 1}: {name}: {s}", flush=True)
    result = {"machine": machine.describe(), "frames": args.frames, "rounds": args.rounds, "skipped_frames": SKIP,
              "clip": "moving astronaut 640x480", "runs": runs,
              "median": {n: {key: float(np.median([x[key] for x in rs])) for key in rs[0]} for n, rs in runs.items()}}
    bench_io.write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
