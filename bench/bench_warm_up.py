"""The pre-frame warm-up (`gazelink send --warm-up-ms`) on one lane, where a frame's two eyes run
the iris model as one batch of two: no warm-up, the batch-1 network woken (what the warm-up did
before), and the batch-2 network woken (what a frame runs: `IrisModel.warm_up` now), interleaved
round by round, each run a process of its own pinned to one CPU, one thread. Also: what the
batch-2 copy of the iris network adds to the start-up (its compile), interleaved with a plain load.

    .venv/bin/python bench/bench_warm_up.py [--rounds 3] [--frames 600] [--rate 30] [--loads 5]
        [--out bench/results/warm_up-avx2.json]

The camera is gazelink bench latency's (`MemoryCamera`: the moving astronaut clip decoded up front,
a frame due every 1 / rate s, stamped when handed over); the latency is that stamp to the frame's
messages (the estimate), as bench/bench_pipeline.py measures it; the first 30 frames are left out.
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

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

from bench_io import write_result  # noqa: E402
import numpy as np  # noqa: E402

from gazelink import machine  # noqa: E402

SKIP = 30
MODES = ("off", "batch-1", "batch-2")


def worker(frames_path: Path, out: Path, cpu: int, rate: float, mode: str) -> None:
    os.sched_setaffinity(0, {cpu})
    import make_test_clips as sets
    from gazelink.commands.bench_latency import MemoryCamera
    from gazelink.commands.send import DEFAULT_WARM_UP_MS
    from gazelink.protocol.layout import load_layout
    from gazelink.sender.estimator import GazeEstimator
    from gazelink.sender.landmarks import load_landmarker
    from gazelink.sender.runtime import settle
    from gazelink.sender.sources import EstimatorSource

    frames = list(np.load(frames_path))
    landmarker = load_landmarker("auto", iris_threads=1)
    model = landmarker.iris.inference
    assert model.pairs, "one lane on OpenVINO: the two eyes as one batch"
    if mode == "batch-1":  # the warm-up as it was: one blank crop through the batch-1 network
        blank = np.zeros(model.input_shape, np.float32)
        landmarker.iris.warm_up = lambda: model(blank)  # type: ignore[method-assign]
    settle()
    clock = time.monotonic_ns
    camera = MemoryCamera(frames, rate, clock)

    class Finite:
        """The camera for one pass over the clip."""

        width, height, fps, realtime = camera.width, camera.height, camera.fps, True

        def due_ns(self) -> int:
            return camera.due_ns()

        def read(self):  # noqa: ANN202
            return camera.read() if camera.index < len(frames) else None

        def close(self) -> None:
            pass

    estimator = GazeEstimator(landmarker, sets.CAMERA, load_layout(), sets.SITE)
    lead = round(DEFAULT_WARM_UP_MS * 1e6) if mode != "off" else 0
    source = EstimatorSource(Finite(), estimator, clock, warm_up_ns=lead)
    latency, cpu0 = [], time.process_time_ns()
    try:
        while (due := source.next_time()) is not None:
            if (wait := due - clock()) > 0:
                time.sleep(wait / 1e9)
            msgs = source.take(clock())
            if msgs:
                latency.append(clock() - msgs[0].capture_ns)
            source.idle()
    finally:
        source.close()
    out.write_text(json.dumps({"latency_ns": latency, "cpu_ns": time.process_time_ns() - cpu0,
                               "warm_ups": source.warm_ups}))


def summary(r: dict) -> dict[str, float]:
    lat = np.asarray(r["latency_ns"][SKIP:], np.float64) / 1e6
    return {"latency_p50_ms": round(float(np.median(lat)), 2),
            "latency_p90_ms": round(float(np.percentile(lat, 90)), 2),
            "latency_p99_ms": round(float(np.percentile(lat, 99)), 2),
            "cpu_per_frame_ms": round(r["cpu_ns"] / len(r["latency_ns"]) / 1e6, 2), "warm_ups": r["warm_ups"],
            "load_average_1min": round(os.getloadavg()[0], 2)}


def compile_times(loads: int, cpu: int) -> dict[str, list[float]]:
    """Wall and process-CPU seconds to load the shipped iris model (int8) with and without its
    batch-2 copy, interleaved; each load in a process of its own (nothing cached between)."""
    code = ("import os,sys,time; os.sched_setaffinity(0,{int(sys.argv[2])}); from gazelink.models import registry; "
            "from gazelink.sender.inference import load_model; import openvino; "
            "p=registry.model_path(registry.quantized(registry.IRIS_LANDMARKS)); "
            "w,c=time.perf_counter(),time.process_time(); "
            "load_model(p,'openvino',precision='int8',pairs=sys.argv[1]=='1'); "
            "print(time.perf_counter()-w, time.process_time()-c)")
    out: dict[str, list[float]] = {}
    for _ in range(loads):
        for pairs in ("0", "1"):
            wall, cpu_s = subprocess.run([sys.executable, "-c", code, pairs, str(cpu)], check=True, cwd=ROOT,
                                         capture_output=True, text=True).stdout.split()
            name = "with the batch-2 copy" if pairs == "1" else "batch-1 only"
            out.setdefault(f"{name}, wall ms", []).append(round(float(wall) * 1e3, 1))
            out.setdefault(f"{name}, cpu ms", []).append(round(float(cpu_s) * 1e3, 1))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--loads", type=int, default=5, help="start-up loads of each kind (0: none)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/warm_up-avx2.json")
    ap.add_argument("--worker", nargs=5, metavar=("FRAMES", "OUT", "CPU", "RATE", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        frames, out, cpu, rate, mode = args.worker
        worker(Path(frames), Path(out), int(cpu), float(rate), mode)
        return 0
    if args.frames <= SKIP + 10 or args.rounds < 1 or args.rate <= 0:
        ap.error(f"--frames > {SKIP + 10}, --rounds ≥ 1, --rate > 0")
    cpu = max(os.sched_getaffinity(0))
    import bench_landmarks

    load_start = os.getloadavg()
    startup = compile_times(args.loads, cpu) if args.loads > 0 else {}
    if startup:
        print("start-up:", startup, flush=True)
    runs: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory(prefix="gazelink-warm-up-") as tmp:
        frames = Path(tmp) / "frames.npy"
        np.save(frames, np.stack(bench_landmarks.make_clip(args.frames)[0]))
        for k in range(args.rounds):
            # the order turns each round, so no mode always follows the same one
            for mode in MODES[k % 3:] + MODES[:k % 3]:
                out = Path(tmp) / "out.json"
                subprocess.run([sys.executable, __file__, "--worker", str(frames), str(out), str(cpu),
                                str(args.rate), mode], check=True, cwd=ROOT)
                s = summary(json.loads(out.read_text()))
                runs.setdefault(mode, []).append(s)
                print(f"round {k + 1}: warm-up {mode}: {s}", flush=True)
    result = {"machine": machine.describe(), "frames": args.frames, "rounds": args.rounds, "skipped_frames": SKIP,
              "camera_fps": args.rate, "cpu": cpu, "clip": "moving astronaut 640x480", "iris": "int8, one lane, pairs",
              "load_average_start": [round(x, 2) for x in load_start],
              "load_average_end": [round(x, 2) for x in os.getloadavg()],
              "startup_iris_load": startup, "runs": runs,
              "median": {n: {key: float(np.median([x[key] for x in rs])) for key in rs[0]} for n, rs in runs.items()}}
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
